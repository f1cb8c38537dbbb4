//! Shared by the tests that run a policy's nodes as separate processes
//! (`coverage_processes.rs`, `lp_process.rs`):
//! the same short built-in run, once with every node embedded on the
//! fleet's session and once with the nodes as processes reached over
//! loopback TCP (the fleet listens, the processes connect).

use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use sim_driver::fleet::ClockMode;
use sim_driver::run::{Policy, RunReport, RunSettings};

const SCENARIO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/builtin.toml");

pub use amod_tests::binary;

/// A short built-in scenario written to a scratch file named after `tag`
/// (the processes read it too).
pub fn short_scenario(tag: &str) -> (PathBuf, Arc<City>) {
    let text = std::fs::read_to_string(SCENARIO).unwrap_or_else(|e| panic!("{SCENARIO}: {e}"));
    let text =
        format!("{text}\n[time]\nwarmup_s = 600.0\nwindow_s = 1800.0\n\n[upper]\nhorizon = 1\n");
    let path = std::env::temp_dir().join(format!("amod-{tag}-{}.toml", std::process::id()));
    if let Err(e) = std::fs::write(&path, text) {
        panic!("{}: {e}", path.display());
    }
    let scenario = Scenario::read(&path).unwrap_or_else(|e| panic!("{e}"));
    match City::load(&scenario, None) {
        Ok(city) => (path, Arc::new(city)),
        Err(e) => panic!("{e}"),
    }
}

/// The run's settings (seed 4, lockstep with generous timeouts).
pub fn settings(policy: Policy, fleet: &str) -> RunSettings {
    RunSettings {
        policy,
        seed: 4,
        vehicles: 300,
        mode: ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(20),
        },
        fleet: fleet.to_owned(),
        startup_timeout: Duration::from_secs(60),
        forecast: Default::default(),
        warmup: Default::default(),
        strict: true,
    }
}

/// Kills the processes when the test ends, whatever happens.
pub struct Processes(pub Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A session listening on a free port of 127.0.0.1, and its endpoint (for
/// node processes to `--connect` to).
pub async fn listening_session() -> (amod_bus::Session, String) {
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = amod_bus::loopback_args(Some(endpoint.clone()), None)
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    (session, endpoint)
}

/// A fresh scratch folder, removed when the test ends, whatever happens.
pub fn scratch(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("amod-{tag}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot make a scratch directory: {e}"))
}

/// A report without its timing keys.
pub fn deterministic(report: &RunReport) -> serde_json::Value {
    let mut json = serde_json::to_value(report).unwrap_or_default();
    if let Some(map) = json.as_object_mut() {
        map.retain(|k, _| !(k == "wall_s" || k.ends_with("_ms") || k.ends_with("_us")));
    }
    json
}

/// Runs `policy` embedded, then with the processes `start(scenario file,
/// fleet name, endpoint)` starts; returns both reports.
pub async fn embedded_and_processes(
    policy: Policy,
    tag: &str,
    start: impl Fn(&Path, &str, &str) -> Vec<std::io::Result<Child>>,
) -> (RunReport, RunReport) {
    let (scenario_path, city) = short_scenario(tag);

    // Embedded: every node on the fleet's session.
    let fleet = format!("{tag}-embedded-{}", std::process::id());
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let run = |session, fleet: String, policy_nodes| {
        let city = city.clone();
        async move {
            // Kept alive for the run: a dropped trigger fires.
            let (_trigger, shutdown) = Shutdown::new();
            let result = sim_driver::launch::run_with_nodes(
                &session,
                &session,
                &city,
                &settings(policy, &fleet),
                None,
                policy_nodes,
                shutdown,
                &mut |_, _| {},
            )
            .await;
            let _ = session.close().await;
            match result {
                Ok((report, _)) => report,
                Err(e) => panic!("{fleet}: {e}"),
            }
        }
    };
    let embedded = run(session, fleet, true).await;

    // Processes: the fleet listens on a free port, the nodes connect. The
    // warm-up's stand-ins for the roles the policy lacks run with the fleet.
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet = format!("{tag}-processes-{}", std::process::id());
    let session = match amod_bus::loopback_args(Some(endpoint.clone()), None)
        .open()
        .await
    {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let mut nodes = Processes(Vec::new());
    for child in start(&scenario_path, &fleet, &endpoint) {
        match child {
            Ok(c) => nodes.0.push(c),
            Err(e) => panic!("cannot start a node process: {e}"),
        }
    }
    let processes = run(session, fleet, false).await;
    drop(nodes);
    let _ = std::fs::remove_file(scenario_path);
    (embedded, processes)
}

/// One forged publication: key, bytes, the Zenoh encoding it is tagged with.
pub struct Forged {
    key: String,
    bytes: Vec<u8>,
    encoding: String,
}

impl Forged {
    /// `message` on `key`, tagged with its own name like every real one:
    /// the forgery passes the identity check and meets the deeper ones.
    pub fn new<M: prost::Message + prost::Name>(key: String, message: &M) -> Self {
        Self {
            key,
            bytes: message.encode_to_vec(),
            encoding: amod_proto::encoding_of::<M>(),
        }
    }
}

/// A peer that follows the run's clock on `session` and, at each tick,
/// publishes what `forge` makes of it, until `stop` fires: the forgers
/// and intruders of the tests.
pub fn forge_on_every_tick(
    session: amod_bus::Session,
    keys: amod_proto::Keys,
    mut stop: Shutdown,
    mut forge: impl FnMut(&amod_proto::Keys, &amod_proto::v1::Tick) -> Vec<Forged> + Send + 'static,
) {
    tokio::spawn(async move {
        let Ok(clock) = session.declare_subscriber(keys.clock()).await else {
            return;
        };
        loop {
            let sample = tokio::select! {
                sample = clock.recv_async() => match sample { Ok(s) => s, Err(_) => return },
                _ = stop.wait() => return,
            };
            let Ok(tick) = amod_proto::decode::<amod_proto::v1::Tick>(&sample.payload().to_bytes())
            else {
                continue;
            };
            for forged in forge(&keys, &tick) {
                let _ = session
                    .put(forged.key, forged.bytes)
                    .encoding(forged.encoding)
                    .await;
            }
        }
    });
}
