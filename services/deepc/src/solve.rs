//! Making one plan: random ratios (data collection) or the DeePC optimum.

use amod_deepc_core::Online;
use amod_proto::v1::{self, DemandForecast};

use crate::data::Step;
use crate::{DeepcSettings, DualSolver};

/// A plan's parts.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PlanParts {
    /// θ, R × R.
    pub theta: Vec<f64>,
    /// u* of the first step, R × R.
    pub u: Vec<f64>,
    /// How it was made.
    pub status: v1::SolverStatus,
    /// Solve time, µs.
    pub solve_us: u64,
    /// The DeePC objective at the optimum (0 for a random plan or one
    /// that moves nobody: there is no optimum).
    pub objective: f64,
}

/// Random ratios for step `step` (drawn from the run's `seed`) and
/// `u = θ · e` row-wise: the data-collection policy.
pub(crate) fn random_plan(seed: u64, step: u64, e: &[f64]) -> PlanParts {
    let r = e.len();
    let mut rng = amod_city::rng::stream(seed, &format!("random-plan/{step}"));
    let theta = crate::random_ratios(&mut rng, r);
    let u: Vec<f64> = (0..r * r).map(|k| theta[k] * e[k / r]).collect();
    PlanParts {
        theta,
        u,
        status: v1::SolverStatus::Solved,
        solve_us: 0,
        objective: 0.0,
    }
}

/// The DeePC plan for the next step. Until
/// T_ini steps are known, or when the solve fails, nobody moves (θ = I,
/// u = diag(e)).
pub(crate) fn deepc_plan(
    settings: &DeepcSettings,
    past: &[Step],
    forecast: &DemandForecast,
    e: &[f64],
    warm: &mut amod_deepc_core::WarmStart,
) -> PlanParts {
    let r = e.len();
    let stay = |status, solve_us| PlanParts {
        theta: (0..r * r)
            .map(|k| if k / r == k % r { 1.0 } else { 0.0 })
            .collect(),
        u: (0..r * r)
            .map(|k| if k / r == k % r { e[k / r] } else { 0.0 })
            .collect(),
        status,
        solve_us,
        objective: 0.0,
    };
    if past.len() < settings.t_ini || forecast.horizon as usize != settings.horizon {
        return stay(v1::SolverStatus::Failed, 0);
    }
    let online = Online {
        past: past.iter().map(Step::sample).collect(),
        forecast: (0..settings.horizon)
            .map(|i| {
                (
                    forecast.requests_from[i * r..(i + 1) * r].to_vec(),
                    forecast.requests_to[i * r..(i + 1) * r].to_vec(),
                )
            })
            .collect(),
        empty: e.to_vec(),
    };
    let started = std::time::Instant::now();
    warm.fell_back = false;
    let plan = match settings.solver {
        DualSolver::Clarabel => settings.model.solve(&online, settings.time_limit_s),
        DualSolver::ActiveSet => settings
            .model
            .solve_fast(&online, settings.time_limit_s, warm),
    };
    let solve_us = started.elapsed().as_micros() as u64;
    let status = match plan.status {
        amod_deepc_core::SolveStatus::Solved => v1::SolverStatus::Solved,
        amod_deepc_core::SolveStatus::AlmostSolved => v1::SolverStatus::AlmostSolved,
        amod_deepc_core::SolveStatus::Infeasible => v1::SolverStatus::Infeasible,
        amod_deepc_core::SolveStatus::TimeLimit => v1::SolverStatus::TimeLimit,
        amod_deepc_core::SolveStatus::Failed => v1::SolverStatus::Failed,
    };
    if !plan.status.is_usable() {
        return stay(status, solve_us);
    }
    PlanParts {
        u: plan.optimum[0].clone(),
        theta: plan.ratios,
        status,
        solve_us,
        objective: plan.objective,
    }
}
