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
//! expressed in `z = Vᵀ c_f`; online, Clarabel solves the **dual** QP, whose
//! Hessian `K D⁻¹ Kᵀ` is data-only and has one row per constraint (≈300 at
//! the paper's size, against ≈475 free coordinates and a dense KKT system in
//! the primal); the primal optimum is recovered as `z = −D⁻¹(q + Kᵀ ν)`.
//! Strong duality holds for this convex QP, so this too is exact.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus as ClarabelStatus, SupportedConeT,
};
use nalgebra::DMatrix;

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

/// Row blocks of the stacked Hankel matrix, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Blocks {
    up: (usize, usize),
    wp: (usize, usize),
    wf: (usize, usize),
    yp: (usize, usize),
    uf: (usize, usize),
    yf: (usize, usize),
}

impl Blocks {
    fn new(d: Dims) -> Self {
        let (m, p, r) = (d.m(), d.p_w(), d.regions);
        let mut at = 0;
        let mut block = |len: usize| {
            let b = (at, at + len);
            at += len;
            b
        };
        Self {
            up: block(d.t_ini * m),
            wp: block(d.t_ini * p),
            wf: block(d.horizon * p),
            yp: block(d.t_ini * r),
            uf: block(d.horizon * m),
            yf: block(d.horizon * r),
        }
    }
    fn rows(&self) -> usize {
        self.yf.1
    }
    fn known(&self) -> usize {
        self.wf.1
    }
}

/// The stacked Hankel matrix `[U_p; W_p; W_f; Y_p; U_f; Y_f]` of the data,
/// one column per window of `T_ini + N` consecutive steps.
pub fn hankel(data: &[Sample], d: Dims) -> Result<DMatrix<f64>, DeepcError> {
    let depth = d.t_ini + d.horizon;
    if data.len() < depth {
        return Err(DeepcError::Shape(format!(
            "{} steps of data, fewer than T_ini + N = {depth}",
            data.len()
        )));
    }
    for s in data {
        if s.u.len() != d.m()
            || s.w_o.len() != d.regions
            || s.w_d.len() != d.regions
            || s.y.len() != d.regions
        {
            return Err(DeepcError::Shape(
                "a sample does not have R × R transfers and R of w^O, w^D, y".into(),
            ));
        }
        if s.u
            .iter()
            .chain(&s.w_o)
            .chain(&s.w_d)
            .chain(&s.y)
            .any(|x| !x.is_finite())
        {
            return Err(DeepcError::NonFinite("the collected data"));
        }
    }
    let b = Blocks::new(d);
    let cols = data.len() - depth + 1;
    let mut h = DMatrix::zeros(b.rows(), cols);
    let w: Vec<Vec<f64>> = data.iter().map(Sample::w_reduced).collect();
    let us: Vec<&[f64]> = data.iter().map(|s| s.u.as_slice()).collect();
    let ws: Vec<&[f64]> = w.iter().map(Vec::as_slice).collect();
    let ys: Vec<&[f64]> = data.iter().map(|s| s.y.as_slice()).collect();
    for j in 0..cols {
        fill(&mut h, b.up.0, j, &us, 0, d.t_ini);
        fill(&mut h, b.wp.0, j, &ws, 0, d.t_ini);
        fill(&mut h, b.wf.0, j, &ws, d.t_ini, d.horizon);
        fill(&mut h, b.yp.0, j, &ys, 0, d.t_ini);
        fill(&mut h, b.uf.0, j, &us, d.t_ini, d.horizon);
        fill(&mut h, b.yf.0, j, &ys, d.t_ini, d.horizon);
    }
    Ok(h)
}

/// Writes `steps` consecutive samples of `series` from `j + from` into column
/// `j`, starting at row `row`.
fn fill(
    h: &mut DMatrix<f64>,
    mut row: usize,
    j: usize,
    series: &[&[f64]],
    from: usize,
    steps: usize,
) {
    for sample in &series[j + from..j + from + steps] {
        for &x in *sample {
            h[(row, j)] = x;
            row += 1;
        }
    }
}

