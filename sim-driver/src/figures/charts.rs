//! The charts of the experiment: empty vehicles over time, the accumulated
//! transfers, the cancellations by region and the requests between regions.

use std::path::Path;

use amod_city::City;
use plotters::prelude::*;

use super::{FONT, FigureError, draw_png, legend, region_color};
use crate::experiment::{ROWS, RunOutcome};
use crate::run::RunReport;

/// `evolution.png`: the empty vehicles of every region over the window, one
/// panel per run of `runs` (those of `seed`).
pub(super) fn evolution(
    path: &Path,
    city: &City,
    runs: &[&RunOutcome],
    seed: u64,
) -> Result<(), FigureError> {
    let (w0, w1) = city.scenario.window();
    let minutes = (w1 - w0) / 60.0;
    let regions = city.partition.count();
    let top = runs
        .iter()
        .flat_map(|o| o.result.samples.iter())
        .filter(|s| s.time_s >= w0 && s.time_s <= w1)
        .map(|s| s.empty_by_region.iter().sum::<u32>())
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    draw_png(path, (1500, 1300), |root| {
        let (title, body) = root.split_vertically(50);
        title.draw_text(
            &format!(
                "Empty vehicles per region over the evaluation window ({}, seed {seed})",
                city.scenario.name
            ),
            &(FONT, 26).into_font().color(&BLACK),
            (20, 12),
        )?;
        let panels = body.split_evenly((3, 2));
        for (panel, run) in panels.iter().zip(runs) {
            let row = &ROWS[run.row];
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{} ({} vehicles)", row.label, run.report.vehicles),
                    (FONT, 20),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..minutes, 0.0..top * 1.05)?;
            chart
                .configure_mesh()
                .x_desc("minutes since the window's start")
                .y_desc("empty vehicles")
                .label_style((FONT, 14))
                .draw()?;
            let window: Vec<_> = run
                .result
                .samples
                .iter()
                .filter(|s| s.time_s >= w0 && s.time_s <= w1)
                .collect();
            for r in 0..regions {
                let color = region_color(r);
                chart
                    .draw_series(LineSeries::new(
                        window
                            .iter()
                            .map(|s| ((s.time_s - w0) / 60.0, f64::from(s.empty_by_region[r]))),
                        color.stroke_width(2),
                    ))?
                    .label(format!("region {r}"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
            }
            chart
                .draw_series(LineSeries::new(
                    window.iter().map(|s| {
                        (
                            (s.time_s - w0) / 60.0,
                            f64::from(s.empty_by_region.iter().sum::<u32>()),
                        )
                    }),
                    BLACK.stroke_width(2),
                ))?
                .label("all regions")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2))
                });
            legend(&mut chart, SeriesLabelPosition::UpperRight, 13, 0.85)?;
        }
        Ok(())
    })
}

/// `bubble.png`: the transfers Σ u accumulated over the window by the two
/// runs of `pair` (α = 0 and the scenario's α), a bubble per region pair.
pub(super) fn bubble(
    path: &Path,
    city: &City,
    pair: &[(String, &RunReport); 2],
    seed: u64,
) -> Result<(), FigureError> {
    let r = city.partition.count();
    let matrices: Vec<Vec<Vec<f64>>> = pair
        .iter()
        .map(|(_, report)| report.sum_u.clone().unwrap_or_default())
        .collect();
    if matrices.iter().any(|m| m.len() != r) {
        return Err(FigureError::Missing {
            figure: "bubble.png",
            missing: "a run without Σ u".into(),
        });
    }
    // One area scale for both panels, from the largest transfer (off the diagonal).
    let largest = matrices
        .iter()
        .flat_map(|m| {
            m.iter()
                .enumerate()
                .flat_map(|(i, row)| row.iter().enumerate().filter(move |(j, _)| *j != i))
                .map(|(_, &v)| v)
        })
        .fold(0.0f64, f64::max)
        .max(1e-9);
    draw_png(path, (1400, 720), |root| {
        let (title, body) = root.split_vertically(60);
        title.draw_text(
            &format!(
                "Accumulated DeePC transfers Σ_k u*_k over the window, upper + lower ({}, seed {seed})",
                city.scenario.name
            ),
            &(FONT, 24).into_font().color(&BLACK),
            (20, 8),
        )?;
        title.draw_text(
            "bubble area ∝ vehicles sent from region I to region J (one scale for both); the diagonal (staying) is given as a number",
            &(FONT, 15).into_font().color(&BLACK),
            (20, 38),
        )?;
        for (panel, ((label, _), m)) in body
            .split_evenly((1, 2))
            .iter()
            .zip(pair.iter().zip(&matrices))
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(label.as_str(), (FONT, 22))
                .margin(20)
                .x_label_area_size(45)
                .y_label_area_size(55)
                .build_cartesian_2d(-0.5..(r as f64 - 0.5), (r as f64 - 0.5)..-0.5)?;
            chart
                .configure_mesh()
                .x_desc("to region J")
                .y_desc("from region I")
                .x_labels(r)
                .y_labels(r)
                .x_label_formatter(&|x| format!("{}", x.round() as i64))
                .y_label_formatter(&|y| format!("{}", y.round() as i64))
                .label_style((FONT, 15))
                .draw()?;
            for (i, row) in m.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    let at = (j as f64, i as f64);
                    if i == j {
                        chart.draw_series(std::iter::once(Text::new(
                            format!("stay {v:.0}"),
                            at,
                            (FONT, 14).into_font().color(&RGBColor(90, 90, 90)),
                        )))?;
                        continue;
                    }
                    let radius = (45.0 * (v / largest).sqrt()).round() as i32;
                    chart.draw_series(std::iter::once(Circle::new(
                        at,
                        radius.max(1),
                        region_color(i).mix(0.55).filled(),
                    )))?;
                    chart.draw_series(std::iter::once(Text::new(
                        format!("{v:.0}"),
                        at,
                        (FONT, 14).into_font().color(&BLACK),
                    )))?;
                }
            }
        }
        Ok(())
    })
}

