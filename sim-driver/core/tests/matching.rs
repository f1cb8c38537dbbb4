//! The paper's matching rules on hand-made tiny graphs, and determinism on
//! the built-in city.

use std::sync::Arc;

use amod_city::demand::Request;
use amod_city::{City, Scenario};
use amod_sim_core::sim::uniform_fleet;
use amod_sim_core::{RequestEventKind, SimParams, Simulator, Status, TargetReason};

/// A two-way line of nodes 0 – 1 – … with the given edge travel times,
/// as one region (`amod_city::builtin::line_city`).
fn line_city(edge_times_s: &[f64]) -> Arc<City> {
    match amod_city::builtin::line_city(edge_times_s) {
        Ok(city) => Arc::new(city),
        Err(e) => panic!("{e}"),
    }
}

fn params() -> SimParams {
    SimParams {
        step_s: 1.0,
        pool_s: 60.0,
        max_wait_s: 240.0,
        window: (0.0, 10_000.0),
        sample_s: 60.0,
    }
}

fn request(id: u64, issue_s: f64, origin: u32, destination: u32) -> Request {
    Request {
        id,
        issue_s,
        origin,
        destination,
    }
}

#[test]
fn request_just_inside_t_w_is_answered() {
    // Vehicle at node 0, origin at node 2, 238.9 s away. Issued at 0, first
    // matched at t = 1: 1 + 238.9 ≤ 0 + 240.
    let city = line_city(&[119.45, 119.45, 50.0]);
    let mut sim = Simulator::new(city, params(), vec![request(1, 0.0, 2, 3)], &[0]);
    sim.advance_to(1.0);
    let events = sim.drain_events();
    assert!(
        events
            .iter()
            .any(|e| e.kind == RequestEventKind::Matched && e.vehicle == Some(0))
    );
    sim.advance_to(400.0);
    let (matched, picked_up, cancelled) = sim.request_outcome(0);
    assert_eq!(matched, Some(1.0));
    assert!(cancelled.is_none());
    let pickup = picked_up.unwrap_or(f64::NAN);
    assert!((pickup - 239.9).abs() < 1e-6, "pickup at {pickup}");
    let summary = sim.metrics().summary();
    assert_eq!((summary.answered, summary.cancelled), (1, 0));
    assert!((summary.mean_wait_s - 239.9).abs() < 1e-6);
}

#[test]
fn request_just_outside_t_w_is_cancelled_at_t_m() {
    // 239.1 s away: 1 + 239.1 > 240, and later attempts have less slack.
    let city = line_city(&[119.55, 119.55, 50.0]);
    let mut sim = Simulator::new(city, params(), vec![request(1, 0.0, 2, 3)], &[0]);
    sim.advance_to(400.0);
    let (matched, _, cancelled) = sim.request_outcome(0);
    assert_eq!(matched, None);
    assert_eq!(cancelled, Some(60.0));
    assert_eq!(sim.vehicles()[0].status, Status::Idle);
    assert_eq!(sim.metrics().summary().cancelled_by_region, vec![1]);
}

#[test]
fn pool_expires_at_t_m_but_not_before() {
    // The only vehicle serves request 1 (matched and picked up at node 0 at
    // t = 1, delivered at node 1 at t = 1 + busy_edge_s) while request 2,
    // issued at node 1 at t = 0.5, waits in the pool.
    for (busy_edge_s, answered) in [(30.0, true), (59.0, true), (59.5, false), (60.0, false)] {
        let city = line_city(&[busy_edge_s, 10.0]);
        let requests = vec![request(1, 0.0, 0, 1), request(2, 0.5, 1, 2)];
        let mut sim = Simulator::new(city, params(), requests, &[0]);
        sim.advance_to(300.0);
        let (matched, _, cancelled) = sim.request_outcome(1);
        if answered {
            // Free at 1 + busy_edge_s: matched at the end of that step
            // (at 60 s, 59.5 s in the pool is allowed; at 61 s, 60.5 s is not).
            assert_eq!(
                matched,
                Some((1.0 + busy_edge_s).ceil()),
                "busy {busy_edge_s}"
            );
            assert!(cancelled.is_none());
        } else {
            // Free at 61 s, but the pool let it go at 60 s (its last chance
            // was 60 s; 61 − 0.5 > T_m).
            assert_eq!(matched, None);
            assert_eq!(cancelled, Some(60.0));
        }
    }
}

