//! The dashboard node (docs/dashboard.md): it listens to a deployment's
//! bus (the clock, the fleet's snapshots and request events, the regions'
//! reports and targets, the plan, the LP targets, every node's refusal
//! counts and liveliness tokens), keeps a bounded rolling state of it, and
//! serves it over HTTP: a live page (the map, the series, the status
//! panel), `/api/state` for scripts and `/events`, the same state pushed
//! as server-sent events.
//!
//! It publishes nothing on the bus but its liveliness token: a deployment
//! can give it a subscribe-only access rule. Every message is validated
//! like everywhere else (structure by `amod-proto`, then against the
//! city); what it cannot take is dropped and counted, and shown.
//!
//! The logic is [`Board`], a state machine with no I/O (unit-tested
//! without Zenoh); [`run`] feeds it from the bus and serves its views.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{BusError, Inbox, Rejections, Session, Shutdown};
use amod_city::City;
use amod_proto::keys::Role;
use amod_proto::v1::{
    RegionReport, RegionVehicles, RejectionCounts, RequestEvents, TargetBatch, Tick, TransferPlan,
};
use amod_proto::{KeyError, Keys};
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};

mod args;
mod board;
mod http;
pub mod series;
mod view;

pub use args::Args;
pub use board::{Board, ClockView, FleetView, MAX_NODES, NodePresence, PlanView, VehicleView};
pub use http::MAX_STREAMS;
pub use view::{CityView, StateView};

/// The address the dashboard serves on unless told otherwise: loopback only.
pub const DEFAULT_HTTP: &str = "127.0.0.1:8080";

/// How often the state is published to the page at most: the event stream
/// carries at most four states a second, however fast the run.
const PUBLISH_EVERY: Duration = Duration::from_millis(250);

/// What the dashboard does.
#[derive(Debug, Clone, PartialEq)]
pub struct DashboardConfig {
    /// Deployment name (`amod/<fleet>/…`).
    pub fleet: String,
    /// The address to serve HTTP on.
    pub http: SocketAddr,
}

/// Why the dashboard stopped.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// The HTTP address cannot be listened on.
    #[error("cannot serve the dashboard on {addr}: {source}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The HTTP server failed.
    #[error("the dashboard's HTTP server failed: {0}")]
    Serve(std::io::Error),
}

/// Counters of a dashboard's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DashboardStats {
    /// Messages taken in.
    pub messages: u64,
    /// States published to the page.
    pub published: u64,
    /// Refused messages by reason.
    pub rejected: std::collections::BTreeMap<String, u64>,
}

/// Listens on `addr` (first, so that a taken port is told before any run
/// starts).
pub async fn bind(addr: SocketAddr) -> Result<TcpListener, DashboardError> {
    TcpListener::bind(addr)
        .await
        .map_err(|source| DashboardError::Listen { addr, source })
}

/// Runs the dashboard until `shutdown`: listens on `config.http`, then
/// [`serve`]s.
pub async fn run(
    session: Session,
    city: Arc<City>,
    config: DashboardConfig,
    shutdown: Shutdown,
) -> Result<DashboardStats, DashboardError> {
    let listener = bind(config.http).await?;
    serve(listener, session, city, config.fleet, shutdown).await
}

/// Everything the dashboard reacts to (admitted by its
/// [`amod_bus::Inbox`]; presence and the publication timer are its own).
#[derive(Debug)]
enum Input {
    Tick(Tick),
    Snapshot(Option<u32>, RegionVehicles),
    Events(RequestEvents),
    Report(Option<u32>, RegionReport),
    Plan(TransferPlan),
    /// Targets of a region node (its key's region), or of the LP (`None`).
    Targets(Option<u32>, TargetBatch),
    /// A node's refusal counts, with the `<role>/<id>` its key names.
    Counts(Option<String>, RejectionCounts),
    Presence(amod_bus::PresenceChange),
    /// Time to publish the state to the page, if it changed.
    Publish,
}

impl Input {
    /// Takes a message in hand on `board`.
    fn apply(self, board: &mut Board, keys: &Keys) {
        match self {
            Input::Tick(tick) => board.on_tick(&tick),
            Input::Snapshot(region, snapshot) => board.on_snapshot(region, snapshot),
            Input::Events(events) => board.on_events(&events),
            Input::Report(region, report) => board.on_report(region, report),
            Input::Plan(plan) => board.on_plan(&plan),
            Input::Targets(region, batch) => board.on_targets(region, &batch),
            Input::Counts(Some(node), counts) => board.on_node_counts(&node, &counts),
            Input::Counts(None, _) => {}
            Input::Presence(change) => {
                if let Some(node) = keys.alive_of(&change.key) {
                    board.on_presence(node, change.alive);
                }
            }
            Input::Publish => {}
        }
    }
}

