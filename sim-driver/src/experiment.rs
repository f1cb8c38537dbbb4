//! `amod-sim experiment`: the six rows of the paper's Table (section V) on
//! one scenario over several seeds, every run over Zenoh with its nodes
//! embedded (as `amod-sim run` without endpoints), the same initial fleet
//! and request stream per seed for every row. The DeePC data is collected
//! (or read from the cache) and factorized once for all runs; independent
//! runs go in parallel.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::City;
use amod_deepc::DeepcSettings;
use amod_sim_core::{Simulator, StateSample, Vehicle};
use tokio::sync::Semaphore;

use crate::fleet::{ClockMode, Forecast};
use crate::launch::{self, LaunchError};
use crate::run::{Policy, RunReport, RunSettings, Warmup};

/// One row of the Table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The paper's label.
    pub label: &'static str,
    /// Short name for files.
    pub key: &'static str,
    /// The policy.
    pub policy: Policy,
    /// Fleet size relative to the scenario's (the 450-vehicle row: 1.5).
    pub fleet_factor: f64,
    /// The paper's answer rate %, waiting time s, rebalancing km, VUR %.
    pub paper: [f64; 4],
}

/// The paper's Table, in its order.
pub const ROWS: [Row; 6] = [
    Row {
        label: "Upper + Lower",
        key: "upper+lower",
        policy: Policy::UpperLower,
        fleet_factor: 1.0,
        paper: [87.6, 133.9, 3658.0, 87.1],
    },
    Row {
        label: "Upper Only",
        key: "upper",
        policy: Policy::Upper,
        fleet_factor: 1.0,
        paper: [85.4, 139.4, 2944.2, 86.3],
    },
    Row {
        label: "Lower Only",
        key: "lower",
        policy: Policy::Lower,
        fleet_factor: 1.0,
        paper: [81.2, 142.5, 2547.6, 83.8],
    },
    Row {
        label: "No Control",
        key: "none",
        policy: Policy::None,
        fleet_factor: 1.0,
        paper: [51.6, 156.9, 0.0, 55.6],
    },
    Row {
        label: "LP",
        key: "lp",
        policy: Policy::Lp,
        fleet_factor: 1.0,
        paper: [74.7, 151.6, 1337.9, 77.6],
    },
    Row {
        label: "No Control (fleet × 1.5)",
        key: "none-x1.5",
        policy: Policy::None,
        fleet_factor: 1.5,
        paper: [69.2, 140.4, 0.0, 47.0],
    },
];

/// The metrics of the Table, with their units.
pub const METRICS: [(&str, &str); 4] = [
    ("answer_rate", "%"),
    ("mean_wait", "s"),
    ("rebalancing", "km"),
    ("vur", "%"),
];

/// The four Table metrics of a report, in [`METRICS`] order.
pub fn metrics(report: &RunReport) -> [f64; 4] {
    [
        100.0 * report.summary.answer_rate,
        report.summary.mean_wait_s,
        report.summary.rebalancing_km,
        100.0 * report.summary.vur,
    ]
}

/// Why a run of the experiment failed.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The bus.
    #[error(transparent)]
    Bus(#[from] amod_bus::BusError),
    /// A run or one of its nodes.
    #[error(transparent)]
    Run(#[from] LaunchError),
    /// Writing the results.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// The file that could not be written.
        path: PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
    /// A run task died.
    #[error("a run task failed: {0}")]
    Task(String),
}

impl ExperimentError {
    /// Whether a run stopped on a shutdown signal.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, ExperimentError::Run(e) if e.is_interrupted())
    }
}

/// How the runs of a batch reach their nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Link {
    /// Fleet and nodes share one isolated in-process session per run (the
    /// fastest; what `amod-sim run` does without endpoints).
    #[default]
    Shared,
    /// Per run, the fleet listens on a free loopback TCP port and the nodes
    /// use a second session connected to it: every message crosses TCP.
    LoopbackTcp,
}

