//! A fleet that publishes no clock (a real fleet, DESIGN.md §2): the fleet
//! runs live without a `clock` topic and numbers its snapshots like the
//! nodes' own wall clocks, which act on their own timers; coverage control
//! (and the LP baseline) then serve it as they serve a clocked fleet.

use std::sync::Arc;

use amod_bus::Shutdown;
use amod_city::{City, Scenario};
use amod_tests::workspace_file;
use sim_driver::experiment::{Link, job_settings, run_embedded};
use sim_driver::fleet::ClockMode;
use sim_driver::run::{Policy, RunReport, Warmup};

/// The built-in city, no warm-up, a 30-min window (and one upper step after
/// it, the shortest horizon).
fn city() -> Arc<City> {
    let text = match std::fs::read_to_string(workspace_file("scenarios/builtin.toml")) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    let text =
        format!("{text}\n[time]\nwarmup_s = 0.0\nwindow_s = 1800.0\n\n[upper]\nhorizon = 1\n");
    let scenario = match Scenario::from_toml(&text, std::path::Path::new("own-clock.toml")) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    }
}

async fn run(city: &Arc<City>, policy: Policy, mode: Option<ClockMode>) -> RunReport {
    let mut settings = job_settings(policy, 2, city.scenario.fleet.vehicles, "own-clock");
    settings.warmup = Warmup::Idle;
    if let Some(mode) = mode {
        settings.mode = mode;
    }
    let (_trigger, shutdown) = Shutdown::new();
    match run_embedded(
        city,
        &settings,
        None,
        Link::Shared,
        shutdown,
        &mut |_, _| {},
    )
    .await
    {
        Ok((report, _)) => report,
        Err(e) => panic!("{}: {e}", policy.name()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nodes_on_their_own_clocks_serve_a_fleet_without_one() {
    let city = city();
    // 300 simulated seconds per second: a tick every 100 ms of wall time.
    let clockless = ClockMode::Live {
        speed: 300.0,
        publish_clock: false,
    };
    for policy in [Policy::Lower, Policy::Lp] {
        let lockstep = run(&city, policy, None).await;
        let live = run(&city, policy, Some(clockless)).await;
        let name = policy.name();
        assert_eq!(
            live.rejected_messages, 0,
            "{name}: {:?}",
            live.rejected_by_reason
        );
        // The nodes' targets reached the fleet and moved vehicles.
        assert!(live.targets_applied > 0, "{name}: no target applied");
        assert!(live.rebalancing_km > 0.0, "{name}: nobody moved");
        // The same requests; the control differs from lockstep only by
        // timing (targets a tick late, now and then), so the outcome is close.
        assert_eq!(live.requests, lockstep.requests);
        assert!(
            (live.answer_rate - lockstep.answer_rate).abs() < 0.05,
            "{name}: answer rate {} live without a clock, {} in lockstep",
            live.answer_rate,
            lockstep.answer_rate
        );
    }
}
