//! The upper-layer node: at every upper step it gathers the region reports
//! (`e^I_k`, `w^{O,I}_k`, `w^{D,I}_k`, `y^I_k`) and publishes the transfer
//! plan for the next step. Modes:
//!
//! - **random** (data collection, policy `random`): ratios `θ_{k+1}` drawn at
//!   random — mostly staying, some transfers to every region — and
//!   `u_{k+1} = θ_{k+1} · e_k` row-wise, executed exactly as a DeePC plan
//!   (floor now, θ for vehicles that become empty later) and recorded, so
//!   the data's `u` means what the controller's `u` will mean.
//!
//! - **deepc** (policies `upper`, `upper+lower`): the plan for step k+1 is
//!   the DeePC optimum (`amod-deepc-core`) from the last `T_ini` recorded
//!   steps, the forecast for steps k+1..k+N and `e_k`; until `T_ini` steps
//!   are recorded, or when a solve fails, the plan moves nobody.
//!
//! During a run's warm-up (the tick ending step k has `warmup = true`) the
//! plan for step k+1 is random whatever the mode, so that in deepc mode the
//! past `u_ini, w_ini, y_ini` is real data of the data-collection policy, as
//! the Hankel matrices are. A node configured [`PlannerConfig::warmup_only`]
//! stands in for a policy without an upper layer: it plans the warm-up only.
//!
//! Every step's `(u, w, y, e)` is recorded ([`data::CollectedData`]); in
//! deepc mode the rolling window is also kept in a file, so that a restarted
//! node resumes where it stopped.

mod args;
pub mod data;
mod files;
mod planner;
mod solve;

pub use args::Args;
pub use planner::{Action, FORECAST_GRACE, Input, Notice, Planner};

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use amod_bus::{BusError, Inbox, Publisher, Rejections, Session, Shutdown, WallClock};
use amod_deepc_core::Model;
use amod_proto::keys::Role;
use amod_proto::v1::{self, DemandForecast};
use amod_proto::{KeyError, Keys};
use rand::Rng;
use rand_distr::{Distribution, Exp1};
use serde::{Deserialize, Serialize};

use crate::data::{CollectedData, Step};

/// Largest share of a region's empty vehicles sent away by a random plan.
pub const RANDOM_MAX_LEAVING: f64 = 0.3;

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    /// Deployment name.
    pub fleet: String,
    /// Number of regions R.
    pub regions: usize,
    /// Scenario name, for the record.
    pub scenario: String,
    /// Upper step, seconds, for the record.
    pub step_s: f64,
    /// How plans are made.
    pub mode: PlannerMode,
    /// Plan only during a run's warm-up, then fall silent.
    pub warmup_only: bool,
    /// Act on these own wall-clock timers instead of the fleet's `clock`
    /// topic (a fleet that publishes no clock; see docs/simulator.md).
    pub wall_clock: Option<WallClock>,
    /// Keep a data file of the steps recorded from the bus (`--record`).
    pub record: Option<Record>,
}

/// Where the node keeps the data it records from the bus: the `(u, w, y,
/// e)` of every upper step of the run it serves, in the format of
/// `amod-sim collect` ([`CollectedData`]), rewritten (aside, then renamed)
/// after every step, so that a fleet of any kind running the
/// data-collection policy (`--random`) yields DeePC's data file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// The data file.
    pub path: PathBuf,
    /// Record the first `steps` upper steps only (all of them: `None`).
    pub steps: Option<usize>,
}

/// How the node makes its plans.
#[derive(Debug, Clone)]
pub enum PlannerMode {
    /// Random ratios (data collection).
    Random,
    /// DeePC.
    Deepc(DeepcSettings),
}

impl PartialEq for PlannerMode {
    fn eq(&self, other: &Self) -> bool {
        matches!(
            (self, other),
            (PlannerMode::Random, PlannerMode::Random)
                | (PlannerMode::Deepc(_), PlannerMode::Deepc(_))
        )
    }
}

