//! `amod-sim sweep`: the paper's sensitivity studies of upper + lower (α,
//! forecast noise, λ_g × λ_y).

use std::path::PathBuf;
use std::sync::Arc;

use amod_bus::Shutdown;
use clap::Subcommand;

use super::{ScenarioArgs, Seeds, parse_seeds, run_printer};

/// Arguments of `amod-sim sweep`: which study.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    #[command(subcommand)]
    kind: SweepKind,
}

/// The studies.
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

/// The flags of every study.
#[derive(Debug, clap::Args)]
struct SweepCommon {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Directory for the results (created if needed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs at a time (each run uses about one core).
    #[arg(long, default_value_t = 2, value_name = "N", value_parser = super::at_least_one)]
    jobs: usize,
}

/// Arguments of `amod-sim sweep alpha`.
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

/// Arguments of `amod-sim sweep noise`.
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

/// Arguments of `amod-sim sweep lambda`.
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

/// Checks the flags, runs the study into `--out` (the λ table also on
/// stdout), and says on stderr when it is done.
pub async fn run(args: &SweepArgs) -> anyhow::Result<()> {
    let common = match &args.kind {
        SweepKind::Alpha(a) => &a.common,
        SweepKind::Noise(a) => &a.common,
        SweepKind::Lambda(a) => &a.common,
    };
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
    super::check_out_dir(&common.out)?;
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
            // The small slack keeps the last α when rounding leaves
            // (to - from) / step a hair below a whole number.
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
