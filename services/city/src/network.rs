//! The road network: the largest strongly connected component of a road graph,
//! with one edge per ordered node pair and travel times from a speed model,
//! or, when the graph gives every edge its own (`travel_time` in GraphML),
//! those times as they are ([`Network::fixed_travel_times`]).

use std::collections::{BTreeMap, HashMap};

use petgraph::algo::tarjan_scc;
use petgraph::graph::DiGraph;

use crate::geo::{LocalProjection, LonLat};
use crate::graphml::RawGraph;

/// Shortest travel time an edge may have, seconds. Zero-length edges exist in
/// real exports; a positive floor keeps every shortest path finite and loop-free.
pub const MIN_EDGE_TIME_S: f64 = 0.01;

/// Speeds used to turn edge lengths into travel times.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedModel {
    /// Speed of any edge whose highway class has no entry, km/h.
    pub default_kmh: f64,
    /// Speed per OSM highway class (`primary`, `residential`, ...), km/h. For an
    /// edge with several classes the first one listed here is used.
    pub by_highway: BTreeMap<String, f64>,
}

impl SpeedModel {
    /// The same speed everywhere.
    pub fn uniform(kmh: f64) -> Self {
        Self {
            default_kmh: kmh,
            by_highway: BTreeMap::new(),
        }
    }

    /// Speed of an edge with these highway classes, km/h.
    pub fn kmh(&self, highway: &[String]) -> f64 {
        highway
            .iter()
            .find_map(|class| self.by_highway.get(class).copied())
            .unwrap_or(self.default_kmh)
    }

    /// Every speed multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            default_kmh: self.default_kmh * factor,
            by_highway: self
                .by_highway
                .iter()
                .map(|(class, kmh)| (class.clone(), kmh * factor))
                .collect(),
        }
    }
}

/// An intersection.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// OSM node id: the node's name on the wire.
    pub osm_id: u64,
    /// WGS84 position.
    pub pos: LonLat,
    /// Planar position in metres (see [`Network::projection`]).
    pub xy: [f64; 2],
}

/// A directed road segment between two dense node indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// Source node.
    pub from: u32,
    /// Target node.
    pub to: u32,
    /// Length, metres.
    pub length_m: f64,
    /// Travel time, seconds.
    pub time_s: f64,
    /// Highway classes as read.
    pub highway: Vec<String>,
}

/// What cleaning removed from the file's graph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleaningStats {
    /// Nodes in the file.
    pub nodes_in_file: usize,
    /// Edges in the file (both directions of an undirected edge count).
    pub edges_in_file: usize,
    /// Edges from a node to itself.
    pub self_loops_dropped: usize,
    /// Longer duplicates of an ordered node pair.
    pub parallel_edges_dropped: usize,
    /// Nodes outside the largest strongly connected component.
    pub nodes_outside_component: usize,
}

/// Why a network cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetworkError {
    /// No strongly connected component has two nodes or more.
    #[error("the road graph has no strongly connected part with more than one node")]
    NoComponent,
    /// A speed is not positive.
    #[error("speed {kmh} km/h for {class} is not a positive number")]
    BadSpeed {
        /// Class (or `default`).
        class: String,
        /// The speed.
        kmh: f64,
    },
    /// Some edges of the graph carry their own travel time and this one
    /// does not (the GraphML import refuses such a file first).
    #[error(
        "edge {from} → {to} (OSM ids) has no travel time while other edges have one: every edge needs one, or none"
    )]
    PartialTravelTimes {
        /// OSM id of the edge's source.
        from: u64,
        /// OSM id of its target.
        to: u64,
    },
    /// The travel times are the graph's own: a speed model cannot replace
    /// them.
    #[error("the network's travel times are fixed by its file: speeds cannot be changed")]
    FixedTravelTimes,
}

/// A strongly connected road network with dense node indices `0..n`.
#[derive(Debug, Clone)]
pub struct Network {
    nodes: Vec<Node>,
    /// Sorted by `(from, to)`; `out_start[v]..out_start[v + 1]` are v's out-edges.
    edges: Vec<Edge>,
    out_start: Vec<u32>,
    by_osm: HashMap<u64, u32>,
    projection: LocalProjection,
    speeds: SpeedModel,
    /// The travel times are the graph's own, not from `speeds`.
    fixed_times: bool,
}

