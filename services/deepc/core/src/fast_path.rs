//! The fast online path, [`Model::solve_fast`]: everything the dual needs
//! is affine in the step's inputs, so the chain of the Clarabel path
//! (forward substitution for `c_k`, the objective's linear term, the
//! constraints' right-hand side, the dual's linear term) is composed
//! offline into one matrix, and a solve is
//!
//! 1. `linear = l₀ + M (b_piv, y_ini) + (e, 0)`: one matrix–vector product
//!    (`n_c × (known rank + T_ini R)`);
//! 2. the dual by the active-set method of [`crate::bound_qp`], warm-started
//!    from the previous step's active set and face factor;
//! 3. the plan read off the dual's gradient: at the dual optimum ν,
//!    `Pν + linear = rhs − Kz`, whose bounded entries are exactly the
//!    primal's `u_f` and `y_f` (and whose free entries are the row-sum
//!    residuals, 0 at the optimum) — nothing to recover;
//! 4. the objective's value, which needs `c_k` itself (its constant
//!    `λ_g‖c_k‖² + λ_y‖Y_p,k c_k − y_ini‖² + costᵀ c_k`): one forward
//!    substitution over the packed pivot rows and two small products.
//!
//! When the dual's answer is not certified optimal, the step is solved by
//! the Clarabel path, [`Model::solve`], whose plan is returned as it is.

use nalgebra::DMatrix;

use crate::bound_qp::{self, BoundQp};
use crate::kernel::{PackedLower, RowMajor, dot};
use crate::online_data::OnlineData;
use crate::{Model, Online, Plan, SolveStatus};

/// The state the active-set solver carries from one upper step to the
/// next (its warm start), and what its last solve did. It belongs to one
/// [`Model`]: handed another, it starts again.
#[derive(Debug, Clone, Default)]
pub struct WarmStart {
    /// The active set of the last certified solve.
    pub active: Option<Vec<bool>>,
    /// The last face system's factor.
    pub workspace: crate::bound_qp::Workspace,
    /// Linear systems the last solve needed.
    pub iterations: usize,
    /// Of those, the ones factorized from scratch (the others reused or
    /// updated the factor of the step before).
    pub factorizations: usize,
    /// Whether the last solve fell back to Clarabel (not certified).
    pub fell_back: bool,
    /// The active-set method's settings (its tolerance, its limits).
    pub settings: crate::bound_qp::Settings,
}

/// The composed maps of the fast path (data-only, made once).
#[derive(Debug, Clone, Default)]
pub(crate) struct FastData {
    /// `M`: the dual's linear term per unit of `(b_piv, y_ini)`, one row per
    /// constraint.
    linear_map: RowMajor,
    /// `l₀`: the dual's linear term at zero input.
    linear_offset: Vec<f64>,
    /// The known rows that are combinations of the pivot rows, as maps of
    /// `b_piv`: each must reproduce its own value (else the step is
    /// infeasible).
    dependent_map: RowMajor,
    /// The pivot rows of L over the known coordinates (`b_piv = L_kk c_k`).
    pivot_rows: PackedLower,
    /// `Y_p`'s rows over the known coordinates.
    past_y_known: RowMajor,
    /// The future rows' cost through the known coordinates.
    cost_known: Vec<f64>,
    /// `q_z = Vᵀ q` at a zero slack.
    qz_offset: Vec<f64>,
    /// `q_z` per unit of the slack's residual `Y_p,k c_k − y_ini`.
    qz_map: RowMajor,
}

