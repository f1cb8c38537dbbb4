//! The experiment's figures, as PNG files (plotters, bitmap backend, with
//! an embedded DejaVu Sans so that no system font library is needed). Each
//! figure carries its title, axes with units and a legend.

use std::path::{Path, PathBuf};
use std::sync::Once;

use amod_city::City;
use amod_coverage_core::{Coverage, Generator, UNOWNED};
use amod_sim_core::{Status, TargetReason, Vehicle};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::experiment::{ExperimentResults, ROWS, RunOutcome};

/// The files [`experiment_figures`] writes.
pub const EXPERIMENT_FIGURES: [&str; 7] = [
    "evolution.png",
    "bubble.png",
    "cancellations.png",
    "snapshot.png",
    "partition.png",
    "od_flows.png",
    "voronoi.png",
];

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// Drawing or writing the file.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
    /// The results lack what the figure shows.
    #[error("cannot draw {figure}: {missing}")]
    Missing {
        /// The figure.
        figure: &'static str,
        /// What is missing.
        missing: String,
    },
}

/// Text of every figure.
pub const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_err() {
            tracing::warn!("the embedded font did not load: figures will lack text");
        }
    });
}

/// The region colours (matplotlib's tab10), cycled.
pub fn region_color(region: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[region % TAB10.len()];
    RGBColor(r, g, b)
}

/// A drawing area for `path`, white, `size` pixels.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws into a new PNG file at `path` with `draw`, mapping every plotters
/// error to a [`FigureError`] naming the file.
pub fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Canvas<'_>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), FigureError> {
    register_font();
    let fail = |message: String| FigureError::Draw {
        path: path.to_owned(),
        message,
    };
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    draw(&root).map_err(|e| fail(e.to_string()))?;
    root.present().map_err(|e| fail(e.to_string()))
}

/// Writes the seven experiment figures into `dir`.
pub fn experiment_figures(
    dir: &Path,
    city: &City,
    results: &ExperimentResults,
) -> Result<(), FigureError> {
    let first_seed = results
        .outcomes
        .iter()
        .map(|o| o.seed)
        .min()
        .ok_or(FigureError::Missing {
            figure: "evolution.png",
            missing: "no runs".into(),
        })?;
    let first: Vec<&RunOutcome> = results
        .outcomes
        .iter()
        .filter(|o| o.seed == first_seed)
        .collect();
    evolution(&dir.join("evolution.png"), city, &first, first_seed)?;
    let full = first
        .iter()
        .find(|o| ROWS[o.row].key == "upper+lower")
        .ok_or(FigureError::Missing {
            figure: "bubble.png",
            missing: "no upper + lower run".into(),
        })?;
    let alpha0 = results.alpha0.as_ref().ok_or(FigureError::Missing {
        figure: "bubble.png",
        missing: "no α = 0 run".into(),
    })?;
    let alpha = city.scenario.upper.alpha;
    let pair = [
        ("α = 0".to_owned(), &alpha0.report),
        (format!("α = {alpha}"), &full.report),
    ];
    bubble(&dir.join("bubble.png"), city, &pair, first_seed)?;
    cancellations(&dir.join("cancellations.png"), city, &pair, first_seed)?;
    let snapshot = full.result.snapshot.as_ref().ok_or(FigureError::Missing {
        figure: "snapshot.png",
        missing: "no fleet snapshot in the upper + lower run".into(),
    })?;
    snapshot_map(&dir.join("snapshot.png"), city, snapshot, first_seed)?;
    partition_map(&dir.join("partition.png"), city)?;
    od_flows(&dir.join("od_flows.png"), city, first_seed)?;
    voronoi(&dir.join("voronoi.png"), city, &snapshot.1)?;
    Ok(())
}

