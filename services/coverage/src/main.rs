//! `amod-coverage`: the lower-layer region node of one region.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use amod_bus::{ClockArgs, Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_coverage::NodeConfig;
use anyhow::Context;
use clap::Parser;

/// The amod region node: every tick, coverage targets for the idle vehicles
/// of one region (r-limited graph Voronoi cells, demand-weighted 1-median);
/// every upper step, the region's report; and the upper layer's transfers,
/// when a plan is in force. During a run's warm-up it acts as the
/// data-collection policy (coverage and the plan), whatever its flags.
/// Runs until SIGINT or SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "amod-coverage", version, about, long_about = None)]
struct Args {
    /// Scenario file (TOML): the same as the fleet's.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// The region this node serves (0-based, west to east).
    #[arg(long, value_name = "R")]
    region: u32,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    fleet: String,
    /// Only carry out the upper layer's transfers; give no coverage targets
    /// (the `upper` policy).
    #[arg(long)]
    no_coverage: bool,
    /// Wait for the upper layer's plan at every upper step before answering.
    #[arg(long)]
    expect_plan: bool,
    /// Serve only a run's warm-up, as the data-collection policy, then fall
    /// silent (stands in for a policy without region nodes, e.g. `none`).
    #[arg(long)]
    warmup_only: bool,
    /// r of the r-limited cells, seconds of travel (default: the scenario's lower.radius_s).
    #[arg(long, value_name = "SECONDS")]
    radius: Option<f64>,
    #[command(flatten)]
    clock: ClockArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

async fn run(args: Args) -> anyhow::Result<()> {
    let scenario = Scenario::read(&args.scenario)?;
    let city = City::load(&scenario, args.data_dir.as_deref())
        .with_context(|| format!("cannot load the city of {}", args.scenario.display()))?;
    let radius_s = args.radius.unwrap_or(scenario.lower.radius_s);
    if !(radius_s.is_finite() && radius_s > 0.0) {
        anyhow::bail!("--radius must be a positive number of seconds (got {radius_s})");
    }
    let wall_clock = args
        .clock
        .wall_clock(scenario.lower.step_s, scenario.upper.step_s)?;
    let config = NodeConfig {
        fleet: args.fleet,
        region: args.region,
        coverage: !args.no_coverage,
        expect_plan: args.expect_plan,
        radius_s,
        warmup_only: args.warmup_only,
        wall_clock,
    };
    let session = args.zenoh.open().await?;
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let result = amod_coverage::run(session.clone(), Arc::new(city), config, shutdown).await;
    let _ = session.close().await;
    let stats = result?;
    tracing::info!(?stats, "stopped");
    Ok(())
}

fn main() -> ExitCode {
    amod_bus::process_main(run(Args::parse()), |_| 1)
}
