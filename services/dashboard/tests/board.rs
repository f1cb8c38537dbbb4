//! The dashboard's logic without Zenoh (`Board`, `StateView`): a tick's
//! view is made of every region's snapshot, bad messages are dropped and
//! counted, targets follow empty vehicles, and everything kept is bounded.

use std::sync::Arc;

use amod_bus::Rejections;
use amod_city::{City, Scenario};
use amod_dashboard::series::SERIES_POINTS;
use amod_dashboard::{Board, MAX_NODES, StateView};
use amod_proto::v1::{
    RegionVehicles, RejectionCount, RejectionCounts, RequestEvent, RequestEventKind, RequestEvents,
    SolverStatus, Target, TargetBatch, TargetReason, Tick, TransferPlan, VehicleState,
    VehicleStatus,
};

fn city() -> Arc<City> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");
    let scenario = Scenario::read(std::path::Path::new(path)).expect("builtin scenario");
    Arc::new(City::load(&scenario, None).expect("builtin city"))
}

/// The wire id of the `n`-th node of region `region`.
fn node_in(city: &City, region: u32, n: usize) -> u64 {
    let k = city
        .partition
        .region_of
        .iter()
        .enumerate()
        .filter(|&(_, &r)| r == region)
        .nth(n)
        .map(|(k, _)| k as u32)
        .expect("a node in the region");
    city.network.node(k).osm_id
}

fn vehicle(city: &City, id: u32, region: u32, status: VehicleStatus) -> VehicleState {
    let node = node_in(city, region, id as usize);
    VehicleState {
        id,
        node,
        next_node: node,
        eta_s: 0.0,
        status: status as i32,
        newly_empty: false,
        target_node: node,
    }
}

/// Fleet of 10: vehicles 1..=10, vehicle i in region (i-1) % 5; vehicles
/// 1..=4 idle, 5 relocating, 6..=7 to pickup, 8..=10 occupied.
fn snapshots(city: &City, tick: u64) -> Vec<RegionVehicles> {
    let status = |id: u32| match id {
        1..=4 => VehicleStatus::Idle,
        5 => VehicleStatus::Relocating,
        6..=7 => VehicleStatus::ToPickup,
        _ => VehicleStatus::Occupied,
    };
    (0..5)
        .map(|region| RegionVehicles {
            tick_seq: tick,
            region,
            vehicles: (1..=10u32)
                .filter(|id| (id - 1) % 5 == region)
                .map(|id| vehicle(city, id, region, status(id)))
                .collect(),
            epoch: 1,
            fleet_size: 10,
        })
        .collect()
}

fn board(city: &Arc<City>) -> (Board, Rejections) {
    let rejections = Rejections::default();
    (Board::new(city.clone(), rejections.clone()), rejections)
}

/// Every snapshot of `set`, each on its own region's key.
fn feed(board: &mut Board, set: Vec<RegionVehicles>) {
    for s in set {
        let region = s.region;
        board.on_snapshot(Some(region), s);
    }
}

/// A solved plan of step `step` moving `transfers` (5 × 5).
fn plan(step: u64, transfers: Vec<f64>) -> TransferPlan {
    TransferPlan {
        step,
        regions: 5,
        transfers,
        ratios: vec![0.0; 25],
        status: SolverStatus::Solved as i32,
        objective: 1.0,
        optimum: vec![],
        solve_time_us: 12_300,
        epoch: 1,
    }
}

fn view(board: &Board) -> serde_json::Value {
    serde_json::to_value(StateView::of(board, "test", 1, None, 0)).expect("json")
}

#[test]
fn a_tick_is_shown_once_every_region_snapshot_is_in() {
    let city = city();
    let (mut board, rejections) = board(&city);
    let mut set = snapshots(&city, 3);
    let last = set.pop().expect("five");
    feed(&mut board, set);
    assert_eq!(
        board.fleet().vehicles.len(),
        0,
        "region 4 missing: nothing shown"
    );
    board.on_snapshot(Some(4), last);
    assert_eq!(board.fleet().tick, 3);
    assert_eq!(board.fleet().vehicles.len(), 10);
    let v = view(&board);
    assert_eq!(v["vehicles_tick"], 3);
    assert_eq!(
        v["counts_by_state"],
        serde_json::json!({"idle": 4, "relocating": 1, "to_pickup": 2, "occupied": 3})
    );
    // Empty: 1..=5, one per region.
    assert_eq!(v["empty_per_region"], serde_json::json!([1, 1, 1, 1, 1]));
    assert_eq!(v["vehicles"][0]["state"], "idle");
    assert_eq!(v["vehicles"][9]["state"], "occupied");
    assert_eq!(v["series"]["tick"], serde_json::json!([3]));
    assert_eq!(rejections.total(), 0);
    // An older tick completing later is stale.
    feed(&mut board, snapshots(&city, 2));
    assert_eq!(board.fleet().tick, 3);
}

