//! DeePC at the paper's size (T_d = 3000, T_ini = 35, N = 10, R = 5) on
//! synthetic data shaped like the collected data: the offline factorization
//! once, then 50 online solves (median and p99).
//!
//! `cargo bench -p amod-deepc-core`

use std::time::Instant;

#[path = "../support/synthetic.rs"]
mod synthetic;

use amod_deepc_core::Model;
use synthetic::{data, online_at, paper_dims, paper_weights};

fn main() {
    let d = paper_dims();
    let weights = paper_weights();
    let data = data(3000 + 200);
    let (train, test) = data.split_at(3000);
    let start = Instant::now();
    let model = Model::new(train, d, weights).unwrap_or_else(|e| panic!("{e}"));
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
        let online = online_at(test, at, d);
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
