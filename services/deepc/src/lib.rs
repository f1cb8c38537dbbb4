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

pub mod data;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use amod_bus::{BusError, Publisher, Rejections, Session, Shutdown, Subscription, WallClock};
use amod_deepc_core::{Model, Online, Sample};
use amod_proto::keys::Role;
use amod_proto::v1::{self, DemandForecast, RegionReport, TransferPlan};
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
    /// topic (a fleet that publishes no clock, DESIGN.md §2).
    pub wall_clock: Option<WallClock>,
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
        })
    }
}

/// The rolling window, as saved.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Deployment it belongs to.
    pub fleet: String,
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

fn load_window(config: &PlannerConfig) -> Window {
    let PlannerMode::Deepc(settings) = &config.mode else {
        return Window::default();
    };
    let Some(path) = &settings.window_file else {
        return Window::default();
    };
    match std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<Window>(&t).ok())
    {
        Some(w) if w.fleet == config.fleet => {
            tracing::info!(last_step = w.last_step, path = %path.display(), "resuming from the saved window");
            w
        }
        _ => Window::default(),
    }
}

fn save_window(config: &PlannerConfig, window: &Window) {
    let PlannerMode::Deepc(settings) = &config.mode else {
        return;
    };
    let Some(path) = &settings.window_file else {
        return;
    };
    let tmp = path.with_extension("tmp");
    let written = serde_json::to_string(window)
        .map_err(std::io::Error::other)
        .and_then(|text| std::fs::write(&tmp, text))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = written {
        tracing::warn!(path = %path.display(), error = %e, "cannot save the window");
    }
}

