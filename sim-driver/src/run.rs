//! `amod-sim run`: one simulation of a scenario under a policy, over Zenoh.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Session, Shutdown};
use amod_city::City;
use amod_sim_core::sim::uniform_fleet;
use amod_sim_core::{SimParams, Simulator};
use serde::Serialize;

use crate::fleet::{self, ClockMode, FleetConfig, FleetError, FleetStats, Progress};

/// The repositioning policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Serialize)]
pub enum Policy {
    /// No control: empty vehicles stay where they are.
    #[value(name = "none")]
    #[serde(rename = "none")]
    None,
    /// Coverage control inside each region (region nodes), no transfers.
    #[value(name = "lower")]
    #[serde(rename = "lower")]
    Lower,
    /// DeePC transfers between regions, no guidance inside them.
    #[value(name = "upper")]
    #[serde(rename = "upper")]
    Upper,
    /// The full hierarchy: DeePC transfers and coverage control.
    #[value(name = "upper+lower")]
    #[serde(rename = "upper+lower")]
    UpperLower,
    /// The LP baseline (Alonso-Mora et al. 2017).
    #[value(name = "lp")]
    #[serde(rename = "lp")]
    Lp,
    /// The data-collection policy: random transfer ratios every upper step
    /// (mostly staying) and coverage control.
    #[value(name = "random")]
    #[serde(rename = "random")]
    Random,
}

impl Policy {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Policy::None => "none",
            Policy::Lower => "lower",
            Policy::Upper => "upper",
            Policy::UpperLower => "upper+lower",
            Policy::Lp => "lp",
            Policy::Random => "random",
        }
    }

    /// The roles this policy runs on the bus: the one table of who runs what.
    pub fn roles(self) -> Roles {
        let regions = |coverage, expect_plan| {
            Some(RegionRole {
                coverage,
                expect_plan,
            })
        };
        let (region_nodes, planner, lp) = match self {
            Policy::None => (None, None, false),
            Policy::Lower => (regions(true, false), None, false),
            Policy::Upper => (regions(false, true), Some(PlannerRole::Deepc), false),
            Policy::UpperLower => (regions(true, true), Some(PlannerRole::Deepc), false),
            Policy::Lp => (None, None, true),
            Policy::Random => (regions(true, true), Some(PlannerRole::Random), false),
        };
        Roles {
            region_nodes,
            planner,
            lp,
        }
    }

    /// Region nodes whose answers the fleet waits for at every tick.
    pub fn expected_regions(self, regions: usize) -> Vec<u32> {
        match self.roles().region_nodes {
            Some(_) => (0..regions as u32).collect(),
            None => Vec::new(),
        }
    }

    /// Whether an upper-layer node plans every upper step.
    pub fn has_planner(self) -> bool {
        self.roles().planner.is_some()
    }

    /// Whether the policy plans with DeePC (and so needs collected data).
    pub fn uses_deepc(self) -> bool {
        self.roles().planner == Some(PlannerRole::Deepc)
    }
}

/// The roles a policy runs on the bus (besides the fleet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roles {
    /// One region node per region, doing this; `None`: no region nodes.
    pub region_nodes: Option<RegionRole>,
    /// The upper layer, if any.
    pub planner: Option<PlannerRole>,
    /// The LP baseline node.
    pub lp: bool,
}

/// What the region nodes of a policy do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegionRole {
    /// Coverage targets for the idle vehicles.
    pub coverage: bool,
    /// The upper layer's plan is awaited and carried out.
    pub expect_plan: bool,
}

/// How a policy's upper layer plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerRole {
    /// Random ratios (data collection).
    Random,
    /// DeePC.
    Deepc,
}

