//! A region node in live mode acts with what it has: when the upper layer's
//! plan for an upper step does not come (a slow or absent DeePC node), the
//! node goes on giving coverage targets at the next ticks instead of waiting
//! for it, and a plan that comes late is put in force at the next tick. And
//! it reports only the upper steps it saw whole.

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Rejections, Shutdown, Subscription, ZenohArgs};
use amod_city::City;
use amod_coverage::NodeStats;
use amod_proto::Keys;
use amod_proto::v1::{
    self, RegionReport, RegionVehicles, RequestEvents, TargetBatch, Tick, TransferPlan,
    VehicleState,
};

mod common;

const REGION: u32 = 0;

use common::city;

fn tick(seq: u64, upper_step: u64) -> Tick {
    common::tick(seq, upper_step, false)
}

/// A plan for `step` sending every empty vehicle of region 0 to region 1.
fn plan(step: u64, regions: usize) -> TransferPlan {
    common::plan(step, regions, 100.0, 1.0)
}

/// A region node of region 0, on a session of its own, once it is up.
struct Node {
    session: amod_bus::Session,
    keys: Keys,
    trigger: amod_bus::ShutdownTrigger,
    handle: tokio::task::JoinHandle<Result<NodeStats, amod_coverage::NodeError>>,
}

impl Node {
    async fn stop(self) -> NodeStats {
        self.trigger.trigger();
        match self.handle.await {
            Ok(Ok(stats)) => stats,
            other => panic!("{other:?}"),
        }
    }
}

