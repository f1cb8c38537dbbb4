//! Passenger demand: real OD tables snapped to the network, time-of-day
//! profiles, calibration to regional origin/destination shares by iterative
//! proportional fitting, a generator that works on any network, Poisson issue
//! times, and the demand density φ used by coverage control.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use rand::Rng;
use rand_distr::{Distribution, Exp};

use crate::network::Network;
use crate::paths::AllPairs;
use crate::regions::Partition;

/// Why demand could not be read or built.
#[derive(Debug, thiserror::Error)]
pub enum DemandError {
    /// The file cannot be opened or read.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The CSV structure is broken.
    #[error("{}: {cause}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: csv::Error,
    },
    /// A required column is missing from the header.
    #[error("{}: the header has no `{column}` column", path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A field holds an invalid value.
    #[error("{}, line {line}, column `{column}`: {value:?} {problem}", path.display())]
    BadField {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// The column.
        column: &'static str,
        /// The text found.
        value: String,
        /// What is wrong.
        problem: &'static str,
    },
    /// The table is empty or nothing of it lies on the network.
    #[error("{}: no usable row ({reason})", path.display())]
    NothingUsable {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The target shares cannot be reached from the data.
    #[error("calibration to the target shares is impossible: {0}")]
    Calibration(String),
}

// ---------------------------------------------------------------------------
// CSV reading

fn open_csv(path: &Path) -> Result<csv::Reader<std::fs::File>, DemandError> {
    let file = std::fs::File::open(path).map_err(|cause| DemandError::Io {
        path: path.to_owned(),
        cause,
    })?;
    Ok(csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(file))
}

/// Column positions by name, refusing a header without one of `columns`.
fn columns<const N: usize>(
    reader: &mut csv::Reader<std::fs::File>,
    path: &Path,
    columns: [&'static str; N],
) -> Result<[usize; N], DemandError> {
    let header = reader
        .headers()
        .map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?
        .clone();
    let mut found = [0usize; N];
    for (slot, column) in found.iter_mut().zip(columns) {
        *slot = header
            .iter()
            .position(|h| h == column)
            .ok_or(DemandError::MissingColumn {
                path: path.to_owned(),
                column,
            })?;
    }
    Ok(found)
}

fn field<'r>(
    record: &'r csv::StringRecord,
    index: usize,
    path: &Path,
    column: &'static str,
) -> Result<&'r str, DemandError> {
    record.get(index).ok_or_else(|| DemandError::BadField {
        path: path.to_owned(),
        line: record.position().map_or(0, |p| p.line()),
        column,
        value: String::new(),
        problem: "is missing",
    })
}

fn number_field(
    record: &csv::StringRecord,
    index: usize,
    path: &Path,
    column: &'static str,
) -> Result<f64, DemandError> {
    let text = field(record, index, path, column)?;
    text.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| DemandError::BadField {
            path: path.to_owned(),
            line: record.position().map_or(0, |p| p.line()),
            column,
            value: text.to_owned(),
            problem: "is not a finite number",
        })
}

// ---------------------------------------------------------------------------
// OD table

/// One row of an OD table: flows between two points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdRow {
    /// Origin longitude.
    pub o_lon: f64,
    /// Origin latitude.
    pub o_lat: f64,
    /// Destination longitude.
    pub d_lon: f64,
    /// Destination latitude.
    pub d_lat: f64,
    /// Number of trips (any non-negative weight).
    pub trips: f64,
}

/// Reads an OD CSV with the columns `o_lon,o_lat,d_lon,d_lat,trips`.
pub fn read_od_csv(path: &Path) -> Result<Vec<OdRow>, DemandError> {
    let mut reader = open_csv(path)?;
    let cols = columns(
        &mut reader,
        path,
        ["o_lon", "o_lat", "d_lon", "d_lat", "trips"],
    )?;
    let names = ["o_lon", "o_lat", "d_lon", "d_lat", "trips"];
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?;
        let mut v = [0.0; 5];
        for k in 0..5 {
            v[k] = number_field(&record, cols[k], path, names[k])?;
        }
        if v[4] < 0.0 {
            return Err(DemandError::BadField {
                path: path.to_owned(),
                line: record.position().map_or(0, |p| p.line()),
                column: "trips",
                value: v[4].to_string(),
                problem: "is negative",
            });
        }
        rows.push(OdRow {
            o_lon: v[0],
            o_lat: v[1],
            d_lon: v[2],
            d_lat: v[3],
            trips: v[4],
        });
    }
    Ok(rows)
}

