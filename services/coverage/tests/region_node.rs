//! The region node's logic without Zenoh and without timing: messages in,
//! messages out (`RegionNode`). Report assembly, plan execution, stale
//! messages, partial steps and lost plans.

use std::sync::Arc;

use amod_bus::Rejections;
use amod_city::City;
use amod_coverage::{Output, RegionNode};
use amod_proto::v1::{
    RegionReport, RegionVehicles, RequestEvent, RequestEventKind, RequestEvents, TargetBatch,
    TargetReason, Tick, TransferPlan, VehicleState, VehicleStatus,
};

mod common;

const REGION: u32 = 0;

use common::{city, tick};

fn node(city: &Arc<City>, expect_plan: bool) -> RegionNode {
    let config = common::config("unit".into(), expect_plan);
    RegionNode::new(city.clone(), config, Rejections::default()).expect("region 0 exists")
}

/// The wire id of the `k`-th node of `region`.
fn osm(city: &City, region: u32, k: usize) -> u64 {
    let members = city.partition.members();
    city.network.node(members[region as usize][k]).osm_id
}

/// Ten idle vehicles (ids 1..=10) on nodes of region 0, and one occupied (11).
fn snapshot(city: &City, seq: u64) -> RegionVehicles {
    let mut vehicles: Vec<VehicleState> = (0..10)
        .map(|k| {
            let node = osm(city, REGION, 7 * k);
            VehicleState {
                id: k as u32 + 1,
                node,
                next_node: node,
                eta_s: 0.0,
                status: VehicleStatus::Idle as i32,
                newly_empty: false,
                target_node: 0,
            }
        })
        .collect();
    let node = osm(city, REGION, 3);
    vehicles.push(VehicleState {
        id: 11,
        node,
        next_node: node,
        status: VehicleStatus::Occupied as i32,
        ..Default::default()
    });
    RegionVehicles {
        epoch: common::epoch(),
        fleet_size: 100,
        tick_seq: seq,
        region: REGION,
        vehicles,
    }
}

/// Request events of tick `seq`: two requests issued in region 0 (one to
/// region 1), one matched.
fn events(city: &City, seq: u64) -> RequestEvents {
    let event = |id: u64, kind: RequestEventKind, to_region: u32| RequestEvent {
        request_id: id,
        kind: kind as i32,
        origin: osm(city, REGION, 1),
        destination: osm(city, to_region, 2),
        issue_time_ms: seq * 30_000,
        vehicle_id: 0,
    };
    RequestEvents {
        epoch: common::epoch(),
        tick_seq: seq,
        events: vec![
            event(10 * seq, RequestEventKind::Issued, 0),
            event(10 * seq + 1, RequestEventKind::Issued, 1),
            event(10 * seq, RequestEventKind::Matched, 0),
        ],
    }
}

/// A solved plan for `step` sending `count` vehicles from region 0 to 1.
fn plan(step: u64, regions: usize, count: f64) -> TransferPlan {
    common::plan(step, regions, count, 0.0)
}

/// Feeds tick `seq` whole (tick last) and returns the outputs.
fn feed(node: &mut RegionNode, city: &City, tick: Tick) -> Vec<Output> {
    let seq = tick.seq;
    let mut out = node.on_snapshot(snapshot(city, seq));
    out.extend(node.on_events(events(city, seq)));
    out.extend(node.on_tick(tick));
    out
}

/// No plan, no transfer: nobody is sent to another region.
fn assert_no_transfers(out: &[Output]) {
    assert!(
        batches(out)
            .iter()
            .flat_map(|b| &b.targets)
            .all(|t| t.reason != TargetReason::Relocate as i32),
        "no plan, no transfer"
    );
}

fn reports(out: &[Output]) -> Vec<&RegionReport> {
    out.iter()
        .filter_map(|o| match o {
            Output::Report(r) => Some(r),
            Output::Targets(_) => None,
        })
        .collect()
}

