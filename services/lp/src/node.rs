//! The LP node's logic, without I/O: messages in, target batches out.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{Assembler, Next, Refused, Rejections, Slot};
use amod_city::City;
use amod_proto::v1::{self, RegionVehicles, RequestEvents, TargetBatch, Tick};

use crate::LpStats;

/// The parts of one tick: the tick, every region's snapshot, the events.
#[derive(Debug, Default)]
struct TickParts {
    tick: Option<Tick>,
    snapshots: BTreeMap<u32, RegionVehicles>,
    events: Option<RequestEvents>,
    /// Regions of the city (a complete tick has a snapshot of each).
    regions: usize,
}

impl Slot for TickParts {
    fn is_anchored(&self) -> bool {
        self.tick.is_some()
    }

    fn is_complete(&self) -> bool {
        self.tick.is_some()
            && self.events.is_some()
            && self.regions > 0
            && self.snapshots.len() == self.regions
    }
}

/// Everything the LP node reacts to (admitted by its
/// [`amod_bus::Inbox`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A tick of the clock.
    Tick(Tick),
    /// A region's snapshot, with the region its key names.
    Snapshot {
        /// The region of the key it came on.
        key_region: Option<u32>,
        /// The snapshot.
        snapshot: RegionVehicles,
    },
    /// A tick's request events.
    Events(RequestEvents),
}

/// The LP baseline node: feed it messages, publish the batches it returns
/// on `lp/targets`.
#[derive(Debug)]
pub struct LpNode {
    city: Arc<City>,
    regions: usize,
    incoming: Assembler<TickParts>,
    /// Requests issued and not yet matched or cancelled: id → origin (dense).
    pending: BTreeMap<u64, u32>,
    /// The fleet never waits (the last tick said so): a tick missing a part
    /// is given up once a later one is whole.
    live: bool,
    rejections: Rejections,
    stats: LpStats,
}

impl LpNode {
    /// The node for `city`; refusals are counted in `rejections`.
    pub fn new(city: Arc<City>, rejections: Rejections) -> Self {
        Self {
            regions: city.partition.count(),
            city,
            incoming: Assembler::new(),
            pending: BTreeMap::new(),
            live: false,
            rejections,
            stats: LpStats::default(),
        }
    }

    /// The counters so far (refusals included).
    pub fn stats(&self) -> LpStats {
        LpStats {
            rejected: self.rejections.snapshot(),
            ..self.stats.clone()
        }
    }

    /// Counts one refused message.
    pub fn reject(&self, reason: impl Into<String>) {
        self.rejections.count(reason);
    }

    /// A part the assembler would not take ([`Refused::count`]).
    fn refused(&mut self, part: &str, refused: Refused) {
        refused.count(part, &self.rejections, &mut self.stats.stale);
    }

    /// Requests waiting for a vehicle, as far as the node knows.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Takes one input in hand; returns the batches to publish.
    pub fn on_input(&mut self, input: Input) -> Vec<TargetBatch> {
        match input {
            Input::Tick(tick) => self.on_tick(tick),
            Input::Snapshot {
                key_region,
                snapshot,
            } => self.on_snapshot(key_region, snapshot),
            Input::Events(events) => self.on_events(events),
        }
    }

    /// A tick from the clock.
    pub fn on_tick(&mut self, tick: Tick) -> Vec<TargetBatch> {
        let regions = self.regions;
        self.live = !tick.lockstep;
        match self.incoming.slot(tick.seq) {
            Ok(slot) => {
                slot.regions = regions;
                slot.tick = Some(tick);
            }
            Err(refused) => self.refused("clock", refused),
        }
        self.drain()
    }

    /// A region's snapshot, from the key of region `key_region`.
    pub fn on_snapshot(
        &mut self,
        key_region: Option<u32>,
        mut snapshot: RegionVehicles,
    ) -> Vec<TargetBatch> {
        if let Err(reason) = self.check_snapshot(key_region, &snapshot) {
            self.reject(format!("region/*/vehicles: {reason}"));
            return Vec::new();
        }
        for reason in amod_city::snapshot_checks::drop_misfiled_vehicles(&self.city, &mut snapshot)
        {
            self.reject(format!("region/*/vehicles: {reason}"));
        }
        let regions = self.regions;
        match self.incoming.slot(snapshot.tick_seq) {
            Ok(slot) => {
                slot.regions = regions;
                slot.snapshots.entry(snapshot.region).or_insert(snapshot);
            }
            Err(refused) => self.refused("region/*/vehicles", refused),
        }
        self.drain()
    }

    /// The request events of a tick (the first batch of a tick wins).
    pub fn on_events(&mut self, events: RequestEvents) -> Vec<TargetBatch> {
        let regions = self.regions;
        match self.incoming.slot(events.tick_seq) {
            Ok(slot) => {
                slot.regions = regions;
                slot.events.get_or_insert(events);
            }
            Err(refused) => self.refused("requests", refused),
        }
        self.drain()
    }

