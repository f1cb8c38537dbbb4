//! `amod-sim`: the amod fleet simulator's command line.

use std::path::PathBuf;
use std::process::ExitCode;

use amod_city::{City, Scenario};
use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_driver::network_report::NetworkReport;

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
}

#[derive(Debug, clap::Args)]
struct NetworkArgs {
    /// Scenario file (TOML), e.g. scenarios/builtin.toml.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Seed of the sampled requests (default: the scenario's first seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn network(args: &NetworkArgs) -> anyhow::Result<()> {
    let scenario = Scenario::read(&args.scenario)?;
    let city = City::load(&scenario, args.data_dir.as_deref())
        .with_context(|| format!("cannot load the city of {}", args.scenario.display()))?;
    let seed = args.seed.unwrap_or(scenario.seeds[0]);
    let report = NetworkReport::new(&city, seed);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let result = match &cli.command {
        Command::Network(args) => network(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // Reported here, not returned from main: no backtrace for user errors.
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
