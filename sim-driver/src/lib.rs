//! The driver behind the `amod-sim` command: reports on cities and (later) the
//! fleet simulator's bus adapter, launcher and experiment runner.

pub mod network_report;
