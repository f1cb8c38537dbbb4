//! The fleet as a Zenoh node: the bus adapter around the simulator core.
//!
//! At every lower-layer tick (T_l) it publishes, in this order, the vehicle
//! snapshot of every region (`region/<r>/vehicles`), the request events since
//! the previous tick (`requests`) and the tick itself (`clock`); every message
//! carries the tick's sequence number, so a node acts on a tick once it holds
//! the tick and its snapshot, whatever order they arrive in. In **lockstep**
//! mode it then waits for the targets of every expected region node for that
//! tick (a timeout stops the run with an error naming the silent node) and
//! applies them in region order, so the result does not depend on arrival
//! order; in **live** mode it never waits and applies the latest targets of
//! each region as they come, pacing simulated time against the wall clock.
//!
//! With a collection warm-up ([`FleetConfig::collection_warmup`]) the ticks
//! before the evaluation window carry `warmup = true`: every region node and
//! an upper-layer node then act as the data-collection policy and the fleet
//! applies their targets, so every policy starts the window from the same
//! fleet state and the upper layer's past is real data.
//!
//! The crate: [`config`](FleetConfig) (what the node is told), `wire` (every
//! simulator ↔ wire conversion), `forecast`, `startup` (waiting for the
//! nodes, numbering the ticks), `answers` (gathering and applying targets)
//! and the run itself, a `FleetLoop` of named phases.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use amod_bus::{Session, Shutdown, WallClock};
use amod_proto::Keys;
use amod_proto::keys::Role;
use amod_proto::v1;
use amod_sim_core::Simulator;

mod answers;
mod bus;
mod collector;
mod config;
pub mod forecast;
mod startup;
pub mod wire;

pub use config::{ClockMode, Degraded, FleetConfig, FleetError, FleetStats, Forecast, Progress};
pub use forecast::{noisy_forecast, oracle_forecast};
pub use wire::snapshots;

use crate::bus::Bus;
use crate::startup::Numbering;

/// Runs the fleet node until `config.end_s`: the simulator is driven tick by
/// tick and talks to the nodes only over `session`.
pub async fn run(
    session: &Session,
    sim: &mut Simulator,
    config: &FleetConfig,
    mut shutdown: Shutdown,
    progress: Progress<'_>,
) -> Result<FleetStats, FleetError> {
    let started = Instant::now();
    let keys = Keys::new(&config.fleet)?;
    let regions = sim.city().partition.count();
    let mut expected = config.expected_regions.clone();
    expected.sort_unstable();
    expected.dedup();
    if expected.len() != config.expected_regions.len()
        || expected.iter().any(|&r| r as usize >= regions)
    {
        return Err(FleetError::BadExpectation(config.expected_regions.clone()));
    }
    let epoch = amod_bus::new_epoch();
    let mut bus = Bus::new(
        session,
        keys.clone(),
        epoch,
        regions,
        config.forecast,
        config.expect_lp,
    )
    .await?;
    // One token per run: a run still alive under this name (or one killed
    // less than a liveliness lease ago) is waited for, since the nodes
    // serve it until then.
    let own_token = keys.alive(Role::Fleet, &format!("sim-{epoch}"));
    let _token = amod_bus::declare_alive(session, own_token.clone()).await?;
    startup::wait_for_other_fleets(session, &keys, &own_token, config, &mut shutdown).await?;
    startup::wait_for_nodes(session, &keys, config, regions, &mut shutdown).await?;
    // The nodes are there: their tokens' arrivals, queued since the
    // watches began, are no news (a region's would publish its first tick
    // to it twice).
    bus.forget_arrivals();
    let city = sim.city().clone();
    let scenario = &city.scenario;
    // Without a clock of its own on the wire, the fleet numbers its ticks
    // like the nodes' wall clocks: it starts at an upper-step boundary of
    // theirs, and its tick seq is that clock's.
    let wall_clock = config
        .mode
        .wall_clock(scenario, config.seed)
        .map_err(|e| FleetError::NoClock(e.to_string()))?;
    if wall_clock.is_some() && config.collection_warmup {
        return Err(FleetError::NoClock(
            "nodes on their own clocks cannot be told that a warm-up is in progress: use an idle warm-up".into(),
        ));
    }
    let numbering = match &wall_clock {
        Some(clock) => Numbering::of_wall_clock(clock, epoch, &mut shutdown).await?,
        None => Numbering::own(scenario.tick_rule(), epoch),
    };
    let mut fleet = FleetLoop {
        tick_s: scenario.lower.step_s,
        all_regions: (0..regions as u32).collect(),
        sim,
        config,
        bus,
        stats: FleetStats {
            upper_step_offset: numbering.upper_base(),
            ..FleetStats::default()
        },
        numbering,
        wall_clock,
        last_applied: BTreeMap::new(),
        started,
        wall_start: Instant::now(),
        sim_start: 0.0,
        warmup_done: false,
    };
    fleet.sim_start = fleet.sim.time_s();
    let mut n = 0u64;
    while fleet.sim.time_s() < config.end_s - 1e-9 {
        if shutdown.is_triggered() {
            return Err(fleet.interrupted());
        }
        n += 1;
        fleet.tick(n, &mut shutdown).await?;
        fleet.advance(n);
        progress(fleet.sim.time_s(), config.end_s);
        fleet.pace(n, &mut shutdown).await?;
    }
    Ok(fleet.finish())
}

