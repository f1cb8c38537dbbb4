//! The dashboard's state: a machine fed with the bus's messages, already
//! decoded and structurally validated, with no I/O. It checks what needs
//! the city (a region index, a node id), drops and counts what it cannot
//! take, and keeps only bounded state: the newest complete view of the
//! fleet, bounded series ([`crate::series`]), the last plan, at most
//! [`MAX_NODES`] nodes.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;

use amod_bus::Rejections;
use amod_city::City;
use amod_proto::ticks::Timeline;
use amod_proto::v1::{
    self, RegionReport, RegionVehicles, RejectionCounts, RequestEventKind, RequestEvents,
    TargetBatch, Tick, TransferPlan, VehicleStatus,
};

use crate::series::{RequestWindow, Ring, SERIES_POINTS, STEP_POINTS, TickPoint};

/// Nodes (liveliness tokens, refusal reports) kept at most: a deployment
/// has one per region, the planner, the LP node, the fleet, stand-ins and
/// dashboards; a peer declaring tokens without end cannot grow the list.
pub const MAX_NODES: usize = 64;

/// Ticks whose snapshots are assembled at once: a tick's set is complete
/// when every region's snapshot is in; older incomplete sets are dropped
/// when a newer set completes, and past this many the oldest goes.
const PENDING_TICKS: usize = 4;

/// The reason counted for a snapshot, batch or report naming a region the
/// city has not.
pub const NO_SUCH_REGION: &str = "a region the city has not";
/// The reason counted for a snapshot whose key names another region than
/// its body.
pub const REGION_MISMATCH: &str = "region in the body differs from the key";
/// The reason counted for a snapshot with a vehicle on a node the city has not.
pub const UNKNOWN_NODE: &str = "a node the city has not";
/// The reason counted for a plan of another number of regions.
pub const PLAN_REGIONS: &str = "a plan for another number of regions than the city's";
/// The reason counted for a node past [`MAX_NODES`].
pub const TOO_MANY_NODES: &str = "too many nodes";

/// A vehicle as the dashboard shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleView {
    /// Its id.
    pub id: u32,
    /// The (wire) node it stands on.
    pub node: u64,
    /// Its state.
    pub state: VehicleStatus,
    /// The target a node gave it last, while it is empty.
    pub target: Option<u64>,
    /// The region of its snapshot.
    pub region: u32,
}

/// The fleet as of one tick whose every region's snapshot came.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetView {
    /// The tick of the snapshots.
    pub tick: u64,
    /// Every vehicle, by id.
    pub vehicles: Vec<VehicleView>,
}

/// The last plan heard.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanView {
    /// The upper step it is for.
    pub step: u64,
    /// The solver's status.
    pub status: v1::SolverStatus,
    /// The solve time, milliseconds.
    pub solve_time_ms: f64,
    /// Vehicles to move from region i to region j (row i; the diagonal is
    /// what stays).
    pub transfers: Vec<Vec<f64>>,
    /// Their sum between regions (off the diagonal).
    pub total: f64,
}

/// What the fleet's clock said last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockView {
    /// The tick.
    pub seq: u64,
    /// Its simulated time, seconds.
    pub sim_time_s: f64,
    /// The upper step in progress (from 1: tick 1 opens step 1, and every
    /// `T_u / T_l` ticks the next; Tick.upper_step is the step that ends).
    pub upper_step: u64,
    /// Whether the run's warm-up is on.
    pub warmup: bool,
    /// Whether the fleet waits for the nodes' answers.
    pub lockstep: bool,
}

/// A node heard of (its liveliness token).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodePresence {
    /// Whether its token is alive.
    pub alive: bool,
    /// The newest tick known when it came or went (none before any tick).
    pub changed_tick: Option<u64>,
}

/// The dashboard's state: see the module's documentation.
#[derive(Debug)]
pub struct Board {
    city: Arc<City>,
    rejections: Rejections,
    clock: Option<ClockView>,
    pending: BTreeMap<u64, Vec<Option<RegionVehicles>>>,
    fleet: FleetView,
    /// The last target of each vehicle of the fleet view.
    targets: HashMap<u32, u64>,
    requests: RequestWindow,
    plan: Option<PlanView>,
    transfers: Ring<(u64, f64)>,
    series: Ring<TickPoint>,
    reports: BTreeMap<u32, RegionReport>,
    node_counts: BTreeMap<String, BTreeMap<String, u64>>,
    presence: BTreeMap<String, NodePresence>,
    /// Bumped by every change; the loop publishes when it moved.
    version: u64,
}

