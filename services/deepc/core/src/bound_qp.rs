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
//! otherwise. A warm start is the previous solution's active set, and a
//! [`Workspace`] keeps the factor of the last face system: the Hessian does
//! not change from one solve to the next, so when the face is the same the
//! factor is reused, and when a few entries join or leave it the factor is
//! updated column by column (O(m²) each) instead of factorized again.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use crate::kernel::{axpy, dot};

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
    /// The gradient `Px + c` at the point (for the DeePC dual, its bounded
    /// entries are the primal's constrained values: the plan).
    pub gradient: Vec<f64>,
    /// Faces factorized from scratch.
    pub factorizations: usize,
    /// Columns added to or removed from a kept factor.
    pub updates: usize,
}

/// The KKT residuals of `x` for `qp`.
pub fn residuals(qp: &BoundQp<'_>, x: &[f64]) -> Residuals {
    residuals_at(qp, x, &gradient(qp, x))
}

/// The KKT residuals of `x`, whose gradient is `g`.
fn residuals_at(qp: &BoundQp<'_>, x: &[f64], g: &[f64]) -> Residuals {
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
    // NaN compares false in `max`: carry it through explicitly.
    if g.iter().chain(x).any(|v| !v.is_finite()) {
        r.stationarity = f64::NAN;
    }
    let size = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    Residuals {
        stationarity: r.stationarity / scale,
        gradient_sign: r.gradient_sign / scale,
        bounds: r.bounds / size,
        complementarity: r.complementarity / (scale * size),
    }
}

/// What a solve keeps for the next one on the same Hessian: the face of
/// the last linear system and its Cholesky factor.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    /// The diagonal of the Hessian (and ρ) the factor was made for: a
    /// workspace handed another Hessian starts again.
    fingerprint: Vec<f64>,
    /// The face (sorted entries) of `factor`.
    face: Vec<usize>,
    /// The Cholesky factor of `P_FF + ρI` on `face`.
    factor: Option<Cholesky<f64, Dyn>>,
}

/// Faces that differ by more entries than this are factorized again
/// rather than updated (each update costs about `m²`, a factorization
/// `m³/3`).
const MOST_UPDATES: usize = 12;

impl Workspace {
    /// The factor of `P_FF + ρI` on `face` (sorted), kept, updated or
    /// made; `None` when it cannot be (the system is not positive
    /// definite or not finite).
    fn factor(
        &mut self,
        qp: &BoundQp<'_>,
        face: &[usize],
        rho: f64,
        counts: &mut (usize, usize),
    ) -> Option<&Cholesky<f64, Dyn>> {
        let n = qp.linear.len();
        let fingerprint_matches = self.fingerprint.len() == n + 1
            && self.fingerprint[n] == rho
            && (0..n).all(|i| self.fingerprint[i] == qp.hessian[(i, i)]);
        if !fingerprint_matches {
            self.fingerprint = (0..n).map(|i| qp.hessian[(i, i)]).collect();
            self.fingerprint.push(rho);
            self.factor = None;
        }
        if self.factor.is_none() || self.face != face {
            let leaving = self.face.iter().filter(|i| face.binary_search(i).is_err());
            let joining = face.iter().filter(|i| self.face.binary_search(i).is_err());
            let changes = leaving.count() + joining.count();
            let updated = match self.factor.take() {
                Some(factor) if changes <= MOST_UPDATES && !face.is_empty() => {
                    counts.1 += changes;
                    self.updated(qp, factor, face, rho)
                }
                _ => None,
            };
            self.factor = match updated {
                Some(factor) => Some(factor),
                None => {
                    counts.0 += 1;
                    factorize(qp, face, rho)
                }
            };
            self.face = face.to_vec();
        }
        self.factor.as_ref()
    }

    /// `factor` (of `self.face`) turned into the factor of `face` by
    /// removing the columns that leave and inserting those that join;
    /// `None` when a step loses positive definiteness.
    fn updated(
        &self,
        qp: &BoundQp<'_>,
        mut factor: Cholesky<f64, Dyn>,
        face: &[usize],
        rho: f64,
    ) -> Option<Cholesky<f64, Dyn>> {
        let mut current = self.face.clone();
        // Remove from the last position down, so earlier positions hold.
        for position in (0..current.len()).rev() {
            if face.binary_search(&current[position]).is_err() {
                if current.len() == 1 {
                    return None;
                }
                factor = factor.remove_column(position);
                current.remove(position);
            }
        }
        for &entry in face {
            let Err(position) = current.binary_search(&entry) else {
                continue;
            };
            current.insert(position, entry);
            let column = DVector::from_fn(current.len(), |a, _| {
                qp.hessian[(current[a], entry)] + if a == position { rho } else { 0.0 }
            });
            factor = factor.insert_column(position, column);
            // A diagonal entry that is 0 or NaN (the system is no longer
            // positive definite) would poison every later step.
            let pivot = factor.l_dirty()[(position, position)];
            if !(pivot.is_finite() && pivot > 0.0) {
                return None;
            }
        }
        let l = factor.l_dirty();
        (0..l.nrows())
            .all(|i| l[(i, i)].is_finite() && l[(i, i)] > 0.0)
            .then_some(factor)
    }
}

