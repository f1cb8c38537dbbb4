//! The online part: one solve of the reduced QP through its dual, for the
//! measured past, the forecast and the empty vehicles of this step.
//!
//! [`Model::solve`] runs in phases, each a private method below: the known
//! right-hand side, the known coordinates of c by forward substitution, the
//! objective and constraints over the free coordinates, the dual QP, its
//! solve by Clarabel, the primal optimum recovered from the dual one, and
//! the plan read off the optimum.

use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus as ClarabelStatus, SupportedConeT,
};

use nalgebra::DVector;

use crate::{Model, Online, Plan, SolveStatus, ratios};

/// The dual QP of one step, `min ½ νᵀ K D⁻¹ Kᵀ ν + linearᵀ ν` with
/// `ν = (μ, λ)`, `λ ≥ 0`, and the linear term of the primal in z that the
/// primal optimum is recovered with.
struct DualQp {
    /// `q_z = Vᵀ q`: the primal linear term in z.
    q_z: DVector<f64>,
    /// `D⁻¹ q_z`.
    q_scaled: DVector<f64>,
    /// `K D⁻¹ q_z + b`, one entry per constraint.
    linear: Vec<f64>,
}

/// What Clarabel found for the dual QP.
struct DualSolution {
    /// How it ended (usable).
    status: SolveStatus,
    /// The multipliers ν.
    nu: Vec<f64>,
    /// The dual objective at ν.
    value: f64,
}

impl Model {
    /// Solves for the plan of this step. Never panics: bad inputs give a
    /// plan with a failed status that keeps every vehicle where it is.
    pub fn solve(&self, online: &Online, time_limit_s: f64) -> Plan {
        self.solve_to(online, time_limit_s, None)
    }

    /// As [`solve`](Self::solve), with Clarabel's gap and feasibility
    /// tolerances at `tolerance` instead of its defaults (1e-8): the
    /// reference of the tests and the benchmark uses 1e-10.
    pub fn solve_to(&self, online: &Online, time_limit_s: f64, tolerance: Option<f64>) -> Plan {
        let r = self.dims.regions;
        let Some((b, y_ini)) = self.known_values(online) else {
            return Plan::stay(r, SolveStatus::Failed);
        };
        let Some(ck) = self.known_coordinates(&b) else {
            return Plan::stay(r, SolveStatus::Infeasible);
        };
        let (q, constant) = self.objective(&ck, &y_ini);
        let (rhs, equalities) = self.constraint_rhs(&ck, &online.empty);
        let dual = self.dual_problem(&q, &rhs);
        let solution = match self.solve_dual(&dual, equalities, time_limit_s, tolerance) {
            Ok(solution) => solution,
            Err(status) => return Plan::stay(r, status),
        };
        let (cf, primal_value) = self.primal(&dual, &solution);
        self.plan(&rhs, &cf, solution.status, primal_value + constant)
    }

