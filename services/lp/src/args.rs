//! The flags of the `amod-lp` binary.

use amod_node::{NodeArgs, NodeSetup};

use crate::LpConfig;

/// The amod LP baseline node (Alonso-Mora et al. 2017): every tick, the
/// empty vehicles are assigned to the pending unmatched requests,
/// min(#empty, #pending) pairs at least total travel time (an exact
/// assignment), and head for their request's origin. Silent during a run's
/// warm-up. Runs until SIGINT or SIGTERM.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "amod-lp", version, about, long_about = None)]
pub struct Args {
    /// The flags every node takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

impl Args {
    /// The node's configuration.
    pub fn config(&self, node: &NodeSetup) -> anyhow::Result<LpConfig> {
        Ok(LpConfig {
            fleet: node.fleet.clone(),
            wall_clock: node.wall_clock.clone(),
        })
    }
}
