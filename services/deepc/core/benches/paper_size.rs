//! DeePC at the paper's size (T_d = 3000, T_ini = 35, N = 10, R = 5) on
//! synthetic data shaped like the collected data: the offline factorization
//! once, then 50 online solves (median and p99).
//!
//! `cargo bench -p amod-deepc-core`

use std::time::Instant;

#[path = "../support/synthetic.rs"]
mod synthetic;

use amod_deepc_core::{Dims, Model, Online, Weights};
use synthetic::{R, data};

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