impl Board {
    /// A board for `city`, counting its refusals in `rejections`.
    pub fn new(city: Arc<City>, rejections: Rejections) -> Self {
        let window_ticks = (3600.0 / city.scenario.lower.step_s).round().max(1.0) as u64;
        Self {
            city,
            rejections,
            clock: None,
            pending: BTreeMap::new(),
            fleet: FleetView::default(),
            targets: HashMap::new(),
            requests: RequestWindow::new(window_ticks),
            plan: None,
            transfers: Ring::new(STEP_POINTS),
            series: Ring::new(SERIES_POINTS),
            reports: BTreeMap::new(),
            node_counts: BTreeMap::new(),
            presence: BTreeMap::new(),
            version: 0,
        }
    }

    /// A new run starts: forgets the last one (who is alive, and the
    /// dashboard's own refusals, stay).
    pub fn start_run(&mut self) {
        let (presence, version) = (std::mem::take(&mut self.presence), self.version);
        *self = Self::new(self.city.clone(), self.rejections.clone());
        self.presence = presence;
        // Onwards, never back: the loop publishes when it differs.
        self.version = version + 1;
    }

    /// Counts a refusal of the loop's (another run, …).
    pub fn reject(&mut self, reason: impl Into<String>) {
        self.rejections.count(reason);
        self.version += 1;
    }

    /// A counter that moves whenever the state does.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The upper step tick `seq` of the fleet's clock lies in
    /// (`amod_proto::ticks`: a tick ending step m begins step m + 1).
    fn upper_step_of(&self, seq: u64) -> u64 {
        Timeline::run(self.city.scenario.tick_rule(), 0).upper_step_at(seq)
    }

    fn regions(&self) -> usize {
        self.city.partition.count()
    }

    /// A tick of the fleet's clock; an older tick than the newest is stale.
    pub fn on_tick(&mut self, tick: &Tick) {
        if self.clock.is_some_and(|c| c.seq > tick.seq) {
            return;
        }
        self.clock = Some(ClockView {
            seq: tick.seq,
            sim_time_s: tick.sim_time_ms as f64 / 1000.0,
            upper_step: self.upper_step_of(tick.seq),
            warmup: tick.warmup,
            lockstep: tick.lockstep,
        });
        self.version += 1;
    }

    /// One region's snapshot (`key_region` the region its key names).
    pub fn on_snapshot(&mut self, key_region: Option<u32>, mut snapshot: RegionVehicles) {
        let part = format!("region/{}/vehicles", snapshot.region);
        if snapshot.region as usize >= self.regions() {
            return self.reject(format!("{part}: {NO_SUCH_REGION}"));
        }
        if key_region != Some(snapshot.region) {
            return self.reject(format!("{part}: {REGION_MISMATCH}"));
        }
        if !amod_city::snapshot_checks::on_known_nodes(&self.city, &snapshot.vehicles) {
            return self.reject(format!("{part}: {UNKNOWN_NODE}"));
        }
        for reason in amod_city::snapshot_checks::drop_misfiled_vehicles(&self.city, &mut snapshot)
        {
            self.rejections.count(format!("{part}: {reason}"));
        }
        let tick = snapshot.tick_seq;
        if tick <= self.fleet.tick {
            return; // Stale: a newer view is complete (ticks start at 1).
        }
        let regions = self.regions();
        let set = self
            .pending
            .entry(tick)
            .or_insert_with(|| vec![None; regions]);
        let at = snapshot.region as usize;
        set[at] = Some(snapshot);
        if set.iter().all(Option::is_some) {
            self.commit(tick);
        } else if self.pending.len() > PENDING_TICKS {
            self.pending.pop_first();
        }
    }