#[test]
fn bad_snapshots_and_vehicles_are_dropped_and_counted() {
    let city = city();
    let (mut board, rejections) = board(&city);
    let mut set = snapshots(&city, 1);
    // On region 1's key: refused whole.
    board.on_snapshot(Some(1), set[0].clone());
    // A region the city has not.
    let mut far = set[0].clone();
    far.region = 9;
    board.on_snapshot(Some(9), far);
    // An unknown node: refused whole.
    let mut unknown = set[2].clone();
    unknown.vehicles[0].node = 42;
    board.on_snapshot(Some(2), unknown);
    // A vehicle above the fleet's size: dropped alone.
    set[3]
        .vehicles
        .push(vehicle(&city, 11, 3, VehicleStatus::Idle));
    feed(&mut board, set);
    assert_eq!(board.fleet().vehicles.len(), 10);
    let counts = rejections.snapshot();
    assert_eq!(counts.len(), 4, "{counts:?}");
    assert!(counts.keys().any(|r| r.contains("differs from the key")));
    assert!(
        counts
            .keys()
            .any(|r| r.contains("a region the city has not"))
    );
    assert!(counts.keys().any(|r| r.contains("a node the city has not")));
    assert!(counts.keys().any(|r| r.contains("fleet's size")));
}

#[test]
fn a_target_is_shown_while_its_vehicle_is_empty() {
    let city = city();
    let (mut board, rejections) = board(&city);
    feed(&mut board, snapshots(&city, 1));
    let goal = node_in(&city, 0, 40);
    let batch = TargetBatch {
        tick_seq: 1,
        region: 0,
        targets: vec![
            Target {
                vehicle_id: 1,
                node: goal,
                reason: TargetReason::Coverage as i32,
            },
            Target {
                vehicle_id: 6,
                node: goal,
                reason: TargetReason::Coverage as i32,
            },
            Target {
                vehicle_id: 1,
                node: 42,
                reason: TargetReason::Coverage as i32,
            },
        ],
        epoch: 1,
    };
    board.on_targets(Some(0), &batch);
    let v = view(&board);
    assert_eq!(v["vehicles"][0]["target"], goal, "idle vehicle 1");
    assert!(
        v["vehicles"][5]["target"].is_null(),
        "vehicle 6 is to pick up"
    );
    assert_eq!(rejections.total(), 1, "the unknown node");
    // Next tick: still idle, the target stays; then it carries a passenger.
    feed(&mut board, snapshots(&city, 2));
    assert_eq!(view(&board)["vehicles"][0]["target"], goal);
    let mut set = snapshots(&city, 3);
    set[0].vehicles[0].status = VehicleStatus::Occupied as i32;
    feed(&mut board, set);
    assert!(view(&board)["vehicles"][0]["target"].is_null());
}

fn events(tick: u64, matched: usize, cancelled: usize, pickups_issued_ms: &[u64]) -> RequestEvents {
    let event = |kind: RequestEventKind, issue_time_ms| RequestEvent {
        request_id: 1,
        kind: kind as i32,
        origin: 0,
        destination: 0,
        issue_time_ms,
        vehicle_id: 1,
    };
    let mut list = Vec::new();
    list.extend((0..matched).map(|_| event(RequestEventKind::Matched, 0)));
    list.extend((0..cancelled).map(|_| event(RequestEventKind::Cancelled, 0)));
    list.extend(
        pickups_issued_ms
            .iter()
            .map(|&t| event(RequestEventKind::PickedUp, t)),
    );
    RequestEvents {
        tick_seq: tick,
        events: list,
        epoch: 1,
    }
}

