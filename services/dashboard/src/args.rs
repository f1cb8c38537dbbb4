//! The flags of the `amod-dashboard` binary.

use std::net::SocketAddr;

use amod_node::{NodeArgs, NodeSetup};

use crate::DashboardConfig;

/// The amod dashboard: listens to a deployment's bus and serves a live web
/// page of it (the road network with every vehicle by state and its
/// coverage target, the plan as arrows between regions, the answer rate,
/// waits, empty vehicles, transfers and refusals over time, which nodes
/// are alive), `/api/state` (the same as JSON, for scripts) and `/events`
/// (server-sent events). It publishes nothing but its liveliness token.
/// Runs until SIGINT or SIGTERM.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "amod-dashboard", version, about, long_about = None)]
pub struct Args {
    /// Address to serve HTTP on (loopback by default; 0.0.0.0:PORT to be
    /// reached from other machines).
    #[arg(long, value_name = "ADDR", default_value = crate::DEFAULT_HTTP, env = "AMOD_DASHBOARD_HTTP")]
    pub http: SocketAddr,
    /// The flags every node takes (the dashboard keeps no clock: it shows
    /// the fleet's, or the ticks of the fleet's snapshots).
    #[command(flatten)]
    pub node: NodeArgs,
}

impl Args {
    /// The dashboard's configuration.
    pub fn config(&self, node: &NodeSetup) -> anyhow::Result<DashboardConfig> {
        if node.wall_clock.is_some() {
            anyhow::bail!(
                "the dashboard keeps no clock of its own: drop --own-clock (it shows the ticks the fleet's snapshots carry)"
            );
        }
        Ok(DashboardConfig {
            fleet: node.fleet.clone(),
            http: self.http,
        })
    }
}
