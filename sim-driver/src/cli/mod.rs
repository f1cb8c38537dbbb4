//! The `amod-sim` command line: the parser, the pieces several subcommands
//! share, and one module per subcommand with its arguments and body.

mod bench;
mod collect;
mod experiment;
mod network;
mod run;
mod sweep;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use amod_bus::Shutdown;
use amod_city::scenario::Override;
use amod_city::{City, Scenario};
use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_driver::experiment::ExperimentError;
use sim_driver::fleet::FleetError;
use sim_driver::launch::LaunchError;

/// The amod fleet simulator: autonomous mobility-on-demand with hierarchical
/// vehicle repositioning (DeePC between regions, coverage control inside them).
#[derive(Debug, Parser)]
#[command(name = "amod-sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands.
// The doc comments of the variants are the subcommands' help texts: clap
// applies them after those of the argument structs, so they win.
#[derive(Debug, Subcommand)]
enum Command {
    /// Load a scenario's city and report its network, regions, L^IJ, the
    /// elbow table and the demand summary; with --export DIR, also write
    /// the city for an outside simulator (network.graphml, regions.json,
    /// timing.json) into DIR.
    Network(network::NetworkArgs),
    /// Simulate a scenario under a policy, over Zenoh, and report the metrics.
    Run(Box<run::RunArgs>),
    /// Collect data for the upper layer: run the fleet with coverage control
    /// and random transfer ratios every upper step, and record (u, w, y, e).
    Collect(collect::CollectArgs),
    /// Measure the simulator's speed (release build recommended).
    Bench(bench::BenchArgs),
    /// Reproduce the paper's Table: upper + lower, upper only, lower only,
    /// no control, LP and no control with 1.5× the fleet, over several
    /// seeds (same fleet and requests per seed), into DIR/table.md,
    /// DIR/table.csv and DIR/runs.csv.
    Experiment(experiment::ExperimentArgs),
    /// The paper's sensitivity studies of upper + lower, each with its CSV
    /// and figure in DIR: α, forecast noise, and a λ_g × λ_y grid.
    Sweep(sweep::SweepArgs),
}

/// Parses the command line and runs the subcommand; exit code 130 when a
/// run, an experiment or a sweep stopped on SIGINT/SIGTERM, 1 on any other
/// error (an interrupted data collection included).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    amod_bus::process_main(
        async move {
            match &cli.command {
                Command::Network(args) => network::run(args),
                Command::Run(args) => run::run(args).await,
                Command::Collect(args) => collect::run(args).await,
                Command::Bench(args) => bench::run(args).await,
                Command::Experiment(args) => experiment::run(args).await,
                Command::Sweep(args) => sweep::run(args).await,
            }
        },
        |error: &anyhow::Error| {
            if interrupted(error) { 130 } else { 1 }
        },
    )
}

/// The scenario flags every subcommand but `bench` takes.
#[derive(Debug, Clone, clap::Args)]
struct ScenarioArgs {
    /// Scenario file (TOML), e.g. scenarios/builtin.toml.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Sets one scenario key over the file's value, checked as if written in
    /// the file (repeatable; a later one wins), e.g. `--set
    /// demand.profile=trips --set fleet.vehicles=450`. VALUE is TOML; a bare
    /// word is a string. Results then carry the scenario's `name`: set it too
    /// (`--set name=…`) to tell the outputs apart.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = Override::parse)]
    overrides: Vec<Override>,
}

impl ScenarioArgs {
    /// The scenario file with the `--set` overrides applied.
    fn scenario(&self) -> anyhow::Result<Scenario> {
        Ok(Scenario::read_with(&self.scenario, &self.overrides)?)
    }

    /// The city of the scenario file, its data paths resolved against
    /// `--data-dir`.
    fn load(&self) -> anyhow::Result<City> {
        let scenario = self.scenario()?;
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

/// Checks before a run that `dir` (an `--out` directory) exists or can be
/// made and can be written, so that a run's results are never lost to a
/// path found wrong only at its end.
fn check_out_dir(dir: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--out {}: cannot create the directory", dir.display()))?;
    probe_writable(dir)
        .with_context(|| format!("--out {}: cannot write into the directory", dir.display()))
}

/// Writes and removes an empty file in `dir`: whether files can be made there.
fn probe_writable(dir: &std::path::Path) -> std::io::Result<()> {
    let probe = dir.join(".amod-write-check");
    std::fs::write(&probe, b"")?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Checks before a run that the file `path` (an `--out` file) can be
/// written: its directory exists and it is not a directory itself. Nothing
/// is created or truncated.
fn check_out_file(path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_dir() {
        anyhow::bail!("--out {}: is a directory, not a file", path.display());
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !parent.is_dir() {
        anyhow::bail!(
            "--out {}: the directory {} does not exist",
            path.display(),
            parent.display()
        );
    }
    probe_writable(parent).with_context(|| {
        format!(
            "--out {}: cannot write into {}",
            path.display(),
            parent.display()
        )
    })
}

/// A count of at least one (`--jobs`, `--steps`, `--vehicles`), as clap
/// parses it: a 0 is refused with the flag's name.
fn at_least_one(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{e}")),
    }
}

/// A positive, finite number of seconds (or of simulated seconds per
/// second), as clap parses it.
fn positive(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        Ok(x) => Err(format!("must be a positive number (got {x})")),
        Err(e) => Err(format!("{e}")),
    }
}

/// A finite number of seconds, 0 or more, as clap parses it.
fn non_negative(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        Ok(x) => Err(format!("must be a number of seconds, 0 or more (got {x})")),
        Err(e) => Err(format!("{e}")),
    }
}

/// A list of seeds (one clap value).
#[derive(Debug, Clone)]
struct Seeds(Vec<u64>);

/// Parses `--seeds`: `A..B` (inclusive, A ≤ B) or a comma list, never empty.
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

/// A line on stderr for every finished run of a batch.
fn run_printer() -> impl FnMut(&str, u64, &sim_driver::run::RunReport, usize, usize) + Send {
    |label, seed, report, done, total| {
        eprintln!(
            "[{done}/{total}] {label} seed {seed}: answer rate {:.2} %, wait {:.1} s ({:.1} s)",
            100.0 * report.summary.answer_rate,
            report.summary.mean_wait_s,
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

/// Whether a run stopped on SIGINT/SIGTERM (exit code 130).
fn interrupted(error: &anyhow::Error) -> bool {
    use sim_driver::sweep::SweepError;
    error
        .downcast_ref::<FleetError>()
        .is_some_and(FleetError::is_interrupted)
        || error
            .downcast_ref::<LaunchError>()
            .is_some_and(LaunchError::is_interrupted)
        || error
            .downcast_ref::<ExperimentError>()
            .is_some_and(ExperimentError::is_interrupted)
        || error
            .downcast_ref::<SweepError>()
            .is_some_and(SweepError::is_interrupted)
}