fn batches(out: &[Output]) -> Vec<&TargetBatch> {
    out.iter()
        .filter_map(|o| match o {
            Output::Targets(b) => Some(b),
            Output::Report(_) => None,
        })
        .collect()
}

#[test]
fn a_step_report_counts_every_tick_of_the_step_whatever_the_order() {
    let city = city();
    let mut node = node(&city, false);
    // Tick 1: tick first, then events, then the snapshot.
    assert!(node.on_tick(tick(1, 0, true)).is_empty());
    assert!(node.on_events(events(&city, 1)).is_empty());
    let out = node.on_snapshot(snapshot(&city, 1));
    assert_eq!(batches(&out).len(), 1, "tick 1 answered once whole");
    assert!(reports(&out).is_empty(), "no report before the upper tick");
    // Tick 2 ends step 1.
    let out = feed(&mut node, &city, tick(2, 1, true));
    let report = reports(&out);
    assert_eq!(report.len(), 1);
    assert_eq!(
        *report[0],
        RegionReport {
            epoch: common::epoch(),
            step: 1,
            region: REGION,
            empty_vehicles: 10,
            requests_from: 4,
            requests_to: 2,
            answered: 2,
        }
    );
    // The report comes before the tick's targets.
    assert!(matches!(out[0], Output::Report(_)));
    assert_eq!(batches(&out)[0].tick_seq, 2);
}

#[test]
fn an_upper_tick_waits_for_its_plan_and_carries_it_out() {
    let city = city();
    let regions = city.partition.count();
    let mut node = node(&city, true);
    assert_eq!(batches(&feed(&mut node, &city, tick(1, 0, true))).len(), 1);
    let out = feed(&mut node, &city, tick(2, 1, true));
    assert_eq!(reports(&out).len(), 1, "the report goes out at once");
    assert!(batches(&out).is_empty(), "lockstep waits for the plan");
    let out = node.on_plan(plan(2, regions, 3.0));
    let batch = batches(&out);
    assert_eq!(batch.len(), 1);
    let relocations: Vec<_> = batch[0]
        .targets
        .iter()
        .filter(|t| t.reason == TargetReason::Relocate as i32)
        .collect();
    assert_eq!(relocations.len(), 3, "floor(u^01) = 3 vehicles leave");
    for t in &relocations {
        let node = city.network.index_of(t.node).expect("a node of the city");
        assert_eq!(
            city.partition.region_of[node as usize], 1,
            "heads for region 1"
        );
        assert!(
            (1..=10).contains(&t.vehicle_id),
            "only empty vehicles leave"
        );
    }
    // Nobody else is told to leave; the others get coverage targets.
    assert!(
        batch[0]
            .targets
            .iter()
            .all(|t| t.vehicle_id != 11 && t.reason != TargetReason::Lp as i32)
    );
}

#[test]
fn stale_messages_are_counted_and_change_nothing() {
    let city = city();
    let regions = city.partition.count();
    let mut node = node(&city, true);
    feed(&mut node, &city, tick(1, 0, true));
    feed(&mut node, &city, tick(2, 1, true));
    node.on_plan(plan(2, regions, 1.0));
    let before = node.stats().stale;
    // A snapshot, events and a tick of tick 1 again, and a second plan for step 2.
    assert!(node.on_snapshot(snapshot(&city, 1)).is_empty());
    assert!(node.on_events(events(&city, 1)).is_empty());
    assert!(node.on_tick(tick(1, 0, true)).is_empty());
    assert!(node.on_plan(plan(2, regions, 5.0)).is_empty());
    assert_eq!(node.stats().stale, before + 4);
    // A plan for another number of regions is refused.
    assert!(node.on_plan(plan(3, regions + 1, 1.0)).is_empty());
    assert_eq!(node.stats().rejected.values().sum::<u64>(), 1);
}

