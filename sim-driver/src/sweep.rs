//! `amod-sim sweep`: the paper's sensitivity studies, each a batch of runs of
//! upper + lower (nodes embedded, runs in parallel) with its own figure and
//! CSV: the objective's α, the forecast's noise, and a grid over λ_g and λ_y.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use amod_bus::Shutdown;
use amod_city::City;
use amod_deepc::DeepcSettings;
use amod_deepc::data::CollectedData;
use plotters::prelude::*;

use crate::experiment::{self, ExperimentError, Job, JobResult, quantile};
use crate::figures::{FONT, FigureError, draw_png, legend};
use crate::fleet::Forecast;
use crate::run::{Policy, RunReport};

/// Why a sweep failed.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A run.
    #[error(transparent)]
    Run(#[from] ExperimentError),
    /// A DeePC model.
    #[error(transparent)]
    Model(#[from] amod_deepc_core::DeepcError),
    /// A figure.
    #[error(transparent)]
    Figure(#[from] FigureError),
    /// A file.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// The file that could not be written.
        path: std::path::PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
}

impl SweepError {
    /// Whether a run stopped on a shutdown signal.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, SweepError::Run(e) if e.is_interrupted())
    }
}

/// A callback for each finished run: label, seed, report, finished, total.
pub type OnDone<'a> = &'a mut (dyn FnMut(&str, u64, &RunReport, usize, usize) + Send);

fn write(path: &Path, text: &str) -> Result<(), SweepError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|cause| SweepError::Write {
            path: dir.to_owned(),
            cause,
        })?;
    }
    std::fs::write(path, text).map_err(|cause| SweepError::Write {
        path: path.to_owned(),
        cause,
    })
}

/// The DeePC rebalancing cost of a run: `Σ_IJ L^{IJ} Σ_k u*^{IJ}_k` over
/// the window, km (the `R·u` term of the objective, accumulated).
pub fn rebalancing_cost_km(city: &City, report: &RunReport) -> f64 {
    let Some(sum_u) = &report.sum_u else {
        return 0.0;
    };
    sum_u
        .iter()
        .zip(&city.transfer_km)
        .map(|(u_row, l_row)| u_row.iter().zip(l_row).map(|(u, l)| u * l).sum::<f64>())
        .sum()
}

/// Runs `jobs` labelled `labels`, reporting each.
async fn batch(
    city: &Arc<City>,
    jobs: Vec<Job>,
    labels: Vec<String>,
    parallel: usize,
    shutdown: Shutdown,
    on_done: OnDone<'_>,
) -> Result<Vec<JobResult>, SweepError> {
    let seeds: Vec<u64> = jobs.iter().map(|j| j.settings.seed).collect();
    let mut hear = |index: usize, result: &JobResult, finished: usize, total: usize| {
        on_done(
            &labels[index],
            seeds[index],
            &result.report,
            finished,
            total,
        );
    };
    let link = experiment::Link::Shared;
    Ok(experiment::run_jobs(city, jobs, parallel, link, shutdown, &mut hear).await?)
}

fn full_job(city: &City, seed: u64, tag: &str, deepc: &DeepcSettings) -> Job {
    Job {
        settings: experiment::job_settings(
            Policy::UpperLower,
            seed,
            city.scenario.fleet.vehicles,
            tag,
        ),
        deepc: Some(deepc.clone()),
    }
}

/// The central bands drawn around a sweep's mean: each holds this share of
/// the runs at an x value.
pub const BANDS: [f64; 4] = [0.90, 0.75, 0.50, 0.25];

