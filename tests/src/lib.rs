//! Shared helpers of the workspace integration tests (see `tests/`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The real-data directory from `AMOD_DATA_DIR`, or `None` after telling the
/// person running the tests, on the terminal itself (not the captured output),
/// that `test` was skipped.
///
/// A relative `AMOD_DATA_DIR` is taken against the workspace root, where
/// `cargo test` is run (cargo runs each test binary in its package's folder).
pub fn data_dir(test: &str) -> Option<PathBuf> {
    match std::env::var_os("AMOD_DATA_DIR") {
        Some(dir) if !dir.is_empty() => {
            let dir = PathBuf::from(dir);
            Some(if dir.is_absolute() {
                dir
            } else {
                workspace_root().join(dir)
            })
        }
        _ => {
            skipped(
                test,
                "needs the real data; set AMOD_DATA_DIR (e.g. AMOD_DATA_DIR=../shared/data)",
            );
            None
        }
    }
}

/// Tells the person running the tests that `what` (a test, or a part of
/// one) was not run, and why: a `SKIPPED {what}: {why}` line.
///
/// Written to the process's stderr directly: the test harness captures only
/// the print macros (and shows them only for a failing test), so an
/// `eprintln!` here would hide the line of a test that passes.
pub fn skipped(what: &str, why: &str) {
    let _ = writeln!(std::io::stderr().lock(), "SKIPPED {what}: {why}");
}

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Path of a file of the workspace, from the `tests/` package.
pub fn workspace_file(relative: &str) -> PathBuf {
    workspace_root().join(relative)
}

/// The workspace binary `name`, next to the running test's own directory
/// (`cargo test --workspace` builds every binary of the workspace: each
/// package with one has an integration test, `tests/tests/tidy.rs`).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("{e}"));
    // target/<profile>/deps/<this test> → target/<profile>/<name>
    let path = exe
        .parent()
        .and_then(Path::parent)
        .map(|dir| dir.join(name))
        .unwrap_or_default();
    if !path.is_file() {
        panic!(
            "{} is missing: build the workspace's binaries first (cargo test --workspace does)",
            path.display()
        );
    }
    path
}

/// Makes the deployment's credentials in `dir` (which must not exist) for
/// `regions` region nodes, as `deploy/README.md` does: `deploy/credentials.sh`,
/// giving `dir/<user>.password` and the router's `dir/dictionary.txt`.
pub fn make_credentials(dir: &Path, regions: usize) {
    let made = Command::new(workspace_file("deploy/credentials.sh"))
        .arg(dir)
        .arg(regions.to_string())
        .stderr(Stdio::null())
        .status();
    assert!(
        made.is_ok_and(|s| s.success()),
        "deploy/credentials.sh {} {regions} failed",
        dir.display()
    );
}

/// Whether something accepts TCP connections on `127.0.0.1:port` within
/// `timeout` (polled every 50 ms): a process started to listen, a router.
pub fn listening_within(port: u16, timeout: std::time::Duration) -> bool {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return true;
        }
        if std::time::Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
