//! The region node's logic, without I/O: messages in, messages to publish
//! out. The Zenoh loop of [`crate::run`] only feeds it.
//!
//! A tick goes through two gates. The first holds it until the tick, the
//! region's snapshot and the request events of that tick are in (the
//! [`Assembler`]); then its request counts are taken and, at the end of an
//! upper step, the step's report is published. The second holds an upper
//! tick whose plan is expected until the plan for the next step is in (in
//! live mode, only until a later tick has passed the first gate: the node
//! then goes on without it); then the tick's targets are computed and
//! published.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{Assembler, Next, Refused, Rejections, Slot};
use amod_city::City;
use amod_coverage_core::Coverage;
use amod_proto::v1::{
    self, RegionReport, RegionVehicles, RequestEvents, TargetBatch, Tick, TransferPlan,
};

use crate::plan::PlanInForce;
use crate::{NodeConfig, NodeError, NodeStats};

/// How many upper steps past the one in progress a plan may be for (the
/// planner publishes the plan of the next step).
const PLAN_STEPS_AHEAD: u64 = 6;

/// Plans held at most, waiting for their step.
const PLANS_HELD: usize = 8;

/// What the node has to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A region report, on `region/<r>/report`.
    Report(RegionReport),
    /// The targets of a tick, on `region/<r>/targets`.
    Targets(TargetBatch),
}

/// Everything a region node reacts to (admitted by its
/// [`amod_bus::Inbox`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A tick of the clock.
    Tick(Tick),
    /// The snapshot of the region's vehicles.
    Snapshot(RegionVehicles),
    /// A tick's request events.
    Events(RequestEvents),
    /// The upper layer's plan.
    Plan(TransferPlan),
}

/// The parts of one tick.
#[derive(Debug, Default)]
struct TickParts {
    tick: Option<Tick>,
    snapshot: Option<RegionVehicles>,
    events: Option<RequestEvents>,
}

impl Slot for TickParts {
    fn is_anchored(&self) -> bool {
        self.tick.is_some()
    }

    fn is_complete(&self) -> bool {
        self.tick.is_some() && self.snapshot.is_some() && self.events.is_some()
    }
}

/// The request counts of the upper step in progress.
#[derive(Debug, Clone, Copy, Default)]
struct StepCounts {
    from: u32,
    to: u32,
    answered: u32,
}

/// The region node of one region: feed it messages, publish what it returns.
#[derive(Debug)]
pub struct RegionNode {
    pub(crate) city: Arc<City>,
    pub(crate) config: NodeConfig,
    /// The nodes of this region.
    pub(crate) members: Vec<u32>,
    /// The nodes of every region, for transfers.
    pub(crate) regions: Vec<Vec<u32>>,
    pub(crate) coverage: Coverage,
    /// First gate: ticks waiting for their snapshot and events.
    incoming: Assembler<TickParts>,
    /// Second gate: counted ticks waiting for their targets (and plan).
    counted: BTreeMap<u64, (Tick, RegionVehicles)>,
    plans: BTreeMap<u64, TransferPlan>,
    counts: StepCounts,
    /// Whether `counts` cover every tick of the step in progress.
    counts_whole: bool,
    /// The upper step in progress (the one after the last upper tick handled).
    step_in_progress: u64,
    plan: Option<PlanInForce>,
    /// A warm-up-only node once the warm-up is over: silent for good.
    retired: bool,
    /// Whether a tick has been counted yet.
    counting: bool,
    /// The fleet never waits (the last tick said so): a lost message is
    /// lost for good, and the node acts with what it has.
    live: bool,
    pub(crate) rejections: Rejections,
    stats: NodeStats,
}

