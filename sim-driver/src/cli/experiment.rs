//! `amod-sim experiment`: the paper's Table, every row over several seeds.

use std::path::PathBuf;
use std::sync::Arc;

use amod_bus::Shutdown;
use sim_driver::experiment::ExperimentConfig;

use super::{ScenarioArgs, Seeds, parse_seeds, run_printer};

/// Arguments of `amod-sim experiment`.
#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Directory for the results (created if needed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seeds: `A..B` (inclusive) or a comma list (default: the scenario's).
    #[arg(long, value_parser = parse_seeds, value_name = "SEEDS")]
    seeds: Option<Seeds>,
    /// Runs at a time (each run uses about one core).
    #[arg(long, default_value_t = 2, value_name = "N", value_parser = super::at_least_one)]
    jobs: usize,
    /// α of the DeePC objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
}

/// Runs every row of the Table for every seed, writes the tables and
/// figures into `--out`, and prints the Markdown table on stdout.
pub async fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    super::check_out_dir(&args.out)?;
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
