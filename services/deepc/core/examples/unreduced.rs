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

use amod_deepc_core::Model;
use full_problem::full_objective;
use synthetic::{data, online_at, paper_dims, paper_weights};

fn main() {
    let d = paper_dims();
    let weights = paper_weights();
    let data = data(3200);
    let (train, test) = data.split_at(3000);
    let at = 0;
    let online = online_at(test, at, d);
    let start = Instant::now();
    let model = Model::new(train, d, weights.clone()).unwrap_or_else(|e| panic!("{e}"));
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