/// The dashboard's intake: every key it shows, the liveliness tokens and
/// its publication timer. It tells no refusals on the bus (it publishes
/// nothing but its token): it shows them.
async fn inbox(
    session: &Session,
    keys: &Keys,
    rejections: &Rejections,
) -> Result<Inbox<Input>, BusError> {
    let runs = amod_bus::Runs::watch(session, keys).await?;
    let clock = amod_bus::Clock::new(session, &keys.clock(), None, rejections.clone()).await?;
    let mut inbox = Inbox::new(runs, clock, Input::Tick, rejections.clone());
    let k = keys.clone();
    inbox
        .subscribe(session, &keys.all_region_vehicles(), move |r| {
            Input::Snapshot(k.region_of(&r.key), r.message)
        })
        .await?;
    inbox
        .subscribe(session, &keys.requests(), |r| Input::Events(r.message))
        .await?;
    let k = keys.clone();
    inbox
        .subscribe(session, &keys.all_region_reports(), move |r| {
            Input::Report(k.region_of(&r.key), r.message)
        })
        .await?;
    inbox
        .subscribe(session, &keys.plan(), |r| Input::Plan(r.message))
        .await?;
    let k = keys.clone();
    inbox
        .subscribe(session, &keys.all_region_targets(), move |r| {
            // A region's targets on a key naming none are shown as such.
            Input::Targets(Some(k.region_of(&r.key).unwrap_or(u32::MAX)), r.message)
        })
        .await?;
    inbox
        .subscribe(session, &keys.lp_targets(), |r| {
            Input::Targets(None, r.message)
        })
        .await?;
    let k = keys.clone();
    inbox
        .subscribe(session, &keys.all_rejections(), move |r| {
            let node = k
                .rejections_of(&r.key)
                .map(|(role, id)| format!("{role}/{id}"));
            Input::Counts(node, r.message)
        })
        .await?;
    let presence = amod_bus::Presence::watch(session, &keys.every_alive()).await?;
    inbox.local(futures_util::stream::unfold(
        presence,
        |mut presence| async move {
            let change = presence.recv().await;
            Some((Input::Presence(change), presence))
        },
    ));
    let mut publish = tokio::time::interval(PUBLISH_EVERY);
    publish.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    inbox.local(futures_util::stream::unfold(
        publish,
        |mut publish| async move {
            publish.tick().await;
            Some((Input::Publish, publish))
        },
    ));
    Ok(inbox)
}

/// Runs the dashboard on `listener` until `shutdown`.
pub async fn serve(
    listener: TcpListener,
    session: Session,
    city: Arc<City>,
    fleet: String,
    mut shutdown: Shutdown,
) -> Result<DashboardStats, DashboardError> {
    let fleet = fleet.as_str();
    let keys = Keys::new(fleet)?;
    let rejections = Rejections::default();
    let mut board = Board::new(city.clone(), rejections.clone());
    let mut inbox = inbox(&session, &keys, &rejections).await?;
    // Who is alive already, for the first state shown (the watch tells
    // them too, a moment later).
    for key in amod_bus::alive_now(&session, &keys.every_alive()).await? {
        if let Some(node) = keys.alive_of(&key) {
            board.on_presence(node, true);
        }
    }
    let first = StateView::of(&board, fleet, 0, view::resident_bytes(), 0);
    let (state_sender, state) = watch::channel(Arc::new(to_json(&first)));
    let shared = Arc::new(http::Shared {
        city_json: serde_json::to_string(&CityView::of(&city, fleet)).unwrap_or_default(),
        state,
        streams: Arc::new(Semaphore::new(MAX_STREAMS)),
        shutdown: shutdown.clone(),
    });
    let addr = listener.local_addr().map_err(DashboardError::Serve)?;
    let server = {
        let mut stop = shutdown.clone();
        let app = http::router(shared.clone());
        tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(async move { stop.wait().await })
                .await
        })
    };
    // Declared last: whoever sees the token can rely on the subscriptions.
    // A token of its own (the session's id and the port it serves on), so
    // that one of two dashboards going away is not taken for both.
    let token_id = format!("{}-{}", session.zid(), addr.port());
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Dashboard, &token_id)).await?;
    tracing::info!(%addr, "dashboard up: http://{addr}/");
    let mut stats = DashboardStats::default();
    // What was shown last: the board's version and the refusals counted
    // (the inbox counts its own without touching the board).
    let mut published = (board.version(), rejections.total());
    while let Some(admitted) = inbox.next(&mut shutdown).await {
        // Only the run served is shown; the first message of a new one
        // starts the board afresh (docs/protocol.md, "Runs and epochs").
        if admitted.new_run.is_some_and(|run| run.after_another) {
            board.start_run();
        }
        if let Input::Publish = admitted.input {
            let now = (board.version(), rejections.total());
            if now != published {
                published = now;
                let view = StateView::of(
                    &board,
                    fleet,
                    inbox.epoch(),
                    view::resident_bytes(),
                    shared.open_streams(),
                );
                state_sender.send_replace(Arc::new(to_json(&view)));
                stats.published += 1;
            }
            continue;
        }
        admitted.input.apply(&mut board, &keys);
        stats.messages += 1;
    }
    match server.await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(DashboardError::Serve(e)),
        Err(e) => tracing::warn!("the dashboard's HTTP server stopped abnormally: {e}"),
    }
    stats.rejected = rejections.snapshot();
    tracing::info!(published = stats.published, "dashboard down");
    Ok(stats)
}

fn to_json(view: &StateView) -> String {
    serde_json::to_string(view).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
}
