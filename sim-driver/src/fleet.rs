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

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use amod_bus::{
    BusError, ClockError, Publisher, Rejections, Session, Shutdown, Subscription, WallClock,
};
use amod_proto::keys::Role;
use amod_proto::v1::{self, TargetBatch};
use amod_proto::{KeyError, Keys};
use amod_sim_core::{RequestEventKind, Simulator, Status, TargetReason};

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
    /// fleet (DESIGN.md §5): ticks carry `warmup = true`, every region node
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
        /// The region.
        region: u32,
        /// The tick's sequence number.
        tick: u64,
        /// Its simulated time.
        sim_time_s: f64,
        /// The wait.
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
        /// The wait.
        timeout: Duration,
        /// The key it should answer on.
        key: String,
    },
    /// The LP node never declared its liveliness token.
    #[error("the LP node is not running: no liveliness token on {pattern} after {timeout:?}")]
    LpNotRunning {
        /// The liveliness key pattern.
        pattern: String,
        /// The wait.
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
        /// The wait.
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
        /// The wait.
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

/// Bus-side counters of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetStats {
    /// Ticks published.
    pub ticks: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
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
}

/// A progress callback: simulated time and the end.
pub type Progress<'a> = &'a mut (dyn FnMut(f64, f64) + Send);

fn status(s: Status) -> v1::VehicleStatus {
    match s {
        // Driving to a coverage target is staying in the region: idle, as
        // the paper counts it, and a generator of the next coverage tick.
        Status::Idle | Status::Relocating(TargetReason::Coverage) => v1::VehicleStatus::Idle,
        Status::Relocating(_) => v1::VehicleStatus::Relocating,
        Status::ToPickup => v1::VehicleStatus::ToPickup,
        Status::Occupied => v1::VehicleStatus::Occupied,
    }
}

fn event_kind(k: RequestEventKind) -> v1::RequestEventKind {
    match k {
        RequestEventKind::Issued => v1::RequestEventKind::Issued,
        RequestEventKind::Matched => v1::RequestEventKind::Matched,
        RequestEventKind::PickedUp => v1::RequestEventKind::PickedUp,
        RequestEventKind::Cancelled => v1::RequestEventKind::Cancelled,
    }
}

fn millis(seconds: f64) -> u64 {
    (seconds * 1000.0).round().max(0.0) as u64
}

/// One command: vehicle index, node index, reason (`None`: stop).
type Command = (usize, u32, Option<TargetReason>);
/// The commands of one batch.
type Commands = Vec<Command>;

/// The snapshots of every region at this instant.
pub fn snapshots(sim: &Simulator, tick_seq: u64) -> Vec<v1::RegionVehicles> {
    let city = sim.city();
    let osm = |node: u32| city.network.node(node).osm_id;
    let mut out: Vec<v1::RegionVehicles> = (0..city.partition.count() as u32)
        .map(|region| v1::RegionVehicles {
            tick_seq,
            region,
            vehicles: Vec::new(),
        })
        .collect();
    for (i, v) in sim.vehicles().iter().enumerate() {
        let region = sim.region_of_vehicle(i) as usize;
        out[region].vehicles.push(v1::VehicleState {
            id: i as u32 + 1,
            node: osm(v.at),
            next_node: osm(v.next),
            eta_s: v.remaining_s(),
            status: status(v.status) as i32,
            newly_empty: v.newly_empty,
            target_node: if v.destination == amod_sim_core::vehicle::NO_NODE {
                0
            } else {
                osm(v.destination)
            },
        });
    }
    out
}

/// The true request counts of upper steps `first..first + N` by origin and
/// destination region (step k covers `[(k − 1)·T_u, k·T_u)`).
pub fn oracle_forecast(sim: &Simulator, first: u64) -> v1::DemandForecast {
    let n = sim.city().scenario.upper.horizon;
    forecast_from_cells(sim, first, &od_cells(sim, first, n))
}