    /// Every region's snapshot of `tick` is in: it becomes the fleet view,
    /// and a point of the series.
    fn commit(&mut self, tick: u64) {
        let Some(set) = self.pending.remove(&tick) else {
            return;
        };
        self.pending.retain(|&t, _| t > tick);
        let mut vehicles: Vec<VehicleView> = set
            .into_iter()
            .flatten()
            .flat_map(|snapshot| {
                let region = snapshot.region;
                snapshot.vehicles.into_iter().map(move |v| VehicleView {
                    id: v.id,
                    node: v.node,
                    state: v.status(),
                    target: None,
                    region,
                })
            })
            .collect();
        vehicles.sort_by_key(|v| v.id);
        // A vehicle in two regions' snapshots: which is true cannot be told.
        let mut twice = Vec::new();
        for pair in vehicles.windows(2) {
            if pair[0].id == pair[1].id {
                twice.push(pair[0].id);
            }
        }
        if !twice.is_empty() {
            vehicles.retain(|v| !twice.contains(&v.id));
            self.rejections
                .count("region/*/vehicles: vehicle id in two regions' snapshots");
        }
        // Targets stay while the vehicle is empty; they go with a passenger.
        let empty: HashSet<u32> = vehicles
            .iter()
            .filter(|v| is_empty(v.state))
            .map(|v| v.id)
            .collect();
        self.targets.retain(|id, _| empty.contains(id));
        for v in &mut vehicles {
            v.target = self.targets.get(&v.id).copied();
        }
        self.fleet = FleetView { tick, vehicles };
        let point = TickPoint {
            tick,
            answer_rate: self.requests.answer_rate(),
            mean_wait_s: self.requests.mean_wait_s(),
            empty_per_region: self.empty_per_region(),
            rejected: self
                .node_counts
                .iter()
                .map(|(node, counts)| (node.clone(), counts.values().sum()))
                .collect(),
        };
        self.series.push(point);
        self.version += 1;
    }

    /// A tick's request events: their resolutions enter the sliding hour.
    pub fn on_events(&mut self, events: &RequestEvents) {
        if self.requests.has(events.tick_seq) {
            return; // Published again for a node that came back.
        }
        // Events of tick s happened during the step before it: the wait of
        // a pickup is taken to its middle.
        let step_s = self.city.scenario.lower.step_s;
        let at_s = (events.tick_seq.saturating_sub(1) as f64 - 0.5).max(0.0) * step_s;
        let (mut matched, mut cancelled, mut waits) = (0, 0, Vec::new());
        for event in &events.events {
            match event.kind() {
                RequestEventKind::Matched => matched += 1,
                RequestEventKind::Cancelled => cancelled += 1,
                RequestEventKind::PickedUp => {
                    waits.push((at_s - event.issue_time_ms as f64 / 1000.0).max(0.0));
                }
                _ => {}
            }
        }
        self.requests
            .add(events.tick_seq, matched, cancelled, &waits);
        self.version += 1;
    }

    /// A region's targets (`key` the region its key names; `None` for the
    /// LP node's, which name vehicles of every region).
    pub fn on_targets(&mut self, key_region: Option<u32>, batch: &TargetBatch) {
        let part = match key_region {
            Some(region) => format!("region/{region}/targets"),
            None => "lp/targets".to_owned(),
        };
        if key_region.is_some_and(|r| r != batch.region) {
            return self.reject(format!("{part}: {REGION_MISMATCH}"));
        }
        if key_region.is_some_and(|r| r as usize >= self.regions()) {
            return self.reject(format!("{part}: {NO_SUCH_REGION}"));
        }
        let network = &self.city.network;
        let mut unknown = false;
        for target in &batch.targets {
            if network.index_of(target.node).is_none() {
                unknown = true;
                continue;
            }
            // Only vehicles of the fleet view: the map stays its size.
            if let Ok(at) = self
                .fleet
                .vehicles
                .binary_search_by_key(&target.vehicle_id, |v| v.id)
            {
                let vehicle = &mut self.fleet.vehicles[at];
                if is_empty(vehicle.state) {
                    vehicle.target = Some(target.node);
                    self.targets.insert(target.vehicle_id, target.node);
                }
            }
        }
        if unknown {
            self.rejections
                .count(format!("{part}: target on {UNKNOWN_NODE}"));
        }
        self.version += 1;
    }

    /// The planner's plan; an older step than the last one's is stale.
    pub fn on_plan(&mut self, plan: &TransferPlan) {
        let regions = self.regions();
        if plan.regions as usize != regions {
            return self.reject(format!("plan: {PLAN_REGIONS}"));
        }
        if self.plan.as_ref().is_some_and(|p| p.step > plan.step) {
            return;
        }
        // Between regions only: the diagonal is what stays in a region.
        let total = plan
            .transfers
            .iter()
            .enumerate()
            .filter(|(cell, _)| cell / regions != cell % regions)
            .map(|(_, v)| v)
            .sum();
        if self
            .transfers
            .last()
            .is_none_or(|&(step, _)| step < plan.step)
        {
            self.transfers.push((plan.step, total));
        }
        self.plan = Some(PlanView {
            step: plan.step,
            status: plan.status(),
            solve_time_ms: plan.solve_time_us as f64 / 1000.0,
            transfers: plan
                .transfers
                .chunks(regions)
                .map(<[f64]>::to_vec)
                .collect(),
            total,
        });
        self.version += 1;
    }