/// The DeePC mode's settings.
#[derive(Debug, Clone)]
pub struct DeepcSettings {
    /// The offline model (built from collected data).
    pub model: Arc<Model>,
    /// T_ini.
    pub t_ini: usize,
    /// N.
    pub horizon: usize,
    /// Clarabel's time limit per solve, seconds.
    pub time_limit_s: f64,
    /// Where the rolling window is kept (none: in memory only).
    pub window_file: Option<PathBuf>,
    /// Where the forecast `ŵ` comes from.
    pub forecast: ForecastSource,
    /// What solves the dual of each step's QP.
    pub solver: DualSolver,
    /// Where every instance solved is appended as a JSON line
    /// ([`Instance`]), for benchmarks and fixtures (none: not recorded).
    pub instances_file: Option<PathBuf>,
}

/// The `format` of an instance record's first line (the header: the
/// model's `dims` and `weights`); every later line is an [`Instance`].
pub const INSTANCES_FORMAT: &str = "amod-deepc-instances";

/// One DeePC instance as the node solved it: the step planned, the past
/// `T_ini` recorded steps, the forecast (`N` steps, region after region)
/// and `e`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// The step the plan is for.
    pub step: u64,
    /// The last `T_ini` recorded steps, oldest first.
    pub past: Vec<Step>,
    /// Forecast `w^O`, `N × R`.
    pub requests_from: Vec<f64>,
    /// Forecast `w^D`, `N × R`.
    pub requests_to: Vec<f64>,
    /// Empty vehicles per region now.
    pub empty: Vec<f64>,
}

/// What solves the dual of each step's QP (docs/deepc.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum DualSolver {
    /// Clarabel, an interior-point method (the reference).
    #[value(name = "clarabel")]
    Clarabel,
    /// The certified active-set method, warm-started from the previous
    /// step, with Clarabel as the fallback (the default: ~200 times faster
    /// and closer to the exact optimum than Clarabel at its default
    /// tolerance; docs/deepc.md).
    #[default]
    #[value(name = "active-set")]
    ActiveSet,
}

/// Where the DeePC node takes its demand forecast from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ForecastSource {
    /// The `forecast` topic (the fleet's oracle, noisy or not, or any forecaster).
    #[default]
    Published,
    /// Its own past only: every step of the horizon is forecast as the mean
    /// of the last `T_ini` recorded steps (a seasonal-free moving average:
    /// with constant-rate Poisson demand the best predictor from the past is
    /// the rate, which the mean estimates; it keeps `Σ w^O = Σ w^D`).
    History,
}

/// The history forecast: the mean `w^O`, `w^D` of `past`, for `horizon` steps.
pub fn history_forecast(
    past: &[Step],
    regions: usize,
    horizon: usize,
    first: u64,
) -> DemandForecast {
    let n = past.len().max(1) as f64;
    let mean = |f: fn(&Step) -> &Vec<f64>| -> Vec<f64> {
        (0..regions)
            .map(|i| {
                past.iter()
                    .map(|s| f(s).get(i).copied().unwrap_or(0.0))
                    .sum::<f64>()
                    / n
            })
            .collect()
    };
    let (o, d) = (mean(|s| &s.w_o), mean(|s| &s.w_d));
    DemandForecast {
        step: first,
        regions: regions as u32,
        horizon: horizon as u32,
        requests_from: o.iter().copied().cycle().take(horizon * regions).collect(),
        requests_to: d.iter().copied().cycle().take(horizon * regions).collect(),
        // Made here, never on the wire: of no run.
        epoch: 0,
    }
}

impl DeepcSettings {
    /// The settings of a city's scenario from collected data: Q = Φ^O (or
    /// `upper.q`), R = the measured `L^IJ` (or `upper.r_km`), the scenario's
    /// λ_g, λ_y, T_ini and N, and `alpha`; builds the offline model.
    pub fn for_city(
        city: &amod_city::City,
        data: &CollectedData,
        alpha: f64,
        window_file: Option<PathBuf>,
    ) -> Result<Self, amod_deepc_core::DeepcError> {
        Self::with_weights(city, data, Self::weights(city, alpha), window_file)
    }

