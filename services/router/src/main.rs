//! `amod-router`: the Zenoh router of an amod deployment.
//!
//! The official `eclipse/zenoh` image cannot be pulled everywhere, and
//! building `zenohd` takes a quarter of an hour; this is a router session
//! opened with the `zenoh` crate the services already use, reading the same
//! JSON5 configuration as `zenohd -c` (`deploy/zenoh/router.json5`). Zenoh's
//! authentication and access control live in its transport and routing
//! core, so they are enforced here exactly as by `zenohd`. It has no
//! plugins (no REST, no storage): an amod deployment needs none.

use std::process::ExitCode;

use clap::Parser;

/// The Zenoh router of an amod deployment.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Args {
    /// The router's Zenoh configuration (JSON5, as for `zenohd -c`); its
    /// mode must be "router".
    #[arg(long, short = 'c', value_name = "FILE")]
    config: std::path::PathBuf,
    /// Endpoints to listen on instead of the file's, e.g.
    /// tcp/127.0.0.1:7447; repeatable.
    #[arg(long, short = 'l', value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// The user/password dictionary (`user:password` lines, made by
    /// deploy/credentials.sh) instead of the file's
    /// `transport.auth.usrpwd.dictionary_file`.
    #[arg(long, value_name = "FILE")]
    dictionary: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    amod_bus::process_main(
        async move {
            let zenoh = amod_bus::ZenohArgs {
                connect: Vec::new(),
                listen: args.listen,
                config: Some(args.config.clone()),
                ..Default::default()
            };
            let mut config = zenoh.to_config()?;
            if let Some(path) = &args.dictionary {
                if !path.is_file() {
                    anyhow::bail!("--dictionary {}: no such file", path.display());
                }
                config
                    .insert_json5(
                        "transport/auth/usrpwd/dictionary_file",
                        &format!("{:?}", path.display().to_string()),
                    )
                    .map_err(|e| anyhow::anyhow!("--dictionary {}: {e}", path.display()))?;
            }
            let mode = config
                .get_json("mode")
                .map_err(|e| anyhow::anyhow!("the configuration names no mode: {e}"))?;
            if mode.trim_matches('"') != "router" {
                anyhow::bail!("{}: mode is {mode}, not \"router\"", args.config.display());
            }
            // Signals handled from before the router listens.
            let (trigger, mut shutdown) = amod_bus::Shutdown::new();
            amod_bus::trigger_on_signals(trigger);
            let session = amod_bus::open(config).await?;
            tracing::info!(zid = %session.zid(), config = %args.config.display(), "router up");
            shutdown.wait().await;
            let _ = session.close().await;
            tracing::info!("router down");
            Ok(())
        },
        |_: &anyhow::Error| 1,
    )
}
