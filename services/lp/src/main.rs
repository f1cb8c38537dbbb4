//! `amod-lp`: the LP baseline node as a separate process.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use amod_bus::{ClockArgs, Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_lp::LpConfig;
use anyhow::Context;
use clap::Parser;

/// The amod LP baseline node (Alonso-Mora et al. 2017): every tick, the
/// empty vehicles are assigned to the pending unmatched requests,
/// min(#empty, #pending) pairs at least total travel time (an exact
/// assignment), and head for their request's origin. Silent during a run's
/// warm-up. Runs until SIGINT or SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "amod-lp", version, about, long_about = None)]
struct Args {
    /// Scenario file (TOML): the same as the fleet's.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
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
    let wall_clock = args
        .clock
        .wall_clock(scenario.lower.step_s, scenario.upper.step_s)?;
    let session = args.zenoh.open().await?;
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    let config = LpConfig {
        fleet: args.fleet,
        wall_clock,
    };
    let result = amod_lp::run(session.clone(), Arc::new(city), config, shutdown).await;
    let _ = session.close().await;
    let stats = result?;
    tracing::info!(?stats, "stopped");
    Ok(())
}

fn main() -> ExitCode {
    amod_bus::process_main(run(Args::parse()), |_| 1)
}
