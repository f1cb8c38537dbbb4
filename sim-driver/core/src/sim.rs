//! The simulator: fleet movement, request matching, commands and metrics.

use std::sync::Arc;

use amod_city::demand::Request;
use amod_city::{City, Scenario};
use rand::Rng;

use crate::metrics::{Metrics, Sample};
use crate::vehicle::{NO_NODE, Status, TargetReason, Vehicle};

/// Parameters of the simulation itself.
#[derive(Debug, Clone, PartialEq)]
pub struct SimParams {
    /// Physics and matching step, seconds.
    pub step_s: f64,
    /// T_m: longest stay of a request in the matching pool, seconds.
    pub pool_s: f64,
    /// T_w: a vehicle must reach the origin within this of the issue time, seconds.
    pub max_wait_s: f64,
    /// The evaluation window `[start, end)`, seconds since the start of the run.
    pub window: (f64, f64),
    /// Interval of the fleet-state samples, seconds.
    pub sample_s: f64,
}

/// Default physics and matching step, seconds.
pub const DEFAULT_STEP_S: f64 = 1.0;
/// Default sampling interval of the time series, seconds.
pub const DEFAULT_SAMPLE_S: f64 = 60.0;

impl SimParams {
    /// The parameters a scenario implies, with the default step.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self {
            step_s: DEFAULT_STEP_S,
            pool_s: scenario.matching.pool_s,
            max_wait_s: scenario.matching.max_wait_s,
            window: scenario.window(),
            sample_s: DEFAULT_SAMPLE_S,
        }
    }

    /// The earliest end of a run that settles every request of the window:
    /// the last one may be matched `T_m` after the window and picked up
    /// `T_w` after its issue.
    pub fn settled_s(&self) -> f64 {
        self.window.1 + self.pool_s.max(self.max_wait_s) + self.step_s
    }

    fn in_window(&self, t: f64) -> bool {
        t >= self.window.0 && t < self.window.1
    }
}

/// What happened to a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestEventKind {
    /// Entered the matching pool.
    Issued,
    /// Matched to a vehicle.
    Matched,
    /// Picked up by its vehicle.
    PickedUp,
    /// Left the pool unmatched.
    Cancelled,
}

/// An event of a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestEvent {
    /// Index of the request in the stream.
    pub request: usize,
    /// What happened.
    pub kind: RequestEventKind,
    /// The vehicle (matched, picked up).
    pub vehicle: Option<usize>,
    /// When, seconds.
    pub time_s: f64,
}