/// A forecast from `N × R × R` origin–destination cells: `w^O` their row
/// sums, `w^D` their column sums (so both count the same requests).
fn forecast_from_cells(sim: &Simulator, first: u64, cells: &[f64]) -> v1::DemandForecast {
    let r = sim.city().partition.count();
    let n = cells.len() / (r * r);
    let mut from = vec![0.0; n * r];
    let mut to = vec![0.0; n * r];
    for (k, &x) in cells.iter().enumerate() {
        let (i, o, d) = (k / (r * r), (k / r) % r, k % r);
        from[i * r + o] += x;
        to[i * r + d] += x;
    }
    v1::DemandForecast {
        step: first,
        regions: r as u32,
        horizon: n as u32,
        requests_from: from,
        requests_to: to,
    }
}

/// The true requests of steps `first..first + N` by (origin, destination)
/// region cell: `N × R × R`.
fn od_cells(sim: &Simulator, first: u64, steps: usize) -> Vec<f64> {
    let city = sim.city();
    let r = city.partition.count();
    let step_s = city.scenario.upper.step_s;
    let start = (first.max(1) - 1) as f64 * step_s;
    let mut cells = vec![0.0; steps * r * r];
    let requests = sim.requests();
    let begin = requests.partition_point(|q| q.issue_s < start);
    for q in &requests[begin..] {
        let i = ((q.issue_s - start) / step_s) as usize;
        if i >= steps {
            break;
        }
        let o = city.partition.region_of[q.origin as usize] as usize;
        let d = city.partition.region_of[q.destination as usize] as usize;
        cells[i * r * r + o * r + d] += 1.0;
    }
    cells
}

/// The oracle forecast with Gaussian noise on each OD cell (see
/// [`Forecast::Noisy`]): as the paper defines the SNR,
/// `SNR = 10 log10(Σ_IJ var(w̃^IJ) / σ²)`, σ² is the sum over the R × R OD
/// cells of each cell's variance over the evaluation window's steps,
/// divided by `10^(SNR/10)`.
pub fn noisy_forecast(sim: &Simulator, first: u64, snr_db: f64, seed: u64) -> v1::DemandForecast {
    use rand_distr::{Distribution, Normal};
    let city = sim.city();
    let r = city.partition.count();
    let n = city.scenario.upper.horizon;
    let step_s = city.scenario.upper.step_s;
    let (w0, w1) = city.scenario.window();
    let first_window = (w0 / step_s).round() as u64 + 1;
    let window_steps = ((w1 - w0) / step_s).round().max(1.0) as usize;
    let history = od_cells(sim, first_window, window_steps);
    let cells = r * r;
    let mut variance_sum = 0.0;
    for c in 0..cells {
        let values: Vec<f64> = (0..window_steps).map(|k| history[k * cells + c]).collect();
        let mean = values.iter().sum::<f64>() / window_steps as f64;
        variance_sum +=
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / window_steps as f64;
    }
    let sigma = (variance_sum / 10f64.powf(snr_db / 10.0)).sqrt();
    let mut rng = amod_city::rng::stream(seed, &format!("forecast-noise/{first}"));
    let mut cells = od_cells(sim, first, n);
    if let Ok(noise) = Normal::new(0.0, sigma.max(0.0)) {
        for x in &mut cells {
            *x = (*x + noise.sample(&mut rng)).max(0.0);
        }
    }
    forecast_from_cells(sim, first, &cells)
}

/// Checks the city-level facts of a batch (its region, its vehicles, its
/// nodes) and turns it into dense commands.
/// `region` is `None` for the LP node's batches (fleet-wide).
fn city_check(
    sim: &Simulator,
    region: Option<u32>,
    batch: &TargetBatch,
) -> Result<Commands, &'static str> {
    if let Some(region) = region {
        if batch.region != region {
            return Err("region differs from its key");
        }
        if region as usize >= sim.city().partition.count() {
            return Err("unknown region");
        }
    }
    let vehicles = sim.vehicles().len();
    batch
        .targets
        .iter()
        .map(|t| {
            let vehicle = t.vehicle_id as usize;
            if vehicle == 0 || vehicle > vehicles {
                return Err("unknown vehicle");
            }
            let node = sim.city().network.index_of(t.node).ok_or("unknown node")?;
            let reason = match v1::TargetReason::try_from(t.reason) {
                Ok(v1::TargetReason::Relocate) => Some(TargetReason::Transfer),
                Ok(v1::TargetReason::Coverage) => Some(TargetReason::Coverage),
                Ok(v1::TargetReason::Lp) => Some(TargetReason::Lp),
                Ok(v1::TargetReason::Stay) => None,
                _ => return Err("unknown reason"),
            };
            Ok((vehicle - 1, node, reason))
        })
        .collect()
}

