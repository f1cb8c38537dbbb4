//! The nodes' answers to a tick: awaited in lockstep (every expected region
//! node, then the LP node), taken as they come in live mode; checked
//! against the city and applied in region order.

use std::collections::BTreeMap;
use std::time::Duration;

use amod_bus::Shutdown;
use amod_proto::v1;
use amod_sim_core::Simulator;

use crate::bus::{Bus, next_region_change, of_this_run};
use crate::collector::{AnswerCollector, NOT_ISSUED, Then, Timeout, mark_departed};
use crate::wire::{self, Command};
use crate::{Degraded, FleetError, FleetStats};

/// Applies the commands of `region`'s node; a command for a vehicle that is
/// no longer empty, or no longer in that region (live mode), is skipped.
pub(crate) fn apply(
    sim: &mut Simulator,
    region: Option<u32>,
    commands: &[Command],
    stats: &mut FleetStats,
) {
    for &(vehicle, node, reason) in commands {
        if region.is_some_and(|r| sim.region_of_vehicle(vehicle) != r) {
            stats.stale_targets += 1;
            continue;
        }
        match sim.apply_target(vehicle, node, reason) {
            Ok(()) => stats.targets_applied += 1,
            Err(_) => stats.stale_targets += 1,
        }
    }
}

/// Lockstep: waits for the answer of every expected region to `tick`;
/// returns the commands by region (applied in region order by the caller).
/// What to make of each batch and each coming and going is
/// [`AnswerCollector`]'s; this only waits and feeds it.
///
/// A node that goes away (its liveliness token gone) opens a degraded span
/// at once and is still waited for until the timeout: if it comes back
/// (its token again), the tick is published again for it, and its late
/// answer is taken (the span then ends at this tick, with 0 ticks missed).
pub(crate) async fn await_regions(
    bus: &mut Bus,
    sim: &Simulator,
    expected: &[u32],
    tick: &v1::Tick,
    wait: Wait,
    shutdown: &mut Shutdown,
    stats: &mut FleetStats,
) -> Result<BTreeMap<u32, Vec<Command>>, FleetError> {
    let Wait { timeout, strict } = wait;
    let mut collector = AnswerCollector::new(tick.seq, expected, stats);
    // Nodes that went away since the last tick: away from this tick.
    if !strict {
        for region in bus.departed_regions().await {
            mark_departed(stats, expected, region, tick.seq);
        }
    }
    let mut deadline = tokio::time::Instant::now() + timeout;
    while !collector.is_complete() {
        if collector.enters_grace() {
            deadline = deadline.min(tokio::time::Instant::now() + timeout.min(DOWN_GRACE));
        }
        // A closed session ends the wait as the deadline does.
        let received = tokio::select! {
            received = bus.targets.recv() => received,
            (region, came) = next_region_change(&mut bus.region_nodes, &bus.keys), if !strict => {
                let successor = !came && bus.region_alive(region).await;
                if let Then::Republish(region) = collector.on_node_change(region, came, successor, stats) {
                    bus.republish(region).await?;
                }
                continue;
            }
            _ = tokio::time::sleep_until(deadline) => None,
            _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
        };
        let Some(received) = received else {
            match collector.on_deadline(strict, timeout, stats) {
                Timeout::Silent(silent) if strict => {
                    let region = silent.first().copied().unwrap_or_default();
                    return Err(FleetError::Silent {
                        region,
                        tick: tick.seq,
                        sim_time_s: sim.time_s(),
                        timeout,
                        key: bus.keys.region_targets(region),
                    });
                }
                Timeout::Silent(_) | Timeout::GraceOver => break,
            }
        };
        let key_region = bus.keys.region_of(&received.key);
        let run = (&bus.rejections, bus.epoch);
        collector.on_batch(key_region, &received.message, sim, run, stats);
    }
    Ok(collector.finish(stats))
}

/// The role of the upper-layer node in [`Degraded`] spans.
const PLANNER_ROLE: &str = "deepc";

/// At every tick of a policy with an upper layer: a span for the upper-layer
/// node while it is away (its liveliness token gone; `changes` as
/// [`Bus::planner_changes`] gives them), from the tick it went to the tick
/// it came back, `ticks` counting the ticks in between. (What it costs
/// shows in the regions' spans: they wait for its plan.)
pub(crate) fn track_planner(stats: &mut FleetStats, changes: Vec<bool>, tick: u64) {
    let open = |stats: &mut FleetStats| {
        stats
            .degraded
            .iter()
            .position(|d| d.role == PLANNER_ROLE && d.to_tick.is_none())
    };
    for came in changes {
        match (came, open(stats)) {
            (false, None) => {
                tracing::warn!(
                    tick,
                    "the upper-layer node went away (its liveliness token is gone): no plans until it is back"
                );
                stats.degraded.push(Degraded {
                    role: PLANNER_ROLE.to_owned(),
                    from_tick: tick,
                    to_tick: None,
                    ticks: 1,
                });
            }
            (true, Some(i)) => {
                let span = &mut stats.degraded[i];
                span.to_tick = Some(tick);
                span.ticks = tick - span.from_tick + 1;
                tracing::info!(tick, "the upper-layer node is back");
            }
            _ => {}
        }
    }
    if let Some(i) = open(stats) {
        let span = &mut stats.degraded[i];
        span.ticks = tick - span.from_tick + 1;
    }
}