    /// A region's report of an upper step.
    pub fn on_report(&mut self, key_region: Option<u32>, report: RegionReport) {
        let part = format!("region/{}/report", report.region);
        if report.region as usize >= self.regions() {
            return self.reject(format!("{part}: {NO_SUCH_REGION}"));
        }
        if key_region != Some(report.region) {
            return self.reject(format!("{part}: {REGION_MISMATCH}"));
        }
        if self
            .reports
            .get(&report.region)
            .is_none_or(|r| r.step <= report.step)
        {
            self.reports.insert(report.region, report);
            self.version += 1;
        }
    }

    /// A node's refusal counts (its totals), `node` as `<role>/<id>`.
    pub fn on_node_counts(&mut self, node: &str, counts: &RejectionCounts) {
        if !self.node_counts.contains_key(node) && self.node_counts.len() >= MAX_NODES {
            return self.reject(format!("rejections: {TOO_MANY_NODES}"));
        }
        self.node_counts.insert(
            node.to_owned(),
            counts
                .counts
                .iter()
                .map(|c| (c.reason.clone(), c.count))
                .collect(),
        );
        self.version += 1;
    }

    /// A node's liveliness token came (`alive`) or went; `node` as `<role>/<id>`.
    pub fn on_presence(&mut self, node: &str, alive: bool) {
        if !self.presence.contains_key(node) && self.presence.len() >= MAX_NODES {
            // Room is made by forgetting a node that went away.
            let gone = self
                .presence
                .iter()
                .filter(|(_, p)| !p.alive)
                .min_by_key(|(_, p)| p.changed_tick)
                .map(|(name, _)| name.clone());
            match gone {
                Some(name) => {
                    self.presence.remove(&name);
                }
                None => return self.reject(format!("alive: {TOO_MANY_NODES}")),
            }
        }
        let changed_tick = self.newest_tick();
        self.presence.insert(
            node.to_owned(),
            NodePresence {
                alive,
                changed_tick,
            },
        );
        self.version += 1;
    }

    /// The newest tick heard: of the clock, or of the snapshots for a fleet
    /// without one.
    pub fn newest_tick(&self) -> Option<u64> {
        let from_snapshots = (self.fleet.tick > 0).then_some(self.fleet.tick);
        match (self.clock.map(|c| c.seq), from_snapshots) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// Empty (idle or relocating) vehicles of the fleet view, per region.
    pub fn empty_per_region(&self) -> Vec<u32> {
        let mut empty = vec![0; self.regions()];
        for v in self.fleet.vehicles.iter().filter(|v| is_empty(v.state)) {
            if let Some(count) = empty.get_mut(v.region as usize) {
                *count += 1;
            }
        }
        empty
    }

    /// The clock, if a tick came.
    pub fn clock(&self) -> Option<ClockView> {
        self.clock
    }
    /// The newest complete view of the fleet.
    pub fn fleet(&self) -> &FleetView {
        &self.fleet
    }
    /// The last plan.
    pub fn plan(&self) -> Option<&PlanView> {
        self.plan.as_ref()
    }
    /// The transfers per upper step, `(step, total)`.
    pub fn transfers(&self) -> &Ring<(u64, f64)> {
        &self.transfers
    }
    /// The per-tick series.
    pub fn series(&self) -> &Ring<TickPoint> {
        &self.series
    }
    /// The regions' last reports.
    pub fn reports(&self) -> &BTreeMap<u32, RegionReport> {
        &self.reports
    }
    /// The nodes' refusal counts, by `<role>/<id>`.
    pub fn node_counts(&self) -> &BTreeMap<String, BTreeMap<String, u64>> {
        &self.node_counts
    }
    /// The nodes heard of, by `<role>/<id>`.
    pub fn presence(&self) -> &BTreeMap<String, NodePresence> {
        &self.presence
    }
    /// The dashboard's own refusals.
    pub fn rejections(&self) -> &Rejections {
        &self.rejections
    }
    /// The city.
    pub fn city(&self) -> &City {
        &self.city
    }
}

/// Idle or relocating: a vehicle without a passenger to fetch or carry.
pub fn is_empty(state: VehicleStatus) -> bool {
    matches!(state, VehicleStatus::Idle | VehicleStatus::Relocating)
}