impl RegionNode {
    /// The node of `config.region` in `city`; its refusals are counted in
    /// `rejections` (shared with its subscriptions).
    pub fn new(
        city: Arc<City>,
        config: NodeConfig,
        rejections: Rejections,
    ) -> Result<Self, NodeError> {
        let regions = city.partition.count();
        if config.region as usize >= regions {
            return Err(NodeError::NoSuchRegion {
                region: config.region,
                regions,
            });
        }
        if !(config.radius_s.is_finite() && config.radius_s > 0.0) {
            return Err(NodeError::BadRadius(config.radius_s));
        }
        let members = city.partition.members();
        Ok(Self {
            members: members[config.region as usize].clone(),
            regions: members,
            coverage: Coverage::new(city.network.node_count()),
            city,
            config,
            incoming: Assembler::new(),
            counted: BTreeMap::new(),
            plans: BTreeMap::new(),
            counts: StepCounts::default(),
            counts_whole: false,
            step_in_progress: 0,
            plan: None,
            retired: false,
            counting: false,
            live: false,
            rejections,
            stats: NodeStats::default(),
        })
    }

    /// The region served.
    pub fn region(&self) -> u32 {
        self.config.region
    }

    /// The counters so far (refusals included).
    pub fn stats(&self) -> NodeStats {
        NodeStats {
            region: self.config.region,
            warmup_only: self.config.warmup_only,
            rejected: self.rejections.snapshot(),
            ..self.stats.clone()
        }
    }

    /// Takes one input in hand; returns what to publish.
    pub fn on_input(&mut self, input: Input) -> Vec<Output> {
        match input {
            Input::Tick(tick) => self.on_tick(tick),
            Input::Snapshot(snapshot) => self.on_snapshot(snapshot),
            Input::Events(events) => self.on_events(events),
            Input::Plan(plan) => self.on_plan(plan),
        }
    }

    /// A tick from the clock.
    pub fn on_tick(&mut self, tick: Tick) -> Vec<Output> {
        if self.config.warmup_only && !tick.warmup {
            if !self.retired {
                self.retired = true;
                tracing::info!(
                    region = self.config.region,
                    "warm-up over: the stand-in falls silent"
                );
                self.incoming.clear();
                self.counted.clear();
                self.plans.clear();
            }
            self.stats.after_warmup += 1;
            return Vec::new();
        }
        if self.retired {
            // A late warm-up tick (live mode): nothing to do any more.
            return Vec::new();
        }
        self.live = !tick.lockstep;
        match self.incoming.slot(tick.seq) {
            Ok(slot) => slot.tick = Some(tick),
            Err(refused) => self.refused("clock", refused),
        }
        self.drain()
    }

    /// The snapshot of the region's vehicles; vehicles it must not hold
    /// (an id above the fleet's size or named twice, a next node in another
    /// region) are dropped and counted, the others kept.
    pub fn on_snapshot(&mut self, mut snapshot: RegionVehicles) -> Vec<Output> {
        if let Err(reason) = self.check_snapshot(&snapshot) {
            self.reject(format!("region/{}/vehicles: {reason}", self.config.region));
            return Vec::new();
        }
        for reason in amod_city::snapshot_checks::drop_misfiled_vehicles(&self.city, &mut snapshot)
        {
            self.reject(format!("region/{}/vehicles: {reason}", self.config.region));
        }
        if self.retired {
            return Vec::new();
        }
        match self.incoming.slot(snapshot.tick_seq) {
            Ok(slot) => slot.snapshot = Some(snapshot),
            Err(refused) => {
                let part = format!("region/{}/vehicles", self.config.region);
                self.refused(&part, refused);
            }
        }
        self.drain()
    }

    /// The request events of a tick; events naming nodes outside the city
    /// are dropped (and counted), the others of the batch kept.
    pub fn on_events(&mut self, mut events: RequestEvents) -> Vec<Output> {
        if self.retired {
            return Vec::new();
        }
        if let Some(refused) = self.incoming.refuses(events.tick_seq) {
            self.refused("requests", refused);
            return Vec::new();
        }
        self.clean_events(&mut events);
        if let Ok(slot) = self.incoming.slot(events.tick_seq) {
            slot.events = Some(events);
        }
        self.drain()
    }

