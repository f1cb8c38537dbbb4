//! The unreduced DeePC problem (over g ∈ R^2956 and σ_y) at the paper's size,
//! solved directly by Clarabel once, timed; the reduced solve of the same
//! instance for comparison.
//!
//! `cargo run --release -p amod-deepc-core --example unreduced`

use std::time::Instant;

use amod_deepc_core::{Dims, Model, Online, Sample, Weights, hankel};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, ZeroConeT,
};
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
    let settings = DefaultSettingsBuilder::default().verbose(false).build();
    let Ok(settings) = settings else {
        panic!("settings")
    };
    let mut solver = match DefaultSolver::new(&p_mat, &q, &a, &b, &cones, settings) {
        Ok(s) => s,
        Err(e) => panic!("{e:?}"),
    };
    solver.solve();
    println!("unreduced status {:?}", solver.solution.status);
    solver.solution.obj_val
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
    let objective = full_objective(train, d, &weights, &online);
    println!(
        "unreduced: objective {objective:.6}, {:.1} s",
        start.elapsed().as_secs_f64()
    );
}
