//! The bound-constrained QP solver against Clarabel on random instances of
//! the DeePC dual's shape: `P = K D⁻¹ Kᵀ` with the first rows of K minus
//! the sums of groups of the others (so P is singular, as the dual's is),
//! the first entries free and the others ≥ 0.

use amod_deepc_core::bound_qp::{self, BoundQp, Settings};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;

/// A small deterministic generator (no dependency for a test).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// An instance with `groups` free entries, each minus the sum of `per`
/// bounded rows, plus `extra` other bounded rows, over `n` coordinates.
fn instance(
    seed: u64,
    groups: usize,
    per: usize,
    extra: usize,
    n: usize,
) -> (DMatrix<f64>, Vec<f64>) {
    let mut rng = Lcg(seed);
    let bounded = groups * per + extra;
    let k_bounded = DMatrix::from_fn(bounded, n, |_, _| rng.next());
    let mut k = DMatrix::zeros(groups + bounded, n);
    for g in 0..groups {
        for p in 0..per {
            let row = k_bounded.row(g * per + p).clone_owned();
            let mut target = k.row_mut(g);
            target -= row;
        }
    }
    for i in 0..bounded {
        k.row_mut(groups + i).copy_from(&k_bounded.row(i));
    }
    let d: Vec<f64> = (0..n).map(|_| 1.0 + rng.next().abs() * 10.0).collect();
    let scaled = DMatrix::from_fn(k.nrows(), n, |i, j| k[(i, j)] / d[j]);
    let p = &scaled * k.transpose();
    // A linear term whose free entries keep the dual bounded (a positive
    // "e" along each dependent direction, as empty vehicles are).
    let mut c: Vec<f64> = (0..k.nrows()).map(|_| rng.next() * 5.0).collect();
    for g in 0..groups {
        let sum: f64 = (0..per).map(|p| c[groups + g * per + p]).sum();
        c[g] = -sum + 1.0 + rng.next().abs() * 20.0;
    }
    (p, c)
}

/// Clarabel's optimum value at tight tolerances.
fn clarabel(p: &DMatrix<f64>, c: &[f64], free: usize) -> (SolverStatus, f64) {
    let n = c.len();
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            if p[(i, j)] != 0.0 {
                rows.push(i);
                cols.push(j);
                vals.push(p[(i, j)]);
            }
        }
    }
    let hessian = CscMatrix::new_from_triplets(n, n, rows, cols, vals);
    let bounded = n - free;
    let bounds = CscMatrix::new_from_triplets(
        bounded,
        n,
        (0..bounded).collect(),
        (free..n).collect(),
        vec![-1.0; bounded],
    );
    let cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(bounded)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .expect("Clarabel settings");
    let mut solver =
        DefaultSolver::new(&hessian, c, &bounds, &vec![0.0; bounded], &cones, settings)
            .expect("a Clarabel solver");
    solver.solve();
    (solver.solution.status, solver.solution.obj_val)
}

#[test]
fn matches_clarabel_on_random_singular_instances_cold_and_warm() {
    let settings = Settings::default();
    for (seed, (groups, per, extra, n)) in [
        (2, 3, 4, 12),
        (3, 4, 10, 30),
        (5, 5, 50, 120),
        (5, 5, 100, 160),
        // The paper's shape: 5 row sums, 300 bounds, 475 free coordinates.
        (5, 5, 275, 475),
    ]
    .into_iter()
    .enumerate()
    {
        let (p, c) = instance(seed as u64 + 1, groups, per, extra, n);
        let qp = BoundQp {
            hessian: &p,
            linear: &c,
            free: groups,
        };
        let cold = bound_qp::solve(&qp, None, &settings);
        let (status, reference) = clarabel(&p, &c, groups);
        assert_eq!(status, SolverStatus::Solved, "instance {seed}");
        assert!(cold.certified, "instance {seed}: {:?}", cold.residuals);
        let gap = (cold.value - reference).abs();
        assert!(
            gap <= 1e-7 * reference.abs().max(1.0),
            "instance {seed}: {} against Clarabel's {reference}",
            cold.value
        );
        // A warm start from the answer's own active set: at most as many
        // linear systems as the cold start.
        let warm = bound_qp::solve(&qp, Some(&cold.active), &settings);
        assert!(warm.certified);
        assert!(warm.iterations <= cold.iterations);
        assert!((warm.value - cold.value).abs() <= 1e-9 * cold.value.abs().max(1.0));
    }
}

