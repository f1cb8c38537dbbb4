//! What the fleet node is told, what it counts, and why it stops.

use std::collections::BTreeMap;
use std::time::Duration;

use amod_bus::{BusError, ClockError, WallClock};
use amod_proto::KeyError;

/// How the fleet's clock relates to the nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// Wait at every tick for every expected answer, at most `answer_timeout`.
    Lockstep {
        /// Longest wait for one tick's answers.
        answer_timeout: Duration,
    },
    /// Never wait; run `speed` simulated seconds per wall second.
    Live {
        /// Simulated seconds per wall-clock second.
        speed: f64,
        /// Publish the clock (and the forecast). Without, the fleet behaves
        /// like a real fleet: the nodes act on their own wall clocks
        /// ([`amod_bus::WallClock`] of the same speed), the fleet starts at
        /// an upper-step boundary of that clock and numbers its snapshots and
        /// request events with its tick numbers.
        publish_clock: bool,
    },
}

impl ClockMode {
    /// The nodes' own clock when the fleet publishes none (live mode
    /// without a clock): the scenario's T_l and T_u at the fleet's speed,
    /// carrying `seed`; an error when those make no clock.
    pub fn wall_clock(
        &self,
        scenario: &amod_city::Scenario,
        seed: u64,
    ) -> Result<Option<WallClock>, ClockError> {
        match *self {
            ClockMode::Live {
                speed,
                publish_clock: false,
            } => {
                WallClock::new(scenario.lower.step_s, scenario.upper.step_s, speed, seed).map(Some)
            }
            _ => Ok(None),
        }
    }
}

/// What the fleet node needs besides the simulator.
#[derive(Debug, Clone)]
pub struct FleetConfig {
    /// The deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// The run's seed, carried on every tick.
    pub seed: u64,
    /// Lockstep or live.
    pub mode: ClockMode,
    /// Region nodes whose targets are expected at every tick under control.
    pub expected_regions: Vec<u32>,
    /// The policy under test controls the fleet from this simulated time on
    /// (the start of the evaluation window).
    pub control_from_s: f64,
    /// Before `control_from_s`, the data-collection policy controls the
    /// fleet (docs/simulator.md, warm-up): ticks carry `warmup = true`, every region node
    /// is awaited and its targets applied, and an upper-layer node must run.
    /// Without it, the fleet runs uncontrolled until `control_from_s` and the
    /// answers of that time (awaited in lockstep) are ignored.
    pub collection_warmup: bool,
    /// An LP node answers every tick under control (on `lp/targets`); its
    /// targets are applied after the region nodes'.
    pub expect_lp: bool,
    /// End of the run, simulated seconds.
    pub end_s: f64,
    /// Longest wait for the expected nodes' liveliness tokens at start.
    pub startup_timeout: Duration,
    /// An upper-layer node must be running too (its token is awaited).
    pub expect_planner: bool,
    /// The forecast the fleet publishes at every upper step.
    pub forecast: Forecast,
    /// Lockstep: a region node that does not answer a tick within the
    /// timeout stops the run with an error naming it (experiments want
    /// that). Without, the fleet goes on with that region uncontrolled,
    /// records it in [`FleetStats::degraded`], no longer waits for it, and
    /// takes it back as soon as it answers a tick again.
    pub strict: bool,
}

/// A span of ticks during which a node was away or did not answer, and its
/// role was carried out degraded (a region uncontrolled) where it did not.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Degraded {
    /// The role, e.g. `region/3`.
    pub role: String,
    /// The first tick it did not answer, or (lockstep) during which it went
    /// away.
    pub from_tick: u64,
    /// The last tick of the span: the last it did not answer, or (lockstep)
    /// `from_tick` for a node that went away and came back in time to
    /// answer that tick (`None`: until the end of the run).
    pub to_tick: Option<u64>,
    /// Ticks it did not answer in the span (0: away, but no tick missed).
    pub ticks: u64,
}

/// The demand forecast the fleet publishes (as the oracle forecaster).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Forecast {
    /// The true future counts.
    #[default]
    Oracle,
    /// The true counts plus Gaussian noise on each origin–destination region
    /// cell at this signal-to-noise ratio (dB), clipped at 0, then summed to
    /// `w^O` and `w^D` (so `Σ w^O = Σ w^D` still holds); redrawn at every step.
    Noisy {
        /// SNR, dB.
        snr_db: f64,
    },
}