    /// Phase 1, the known right-hand side: `(u_ini, w̃_ini, ŵ)` in row order,
    /// and `y_ini`. `None` when the inputs do not have the model's sizes or
    /// hold a number that is not finite.
    pub(crate) fn known_values(&self, online: &Online) -> Option<(Vec<f64>, Vec<f64>)> {
        let d = self.dims;
        let r = d.regions;
        let m = d.m();
        if online.past.len() != d.t_ini
            || online.forecast.len() != d.horizon
            || online.empty.len() != r
        {
            return None;
        }
        let mut b = Vec::with_capacity(self.blocks.known());
        for s in &online.past {
            b.extend_from_slice(&s.u);
        }
        for s in &online.past {
            b.extend(s.w_reduced());
        }
        for (wo, wd) in &online.forecast {
            if wo.len() != r || wd.len() != r {
                return None;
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
            return None;
        }
        Some((b, y_ini))
    }

    /// Phase 2, the known coordinates `c_k` of c: the rows that introduced
    /// them form a lower-triangular system; every other known row is a
    /// combination of them and must agree (within 1e-6) with its value;
    /// `None` when one does not (the past and the forecast contradict the
    /// data: infeasible).
    fn known_coordinates(&self, b: &[f64]) -> Option<DVector<f64>> {
        let data = &self.online;
        let kr = self.known_rank;
        let at_pivots = DVector::from_fn(kr, |k, _| b[self.pivots[k]]);
        let ck = data.pivot_rows.solve_lower_triangular(&at_pivots)?;
        let predicted = &data.dependent_rows * &ck;
        let agrees = data
            .dependent
            .iter()
            .zip(predicted.iter())
            .all(|(&i, &p)| (b[i] - p).abs() <= 1e-6 * (b[i].abs() + 1.0));
        agrees.then_some(ck)
    }

    /// Phase 3, the objective over the free coordinates `c_f`: its linear
    /// term q and its constant, from the costs of u_f and y_f (data-only
    /// through L), the slack `λ_y‖Y_p g − y_ini‖²` and `λ_g‖c_k‖²` (the
    /// Hessian is data-only, in the model).
    fn objective(&self, ck: &DVector<f64>, y_ini: &[f64]) -> (DVector<f64>, f64) {
        let data = &self.online;
        let lambda_y = self.weights.lambda_y;
        let residual = &data.past_y_known * ck - DVector::from_column_slice(y_ini);
        let q = &data.cost_free + data.past_y_free.tr_mul(&residual) * (2.0 * lambda_y);
        let constant = self.weights.lambda_g * ck.norm_squared()
            + data.cost_known.dot(ck)
            + lambda_y * residual.norm_squared();
        (q, constant)
    }

    /// Phase 4, the right-hand side of the constraints (their matrix K is
    /// data-only, in the model): the first step's row sums equal to the
    /// empty vehicles `empty` (an equality each, counted in the second
    /// value), then u_f ≥ 0 and y_f ≥ 0, whose right-hand sides are the
    /// future rows' values through the known coordinates.
    fn constraint_rhs(&self, ck: &DVector<f64>, empty: &[f64]) -> (DVector<f64>, usize) {
        let r = self.dims.regions;
        let fixed = &self.online.future_known * ck;
        // `empty` has one entry per region (checked by `known_values`).
        let rhs = DVector::from_fn(r + fixed.len(), |i, _| {
            if i < r {
                empty[i] - fixed.rows(i * r, r).sum()
            } else {
                fixed[i - r]
            }
        });
        (rhs, r)
    }

    /// Phase 5, the dual QP, exact for this convex QP (strong duality) and
    /// much smaller: with ν = (μ, λ), λ ≥ 0,
    ///   min ½ νᵀ K D⁻¹ Kᵀ ν + (K D⁻¹ q + b)ᵀ ν,   z = −D⁻¹ (q + Kᵀ ν),
    /// and the primal optimum is minus the dual one, less ½ qᵀ D⁻¹ q. Its
    /// Hessian is data-only; this builds the linear term, with q in z.
    fn dual_problem(&self, q: &DVector<f64>, rhs: &DVector<f64>) -> DualQp {
        let q_z = self.basis.tr_mul(q);
        let q_scaled = q_z.component_div(&self.eigenvalues);
        let linear = &self.constraints * &q_scaled + rhs;
        DualQp {
            q_z,
            q_scaled,
            linear: linear.iter().copied().collect(),
        }
    }

    /// Phase 6, the dual QP solved by Clarabel within `time_limit_s`, with
    /// the first `equalities` multipliers free and the others ≥ 0. `Err`
    /// holds the status of a solve whose result is not usable.
    fn solve_dual(
        &self,
        dual: &DualQp,
        equalities: usize,
        time_limit_s: f64,
        tolerance: Option<f64>,
    ) -> Result<DualSolution, SolveStatus> {
        let n_c = dual.linear.len();
        let cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(n_c - equalities)];
        let mut builder = DefaultSettingsBuilder::default();
        builder.verbose(false).time_limit(time_limit_s);
        if let Some(tolerance) = tolerance {
            builder
                .tol_gap_abs(tolerance)
                .tol_gap_rel(tolerance)
                .tol_feas(tolerance);
        }
        let Ok(settings) = builder.build() else {
            return Err(SolveStatus::Failed);
        };
        let zeros = vec![0.0; n_c - equalities];
        let Ok(mut solver) = DefaultSolver::new(
            &self.dual_hessian,
            &dual.linear,
            &self.dual_bounds,
            &zeros,
            &cones,
            settings,
        ) else {
            return Err(SolveStatus::Failed);
        };
        solver.solve();
        let status = match solver.solution.status {
            ClarabelStatus::Solved => SolveStatus::Solved,
            ClarabelStatus::AlmostSolved => SolveStatus::AlmostSolved,
            // An unbounded dual is an infeasible primal.
            ClarabelStatus::PrimalInfeasible
            | ClarabelStatus::DualInfeasible
            | ClarabelStatus::AlmostPrimalInfeasible
            | ClarabelStatus::AlmostDualInfeasible => SolveStatus::Infeasible,
            ClarabelStatus::MaxTime => SolveStatus::TimeLimit,
            _ => SolveStatus::Failed,
        };
        if !status.is_usable() {
            return Err(status);
        }
        Ok(DualSolution {
            status,
            value: solver.solution.obj_val,
            nu: std::mem::take(&mut solver.solution.x),
        })
    }

