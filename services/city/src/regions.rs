//! Regions: k-means on node positions (k-means++ seeding, fixed seed), numbered
//! by ascending centroid longitude so that a region index means the same thing
//! on every run; the elbow table; the inter-region relocation lengths `L^IJ`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geo::dist2;
use crate::network::Network;
use crate::paths::AllPairs;

/// Restarts of k-means++ per k; the partition with the smallest
/// within-cluster sum of squares is kept.
pub const RESTARTS: usize = 10;
/// Lloyd iterations per restart at most.
pub const MAX_ITERATIONS: usize = 300;

/// A partition of the network's nodes into regions.
#[derive(Debug, Clone, PartialEq)]
pub struct Partition {
    /// Region of every node (dense node index → region index).
    pub region_of: Vec<u32>,
    /// Planar centroid of every region, metres.
    pub centroids: Vec<[f64; 2]>,
    /// Within-cluster sum of squared distances, km².
    pub wcss_km2: f64,
}

impl Partition {
    /// Number of regions.
    pub fn count(&self) -> usize {
        self.centroids.len()
    }

    /// The same partition with its regions renumbered: new region i is old
    /// region `order[i]` (`order` a permutation of the regions, checked by
    /// the scenario).
    pub fn renumbered(&self, order: &[usize]) -> Partition {
        let mut new_index = vec![0u32; self.count()];
        for (new, &old) in order.iter().enumerate() {
            new_index[old] = new as u32;
        }
        Partition {
            region_of: self
                .region_of
                .iter()
                .map(|&r| new_index[r as usize])
                .collect(),
            centroids: order.iter().map(|&old| self.centroids[old]).collect(),
            wcss_km2: self.wcss_km2,
        }
    }

    /// The nodes of every region, in ascending node order.
    pub fn members(&self) -> Vec<Vec<u32>> {
        let mut members = vec![Vec::new(); self.count()];
        for (node, &region) in self.region_of.iter().enumerate() {
            members[region as usize].push(node as u32);
        }
        members
    }
}

/// Why regions cannot be formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegionError {
    /// More regions asked than there are nodes, or none.
    #[error("cannot form {k} regions from {nodes} nodes")]
    BadCount {
        /// Regions asked.
        k: usize,
        /// Nodes available.
        nodes: usize,
    },
}