#[test]
fn a_partial_step_is_not_reported() {
    let city = city();
    // A node that starts in the middle of a step (its first tick is 5).
    let mut node = node(&city, false);
    let out = feed(&mut node, &city, tick(5, 1, true));
    assert!(reports(&out).is_empty(), "step 1 was not seen whole");
    assert_eq!(node.stats().reports_skipped, 1);
    feed(&mut node, &city, tick(6, 0, true));
    let out = feed(&mut node, &city, tick(7, 2, true));
    assert_eq!(reports(&out).len(), 1, "step 2 was seen whole");
    assert_eq!(reports(&out)[0].requests_from, 4);

    // Live mode: a tick whose snapshot is lost is given up once a later
    // tick is whole, and its step's report is not published.
    let mut node = self::node(&city, false);
    feed(&mut node, &city, tick(1, 0, false));
    node.on_tick(tick(2, 0, false));
    node.on_events(events(&city, 2));
    let out = feed(&mut node, &city, tick(3, 0, false));
    assert_eq!(
        batches(&out).iter().map(|b| b.tick_seq).collect::<Vec<_>>(),
        [3]
    );
    assert_eq!(node.stats().skipped, 1);
    let out = feed(&mut node, &city, tick(4, 1, false));
    assert!(reports(&out).is_empty(), "step 1 lost a tick's counts");
    let out = feed(&mut node, &city, tick(5, 0, false));
    assert_eq!(batches(&out).len(), 1, "the node goes on");
}

#[test]
fn in_live_mode_a_lost_plan_is_given_up_and_a_late_one_takes_force() {
    let city = city();
    let regions = city.partition.count();
    let mut node = node(&city, true);
    feed(&mut node, &city, tick(1, 0, false));
    let out = feed(&mut node, &city, tick(2, 1, false));
    assert!(
        batches(&out).is_empty(),
        "waits for the plan while nothing later is in"
    );
    // Tick 3 is in: tick 2 is answered without the plan.
    let out = feed(&mut node, &city, tick(3, 0, false));
    let seqs: Vec<u64> = batches(&out).iter().map(|b| b.tick_seq).collect();
    assert_eq!(seqs, [2, 3]);
    assert_eq!(node.stats().plans_missed, 1);
    assert_no_transfers(&out);
    // The plan comes late: in force from the next tick.
    assert!(node.on_plan(plan(2, regions, 2.0)).is_empty());
    let out = feed(&mut node, &city, tick(4, 0, false));
    let relocations = batches(&out)[0]
        .targets
        .iter()
        .filter(|t| t.reason == TargetReason::Relocate as i32)
        .count();
    assert_eq!(relocations, 2);
}

#[test]
fn in_lockstep_a_tick_after_a_missing_plan_releases_the_region() {
    let city = city();
    let mut node = node(&city, true);
    feed(&mut node, &city, tick(1, 0, true));
    let out = feed(&mut node, &city, tick(2, 1, true));
    assert!(batches(&out).is_empty(), "lockstep waits for the plan");
    // The planner is silent; the fleet gave up on tick 2 and sent tick 3:
    // both are answered, without transfers, and the node is not stuck.
    let out = feed(&mut node, &city, tick(3, 0, true));
    let seqs: Vec<u64> = batches(&out).iter().map(|b| b.tick_seq).collect();
    assert_eq!(seqs, [2, 3]);
    assert_eq!(node.stats().plans_missed, 1);
    assert_no_transfers(&out);
    let out = feed(&mut node, &city, tick(4, 0, true));
    assert_eq!(batches(&out).len(), 1);
}

