//! The model of real node pairs: the pairs of an OD table, reweighted so
//! that the regional shares are the targets, drawn by their weights.

use rand::Rng;

use super::{PairDistribution, Regions, cumulative, draw};
use crate::demand::{DemandError, IpfResult, OdPair};
use crate::regions::Partition;

/// Real node pairs with calibrated weights.
#[derive(Debug, Clone)]
pub(super) struct RealPairs {
    pairs: Vec<OdPair>,
    /// Running sums of the calibrated trips of `pairs`.
    cumulative: Vec<f64>,
}

impl RealPairs {
    /// The pairs reweighted by the IPF factors of their origin and
    /// destination regions, and the calibration; the shares must have one
    /// entry per region (checked by the caller).
    pub(super) fn calibrated(
        pairs: &[OdPair],
        partition: &Partition,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<(Self, IpfResult), DemandError> {
        let r = partition.count();
        let region = |node: u32| partition.region_of[node as usize] as usize;
        let mut seed = vec![vec![0.0; r]; r];
        for p in pairs {
            seed[region(p.origin)][region(p.destination)] += p.trips;
        }
        let calibration = super::calibrate(&seed, phi_o, phi_d)?;
        let pairs: Vec<OdPair> = pairs
            .iter()
            .map(|p| OdPair {
                trips: p.trips
                    * calibration.row_factors[region(p.origin)]
                    * calibration.col_factors[region(p.destination)],
                ..*p
            })
            .collect();
        let cumulative = cumulative(pairs.iter().map(|p| p.trips));
        Ok((Self { pairs, cumulative }, calibration))
    }

    /// The total calibrated weight (1 when there is no pair, so that nothing
    /// is ever divided by 0).
    fn total(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(1.0)
    }
}

impl PairDistribution for RealPairs {
    fn sample_pair(&self, _regions: &Regions, rng: &mut impl Rng) -> (u32, u32) {
        let p = self.pairs[draw(&self.cumulative, rng)];
        (p.origin, p.destination)
    }

    fn regional_matrix(&self, regions: &Regions) -> Vec<Vec<f64>> {
        let r = regions.count;
        let mut m = vec![vec![0.0; r]; r];
        let total = self.total();
        for p in &self.pairs {
            m[regions.region_of[p.origin as usize] as usize]
                [regions.region_of[p.destination as usize] as usize] += p.trips / total;
        }
        m
    }

    fn origin_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let total = self.total();
        for pair in &self.pairs {
            p[pair.origin as usize] += pair.trips / total;
        }
        p
    }

    fn destination_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let total = self.total();
        for pair in &self.pairs {
            p[pair.destination as usize] += pair.trips / total;
        }
        p
    }

    fn expected(&self, _regions: &Regions, value: impl Fn(u32, u32) -> f64) -> f64 {
        let total = self.total();
        self.pairs
            .iter()
            .map(|p| p.trips / total * value(p.origin, p.destination))
            .sum()
    }
}
