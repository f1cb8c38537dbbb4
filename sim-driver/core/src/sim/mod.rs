//! The simulator: fleet movement, request matching, commands and metrics.
//!
//! The [`Simulator`] and its step are here; each job has its own file:
//! the parameters (`params`), the request events (`events`), movement and
//! arrivals (`movement`), matching (`matching`) and commands (`commands`).
//! Every public item is re-exported here, as `amod_sim_core::sim::X`.

mod commands;
mod events;
mod matching;
mod movement;
mod params;

use std::sync::Arc;

use amod_city::City;
use amod_city::demand::Request;
use rand::Rng;

use crate::metrics::{Metrics, StateSample};
use crate::vehicle::{Status, Vehicle};

pub use commands::TargetError;
pub use events::{RequestEvent, RequestEventKind};
pub use params::{DEFAULT_SAMPLE_S, DEFAULT_STEP_S, SimParams};

/// What became of a request, and when.
#[derive(Debug, Clone, Copy, Default)]
struct RequestState {
    matched_s: Option<f64>,
    picked_up_s: Option<f64>,
    cancelled_s: Option<f64>,
}

/// The fleet simulator.
#[derive(Debug, Clone)]
pub struct Simulator {
    city: Arc<City>,
    params: SimParams,
    time_s: f64,
    vehicles: Vec<Vehicle>,
    requests: Vec<Request>,
    states: Vec<RequestState>,
    next_request: usize,
    /// Requests in the pool, in issue order, with the availability version of
    /// their last failed search (`u64::MAX`: never searched).
    pending: Vec<(usize, u64)>,
    /// Bumped whenever a vehicle becomes available or an available vehicle
    /// moves: a search that failed can only succeed after a change.
    availability_version: u64,
    /// The version the buckets were built at.
    buckets_version: u64,
    events: Vec<RequestEvent>,
    metrics: Metrics,
    samples: Vec<StateSample>,
    /// When to keep a copy of the whole fleet (for pictures), and the copy.
    snapshot_at_s: f64,
    snapshot: Option<(f64, Vec<Vehicle>)>,
    next_sample_s: f64,
    /// Per origin node: the nodes from which it is reached within T_w, by time.
    reach: Vec<Vec<(u32, f32)>>,
    /// Available vehicles grouped by the node they are at or heading to (CSR).
    bucket_start: Vec<u32>,
    bucket_vehicles: Vec<u32>,
    bucket_fill: Vec<u32>,
    /// Region where each vehicle's current transfer began.
    transfer_from: Vec<u32>,
}

/// Uniformly random initial nodes of `count` vehicles for `seed`. The first
/// k vehicles are the same for every `count ≥ k`, so a larger fleet is the
/// smaller one plus more vehicles.
pub fn uniform_fleet(city: &City, count: usize, seed: u64) -> Vec<u32> {
    let mut rng = amod_city::rng::stream(seed, "fleet");
    let n = city.network.node_count() as u32;
    (0..count).map(|_| rng.random_range(0..n)).collect()
}

impl Simulator {
    /// A simulator at time 0 with vehicles standing idle at `fleet` and the
    /// requests `requests` (sorted by issue time) still to come.
    pub fn new(city: Arc<City>, params: SimParams, requests: Vec<Request>, fleet: &[u32]) -> Self {
        let n = city.network.node_count();
        let reach = (0..n as u32)
            .map(|origin| {
                let mut list: Vec<(u32, f32)> = (0..n as u32)
                    .filter_map(|v| {
                        let t = city.paths.time_s(v, origin);
                        (t as f64 <= params.max_wait_s).then_some((v, t))
                    })
                    .collect();
                list.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                list
            })
            .collect();
        let regions = city.partition.count();
        Self {
            states: vec![RequestState::default(); requests.len()],
            vehicles: fleet.iter().map(|&node| Vehicle::standing(node)).collect(),
            transfer_from: vec![0; fleet.len()],
            bucket_start: vec![0; n + 1],
            bucket_vehicles: Vec::with_capacity(fleet.len()),
            bucket_fill: vec![0; n + 1],
            availability_version: 0,
            buckets_version: u64::MAX,
            metrics: Metrics::new(regions),
            next_sample_s: 0.0,
            samples: Vec::new(),
            snapshot_at_s: f64::INFINITY,
            snapshot: None,
            events: Vec::new(),
            pending: Vec::new(),
            next_request: 0,
            time_s: 0.0,
            requests,
            reach,
            params,
            city,
        }
    }

    /// Current simulation time, seconds.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The city.
    pub fn city(&self) -> &Arc<City> {
        &self.city
    }

