//! A node started before the peer it connects to (the usual order: nodes
//! first, then the fleet or the router) says nothing alarming: Zenoh's
//! "Scouting delay elapsed before start conditions are met" warning, which
//! printed on every such start at e70069a, is hidden by the binaries' log
//! filter (`amod_bus::DEFAULT_LOG_FILTER`), as it is no failure.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

#[test]
fn a_node_whose_peer_is_not_up_yet_starts_without_a_warning() {
    // A port nobody listens on: the fleet not up yet.
    let absent = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| format!("tcp/{a}"))
        .unwrap_or_else(|e| panic!("{e}"));
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");
    let fleet = format!("quiet-{}", std::process::id());
    // The binaries' own filter, and the node's "up" line (INFO) to know
    // when it has passed its start.
    let filter = format!("{},amod_coverage=info", amod_bus::DEFAULT_LOG_FILTER);
    let mut node = Command::new(env!("CARGO_BIN_EXE_amod-coverage"))
        .args(["--scenario", scenario, "--region", "0", "--fleet", &fleet])
        .args(["--connect", &absent])
        .env("RUST_LOG", filter)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let (lines, seen) = mpsc::channel();
    if let Some(stderr) = node.stderr.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if lines.send(line).is_err() {
                    break;
                }
            }
        });
    }
    let mut log = Vec::new();
    while let Ok(line) = seen.recv_timeout(Duration::from_secs(30)) {
        let up = line.contains("region node up");
        log.push(line);
        if up {
            break;
        }
    }
    let _ = Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status();
    let status = node.wait();
    log.extend(seen.try_iter());
    let log = log.join("\n");
    assert!(log.contains("region node up"), "never came up:\n{log}");
    assert!(status.is_ok_and(|s| s.success()), "{log}");
    assert!(
        !log.contains("Scouting delay elapsed"),
        "a start before the peer looks like a failure:\n{log}"
    );
}