/// A weighted origin–destination node pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdPair {
    /// Origin node (dense index).
    pub origin: u32,
    /// Destination node (dense index).
    pub destination: u32,
    /// Weight (trips).
    pub trips: f64,
}

/// An OD table snapped to the network's nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct SnappedOd {
    /// Pairs of distinct nodes with their trips, sorted by (origin, destination).
    pub pairs: Vec<OdPair>,
    /// Trips with both ends snapped to distinct nodes.
    pub trips_kept: f64,
    /// Trips with both ends snapped to the same node (not a trip on the network).
    pub trips_same_node: f64,
    /// Trips of rows with at least one end too far from the network.
    pub trips_dropped: f64,
    /// Row ends farther than the threshold from every node.
    pub ends_dropped: u64,
    /// Rows in the table.
    pub rows: usize,
}

/// Snaps every end of `rows` to the nearest node; an end farther than `max_m`
/// drops its row. Repeated points (grid cell centres) are snapped once.
pub fn snap_od(network: &Network, rows: &[OdRow], max_m: f64) -> SnappedOd {
    let projection = network.projection();
    let mut memo: HashMap<(u64, u64), Option<u32>> = HashMap::new();
    let mut snap = |lon: f64, lat: f64| -> Option<u32> {
        *memo
            .entry((lon.to_bits(), lat.to_bits()))
            .or_insert_with(|| {
                let (node, d) =
                    network.nearest_node(projection.project(crate::geo::LonLat { lon, lat }));
                (d <= max_m).then_some(node)
            })
    };
    let mut flows: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let mut out = SnappedOd {
        pairs: Vec::new(),
        trips_kept: 0.0,
        trips_same_node: 0.0,
        trips_dropped: 0.0,
        ends_dropped: 0,
        rows: rows.len(),
    };
    for row in rows {
        let o = snap(row.o_lon, row.o_lat);
        let d = snap(row.d_lon, row.d_lat);
        out.ends_dropped += u64::from(o.is_none()) + u64::from(d.is_none());
        match (o, d) {
            (Some(o), Some(d)) if o == d => out.trips_same_node += row.trips,
            (Some(o), Some(d)) => {
                out.trips_kept += row.trips;
                *flows.entry((o, d)).or_default() += row.trips;
            }
            _ => out.trips_dropped += row.trips,
        }
    }
    out.pairs = flows
        .into_iter()
        .filter(|&(_, trips)| trips > 0.0)
        .map(|((origin, destination), trips)| OdPair {
            origin,
            destination,
            trips,
        })
        .collect();
    out
}

// ---------------------------------------------------------------------------
// Time-of-day profile

/// Relative demand per hour of the day (mean 1 over the 24 hours).
#[derive(Debug, Clone, PartialEq)]
pub struct HourlyProfile {
    /// Relative rate of hours 0..24.
    pub relative_rate: [f64; 24],
    /// Median speed of the trips (distance / duration), km/h, where known.
    pub median_trip_kmh: Option<f64>,
    /// Trips read.
    pub trips: usize,
}

impl HourlyProfile {
    /// A flat profile.
    pub fn flat() -> Self {
        Self {
            relative_rate: [1.0; 24],
            median_trip_kmh: None,
            trips: 0,
        }
    }

    /// Relative rate at `hour_of_day` (any real; wraps at 24).
    pub fn at(&self, hour_of_day: f64) -> f64 {
        let h = hour_of_day.rem_euclid(24.0) as usize;
        self.relative_rate[h.min(23)]
    }
}

fn seconds_of_day(text: &str) -> Option<f64> {
    let mut parts = text.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next().map_or(Some(0.0), |s| s.parse().ok())?;
    (parts.next().is_none()
        && (0.0..24.0).contains(&h)
        && (0.0..60.0).contains(&m)
        && (0.0..61.0).contains(&s))
    .then_some(h * 3600.0 + m * 60.0 + s)
}