    /// The vehicles, by index.
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The request stream.
    pub fn requests(&self) -> &[Request] {
        &self.requests
    }

    /// Region of a vehicle: that of the node it is at or heading to.
    pub fn region_of_vehicle(&self, vehicle: usize) -> u32 {
        self.city.partition.region_of[self.vehicles[vehicle].next as usize]
    }

    /// The accumulated metrics.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// Keeps a copy of every vehicle at the first sample at or after `time_s`.
    pub fn set_snapshot_time(&mut self, time_s: f64) {
        self.snapshot_at_s = time_s;
        self.snapshot = None;
    }

    /// The copy kept by [`Simulator::set_snapshot_time`]: its time and the vehicles.
    pub fn snapshot(&self) -> Option<&(f64, Vec<Vehicle>)> {
        self.snapshot.as_ref()
    }

    /// The fleet-state samples so far.
    pub fn samples(&self) -> &[StateSample] {
        &self.samples
    }

    /// Takes the request events since the last call.
    pub fn drain_events(&mut self) -> Vec<RequestEvent> {
        std::mem::take(&mut self.events)
    }

    /// Clears every vehicle's newly-empty flag (after a snapshot reported it).
    pub fn clear_newly_empty(&mut self) {
        self.vehicles.iter_mut().for_each(|v| v.newly_empty = false);
    }

    /// Requests waiting in the pool, in issue order.
    pub fn pending(&self) -> impl Iterator<Item = usize> + '_ {
        self.pending.iter().map(|&(r, _)| r)
    }

    /// Advances in steps until the time reaches `t` (or passes it by less
    /// than a step).
    pub fn advance_to(&mut self, t: f64) {
        while self.time_s + 1e-9 < t {
            self.step();
        }
    }

    /// One step: move, issue, match, cancel, sample.
    pub fn step(&mut self) {
        if self.next_sample_s <= self.time_s + 1e-9 {
            self.record_sample();
        }
        let (t0, dt) = (self.time_s, self.params.step_s);
        let (w0, w1) = self.params.window;
        let overlap = ((t0 + dt).min(w1) - t0.max(w0)).max(0.0);
        let weight = overlap / dt;
        for i in 0..self.vehicles.len() {
            self.advance_vehicle(i, t0, dt, weight);
        }
        let now = t0 + dt;
        self.time_s = now;
        while self.next_request < self.requests.len()
            && self.requests[self.next_request].issue_s < now
        {
            let index = self.next_request;
            self.next_request += 1;
            let request = self.requests[index];
            self.pending.push((index, u64::MAX));
            self.events.push(RequestEvent {
                request: index,
                kind: RequestEventKind::Issued,
                vehicle: None,
                time_s: request.issue_s,
            });
            if self.params.in_window(request.issue_s) {
                self.metrics.requests += 1;
                let region = self.region_of_node(request.origin);
                self.metrics.requests_by_region[region] += 1;
            }
        }
        if !self.pending.is_empty() {
            self.match_pending(now);
        }
    }

    /// Region of a node, as an index.
    fn region_of_node(&self, node: u32) -> usize {
        self.city.partition.region_of[node as usize] as usize
    }

    /// Records the fleet-state sample due now, and the snapshot of the
    /// whole fleet when it is due too.
    fn record_sample(&mut self) {
        let mut sample = StateSample {
            time_s: self.next_sample_s,
            empty_by_region: vec![0; self.city.partition.count()],
            idle: 0,
            relocating: 0,
            to_pickup: 0,
            occupied: 0,
        };
        for (i, v) in self.vehicles.iter().enumerate() {
            match v.status {
                Status::Idle => sample.idle += 1,
                Status::Relocating(_) => sample.relocating += 1,
                Status::ToPickup => sample.to_pickup += 1,
                Status::Occupied => sample.occupied += 1,
            }
            if v.status.is_available() {
                sample.empty_by_region[self.region_of_vehicle(i) as usize] += 1;
            }
        }
        self.samples.push(sample);
        if self.snapshot.is_none() && self.next_sample_s >= self.snapshot_at_s - 1e-9 {
            self.snapshot = Some((self.next_sample_s, self.vehicles.clone()));
        }
        self.next_sample_s += self.params.sample_s;
    }

    /// Whether request `r` was matched, and when it was picked up / cancelled.
    pub fn request_outcome(&self, r: usize) -> (Option<f64>, Option<f64>, Option<f64>) {
        let s = self.states[r];
        (s.matched_s, s.picked_up_s, s.cancelled_s)
    }
}
