//! The demand model: origin–destination pairs drawn from a distribution
//! calibrated to regional shares. It comes in two kinds, each in its own
//! file behind [`PairDistribution`]: real node pairs reweighted by IPF
//! ([`pairs`]), and pairs generated from node weights on any network
//! ([`generated`]).

mod cells;
mod generated;
mod pairs;

use rand::Rng;

use super::{DemandError, IpfResult, OdPair, SpreadOd};
use crate::paths::AllPairs;
use crate::regions::Partition;
use cells::CellPairs;
use generated::Generated;
use pairs::RealPairs;

/// IPF tolerance on shares used by the models.
pub const CALIBRATION_TOLERANCE: f64 = 1e-10;
/// IPF iteration cap used by the models.
pub const CALIBRATION_MAX_ITERATIONS: usize = 10_000;

/// A demand model calibrated to regional shares: from it, origin–destination
/// pairs are drawn.
#[derive(Debug, Clone)]
pub struct DemandModel {
    kind: ModelKind,
    regions: Regions,
    /// Calibration residual and iterations.
    pub calibration: IpfResult,
}

/// The partition as the kinds of model need it.
#[derive(Debug, Clone)]
struct Regions {
    /// Region of every node.
    region_of: Vec<u32>,
    /// Number of regions R.
    count: usize,
}

#[derive(Debug, Clone)]
enum ModelKind {
    /// Real node pairs with calibrated weights.
    Pairs(RealPairs),
    /// Generated: region pair from a calibrated R × R matrix, then origin and
    /// destination nodes inside the regions by their own weights.
    Generated(Generated),
    /// Real cell pairs, their ends spread over the streets of their cells.
    Cells(CellPairs),
}

/// What every kind of model answers, each in its own way; [`DemandModel`]
/// keeps the partition and the calibration around it. The methods are
/// generic (a random source, a value of a pair), so the kinds sit in an enum
/// rather than behind a trait object.
trait PairDistribution {
    /// Draws one origin–destination pair of distinct nodes.
    fn sample_pair(&self, regions: &Regions, rng: &mut impl Rng) -> (u32, u32);
    /// The regional origin–destination matrix (sums to 1), `R × R`.
    fn regional_matrix(&self, regions: &Regions) -> Vec<Vec<f64>>;
    /// Probability of each node being a request's origin.
    fn origin_probability(&self, regions: &Regions) -> Vec<f64>;
    /// Probability of each node being a request's destination.
    fn destination_probability(&self, regions: &Regions) -> Vec<f64>;
    /// Exact expectation of `value(origin, destination)` over the pairs drawn.
    fn expected(&self, regions: &Regions, value: impl Fn(u32, u32) -> f64) -> f64;
}

/// Running sums of `weights`, for drawing by [`draw`].
fn cumulative(weights: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut acc = 0.0;
    weights
        .into_iter()
        .map(|w| {
            acc += w;
            acc
        })
        .collect()
}

/// Draws an index with probability proportional to its weight, from the
/// running sums of the weights (one uniform number per draw).
fn draw(cumulative: &[f64], rng: &mut impl Rng) -> usize {
    let total = cumulative.last().copied().unwrap_or(0.0);
    let target = rng.random::<f64>() * total;
    cumulative
        .partition_point(|&c| c <= target)
        .min(cumulative.len().saturating_sub(1))
}

/// IPF of a regional seed matrix to the shares, at the models' tolerance.
fn calibrate(seed: &[Vec<f64>], phi_o: &[f64], phi_d: &[f64]) -> Result<IpfResult, DemandError> {
    super::ipf(
        seed,
        phi_o,
        phi_d,
        CALIBRATION_TOLERANCE,
        CALIBRATION_MAX_ITERATIONS,
    )
}

fn check_shares(regions: usize, phi_o: &[f64], phi_d: &[f64]) -> Result<(), DemandError> {
    if phi_o.len() != regions || phi_d.len() != regions {
        return Err(DemandError::Calibration(format!(
            "{regions} regions but {} origin and {} destination shares",
            phi_o.len(),
            phi_d.len()
        )));
    }
    Ok(())
}

