//! No single forged message has a lasting effect, and every one is in the
//! run's report: a peer on the bus sends, during a lockstep run, a `Tick`
//! of a new epoch, a plan of a new epoch, three snapshots for tick 10^12
//! and a batch for tick 2^64 − 1 (both with the run's own epoch, so that
//! only their numbers are wild). The run is the undisturbed one again, on
//! the same long-running nodes, and the refusals of the remote region
//! nodes reach the report over the bus.

#[allow(dead_code, unused_imports)]
mod support;

use std::time::Duration;

use amod_bus::{Session, Shutdown};
use amod_proto::Keys;
use amod_proto::v1::{RegionVehicles, SolverStatus, TargetBatch, Tick, TransferPlan};
use sim_driver::run::{self as runs, Policy, RunReport, Warmup};
use support::Forged;

/// Listens to the run's clock and, at a few of its ticks, publishes one
/// forged message each, until `stop`.
fn spawn_forger(session: Session, keys: Keys, regions: u32, stop: Shutdown) {
    support::forge_on_every_tick(session, keys, stop, move |keys, tick| {
        let epoch = tick.epoch;
        let r = regions as usize;
        match tick.seq {
            // The next tick, of another run.
            5 => {
                let forged = Tick {
                    seq: 6,
                    epoch: amod_bus::new_epoch(),
                    ..*tick
                };
                vec![Forged::new(keys.clock(), &forged)]
            }
            // A plan of another run that would send everybody from 0 to 1.
            7 => {
                let mut transfers = vec![0.0; r * r];
                transfers[1] = 50.0;
                let mut ratios = vec![0.0; r * r];
                for i in 0..r {
                    ratios[i * r + i] = 1.0;
                }
                let plan = TransferPlan {
                    step: 1,
                    regions,
                    transfers: transfers.clone(),
                    ratios,
                    optimum: vec![0.0; r * r],
                    status: SolverStatus::Solved as i32,
                    epoch: amod_bus::new_epoch(),
                    ..Default::default()
                };
                vec![Forged::new(keys.plan(), &plan)]
            }
            // Snapshots far in the future, of this run.
            9 => {
                let snapshot = RegionVehicles {
                    tick_seq: 1_000_000_000_000,
                    region: 1,
                    vehicles: Vec::new(),
                    epoch,
                    fleet_size: 300,
                };
                (0..3)
                    .map(|_| Forged::new(keys.region_vehicles(1), &snapshot))
                    .collect()
            }
            // A batch for the last tick there can be, of this run.
            11 => {
                let batch = TargetBatch {
                    tick_seq: u64::MAX,
                    region: 2,
                    targets: Vec::new(),
                    epoch,
                };
                vec![Forged::new(keys.region_targets(2), &batch)]
            }
            _ => Vec::new(),
        }
    });
}

/// The report without its timing keys and its refusals.
fn outcome(report: &RunReport) -> serde_json::Value {
    let mut json = support::deterministic(report);
    if let Some(map) = json.as_object_mut() {
        map.retain(|k, _| !k.starts_with("rejected") && k != "rejections");
    }
    json
}

/// The reasons counted for `role` in `report`.
fn reasons(report: &RunReport, role: &str) -> Vec<String> {
    report
        .rejections
        .get(role)
        .map(|r| r.keys().cloned().collect())
        .unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_messages_change_nothing_and_every_one_is_reported() {
    let (scenario_path, city) = support::short_scenario("forged");
    let fleet = format!("forged-{}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let (fleet_session, node_session) = amod_bus::linked_loopback_sessions()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let (stop_nodes, nodes_stop) = Shutdown::new();
    // Remote to the fleet: the run does not join them, so their refusals
    // reach its report only over the bus.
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
    settings.mode = sim_driver::fleet::ClockMode::Lockstep {
        answer_timeout: Duration::from_secs(5),
    };
    let mut reports = Vec::new();
    for forged in [false, true] {
        let (stop_forger, forger_stop) = Shutdown::new();
        if forged {
            let regions = city.partition.count() as u32;
            spawn_forger(node_session.clone(), keys.clone(), regions, forger_stop);
        }
        let (_trigger, shutdown) = Shutdown::new();
        let mut progress = |_: f64, _: f64| {};
        let run = runs::run(
            &fleet_session,
            city.clone(),
            &settings,
            shutdown,
            &mut progress,
        )
        .await;
        stop_forger.trigger();
        match run {
            Ok((report, _)) => reports.push(report),
            Err(e) => panic!("run (forged: {forged}): {e}"),
        }
    }
    stop_nodes.trigger();
    let _ = nodes.join().await;
    let _ = node_session.close().await;
    let _ = fleet_session.close().await;
    let _ = std::fs::remove_file(scenario_path);
    let (clean, attacked) = (&reports[0], &reports[1]);
    // Every node told its counts at the last tick, none of them refused.
    assert!(
        clean.rejections.values().all(|counts| counts.is_empty()),
        "{:?}",
        clean.rejections
    );
    assert_eq!(
        outcome(clean),
        outcome(attacked),
        "the forged messages changed the run"
    );
    // Every region node refused the tick and the plan of the other run.
    for region in 0..city.partition.count() {
        let role = format!("region/{region}");
        let refused = reasons(attacked, &role);
        for part in ["clock", "plan"] {
            assert!(
                refused
                    .iter()
                    .any(|r| r.starts_with(part) && r.contains("another run")),
                "{role} did not report the forged {part}: {:?}",
                attacked.rejections
            );
        }
    }
    assert!(
        reasons(attacked, "region/1")
            .iter()
            .any(|r| r.contains("vehicles") && r.contains("too far ahead")),
        "{:?}",
        attacked.rejections
    );
    assert!(
        reasons(attacked, "fleet")
            .iter()
            .any(|r| r.contains("region/2/targets") && r.contains("not issued")),
        "{:?}",
        attacked.rejections
    );
}