/// The Cholesky factor of `P_FF + ρI` on `face`, made from scratch.
fn factorize(qp: &BoundQp<'_>, face: &[usize], rho: f64) -> Option<Cholesky<f64, Dyn>> {
    let m = face.len();
    let system = DMatrix::from_fn(m, m, |a, b| {
        qp.hessian[(face[a], face[b])] + if a == b { rho } else { 0.0 }
    });
    system.cholesky()
}

/// Solves `qp` from the active set `warm` (one flag per bounded entry; all
/// active, the origin, without one). Never panics on finite input; the
/// answer is [`Solution::certified`] or not.
pub fn solve(qp: &BoundQp<'_>, warm: Option<&[bool]>, settings: &Settings) -> Solution {
    solve_in(qp, warm, settings, &mut Workspace::default())
}

/// As [`solve`], keeping the last face's factor in `workspace` (which
/// belongs to this Hessian; handed another, it starts again).
pub fn solve_in(
    qp: &BoundQp<'_>,
    warm: Option<&[bool]>,
    settings: &Settings,
    workspace: &mut Workspace,
) -> Solution {
    let n = qp.linear.len();
    let bounded = n.saturating_sub(qp.free);
    let mut active: Vec<bool> = match warm {
        Some(w) if w.len() == bounded => w.to_vec(),
        _ => vec![true; bounded],
    };
    let max_diagonal = (0..n).map(|i| qp.hessian[(i, i)].abs()).fold(0.0, f64::max);
    let rho = settings.rho * max_diagonal.max(1e-300);
    let mut x = vec![0.0; n];
    let mut g = qp.linear.to_vec();
    let mut iterations = 0;
    let mut counts = (0, 0);
    // The residuals of the last iterate.
    let mut last: Option<Residuals> = None;
    for _ in 0..settings.max_outer {
        let anchor = x.clone();
        for _ in 0..settings.max_inner {
            iterations += 1;
            let face: Vec<usize> = (0..n)
                .filter(|&i| i < qp.free || !active[i - qp.free])
                .collect();
            let Some(next) = solve_face(qp, &face, &anchor, rho, workspace, &mut counts) else {
                break;
            };
            x = next;
            g = gradient_on(qp, &x, &face);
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
        let mut projected = false;
        for (k, &at_bound) in active.iter().enumerate() {
            let i = qp.free + k;
            if (at_bound || x[i] < 0.0) && x[i] != 0.0 {
                x[i] = 0.0;
                projected = true;
            }
        }
        if projected {
            g = gradient(qp, &x);
        }
        let now = residuals_at(qp, &x, &g);
        last = Some(now);
        if now.certifies(settings.tolerance) {
            break;
        }
    }
    // Without any proximal iteration (max_outer = 0) the origin is judged.
    let residuals = last.unwrap_or_else(|| residuals_at(qp, &x, &g));
    Solution {
        // ½ xᵀPx + cᵀx = ½ xᵀ(g + c).
        value: 0.5
            * x.iter()
                .zip(&g)
                .zip(qp.linear)
                .map(|((x, g), c)| x * (g + c))
                .sum::<f64>(),
        certified: residuals.certifies(settings.tolerance),
        residuals,
        iterations,
        active,
        gradient: g,
        factorizations: counts.0,
        updates: counts.1,
        x,
    }
}

/// The minimizer of `f(x) + ρ/2‖x − anchor‖²` with the entries off `face`
/// fixed at 0 and the bounds ignored; `None` when the system cannot be
/// factorized (not finite, or not positive definite).
fn solve_face(
    qp: &BoundQp<'_>,
    face: &[usize],
    anchor: &[f64],
    rho: f64,
    workspace: &mut Workspace,
    counts: &mut (usize, usize),
) -> Option<Vec<f64>> {
    let mut x = vec![0.0; qp.linear.len()];
    if face.is_empty() {
        return Some(x);
    }
    let factor = workspace.factor(qp, face, rho, counts)?;
    let rhs = DVector::from_fn(face.len(), |a, _| {
        rho * anchor[face[a]] - qp.linear[face[a]]
    });
    let solution = factor.solve(&rhs);
    for (a, &i) in face.iter().enumerate() {
        x[i] = solution[a];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// `P x + c` for an `x` that is 0 off `face`: a sum of `face`'s columns.
fn gradient_on(qp: &BoundQp<'_>, x: &[f64], face: &[usize]) -> Vec<f64> {
    let mut g = qp.linear.to_vec();
    for &j in face {
        if x[j] != 0.0 {
            axpy(x[j], qp.hessian.column(j).as_slice(), &mut g);
        }
    }
    g
}

/// `P x + c`.
fn gradient(qp: &BoundQp<'_>, x: &[f64]) -> Vec<f64> {
    let face: Vec<usize> = (0..x.len()).filter(|&j| x[j] != 0.0).collect();
    gradient_on(qp, x, &face)
}

/// `½ xᵀPx + cᵀx`.
pub fn objective(qp: &BoundQp<'_>, x: &[f64]) -> f64 {
    let g = gradient(qp, x);
    0.5 * dot(x, &g) + 0.5 * dot(x, qp.linear)
}

/// `max(1, ‖c‖∞)`: what the residuals are relative to.
fn scale(qp: &BoundQp<'_>) -> f64 {
    qp.linear.iter().fold(1.0f64, |m, c| m.max(c.abs()))
}
