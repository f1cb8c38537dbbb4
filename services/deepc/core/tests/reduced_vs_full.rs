//! The reduced DeePC solve against the full formulation solved directly by
//! Clarabel, and failed-status plans for infeasible and degenerate inputs.

use amod_deepc_core::{Dims, Model, Online, Sample, Status, Weights, hankel};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const R: usize = 2;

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

fn online(data: &[Sample], at: usize, d: Dims) -> Online {
    let now = &data[at + d.t_ini];
    Online {
        past: data[at..at + d.t_ini].to_vec(),
        forecast: data[at + d.t_ini..at + d.t_ini + d.horizon]
            .iter()
            .map(|s| (s.w_o.clone(), s.w_d.clone()))
            .collect(),
        empty: (0..R)
            .map(|i| now.u[i * R..(i + 1) * R].iter().sum())
            .collect(),
    }
}

/// The full problem over (g, σ_y), straight from the paper.
fn full_objective(data: &[Sample], d: Dims, w: &Weights, on: &Online) -> f64 {
    let h = match hankel(data, d) {
        Ok(h) => h,
        Err(e) => panic!("{e}"),
    };
    let (m, p) = (d.m(), d.p_w());
    let t = h.ncols();
    let ns = d.t_ini * R;
    let n = t + ns;
    let (up, wp, wf) = (0, d.t_ini * m, d.t_ini * m + d.t_ini * p);
    let yp = wf + d.horizon * p;
    let uf = yp + d.t_ini * R;
    let yf = uf + d.horizon * m;
    // P: 2λ_g on g, 2λ_y on σ (diagonal, so upper triangular).
    let diag: Vec<f64> = (0..n)
        .map(|k| {
            if k < t {
                2.0 * w.lambda_g
            } else {
                2.0 * w.lambda_y
            }
        })
        .collect();
    let p_mat = CscMatrix::new_from_triplets(n, n, (0..n).collect(), (0..n).collect(), diag);
    let mut q = vec![0.0; n];
    for j in 0..t {
        for s in 0..d.horizon {
            for c in 0..m {
                q[j] += w.r[c] * h[(uf + s * m + c, j)];
            }
            for c in 0..R {
                q[j] += -w.alpha * w.q[c] * h[(yf + s * R + c, j)];
            }
        }
    }
    let (mut ri, mut ci, mut vi, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut row = |coefs: Vec<(usize, f64)>, rhs: f64, b: &mut Vec<f64>| {
        let r = b.len();
        for (c, v) in coefs {
            ri.push(r);
            ci.push(c);
            vi.push(v);
        }
        b.push(rhs);
    };
    let known: Vec<f64> = on
        .past
        .iter()
        .flat_map(|s| s.u.clone())
        .chain(on.past.iter().flat_map(|s| s.w_reduced()))
        .chain(on.forecast.iter().flat_map(|(o, dd)| {
            o.iter()
                .copied()
                .chain(dd[..R - 1].iter().copied())
                .collect::<Vec<_>>()
        }))
        .collect();
    for (k, &bk) in known.iter().enumerate() {
        let coefs = (0..t).map(|j| (j, h[(up + k, j)])).collect();
        row(coefs, bk, &mut b);
    }
    let _ = wp;
    for k in 0..ns {
        let mut coefs: Vec<(usize, f64)> = (0..t).map(|j| (j, h[(yp + k, j)])).collect();
        coefs.push((t + k, -1.0));
        row(coefs, on.past[k / R].y[k % R], &mut b);
    }
    for i in 0..R {
        let coefs = (0..t)
            .map(|j| (j, (0..R).map(|jj| h[(uf + i * R + jj, j)]).sum()))
            .collect();
        row(coefs, on.empty[i], &mut b);
    }
    let eq = b.len();
    for k in uf..yf + d.horizon * R {
        let coefs = (0..t).map(|j| (j, -h[(k, j)])).collect();
        row(coefs, 0.0, &mut b);
    }
    let a = CscMatrix::new_from_triplets(b.len(), n, ri, ci, vi);
    let cones = [ZeroConeT(eq), NonnegativeConeT(b.len() - eq)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build();
    let Ok(settings) = settings else {
        panic!("settings")
    };
    let mut solver = match DefaultSolver::new(&p_mat, &q, &a, &b, &cones, settings) {
        Ok(s) => s,
        Err(e) => panic!("{e:?}"),
    };
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    solver.solution.obj_val
}

#[test]
fn reduced_solve_matches_the_full_problem() {
    let d = Dims {
        regions: R,
        t_ini: 4,
        horizon: 3,
    };
    for seed in 0..3 {
        let data = data(300, seed);
        let model = match Model::new(&data, d, weights()) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        // 294 Hankel columns, 63 rows: more columns than known rows.
        assert_eq!(model.columns, 294);
        assert!(model.free() > 0 && model.free() < model.rank());
        for at in [50, 120, 250] {
            let on = online(&data, at, d);
            let plan = model.solve(&on, 10.0);
            assert_eq!(plan.status, Status::Solved, "seed {seed} at {at}");
            let full = full_objective(&data, d, &weights(), &on);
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
    let d = Dims {
        regions: R,
        t_ini: 4,
        horizon: 3,
    };
    let data = data(300, 9);
    let model = match Model::new(&data, d, weights()) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    // Negative empty vehicles: no u ≥ 0 has those row sums.
    let mut on = online(&data, 60, d);
    on.empty = vec![-5.0, 3.0];
    let plan = model.solve(&on, 10.0);
    assert_eq!(plan.status, Status::Infeasible);
    assert_eq!(plan.transfers, vec![0.0; 4]);
    assert_eq!(plan.ratios, vec![1.0, 0.0, 0.0, 1.0]);
    // A NaN in the inputs, or the wrong sizes.
    let mut on = online(&data, 60, d);
    on.past[1].y[0] = f64::NAN;
    assert_eq!(model.solve(&on, 10.0).status, Status::Failed);
    let mut on = online(&data, 60, d);
    on.forecast.pop();
    assert_eq!(model.solve(&on, 10.0).status, Status::Failed);
    // Degenerate data: all zeros. The model builds (rank 0) and any
    // non-zero past is inconsistent with it.
    let zeros: Vec<Sample> = data
        .iter()
        .map(|_| Sample {
            u: vec![0.0; 4],
            w_o: vec![0.0; 2],
            w_d: vec![0.0; 2],
            y: vec![0.0; 2],
        })
        .collect();
    let degenerate = match Model::new(&zeros, d, weights()) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(degenerate.rank(), 0);
    let plan = degenerate.solve(&online(&data, 60, d), 10.0);
    assert!(!plan.status.is_usable());
    // Non-finite data is refused when the model is built.
    let mut bad = data.clone();
    bad[3].u[0] = f64::INFINITY;
    assert!(Model::new(&bad, d, weights()).is_err());
}