/// Why a command was not applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TargetError {
    /// No such vehicle.
    #[error("vehicle index {0} does not exist")]
    UnknownVehicle(usize),
    /// No such node.
    #[error("node index {0} does not exist")]
    UnknownNode(u32),
    /// The vehicle is serving a passenger (it was matched after the snapshot
    /// the command was computed from).
    #[error("vehicle index {vehicle} is busy ({status:?})")]
    Busy {
        /// The vehicle.
        vehicle: usize,
        /// Its status.
        status: Status,
    },
}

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
    samples: Vec<Sample>,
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
    pub fn samples(&self) -> &[Sample] {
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

    fn region_of_node(&self, node: u32) -> usize {
        self.city.partition.region_of[node as usize] as usize
    }

    fn record_sample(&mut self) {
        let mut sample = Sample {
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

    /// Moves vehicle `i` for `dt` seconds from `t0`, handling arrivals at
    /// their exact instants; `weight` is the share of the step inside the window.
    fn advance_vehicle(&mut self, i: usize, t0: f64, dt: f64, weight: f64) {
        let mut budget = dt;
        let mut clock = t0;
        loop {
            let v = &self.vehicles[i];
            if v.is_standing() {
                if v.destination != NO_NODE && v.at == v.destination {
                    self.arrive(i, clock);
                    continue;
                }
                if v.destination == NO_NODE || budget <= 0.0 {
                    break;
                }
                let hop = self.city.paths.next_hop(v.at, v.destination);
                let Some(edge) = self.city.network.edge(v.at, hop) else {
                    // Unreachable on a strongly connected network: stop safely.
                    self.vehicles[i].destination = NO_NODE;
                    break;
                };
                let (time, length) = (edge.time_s, edge.length_m);
                let v = &mut self.vehicles[i];
                v.next = hop;
                v.edge_time_s = time;
                v.edge_length_m = length;
                v.progress_s = 0.0;
            }
            if budget <= 0.0 {
                break;
            }
            let v = &mut self.vehicles[i];
            let remaining = v.remaining_s();
            let drive = remaining.min(budget);
            let metres = v.edge_length_m * drive / v.edge_time_s;
            let status = v.status;
            budget -= drive;
            clock += drive;
            if drive >= remaining {
                v.at = v.next;
                v.progress_s = 0.0;
                v.edge_time_s = 0.0;
                v.edge_length_m = 0.0;
            } else {
                v.progress_s += drive;
            }
            if weight > 0.0 {
                self.metrics.spend(status, drive * weight, metres * weight);
            }
            if status.is_available() && drive > 0.0 {
                self.availability_version += 1;
            }
        }
        if budget > 0.0 && weight > 0.0 {
            self.metrics
                .spend(self.vehicles[i].status, budget * weight, 0.0);
        }
    }

    /// Vehicle `i` stands at its destination at `clock`.
    fn arrive(&mut self, i: usize, clock: f64) {
        let status = self.vehicles[i].status;
        match status {
            Status::Relocating(reason) => {
                if reason == TargetReason::Transfer && self.params.in_window(clock) {
                    let to = self.region_of_node(self.vehicles[i].at);
                    self.metrics.relocations[self.transfer_from[i] as usize][to] += 1;
                }
                let v = &mut self.vehicles[i];
                v.status = Status::Idle;
                v.destination = NO_NODE;
            }
            Status::ToPickup => {
                let Some(r) = self.vehicles[i].request else {
                    self.vehicles[i].status = Status::Idle;
                    self.vehicles[i].destination = NO_NODE;
                    return;
                };
                let request = self.requests[r];
                self.states[r].picked_up_s = Some(clock);
                self.events.push(RequestEvent {
                    request: r,
                    kind: RequestEventKind::PickedUp,
                    vehicle: Some(i),
                    time_s: clock,
                });
                if self.params.in_window(request.issue_s) {
                    self.metrics.picked_up += 1;
                    self.metrics.wait_sum_s += clock - request.issue_s;
                }
                let v = &mut self.vehicles[i];
                v.status = Status::Occupied;
                v.destination = request.destination;
            }
            Status::Occupied => {
                let v = &mut self.vehicles[i];
                v.status = Status::Idle;
                v.destination = NO_NODE;
                v.request = None;
                v.newly_empty = true;
                self.availability_version += 1;
            }
            Status::Idle => self.vehicles[i].destination = NO_NODE,
        }
    }

    /// Groups the available vehicles by the node they are at or heading to.
    fn rebuild_buckets(&mut self) {
        if self.buckets_version == self.availability_version {
            // Only assignments since: their vehicles are skipped by status.
            return;
        }
        self.buckets_version = self.availability_version;
        let n = self.city.network.node_count();
        self.bucket_start.iter_mut().for_each(|c| *c = 0);
        for v in &self.vehicles {
            if v.status.is_available() {
                self.bucket_start[v.next as usize + 1] += 1;
            }
        }
        for k in 0..n {
            self.bucket_start[k + 1] += self.bucket_start[k];
        }
        self.bucket_fill.copy_from_slice(&self.bucket_start);
        let fill = &mut self.bucket_fill;
        self.bucket_vehicles.clear();
        self.bucket_vehicles
            .resize(self.bucket_start[n] as usize, 0);
        for (i, v) in self.vehicles.iter().enumerate() {
            if v.status.is_available() {
                let slot = &mut fill[v.next as usize];
                self.bucket_vehicles[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }

    /// The available vehicle reaching `origin` fastest within `budget_s`
    /// (ties: lowest index), with its arrival time from now.
    fn nearest_available(&self, origin: u32, budget_s: f64) -> Option<(usize, f64)> {
        let mut best: Option<(f64, usize)> = None;
        for &(node, time) in &self.reach[origin as usize] {
            let time = time as f64;
            if time > budget_s || best.is_some_and(|(eta, _)| time > eta) {
                break;
            }
            let bucket = self.bucket_start[node as usize] as usize
                ..self.bucket_start[node as usize + 1] as usize;
            for &vi in &self.bucket_vehicles[bucket] {
                let v = &self.vehicles[vi as usize];
                if !v.status.is_available() {
                    continue;
                }
                let eta = v.remaining_s() + time;
                let better = best.is_none_or(|(b, bi)| eta < b || (eta == b && (vi as usize) < bi));
                if eta <= budget_s && better {
                    best = Some((eta, vi as usize));
                }
            }
        }
        best.map(|(eta, vi)| (vi, eta))
    }

    fn match_pending(&mut self, now: f64) {
        self.rebuild_buckets();
        let pending = std::mem::take(&mut self.pending);
        let mut still = Vec::with_capacity(pending.len());
        for (r, tried) in pending {
            let request = self.requests[r];
            let budget = request.issue_s + self.params.max_wait_s - now;
            // Unchanged vehicles and a smaller budget: the last failure stands.
            let found = (budget >= 0.0 && tried != self.availability_version)
                .then(|| self.nearest_available(request.origin, budget))
                .flatten();
            if let Some((vi, _)) = found {
                self.assign(vi, r, now);
            } else if now + self.params.step_s > request.issue_s + self.params.pool_s + 1e-9 {
                self.cancel(r, now);
            } else {
                still.push((r, self.availability_version));
            }
        }
        self.pending = still;
    }

    fn assign(&mut self, vi: usize, r: usize, now: f64) {
        let request = self.requests[r];
        let v = &mut self.vehicles[vi];
        v.status = Status::ToPickup;
        v.request = Some(r);
        v.destination = request.origin;
        self.states[r].matched_s = Some(now);
        self.events.push(RequestEvent {
            request: r,
            kind: RequestEventKind::Matched,
            vehicle: Some(vi),
            time_s: now,
        });
        if self.params.in_window(request.issue_s) {
            self.metrics.answered += 1;
        }
    }

    fn cancel(&mut self, r: usize, now: f64) {
        let request = self.requests[r];
        self.states[r].cancelled_s = Some(now);
        self.events.push(RequestEvent {
            request: r,
            kind: RequestEventKind::Cancelled,
            vehicle: None,
            time_s: now,
        });
        if self.params.in_window(request.issue_s) {
            self.metrics.cancelled += 1;
            let region = self.region_of_node(request.origin);
            self.metrics.cancelled_by_region[region] += 1;
        }
    }

    /// Commands vehicle `vehicle` to drive to `node` for `reason`, or, with
    /// `None`, to stop (at the end of the edge it is on). Only empty vehicles
    /// take commands; one already at `node` simply becomes idle there.
    pub fn apply_target(
        &mut self,
        vehicle: usize,
        node: u32,
        reason: Option<TargetReason>,
    ) -> Result<(), TargetError> {
        if vehicle >= self.vehicles.len() {
            return Err(TargetError::UnknownVehicle(vehicle));
        }
        if node as usize >= self.city.network.node_count() {
            return Err(TargetError::UnknownNode(node));
        }
        let region = self.region_of_vehicle(vehicle);
        let v = &mut self.vehicles[vehicle];
        if !v.status.is_available() {
            return Err(TargetError::Busy {
                vehicle,
                status: v.status,
            });
        }
        match reason {
            None => {
                v.status = Status::Idle;
                v.destination = if v.is_standing() { NO_NODE } else { v.next };
            }
            Some(_) if v.is_standing() && v.at == node => {
                v.status = Status::Idle;
                v.destination = NO_NODE;
            }
            Some(reason) => {
                if reason == TargetReason::Transfer
                    && v.status != Status::Relocating(TargetReason::Transfer)
                {
                    self.transfer_from[vehicle] = region;
                }
                v.status = Status::Relocating(reason);
                v.destination = node;
            }
        }
        Ok(())
    }

    /// Whether request `r` was matched, and when it was picked up / cancelled.
    pub fn request_outcome(&self, r: usize) -> (Option<f64>, Option<f64>, Option<f64>) {
        let s = self.states[r];
        (s.matched_s, s.picked_up_s, s.cancelled_s)
    }
}
