//! `amod-sim network`: what a scenario's city looks like — the network, the
//! regions, `L^IJ`, the elbow table and the demand summary.

use amod_city::City;
use amod_city::regions::elbow;
use serde::Serialize;

/// Region counts of the elbow table.
pub const ELBOW_COUNTS: std::ops::RangeInclusive<usize> = 2..=10;

/// One region.
#[derive(Debug, Clone, Serialize)]
pub struct RegionSummary {
    /// Index (the scenario's numbering: west to east unless
    /// `regions.order` says otherwise).
    pub index: usize,
    /// Number of nodes.
    pub nodes: usize,
    /// Centroid longitude.
    pub centroid_lon: f64,
    /// Centroid latitude.
    pub centroid_lat: f64,
}

/// One elbow row.
#[derive(Debug, Clone, Serialize)]
pub struct ElbowEntry {
    /// Regions.
    pub regions: usize,
    /// Within-cluster sum of squares, km².
    pub wcss_km2: f64,
}

/// The report, as printed by `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct NetworkReport {
    /// Scenario name.
    pub scenario: String,
    /// Seed of the sampled requests.
    pub seed: u64,
    /// Nodes kept (largest strongly connected component).
    pub nodes: usize,
    /// Directed edges kept.
    pub edges: usize,
    /// Nodes in the source graph.
    pub nodes_in_source: usize,
    /// Edges in the source graph.
    pub edges_in_source: usize,
    /// Parallel edges dropped (the shortest is kept).
    pub parallel_edges_dropped: usize,
    /// Self-loops dropped.
    pub self_loops_dropped: usize,
    /// Total directed road length kept, km.
    pub road_km: f64,
    /// Regions.
    pub regions: Vec<RegionSummary>,
    /// `L^IJ`, km.
    pub l_km: Vec<Vec<f64>>,
    /// The numbering of the k-means regions whose `L^IJ` matches the
    /// paper's best (`order` in west-to-east indices: the paper's region i
    /// is the `order[i]`-th from the west), `null` without five regions.
    pub paper_match: Option<amod_city::regions::PaperMatch>,
    /// The same figures for the numbering in use (the scenario's
    /// `regions.order`, or west to east).
    pub paper_match_in_use: Option<amod_city::regions::PaperMatch>,
    /// Elbow table.
    pub elbow: Vec<ElbowEntry>,
    /// Target shares (the scenario's).
    pub phi_o_target: Vec<f64>,
    /// Target destination shares.
    pub phi_d_target: Vec<f64>,
    /// Regional origin shares of the calibrated demand model.
    pub phi_o: Vec<f64>,
    /// Regional destination shares of the calibrated demand model.
    pub phi_d: Vec<f64>,
    /// IPF residual (largest share error).
    pub ipf_residual: f64,
    /// IPF iterations.
    pub ipf_iterations: usize,
    /// Regional origin shares of the requests drawn for the window.
    pub phi_o_sampled: Vec<f64>,
    /// Regional destination shares of the requests drawn for the window.
    pub phi_d_sampled: Vec<f64>,
    /// Requests issued in the evaluation window.
    pub requests: usize,
    /// Requests over the whole run (warm-up, window, tail).
    pub requests_total: usize,
    /// OD trips with both ends snapped to distinct nodes.
    pub od_trips_kept: f64,
    /// OD trips whose ends snapped to one node.
    pub od_trips_same_node: f64,
    /// OD trips of rows with an end too far from the network.
    pub od_trips_dropped: f64,
    /// OD row ends farther than the threshold from the network.
    pub od_ends_dropped: u64,
    /// Nodes that are a request's origin with non-zero probability.
    pub demand_origin_nodes: usize,
    /// Nodes that are a request's destination with non-zero probability.
    pub demand_destination_nodes: usize,
    /// OD cells whose ends land on their nearest node because they hold
    /// none (`demand.od_ends = "cell"`; 0 otherwise).
    pub od_fallback_cells: usize,
    /// OD cell pairs kept (`demand.od_ends = "cell"`; 0 otherwise).
    pub od_cell_pairs: usize,
    /// The travel times are the network file's own (`travel_time` on every
    /// edge): no speed model or calibration made them, and `speed_kmh` and
    /// `speed_factor` do not apply.
    pub fixed_travel_times: bool,
    /// Default road speed after calibration, km/h.
    pub speed_kmh: f64,
    /// Factor applied to the configured speeds.
    pub speed_factor: f64,
    /// Offered load of the window's requests.
    pub offered_load: f64,
    /// Expected offered load of the demand model.
    pub offered_load_expected: f64,
    /// Mean fastest-path length of the window's requests, km.
    pub mean_trip_km: f64,
    /// Mean fastest-path time of the window's requests, minutes.
    pub mean_trip_min: f64,
    /// Median speed of the trips file's trips, km/h (`null` without one).
    pub trips_median_kmh: Option<f64>,
    /// Fleet size.
    pub vehicles: usize,
    /// Reading and building the network, ms.
    pub load_ms: f64,
    /// All-pairs shortest paths, ms.
    pub apsp_ms: f64,
    /// Regions and `L^IJ`, ms.
    pub regions_ms: f64,
    /// Demand reading, snapping and calibration, ms.
    pub demand_ms: f64,
}