    /// The objective's weights of a city's scenario: `Q = Φ^O` and
    /// `R = L^{IJ}` (unless the scenario sets them), its `λ_g`, `λ_y`, and `alpha`.
    pub fn weights(city: &amod_city::City, alpha: f64) -> amod_deepc_core::Weights {
        let u = &city.scenario.upper;
        amod_deepc_core::Weights {
            alpha,
            q: u.q
                .clone()
                .unwrap_or_else(|| city.scenario.regions.phi_o.clone()),
            r: u.r_km
                .clone()
                .unwrap_or_else(|| city.transfer_km.clone())
                .into_iter()
                .flatten()
                .collect(),
            lambda_g: u.lambda_g,
            lambda_y: u.lambda_y,
        }
    }

    /// As [`DeepcSettings::for_city`], with the given weights (e.g. for a
    /// grid over `λ_g`, `λ_y`).
    pub fn with_weights(
        city: &amod_city::City,
        data: &CollectedData,
        weights: amod_deepc_core::Weights,
        window_file: Option<PathBuf>,
    ) -> Result<Self, amod_deepc_core::DeepcError> {
        let u = &city.scenario.upper;
        let regions = city.partition.count();
        if data.regions != regions {
            return Err(amod_deepc_core::DeepcError::Shape(format!(
                "the data is for {} regions, the city has {regions}",
                data.regions
            )));
        }
        let dims = amod_deepc_core::Dims {
            regions,
            t_ini: u.t_ini,
            horizon: u.horizon,
        };
        Ok(Self {
            model: Arc::new(Model::new(&data.samples(), dims, weights)?),
            t_ini: u.t_ini,
            horizon: u.horizon,
            time_limit_s: 5.0,
            window_file,
            forecast: ForecastSource::Published,
            solver: DualSolver::default(),
            instances_file: None,
        })
    }
}

/// The rolling window, as saved.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Deployment it belongs to.
    pub fleet: String,
    /// The run it belongs to (its epoch): a node restarted into that run
    /// resumes from it, a node serving another run starts afresh.
    #[serde(default)]
    pub epoch: u64,
    /// Last upper step whose reports were taken.
    pub last_step: u64,
    /// The last T_ini steps, oldest first.
    pub past: Vec<data::Step>,
    /// u chosen for the next step, with the e it was formed from.
    pub next_u: Option<(Vec<f64>, Vec<f64>)>,
}

/// One plan made, for the run's report.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRecord {
    /// The step it is for.
    pub step: u64,
    /// u*_k (continuous; zero when the plan moves nobody).
    pub optimum: Vec<f64>,
    /// Solver status.
    pub status: v1::SolverStatus,
    /// Solve time, µs.
    pub solve_us: u64,
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// The instance record cannot be written.
    #[error("cannot write the instance record {path}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// What the node leaves behind.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerOutput {
    /// The recorded trajectories.
    pub data: CollectedData,
    /// Plans published.
    pub plans: u64,
    /// Every plan made.
    pub log: Vec<PlanRecord>,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Live mode: upper steps given up because a region report never came
    /// while a later step was complete. Each empties the DeePC past, which
    /// must be contiguous: DeePC plans again after `T_ini` new steps.
    pub steps_lost: u64,
    /// For every plan published, its step and its latency, µs: from the
    /// last region report received before it to its publication (the
    /// solve, and for a step completed by a late forecast, the wait).
    /// Measured by [`run`]; empty for a planner driven without it.
    pub plan_latency_us: Vec<(u64, u64)>,
    /// Steps the active-set solver could not certify, solved by Clarabel.
    pub fallbacks: u64,
}

