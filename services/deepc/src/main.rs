//! `amod-deepc`: the upper-layer node as a separate process.

use std::path::PathBuf;
use std::process::ExitCode;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_deepc::data::CollectedData;
use amod_deepc::{DeepcSettings, PlannerConfig, PlannerMode};
use amod_deepc_core::{Dims, Model, Weights};
use anyhow::Context;
use clap::Parser;

/// The amod upper-layer node: at every upper step, from the region reports
/// and the demand forecast, the DeePC transfer plan for the next step (or,
/// with --random, random ratios for data collection). Runs until SIGINT or
/// SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "amod-deepc", version, about, long_about = None)]
struct Args {
    /// Scenario file (TOML): the same as the fleet's.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Collected data (from `amod-sim collect`); required unless --random.
    #[arg(long, value_name = "FILE", required_unless_present = "random")]
    data: Option<PathBuf>,
    /// Plan random ratios (the data-collection policy) instead of DeePC.
    #[arg(long)]
    random: bool,
    /// α of the objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
    /// Keep the rolling window in FILE, and resume from it at start.
    #[arg(long, value_name = "FILE")]
    window: Option<PathBuf>,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    fleet: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

async fn run(args: Args) -> anyhow::Result<()> {
    let scenario = Scenario::read(&args.scenario)?;
    let city = City::load(&scenario, args.data_dir.as_deref())
        .with_context(|| format!("cannot load the city of {}", args.scenario.display()))?;
    let u = &scenario.upper;
    let mode = if args.random {
        PlannerMode::Random
    } else {
        let path = args
            .data
            .as_deref()
            .context("--data FILE is required without --random")?;
        let data = CollectedData::read(path)?;
        let r = city.partition.count();
        if data.regions != r {
            anyhow::bail!(
                "{}: data for {} regions, the city has {r}",
                path.display(),
                data.regions
            );
        }
        let weights = Weights {
            alpha: args.alpha.unwrap_or(u.alpha),
            q: u.q
                .clone()
                .unwrap_or_else(|| scenario.regions.phi_o.clone()),
            r: u.r_km
                .clone()
                .unwrap_or_else(|| city.transfer_km.clone())
                .into_iter()
                .flatten()
                .collect(),
            lambda_g: u.lambda_g,
            lambda_y: u.lambda_y,
        };
        let dims = Dims {
            regions: r,
            t_ini: u.t_ini,
            horizon: u.horizon,
        };
        let model = Model::new(&data.samples(), dims, weights)?;
        PlannerMode::Deepc(DeepcSettings {
            model: std::sync::Arc::new(model),
            t_ini: u.t_ini,
            horizon: u.horizon,
            time_limit_s: 5.0,
            window_file: args.window.clone(),
        })
    };
    let config = PlannerConfig {
        fleet: args.fleet,
        regions: city.partition.count(),
        scenario: scenario.name.clone(),
        step_s: u.step_s,
        mode,
    };
    let session = args.zenoh.open().await?;
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let result = amod_deepc::run(session.clone(), config, shutdown).await;
    let _ = session.close().await;
    let output = result?;
    tracing::info!(plans = output.plans, "stopped");
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