/// Relative size below which a row adds no coordinate (exactly dependent).
pub const DEPENDENT_TOLERANCE: f64 = 1e-10;

/// Rank of a matrix, by the Cholesky factorization of its Gram matrix in
/// row order ([`DEPENDENT_TOLERANCE`]): the number of rows that are not
/// combinations of earlier ones.
pub fn rank(matrix: &DMatrix<f64>) -> usize {
    let gram = matrix * matrix.transpose();
    ordered_cholesky(&gram).1.len()
}

/// Cholesky of a positive semi-definite matrix in row order: returns the
/// row-major factor (`n × n`, only the first `pivots.len()` columns used)
/// and the rows that introduced a coordinate.
fn ordered_cholesky(gram: &DMatrix<f64>) -> (Vec<f64>, Vec<usize>) {
    let rows = gram.nrows();
    let scale = (0..rows)
        .map(|i| gram[(i, i)])
        .fold(0.0, f64::max)
        .max(1e-300);
    let mut l = vec![0.0; rows * rows];
    let mut pivots: Vec<usize> = Vec::new();
    for i in 0..rows {
        for (k, &p) in pivots.iter().enumerate() {
            let dot: f64 = (0..k).map(|t| l[i * rows + t] * l[p * rows + t]).sum();
            l[i * rows + k] = (gram[(i, p)] - dot) / l[p * rows + k];
        }
        let k = pivots.len();
        let residual = gram[(i, i)] - (0..k).map(|t| l[i * rows + t].powi(2)).sum::<f64>();
        if residual > DEPENDENT_TOLERANCE * scale {
            l[i * rows + k] = residual.sqrt();
            pivots.push(i);
        }
    }
    (l, pivots)
}

/// The Hankel matrix of `col(u, w̃)` of depth `depth` (rows: the depth's
/// steps, each `R² + 2R − 1` entries), for the persistent-excitation check.
pub fn input_hankel(data: &[Sample], regions: usize, depth: usize) -> Option<DMatrix<f64>> {
    let per_step = regions * regions + 2 * regions - 1;
    if data.len() < depth || depth == 0 {
        return None;
    }
    let cols = data.len() - depth + 1;
    let series: Vec<Vec<f64>> = data
        .iter()
        .map(|s| {
            let mut v = s.u.clone();
            v.extend(s.w_reduced());
            v
        })
        .collect();
    if series.iter().any(|v| v.len() != per_step) {
        return None;
    }
    let refs: Vec<&[f64]> = series.iter().map(Vec::as_slice).collect();
    let mut h = DMatrix::zeros(per_step * depth, cols);
    for j in 0..cols {
        fill(&mut h, 0, j, &refs, 0, depth);
    }
    Some(h)
}

/// The offline part: the factor L and the data-only Hessian.
#[derive(Debug, Clone)]
pub struct Model {
    dims: Dims,
    weights: Weights,
    blocks: Blocks,
    /// Row-major `rows × rank`.
    l: Vec<f64>,
    rank: usize,
    /// For each coordinate of c, the row that introduced it.
    pivots: Vec<usize>,
    /// Coordinates fixed by the known rows.
    known_rank: usize,
    /// The Hessian over the free coordinates is `V D Vᵀ`; in `z = Vᵀ c_f`
    /// it is diagonal: `D`.
    eigenvalues: Vec<f64>,
    /// V (free × free).
    basis: DMatrix<f64>,
    /// K, the constraint matrix in z (row sums of the first step, then
    /// −u_f, then −y_f); data-only.
    constraints: DMatrix<f64>,
    /// Upper triangle of the dual Hessian `K D⁻¹ Kᵀ` (CSC); data-only.
    dual_hessian: CscMatrix<f64>,
    /// `−I` on the inequality multipliers (they are ≥ 0), CSC.
    dual_bounds: CscMatrix<f64>,
    /// Columns of the data's Hankel matrix.
    pub columns: usize,
}

