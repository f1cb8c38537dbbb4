//! When a fleet's run is over, for nodes that outlive it.
//!
//! A long-running node keeps the state of the run it serves (the last tick
//! released, the step counts, the DeePC past). When that run is over, the
//! next run starts again from tick 1 and would look stale. The fleet holds
//! a liveliness token for the whole of its run; it goes away when the run
//! ends, or one liveliness lease after the fleet died. [`RunEnds`] notes
//! that, and the node starts its state afresh at the first message after
//! it: so a second run on the same nodes is served from its first tick,
//! and a run that is merely over (an embedded run being shut down) keeps
//! its state and counters until the node stops.
//!
//! A peer cannot trigger this by declaring tokens: only a fleet token that
//! goes away counts, and only a message after it resets the node.

use amod_proto::Keys;
use amod_proto::keys::Role;
use tokio::sync::mpsc;

use crate::{BusError, Session, zenoh_error};

/// Notes the end of fleet runs (the fleet's liveliness token going away).
#[derive(Debug)]
pub struct RunEnds {
    receiver: mpsc::Receiver<()>,
    over: bool,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl RunEnds {
    /// Watches the fleet tokens of `keys`' deployment.
    pub async fn watch(session: &Session, keys: &Keys) -> Result<Self, BusError> {
        let pattern = keys.all_alive(Role::Fleet);
        let (sender, receiver) = mpsc::channel(8);
        let subscriber = session
            .liveliness()
            .declare_subscriber(&pattern)
            .callback(move |sample| {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    // A full queue already says a run ended.
                    let _ = sender.try_send(());
                }
            })
            .await
            .map_err(zenoh_error(format!("watching liveliness {pattern}")))?;
        Ok(Self {
            receiver,
            over: false,
            _subscriber: subscriber,
        })
    }

    /// Waits until a fleet token goes away, then notes that the run is over.
    /// Pending for ever once the session is closed.
    pub async fn next(&mut self) {
        match self.receiver.recv().await {
            Some(()) => self.over = true,
            None => std::future::pending().await,
        }
    }

    /// Whether a run ended since the last call: the node must start afresh
    /// before it takes the message in hand.
    pub fn take_over(&mut self) -> bool {
        std::mem::take(&mut self.over)
    }
}
