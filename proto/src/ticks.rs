//! The tick rule (docs/protocol.md, "Ticks"), written once for the fleet,
//! the nodes' own clocks, the dashboard and the exported `timing.json`
//! (which the Python packages read instead of a copy of the rule).
//!
//! Ticks come every `T_l`; an upper step is `T_u`, a whole number
//! `T_u / T_l` of ticks. A [`Timeline`] numbers ticks from an origin tick
//! (its `seq`, and the upper step it begins). **A tick ends an upper step
//! when it lies a positive whole number of upper steps after its
//! timeline's origin**: the origin tick ends none, the tick `T_u / T_l`
//! after it ends the first (`upper_step = origin step + 1`), and so on. A
//! tick ending step `m` begins step `m + 1`.
//!
//! The three timelines of the project:
//!
//! - a fleet with its clock on the wire ([`Timeline::run`]): tick 1 at
//!   simulated time 0 is the origin; tick `1 + m·T_u/T_l` ends step `m`;
//! - a node's own wall clock ([`Timeline::wall`]): tick `s` at Unix time
//!   `s·T_l` (over the clock's speed), origin tick 0; tick `s` ends step
//!   `s / (T_u/T_l)` when it is a multiple of it;
//! - a fleet without a clock on the wire ([`Timeline::starting_at`]): it
//!   numbers its ticks like the nodes' wall clocks and starts at one of
//!   their upper-step boundaries `b`, its origin; tick `b + m·T_u/T_l`
//!   ends step `b/(T_u/T_l) + m`, as on the wall clock. The one tick the
//!   two disagree on is the run's first: a wall clock knows no runs and
//!   ends step `b/(T_u/T_l)` there, a step that holds nothing of the run
//!   (a node reports no step it did not see whole).

/// Why a tick rule cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TickRuleError {
    /// A period is not a positive finite number.
    #[error("{what} must be a positive number of seconds (got {value})")]
    NotPositive {
        /// The period refused.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// T_u is not a whole number of T_l.
    #[error("the upper step ({upper_s} s) must be a whole number of ticks ({tick_s} s)")]
    NotWhole {
        /// T_l, seconds.
        tick_s: f64,
        /// T_u, seconds.
        upper_s: f64,
    },
}

/// How many ticks make an upper step (`T_u / T_l`, at least 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickRule {
    ticks_per_upper: u64,
}

impl Default for TickRule {
    /// One tick per upper step.
    fn default() -> Self {
        Self { ticks_per_upper: 1 }
    }
}

impl TickRule {
    /// The rule of ticks every `tick_s` (T_l) and upper steps every
    /// `upper_s` (T_u); refused unless both are positive and T_u is a whole
    /// number of T_l.
    pub fn from_periods(tick_s: f64, upper_s: f64) -> Result<Self, TickRuleError> {
        for (what, value) in [("the tick period", tick_s), ("the upper step", upper_s)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TickRuleError::NotPositive { what, value });
            }
        }
        let ratio = upper_s / tick_s;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio.round() < 1.0 {
            return Err(TickRuleError::NotWhole { tick_s, upper_s });
        }
        Ok(Self {
            ticks_per_upper: ratio.round() as u64,
        })
    }

    /// The rule of `ticks_per_upper` ticks per upper step (`None` for 0).
    pub fn with_ticks_per_upper(ticks_per_upper: u64) -> Option<Self> {
        (ticks_per_upper > 0).then_some(Self { ticks_per_upper })
    }

    /// `T_u / T_l`.
    pub fn ticks_per_upper(self) -> u64 {
        self.ticks_per_upper
    }

    /// The first upper-step boundary after tick `seq` of the wall clock:
    /// where a fleet without a clock on the wire starts its run (the
    /// smallest multiple of `T_u / T_l` above `seq`).
    pub fn next_boundary_after(self, seq: u64) -> u64 {
        (seq / self.ticks_per_upper + 1) * self.ticks_per_upper
    }

    /// Whole ticks in `seconds` of `tick_s` each (a warm-up's length; the
    /// scenario makes it whole).
    pub fn ticks_in(seconds: f64, tick_s: f64) -> u64 {
        (seconds / tick_s).round().max(0.0) as u64
    }
}

/// Tick numbers from an origin tick; see the module's documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeline {
    rule: TickRule,
    /// The `seq` of the origin tick.
    origin_seq: u64,
    /// The upper step the origin tick begins, less one (the step it would
    /// end).
    origin_step: u64,
    /// Ticks from the origin (itself included) that carry `warmup`.
    warmup_ticks: u64,
}

