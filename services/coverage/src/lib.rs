//! The lower-layer region node: one per region. Every tick it gives each
//! idle vehicle of its region a coverage target (the weighted 1-median of its
//! r-limited Voronoi cell, see `amod-coverage-core`); at the end of every
//! upper step it reports `e^I_k`, `w^{O,I}_k`, `w^{D,I}_k`, `y^I_k` to the
//! upper layer; when a transfer plan is in force it carries it out for its
//! region: `floor(u^{IJ}_k)` empty vehicles chosen at random head for the
//! nearest node of region J, and a vehicle that becomes empty in the region
//! during the step goes to J with probability `θ^{IJ}_k`.
//!
//! During a run's warm-up (ticks with `warmup = true`) every region node
//! acts as the data-collection policy, whatever its configuration: coverage
//! on, and the plan awaited and carried out. A node configured
//! [`NodeConfig::warmup_only`] stands in for a policy without region nodes:
//! it serves the warm-up and falls silent at the first tick after it.
//!
//! A tick is handled once the node holds the tick, its region's snapshot and
//! the request events of that tick (and, at an upper step when a plan is
//! expected, the plan), whatever order they arrived in. Messages are
//! validated (structure by `amod-proto`, then against the city); invalid or
//! stale ones are dropped and counted.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{
    BusError, Clock, OFF_CLOCK, Publisher, Rejections, Session, Shutdown, Subscription, WallClock,
};
use amod_city::City;
use amod_city::regions::nearest_by_time;
use amod_coverage_core::{Coverage, Generator};
use amod_proto::keys::Role;
use amod_proto::v1::{
    self, RegionReport, RegionVehicles, RequestEvents, TargetBatch, Tick, TransferPlan,
};
use amod_proto::{KeyError, Keys};
use rand::Rng;

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig {
    /// Deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// The region it serves.
    pub region: u32,
    /// Give idle vehicles coverage targets (off for the `upper` policy).
    pub coverage: bool,
    /// Wait for the upper layer's plan at every upper step before answering.
    pub expect_plan: bool,
    /// r of the r-limited cells, seconds of travel.
    pub radius_s: f64,
    /// Serve only the warm-up (as the data-collection policy), then fall
    /// silent: for policies that have no region nodes of their own.
    pub warmup_only: bool,
    /// Act on these own wall-clock timers instead of the fleet's `clock`
    /// topic (a fleet that publishes no clock, DESIGN.md §2).
    pub wall_clock: Option<WallClock>,
}

impl NodeConfig {
    /// Whether coverage targets are given at `tick`.
    fn covers(&self, tick: &Tick) -> bool {
        self.coverage || tick.warmup
    }

    /// Whether the plan is awaited and carried out at `tick`.
    fn plans(&self, tick: &Tick) -> bool {
        self.expect_plan || tick.warmup
    }
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// The region does not exist in the city.
    #[error("region {region} does not exist: the city has {regions} regions (0..{regions})")]
    NoSuchRegion {
        /// Asked.
        region: u32,
        /// Available.
        regions: usize,
    },
}

/// Counters of a node's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeStats {
    /// Ticks answered.
    pub ticks: u64,
    /// Reports published.
    pub reports: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Valid messages for ticks already handled, and plans for steps in force.
    pub stale: u64,
    /// Live mode: incomplete ticks given up for a later complete one.
    pub skipped: u64,
    /// Ticks left unanswered by a warm-up-only node after the warm-up.
    pub after_warmup: u64,
    /// Live mode: upper steps whose plan had not come when a later tick
    /// was in; the node went on without it (a late plan comes into force
    /// at the next tick).
    pub plans_missed: u64,
    /// Reports not published because the node did not see the whole step
    /// (it started in the middle of it, or a tick of it was lost): a
    /// partial count would be wrong data for the upper layer.
    pub reports_skipped: u64,
}

