//! Messages the upper-layer node's tests feed it.

// Each test binary uses its own part of this module.
#![allow(dead_code)]

use amod_proto::v1::{RegionReport, Tick};

/// The tick that ends upper step `step` (20 ticks a step, run seed 3).
pub fn upper_tick(step: u64, lockstep: bool) -> Tick {
    Tick {
        epoch: epoch(),
        last: false,
        seq: step * 20,
        sim_time_ms: step * 600_000,
        lower_due: true,
        upper_due: true,
        upper_step: step,
        run_seed: 3,
        lockstep,
        warmup: false,
    }
}

/// Region `region`'s report of step `step`, with `empty` empty vehicles
/// and 5 requests from and to it, 4 answered.
pub fn report(step: u64, region: u32, empty: u32) -> RegionReport {
    RegionReport {
        epoch: epoch(),
        step,
        region,
        empty_vehicles: empty,
        requests_from: 5,
        requests_to: 5,
        answered: 4,
    }
}

/// The run epoch of the messages made here: one run, started now (a node
/// takes no run started long ago).
pub fn epoch() -> u64 {
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *EPOCH.get_or_init(amod_bus::new_epoch)
}