#[test]
fn the_answer_rate_and_wait_are_of_the_sliding_hour() {
    let city = city();
    let (mut board, _) = board(&city);
    // Tick 11: its events happened in the step before, 285 s on average.
    board.on_events(&events(11, 3, 1, &[225_000]));
    board.on_events(&events(11, 3, 1, &[225_000])); // again: ignored
    feed(&mut board, snapshots(&city, 11));
    let v = view(&board);
    assert_eq!(v["series"]["answer_rate"], serde_json::json!([0.75]));
    assert_eq!(v["series"]["mean_wait_s"], serde_json::json!([60.0]));
    // An hour (120 ticks) later tick 11 is out of the window.
    board.on_events(&events(131, 1, 1, &[]));
    feed(&mut board, snapshots(&city, 131));
    let v = view(&board);
    assert_eq!(v["series"]["answer_rate"][1], 0.5);
    assert!(v["series"]["mean_wait_s"][1].is_null());
}

#[test]
fn the_plan_is_shown_as_a_matrix_and_older_ones_are_stale() {
    let city = city();
    let (mut board, rejections) = board(&city);
    let mut transfers = vec![0.0; 25];
    transfers[1] = 2.0; // 0 -> 1
    transfers[14] = 3.5; // 2 -> 4
    transfers[6] = 4.0; // 1 stays in 1: not a transfer
    let plan = plan(7, transfers);
    board.on_plan(&plan);
    board.on_plan(&TransferPlan {
        step: 6,
        status: SolverStatus::Failed as i32,
        ..plan.clone()
    });
    board.on_plan(&TransferPlan {
        step: 8,
        regions: 4,
        transfers: vec![0.0; 16],
        ratios: vec![0.0; 16],
        ..plan.clone()
    });
    let v = view(&board);
    assert_eq!(v["last_plan"]["step"], 7);
    assert_eq!(v["last_plan"]["status"], "solved");
    assert_eq!(v["last_plan"]["solve_time_ms"], 12.3);
    assert_eq!(v["last_plan"]["transfers"][0][1], 2.0);
    assert_eq!(v["last_plan"]["transfers"][2][4], 3.5);
    assert_eq!(v["last_plan"]["total"], 5.5);
    assert_eq!(v["transfers_per_step"]["step"], serde_json::json!([7]));
    assert_eq!(rejections.total(), 1, "the plan of 4 regions");
}

#[test]
fn nodes_that_go_are_shown_gone_and_their_number_is_bounded() {
    let city = city();
    let (mut board, rejections) = board(&city);
    board.on_tick(&Tick {
        seq: 41,
        sim_time_ms: 1_200_000,
        lockstep: true,
        epoch: 1,
        ..Tick::default()
    });
    board.on_presence("coverage/2", true);
    board.on_presence("coverage/2", false);
    let v = view(&board);
    assert_eq!(v["nodes_alive"][0]["node"], "coverage/2");
    assert_eq!(v["nodes_alive"][0]["alive"], false);
    assert_eq!(v["nodes_alive"][0]["changed_tick"], 41);
    assert_eq!(v["phase"], "window");
    // A peer declaring tokens without end: gone ones make room, live ones
    // past the bound are refused.
    for i in 0..1000 {
        board.on_presence(&format!("coverage/x{i}"), true);
    }
    assert_eq!(board.presence().len(), MAX_NODES);
    assert!(rejections.total() > 0);
    for i in 0..1000 {
        board.on_node_counts(
            &format!("coverage/y{i}"),
            &RejectionCounts {
                epoch: 1,
                counts: vec![RejectionCount {
                    reason: "x".into(),
                    count: 1,
                }],
            },
        );
    }
    assert_eq!(board.node_counts().len(), MAX_NODES);
}

#[test]
fn a_day_of_ticks_keeps_the_state_bounded() {
    let city = city();
    let (mut board, _) = board(&city);
    // A day of 30-s ticks, with two ticks left incomplete every so often.
    for tick in 1..=2880u64 {
        let mut set = snapshots(&city, tick);
        if tick % 97 == 0 {
            set.pop();
        }
        feed(&mut board, set);
        board.on_events(&events(tick, 1, 0, &[0]));
        if tick % 20 == 1 {
            board.on_plan(&plan(tick / 20 + 1, vec![1.0; 25]));
        }
    }
    assert_eq!(board.series().len(), SERIES_POINTS);
    assert_eq!(board.fleet().tick, 2880);
    assert!(board.transfers().len() <= 144);
    let json = serde_json::to_string(&StateView::of(&board, "test", 1, None, 0)).expect("json");
    assert!(json.len() < 200_000, "{} bytes", json.len());
}