/// One run with every node embedded, on sessions of its own (so that runs
/// in parallel never hear each other), linked as `link` says.
pub async fn run_embedded(
    city: &Arc<City>,
    settings: &RunSettings,
    deepc: Option<DeepcSettings>,
    link: Link,
    shutdown: Shutdown,
    progress: crate::fleet::Progress<'_>,
) -> Result<(RunReport, Simulator), ExperimentError> {
    let (fleet, nodes) = match link {
        Link::Shared => {
            let session = ZenohArgs::default().open().await?;
            (session.clone(), session)
        }
        Link::LoopbackTcp => amod_bus::linked_loopback_sessions().await?,
    };
    let result = launch::run_with_nodes(
        &fleet, &nodes, city, settings, deepc, true, shutdown, progress,
    )
    .await;
    let _ = nodes.close().await;
    let _ = fleet.close().await;
    Ok(result?)
}

/// One run to make: its settings and, for an upper layer, its DeePC model.
#[derive(Debug, Clone)]
pub struct Job {
    /// The run.
    pub settings: RunSettings,
    /// The DeePC settings (policies `upper`, `upper+lower`).
    pub deepc: Option<DeepcSettings>,
}

/// What a finished run leaves.
#[derive(Debug, Clone)]
pub struct JobResult {
    /// The report (with `sum_u` when an upper layer planned).
    pub report: RunReport,
    /// The fleet-state samples, one per minute.
    pub samples: Vec<StateSample>,
    /// The fleet in the middle of the window: time and vehicles.
    pub snapshot: Option<(f64, Vec<Vehicle>)>,
}

/// Runs `jobs`, `parallel` at a time, each with its nodes embedded on its
/// own session; `on_done(index, result, finished, total)` hears of each
/// finished run. Results come back in job order.
pub async fn run_jobs(
    city: &Arc<City>,
    jobs: Vec<Job>,
    parallel: usize,
    link: Link,
    shutdown: Shutdown,
    on_done: &mut (dyn FnMut(usize, &JobResult, usize, usize) + Send),
) -> Result<Vec<JobResult>, ExperimentError> {
    let semaphore = Arc::new(Semaphore::new(parallel.max(1)));
    let mut tasks = tokio::task::JoinSet::new();
    let total = jobs.len();
    for (index, job) in jobs.into_iter().enumerate() {
        let city = city.clone();
        let semaphore = semaphore.clone();
        let shutdown = shutdown.clone();
        tasks.spawn(async move {
            let _permit = semaphore.acquire_owned().await;
            let (report, sim) = run_embedded(
                &city,
                &job.settings,
                job.deepc,
                link,
                shutdown,
                &mut |_, _| {},
            )
            .await?;
            Ok::<_, ExperimentError>((
                index,
                JobResult {
                    report,
                    samples: sim.samples().to_vec(),
                    snapshot: sim.snapshot().cloned(),
                },
            ))
        });
    }
    let mut results: Vec<Option<JobResult>> = vec![None; total];
    let mut finished = 0;
    while let Some(joined) = tasks.join_next().await {
        let (index, result) = joined.map_err(|e| ExperimentError::Task(e.to_string()))??;
        finished += 1;
        on_done(index, &result, finished, total);
        results[index] = Some(result);
    }
    Ok(results.into_iter().flatten().collect())
}

/// The settings of one run of the experiments: lockstep, oracle forecast,
/// the collection warm-up, a fleet name unique to the process and `tag`.
pub fn job_settings(policy: Policy, seed: u64, vehicles: usize, tag: &str) -> RunSettings {
    RunSettings {
        policy,
        seed,
        vehicles,
        mode: ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(60),
        },
        fleet: format!(
            "experiment-{}-{}-{seed}",
            std::process::id(),
            tag.replace(['+', '.', ' '], "-")
        ),
        startup_timeout: Duration::from_secs(60),
        forecast: Forecast::Oracle,
        warmup: Warmup::Collection,
        strict: true,
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct ExperimentConfig {
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Runs at a time.
    pub jobs: usize,
    /// DeePC settings for the rows with an upper layer (the scenario's α).
    pub deepc: DeepcSettings,
    /// DeePC settings with α = 0, for the bubble chart's comparison run
    /// (upper + lower, first seed); none to skip it.
    pub deepc_alpha0: Option<DeepcSettings>,
    /// How each run reaches its nodes.
    pub link: Link,
}

/// The outcome of one row at one seed.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// Index into [`ROWS`].
    pub row: usize,
    /// The seed.
    pub seed: u64,
    /// The report.
    pub report: RunReport,
    /// Samples and snapshot.
    pub result: JobResult,
}