/// Reads a trips CSV (`pickup_time`, and optionally `dropoff_time` and
/// `distance_m`) into an hourly profile of pickups.
pub fn read_trips_profile(path: &Path) -> Result<HourlyProfile, DemandError> {
    let mut reader = open_csv(path)?;
    let [pickup] = columns(&mut reader, path, ["pickup_time"])?;
    let optional = columns(&mut reader, path, ["dropoff_time", "distance_m"]).ok();
    let mut counts = [0.0f64; 24];
    let mut speeds = Vec::new();
    let mut trips = 0usize;
    for record in reader.records() {
        let record = record.map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?;
        let text = field(&record, pickup, path, "pickup_time")?;
        let t = seconds_of_day(text).ok_or_else(|| DemandError::BadField {
            path: path.to_owned(),
            line: record.position().map_or(0, |p| p.line()),
            column: "pickup_time",
            value: text.to_owned(),
            problem: "is not a time of day HH:MM[:SS]",
        })?;
        counts[(t / 3600.0) as usize % 24] += 1.0;
        trips += 1;
        if let Some([dropoff, distance]) = optional {
            let end = record.get(dropoff).and_then(seconds_of_day);
            let metres = record.get(distance).and_then(|d| d.parse::<f64>().ok());
            if let (Some(end), Some(metres)) = (end, metres) {
                let duration = (end - t).rem_euclid(86_400.0);
                if duration > 60.0 && metres > 0.0 {
                    speeds.push(metres / duration * 3.6);
                }
            }
        }
    }
    let total: f64 = counts.iter().sum();
    if total == 0.0 {
        return Err(DemandError::NothingUsable {
            path: path.to_owned(),
            reason: "no trip".into(),
        });
    }
    let mut relative_rate = [0.0; 24];
    for (r, c) in relative_rate.iter_mut().zip(counts) {
        *r = c * 24.0 / total;
    }
    speeds.sort_by(f64::total_cmp);
    Ok(HourlyProfile {
        relative_rate,
        median_trip_kmh: (!speeds.is_empty()).then(|| speeds[speeds.len() / 2]),
        trips,
    })
}

// ---------------------------------------------------------------------------
// Iterative proportional fitting

/// The outcome of [`ipf`].
#[derive(Debug, Clone, PartialEq)]
pub struct IpfResult {
    /// Factor of every row.
    pub row_factors: Vec<f64>,
    /// Factor of every column.
    pub col_factors: Vec<f64>,
    /// Iterations performed (one row pass and one column pass each).
    pub iterations: usize,
    /// Largest absolute difference between an achieved and a target share.
    pub residual: f64,
}

/// Finds row and column factors `a_I`, `b_J` so that the matrix
/// `a_I · seed_IJ · b_J`, normalized to sum 1, has row sums `row_shares` and
/// column sums `col_shares` (each a probability vector). Stops when the
/// residual is below `tolerance` or after `max_iterations`.
pub fn ipf(
    seed: &[Vec<f64>],
    row_shares: &[f64],
    col_shares: &[f64],
    tolerance: f64,
    max_iterations: usize,
) -> Result<IpfResult, DemandError> {
    let r = row_shares.len();
    let c = col_shares.len();
    if seed.len() != r || seed.iter().any(|row| row.len() != c) {
        return Err(DemandError::Calibration(format!(
            "seed matrix is not {r} × {c}"
        )));
    }
    for (i, row) in seed.iter().enumerate() {
        if row_shares[i] > 0.0 && row.iter().sum::<f64>() <= 0.0 {
            return Err(DemandError::Calibration(format!(
                "region {i} has no trip starting in it, but its origin share is {}",
                row_shares[i]
            )));
        }
    }
    for j in 0..c {
        if col_shares[j] > 0.0 && seed.iter().map(|row| row[j]).sum::<f64>() <= 0.0 {
            return Err(DemandError::Calibration(format!(
                "region {j} has no trip ending in it, but its destination share is {}",
                col_shares[j]
            )));
        }
    }
    let mut a = vec![1.0; r];
    let mut b = vec![1.0; c];
    let total: f64 = seed.iter().flatten().sum();
    let scale = if total > 0.0 { 1.0 / total } else { 1.0 };
    let residual = |a: &[f64], b: &[f64]| {
        let mut worst: f64 = 0.0;
        for i in 0..r {
            let s: f64 = (0..c).map(|j| a[i] * seed[i][j] * b[j] * scale).sum();
            worst = worst.max((s - row_shares[i]).abs());
        }
        for j in 0..c {
            let s: f64 = (0..r).map(|i| a[i] * seed[i][j] * b[j] * scale).sum();
            worst = worst.max((s - col_shares[j]).abs());
        }
        worst
    };
    let mut iterations = 0;
    let mut res = residual(&a, &b);
    while res > tolerance && iterations < max_iterations {
        for i in 0..r {
            let s: f64 = (0..c).map(|j| seed[i][j] * b[j] * scale).sum();
            a[i] = if s > 0.0 { row_shares[i] / s } else { 0.0 };
        }
        for j in 0..c {
            let s: f64 = (0..r).map(|i| a[i] * seed[i][j] * scale).sum();
            b[j] = if s > 0.0 { col_shares[j] / s } else { 0.0 };
        }
        iterations += 1;
        res = residual(&a, &b);
    }
    Ok(IpfResult {
        row_factors: a.iter().map(|x| x * scale).collect(),
        col_factors: b,
        iterations,
        residual: res,
    })
}