/// The request counts of the upper step in progress.
#[derive(Debug, Clone, Copy, Default)]
struct StepCounts {
    from: u32,
    to: u32,
    answered: u32,
}

/// The part of a plan this region carries out.
#[derive(Debug, Clone)]
struct PlanInForce {
    step: u64,
    /// θ^{IJ} for every J (row I of the ratios).
    ratios: Vec<f64>,
    /// floor(u^{IJ}) for every J.
    transfer_counts: Vec<u32>,
    /// Every vehicle stays (a failed solve).
    stay: bool,
}

struct State {
    city: Arc<City>,
    config: NodeConfig,
    members: Vec<u32>,
    /// Nodes of every region, for transfers.
    regions: Vec<Vec<u32>>,
    coverage: Coverage,
    ticks: BTreeMap<u64, Tick>,
    snapshots: BTreeMap<u64, RegionVehicles>,
    events: BTreeMap<u64, RequestEvents>,
    plans: BTreeMap<u64, TransferPlan>,
    handled: u64,
    /// The last tick whose request counts are taken.
    reported: u64,
    counts: StepCounts,
    /// Whether `counts` cover every tick of the step in progress.
    counts_whole: bool,
    /// The upper step in progress (the one after the last upper tick handled).
    step_in_progress: u64,
    plan: Option<PlanInForce>,
    rejections: Rejections,
    stats: NodeStats,
}

/// Empty: idle or relocating.
fn is_empty(v: &v1::VehicleState) -> bool {
    v.status == v1::VehicleStatus::Idle as i32 || v.status == v1::VehicleStatus::Relocating as i32
}

/// One checked command: vehicle id, dense node, reason.
type Command = (u32, u32, v1::TargetReason);