/// `cancellations.png`: the cancelled requests by origin region of the two
/// runs of `pair`, side by side.
pub(super) fn cancellations(
    path: &Path,
    city: &City,
    pair: &[(String, &RunReport); 2],
    seed: u64,
) -> Result<(), FigureError> {
    let r = city.partition.count();
    let top = pair
        .iter()
        .flat_map(|(_, rep)| rep.summary.cancelled_by_region.iter())
        .copied()
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let colors = [RGBColor(120, 120, 120), RGBColor(31, 119, 180)];
    draw_png(path, (1100, 650), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Cancelled requests by origin region, upper + lower, α = 0 vs α = {} ({}, seed {seed})",
                    city.scenario.upper.alpha, city.scenario.name
                ),
                (FONT, 20),
            )
            .margin(20)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..(r as f64 - 0.5), 0.0..top * 1.15)?;
        chart
            .configure_mesh()
            .x_desc("origin region")
            .y_desc("cancelled requests in the window")
            .x_labels(r)
            .x_label_formatter(&|x| format!("{}", x.round() as i64))
            .label_style((FONT, 15))
            .draw()?;
        for (k, ((label, report), color)) in pair.iter().zip(colors).enumerate() {
            let offset = if k == 0 { -0.2 } else { 0.2 };
            chart
                .draw_series(report.summary.cancelled_by_region.iter().enumerate().map(
                    |(i, &c)| {
                        let x = i as f64 + offset;
                        Rectangle::new([(x - 0.18, 0.0), (x + 0.18, c as f64)], color.filled())
                    },
                ))?
                .label(format!(
                    "{label}: {} cancelled in all",
                    report.summary.cancelled_by_region.iter().sum::<u64>()
                ))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.filled())
                });
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight, 15, 0.85)?;
        Ok(())
    })
}

/// `od_flows.png`: the window's requests of `seed` between regions, a cell
/// per region pair, with the measured shares Φ^O and Φ^D on the axes.
pub(super) fn od_flows(path: &Path, city: &City, seed: u64) -> Result<(), FigureError> {
    let r = city.partition.count();
    let (w0, w1) = city.scenario.window();
    let mut counts = vec![vec![0u64; r]; r];
    for q in city.requests(seed) {
        if q.issue_s >= w0 && q.issue_s < w1 {
            let o = city.partition.region_of[q.origin as usize] as usize;
            let d = city.partition.region_of[q.destination as usize] as usize;
            counts[o][d] += 1;
        }
    }
    let total: u64 = counts.iter().flatten().sum::<u64>().max(1);
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64;
    let row_share: Vec<f64> = counts
        .iter()
        .map(|row| row.iter().sum::<u64>() as f64 / total as f64)
        .collect();
    let column_share: Vec<f64> = (0..r)
        .map(|j| counts.iter().map(|row| row[j]).sum::<u64>() as f64 / total as f64)
        .collect();
    let share_of = |shares: &[f64], x: f64| {
        let i = x.round() as usize;
        format!("{i} ({:.2})", shares.get(i).copied().unwrap_or(0.0))
    };
    draw_png(path, (1000, 900), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Requests between regions in the window ({}, seed {seed}, {total} requests)",
                    city.scenario.name
                ),
                (FONT, 20),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5..(r as f64 - 0.5), (r as f64 - 0.5)..-0.5)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("destination region (its share of the requests: measured Φ^D)")
            .y_desc("origin region (its share: measured Φ^O)")
            .x_labels(r)
            .y_labels(r)
            .x_label_formatter(&|x| share_of(&column_share, *x))
            .y_label_formatter(&|y| share_of(&row_share, *y))
            .label_style((FONT, 15))
            .draw()?;
        for (i, row) in counts.iter().enumerate() {
            for (j, &c) in row.iter().enumerate() {
                let shade = c as f64 / top;
                let fill = RGBColor(
                    (255.0 - 224.0 * shade) as u8,
                    (255.0 - 136.0 * shade) as u8,
                    (255.0 - 75.0 * shade) as u8,
                );
                let (x, y) = (j as f64, i as f64);
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                    fill.filled(),
                )))?;
                let ink = if shade > 0.55 { WHITE } else { BLACK };
                chart.draw_series(std::iter::once(Text::new(
                    format!("{c} ({:.1} %)", 100.0 * c as f64 / total as f64),
                    (x - 0.35, y),
                    (FONT, 14).into_font().color(&ink),
                )))?;
            }
        }
        Ok(())
    })
}