// ---------------------------------------------------------------------------
// Demand model

/// A demand model calibrated to regional shares: from it, origin–destination
/// pairs are drawn.
#[derive(Debug, Clone)]
pub struct DemandModel {
    kind: ModelKind,
    region_of: Vec<u32>,
    regions: usize,
    /// Calibration residual and iterations.
    pub calibration: IpfResult,
}

#[derive(Debug, Clone)]
enum ModelKind {
    /// Real node pairs with calibrated weights.
    Pairs {
        pairs: Vec<OdPair>,
        cumulative: Vec<f64>,
    },
    /// Generated: region pair from a calibrated R × R matrix, then origin and
    /// destination nodes inside the regions by their own weights.
    Generated {
        region_pairs: Vec<f64>,
        region_cumulative: Vec<f64>,
        origin_weight: Vec<f64>,
        destination_weight: Vec<f64>,
        /// Per region: members and cumulative origin / destination weights.
        members: Vec<Vec<u32>>,
        origin_cumulative: Vec<Vec<f64>>,
        destination_cumulative: Vec<Vec<f64>>,
    },
}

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

fn draw(cumulative: &[f64], rng: &mut impl Rng) -> usize {
    let total = cumulative.last().copied().unwrap_or(0.0);
    let target = rng.random::<f64>() * total;
    cumulative
        .partition_point(|&c| c <= target)
        .min(cumulative.len().saturating_sub(1))
}

