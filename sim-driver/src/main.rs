//! `amod-sim`: the amod fleet simulator's command line.

mod bench;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_driver::experiment::{ExperimentConfig, ExperimentError};
use sim_driver::fleet::{ClockMode, FleetError};
use sim_driver::launch::LaunchError;
use sim_driver::network_report::NetworkReport;
use sim_driver::run::{Policy, RunError, RunSettings, Warmup};

/// The amod fleet simulator: autonomous mobility-on-demand with hierarchical
/// vehicle repositioning (DeePC between regions, coverage control inside them).
#[derive(Debug, Parser)]
#[command(name = "amod-sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Load a scenario's city and report its network, regions, L^IJ, the
    /// elbow table and the demand summary.
    Network(NetworkArgs),
    /// Simulate a scenario under a policy, over Zenoh, and report the metrics.
    Run(RunArgs),
    /// Collect data for the upper layer: run the fleet with coverage control
    /// and random transfer ratios every upper step, and record (u, w, y, e).
    Collect(CollectArgs),
    /// Measure the simulator's speed (release build recommended).
    Bench(bench::BenchArgs),
    /// Reproduce the paper's Table: upper + lower, upper only, lower only,
    /// no control, LP and no control with 1.5× the fleet, over several
    /// seeds (same fleet and requests per seed), into DIR/table.md,
    /// DIR/table.csv and DIR/runs.csv.
    Experiment(ExperimentArgs),
    /// The paper's sensitivity studies of upper + lower, each with its CSV
    /// and figure in DIR: α, forecast noise, and a λ_g × λ_y grid.
    Sweep(SweepArgs),
}

#[derive(Debug, clap::Args)]
struct SweepArgs {
    #[command(subcommand)]
    kind: SweepKind,
}

#[derive(Debug, Subcommand)]
enum SweepKind {
    /// α from --from to --to in steps of --step (default 0..300 by 25),
    /// 15 seeds each: answer rate and accumulated rebalancing cost, mean
    /// and central 25/50/75/90 % bands (sweep_alpha.png, sweep_alpha.csv).
    Alpha(SweepAlphaArgs),
    /// The noisy oracle forecast at SNR 10, 12.5, …, 25 dB, 5 seeds each,
    /// with the noise-free forecast and no control for reference
    /// (sweep_noise.png, sweep_noise.csv).
    Noise(SweepNoiseArgs),
    /// A grid over λ_g and λ_y, 3 seeds each, as a table (sweep_lambda.md,
    /// sweep_lambda.csv).
    Lambda(SweepLambdaArgs),
}

#[derive(Debug, clap::Args)]
struct SweepCommon {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Directory for the results (created if needed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs at a time (each run uses about one core).
    #[arg(long, default_value_t = 2, value_name = "N")]
    jobs: usize,
}

#[derive(Debug, clap::Args)]
struct SweepAlphaArgs {
    #[command(flatten)]
    common: SweepCommon,
    /// Seeds: `A..B` (inclusive) or a comma list.
    #[arg(long, value_parser = parse_seeds, default_value = "1..15", value_name = "SEEDS")]
    seeds: Seeds,
    /// First α.
    #[arg(long, default_value_t = 0.0)]
    from: f64,
    /// Last α.
    #[arg(long, default_value_t = 300.0)]
    to: f64,
    /// Step of α.
    #[arg(long, default_value_t = 25.0)]
    step: f64,
}

#[derive(Debug, clap::Args)]
struct SweepNoiseArgs {
    #[command(flatten)]
    common: SweepCommon,
    /// Seeds: `A..B` (inclusive) or a comma list.
    #[arg(long, value_parser = parse_seeds, default_value = "1..5", value_name = "SEEDS")]
    seeds: Seeds,
    /// SNR values, dB, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "10,12.5,15,17.5,20,22.5,25",
        value_name = "DB"
    )]
    snr: Vec<f64>,
}

#[derive(Debug, clap::Args)]
struct SweepLambdaArgs {
    #[command(flatten)]
    common: SweepCommon,
    /// Seeds: `A..B` (inclusive) or a comma list.
    #[arg(long, value_parser = parse_seeds, default_value = "1..3", value_name = "SEEDS")]
    seeds: Seeds,
    /// λ_g values, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "10,100,1000,10000",
        value_name = "X"
    )]
    lambda_g: Vec<f64>,
    /// λ_y values, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01,1,100",
        value_name = "X"
    )]
    lambda_y: Vec<f64>,
}