/// The inputs of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Online {
    /// The last T_ini steps, oldest first (their u, w and y).
    pub past: Vec<Sample>,
    /// Forecast of w for the next N steps (w^O and w^D each; the identity is
    /// enforced by dropping the last w^D).
    pub forecast: Vec<(Vec<f64>, Vec<f64>)>,
    /// e^I_k: empty vehicles per region now.
    pub empty: Vec<f64>,
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Optimal.
    Solved,
    /// Optimal to reduced accuracy.
    AlmostSolved,
    /// No feasible plan.
    Infeasible,
    /// The time limit was hit.
    TimeLimit,
    /// Anything else.
    Failed,
}

impl Status {
    /// Whether the plan may be applied.
    pub fn is_usable(self) -> bool {
        matches!(self, Status::Solved | Status::AlmostSolved)
    }
}

/// The result of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// How it ended; when not usable, every vehicle stays.
    pub status: Status,
    /// u*_k for every step of the horizon (R × R each).
    pub optimum: Vec<Vec<f64>>,
    /// floor(u*_k) of the first step, R × R.
    pub transfers: Vec<f64>,
    /// θ_k, R × R, rows summing to 1.
    pub ratios: Vec<f64>,
    /// The objective value of the full problem.
    pub objective: f64,
    /// Predicted y for the horizon.
    pub predicted_y: Vec<Vec<f64>>,
    /// Free coordinates of the QP.
    pub free: usize,
}

impl Plan {
    /// A plan that keeps every vehicle where it is.
    pub fn stay(regions: usize, status: Status) -> Self {
        let identity = (0..regions * regions)
            .map(|k| if k / regions == k % regions { 1.0 } else { 0.0 })
            .collect();
        Self {
            status,
            optimum: Vec::new(),
            transfers: vec![0.0; regions * regions],
            ratios: identity,
            objective: 0.0,
            predicted_y: Vec::new(),
            free: 0,
        }
    }
}

