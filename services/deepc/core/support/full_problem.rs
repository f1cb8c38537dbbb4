//! The full DeePC problem over (g, σ_y), straight from the paper, solved
//! directly by Clarabel: the reference the reduced solve is checked and timed
//! against. Shared by the tests and the `unreduced` example (`#[path]`).

use amod_deepc_core::{Dims, Online, Sample, Weights, hankel};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};

/// The full problem over (g, σ_y), straight from the paper.
pub fn full_objective(data: &[Sample], d: Dims, w: &Weights, on: &Online) -> (SolverStatus, f64) {
    let h = hankel(data, d).unwrap_or_else(|e| panic!("{e}"));
    let r_ = d.regions;
    let (m, p) = (d.m(), d.p_w());
    let t = h.ncols();
    let ns = d.t_ini * r_;
    let n = t + ns;
    let (up, wp, wf) = (0, d.t_ini * m, d.t_ini * m + d.t_ini * p);
    let yp = wf + d.horizon * p;
    let uf = yp + d.t_ini * r_;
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
            for c in 0..r_ {
                q[j] += -w.alpha * w.q[c] * h[(yf + s * r_ + c, j)];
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
                .chain(dd[..r_ - 1].iter().copied())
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
        row(coefs, on.past[k / r_].y[k % r_], &mut b);
    }
    for i in 0..r_ {
        let coefs = (0..t)
            .map(|j| (j, (0..r_).map(|jj| h[(uf + i * r_ + jj, j)]).sum()))
            .collect();
        row(coefs, on.empty[i], &mut b);
    }
    let eq = b.len();
    for k in uf..yf + d.horizon * r_ {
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
    let mut solver = DefaultSolver::new(&p_mat, &q, &a, &b, &cones, settings)
        .unwrap_or_else(|e| panic!("{e:?}"));
    solver.solve();
    (solver.solution.status, solver.solution.obj_val)
}
