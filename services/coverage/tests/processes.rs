//! `amod-coverage` processes serving a fleet over loopback TCP Zenoh: the
//! fleet listens, one process per region connects; the metrics equal those
//! of the embedded run (all nodes on the fleet's own session).

use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use sim_driver::fleet::ClockMode;
use sim_driver::run::{Policy, RunReport, RunSettings};

const SCENARIO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");

/// A short built-in scenario written to a scratch file (the processes read it too).
fn short_scenario() -> (std::path::PathBuf, Arc<City>) {
    let text = match std::fs::read_to_string(SCENARIO) {
        Ok(t) => t,
        Err(e) => panic!("{SCENARIO}: {e}"),
    };
    let text =
        format!("{text}\n[time]\nwarmup_s = 600.0\nwindow_s = 1800.0\n\n[upper]\nhorizon = 1\n");
    let path = std::env::temp_dir().join(format!(
        "amod-coverage-processes-{}.toml",
        std::process::id()
    ));
    if let Err(e) = std::fs::write(&path, text) {
        panic!("{}: {e}", path.display());
    }
    let scenario = match Scenario::read(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    match City::load(&scenario, None) {
        Ok(city) => (path, Arc::new(city)),
        Err(e) => panic!("{e}"),
    }
}

fn settings(fleet: &str) -> RunSettings {
    RunSettings {
        policy: Policy::Lower,
        seed: 4,
        vehicles: 300,
        mode: ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(20),
        },
        fleet: fleet.to_owned(),
        startup_timeout: Duration::from_secs(60),
        forecast: Default::default(),
        warmup: Default::default(),
    }
}

/// Kills the node processes when the test ends, whatever happens.
struct Nodes(Vec<Child>);

impl Drop for Nodes {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn deterministic(report: &RunReport) -> serde_json::Value {
    let mut json = serde_json::to_value(report).unwrap_or_default();
    if let Some(map) = json.as_object_mut() {
        map.retain(|k, _| !(k == "wall_s" || k.ends_with("_ms") || k.ends_with("_us")));
    }
    json
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn separate_processes_give_the_embedded_metrics() {
    let (scenario_path, city) = short_scenario();

    // Embedded: every node on the fleet's session.
    let fleet = format!("embedded-{}", std::process::id());
    let session = match ZenohArgs::default().open().await {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let (trigger, shutdown) = Shutdown::new();
    let embedded = sim_driver::launch::spawn_for_run(
        &session,
        &city,
        &settings(&fleet),
        None,
        true,
        &shutdown,
    );
    let result = sim_driver::run::run(
        &session,
        city.clone(),
        &settings(&fleet),
        shutdown,
        &mut |_, _| {},
    )
    .await;
    trigger.trigger();
    assert!(embedded.join().await.is_ok());
    let _ = session.close().await;
    let (embedded_report, _) = match result {
        Ok(r) => r,
        Err(e) => panic!("embedded run: {e}"),
    };
    assert!(
        embedded_report.rebalancing_km > 0.0,
        "coverage moved no vehicle"
    );
    assert_eq!(embedded_report.rejected_messages, 0);

    // Processes: the fleet listens on a free port, the nodes connect.
    let port = match amod_bus::free_local_port() {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet = format!("processes-{}", std::process::id());
    let session = match amod_bus::loopback_args(Some(endpoint.clone()), None)
        .open()
        .await
    {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let mut nodes = Nodes(Vec::new());
    for region in 0..city.partition.count() {
        let child = Command::new(env!("CARGO_BIN_EXE_amod-coverage"))
            .args(["--scenario", &scenario_path.display().to_string()])
            .args([
                "--region",
                &region.to_string(),
                "--fleet",
                &fleet,
                "--connect",
                &endpoint,
            ])
            .stdout(Stdio::null())
            .spawn();
        match child {
            Ok(c) => nodes.0.push(c),
            Err(e) => panic!("cannot start amod-coverage: {e}"),
        }
    }
    let (trigger, shutdown) = Shutdown::new();
    // The warm-up's upper layer (`lower` has none) runs with the fleet.
    let stand_ins = sim_driver::launch::spawn_for_run(
        &session,
        &city,
        &settings(&fleet),
        None,
        false,
        &shutdown,
    );
    let result = sim_driver::run::run(
        &session,
        city.clone(),
        &settings(&fleet),
        shutdown,
        &mut |_, _| {},
    )
    .await;
    trigger.trigger();
    assert!(stand_ins.join().await.is_ok());
    let _ = session.close().await;
    drop(nodes);
    let (process_report, _) = match result {
        Ok(r) => r,
        Err(e) => panic!("run with processes: {e}"),
    };
    assert_eq!(
        deterministic(&embedded_report),
        deterministic(&process_report)
    );
    let _ = std::fs::remove_file(scenario_path);
}
