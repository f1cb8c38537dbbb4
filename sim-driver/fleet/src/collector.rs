//! One lockstep tick's answer collection, without I/O: the region nodes'
//! batches and comings and goings in, the commands by region, the
//! degraded spans and what to do next out. [`crate::answers`] feeds it
//! from the bus and waits; its unit tests need no Zenoh and no time.

use std::collections::BTreeMap;
use std::time::Duration;

use amod_bus::Rejections;
use amod_proto::v1::TargetBatch;
use amod_sim_core::Simulator;

use crate::bus::of_this_run;
use crate::wire::{self, Command};
use crate::{Degraded, FleetStats};

/// The reason counted for a batch answering a tick the fleet has not issued
/// (forged, or of another run): taken, it would make every real batch after
/// it look stale.
pub(crate) const NOT_ISSUED: &str = "for a tick not issued yet";

/// What the caller does after a region node came or went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Then {
    /// Nothing.
    Wait,
    /// Publish the tick again for this region's node (it is back and has
    /// not answered).
    Republish(u32),
}

/// Why the wait is over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Timeout {
    /// The grace for the regions already down is over: stop waiting.
    GraceOver,
    /// These nodes did not answer in time: in strict mode the run stops
    /// on the first; else their regions are degraded.
    Silent(Vec<u32>),
}

/// The answers to one tick, as they come; see the module's documentation.
#[derive(Debug)]
pub(crate) struct AnswerCollector<'a> {
    tick_seq: u64,
    expected: &'a [u32],
    /// Regions whose node has missed a tick already: not waited for, only
    /// heard during a short grace once the others are in.
    down: Vec<u32>,
    answers: BTreeMap<u32, Vec<Command>>,
    /// Nodes that went away after answering this tick: away from the next.
    gone_after_answer: Vec<u32>,
    in_grace: bool,
}

impl<'a> AnswerCollector<'a> {
    /// The collection of tick `tick_seq`'s answers from the `expected`
    /// regions, knowing the spans open in `stats`.
    pub fn new(tick_seq: u64, expected: &'a [u32], stats: &mut FleetStats) -> Self {
        let down = expected
            .iter()
            .copied()
            .filter(|&r| stats.open_span(r).is_some_and(|s| s.from_tick < tick_seq))
            .collect();
        Self {
            tick_seq,
            expected,
            down,
            answers: BTreeMap::new(),
            gone_after_answer: Vec::new(),
            in_grace: false,
        }
    }

    /// Whether every expected region has answered.
    pub fn is_complete(&self) -> bool {
        self.answers.len() >= self.expected.len()
    }

    /// Whether only regions already down are missing: the caller then
    /// waits a short grace only (once: `true` the first time).
    pub fn enters_grace(&mut self) -> bool {
        let awaited = self
            .expected
            .iter()
            .all(|r| self.answers.contains_key(r) || self.down.contains(r));
        let enters = awaited && !self.in_grace;
        self.in_grace |= awaited;
        enters
    }

    /// A batch on the targets key of `key_region`: refused and counted in
    /// `rejections` (of another run `epoch`, for a tick not issued, or
    /// invalid against the city), a repeat or stale one counted in
    /// `stats`, or taken as the region's answer.
    pub fn on_batch(
        &mut self,
        key_region: Option<u32>,
        batch: &TargetBatch,
        sim: &Simulator,
        (rejections, epoch): (&Rejections, u64),
        stats: &mut FleetStats,
    ) {
        let Some(region) = key_region else {
            rejections.count("targets on an unexpected key");
            return;
        };
        if !of_this_run(rejections, epoch, batch, || {
            format!("region/{region}/targets")
        }) {
            return;
        }
        if batch.tick_seq > self.tick_seq {
            rejections.count(format!("region/{region}/targets: {NOT_ISSUED}"));
            return;
        }
        if batch.tick_seq != self.tick_seq || !self.expected.contains(&region) {
            stats.stale_messages += 1;
            return;
        }
        // Checked against the city even when the region has answered
        // already: a second batch that is invalid is refused and counted,
        // a valid one is a repeat.
        match wire::commands(sim, Some(region), batch) {
            Err(reason) => rejections.count(format!("region/{region}/targets: {reason}")),
            Ok(_) if self.answers.contains_key(&region) => stats.stale_messages += 1,
            Ok(commands) => {
                self.answers.insert(region, commands);
            }
        }
    }

    /// `region`'s node came (`came`) or went; `successor_alive` says that
    /// another token of its key is alive (a node replaced: no departure).
    pub fn on_node_change(
        &mut self,
        region: u32,
        came: bool,
        successor_alive: bool,
        stats: &mut FleetStats,
    ) -> Then {
        let answered = self.answers.contains_key(&region);
        match (came, successor_alive) {
            (false, true) => {}
            (false, false) if answered => self.gone_after_answer.push(region),
            (false, false) => mark_departed(stats, self.expected, region, self.tick_seq),
            (true, _) if self.gone_after_answer.contains(&region) => {
                // Gone after answering and back within the tick.
                self.gone_after_answer.retain(|&r| r != region);
            }
            (true, _) if self.expected.contains(&region) && !answered => {
                tracing::info!(
                    region,
                    tick = self.tick_seq,
                    "region node {region} is back: publishing the tick again for it"
                );
                return Then::Republish(region);
            }
            (true, _) => {}
        }
        Then::Wait
    }

