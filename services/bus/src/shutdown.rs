//! The graceful-shutdown signal every node and binary stops on (after
//! mini-redis), and its trigger on SIGINT and SIGTERM.

use std::sync::Arc;

use tokio_util::sync::{CancellationToken, DropGuard};

/// Fires a [`Shutdown`]: by [`ShutdownTrigger::trigger`], or when its
/// last clone is dropped (a node whose owner went away stops too).
#[derive(Debug, Clone)]
pub struct ShutdownTrigger {
    token: CancellationToken,
    _on_drop: Arc<DropGuard>,
}

impl ShutdownTrigger {
    /// Asks every listener to stop.
    pub fn trigger(&self) {
        self.token.cancel();
    }
}

/// A graceful-shutdown signal (after mini-redis): cheap to clone, every clone
/// sees the trigger. A `tokio_util` cancellation token underneath.
#[derive(Debug, Clone)]
pub struct Shutdown(CancellationToken);

impl Shutdown {
    /// A new signal and its trigger.
    pub fn new() -> (ShutdownTrigger, Shutdown) {
        let token = CancellationToken::new();
        let trigger = ShutdownTrigger {
            token: token.clone(),
            _on_drop: Arc::new(token.clone().drop_guard()),
        };
        (trigger, Shutdown(token))
    }

    /// Whether it has fired.
    pub fn is_triggered(&self) -> bool {
        self.0.is_cancelled()
    }

    /// Waits until it fires (or its trigger is gone).
    pub async fn wait(&mut self) {
        self.0.cancelled().await;
    }
}

/// Fires `trigger` on SIGINT or SIGTERM (Ctrl-C elsewhere than Unix).
///
/// The handlers are registered before it returns, so that a signal arriving
/// any time after the call stops the process cleanly: registered in the
/// spawned task instead, a SIGTERM in the moment before that task first ran
/// took the default action and killed the process (a router or a node
/// signalled as soon as it listens: `services/router/tests/router.rs`).
/// Call it before the session opens. Must be called within a tokio runtime.
pub fn trigger_on_signals(trigger: ShutdownTrigger) {
    let signal = signal_listener();
    tokio::spawn(async move {
        signal.await;
        tracing::info!("signal received: shutting down");
        trigger.trigger();
    });
}

/// A future that ends at the first SIGINT or SIGTERM, its handlers already
/// registered when this returns.
#[cfg(unix)]
fn signal_listener() -> impl Future<Output = ()> + Send + 'static {
    use tokio::signal::unix::{SignalKind, signal};
    let handlers = (
        signal(SignalKind::interrupt()),
        signal(SignalKind::terminate()),
    );
    async move {
        match handlers {
            (Ok(mut int), Ok(mut term)) => {
                tokio::select! {
                    _ = int.recv() => {}
                    _ = term.recv() => {}
                }
            }
            _ => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
}

#[cfg(not(unix))]
fn signal_listener() -> impl Future<Output = ()> + Send + 'static {
    async {
        let _ = tokio::signal::ctrl_c().await;
    }
}
