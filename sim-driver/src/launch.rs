//! Starting a policy's nodes inside this process, on the fleet's session.
//!
//! The embedded nodes are the same `run(session, config, shutdown)` as the
//! separate binaries and talk to the fleet only over Zenoh; they share the
//! fleet's session, the cheapest path (docs/simulator.md, "Sessions").
//!
//! The warm-up runs the data-collection policy for every policy
//! (docs/simulator.md): the roles a policy lacks (region nodes for `none`,
//! an upper layer for `lower`) are filled during the warm-up by
//! warm-up-only stand-ins started here, also when the policy's own nodes
//! are external processes.

use std::sync::Arc;

use amod_bus::{Session, Shutdown, WallClock};
use amod_city::City;
use amod_coverage::{NodeConfig, NodeError, NodeStats};
use amod_deepc::{DeepcSettings, PlannerConfig, PlannerError, PlannerMode, PlannerOutput};
use amod_lp::{LpConfig, LpError, LpStats};
use std::collections::BTreeMap;
use tokio::task::JoinHandle;

use crate::fleet::FleetError;
use crate::run::{self as runs, PlannerRole, Policy, RunReport, RunSettings, Warmup};
use amod_sim_core::Simulator;

/// Refused messages by node role, then by reason.
pub type RejectionsByRole = BTreeMap<String, BTreeMap<String, u64>>;