    /// A transfer plan of the upper layer. The first plan of a step wins; a
    /// plan for a step in force or over is too late.
    pub fn on_plan(&mut self, plan: TransferPlan) -> Vec<Output> {
        if plan.regions as usize != self.city.partition.count() {
            self.reject("plan: plan for another number of regions");
            return Vec::new();
        }
        if self.retired {
            return Vec::new();
        }
        let late = self.plan.as_ref().is_some_and(|p| plan.step <= p.step)
            || plan.step < self.step_in_progress
            || self.plans.contains_key(&plan.step);
        if late {
            self.stats.stale += 1;
            return Vec::new();
        }
        // A plan is for the next step; one far ahead is forged or from
        // another run, and however many come, few are held.
        let ahead =
            self.step_in_progress > 0 && plan.step - self.step_in_progress > PLAN_STEPS_AHEAD;
        if ahead || self.plans.len() >= PLANS_HELD {
            self.reject(if ahead {
                "plan: too far ahead of the node's step"
            } else {
                "plan: too many plans held"
            });
            return Vec::new();
        }
        self.plans.insert(plan.step, plan);
        self.drain()
    }

    /// Counts one refused message.
    pub fn reject(&self, reason: impl Into<String>) {
        self.rejections.count(reason);
    }

    /// A part the assembler would not take ([`Refused::count`]).
    fn refused(&mut self, part: &str, refused: Refused) {
        refused.count(part, &self.rejections, &mut self.stats.stale);
    }

    /// Everything that can be done now: reports first (the upper layer
    /// plans from them), then targets.
    fn drain(&mut self) -> Vec<Output> {
        let mut out = Vec::new();
        while let Some(next) = self.incoming.next(self.live) {
            match next {
                Next::Ready(seq, parts) => {
                    let (Some(tick), Some(snapshot), Some(events)) =
                        (parts.tick, parts.snapshot, parts.events)
                    else {
                        continue;
                    };
                    if let Some(report) = self.count(seq, &tick, &snapshot, &events) {
                        self.stats.reports += 1;
                        out.push(Output::Report(report));
                    }
                    self.counted.insert(seq, (tick, snapshot));
                }
                Next::GivenUp(_, parts) => self.lose(parts.tick.as_ref()),
                // A tick whose own message was lost (or that a stalled own
                // clock skipped): its counts are missing from the step, and
                // it may have ended one. Before the first count there is no
                // step to spoil (the first count decides on its own).
                Next::Unanchored(..) if self.counting => self.lose(None),
                Next::Unanchored(..) => {}
            }
        }
        while let Some(seq) = self.ready() {
            if let Some((tick, snapshot)) = self.counted.remove(&seq) {
                out.push(Output::Targets(self.targets(&tick, &snapshot)));
            }
        }
        out
    }

    /// A tick given up in live mode (a message of it was lost; `None`: the
    /// tick message itself, so whether it ended a step is unknown).
    fn lose(&mut self, tick: Option<&Tick>) {
        self.stats.skipped += 1;
        if tick.is_some_and(|t| t.upper_due) {
            // Its step's report is lost; the next step starts clean.
            self.counts = StepCounts::default();
            self.counts_whole = true;
            self.stats.reports_skipped += 1;
        } else {
            self.counts_whole = false;
        }
    }

