//! Lockstep faults on separate node processes (policy upper+lower: five
//! `amod-coverage --expect-plan` and `amod-deepc --window FILE`): a node's
//! process SIGKILLed once the simulation is past the warm-up, and started
//! again 2 s later with the same flags. The run completes, its `degraded`
//! record names the role, and the answer rate is within 1 point of the
//! undisturbed run on the same nodes.
//!
//! A killed region node is seen at once (its liveliness token goes); the
//! fleet waits for it until the answer timeout and, when its token is back,
//! publishes the pending tick again for it, so it answers that very tick.
//! A killed DeePC node is in `degraded` as `deepc` while its token is gone;
//! it costs the upper step it misses (the regions wait for its plan until
//! the timeout, then act without one, as the paper's fallback) and resumes
//! from its rolling window.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use amod_bus::Shutdown;
use amod_city::{City, Scenario};
use sim_driver::fleet::ClockMode;
use sim_driver::run::{Policy, RunReport};

#[allow(dead_code, unused_imports)]
mod support;

/// The node processes, by name, killed when the test ends.
struct Nodes(Vec<(String, Command, Child)>);

impl Nodes {
    fn start(&mut self, name: &str, mut command: Command) {
        command.stdout(Stdio::null()).env("RUST_LOG", "warn");
        let child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.0.push((name.to_owned(), command, child));
    }

    /// SIGKILLs `name`'s process.
    fn kill(&mut self, name: &str) {
        if let Some((_, _, child)) = self.0.iter_mut().find(|(n, _, _)| n == name) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Starts `name` again with the same command.
    fn restart(&mut self, name: &str) {
        if let Some((_, command, child)) = self.0.iter_mut().find(|(n, _, _)| n == name) {
            *child = command
                .spawn()
                .unwrap_or_else(|e| panic!("cannot restart {name}: {e}"));
        }
    }
}

impl Drop for Nodes {
    fn drop(&mut self) {
        for (_, _, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The built-in city with test-size DeePC data (T_d = 400) and a one-hour
/// window after a 30-minute warm-up (as tests/tests/deploy.rs).
fn scenario(dir: &Path) -> (PathBuf, Arc<City>) {
    let path = dir.join("faults.toml");
    let text = std::fs::read_to_string(amod_tests::workspace_file("scenarios/builtin.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let text = format!(
        "{text}\n[time]\nwarmup_s = 1800.0\nwindow_s = 3600.0\n\n[upper]\nt_d = 400\nt_ini = 3\nhorizon = 2\n"
    );
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
    let scenario = Scenario::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let city = City::load(&scenario, None).unwrap_or_else(|e| panic!("{e}"));
    (path, Arc::new(city))
}

/// One lockstep run of policy upper+lower on the nodes; at simulated time
/// `kill_at_s` (if any) `victim` is SIGKILLed, and started again 2 s later.
async fn run(
    session: &amod_bus::Session,
    city: &Arc<City>,
    fleet: &str,
    nodes: &Arc<Mutex<Nodes>>,
    fault: Option<(&str, f64)>,
) -> RunReport {
    let mut settings = support::settings(Policy::UpperLower, fleet);
    settings.seed = 1;
    settings.strict = false;
    settings.mode = ClockMode::Lockstep {
        answer_timeout: Duration::from_secs(5),
    };
    let (kill, mut killed) = tokio::sync::watch::channel(false);
    let restarter = fault.map(|(victim, _)| {
        let (nodes, victim) = (nodes.clone(), victim.to_owned());
        tokio::spawn(async move {
            if killed.wait_for(|k| *k).await.is_err() {
                return;
            }
            if let Ok(mut nodes) = nodes.lock() {
                nodes.kill(&victim);
            }
            tokio::time::sleep(Duration::from_secs(2)).await;
            if let Ok(mut nodes) = nodes.lock() {
                nodes.restart(&victim);
            }
        })
    });
    let kill_at_s = fault.map_or(f64::INFINITY, |(_, at)| at);
    let mut progress = move |sim_s: f64, _: f64| {
        if sim_s >= kill_at_s {
            kill.send_replace(true);
        }
    };
    let (_trigger, shutdown) = Shutdown::new();
    let result = sim_driver::launch::run_with_nodes(
        session,
        session,
        city,
        &settings,
        None,
        false,
        shutdown,
        &mut progress,
    )
    .await;
    if let Some(restarter) = restarter {
        let _ = restarter.await;
    }
    match result {
        Ok((report, _)) => report,
        Err(e) => panic!("{fleet}: {e}"),
    }
}

fn check(clean: &RunReport, faulty: &RunReport, role: &str) {
    eprintln!(
        "{role} SIGKILLed and restarted: answer rate {:.4} (undisturbed {:.4}), degraded {:?}",
        faulty.summary.answer_rate, clean.summary.answer_rate, faulty.degraded
    );
    assert!(clean.degraded.is_empty(), "{:?}", clean.degraded);
    assert!(
        faulty.degraded.iter().any(|d| d.role.starts_with(role)),
        "{role} is not in degraded: {:?}",
        faulty.degraded
    );
    // Every span closed: the node rejoined.
    assert!(
        faulty.degraded.iter().all(|d| d.to_tick.is_some()),
        "a node never rejoined: {:?}",
        faulty.degraded
    );
    let loss = clean.summary.answer_rate - faulty.summary.answer_rate;
    assert!(
        loss <= 0.01,
        "{role}: the answer rate lost {:.2} points",
        100.0 * loss
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_nodes_rejoin_a_lockstep_run() {
    let scratch = support::scratch("faults");
    let dir = scratch.path();
    let (scenario_path, city) = scenario(dir);
    let scenario_arg = scenario_path.display().to_string();
    let data = dir.join("collected.json");
    let collected = Command::new(support::binary("amod-sim"))
        .args(["collect", "--scenario", &scenario_arg, "--out"])
        .arg(&data)
        .env("RUST_LOG", "warn")
        .status();
    assert!(
        collected.is_ok_and(|s| s.success()),
        "amod-sim collect failed"
    );

    let (session, endpoint) = support::listening_session().await;
    let fleet = format!("faults-{}", std::process::id());
    let nodes = Arc::new(Mutex::new(Nodes(Vec::new())));
    if let Ok(mut started) = nodes.lock() {
        for region in 0..5 {
            let mut command = Command::new(support::binary("amod-coverage"));
            command
                .args(["--scenario", &scenario_arg, "--region", &region.to_string()])
                .args(["--expect-plan", "--fleet", &fleet, "--connect", &endpoint]);
            started.start(&format!("region-{region}"), command);
        }
        let mut command = Command::new(support::binary("amod-deepc"));
        command
            .args(["--scenario", &scenario_arg, "--data"])
            .arg(&data)
            .arg("--window")
            .arg(dir.join("window.json"))
            .args(["--fleet", &fleet, "--connect", &endpoint]);
        started.start("deepc", command);
    }

    let clean = run(&session, &city, &fleet, &nodes, None).await;
    // 30 min of warm-up: killed 10 min into the window.
    let region = run(&session, &city, &fleet, &nodes, Some(("region-2", 2400.0))).await;
    let deepc = run(&session, &city, &fleet, &nodes, Some(("deepc", 2400.0))).await;
    drop(nodes);
    let _ = session.close().await;
    check(&clean, &region, "region/2");
    check(&clean, &deepc, "deepc");
}
