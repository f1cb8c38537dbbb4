//! The lower-layer region node: one per region. Every tick it gives each
//! idle vehicle of its region a coverage target (the weighted 1-median of its
//! r-limited Voronoi cell, see `amod-coverage-core`); at the end of every
//! upper step it reports `e^I_k`, `w^{O,I}_k`, `w^{D,I}_k`, `y^I_k` to the
//! upper layer; when a transfer plan is in force it carries it out for its
//! region: `floor(u^{IJ}_k)` empty vehicles chosen at random head for the
//! nearest node of region J, and a vehicle that becomes empty in the region
//! during the step goes to J with probability `θ^{IJ}_k`.
//!
//! During a run's warm-up (ticks with `warmup = true`) every region node
//! acts as the data-collection policy, whatever its configuration: coverage
//! on, and the plan awaited and carried out. A node configured
//! [`NodeConfig::warmup_only`] stands in for a policy without region nodes:
//! it serves the warm-up and falls silent at the first tick after it.
//!
//! A tick is handled once the node holds the tick, its region's snapshot and
//! the request events of that tick (and, at an upper step when a plan is
//! expected, the plan), whatever order they arrived in. Messages are
//! validated (structure by `amod-proto`, then against the city); invalid or
//! stale ones are dropped and counted.
//!
//! The logic is [`RegionNode`], a state machine with no I/O (unit-tested
//! without Zenoh); [`run`] feeds it from the bus and publishes what it returns.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{BusError, Clock, Inbox, Publisher, Rejections, Session, Shutdown, WallClock};
use amod_city::City;
use amod_proto::keys::Role;
use amod_proto::v1::Tick;
use amod_proto::{KeyError, Keys};

mod args;
mod node;
mod plan;

pub use args::Args;
pub use node::{Input, Output, RegionNode};

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig {
    /// Deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// The region it serves.
    pub region: u32,
    /// Give idle vehicles coverage targets (off for the `upper` policy).
    pub coverage: bool,
    /// Wait for the upper layer's plan at every upper step before answering.
    pub expect_plan: bool,
    /// r of the r-limited cells, seconds of travel.
    pub radius_s: f64,
    /// Serve only the warm-up (as the data-collection policy), then fall
    /// silent: for policies that have no region nodes of their own.
    pub warmup_only: bool,
    /// Act on these own wall-clock timers instead of the fleet's `clock`
    /// topic (a fleet that publishes no clock; see docs/simulator.md).
    pub wall_clock: Option<WallClock>,
}

impl NodeConfig {
    /// Whether coverage targets are given at `tick`.
    fn covers(&self, tick: &Tick) -> bool {
        self.coverage || tick.warmup
    }

    /// Whether the plan is awaited and carried out at `tick`.
    fn plans(&self, tick: &Tick) -> bool {
        self.expect_plan || tick.warmup
    }
}

/// Why the node stopped, or could not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// The region does not exist in the city.
    #[error("region {region} does not exist: the city has {regions} regions (0..{regions})")]
    NoSuchRegion {
        /// The region asked for.
        region: u32,
        /// How many the city has.
        regions: usize,
    },
    /// r is not a positive number of seconds.
    #[error(
        "the coverage radius r (--radius, lower.radius_s) must be a positive number of seconds (got {0})"
    )]
    BadRadius(f64),
}

/// Counters of a node's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeStats {
    /// The region served.
    pub region: u32,
    /// Whether the node was a warm-up-only stand-in.
    pub warmup_only: bool,
    /// Ticks answered.
    pub ticks: u64,
    /// Reports published.
    pub reports: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Valid messages for ticks already handled, and plans for steps in force.
    pub stale: u64,
    /// Live mode: incomplete ticks given up for a later complete one.
    pub skipped: u64,
    /// Ticks left unanswered by a warm-up-only node after the warm-up.
    pub after_warmup: u64,
    /// Live mode: upper steps whose plan had not come when a later tick
    /// was counted; the node went on without it (a late plan comes into force
    /// at the next tick).
    pub plans_missed: u64,
    /// Reports not published because the node did not see the whole step
    /// (it started in the middle of it, or a tick of it was lost): a
    /// partial count would be wrong data for the upper layer.
    pub reports_skipped: u64,
}

/// Runs the region node until `shutdown`; returns its counters.
pub async fn run(
    session: Session,
    city: Arc<City>,
    config: NodeConfig,
    mut shutdown: Shutdown,
) -> Result<NodeStats, NodeError> {
    let keys = Keys::new(&config.fleet)?;
    let rejections = Rejections::default();
    let region = config.region;
    let fresh = {
        let (city, config, rejections) = (city.clone(), config.clone(), rejections.clone());
        move || RegionNode::new(city.clone(), config.clone(), rejections.clone())
    };
    let mut node = fresh()?;
    let mut inbox = inbox(&session, &keys, &config, &rejections).await?;
    let targets = Publisher::new(&session, keys.region_targets(region)).await?;
    let reports = Publisher::new(&session, keys.region_report(region)).await?;
    // Declared last: whoever sees the token can rely on the subscriptions.
    let _token =
        amod_bus::declare_alive(&session, keys.alive(Role::Coverage, &region.to_string())).await?;
    tracing::info!(region, "region node up");
    while let Some(admitted) = inbox.next(&mut shutdown).await {
        // The first message of a new run starts the node afresh
        // (docs/protocol.md, "Runs and epochs").
        if admitted.new_run.is_some_and(|run| run.after_another) {
            node = fresh()?;
        }
        let outputs = node.on_input(admitted.input);
        // Before the answer to the last tick: the fleet then holds them.
        inbox.settle().await;
        for output in outputs {
            match output {
                Output::Report(report) => reports.put(&report).await?,
                Output::Targets(batch) => targets.put(&batch).await?,
            }
        }
    }
    let stats = node.stats();
    tracing::info!(region, ticks = stats.ticks, "region node down");
    Ok(stats)
}

/// The node's intake: its clock, its region's snapshots, the requests and
/// the plan; its refusals told on `rejections/coverage/<r>` (a warm-up
/// stand-in's on `<r>-warmup`).
async fn inbox(
    session: &Session,
    keys: &Keys,
    config: &NodeConfig,
    rejections: &Rejections,
) -> Result<Inbox<Input>, BusError> {
    let region = config.region;
    let runs = amod_bus::Runs::watch(session, keys).await?;
    let clock = Clock::new(
        session,
        &keys.clock(),
        config.wall_clock.clone(),
        rejections.clone(),
    )
    .await?;
    let reporter_id = if config.warmup_only {
        format!("{region}-warmup")
    } else {
        region.to_string()
    };
    let reporter = amod_bus::RejectionReporter::new(
        session,
        keys.rejections(Role::Coverage, &reporter_id),
        rejections.clone(),
    )
    .await?;
    let mut inbox = Inbox::new(runs, clock, Input::Tick, rejections.clone()).report_with(reporter);
    inbox
        .subscribe(session, &keys.region_vehicles(region), |r| {
            Input::Snapshot(r.message)
        })
        .await?;
    inbox
        .subscribe(session, &keys.requests(), |r| Input::Events(r.message))
        .await?;
    inbox
        .subscribe(session, &keys.plan(), |r| Input::Plan(r.message))
        .await?;
    Ok(inbox)
}