    /// Takes the request counts of tick `seq`; at the end of an upper step,
    /// returns the step's report (published before any plan can exist).
    fn count(
        &mut self,
        seq: u64,
        tick: &Tick,
        snapshot: &RegionVehicles,
        events: &RequestEvents,
    ) -> Option<RegionReport> {
        if !self.counting {
            // The first tick of a run starts its first step; any other first
            // tick is in the middle of one (a node started late, or a
            // fleet without a clock, whose first tick ends a step).
            self.counting = true;
            self.counts_whole = seq == 1;
        }
        let network = &self.city.network;
        let region_of = &self.city.partition.region_of;
        let here = self.config.region;
        for e in &events.events {
            let (Some(o), Some(d)) = (network.index_of(e.origin), network.index_of(e.destination))
            else {
                continue;
            };
            let from_here = region_of[o as usize] == here;
            match v1::RequestEventKind::try_from(e.kind) {
                Ok(v1::RequestEventKind::Issued) => {
                    self.counts.from += u32::from(from_here);
                    self.counts.to += u32::from(region_of[d as usize] == here);
                }
                Ok(v1::RequestEventKind::Matched) => self.counts.answered += u32::from(from_here),
                _ => {}
            }
        }
        if !tick.upper_due {
            return None;
        }
        let empty = snapshot.vehicles.iter().filter(|v| v.is_empty()).count() as u32;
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
            epoch: snapshot.epoch,
        })
    }

    /// The oldest counted tick whose targets can be computed: at an upper
    /// step with a plan expected, once the plan for the next step is in, or
    /// once a later tick is counted: the plan is late or lost and the node
    /// acts without it (no plan: nobody transfers). In lockstep a later tick
    /// comes only when the fleet stopped waiting for this one (the planner
    /// is silent), so the region is not held up by it for good.
    fn ready(&self) -> Option<u64> {
        let (&seq, (tick, _)) = self.counted.iter().next()?;
        let waits_for_plan = tick.upper_due
            && self.config.plans(tick)
            && !self.plans.contains_key(&tick.upper_step.saturating_add(1));
        if waits_for_plan && self.incoming.released() == seq {
            return None;
        }
        Some(seq)
    }

    /// The targets of a counted tick: transfers of the plan in force, then
    /// coverage of the idle vehicles left.
    fn targets(&mut self, tick: &Tick, snapshot: &RegionVehicles) -> TargetBatch {
        let mut commands: Vec<Command> = Vec::new();
        if !self.config.plans(tick) {
            // Control without an upper layer (after a warm-up that had one).
            self.plan = None;
        }
        if tick.upper_due {
            let next_step = tick.upper_step.saturating_add(1);
            self.step_in_progress = next_step;
            let plan = self.plans.remove(&next_step);
            if plan.is_none() && self.config.plans(tick) {
                self.stats.plans_missed += 1;
                if !self.live {
                    // Lockstep: the fleet gave up waiting; live, a late
                    // plan is still carried out when it comes.
                    tracing::warn!(
                        region = self.config.region,
                        step = next_step,
                        "no plan for this step came from the upper layer (amod-deepc): nobody transfers"
                    );
                }
            }
            self.plan = plan
                .filter(|_| self.config.plans(tick))
                .map(|p| PlanInForce::of_region(&p, self.config.region));
            self.plans.retain(|&step, _| step > next_step);
            if let Some(plan) = &self.plan {
                commands.extend(self.start_transfers(tick, snapshot, plan));
            }
        } else if self.config.plans(tick)
            && self
                .plan
                .as_ref()
                .is_none_or(|p| p.step < self.step_in_progress)
            && let Some(late) = self.plans.remove(&self.step_in_progress)
        {
            // Live mode: the plan of the step in progress came after its
            // upper tick; it is in force from now.
            let plan = PlanInForce::of_region(&late, self.config.region);
            commands.extend(self.start_transfers(tick, snapshot, &plan));
            self.plan = Some(plan);
        }
        if let Some(plan) = &self.plan {
            commands.extend(self.newly_empty_transfers(tick, snapshot, plan, &commands));
        }
        if self.config.covers(tick) {
            let taken: Vec<u32> = commands.iter().map(|c| c.0).collect();
            commands.extend(self.coverage_targets(snapshot, &taken));
        }
        let network = &self.city.network;
        let targets = commands
            .into_iter()
            .map(|(vehicle_id, node, reason)| v1::Target {
                vehicle_id,
                node: network.node(node).osm_id,
                reason: reason as i32,
            })
            .collect();
        self.stats.ticks += 1;
        TargetBatch {
            tick_seq: tick.seq,
            region: self.config.region,
            targets,
            epoch: snapshot.epoch,
        }
    }

    /// City-level checks of a snapshot: its region and its nodes.
    fn check_snapshot(&self, snapshot: &RegionVehicles) -> Result<(), &'static str> {
        if snapshot.region != self.config.region {
            return Err("snapshot of another region");
        }
        if !amod_city::snapshot_checks::on_known_nodes(&self.city, &snapshot.vehicles) {
            return Err("unknown node");
        }
        Ok(())
    }

    /// Drops the events that name nodes outside the city (counted).
    fn clean_events(&self, events: &mut RequestEvents) {
        let network = &self.city.network;
        let before = events.events.len();
        events.events.retain(|e| {
            network.index_of(e.origin).is_some() && network.index_of(e.destination).is_some()
        });
        for _ in events.events.len()..before {
            self.reject("requests: event with an unknown node");
        }
    }
}

/// One checked command: vehicle id, dense node, reason.
pub(crate) type Command = (u32, u32, v1::TargetReason);