/// Why a fleet run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// An expected node did not answer a tick in time.
    #[error(
        "region node {region} did not answer tick {tick} (sim time {sim_time_s} s) within {timeout:?}: nothing valid arrived on {key}"
    )]
    Silent {
        /// The region whose node was silent.
        region: u32,
        /// The tick's sequence number.
        tick: u64,
        /// Its simulated time.
        sim_time_s: f64,
        /// How long the fleet waited.
        timeout: Duration,
        /// The key it should answer on.
        key: String,
    },
    /// The LP node did not answer a tick in time.
    #[error(
        "the LP node did not answer tick {tick} (sim time {sim_time_s} s) within {timeout:?}: nothing valid arrived on {key}"
    )]
    LpSilent {
        /// The tick's sequence number.
        tick: u64,
        /// Its simulated time.
        sim_time_s: f64,
        /// How long the fleet waited.
        timeout: Duration,
        /// The key it should answer on.
        key: String,
    },
    /// The LP node never declared its liveliness token.
    #[error("the LP node is not running: no liveliness token on {pattern} after {timeout:?}")]
    LpNotRunning {
        /// The liveliness key pattern.
        pattern: String,
        /// How long the fleet waited.
        timeout: Duration,
    },
    /// Expected nodes never declared their liveliness token.
    #[error(
        "region nodes {missing:?} are not running: no liveliness token on {pattern} after {timeout:?}"
    )]
    NotRunning {
        /// The regions missing.
        missing: Vec<u32>,
        /// The liveliness key pattern.
        pattern: String,
        /// How long the fleet waited.
        timeout: Duration,
    },
    /// Live mode without a published clock cannot be had.
    #[error("live mode without a clock: {0}")]
    NoClock(String),
    /// The upper-layer node never declared its liveliness token.
    #[error(
        "the upper-layer node is not running: no liveliness token on {pattern} after {timeout:?}"
    )]
    PlannerNotRunning {
        /// The liveliness key pattern.
        pattern: String,
        /// How long the fleet waited.
        timeout: Duration,
    },
    /// Another fleet's run under the same name did not end in time.
    #[error(
        "another fleet is running under this name: its liveliness token {tokens:?} is still there after {timeout:?} (give each fleet its own --fleet name)"
    )]
    AnotherFleet {
        /// The other fleets' tokens.
        tokens: Vec<String>,
        /// How long the fleet waited.
        timeout: Duration,
    },
    /// The expected region nodes repeat or name regions the city lacks.
    #[error("expected region nodes {0:?} repeat or name regions the city does not have")]
    BadExpectation(Vec<u32>),
    /// A shutdown signal arrived.
    #[error("interrupted at simulated time {sim_time_s:.0} s")]
    Interrupted {
        /// Where the run stopped.
        sim_time_s: f64,
    },
}

impl Degraded {
    /// The role of region `region`'s node.
    pub fn region_role(region: u32) -> String {
        format!("region/{region}")
    }
}

impl FleetStats {
    /// The open span (no `to_tick` yet) of region `region`'s node, if it is
    /// degraded now.
    pub(crate) fn open_span(&mut self, region: u32) -> Option<&mut Degraded> {
        let role = Degraded::region_role(region);
        self.degraded
            .iter_mut()
            .find(|d| d.role == role && d.to_tick.is_none())
    }
}

impl FleetError {
    /// Whether the run stopped on a shutdown signal.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, FleetError::Interrupted { .. })
    }
}

/// Bus-side counters of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetStats {
    /// Ticks published.
    pub ticks: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// What the nodes told they refused in this run, by role in the report
    /// (`region/<r>`, `deepc`, `lp`), then by reason.
    pub remote_rejections: BTreeMap<String, BTreeMap<String, u64>>,
    /// Valid messages that came too late or for another tick.
    pub stale_messages: u64,
    /// Commands for vehicles that were no longer empty.
    pub stale_targets: u64,
    /// Commands applied.
    pub targets_applied: u64,
    /// Wall time spent publishing and waiting for answers.
    pub bus: Duration,
    /// Wall time spent simulating.
    pub simulate: Duration,
    /// Wall time until the evaluation window began.
    pub warmup: Duration,
    /// Whole run.
    pub wall: Duration,
    /// The wire number of the run's upper step 0 (0 with a published clock;
    /// without, steps are numbered from the Unix epoch).
    pub upper_step_offset: u64,
    /// Nodes that did not answer in lockstep (not strict), span by span.
    pub degraded: Vec<Degraded>,
}

/// A progress callback: simulated time and the end.
pub type Progress<'a> = &'a mut (dyn FnMut(f64, f64) + Send);