/// What controls the fleet during the warm-up that precedes the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
pub enum Warmup {
    /// The data-collection policy (random transfer ratios and coverage
    /// control), the same for every policy (docs/simulator.md, warm-up): every policy
    /// starts the window from the same fleet state, and DeePC's past is
    /// real data.
    #[default]
    #[value(name = "collection")]
    #[serde(rename = "collection")]
    Collection,
    /// Nothing: the fleet drifts uncontrolled until the window (targets of
    /// that time are ignored).
    #[value(name = "idle")]
    #[serde(rename = "idle")]
    Idle,
}

/// One run's settings besides the city.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// The policy.
    pub policy: Policy,
    /// The seed of the fleet and the requests.
    pub seed: u64,
    /// Fleet size (the scenario's unless overridden).
    pub vehicles: usize,
    /// Lockstep or live.
    pub mode: ClockMode,
    /// Deployment name on the bus.
    pub fleet: String,
    /// Longest wait for the nodes at start.
    pub startup_timeout: Duration,
    /// The forecast the fleet publishes.
    pub forecast: crate::fleet::Forecast,
    /// What controls the fleet during the warm-up.
    pub warmup: Warmup,
    /// Lockstep: a region node that does not answer stops the run (true:
    /// experiments), or its region goes uncontrolled and the run goes on,
    /// recorded in the report's `degraded` (false).
    pub strict: bool,
}

/// What a run prints with `--json`. Timing keys are `wall_s` and those
/// ending in `_ms` or `_us`; every other key is identical for the same
/// scenario, policy and seed.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// Policy name.
    pub policy: &'static str,
    /// Seed.
    pub seed: u64,
    /// Fleet size.
    pub vehicles: usize,
    /// What controlled the warm-up.
    pub warmup: Warmup,
    /// The headline figures of the window (their keys stand at this level
    /// in the JSON: `requests`, `answered`, `cancelled`, `answer_rate`,
    /// `mean_wait_s`, `rebalancing_km`, `vur`, `serving_share`,
    /// `cancelled_by_region`).
    #[serde(flatten)]
    pub summary: amod_sim_core::Summary,
    /// Requests issued in the window by origin region.
    pub requests_by_region: Vec<u64>,
    /// Inter-region relocations carried out (R × R).
    pub relocations: Vec<Vec<u64>>,
    /// `Σ_k u*_k` over the window's upper steps (R × R), when an embedded
    /// upper-layer node planned.
    pub sum_u: Option<Vec<Vec<f64>>>,
    /// The wire number of the run's upper step 0: 0, except without a
    /// published clock, where steps are numbered from the Unix epoch.
    #[serde(skip)]
    pub upper_step_offset: u64,
    /// Offered load of the window's requests.
    pub offered_load: f64,
    /// Invalid messages dropped.
    pub rejected_messages: u64,
    /// The same, by reason.
    pub rejected_by_reason: std::collections::BTreeMap<String, u64>,
    /// Valid messages for another tick, dropped.
    pub stale_messages: u64,
    /// Commands for vehicles no longer empty.
    pub stale_targets: u64,
    /// Commands applied.
    pub targets_applied: u64,
    /// Lockstep without `strict`: the nodes that did not answer, span by
    /// span (empty when every node answered every tick).
    pub degraded: Vec<crate::fleet::Degraded>,
    /// Refused messages by role (`fleet`, and the nodes embedded in this
    /// process: `region/<r>`, `deepc`, `lp`, warm-up stand-ins), then by
    /// reason; roles that refused nothing are left out. Nodes in other
    /// processes log theirs at exit.
    pub rejections: std::collections::BTreeMap<String, std::collections::BTreeMap<String, u64>>,
    /// Ticks published.
    pub ticks: u64,
    /// Warm-up, simulated seconds.
    pub warmup_s: f64,
    /// Evaluation window, simulated seconds.
    pub window_s: f64,
    /// Simulated time at the end.
    pub sim_end_s: f64,
    /// Wall time of the run (excluding the city's loading), seconds.
    pub wall_s: f64,
    /// Wall time of the warm-up.
    pub warmup_wall_ms: f64,
    /// Wall time spent publishing and waiting for answers.
    pub bus_ms: f64,
    /// Wall time spent simulating.
    pub simulate_ms: f64,
    /// Bus time per tick.
    pub bus_per_tick_us: f64,
    /// Loading the city.
    pub load_ms: f64,
    /// The embedded upper layer's plan latency over the window's upper
    /// steps (last region report in → plan published), when one planned.
    pub plan_latency_ms: Option<Latency>,
}