async fn sweep(args: &SweepArgs) -> anyhow::Result<()> {
    let common = match &args.kind {
        SweepKind::Alpha(a) => &a.common,
        SweepKind::Noise(a) => &a.common,
        SweepKind::Lambda(a) => &a.common,
    };
    if common.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    let finite = |name: &str, xs: &[f64]| -> anyhow::Result<()> {
        if xs.is_empty() || xs.iter().any(|x| !x.is_finite()) {
            anyhow::bail!("{name} needs finite numbers");
        }
        Ok(())
    };
    match &args.kind {
        SweepKind::Alpha(a) => {
            finite("--from/--to/--step", &[a.from, a.to, a.step])?;
            if a.step <= 0.0 || a.to < a.from || a.from < 0.0 {
                anyhow::bail!("α needs 0 ≤ --from ≤ --to and --step > 0");
            }
        }
        SweepKind::Noise(a) => finite("--snr", &a.snr)?,
        SweepKind::Lambda(a) => {
            finite("--lambda-g", &a.lambda_g)?;
            finite("--lambda-y", &a.lambda_y)?;
            if a.lambda_g.iter().chain(&a.lambda_y).any(|&x| x < 0.0) {
                anyhow::bail!("λ_g and λ_y must not be negative");
            }
        }
    }
    let city = Arc::new(common.scenario.load()?);
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let started = std::time::Instant::now();
    let data = common.scenario.deepc_data(&city, &shutdown).await?;
    let mut on_done = run_printer();
    let out = &common.out;
    let jobs = common.jobs;
    match &args.kind {
        SweepKind::Alpha(a) => {
            let steps = ((a.to - a.from) / a.step + 1e-9).floor() as usize;
            let alphas: Vec<f64> = (0..=steps).map(|k| a.from + k as f64 * a.step).collect();
            let seeds = &a.seeds.0;
            sim_driver::sweep::alpha(
                &city,
                &data,
                &alphas,
                seeds,
                jobs,
                out,
                shutdown,
                &mut on_done,
            )
            .await?;
        }
        SweepKind::Noise(a) => {
            let seeds = &a.seeds.0;
            sim_driver::sweep::noise(
                &city,
                &data,
                &a.snr,
                seeds,
                jobs,
                out,
                shutdown,
                &mut on_done,
            )
            .await?;
        }
        SweepKind::Lambda(a) => {
            let (g, y, seeds) = (&a.lambda_g, &a.lambda_y, &a.seeds.0);
            let table = sim_driver::sweep::lambda(
                &city,
                &data,
                g,
                y,
                seeds,
                jobs,
                out,
                shutdown,
                &mut on_done,
            )
            .await?;
            print!("{table}");
        }
    }
    eprintln!(
        "done in {:.1} s; results in {}",
        started.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
struct ExperimentArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Directory for the results (created if needed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seeds: `A..B` (inclusive) or a comma list (default: the scenario's).
    #[arg(long, value_parser = parse_seeds, value_name = "SEEDS")]
    seeds: Option<Seeds>,
    /// Runs at a time (each run uses about one core).
    #[arg(long, default_value_t = 2, value_name = "N")]
    jobs: usize,
    /// α of the DeePC objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
}

/// A list of seeds (one clap value).
#[derive(Debug, Clone)]
struct Seeds(Vec<u64>);

fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let bad = || {
        format!("bad seeds {text:?}: use A..B (inclusive, e.g. 1..5) or a comma list (e.g. 1,3,7)")
    };
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if a > b {
            return Err(bad());
        }
        (a..=b).collect()
    } else {
        text.split(',')
            .map(|s| s.trim().parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?
    };
    if seeds.is_empty() {
        return Err(bad());
    }
    Ok(Seeds(seeds))
}

async fn experiment(args: &ExperimentArgs) -> anyhow::Result<()> {
    if args.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    let city = Arc::new(args.scenario.load()?);
    let seeds = args
        .seeds
        .clone()
        .map_or_else(|| city.scenario.seeds.clone(), |s| s.0);
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let started = std::time::Instant::now();
    let data = args.scenario.deepc_data(&city, &shutdown).await?;
    let alpha = args.alpha.unwrap_or(city.scenario.upper.alpha);
    let deepc = sim_driver::collect::deepc_settings(&city, &data, alpha)?;
    let deepc_alpha0 = Some(sim_driver::collect::deepc_settings(&city, &data, 0.0)?);
    eprintln!(
        "DeePC model ready after {:.1} s; {} runs ({} rows × {} seeds), {} at a time",
        started.elapsed().as_secs_f64(),
        sim_driver::experiment::ROWS.len() * seeds.len(),
        sim_driver::experiment::ROWS.len(),
        seeds.len(),
        args.jobs
    );
    let config = ExperimentConfig {
        seeds,
        jobs: args.jobs,
        deepc,
        deepc_alpha0,
        link: sim_driver::experiment::Link::Shared,
    };
    let mut on_done = run_printer();
    let results = sim_driver::experiment::run_all(&city, &config, shutdown, &mut on_done).await?;
    sim_driver::experiment::write_tables(&args.out, &city.scenario.name, &results.outcomes)?;
    sim_driver::figures::experiment_figures(&args.out, &city, &results)?;
    let table = std::fs::read_to_string(args.out.join("table.md"))?;
    print!("{table}");
    eprintln!(
        "done in {:.1} s; results in {}",
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, Clone, clap::Args)]
struct ScenarioArgs {
    /// Scenario file (TOML), e.g. scenarios/builtin.toml.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
}

impl ScenarioArgs {
    fn load(&self) -> anyhow::Result<City> {
        let scenario = Scenario::read(&self.scenario)?;
        City::load(&scenario, self.data_dir.as_deref())
            .with_context(|| format!("cannot load the city of {}", self.scenario.display()))
    }

    /// The DeePC data of `city`'s scenario: cached, or collected now (with
    /// progress on stderr) and cached.
    async fn deepc_data(
        &self,
        city: &City,
        shutdown: &Shutdown,
    ) -> anyhow::Result<amod_deepc::data::CollectedData> {
        let mut progress = progress_printer("collecting data for DeePC".into());
        Ok(sim_driver::collect::cached_or_collect(
            &city.scenario,
            self.data_dir.as_deref(),
            shutdown.clone(),
            &mut progress,
        )
        .await?)
    }
}

#[derive(Debug, clap::Args)]
struct NetworkArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Seed of the sampled requests (default: the scenario's first seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Repositioning policy.
    #[arg(long, value_enum, default_value = "none")]
    policy: Policy,
    /// Fleet size (default: the scenario's). A larger fleet is the same
    /// vehicles plus more, placed uniformly at random at the start.
    #[arg(long)]
    vehicles: Option<usize>,
    /// Seed of the fleet and the requests (default: the scenario's first seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object with the metrics instead of text.
    #[arg(long)]
    json: bool,
    /// Write the time series (empty vehicles per region, states; per minute) as CSV into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Live mode: never wait for the nodes; pace simulated time by the wall clock.
    #[arg(long)]
    live: bool,
    /// In live mode, simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0, requires = "live", value_name = "X")]
    speed: f64,
    /// In live mode, behave like a real fleet: publish no clock (and no
    /// forecast); the nodes act on their own wall clocks (`--own-clock
    /// --clock-speed X --clock-seed SEED`, X the --speed), which number the
    /// ticks from the Unix epoch. The run starts at the next upper-step
    /// boundary of that clock. Needs `--warmup idle`.
    #[arg(long, requires = "live")]
    no_clock: bool,
    /// Lockstep: longest wait for one tick's answers, seconds.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    answer_timeout: f64,
    /// Longest wait for the policy's nodes to come up, seconds.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    startup_timeout: f64,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    fleet: String,
    /// α of the DeePC objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
    /// DeePC's demand forecast: `oracle` (the true future counts), `noisy:<SNR dB>`
    /// (the oracle with Gaussian noise on each OD cell) or `history` (the
    /// mean of the last T_ini steps, from the past only).
    #[arg(long, default_value = "oracle", value_parser = parse_forecast, value_name = "KIND")]
    forecast: ForecastChoice,
    /// What controls the fleet during the warm-up before the evaluation
    /// window: `collection`, the data-collection policy (random transfer
    /// ratios and coverage), identical for every policy; or `idle`, nothing.
    #[arg(long, value_enum, default_value = "collection")]
    warmup: Warmup,
    /// Zenoh session. Without --connect/--listen/--config every node runs
    /// inside this process on one isolated session; with them, the policy's
    /// nodes are external processes reached through the given endpoints.
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Debug, clap::Args)]
struct CollectArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Upper steps to record (the scenario's upper.t_d by default).
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of the fleet, the requests and the random ratios. The default is
    /// the seed `run` collects its own (cached) data with, so that an
    /// external `amod-deepc --data FILE` reproduces the one-process run.
    #[arg(long, default_value_t = sim_driver::collect::COLLECTION_SEED)]
    seed: u64,
    /// The data file to write (JSON, see docs/deepc.md).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// State dimension n assumed by the excitation check (depth T_ini + N + n).
    #[arg(long, default_value_t = 5)]
    state_dim: usize,
}

async fn collect(args: &CollectArgs) -> anyhow::Result<()> {
    let mut scenario = Scenario::read(&args.scenario.scenario)?;
    let steps = args.steps.unwrap_or(scenario.upper.t_d);
    if steps == 0 {
        anyhow::bail!("--steps must be at least 1");
    }
    let step_s = scenario.upper.step_s;
    sim_driver::collect::frame(&mut scenario, steps);
    let city = Arc::new(
        City::load(&scenario, args.scenario.data_dir.as_deref()).with_context(|| {
            format!(
                "cannot load the city of {}",
                args.scenario.scenario.display()
            )
        })?,
    );
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let mut progress = progress_printer(format!("collect {steps} steps"));
    let started = std::time::Instant::now();
    let data =
        sim_driver::collect::collect(city.clone(), args.seed, steps, shutdown, &mut progress)
            .await?;
    let wall = started.elapsed().as_secs_f64();
    data.write(&args.out)?;
    let samples = data.samples();
    let r = city.partition.count();
    let depth = scenario.upper.t_ini + scenario.upper.horizon + args.state_dim;
    let (rank, rows) = match amod_deepc_core::input_hankel(&samples, r, depth) {
        Some(h) => (amod_deepc_core::rank(&h), h.nrows()),
        None => (0, depth * (r * r + 2 * r - 1)),
    };
    println!(
        "collected {} steps ({} simulated hours) in {wall:.1} s into {}",
        samples.len(),
        samples.len() as f64 * step_s / 3600.0,
        args.out.display()
    );
    println!(
        "Hankel matrix of col(u, w) (w without its redundant last destination entry), depth T_ini + N + n = {depth}: rank {rank} of {rows} rows"
    );
    if rank < rows {
        eprintln!(
            "warning: the data is not persistently exciting of order {depth}: rank {rank} < {rows}; collect more steps or vary the ratios more"
        );
    }
    Ok(())
}

/// The `--forecast` choice.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ForecastChoice {
    Oracle,
    Noisy(f64),
    History,
}

