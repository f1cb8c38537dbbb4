//! A bound-constrained convex QP, `min ½ xᵀPx + cᵀx` with the first
//! `free` entries of x unconstrained and the others `≥ 0`, solved by a
//! proximal primal-dual active-set method and certified by its KKT
//! residuals. This is the shape of the DeePC dual (the first step's row
//! sums free, the bounds' multipliers non-negative), whose Hessian is
//! positive semidefinite but singular (docs/deepc.md, "The fast solver").
//!
//! The method: proximal-point iterations `x⁺ = argmin f(x) + ρ/2‖x − x̄‖²`
//! over the bounds (each one strongly convex, so the singular directions
//! do no harm), each solved by a primal-dual active-set loop: fix the
//! active bounds at 0, solve the linear system of the others (a Cholesky
//! of `P_FF + ρI`, nalgebra), free the bounds whose gradient turned
//! negative, fix the entries that turned negative, until the set repeats.
//! The answer counts only when its KKT residuals certify it
//! ([`Residuals::certifies`]); the caller falls back to a general solver
//! otherwise. A warm start is the previous solution's active set.

use nalgebra::{DMatrix, DVector};

/// The problem.
#[derive(Debug, Clone, Copy)]
pub struct BoundQp<'a> {
    /// P (n × n, symmetric positive semidefinite).
    pub hessian: &'a DMatrix<f64>,
    /// c (n).
    pub linear: &'a [f64],
    /// The first `free` entries are unconstrained; the others are ≥ 0.
    pub free: usize,
}

/// How hard to try.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Largest KKT residual accepted, relative to `max(1, ‖c‖∞)`.
    pub tolerance: f64,
    /// The proximal weight, relative to the largest diagonal entry of P.
    pub rho: f64,
    /// Proximal iterations at most.
    pub max_outer: usize,
    /// Active-set iterations per proximal iteration at most.
    pub max_inner: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            tolerance: 1e-9,
            rho: 1e-9,
            max_outer: 30,
            max_inner: 40,
        }
    }
}

/// The KKT residuals of a point (every one 0 at an optimum): the gradient
/// `g = Px + c` ones relative to `max(1, ‖c‖∞)`, complementarity relative
/// to that times `max(1, ‖x‖∞)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residuals {
    /// Stationarity of the free entries: `max |g_E|`.
    pub stationarity: f64,
    /// Bounds whose gradient is negative: `max (−g_I)₊` (the primal
    /// constraints of the DeePC QP that the point violates).
    pub gradient_sign: f64,
    /// Entries below their bound: `max (−x_I)₊`.
    pub bounds: f64,
    /// Complementarity: `max |x_i g_i|` over the bounded entries.
    pub complementarity: f64,
}

impl Residuals {
    /// The largest of them.
    pub fn max(&self) -> f64 {
        self.stationarity
            .max(self.gradient_sign)
            .max(self.bounds)
            .max(self.complementarity)
    }

    /// Whether every residual is within `tolerance` (and finite).
    pub fn certifies(&self, tolerance: f64) -> bool {
        let m = self.max();
        m.is_finite() && m <= tolerance
    }
}

/// What [`solve`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The point.
    pub x: Vec<f64>,
    /// Its objective `½ xᵀPx + cᵀx`.
    pub value: f64,
    /// Its KKT residuals.
    pub residuals: Residuals,
    /// Whether they certify it optimal at the settings' tolerance.
    pub certified: bool,
    /// Linear systems solved (one per active-set iteration).
    pub iterations: usize,
    /// The active set: for each bounded entry, whether it is at its bound.
    pub active: Vec<bool>,
}

/// The KKT residuals of `x` for `qp`.
pub fn residuals(qp: &BoundQp<'_>, x: &[f64]) -> Residuals {
    let g = gradient(qp, x);
    let scale = scale(qp);
    let mut r = Residuals {
        stationarity: 0.0,
        gradient_sign: 0.0,
        bounds: 0.0,
        complementarity: 0.0,
    };
    for (i, (&gi, &xi)) in g.iter().zip(x).enumerate() {
        if i < qp.free {
            r.stationarity = r.stationarity.max(gi.abs());
        } else {
            r.gradient_sign = r.gradient_sign.max(-gi);
            r.bounds = r.bounds.max(-xi);
            r.complementarity = r.complementarity.max((xi * gi).abs());
        }
    }
    let size = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    Residuals {
        stationarity: r.stationarity / scale,
        gradient_sign: r.gradient_sign / scale,
        bounds: r.bounds / size,
        complementarity: r.complementarity / (scale * size),
    }
}