impl FastData {
    /// Composes the maps from the blocks of L (`online`), the constraints
    /// in z (`constraints`, `n_c × free`), the eigenbasis V and the
    /// eigenvalues D of the Hessian, and `λ_y`. `None` when the pivot rows
    /// are singular (they never are: the ordered Cholesky keeps only
    /// independent rows).
    pub fn new(
        online: &OnlineData,
        constraints: &DMatrix<f64>,
        basis: &DMatrix<f64>,
        eigenvalues: &nalgebra::DVector<f64>,
        lambda_y: f64,
        regions: usize,
    ) -> Option<Self> {
        let known_rank = online.pivot_rows.nrows();
        let past = online.past_y_known.nrows();
        let n_c = constraints.nrows();
        // G = K D⁻¹ Vᵀ: the dual's linear term per unit of q.
        let scaled = DMatrix::from_fn(n_c, constraints.ncols(), |i, j| {
            constraints[(i, j)] / eigenvalues[j]
        });
        let g = &scaled * basis.transpose();
        // Per unit of the slack's residual: 2 λ_y G Y_p,fᵀ.
        let g_residual = (&g * online.past_y_free.transpose()) * (2.0 * lambda_y);
        // Per unit of c_k: through the residual, then the right-hand side
        // (minus the first step's row sums, then the future rows).
        let mut per_ck = &g_residual * &online.past_y_known;
        for i in 0..n_c {
            for j in 0..known_rank {
                per_ck[(i, j)] += if i < regions {
                    -(0..regions)
                        .map(|k| online.future_known[(i * regions + k, j)])
                        .sum::<f64>()
                } else {
                    online.future_known[(i - regions, j)]
                };
            }
        }
        // Per unit of b_piv: (per_ck) L_kk⁻¹, i.e. L_kk⁻ᵀ per_ckᵀ.
        let per_b = online
            .pivot_rows
            .tr_solve_lower_triangular(&per_ck.transpose())?;
        let linear_map = RowMajor::from_fn(n_c, known_rank + past, |i, j| {
            if j < known_rank {
                per_b[(j, i)]
            } else {
                -g_residual[(i, j - known_rank)]
            }
        });
        let dependent = online
            .pivot_rows
            .tr_solve_lower_triangular(&online.dependent_rows.transpose())?;
        let qz_map = basis.tr_mul(&online.past_y_free.transpose()) * (2.0 * lambda_y);
        Some(Self {
            linear_map,
            linear_offset: (&g * &online.cost_free).iter().copied().collect(),
            dependent_map: RowMajor::from_fn(dependent.ncols(), known_rank, |i, j| {
                dependent[(j, i)]
            }),
            pivot_rows: PackedLower::from_fn(known_rank, |i, j| online.pivot_rows[(i, j)]),
            past_y_known: RowMajor::from_fn(past, known_rank, |i, j| online.past_y_known[(i, j)]),
            cost_known: online.cost_known.iter().copied().collect(),
            qz_offset: basis.tr_mul(&online.cost_free).iter().copied().collect(),
            qz_map: RowMajor::from_fn(qz_map.nrows(), qz_map.ncols(), |i, j| qz_map[(i, j)]),
        })
    }
}

/// The dual QP of one step, as the fast path solves it:
/// `min ½ νᵀPν + linearᵀν` with the first `free` entries of ν free (the
/// first step's row sums) and the others `≥ 0` (the bounds `u_f ≥ 0`,
/// `y_f ≥ 0`). P is data-only, the same for every step of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct DualQp<'a> {
    /// P (`n × n`, positive semidefinite, singular: docs/deepc.md).
    pub hessian: &'a DMatrix<f64>,
    /// This step's linear term.
    pub linear: Vec<f64>,
    /// Entries without a bound.
    pub free: usize,
}

/// The step's dual, and what the objective needs of its inputs.
struct StepDual {
    /// The dual's linear term.
    linear: Vec<f64>,
    /// `(b_piv, y_ini)`.
    input: Vec<f64>,
}