/// K-means of `points` into `k` clusters: the best of [`RESTARTS`] k-means++
/// runs seeded from `seed`, clusters renumbered by ascending centroid x (for
/// projected positions: longitude). Deterministic for a given input and seed.
pub fn kmeans(points: &[[f64; 2]], k: usize, seed: u64) -> Result<Partition, RegionError> {
    if k == 0 || k > points.len() {
        return Err(RegionError::BadCount {
            k,
            nodes: points.len(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(Vec<u32>, Vec<[f64; 2]>, f64)> = None;
    for _ in 0..RESTARTS {
        let (assignment, centroids, wcss) = lloyd(points, plus_plus(points, k, &mut rng));
        if best.as_ref().is_none_or(|b| wcss < b.2) {
            best = Some((assignment, centroids, wcss));
        }
    }
    let Some((assignment, centroids, wcss)) = best else {
        return Err(RegionError::BadCount {
            k,
            nodes: points.len(),
        });
    };
    // Renumber west to east.
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| centroids[a][0].total_cmp(&centroids[b][0]));
    let mut new_index = vec![0u32; k];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new as u32;
    }
    Ok(Partition {
        region_of: assignment.iter().map(|&c| new_index[c as usize]).collect(),
        centroids: order.iter().map(|&old| centroids[old]).collect(),
        wcss_km2: wcss / 1e6,
    })
}

/// k-means++ seeding: the first centre uniformly, each next one with
/// probability proportional to the squared distance to the nearest centre.
fn plus_plus(points: &[[f64; 2]], k: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let mut centres = vec![points[rng.random_range(0..points.len())]];
    let mut nearest: Vec<f64> = points.iter().map(|p| dist2(*p, centres[0])).collect();
    while centres.len() < k {
        let total: f64 = nearest.iter().sum();
        let chosen = if total > 0.0 {
            let mut target = rng.random::<f64>() * total;
            let mut chosen = points.len() - 1;
            for (i, &d) in nearest.iter().enumerate() {
                if target < d {
                    chosen = i;
                    break;
                }
                target -= d;
            }
            chosen
        } else {
            rng.random_range(0..points.len())
        };
        let centre = points[chosen];
        centres.push(centre);
        for (d, p) in nearest.iter_mut().zip(points) {
            *d = d.min(dist2(*p, centre));
        }
    }
    centres
}

/// Lloyd iterations until no point changes cluster. An emptied cluster takes
/// the point farthest from its centre.
fn lloyd(points: &[[f64; 2]], mut centroids: Vec<[f64; 2]>) -> (Vec<u32>, Vec<[f64; 2]>, f64) {
    let k = centroids.len();
    let mut assignment = vec![u32::MAX; points.len()];
    for _ in 0..MAX_ITERATIONS {
        let mut changed = false;
        for (a, p) in assignment.iter_mut().zip(points) {
            let c = nearest_centroid(&centroids, *p);
            if *a != c {
                *a = c;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let mut sums = vec![[0.0f64; 3]; k];
        for (a, p) in assignment.iter().zip(points) {
            let s = &mut sums[*a as usize];
            s[0] += p[0];
            s[1] += p[1];
            s[2] += 1.0;
        }
        for (c, s) in sums.iter().enumerate() {
            if s[2] > 0.0 {
                centroids[c] = [s[0] / s[2], s[1] / s[2]];
            } else {
                let farthest = (0..points.len())
                    .max_by(|&i, &j| {
                        let di = dist2(points[i], centroids[assignment[i] as usize]);
                        let dj = dist2(points[j], centroids[assignment[j] as usize]);
                        di.total_cmp(&dj)
                    })
                    .unwrap_or(0);
                centroids[c] = points[farthest];
                assignment[farthest] = c as u32;
            }
        }
    }
    let wcss = assignment
        .iter()
        .zip(points)
        .map(|(a, p)| dist2(*p, centroids[*a as usize]))
        .sum();
    (assignment, centroids, wcss)
}

fn nearest_centroid(centroids: &[[f64; 2]], p: [f64; 2]) -> u32 {
    let mut best = (0u32, f64::INFINITY);
    for (c, centre) in centroids.iter().enumerate() {
        let d = dist2(p, *centre);
        if d < best.1 {
            best = (c as u32, d);
        }
    }
    best.0
}

/// Regions of a network: k-means on its nodes' planar positions.
pub fn partition(network: &Network, k: usize, seed: u64) -> Result<Partition, RegionError> {
    let points: Vec<[f64; 2]> = network.nodes().iter().map(|n| n.xy).collect();
    kmeans(&points, k, seed)
}

/// One row of the elbow table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElbowRow {
    /// Number of regions.
    pub regions: usize,
    /// Within-cluster sum of squares, km².
    pub wcss_km2: f64,
}

/// Within-cluster sum of squares for every region count in `counts`.
pub fn elbow(
    network: &Network,
    counts: std::ops::RangeInclusive<usize>,
    seed: u64,
) -> Vec<ElbowRow> {
    counts
        .filter_map(|k| {
            partition(network, k, seed).ok().map(|p| ElbowRow {
                regions: k,
                wcss_km2: p.wcss_km2,
            })
        })
        .collect()
}

/// `L^IJ`, km: over the nodes of I, the mean shortest-path length (along the
/// fastest path) to the nearest node of J — the trip a relocating vehicle
/// makes; 0 on the diagonal. Row-major `R × R`.
pub fn transfer_lengths_km(paths: &AllPairs, partition: &Partition) -> Vec<Vec<f64>> {
    let members = partition.members();
    let r = partition.count();
    let mut l = vec![vec![0.0; r]; r];
    for (i, from) in members.iter().enumerate() {
        for (j, to) in members.iter().enumerate() {
            if i == j || from.is_empty() || to.is_empty() {
                continue;
            }
            let total: f64 = from
                .iter()
                .map(|&a| {
                    let nearest = nearest_by_time(paths, a, to);
                    paths.length_m(a, nearest) as f64
                })
                .sum();
            l[i][j] = total / from.len() as f64 / 1000.0;
        }
    }
    l
}

/// The node of `candidates` reached fastest from `from` (ties: lowest index).
pub fn nearest_by_time(paths: &AllPairs, from: u32, candidates: &[u32]) -> u32 {
    let times = paths.times_from(from);
    let mut best = (candidates[0], f32::INFINITY);
    for &c in candidates {
        let t = times[c as usize];
        if t < best.1 {
            best = (c, t);
        }
    }
    best.0
}

/// The paper's inter-region relocation lengths `L^IJ` (km), from its
/// hyperparameter table: the reference our regions are numbered against.
pub const PAPER_L_KM: [[f64; 5]; 5] = [
    [0.0, 1.83, 2.07, 5.35, 3.94],
    [1.58, 0.0, 2.08, 4.98, 4.94],
    [2.56, 2.20, 0.0, 2.70, 2.15],
    [6.08, 4.77, 2.19, 0.0, 2.73],
    [4.23, 4.61, 1.70, 2.47, 0.0],
];

/// How well a numbering of our regions matches a reference `L^IJ`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PaperMatch {
    /// Reference region i is our region `order[i]`.
    pub order: Vec<usize>,
    /// Pearson correlation of the off-diagonal entries, ours (reordered)
    /// against the reference's.
    pub correlation: f64,
    /// RMS of the off-diagonal differences over the RMS of the reference's.
    pub rel_rms: f64,
    /// The same after the best common scale factor on ours (the networks
    /// need not have one size).
    pub rel_rms_scaled: f64,
}

/// The order of our regions (`l`, R × R) whose `L^IJ` has the highest
/// Pearson correlation with `reference`'s over the off-diagonal entries,
/// over all 5! = 120 orders (ties: the first in lexicographic order);
/// `None` when `l` is not 5 × 5.
pub fn best_match(l: &[Vec<f64>], reference: &[[f64; 5]; 5]) -> Option<PaperMatch> {
    let r = reference.len();
    if l.len() != r || l.iter().any(|row| row.len() != r) {
        return None;
    }
    let mut best: Option<PaperMatch> = None;
    for order in permutations(r) {
        let m = score(l, reference, &order);
        if best.as_ref().is_none_or(|b| m.correlation > b.correlation) {
            best = Some(m);
        }
    }
    best
}

/// The match of the numbering `order` (reference region i = our `order[i]`).
pub fn score(l: &[Vec<f64>], reference: &[[f64; 5]; 5], order: &[usize]) -> PaperMatch {
    let r = reference.len();
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for i in 0..r {
        for j in 0..r {
            if i != j {
                ours.push(l[order[i]][order[j]]);
                theirs.push(reference[i][j]);
            }
        }
    }
    let n = ours.len() as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
    let (mo, mt) = (mean(&ours), mean(&theirs));
    let cov: f64 = ours
        .iter()
        .zip(&theirs)
        .map(|(o, t)| (o - mo) * (t - mt))
        .sum();
    let var_o: f64 = ours.iter().map(|o| (o - mo).powi(2)).sum();
    let var_t: f64 = theirs.iter().map(|t| (t - mt).powi(2)).sum();
    let rms_t = (theirs.iter().map(|t| t * t).sum::<f64>() / n).sqrt();
    let rms_diff = |scale: f64| {
        (ours
            .iter()
            .zip(&theirs)
            .map(|(o, t)| (scale * o - t).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let sum_oo: f64 = ours.iter().map(|o| o * o).sum();
    let scale = if sum_oo > 0.0 {
        ours.iter().zip(&theirs).map(|(o, t)| o * t).sum::<f64>() / sum_oo
    } else {
        1.0
    };
    PaperMatch {
        order: order.to_vec(),
        correlation: cov / (var_o * var_t).sqrt(),
        rel_rms: rms_diff(1.0) / rms_t,
        rel_rms_scaled: rms_diff(scale) / rms_t,
    }
}

/// Every order of `0..n`, in lexicographic order.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![Vec::new()];
    }
    let mut all = Vec::new();
    for first in 0..n {
        for rest in permutations(n - 1) {
            let mut order = vec![first];
            order.extend(rest.into_iter().map(|x| if x >= first { x + 1 } else { x }));
            all.push(order);
        }
    }
    all
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    fn blobs(seed: u64) -> Vec<[f64; 2]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 150.0).unwrap_or_else(|_| unreachable!());
        let centres = [[5000.0, 0.0], [-4000.0, 300.0], [0.0, 4000.0]];
        let mut points = Vec::new();
        for c in centres {
            for _ in 0..100 {
                points.push([c[0] + noise.sample(&mut rng), c[1] + noise.sample(&mut rng)]);
            }
        }
        points
    }

    #[test]
    fn kmeans_is_deterministic_and_numbered_west_to_east() -> Result<(), RegionError> {
        let points = blobs(1);
        let a = kmeans(&points, 3, 42)?;
        let b = kmeans(&points, 3, 42)?;
        assert_eq!(a, b);
        assert!(a.centroids.windows(2).all(|w| w[0][0] <= w[1][0]));
        // Blobs are found: the western blob (x ≈ -4000) is region 0, points 100..200.
        assert!(a.region_of[100..200].iter().all(|&r| r == 0));
        assert!(a.region_of[200..300].iter().all(|&r| r == 1));
        assert!(a.region_of[0..100].iter().all(|&r| r == 2));
        Ok(())
    }

    #[test]
    fn wcss_decreases_with_k() -> Result<(), RegionError> {
        let points = blobs(2);
        let mut last = f64::INFINITY;
        for k in 1..=6 {
            let p = kmeans(&points, k, 7)?;
            assert!(p.wcss_km2 <= last + 1e-9);
            last = p.wcss_km2;
        }
        assert!(kmeans(&points, 0, 1).is_err());
        assert!(kmeans(&points[..2], 3, 1).is_err());
        Ok(())
    }

    #[test]
    fn the_numbering_of_a_known_permutation_is_found() {
        // Our regions are the reference's, shuffled: our region order[i] is
        // the reference's region i, so its L^IJ is the reference's permuted.
        let order = [3, 4, 2, 0, 1];
        let mut ours = vec![vec![0.0; 5]; 5];
        for i in 0..5 {
            for j in 0..5 {
                ours[order[i]][order[j]] = 0.8 * PAPER_L_KM[i][j];
            }
        }
        let Some(found) = best_match(&ours, &PAPER_L_KM) else {
            panic!("a 5 × 5 matrix is matched");
        };
        assert_eq!(found.order, order);
        assert!((found.correlation - 1.0).abs() < 1e-12);
        // Off by a common factor 0.8: 20 % off, exact after scaling.
        assert!((found.rel_rms - 0.2).abs() < 1e-12);
        assert!(found.rel_rms_scaled < 1e-12);
        // West to east (the identity) matches worse.
        assert!(score(&ours, &PAPER_L_KM, &[0, 1, 2, 3, 4]).correlation < found.correlation);
        assert_eq!(best_match(&ours[..4], &PAPER_L_KM), None);
        assert_eq!(permutations(5).len(), 120);
    }

    #[test]
    fn a_renumbered_partition_moves_nodes_and_centroids_together() -> Result<(), RegionError> {
        let a = kmeans(&blobs(1), 3, 42)?;
        let b = a.renumbered(&[2, 0, 1]);
        for (node, &r) in a.region_of.iter().enumerate() {
            let new = b.region_of[node] as usize;
            assert_eq!([2, 0, 1][new], r as usize);
            assert_eq!(b.centroids[new], a.centroids[r as usize]);
        }
        Ok(())
    }
}