fn parse_forecast(text: &str) -> Result<ForecastChoice, String> {
    match text {
        "oracle" => Ok(ForecastChoice::Oracle),
        "history" => Ok(ForecastChoice::History),
        _ => match text.strip_prefix("noisy:").map(str::parse::<f64>) {
            Some(Ok(snr)) if snr.is_finite() => Ok(ForecastChoice::Noisy(snr)),
            _ => Err(format!(
                "unknown forecast {text:?}: use oracle, noisy:<SNR dB> (e.g. noisy:15) or history"
            )),
        },
    }
}

fn network(args: &NetworkArgs) -> anyhow::Result<()> {
    let city = args.scenario.load()?;
    let seed = args.seed.unwrap_or(city.scenario.seeds[0]);
    let report = NetworkReport::new(&city, seed);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

/// A line on stderr for every finished run of a batch.
fn run_printer() -> impl FnMut(&str, u64, &sim_driver::run::RunReport, usize, usize) + Send {
    |label, seed, report, done, total| {
        eprintln!(
            "[{done}/{total}] {label} seed {seed}: answer rate {:.2} %, wait {:.1} s ({:.1} s)",
            100.0 * report.answer_rate,
            report.mean_wait_s,
            report.wall_s
        );
    }
}

/// A progress line on stderr, when it is a terminal.
fn progress_printer(label: String) -> impl FnMut(f64, f64) + Send {
    let terminal = std::io::stderr().is_terminal();
    let mut last = -1i64;
    move |now, end| {
        if !terminal {
            return;
        }
        let percent = (100.0 * now / end.max(1.0)) as i64;
        if percent != last {
            last = percent;
            eprint!(
                "\r{label}: {:6.2} h of {:.2} h simulated ({percent:3}%)",
                now / 3600.0,
                end / 3600.0
            );
            if now >= end {
                eprintln!();
            }
        }
    }
}

async fn run(args: &RunArgs) -> anyhow::Result<()> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        anyhow::bail!(
            "--speed must be a positive number of simulated seconds per second (got {})",
            args.speed
        );
    }
    if !(args.answer_timeout.is_finite() && args.answer_timeout > 0.0) {
        anyhow::bail!("--answer-timeout must be a positive number of seconds");
    }
    if !(args.startup_timeout.is_finite() && args.startup_timeout >= 0.0) {
        anyhow::bail!("--startup-timeout must be a number of seconds");
    }
    if args.vehicles == Some(0) {
        anyhow::bail!("--vehicles must be at least 1");
    }
    if args.no_clock && args.warmup == Warmup::Collection {
        anyhow::bail!(
            "--no-clock needs --warmup idle: nodes on their own clocks cannot be told that a warm-up is in progress"
        );
    }
    let city = Arc::new(args.scenario.load()?);
    let settings = RunSettings {
        policy: args.policy,
        seed: args.seed.unwrap_or(city.scenario.seeds[0]),
        vehicles: args.vehicles.unwrap_or(city.scenario.fleet.vehicles),
        mode: if args.live {
            ClockMode::Live {
                speed: args.speed,
                publish_clock: !args.no_clock,
            }
        } else {
            ClockMode::Lockstep {
                answer_timeout: Duration::from_secs_f64(args.answer_timeout),
            }
        },
        fleet: args.fleet.clone(),
        startup_timeout: Duration::from_secs_f64(args.startup_timeout),
        forecast: match args.forecast {
            ForecastChoice::Noisy(snr_db) => sim_driver::fleet::Forecast::Noisy { snr_db },
            _ => sim_driver::fleet::Forecast::Oracle,
        },
        warmup: args.warmup,
    };
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    // DeePC needs collected data: cached, or collected first.
    let deepc =
        if matches!(args.policy, Policy::Upper | Policy::UpperLower) && !args.zenoh.is_external() {
            let data = args.scenario.deepc_data(&city, &shutdown).await?;
            let alpha = args.alpha.unwrap_or(city.scenario.upper.alpha);
            let mut settings = sim_driver::collect::deepc_settings(&city, &data, alpha)?;
            if args.forecast == ForecastChoice::History {
                settings.forecast = amod_deepc::ForecastSource::History;
            }
            Some(settings)
        } else {
            None
        };
    let session = args.zenoh.open().await?;
    let mut progress =
        progress_printer(format!("{} seed {}", settings.policy.name(), settings.seed));
    // Without external endpoints the policy's nodes run here, on this
    // session; the warm-up's stand-ins always do.
    let result = sim_driver::launch::run_with_nodes(
        &session,
        &session,
        &city,
        &settings,
        deepc,
        !args.zenoh.is_external(),
        shutdown,
        &mut progress,
    )
    .await;
    let _ = session.close().await;
    let (report, sim) = result?;
    if let Some(dir) = &args.out {
        sim_driver::run::write_series(dir, &sim)
            .with_context(|| format!("cannot write the time series into {}", dir.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} | {} | seed {} | {} vehicles\n  requests {}  answered {}  cancelled {}\n  answer rate {:.1} %  mean wait {:.1} s  rebalancing {:.1} km  VUR {:.1} %  (serving share {:.1} %)\n  cancelled by region {:?}\n  rejected messages {}  ticks {}  wall {:.2} s (warm-up {:.2} s)",
            report.scenario,
            report.policy,
            report.seed,
            report.vehicles,
            report.requests,
            report.answered,
            report.cancelled,
            100.0 * report.answer_rate,
            report.mean_wait_s,
            report.rebalancing_km,
            100.0 * report.vur,
            100.0 * report.serving_share,
            report.cancelled_by_region,
            report.rejected_messages,
            report.ticks,
            report.wall_s,
            report.warmup_wall_ms / 1000.0
        );
    }
    Ok(())
}

