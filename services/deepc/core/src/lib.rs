//! Data-enabled predictive control (DeePC) of inter-region vehicle transfers
//! (paper section III), solved exactly in reduced form.
//!
//! Signals per upper step k: `u_k ∈ R^{R²}` (vehicles sent from I to J,
//! `u^{II}` = staying), `w_k = (w^O_k, w^D_k)` (requests by origin and by
//! destination region), `y_k ∈ R^R` (answered requests by origin region).
//! Because `Σ_I w^{O,I}_k = Σ_I w^{D,I}_k` always, the last destination
//! coordinate is redundant and is **dropped** (`w̃_k ∈ R^{2R−1}`): the Hankel
//! matrices then have no structural rank deficiency and a forecast can never
//! contradict the identity.
//!
//! The problem (paper eq. "deepc"): minimize
//! `Σ_i (−α Q·y_{k+i} + R·u_{k+i}) + λ_g‖g‖² + λ_y‖σ_y‖²` subject to
//! `U_p g = u_ini`, `W_p g = w̃_ini`, `W_f g = ŵ`, `Y_p g = y_ini + σ_y`,
//! `Σ_J u^{IJ}_k = e^I_k` (the first step only: later steps have no measured
//! `e`; the data's own `u` carry their row sums, so the prediction stays
//! consistent without inventing them), `u_f = U_f g ≥ 0`, `y_f = Y_f g ≥ 0`.
//!
//! **Exact reduction.** Everything but `λ_g‖g‖²` depends on g only through
//! `H g`, with H the stacked Hankel matrix; a component of g in the null space
//! of H only adds to `‖g‖²`, so the optimum lies in the row space of H. With
//! `H = L Q` (Q orthonormal rows, L lower-trapezoidal, rows ordered known
//! first: `U_p, W_p, W_f, Y_p, U_f, Y_f`) and `g = Qᵀ c`: `H g = L c`,
//! `‖g‖ = ‖c‖`. The known rows fix the leading coordinates of c by forward
//! substitution; the rest (a few hundred) are free, and the QP over them has
//! the data-only Hessian `2(λ_g I + λ_y L_{Yp}ᵀ L_{Yp})`. L comes from the
//! Cholesky factor of `H Hᵀ`, computed in row order with exactly dependent
//! rows kept as combinations of the earlier ones (they add no coordinate);
//! nothing is truncated, so the reduction is exact.
//!
//! **Fast solve.** Offline, the Hessian is diagonalized (`V D Vᵀ`) and the
//! constraint matrix `K` (first-step row sums, `u_f ≥ 0`, `y_f ≥ 0`) is
//! expressed in `z = Vᵀ c_f`; the QP is solved through its **dual**, whose
//! Hessian `K D⁻¹ Kᵀ` is data-only and has one row per constraint (≈300 at
//! the paper's size, against ≈475 free coordinates and a dense KKT system in
//! the primal); the primal optimum is recovered as `z = −D⁻¹(q + Kᵀ ν)`.
//! Strong duality holds for this convex QP, so this too is exact.
//! [`Model::solve`] solves the dual with Clarabel (the reference);
//! [`Model::solve_fast`] composes the whole online chain into one product
//! offline and solves the dual with the certified active-set method of
//! [`bound_qp`], warm-started from the step before, falling back to
//! Clarabel whenever its answer is not certified (docs/deepc.md, "The fast
//! solver").
//!
//! The code is split by job: `hankel` (the Hankel matrices and the rank),
//! `model` (the offline factorization, [`Model::new`]), `plan` (what a solve
//! takes and gives: [`Online`], [`Plan`]), `solve` (the Clarabel path,
//! [`Model::solve`]), `fast_path` ([`Model::solve_fast`]), [`bound_qp`] (the
//! active-set method) and `kernel` (its dense kernels). Everything public
//! is re-exported here, at the crate's root.

pub mod bound_qp;
mod fast_path;
mod hankel;
mod kernel;
mod model;
mod online_data;
mod plan;
mod solve;

pub use fast_path::{DualQp, WarmStart};
pub use hankel::{DEPENDENT_TOLERANCE, hankel, input_hankel, rank};
pub use model::Model;
pub use plan::{Online, Plan, SolveStatus, ratios};

/// What is added to a solved `u*` before it is floored into whole
/// vehicles: more than either solver's error on an optimum that is a whole
/// number (a region whose vehicles all stay has `u^II = e^I` exactly, a
/// transfer at its bound is 0; at its default tolerance Clarabel's answer
/// is off by up to a few 1e-5, the active-set method's by ~1e-8), so that
/// both solvers send the same vehicles, and far less than a vehicle.
pub const TRANSFER_ROUNDING: f64 = 1e-4;

/// Whole vehicles of a planned transfer `u*`: `floor(u* + TRANSFER_ROUNDING)`.
pub fn whole_vehicles(u: f64) -> f64 {
    (u + TRANSFER_ROUNDING).floor()
}

/// Why a model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeepcError {
    /// Dimensions do not fit.
    #[error("{0}")]
    Shape(String),
    /// A number is not finite.
    #[error("the data holds a non-finite number in {0}")]
    NonFinite(&'static str),
}

/// Sizes of the problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Regions R.
    pub regions: usize,
    /// Past steps T_ini.
    pub t_ini: usize,
    /// Horizon N.
    pub horizon: usize,
}

impl Dims {
    /// Entries of u per step (R²).
    pub fn m(&self) -> usize {
        self.regions * self.regions
    }
    /// Entries of w̃ per step (2R − 1).
    pub fn p_w(&self) -> usize {
        2 * self.regions - 1
    }
}

/// One step of recorded signals.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// u, row-major R × R.
    pub u: Vec<f64>,
    /// w^O, R.
    pub w_o: Vec<f64>,
    /// w^D, R.
    pub w_d: Vec<f64>,
    /// y, R.
    pub y: Vec<f64>,
}

impl Sample {
    /// w̃ = (w^O, w^D without its last entry).
    pub fn w_reduced(&self) -> Vec<f64> {
        let mut w = self.w_o.clone();
        w.extend_from_slice(&self.w_d[..self.w_d.len().saturating_sub(1)]);
        w
    }
}

/// The cost of the objective.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// α.
    pub alpha: f64,
    /// Q (R).
    pub q: Vec<f64>,
    /// R = L^IJ (R × R row-major), km.
    pub r: Vec<f64>,
    /// λ_g.
    pub lambda_g: f64,
    /// λ_y.
    pub lambda_y: f64,
}