/// One panel of a sweep: mean line and the [`BANDS`] over `values[x][run]`.
fn band_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    x_desc: &str,
    y_desc: &str,
    xs: &[f64],
    values: &[Vec<f64>],
    color: RGBColor,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let all: Vec<f64> = values.iter().flatten().copied().collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = 0.08 * (hi - lo).max(1e-6);
    let x0 = xs.first().copied().unwrap_or(0.0);
    let x1 = xs.last().copied().unwrap_or(1.0).max(x0 + 1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .draw()?;
    let sorted: Vec<Vec<f64>> = values
        .iter()
        .map(|v| {
            let mut v = v.clone();
            v.sort_by(f64::total_cmp);
            v
        })
        .collect();
    for (k, share) in BANDS.iter().enumerate() {
        let (a, b) = (0.5 - share / 2.0, 0.5 + share / 2.0);
        let mut outline: Vec<(f64, f64)> = xs
            .iter()
            .zip(&sorted)
            .map(|(&x, v)| (x, quantile(v, b)))
            .collect();
        outline.extend(
            xs.iter()
                .zip(&sorted)
                .rev()
                .map(|(&x, v)| (x, quantile(v, a))),
        );
        let alpha = 0.12 + 0.1 * k as f64;
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                color.mix(alpha).filled(),
            )))?
            .label(format!("central {:.0} % of runs", 100.0 * share))
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.mix(alpha).filled())
            });
    }
    let means: Vec<(f64, f64)> = xs
        .iter()
        .zip(values)
        .map(|(&x, v)| (x, v.iter().sum::<f64>() / v.len().max(1) as f64))
        .collect();
    chart
        .draw_series(LineSeries::new(means.clone(), BLACK.stroke_width(2)))?
        .label("mean")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    chart.draw_series(means.into_iter().map(|p| Circle::new(p, 3, BLACK.filled())))?;
    legend(&mut chart, SeriesLabelPosition::LowerRight, 13, 0.85)?;
    Ok(())
}

/// The α sweep: upper + lower at every α of `alphas` and every seed; writes
/// `sweep_alpha.csv` and `sweep_alpha.png` into `dir`.
#[allow(clippy::too_many_arguments)]
pub async fn alpha(
    city: &Arc<City>,
    data: &CollectedData,
    alphas: &[f64],
    seeds: &[u64],
    parallel: usize,
    dir: &Path,
    shutdown: Shutdown,
    on_done: OnDone<'_>,
) -> Result<(), SweepError> {
    let mut jobs = Vec::new();
    let mut labels = Vec::new();
    for &a in alphas {
        let deepc = DeepcSettings::for_city(city, data, a, None)?;
        for &seed in seeds {
            jobs.push(full_job(city, seed, &format!("alpha{a}"), &deepc));
            labels.push(format!("upper + lower, α = {a}"));
        }
    }
    let results = batch(city, jobs, labels, parallel, shutdown, on_done).await?;
    let mut csv =
        String::from("alpha,seed,answer_rate_pct,mean_wait_s,rebalancing_cost_km,rebalancing_km\n");
    let mut rates = vec![Vec::new(); alphas.len()];
    let mut costs = vec![Vec::new(); alphas.len()];
    for (k, result) in results.iter().enumerate() {
        let (i, seed) = (k / seeds.len(), seeds[k % seeds.len()]);
        let r = &result.report;
        let cost = rebalancing_cost_km(city, r);
        let _ = writeln!(
            csv,
            "{},{seed},{:.4},{:.3},{cost:.3},{:.3}",
            alphas[i],
            100.0 * r.summary.answer_rate,
            r.summary.mean_wait_s,
            r.summary.rebalancing_km
        );
        rates[i].push(100.0 * r.summary.answer_rate);
        costs[i].push(cost);
    }
    write(&dir.join("sweep_alpha.csv"), &csv)?;
    let title = format!(
        "Sensitivity to α, upper + lower ({}, {} seeds per α)",
        city.scenario.name,
        seeds.len()
    );
    draw_png(&dir.join("sweep_alpha.png"), (1500, 650), |root| {
        let (top, body) = root.split_vertically(45);
        top.draw_text(&title, &(FONT, 24).into_font().color(&BLACK), (20, 10))?;
        let panels = body.split_evenly((1, 2));
        band_panel(
            &panels[0],
            "answer rate",
            "α (weight of answered requests)",
            "answer rate, %",
            alphas,
            &rates,
            RGBColor(31, 119, 180),
        )?;
        band_panel(
            &panels[1],
            "accumulated rebalancing cost Σ_k Σ_IJ L^IJ u*^IJ_k",
            "α (weight of answered requests)",
            "rebalancing cost, km",
            alphas,
            &costs,
            RGBColor(214, 39, 40),
        )?;
        Ok(())
    })?;
    Ok(())
}

