//! OD tables whose ends are grid cells: every end lands on a node of the
//! network inside its cell, drawn by the node's share of the cell's street
//! length, instead of on the node nearest the cell's centre.
//!
//! A cell is its centre ± half a grid step in longitude and latitude (a
//! node exactly on a border belongs to both cells). A node's weight is the street length that touches it (half of
//! each edge in and out; a two-way link counts once): the paper's network
//! has 1433 shape points of degree 2 among its 1858 nodes, and by node
//! count a winding street would draw more trips than a straight one. A
//! cell that holds no node falls back to the nearest node within the snap
//! distance, or drops its rows. The cell pairs are kept as pairs with their
//! trips, never expanded to node pairs.

use std::collections::{BTreeMap, HashMap};

use super::OdRow;
use crate::geo::LonLat;
use crate::network::Network;

/// The nodes an end of a cell lands on.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// The cell's centre, `[longitude, latitude]` as in the table.
    pub centre: [f64; 2],
    /// Nodes (dense indices), ascending.
    pub nodes: Vec<u32>,
    /// Their shares of the cell's street length (sum 1).
    pub weights: Vec<f64>,
    /// The cell holds no node: its one node is the nearest to its centre.
    pub fallback: bool,
}

/// Trips between two cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellPair {
    /// Origin cell (index into [`SpreadOd::cells`]).
    pub origin: u32,
    /// Destination cell.
    pub destination: u32,
    /// Trips.
    pub trips: f64,
}

/// An OD table spread over the streets of its cells.
#[derive(Debug, Clone, PartialEq)]
pub struct SpreadOd {
    /// The cells used by at least one pair.
    pub cells: Vec<Cell>,
    /// Cell pairs with their trips, sorted by (origin, destination).
    pub pairs: Vec<CellPair>,
    /// Trips kept (their cell pair holds two distinct nodes).
    pub trips_kept: f64,
    /// Trips between one single-node cell and itself (no trip on the network).
    pub trips_same_node: f64,
    /// Trips of rows with an end whose cell holds no node and whose centre
    /// is farther than the snap distance from every node.
    pub trips_dropped: f64,
    /// Row ends dropped so.
    pub ends_dropped: u64,
    /// Rows in the table.
    pub rows: usize,
}

/// Street length touching every node: half of each edge in and out.
fn street_weights(network: &Network) -> Vec<f64> {
    let mut w = vec![0.0; network.node_count()];
    for e in network.edges() {
        w[e.from as usize] += 0.5 * e.length_m;
        w[e.to as usize] += 0.5 * e.length_m;
    }
    w
}