struct Bus {
    keys: Keys,
    clock: Publisher,
    forecast: Publisher,
    forecast_mode: Forecast,
    requests: Publisher,
    regions: Vec<Publisher>,
    targets: Subscription<TargetBatch>,
    lp_targets: Subscription<TargetBatch>,
    rejections: Rejections,
    /// Live mode: the first tick under control; answers to earlier ticks
    /// trail in and are ignored without counting (their number depends on
    /// timing, not on the run). Lockstep waits for every tick instead.
    first_controlled: u64,
    /// Live mode: the first tick of the policy under test (after the warm-up).
    first_window: u64,
}

impl Bus {
    async fn new(session: &Session, keys: Keys, regions: usize) -> Result<Self, BusError> {
        let rejections = Rejections::default();
        let mut region_publishers = Vec::with_capacity(regions);
        for r in 0..regions as u32 {
            region_publishers.push(Publisher::new(session, keys.region_vehicles(r)).await?);
        }
        Ok(Self {
            clock: Publisher::new(session, keys.clock()).await?,
            forecast: Publisher::new(session, keys.forecast()).await?,
            forecast_mode: Forecast::Oracle,
            requests: Publisher::new(session, keys.requests()).await?,
            regions: region_publishers,
            targets: Subscription::new(session, &keys.all_region_targets(), rejections.clone())
                .await?,
            lp_targets: Subscription::new(session, &keys.lp_targets(), rejections.clone()).await?,
            rejections,
            keys,
            first_controlled: u64::MAX,
            first_window: u64::MAX,
        })
    }

    /// Publishes the snapshots and request events of `tick` and, with
    /// `with_clock`, the forecast (at an upper step) and the tick itself.
    async fn publish_tick(
        &self,
        sim: &mut Simulator,
        tick: &v1::Tick,
        with_clock: bool,
    ) -> Result<(), BusError> {
        for (snapshot, publisher) in snapshots(sim, tick.seq).iter().zip(&self.regions) {
            publisher.put(snapshot).await?;
        }
        sim.clear_newly_empty();
        let city = sim.city().clone();
        let osm = |node: u32| city.network.node(node).osm_id;
        let events = v1::RequestEvents {
            tick_seq: tick.seq,
            events: sim
                .drain_events()
                .into_iter()
                .map(|e| {
                    let request = sim.requests()[e.request];
                    v1::RequestEvent {
                        request_id: request.id,
                        kind: event_kind(e.kind) as i32,
                        origin: osm(request.origin),
                        destination: osm(request.destination),
                        issue_time_ms: millis(request.issue_s),
                        vehicle_id: e.vehicle.map_or(0, |v| v as u32 + 1),
                    }
                })
                .collect(),
        };
        self.requests.put(&events).await?;
        if !with_clock {
            // A real fleet publishes neither.
            return Ok(());
        }
        if tick.upper_due {
            // The forecast (the fleet knows its own request stream), before
            // the tick, so the planner holds it when reports arrive.
            let forecast = match self.forecast_mode {
                Forecast::Oracle => oracle_forecast(sim, tick.upper_step + 1),
                Forecast::Noisy { snr_db } => {
                    noisy_forecast(sim, tick.upper_step + 1, snr_db, tick.run_seed)
                }
            };
            self.forecast.put(&forecast).await?;
        }
        self.clock.put(tick).await
    }
}