impl Timeline {
    /// A fleet's run with its clock on the wire: tick 1 at simulated time
    /// 0; its first `warmup_ticks` ticks are the warm-up.
    pub fn run(rule: TickRule, warmup_ticks: u64) -> Self {
        Self {
            rule,
            origin_seq: 1,
            origin_step: 0,
            warmup_ticks,
        }
    }

    /// A node's own wall clock: ticks numbered from the Unix epoch (no
    /// warm-up: it cannot be told of one).
    pub fn wall(rule: TickRule) -> Self {
        Self {
            rule,
            origin_seq: 0,
            origin_step: 0,
            warmup_ticks: 0,
        }
    }

    /// A fleet's run without a clock on the wire, numbered like the wall
    /// clock and starting at tick `first_seq`, one of its upper-step
    /// boundaries (a multiple of `T_u / T_l`; no warm-up).
    pub fn starting_at(rule: TickRule, first_seq: u64) -> Self {
        Self {
            rule,
            origin_seq: first_seq,
            origin_step: first_seq / rule.ticks_per_upper,
            warmup_ticks: 0,
        }
    }

    /// The rule.
    pub fn rule(&self) -> TickRule {
        self.rule
    }

    /// The `seq` of the timeline's first tick.
    pub fn first_seq(&self) -> u64 {
        self.origin_seq
    }

    /// The upper step tick `seq` ends, if it ends one.
    pub fn upper_step_ended(&self, seq: u64) -> Option<u64> {
        let k = seq.checked_sub(self.origin_seq)?;
        let per = self.rule.ticks_per_upper;
        (k > 0 && k.is_multiple_of(per)).then(|| self.origin_step + k / per)
    }

    /// The upper step in progress at tick `seq` (a tick that ends step `m`
    /// begins step `m + 1`); ticks before the origin are in its first.
    pub fn upper_step_at(&self, seq: u64) -> u64 {
        let k = seq.saturating_sub(self.origin_seq);
        self.origin_step + k / self.rule.ticks_per_upper + 1
    }

    /// The first tick that ends an upper step.
    pub fn first_upper_due_seq(&self) -> u64 {
        self.origin_seq + self.rule.ticks_per_upper
    }

    /// Whether tick `seq` lies in the warm-up.
    pub fn is_warmup(&self, seq: u64) -> bool {
        seq >= self.origin_seq && seq - self.origin_seq < self.warmup_ticks
    }

    /// The `seq` of the `n`-th tick of the timeline (from 1).
    pub fn nth(&self, n: u64) -> u64 {
        self.origin_seq + n.saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(per: u64) -> TickRule {
        TickRule::with_ticks_per_upper(per).unwrap_or_else(|| panic!("per {per}"))
    }

    #[test]
    fn periods_make_a_whole_rule_or_are_refused() {
        assert_eq!(
            TickRule::from_periods(30.0, 600.0).map(TickRule::ticks_per_upper),
            Ok(20)
        );
        assert!(matches!(
            TickRule::from_periods(30.0, 45.0),
            Err(TickRuleError::NotWhole { .. })
        ));
        assert!(matches!(
            TickRule::from_periods(30.0, 15.0),
            Err(TickRuleError::NotWhole { .. })
        ));
        assert!(matches!(
            TickRule::from_periods(0.0, 600.0),
            Err(TickRuleError::NotPositive { .. })
        ));
        assert!(TickRule::with_ticks_per_upper(0).is_none());
    }

    #[test]
    fn a_run_ends_its_first_step_one_upper_step_after_its_first_tick() {
        let run = Timeline::run(rule(20), 40);
        assert_eq!(run.upper_step_ended(1), None);
        assert_eq!(run.upper_step_ended(20), None);
        assert_eq!(run.upper_step_ended(21), Some(1));
        assert_eq!(run.upper_step_ended(41), Some(2));
        assert_eq!(run.first_upper_due_seq(), 21);
        assert_eq!((run.upper_step_at(1), run.upper_step_at(20)), (1, 1));
        assert_eq!(run.upper_step_at(21), 2);
        assert!(run.is_warmup(1) && run.is_warmup(40) && !run.is_warmup(41));
    }

    #[test]
    fn a_fleet_without_a_clock_agrees_with_the_wall_clock_but_at_its_first_tick() {
        let wall = Timeline::wall(rule(4));
        let fleet = Timeline::starting_at(rule(4), 400);
        assert_eq!(wall.upper_step_ended(400), Some(100));
        assert_eq!(fleet.upper_step_ended(400), None);
        for seq in 401..480 {
            assert_eq!(
                fleet.upper_step_ended(seq),
                wall.upper_step_ended(seq),
                "{seq}"
            );
        }
        assert_eq!(wall.upper_step_ended(0), None);
    }
}
