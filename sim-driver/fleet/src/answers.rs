//! The nodes' answers to a tick: awaited in lockstep (every expected region
//! node, then the LP node), taken as they come in live mode; checked
//! against the city and applied in region order.

use std::collections::BTreeMap;
use std::time::Duration;

use amod_bus::Shutdown;
use amod_proto::v1;
use amod_sim_core::Simulator;

use crate::bus::{Bus, next_region_change, of_this_run};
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
    let mut answers: BTreeMap<u32, Vec<Command>> = BTreeMap::new();
    // Regions whose node has missed a tick already are not waited for,
    // only heard during a short grace once the others are in.
    let down: Vec<u32> = expected
        .iter()
        .copied()
        .filter(|&r| stats.open_span(r).is_some_and(|s| s.from_tick < tick.seq))
        .collect();
    // Nodes that went away since the last tick, and during this one after
    // answering it: away from this tick, and from the next.
    let mut gone_after_answer = Vec::new();
    if !strict {
        for region in bus.departed_regions().await {
            mark_departed(stats, expected, region, tick.seq);
        }
    }
    let mut deadline = tokio::time::Instant::now() + timeout;
    let mut in_grace = false;
    while answers.len() < expected.len() {
        let awaited = expected
            .iter()
            .all(|r| answers.contains_key(r) || down.contains(r));
        if !in_grace && awaited {
            in_grace = true;
            deadline = deadline.min(tokio::time::Instant::now() + timeout.min(DOWN_GRACE));
        }
        let received = tokio::select! {
            received = bus.targets.recv() => received,
            (region, came) = next_region_change(&mut bus.region_nodes, &bus.keys), if !strict => {
                if !came && bus.region_alive(region).await {
                    // Its successor's token is alive: no departure.
                } else if !came && answers.contains_key(&region) {
                    gone_after_answer.push(region);
                } else if !came {
                    mark_departed(stats, expected, region, tick.seq);
                } else if gone_after_answer.contains(&region) {
                    // Gone after answering and back within the tick.
                    gone_after_answer.retain(|&r| r != region);
                } else if expected.contains(&region) && !answers.contains_key(&region) {
                    tracing::info!(
                        region,
                        tick = tick.seq,
                        "region node {region} is back: publishing the tick again for it"
                    );
                    bus.republish(region).await?;
                }
                continue;
            }
            _ = tokio::time::sleep_until(deadline) => None,
            _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: sim.time_s() }),
        };
        let Some(received) = received else {
            if in_grace {
                break;
            }
            let silent: Vec<u32> = expected
                .iter()
                .copied()
                .filter(|r| !answers.contains_key(r) && !down.contains(r))
                .collect();
            let region = silent.first().copied().unwrap_or_default();
            if strict {
                return Err(FleetError::Silent {
                    region,
                    tick: tick.seq,
                    sim_time_s: sim.time_s(),
                    timeout,
                    key: bus.keys.region_targets(region),
                });
            }
            for &r in &silent {
                tracing::warn!(
                    region = r,
                    tick = tick.seq,
                    ?timeout,
                    "region node {r} did not answer: its region goes uncontrolled until it answers again"
                );
                if stats.open_span(r).is_none() {
                    stats.degraded.push(Degraded {
                        role: Degraded::region_role(r),
                        from_tick: tick.seq,
                        to_tick: None,
                        ticks: 0,
                    });
                }
            }
            break;
        };
        let Some(region) = bus.keys.region_of(&received.key) else {
            bus.rejections.count("targets on an unexpected key");
            continue;
        };
        let batch = received.message;
        if !bus.of_this_run(&batch, || format!("region/{region}/targets")) {
            continue;
        }
        if batch.tick_seq > tick.seq {
            bus.rejections
                .count(format!("region/{region}/targets: {NOT_ISSUED}"));
            continue;
        }
        if batch.tick_seq != tick.seq || !expected.contains(&region) {
            stats.stale_messages += 1;
            continue;
        }
        // Checked against the city even when the region has answered
        // already: a second batch that is invalid is refused and counted,
        // a valid one is a repeat.
        match wire::commands(sim, Some(region), &batch) {
            Err(reason) => bus
                .rejections
                .count(format!("region/{region}/targets: {reason}")),
            Ok(_) if answers.contains_key(&region) => stats.stale_messages += 1,
            Ok(commands) => {
                answers.insert(region, commands);
            }
        }
    }
    // Close the spans of nodes that answered again; count the others' tick.
    for &region in expected {
        let answered = answers.contains_key(&region);
        let Some(span) = stats.open_span(region) else {
            continue;
        };
        if answered {
            // Away during this tick but back in time to answer it: the
            // span ends here, with no tick missed.
            span.to_tick = Some(if span.from_tick == tick.seq {
                tick.seq
            } else {
                tick.seq - 1
            });
            tracing::info!(
                region,
                tick = tick.seq,
                "region node {region} answers again"
            );
        } else {
            span.ticks += 1;
        }
    }
    for region in gone_after_answer {
        mark_departed(stats, expected, region, tick.seq + 1);
    }
    Ok(answers)
}

/// Lockstep: `region`'s node went away; unless a span is open already, its
/// region is degraded from tick `from` (0 ticks missed so far).
fn mark_departed(stats: &mut FleetStats, expected: &[u32], region: u32, from: u64) {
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

/// The reason counted for a batch answering a tick the fleet has not issued
/// (forged, or of another run): taken, it would make every real batch after
/// it look stale.
const NOT_ISSUED: &str = "for a tick not issued yet";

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
