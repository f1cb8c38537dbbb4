//! The flags of the `amod-coverage` binary.

use amod_node::{NodeArgs, NodeSetup};

use crate::NodeConfig;

/// The amod region node: every tick, coverage targets for the idle vehicles
/// of one region (r-limited graph Voronoi cells, demand-weighted 1-median);
/// every upper step, the region's report; and the upper layer's transfers,
/// when a plan is in force. During a run's warm-up it acts as the
/// data-collection policy (coverage and the plan), whatever its flags.
/// Runs until SIGINT or SIGTERM.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "amod-coverage", version, about, long_about = None)]
pub struct Args {
    /// The region this node serves (0-based, west to east).
    #[arg(long, value_name = "R")]
    pub region: u32,
    /// Only carry out the upper layer's transfers; give no coverage targets
    /// (the `upper` policy).
    #[arg(long)]
    pub no_coverage: bool,
    /// Wait for the upper layer's plan at every upper step before answering.
    #[arg(long)]
    pub expect_plan: bool,
    /// Serve only a run's warm-up, as the data-collection policy, then fall
    /// silent (stands in for a policy without region nodes, e.g. `none`).
    #[arg(long)]
    pub warmup_only: bool,
    /// r of the r-limited cells, seconds of travel (default: the scenario's lower.radius_s).
    #[arg(long, value_name = "SECONDS")]
    pub radius: Option<f64>,
    /// The flags every node takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

impl Args {
    /// The node's configuration in `node`'s scenario.
    pub fn config(&self, node: &NodeSetup) -> anyhow::Result<NodeConfig> {
        let radius_s = self.radius.unwrap_or(node.scenario.lower.radius_s);
        if !(radius_s.is_finite() && radius_s > 0.0) {
            anyhow::bail!("--radius must be a positive number of seconds (got {radius_s})");
        }
        Ok(NodeConfig {
            fleet: node.fleet.clone(),
            region: self.region,
            coverage: !self.no_coverage,
            expect_plan: self.expect_plan,
            radius_s,
            warmup_only: self.warmup_only,
            wall_clock: node.wall_clock.clone(),
        })
    }
}