/// Waits until every expected region node has declared its liveliness token.
async fn wait_for_nodes(
    session: &Session,
    keys: &Keys,
    config: &FleetConfig,
    sim_regions: usize,
    shutdown: &mut Shutdown,
) -> Result<(), FleetError> {
    if config.expect_planner || config.collection_warmup {
        let pattern = keys.all_alive(Role::Deepc);
        let start = Instant::now();
        while amod_bus::alive_now(session, &pattern).await?.is_empty() {
            if start.elapsed() >= config.startup_timeout {
                return Err(FleetError::PlannerNotRunning {
                    pattern,
                    timeout: config.startup_timeout,
                });
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: 0.0 }),
            }
        }
    }
    if config.expect_lp {
        let pattern = keys.all_alive(Role::Lp);
        let start = Instant::now();
        while amod_bus::alive_now(session, &pattern).await?.is_empty() {
            if start.elapsed() >= config.startup_timeout {
                return Err(FleetError::LpNotRunning {
                    pattern,
                    timeout: config.startup_timeout,
                });
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: 0.0 }),
            }
        }
    }
    let expected = if config.collection_warmup {
        (0..sim_regions as u32).collect()
    } else {
        config.expected_regions.clone()
    };
    if expected.is_empty() {
        return Ok(());
    }
    let pattern = keys.all_alive(Role::Coverage);
    let start = Instant::now();
    loop {
        let alive = amod_bus::alive_now(session, &pattern).await?;
        let missing: Vec<u32> = expected
            .iter()
            .copied()
            .filter(|r| !alive.contains(&keys.alive(Role::Coverage, &r.to_string())))
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        if start.elapsed() >= config.startup_timeout {
            return Err(FleetError::NotRunning {
                missing,
                pattern,
                timeout: config.startup_timeout,
            });
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: 0.0 }),
        }
    }
}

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
    let city = sim.city().clone();
    let mut expected = config.expected_regions.clone();
    expected.sort_unstable();
    expected.dedup();
    if expected.len() != config.expected_regions.len()
        || expected
            .iter()
            .any(|&r| r as usize >= city.partition.count())
    {
        return Err(FleetError::BadExpectation(config.expected_regions.clone()));
    }
    let scenario = &city.scenario;
    let mut bus = Bus::new(session, keys.clone(), city.partition.count()).await?;
    bus.forecast_mode = config.forecast;
    let _token = amod_bus::declare_alive(session, keys.alive(Role::Fleet, "sim")).await?;
    wait_for_nodes(
        session,
        &keys,
        config,
        city.partition.count(),
        &mut shutdown,
    )
    .await?;
    let all_regions: Vec<u32> = (0..city.partition.count() as u32).collect();

    let tick_s = scenario.lower.step_s;
    let ticks_per_upper = (scenario.upper.step_s / tick_s).round() as u64;
    let mut stats = FleetStats::default();
    let mut warmup_done = false;
    let mut last_applied: BTreeMap<u32, u64> = BTreeMap::new();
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
    let publish_clock = wall_clock.is_none();
    let seq_base = match &wall_clock {
        Some(clock) => {
            let per_upper = clock.ticks_per_upper();
            let now = clock.seq_at(amod_bus::unix_now_s());
            let start = (now / per_upper + 1) * per_upper;
            let wait = clock.due_unix_s(start) - amod_bus::unix_now_s();
            if wait > 0.0 {
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs_f64(wait)) => {}
                    _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
                }
            }
            start - 1
        }
        None => 0,
    };
    // The wall clock's number of the first upper step (its start is a
    // multiple of T_u / T_l).
    let upper_base = if publish_clock {
        0
    } else {
        (seq_base + 1) / ticks_per_upper
    };
    stats.upper_step_offset = upper_base;
    let wall_start = Instant::now();
    let sim_start = sim.time_s();
    let mut seq = 0u64;
    while sim.time_s() < config.end_s - 1e-9 {
        if shutdown.is_triggered() {
            return Err(FleetError::Interrupted {
                sim_time_s: sim.time_s(),
            });
        }
        if !warmup_done && sim.time_s() >= sim.params().window.0 {
            stats.warmup = started.elapsed();
            warmup_done = true;
        }
        let controlled = sim.time_s() >= config.control_from_s - 1e-9;
        let warmup = config.collection_warmup && !controlled;
        // Whose answers count at this tick.
        let expected: &[u32] = if warmup {
            &all_regions
        } else {
            &config.expected_regions
        };
        seq += 1;
        let k = seq - 1;
        let upper_due = k > 0 && k.is_multiple_of(ticks_per_upper);
        let tick = v1::Tick {
            seq: seq_base + seq,
            sim_time_ms: millis(sim.time_s()),
            lower_due: true,
            upper_due,
            upper_step: if upper_due {
                k / ticks_per_upper + upper_base
            } else {
                0
            },
            run_seed: config.seed,
            lockstep: matches!(config.mode, ClockMode::Lockstep { .. }),
            warmup,
        };
        let bus_start = Instant::now();
        bus.publish_tick(sim, &tick, publish_clock).await?;
        let applied = controlled || warmup;
        if applied && bus.first_controlled == u64::MAX {
            bus.first_controlled = tick.seq;
        }
        if controlled && bus.first_window == u64::MAX {
            bus.first_window = tick.seq;
        }
        match config.mode {
            // Lockstep waits for every tick's answers, also before control
            // starts (they are then ignored): nodes never fall behind.
            ClockMode::Lockstep { answer_timeout } if !expected.is_empty() => {
                let answers = collect_answers(
                    &mut bus,
                    sim,
                    expected,
                    &tick,
                    answer_timeout,
                    &mut shutdown,
                    &mut stats,
                )
                .await?;
                if applied {
                    for (&region, commands) in &answers {
                        apply(sim, Some(region), commands, &mut stats);
                    }
                }
            }
            // Nobody is expected: anything that comes is ignored.
            ClockMode::Lockstep { .. } => while bus.targets.try_recv().is_some() {},
            ClockMode::Live { .. } => {
                while let Some(received) = bus.targets.try_recv() {
                    let Some(region) = bus.keys.region_of(&received.key) else {
                        bus.rejections.count("targets on an unexpected key");
                        continue;
                    };
                    let batch = received.message;
                    // Answers to ticks before control, or to warm-up ticks
                    // from nodes the policy lacks, trail in and are ignored.
                    if batch.tick_seq < bus.first_controlled
                        || (batch.tick_seq < bus.first_window && !expected.contains(&region))
                    {
                        continue;
                    }
                    if !applied
                        || !expected.contains(&region)
                        || last_applied
                            .get(&region)
                            .is_some_and(|&s| batch.tick_seq <= s)
                    {
                        stats.stale_messages += 1;
                        continue;
                    }
                    match city_check(sim, Some(region), &batch) {
                        Ok(commands) => {
                            last_applied.insert(region, batch.tick_seq);
                            apply(sim, Some(region), &commands, &mut stats);
                        }
                        Err(reason) => bus
                            .rejections
                            .count(format!("region/{region}/targets: {reason}")),
                    }
                }
            }
        }
        // The LP node answers every tick outside a collection warm-up.
        if config.expect_lp && !warmup {
            lp_answer(
                &mut bus,
                sim,
                config,
                &tick,
                controlled,
                &mut shutdown,
                &mut stats,
            )
            .await?;
        }
        stats.bus += bus_start.elapsed();
        stats.ticks += 1;
        let sim_start_wall = Instant::now();
        // Tick k is at sim_start + k · T_l exactly (no drift from rounding).
        let next = (sim_start + seq as f64 * tick_s).min(config.end_s);
        sim.advance_to(next);
        stats.simulate += sim_start_wall.elapsed();
        progress(sim.time_s(), config.end_s);
        if let ClockMode::Live { speed, .. } = config.mode {
            // Without a published clock, the next tick is due when the
            // nodes' wall clocks say so (the system clock, not this
            // process's monotonic one, so that the two never drift apart).
            let due = match &wall_clock {
                Some(clock) => {
                    let wait = clock.due_unix_s(seq_base + seq + 1) - amod_bus::unix_now_s();
                    Instant::now() + Duration::from_secs_f64(wait.max(0.0))
                }
                None => wall_start + Duration::from_secs_f64((sim.time_s() - sim_start) / speed),
            };
            tokio::select! {
                _ = tokio::time::sleep_until(due.into()) => {}
                _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
            }
        }
    }
    if !warmup_done {
        stats.warmup = started.elapsed();
    }
    stats.rejected = bus.rejections.snapshot();
    stats.wall = started.elapsed();
    Ok(stats)
}

