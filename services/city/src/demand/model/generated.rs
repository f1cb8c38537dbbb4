//! The generated model, for any network: a region pair from a calibrated
//! `R × R` matrix, then the origin and the destination inside their regions
//! by node weights.

use rand::Rng;

use super::{PairDistribution, Regions, cumulative, draw};
use crate::demand::{DemandError, IpfResult};
use crate::regions::Partition;

/// Generated: region pair from a calibrated R × R matrix, then origin and
/// destination nodes inside the regions by their own weights.
#[derive(Debug, Clone)]
pub(super) struct Generated {
    /// Calibrated weight of every region pair `(I, J)`, at `I · R + J`.
    region_pairs: Vec<f64>,
    region_cumulative: Vec<f64>,
    origin_weight: Vec<f64>,
    destination_weight: Vec<f64>,
    /// Per region: members and cumulative origin / destination weights.
    members: Vec<Vec<u32>>,
    origin_cumulative: Vec<Vec<f64>>,
    destination_cumulative: Vec<Vec<f64>>,
}

impl Generated {
    /// The model of the node weights, with the region-pair matrix calibrated
    /// by IPF from the seed `m^O_I · m^D_J`, and the calibration; the shares
    /// must have one entry per region (checked by the caller). Every region
    /// needs two nodes, or no trip could start and end in it.
    pub(super) fn calibrated(
        partition: &Partition,
        origin_weight: Vec<f64>,
        destination_weight: Vec<f64>,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<(Self, IpfResult), DemandError> {
        let r = partition.count();
        let members = partition.members();
        let mass = |w: &[f64]| -> Vec<f64> {
            members
                .iter()
                .map(|m| m.iter().map(|&v| w[v as usize]).sum())
                .collect()
        };
        let (m_o, m_d) = (mass(&origin_weight), mass(&destination_weight));
        let seed: Vec<Vec<f64>> = (0..r)
            .map(|i| (0..r).map(|j| m_o[i] * m_d[j]).collect())
            .collect();
        let calibration = super::calibrate(&seed, phi_o, phi_d)?;
        for (i, m) in members.iter().enumerate() {
            if m.len() < 2 {
                return Err(DemandError::Calibration(format!(
                    "region {i} has fewer than two nodes"
                )));
            }
        }
        let region_pairs: Vec<f64> = (0..r * r)
            .map(|k| {
                let (i, j) = (k / r, k % r);
                calibration.row_factors[i] * seed[i][j] * calibration.col_factors[j]
            })
            .collect();
        let per_region = |w: &[f64]| -> Vec<Vec<f64>> {
            members
                .iter()
                .map(|m| cumulative(m.iter().map(|&v| w[v as usize])))
                .collect()
        };
        let model = Self {
            region_cumulative: cumulative(region_pairs.iter().copied()),
            region_pairs,
            origin_cumulative: per_region(&origin_weight),
            destination_cumulative: per_region(&destination_weight),
            origin_weight,
            destination_weight,
            members,
        };
        Ok((model, calibration))
    }
}

impl PairDistribution for Generated {
    fn sample_pair(&self, regions: &Regions, rng: &mut impl Rng) -> (u32, u32) {
        let k = draw(&self.region_cumulative, rng);
        let (i, j) = (k / regions.count, k % regions.count);
        let origin = self.members[i][draw(&self.origin_cumulative[i], rng)];
        loop {
            let destination = self.members[j][draw(&self.destination_cumulative[j], rng)];
            if destination != origin {
                return (origin, destination);
            }
        }
    }

    fn regional_matrix(&self, regions: &Regions) -> Vec<Vec<f64>> {
        let r = regions.count;
        let mut m = vec![vec![0.0; r]; r];
        let total: f64 = self.region_pairs.iter().sum();
        for (k, w) in self.region_pairs.iter().enumerate() {
            m[k / r][k % r] = w / total;
        }
        m
    }

    fn origin_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let m = self.regional_matrix(regions);
        for (i, nodes) in self.members.iter().enumerate() {
            let share: f64 = m[i].iter().sum();
            let mass: f64 = nodes.iter().map(|&v| self.origin_weight[v as usize]).sum();
            for &v in nodes {
                p[v as usize] = share * self.origin_weight[v as usize] / mass;
            }
        }
        p
    }

    fn destination_probability(&self, regions: &Regions) -> Vec<f64> {
        let mut p = vec![0.0; regions.region_of.len()];
        let m = self.regional_matrix(regions);
        for (j, nodes) in self.members.iter().enumerate() {
            let share: f64 = m.iter().map(|row| row[j]).sum();
            let mass: f64 = nodes
                .iter()
                .map(|&v| self.destination_weight[v as usize])
                .sum();
            for &v in nodes {
                p[v as usize] = share * self.destination_weight[v as usize] / mass;
            }
        }
        p
    }

    fn expected(&self, regions: &Regions, value: impl Fn(u32, u32) -> f64) -> f64 {
        let (origin_weight, destination_weight) = (&self.origin_weight, &self.destination_weight);
        let members = &self.members;
        let r = regions.count;
        let total: f64 = self.region_pairs.iter().sum();
        let mut expected = 0.0;
        for (k, &w) in self.region_pairs.iter().enumerate() {
            let (i, j) = (k / r, k % r);
            let o_mass: f64 = members[i].iter().map(|&v| origin_weight[v as usize]).sum();
            let d_mass: f64 = members[j]
                .iter()
                .map(|&v| destination_weight[v as usize])
                .sum();
            let mut block = 0.0;
            for &o in &members[i] {
                let po = origin_weight[o as usize] / o_mass;
                if po == 0.0 {
                    continue;
                }
                // The destination is redrawn while it equals the origin.
                let excluded = if i == j {
                    destination_weight[o as usize]
                } else {
                    0.0
                };
                let mut inner = 0.0;
                for &d in &members[j] {
                    if d != o {
                        inner += destination_weight[d as usize] * value(o, d);
                    }
                }
                block += po * inner / (d_mass - excluded);
            }
            expected += w / total * block;
        }
        expected
    }
}
