//! The LP baseline node (Alonso-Mora et al. 2017; docs/lp.md): at every
//! lower-layer tick it assigns the empty vehicles of the whole fleet (idle,
//! or driving empty under an earlier command: nothing is reserved, every
//! tick starts from scratch) to the pending requests that no vehicle has
//! been matched to, `min(#empty, #pending)` pairs at least total travel
//! time (`amod-lp-core`, exact), and sends each assigned vehicle to its
//! request's origin. The fleet's own matching then picks the passenger up as
//! soon as the vehicle can reach them within `T_w`.
//!
//! A tick is handled once the node holds the tick, the snapshot of every
//! region and the tick's request events. Warm-up ticks (`warmup = true`,
//! the data-collection policy's time) are not answered, but their events
//! keep the set of pending requests current. Messages are validated
//! (structure by `amod-proto`, then against the city); invalid or stale ones
//! are dropped and counted.
//!
//! The logic is [`LpNode`], a state machine with no I/O (unit-tested without
//! Zenoh); [`run`] feeds it from the bus and publishes what it returns.

use std::collections::BTreeMap;
use std::sync::Arc;

use amod_bus::{BusError, Inbox, Publisher, Rejections, Session, Shutdown};
use amod_city::City;
use amod_proto::keys::Role;
use amod_proto::{KeyError, Keys};

mod args;
mod node;

pub use args::Args;
pub use node::{Input, LpNode};

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct LpConfig {
    /// Deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// Act on these own wall-clock timers instead of the fleet's `clock`
    /// topic (a fleet that publishes no clock; see docs/simulator.md).
    pub wall_clock: Option<amod_bus::WallClock>,
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum LpError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
}

/// Counters of a node's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LpStats {
    /// Ticks answered.
    pub ticks: u64,
    /// Vehicle–request pairs sent.
    pub assignments: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Valid messages for ticks already handled.
    pub stale: u64,
    /// Live mode: incomplete ticks given up for a later complete one.
    pub skipped: u64,
}

/// Runs the LP node until `shutdown`; returns its counters.
pub async fn run(
    session: Session,
    city: Arc<City>,
    config: LpConfig,
    mut shutdown: Shutdown,
) -> Result<LpStats, LpError> {
    let keys = Keys::new(&config.fleet)?;
    let rejections = Rejections::default();
    let mut node = LpNode::new(city.clone(), rejections.clone());
    let mut inbox = inbox(&session, &keys, config.wall_clock, &rejections).await?;
    let targets = Publisher::new(&session, keys.lp_targets()).await?;
    // Declared last: whoever sees the token can rely on the subscriptions.
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Lp, "0")).await?;
    tracing::info!("LP node up");
    while let Some(admitted) = inbox.next(&mut shutdown).await {
        // The first message of a new run starts the node afresh
        // (docs/protocol.md, "Runs and epochs").
        if admitted.new_run.is_some_and(|run| run.after_another) {
            node = LpNode::new(city.clone(), rejections.clone());
        }
        let outputs = node.on_input(admitted.input);
        // Before the answer to the last tick: the fleet then holds them.
        inbox.settle().await;
        for batch in outputs {
            targets.put(&batch).await?;
        }
    }
    let stats = node.stats();
    tracing::info!(ticks = stats.ticks, "LP node down");
    Ok(stats)
}

/// The node's intake: its clock, every region's snapshots and the
/// requests; its refusals told on `rejections/lp/0`.
async fn inbox(
    session: &Session,
    keys: &Keys,
    wall_clock: Option<amod_bus::WallClock>,
    rejections: &Rejections,
) -> Result<Inbox<Input>, BusError> {
    let runs = amod_bus::Runs::watch(session, keys).await?;
    let clock =
        amod_bus::Clock::new(session, &keys.clock(), wall_clock, rejections.clone()).await?;
    let reporter = amod_bus::RejectionReporter::new(
        session,
        keys.rejections(Role::Lp, "0"),
        rejections.clone(),
    )
    .await?;
    let mut inbox = Inbox::new(runs, clock, Input::Tick, rejections.clone()).report_with(reporter);
    let snapshot_keys = keys.clone();
    inbox
        .subscribe(session, &keys.all_region_vehicles(), move |r| {
            Input::Snapshot {
                key_region: snapshot_keys.region_of(&r.key),
                snapshot: r.message,
            }
        })
        .await?;
    inbox
        .subscribe(session, &keys.requests(), |r| Input::Events(r.message))
        .await?;
    Ok(inbox)
}
