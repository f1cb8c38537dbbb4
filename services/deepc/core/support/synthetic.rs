//! Synthetic data shaped like the collected data at the paper's size (R = 5):
//! Poisson-like demand with the paper's shares, mostly-staying random
//! transfers. Shared by the benchmark and the `unreduced` example (`#[path]`).

use amod_deepc_core::{Dims, Online, Sample, Weights};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Regions.
pub const R: usize = 5;

/// `steps` steps of synthetic data.
pub fn data(steps: usize) -> Vec<Sample> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let phi_o = [0.06, 0.35, 0.22, 0.29, 0.08];
    let phi_d = [0.16, 0.28, 0.17, 0.27, 0.12];
    let pick = |rng: &mut ChaCha8Rng, p: &[f64]| {
        let mut x = rng.random::<f64>();
        for (i, &pi) in p.iter().enumerate() {
            if x < pi {
                return i;
            }
            x -= pi;
        }
        p.len() - 1
    };
    (0..steps)
        .map(|_| {
            let total = rng.random_range(250..350);
            let (mut w_o, mut w_d) = (vec![0.0; R], vec![0.0; R]);
            for _ in 0..total {
                w_o[pick(&mut rng, &phi_o)] += 1.0;
                w_d[pick(&mut rng, &phi_d)] += 1.0;
            }
            let mut u = vec![0.0; R * R];
            for i in 0..R {
                let empty: f64 = rng.random_range(5.0..60.0);
                let mut left = empty;
                for j in 0..R {
                    if j != i {
                        let t = (empty * rng.random_range(0.0..0.06)).floor();
                        u[i * R + j] = t;
                        left -= t;
                    }
                }
                u[i * R + i] = left.max(0.0);
            }
            let y = (0..R)
                .map(|i| (w_o[i] * rng.random_range(0.4f64..0.9)).round())
                .collect();
            Sample { u, w_o, w_d, y }
        })
        .collect()
}

/// The paper's sizes: T_ini = 35, N = 10, R = 5.
pub fn paper_dims() -> Dims {
    Dims {
        regions: R,
        t_ini: 35,
        horizon: 10,
    }
}

/// The paper's weights, with made-up inter-region costs.
pub fn paper_weights() -> Weights {
    Weights {
        alpha: 150.0,
        q: vec![0.06, 0.35, 0.22, 0.29, 0.08],
        r: (0..R * R)
            .map(|k| {
                if k / R == k % R {
                    0.0
                } else {
                    2.0 + (k % 7) as f64 * 0.4
                }
            })
            .collect(),
        lambda_g: 1000.0,
        lambda_y: 0.01,
    }
}

/// The online inputs of a window of `data` starting at `at`: its first
/// T_ini steps as the past, the next N as the (perfect) forecast, the row
/// sums of the next step's u as the empty vehicles.
pub fn online_at(data: &[Sample], at: usize, d: Dims) -> Online {
    let r = d.regions;
    let now = &data[at + d.t_ini];
    Online {
        past: data[at..at + d.t_ini].to_vec(),
        forecast: data[at + d.t_ini..at + d.t_ini + d.horizon]
            .iter()
            .map(|s| (s.w_o.clone(), s.w_d.clone()))
            .collect(),
        empty: (0..r)
            .map(|i| now.u[i * r..(i + 1) * r].iter().sum())
            .collect(),
    }
}