    /// The wait's deadline passed: after the grace, nothing more; else
    /// the regions that did not answer (and are not down already) are
    /// named, and unless `strict` (the run stops then) each gets a span
    /// (unless one is open).
    pub fn on_deadline(
        &mut self,
        strict: bool,
        timeout: Duration,
        stats: &mut FleetStats,
    ) -> Timeout {
        if self.in_grace {
            return Timeout::GraceOver;
        }
        let silent: Vec<u32> = self
            .expected
            .iter()
            .copied()
            .filter(|r| !self.answers.contains_key(r) && !self.down.contains(r))
            .collect();
        if !strict {
            for &r in &silent {
                tracing::warn!(
                    region = r,
                    tick = self.tick_seq,
                    ?timeout,
                    "region node {r} did not answer: its region goes uncontrolled until it answers again"
                );
                if stats.open_span(r).is_none() {
                    stats.degraded.push(Degraded {
                        role: Degraded::region_role(r),
                        from_tick: self.tick_seq,
                        to_tick: None,
                        ticks: 0,
                    });
                }
            }
        }
        Timeout::Silent(silent)
    }

    /// The collection is over: closes the spans of nodes that answered
    /// again, counts the tick in the others', marks the nodes gone after
    /// answering from the next tick; returns the commands by region.
    pub fn finish(self, stats: &mut FleetStats) -> BTreeMap<u32, Vec<Command>> {
        let tick = self.tick_seq;
        for &region in self.expected {
            let answered = self.answers.contains_key(&region);
            let Some(span) = stats.open_span(region) else {
                continue;
            };
            if answered {
                // Away during this tick but back in time to answer it: the
                // span ends here, with no tick missed.
                span.to_tick = Some(if span.from_tick == tick {
                    tick
                } else {
                    tick - 1
                });
                tracing::info!(region, tick, "region node {region} answers again");
            } else {
                span.ticks += 1;
            }
        }
        for region in self.gone_after_answer {
            mark_departed(stats, self.expected, region, tick + 1);
        }
        self.answers
    }
}

