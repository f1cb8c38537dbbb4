//! The runs a long-running node serves, one after another.
//!
//! A node keeps the state of the run it serves (the last tick released,
//! the step counts, the DeePC past); the next run starts again from tick 1
//! and must find the node fresh. [`Runs`] is the node loop's [`RunGate`]
//! fed with the system clock and with the fleet's liveliness: the fleet
//! holds a token for the whole of its run, and it goes away when the run
//! ends or one liveliness lease after the fleet died, which ends the run
//! served just as its last tick does. A message of a new run then makes
//! the node start afresh before it takes it in hand, so a second run on
//! the same nodes is served from its first tick; a run that is merely over
//! (an embedded run being shut down) keeps its state and counters until
//! the node stops, and a run whose fleet only lost its router for a while
//! goes on as before (its epoch has not changed).
//!
//! A peer cannot end a run by declaring tokens: only a fleet token that
//! goes away counts.

use std::time::Instant;

use amod_proto::Keys;
use amod_proto::keys::Role;
use tokio::sync::mpsc;

use crate::run_gate::{Admit, RunGate, RunRefusal};
use crate::{BusError, Session, zenoh_error};

/// The run a node's loop serves: see the module's documentation.
#[derive(Debug)]
pub struct Runs {
    gate: RunGate,
    fleet_gone: mpsc::Receiver<()>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Runs {
    /// Watches the fleet tokens of `keys`' deployment; serves no run yet.
    pub async fn watch(session: &Session, keys: &Keys) -> Result<Self, BusError> {
        let pattern = keys.all_alive(Role::Fleet);
        let (sender, fleet_gone) = mpsc::channel(8);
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
            gate: RunGate::new(),
            fleet_gone,
            _subscriber: subscriber,
        })
    }

    /// Waits until a fleet token goes away, then ends the run served.
    /// Pending for ever once the session is closed.
    pub async fn next(&mut self) {
        match self.fleet_gone.recv().await {
            Some(()) => self.gate.end(),
            None => std::future::pending().await,
        }
    }

    /// Whether a message of run `epoch` is taken now ([`RunGate::admit`]).
    pub fn admit(&mut self, epoch: u64) -> Admit {
        self.gate.admit(epoch, Instant::now(), crate::unix_now_s())
    }

    /// [`Runs::admit`] for a node loop: `Ok(true)` when the message is the
    /// first of a new run and the node, having served another, must start
    /// afresh before it takes it in hand (a node that served none is fresh
    /// already, and may hold ticks of its own clock); `Ok(false)` to take
    /// it as it is; the refusal to count otherwise (logged once per reason
    /// by the node's rejection counter).
    pub fn take(&mut self, epoch: u64) -> Result<bool, RunRefusal> {
        let served = self.epoch();
        match self.admit(epoch) {
            Admit::Current => Ok(false),
            Admit::NewRun => {
                tracing::info!(epoch, "serving a new run");
                Ok(served != 0)
            }
            Admit::Refused(refusal) => Err(refusal),
        }
    }

    /// The run served said it is over (its last tick).
    pub fn end(&mut self) {
        self.gate.end();
    }

    /// The epoch of the run served, for the node's answers (0 before any).
    pub fn epoch(&self) -> u64 {
        self.gate.epoch()
    }
}