/// Applies the commands of `region`'s node; a command for a vehicle that is
/// no longer empty, or no longer in that region (live mode), is skipped.
fn apply(sim: &mut Simulator, region: Option<u32>, commands: &[Command], stats: &mut FleetStats) {
    for &(vehicle, node, reason) in commands {
        if region.is_some_and(|r| sim.region_of_vehicle(vehicle) != r) {
            stats.stale_targets += 1;
            continue;
        }
        match sim.apply_target(vehicle, node, reason) {
            Ok(()) => stats.targets_applied += 1,
            Err(_) => stats.stale_targets += 1,
        }
    }
}

/// The LP node's answer to `tick`: awaited in lockstep, the latest one
/// that came in live mode; applied when `controlled`.
async fn lp_answer(
    bus: &mut Bus,
    sim: &mut Simulator,
    config: &FleetConfig,
    tick: &v1::Tick,
    controlled: bool,
    shutdown: &mut Shutdown,
    stats: &mut FleetStats,
) -> Result<(), FleetError> {
    let mut latest: Option<Commands> = None;
    match config.mode {
        ClockMode::Lockstep { answer_timeout } => {
            let deadline = tokio::time::Instant::now() + answer_timeout;
            while latest.is_none() {
                let received = tokio::select! {
                    received = bus.lp_targets.recv() => received,
                    _ = tokio::time::sleep_until(deadline) => None,
                    _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
                };
                let Some(received) = received else {
                    return Err(FleetError::LpSilent {
                        tick: tick.seq,
                        sim_time_s: sim.time_s(),
                        timeout: answer_timeout,
                        key: bus.keys.lp_targets(),
                    });
                };
                if received.message.tick_seq != tick.seq {
                    stats.stale_messages += 1;
                    continue;
                }
                match city_check(sim, None, &received.message) {
                    Ok(commands) => latest = Some(commands),
                    Err(reason) => bus.rejections.count(format!("lp/targets: {reason}")),
                }
            }
        }
        ClockMode::Live { .. } => {
            while let Some(received) = bus.lp_targets.try_recv() {
                if received.message.tick_seq < bus.first_window {
                    continue;
                }
                match city_check(sim, None, &received.message) {
                    Ok(commands) => latest = Some(commands),
                    Err(reason) => bus.rejections.count(format!("lp/targets: {reason}")),
                }
            }
        }
    }
    if controlled && let Some(commands) = latest {
        apply(sim, None, &commands, stats);
    }
    Ok(())
}