impl Model {
    /// As [`solve`](Self::solve), by the fast path (the module
    /// documentation): the dual solved by the active-set method of
    /// [`crate::bound_qp`] from `warm` (updated), with the Clarabel path as
    /// the fallback whenever the answer is not certified optimal.
    pub fn solve_fast(&self, online: &Online, time_limit_s: f64, warm: &mut WarmStart) -> Plan {
        let r = self.dims.regions;
        let Some(fast) = &self.fast else {
            warm.fell_back = true;
            return self.solve(online, time_limit_s);
        };
        let step = match self.step_dual(fast, online) {
            Ok(step) => step,
            Err(status) => return Plan::stay(r, status),
        };
        let qp = BoundQp {
            hessian: &self.dual_dense,
            linear: &step.linear,
            free: r,
        };
        let found = bound_qp::solve_in(
            &qp,
            warm.active.as_deref(),
            &warm.settings,
            &mut warm.workspace,
        );
        warm.iterations = found.iterations;
        warm.factorizations = found.factorizations;
        warm.fell_back = !found.certified;
        if !found.certified {
            return self.solve(online, time_limit_s);
        }
        warm.active = Some(found.active);
        let (b_piv, y_ini) = step.input.split_at(self.known_rank);
        let Some(objective) = fast.objective(self, b_piv, y_ini, found.value) else {
            return Plan::stay(r, SolveStatus::Failed);
        };
        self.plan_of_future(&found.gradient[r..], SolveStatus::Solved, objective)
    }

    /// The dual QP of the step `online`, for solvers of one's own (the
    /// comparison script of `bench/`): `None` when the inputs are not
    /// usable (the statuses [`solve`](Self::solve) gives them: failed or
    /// infeasible).
    pub fn dual_qp(&self, online: &Online) -> Option<DualQp<'_>> {
        let step = self.step_dual(self.fast.as_ref()?, online).ok()?;
        Some(DualQp {
            hessian: &self.dual_dense,
            linear: step.linear,
            free: self.dims.regions,
        })
    }

    /// Phase 1 of the fast path: the dual's linear term by one product.
    /// `Err` holds the status of inputs that cannot be solved.
    fn step_dual(&self, fast: &FastData, online: &Online) -> Result<StepDual, SolveStatus> {
        let (b, y_ini) = self.known_values(online).ok_or(SolveStatus::Failed)?;
        let mut input: Vec<f64> = self.pivots[..self.known_rank]
            .iter()
            .map(|&p| b[p])
            .collect();
        let agrees = self
            .online
            .dependent
            .iter()
            .zip(fast.dependent_map.mul(&input))
            .all(|(&i, p)| (b[i] - p).abs() <= 1e-6 * (b[i].abs() + 1.0));
        if !agrees {
            return Err(SolveStatus::Infeasible);
        }
        input.extend_from_slice(&y_ini);
        let mut linear = fast.linear_map.mul(&input);
        for (i, l) in linear.iter_mut().enumerate() {
            *l += fast.linear_offset[i] + online.empty.get(i).copied().unwrap_or(0.0);
        }
        Ok(StepDual { linear, input })
    }
}

impl FastData {
    /// The primal objective at the optimum: minus the dual value, less
    /// `½ q_zᵀ D⁻¹ q_z`, plus the constant of the known coordinates.
    fn objective(
        &self,
        model: &Model,
        b_piv: &[f64],
        y_ini: &[f64],
        dual_value: f64,
    ) -> Option<f64> {
        let fast = self;
        let ck = fast.pivot_rows.solve(b_piv)?;
        let mut residual = fast.past_y_known.mul(&ck);
        for (res, y) in residual.iter_mut().zip(y_ini) {
            *res -= y;
        }
        let mut q_z = fast.qz_map.mul(&residual);
        for (q, offset) in q_z.iter_mut().zip(&fast.qz_offset) {
            *q += offset;
        }
        let quadratic: f64 = q_z
            .iter()
            .zip(model.eigenvalues.iter())
            .map(|(q, d)| q * q / d)
            .sum();
        let constant = model.weights.lambda_g * dot(&ck, &ck)
            + dot(&fast.cost_known, &ck)
            + model.weights.lambda_y * dot(&residual, &residual);
        Some(-(dual_value + 0.5 * quadratic) + constant)
    }
}