impl Network {
    /// Keeps the largest strongly connected component of `raw` (ties: the one
    /// holding the earliest node of the file), drops self-loops, keeps the
    /// shortest of parallel edges, and computes travel times with `speeds`;
    /// when the edges carry their own travel times ([`RawEdge::travel_time_s`],
    /// all of them: [`NetworkError::PartialTravelTimes`] otherwise), those are
    /// kept as they are (floored at [`MIN_EDGE_TIME_S`]) and `speeds` is
    /// unused.
    ///
    /// [`RawEdge::travel_time_s`]: crate::graphml::RawEdge::travel_time_s
    pub fn from_raw(
        raw: &RawGraph,
        speeds: &SpeedModel,
    ) -> Result<(Self, CleaningStats), NetworkError> {
        check_speeds(speeds)?;
        let fixed_times = raw.edges.iter().any(|e| e.travel_time_s.is_some());
        if fixed_times && let Some(e) = raw.edges.iter().find(|e| e.travel_time_s.is_none()) {
            return Err(NetworkError::PartialTravelTimes {
                from: raw.nodes[e.from].osm_id,
                to: raw.nodes[e.to].osm_id,
            });
        }
        let mut stats = CleaningStats {
            nodes_in_file: raw.nodes.len(),
            edges_in_file: raw.edges.len(),
            ..Default::default()
        };
        // Shortest edge per ordered pair.
        let mut best: BTreeMap<(usize, usize), usize> = BTreeMap::new();
        for (i, e) in raw.edges.iter().enumerate() {
            if e.from == e.to {
                stats.self_loops_dropped += 1;
                continue;
            }
            match best.entry((e.from, e.to)) {
                std::collections::btree_map::Entry::Vacant(v) => {
                    v.insert(i);
                }
                std::collections::btree_map::Entry::Occupied(mut o) => {
                    stats.parallel_edges_dropped += 1;
                    if e.length_m < raw.edges[*o.get()].length_m {
                        o.insert(i);
                    }
                }
            }
        }
        let mut graph: DiGraph<(), ()> = DiGraph::with_capacity(raw.nodes.len(), best.len());
        for _ in &raw.nodes {
            graph.add_node(());
        }
        for &(from, to) in best.keys() {
            graph.add_edge((from as u32).into(), (to as u32).into(), ());
        }
        let component = tarjan_scc(&graph)
            .into_iter()
            .filter(|c| c.len() > 1)
            .map(|mut c| {
                c.sort();
                c
            })
            .max_by(|a, b| a.len().cmp(&b.len()).then(b[0].cmp(&a[0])))
            .ok_or(NetworkError::NoComponent)?;
        let mut dense = vec![u32::MAX; raw.nodes.len()];
        for (new, old) in component.iter().enumerate() {
            dense[old.index()] = new as u32;
        }
        stats.nodes_outside_component = raw.nodes.len() - component.len();

        let positions: Vec<LonLat> = component.iter().map(|v| raw.nodes[v.index()].pos).collect();
        let projection = LocalProjection::centred_on(positions.iter().copied());
        let nodes: Vec<Node> = component
            .iter()
            .map(|v| {
                let n = &raw.nodes[v.index()];
                Node {
                    osm_id: n.osm_id,
                    pos: n.pos,
                    xy: projection.project(n.pos),
                }
            })
            .collect();
        let mut edges: Vec<Edge> = best
            .values()
            .filter_map(|&i| {
                let e = &raw.edges[i];
                let (from, to) = (dense[e.from], dense[e.to]);
                (from != u32::MAX && to != u32::MAX).then(|| Edge {
                    from,
                    to,
                    length_m: e.length_m,
                    time_s: e.travel_time_s.map_or(0.0, |t| t.max(MIN_EDGE_TIME_S)),
                    highway: e.highway.clone(),
                })
            })
            .collect();
        edges.sort_by_key(|e| (e.from, e.to));
        let mut out_start = vec![0u32; nodes.len() + 1];
        for e in &edges {
            out_start[e.from as usize + 1] += 1;
        }
        for v in 0..nodes.len() {
            out_start[v + 1] += out_start[v];
        }
        let by_osm = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.osm_id, i as u32))
            .collect();
        let mut network = Self {
            nodes,
            edges,
            out_start,
            by_osm,
            projection,
            speeds: speeds.clone(),
            fixed_times,
        };
        network.apply_speeds();
        Ok((network, stats))
    }

    fn apply_speeds(&mut self) {
        if self.fixed_times {
            return;
        }
        for e in &mut self.edges {
            let mps = self.speeds.kmh(&e.highway) / 3.6;
            e.time_s = (e.length_m / mps).max(MIN_EDGE_TIME_S);
        }
    }

    /// Replaces the speed model and recomputes every travel time; refused
    /// ([`NetworkError::FixedTravelTimes`]) when the times are the graph's own.
    pub fn set_speeds(&mut self, speeds: &SpeedModel) -> Result<(), NetworkError> {
        check_speeds(speeds)?;
        if self.fixed_times {
            return Err(NetworkError::FixedTravelTimes);
        }
        self.speeds = speeds.clone();
        self.apply_speeds();
        Ok(())
    }

    /// The speed model in force (the one given, unused when the travel
    /// times are fixed).
    pub fn speeds(&self) -> &SpeedModel {
        &self.speeds
    }

    /// Whether the travel times are the graph's own (`travel_time` of a
    /// GraphML file) rather than from the speed model: then no speed model
    /// or calibration changes them.
    pub fn fixed_travel_times(&self) -> bool {
        self.fixed_times
    }

    /// The speed an edge is driven at, km/h: the speed model's for its
    /// classes, or, with fixed travel times, its length over its time.
    pub fn edge_kmh(&self, edge: &Edge) -> f64 {
        if self.fixed_times {
            edge.length_m / edge.time_s * 3.6
        } else {
            self.speeds.kmh(&edge.highway)
        }
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Number of directed edges.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// All nodes, by dense index.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// One node.
    pub fn node(&self, index: u32) -> &Node {
        &self.nodes[index as usize]
    }

    /// All edges, sorted by `(from, to)`.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Out-edges of `node`.
    pub fn out_edges(&self, node: u32) -> &[Edge] {
        let v = node as usize;
        &self.edges[self.out_start[v] as usize..self.out_start[v + 1] as usize]
    }

    /// The edge `from → to`, if there is one.
    pub fn edge(&self, from: u32, to: u32) -> Option<&Edge> {
        let out = self.out_edges(from);
        out.binary_search_by_key(&to, |e| e.to)
            .ok()
            .map(|i| &out[i])
    }

    /// Dense index of an OSM node id.
    pub fn index_of(&self, osm_id: u64) -> Option<u32> {
        self.by_osm.get(&osm_id).copied()
    }

    /// The planar projection used for [`Node::xy`].
    pub fn projection(&self) -> &LocalProjection {
        &self.projection
    }

    /// Total length of all directed edges, km.
    pub fn total_length_km(&self) -> f64 {
        self.edges.iter().map(|e| e.length_m).sum::<f64>() / 1000.0
    }

    /// The node nearest to a planar point, with its distance in metres.
    pub fn nearest_node(&self, xy: [f64; 2]) -> (u32, f64) {
        let mut best = (0u32, f64::INFINITY);
        for (i, n) in self.nodes.iter().enumerate() {
            let d2 = crate::geo::dist2(n.xy, xy);
            if d2 < best.1 {
                best = (i as u32, d2);
            }
        }
        (best.0, best.1.sqrt())
    }
}