/// IPF tolerance on shares used by the models.
pub const CALIBRATION_TOLERANCE: f64 = 1e-10;
/// IPF iteration cap used by the models.
pub const CALIBRATION_MAX_ITERATIONS: usize = 10_000;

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
        let r = partition.count();
        check_shares(r, phi_o, phi_d)?;
        let region = |node: u32| partition.region_of[node as usize] as usize;
        let mut seed = vec![vec![0.0; r]; r];
        for p in pairs {
            seed[region(p.origin)][region(p.destination)] += p.trips;
        }
        let calibration = ipf(
            &seed,
            phi_o,
            phi_d,
            CALIBRATION_TOLERANCE,
            CALIBRATION_MAX_ITERATIONS,
        )?;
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
        Ok(Self {
            kind: ModelKind::Pairs { pairs, cumulative },
            region_of: partition.region_of.clone(),
            regions: r,
            calibration,
        })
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
        let r = partition.count();
        check_shares(r, phi_o, phi_d)?;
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
        let calibration = ipf(
            &seed,
            phi_o,
            phi_d,
            CALIBRATION_TOLERANCE,
            CALIBRATION_MAX_ITERATIONS,
        )?;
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
        Ok(Self {
            kind: ModelKind::Generated {
                region_cumulative: cumulative(region_pairs.iter().copied()),
                region_pairs,
                origin_cumulative: per_region(&origin_weight),
                destination_cumulative: per_region(&destination_weight),
                origin_weight,
                destination_weight,
                members,
            },
            region_of: partition.region_of.clone(),
            regions: r,
            calibration,
        })
    }

    /// Number of regions.
    pub fn regions(&self) -> usize {
        self.regions
    }

    /// Draws one origin–destination pair of distinct nodes.
    pub fn sample_pair(&self, rng: &mut impl Rng) -> (u32, u32) {
        match &self.kind {
            ModelKind::Pairs { pairs, cumulative } => {
                let p = pairs[draw(cumulative, rng)];
                (p.origin, p.destination)
            }
            ModelKind::Generated {
                region_cumulative,
                members,
                origin_cumulative,
                destination_cumulative,
                ..
            } => {
                let k = draw(region_cumulative, rng);
                let (i, j) = (k / self.regions, k % self.regions);
                let origin = members[i][draw(&origin_cumulative[i], rng)];
                loop {
                    let destination = members[j][draw(&destination_cumulative[j], rng)];
                    if destination != origin {
                        return (origin, destination);
                    }
                }
            }
        }
    }

    /// The model's regional origin–destination matrix (sums to 1), `R × R`.
    pub fn regional_matrix(&self) -> Vec<Vec<f64>> {
        let r = self.regions;
        let mut m = vec![vec![0.0; r]; r];
        match &self.kind {
            ModelKind::Pairs { pairs, cumulative } => {
                let total = cumulative.last().copied().unwrap_or(1.0);
                for p in pairs {
                    m[self.region_of[p.origin as usize] as usize]
                        [self.region_of[p.destination as usize] as usize] += p.trips / total;
                }
            }
            ModelKind::Generated { region_pairs, .. } => {
                let total: f64 = region_pairs.iter().sum();
                for (k, w) in region_pairs.iter().enumerate() {
                    m[k / r][k % r] = w / total;
                }
            }
        }
        m
    }

    /// Regional origin shares Φ^O and destination shares Φ^D of the model.
    pub fn shares(&self) -> (Vec<f64>, Vec<f64>) {
        let m = self.regional_matrix();
        let r = self.regions;
        let phi_o = (0..r).map(|i| m[i].iter().sum()).collect();
        let phi_d = (0..r).map(|j| m.iter().map(|row| row[j]).sum()).collect();
        (phi_o, phi_d)
    }

    /// Probability of each node being a request's origin.
    pub fn origin_probability(&self) -> Vec<f64> {
        let n = self.region_of.len();
        let mut p = vec![0.0; n];
        match &self.kind {
            ModelKind::Pairs { pairs, cumulative } => {
                let total = cumulative.last().copied().unwrap_or(1.0);
                for pair in pairs {
                    p[pair.origin as usize] += pair.trips / total;
                }
            }
            ModelKind::Generated {
                origin_weight,
                members,
                ..
            } => {
                let m = self.regional_matrix();
                for (i, nodes) in members.iter().enumerate() {
                    let share: f64 = m[i].iter().sum();
                    let mass: f64 = nodes.iter().map(|&v| origin_weight[v as usize]).sum();
                    for &v in nodes {
                        p[v as usize] = share * origin_weight[v as usize] / mass;
                    }
                }
            }
        }
        p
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
            ModelKind::Pairs { pairs, cumulative } => {
                let total = cumulative.last().copied().unwrap_or(1.0);
                pairs
                    .iter()
                    .map(|p| p.trips / total * value(p.origin, p.destination))
                    .sum()
            }
            ModelKind::Generated {
                region_pairs,
                origin_weight,
                destination_weight,
                members,
                ..
            } => {
                let r = self.regions;
                let total: f64 = region_pairs.iter().sum();
                let mut expected = 0.0;
                for (k, &w) in region_pairs.iter().enumerate() {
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
    }
}

// ---------------------------------------------------------------------------
// Requests

/// One passenger request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Id, counting from 1 in issue order.
    pub id: u64,
    /// Issue time, seconds since the start of the run.
    pub issue_s: f64,
    /// Origin node.
    pub origin: u32,
    /// Destination node.
    pub destination: u32,
}

