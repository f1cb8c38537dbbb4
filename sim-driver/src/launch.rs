//! Starting a policy's nodes inside this process, on the fleet's session.
//!
//! The embedded nodes are the same `run(session, config, shutdown)` as the
//! separate binaries and talk to the fleet only over Zenoh; they share the
//! fleet's session, the cheapest path (docs/simulator.md, "Sessions").

use std::sync::Arc;

use amod_bus::{Session, Shutdown};
use amod_city::City;
use amod_coverage::{NodeConfig, NodeError, NodeStats};
use amod_deepc::{DeepcSettings, PlannerConfig, PlannerError, PlannerMode, PlannerOutput};
use tokio::task::JoinHandle;

use crate::run::Policy;

/// The embedded nodes of a run.
#[derive(Debug, Default)]
pub struct Embedded {
    region_nodes: Vec<JoinHandle<Result<NodeStats, NodeError>>>,
    planner: Option<JoinHandle<Result<PlannerOutput, PlannerError>>>,
}

/// Why an embedded node failed.
#[derive(Debug, thiserror::Error)]
pub enum EmbeddedError {
    /// A region node.
    #[error(transparent)]
    Region(#[from] NodeError),
    /// The upper-layer node.
    #[error(transparent)]
    Planner(#[from] PlannerError),
}

impl Embedded {
    /// Waits for every node to stop (after the shutdown signal); returns the
    /// first error, if any.
    /// The upper-layer node's record is returned when there is one.
    pub async fn join(self) -> Result<Option<PlannerOutput>, EmbeddedError> {
        for handle in self.region_nodes {
            if let Ok(Err(e)) = handle.await {
                return Err(e.into());
            }
        }
        match self.planner {
            Some(handle) => match handle.await {
                Ok(Ok(output)) => Ok(Some(output)),
                Ok(Err(e)) => Err(e.into()),
                Err(_) => Ok(None),
            },
            None => Ok(None),
        }
    }
}

/// The region node configuration of `policy` for `region`, if it needs one.
pub fn region_node_config(
    city: &City,
    policy: Policy,
    fleet: &str,
    region: u32,
) -> Option<NodeConfig> {
    let (coverage, expect_plan) = match policy {
        Policy::None | Policy::Lp => return None,
        Policy::Lower => (true, false),
        Policy::Random => (true, true),
        Policy::Upper => (false, true),
        Policy::UpperLower => (true, true),
    };
    Some(NodeConfig {
        fleet: fleet.to_owned(),
        region,
        coverage,
        expect_plan,
        radius_s: city.scenario.lower.radius_s,
    })
}

/// Spawns the nodes `policy` needs on `session`; `deepc` is the DeePC
/// model for the policies that plan with it (`upper`, `upper+lower`).
pub fn spawn(
    session: &Session,
    city: &Arc<City>,
    policy: Policy,
    fleet: &str,
    deepc: Option<DeepcSettings>,
    shutdown: &Shutdown,
) -> Embedded {
    let mut embedded = Embedded::default();
    for region in 0..city.partition.count() as u32 {
        if let Some(config) = region_node_config(city, policy, fleet, region) {
            embedded.region_nodes.push(tokio::spawn(amod_coverage::run(
                session.clone(),
                city.clone(),
                config,
                shutdown.clone(),
            )));
        }
    }
    let mode = match (policy, deepc) {
        (Policy::Random, _) => Some(PlannerMode::Random),
        (Policy::Upper | Policy::UpperLower, Some(settings)) => Some(PlannerMode::Deepc(settings)),
        _ => None,
    };
    if let Some(mode) = mode {
        let config = PlannerConfig {
            fleet: fleet.to_owned(),
            regions: city.partition.count(),
            scenario: city.scenario.name.clone(),
            step_s: city.scenario.upper.step_s,
            mode,
        };
        embedded.planner = Some(tokio::spawn(amod_deepc::run(
            session.clone(),
            config,
            shutdown.clone(),
        )));
    }
    embedded
}