/// Random ratios for region `i`: stay with probability `1 − s`,
/// `s ~ U(0, RANDOM_MAX_LEAVING)`, the rest spread over the other regions
/// with exponential weights (a flat Dirichlet).
pub fn random_ratios(rng: &mut impl Rng, regions: usize) -> Vec<f64> {
    let mut theta = vec![0.0; regions * regions];
    for i in 0..regions {
        let leaving: f64 = if regions > 1 {
            rng.random_range(0.0..RANDOM_MAX_LEAVING)
        } else {
            0.0
        };
        let weights: Vec<f64> = (0..regions)
            .map(|j| if j == i { 0.0 } else { Exp1.sample(rng) })
            .collect();
        let total: f64 = weights.iter().sum();
        for j in 0..regions {
            theta[i * regions + j] = if j == i {
                1.0 - leaving
            } else if total > 0.0 {
                leaving * weights[j] / total
            } else {
                0.0
            };
        }
        // Exact row sums despite rounding.
        let sum: f64 = theta[i * regions..(i + 1) * regions].iter().sum();
        theta[i * regions + i] += 1.0 - sum;
    }
    theta
}

/// Runs the node until `shutdown`; returns what it recorded.
pub async fn run(
    session: Session,
    config: PlannerConfig,
    mut shutdown: Shutdown,
) -> Result<PlannerOutput, PlannerError> {
    let keys = Keys::new(&config.fleet)?;
    let rejections = Rejections::default();
    let mut inbox = inbox(&session, &keys, &config, &rejections).await?;
    let plans = Publisher::new(&session, keys.plan()).await?;
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Deepc, "0")).await?;
    let mut files = NodeFiles::open(&config)?;
    let window = files
        .window
        .as_deref()
        .and_then(|path| files::load_window(path, &config.fleet))
        .unwrap_or_default();
    let fresh_config = config.clone();
    let mut planner = Planner::new(config, window, rejections.clone());
    // Latency: from the last report in to the plan out.
    let mut last_report = std::time::Instant::now();
    let mut latencies: Vec<(u64, u64)> = Vec::new();
    // The step whose plan waits for its forecast, and until when.
    let mut forecast_wait: Option<(u64, tokio::time::Instant)> = None;
    while let Some(admitted) = inbox.next(&mut shutdown).await {
        // The first message of a new run starts the planner afresh with an
        // empty past (the model is kept), unless it is the run of the
        // window resumed from.
        if let Some(run) = admitted.new_run {
            let resumed = planner.window_epoch();
            if run.after_another || (resumed != 0 && resumed != run.epoch) {
                tracing::info!(epoch = run.epoch, "serving a new run afresh");
                planner = Planner::new(fresh_config.clone(), Window::default(), rejections.clone());
            }
        }
        match admitted.input {
            Input::Report { .. } => last_report = std::time::Instant::now(),
            Input::ForecastOverdue(_) => forecast_wait = None,
            _ => {}
        }
        planner.take(admitted.input);
        inbox.settle().await;
        // One step at a time: each plan goes out as soon as it is made.
        while let Some(actions) = planner.next_actions() {
            for action in actions {
                if let Some(step) = files.perform(action, &plans, inbox.epoch()).await? {
                    let latency_us = last_report.elapsed().as_micros() as u64;
                    tracing::debug!(step, latency_us, "plan published");
                    latencies.push((step, latency_us));
                }
            }
        }
        files.keep_record(&planner);
        forecast_wait = match (planner.awaiting_forecast(), forecast_wait) {
            (Some(step), Some((waited, at))) if waited == step => Some((step, at)),
            (Some(step), _) => Some((step, tokio::time::Instant::now() + FORECAST_GRACE)),
            (None, _) => None,
        };
        inbox.set_alarm(forecast_wait.map(|(step, at)| (at, Input::ForecastOverdue(step))));
    }
    let mut output = planner.into_output();
    log_latencies(&output, &latencies);
    output.plan_latency_us = latencies;
    Ok(output)
}