/// Lockstep: `region`'s node went away; unless a span is open already, its
/// region is degraded from tick `from` (0 ticks missed so far).
pub(crate) fn mark_departed(stats: &mut FleetStats, expected: &[u32], region: u32, from: u64) {
    if !expected.contains(&region) || stats.open_span(region).is_some() {
        return;
    }
    tracing::warn!(
        region,
        tick = from,
        "region node {region} went away (its liveliness token is gone): waiting for it until the answer timeout"
    );
    stats.degraded.push(Degraded {
        role: Degraded::region_role(region),
        from_tick: from,
        to_tick: None,
        ticks: 0,
    });
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use amod_city::{City, Scenario};
    use amod_proto::v1::{Target, TargetReason};
    use amod_sim_core::SimParams;

    use super::*;

    const EPOCH: u64 = 7;
    const TICK: u64 = 21;
    const TIMEOUT: Duration = Duration::from_secs(5);

    fn sim() -> Simulator {
        let city = City::load(&Scenario::default(), None).unwrap_or_else(|e| panic!("{e}"));
        let params = SimParams {
            step_s: 1.0,
            pool_s: 60.0,
            max_wait_s: 240.0,
            window: (0.0, 3600.0),
            sample_s: 60.0,
        };
        Simulator::new(Arc::new(city), params, Vec::new(), &[0, 1])
    }

    fn batch(sim: &Simulator, region: u32, tick_seq: u64) -> TargetBatch {
        TargetBatch {
            tick_seq,
            region,
            targets: vec![Target {
                vehicle_id: 1,
                node: sim.city().network.node(0).osm_id,
                reason: TargetReason::Coverage as i32,
            }],
            epoch: EPOCH,
        }
    }

    #[test]
    fn every_expected_answer_is_taken_once_and_the_rest_counted() {
        let (sim, rejections) = (sim(), Rejections::default());
        let mut stats = FleetStats::default();
        let expected = [0, 1];
        let mut collector = AnswerCollector::new(TICK, &expected, &mut stats);
        let run = (&rejections, EPOCH);
        collector.on_batch(Some(0), &batch(&sim, 0, TICK), &sim, run, &mut stats);
        collector.on_batch(Some(0), &batch(&sim, 0, TICK), &sim, run, &mut stats);
        collector.on_batch(Some(1), &batch(&sim, 1, TICK - 1), &sim, run, &mut stats);
        collector.on_batch(Some(1), &batch(&sim, 1, TICK + 1), &sim, run, &mut stats);
        let other_run = TargetBatch {
            epoch: EPOCH + 1,
            ..batch(&sim, 1, TICK)
        };
        collector.on_batch(Some(1), &other_run, &sim, run, &mut stats);
        collector.on_batch(None, &batch(&sim, 1, TICK), &sim, run, &mut stats);
        assert!(!collector.is_complete());
        collector.on_batch(Some(1), &batch(&sim, 1, TICK), &sim, run, &mut stats);
        assert!(collector.is_complete());
        let answers = collector.finish(&mut stats);
        assert_eq!(answers.keys().copied().collect::<Vec<_>>(), [0, 1]);
        assert_eq!(
            answers[&0],
            [(0, 0, Some(amod_sim_core::TargetReason::Coverage))]
        );
        assert_eq!(stats.stale_messages, 2, "a repeat and an older tick");
        let counts = rejections.snapshot();
        assert_eq!(
            counts.get(&format!("region/1/targets: {NOT_ISSUED}")),
            Some(&1)
        );
        assert_eq!(counts.get("targets on an unexpected key"), Some(&1));
        assert_eq!(counts.values().sum::<u64>(), 3, "{counts:?}");
    }

    #[test]
    fn a_node_gone_and_back_within_the_tick_is_sent_it_again_and_missed_nothing() {
        let (sim, rejections) = (sim(), Rejections::default());
        let mut stats = FleetStats::default();
        let expected = [0, 1];
        let mut collector = AnswerCollector::new(TICK, &expected, &mut stats);
        assert_eq!(
            collector.on_node_change(1, false, false, &mut stats),
            Then::Wait
        );
        assert_eq!(stats.open_span(1).map(|s| s.from_tick), Some(TICK));
        assert_eq!(
            collector.on_node_change(1, true, false, &mut stats),
            Then::Republish(1)
        );
        let run = (&rejections, EPOCH);
        collector.on_batch(Some(0), &batch(&sim, 0, TICK), &sim, run, &mut stats);
        collector.on_batch(Some(1), &batch(&sim, 1, TICK), &sim, run, &mut stats);
        collector.finish(&mut stats);
        let span = &stats.degraded[0];
        assert_eq!(
            (span.from_tick, span.to_tick, span.ticks),
            (TICK, Some(TICK), 0)
        );
    }

    #[test]
    fn a_replaced_node_is_no_departure_and_one_gone_after_answering_is_away_from_the_next() {
        let (sim, rejections) = (sim(), Rejections::default());
        let mut stats = FleetStats::default();
        let expected = [0, 1];
        let mut collector = AnswerCollector::new(TICK, &expected, &mut stats);
        collector.on_node_change(0, false, true, &mut stats);
        assert!(stats.degraded.is_empty(), "its successor's token is alive");
        let run = (&rejections, EPOCH);
        collector.on_batch(Some(1), &batch(&sim, 1, TICK), &sim, run, &mut stats);
        collector.on_node_change(1, false, false, &mut stats);
        collector.on_batch(Some(0), &batch(&sim, 0, TICK), &sim, run, &mut stats);
        collector.finish(&mut stats);
        let span = &stats.degraded[0];
        assert_eq!((span.role.as_str(), span.from_tick), ("region/1", TICK + 1));
    }

    #[test]
    fn a_silent_node_opens_a_span_unless_strict_and_a_down_one_gets_a_grace() {
        let (sim, rejections) = (sim(), Rejections::default());
        let mut stats = FleetStats::default();
        let expected = [0, 1];
        let mut strict = AnswerCollector::new(TICK, &expected, &mut stats);
        assert!(!strict.enters_grace());
        assert_eq!(
            strict.on_deadline(true, TIMEOUT, &mut stats),
            Timeout::Silent(vec![0, 1])
        );
        assert!(stats.degraded.is_empty(), "a strict run stops instead");
        let mut first = AnswerCollector::new(TICK, &expected, &mut stats);
        let run = (&rejections, EPOCH);
        first.on_batch(Some(0), &batch(&sim, 0, TICK), &sim, run, &mut stats);
        assert_eq!(
            first.on_deadline(false, TIMEOUT, &mut stats),
            Timeout::Silent(vec![1])
        );
        first.finish(&mut stats);
        assert_eq!(
            stats.open_span(1).map(|s| (s.from_tick, s.ticks)),
            Some((TICK, 1))
        );
        // The next tick: region 1 is down, so once region 0 is in, only a
        // grace is waited, after which it counts one more tick.
        let mut next = AnswerCollector::new(TICK + 1, &expected, &mut stats);
        next.on_batch(Some(0), &batch(&sim, 0, TICK + 1), &sim, run, &mut stats);
        assert!(next.enters_grace());
        assert!(!next.enters_grace(), "once");
        assert_eq!(
            next.on_deadline(false, TIMEOUT, &mut stats),
            Timeout::GraceOver
        );
        next.finish(&mut stats);
        assert_eq!(stats.open_span(1).map(|s| s.ticks), Some(2));
    }
}