/// The noise sweep: upper + lower with the noisy oracle at every SNR of
/// `snrs_db` and every seed, plus the noise-free forecast and no control at
/// every seed for reference; writes `sweep_noise.csv` and `sweep_noise.png`.
#[allow(clippy::too_many_arguments)]
pub async fn noise(
    city: &Arc<City>,
    data: &CollectedData,
    snrs_db: &[f64],
    seeds: &[u64],
    parallel: usize,
    dir: &Path,
    shutdown: Shutdown,
    on_done: OnDone<'_>,
) -> Result<(), SweepError> {
    let deepc = DeepcSettings::for_city(city, data, city.scenario.upper.alpha, None)?;
    let mut jobs = Vec::new();
    let mut labels = Vec::new();
    for &snr in snrs_db {
        for &seed in seeds {
            let mut job = full_job(city, seed, &format!("snr{snr}"), &deepc);
            job.settings.forecast = Forecast::Noisy { snr_db: snr };
            jobs.push(job);
            labels.push(format!("upper + lower, SNR {snr} dB"));
        }
    }
    for &seed in seeds {
        jobs.push(full_job(city, seed, "oracle", &deepc));
        labels.push("upper + lower, noise-free".into());
    }
    for &seed in seeds {
        jobs.push(Job {
            settings: experiment::job_settings(
                Policy::None,
                seed,
                city.scenario.fleet.vehicles,
                "none",
            ),
            deepc: None,
        });
        labels.push("no control".into());
    }
    let results = batch(city, jobs, labels, parallel, shutdown, on_done).await?;
    let n = snrs_db.len() * seeds.len();
    let rate = |r: &JobResult| 100.0 * r.report.summary.answer_rate;
    let mut csv = String::from("forecast,snr_db,seed,answer_rate_pct,mean_wait_s\n");
    for (k, r) in results.iter().enumerate() {
        let seed = seeds[k % seeds.len()];
        let (kind, snr) = if k < n {
            ("noisy", format!("{}", snrs_db[k / seeds.len()]))
        } else if k < n + seeds.len() {
            ("oracle", String::new())
        } else {
            ("none", String::new())
        };
        let _ = writeln!(
            csv,
            "{kind},{snr},{seed},{:.4},{:.3}",
            rate(r),
            r.report.summary.mean_wait_s
        );
    }
    write(&dir.join("sweep_noise.csv"), &csv)?;
    let mean = |rs: &[JobResult]| rs.iter().map(rate).sum::<f64>() / rs.len().max(1) as f64;
    let oracle = mean(&results[n..n + seeds.len()]);
    let none = mean(&results[n + seeds.len()..]);
    let points: Vec<(f64, f64)> = results[..n]
        .iter()
        .enumerate()
        .map(|(k, r)| (snrs_db[k / seeds.len()], rate(r)))
        .collect();
    let lo = points.iter().map(|p| p.1).fold(none, f64::min) - 3.0;
    let hi = points.iter().map(|p| p.1).fold(oracle, f64::max) + 2.0;
    let x0 = snrs_db.iter().copied().fold(f64::INFINITY, f64::min) - 1.0;
    let x1 = snrs_db.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 1.0;
    let title = format!(
        "Upper + lower with a noisy demand forecast ({}, {} seeds per SNR)",
        city.scenario.name,
        seeds.len()
    );
    draw_png(&dir.join("sweep_noise.png"), (1100, 700), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(&title, (FONT, 20))
            .margin(20)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(x0..x1, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("signal-to-noise ratio of the forecast, dB")
            .y_desc("answer rate, %")
            .label_style((FONT, 14))
            .draw()?;
        let blue = RGBColor(31, 119, 180);
        chart
            .draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, 5, blue.mix(0.7).filled())),
            )?
            .label("one run (noisy oracle)")
            .legend(move |(x, y)| Circle::new((x + 8, y), 5, blue.filled()));
        chart
            .draw_series(LineSeries::new(
                vec![(x0, oracle), (x1, oracle)],
                BLACK.stroke_width(2),
            ))?
            .label(format!("noise-free forecast, mean {oracle:.1} %"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(LineSeries::new(
                vec![(x0, none), (x1, none)],
                red.stroke_width(2),
            ))?
            .label(format!("no control, mean {none:.1} %"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], red.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::LowerRight, 14, 0.85)?;
        Ok(())
    })?;
    Ok(())
}

