//! What a solve takes and gives: the online inputs of one step, the plan
//! and how the solve ended, and the ratios θ of a plan.

use crate::Sample;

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
pub enum SolveStatus {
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

impl SolveStatus {
    /// Whether the plan may be applied.
    pub fn is_usable(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
}

/// The result of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// How it ended; when not usable, every vehicle stays.
    pub status: SolveStatus,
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
    pub fn stay(regions: usize, status: SolveStatus) -> Self {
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

/// θ from the continuous optimum: each row of the first step normalized; a
/// row that is zero (no empty vehicle in I now) takes the first later step
/// whose row is not, and staying if none is. A row counts as zero below
/// [`crate::TRANSFER_ROUNDING`] vehicles in all: what is left there is the
/// solver's error, not a plan (Clarabel leaves ~1e-8 on a row the exact
/// optimum has at 0, the active-set method ~1e-12), so both solvers give
/// the same θ.
pub fn ratios(optimum: &[Vec<f64>], r: usize) -> Vec<f64> {
    let mut theta = vec![0.0; r * r];
    for i in 0..r {
        let row = optimum
            .iter()
            .map(|u| &u[i * r..(i + 1) * r])
            .find(|row| row.iter().sum::<f64>() > crate::TRANSFER_ROUNDING);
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