impl NetworkReport {
    /// Builds the report of a loaded city, drawing the requests of `seed`.
    pub fn new(city: &City, seed: u64) -> Self {
        let scenario = &city.scenario;
        let projection = city.network.projection();
        let members = city.partition.members();
        let regions = members
            .iter()
            .enumerate()
            .map(|(index, nodes)| {
                let centroid = projection.unproject(city.partition.centroids[index]);
                RegionSummary {
                    index,
                    nodes: nodes.len(),
                    centroid_lon: centroid.lon,
                    centroid_lat: centroid.lat,
                }
            })
            .collect();
        let requests = city.requests(seed);
        let window: Vec<_> = city.window_requests(&requests).copied().collect();
        let (phi_o_sampled, phi_d_sampled) = city.shares_of(&window);
        let (phi_o, phi_d) = city.demand.shares();
        let count = window.len().max(1) as f64;
        let mean_trip_km = window
            .iter()
            .map(|r| city.paths.length_m(r.origin, r.destination) as f64)
            .sum::<f64>()
            / count
            / 1000.0;
        let mean_trip_min = window
            .iter()
            .map(|r| city.paths.time_s(r.origin, r.destination) as f64)
            .sum::<f64>()
            / count
            / 60.0;
        let od = city.od.as_ref();
        let spread = city.spread_od.as_ref();
        let positive = |p: &[f64]| p.iter().filter(|&&x| x > 0.0).count();
        Self {
            scenario: scenario.name.clone(),
            seed,
            nodes: city.network.node_count(),
            edges: city.network.edge_count(),
            nodes_in_source: city.cleaning.nodes_in_file,
            edges_in_source: city.cleaning.edges_in_file,
            parallel_edges_dropped: city.cleaning.parallel_edges_dropped,
            self_loops_dropped: city.cleaning.self_loops_dropped,
            road_km: city.network.total_length_km(),
            regions,
            l_km: city.transfer_km.clone(),
            paper_match: paper_match(city, false),
            paper_match_in_use: paper_match(city, true),
            elbow: elbow(&city.network, ELBOW_COUNTS, scenario.regions.seed)
                .into_iter()
                .map(|row| ElbowEntry {
                    regions: row.regions,
                    wcss_km2: row.wcss_km2,
                })
                .collect(),
            phi_o_target: scenario.regions.phi_o.clone(),
            phi_d_target: scenario.regions.phi_d.clone(),
            phi_o,
            phi_d,
            ipf_residual: city.demand.calibration.residual,
            ipf_iterations: city.demand.calibration.iterations,
            phi_o_sampled,
            phi_d_sampled,
            requests: window.len(),
            requests_total: requests.len(),
            od_trips_kept: spread.map_or(od.map_or(0.0, |o| o.trips_kept), |s| s.trips_kept),
            od_trips_same_node: spread
                .map_or(od.map_or(0.0, |o| o.trips_same_node), |s| s.trips_same_node),
            od_trips_dropped: spread
                .map_or(od.map_or(0.0, |o| o.trips_dropped), |s| s.trips_dropped),
            od_ends_dropped: spread.map_or(od.map_or(0, |o| o.ends_dropped), |s| s.ends_dropped),
            demand_origin_nodes: positive(&city.demand.origin_probability()),
            demand_destination_nodes: positive(&city.demand.destination_probability()),
            od_fallback_cells: spread.map_or(0, |s| s.cells.iter().filter(|c| c.fallback).count()),
            od_cell_pairs: spread.map_or(0, |s| s.pairs.len()),
            fixed_travel_times: city.network.fixed_travel_times(),
            speed_kmh: city.speed_kmh(),
            speed_factor: city.speed_factor,
            offered_load: city.offered_load(&requests, scenario.fleet.vehicles),
            offered_load_expected: city.expected_offered_load(),
            mean_trip_km,
            mean_trip_min,
            trips_median_kmh: city.profile.as_ref().and_then(|p| p.median_trip_kmh),
            vehicles: scenario.fleet.vehicles,
            load_ms: city.timings.load_ms,
            apsp_ms: city.timings.apsp_ms,
            regions_ms: city.timings.regions_ms,
            demand_ms: city.timings.demand_ms,
        }
    }

