//! The LP baseline node (Alonso-Mora et al. 2017; DESIGN.md §8): at every
//! lower-layer tick it assigns the empty vehicles of the whole fleet (idle,
//! or driving empty under an earlier command: nothing is reserved, every
//! tick starts from scratch) to the pending requests that no vehicle has
//! been matched to, `min(#empty, #pending)` pairs at least total travel
//! time (`amod-lp-core`, exact), and sends each assigned vehicle to its
//! request's origin. The fleet's own matching then picks the passenger up as
//! soon as the vehicle can reach them within `T_w`.
//!
//! A tick is handled once the node holds the tick, the snapshot of every
//! region and the tick's request events. Warm-up ticks (`warmup = true`,
//! the data-collection policy's time) are not answered, but their events
//! keep the set of pending requests current. Messages are validated
//! (structure by `amod-proto`, then against the city); invalid or stale ones
//! are dropped and counted.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{BusError, Publisher, Rejections, Session, Shutdown, Subscription};
use amod_city::City;
use amod_proto::keys::Role;
use amod_proto::v1::{self, RegionVehicles, RequestEvents, TargetBatch, Tick};
use amod_proto::{KeyError, Keys};

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct LpConfig {
    /// Deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// Act on these own wall-clock timers instead of the fleet's `clock`
    /// topic (a fleet that publishes no clock, DESIGN.md §2).
    pub wall_clock: Option<amod_bus::WallClock>,
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum LpError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
}

/// Counters of a node's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LpStats {
    /// Ticks answered.
    pub ticks: u64,
    /// Vehicle–request pairs sent.
    pub assignments: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Valid messages for ticks already handled.
    pub stale: u64,
    /// Live mode: incomplete ticks given up for a later complete one.
    pub skipped: u64,
}

/// A pending request: its origin (dense node).
type Pending = BTreeMap<u64, u32>;

struct State {
    city: Arc<City>,
    regions: usize,
    ticks: BTreeMap<u64, Tick>,
    snapshots: BTreeMap<u64, BTreeMap<u32, RegionVehicles>>,
    events: BTreeMap<u64, RequestEvents>,
    handled: u64,
    pending: Pending,
    rejections: Rejections,
    stats: LpStats,
}

/// Empty: idle or relocating.
fn is_empty(v: &v1::VehicleState) -> bool {
    v.status == v1::VehicleStatus::Idle as i32 || v.status == v1::VehicleStatus::Relocating as i32
}

