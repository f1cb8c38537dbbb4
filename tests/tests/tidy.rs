//! Tidy checks: rules of the workspace that live in its files, checked by
//! reading them (after rust-analyzer's `tidy.rs`).
//!
//! **Every binary is built by the test command.** The tests here, the
//! Python client's and the SUMO bridge's run the workspace's binaries from
//! the target directory (`amod_tests::binary`, `AMOD_BIN`). `cargo test`
//! builds a package's binaries only when the package has an integration
//! test, so a package with a binary and no test under `tests/` leaves its
//! binary unbuilt on a fresh clone, and every test that runs it fails
//! there (issue 27: `amod-router`), while a reused target directory, in
//! which the binary was once built by hand, hides it.

use std::collections::BTreeSet;
use std::path::Path;

/// The workspace's members, from the root manifest.
fn members() -> Vec<String> {
    let manifest = read_manifest(&amod_tests::workspace_file("Cargo.toml"));
    let members = manifest
        .get("workspace")
        .and_then(|w| w.get("members"))
        .and_then(toml::Value::as_array)
        .unwrap_or_else(|| panic!("the root Cargo.toml lists no workspace.members"));
    members
        .iter()
        .map(|m| {
            m.as_str()
                .unwrap_or_else(|| panic!("a member is not a string: {m}"))
                .to_owned()
        })
        .collect()
}

fn read_manifest(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Whether the package's `auto<kind>` target discovery is on (cargo's default).
fn auto(manifest: &toml::Table, kind: &str) -> bool {
    manifest
        .get("package")
        .and_then(|p| p.get(format!("auto{kind}").as_str()))
        .and_then(toml::Value::as_bool)
        .unwrap_or(true)
}

/// The explicit `[[kind]]` targets of a manifest.
fn targets<'a>(manifest: &'a toml::Table, kind: &str) -> Vec<&'a toml::Table> {
    manifest
        .get(kind)
        .and_then(toml::Value::as_array)
        .map(|list| list.iter().filter_map(toml::Value::as_table).collect())
        .unwrap_or_default()
}

/// The package's binaries, as cargo finds them: `[[bin]]` entries, and with
/// automatic discovery `src/main.rs` (named after the package) and
/// `src/bin/*.rs`.
fn binaries(dir: &Path, manifest: &toml::Table) -> BTreeSet<String> {
    let mut names: BTreeSet<String> = targets(manifest, "bin")
        .iter()
        .filter_map(|bin| bin.get("name").and_then(toml::Value::as_str))
        .map(str::to_owned)
        .collect();
    if auto(manifest, "bins") {
        if dir.join("src/main.rs").is_file() {
            let package = manifest
                .get("package")
                .and_then(|p| p.get("name"))
                .and_then(toml::Value::as_str);
            names.extend(package.map(str::to_owned));
        }
        let found = std::fs::read_dir(dir.join("src/bin")).into_iter().flatten();
        names.extend(found.flatten().filter_map(|entry| {
            let path = entry.path();
            let stem = path.file_stem()?.to_str()?.to_owned();
            (path.extension()? == "rs").then_some(stem)
        }));
    }
    names
}

/// Whether cargo finds at least one integration test in the package:
/// a `[[test]]` entry, or with automatic discovery `tests/*.rs` or
/// `tests/*/main.rs`.
fn has_integration_test(dir: &Path, manifest: &toml::Table) -> bool {
    if !targets(manifest, "test").is_empty() {
        return true;
    }
    if !auto(manifest, "tests") {
        return false;
    }
    let entries = std::fs::read_dir(dir.join("tests")).into_iter().flatten();
    entries.flatten().any(|entry| {
        let path = entry.path();
        (path.is_file() && path.extension().is_some_and(|e| e == "rs"))
            || path.join("main.rs").is_file()
    })
}

/// Every member: its folder (as listed), its directory and its manifest.
fn packages() -> Vec<(String, std::path::PathBuf, toml::Table)> {
    members()
        .into_iter()
        .map(|member| {
            let dir = amod_tests::workspace_file(&member);
            let manifest = read_manifest(&dir.join("Cargo.toml"));
            (member, dir, manifest)
        })
        .collect()
}