    /// Phase 7, the primal optimum from the dual one: `z = −D⁻¹(q + Kᵀ ν)`,
    /// then `c_f = V z`, and the primal objective without its constant.
    fn primal(&self, dual: &DualQp, solution: &DualSolution) -> (DVector<f64>, f64) {
        let nu = DVector::from_column_slice(&solution.nu);
        let z = -(&dual.q_z + self.constraints.tr_mul(&nu)).component_div(&self.eigenvalues);
        let quadratic = dual.q_z.dot(&dual.q_scaled);
        let primal_value = -(solution.value + 0.5 * quadratic);
        (&self.basis * z, primal_value)
    }

    /// Phase 8, the plan: u_f and y_f of the optimum `c = (c_k, c_f)` (their
    /// values through the known coordinates are the inequalities' right-hand
    /// sides `rhs`; clipped at 0 against rounding), its `objective`, the
    /// floored transfers of the first step and the ratios. A failed plan
    /// when the numbers are not finite.
    fn plan(
        &self,
        rhs: &DVector<f64>,
        cf: &DVector<f64>,
        status: SolveStatus,
        objective: f64,
    ) -> Plan {
        let r = self.dims.regions;
        let future = rhs.rows(r, rhs.len() - r) + &self.online.future_free * cf;
        self.plan_of_future(future.as_slice(), status, objective)
    }

    /// The plan from the optimum's future rows `future` (u_f then y_f).
    pub(crate) fn plan_of_future(
        &self,
        future: &[f64],
        status: SolveStatus,
        objective: f64,
    ) -> Plan {
        let d = self.dims;
        let r = d.regions;
        let m = d.m();
        let optimum: Vec<Vec<f64>> = (0..d.horizon)
            .map(|s| (0..m).map(|c| future[s * m + c].max(0.0)).collect())
            .collect();
        let y0 = d.horizon * m;
        let predicted_y = (0..d.horizon)
            .map(|s| (0..r).map(|c| future[y0 + s * r + c].max(0.0)).collect())
            .collect();
        if !objective.is_finite() || optimum.iter().flatten().any(|x| !x.is_finite()) {
            return Plan::stay(r, SolveStatus::Failed);
        }
        let transfers = optimum[0]
            .iter()
            .copied()
            .map(crate::whole_vehicles)
            .collect();
        let ratios = ratios(&optimum, r);
        Plan {
            status,
            transfers,
            ratios,
            objective,
            predicted_y,
            optimum,
            free: self.free(),
        }
    }
}