/// The fleet node during a run.
struct FleetLoop<'a> {
    sim: &'a mut Simulator,
    config: &'a FleetConfig,
    bus: Bus,
    stats: FleetStats,
    numbering: Numbering,
    /// The nodes' own clock, when the fleet publishes none.
    wall_clock: Option<WallClock>,
    /// Live mode: the last tick applied of each region.
    last_applied: BTreeMap<u32, u64>,
    all_regions: Vec<u32>,
    /// T_l, seconds.
    tick_s: f64,
    started: Instant,
    wall_start: Instant,
    sim_start: f64,
    warmup_done: bool,
}

impl FleetLoop<'_> {
    /// Tick `n` of the run: publish it, then gather and apply the answers.
    async fn tick(&mut self, n: u64, shutdown: &mut Shutdown) -> Result<(), FleetError> {
        if !self.warmup_done && self.sim.time_s() >= self.sim.params().window.0 {
            self.stats.warmup = self.started.elapsed();
            self.warmup_done = true;
        }
        let config = self.config;
        let controlled = self.sim.time_s() >= config.control_from_s - 1e-9;
        let warmup = config.collection_warmup && !controlled;
        // The last tick: the next one would be at or after the end.
        let last = self.sim_start + n as f64 * self.tick_s >= config.end_s - 1e-9;
        let tick = self
            .numbering
            .tick(n, self.sim.time_s(), config, warmup, last);
        let bus_start = Instant::now();
        self.publish(&tick).await?;
        let applied = controlled || warmup;
        if applied && self.bus.first_controlled == u64::MAX {
            self.bus.first_controlled = tick.seq;
        }
        if controlled && self.bus.first_window == u64::MAX {
            self.bus.first_window = tick.seq;
        }
        self.region_answers(&tick, warmup, applied, shutdown)
            .await?;
        let planner_changes = self.bus.planner_changes();
        if config.expect_planner && applied {
            answers::track_planner(&mut self.stats, planner_changes, tick.seq);
        }
        // The LP node answers every tick outside a collection warm-up.
        if config.expect_lp && !warmup {
            self.lp_answer(&tick, controlled, shutdown).await?;
        }
        self.bus.take_remote_counts();
        self.stats.bus += bus_start.elapsed();
        self.stats.ticks += 1;
        Ok(())
    }

    /// Publishes the tick's snapshots and events, and the tick itself (with
    /// the forecast) unless the nodes keep their own clocks.
    async fn publish(&mut self, tick: &v1::Tick) -> Result<(), FleetError> {
        let with_clock = self.wall_clock.is_none();
        Ok(self.bus.publish_tick(self.sim, tick, with_clock).await?)
    }

    /// The region nodes' answers: awaited in lockstep (also before control
    /// starts, when they are ignored: nodes never fall behind), taken as
    /// they come in live mode.
    async fn region_answers(
        &mut self,
        tick: &v1::Tick,
        warmup: bool,
        applied: bool,
        shutdown: &mut Shutdown,
    ) -> Result<(), FleetError> {
        // Whose answers count at this tick.
        let expected: &[u32] = if warmup {
            &self.all_regions
        } else {
            &self.config.expected_regions
        };
        match self.config.mode {
            ClockMode::Lockstep { answer_timeout } if !expected.is_empty() => {
                let answers = answers::await_regions(
                    &mut self.bus,
                    self.sim,
                    expected,
                    tick,
                    answers::Wait {
                        timeout: answer_timeout,
                        strict: self.config.strict,
                    },
                    shutdown,
                    &mut self.stats,
                )
                .await?;
                if applied {
                    for (&region, commands) in &answers {
                        answers::apply(self.sim, Some(region), commands, &mut self.stats);
                    }
                }
            }
            // Nobody is expected: anything that comes is ignored.
            ClockMode::Lockstep { .. } => while self.bus.targets.try_recv().is_some() {},
            ClockMode::Live { .. } => {
                answers::take_live_regions(
                    &mut self.bus,
                    self.sim,
                    tick,
                    expected,
                    applied,
                    &mut self.last_applied,
                    &mut self.stats,
                )
                .await
            }
        }
        Ok(())
    }

    /// The LP node's answer: applied when `controlled`.
    async fn lp_answer(
        &mut self,
        tick: &v1::Tick,
        controlled: bool,
        shutdown: &mut Shutdown,
    ) -> Result<(), FleetError> {
        let timeout = match self.config.mode {
            ClockMode::Lockstep { answer_timeout } => Some(answer_timeout),
            ClockMode::Live { .. } => None,
        };
        let latest = answers::lp_answer(
            &mut self.bus,
            self.sim,
            tick,
            timeout,
            shutdown,
            &mut self.stats,
        )
        .await?;
        if controlled && let Some(commands) = latest {
            answers::apply(self.sim, None, &commands, &mut self.stats);
        }
        Ok(())
    }

    /// Simulates until tick `n + 1` (or the end).
    fn advance(&mut self, n: u64) {
        let started = Instant::now();
        // Tick n + 1 is at sim_start + n · T_l exactly (no drift from rounding).
        let next = (self.sim_start + n as f64 * self.tick_s).min(self.config.end_s);
        self.sim.advance_to(next);
        self.stats.simulate += started.elapsed();
    }

    /// Live mode: waits until tick `n + 1` is due.
    async fn pace(&self, n: u64, shutdown: &mut Shutdown) -> Result<(), FleetError> {
        let ClockMode::Live { speed, .. } = self.config.mode else {
            return Ok(());
        };
        // Without a published clock, the next tick is due when the nodes'
        // wall clocks say so (the system clock, not this process's
        // monotonic one, so that the two never drift apart).
        let due = match &self.wall_clock {
            Some(clock) => {
                let wait =
                    clock.due_unix_s(self.numbering.timeline.nth(n + 1)) - amod_bus::unix_now_s();
                Instant::now() + Duration::from_secs_f64(wait.max(0.0))
            }
            None => {
                self.wall_start
                    + Duration::from_secs_f64((self.sim.time_s() - self.sim_start) / speed)
            }
        };
        tokio::select! {
            _ = tokio::time::sleep_until(due.into()) => Ok(()),
            _ = shutdown.wait() => Err(self.interrupted()),
        }
    }

    fn interrupted(&self) -> FleetError {
        FleetError::Interrupted {
            sim_time_s: self.sim.time_s(),
        }
    }

    /// The run's counters.
    fn finish(mut self) -> FleetStats {
        if !self.warmup_done {
            self.stats.warmup = self.started.elapsed();
        }
        self.bus.take_remote_counts();
        self.stats.remote_rejections = std::mem::take(&mut self.bus.remote_counts);
        self.stats.rejected = self.bus.rejections.snapshot();
        self.stats.wall = self.started.elapsed();
        self.stats
    }
}
