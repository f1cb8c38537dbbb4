//! DeePC at the paper's size (T_d = 3000, T_ini = 35, N = 10, R = 5) on
//! synthetic data shaped like the collected data: the offline factorization
//! once, then 50 online solves (median and p99).
//!
//! `cargo bench -p amod-deepc-core`

use std::time::Instant;

use amod_deepc_core::{Dims, Model, Online, Sample, Weights};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const R: usize = 5;

fn data(steps: usize) -> Vec<Sample> {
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

fn main() {
    let d = Dims {
        regions: R,
        t_ini: 35,
        horizon: 10,
    };
    let weights = Weights {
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
    };
    let data = data(3000 + 200);
    let (train, test) = data.split_at(3000);
    let start = Instant::now();
    let model = match Model::new(train, d, weights) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    println!(
        "offline factorization: {:.2} s (Hankel {} columns, rank {}, {} free coordinates)",
        start.elapsed().as_secs_f64(),
        model.columns,
        model.rank(),
        model.free()
    );
    let mut times = Vec::new();
    let mut statuses = std::collections::BTreeMap::new();
    for at in 0..50 {
        let now = &test[at + d.t_ini];
        let online = Online {
            past: test[at..at + d.t_ini].to_vec(),
            forecast: test[at + d.t_ini..at + d.t_ini + d.horizon]
                .iter()
                .map(|s| (s.w_o.clone(), s.w_d.clone()))
                .collect(),
            empty: (0..R)
                .map(|i| now.u[i * R..(i + 1) * R].iter().sum())
                .collect(),
        };
        let start = Instant::now();
        let plan = model.solve(&online, 10.0);
        times.push(start.elapsed().as_secs_f64() * 1000.0);
        *statuses.entry(format!("{:?}", plan.status)).or_insert(0) += 1;
    }
    times.sort_by(f64::total_cmp);
    println!(
        "online solve: median {:.1} ms, p99 {:.1} ms over {} solves; statuses {statuses:?}",
        times[times.len() / 2],
        times[times.len() * 99 / 100],
        times.len()
    );
}
