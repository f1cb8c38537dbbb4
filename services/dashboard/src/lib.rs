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

use amod_bus::{BusError, Rejections, Session, Shutdown, Subscription};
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

/// The bus side of the dashboard: what it subscribes to.
struct Feeds {
    clock: Subscription<Tick>,
    vehicles: Subscription<RegionVehicles>,
    requests: Subscription<RequestEvents>,
    reports: Subscription<RegionReport>,
    plan: Subscription<TransferPlan>,
    targets: Subscription<TargetBatch>,
    lp_targets: Subscription<TargetBatch>,
    counts: Subscription<RejectionCounts>,
    presence: amod_bus::Presence,
}

impl Feeds {
    async fn new(
        session: &Session,
        keys: &Keys,
        rejections: &Rejections,
    ) -> Result<Self, BusError> {
        let r = || rejections.clone();
        Ok(Self {
            clock: Subscription::new(session, &keys.clock(), r()).await?,
            vehicles: Subscription::new(session, &keys.all_region_vehicles(), r()).await?,
            requests: Subscription::new(session, &keys.requests(), r()).await?,
            reports: Subscription::new(session, &keys.all_region_reports(), r()).await?,
            plan: Subscription::new(session, &keys.plan(), r()).await?,
            targets: Subscription::new(session, &keys.all_region_targets(), r()).await?,
            lp_targets: Subscription::new(session, &keys.lp_targets(), r()).await?,
            counts: Subscription::new(session, &keys.all_rejections(), r()).await?,
            presence: amod_bus::Presence::watch(session, &keys.every_alive()).await?,
        })
    }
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
    let mut runs = amod_bus::Runs::watch(&session, &keys).await?;
    let mut feeds = Feeds::new(&session, &keys, &rejections).await?;
    // Who is alive already (the watch sees changes only).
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
    let mut published = board.version();
    let mut publish = tokio::time::interval(PUBLISH_EVERY);
    publish.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        // Only the run served is shown; the first message of a new one
        // starts the board afresh (docs/protocol.md, "Runs and epochs").
        macro_rules! admit {
            ($epoch:expr, $part:expr) => {
                match runs.take($epoch) {
                    Ok(true) => board.start_run(),
                    Ok(false) => {}
                    Err(refusal) => {
                        board.reject(format!("{}: {}", $part, refusal.reason()));
                        continue;
                    }
                }
            };
        }
        tokio::select! {
            _ = runs.next() => continue,
            Some(tick) = feeds.clock.recv() => {
                admit!(tick.message.epoch, "clock");
                board.on_tick(&tick.message);
                if tick.message.last {
                    runs.end();
                }
            }
            Some(snapshot) = feeds.vehicles.recv() => {
                admit!(snapshot.message.epoch, "region/*/vehicles");
                board.on_snapshot(keys.region_of(&snapshot.key), snapshot.message);
            }
            Some(events) = feeds.requests.recv() => {
                admit!(events.message.epoch, "requests");
                board.on_events(&events.message);
            }
            Some(report) = feeds.reports.recv() => {
                admit!(report.message.epoch, "region/*/report");
                board.on_report(keys.region_of(&report.key), report.message);
            }
            Some(plan) = feeds.plan.recv() => {
                admit!(plan.message.epoch, "plan");
                board.on_plan(&plan.message);
            }
            Some(batch) = feeds.targets.recv() => {
                admit!(batch.message.epoch, "region/*/targets");
                board.on_targets(Some(keys.region_of(&batch.key).unwrap_or(u32::MAX)), &batch.message);
            }
            Some(batch) = feeds.lp_targets.recv() => {
                admit!(batch.message.epoch, "lp/targets");
                board.on_targets(None, &batch.message);
            }
            Some(counts) = feeds.counts.recv() => {
                let Some((role, id)) = keys.rejections_of(&counts.key) else { continue };
                admit!(counts.message.epoch, "rejections");
                board.on_node_counts(&format!("{role}/{id}"), &counts.message);
            }
            change = feeds.presence.recv() => {
                if let Some(node) = keys.alive_of(&change.key) {
                    board.on_presence(node, change.alive);
                }
            }
            _ = publish.tick() => {
                if board.version() != published {
                    published = board.version();
                    let view = StateView::of(
                        &board,
                        fleet,
                        runs.epoch(),
                        view::resident_bytes(),
                        shared.open_streams(),
                    );
                    state_sender.send_replace(Arc::new(to_json(&view)));
                    stats.published += 1;
                }
                continue;
            }
            _ = shutdown.wait() => break,
        }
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