fn check_speeds(speeds: &SpeedModel) -> Result<(), NetworkError> {
    let bad = |class: &str, kmh: f64| NetworkError::BadSpeed {
        class: class.to_owned(),
        kmh,
    };
    if !(speeds.default_kmh.is_finite() && speeds.default_kmh > 0.0) {
        return Err(bad("default", speeds.default_kmh));
    }
    for (class, &kmh) in &speeds.by_highway {
        if !(kmh.is_finite() && kmh > 0.0) {
            return Err(bad(class, kmh));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graphml::{RawEdge, RawNode};

    fn raw(n: usize, edges: &[(usize, usize, f64)]) -> RawGraph {
        RawGraph {
            nodes: (0..n)
                .map(|i| RawNode {
                    osm_id: 100 + i as u64,
                    pos: LonLat {
                        lon: 114.0 + i as f64 * 0.001,
                        lat: 22.5,
                    },
                })
                .collect(),
            edges: edges
                .iter()
                .map(|&(from, to, length_m)| RawEdge {
                    from,
                    to,
                    length_m,
                    highway: vec!["residential".into()],
                    travel_time_s: None,
                })
                .collect(),
        }
    }

    #[test]
    fn keeps_largest_component_and_shortest_parallel_edge() -> Result<(), NetworkError> {
        // 0 <-> 1 <-> 2 is strongly connected; 3 only has an edge in; 4 <-> 5 is smaller.
        let g = raw(
            6,
            &[
                (0, 1, 100.0),
                (1, 0, 100.0),
                (1, 2, 50.0),
                (1, 2, 40.0),
                (2, 1, 60.0),
                (2, 3, 10.0),
                (4, 5, 10.0),
                (5, 4, 10.0),
                (2, 2, 5.0),
            ],
        );
        let (net, stats) = Network::from_raw(&g, &SpeedModel::uniform(36.0))?;
        assert_eq!(net.node_count(), 3);
        assert_eq!(stats.nodes_outside_component, 3);
        assert_eq!(stats.parallel_edges_dropped, 1);
        assert_eq!(stats.self_loops_dropped, 1);
        assert_eq!(net.edge_count(), 4);
        let e = net.edge(1, 2).ok_or(NetworkError::NoComponent)?;
        assert_eq!(e.length_m, 40.0);
        assert!((e.time_s - 4.0).abs() < 1e-9); // 40 m at 10 m/s
        assert_eq!(net.index_of(102), Some(2));
        assert_eq!(net.index_of(103), None);
        Ok(())
    }

    #[test]
    fn speeds_per_highway_class() -> Result<(), NetworkError> {
        let mut g = raw(2, &[(0, 1, 100.0), (1, 0, 100.0)]);
        g.edges[0].highway = vec!["unknown".into(), "primary".into()];
        let mut speeds = SpeedModel::uniform(36.0);
        speeds.by_highway.insert("primary".into(), 72.0);
        let (net, _) = Network::from_raw(&g, &speeds)?;
        assert!((net.out_edges(0)[0].time_s - 5.0).abs() < 1e-9);
        assert!((net.out_edges(1)[0].time_s - 10.0).abs() < 1e-9);
        assert!(Network::from_raw(&g, &SpeedModel::uniform(0.0)).is_err());
        Ok(())
    }

    #[test]
    fn travel_times_of_the_graph_are_kept_and_not_rescaled() -> Result<(), NetworkError> {
        let mut g = raw(2, &[(0, 1, 100.0), (1, 0, 100.0)]);
        g.edges[0].travel_time_s = Some(7.25);
        g.edges[1].travel_time_s = Some(0.0);
        let (mut net, _) = Network::from_raw(&g, &SpeedModel::uniform(36.0))?;
        assert!(net.fixed_travel_times());
        assert_eq!(net.out_edges(0)[0].time_s, 7.25);
        assert_eq!(net.out_edges(1)[0].time_s, MIN_EDGE_TIME_S);
        let e = net.out_edges(0)[0].clone();
        assert!((net.edge_kmh(&e) - 100.0 / 7.25 * 3.6).abs() < 1e-9);
        assert_eq!(
            net.set_speeds(&SpeedModel::uniform(72.0)),
            Err(NetworkError::FixedTravelTimes)
        );
        assert_eq!(net.out_edges(0)[0].time_s, 7.25);
        // Some edges with a time, some without: refused, naming the edge.
        g.edges[1].travel_time_s = None;
        assert_eq!(
            Network::from_raw(&g, &SpeedModel::uniform(36.0)).err(),
            Some(NetworkError::PartialTravelTimes { from: 101, to: 100 })
        );
        Ok(())
    }

    #[test]
    fn graph_without_cycle_is_refused() {
        let g = raw(3, &[(0, 1, 1.0), (1, 2, 1.0)]);
        assert!(matches!(
            Network::from_raw(&g, &SpeedModel::uniform(20.0)),
            Err(NetworkError::NoComponent)
        ));
    }
}
