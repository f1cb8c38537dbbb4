//! Demand density: the node weights coverage control works with.

use crate::network::Network;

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