/// A latency's median and maximum, ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Latency {
    /// Median (the upper one of an even count).
    pub median: f64,
    /// Maximum.
    pub max: f64,
}

/// The end of a run: the scenario's horizon, and at least until every
/// request of the window is settled.
pub fn end_s(city: &City, params: &SimParams) -> f64 {
    city.scenario.horizon_s().max(params.settled_s())
}

/// A run ready to start: the simulator at time 0, the fleet node's
/// configuration (which callers may adjust, e.g. the expected nodes) and the
/// offered load of the request stream.
pub fn prepare(city: &Arc<City>, settings: &RunSettings) -> (Simulator, FleetConfig, f64) {
    let params = SimParams::from_scenario(&city.scenario);
    let requests = city.requests(settings.seed);
    let offered_load = city.offered_load(&requests, settings.vehicles);
    let fleet_nodes = uniform_fleet(city, settings.vehicles, settings.seed);
    let end = end_s(city, &params);
    let mut sim = Simulator::new(city.clone(), params, requests, &fleet_nodes);
    // A picture of the fleet in the middle of the window.
    let (w0, w1) = city.scenario.window();
    sim.set_snapshot_time(0.5 * (w0 + w1));
    let config = FleetConfig {
        fleet: settings.fleet.clone(),
        seed: settings.seed,
        mode: settings.mode,
        expected_regions: settings.policy.expected_regions(city.partition.count()),
        control_from_s: city.scenario.window().0,
        collection_warmup: settings.warmup == Warmup::Collection,
        expect_lp: settings.policy.roles().lp,
        end_s: end,
        startup_timeout: settings.startup_timeout,
        expect_planner: settings.policy.has_planner(),
        forecast: settings.forecast,
        strict: settings.strict,
    };
    (sim, config, offered_load)
}

/// Runs the fleet (with its simulator) on `session`. The nodes the policy
/// needs must already be running on the bus (embedded or external).
pub async fn run(
    session: &Session,
    city: Arc<City>,
    settings: &RunSettings,
    shutdown: Shutdown,
    progress: Progress<'_>,
) -> Result<(RunReport, Simulator), FleetError> {
    let (mut sim, config, offered_load) = prepare(&city, settings);
    let stats = fleet::run(session, &mut sim, &config, shutdown, progress).await?;
    Ok((report(&city, settings, &sim, &stats, offered_load), sim))
}

/// Assembles the report of a finished run.
pub fn report(
    city: &City,
    settings: &RunSettings,
    sim: &Simulator,
    stats: &FleetStats,
    offered_load: f64,
) -> RunReport {
    let summary = sim.metrics().summary();
    let ms = |d: Duration| d.as_secs_f64() * 1000.0;
    RunReport {
        scenario: city.scenario.name.clone(),
        policy: settings.policy.name(),
        seed: settings.seed,
        vehicles: settings.vehicles,
        warmup: settings.warmup,
        summary,
        requests_by_region: sim.metrics().requests_by_region.clone(),
        relocations: sim.metrics().relocations.clone(),
        offered_load,
        sum_u: None,
        upper_step_offset: stats.upper_step_offset,
        rejected_messages: stats.rejected.values().sum(),
        rejected_by_reason: stats.rejected.clone(),
        stale_messages: stats.stale_messages,
        stale_targets: stats.stale_targets,
        targets_applied: stats.targets_applied,
        // The fleet's own, then what the nodes told over the bus (an
        // embedded node's exact counts replace its own later).
        rejections: {
            let mut by_role = stats.remote_rejections.clone();
            if !stats.rejected.is_empty() {
                by_role.insert("fleet".to_owned(), stats.rejected.clone());
            }
            by_role
        },
        degraded: stats.degraded.clone(),
        ticks: stats.ticks,
        warmup_s: city.scenario.time.warmup_s,
        window_s: city.scenario.time.window_s,
        sim_end_s: sim.time_s(),
        wall_s: stats.wall.as_secs_f64(),
        warmup_wall_ms: ms(stats.warmup),
        bus_ms: ms(stats.bus),
        simulate_ms: ms(stats.simulate),
        bus_per_tick_us: if stats.ticks > 0 {
            stats.bus.as_secs_f64() * 1e6 / stats.ticks as f64
        } else {
            0.0
        },
        plan_latency_ms: None,
        load_ms: city.timings.load_ms
            + city.timings.apsp_ms
            + city.timings.regions_ms
            + city.timings.demand_ms,
    }
}

