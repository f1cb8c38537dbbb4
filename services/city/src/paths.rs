//! All-pairs shortest paths by travel time: one Dijkstra per source, spread
//! over the available cores. Stores, for every ordered pair, the travel time
//! (s), the length of that fastest path (m) and the next hop, as dense `n × n`
//! arrays (≈1.8k nodes → 13 MB per f32 array).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::network::Network;

/// "No next hop": the pair is a node with itself (the network is strongly
/// connected, so every other pair has one).
pub const NO_HOP: u32 = u32::MAX;

/// Shortest travel times, their lengths and next hops between every ordered pair.
#[derive(Debug, Clone)]
pub struct AllPairs {
    n: usize,
    time_s: Vec<f32>,
    length_m: Vec<f32>,
    next: Vec<u32>,
}

/// One source's shortest-path tree.
struct Tree {
    time_s: Vec<f64>,
    length_m: Vec<f64>,
    first_hop: Vec<u32>,
}

/// Dijkstra from `source` by travel time; ties are broken by node index, so the
/// result is deterministic. Returns times, lengths along the chosen paths and
/// the first hop from `source` towards every node.
fn dijkstra(network: &Network, source: u32) -> Tree {
    let n = network.node_count();
    let mut tree = Tree {
        time_s: vec![f64::INFINITY; n],
        length_m: vec![f64::INFINITY; n],
        first_hop: vec![NO_HOP; n],
    };
    let mut done = vec![false; n];
    let mut heap = BinaryHeap::new();
    tree.time_s[source as usize] = 0.0;
    tree.length_m[source as usize] = 0.0;
    // Non-negative f64 order like their bit patterns.
    heap.push(Reverse((0f64.to_bits(), source)));
    while let Some(Reverse((bits, v))) = heap.pop() {
        let vi = v as usize;
        if done[vi] {
            continue;
        }
        done[vi] = true;
        let t = f64::from_bits(bits);
        for e in network.out_edges(v) {
            let wi = e.to as usize;
            let candidate = t + e.time_s;
            if !done[wi] && candidate < tree.time_s[wi] {
                tree.time_s[wi] = candidate;
                tree.length_m[wi] = tree.length_m[vi] + e.length_m;
                tree.first_hop[wi] = if v == source {
                    e.to
                } else {
                    tree.first_hop[vi]
                };
                heap.push(Reverse((candidate.to_bits(), e.to)));
            }
        }
    }
    tree
}

impl AllPairs {
    /// Computes every pair, on all available cores.
    pub fn compute(network: &Network) -> Self {
        let n = network.node_count();
        let mut result = Self {
            n,
            time_s: vec![0.0; n * n],
            length_m: vec![0.0; n * n],
            next: vec![NO_HOP; n * n],
        };
        if n == 0 {
            return result;
        }
        let threads = std::thread::available_parallelism()
            .map(|t| t.get())
            .unwrap_or(1)
            .min(n);
        let rows_per_thread = n.div_ceil(threads);
        std::thread::scope(|scope| {
            let chunks = result
                .time_s
                .chunks_mut(rows_per_thread * n)
                .zip(result.length_m.chunks_mut(rows_per_thread * n))
                .zip(result.next.chunks_mut(rows_per_thread * n))
                .enumerate();
            for (chunk, ((times, lengths), next)) in chunks {
                scope.spawn(move || {
                    let first = chunk * rows_per_thread;
                    for (row, ((times, lengths), next)) in times
                        .chunks_mut(n)
                        .zip(lengths.chunks_mut(n))
                        .zip(next.chunks_mut(n))
                        .enumerate()
                    {
                        let tree = dijkstra(network, (first + row) as u32);
                        for j in 0..n {
                            times[j] = tree.time_s[j] as f32;
                            lengths[j] = tree.length_m[j] as f32;
                            next[j] = tree.first_hop[j];
                        }
                    }
                });
            }
        });
        result
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.n
    }

    /// Travel time from `from` to `to`, seconds.
    #[inline]
    pub fn time_s(&self, from: u32, to: u32) -> f32 {
        self.time_s[from as usize * self.n + to as usize]
    }

    /// Length of the fastest path from `from` to `to`, metres.
    #[inline]
    pub fn length_m(&self, from: u32, to: u32) -> f32 {
        self.length_m[from as usize * self.n + to as usize]
    }

    /// The node after `from` on the fastest path to `to` ([`NO_HOP`] if equal).
    #[inline]
    pub fn next_hop(&self, from: u32, to: u32) -> u32 {
        self.next[from as usize * self.n + to as usize]
    }

    /// Travel times from `from` to every node, seconds.
    pub fn times_from(&self, from: u32) -> &[f32] {
        let start = from as usize * self.n;
        &self.time_s[start..start + self.n]
    }

    /// Multiplies every travel time by `factor` (a uniform change of speed
    /// leaves every fastest path, length and next hop unchanged).
    pub fn scale_times(&mut self, factor: f64) {
        for t in &mut self.time_s {
            *t = (*t as f64 * factor) as f32;
        }
    }