#[test]
fn degenerate_instances_are_certified_or_refused_never_wrong() {
    let settings = Settings::default();
    // Nothing bounded; everything bounded with c ≥ 0 (the optimum is 0).
    let (p, c) = instance(9, 0, 0, 8, 10);
    let all_bounded = BoundQp {
        hessian: &p,
        linear: &c.iter().map(|x| x.abs()).collect::<Vec<_>>(),
        free: 0,
    };
    let s = bound_qp::solve(&all_bounded, None, &settings);
    assert!(s.certified);
    assert!(s.x.iter().all(|&x| x == 0.0), "every bound active");
    // NaN input: not certified, no panic.
    let mut bad = c.clone();
    bad[0] = f64::NAN;
    let qp = BoundQp {
        hessian: &p,
        linear: &bad,
        free: 0,
    };
    assert!(!bound_qp::solve(&qp, None, &settings).certified);
    // An unbounded dual (a negative "e"): never certified.
    let (p, mut c) = instance(4, 2, 3, 5, 20);
    let sum: f64 = (0..3).map(|k| c[2 + k]).sum();
    c[0] = -sum - 5.0;
    let qp = BoundQp {
        hessian: &p,
        linear: &c,
        free: 2,
    };
    assert!(!bound_qp::solve(&qp, None, &settings).certified);
}

#[test]
fn with_no_bound_active_the_answer_is_the_unconstrained_minimizer() {
    // No dependent rows: P is positive definite. c = −P x* with x* > 0, so
    // x* is the optimum and no bound is active there.
    let (p, _) = instance(21, 0, 0, 20, 30);
    let target: Vec<f64> = (0..20).map(|i| 1.0 + i as f64 * 0.25).collect();
    let px = &p * nalgebra::DVector::from_column_slice(&target);
    let c: Vec<f64> = px.iter().map(|v| -v).collect();
    let qp = BoundQp {
        hessian: &p,
        linear: &c,
        free: 2,
    };
    let s = bound_qp::solve(&qp, None, &Settings::default());
    assert!(s.certified, "{:?}", s.residuals);
    assert!(s.active.iter().all(|&a| !a), "no bound active");
    for (x, t) in s.x.iter().zip(&target) {
        assert!((x - t).abs() <= 1e-6 * t, "{x} against {t}");
    }
}

#[test]
fn a_workspace_follows_its_hessian_and_starts_again_on_another() {
    let settings = Settings::default();
    let (p, c) = instance(31, 5, 5, 60, 140);
    let mut workspace = bound_qp::Workspace::default();
    let mut warm: Option<Vec<bool>> = None;
    let mut updates = 0;
    // Consecutive linear terms, as consecutive upper steps give: the kept
    // factor is reused or updated, and every answer is Clarabel's.
    for step in 0..12 {
        let shifted: Vec<f64> = c
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.3 * ((i * 7 + step * 3) % 11) as f64 / 11.0)
            .collect();
        let qp = BoundQp {
            hessian: &p,
            linear: &shifted,
            free: 5,
        };
        let s = bound_qp::solve_in(&qp, warm.as_deref(), &settings, &mut workspace);
        let (status, reference) = clarabel(&p, &shifted, 5);
        assert_eq!(status, SolverStatus::Solved);
        assert!(s.certified, "step {step}: {:?}", s.residuals);
        assert!((s.value - reference).abs() <= 1e-7 * reference.abs().max(1.0));
        if step > 0 {
            assert!(
                s.factorizations < s.iterations,
                "step {step}: the factor is kept"
            );
        }
        updates += s.updates;
        warm = Some(s.active);
    }
    assert!(
        updates > 0,
        "faces that changed were updated, not refactorized"
    );
    // The same workspace handed another Hessian: it starts again, and the
    // answer is the other problem's.
    let (other, c_other) = instance(32, 5, 5, 60, 140);
    let qp = BoundQp {
        hessian: &other,
        linear: &c_other,
        free: 5,
    };
    let s = bound_qp::solve_in(&qp, warm.as_deref(), &settings, &mut workspace);
    let (_, reference) = clarabel(&other, &c_other, 5);
    assert!(s.certified);
    assert!((s.value - reference).abs() <= 1e-7 * reference.abs().max(1.0));
}
