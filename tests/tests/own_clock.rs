//! A fleet that publishes no clock (a real fleet; docs/simulator.md): the fleet
//! runs live without a `clock` topic and numbers its snapshots like the
//! nodes' own wall clocks, which act on their own timers; coverage control
//! (and the LP baseline, and the random upper layer of data collection)
//! then serve it as they serve a clocked fleet.

use std::sync::Arc;

use amod_bus::{Rejections, Shutdown, Subscription, ZenohArgs};
use amod_city::{City, Scenario};
use amod_proto::Keys;
use amod_proto::v1::{self, TargetBatch};
use amod_tests::workspace_file;
use sim_driver::experiment::job_settings;
use sim_driver::fleet::ClockMode;
use sim_driver::launch;
use sim_driver::run::{Policy, RunReport, Warmup};

/// The built-in city, no warm-up, a 20-min window (and one upper step after
/// it, the shortest horizon).
fn city() -> Arc<City> {
    let text = std::fs::read_to_string(workspace_file("scenarios/builtin.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let text =
        format!("{text}\n[time]\nwarmup_s = 0.0\nwindow_s = 1200.0\n\n[upper]\nhorizon = 1\n");
    let scenario = Scenario::from_toml(&text, std::path::Path::new("own-clock.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    }
}

/// One run, every node embedded on one session; also returns how many
/// inter-region transfers the region nodes ordered (targets with reason
/// `RELOCATE`, which only a plan in force gives).
async fn run(city: &Arc<City>, policy: Policy, mode: Option<ClockMode>) -> (RunReport, usize) {
    let mut settings = job_settings(policy, 2, city.scenario.fleet.vehicles, "own-clock");
    settings.warmup = Warmup::Idle;
    if let Some(mode) = mode {
        settings.mode = mode;
    }
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let keys = Keys::new(&settings.fleet).unwrap_or_else(|e| panic!("{e}"));
    let mut targets: Subscription<TargetBatch> = match Subscription::new(
        &session,
        &keys.all_region_targets(),
        Rejections::default(),
    )
    .await
    {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let (_trigger, shutdown) = Shutdown::new();
    let report = match launch::run_with_nodes(
        &session,
        &session,
        city,
        &settings,
        None,
        true,
        shutdown,
        &mut |_, _| {},
    )
    .await
    {
        Ok((report, _)) => report,
        Err(e) => panic!("{}: {e}", policy.name()),
    };
    let mut transfers = 0;
    while let Some(batch) = targets.try_recv() {
        transfers += batch
            .message
            .targets
            .iter()
            .filter(|t| t.reason == v1::TargetReason::Relocate as i32)
            .count();
    }
    let _ = session.close().await;
    (report, transfers)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nodes_on_their_own_clocks_serve_a_fleet_without_one() {
    let city = city();
    // 200 simulated seconds per second: a tick every 150 ms of wall time.
    let clockless = ClockMode::Live {
        speed: 200.0,
        publish_clock: false,
    };
    // `random` has an upper layer: its plans only come into force if the
    // fleet and the nodes agree on which ticks end upper steps.
    for policy in [Policy::Lower, Policy::Lp, Policy::Random] {
        let (lockstep, _) = run(&city, policy, None).await;
        let (live, transfers) = run(&city, policy, Some(clockless)).await;
        let name = policy.name();
        assert_eq!(
            live.rejected_messages, 0,
            "{name}: {:?}",
            live.rejected_by_reason
        );
        // The nodes' targets reached the fleet and moved vehicles.
        assert!(live.targets_applied > 0, "{name}: no target applied");
        assert!(live.summary.rebalancing_km > 0.0, "{name}: nobody moved");
        if policy == Policy::Random {
            assert!(transfers > 0, "random: no plan was carried out");
        }
        // The same requests; the control differs from lockstep only by
        // timing (targets a tick late, now and then), so the outcome is close.
        assert_eq!(live.summary.requests, lockstep.summary.requests);
        assert!(
            (live.summary.answer_rate - lockstep.summary.answer_rate).abs() < 0.05,
            "{name}: answer rate {} live without a clock, {} in lockstep",
            live.summary.answer_rate,
            lockstep.summary.answer_rate
        );
    }
}