impl State {
    /// City-level checks of a snapshot: its region and its nodes.
    fn check_snapshot(&self, snapshot: &RegionVehicles) -> Result<(), &'static str> {
        if snapshot.region != self.config.region {
            return Err("snapshot of another region");
        }
        let network = &self.city.network;
        for v in &snapshot.vehicles {
            if network.index_of(v.node).is_none() || network.index_of(v.next_node).is_none() {
                return Err("unknown node");
            }
        }
        Ok(())
    }

    /// Drops the events that name nodes outside the city (counted); the
    /// others of the batch stay usable.
    fn clean_events(&self, events: &mut RequestEvents) {
        let network = &self.city.network;
        let before = events.events.len();
        events.events.retain(|e| {
            network.index_of(e.origin).is_some() && network.index_of(e.destination).is_some()
        });
        for _ in events.events.len()..before {
            self.rejections
                .count("requests: event with an unknown node");
        }
    }

    fn check_plan(&self, plan: &TransferPlan) -> Result<(), &'static str> {
        if plan.regions as usize != self.city.partition.count() {
            return Err("plan for another number of regions");
        }
        Ok(())
    }

    /// The lowest tick whose snapshot and events are in and whose counts are
    /// not yet taken. In live mode, incomplete ticks older than a complete
    /// one are given up (a message was lost), so one loss cannot stall the node.
    fn next_to_report(&mut self) -> Option<u64> {
        let complete =
            |seq: &u64| self.snapshots.contains_key(seq) && self.events.contains_key(seq);
        let first_complete = self
            .ticks
            .keys()
            .copied()
            .filter(|s| *s > self.reported)
            .find(|s| complete(s))?;
        let (&lowest, tick) = self.ticks.range(self.reported + 1..).next()?;
        if lowest != first_complete {
            if tick.lockstep {
                return None;
            }
            let lost: Vec<u64> = self
                .ticks
                .range(self.reported + 1..first_complete)
                .map(|(&s, _)| s)
                .collect();
            for seq in lost {
                let upper = self.ticks.remove(&seq).is_some_and(|t| t.upper_due);
                self.stats.skipped += 1;
                if upper {
                    // Its step's report is lost; the next step starts clean.
                    self.counts = StepCounts::default();
                    self.counts_whole = true;
                    self.stats.reports_skipped += 1;
                } else {
                    self.counts_whole = false;
                }
            }
        }
        Some(first_complete)
    }

    /// Takes the request counts of tick `seq`; at the end of an upper step,
    /// returns the step's report (published before any plan can exist).
    fn report(&mut self, seq: u64) -> Option<RegionReport> {
        if self.reported == 0 {
            // The first tick of a run starts its first step; any other first
            // tick is in the middle of one (a node started late, or a
            // fleet without a clock, whose first tick ends a step).
            self.counts_whole = seq == 1;
        }
        self.reported = seq;
        let tick = self.ticks.get(&seq).cloned().unwrap_or_default();
        let events = self.events.remove(&seq).unwrap_or_default();
        let network = &self.city.network;
        let here = self.config.region;
        for e in &events.events {
            let (Some(o), Some(d)) = (network.index_of(e.origin), network.index_of(e.destination))
            else {
                continue;
            };
            let from_here = self.city.partition.region_of[o as usize] == here;
            match v1::RequestEventKind::try_from(e.kind) {
                Ok(v1::RequestEventKind::Issued) => {
                    self.counts.from += u32::from(from_here);
                    self.counts.to += u32::from(self.city.partition.region_of[d as usize] == here);
                }
                Ok(v1::RequestEventKind::Matched) => self.counts.answered += u32::from(from_here),
                _ => {}
            }
        }
        if !tick.upper_due {
            return None;
        }
        let snapshot = self.snapshots.get(&seq)?;
        let empty = snapshot.vehicles.iter().filter(|v| is_empty(v)).count() as u32;
        let counts = std::mem::take(&mut self.counts);
        if !std::mem::replace(&mut self.counts_whole, true) {
            self.stats.reports_skipped += 1;
            return None;
        }
        Some(RegionReport {
            step: tick.upper_step,
            region: here,
            empty_vehicles: empty,
            requests_from: counts.from,
            requests_to: counts.to,
            answered: counts.answered,
        })
    }

    /// The next reported tick whose targets can be computed: at an upper
    /// step with a plan expected, once the plan for the next step is in; in
    /// live mode also once a later tick is in (the plan is late or lost:
    /// the node acts with what it has).
    fn ready(&self) -> Option<u64> {
        let (&seq, tick) = self.ticks.iter().next()?;
        if seq > self.reported {
            return None;
        }
        if tick.upper_due
            && self.config.plans(tick)
            && !self.plans.contains_key(&(tick.upper_step + 1))
            && (tick.lockstep || self.reported == seq)
        {
            return None;
        }
        Some(seq)
    }

    /// The targets of tick `seq`: transfers of the plan in force, coverage.
    fn handle(&mut self, seq: u64) -> TargetBatch {
        let tick = self.ticks.remove(&seq).unwrap_or_default();
        let snapshot = self.snapshots.remove(&seq).unwrap_or_default();
        self.handled = seq;
        let here = self.config.region;
        let mut commands: Vec<Command> = Vec::new();
        let mut taken: Vec<u32> = Vec::new();
        if !self.config.plans(&tick) {
            // Control without an upper layer (after a warm-up that had one).
            self.plan = None;
        }
        if tick.upper_due {
            self.step_in_progress = tick.upper_step + 1;
            let plan = self.plans.remove(&(tick.upper_step + 1));
            if plan.is_none() && self.config.plans(&tick) {
                self.stats.plans_missed += 1;
            }
            self.plan = plan
                .filter(|_| self.config.plans(&tick))
                .map(|p| self.region_plan(&p));
            self.plans.retain(|&step, _| step > tick.upper_step + 1);
            if let Some(plan) = self.plan.clone() {
                commands.extend(self.start_transfers(&tick, &snapshot, &plan));
            }
        } else if self.config.plans(&tick)
            && self
                .plan
                .as_ref()
                .is_none_or(|p| p.step < self.step_in_progress)
            && let Some(late) = self.plans.remove(&self.step_in_progress)
        {
            // Live mode: the plan of the step in progress came after its
            // upper tick; it is in force from now.
            let plan = self.region_plan(&late);
            self.plan = Some(plan.clone());
            commands.extend(self.start_transfers(&tick, &snapshot, &plan));
        }
        if let Some(plan) = self.plan.clone() {
            commands.extend(self.newly_empty_transfers(&tick, &snapshot, &plan, &commands));
        }
        taken.extend(commands.iter().map(|c| c.0));
        if self.config.covers(&tick) {
            commands.extend(self.coverage_targets(&snapshot, &taken));
        }
        let targets = commands
            .into_iter()
            .map(|(vehicle_id, node, reason)| v1::Target {
                vehicle_id,
                node: self.city.network.node(node).osm_id,
                reason: reason as i32,
            })
            .collect();
        self.stats.ticks += 1;
        TargetBatch {
            tick_seq: seq,
            region: here,
            targets,
        }
    }

    fn region_plan(&self, plan: &TransferPlan) -> PlanInForce {
        let r = plan.regions as usize;
        let i = self.config.region as usize;
        let failed = !matches!(
            v1::SolverStatus::try_from(plan.status),
            Ok(v1::SolverStatus::Solved | v1::SolverStatus::AlmostSolved)
        );
        PlanInForce {
            step: plan.step,
            ratios: plan.ratios[i * r..(i + 1) * r].to_vec(),
            transfer_counts: plan.transfers[i * r..(i + 1) * r]
                .iter()
                .map(|&t| t.max(0.0) as u32)
                .collect(),
            stay: failed,
        }
    }

    /// `floor(u^{IJ})` empty vehicles chosen at random head for the nearest node of J.
    fn start_transfers(
        &self,
        tick: &Tick,
        snapshot: &RegionVehicles,
        plan: &PlanInForce,
    ) -> Vec<Command> {
        if plan.stay {
            return Vec::new();
        }
        let mut rng = amod_city::rng::stream(
            tick.run_seed,
            &format!("transfers/{}/{}", self.config.region, plan.step),
        );
        let mut candidates: Vec<&v1::VehicleState> = snapshot
            .vehicles
            .iter()
            .filter(|v| is_empty(v) && !self.leaving(v))
            .collect();
        candidates.sort_by_key(|v| v.id);
        let mut commands = Vec::new();
        for (j, &count) in plan.transfer_counts.iter().enumerate() {
            if j as u32 == self.config.region {
                continue;
            }
            for _ in 0..count {
                if candidates.is_empty() {
                    return commands;
                }
                let v = candidates.swap_remove(rng.random_range(0..candidates.len()));
                if let Some(command) = self.transfer(v, j) {
                    commands.push(command);
                }
            }
        }
        commands
    }

    /// Vehicles that became empty go to J with probability θ^{IJ}.
    fn newly_empty_transfers(
        &self,
        tick: &Tick,
        snapshot: &RegionVehicles,
        plan: &PlanInForce,
        already: &[Command],
    ) -> Vec<Command> {
        if plan.stay {
            return Vec::new();
        }
        let mut rng = amod_city::rng::stream(
            tick.run_seed,
            &format!("theta/{}/{}", self.config.region, tick.seq),
        );
        let mut commands = Vec::new();
        let mut fresh: Vec<&v1::VehicleState> = snapshot
            .vehicles
            .iter()
            .filter(|v| v.newly_empty && v.status == v1::VehicleStatus::Idle as i32)
            .filter(|v| !already.iter().any(|c| c.0 == v.id))
            .collect();
        fresh.sort_by_key(|v| v.id);
        for v in fresh {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            for (j, &theta) in plan.ratios.iter().enumerate() {
                acc += theta;
                if u < acc {
                    if j as u32 != self.config.region
                        && let Some(command) = self.transfer(v, j)
                    {
                        commands.push(command);
                    }
                    break;
                }
            }
        }
        commands
    }

    /// Already on its way to another region (under a previous transfer).
    fn leaving(&self, v: &v1::VehicleState) -> bool {
        v.target_node != 0
            && self
                .city
                .network
                .index_of(v.target_node)
                .is_some_and(|t| self.city.partition.region_of[t as usize] != self.config.region)
    }

    fn transfer(&self, v: &v1::VehicleState, to_region: usize) -> Option<Command> {
        let from = self.city.network.index_of(v.next_node)?;
        let target = nearest_by_time(&self.city.paths, from, self.regions.get(to_region)?);
        Some((v.id, target, v1::TargetReason::Relocate))
    }

    /// Coverage targets of the idle vehicles not taken by a transfer.
    fn coverage_targets(&mut self, snapshot: &RegionVehicles, taken: &[u32]) -> Vec<Command> {
        let mut generators: Vec<Generator> = snapshot
            .vehicles
            .iter()
            // A vehicle whose coverage target lies in another region is only
            // passing through: it belongs to its target region's node.
            .filter(|v| {
                v.status == v1::VehicleStatus::Idle as i32
                    && !taken.contains(&v.id)
                    && !self.leaving(v)
            })
            .filter_map(|v| {
                Some(Generator {
                    vehicle: v.id,
                    node: self.city.network.index_of(v.next_node)?,
                })
            })
            .collect();
        generators.sort_by_key(|g| g.vehicle);
        let targets = amod_coverage_core::targets(
            &mut self.coverage,
            &self.city.network,
            &self.city.paths,
            &self.city.density,
            &generators,
            &self.members,
            self.config.radius_s,
        );
        // A command unless the vehicle already goes there (or stands there).
        let heading: BTreeMap<u32, u64> = snapshot
            .vehicles
            .iter()
            .map(|v| (v.id, v.target_node))
            .collect();
        let network = &self.city.network;
        generators
            .iter()
            .zip(targets)
            .filter(|(g, t)| {
                let going = heading.get(&g.vehicle).copied().unwrap_or(0);
                if going == 0 {
                    t.node != g.node
                } else {
                    going != network.node(t.node).osm_id
                }
            })
            .map(|(_, t)| (t.vehicle, t.node, v1::TargetReason::Coverage))
            .collect()
    }
}

