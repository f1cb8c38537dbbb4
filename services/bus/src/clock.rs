//! Where a node's ticks come from (docs/simulator.md, "On the bus"): the fleet's `clock` topic
//! (lockstep, or a simulator in live mode), or, for a fleet that publishes
//! no clock (a real fleet), the node's own wall-clock timers.
//!
//! Own timers are aligned to the Unix epoch: tick `s` is due at virtual time
//! `s · T_l`, with virtual time = Unix time × speed. Every node (and a fleet
//! that tags its snapshots the same way) computes the same tick numbers from
//! its own clock, without talking to the others; clocks synchronized by NTP
//! agree to well within a tick.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use amod_proto::ticks::{TickRule, TickRuleError, Timeline};
use amod_proto::v1::Tick;

use crate::{BusError, Received, Rejections, Session, Subscription};

/// Why a wall clock cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClockError {
    /// The speed is not a positive finite number.
    #[error("the clock speed must be a positive number (got {0})")]
    BadSpeed(f64),
    /// T_l and T_u make no tick rule.
    #[error(transparent)]
    Rule(#[from] TickRuleError),
}

/// Ticks every `T_l` of virtual time, aligned to the Unix epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct WallClock {
    tick_s: f64,
    timeline: Timeline,
    speed: f64,
    seed: u64,
    /// The last tick returned by [`WallClock::next`].
    last: u64,
}

impl WallClock {
    /// A clock of period `tick_s` (T_l) with upper steps every `upper_s`
    /// (T_u), running `speed` virtual seconds per wall second (1 for a real
    /// fleet); its ticks carry `seed` as the run's seed.
    pub fn new(tick_s: f64, upper_s: f64, speed: f64, seed: u64) -> Result<Self, ClockError> {
        let rule = TickRule::from_periods(tick_s, upper_s)?;
        if !(speed.is_finite() && speed > 0.0) {
            return Err(ClockError::BadSpeed(speed));
        }
        Ok(Self {
            tick_s,
            timeline: Timeline::wall(rule),
            speed,
            seed,
            last: 0,
        })
    }

    /// The tick rule it follows.
    pub fn rule(&self) -> TickRule {
        self.timeline.rule()
    }

    /// The last tick due at or before `unix_s` (seconds since the epoch).
    pub fn seq_at(&self, unix_s: f64) -> u64 {
        (unix_s * self.speed / self.tick_s).floor() as u64
    }

    /// Whether a fleet message of tick `seq` is within [`MAX_SKEW_TICKS`] of
    /// this clock now.
    pub fn is_near(&self, seq: u64) -> bool {
        seq.abs_diff(self.seq_at(unix_now_s())) <= MAX_SKEW_TICKS
    }

    /// When tick `seq` is due, seconds since the epoch.
    pub fn due_unix_s(&self, seq: u64) -> f64 {
        seq as f64 * self.tick_s / self.speed
    }

    /// The tick `seq`: lower layer due; an upper step ends where the tick
    /// rule says ([`Timeline::wall`]: at every `T_u / T_l`-th tick, step
    /// `seq / (T_u / T_l)`); never lockstep, never a warm-up, never the
    /// last. It is not on the wire, so it carries no epoch: the fleet's
    /// snapshots carry the run's.
    pub fn tick(&self, seq: u64) -> Tick {
        let upper_step = self.timeline.upper_step_ended(seq);
        Tick {
            seq,
            sim_time_ms: (seq as f64 * self.tick_s * 1000.0).round() as u64,
            lower_due: true,
            upper_due: upper_step.is_some(),
            upper_step: upper_step.unwrap_or(0),
            run_seed: self.seed,
            lockstep: false,
            warmup: false,
            epoch: 0,
            last: false,
        }
    }

    /// Waits for the tick after the last one returned (the first: the next
    /// boundary from now) and returns it; a tick already due is returned at
    /// once. Cancel-safe: the state changes only when a tick is returned,
    /// so a wait cut short (by `select!`) waits for the same tick again.
    /// After a stall of more than [`MAX_LAG_TICKS`], it jumps to the latest
    /// tick due (live mode acts on the latest).
    pub async fn next(&mut self) -> Tick {
        let now = self.seq_at(unix_now_s());
        let mut seq = if self.last == 0 {
            now + 1
        } else {
            self.last + 1
        };
        if now > seq + MAX_LAG_TICKS {
            seq = now;
        }
        let wait = self.due_unix_s(seq) - unix_now_s();
        if wait > 0.0 {
            tokio::time::sleep(Duration::from_secs_f64(wait)).await;
        }
        self.last = seq;
        self.tick(seq)
    }
}

/// Ticks a [`WallClock`] may fall behind before it skips to the latest.
pub const MAX_LAG_TICKS: u64 = 2;

/// How far (in ticks) a fleet's message may be from a node's own clock: a
/// message farther off comes from a fleet that numbers its ticks otherwise
/// (another speed, or a clock of its own), and is refused.
pub const MAX_SKEW_TICKS: u64 = 10;

/// The reason counted for a message refused by [`WallClock::is_near`].
pub const OFF_CLOCK: &str =
    "tick far from this node's own clock (does the fleet number its ticks like it?)";

/// Seconds since the Unix epoch, now.
pub fn unix_now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A node's source of ticks.
#[derive(Debug)]
pub enum Clock {
    /// The fleet's `clock` topic.
    Fleet(Subscription<Tick>),
    /// The node's own timers.
    Wall(WallClock),
}