/// Solves `qp` from the active set `warm` (one flag per bounded entry; all
/// active, the origin, without one). Never panics on finite input; the
/// answer is [`Solution::certified`] or not.
pub fn solve(qp: &BoundQp<'_>, warm: Option<&[bool]>, settings: &Settings) -> Solution {
    let n = qp.linear.len();
    let bounded = n.saturating_sub(qp.free);
    let mut active: Vec<bool> = match warm {
        Some(w) if w.len() == bounded => w.to_vec(),
        _ => vec![true; bounded],
    };
    let max_diagonal = (0..n).map(|i| qp.hessian[(i, i)].abs()).fold(0.0, f64::max);
    let rho = settings.rho * max_diagonal.max(1e-300);
    let mut x = vec![0.0; n];
    let mut iterations = 0;
    // The residuals of the last iterate (each costs a product with P).
    let mut last: Option<Residuals> = None;
    for _ in 0..settings.max_outer {
        let anchor = x.clone();
        for _ in 0..settings.max_inner {
            iterations += 1;
            let Some(next) = solve_face(qp, &active, &anchor, rho) else {
                break;
            };
            x = next;
            let g = gradient(qp, &x);
            // Leave the bounds whose gradient (with the proximal term) is
            // negative; fix the entries that went below theirs.
            let mut changed = false;
            for (k, at_bound) in active.iter_mut().enumerate() {
                let i = qp.free + k;
                let gi = g[i] + rho * (x[i] - anchor[i]);
                let now = if *at_bound { gi >= 0.0 } else { x[i] <= 0.0 };
                if now != *at_bound {
                    *at_bound = now;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        // The iterate, projected on the bounds.
        for (k, &at_bound) in active.iter().enumerate() {
            let i = qp.free + k;
            if at_bound || x[i] < 0.0 {
                x[i] = 0.0;
            }
        }
        let now = residuals(qp, &x);
        last = Some(now);
        if now.certifies(settings.tolerance) {
            break;
        }
    }
    // Without any proximal iteration (max_outer = 0) the origin is judged.
    let residuals = last.unwrap_or_else(|| residuals(qp, &x));
    Solution {
        value: objective(qp, &x),
        certified: residuals.certifies(settings.tolerance),
        residuals,
        iterations,
        active,
        x,
    }
}

/// The minimizer of `f(x) + ρ/2‖x − anchor‖²` with the `active` bounds
/// fixed at 0 and the other bounds ignored; `None` when the system cannot
/// be factorized (not finite).
fn solve_face(qp: &BoundQp<'_>, active: &[bool], anchor: &[f64], rho: f64) -> Option<Vec<f64>> {
    let n = qp.linear.len();
    let face: Vec<usize> = (0..n)
        .filter(|&i| i < qp.free || !active[i - qp.free])
        .collect();
    let mut x = vec![0.0; n];
    if face.is_empty() {
        return Some(x);
    }
    let m = face.len();
    let system = DMatrix::from_fn(m, m, |a, b| {
        qp.hessian[(face[a], face[b])] + if a == b { rho } else { 0.0 }
    });
    let rhs = DVector::from_fn(m, |a, _| rho * anchor[face[a]] - qp.linear[face[a]]);
    let solution = system.cholesky()?.solve(&rhs);
    for (a, &i) in face.iter().enumerate() {
        x[i] = solution[a];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// `P x + c`.
fn gradient(qp: &BoundQp<'_>, x: &[f64]) -> Vec<f64> {
    let px = qp.hessian * DVector::from_column_slice(x);
    px.iter().zip(qp.linear).map(|(a, c)| a + c).collect()
}

/// `½ xᵀPx + cᵀx`.
pub fn objective(qp: &BoundQp<'_>, x: &[f64]) -> f64 {
    let v = DVector::from_column_slice(x);
    let px = qp.hessian * &v;
    0.5 * v.dot(&px) + qp.linear.iter().zip(x).map(|(c, x)| c * x).sum::<f64>()
}

/// `max(1, ‖c‖∞)`: what the residuals are relative to.
fn scale(qp: &BoundQp<'_>) -> f64 {
    qp.linear.iter().fold(1.0f64, |m, c| m.max(c.abs()))
}
