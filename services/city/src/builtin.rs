//! The built-in city: a deterministic generated road network of about the
//! paper's size (≈1.9k intersections) so that a fresh checkout runs with no
//! data files.
//!
//! An irregular street grid (jittered intersections, missing blocks, one-way
//! residential streets, two-way arterials every few blocks, two diagonal
//! avenues), cut by a lake and an irregular coast, with a demand "activity"
//! surface made of a few business centres over a uniform floor. The
//! paper's origin/destination imbalance is imposed afterwards by the same
//! calibration as for real data.

use rand::Rng;

use crate::geo::{LocalProjection, LonLat, haversine_m};
use crate::graphml::{RawEdge, RawGraph, RawNode};

/// Columns and rows of the underlying grid.
const COLUMNS: usize = 52;
const ROWS: usize = 42;
/// Block size, metres.
const SPACING_X_M: f64 = 160.0;
const SPACING_Y_M: f64 = 148.0;
/// South-west corner.
const ORIGIN: LonLat = LonLat {
    lon: 113.98,
    lat: 22.51,
};
/// Seed of the generator: the built-in city is one fixed city.
const SEED: u64 = 20_240_501;
/// OSM-like ids of generated nodes start here (far above real OSM ids).
pub const FIRST_NODE_ID: u64 = 9_000_000_000_000;

/// Demand centres: (x share, y share, relative strength, standard deviation m).
const CENTRES: [(f64, f64, f64, f64); 5] = [
    (0.55, 0.45, 1.0, 900.0),
    (0.28, 0.30, 0.6, 700.0),
    (0.78, 0.70, 0.7, 800.0),
    (0.88, 0.22, 0.4, 600.0),
    (0.15, 0.72, 0.3, 600.0),
];
/// Activity everywhere, relative to a centre's peak.
const ACTIVITY_FLOOR: f64 = 0.15;

/// The generated city.
#[derive(Debug, Clone)]
pub struct BuiltinCity {
    /// The road graph, as if read from a file.
    pub graph: RawGraph,
    /// Demand activity of every node of `graph` (same order).
    pub activity: Vec<f64>,
}

fn removed(c: usize, r: usize) -> bool {
    let (cf, rf) = (c as f64, r as f64);
    // A lake.
    let lake = ((cf - 0.36 * COLUMNS as f64) / 4.5).powi(2)
        + ((rf - 0.62 * ROWS as f64) / 3.2).powi(2)
        < 1.0;
    // North-west corner cut diagonally.
    let corner = cf + (ROWS as f64 - 1.0 - rf) < 9.0;
    // An irregular southern coast.
    let coast = rf < 1.5 + 1.5 * (cf / 4.0).sin() + (cf / 11.0).cos();
    lake || corner || coast
}

