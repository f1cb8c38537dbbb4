//! The driver behind the `amod-sim` command: the fleet simulator as a Zenoh
//! node (bus adapter), runs of a scenario under a policy, reports, and a
//! stand-in region node for tests and benchmarks.

pub mod collect;
pub mod experiment;
pub mod export;
pub mod figures;
pub mod launch;
pub mod network_report;
pub mod replay;
pub mod run;
pub mod stand_in;
pub mod sweep;

/// The fleet node (its own crate, `amod-fleet`), under its old path.
pub use amod_fleet as fleet;
