//! The dashboard's HTTP side (axum): the page and its assets, built into
//! the binary; `/api/city` and `/api/state` as JSON; `/events`, the state
//! pushed as server-sent events whenever it changes (no polling).

use std::convert::Infallible;
use std::sync::Arc;

use amod_bus::Shutdown;
use axum::Router;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use tokio::sync::{Semaphore, watch};

/// Event streams served at once at most: each holds a connection and a
/// copy of the state in flight, so their number bounds the memory too.
pub const MAX_STREAMS: usize = 16;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const STYLE_CSS: &str = include_str!("../assets/style.css");

/// What the handlers share.
#[derive(Debug)]
pub(crate) struct Shared {
    /// `/api/city`, made once.
    pub city_json: String,
    /// The newest state, as JSON.
    pub state: watch::Receiver<Arc<String>>,
    /// One permit per event stream.
    pub streams: Arc<Semaphore>,
    /// Ends the event streams (and the server) when it fires.
    pub shutdown: Shutdown,
}

impl Shared {
    /// Event streams open now.
    pub fn open_streams(&self) -> usize {
        MAX_STREAMS - self.streams.available_permits()
    }
}

/// The routes.
pub(crate) fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { with_type("text/html; charset=utf-8", INDEX_HTML) }),
        )
        .route(
            "/app.js",
            get(|| async { with_type("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/style.css",
            get(|| async { with_type("text/css; charset=utf-8", STYLE_CSS) }),
        )
        .route("/api/city", get(city))
        .route("/api/state", get(state))
        .route("/events", get(events))
        .with_state(shared)
}

fn with_type(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

async fn city(State(shared): State<Arc<Shared>>) -> Response {
    json(shared.city_json.clone())
}

async fn state(State(shared): State<Arc<Shared>>) -> Response {
    let state = shared.state.borrow().clone();
    json(state.as_str().to_owned())
}

fn json(body: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

/// The state as server-sent events (`event: state`): the current one at
/// once, then each new one; a client slower than the updates gets the
/// newest only. Ends when the dashboard stops.
async fn events(State(shared): State<Arc<Shared>>) -> Response {
    let Ok(permit) = shared.streams.clone().try_acquire_owned() else {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("too many event streams open (at most {MAX_STREAMS})"),
        )
            .into_response();
    };
    let start = (shared.state.clone(), shared.shutdown.clone(), permit, true);
    let stream = futures_util::stream::unfold(
        start,
        |(mut state, mut shutdown, permit, first)| async move {
            if !first {
                tokio::select! {
                    changed = state.changed() => changed.ok()?,
                    _ = shutdown.wait() => return None,
                }
            }
            let json = state.borrow_and_update().clone();
            let event = Event::default().event("state").data(json.as_str());
            Some((Ok::<_, Infallible>(event), (state, shutdown, permit, false)))
        },
    );
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}
