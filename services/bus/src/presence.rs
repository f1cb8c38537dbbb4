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

/// The liveliness changes under one pattern, since the watch began.
#[derive(Debug)]
pub struct Presence {
    changes: mpsc::Receiver<PresenceChange>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Presence {
    /// Watches the tokens under `pattern`.
    pub async fn watch(session: &Session, pattern: &str) -> Result<Self, BusError> {
        let (sender, changes) = mpsc::channel(CAPACITY);
        let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let lost = dropped.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(pattern)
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
            dropped,
            _subscriber: subscriber,
        })
    }

    /// Waits for the next change (pending for ever once the session is
    /// closed).
    pub async fn recv(&mut self) -> PresenceChange {
        match self.changes.recv().await {
            Some(change) => change,
            None => std::future::pending().await,
        }
    }

    /// The next change already received, if any.
    pub fn try_recv(&mut self) -> Option<PresenceChange> {
        self.changes.try_recv().ok()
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