/// Spreads `rows` (cell centres on a grid of `step_deg` = [longitude,
/// latitude] degrees) over the network's nodes; a cell without a node falls
/// back to the nearest node within `max_m` of its centre.
pub fn spread_od(network: &Network, rows: &[OdRow], max_m: f64, step_deg: [f64; 2]) -> SpreadOd {
    let mut out = SpreadOd {
        cells: Vec::new(),
        pairs: Vec::new(),
        trips_kept: 0.0,
        trips_same_node: 0.0,
        trips_dropped: 0.0,
        ends_dropped: 0,
        rows: rows.len(),
    };
    // Nodes in buckets of one grid step, to find a cell's nodes among the
    // nine buckets around its centre.
    let bucket = |lon: f64, lat: f64| -> (i64, i64) {
        (
            (lon / step_deg[0]).floor() as i64,
            (lat / step_deg[1]).floor() as i64,
        )
    };
    let street = street_weights(network);
    let mut buckets: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
    for (v, node) in network.nodes().iter().enumerate() {
        buckets
            .entry(bucket(node.pos.lon, node.pos.lat))
            .or_default()
            .push(v as u32);
    }
    let nodes_in = |lon: f64, lat: f64| -> Vec<u32> {
        let (bx, by) = bucket(lon, lat);
        let mut found: Vec<u32> = (bx - 1..=bx + 1)
            .flat_map(|x| (by - 1..=by + 1).map(move |y| (x, y)))
            .filter_map(|key| buckets.get(&key))
            .flatten()
            .copied()
            .filter(|&v| {
                let pos = network.nodes()[v as usize].pos;
                (pos.lon - lon).abs() <= step_deg[0] / 2.0
                    && (pos.lat - lat).abs() <= step_deg[1] / 2.0
            })
            .collect();
        found.sort_unstable();
        found
    };
    let projection = network.projection();
    // Centre → cell index (None: dropped), filled on first use.
    let mut index: HashMap<(u64, u64), Option<u32>> = HashMap::new();
    let mut cell_of = |lon: f64, lat: f64, cells: &mut Vec<Cell>| -> Option<u32> {
        let key = (lon.to_bits(), lat.to_bits());
        *index.entry(key).or_insert_with(|| {
            let nodes = nodes_in(lon, lat);
            let cell = if !nodes.is_empty() {
                let mass: f64 = nodes.iter().map(|&v| street[v as usize]).sum();
                let weights = nodes
                    .iter()
                    .map(|&v| {
                        if mass > 0.0 {
                            street[v as usize] / mass
                        } else {
                            1.0 / nodes.len() as f64
                        }
                    })
                    .collect();
                Cell {
                    centre: [lon, lat],
                    nodes: nodes.clone(),
                    weights,
                    fallback: false,
                }
            } else {
                let (node, d) = network.nearest_node(projection.project(LonLat { lon, lat }));
                if d > max_m {
                    return None;
                }
                Cell {
                    centre: [lon, lat],
                    nodes: vec![node],
                    weights: vec![1.0],
                    fallback: true,
                }
            };
            cells.push(cell);
            Some(cells.len() as u32 - 1)
        })
    };
    let mut flows: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let mut cells = Vec::new();
    for row in rows {
        let o = cell_of(row.o_lon, row.o_lat, &mut cells);
        let d = cell_of(row.d_lon, row.d_lat, &mut cells);
        out.ends_dropped += u64::from(o.is_none()) + u64::from(d.is_none());
        match (o, d) {
            (Some(o), Some(d)) => {
                let (a, b) = (&cells[o as usize], &cells[d as usize]);
                if a.nodes.len() == 1 && a.nodes == b.nodes {
                    out.trips_same_node += row.trips;
                } else {
                    out.trips_kept += row.trips;
                    *flows.entry((o, d)).or_default() += row.trips;
                }
            }
            _ => out.trips_dropped += row.trips,
        }
    }
    out.cells = cells;
    out.pairs = super::od::positive_flows(flows, |origin, destination, trips| CellPair {
        origin,
        destination,
        trips,
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graphml::{RawEdge, RawGraph, RawNode};
    use crate::network::SpeedModel;

    const STEP: [f64; 2] = [0.005, 0.004];

    /// Six nodes on a line of latitude 22.5, two-way links between
    /// neighbours: nodes 0–2 in the cell centred at 114.0 (the middle one
    /// with twice the street), 3–4 in the cell at 114.005, node 5 alone in
    /// the cell at 114.010.
    fn network() -> Network {
        let lons = [113.998, 114.0, 114.002, 114.004, 114.006, 114.0105];
        let mut edges = Vec::new();
        for i in 0..5 {
            for (from, to) in [(i, i + 1), (i + 1, i)] {
                edges.push(RawEdge {
                    from,
                    to,
                    length_m: 100.0,
                    highway: Vec::new(),
                    travel_time_s: None,
                });
            }
        }
        let raw = RawGraph {
            nodes: lons
                .iter()
                .enumerate()
                .map(|(i, &lon)| RawNode {
                    osm_id: i as u64 + 1,
                    pos: LonLat { lon, lat: 22.5 },
                })
                .collect(),
            edges,
        };
        match Network::from_raw(&raw, &SpeedModel::uniform(36.0)) {
            Ok((network, _)) => network,
            Err(e) => panic!("{e}"),
        }
    }

    fn row(o: f64, d: f64, trips: f64) -> OdRow {
        OdRow {
            o_lon: o,
            o_lat: 22.5,
            d_lon: d,
            d_lat: 22.5,
            trips,
        }
    }

    #[test]
    fn ends_land_inside_their_cell_by_street_length_and_trips_add_up() {
        let network = network();
        let rows = [
            row(114.0, 114.005, 10.0),
            row(114.005, 114.0, 4.0),
            row(114.0, 114.0, 2.0),
            // The cell at 114.010 holds node 5 only: with itself, no trip.
            row(114.010, 114.010, 3.0),
            // 114.015: no node; its centre is 0.0045° (≈460 m) from node 5.
            row(114.015, 114.0, 5.0),
            // Far away: dropped.
            row(114.5, 114.0, 7.0),
        ];
        let spread = spread_od(&network, &rows, 500.0, STEP);
        let total: f64 = rows.iter().map(|r| r.trips).sum();
        assert_eq!(
            spread.trips_kept + spread.trips_same_node + spread.trips_dropped,
            total
        );
        assert_eq!(spread.trips_same_node, 3.0);
        assert_eq!(spread.trips_dropped, 7.0);
        assert_eq!(spread.ends_dropped, 1);
        let kept: f64 = spread.pairs.iter().map(|p| p.trips).sum();
        assert_eq!(kept, spread.trips_kept);
        for cell in &spread.cells {
            assert!((cell.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for &v in &cell.nodes {
                let pos = network.nodes()[v as usize].pos;
                if cell.fallback {
                    assert_eq!(cell.nodes.len(), 1);
                } else {
                    assert!(
                        (pos.lon - cell.centre[0]).abs() <= STEP[0] / 2.0,
                        "{cell:?}"
                    );
                    assert!(
                        (pos.lat - cell.centre[1]).abs() <= STEP[1] / 2.0,
                        "{cell:?}"
                    );
                }
            }
        }
        let first = &spread.cells[0];
        assert_eq!(first.nodes, vec![0, 1, 2]);
        // Node 1 touches two links, its neighbours one each inside the cell
        // but node 2 also touches the link to node 3.
        assert_eq!(first.weights, vec![0.2, 0.4, 0.4]);
        let fallback: Vec<&Cell> = spread.cells.iter().filter(|c| c.fallback).collect();
        assert_eq!(fallback.len(), 1);
        assert_eq!(fallback[0].nodes, vec![5]);
    }

    #[test]
    fn the_cell_model_is_calibrated_and_draws_distinct_nodes_of_its_cells() {
        use rand::SeedableRng;
        let network = network();
        let rows = [
            row(114.0, 114.005, 10.0),
            row(114.005, 114.0, 4.0),
            row(114.0, 114.0, 2.0),
            row(114.005, 114.010, 3.0),
        ];
        let spread = spread_od(&network, &rows, 500.0, STEP);
        let points: Vec<[f64; 2]> = network.nodes().iter().map(|n| n.xy).collect();
        let partition = match crate::regions::kmeans(&points, 2, 1) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        let (phi_o, phi_d) = ([0.7, 0.3], [0.4, 0.6]);
        let model = match super::super::DemandModel::from_cells(&spread, &partition, &phi_o, &phi_d)
        {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        let (o, d) = model.shares();
        for (got, want) in o.iter().chain(&d).zip(phi_o.iter().chain(&phi_d)) {
            assert!((got - want).abs() < 1e-9, "{o:?} {d:?}");
        }
        let p: f64 = model.origin_probability().iter().sum();
        assert!((p - 1.0).abs() < 1e-12);
        // Draws: distinct nodes, each an origin (destination) node of some
        // pair's cell, and their regional frequencies near the shares.
        let origins: Vec<u32> = spread
            .pairs
            .iter()
            .flat_map(|p| spread.cells[p.origin as usize].nodes.clone())
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut from = [0.0; 2];
        let draws = 20_000;
        for _ in 0..draws {
            let (a, b) = model.sample_pair(&mut rng);
            assert_ne!(a, b);
            assert!(origins.contains(&a));
            from[partition.region_of[a as usize] as usize] += 1.0 / draws as f64;
        }
        for (got, want) in from.iter().zip(&phi_o) {
            assert!((got - want).abs() < 0.02, "{from:?}");
        }
    }
}
