//! Long-running nodes serve one run after another: region nodes that
//! outlive a lockstep run serve the next one from its first tick, exactly
//! as fresh nodes would (they start afresh once the first run's fleet token
//! has gone away).

#[allow(dead_code, unused_imports)]
mod support;

use std::time::Duration;

use amod_bus::Shutdown;
use sim_driver::run::{self as runs, Policy, Warmup};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn region_nodes_serve_a_second_lockstep_run_from_its_first_tick() {
    let (scenario_path, city) = support::short_scenario("two-runs");
    let fleet = format!("two-runs-{}", std::process::id());
    let (fleet_session, node_session) = amod_bus::linked_loopback_sessions()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let (stop_nodes, nodes_stop) = Shutdown::new();
    let nodes = sim_driver::launch::spawn(
        &node_session,
        &city,
        Policy::Lower,
        &fleet,
        None,
        None,
        &nodes_stop,
    );
    let mut settings = support::settings(Policy::Lower, &fleet);
    settings.warmup = Warmup::Idle;
    // A stuck node would show as a timeout at the second run's first tick.
    settings.mode = sim_driver::fleet::ClockMode::Lockstep {
        answer_timeout: Duration::from_secs(5),
    };
    let mut reports = Vec::new();
    for _ in 0..2 {
        let (_trigger, shutdown) = Shutdown::new();
        let mut progress = |_: f64, _: f64| {};
        let run = runs::run(
            &fleet_session,
            city.clone(),
            &settings,
            shutdown,
            &mut progress,
        );
        match run.await {
            Ok((report, _)) => reports.push(support::deterministic(&report)),
            Err(e) => panic!("run {} on the same nodes: {e}", reports.len() + 1),
        }
    }
    stop_nodes.trigger();
    let _ = nodes.join().await;
    let _ = node_session.close().await;
    let _ = fleet_session.close().await;
    let _ = std::fs::remove_file(scenario_path);
    assert!(
        reports[0]["targets_applied"]
            .as_u64()
            .is_some_and(|n| n > 0)
    );
    assert_eq!(
        reports[0], reports[1],
        "the second run on the same nodes is the first one again"
    );
}