/// The node's intake: its clock, the region reports and the forecasts; its
/// refusals told on `rejections/deepc/0` (a warm-up stand-in's on
/// `…/warmup`).
async fn inbox(
    session: &Session,
    keys: &Keys,
    config: &PlannerConfig,
    rejections: &Rejections,
) -> Result<Inbox<Input>, BusError> {
    let runs = amod_bus::Runs::watch(session, keys).await?;
    let clock = amod_bus::Clock::new(
        session,
        &keys.clock(),
        config.wall_clock.clone(),
        rejections.clone(),
    )
    .await?;
    let reporter = amod_bus::RejectionReporter::new(
        session,
        keys.rejections(Role::Deepc, if config.warmup_only { "warmup" } else { "0" }),
        rejections.clone(),
    )
    .await?;
    let mut inbox = Inbox::new(runs, clock, Input::Tick, rejections.clone()).report_with(reporter);
    let report_keys = keys.clone();
    inbox
        .subscribe(session, &keys.all_region_reports(), move |r| {
            Input::Report {
                key_region: report_keys.region_of(&r.key),
                report: r.message,
            }
        })
        .await?;
    inbox
        .subscribe(session, &keys.forecast(), |r| Input::Forecast(r.message))
        .await?;
    Ok(inbox)
}

/// The files a planner keeps, as its configuration names them.
struct NodeFiles {
    window: Option<PathBuf>,
    instances: Option<PathBuf>,
    record: Option<Record>,
    /// Steps written to the record so far.
    recorded: usize,
}

impl NodeFiles {
    /// The files of `config`; an instance record is started afresh.
    fn open(config: &PlannerConfig) -> Result<Self, PlannerError> {
        let (window, instances) = match &config.mode {
            PlannerMode::Deepc(settings) => {
                if let Some(path) = &settings.instances_file {
                    files::start_instances(path, settings)?;
                }
                (
                    settings.window_file.clone(),
                    settings.instances_file.clone(),
                )
            }
            PlannerMode::Random => (None, None),
        };
        Ok(Self {
            window,
            instances,
            record: config.record.clone(),
            recorded: 0,
        })
    }

    /// Carries out one of the planner's actions; a plan is published
    /// under the run served (`epoch`) and its step returned.
    async fn perform(
        &mut self,
        action: Action,
        plans: &Publisher,
        epoch: u64,
    ) -> Result<Option<u64>, PlannerError> {
        match action {
            Action::Publish(plan) => {
                // The plan belongs to the run served.
                let plan = v1::TransferPlan { epoch, ..plan };
                plans.put(&plan).await?;
                return Ok(Some(plan.step));
            }
            Action::SaveWindow(window) => {
                if let Some(path) = &self.window {
                    files::save_window(path, &Window { epoch, ..window });
                }
            }
            Action::RecordInstance(instance) => {
                if let Some(path) = &self.instances {
                    files::append_instance(path, &instance);
                }
            }
            Action::Warn(notice) => tracing::warn!("{notice}"),
        }
        Ok(None)
    }

    /// Writes the steps recorded since the last call (`--record`).
    fn keep_record(&mut self, planner: &Planner) {
        if let Some(record) = &self.record {
            self.recorded = files::keep_record(record, planner.recorded(), self.recorded);
        }
    }
}

/// Logs the plans' latencies (median and largest) as the node stops.
fn log_latencies(output: &PlannerOutput, latencies: &[(u64, u64)]) {
    let mut sorted: Vec<u64> = latencies.iter().map(|&(_, us)| us).collect();
    sorted.sort_unstable();
    if let (Some(median), Some(max)) = (sorted.get(sorted.len() / 2), sorted.last()) {
        tracing::info!(
            plans = output.plans,
            latency_median_ms = *median as f64 / 1000.0,
            latency_max_ms = *max as f64 / 1000.0,
            fallbacks = output.fallbacks,
            "upper-layer node down"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn random_ratios_are_distributions_mostly_staying() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let theta = random_ratios(&mut rng, 5);
            for i in 0..5 {
                let row = &theta[i * 5..(i + 1) * 5];
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(row.iter().all(|&x| x >= 0.0));
                assert!(row[i] >= 1.0 - RANDOM_MAX_LEAVING - 1e-12);
            }
        }
    }
}