#[test]
fn relocating_vehicle_takes_a_request_and_drops_its_relocation() {
    let city = line_city(&[10.0, 10.0, 10.0, 10.0, 10.0]);
    let requests = vec![request(1, 14.5, 4, 5)];
    let mut sim = Simulator::new(city, params(), requests, &[0]);
    if let Err(e) = sim.apply_target(0, 2, Some(TargetReason::Coverage)) {
        panic!("{e}");
    }
    sim.advance_to(5.0);
    assert_eq!(
        sim.vehicles()[0].status,
        Status::Relocating(TargetReason::Coverage)
    );
    // At 15 s it is 15 s along its way to node 2 (beyond node 1) and is matched:
    // it continues to node 2 (5 s), then to node 4 (20 s): pickup at 40 s.
    sim.advance_to(15.0);
    assert_eq!(sim.vehicles()[0].status, Status::ToPickup);
    assert_eq!(sim.vehicles()[0].destination, 4);
    sim.advance_to(100.0);
    let (matched, picked_up, _) = sim.request_outcome(0);
    assert_eq!(matched, Some(15.0));
    assert!((picked_up.unwrap_or(f64::NAN) - 40.0).abs() < 1e-9);
    // Delivered at node 5 by 50 s and idle there.
    assert_eq!(sim.vehicles()[0].status, Status::Idle);
    assert_eq!(sim.vehicles()[0].at, 5);
    let m = sim.metrics();
    // 150 m of coverage driving, then 250 m to the pickup, 100 m occupied.
    assert!((m.coverage_m - 150.0).abs() < 1e-6, "{}", m.coverage_m);
    assert!((m.to_pickup_m - 250.0).abs() < 1e-6, "{}", m.to_pickup_m);
    assert!((m.occupied_m - 100.0).abs() < 1e-6, "{}", m.occupied_m);
}

#[test]
fn nearest_vehicle_by_travel_time_wins() {
    // Vehicles at nodes 0 and 4; request at node 3: the one at 4 is 10 s
    // away, the one at 0 is 30 s away.
    let city = line_city(&[10.0, 10.0, 10.0, 10.0]);
    let mut sim = Simulator::new(city, params(), vec![request(1, 0.0, 3, 0)], &[0, 4]);
    sim.advance_to(2.0);
    assert_eq!(sim.vehicles()[1].status, Status::ToPickup);
    assert_eq!(sim.vehicles()[0].status, Status::Idle);
}

#[test]
fn busy_vehicles_refuse_commands() {
    let city = line_city(&[10.0, 10.0]);
    let mut sim = Simulator::new(city, params(), vec![request(1, 0.0, 1, 2)], &[0]);
    sim.advance_to(2.0);
    assert!(
        sim.apply_target(0, 0, Some(TargetReason::Coverage))
            .is_err()
    );
    assert!(
        sim.apply_target(5, 0, Some(TargetReason::Coverage))
            .is_err()
    );
}

#[test]
fn same_seed_gives_identical_runs() {
    let scenario = match Scenario::read(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/builtin.toml"
    ))) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let city = match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let mut p = SimParams::from_scenario(&scenario);
    p.window = (600.0, 3000.0);
    let run = |seed: u64| {
        let fleet = uniform_fleet(&city, 300, seed);
        let mut sim = Simulator::new(city.clone(), p.clone(), city.requests(seed), &fleet);
        sim.advance_to(3600.0);
        (sim.metrics().clone(), sim.samples().to_vec())
    };
    let (a, b, c) = (run(7), run(7), run(8));
    assert_eq!(a, b);
    assert_ne!(a.0, c.0);
    assert!(a.0.requests > 0 && a.0.answered > 0);
}