/// Waits for the answer of every expected region to `tick`; returns the
/// commands by region (applied in region order by the caller).
async fn collect_answers(
    bus: &mut Bus,
    sim: &Simulator,
    expected: &[u32],
    tick: &v1::Tick,
    timeout: Duration,
    shutdown: &mut Shutdown,
    stats: &mut FleetStats,
) -> Result<BTreeMap<u32, Commands>, FleetError> {
    let mut answers: BTreeMap<u32, Commands> = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + timeout;
    while answers.len() < expected.len() {
        let received = tokio::select! {
            received = bus.targets.recv() => received,
            _ = tokio::time::sleep_until(deadline) => None,
            _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
        };
        let Some(received) = received else {
            let region = expected
                .iter()
                .copied()
                .find(|r| !answers.contains_key(r))
                .unwrap_or_default();
            return Err(FleetError::Silent {
                region,
                tick: tick.seq,
                sim_time_s: sim.time_s(),
                timeout,
                key: bus.keys.region_targets(region),
            });
        };
        let Some(region) = bus.keys.region_of(&received.key) else {
            bus.rejections.count("targets on an unexpected key");
            continue;
        };
        let batch = received.message;
        if batch.tick_seq != tick.seq
            || !expected.contains(&region)
            || answers.contains_key(&region)
        {
            stats.stale_messages += 1;
            continue;
        }
        match city_check(sim, Some(region), &batch) {
            Ok(commands) => {
                answers.insert(region, commands);
            }
            Err(reason) => bus
                .rejections
                .count(format!("region/{region}/targets: {reason}")),
        }
    }
    Ok(answers)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_vehicles_sent_away_are_relocating_on_the_wire() {
        // The paper's idle vehicles stay in their region, also while they
        // drive to a coverage target: coverage must see them as generators.
        assert_eq!(status(Status::Idle), v1::VehicleStatus::Idle);
        assert_eq!(
            status(Status::Relocating(TargetReason::Coverage)),
            v1::VehicleStatus::Idle
        );
        assert_eq!(
            status(Status::Relocating(TargetReason::Transfer)),
            v1::VehicleStatus::Relocating
        );
        assert_eq!(
            status(Status::Relocating(TargetReason::Lp)),
            v1::VehicleStatus::Relocating
        );
        assert_eq!(status(Status::ToPickup), v1::VehicleStatus::ToPickup);
        assert_eq!(status(Status::Occupied), v1::VehicleStatus::Occupied);
    }
}
