//! `amod-deepc`: the upper-layer node as a separate process.

use std::path::PathBuf;
use std::process::ExitCode;

use amod_bus::{ClockArgs, Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_deepc::data::CollectedData;
use amod_deepc::{DeepcSettings, PlannerConfig, PlannerMode};
use anyhow::Context;
use clap::Parser;

/// The amod upper-layer node: at every upper step, from the region reports
/// and the demand forecast, the DeePC transfer plan for the next step (or,
/// with --random, random ratios for data collection). During a run's warm-up
/// it plans random ratios whatever its mode, so that its past is real
/// data-collection data. Runs until SIGINT or SIGTERM.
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
    #[arg(long, value_name = "FILE", required_unless_present_any = ["random", "warmup_only"])]
    data: Option<PathBuf>,
    /// Plan random ratios (the data-collection policy) instead of DeePC.
    #[arg(long)]
    random: bool,
    /// Serve only a run's warm-up (random plans), then fall silent: stands
    /// in for a policy without an upper layer (e.g. `lower`). Implies --random.
    #[arg(long)]
    warmup_only: bool,
    /// α of the objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
    /// Forecast from the node's own past (the mean of the last T_ini steps)
    /// instead of the `forecast` topic.
    #[arg(long)]
    history_forecast: bool,
    /// Keep the rolling window in FILE, and resume from it at start.
    #[arg(long, value_name = "FILE")]
    window: Option<PathBuf>,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    fleet: String,
    #[command(flatten)]
    clock: ClockArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

async fn run(args: Args) -> anyhow::Result<()> {
    let scenario = Scenario::read(&args.scenario)?;
    let city = City::load(&scenario, args.data_dir.as_deref())
        .with_context(|| format!("cannot load the city of {}", args.scenario.display()))?;
    let u = &scenario.upper;
    let mode = if args.random || args.warmup_only {
        PlannerMode::Random
    } else {
        let path = args
            .data
            .as_deref()
            .context("--data FILE is required without --random")?;
        let data = CollectedData::read(path)?;
        let alpha = args.alpha.unwrap_or(u.alpha);
        let mut settings = DeepcSettings::for_city(&city, &data, alpha, args.window.clone())
            .with_context(|| format!("cannot build the DeePC model from {}", path.display()))?;
        if args.history_forecast {
            settings.forecast = amod_deepc::ForecastSource::History;
        } else if args.clock.own_clock {
            tracing::warn!(
                "--own-clock without --history-forecast: a fleet without a clock publishes no forecast, so the node waits for one from another publisher on the forecast topic"
            );
        }
        PlannerMode::Deepc(settings)
    };
    let wall_clock = args
        .clock
        .wall_clock(scenario.lower.step_s, scenario.upper.step_s)?;
    let config = PlannerConfig {
        fleet: args.fleet,
        regions: city.partition.count(),
        scenario: scenario.name.clone(),
        step_s: u.step_s,
        mode,
        warmup_only: args.warmup_only,
        wall_clock,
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
    amod_bus::process_main(run(Args::parse()), |_| 1)
}
