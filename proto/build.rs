//! Compiles `amod/v1/*.proto` with `protox` (a pure-Rust protobuf compiler), so
//! building needs no system `protoc`.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let protos = ["common", "clock", "fleet", "control"]
        .map(|name| root.join("amod/v1").join(format!("{name}.proto")));
    for proto in &protos {
        println!("cargo:rerun-if-changed={}", proto.display());
    }
    let descriptors = protox::compile(&protos, [&root])?;
    // Type names (`prost::Name`): every publication is tagged with its
    // message's full name (`amod.v1.Tick`), checked on receipt.
    prost_build::Config::new()
        .enable_type_names()
        .compile_fds(descriptors)?;
    Ok(())
}