async fn start_node(city: &Arc<City>, tag: &str, expect_plan: bool) -> Node {
    let fleet = format!("{tag}-{}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let (trigger, shutdown) = Shutdown::new();
    let config = common::config(fleet, expect_plan);
    let handle = tokio::spawn(amod_coverage::run(
        session.clone(),
        city.clone(),
        config,
        shutdown,
    ));
    // Up once its liveliness token is (declared after its subscriptions).
    let token = keys.alive(amod_proto::keys::Role::Coverage, &REGION.to_string());
    match amod_bus::wait_alive(&session, &token, Duration::from_secs(10)).await {
        Ok(true) => {}
        other => panic!("the region node did not come up: {other:?}"),
    }
    Node {
        session,
        keys,
        trigger,
        handle,
    }
}

async fn next_batch(batches: &mut Subscription<TargetBatch>) -> TargetBatch {
    match tokio::time::timeout(Duration::from_secs(10), batches.recv()).await {
        Ok(Some(b)) => b.message,
        _ => panic!("no target batch within 10 s"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_plan_does_not_stall_the_region_node_in_live_mode() {
    let city = city();
    let node = start_node(&city, "live", true).await;
    let (session, keys) = (node.session.clone(), node.keys.clone());
    let mut batches: Subscription<TargetBatch> = match Subscription::new(
        &session,
        &keys.region_targets(REGION),
        Rejections::default(),
    )
    .await
    {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };

    // Three idle vehicles standing in region 0, at different nodes.
    let members = &city.partition.members()[REGION as usize];
    let vehicles: Vec<VehicleState> = (0..3u32)
        .map(|i| {
            let node = city
                .network
                .node(members[(i as usize) * 97 % members.len()])
                .osm_id;
            VehicleState {
                id: i + 1,
                node,
                next_node: node,
                eta_s: 0.0,
                status: v1::VehicleStatus::Idle as i32,
                newly_empty: false,
                target_node: 0,
            }
        })
        .collect();
    let publish = |seq: u64, upper_step: u64| {
        let session = session.clone();
        let keys = keys.clone();
        let vehicles = vehicles.clone();
        async move {
            let snapshot = RegionVehicles {
                epoch: common::epoch(),
                fleet_size: 100,
                tick_seq: seq,
                region: REGION,
                vehicles,
            };
            let events = RequestEvents {
                epoch: common::epoch(),
                tick_seq: seq,
                events: Vec::new(),
            };
            for result in [
                amod_bus::put(&session, &keys.clock(), &tick(seq, upper_step)).await,
                amod_bus::put(&session, &keys.region_vehicles(REGION), &snapshot).await,
                amod_bus::put(&session, &keys.requests(), &events).await,
            ] {
                if let Err(e) = result {
                    panic!("{e}");
                }
            }
        }
    };
    // Tick 1: an ordinary tick.
    publish(1, 0).await;
    assert_eq!(next_batch(&mut batches).await.tick_seq, 1);
    // Tick 2 ends upper step 1; the plan for step 2 never comes. Once tick
    // 3 is in, the node answers tick 2 without it, then tick 3.
    publish(2, 1).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    publish(3, 0).await;
    let second = next_batch(&mut batches).await;
    let third = next_batch(&mut batches).await;
    assert_eq!((second.tick_seq, third.tick_seq), (2, 3));
    let relocating = |b: &TargetBatch| {
        b.targets
            .iter()
            .filter(|t| t.reason == v1::TargetReason::Relocate as i32)
            .count()
    };
    assert_eq!(relocating(&second) + relocating(&third), 0);
    // The plan for step 2 comes late: it is in force from the next tick,
    // which sends the three vehicles to region 1.
    if let Err(e) = amod_bus::put(&session, &keys.plan(), &plan(2, city.partition.count())).await {
        panic!("{e}");
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    publish(4, 0).await;
    let fourth = next_batch(&mut batches).await;
    assert_eq!(fourth.tick_seq, 4);
    assert_eq!(relocating(&fourth), 3, "{fourth:?}");

    let stats = node.stop().await;
    assert_eq!(stats.ticks, 4);
    assert_eq!(stats.plans_missed, 1);
    assert!(stats.rejected.is_empty(), "{:?}", stats.rejected);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_started_mid_step_reports_only_whole_steps() {
    let city = city();
    let node = start_node(&city, "live-whole", false).await;
    let (session, keys) = (node.session.clone(), node.keys.clone());
    let mut reports: Subscription<RegionReport> =
        match Subscription::new(&session, &keys.region_report(REGION), Rejections::default()).await
        {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
    // One request issued from region 0 at every tick.
    let members = &city.partition.members()[REGION as usize];
    let origin = city.network.node(members[0]).osm_id;
    let destination = city.network.node(members[1]).osm_id;
    // The node comes in at tick 5, in the middle of upper step 1 (ticks
    // 2..=6 here, ending at tick 6); step 2 ends at tick 8.
    for (seq, upper_step) in [(5, 0), (6, 1), (7, 0), (8, 2)] {
        let snapshot = RegionVehicles {
            epoch: common::epoch(),
            fleet_size: 100,
            tick_seq: seq,
            region: REGION,
            vehicles: Vec::new(),
        };
        let events = RequestEvents {
            epoch: common::epoch(),
            tick_seq: seq,
            events: vec![v1::RequestEvent {
                request_id: seq,
                kind: v1::RequestEventKind::Issued as i32,
                origin,
                destination,
                issue_time_ms: seq * 30_000,
                vehicle_id: 0,
            }],
        };
        for result in [
            amod_bus::put(&session, &keys.region_vehicles(REGION), &snapshot).await,
            amod_bus::put(&session, &keys.requests(), &events).await,
            amod_bus::put(&session, &keys.clock(), &tick(seq, upper_step)).await,
        ] {
            if let Err(e) = result {
                panic!("{e}");
            }
        }
    }
    let first = match tokio::time::timeout(Duration::from_secs(10), reports.recv()).await {
        Ok(Some(r)) => r.message,
        other => panic!("no report: {other:?}"),
    };
    // Step 1 was seen in part: no report. Step 2 whole: ticks 7 and 8.
    assert_eq!((first.step, first.requests_from), (2, 2), "{first:?}");
    let stats = node.stop().await;
    assert_eq!(stats.reports_skipped, 1);
    assert_eq!(stats.reports, 1);
}