impl Model {
    /// Builds the Hankel matrix of `data`, factorizes it and prepares the
    /// Hessian.
    pub fn new(data: &[Sample], dims: Dims, weights: Weights) -> Result<Self, DeepcError> {
        let r = dims.regions;
        if weights.q.len() != r || weights.r.len() != r * r {
            return Err(DeepcError::Shape(format!(
                "Q needs {r} entries and R needs {} entries",
                r * r
            )));
        }
        let h = hankel(data, dims)?;
        let blocks = Blocks::new(dims);
        let columns = h.ncols();
        let gram = &h * h.transpose();
        let rows = blocks.rows();
        let (l, pivots) = ordered_cholesky(&gram);
        let rank = pivots.len();
        // Compact to rows × rank.
        let mut compact = vec![0.0; rows * rank];
        for i in 0..rows {
            compact[i * rank..(i + 1) * rank].copy_from_slice(&l[i * rows..i * rows + rank]);
        }
        let known_rank = pivots.iter().filter(|&&p| p < blocks.known()).count();
        let free = rank - known_rank;
        // Hessian 2(λ_g I + λ_y A_pᵀ A_p) over the free coordinates.
        let mut hess = DMatrix::<f64>::identity(free, free) * (2.0 * weights.lambda_g);
        for row in blocks.yp.0..blocks.yp.1 {
            let a = &compact[row * rank + known_rank..(row + 1) * rank];
            for x in 0..free {
                if a[x] == 0.0 {
                    continue;
                }
                for z in x..free {
                    hess[(x, z)] += 2.0 * weights.lambda_y * a[x] * a[z];
                }
            }
        }
        // hess holds the upper triangle: mirror it, then diagonalize.
        for x in 0..free {
            for z in 0..x {
                hess[(x, z)] = hess[(z, x)];
            }
        }
        // (nalgebra cannot diagonalize an empty matrix: degenerate data.)
        let (basis, eigenvalues) = if free == 0 {
            (DMatrix::zeros(0, 0), Vec::new())
        } else {
            let eigen = hess.symmetric_eigen();
            (
                eigen.eigenvectors,
                eigen.eigenvalues.iter().copied().collect(),
            )
        };
        // Constraint rows over c_f, then times V.
        let mut rows_cf = Vec::new();
        for i in 0..r {
            let mut coefs = vec![0.0; free];
            for j in 0..r {
                let row = blocks.uf.0 + i * r + j;
                for (c, a) in coefs
                    .iter_mut()
                    .zip(&compact[row * rank + known_rank..(row + 1) * rank])
                {
                    *c += a;
                }
            }
            rows_cf.push(coefs);
        }
        for row in (blocks.uf.0..blocks.uf.1).chain(blocks.yf.0..blocks.yf.1) {
            rows_cf.push(
                compact[row * rank + known_rank..(row + 1) * rank]
                    .iter()
                    .map(|a| -a)
                    .collect(),
            );
        }
        let a_cf = DMatrix::from_fn(rows_cf.len(), free, |i, j| rows_cf[i][j]);
        let constraints = &a_cf * &basis;
        // The dual QP: its Hessian K D⁻¹ Kᵀ is small (constraints × constraints).
        let scaled = DMatrix::from_fn(constraints.nrows(), free, |i, j| {
            constraints[(i, j)] / eigenvalues[j]
        });
        let dual_hessian = upper_csc(&(&scaled * constraints.transpose()));
        let n_c = constraints.nrows();
        let inequalities = n_c - r;
        let dual_bounds = CscMatrix::new_from_triplets(
            inequalities,
            n_c,
            (0..inequalities).collect(),
            (r..n_c).collect(),
            vec![-1.0; inequalities],
        );
        Ok(Self {
            dims,
            weights,
            blocks,
            l: compact,
            rank,
            pivots,
            known_rank,
            eigenvalues,
            basis,
            constraints,
            dual_hessian,
            dual_bounds,
            columns,
        })
    }

    /// Rank of the stacked Hankel matrix.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Free coordinates of the online QP.
    pub fn free(&self) -> usize {
        self.rank - self.known_rank
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.l[i * self.rank..(i + 1) * self.rank]
    }

