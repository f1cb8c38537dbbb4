//! Which run a node serves: run epochs (docs/protocol.md, "Runs and epochs").
//!
//! Every message of a run carries its epoch: the Unix time of the run's
//! start in microseconds, set by the fleet ([`new_epoch`]). A node serves one
//! run at a time. [`RunGate`] admits the messages of that run and refuses
//! (to be counted) those of any other, so a message of the previous run, a
//! second fleet under the same name or a forged message cannot mix into
//! the run served. It takes a new epoch only once the run it serves is over:
//! its last tick was seen ([`RunGate::end`]), its fleet's liveliness token
//! went away (also [`RunGate::end`]), or nothing of it came for
//! [`RUN_SILENCE`], one liveliness lease: so one forged message with a new
//! epoch cannot reset a node in the middle of a run. A fresh node takes
//! the first epoch that comes, only if it names a start within
//! [`EPOCH_MAX_AGE_S`] before now and [`EPOCH_MAX_LEAD_S`] after: a
//! restarted node rejoins the run in progress, a wild epoch is refused.
//!
//! The gate is pure (time is passed in): the node loops feed it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How long the run served may be silent before another run is taken: one
/// Zenoh liveliness lease (its default, 10 s).
pub const RUN_SILENCE: Duration = Duration::from_secs(10);

/// Oldest start a node takes a run for, seconds before now: a run may last
/// for weeks, and a node restarted during it rejoins it.
pub const EPOCH_MAX_AGE_S: f64 = 30.0 * 24.0 * 3600.0;

/// Latest start a node takes a run for, seconds after now (clock skew
/// between machines).
pub const EPOCH_MAX_LEAD_S: f64 = 300.0;

/// A new run's epoch: the Unix time now in microseconds, strictly larger
/// than any epoch this process made before.
pub fn new_epoch() -> u64 {
    static LAST: AtomicU64 = AtomicU64::new(0);
    let now = (crate::unix_now_s() * 1e6) as u64;
    let previous = LAST
        .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |last| {
            Some(now.max(last + 1))
        })
        .unwrap_or(0);
    now.max(previous + 1)
}

/// What the gate says of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// A message of the run served.
    Current,
    /// The first message of a new run: the node starts its state afresh
    /// before it takes the message in hand.
    NewRun,
    /// Refused (and to be counted).
    Refused(RunRefusal),
}

/// Why a message's epoch was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunRefusal {
    /// It belongs to another run than the one served, which is not over.
    OtherRun,
    /// Its epoch names a start too long ago or in the future.
    OutsideWindow,
}

impl RunRefusal {
    /// The reason counted.
    pub fn reason(self) -> &'static str {
        match self {
            Self::OtherRun => "message of another run (epoch) while the run served goes on",
            Self::OutsideWindow => "epoch outside the window of a run's start",
        }
    }
}

/// The run a node serves; see the module's documentation.
#[derive(Debug, Clone, Default)]
pub struct RunGate {
    current: Option<u64>,
    over: bool,
    last_heard: Option<Instant>,
}

impl RunGate {
    /// A fresh node's gate: it serves no run yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The epoch of the run served (0 before the first).
    pub fn epoch(&self) -> u64 {
        self.current.unwrap_or(0)
    }

    /// Whether a message of run `epoch`, come at `now` (`unix_now_s` on
    /// the system clock), is taken.
    pub fn admit(&mut self, epoch: u64, now: Instant, unix_now_s: f64) -> Admit {
        if self.current == Some(epoch) {
            self.last_heard = Some(now);
            return Admit::Current;
        }
        let start_s = epoch as f64 / 1e6;
        if !(unix_now_s - EPOCH_MAX_AGE_S..=unix_now_s + EPOCH_MAX_LEAD_S).contains(&start_s) {
            return Admit::Refused(RunRefusal::OutsideWindow);
        }
        let silent = self
            .last_heard
            .is_none_or(|heard| now.saturating_duration_since(heard) >= RUN_SILENCE);
        if self.current.is_some() && !self.over && !silent {
            return Admit::Refused(RunRefusal::OtherRun);
        }
        *self = Self {
            current: Some(epoch),
            over: false,
            last_heard: Some(now),
        };
        Admit::NewRun
    }

    /// The run served is over (its last tick was seen, or its fleet went
    /// away): the next epoch that comes is taken. Its own messages still are.
    pub fn end(&mut self) {
        self.over = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW_S: f64 = 1.8e9;

    fn epoch_at(unix_s: f64) -> u64 {
        (unix_s * 1e6) as u64
    }

    #[test]
    fn a_fresh_node_takes_a_recent_run_and_then_only_it() {
        let t0 = Instant::now();
        let mut gate = RunGate::new();
        let run = epoch_at(NOW_S - 3600.0);
        assert_eq!(gate.admit(run, t0, NOW_S), Admit::NewRun);
        assert_eq!(gate.epoch(), run);
        assert_eq!(gate.admit(run, t0, NOW_S), Admit::Current);
        let other = epoch_at(NOW_S - 10.0);
        assert_eq!(
            gate.admit(other, t0 + Duration::from_secs(1), NOW_S),
            Admit::Refused(RunRefusal::OtherRun)
        );
        assert_eq!(gate.epoch(), run);
    }

    #[test]
    fn wild_epochs_are_refused_even_by_a_fresh_node() {
        let t0 = Instant::now();
        let mut gate = RunGate::new();
        for wild in [
            1,
            epoch_at(NOW_S - 40.0 * 86_400.0),
            epoch_at(NOW_S + 3600.0),
            u64::MAX,
        ] {
            assert_eq!(
                gate.admit(wild, t0, NOW_S),
                Admit::Refused(RunRefusal::OutsideWindow),
                "{wild}"
            );
        }
        assert_eq!(gate.epoch(), 0);
    }

    #[test]
    fn a_new_run_is_taken_once_the_served_one_is_over_or_silent() {
        let t0 = Instant::now();
        let first = epoch_at(NOW_S - 100.0);
        let second = epoch_at(NOW_S - 1.0);
        // Over: its last tick seen.
        let mut gate = RunGate::new();
        gate.admit(first, t0, NOW_S);
        gate.end();
        assert_eq!(gate.admit(first, t0, NOW_S), Admit::Current);
        assert_eq!(gate.admit(second, t0, NOW_S), Admit::NewRun);
        assert_eq!(
            gate.admit(first, t0, NOW_S),
            Admit::Refused(RunRefusal::OtherRun)
        );
        // Silent for a lease: every message of the run resets the wait.
        let mut gate = RunGate::new();
        gate.admit(first, t0, NOW_S);
        let almost = t0 + RUN_SILENCE - Duration::from_millis(1);
        assert_eq!(gate.admit(first, almost, NOW_S), Admit::Current);
        assert_eq!(
            gate.admit(second, almost + Duration::from_millis(5), NOW_S),
            Admit::Refused(RunRefusal::OtherRun)
        );
        assert_eq!(
            gate.admit(second, almost + RUN_SILENCE, NOW_S),
            Admit::NewRun
        );
    }

    #[test]
    fn epochs_made_here_are_recent_and_strictly_increasing() {
        let a = new_epoch();
        let b = new_epoch();
        assert!(b > a);
        let mut gate = RunGate::new();
        assert_eq!(
            gate.admit(b, Instant::now(), crate::unix_now_s()),
            Admit::NewRun
        );
    }
}
