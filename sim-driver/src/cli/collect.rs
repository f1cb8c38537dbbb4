//! `amod-sim collect`: record data for the upper layer (DeePC) into a file.

use std::path::PathBuf;
use std::sync::Arc;

use amod_bus::Shutdown;
use amod_city::City;
use anyhow::Context;

use super::{ScenarioArgs, progress_printer};

/// Arguments of `amod-sim collect`.
#[derive(Debug, clap::Args)]
pub struct CollectArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Upper steps to record (the scenario's upper.t_d by default).
    #[arg(long, value_parser = super::at_least_one)]
    steps: Option<usize>,
    /// Seed of the fleet, the requests and the random ratios. The default is
    /// the scenario's `upper.collection_seed` (1000003 unless set), the seed
    /// `run` collects its own (cached) data with, so that an external
    /// `amod-deepc --data FILE` reproduces the one-process run.
    #[arg(long)]
    seed: Option<u64>,
    /// The data file to write (JSON, see docs/deepc.md).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// State dimension n assumed by the excitation check (depth T_ini + N + n).
    #[arg(long, default_value_t = 5)]
    state_dim: usize,
}

/// Collects the data, writes it, and reports whether it is persistently
/// exciting (a warning on stderr when it is not).
pub async fn run(args: &CollectArgs) -> anyhow::Result<()> {
    let mut scenario = args.scenario.scenario()?;
    let steps = args.steps.unwrap_or(scenario.upper.t_d);
    if steps == 0 {
        // --steps is checked by clap; the scenario's may still be 0.
        anyhow::bail!("upper.t_d of the scenario must be at least 1 (or give --steps)");
    }
    super::check_out_file(&args.out)?;
    let step_s = scenario.upper.step_s;
    let seed = args.seed.unwrap_or(scenario.upper.collection_seed);
    // The city is loaded from the scenario framed for collection, so not
    // through `ScenarioArgs::load`.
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
        sim_driver::collect::collect(city.clone(), seed, steps, shutdown, &mut progress).await?;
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