/// Whether a run stopped on SIGINT/SIGTERM (exit code 130).
fn interrupted(error: &anyhow::Error) -> bool {
    use sim_driver::sweep::SweepError;
    let run = |e: &RunError| matches!(e, RunError::Fleet(FleetError::Interrupted { .. }));
    let launch = |e: &LaunchError| matches!(e, LaunchError::Run(r) if run(r));
    let experiment = |e: &ExperimentError| matches!(e, ExperimentError::Run(l) if launch(l));
    error.downcast_ref::<RunError>().is_some_and(run)
        || error.downcast_ref::<LaunchError>().is_some_and(launch)
        || error
            .downcast_ref::<ExperimentError>()
            .is_some_and(experiment)
        || error
            .downcast_ref::<SweepError>()
            .is_some_and(|e| matches!(e, SweepError::Run(x) if experiment(x)))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    amod_bus::process_main(
        async move {
            match &cli.command {
                Command::Network(args) => network(args),
                Command::Run(args) => run(args).await,
                Command::Collect(args) => collect(args).await,
                Command::Bench(args) => bench::run(args).await,
                Command::Experiment(args) => experiment(args).await,
                Command::Sweep(args) => sweep(args).await,
            }
        },
        |error: &anyhow::Error| {
            if interrupted(error) { 130 } else { 1 }
        },
    )
}