/// The embedded nodes of a run.
#[derive(Debug, Default)]
pub struct Embedded {
    region_nodes: Vec<JoinHandle<Result<NodeStats, NodeError>>>,
    planner: Option<JoinHandle<Result<PlannerOutput, PlannerError>>>,
    /// Warm-up-only stand-ins.
    warmup_planner: Option<JoinHandle<Result<PlannerOutput, PlannerError>>>,
    lp: Option<JoinHandle<Result<LpStats, LpError>>>,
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
    /// The LP node.
    #[error(transparent)]
    Lp(#[from] LpError),
    /// A node's task panicked or was cancelled: a bug, reported rather
    /// than lost.
    #[error("an embedded node stopped abnormally: {0}")]
    Task(#[from] tokio::task::JoinError),
}

impl Embedded {
    /// Waits for every node to stop (after the shutdown signal); returns the
    /// first error, if any.
    /// The upper-layer node's record is returned when there is one.
    pub async fn join(self) -> Result<Option<PlannerOutput>, EmbeddedError> {
        Ok(self.join_with_rejections().await?.0)
    }

    /// [`join`](Self::join), with every node's refusals by role
    /// (`region/<r>`, `region/<r> (warm-up)`, `deepc`, `deepc (warm-up)`,
    /// `lp`; roles that refused nothing are left out).
    pub async fn join_with_rejections(
        self,
    ) -> Result<(Option<PlannerOutput>, RejectionsByRole), EmbeddedError> {
        let mut by_role = RejectionsByRole::new();
        let mut add = |role: String, rejected: BTreeMap<String, u64>| {
            if !rejected.is_empty() {
                by_role.insert(role, rejected);
            }
        };
        for handle in self.region_nodes {
            let stats = handle.await??;
            let suffix = if stats.warmup_only { " (warm-up)" } else { "" };
            add(format!("region/{}{suffix}", stats.region), stats.rejected);
        }
        if let Some(handle) = self.warmup_planner {
            add("deepc (warm-up)".into(), handle.await??.rejected);
        }
        if let Some(handle) = self.lp {
            add("lp".into(), handle.await??.rejected);
        }
        let planner = match self.planner {
            Some(handle) => {
                let output = handle.await??;
                add("deepc".into(), output.rejected.clone());
                Some(output)
            }
            None => None,
        };
        Ok((planner, by_role))
    }
}

/// The region node configuration of `policy` for `region`, if it needs one.
pub fn region_node_config(
    city: &City,
    policy: Policy,
    fleet: &str,
    region: u32,
) -> Option<NodeConfig> {
    let role = policy.roles().region_nodes?;
    Some(NodeConfig {
        fleet: fleet.to_owned(),
        region,
        coverage: role.coverage,
        expect_plan: role.expect_plan,
        radius_s: city.scenario.lower.radius_s,
        warmup_only: false,
        wall_clock: None,
    })
}

/// Spawns, on `session`, the warm-up-only stand-ins for the roles `policy`
/// lacks: region nodes when it has none, a random planner when it has no
/// upper layer. They act as the data-collection policy until the first tick
/// without `warmup`, then fall silent. Whether the policy's own nodes are
/// embedded or external does not matter.
pub fn spawn_warmup(
    session: &Session,
    city: &Arc<City>,
    policy: Policy,
    fleet: &str,
    shutdown: &Shutdown,
) -> Embedded {
    let mut embedded = Embedded::default();
    if policy.expected_regions(city.partition.count()).is_empty() {
        for region in 0..city.partition.count() as u32 {
            let config = NodeConfig {
                fleet: fleet.to_owned(),
                region,
                coverage: true,
                expect_plan: true,
                radius_s: city.scenario.lower.radius_s,
                warmup_only: true,
                wall_clock: None,
            };
            embedded.region_nodes.push(tokio::spawn(amod_coverage::run(
                session.clone(),
                city.clone(),
                config,
                shutdown.clone(),
            )));
        }
    }
    if !policy.has_planner() {
        let config = PlannerConfig {
            fleet: fleet.to_owned(),
            regions: city.partition.count(),
            scenario: city.scenario.name.clone(),
            step_s: city.scenario.upper.step_s,
            mode: PlannerMode::Random,
            warmup_only: true,
            wall_clock: None,
            record: None,
        };
        embedded.warmup_planner = Some(tokio::spawn(amod_deepc::run(
            session.clone(),
            config,
            shutdown.clone(),
        )));
    }
    embedded
}

/// Spawns the nodes `policy` needs on `session`; `deepc` is the DeePC
/// model for the policies that plan with it (`upper`, `upper+lower`). With
/// `wall_clock` the nodes act on their own timers (a fleet that publishes no
/// clock, and so no forecast either: DeePC then forecasts from its past).
pub fn spawn(
    session: &Session,
    city: &Arc<City>,
    policy: Policy,
    fleet: &str,
    deepc: Option<DeepcSettings>,
    wall_clock: Option<WallClock>,
    shutdown: &Shutdown,
) -> Embedded {
    let mut embedded = Embedded::default();
    for region in 0..city.partition.count() as u32 {
        if let Some(mut config) = region_node_config(city, policy, fleet, region) {
            config.wall_clock = wall_clock.clone();
            embedded.region_nodes.push(tokio::spawn(amod_coverage::run(
                session.clone(),
                city.clone(),
                config,
                shutdown.clone(),
            )));
        }
    }
    let roles = policy.roles();
    if roles.lp {
        embedded.lp = Some(tokio::spawn(amod_lp::run(
            session.clone(),
            city.clone(),
            LpConfig {
                fleet: fleet.to_owned(),
                wall_clock: wall_clock.clone(),
            },
            shutdown.clone(),
        )));
    }
    let mode = match (roles.planner, deepc) {
        (Some(PlannerRole::Random), _) => Some(PlannerMode::Random),
        (Some(PlannerRole::Deepc), Some(mut settings)) => {
            if wall_clock.is_some() {
                settings.forecast = amod_deepc::ForecastSource::History;
            }
            Some(PlannerMode::Deepc(settings))
        }
        _ => None,
    };
    if let Some(mode) = mode {
        let config = PlannerConfig {
            fleet: fleet.to_owned(),
            regions: city.partition.count(),
            scenario: city.scenario.name.clone(),
            step_s: city.scenario.upper.step_s,
            mode,
            warmup_only: false,
            wall_clock,
            record: None,
        };
        embedded.planner = Some(tokio::spawn(amod_deepc::run(
            session.clone(),
            config,
            shutdown.clone(),
        )));
    }
    embedded
}

impl Embedded {
    /// Adds the nodes of `other` (e.g. the warm-up stand-ins).
    pub fn merge(mut self, other: Embedded) -> Embedded {
        self.region_nodes.extend(other.region_nodes);
        self.planner = self.planner.or(other.planner);
        self.warmup_planner = self.warmup_planner.or(other.warmup_planner);
        self.lp = self.lp.or(other.lp);
        self
    }
}

/// Spawns what a run needs on `session`: the policy's own nodes when
/// `policy_nodes` (otherwise they are external processes) and, with a
/// collection warm-up, the warm-up stand-ins.
pub fn spawn_for_run(
    session: &Session,
    city: &Arc<City>,
    settings: &RunSettings,
    deepc: Option<DeepcSettings>,
    policy_nodes: bool,
    shutdown: &Shutdown,
) -> Embedded {
    let own = if policy_nodes {
        spawn(
            session,
            city,
            settings.policy,
            &settings.fleet,
            deepc,
            // A bad clock fails the fleet's run with the reason.
            settings
                .mode
                .wall_clock(&city.scenario, settings.seed)
                .ok()
                .flatten(),
            shutdown,
        )
    } else {
        Embedded::default()
    };
    if settings.warmup == Warmup::Collection {
        own.merge(spawn_warmup(
            session,
            city,
            settings.policy,
            &settings.fleet,
            shutdown,
        ))
    } else {
        own
    }
}

/// Why a run with its nodes failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The fleet.
    #[error(transparent)]
    Fleet(#[from] FleetError),
    /// A node.
    #[error(transparent)]
    Node(#[from] EmbeddedError),
}

impl LaunchError {
    /// Whether the run stopped on a shutdown signal.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, LaunchError::Fleet(e) if e.is_interrupted())
    }
}

/// One run: spawns what it needs ([`spawn_for_run`]) on `node_session`,
/// runs the fleet on `session` (the same session, or one linked to it),
/// stops the nodes; the report carries `sum_u` and `plan_latency_ms` when
/// an embedded upper layer planned.
#[allow(clippy::too_many_arguments)]
pub async fn run_with_nodes(
    session: &Session,
    node_session: &Session,
    city: &Arc<City>,
    settings: &RunSettings,
    deepc: Option<DeepcSettings>,
    policy_nodes: bool,
    shutdown: Shutdown,
    progress: crate::fleet::Progress<'_>,
) -> Result<(RunReport, Simulator), LaunchError> {
    let (trigger, nodes_stop) = Shutdown::new();
    let embedded = spawn_for_run(
        node_session,
        city,
        settings,
        deepc,
        policy_nodes,
        &nodes_stop,
    );
    let result = runs::run(session, city.clone(), settings, shutdown, progress).await;
    trigger.trigger();
    let joined = embedded.join_with_rejections().await;
    let (mut report, sim) = result?;
    let (planner, rejections) = joined?;
    report.rejections.extend(rejections);
    if let Some(planner) = planner {
        report.sum_u = Some(runs::sum_u(city, &planner.log, report.upper_step_offset));
        report.plan_latency_ms =
            runs::plan_latency(city, &planner.plan_latency_us, report.upper_step_offset);
    }
    Ok((report, sim))
}