impl Clock {
    /// Subscribes to `clock_key`, or, given a wall clock, uses it instead.
    pub async fn new(
        session: &Session,
        clock_key: &str,
        wall: Option<WallClock>,
        rejections: Rejections,
    ) -> Result<Self, BusError> {
        Ok(match wall {
            Some(wall) => Self::Wall(wall),
            None => Self::Fleet(Subscription::new(session, clock_key, rejections).await?),
        })
    }

    /// Whether a fleet message of tick `seq` is refused: on the node's own
    /// clock, when it is too far from it to share its numbering
    /// ([`WallClock::is_near`]); never with the fleet's clock.
    pub fn refuses(&self, seq: u64) -> bool {
        match self {
            Self::Fleet(_) => false,
            Self::Wall(wall) => !wall.is_near(seq),
        }
    }

    /// Whether the ticks are the node's own (not on the wire: they carry no
    /// run epoch, the fleet's snapshots do).
    pub fn is_own(&self) -> bool {
        matches!(self, Self::Wall(_))
    }

    /// The next tick; `None` once the fleet's session is closed.
    pub async fn recv(&mut self) -> Option<Received<Tick>> {
        match self {
            Self::Fleet(subscription) => subscription.recv().await,
            Self::Wall(wall) => Some(Received {
                key: "own clock".into(),
                message: wall.next().await,
            }),
        }
    }
}

/// The clock flags every node binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ClockArgs {
    /// Act on this node's own wall-clock timers (every T_l and T_u of the
    /// scenario, aligned to the Unix epoch, so that every node numbers the
    /// ticks alike) instead of the fleet's clock: for a fleet that publishes
    /// none (a real fleet, or `amod-sim run --live --no-clock`).
    #[arg(long)]
    pub own_clock: bool,
    /// With --own-clock: virtual seconds per wall-clock second (1 for a real
    /// fleet; the simulator's --speed for `amod-sim run --live --no-clock`).
    #[arg(long, default_value_t = 1.0, requires = "own_clock", value_name = "X")]
    pub clock_speed: f64,
    /// With --own-clock: the seed of the node's random choices (a fleet's
    /// clock carries the run's seed instead).
    #[arg(long, default_value_t = 1, requires = "own_clock", value_name = "N")]
    pub clock_seed: u64,
}

impl ClockArgs {
    /// The wall clock asked for, with the scenario's T_l and T_u.
    pub fn wall_clock(&self, tick_s: f64, upper_s: f64) -> Result<Option<WallClock>, ClockError> {
        if !self.own_clock {
            return Ok(None);
        }
        WallClock::new(tick_s, upper_s, self.clock_speed, self.clock_seed).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_numbered_from_the_epoch_with_upper_steps_every_t_u() {
        let clock = WallClock::new(30.0, 600.0, 1.0, 7).unwrap_or_else(|e| panic!("{e}"));
        // 2026-12-12 12:00:00 UTC is a multiple of 10 minutes.
        let noon = 1_797_076_800.0;
        assert_eq!(clock.seq_at(noon), 59_902_560);
        assert_eq!(clock.seq_at(noon + 29.9), 59_902_560);
        assert_eq!(clock.seq_at(noon + 30.0), 59_902_561);
        assert_eq!(clock.due_unix_s(59_902_561), noon + 30.0);
        let upper = clock.tick(59_902_560);
        assert!(upper.upper_due && upper.lower_due && !upper.lockstep && !upper.warmup);
        assert_eq!((upper.upper_step, upper.run_seed), (2_995_128, 7));
        let lower = clock.tick(59_902_561);
        assert!(!lower.upper_due);
        assert_eq!(lower.upper_step, 0);
        // Faster virtual time: ten times as many ticks.
        let fast = WallClock::new(30.0, 600.0, 10.0, 7).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(fast.seq_at(noon), 599_025_600);
    }

    #[test]
    fn bad_periods_are_refused() {
        assert!(WallClock::new(30.0, 600.0, 0.0, 1).is_err());
        assert!(WallClock::new(0.0, 600.0, 1.0, 1).is_err());
        assert!(WallClock::new(30.0, f64::NAN, 1.0, 1).is_err());
        assert_eq!(
            WallClock::new(30.0, 100.0, 1.0, 1),
            Err(ClockError::Rule(TickRuleError::NotWhole {
                tick_s: 30.0,
                upper_s: 100.0
            }))
        );
    }

    #[tokio::test]
    async fn a_wait_cut_short_waits_for_the_same_tick_again() {
        let mut clock = WallClock::new(0.2, 0.8, 1.0, 1).unwrap_or_else(|e| panic!("{e}"));
        let first = clock.next().await.seq;
        // Cut the wait for the next tick short, past its boundary.
        let cut = tokio::time::timeout(Duration::from_millis(1), clock.next()).await;
        assert!(cut.is_err());
        tokio::time::sleep(Duration::from_millis(250)).await;
        // The tick whose wait was cut is still the next one, at once.
        assert_eq!(clock.next().await.seq, first + 1);
        assert_eq!(clock.next().await.seq, first + 2);
    }

    #[tokio::test]
    async fn next_waits_for_the_boundary_and_never_repeats_a_tick() {
        let mut clock = WallClock::new(0.05, 0.2, 1.0, 1).unwrap_or_else(|e| panic!("{e}"));
        let first = clock.next().await;
        assert!(unix_now_s() >= clock.due_unix_s(first.seq) - 1e-3);
        let second = clock.next().await;
        assert!(second.seq > first.seq);
    }
}