/// Everything the experiment ran.
#[derive(Debug, Clone)]
pub struct ExperimentResults {
    /// Every row at every seed, by row then seed.
    pub outcomes: Vec<RunOutcome>,
    /// Upper + lower with α = 0 at the first seed, when asked for.
    pub alpha0: Option<JobResult>,
}

/// Runs every row at every seed (and the α = 0 comparison run);
/// `on_done(label, seed, report, finished, total)` hears of each run.
pub async fn run_all(
    city: &Arc<City>,
    config: &ExperimentConfig,
    shutdown: Shutdown,
    on_done: &mut (dyn FnMut(&str, u64, &RunReport, usize, usize) + Send),
) -> Result<ExperimentResults, ExperimentError> {
    let scenario_vehicles = city.scenario.fleet.vehicles;
    let mut jobs = Vec::new();
    let mut what: Vec<(Option<usize>, u64)> = Vec::new();
    for &seed in &config.seeds {
        for (row_index, row) in ROWS.iter().enumerate() {
            let vehicles = (scenario_vehicles as f64 * row.fleet_factor).round() as usize;
            let deepc = row.policy.uses_deepc().then(|| config.deepc.clone());
            jobs.push(Job {
                settings: job_settings(row.policy, seed, vehicles, row.key),
                deepc,
            });
            what.push((Some(row_index), seed));
        }
    }
    // At the smallest seed: the seed the figures show.
    if let (Some(deepc), Some(&seed)) = (&config.deepc_alpha0, config.seeds.iter().min()) {
        jobs.push(Job {
            settings: job_settings(Policy::UpperLower, seed, scenario_vehicles, "alpha0"),
            deepc: Some(deepc.clone()),
        });
        what.push((None, seed));
    }
    let labels: Vec<String> = what
        .iter()
        .map(|(row, _)| {
            row.map_or_else(
                || "Upper + Lower, α = 0".to_owned(),
                |r| ROWS[r].label.to_owned(),
            )
        })
        .collect();
    let mut hear = |index: usize, result: &JobResult, finished: usize, total: usize| {
        on_done(
            &labels[index],
            what[index].1,
            &result.report,
            finished,
            total,
        );
    };
    let results = run_jobs(city, jobs, config.jobs, config.link, shutdown, &mut hear).await?;
    let mut outcomes = Vec::new();
    let mut alpha0 = None;
    for ((row, seed), result) in what.into_iter().zip(results) {
        match row {
            Some(row) => outcomes.push(RunOutcome {
                row,
                seed,
                report: result.report.clone(),
                result,
            }),
            None => alpha0 = Some(result),
        }
    }
    outcomes.sort_by_key(|o| (o.row, o.seed));
    Ok(ExperimentResults { outcomes, alpha0 })
}

/// Mean, standard deviation (n − 1) and the 25 % and 75 % quantiles.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
    /// 25 % quantile (linear interpolation).
    pub q25: f64,
    /// 75 % quantile.
    pub q75: f64,
}

/// The quantile `p` of sorted values (linear interpolation between ranks).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

impl Spread {
    /// Of `values`.
    pub fn of(values: &[f64]) -> Spread {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Spread {
            mean,
            std,
            q25: quantile(&sorted, 0.25),
            q75: quantile(&sorted, 0.75),
        }
    }
}

/// The spread of every metric of every row.
pub fn summarize(outcomes: &[RunOutcome]) -> BTreeMap<usize, [Spread; 4]> {
    let mut by_row: BTreeMap<usize, Vec<[f64; 4]>> = BTreeMap::new();
    for o in outcomes {
        by_row.entry(o.row).or_default().push(metrics(&o.report));
    }
    by_row
        .into_iter()
        .map(|(row, values)| {
            let spread = std::array::from_fn(|m| {
                Spread::of(&values.iter().map(|v| v[m]).collect::<Vec<_>>())
            });
            (row, spread)
        })
        .collect()
}