impl State {
    fn check_snapshot(
        &self,
        key_region: Option<u32>,
        s: &RegionVehicles,
    ) -> Result<(), &'static str> {
        if key_region != Some(s.region) || s.region as usize >= self.regions {
            return Err("unknown region or key mismatch");
        }
        let network = &self.city.network;
        for v in &s.vehicles {
            if network.index_of(v.node).is_none() || network.index_of(v.next_node).is_none() {
                return Err("unknown node");
            }
        }
        Ok(())
    }

    /// The lowest complete tick not yet handled; in live mode incomplete
    /// older ticks are given up.
    fn next_complete(&mut self) -> Option<u64> {
        let regions = self.regions;
        let complete = |seq: &u64| {
            self.events.contains_key(seq)
                && self.snapshots.get(seq).is_some_and(|s| s.len() == regions)
        };
        let first = self.ticks.keys().copied().find(|s| complete(s))?;
        let (&lowest, tick) = self.ticks.iter().next()?;
        if lowest != first {
            if tick.lockstep {
                return None;
            }
            let lost: Vec<u64> = self.ticks.range(..first).map(|(&s, _)| s).collect();
            for seq in lost {
                self.ticks.remove(&seq);
                if let Some(events) = self.events.remove(&seq) {
                    self.take_events(&events);
                }
                self.stats.skipped += 1;
            }
        }
        Some(first)
    }

    fn take_events(&mut self, events: &RequestEvents) {
        for e in &events.events {
            match v1::RequestEventKind::try_from(e.kind) {
                Ok(v1::RequestEventKind::Issued) => {
                    if let Some(origin) = self.city.network.index_of(e.origin) {
                        self.pending.insert(e.request_id, origin);
                    } else {
                        self.rejections
                            .count("requests: event with an unknown node");
                    }
                }
                Ok(v1::RequestEventKind::Matched | v1::RequestEventKind::Cancelled) => {
                    self.pending.remove(&e.request_id);
                }
                _ => {}
            }
        }
    }

    /// Handles tick `seq`: `None` for a warm-up tick (nothing to answer).
    fn handle(&mut self, seq: u64) -> Option<TargetBatch> {
        let tick = self.ticks.remove(&seq).unwrap_or_default();
        let snapshots = self.snapshots.remove(&seq).unwrap_or_default();
        // Events of earlier ticks whose tick message was lost (live mode)
        // still settle requests: read them first, in order.
        let earlier: Vec<u64> = self.events.range(..seq).map(|(&s, _)| s).collect();
        for s in earlier {
            if let Some(events) = self.events.remove(&s) {
                self.take_events(&events);
            }
        }
        let events = self.events.remove(&seq).unwrap_or_default();
        self.handled = seq;
        self.take_events(&events);
        if tick.warmup {
            return None;
        }
        let network = &self.city.network;
        let paths = &self.city.paths;
        // Vehicles in id order, requests in id order: a deterministic problem.
        let mut vehicles: Vec<(u32, u32, f64, u64)> = snapshots
            .values()
            .flat_map(|s| s.vehicles.iter())
            .filter(|v| is_empty(v))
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
                for (v, &(id, _, _, heading)) in vehicles.iter().enumerate() {
                    if !assigned[v] && heading != 0 {
                        targets.push(v1::Target {
                            vehicle_id: id,
                            node: network.node(vehicles[v].1).osm_id,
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
        Some(TargetBatch {
            tick_seq: seq,
            region: 0,
            targets,
        })
    }
}

/// Runs the LP node until `shutdown`; returns its counters.
pub async fn run(
    session: Session,
    city: Arc<City>,
    config: LpConfig,
    mut shutdown: Shutdown,
) -> Result<LpStats, LpError> {
    let keys = Keys::new(&config.fleet)?;
    let rejections = Rejections::default();
    let mut clock = amod_bus::Clock::new(
        &session,
        &keys.clock(),
        config.wall_clock.clone(),
        rejections.clone(),
    )
    .await?;
    let mut vehicles: Subscription<RegionVehicles> =
        Subscription::new(&session, &keys.all_region_vehicles(), rejections.clone()).await?;
    let mut requests: Subscription<RequestEvents> =
        Subscription::new(&session, &keys.requests(), rejections.clone()).await?;
    let targets = Publisher::new(&session, keys.lp_targets()).await?;
    // Declared last: whoever sees the token can rely on the subscriptions.
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Lp, "0")).await?;
    let mut state = State {
        regions: city.partition.count(),
        city,
        ticks: BTreeMap::new(),
        snapshots: BTreeMap::new(),
        events: BTreeMap::new(),
        handled: 0,
        pending: Pending::new(),
        rejections: rejections.clone(),
        stats: LpStats::default(),
    };
    tracing::info!("LP node up");
    loop {
        tokio::select! {
            tick = clock.recv() => {
                let Some(tick) = tick else { break };
                if tick.message.seq <= state.handled {
                    state.stats.stale += 1;
                } else {
                    state.ticks.insert(tick.message.seq, tick.message);
                }
            }
            snapshot = vehicles.recv() => {
                let Some(snapshot) = snapshot else { break };
                let key_region = keys.region_of(&snapshot.key);
                let snapshot = snapshot.message;
                match state.check_snapshot(key_region, &snapshot) {
                    Err(reason) => state.rejections.count(format!("region/*/vehicles: {reason}")),
                    Ok(()) if clock.refuses(snapshot.tick_seq) => state.rejections.count(format!("region/*/vehicles: {}", amod_bus::OFF_CLOCK)),
                    Ok(()) if snapshot.tick_seq <= state.handled => state.stats.stale += 1,
                    Ok(()) => {
                        state.snapshots.entry(snapshot.tick_seq).or_default().entry(snapshot.region).or_insert(snapshot);
                    }
                }
            }
            events = requests.recv() => {
                let Some(events) = events else { break };
                let events = events.message;
                if clock.refuses(events.tick_seq) {
                    state.rejections.count(format!("requests: {}", amod_bus::OFF_CLOCK));
                } else if events.tick_seq <= state.handled {
                    state.stats.stale += 1;
                } else {
                    state.events.entry(events.tick_seq).or_insert(events);
                }
            }
            _ = shutdown.wait() => break,
        }
        while let Some(seq) = state.next_complete() {
            if let Some(batch) = state.handle(seq) {
                targets.put(&batch).await?;
            }
            state.snapshots.retain(|&s, _| s > seq);
            state.events.retain(|&s, _| s > seq);
        }
    }
    state.stats.rejected = rejections.snapshot();
    tracing::info!(ticks = state.stats.ticks, "LP node down");
    Ok(state.stats)
}