    fn check_snapshot(
        &self,
        key_region: Option<u32>,
        s: &RegionVehicles,
    ) -> Result<(), &'static str> {
        if key_region != Some(s.region) || s.region as usize >= self.regions {
            return Err("unknown region or key mismatch");
        }
        if !amod_city::snapshot_checks::on_known_nodes(&self.city, &s.vehicles) {
            return Err("unknown node");
        }
        Ok(())
    }

    /// Every tick that can be handled now, in order. Events of ticks given
    /// up (live mode) or never seen still settle requests.
    fn drain(&mut self) -> Vec<TargetBatch> {
        let mut out = Vec::new();
        while let Some(next) = self.incoming.next(self.live) {
            match next {
                Next::Ready(seq, parts) => {
                    if let Some(events) = &parts.events {
                        self.take_events(events);
                    }
                    let Some(tick) = parts.tick else { continue };
                    // Warm-up ticks (the data-collection policy's time)
                    // are not answered.
                    if !tick.warmup {
                        out.push(self.assign(seq, &parts.snapshots));
                    }
                }
                Next::GivenUp(_, parts) => {
                    self.stats.skipped += 1;
                    if let Some(events) = &parts.events {
                        self.take_events(events);
                    }
                }
                Next::Unanchored(_, parts) => {
                    if let Some(events) = &parts.events {
                        self.take_events(events);
                    }
                }
            }
        }
        out
    }

    fn take_events(&mut self, events: &RequestEvents) {
        for e in &events.events {
            match v1::RequestEventKind::try_from(e.kind) {
                Ok(v1::RequestEventKind::Issued) => {
                    if let Some(origin) = self.city.network.index_of(e.origin) {
                        self.pending.insert(e.request_id, origin);
                    } else {
                        self.reject("requests: event with an unknown node");
                    }
                }
                Ok(v1::RequestEventKind::Matched | v1::RequestEventKind::Cancelled) => {
                    self.pending.remove(&e.request_id);
                }
                _ => {}
            }
        }
    }

    /// The assignment of tick `seq`: empty vehicles to pending requests.
    fn assign(&mut self, seq: u64, snapshots: &BTreeMap<u32, RegionVehicles>) -> TargetBatch {
        let network = &self.city.network;
        let paths = &self.city.paths;
        // Vehicles in id order, requests in id order: a deterministic problem.
        let mut vehicles: Vec<(u32, u32, f64, u64)> = snapshots
            .values()
            .flat_map(|s| s.vehicles.iter())
            .filter(|v| v.is_empty())
            .filter_map(|v| Some((v.id, network.index_of(v.next_node)?, v.eta_s, v.target_node)))
            .collect();
        vehicles.sort_unstable_by_key(|v| v.0);
        let requests: Vec<(u64, u32)> = self.pending.iter().map(|(&id, &o)| (id, o)).collect();
        let mut costs = Vec::with_capacity(vehicles.len() * requests.len());
        for &(_, from, eta, _) in &vehicles {
            for &(_, origin) in &requests {
                costs.push(eta.max(0.0) + f64::from(paths.time_s(from, origin)));
            }
        }
        let mut targets = Vec::new();
        match amod_lp_core::assign(&costs, vehicles.len(), requests.len()) {
            Ok(assignment) => {
                // Nothing is reserved: a vehicle sent earlier that gets no
                // request now stops where it is.
                let mut assigned = vec![false; vehicles.len()];
                for &(v, _) in &assignment.pairs {
                    assigned[v] = true;
                }
                for (v, &(id, node, _, heading)) in vehicles.iter().enumerate() {
                    if !assigned[v] && heading != 0 {
                        targets.push(v1::Target {
                            vehicle_id: id,
                            node: network.node(node).osm_id,
                            reason: v1::TargetReason::Stay as i32,
                        });
                    }
                }
                for (v, q) in assignment.pairs {
                    let (id, _, _, heading) = vehicles[v];
                    let origin = network.node(requests[q].1).osm_id;
                    self.stats.assignments += 1;
                    if heading != origin {
                        targets.push(v1::Target {
                            vehicle_id: id,
                            node: origin,
                            reason: v1::TargetReason::Lp as i32,
                        });
                    }
                }
            }
            // Travel times come from the city: only a corrupt snapshot gets here.
            Err(e) => tracing::warn!(tick = seq, error = %e, "no assignment"),
        }
        self.stats.ticks += 1;
        TargetBatch {
            tick_seq: seq,
            region: 0,
            targets,
            // The snapshots' run (all of one tick, so of one run).
            epoch: snapshots.values().next().map_or(0, |s| s.epoch),
        }
    }
}