    /// The report as human-readable text.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let shares = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(s, "scenario {} (seed {})", self.scenario, self.seed);
        let _ = writeln!(
            s,
            "network: {} nodes, {} edges, {:.1} km of road (source: {} nodes, {} edges; {} parallel edges and {} self-loops dropped)",
            self.nodes,
            self.edges,
            self.road_km,
            self.nodes_in_source,
            self.edges_in_source,
            self.parallel_edges_dropped,
            self.self_loops_dropped
        );
        let _ = writeln!(
            s,
            "timing: load {:.0} ms, all-pairs paths {:.0} ms, regions {:.0} ms, demand {:.0} ms",
            self.load_ms, self.apsp_ms, self.regions_ms, self.demand_ms
        );
        let numbering = match &self.paper_match_in_use {
            Some(m) if m.order != (0..m.order.len()).collect::<Vec<_>>() => {
                format!("numbered {:?} from the west", m.order)
            }
            _ => "west to east".to_string(),
        };
        let _ = writeln!(s, "regions ({numbering}):");
        for r in &self.regions {
            let _ = writeln!(
                s,
                "  {}: {:4} nodes, centroid ({:.4}, {:.4})",
                r.index, r.nodes, r.centroid_lon, r.centroid_lat
            );
        }
        let _ = writeln!(s, "L^IJ (km, from row I to column J):");
        for row in &self.l_km {
            let cells: Vec<String> = row.iter().map(|x| format!("{x:6.2}")).collect();
            let _ = writeln!(s, "  {}", cells.join(" "));
        }
        if let (Some(best), Some(used)) = (&self.paper_match, &self.paper_match_in_use) {
            let _ = writeln!(
                s,
                "match to the paper's L^IJ: in use {:?} from the west, correlation {:.3} (relative RMS {:.3}, {:.3} scaled); best {:?}, correlation {:.3} (relative RMS {:.3}, {:.3} scaled)",
                used.order,
                used.correlation,
                used.rel_rms,
                used.rel_rms_scaled,
                best.order,
                best.correlation,
                best.rel_rms,
                best.rel_rms_scaled
            );
        }
        let _ = writeln!(s, "elbow (regions: within-cluster sum of squares, km²):");
        for e in &self.elbow {
            let _ = writeln!(s, "  {:2}: {:10.2}", e.regions, e.wcss_km2);
        }
        let _ = writeln!(s, "demand:");
        let _ = writeln!(
            s,
            "  requests in the window: {} ({} over warm-up, window and tail)",
            self.requests, self.requests_total
        );
        let _ = writeln!(
            s,
            "  Φ^O target {} | model {} | sampled {}",
            shares(&self.phi_o_target),
            shares(&self.phi_o),
            shares(&self.phi_o_sampled)
        );
        let _ = writeln!(
            s,
            "  Φ^D target {} | model {} | sampled {}",
            shares(&self.phi_d_target),
            shares(&self.phi_d),
            shares(&self.phi_d_sampled)
        );
        let _ = writeln!(
            s,
            "  calibration: IPF residual {:.1e} after {} iterations",
            self.ipf_residual, self.ipf_iterations
        );
        let _ = writeln!(
            s,
            "  OD table: {:.0} trips kept, {:.0} on a single node, {:.0} dropped ({} ends too far from the network)",
            self.od_trips_kept,
            self.od_trips_same_node,
            self.od_trips_dropped,
            self.od_ends_dropped
        );
        let _ = writeln!(
            s,
            "  demand on {} origin and {} destination nodes{}",
            self.demand_origin_nodes,
            self.demand_destination_nodes,
            if self.od_fallback_cells > 0 {
                format!(
                    " ({} OD cells without a node fall back to their nearest)",
                    self.od_fallback_cells
                )
            } else {
                String::new()
            }
        );
        if self.fixed_travel_times {
            let _ = writeln!(
                s,
                "  mean trip {:.2} km, {:.1} min at the network file's own travel times",
                self.mean_trip_km, self.mean_trip_min
            );
        } else {
            let _ = writeln!(
                s,
                "  mean trip {:.2} km, {:.1} min at {:.1} km/h (speed factor {:.3})",
                self.mean_trip_km, self.mean_trip_min, self.speed_kmh, self.speed_factor
            );
        }
        if let Some(kmh) = self.trips_median_kmh {
            let _ = writeln!(s, "  trips file: median trip speed {kmh:.1} km/h");
        }
        let _ = writeln!(
            s,
            "  offered load {:.3} with {} vehicles (expected {:.3})",
            self.offered_load, self.vehicles, self.offered_load_expected
        );
        s
    }
}

/// How the paper's `L^IJ` matches ours: the best numbering (`in_use`
/// false) or the one in use, with `order` in west-to-east indices.
fn paper_match(city: &City, in_use: bool) -> Option<amod_city::regions::PaperMatch> {
    use amod_city::regions::{PAPER_L_KM, best_match, score};
    let r = city.partition.count();
    if r != PAPER_L_KM.len() {
        return None;
    }
    // Our region i is the `to_west[i]`-th from the west.
    let to_west: Vec<usize> = city
        .scenario
        .regions
        .order
        .clone()
        .unwrap_or_else(|| (0..r).collect());
    let mut found = if in_use {
        score(&city.transfer_km, &PAPER_L_KM, &(0..r).collect::<Vec<_>>())
    } else {
        best_match(&city.transfer_km, &PAPER_L_KM)?
    };
    found.order = found.order.iter().map(|&i| to_west[i]).collect();
    Some(found)
}