fn evolution(path: &Path, city: &City, runs: &[&RunOutcome], seed: u64) -> Result<(), FigureError> {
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

fn bubble(
    path: &Path,
    city: &City,
    pair: &[(String, &crate::run::RunReport); 2],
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

fn cancellations(
    path: &Path,
    city: &City,
    pair: &[(String, &crate::run::RunReport); 2],
    seed: u64,
) -> Result<(), FigureError> {
    let r = city.partition.count();
    let top = pair
        .iter()
        .flat_map(|(_, rep)| rep.cancelled_by_region.iter())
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
                .draw_series(
                    report
                        .cancelled_by_region
                        .iter()
                        .enumerate()
                        .map(|(i, &c)| {
                            let x = i as f64 + offset;
                            Rectangle::new([(x - 0.18, 0.0), (x + 0.18, c as f64)], color.filled())
                        }),
                )?
                .label(format!(
                    "{label}: {} cancelled in all",
                    report.cancelled_by_region.iter().sum::<u64>()
                ))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.filled())
                });
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight, 15, 0.85)?;
        Ok(())
    })
}

/// The chart of a map figure: coordinates in km, titled, axes east and north.
type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A map chart on `root` with `caption` at `size` points over `x` × `y` km.
fn map_chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    caption: impl AsRef<str>,
    size: u32,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<MapChart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, (FONT, size))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("east, km")
        .y_desc("north, km")
        .label_style((FONT, 14))
        .draw()?;
    Ok(chart)
}

/// Draws the legend of `chart` at `position`: `size`-point text on white
/// (`opacity` of the background), framed in black.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
    opacity: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, size))
        .background_style(WHITE.mix(opacity))
        .border_style(BLACK)
        .draw()
}

/// The map's extent in km, with a margin.
fn extent_km(city: &City) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let nodes = city.network.nodes();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for n in nodes {
        x0 = x0.min(n.xy[0]);
        x1 = x1.max(n.xy[0]);
        y0 = y0.min(n.xy[1]);
        y1 = y1.max(n.xy[1]);
    }
    let m = 0.03 * (x1 - x0).max(y1 - y0);
    (
        (x0 - m) / 1000.0..(x1 + m) / 1000.0,
        (y0 - m) / 1000.0..(y1 + m) / 1000.0,
    )
}

fn km(xy: [f64; 2]) -> (f64, f64) {
    (xy[0] / 1000.0, xy[1] / 1000.0)
}

/// A square-ish pixel size for the map.
fn map_size(city: &City, width: u32) -> (u32, u32) {
    let (x, y) = extent_km(city);
    let ratio = (y.end - y.start) / (x.end - x.start).max(1e-9);
    (
        width,
        ((f64::from(width) - 120.0) * ratio + 160.0).clamp(400.0, 1800.0) as u32,
    )
}

fn roads<DB: DrawingBackend>(
    chart: &mut MapChart<'_, DB>,
    city: &City,
    tinted: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let nodes = city.network.nodes();
    let region_of = &city.partition.region_of;
    chart.draw_series(city.network.edges().iter().map(|e| {
        let color = if tinted {
            region_color(region_of[e.from as usize] as usize).mix(0.35)
        } else {
            RGBColor(170, 170, 170).mix(0.6)
        };
        PathElement::new(
            vec![km(nodes[e.from as usize].xy), km(nodes[e.to as usize].xy)],
            color.stroke_width(1),
        )
    }))?;
    Ok(())
}

fn vehicle_xy(city: &City, v: &Vehicle) -> (f64, f64) {
    let nodes = city.network.nodes();
    let a = nodes[v.at as usize].xy;
    let b = nodes[v.next as usize].xy;
    let t = if v.edge_time_s > 0.0 {
        (v.progress_s / v.edge_time_s).clamp(0.0, 1.0)
    } else {
        0.0
    };
    km([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])])
}

/// Which vehicles a legend entry of the snapshot shows.
type StatusTest = fn(&Status) -> bool;

