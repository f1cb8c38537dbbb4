//! The maps of the experiment: the fleet at the snapshot, the partition
//! into regions and the coverage cells of one region, on the road network
//! in km.

use std::path::Path;

use amod_city::City;
use amod_coverage_core::{Coverage, Generator, UNOWNED};
use amod_sim_core::{Status, TargetReason, Vehicle};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{FONT, FigureError, draw_png, legend, region_color};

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

/// A point in metres as plotters coordinates in km.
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

/// Draws every road: tinted by the region of its start, or grey.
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

/// Where vehicle `v` is, in km: along its edge by its progress.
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

/// `snapshot.png`: the fleet of `snapshot` by status, on the roads tinted
/// by region.
pub(super) fn snapshot_map(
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
                    Status::Relocating(TargetReason::Relocate | TargetReason::Lp)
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

/// `partition.png`: the nodes of every region, with its number and its
/// target shares.
pub(super) fn partition_map(path: &Path, city: &City) -> Result<(), FigureError> {
    let (x, y) = extent_km(city);
    let members = city.partition.members();
    let nodes = city.network.nodes();
    draw_png(path, map_size(city, 1200), |root| {
        let mut chart = map_chart(
            root,
            format!(
                "k-means partition of the road network into {} regions ({}; numbered {})",
                members.len(),
                city.scenario.name,
                match &city.scenario.regions.order {
                    Some(order) => format!("{order:?} from the west"),
                    None => "west to east".to_string(),
                }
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

/// `voronoi.png`: coverage in the region of the largest origin share, with
/// the idle vehicles of `fleet` there as generators: their cells, the
/// demand density and their targets.
pub(super) fn voronoi(path: &Path, city: &City, fleet: &[Vehicle]) -> Result<(), FigureError> {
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