/// When requests are issued.
#[derive(Debug, Clone, PartialEq)]
pub enum IssueTimes {
    /// A homogeneous Poisson process.
    Constant {
        /// Requests per second.
        rate_per_s: f64,
    },
    /// An inhomogeneous Poisson process following a time-of-day profile,
    /// scaled so that its mean rate over `[0, mean_over_s)` is `mean_rate_per_s`.
    Profile {
        /// Mean requests per second over the reference span.
        mean_rate_per_s: f64,
        /// The profile.
        profile: Box<HourlyProfile>,
        /// Hour of the day at time 0.
        start_hour: f64,
        /// Span over which the mean is taken (the evaluation window), seconds.
        mean_over: (f64, f64),
    },
}

impl IssueTimes {
    /// Rate at time `t`, requests per second.
    pub fn rate_at(&self, t: f64) -> f64 {
        match self {
            IssueTimes::Constant { rate_per_s } => *rate_per_s,
            IssueTimes::Profile {
                mean_rate_per_s,
                profile,
                start_hour,
                mean_over,
            } => {
                let mean = profile_mean(profile, *start_hour, mean_over.0, mean_over.1);
                mean_rate_per_s * profile.at(start_hour + t / 3600.0) / mean.max(1e-12)
            }
        }
    }

    fn max_rate(&self) -> f64 {
        match self {
            IssueTimes::Constant { rate_per_s } => *rate_per_s,
            // `t = h · 3600` for h in 0..24 visits every hour of the day once.
            IssueTimes::Profile { .. } => (0..24)
                .map(|h| self.rate_at(h as f64 * 3600.0))
                .fold(0.0, f64::max),
        }
    }
}

/// Exact mean of a piecewise-constant hourly profile over `[a, b)` seconds
/// after `start_hour`.
fn profile_mean(profile: &HourlyProfile, start_hour: f64, a: f64, b: f64) -> f64 {
    if b <= a {
        return profile.at(start_hour + a / 3600.0);
    }
    let (mut t, mut integral) = (a, 0.0);
    while t < b {
        let hour = start_hour + t / 3600.0;
        let next_boundary = (hour.floor() + 1.0 - start_hour) * 3600.0;
        let end = next_boundary.min(b).max(t + 1e-9);
        integral += profile.at(hour) * (end - t);
        t = end;
    }
    integral / (b - a)
}

/// Draws the requests issued in `[0, horizon_s)`: Poisson issue times (by
/// thinning for a profile) and pairs from `model`.
pub fn generate_requests(
    model: &DemandModel,
    times: &IssueTimes,
    horizon_s: f64,
    rng: &mut impl Rng,
) -> Vec<Request> {
    let max_rate = times.max_rate();
    let mut requests = Vec::new();
    let Ok(gap) = Exp::new(max_rate) else {
        return requests;
    };
    let mut t = 0.0;
    loop {
        t += gap.sample(rng);
        if t >= horizon_s {
            break;
        }
        if let IssueTimes::Profile { .. } = times
            && rng.random::<f64>() * max_rate > times.rate_at(t)
        {
            continue;
        }
        let (origin, destination) = model.sample_pair(rng);
        requests.push(Request {
            id: requests.len() as u64 + 1,
            issue_s: t,
            origin,
            destination,
        });
    }
    requests
}

// ---------------------------------------------------------------------------
// Density

