//! The model of cell pairs ([`crate::demand::SpreadOd`]): the trips of each
//! cell pair spread over the node pairs of its two cells by the nodes'
//! street-length shares, reweighted so that the regional shares are the
//! targets, without expanding the node pairs.
//!
//! A node pair `(n, m)` of cell pair `c` weighs `t_c p(n) p(m)` (`p` the
//! node's share of its cell), `n ≠ m`. IPF scales it by `f_{R(n)} g_{R(m)}`
//! (the factors of its regions), which is linear, so the calibrated model
//! is exactly IPF's answer. A cell pair then weighs
//! `t_c (A_o B_d − [o = d] Σ_n p(n)² f_{R(n)} g_{R(n)})` with
//! `A = Σ p f`, `B = Σ p g`; a draw takes the cell pair by that weight, the
//! origin by `p f`, the destination by `p g`, and draws both again when
//! they coincide: exactly the distribution without same-node pairs.

use rand::Rng;

use super::{PairDistribution, Regions, cumulative, draw};
use crate::demand::{DemandError, IpfResult, SpreadOd};
use crate::regions::Partition;

/// Draws of a node pair before giving up on a distinct one by chance (then
/// the first distinct pair is taken; a cell pair of positive weight has one).
const MAX_DRAWS: usize = 1000;

/// Cell pairs with calibrated weights.
#[derive(Debug, Clone)]
pub(super) struct CellPairs {
    spread: SpreadOd,
    /// Per cell: running sums of `p f` (origin role) and `p g` (destination).
    origin_cumulative: Vec<Vec<f64>>,
    destination_cumulative: Vec<Vec<f64>>,
    /// Per node of every cell: `p f`, `p g`.
    origin_weight: Vec<Vec<f64>>,
    destination_weight: Vec<Vec<f64>>,
    /// Running sums of the calibrated cell-pair weights.
    cumulative: Vec<f64>,
}

impl CellPairs {
    /// The cell pairs calibrated to the shares, and the calibration; the
    /// shares must have one entry per region (checked by the caller).
    pub(super) fn calibrated(
        spread: &SpreadOd,
        partition: &Partition,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<(Self, IpfResult), DemandError> {
        let r = partition.count();
        let region = |v: u32| partition.region_of[v as usize] as usize;
        // Per cell: its mass by region, and its same-node mass by region.
        let by_region = |square: bool| -> Vec<Vec<f64>> {
            spread
                .cells
                .iter()
                .map(|c| {
                    let mut m = vec![0.0; r];
                    for (&v, &p) in c.nodes.iter().zip(&c.weights) {
                        m[region(v)] += if square { p * p } else { p };
                    }
                    m
                })
                .collect()
        };
        let (mass, same) = (by_region(false), by_region(true));
        let mut seed = vec![vec![0.0; r]; r];
        for pair in &spread.pairs {
            let (o, d) = (pair.origin as usize, pair.destination as usize);
            for i in 0..r {
                for j in 0..r {
                    seed[i][j] += pair.trips * mass[o][i] * mass[d][j];
                }
                if o == d {
                    seed[i][i] -= pair.trips * same[o][i];
                }
            }
        }
        let calibration = super::calibrate(&seed, phi_o, phi_d)?;
        let (f, g) = (&calibration.row_factors, &calibration.col_factors);
        let role = |factors: &[f64]| -> Vec<Vec<f64>> {
            spread
                .cells
                .iter()
                .map(|c| {
                    c.nodes
                        .iter()
                        .zip(&c.weights)
                        .map(|(&v, &p)| p * factors[region(v)])
                        .collect()
                })
                .collect()
        };
        let (origin_weight, destination_weight) = (role(f), role(g));
        let weights = spread.pairs.iter().map(|pair| {
            let (o, d) = (pair.origin as usize, pair.destination as usize);
            let a: f64 = origin_weight[o].iter().sum();
            let b: f64 = destination_weight[d].iter().sum();
            let coincide: f64 = if o == d {
                origin_weight[o]
                    .iter()
                    .zip(&destination_weight[o])
                    .map(|(x, y)| x * y)
                    .sum()
            } else {
                0.0
            };
            pair.trips * (a * b - coincide).max(0.0)
        });
        let cumulative = cumulative(weights);
        let sums = |w: &Vec<Vec<f64>>| {
            w.iter()
                .map(|c| super::cumulative(c.iter().copied()))
                .collect()
        };
        Ok((
            Self {
                origin_cumulative: sums(&origin_weight),
                destination_cumulative: sums(&destination_weight),
                origin_weight,
                destination_weight,
                cumulative,
                spread: spread.clone(),
            },
            calibration,
        ))
    }

    fn total(&self) -> f64 {
        self.cumulative
            .last()
            .copied()
            .unwrap_or(1.0)
            .max(f64::MIN_POSITIVE)
    }

    /// Calls `visit(origin, destination, weight)` for every node pair of
    /// positive weight (`n ≠ m`), the weights summing to the total.
    fn for_each_node_pair(&self, mut visit: impl FnMut(u32, u32, f64)) {
        for pair in &self.spread.pairs {
            let (o, d) = (pair.origin as usize, pair.destination as usize);
            let (oc, dc) = (&self.spread.cells[o], &self.spread.cells[d]);
            for (&n, &wn) in oc.nodes.iter().zip(&self.origin_weight[o]) {
                for (&m, &wm) in dc.nodes.iter().zip(&self.destination_weight[d]) {
                    if n != m {
                        visit(n, m, pair.trips * wn * wm);
                    }
                }
            }
        }
    }
}

impl PairDistribution for CellPairs {
    fn sample_pair(&self, _regions: &Regions, rng: &mut impl Rng) -> (u32, u32) {
        let k = draw(&self.cumulative, rng);
        let pair = self.spread.pairs[k];
        let (o, d) = (pair.origin as usize, pair.destination as usize);
        let (oc, dc) = (&self.spread.cells[o], &self.spread.cells[d]);
        for _ in 0..MAX_DRAWS {
            let n = oc.nodes[draw(&self.origin_cumulative[o], rng)];
            let m = dc.nodes[draw(&self.destination_cumulative[d], rng)];
            if n != m {
                return (n, m);
            }
        }
        // Practically never: the first distinct pair.
        let n = oc.nodes[0];
        let m = dc.nodes.iter().copied().find(|&m| m != n).unwrap_or(n);
        (n, m)
    }

    fn regional_matrix(&self, regions: &Regions) -> Vec<Vec<f64>> {
        let r = regions.count;
        let mut matrix = vec![vec![0.0; r]; r];
        let total = self.total();
        self.for_each_node_pair(|n, m, w| {
            matrix[regions.region_of[n as usize] as usize]
                [regions.region_of[m as usize] as usize] += w / total;
        });
        matrix
    }

    fn origin_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let total = self.total();
        self.for_each_node_pair(|n, _, w| p[n as usize] += w / total);
        p
    }

    fn destination_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let total = self.total();
        self.for_each_node_pair(|_, m, w| p[m as usize] += w / total);
        p
    }

    fn expected(&self, _regions: &Regions, value: impl Fn(u32, u32) -> f64) -> f64 {
        let total = self.total();
        let mut sum = 0.0;
        self.for_each_node_pair(|n, m, w| sum += w / total * value(n, m));
        sum
    }
}
