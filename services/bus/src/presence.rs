//! Who comes and goes: the liveliness tokens under a pattern, as a stream
//! of changes a loop drains when it likes (the fleet, to see a node go
//! away at once instead of after its silence), and the one-shot helpers:
//! declare a token, list the tokens alive, wait for one.

use tokio::sync::mpsc;

use crate::{BusError, Session, zenoh_error};

/// Changes kept until drained; more are dropped (and counted), since a
/// peer could declare and undeclare tokens without end.
const CAPACITY: usize = 256;

/// One change of a liveliness token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PresenceChange {
    /// The token's key.
    pub key: String,
    /// Declared (`true`) or gone (`false`: undeclared, or its session lost).
    pub alive: bool,
}

/// The liveliness changes under one pattern, since the watch began: first
/// an arrival for each token alive when it began, then the changes.
#[derive(Debug)]
pub struct Presence {
    changes: mpsc::Receiver<PresenceChange>,
    /// Departures kept by [`Presence::forget_arrivals`], given out first.
    kept: std::collections::VecDeque<PresenceChange>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Presence {
    /// Watches the tokens under `pattern`.
    ///
    /// With Zenoh's `history`: the tokens alive already are declared to
    /// this watch, so their departure is seen too. Without it, a client of
    /// a router that had listed a token with a liveliness query (as every
    /// node's startup does) was sent that token's undeclaration but never
    /// its declaration, and Zenoh dropped it ("Unknown token"): a region
    /// node killed and restarted by Docker within the silence limit left no
    /// trace (`deploy/smoke.sh`, check 4).
    pub async fn watch(session: &Session, pattern: &str) -> Result<Self, BusError> {
        let (sender, changes) = mpsc::channel(CAPACITY);
        let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let lost = dropped.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(pattern)
            .history(true)
            .callback(move |sample| {
                let change = PresenceChange {
                    key: sample.key_expr().as_str().to_owned(),
                    alive: sample.kind() == zenoh::sample::SampleKind::Put,
                };
                if sender.try_send(change).is_err() {
                    lost.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .await
            .map_err(zenoh_error(format!("watching liveliness {pattern}")))?;
        Ok(Self {
            changes,
            kept: std::collections::VecDeque::new(),
            dropped,
            _subscriber: subscriber,
        })
    }

    /// Waits for the next change (pending for ever once the session is
    /// closed).
    pub async fn recv(&mut self) -> PresenceChange {
        if let Some(change) = self.kept.pop_front() {
            return change;
        }
        match self.changes.recv().await {
            Some(change) => change,
            None => std::future::pending().await,
        }
    }

    /// The next change already received, if any.
    pub fn try_recv(&mut self) -> Option<PresenceChange> {
        self.kept
            .pop_front()
            .or_else(|| self.changes.try_recv().ok())
    }

    /// Forgets the arrivals received so far and keeps the departures: for
    /// a watcher that has made sure by itself who is alive (a fleet that
    /// waited for its nodes), the arrivals of the watch's start are no news,
    /// while a departure since may be.
    pub fn forget_arrivals(&mut self) {
        while let Ok(change) = self.changes.try_recv() {
            self.kept.push_back(change);
        }
        self.kept.retain(|change| !change.alive);
    }

    /// Changes received and not yet given out.
    pub fn queued(&self) -> usize {
        self.kept.len() + self.changes.len()
    }

    /// Changes dropped because they were not drained in time.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Declares the liveliness token `key`; it lives as long as the returned value.
pub async fn declare_alive(
    session: &Session,
    key: String,
) -> Result<zenoh::liveliness::LivelinessToken, BusError> {
    session
        .liveliness()
        .declare_token(key.clone())
        .await
        .map_err(zenoh_error(format!("declaring liveliness token {key}")))
}

/// The keys of the liveliness tokens alive now under `pattern`.
pub async fn alive_now(session: &Session, pattern: &str) -> Result<Vec<String>, BusError> {
    let replies = session
        .liveliness()
        .get(pattern)
        .await
        .map_err(zenoh_error(format!("querying liveliness {pattern}")))?;
    let mut keys = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            keys.push(sample.key_expr().as_str().to_owned());
        }
    }
    keys.sort();
    Ok(keys)
}

/// Waits until a liveliness token under `pattern` is alive, polling every
/// 20 ms for at most `timeout`; whether one came.
pub async fn wait_alive(
    session: &Session,
    pattern: &str,
    timeout: std::time::Duration,
) -> Result<bool, BusError> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        if !alive_now(session, pattern).await?.is_empty() {
            return Ok(true);
        }
        if tokio::time::Instant::now() >= deadline {
            return Ok(false);
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
}