/// Writes the time series of a run as CSV files into `dir`:
/// `empty_by_region.csv` (empty vehicles per region per minute) and
/// `states.csv` (vehicles per state per minute). Minutes count from the
/// start of the evaluation window (negative during the warm-up).
pub fn write_series(dir: &Path, sim: &Simulator) -> std::io::Result<()> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let window_start = sim.params().window.0;
    let regions = sim.city().partition.count();
    let mut empty = String::from("minute,in_window");
    for r in 0..regions {
        let _ = write!(empty, ",region_{r}");
    }
    empty.push_str(",total\n");
    let mut states = String::from("minute,in_window,idle,relocating,to_pickup,occupied\n");
    let (w0, w1) = sim.params().window;
    for s in sim.samples() {
        let minute = (s.time_s - window_start) / 60.0;
        let in_window = u8::from(s.time_s >= w0 && s.time_s < w1);
        let _ = write!(empty, "{minute},{in_window}");
        for e in &s.empty_by_region {
            let _ = write!(empty, ",{e}");
        }
        let _ = writeln!(empty, ",{}", s.empty_by_region.iter().sum::<u32>());
        let _ = writeln!(
            states,
            "{minute},{in_window},{},{},{},{}",
            s.idle, s.relocating, s.to_pickup, s.occupied
        );
    }
    std::fs::write(dir.join("empty_by_region.csv"), empty)?;
    std::fs::write(dir.join("states.csv"), states)
}

/// Whether the plan for wire step `step` is for an upper step inside the
/// evaluation window; `offset` is the wire number of the run's step 0.
fn in_window(city: &City, step: u64, offset: u64) -> bool {
    let Some(step) = step.checked_sub(offset + 1) else {
        return false;
    };
    let (w0, w1) = city.scenario.window();
    let start = step as f64 * city.scenario.upper.step_s;
    start >= w0 && start < w1
}

/// `Σ_k u*_k` over the upper steps inside the evaluation window; the log's
/// steps are wire numbers, `offset` that of the run's step 0.
pub fn sum_u(city: &City, log: &[amod_deepc::PlanRecord], offset: u64) -> Vec<Vec<f64>> {
    let r = city.partition.count();
    let mut sum = vec![vec![0.0; r]; r];
    for record in log {
        if in_window(city, record.step, offset) && record.optimum.len() == r * r {
            for (k, u) in record.optimum.iter().enumerate() {
                sum[k / r][k % r] += u;
            }
        }
    }
    sum
}

/// The latency of the plans for the window's upper steps, from the
/// planner's `(step, µs)` record; `None` without any.
pub fn plan_latency(city: &City, latencies: &[(u64, u64)], offset: u64) -> Option<Latency> {
    let mut ms: Vec<f64> = latencies
        .iter()
        .filter(|&&(step, _)| in_window(city, step, offset))
        .map(|&(_, us)| us as f64 / 1000.0)
        .collect();
    ms.sort_unstable_by(f64::total_cmp);
    Some(Latency {
        median: *ms.get(ms.len() / 2)?,
        max: *ms.last()?,
    })
}
