//! What the region node's tests share: the built-in city and the messages
//! they feed the node.

// Each test binary uses its own part of this module.
#![allow(dead_code)]

use std::sync::Arc;

use amod_city::{City, Scenario};
use amod_coverage::NodeConfig;
use amod_proto::v1::{SolverStatus, Tick, TransferPlan};

/// The built-in city.
pub fn city() -> Arc<City> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");
    let scenario = Scenario::read(std::path::Path::new(path)).expect("builtin scenario");
    Arc::new(City::load(&scenario, None).expect("builtin city"))
}

/// Tick `seq` (30 s each, run seed 5); an upper tick ending step
/// `upper_step` when that is not 0.
pub fn tick(seq: u64, upper_step: u64, lockstep: bool) -> Tick {
    Tick {
        epoch: epoch(),
        last: false,
        seq,
        sim_time_ms: seq * 30_000,
        lower_due: true,
        upper_due: upper_step != 0,
        upper_step,
        run_seed: 5,
        lockstep,
        warmup: false,
    }
}

/// A solved plan for `step` sending `count` vehicles from region 0 to 1
/// now, and the vehicles that become empty in region 0 to region 1 with
/// probability `theta01` (every other region keeps its vehicles).
pub fn plan(step: u64, regions: usize, count: f64, theta01: f64) -> TransferPlan {
    let mut transfers = vec![0.0; regions * regions];
    let mut ratios = vec![0.0; regions * regions];
    for i in 0..regions {
        ratios[i * regions + i] = 1.0;
    }
    transfers[1] = count;
    ratios[0] = 1.0 - theta01;
    ratios[1] = theta01;
    TransferPlan {
        epoch: epoch(),
        step,
        regions: regions as u32,
        transfers,
        ratios,
        status: SolverStatus::Solved as i32,
        objective: 0.0,
        optimum: vec![0.0; regions * regions],
        solve_time_us: 1,
    }
}

/// The configuration of region 0's node with coverage, r = 300 s.
pub fn config(fleet: String, expect_plan: bool) -> NodeConfig {
    NodeConfig {
        fleet,
        region: 0,
        coverage: true,
        expect_plan,
        radius_s: 300.0,
        warmup_only: false,
        wall_clock: None,
    }
}

/// The run epoch of the messages made here: one run, started now (a node
/// takes no run started long ago).
pub fn epoch() -> u64 {
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *EPOCH.get_or_init(amod_bus::new_epoch)
}