/// The grid over `λ_g × λ_y`: upper + lower at every pair and seed; writes
/// `sweep_lambda.csv` and `sweep_lambda.md` (means over seeds).
#[allow(clippy::too_many_arguments)]
pub async fn lambda(
    city: &Arc<City>,
    data: &CollectedData,
    lambda_g: &[f64],
    lambda_y: &[f64],
    seeds: &[u64],
    parallel: usize,
    dir: &Path,
    shutdown: Shutdown,
    on_done: OnDone<'_>,
) -> Result<String, SweepError> {
    let mut jobs = Vec::new();
    let mut labels = Vec::new();
    let mut pairs = Vec::new();
    for &g in lambda_g {
        for &y in lambda_y {
            let mut weights = DeepcSettings::weights(city, city.scenario.upper.alpha);
            weights.lambda_g = g;
            weights.lambda_y = y;
            let deepc = DeepcSettings::with_weights(city, data, weights, None)?;
            for &seed in seeds {
                jobs.push(full_job(city, seed, &format!("lg{g}-ly{y}"), &deepc));
                labels.push(format!("upper + lower, λ_g = {g}, λ_y = {y}"));
            }
            pairs.push((g, y));
        }
    }
    let results = batch(city, jobs, labels, parallel, shutdown, on_done).await?;
    let mut csv =
        String::from("lambda_g,lambda_y,seed,answer_rate_pct,mean_wait_s,rebalancing_km\n");
    let mut md = format!(
        "# λ_g × λ_y grid, upper + lower ({}, α = {}, seeds {seeds:?})\n\nMean answer rate % / mean waiting time s / rebalancing km over the seeds.\n\n| λ_g \\ λ_y |",
        city.scenario.name, city.scenario.upper.alpha
    );
    for y in lambda_y {
        let _ = write!(md, " {y} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(lambda_y.len()));
    md.push('\n');
    for (p, &(g, y)) in pairs.iter().enumerate() {
        let runs = &results[p * seeds.len()..(p + 1) * seeds.len()];
        for (r, &seed) in runs.iter().zip(seeds) {
            let _ = writeln!(
                csv,
                "{g},{y},{seed},{:.4},{:.3},{:.3}",
                100.0 * r.report.summary.answer_rate,
                r.report.summary.mean_wait_s,
                r.report.summary.rebalancing_km
            );
        }
        let mean = |f: &dyn Fn(&RunReport) -> f64| {
            runs.iter().map(|r| f(&r.report)).sum::<f64>() / runs.len().max(1) as f64
        };
        if p % lambda_y.len() == 0 {
            let _ = write!(md, "| **{g}** |");
        }
        let _ = write!(
            md,
            " {:.2} / {:.1} / {:.0} |",
            mean(&|r| 100.0 * r.summary.answer_rate),
            mean(&|r| r.summary.mean_wait_s),
            mean(&|r| r.summary.rebalancing_km)
        );
        if p % lambda_y.len() == lambda_y.len() - 1 {
            md.push('\n');
        }
    }
    write(&dir.join("sweep_lambda.csv"), &csv)?;
    write(&dir.join("sweep_lambda.md"), &md)?;
    Ok(md)
}