/// Generates the built-in city (always the same).
pub fn generate() -> BuiltinCity {
    let mut rng = crate::rng::stream(SEED, "builtin-city");
    let projection = LocalProjection::new(ORIGIN);
    let mut index = vec![usize::MAX; COLUMNS * ROWS];
    let mut graph = RawGraph::default();
    let mut activity = Vec::new();
    let (width, height) = (COLUMNS as f64 * SPACING_X_M, ROWS as f64 * SPACING_Y_M);
    for r in 0..ROWS {
        for c in 0..COLUMNS {
            if removed(c, r) {
                continue;
            }
            let x = c as f64 * SPACING_X_M + rng.random_range(-0.25..0.25) * SPACING_X_M;
            let y = r as f64 * SPACING_Y_M + rng.random_range(-0.25..0.25) * SPACING_Y_M;
            index[r * COLUMNS + c] = graph.nodes.len();
            graph.nodes.push(RawNode {
                osm_id: FIRST_NODE_ID + (r * COLUMNS + c) as u64,
                pos: projection.unproject([x, y]),
            });
            let bumps: f64 = CENTRES
                .iter()
                .map(|&(cx, cy, strength, sigma)| {
                    let d2 = (x - cx * width).powi(2) + (y - cy * height).powi(2);
                    strength * (-d2 / (2.0 * sigma * sigma)).exp()
                })
                .sum();
            activity.push(ACTIVITY_FLOOR + bumps);
        }
    }
    let mut link = |graph: &mut RawGraph,
                    a: usize,
                    b: usize,
                    class: &str,
                    two_way: bool,
                    rng: &mut rand_chacha::ChaCha8Rng| {
        let (from, to) = (index[a], index[b]);
        if from == usize::MAX || to == usize::MAX {
            return;
        }
        // Streets are not straight: 0–12 % longer than the crow flies.
        let length_m = haversine_m(graph.nodes[from].pos, graph.nodes[to].pos)
            * (1.0 + rng.random_range(0.0..0.12));
        let highway = vec![class.to_owned()];
        let (from, to) = if two_way || rng.random_bool(0.5) {
            (from, to)
        } else {
            (to, from)
        };
        graph.edges.push(RawEdge {
            from,
            to,
            length_m,
            highway: highway.clone(),
            travel_time_s: None,
        });
        if two_way {
            graph.edges.push(RawEdge {
                from: to,
                to: from,
                length_m,
                highway,
                travel_time_s: None,
            });
        }
    };
    for r in 0..ROWS {
        for c in 0..COLUMNS {
            let here = r * COLUMNS + c;
            // East–west streets; every 6th row is an arterial.
            if c + 1 < COLUMNS {
                street(&mut graph, &mut rng, &mut link, here, here + 1, r % 6 == 0);
            }
            // North–south streets; every 7th column is an arterial.
            if r + 1 < ROWS {
                street(
                    &mut graph,
                    &mut rng,
                    &mut link,
                    here,
                    here + COLUMNS,
                    c % 7 == 0,
                );
            }
        }
    }
    // Two diagonal avenues.
    for c in 0..COLUMNS - 1 {
        let rise =
            |c: usize| (c as f64 * (ROWS - 1) as f64 / (COLUMNS - 1) as f64).round() as usize;
        let (r0, r1) = (rise(c), rise(c + 1));
        if r1 != r0 {
            link(
                &mut graph,
                r0 * COLUMNS + c,
                r1 * COLUMNS + c + 1,
                "secondary",
                true,
                &mut rng,
            );
            let (s0, s1) = (ROWS - 1 - r0, ROWS - 1 - r1);
            link(
                &mut graph,
                s0 * COLUMNS + c,
                s1 * COLUMNS + c + 1,
                "secondary",
                true,
                &mut rng,
            );
        }
    }
    BuiltinCity { graph, activity }
}

type Link<'a> =
    dyn FnMut(&mut RawGraph, usize, usize, &str, bool, &mut rand_chacha::ChaCha8Rng) + 'a;

/// One grid street: arterials always exist and are two-way; other blocks are
/// missing with probability 0.1 and one-way with probability 0.25.
fn street(
    graph: &mut RawGraph,
    rng: &mut rand_chacha::ChaCha8Rng,
    link: &mut Link<'_>,
    a: usize,
    b: usize,
    arterial: bool,
) {
    if arterial {
        link(graph, a, b, "primary", true, rng);
    } else if !rng.random_bool(0.1) {
        let two_way = !rng.random_bool(0.25);
        link(graph, a, b, "residential", two_way, rng);
    }
}

/// A two-way line of nodes `0 – 1 – …` (OSM ids from 1000, 100 m apart
/// east–west) whose edge `i` joins nodes `i` and `i + 1` in exactly
/// `edge_times_s[i]` seconds (the edges' own travel times), as one region
/// of the default scenario: the smallest city with known answers, for
/// tests of matching and paths.
pub fn line_city(edge_times_s: &[f64]) -> Result<crate::City, crate::CityError> {
    let nodes = (0..=edge_times_s.len())
        .map(|i| RawNode {
            osm_id: 1000 + i as u64,
            pos: LonLat {
                lon: 114.0 + 0.001 * i as f64,
                lat: 22.5,
            },
        })
        .collect();
    let mut edges = Vec::new();
    for (i, &t) in edge_times_s.iter().enumerate() {
        for (from, to) in [(i, i + 1), (i + 1, i)] {
            edges.push(RawEdge {
                from,
                to,
                length_m: t * 10.0,
                highway: vec![],
                travel_time_s: Some(t),
            });
        }
    }
    let raw = RawGraph { nodes, edges };
    let speeds = crate::network::SpeedModel::uniform(36.0);
    let (network, cleaning) = crate::network::Network::from_raw(&raw, &speeds)?;
    let mut scenario = crate::Scenario::default();
    scenario.regions.count = 1;
    scenario.regions.phi_o = vec![1.0];
    scenario.regions.phi_d = vec![1.0];
    crate::City::from_network(&scenario, network, cleaning, None, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generation_is_deterministic() {
        let (a, b) = (generate(), generate());
        assert_eq!(a.graph, b.graph);
        assert_eq!(a.activity, b.activity);
        assert_eq!(a.activity.len(), a.graph.nodes.len());
    }
}