#[test]
fn in_live_mode_a_lost_tick_message_spoils_its_step_report() {
    let city = city();
    let mut node = node(&city, false);
    feed(&mut node, &city, tick(1, 0, false));
    // Tick 2's own message is lost; its snapshot and events came.
    node.on_snapshot(snapshot(&city, 2));
    node.on_events(events(&city, 2));
    let out = feed(&mut node, &city, tick(3, 1, false));
    assert!(
        reports(&out).is_empty(),
        "step 1 lacks tick 2's counts: no report"
    );
    assert_eq!(node.stats().skipped, 1);
    assert_eq!(node.stats().reports_skipped, 1);
    // The next step is whole again.
    feed(&mut node, &city, tick(4, 0, false));
    let out = feed(&mut node, &city, tick(5, 2, false));
    assert_eq!(reports(&out).len(), 1);
    assert_eq!(reports(&out)[0].requests_from, 4);

    // The lost message is an upper tick's: the step it ended is not
    // reported, and its counts do not leak into the next report.
    let mut node = self::node(&city, false);
    feed(&mut node, &city, tick(1, 0, false));
    node.on_snapshot(snapshot(&city, 2));
    node.on_events(events(&city, 2));
    let out = feed(&mut node, &city, tick(3, 0, false));
    assert!(reports(&out).is_empty());
    let out = feed(&mut node, &city, tick(4, 2, false));
    assert!(
        reports(&out).is_empty(),
        "step 2 would carry step 1's counts: no report"
    );
    feed(&mut node, &city, tick(5, 0, false));
    let out = feed(&mut node, &city, tick(6, 3, false));
    assert_eq!(
        reports(&out)[0].requests_from,
        4,
        "step 3: two ticks, two each"
    );
}

#[test]
fn misfiled_vehicles_are_refused_counted_and_never_reported() {
    let city = city();
    let rejections = Rejections::default();
    let config = common::config("unit".into(), false);
    let mut node = RegionNode::new(city.clone(), config, rejections.clone()).expect("region 0");
    assert_eq!(batches(&feed(&mut node, &city, tick(1, 0, true))).len(), 1);
    let mut misfiled = snapshot(&city, 2);
    let idle = |id: u32, node: u64, next_node: u64| VehicleState {
        id,
        node,
        next_node,
        eta_s: 5.0,
        status: VehicleStatus::Idle as i32,
        newly_empty: false,
        target_node: 0,
    };
    // Heads for region 1: it belongs in region 1's snapshot.
    misfiled
        .vehicles
        .push(idle(12, osm(&city, REGION, 4), osm(&city, 1, 0)));
    // Not one of the fleet's ids (1..=100).
    let here = osm(&city, REGION, 5);
    misfiled.vehicles.push(idle(100_000, here, here));
    // Vehicle 5 a second time: neither copy can be trusted.
    let again = misfiled.vehicles[4];
    assert_eq!(again.id, 5);
    misfiled.vehicles.push(again);
    let mut out = node.on_snapshot(misfiled);
    out.extend(node.on_events(events(&city, 2)));
    out.extend(node.on_tick(tick(2, 1, true)));
    let report = reports(&out);
    assert_eq!(report.len(), 1);
    assert_eq!(
        report[0].empty_vehicles, 9,
        "the ten idle vehicles but vehicle 5; none of the misfiled"
    );
    let batch = batches(&out);
    assert_eq!(batch.len(), 1);
    assert!(
        batch[0]
            .targets
            .iter()
            .all(|t| ![5, 12, 100_000].contains(&t.vehicle_id)),
        "{:?}",
        batch[0].targets
    );
    let counts = rejections.snapshot();
    let count = |reason: &str| counts.get(&format!("region/0/vehicles: {reason}")).copied();
    assert_eq!(
        count(amod_city::snapshot_checks::VEHICLE_ELSEWHERE),
        Some(1),
        "{counts:?}"
    );
    assert_eq!(
        count(amod_city::snapshot_checks::VEHICLE_ID_UNKNOWN),
        Some(1),
        "{counts:?}"
    );
    assert_eq!(
        count(amod_city::snapshot_checks::VEHICLE_ID_TWICE),
        Some(2),
        "{counts:?}"
    );
}