    /// The nodes of the fastest path from `from` to `to`, both included.
    pub fn path(&self, from: u32, to: u32) -> Path<'_> {
        Path {
            paths: self,
            current: Some(from),
            to,
        }
    }
}

/// Iterator over the nodes of a fastest path (see [`AllPairs::path`]).
#[derive(Debug, Clone)]
pub struct Path<'a> {
    paths: &'a AllPairs,
    current: Option<u32>,
    to: u32,
}

impl Iterator for Path<'_> {
    type Item = u32;

    fn next(&mut self) -> Option<u32> {
        let here = self.current?;
        self.current = if here == self.to {
            None
        } else {
            match self.paths.next_hop(here, self.to) {
                NO_HOP => None,
                hop => Some(hop),
            }
        };
        Some(here)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::LonLat;
    use crate::graphml::{RawEdge, RawGraph, RawNode};
    use crate::network::SpeedModel;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random strongly connected graph: a directed ring plus random chords.
    fn random_network(seed: u64, n: usize, chords: usize) -> Network {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nodes = (0..n)
            .map(|i| RawNode {
                osm_id: i as u64 + 1,
                pos: LonLat {
                    lon: 114.0 + rng.random::<f64>() * 0.05,
                    lat: 22.5 + rng.random::<f64>() * 0.05,
                },
            })
            .collect();
        let mut edges: Vec<RawEdge> = (0..n)
            .map(|i| RawEdge {
                from: i,
                to: (i + 1) % n,
                length_m: rng.random_range(10.0..500.0),
                highway: vec![],
                travel_time_s: None,
            })
            .collect();
        for _ in 0..chords {
            edges.push(RawEdge {
                from: rng.random_range(0..n),
                to: rng.random_range(0..n),
                length_m: rng.random_range(10.0..500.0),
                highway: vec![],
                travel_time_s: None,
            });
        }
        let raw = RawGraph { nodes, edges };
        match Network::from_raw(&raw, &SpeedModel::uniform(18.0)) {
            Ok((net, _)) => net,
            Err(e) => panic!("random graph: {e}"),
        }
    }

    /// Floyd–Warshall reference on travel times.
    fn floyd_warshall(net: &Network) -> Vec<f64> {
        let n = net.node_count();
        let mut d = vec![f64::INFINITY; n * n];
        for i in 0..n {
            d[i * n + i] = 0.0;
        }
        for e in net.edges() {
            let k = e.from as usize * n + e.to as usize;
            d[k] = d[k].min(e.time_s);
        }
        for k in 0..n {
            for i in 0..n {
                for j in 0..n {
                    let via = d[i * n + k] + d[k * n + j];
                    if via < d[i * n + j] {
                        d[i * n + j] = via;
                    }
                }
            }
        }
        d
    }

    #[test]
    fn matches_floyd_warshall_on_random_graphs() {
        for seed in 0..20 {
            let net = random_network(seed, 40, 80);
            let n = net.node_count();
            let reference = floyd_warshall(&net);
            let paths = AllPairs::compute(&net);
            for i in 0..n as u32 {
                for j in 0..n as u32 {
                    let expected = reference[i as usize * n + j as usize];
                    let got = paths.time_s(i, j) as f64;
                    assert!(
                        (got - expected).abs() <= 1e-4 * expected.max(1.0),
                        "seed {seed}: {i}->{j}: {got} vs {expected}"
                    );
                }
            }
        }
    }

    #[test]
    fn paths_follow_edges_and_add_up() {
        let net = random_network(99, 60, 150);
        let paths = AllPairs::compute(&net);
        let n = net.node_count() as u32;
        for i in 0..n {
            for j in 0..n {
                let nodes: Vec<u32> = paths.path(i, j).collect();
                assert_eq!(nodes.first(), Some(&i));
                assert_eq!(nodes.last(), Some(&j));
                let (mut time, mut length) = (0.0f64, 0.0f64);
                for hop in nodes.windows(2) {
                    let edge = net.edge(hop[0], hop[1]);
                    assert!(edge.is_some(), "{i}->{j}: no edge {hop:?}");
                    if let Some(e) = edge {
                        time += e.time_s;
                        length += e.length_m;
                    }
                }
                assert!((time - paths.time_s(i, j) as f64).abs() < 1e-2);
                assert!((length - paths.length_m(i, j) as f64).abs() < 1e-1);
            }
        }
        assert_eq!(paths.path(3, 3).collect::<Vec<_>>(), vec![3]);
    }

    #[test]
    fn scaling_times_scales_every_pair() {
        let net = random_network(5, 20, 30);
        let mut paths = AllPairs::compute(&net);
        let before = paths.time_s(0, 7);
        paths.scale_times(0.5);
        assert!((paths.time_s(0, 7) - before * 0.5).abs() < 1e-3);
    }
}