impl DemandModel {
    /// Real OD pairs, reweighted by IPF so that the regional origin and
    /// destination shares equal `phi_o` and `phi_d`; the pattern inside each
    /// region pair is kept as in the data.
    pub fn from_pairs(
        pairs: &[OdPair],
        partition: &Partition,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<Self, DemandError> {
        check_shares(partition.count(), phi_o, phi_d)?;
        let (kind, calibration) = RealPairs::calibrated(pairs, partition, phi_o, phi_d)?;
        Ok(Self::new(ModelKind::Pairs(kind), partition, calibration))
    }

    /// Real OD cell pairs ([`SpreadOd`]), each end spread over the nodes of
    /// its cell by street length, reweighted by IPF so that the regional
    /// shares equal `phi_o` and `phi_d` (`model/cells.rs`).
    pub fn from_cells(
        spread: &SpreadOd,
        partition: &Partition,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<Self, DemandError> {
        check_shares(partition.count(), phi_o, phi_d)?;
        let (kind, calibration) = CellPairs::calibrated(spread, partition, phi_o, phi_d)?;
        Ok(Self::new(ModelKind::Cells(kind), partition, calibration))
    }

    /// A generated model for any network: the region pair is drawn from the
    /// `R × R` matrix IPF makes of the seed `m^O_I · m^D_J` (the total origin /
    /// destination weight of each region), then the origin within its region
    /// by `origin_weight` and the destination within its region by
    /// `destination_weight`, never equal to the origin. Uniform weights give
    /// uniform density; weights from an OD table keep its density.
    pub fn generated(
        partition: &Partition,
        origin_weight: Vec<f64>,
        destination_weight: Vec<f64>,
        phi_o: &[f64],
        phi_d: &[f64],
    ) -> Result<Self, DemandError> {
        check_shares(partition.count(), phi_o, phi_d)?;
        let (kind, calibration) =
            Generated::calibrated(partition, origin_weight, destination_weight, phi_o, phi_d)?;
        Ok(Self::new(
            ModelKind::Generated(kind),
            partition,
            calibration,
        ))
    }

    fn new(kind: ModelKind, partition: &Partition, calibration: IpfResult) -> Self {
        Self {
            kind,
            regions: Regions {
                region_of: partition.region_of.clone(),
                count: partition.count(),
            },
            calibration,
        }
    }

    /// Number of regions.
    pub fn regions(&self) -> usize {
        self.regions.count
    }

    /// Draws one origin–destination pair of distinct nodes.
    pub fn sample_pair(&self, rng: &mut impl Rng) -> (u32, u32) {
        match &self.kind {
            ModelKind::Pairs(kind) => kind.sample_pair(&self.regions, rng),
            ModelKind::Generated(kind) => kind.sample_pair(&self.regions, rng),
            ModelKind::Cells(kind) => kind.sample_pair(&self.regions, rng),
        }
    }

    /// The model's regional origin–destination matrix (sums to 1), `R × R`.
    pub fn regional_matrix(&self) -> Vec<Vec<f64>> {
        match &self.kind {
            ModelKind::Pairs(kind) => kind.regional_matrix(&self.regions),
            ModelKind::Generated(kind) => kind.regional_matrix(&self.regions),
            ModelKind::Cells(kind) => kind.regional_matrix(&self.regions),
        }
    }

    /// Regional origin shares Φ^O and destination shares Φ^D of the model.
    pub fn shares(&self) -> (Vec<f64>, Vec<f64>) {
        let m = self.regional_matrix();
        let r = self.regions.count;
        let phi_o = (0..r).map(|i| m[i].iter().sum()).collect();
        let phi_d = (0..r).map(|j| m.iter().map(|row| row[j]).sum()).collect();
        (phi_o, phi_d)
    }

    /// Probability of each node being a request's origin.
    pub fn origin_probability(&self) -> Vec<f64> {
        match &self.kind {
            ModelKind::Pairs(kind) => kind.origin_probability(&self.regions),
            ModelKind::Generated(kind) => kind.origin_probability(&self.regions),
            ModelKind::Cells(kind) => kind.origin_probability(&self.regions),
        }
    }

    /// Probability of each node being a request's destination.
    pub fn destination_probability(&self) -> Vec<f64> {
        match &self.kind {
            ModelKind::Pairs(kind) => kind.destination_probability(&self.regions),
            ModelKind::Generated(kind) => kind.destination_probability(&self.regions),
            ModelKind::Cells(kind) => kind.destination_probability(&self.regions),
        }
    }

    /// Expected fastest-path travel time of one request, seconds (exact, over
    /// the model's distribution).
    pub fn expected_trip_time_s(&self, paths: &AllPairs) -> f64 {
        self.expected(|o, d| paths.time_s(o, d) as f64)
    }

    /// Expected fastest-path length of one request, metres.
    pub fn expected_trip_length_m(&self, paths: &AllPairs) -> f64 {
        self.expected(|o, d| paths.length_m(o, d) as f64)
    }

    fn expected(&self, value: impl Fn(u32, u32) -> f64) -> f64 {
        match &self.kind {
            ModelKind::Pairs(kind) => kind.expected(&self.regions, value),
            ModelKind::Generated(kind) => kind.expected(&self.regions, value),
            ModelKind::Cells(kind) => kind.expected(&self.regions, value),
        }
    }
}