/// Runs the region node until `shutdown`; returns its counters.
pub async fn run(
    session: Session,
    city: Arc<City>,
    config: NodeConfig,
    mut shutdown: Shutdown,
) -> Result<NodeStats, NodeError> {
    let regions = city.partition.count();
    if config.region as usize >= regions {
        return Err(NodeError::NoSuchRegion {
            region: config.region,
            regions,
        });
    }
    let keys = Keys::new(&config.fleet)?;
    let rejections = Rejections::default();
    let mut clock = Clock::new(
        &session,
        &keys.clock(),
        config.wall_clock.clone(),
        rejections.clone(),
    )
    .await?;
    let mut vehicles: Subscription<RegionVehicles> = Subscription::new(
        &session,
        &keys.region_vehicles(config.region),
        rejections.clone(),
    )
    .await?;
    let mut requests: Subscription<RequestEvents> =
        Subscription::new(&session, &keys.requests(), rejections.clone()).await?;
    let mut plans: Subscription<TransferPlan> =
        Subscription::new(&session, &keys.plan(), rejections.clone()).await?;
    let targets = Publisher::new(&session, keys.region_targets(config.region)).await?;
    let reports = Publisher::new(&session, keys.region_report(config.region)).await?;
    // Declared last: whoever sees the token can rely on the subscriptions.
    let _token = amod_bus::declare_alive(
        &session,
        keys.alive(Role::Coverage, &config.region.to_string()),
    )
    .await?;
    let regions_nodes = city.partition.members();
    let mut state = State {
        members: regions_nodes[config.region as usize].clone(),
        regions: regions_nodes,
        coverage: Coverage::new(city.network.node_count()),
        city,
        config,
        ticks: BTreeMap::new(),
        snapshots: BTreeMap::new(),
        events: BTreeMap::new(),
        plans: BTreeMap::new(),
        handled: 0,
        reported: 0,
        counts: StepCounts::default(),
        counts_whole: false,
        step_in_progress: 0,
        plan: None,
        rejections: rejections.clone(),
        stats: NodeStats::default(),
    };
    // A warm-up-only node, once the warm-up is over.
    let mut retired = false;
    tracing::info!(region = state.config.region, "region node up");
    loop {
        tokio::select! {
            tick = clock.recv() => {
                let Some(tick) = tick else { break };
                if state.config.warmup_only && !tick.message.warmup {
                    if !retired {
                        retired = true;
                        tracing::info!(region = state.config.region, "warm-up over: the stand-in falls silent");
                        state.ticks.clear();
                        state.snapshots.clear();
                        state.events.clear();
                        state.plans.clear();
                    }
                    state.stats.after_warmup += 1;
                } else if retired {
                    // A late warm-up tick (live mode): nothing to do any more.
                } else if tick.message.seq <= state.reported {
                    state.stats.stale += 1;
                } else {
                    state.ticks.insert(tick.message.seq, tick.message);
                }
            }
            snapshot = vehicles.recv() => {
                let Some(snapshot) = snapshot else { break };
                let snapshot = snapshot.message;
                match state.check_snapshot(&snapshot) {
                    Err(reason) => state.rejections.count(format!("region/{}/vehicles: {reason}", state.config.region)),
                    Ok(()) if clock.refuses(snapshot.tick_seq) => state.rejections.count(format!("region/{}/vehicles: {OFF_CLOCK}", state.config.region)),
                    Ok(()) if retired => {}
                    Ok(()) if snapshot.tick_seq <= state.reported => state.stats.stale += 1,
                    Ok(()) => { state.snapshots.insert(snapshot.tick_seq, snapshot); }
                }
            }
            events = requests.recv() => {
                let Some(events) = events else { break };
                let mut events = events.message;
                if retired {
                } else if clock.refuses(events.tick_seq) {
                    state.rejections.count(format!("requests: {OFF_CLOCK}"));
                } else if events.tick_seq <= state.reported {
                    state.stats.stale += 1;
                } else {
                    state.clean_events(&mut events);
                    state.events.insert(events.tick_seq, events);
                }
            }
            plan = plans.recv() => {
                let Some(plan) = plan else { break };
                let plan = plan.message;
                match state.check_plan(&plan) {
                    Err(reason) => state.rejections.count(format!("plan: {reason}")),
                    Ok(()) if retired => {}
                    // A plan for a step already in force is too late; the first plan of a step wins.
                    // So is a plan for a step already over (live mode, after a missed plan).
                    Ok(()) if state.plan.as_ref().is_some_and(|p| plan.step <= p.step) || plan.step < state.step_in_progress || state.plans.contains_key(&plan.step) => state.stats.stale += 1,
                    Ok(()) => { state.plans.insert(plan.step, plan); }
                }
            }
            _ = shutdown.wait() => break,
        }
        // Reports first: the upper layer plans from them.
        while let Some(seq) = state.next_to_report() {
            if let Some(report) = state.report(seq) {
                reports.put(&report).await?;
                state.stats.reports += 1;
            }
        }
        while let Some(seq) = state.ready() {
            let batch = state.handle(seq);
            targets.put(&batch).await?;
            // Anything older than the tick just handled can never be used.
            state.snapshots.retain(|&s, _| s > seq);
            state.events.retain(|&s, _| s > seq);
        }
    }
    state.stats.rejected = rejections.snapshot();
    tracing::info!(
        region = state.config.region,
        ticks = state.stats.ticks,
        "region node down"
    );
    Ok(state.stats)
}