#[test]
fn every_binary_is_built_by_the_test_command() {
    let mut unbuilt = Vec::new();
    let mut gated = Vec::new();
    let mut all = BTreeSet::new();
    for (member, dir, manifest) in packages() {
        let names = binaries(&dir, &manifest);
        if !names.is_empty() && !has_integration_test(&dir, &manifest) {
            unbuilt.push(format!("{member} ({})", join(&names)));
        }
        for bin in targets(&manifest, "bin") {
            if bin.contains_key("required-features") {
                gated.push(format!("{member}: {:?}", bin.get("name")));
            }
        }
        all.extend(names);
    }
    assert!(
        unbuilt.is_empty(),
        "packages with a binary and no integration test: `cargo test --workspace` \
         does not build their binaries; give each a test under tests/: {unbuilt:?}"
    );
    assert!(
        gated.is_empty(),
        "binaries behind required-features are not built by `cargo test --workspace`: {gated:?}"
    );
    // The binaries the workspace's tests run are among them.
    assert!(
        [
            "amod-sim",
            "amod-coverage",
            "amod-deepc",
            "amod-lp",
            "amod-dashboard",
            "amod-router"
        ]
        .iter()
        .all(|name| all.contains(*name)),
        "{all:?}"
    );
}

#[test]
fn the_tests_run_only_workspace_binaries() {
    let all: BTreeSet<String> = packages()
        .iter()
        .flat_map(|(_, dir, manifest)| binaries(dir, manifest))
        .collect();
    let mut unknown = Vec::new();
    let mut files = 0;
    let dir = amod_tests::workspace_file("tests/tests");
    let mut pending = vec![dir];
    while let Some(dir) = pending.pop() {
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                pending.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            files += 1;
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            for called in text.split("binary(\"").skip(1) {
                let name = called.split('"').next().unwrap_or_default();
                if !all.contains(name) {
                    unknown.push(format!("{}: {name}", path.display()));
                }
            }
        }
    }
    assert!(files > 10, "read {files} test files");
    assert!(
        unknown.is_empty(),
        "tests run binaries the workspace does not have: {unknown:?}"
    );
}

fn join(names: &BTreeSet<String>) -> String {
    names.iter().cloned().collect::<Vec<_>>().join(", ")
}

/// The names of the packages `manifest` depends on in `section`.
fn dependencies(manifest: &toml::Table, section: &str) -> BTreeSet<String> {
    manifest
        .get(section)
        .and_then(toml::Value::as_table)
        .map(|deps| deps.keys().cloned().collect())
        .unwrap_or_default()
}

/// **The transport knows no city** (docs/architecture.md): `amod-bus`
/// depends on `amod-city` in no section, not even for its tests (at
/// e70069a it did, for `node_main` and the snapshot checks).
#[test]
fn the_bus_knows_no_city() {
    let (_, _, bus) = packages()
        .into_iter()
        .find(|(member, _, _)| member == "services/bus")
        .unwrap_or_else(|| panic!("no amod-bus in the workspace"));
    for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
        let deps = dependencies(&bus, section);
        assert!(
            !deps.contains("amod-city"),
            "amod-bus's [{section}] names amod-city: {}",
            join(&deps)
        );
    }
}

/// **Admission is written once**, in `amod_bus::Inbox`: no node crate
/// admits messages to a run itself (at e70069a four of them pasted it as
/// a macro named `admit`).
#[test]
fn no_node_admits_messages_itself() {
    for (name, dir, _) in packages() {
        if name == "services/bus" {
            continue;
        }
        for file in rust_files(&dir.join("src")) {
            let text = std::fs::read_to_string(&file).unwrap_or_default();
            for needle in [
                // Spelt in two, so that a grep for the macro finds none.
                concat!("macro_rules! ", "admit"),
                "runs.take(",
                "runs.admit(",
                "clock.refuses(",
            ] {
                assert!(
                    !text.contains(needle),
                    "{} ({name}) admits messages itself (`{needle}`): use amod_bus::Inbox",
                    file.display()
                );
            }
        }
    }
}

/// The `.rs` files under `dir`, recursively.
fn rust_files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            found.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            found.push(path);
        }
    }
    found
}