/// Runs the node until `shutdown`; returns what it recorded.
pub async fn run(
    session: Session,
    config: PlannerConfig,
    mut shutdown: Shutdown,
) -> Result<PlannerOutput, PlannerError> {
    let keys = Keys::new(&config.fleet)?;
    let r = config.regions;
    let rejections = Rejections::default();
    let mut reports: Subscription<RegionReport> =
        Subscription::new(&session, &keys.all_region_reports(), rejections.clone()).await?;
    let mut clock = amod_bus::Clock::new(
        &session,
        &keys.clock(),
        config.wall_clock.clone(),
        rejections.clone(),
    )
    .await?;
    let mut forecasts: Subscription<DemandForecast> =
        Subscription::new(&session, &keys.forecast(), rejections.clone()).await?;
    let plans = Publisher::new(&session, keys.plan()).await?;
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Deepc, "0")).await?;
    let mut seed = 0u64;
    let mut by_step: BTreeMap<u64, BTreeMap<u32, RegionReport>> = BTreeMap::new();
    let mut forecast_for: BTreeMap<u64, DemandForecast> = BTreeMap::new();
    // Whether the tick that ends each upper step belongs to a warm-up.
    let mut warmup_at: BTreeMap<u64, bool> = BTreeMap::new();
    let mut window = load_window(&config);
    window.fleet = config.fleet.clone();
    let mut output = PlannerOutput {
        data: CollectedData::new(&config.scenario, r, config.step_s),
        plans: 0,
        log: Vec::new(),
        rejected: BTreeMap::new(),
        steps_lost: 0,
    };
    // The fleet waits for every answer (lockstep), or not (live): only in
    // live mode can a report or a forecast be lost for good.
    let mut live = false;
    loop {
        tokio::select! {
            tick = clock.recv() => match tick {
                Some(t) => {
                    seed = t.message.run_seed;
                    live = !t.message.lockstep;
                    if t.message.upper_due {
                        warmup_at.insert(t.message.upper_step, t.message.warmup);
                    }
                }
                None => break,
            },
            report = reports.recv() => {
                let Some(report) = report else { break };
                let key_region = keys.region_of(&report.key);
                let report = report.message;
                if report.region as usize >= r || key_region != Some(report.region) {
                    rejections.count("region/*/report: unknown region or key mismatch");
                    continue;
                }
                if report.step <= window.last_step {
                    continue;
                }
                tracing::debug!(step = report.step, region = report.region, "report");
                by_step.entry(report.step).or_default().entry(report.region).or_insert(report);
            }
            forecast = forecasts.recv() => {
                let Some(forecast) = forecast else { break };
                let forecast = forecast.message;
                if forecast.regions as usize != r {
                    rejections.count("forecast: another number of regions");
                    continue;
                }
                tracing::debug!(step = forecast.step, "forecast");
                forecast_for.entry(forecast.step).or_insert(forecast);
            }
            _ = shutdown.wait() => break,
        }
        while let Some((&step, reports_k)) = by_step.iter().next() {
            // Live mode acts with what it has: once a later step is
            // complete, what this one still lacks will not come.
            let overtaken = live
                && by_step
                    .range(step.saturating_add(1)..)
                    .any(|(_, later)| later.len() >= r);
            if reports_k.len() < r {
                if !overtaken {
                    break;
                }
                tracing::warn!(
                    step,
                    "a region report of this step never came: the DeePC past starts again"
                );
                by_step.remove(&step);
                window.past.clear();
                window.next_u = None;
                window.last_step = step;
                warmup_at.retain(|&s, _| s > step);
                output.steps_lost += 1;
                save_window(&config, &window);
                continue;
            }
            // The tick is needed to know who plans; in live mode a lost
            // tick is inferred from the next one seen.
            let Some(warmup) = warmup_at.range(step..).next().map(|(_, &w)| w) else {
                break;
            };
            if config.warmup_only && !warmup {
                // The warm-up is over: the policy under test has no upper layer.
                by_step.clear();
                forecast_for.clear();
                break;
            }
            let deepc = match &config.mode {
                PlannerMode::Deepc(settings) if !warmup => Some(settings),
                _ => None,
            };
            // DeePC needs the forecast of the next steps.
            let published = deepc.is_some_and(|d| d.forecast == ForecastSource::Published);
            // (Live: a lost forecast gives a failed plan, everybody stays.)
            if published && !forecast_for.contains_key(&(step + 1)) && !overtaken {
                break;
            }
            if window.last_step != 0 && step != window.last_step + 1 {
                // A gap (steps that got no report at all, or a restart after
                // downtime): the past must be contiguous, and the plan made
                // for the step after the last one was never carried out here.
                tracing::warn!(
                    step,
                    last = window.last_step,
                    "a gap in the steps: the DeePC past starts again"
                );
                window.past.clear();
                window.next_u = None;
            }
            let reports_k = by_step.remove(&step).unwrap_or_default();
            let column = |f: fn(&RegionReport) -> u32| -> Vec<f64> {
                reports_k.values().map(|x| f(x) as f64).collect()
            };
            let e = column(|x| x.empty_vehicles);
            // u_k: what was planned for this step; without a plan, everybody stayed.
            let (u, e_used) = window.next_u.take().unwrap_or_else(|| {
                let stay = (0..r * r)
                    .map(|k| if k / r == k % r { e[k / r] } else { 0.0 })
                    .collect();
                (stay, e.clone())
            });
            let recorded = Step {
                step,
                u,
                w_o: column(|x| x.requests_from),
                w_d: column(|x| x.requests_to),
                y: column(|x| x.answered),
                e: e_used,
            };
            output.data.steps.push(recorded.clone());
            window.past.push(recorded);
            window.last_step = step;
            if let PlannerMode::Deepc(settings) = &config.mode {
                let excess = window.past.len().saturating_sub(settings.t_ini);
                window.past.drain(..excess);
            }
            let (theta, u_next, status, solve_us) = match deepc {
                None => {
                    let mut rng =
                        amod_city::rng::stream(seed, &format!("random-plan/{}", step + 1));
                    let theta = random_ratios(&mut rng, r);
                    let u: Vec<f64> = (0..r * r).map(|k| theta[k] * e[k / r]).collect();
                    (theta, u, v1::SolverStatus::Solved, 0)
                }
                Some(settings) => {
                    let forecast = match settings.forecast {
                        ForecastSource::Published => {
                            forecast_for.remove(&(step + 1)).unwrap_or_default()
                        }
                        ForecastSource::History => {
                            history_forecast(&window.past, r, settings.horizon, step + 1)
                        }
                    };
                    deepc_plan(settings, &window.past, &forecast, &e)
                }
            };
            if matches!(config.mode, PlannerMode::Random) {
                // Random mode keeps no window.
                window.past.clear();
            }
            warmup_at.retain(|&s, _| s > step);
            // Forecasts for steps already planned can never be used.
            forecast_for.retain(|&s, _| s > step + 1);
            let plan = TransferPlan {
                step: step + 1,
                regions: r as u32,
                transfers: u_next.iter().map(|x| (x + 1e-9).floor()).collect(),
                ratios: theta,
                status: status as i32,
                objective: 0.0,
                optimum: u_next.clone(),
                solve_time_us: solve_us,
            };
            plans.put(&plan).await?;
            tracing::debug!(step = plan.step, status = ?status, "plan published");
            output.plans += 1;
            output.log.push(PlanRecord {
                step: step + 1,
                optimum: u_next.clone(),
                status,
                solve_us,
            });
            window.next_u = Some((u_next, e));
            save_window(&config, &window);
        }
    }
    output.rejected = rejections.snapshot();
    Ok(output)
}

