//! The reduced DeePC solve against the full formulation solved directly by
//! Clarabel, and failed-status plans for infeasible and degenerate inputs.

#[path = "../support/full_problem.rs"]
mod full_problem;
#[path = "../support/synthetic.rs"]
#[allow(dead_code)]
mod synthetic;

use amod_deepc_core::{Dims, Model, Sample, SolveStatus, Weights};
use clarabel::solver::SolverStatus;
use full_problem::full_objective;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const R: usize = 2;

/// The test's sizes: T_ini = 4, N = 3.
const DIMS: Dims = Dims {
    regions: R,
    t_ini: 4,
    horizon: 3,
};

/// Random but structured data: requests split over origins and
/// destinations (so Σ w^O = Σ w^D), transfers as random ratios of a
/// varying number of empty vehicles, answered requests related to both.
fn data(steps: usize, seed: u64) -> Vec<Sample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..steps)
        .map(|_| {
            let total = rng.random_range(10..40);
            let mut w_o = vec![0.0; R];
            let mut w_d = vec![0.0; R];
            for _ in 0..total {
                w_o[rng.random_range(0..R)] += 1.0;
                w_d[rng.random_range(0..R)] += 1.0;
            }
            let mut u = vec![0.0; R * R];
            for i in 0..R {
                let empty: f64 = rng.random_range(5.0..30.0);
                let stay: f64 = rng.random_range(0.6..1.0);
                u[i * R + i] = (empty * stay).round();
                u[i * R + (1 - i)] = (empty * (1.0 - stay)).round();
            }
            let y = (0..R)
                .map(|i| (w_o[i] * rng.random_range(0.5f64..1.0)).round())
                .collect();
            Sample { u, w_o, w_d, y }
        })
        .collect()
}

fn weights() -> Weights {
    Weights {
        alpha: 150.0,
        q: vec![0.4, 0.6],
        r: vec![0.0, 2.5, 3.1, 0.0],
        lambda_g: 1000.0,
        lambda_y: 0.01,
    }
}

#[test]
fn reduced_solve_matches_the_full_problem() {
    let d = DIMS;
    for seed in 0..3 {
        let data = data(300, seed);
        let model = Model::new(&data, d, weights()).unwrap_or_else(|e| panic!("{e}"));
        // 294 Hankel columns, 63 rows: more columns than known rows.
        assert_eq!(model.columns, 294);
        assert!(model.free() > 0 && model.free() < model.rank());
        for at in [50, 120, 250] {
            let on = synthetic::online_at(&data, at, d);
            let plan = model.solve(&on, 10.0);
            assert_eq!(plan.status, SolveStatus::Solved, "seed {seed} at {at}");
            let (status, full) = full_objective(&data, d, &weights(), &on);
            assert_eq!(status, SolverStatus::Solved);
            let rel = (plan.objective - full).abs() / full.abs().max(1.0);
            assert!(
                rel < 1e-6,
                "seed {seed} at {at}: reduced {} vs full {full} ({rel:e})",
                plan.objective
            );
            // Constraints: row sums of the first step equal e, u ≥ 0, θ rows sum to 1.
            for i in 0..R {
                let sum: f64 = plan.optimum[0][i * R..(i + 1) * R].iter().sum();
                assert!(
                    (sum - on.empty[i]).abs() < 1e-5 * (1.0 + on.empty[i]),
                    "row {i}: {sum} vs {}",
                    on.empty[i]
                );
                let theta: f64 = plan.ratios[i * R..(i + 1) * R].iter().sum();
                assert!((theta - 1.0).abs() < 1e-9);
            }
            assert!(plan.optimum.iter().flatten().all(|&u| u >= 0.0));
            for (f, u) in plan.transfers.iter().zip(&plan.optimum[0]) {
                assert!(*f <= *u + 1e-6 && *f >= u.floor() - 1e-6 && f.fract() == 0.0);
            }
        }
    }
}