/// How the fleet waits for the region nodes in lockstep.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wait {
    /// Longest wait for a tick's answers.
    pub timeout: Duration,
    /// A silent node stops the run (else its region is degraded).
    pub strict: bool,
}

/// Live mode: ticks a region node may go without a batch before its
/// region counts as degraded (answers normally trail by a tick or two).
const LIVE_SILENCE_TICKS: u64 = 10;

/// Live mode: opens a degraded span for each expected region not heard for
/// more than [`LIVE_SILENCE_TICKS`] ticks of control, closes it when the
/// region is heard again, and counts the ticks of the open ones.
fn track_live_silence(
    stats: &mut FleetStats,
    expected: &[u32],
    tick: u64,
    first_controlled: u64,
    last_applied: &BTreeMap<u32, u64>,
) {
    for &region in expected {
        let heard = last_applied
            .get(&region)
            .copied()
            .unwrap_or(first_controlled.saturating_sub(1));
        match stats.open_span(region) {
            Some(span) if heard >= span.from_tick => {
                span.to_tick = Some(heard.saturating_sub(1));
                span.ticks = heard - span.from_tick;
                tracing::info!(region, tick, "region node {region} is heard again");
            }
            Some(span) => span.ticks = tick - span.from_tick + 1,
            None if tick.saturating_sub(heard) > LIVE_SILENCE_TICKS => {
                tracing::warn!(
                    region,
                    tick,
                    "region node {region} sent nothing for {LIVE_SILENCE_TICKS} ticks: its region is uncontrolled"
                );
                stats.degraded.push(Degraded {
                    role: Degraded::region_role(region),
                    from_tick: heard + 1,
                    to_tick: None,
                    ticks: tick - heard,
                });
            }
            None => {}
        }
    }
}

/// Live mode: opens a degraded span for `region` at once when its node went
/// away (its liveliness token gone), without waiting for its silence; the
/// span closes, as a silent one does, when the region is heard again.
fn open_departure_span(
    stats: &mut FleetStats,
    expected: &[u32],
    region: u32,
    tick: u64,
    first_controlled: u64,
    last_applied: &BTreeMap<u32, u64>,
) {
    if !expected.contains(&region) || stats.open_span(region).is_some() {
        return;
    }
    let heard = last_applied
        .get(&region)
        .copied()
        .unwrap_or(first_controlled.saturating_sub(1));
    tracing::warn!(
        region,
        tick,
        "region node {region} went away (its liveliness token is gone): its region is uncontrolled"
    );
    stats.degraded.push(Degraded {
        role: Degraded::region_role(region),
        from_tick: heard + 1,
        to_tick: None,
        ticks: tick.saturating_sub(heard),
    });
}

/// How long the fleet still listens, once every live node has answered, for
/// a node that stopped answering (a restarted node answers as fast as the
/// others, so it is heard again at once).
const DOWN_GRACE: Duration = Duration::from_millis(20);

/// How a live fleet at tick `now` takes a batch answering tick `answered`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LiveBatch {
    /// For a tick not issued yet (one tick of slack: nodes on their own
    /// clocks may tick a moment before the fleet does): refused and counted.
    NotIssued,
    /// Computed from a snapshot more than [`LIVE_SILENCE_TICKS`] ticks old
    /// (five minutes of the paper's time): its vehicles have moved on, and
    /// the fleet counts its node as silent by then. Stale, not applied.
    TooOld,
    /// To be applied (if it is its region's newest).
    Fresh,
}

/// The age rule of a live fleet for a batch answering tick `answered`.
pub(crate) fn live_batch_age(answered: u64, now: u64) -> LiveBatch {
    if answered > now.saturating_add(1) {
        LiveBatch::NotIssued
    } else if now.saturating_sub(answered) > LIVE_SILENCE_TICKS {
        LiveBatch::TooOld
    } else {
        LiveBatch::Fresh
    }
}

