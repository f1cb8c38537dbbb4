//! The LP node's logic without Zenoh and without timing (`LpNode`): the
//! exact assignment of a tick, warm-up ticks, stale messages and ticks
//! given up in live mode.

use std::sync::Arc;

use amod_bus::Rejections;
use amod_city::{City, Scenario};
use amod_lp::LpNode;
use amod_proto::v1::{
    RegionVehicles, RequestEvent, RequestEventKind, RequestEvents, TargetBatch, TargetReason, Tick,
    VehicleState, VehicleStatus,
};

fn city() -> Arc<City> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");
    let scenario = Scenario::read(std::path::Path::new(path)).expect("builtin scenario");
    Arc::new(City::load(&scenario, None).expect("builtin city"))
}

fn tick(seq: u64, lockstep: bool, warmup: bool) -> Tick {
    Tick {
        epoch: EPOCH,
        last: false,
        seq,
        sim_time_ms: seq * 30_000,
        lower_due: true,
        upper_due: false,
        upper_step: 0,
        run_seed: 1,
        lockstep,
        warmup,
    }
}

/// Dense node `k` of the city, on the wire.
fn osm(city: &City, k: u32) -> u64 {
    city.network.node(k).osm_id
}

/// Vehicle `id` idle at dense node `at`, in a snapshot of its region.
fn vehicle(city: &City, id: u32, at: u32) -> (u32, VehicleState) {
    let region = city.partition.region_of[at as usize];
    let state = VehicleState {
        id,
        node: osm(city, at),
        next_node: osm(city, at),
        status: VehicleStatus::Idle as i32,
        ..Default::default()
    };
    (region, state)
}

/// Every region's snapshot of tick `seq` holding `vehicles`.
fn snapshots(city: &City, seq: u64, vehicles: &[(u32, VehicleState)]) -> Vec<RegionVehicles> {
    (0..city.partition.count() as u32)
        .map(|region| RegionVehicles {
            epoch: EPOCH,
            fleet_size: 1000,
            tick_seq: seq,
            region,
            vehicles: vehicles
                .iter()
                .filter(|(r, _)| *r == region)
                .map(|(_, v)| *v)
                .collect(),
        })
        .collect()
}

fn issued(city: &City, seq: u64, id: u64, origin: u32) -> RequestEvents {
    RequestEvents {
        epoch: EPOCH,
        tick_seq: seq,
        events: vec![RequestEvent {
            request_id: id,
            kind: RequestEventKind::Issued as i32,
            origin: osm(city, origin),
            destination: osm(city, 0),
            issue_time_ms: seq * 30_000,
            vehicle_id: 0,
        }],
    }
}

fn feed(
    node: &mut LpNode,
    city: &City,
    tick: Tick,
    vehicles: &[(u32, VehicleState)],
    events: RequestEvents,
) -> Vec<TargetBatch> {
    let mut out = Vec::new();
    for s in snapshots(city, tick.seq, vehicles) {
        out.extend(node.on_snapshot(Some(s.region), s));
    }
    out.extend(node.on_events(events));
    out.extend(node.on_tick(tick));
    out
}

#[test]
fn each_request_gets_the_vehicle_of_least_total_travel_time() {
    let city = city();
    let mut node = LpNode::new(city.clone(), Rejections::default());
    // Two vehicles, two requests, each request at one vehicle's node:
    // the exact assignment pairs them by place (total travel time 0).
    let (a, b) = (10, 1500);
    let vehicles = [vehicle(&city, 1, a), vehicle(&city, 2, b)];
    let mut events = issued(&city, 1, 100, b);
    events.events.extend(issued(&city, 1, 101, a).events);
    let out = feed(&mut node, &city, tick(1, true, false), &vehicles, events);
    assert_eq!(out.len(), 1);
    let mut pairs: Vec<(u32, u64, i32)> = out[0]
        .targets
        .iter()
        .map(|t| (t.vehicle_id, t.node, t.reason))
        .collect();
    pairs.sort_unstable();
    let lp = TargetReason::Lp as i32;
    assert_eq!(pairs, [(1, osm(&city, a), lp), (2, osm(&city, b), lp)]);
    assert_eq!(node.stats().assignments, 2);
}

#[test]
fn warm_up_ticks_are_not_answered_but_their_requests_count() {
    let city = city();
    let mut node = LpNode::new(city.clone(), Rejections::default());
    let vehicles = [vehicle(&city, 1, 10)];
    let out = feed(
        &mut node,
        &city,
        tick(1, true, true),
        &vehicles,
        issued(&city, 1, 7, 20),
    );
    assert!(out.is_empty(), "warm-up: silent");
    assert_eq!(node.pending(), 1);
    let none = RequestEvents {
        epoch: EPOCH,
        tick_seq: 2,
        events: Vec::new(),
    };
    let out = feed(&mut node, &city, tick(2, true, false), &vehicles, none);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].targets.len(), 1, "the warm-up's request is served");
    assert_eq!(out[0].targets[0].node, osm(&city, 20));
}

#[test]
fn stale_and_mismatched_messages_are_counted() {
    let city = city();
    let mut node = LpNode::new(city.clone(), Rejections::default());
    let vehicles = [vehicle(&city, 1, 10)];
    let empty = |seq| RequestEvents {
        epoch: EPOCH,
        tick_seq: seq,
        events: Vec::new(),
    };
    feed(&mut node, &city, tick(1, true, false), &vehicles, empty(1));
    assert!(node.on_tick(tick(1, true, false)).is_empty());
    assert!(node.on_events(empty(1)).is_empty());
    assert_eq!(node.stats().stale, 2);
    // A snapshot on another region's key is refused.
    let s = snapshots(&city, 2, &vehicles).remove(0);
    assert!(node.on_snapshot(Some(1), s).is_empty());
    assert_eq!(node.stats().rejected.values().sum::<u64>(), 1);
}

#[test]
fn lockstep_waits_for_a_partial_tick_and_live_gives_it_up_keeping_its_requests() {
    let city = city();
    let vehicles = [vehicle(&city, 1, 10)];
    for live in [false, true] {
        let mut node = LpNode::new(city.clone(), Rejections::default());
        // Tick 1 lacks one region's snapshot; its request events came.
        let mut partial = snapshots(&city, 1, &vehicles);
        partial.pop();
        for s in partial {
            node.on_snapshot(Some(s.region), s);
        }
        node.on_events(issued(&city, 1, 5, 30));
        node.on_tick(tick(1, !live, false));
        let none = RequestEvents {
            epoch: EPOCH,
            tick_seq: 2,
            events: Vec::new(),
        };
        let out = feed(&mut node, &city, tick(2, !live, false), &vehicles, none);
        if live {
            assert_eq!(out.iter().map(|b| b.tick_seq).collect::<Vec<_>>(), [2]);
            assert_eq!(node.stats().skipped, 1);
            assert_eq!(
                out[0].targets[0].node,
                osm(&city, 30),
                "tick 1's request is known"
            );
        } else {
            assert!(out.is_empty(), "lockstep never skips a tick");
            assert_eq!(node.pending(), 0, "nothing read before tick 1 is whole");
        }
    }
}

/// The run epoch of the messages made here.
pub const EPOCH: u64 = 1_800_000_000_000_000;