/// Row indices by decreasing mean answer rate.
pub fn ranking(summary: &BTreeMap<usize, [Spread; 4]>) -> Vec<usize> {
    let mut rows: Vec<usize> = summary.keys().copied().collect();
    rows.sort_by(|a, b| summary[b][0].mean.total_cmp(&summary[a][0].mean));
    rows
}

fn write(path: &Path, text: &str) -> Result<(), ExperimentError> {
    std::fs::write(path, text).map_err(|cause| ExperimentError::Write {
        path: path.to_owned(),
        cause,
    })
}

/// Writes `table.csv`, `table.md` and `runs.csv` into `dir`.
pub fn write_tables(
    dir: &Path,
    scenario: &str,
    outcomes: &[RunOutcome],
) -> Result<BTreeMap<usize, [Spread; 4]>, ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|cause| ExperimentError::Write {
        path: dir.to_owned(),
        cause,
    })?;
    let summary = summarize(outcomes);
    let seeds: Vec<u64> = {
        let mut s: Vec<u64> = outcomes.iter().map(|o| o.seed).collect();
        s.sort_unstable();
        s.dedup();
        s
    };
    let mut csv = String::from("row,policy,vehicles,metric,unit,mean,std,q25,q75,paper\n");
    let mut runs = String::from(
        "row,policy,vehicles,seed,answer_rate_pct,mean_wait_s,rebalancing_km,vur_pct,serving_share_pct,requests,answered\n",
    );
    for o in outcomes {
        let row = &ROWS[o.row];
        let m = metrics(&o.report);
        let _ = writeln!(
            runs,
            "{},{},{},{},{:.4},{:.3},{:.3},{:.4},{:.4},{},{}",
            row.label,
            row.policy.name(),
            o.report.vehicles,
            o.seed,
            m[0],
            m[1],
            m[2],
            m[3],
            100.0 * o.report.summary.serving_share,
            o.report.summary.requests,
            o.report.summary.answered
        );
    }
    let vehicles_of = |row: usize| {
        outcomes
            .iter()
            .find(|o| o.row == row)
            .map_or(0, |o| o.report.vehicles)
    };
    let mut md = format!(
        "# {scenario}: the paper's Table\n\nSeeds {seeds:?}; mean ± standard deviation, [25 %, 75 %] quantiles in brackets; the paper's value after the slash.\n\n| policy | vehicles | answer rate (%) | waiting time (s) | rebalancing (km) | VUR (%) |\n|---|---|---|---|---|---|\n"
    );
    for (&row, spread) in &summary {
        let r = &ROWS[row];
        let _ = write!(md, "| {} | {} |", r.label, vehicles_of(row));
        for (m, s) in spread.iter().enumerate() {
            let digits = if m == 2 { 0 } else { 1 };
            let _ = write!(
                md,
                " {:.d$} ± {:.d$} [{:.d$}, {:.d$}] / {:.d$} |",
                s.mean,
                s.std,
                s.q25,
                s.q75,
                r.paper[m],
                d = digits
            );
            let (name, unit) = METRICS[m];
            let _ = writeln!(
                csv,
                "{},{},{},{name},{unit},{:.4},{:.4},{:.4},{:.4},{}",
                r.label,
                r.policy.name(),
                vehicles_of(row),
                s.mean,
                s.std,
                s.q25,
                s.q75,
                r.paper[m]
            );
        }
        md.push('\n');
    }
    let ours: Vec<&str> = ranking(&summary).iter().map(|&r| ROWS[r].label).collect();
    let mut paper: Vec<usize> = summary.keys().copied().collect();
    paper.sort_by(|a, b| ROWS[*b].paper[0].total_cmp(&ROWS[*a].paper[0]));
    let paper: Vec<&str> = paper.iter().map(|&r| ROWS[r].label).collect();
    let _ = write!(
        md,
        "\nBy answer rate, ours: {}.\nBy answer rate, the paper's: {}.\n",
        ours.join(" > "),
        paper.join(" > ")
    );
    write(&dir.join("table.csv"), &csv)?;
    write(&dir.join("runs.csv"), &runs)?;
    write(&dir.join("table.md"), &md)?;
    Ok(summary)
}
