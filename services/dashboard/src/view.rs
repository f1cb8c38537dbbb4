//! What the dashboard serves: the city once (`/api/city`), and the state
//! (`/api/state`, and every event of `/events`), as JSON. The field names
//! are the contract of the page and of scripts (docs/dashboard.md).

use std::collections::BTreeMap;

use amod_city::City;
use amod_proto::v1::{SolverStatus, VehicleStatus};
use serde::Serialize;

use crate::board::Board;

/// The road network and its regions, for the map.
#[derive(Debug, Serialize)]
pub struct CityView {
    /// The deployment name.
    pub fleet: String,
    /// The scenario's name.
    pub scenario: String,
    /// Number of regions.
    pub regions: usize,
    /// The wire id of node index k.
    pub ids: Vec<u64>,
    /// Node index k: planar metres east and north, and its region.
    pub nodes: Vec<(f32, f32, u32)>,
    /// Every road once, as node indices (undirected).
    pub edges: Vec<(u32, u32)>,
    /// The region centroids, planar metres.
    pub centroids: Vec<(f32, f32)>,
    /// Simulated seconds per tick.
    pub seconds_per_tick: f64,
    /// Ticks per upper step.
    pub ticks_per_upper_step: u64,
}

impl CityView {
    /// The view of `city` for the deployment `fleet`.
    pub fn of(city: &City, fleet: &str) -> Self {
        let network = &city.network;
        let region_of = &city.partition.region_of;
        let mut edges: Vec<(u32, u32)> = network
            .edges()
            .iter()
            .map(|e| (e.from.min(e.to), e.from.max(e.to)))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        let scenario = &city.scenario;
        Self {
            fleet: fleet.to_owned(),
            scenario: scenario.name.clone(),
            regions: city.partition.count(),
            ids: network.nodes().iter().map(|n| n.osm_id).collect(),
            nodes: network
                .nodes()
                .iter()
                .zip(region_of)
                .map(|(n, &r)| (n.xy[0] as f32, n.xy[1] as f32, r))
                .collect(),
            edges,
            centroids: city
                .partition
                .centroids
                .iter()
                .map(|c| (c[0] as f32, c[1] as f32))
                .collect(),
            seconds_per_tick: scenario.lower.step_s,
            ticks_per_upper_step: scenario.tick_rule().ticks_per_upper(),
        }
    }
}

/// The state, as `/api/state` serves it.
#[derive(Debug, Serialize)]
pub struct StateView {
    /// The deployment name.
    pub fleet: String,
    /// The run's epoch (0 before any run).
    pub epoch: u64,
    /// The newest tick (of the clock, or of the snapshots without one).
    pub tick: Option<u64>,
    /// The tick of `vehicles` (every region's snapshot of it came).
    pub vehicles_tick: Option<u64>,
    /// The clock's simulated time, seconds.
    pub sim_time_s: Option<f64>,
    /// The upper step in progress (from 1; of the clock).
    pub upper_step: Option<u64>,
    /// `waiting` (no tick yet), `warm-up`, `window`, or `no clock` (a fleet
    /// that publishes none).
    pub phase: &'static str,
    /// Whether the fleet waits for the nodes (none: no clock).
    pub lockstep: Option<bool>,
    /// Every vehicle of the newest complete view.
    pub vehicles: Vec<Vehicle>,
    /// Those vehicles by state.
    pub counts_by_state: BTreeMap<&'static str, u32>,
    /// Empty (idle or relocating) vehicles per region.
    pub empty_per_region: Vec<u32>,
    /// Every node heard of, alive or gone.
    pub nodes_alive: Vec<Node>,
    /// The last plan.
    pub last_plan: Option<Plan>,
    /// The per-tick series (aligned with `series.tick`).
    pub series: Series,
    /// Each upper step's plan's total between regions.
    pub transfers_per_step: Transfers,
    /// The regions' last reports, by region.
    pub reports: Vec<Report>,
    /// Every node's refusal counts, by `<role>/<id>`.
    pub rejections: BTreeMap<String, BTreeMap<String, u64>>,
    /// The dashboard itself.
    pub dashboard: Own,
}

/// One vehicle.
#[derive(Debug, Serialize)]
pub struct Vehicle {
    /// Its id.
    pub id: u32,
    /// The wire node it stands on.
    pub node: u64,
    /// `idle`, `relocating`, `to_pickup` or `occupied`.
    pub state: &'static str,
    /// Its target while empty (the last a node gave it).
    pub target: Option<u64>,
    /// The region of its snapshot.
    pub region: u32,
}

/// A node heard of.
#[derive(Debug, Serialize)]
pub struct Node {
    /// `<role>/<id>`, as its token names it.
    pub node: String,
    /// Its role.
    pub role: String,
    /// Its id.
    pub id: String,
    /// Whether its token is alive.
    pub alive: bool,
    /// The tick at which it came or went (none: before any tick).
    pub changed_tick: Option<u64>,
}

/// The last plan.
#[derive(Debug, Serialize)]
pub struct Plan {
    /// Its upper step.
    pub step: u64,
    /// `solved`, `almost_solved`, `infeasible`, `time_limit`, `failed`.
    pub status: &'static str,
    /// Solve time, milliseconds.
    pub solve_time_ms: f64,
    /// Row i: vehicles to move from region i to each region (the diagonal
    /// is what stays).
    pub transfers: Vec<Vec<f64>>,
    /// Their sum between regions (off the diagonal).
    pub total: f64,
}

