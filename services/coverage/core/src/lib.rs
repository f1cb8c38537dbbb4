//! Coverage control on a road graph (paper section IV), for one region.
//!
//! Given the idle vehicles of a region (each at the node it stands at or is
//! heading to), the **r-limited graph Voronoi partition** gives every node of
//! the region to the vehicle that reaches it first by travel time, if that
//! vehicle reaches it within `r` seconds (one multi-source Dijkstra from the
//! vehicles, over the whole road graph, bounded by `r`; ties go to the
//! vehicle listed first). Each vehicle's **target** is the node `c` of its
//! cell minimizing `Σ_q φ(q)·d(c, q)`, the demand-weighted travel time from
//! `c` to the cell's nodes (the vehicle will drive from `c` to the passenger):
//! the weighted 1-median of the cell. Ties go to the vehicle's own node if it
//! is a minimizer, else to the lowest node index.
//!
//! The paper runs this on every vehicle, each computing its own cell from its
//! neighbours' positions. A vehicle's cell depends only on the positions of
//! the vehicles that can reach the cell's nodes within `r`, and those are all
//! idle vehicles of the same region, which the region node holds; so one
//! region node computing every vehicle's cell and centroid gives exactly the
//! targets each vehicle would compute alone.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use amod_city::{AllPairs, Network};

/// "No owner": a node no vehicle reaches within r.
pub const UNOWNED: u32 = u32::MAX;

/// One generator of the partition: a vehicle at a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Generator {
    /// Caller's id of the vehicle (returned with its target).
    pub vehicle: u32,
    /// Dense index of the node the vehicle is at or heading to.
    pub node: u32,
}

/// The r-limited partition of a region.
#[derive(Debug, Clone, PartialEq)]
pub struct Cells {
    /// For every node of the region (in the order given), the index into the
    /// generators of its owner, or [`UNOWNED`].
    pub owner: Vec<u32>,
    /// Travel time from the owner to the node, seconds (∞ when unowned).
    pub time_s: Vec<f64>,
}

/// Reusable buffers for [`Coverage::partition`] (sized to the whole network).
#[derive(Debug, Clone)]
pub struct Coverage {
    best: Vec<(f64, u32)>,
    done: Vec<bool>,
    touched: Vec<u32>,
    heap: BinaryHeap<Reverse<(u64, u32, u32)>>,
}

impl Coverage {
    /// Buffers for a network of `nodes` nodes.
    pub fn new(nodes: usize) -> Self {
        Self {
            best: vec![(f64::INFINITY, UNOWNED); nodes],
            done: vec![false; nodes],
            touched: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    /// The r-limited Voronoi partition of `region_nodes` among `generators`:
    /// a multi-source Dijkstra over the whole road graph, bounded by `r_s`.
    /// The label of a node is (travel time, generator index), compared
    /// lexicographically, so ties go to the generator listed first.
    pub fn partition(
        &mut self,
        network: &Network,
        generators: &[Generator],
        region_nodes: &[u32],
        r_s: f64,
    ) -> Cells {
        for &v in &self.touched {
            self.best[v as usize] = (f64::INFINITY, UNOWNED);
            self.done[v as usize] = false;
        }
        self.touched.clear();
        self.heap.clear();
        for (g, generator) in generators.iter().enumerate() {
            let label = (0.0, g as u32);
            let slot = &mut self.best[generator.node as usize];
            if label < *slot {
                if slot.1 == UNOWNED {
                    self.touched.push(generator.node);
                }
                *slot = label;
                self.heap
                    .push(Reverse((0f64.to_bits(), g as u32, generator.node)));
            }
        }
        while let Some(Reverse((bits, g, v))) = self.heap.pop() {
            let vi = v as usize;
            if self.done[vi] || self.best[vi] != (f64::from_bits(bits), g) {
                continue;
            }
            self.done[vi] = true;
            let t = f64::from_bits(bits);
            for e in network.out_edges(v) {
                let candidate = (t + e.time_s, g);
                if candidate.0 > r_s {
                    continue;
                }
                let slot = &mut self.best[e.to as usize];
                if !self.done[e.to as usize] && candidate < *slot {
                    if slot.1 == UNOWNED {
                        self.touched.push(e.to);
                    }
                    *slot = candidate;
                    self.heap.push(Reverse((candidate.0.to_bits(), g, e.to)));
                }
            }
        }
        let (owner, time_s) = region_nodes
            .iter()
            .map(|&q| {
                let (t, g) = self.best[q as usize];
                (g, t)
            })
            .unzip();
        Cells { owner, time_s }
    }
}

/// The node of `cell` minimizing `Σ_{q ∈ cell} φ(q)·d(c, q)` with `d` the
/// travel time from `c` to `q`; ties: `prefer` if it is a minimizer, else
/// the lowest node index. `None` for an empty cell.
pub fn weighted_median(
    paths: &AllPairs,
    density: &[f64],
    cell: &[u32],
    prefer: u32,
) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for &c in cell {
        let times = paths.times_from(c);
        let cost: f64 = cell
            .iter()
            .map(|&q| density[q as usize] * times[q as usize] as f64)
            .sum();
        let better = match best {
            None => true,
            Some((b, node)) => {
                cost < b || (cost == b && (c == prefer || (node != prefer && c < node)))
            }
        };
        if better {
            best = Some((cost, c));
        }
    }
    best.map(|(_, c)| c)
}

/// A vehicle's coverage target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// The generator's vehicle id.
    pub vehicle: u32,
    /// Target node (dense index); the vehicle's own node means "stay".
    pub node: u32,
}

/// The targets of every generator: the weighted 1-median of its cell (its
/// own node when the cell is empty, as for a second vehicle at one node).
pub fn targets(
    coverage: &mut Coverage,
    network: &Network,
    paths: &AllPairs,
    density: &[f64],
    generators: &[Generator],
    region_nodes: &[u32],
    r_s: f64,
) -> Vec<Target> {
    let partition = coverage.partition(network, generators, region_nodes, r_s);
    let mut cells: Vec<Vec<u32>> = vec![Vec::new(); generators.len()];
    for (&q, &g) in region_nodes.iter().zip(&partition.owner) {
        if g != UNOWNED {
            cells[g as usize].push(q);
        }
    }
    generators
        .iter()
        .zip(&cells)
        .map(|(g, cell)| Target {
            vehicle: g.vehicle,
            node: weighted_median(paths, density, cell, g.node).unwrap_or(g.node),
        })
        .collect()
}