    /// Solves for the plan of this step. Never panics: bad inputs give a
    /// plan with a failed status that keeps every vehicle where it is.
    pub fn solve(&self, online: &Online, time_limit_s: f64) -> Plan {
        let d = self.dims;
        let r = d.regions;
        let m = d.m();
        if online.past.len() != d.t_ini
            || online.forecast.len() != d.horizon
            || online.empty.len() != r
        {
            return Plan::stay(r, Status::Failed);
        }
        // The known right-hand side, in row order.
        let mut b = Vec::with_capacity(self.blocks.known());
        for s in &online.past {
            b.extend_from_slice(&s.u);
        }
        for s in &online.past {
            b.extend(s.w_reduced());
        }
        for (wo, wd) in &online.forecast {
            if wo.len() != r || wd.len() != r {
                return Plan::stay(r, Status::Failed);
            }
            b.extend_from_slice(wo);
            b.extend_from_slice(&wd[..r - 1]);
        }
        let y_ini: Vec<f64> = online
            .past
            .iter()
            .flat_map(|s| s.y.iter().copied())
            .collect();
        if b.len() != self.blocks.known()
            || b.iter()
                .chain(&y_ini)
                .chain(&online.empty)
                .any(|x| !x.is_finite())
            || online
                .past
                .iter()
                .any(|s| s.u.len() != m || s.y.len() != r || s.w_o.len() != r || s.w_d.len() != r)
        {
            return Plan::stay(r, Status::Failed);
        }
        // Forward substitution for the known coordinates; dependent known
        // rows must agree.
        let kr = self.known_rank;
        let mut ck = vec![0.0; kr];
        let mut next = 0;
        for (i, &bi) in b.iter().enumerate() {
            let row = self.row(i);
            let dot: f64 = (0..next).map(|t| row[t] * ck[t]).sum();
            if next < kr && self.pivots[next] == i {
                ck[next] = (bi - dot) / row[next];
                next += 1;
            } else if (bi - dot).abs() > 1e-6 * (bi.abs() + 1.0) {
                return Plan::stay(r, Status::Infeasible);
            }
        }
        let free = self.free();
        let split = |i: usize| -> (f64, &[f64]) {
            let row = self.row(i);
            let fixed: f64 = row[..kr].iter().zip(&ck).map(|(a, c)| a * c).sum();
            (fixed, &row[kr..])
        };
        // Linear term and constants.
        let mut q = vec![0.0; free];
        let mut constant = self.weights.lambda_g * ck.iter().map(|c| c * c).sum::<f64>();
        let mut add = |coef: f64, i: usize, q: &mut Vec<f64>| {
            let (fixed, a) = split(i);
            constant += coef * fixed;
            for (qx, ax) in q.iter_mut().zip(a) {
                *qx += coef * ax;
            }
        };
        for step in 0..d.horizon {
            for c in 0..m {
                add(self.weights.r[c], self.blocks.uf.0 + step * m + c, &mut q);
            }
            for c in 0..r {
                add(
                    -self.weights.alpha * self.weights.q[c],
                    self.blocks.yf.0 + step * r + c,
                    &mut q,
                );
            }
        }
        for (k, &yi) in y_ini.iter().enumerate() {
            let (fixed, a) = split(self.blocks.yp.0 + k);
            let residual = fixed - yi;
            constant += self.weights.lambda_y * residual * residual;
            for (qx, ax) in q.iter_mut().zip(a) {
                *qx += 2.0 * self.weights.lambda_y * residual * ax;
            }
        }
        // Constraints: first-step row sums (zero cone), u ≥ 0 and y ≥ 0;
        // their matrix is data-only, only the right-hand side is new.
        let mut rhs = Vec::with_capacity(self.constraints.nrows());
        for i in 0..r {
            let fixed_sum: f64 = (0..r).map(|j| split(self.blocks.uf.0 + i * r + j).0).sum();
            rhs.push(online.empty[i] - fixed_sum);
        }
        let equalities = rhs.len();
        for i in (self.blocks.uf.0..self.blocks.uf.1).chain(self.blocks.yf.0..self.blocks.yf.1) {
            rhs.push(split(i).0);
        }
        // The linear term in z.
        let q_z: Vec<f64> = (0..free)
            .map(|k| (0..free).map(|x| self.basis[(x, k)] * q[x]).sum())
            .collect();
        // Solved through its dual, exact for this convex QP (strong
        // duality) and much smaller: with ν = (μ, λ), λ ≥ 0,
        //   min ½ νᵀ K D⁻¹ Kᵀ ν + (K D⁻¹ q + b)ᵀ ν,   z = −D⁻¹ (q + Kᵀ ν),
        // and the primal optimum is minus the dual one, less ½ qᵀ D⁻¹ q.
        let n_c = rhs.len();
        let q_scaled: Vec<f64> = q_z
            .iter()
            .zip(&self.eigenvalues)
            .map(|(q, d)| q / d)
            .collect();
        let dual_linear: Vec<f64> = (0..n_c)
            .map(|i| {
                (0..free)
                    .map(|k| self.constraints[(i, k)] * q_scaled[k])
                    .sum::<f64>()
                    + rhs[i]
            })
            .collect();
        let cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(n_c - equalities)];
        let Ok(settings) = DefaultSettingsBuilder::default()
            .verbose(false)
            .time_limit(time_limit_s)
            .build()
        else {
            return Plan::stay(r, Status::Failed);
        };
        let zeros = vec![0.0; n_c - equalities];
        let Ok(mut solver) = DefaultSolver::new(
            &self.dual_hessian,
            &dual_linear,
            &self.dual_bounds,
            &zeros,
            &cones,
            settings,
        ) else {
            return Plan::stay(r, Status::Failed);
        };
        solver.solve();
        let status = match solver.solution.status {
            ClarabelStatus::Solved => Status::Solved,
            ClarabelStatus::AlmostSolved => Status::AlmostSolved,
            // An unbounded dual is an infeasible primal.
            ClarabelStatus::PrimalInfeasible
            | ClarabelStatus::DualInfeasible
            | ClarabelStatus::AlmostPrimalInfeasible
            | ClarabelStatus::AlmostDualInfeasible => Status::Infeasible,
            ClarabelStatus::MaxTime => Status::TimeLimit,
            _ => Status::Failed,
        };
        if !status.is_usable() {
            return Plan::stay(r, status);
        }
        let nu = &solver.solution.x;
        let z: Vec<f64> = (0..free)
            .map(|k| {
                -(q_z[k]
                    + (0..n_c)
                        .map(|i| self.constraints[(i, k)] * nu[i])
                        .sum::<f64>())
                    / self.eigenvalues[k]
            })
            .collect();
        let quadratic: f64 = q_z.iter().zip(&q_scaled).map(|(q, s)| q * s).sum();
        let primal_value = -(solver.solution.obj_val + 0.5 * quadratic);
        let cf: Vec<f64> = (0..free)
            .map(|x| (0..free).map(|k| self.basis[(x, k)] * z[k]).sum())
            .collect();
        let value = |i: usize| -> f64 {
            let (fixed, a) = split(i);
            fixed + a.iter().zip(&cf).map(|(x, c)| x * c).sum::<f64>()
        };
        let optimum: Vec<Vec<f64>> = (0..d.horizon)
            .map(|s| {
                (0..m)
                    .map(|c| value(self.blocks.uf.0 + s * m + c).max(0.0))
                    .collect()
            })
            .collect();
        let predicted_y = (0..d.horizon)
            .map(|s| {
                (0..r)
                    .map(|c| value(self.blocks.yf.0 + s * r + c).max(0.0))
                    .collect()
            })
            .collect();
        let objective = primal_value + constant;
        if !objective.is_finite() || optimum.iter().flatten().any(|x| !x.is_finite()) {
            return Plan::stay(r, Status::Failed);
        }
        let transfers = optimum[0].iter().map(|x| (x + 1e-9).floor()).collect();
        let ratios = ratios(&optimum, r);
        Plan {
            status,
            transfers,
            ratios,
            objective,
            predicted_y,
            optimum,
            free,
        }
    }
}

/// θ from the continuous optimum: each row of the first step normalized; a
/// row that is zero (no empty vehicle in I now) takes the first later step
/// whose row is not, and staying if none is.
pub fn ratios(optimum: &[Vec<f64>], r: usize) -> Vec<f64> {
    let mut theta = vec![0.0; r * r];
    for i in 0..r {
        let row = optimum
            .iter()
            .map(|u| &u[i * r..(i + 1) * r])
            .find(|row| row.iter().sum::<f64>() > 1e-9);
        match row {
            Some(row) => {
                let sum: f64 = row.iter().sum();
                for j in 0..r {
                    theta[i * r + j] = row[j] / sum;
                }
            }
            None => theta[i * r + i] = 1.0,
        }
    }
    theta
}

/// The upper triangle of a dense symmetric matrix, as CSC.
fn upper_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let n = m.nrows();
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            let v = m[(i, j)];
            if v != 0.0 {
                rows.push(i);
                cols.push(j);
                vals.push(v);
            }
        }
    }
    CscMatrix::new_from_triplets(n, n, rows, cols, vals)
}