/// Live mode: applies every region batch that came since the last tick,
/// the newest of each expected region once (older or repeated ones are
/// stale); `applied` says whether targets are applied at this tick at all.
pub(crate) async fn take_live_regions(
    bus: &mut Bus,
    sim: &mut Simulator,
    tick: &v1::Tick,
    expected: &[u32],
    applied: bool,
    last_applied: &mut BTreeMap<u32, u64>,
    stats: &mut FleetStats,
) {
    while let Some(received) = bus.targets.try_recv() {
        let Some(region) = bus.keys.region_of(&received.key) else {
            bus.rejections.count("targets on an unexpected key");
            continue;
        };
        let batch = received.message;
        if !bus.of_this_run(&batch, || format!("region/{region}/targets")) {
            continue;
        }
        // The fleet issues the ticks: a batch for one it has not issued is
        // forged or from another run, and taken it would make every real
        // batch after it look stale. One tick of slack: nodes on their own
        // clocks may tick a moment before the fleet does.
        match live_batch_age(batch.tick_seq, tick.seq) {
            LiveBatch::NotIssued => {
                bus.rejections
                    .count(format!("region/{region}/targets: {NOT_ISSUED}"));
                continue;
            }
            LiveBatch::TooOld => {
                stats.stale_messages += 1;
                continue;
            }
            LiveBatch::Fresh => {}
        }
        // Answers to ticks before control, or to warm-up ticks from nodes
        // the policy lacks, trail in and are ignored.
        if batch.tick_seq < bus.first_controlled
            || (batch.tick_seq < bus.first_window && !expected.contains(&region))
        {
            continue;
        }
        if !applied
            || !expected.contains(&region)
            || last_applied
                .get(&region)
                .is_some_and(|&s| batch.tick_seq <= s)
        {
            stats.stale_messages += 1;
            continue;
        }
        match wire::commands(sim, Some(region), &batch) {
            Ok(commands) => {
                last_applied.insert(region, batch.tick_seq);
                apply(sim, Some(region), &commands, stats);
            }
            Err(reason) => bus
                .rejections
                .count(format!("region/{region}/targets: {reason}")),
        }
    }
    let departed = bus.departed_regions().await;
    if applied && tick.seq >= bus.first_controlled {
        for region in departed {
            open_departure_span(
                stats,
                expected,
                region,
                tick.seq,
                bus.first_controlled,
                last_applied,
            );
        }
        track_live_silence(
            stats,
            expected,
            tick.seq,
            bus.first_controlled,
            last_applied,
        );
    }
}

/// The LP node's answer to `tick`: awaited in lockstep (`timeout`), the
/// latest one that came in live mode (`None`).
pub(crate) async fn lp_answer(
    bus: &mut Bus,
    sim: &Simulator,
    tick: &v1::Tick,
    timeout: Option<Duration>,
    shutdown: &mut Shutdown,
    stats: &mut FleetStats,
) -> Result<Option<Vec<Command>>, FleetError> {
    let mut latest: Option<Vec<Command>> = None;
    // Without an LP node in the policy there is nothing to hear.
    let Some(lp_targets) = bus.lp_targets.as_mut() else {
        return Ok(None);
    };
    match timeout {
        Some(answer_timeout) => {
            let deadline = tokio::time::Instant::now() + answer_timeout;
            while latest.is_none() {
                let received = tokio::select! {
                    received = lp_targets.recv() => received,
                    _ = tokio::time::sleep_until(deadline) => None,
                    _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
                };
                let Some(received) = received else {
                    return Err(FleetError::LpSilent {
                        tick: tick.seq,
                        sim_time_s: sim.time_s(),
                        timeout: answer_timeout,
                        key: bus.keys.lp_targets(),
                    });
                };
                if !of_this_run(&bus.rejections, bus.epoch, &received.message, || {
                    "lp/targets".into()
                }) {
                    continue;
                }
                if received.message.tick_seq != tick.seq {
                    stats.stale_messages += 1;
                    continue;
                }
                match wire::commands(sim, None, &received.message) {
                    Ok(commands) => latest = Some(commands),
                    Err(reason) => bus.rejections.count(format!("lp/targets: {reason}")),
                }
            }
        }
        None => {
            while let Some(received) = lp_targets.try_recv() {
                if !of_this_run(&bus.rejections, bus.epoch, &received.message, || {
                    "lp/targets".into()
                }) {
                    continue;
                }
                if received.message.tick_seq < bus.first_window {
                    continue;
                }
                match live_batch_age(received.message.tick_seq, tick.seq) {
                    LiveBatch::NotIssued => {
                        bus.rejections.count(format!("lp/targets: {NOT_ISSUED}"));
                        continue;
                    }
                    LiveBatch::TooOld => {
                        stats.stale_messages += 1;
                        continue;
                    }
                    LiveBatch::Fresh => {}
                }
                match wire::commands(sim, None, &received.message) {
                    Ok(commands) => latest = Some(commands),
                    Err(reason) => bus.rejections.count(format!("lp/targets: {reason}")),
                }
            }
        }
    }
    Ok(latest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_fleet_applies_batches_up_to_ten_ticks_old() {
        // The usual answer comes for the tick before (or this one).
        assert_eq!(live_batch_age(99, 100), LiveBatch::Fresh);
        assert_eq!(live_batch_age(100, 100), LiveBatch::Fresh);
        assert_eq!(live_batch_age(101, 100), LiveBatch::Fresh);
        // A late one, up to LIVE_SILENCE_TICKS.
        assert_eq!(live_batch_age(90, 100), LiveBatch::Fresh);
        // Older: computed from positions more than five minutes old.
        assert_eq!(live_batch_age(89, 100), LiveBatch::TooOld);
        assert_eq!(live_batch_age(1, 100), LiveBatch::TooOld);
        // Ahead of the fleet's clock: forged or of another run.
        assert_eq!(live_batch_age(102, 100), LiveBatch::NotIssued);
        assert_eq!(live_batch_age(u64::MAX, 100), LiveBatch::NotIssued);
    }
}
