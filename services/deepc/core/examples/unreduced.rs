//! The unreduced DeePC problem (over g ∈ R^2956 and σ_y) at the paper's size,
//! solved directly by Clarabel once, timed; the reduced solve of the same
//! instance for comparison.
//!
//! `cargo run --release -p amod-deepc-core --example unreduced`

#[path = "../support/full_problem.rs"]
mod full_problem;
#[path = "../support/synthetic.rs"]
mod synthetic;

use std::time::Instant;

use amod_deepc_core::{Dims, Model, Online, Weights};
use full_problem::full_objective;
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
    let data = data(3200);
    let (train, test) = data.split_at(3000);
    let at = 0;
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
    let model = match Model::new(train, d, weights.clone()) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let plan = model.solve(&online, 60.0);
    println!(
        "reduced: {:?}, objective {:.6}, {:.2} s including the factorization",
        plan.status,
        plan.objective,
        start.elapsed().as_secs_f64()
    );
    let start = Instant::now();
    let (status, objective) = full_objective(train, d, &weights, &online);
    println!(
        "unreduced: {status:?}, objective {objective:.6}, {:.1} s",
        start.elapsed().as_secs_f64()
    );
}