/// The demand density φ: node weights smoothed by a Gaussian kernel of
/// standard deviation `bandwidth_m` over planar distance, normalized to sum 1.
/// Smoothing spreads the mass that snapping put on one node per OD cell over
/// the streets around it. A bandwidth of 0 only normalizes.
pub fn smoothed_density(network: &Network, weights: &[f64], bandwidth_m: f64) -> Vec<f64> {
    let nodes = network.nodes();
    let mut density = if bandwidth_m > 0.0 {
        let inv = 1.0 / (2.0 * bandwidth_m * bandwidth_m);
        let cutoff = (4.0 * bandwidth_m).powi(2);
        let sources: Vec<(usize, f64)> = weights
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, w)| w > 0.0)
            .collect();
        nodes
            .iter()
            .map(|q| {
                sources
                    .iter()
                    .map(|&(p, w)| {
                        let d2 = crate::geo::dist2(nodes[p].xy, q.xy);
                        if d2 > cutoff {
                            0.0
                        } else {
                            w * (-d2 * inv).exp()
                        }
                    })
                    .sum()
            })
            .collect()
    } else {
        weights.to_vec()
    };
    let total: f64 = density.iter().sum();
    if total > 0.0 {
        density.iter_mut().for_each(|d| *d /= total);
    } else if !density.is_empty() {
        let uniform = 1.0 / density.len() as f64;
        density.iter_mut().for_each(|d| *d = uniform);
    }
    density
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ipf_converges_to_the_target_shares() -> Result<(), DemandError> {
        let seed = vec![
            vec![5.0, 1.0, 2.0],
            vec![1.0, 9.0, 0.5],
            vec![3.0, 0.2, 4.0],
        ];
        let (po, pd) = ([0.2, 0.5, 0.3], [0.4, 0.25, 0.35]);
        let fit = ipf(&seed, &po, &pd, 1e-12, 10_000)?;
        assert!(fit.residual < 1e-12, "residual {}", fit.residual);
        for i in 0..3 {
            let row: f64 = (0..3)
                .map(|j| fit.row_factors[i] * seed[i][j] * fit.col_factors[j])
                .sum();
            let col: f64 = (0..3)
                .map(|k| fit.row_factors[k] * seed[k][i] * fit.col_factors[i])
                .sum();
            assert!((row - po[i]).abs() < 1e-12);
            assert!((col - pd[i]).abs() < 1e-12);
        }
        // Cross-ratios (the pattern inside) are preserved.
        let cross = |m: &dyn Fn(usize, usize) -> f64| m(0, 0) * m(1, 1) / (m(0, 1) * m(1, 0));
        let fitted = |i: usize, j: usize| fit.row_factors[i] * seed[i][j] * fit.col_factors[j];
        assert!((cross(&|i, j| seed[i][j]) - cross(&fitted)).abs() < 1e-9);
        Ok(())
    }

    #[test]
    fn ipf_reports_impossible_targets() {
        let seed = vec![vec![0.0, 0.0], vec![1.0, 1.0]];
        assert!(matches!(
            ipf(&seed, &[0.5, 0.5], &[0.5, 0.5], 1e-9, 100),
            Err(DemandError::Calibration(_))
        ));
    }

    #[test]
    fn constant_rate_poisson_has_the_right_mean_count() -> Result<(), DemandError> {
        // Two regions of two nodes each, on a fake partition.
        let partition = Partition {
            region_of: vec![0, 0, 1, 1],
            centroids: vec![[0.0, 0.0], [1.0, 0.0]],
            wcss_km2: 0.0,
        };
        let model = DemandModel::generated(
            &partition,
            vec![1.0; 4],
            vec![1.0; 4],
            &[0.3, 0.7],
            &[0.6, 0.4],
        )?;
        let (po, pd) = model.shares();
        assert!((po[0] - 0.3).abs() < 1e-9 && (pd[0] - 0.6).abs() < 1e-9);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let times = IssueTimes::Constant { rate_per_s: 0.5 };
        let requests = generate_requests(&model, &times, 20_000.0, &mut rng);
        // Mean 10 000, sd 100.
        assert!(
            (requests.len() as f64 - 10_000.0).abs() < 500.0,
            "{}",
            requests.len()
        );
        assert!(requests.iter().all(|r| r.origin != r.destination));
        assert!(requests.windows(2).all(|w| w[0].issue_s < w[1].issue_s));
        let from_0 =
            requests.iter().filter(|r| r.origin < 2).count() as f64 / requests.len() as f64;
        assert!((from_0 - 0.3).abs() < 0.02, "{from_0}");
        Ok(())
    }

    #[test]
    fn profile_scales_to_the_mean_over_the_window() {
        let mut profile = HourlyProfile::flat();
        profile.relative_rate[8] = 3.0;
        let times = IssueTimes::Profile {
            mean_rate_per_s: 1.0,
            profile: Box::new(profile),
            start_hour: 7.0,
            mean_over: (0.0, 7200.0),
        };
        // Hours 7 and 8 have relative rates 1 and 3: mean 2.
        assert!((times.rate_at(100.0) - 0.5).abs() < 1e-9);
        assert!((times.rate_at(4000.0) - 1.5).abs() < 1e-9);
    }
}
