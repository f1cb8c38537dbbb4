//! The parameters of a simulation: its step, the matching times, the
//! evaluation window and the sampling interval.

use amod_city::Scenario;

/// Parameters of the simulation itself.
#[derive(Debug, Clone, PartialEq)]
pub struct SimParams {
    /// Physics and matching step, seconds.
    pub step_s: f64,
    /// T_m: longest stay of a request in the matching pool, seconds.
    pub pool_s: f64,
    /// T_w: a vehicle must reach the origin within this of the issue time, seconds.
    pub max_wait_s: f64,
    /// The evaluation window `[start, end)`, seconds since the start of the run.
    pub window: (f64, f64),
    /// Interval of the fleet-state samples, seconds.
    pub sample_s: f64,
}

/// Default physics and matching step, seconds.
pub const DEFAULT_STEP_S: f64 = 1.0;
/// Default sampling interval of the time series, seconds.
pub const DEFAULT_SAMPLE_S: f64 = 60.0;

impl SimParams {
    /// The parameters a scenario implies, with the default step.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self {
            step_s: DEFAULT_STEP_S,
            pool_s: scenario.matching.pool_s,
            max_wait_s: scenario.matching.max_wait_s,
            window: scenario.window(),
            sample_s: DEFAULT_SAMPLE_S,
        }
    }

    /// The earliest end of a run that settles every request of the window:
    /// the last one may be matched `T_m` after the window and picked up
    /// `T_w` after its issue.
    pub fn settled_s(&self) -> f64 {
        self.window.1 + self.pool_s.max(self.max_wait_s) + self.step_s
    }

    /// Whether time `t` is in the evaluation window, where the metrics count.
    pub(super) fn in_window(&self, t: f64) -> bool {
        t >= self.window.0 && t < self.window.1
    }
}