fn snapshot_map(
    path: &Path,
    city: &City,
    snapshot: &(f64, Vec<Vehicle>),
    seed: u64,
) -> Result<(), FigureError> {
    let (x, y) = extent_km(city);
    let (w0, _) = city.scenario.window();
    let minute = (snapshot.0 - w0) / 60.0;
    let states: [(&str, RGBColor, StatusTest); 4] = [
        (
            "idle (standing, or driving to a coverage target)",
            RGBColor(44, 160, 44),
            |s| matches!(s, Status::Idle | Status::Relocating(TargetReason::Coverage)),
        ),
        (
            "relocating to another region (or to an LP pickup)",
            RGBColor(255, 127, 14),
            |s| {
                matches!(
                    s,
                    Status::Relocating(TargetReason::Transfer | TargetReason::Lp)
                )
            },
        ),
        ("driving to a pickup", RGBColor(31, 119, 180), |s| {
            matches!(s, Status::ToPickup)
        }),
        ("with a passenger", RGBColor(214, 39, 40), |s| {
            matches!(s, Status::Occupied)
        }),
    ];
    draw_png(path, map_size(city, 1200), |root| {
        let mut chart = map_chart(
            root,
            format!(
                "Fleet at minute {minute:.0} of the window, upper + lower ({}, seed {seed}); roads tinted by region",
                city.scenario.name
            ),
            20,
            x.clone(),
            y.clone(),
        )?;
        roads(&mut chart, city, true)?;
        for (label, color, is) in states {
            let here: Vec<(f64, f64)> = snapshot
                .1
                .iter()
                .filter(|v| is(&v.status))
                .map(|v| vehicle_xy(city, v))
                .collect();
            let count = here.len();
            chart
                .draw_series(here.into_iter().map(|p| Circle::new(p, 4, color.filled())))?
                .label(format!("{label} ({count})"))
                .legend(move |(x, y)| Circle::new((x + 8, y), 5, color.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft, 15, 0.9)?;
        Ok(())
    })
}

fn partition_map(path: &Path, city: &City) -> Result<(), FigureError> {
    let (x, y) = extent_km(city);
    let members = city.partition.members();
    let nodes = city.network.nodes();
    draw_png(path, map_size(city, 1200), |root| {
        let mut chart = map_chart(
            root,
            format!(
                "k-means partition of the road network into {} regions ({}; numbered west to east)",
                members.len(),
                city.scenario.name
            ),
            20,
            x.clone(),
            y.clone(),
        )?;
        roads(&mut chart, city, false)?;
        for (r, m) in members.iter().enumerate() {
            let color = region_color(r);
            chart
                .draw_series(
                    m.iter()
                        .map(|&n| Circle::new(km(nodes[n as usize].xy), 3, color.filled())),
                )?
                .label(format!(
                    "region {r}: {} nodes, Φ^O {:.2}, Φ^D {:.2}",
                    m.len(),
                    city.scenario.regions.phi_o.get(r).copied().unwrap_or(0.0),
                    city.scenario.regions.phi_d.get(r).copied().unwrap_or(0.0)
                ))
                .legend(move |(x, y)| Circle::new((x + 8, y), 5, color.filled()));
            let n = m.len().max(1) as f64;
            let cx = m.iter().map(|&i| nodes[i as usize].xy[0]).sum::<f64>() / n;
            let cy = m.iter().map(|&i| nodes[i as usize].xy[1]).sum::<f64>() / n;
            chart.draw_series(std::iter::once(Text::new(
                format!("{r}"),
                km([cx, cy]),
                (FONT, 34).into_font().color(&BLACK),
            )))?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft, 15, 0.9)?;
        Ok(())
    })
}

fn od_flows(path: &Path, city: &City, seed: u64) -> Result<(), FigureError> {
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

fn voronoi(path: &Path, city: &City, fleet: &[Vehicle]) -> Result<(), FigureError> {
    let members = city.partition.members();
    let phi_o = &city.scenario.regions.phi_o;
    let region = (0..members.len())
        .max_by(|&a, &b| {
            phi_o
                .get(a)
                .unwrap_or(&0.0)
                .total_cmp(phi_o.get(b).unwrap_or(&0.0))
        })
        .unwrap_or(0);
    let nodes_in = &members[region];
    let in_region = |n: u32| city.partition.region_of[n as usize] as usize == region;
    // The idle vehicles of the region at the snapshot; a dozen spread nodes if too few.
    let mut generators: Vec<Generator> = fleet
        .iter()
        .enumerate()
        .filter(|(_, v)| {
            // Idle: standing or driving to a coverage target (the generators).
            matches!(
                v.status,
                Status::Idle | Status::Relocating(TargetReason::Coverage)
            ) && in_region(v.next)
        })
        .map(|(i, v)| Generator {
            vehicle: i as u32 + 1,
            node: v.next,
        })
        .collect();
    let from_fleet = generators.len() >= 3;
    if !from_fleet {
        let step = (nodes_in.len() / 12).max(1);
        generators = nodes_in
            .iter()
            .step_by(step)
            .take(12)
            .enumerate()
            .map(|(k, &n)| Generator {
                vehicle: k as u32 + 1,
                node: n,
            })
            .collect();
    }
    let r_s = city.scenario.lower.radius_s;
    let mut coverage = Coverage::new(city.network.node_count());
    let partition = coverage.partition(&city.network, &generators, nodes_in, r_s);
    let targets = amod_coverage_core::targets(
        &mut coverage,
        &city.network,
        &city.paths,
        &city.density,
        &generators,
        nodes_in,
        r_s,
    );
    let nodes = city.network.nodes();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &n in nodes_in {
        let (x, y) = km(nodes[n as usize].xy);
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let m = 0.04 * (x1 - x0).max(y1 - y0);
    let max_density = nodes_in
        .iter()
        .map(|&n| city.density[n as usize])
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let ratio = (y1 - y0 + 2.0 * m) / (x1 - x0 + 2.0 * m).max(1e-9);
    let size = (1100, (980.0 * ratio + 160.0).clamp(500.0, 1600.0) as u32);
    draw_png(path, size, |root| {
        let mut chart = map_chart(
            root,
            format!(
                "Coverage in region {region} ({}): r-limited graph Voronoi cells (r = {r_s:.0} s) of {} {}",
                city.scenario.name,
                generators.len(),
                if from_fleet {
                    "idle vehicles of the snapshot"
                } else {
                    "spread example vehicles"
                }
            ),
            18,
            (x0 - m)..(x1 + m),
            (y0 - m)..(y1 + m),
        )?;
        chart.draw_series(
            city.network
                .edges()
                .iter()
                .filter(|e| in_region(e.from) && in_region(e.to))
                .map(|e| {
                    PathElement::new(
                        vec![km(nodes[e.from as usize].xy), km(nodes[e.to as usize].xy)],
                        RGBColor(190, 190, 190).stroke_width(1),
                    )
                }),
        )?;
        // Nodes: colour of the cell, size by demand density φ.
        chart
            .draw_series(nodes_in.iter().zip(&partition.owner).map(|(&n, &owner)| {
                // The palette without its grey, which marks uncovered nodes.
                const CELL: [usize; 9] = [0, 1, 2, 3, 4, 5, 6, 8, 9];
                let color = if owner == UNOWNED {
                    RGBColor(200, 200, 200)
                } else {
                    region_color(CELL[owner as usize % CELL.len()])
                };
                let radius = 2 + (6.0 * (city.density[n as usize] / max_density).sqrt()) as i32;
                Circle::new(km(nodes[n as usize].xy), radius, color.mix(0.8).filled())
            }))?
            .label("node: colour = cell, size = demand density φ (grey: beyond r)")
            .legend(|(x, y)| Circle::new((x + 8, y), 5, RGBColor(31, 119, 180).filled()));
        chart
            .draw_series(generators.iter().zip(&targets).map(|(g, t)| {
                PathElement::new(
                    vec![km(nodes[g.node as usize].xy), km(nodes[t.node as usize].xy)],
                    BLACK.stroke_width(1),
                )
            }))?
            .label("vehicle → its target")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(1)));
        chart
            .draw_series(
                generators
                    .iter()
                    .map(|g| Circle::new(km(nodes[g.node as usize].xy), 7, BLACK.stroke_width(2))),
            )?
            .label("idle vehicle (generator)")
            .legend(|(x, y)| Circle::new((x + 8, y), 6, BLACK.stroke_width(2)));
        chart
            .draw_series(
                targets
                    .iter()
                    .map(|t| Cross::new(km(nodes[t.node as usize].xy), 8, BLACK.stroke_width(3))),
            )?
            .label("target: the cell's demand-weighted 1-median")
            .legend(|(x, y)| Cross::new((x + 8, y), 6, BLACK.stroke_width(3)));
        legend(&mut chart, SeriesLabelPosition::LowerLeft, 14, 0.9)?;
        Ok(())
    })
}