/// The per-tick series.
#[derive(Debug, Default, Serialize)]
pub struct Series {
    /// The ticks.
    pub tick: Vec<u64>,
    /// Answer rate over the sliding hour.
    pub answer_rate: Vec<Option<f64>>,
    /// Mean wait over the sliding hour, seconds.
    pub mean_wait_s: Vec<Option<f64>>,
    /// One array per region.
    pub empty_per_region: Vec<Vec<u32>>,
    /// One array per node: its refusals told by then.
    pub rejected: BTreeMap<String, Vec<u64>>,
}

/// Transfers per upper step.
#[derive(Debug, Default, Serialize)]
pub struct Transfers {
    /// The steps.
    pub step: Vec<u64>,
    /// The plan's total at each.
    pub total: Vec<f64>,
}

/// A region's last report.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The region.
    pub region: u32,
    /// The upper step reported.
    pub step: u64,
    /// Its empty vehicles at the step's start.
    pub empty_vehicles: u32,
    /// Requests from it in the step.
    pub requests_from: u32,
    /// Requests answered in it in the step.
    pub answered: u32,
}

/// The dashboard's own figures.
#[derive(Debug, Serialize)]
pub struct Own {
    /// Messages it refused, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Its resident memory, bytes (Linux; none elsewhere).
    pub rss_bytes: Option<u64>,
    /// Event streams open now.
    pub clients: usize,
}

/// The wire state's name in the view.
pub fn state_name(state: VehicleStatus) -> &'static str {
    match state {
        VehicleStatus::Idle => "idle",
        VehicleStatus::Relocating => "relocating",
        VehicleStatus::ToPickup => "to_pickup",
        VehicleStatus::Occupied => "occupied",
        VehicleStatus::Unspecified => "unspecified",
    }
}

fn status_name(status: SolverStatus) -> &'static str {
    match status {
        SolverStatus::Solved => "solved",
        SolverStatus::AlmostSolved => "almost_solved",
        SolverStatus::Infeasible => "infeasible",
        SolverStatus::TimeLimit => "time_limit",
        SolverStatus::Failed => "failed",
        SolverStatus::Unspecified => "unspecified",
    }
}

impl StateView {
    /// The view of `board` for deployment `fleet`, run `epoch`.
    pub fn of(
        board: &Board,
        fleet: &str,
        epoch: u64,
        rss_bytes: Option<u64>,
        clients: usize,
    ) -> Self {
        let clock = board.clock();
        let view = board.fleet();
        let mut counts_by_state: BTreeMap<&'static str, u32> =
            ["idle", "relocating", "to_pickup", "occupied"]
                .into_iter()
                .map(|s| (s, 0))
                .collect();
        for v in &view.vehicles {
            *counts_by_state.entry(state_name(v.state)).or_default() += 1;
        }
        let phase = match clock {
            Some(c) if c.warmup => "warm-up",
            Some(_) => "window",
            None if view.tick > 0 => "no clock",
            None => "waiting",
        };
        Self {
            fleet: fleet.to_owned(),
            epoch,
            tick: board.newest_tick(),
            vehicles_tick: (view.tick > 0).then_some(view.tick),
            sim_time_s: clock.map(|c| c.sim_time_s),
            upper_step: clock.map(|c| c.upper_step),
            phase,
            lockstep: clock.map(|c| c.lockstep),
            vehicles: view
                .vehicles
                .iter()
                .map(|v| Vehicle {
                    id: v.id,
                    node: v.node,
                    state: state_name(v.state),
                    target: v.target,
                    region: v.region,
                })
                .collect(),
            counts_by_state,
            empty_per_region: board.empty_per_region(),
            nodes_alive: board
                .presence()
                .iter()
                .map(|(name, p)| {
                    let (role, id) = name.split_once('/').unwrap_or((name.as_str(), ""));
                    Node {
                        node: name.clone(),
                        role: role.to_owned(),
                        id: id.to_owned(),
                        alive: p.alive,
                        changed_tick: p.changed_tick,
                    }
                })
                .collect(),
            last_plan: board.plan().map(|p| Plan {
                step: p.step,
                status: status_name(p.status),
                solve_time_ms: p.solve_time_ms,
                transfers: p.transfers.clone(),
                total: p.total,
            }),
            series: series(board),
            transfers_per_step: Transfers {
                step: board.transfers().iter().map(|&(s, _)| s).collect(),
                total: board.transfers().iter().map(|&(_, t)| t).collect(),
            },
            reports: board
                .reports()
                .values()
                .map(|r| Report {
                    region: r.region,
                    step: r.step,
                    empty_vehicles: r.empty_vehicles,
                    requests_from: r.requests_from,
                    answered: r.answered,
                })
                .collect(),
            rejections: board.node_counts().clone(),
            dashboard: Own {
                rejected: board.rejections().snapshot(),
                rss_bytes,
                clients,
            },
        }
    }
}

fn series(board: &Board) -> Series {
    let points = board.series();
    let regions = board.city().partition.count();
    let mut out = Series {
        empty_per_region: vec![Vec::with_capacity(points.len()); regions],
        ..Series::default()
    };
    let nodes: std::collections::BTreeSet<&String> =
        points.iter().flat_map(|p| p.rejected.keys()).collect();
    for node in nodes {
        out.rejected.insert(
            node.clone(),
            points
                .iter()
                .map(|p| p.rejected.get(node).copied().unwrap_or(0))
                .collect(),
        );
    }
    for p in points.iter() {
        out.tick.push(p.tick);
        out.answer_rate.push(p.answer_rate);
        out.mean_wait_s.push(p.mean_wait_s);
        for (r, column) in out.empty_per_region.iter_mut().enumerate() {
            column.push(p.empty_per_region.get(r).copied().unwrap_or(0));
        }
    }
    out
}

/// The resident memory of this process, bytes (from /proc; none where
/// there is no /proc).
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}