/// The DeePC plan for the next step: `(θ, u*, status, solve µs)`. Until
/// T_ini steps are known, or when the solve fails, nobody moves (θ = I,
/// u = diag(e)).
fn deepc_plan(
    settings: &DeepcSettings,
    past: &[Step],
    forecast: &DemandForecast,
    e: &[f64],
) -> (Vec<f64>, Vec<f64>, v1::SolverStatus, u64) {
    let r = e.len();
    let stay = |status| {
        let theta = (0..r * r)
            .map(|k| if k / r == k % r { 1.0 } else { 0.0 })
            .collect();
        let u = (0..r * r)
            .map(|k| if k / r == k % r { e[k / r] } else { 0.0 })
            .collect();
        (theta, u, status, 0)
    };
    if past.len() < settings.t_ini || forecast.horizon as usize != settings.horizon {
        return stay(v1::SolverStatus::Failed);
    }
    let online = Online {
        past: past
            .iter()
            .map(|s| Sample {
                u: s.u.clone(),
                w_o: s.w_o.clone(),
                w_d: s.w_d.clone(),
                y: s.y.clone(),
            })
            .collect(),
        forecast: (0..settings.horizon)
            .map(|i| {
                (
                    forecast.requests_from[i * r..(i + 1) * r].to_vec(),
                    forecast.requests_to[i * r..(i + 1) * r].to_vec(),
                )
            })
            .collect(),
        empty: e.to_vec(),
    };
    let started = std::time::Instant::now();
    let plan = settings.model.solve(&online, settings.time_limit_s);
    let solve_us = started.elapsed().as_micros() as u64;
    let status = match plan.status {
        amod_deepc_core::Status::Solved => v1::SolverStatus::Solved,
        amod_deepc_core::Status::AlmostSolved => v1::SolverStatus::AlmostSolved,
        amod_deepc_core::Status::Infeasible => v1::SolverStatus::Infeasible,
        amod_deepc_core::Status::TimeLimit => v1::SolverStatus::TimeLimit,
        amod_deepc_core::Status::Failed => v1::SolverStatus::Failed,
    };
    if !plan.status.is_usable() {
        let (theta, u, _, _) = stay(status);
        return (theta, u, status, solve_us);
    }
    (plan.ratios, plan.optimum[0].clone(), status, solve_us)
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