#[test]
fn infeasible_and_degenerate_inputs_give_failed_plans() {
    let d = DIMS;
    let data = data(300, 9);
    let model = Model::new(&data, d, weights()).unwrap_or_else(|e| panic!("{e}"));
    // Negative empty vehicles: no u ≥ 0 has those row sums.
    let mut on = synthetic::online_at(&data, 60, d);
    on.empty = vec![-5.0, 3.0];
    let plan = model.solve(&on, 10.0);
    assert_eq!(plan.status, SolveStatus::Infeasible);
    assert_eq!(plan.transfers, vec![0.0; 4]);
    assert_eq!(plan.ratios, vec![1.0, 0.0, 0.0, 1.0]);
    // A NaN in the inputs, or the wrong sizes.
    let mut on = synthetic::online_at(&data, 60, d);
    on.past[1].y[0] = f64::NAN;
    assert_eq!(model.solve(&on, 10.0).status, SolveStatus::Failed);
    let mut on = synthetic::online_at(&data, 60, d);
    on.forecast.pop();
    assert_eq!(model.solve(&on, 10.0).status, SolveStatus::Failed);
    // Degenerate data: all zeros. The model builds (rank 0) and any
    // non-zero past is inconsistent with it.
    let zeros = zero_data(data.len());
    let degenerate = Model::new(&zeros, d, weights()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(degenerate.rank(), 0);
    let plan = degenerate.solve(&synthetic::online_at(&data, 60, d), 10.0);
    assert!(!plan.status.is_usable());
    // Non-finite data is refused when the model is built.
    let mut bad = data.clone();
    bad[3].u[0] = f64::INFINITY;
    assert!(Model::new(&bad, d, weights()).is_err());
}

#[test]
fn the_active_set_path_matches_clarabel_and_falls_back_when_it_cannot_certify() {
    let d = DIMS;
    for seed in 0..3 {
        let data = data(300, seed);
        let model = Model::new(&data, d, weights()).unwrap_or_else(|e| panic!("{e}"));
        // Consecutive steps, warm-started one from the other.
        let mut warm = amod_deepc_core::WarmStart::default();
        for at in 100..130 {
            let on = synthetic::online_at(&data, at, d);
            let reference = model.solve(&on, 10.0);
            let fast = model.solve_fast(&on, 10.0, &mut warm);
            assert_eq!(reference.status, SolveStatus::Solved);
            assert!(!warm.fell_back, "seed {seed} at {at}: not certified");
            assert_eq!(fast.status, SolveStatus::Solved);
            let gap = (fast.objective - reference.objective).abs();
            assert!(
                gap <= 1e-7 * reference.objective.abs().max(1.0),
                "seed {seed} at {at}: {} against Clarabel's {}",
                fast.objective,
                reference.objective
            );
            for i in 0..R {
                let sum: f64 = fast.optimum[0][i * R..(i + 1) * R].iter().sum();
                assert!((sum - on.empty[i]).abs() < 1e-6 * (1.0 + on.empty[i]));
            }
        }
        // A tolerance no answer meets: the step falls back to Clarabel and
        // gives its plan exactly.
        let on = synthetic::online_at(&data, 60, d);
        let mut never = amod_deepc_core::WarmStart::default();
        never.settings.tolerance = -1.0;
        let fallback = model.solve_fast(&on, 10.0, &mut never);
        assert!(never.fell_back);
        assert_eq!(fallback, model.solve(&on, 10.0));
        // A bad iterate: a warm start with every bound freed (wrong) and
        // one linear system allowed, so the method ends where it started.
        let mut bad = amod_deepc_core::WarmStart {
            active: warm.active.as_ref().map(|a| vec![false; a.len()]),
            ..Default::default()
        };
        bad.settings.max_outer = 1;
        bad.settings.max_inner = 1;
        let fallback = model.solve_fast(&on, 10.0, &mut bad);
        assert!(bad.fell_back, "an iterate off the optimum is not certified");
        assert_eq!(fallback, model.solve(&on, 10.0));
    }
}

#[test]
fn both_solvers_send_the_same_whole_vehicles() {
    let d = DIMS;
    let data = data(300, 4);
    let model = Model::new(&data, d, weights()).unwrap_or_else(|e| panic!("{e}"));
    let mut warm = amod_deepc_core::WarmStart::default();
    for at in 100..160 {
        let on = synthetic::online_at(&data, at, d);
        let reference = model.solve(&on, 10.0);
        let fast = model.solve_fast(&on, 10.0, &mut warm);
        assert_eq!(fast.transfers, reference.transfers, "at {at}");
        assert_eq!(fast.status, reference.status);
    }
}

#[test]
fn the_active_set_path_gives_todays_statuses_on_bad_inputs() {
    let d = DIMS;
    let data = data(300, 9);
    let model = Model::new(&data, d, weights()).unwrap_or_else(|e| panic!("{e}"));
    let mut negative = synthetic::online_at(&data, 60, d);
    negative.empty = vec![-5.0, 3.0];
    let mut nan = synthetic::online_at(&data, 60, d);
    nan.past[1].y[0] = f64::NAN;
    let mut short = synthetic::online_at(&data, 60, d);
    short.forecast.pop();
    // Degenerate data (all zeros): the fast path gives today's status too.
    let zeros = zero_data(data.len());
    let degenerate = Model::new(&zeros, d, weights()).unwrap_or_else(|e| panic!("{e}"));
    let on = synthetic::online_at(&data, 60, d);
    let fast = degenerate.solve_fast(&on, 10.0, &mut amod_deepc_core::WarmStart::default());
    assert_eq!(fast.status, degenerate.solve(&on, 10.0).status);
    assert!(!fast.status.is_usable());
    for on in [negative, nan, short] {
        let mut warm = amod_deepc_core::WarmStart::default();
        let fast = model.solve_fast(&on, 10.0, &mut warm);
        assert_eq!(fast.status, model.solve(&on, 10.0).status);
        assert!(!fast.status.is_usable());
        assert_eq!(fast.transfers, vec![0.0; 4]);
    }
}

/// `steps` steps of all-zero data (a degenerate model of rank 0).
fn zero_data(steps: usize) -> Vec<Sample> {
    (0..steps)
        .map(|_| Sample {
            u: vec![0.0; R * R],
            w_o: vec![0.0; R],
            w_d: vec![0.0; R],
            y: vec![0.0; R],
        })
        .collect()
}
