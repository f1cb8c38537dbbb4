//! Metrics of the evaluation window.
//!
//! - **answer rate** = answered / issued, over the requests issued in the
//!   window (a request issued near the end may be matched just after it);
//! - **mean waiting time** = issue → pickup, over the answered ones;
//! - **rebalancing distance** = km driven empty under a command (transfer,
//!   coverage or LP) during the window;
//! - **VUR** (the paper's "time engaged in serving passengers compared to
//!   their idle time") = serving / (serving + idle), where serving = driving to
//!   a pickup or with a passenger, and idle = empty and not relocating between
//!   regions (idle, or moving under a coverage or LP command); time spent on
//!   an inter-region transfer counts in neither;
//! - **serving share** = serving / all vehicle time in the window.

use serde::Serialize;

use crate::vehicle::{Status, TargetReason};

/// Accumulators, updated by the simulator as it runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Requests issued in the window.
    pub requests: u64,
    /// Of them, matched.
    pub answered: u64,
    /// Of them, cancelled.
    pub cancelled: u64,
    /// Of the answered, picked up (all are, once the run has passed the window by `T_w`).
    pub picked_up: u64,
    /// Sum of waiting times of the picked-up requests, seconds.
    pub wait_sum_s: f64,
    /// Cancelled requests issued in the window, by origin region.
    pub cancelled_by_region: Vec<u64>,
    /// Requests issued in the window, by origin region.
    pub requests_by_region: Vec<u64>,
    /// Vehicle-seconds in the window by activity.
    pub idle_s: f64,
    /// Under a transfer command.
    pub transfer_s: f64,
    /// Under a coverage command.
    pub coverage_s: f64,
    /// Under an LP command.
    pub lp_s: f64,
    /// Driving to a pickup.
    pub to_pickup_s: f64,
    /// With a passenger.
    pub occupied_s: f64,
    /// Metres driven in the window under transfer commands.
    pub transfer_m: f64,
    /// Under coverage commands.
    pub coverage_m: f64,
    /// Under LP commands.
    pub lp_m: f64,
    /// Driving to pickups.
    pub to_pickup_m: f64,
    /// With passengers.
    pub occupied_m: f64,
    /// Inter-region relocations carried out in the window (transfer arrivals), `R × R` by (origin, destination) region.
    pub relocations: Vec<Vec<u64>>,
}

impl Metrics {
    /// Empty accumulators for `regions` regions.
    pub fn new(regions: usize) -> Self {
        Self {
            cancelled_by_region: vec![0; regions],
            requests_by_region: vec![0; regions],
            relocations: vec![vec![0; regions]; regions],
            ..Default::default()
        }
    }

    /// Adds `seconds` of vehicle time and `metres` driven in `status`.
    pub fn spend(&mut self, status: Status, seconds: f64, metres: f64) {
        let (time, distance) = match status {
            Status::Idle => (&mut self.idle_s, None),
            Status::Relocating(TargetReason::Relocate) => {
                (&mut self.transfer_s, Some(&mut self.transfer_m))
            }
            Status::Relocating(TargetReason::Coverage) => {
                (&mut self.coverage_s, Some(&mut self.coverage_m))
            }
            Status::Relocating(TargetReason::Lp) => (&mut self.lp_s, Some(&mut self.lp_m)),
            Status::ToPickup => (&mut self.to_pickup_s, Some(&mut self.to_pickup_m)),
            Status::Occupied => (&mut self.occupied_s, Some(&mut self.occupied_m)),
        };
        *time += seconds;
        if let Some(d) = distance {
            *d += metres;
        }
    }

    /// The summary figures.
    pub fn summary(&self) -> Summary {
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        let serving = self.to_pickup_s + self.occupied_s;
        let idle = self.idle_s + self.coverage_s + self.lp_s;
        let all = serving + idle + self.transfer_s;
        Summary {
            requests: self.requests,
            answered: self.answered,
            cancelled: self.cancelled,
            answer_rate: ratio(self.answered as f64, self.requests as f64),
            mean_wait_s: ratio(self.wait_sum_s, self.picked_up as f64),
            rebalancing_km: (self.transfer_m + self.coverage_m + self.lp_m) / 1000.0,
            vur: ratio(serving, serving + idle),
            serving_share: ratio(serving, all),
            cancelled_by_region: self.cancelled_by_region.clone(),
        }
    }
}

/// The headline figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Requests issued in the window.
    pub requests: u64,
    /// Of them, matched.
    pub answered: u64,
    /// Of them, cancelled.
    pub cancelled: u64,
    /// answered / requests.
    pub answer_rate: f64,
    /// Mean issue → pickup time of answered requests, seconds.
    pub mean_wait_s: f64,
    /// Empty km driven under commands in the window.
    pub rebalancing_km: f64,
    /// serving / (serving + idle), see the module docs.
    pub vur: f64,
    /// serving / all vehicle time.
    pub serving_share: f64,
    /// Cancellations by origin region.
    pub cancelled_by_region: Vec<u64>,
}

/// One sample of the fleet's state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StateSample {
    /// Simulation time, seconds since the start of the run.
    pub time_s: f64,
    /// Empty vehicles (idle or relocating) by region of the node they are at
    /// or heading to.
    pub empty_by_region: Vec<u32>,
    /// Idle vehicles.
    pub idle: u32,
    /// Relocating vehicles.
    pub relocating: u32,
    /// Vehicles driving to a pickup.
    pub to_pickup: u32,
    /// Vehicles with a passenger.
    pub occupied: u32,
}
