//! Before the first tick: waiting for the nodes a run needs, and, without a
//! clock on the wire, lining the fleet's tick numbers up with the nodes'
//! own clocks.

use std::time::{Duration, Instant};

use amod_bus::{Session, Shutdown, WallClock};
use amod_proto::Keys;
use amod_proto::keys::Role;
use amod_proto::ticks::{TickRule, Timeline};
use amod_proto::v1;

use crate::wire::millis;
use crate::{FleetConfig, FleetError};

/// Polls the liveliness tokens under `pattern` every 50 ms until `ready`
/// accepts them: `Ok(None)` then, or `Ok(Some(last answer))` after `timeout`.
async fn wait_for(
    session: &Session,
    pattern: &str,
    timeout: Duration,
    shutdown: &mut Shutdown,
    ready: impl Fn(&[String]) -> bool,
) -> Result<Option<Vec<String>>, FleetError> {
    let start = Instant::now();
    loop {
        let alive = amod_bus::alive_now(session, pattern).await?;
        if ready(&alive) {
            return Ok(None);
        }
        if start.elapsed() >= timeout {
            return Ok(Some(alive));
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: 0.0 }),
        }
    }
}

/// Waits until no other fleet's run is alive under the fleet's name: the
/// nodes serve the run they serve until it is over, so a fleet started
/// just after another was killed waits for that one's token to go (one
/// liveliness lease) and is then controlled from its first tick.
pub(crate) async fn wait_for_other_fleets(
    session: &Session,
    keys: &Keys,
    own_token: &str,
    config: &FleetConfig,
    shutdown: &mut Shutdown,
) -> Result<(), FleetError> {
    let timeout = config
        .startup_timeout
        .max(amod_bus::RUN_SILENCE + Duration::from_secs(5));
    let alone = |alive: &[String]| alive.iter().all(|token| token == own_token);
    let pattern = keys.all_alive(Role::Fleet);
    let alive = amod_bus::alive_now(session, &pattern).await?;
    if alone(&alive) {
        return Ok(());
    }
    tracing::warn!(
        tokens = ?alive,
        "another fleet's run is alive under this name: waiting for it to end"
    );
    let others = wait_for(session, &pattern, timeout, shutdown, alone).await?;
    match others {
        None => Ok(()),
        Some(alive) => Err(FleetError::AnotherFleet {
            tokens: alive.into_iter().filter(|t| t != own_token).collect(),
            timeout,
        }),
    }
}

/// Waits until every node the run needs has declared its liveliness token:
/// the upper layer, the LP node, the expected region nodes (every region
/// with a collection warm-up).
pub(crate) async fn wait_for_nodes(
    session: &Session,
    keys: &Keys,
    config: &FleetConfig,
    regions: usize,
    shutdown: &mut Shutdown,
) -> Result<(), FleetError> {
    let timeout = config.startup_timeout;
    let any = |alive: &[String]| !alive.is_empty();
    if config.expect_planner || config.collection_warmup {
        let pattern = keys.all_alive(Role::Deepc);
        if wait_for(session, &pattern, timeout, shutdown, any)
            .await?
            .is_some()
        {
            return Err(FleetError::PlannerNotRunning { pattern, timeout });
        }
    }
    if config.expect_lp {
        let pattern = keys.all_alive(Role::Lp);
        if wait_for(session, &pattern, timeout, shutdown, any)
            .await?
            .is_some()
        {
            return Err(FleetError::LpNotRunning { pattern, timeout });
        }
    }
    let expected: Vec<u32> = if config.collection_warmup {
        (0..regions as u32).collect()
    } else {
        config.expected_regions.clone()
    };
    if expected.is_empty() {
        return Ok(());
    }
    let missing = |alive: &[String]| -> Vec<u32> {
        expected
            .iter()
            .copied()
            .filter(|r| !alive.contains(&keys.alive(Role::Coverage, &r.to_string())))
            .collect()
    };
    let pattern = keys.all_alive(Role::Coverage);
    match wait_for(session, &pattern, timeout, shutdown, |alive| {
        missing(alive).is_empty()
    })
    .await?
    {
        None => Ok(()),
        Some(alive) => Err(FleetError::NotRunning {
            missing: missing(&alive),
            pattern,
            timeout,
        }),
    }
}

/// How the fleet numbers its ticks: the tick rule's timeline of the run
/// ([`Timeline`], docs/protocol.md "Ticks") and the run's epoch.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Numbering {
    /// The run's ticks.
    pub timeline: Timeline,
    /// The run's epoch, on every tick.
    pub epoch: u64,
}

impl Numbering {
    /// The fleet's own numbering (with its clock on the wire): from 1.
    pub fn own(rule: TickRule, epoch: u64) -> Self {
        // The fleet decides the warm-up from simulated time (the same
        // ticks: `Timeline::is_warmup`); the timeline need not know it.
        Self {
            timeline: Timeline::run(rule, 0),
            epoch,
        }
    }

    /// The numbering of the nodes' own `clock` (no clock on the wire):
    /// waits for that clock's next upper-step boundary, the run's first tick.
    pub async fn of_wall_clock(
        clock: &WallClock,
        epoch: u64,
        shutdown: &mut Shutdown,
    ) -> Result<Self, FleetError> {
        let now = clock.seq_at(amod_bus::unix_now_s());
        let start = clock.rule().next_boundary_after(now);
        let wait = clock.due_unix_s(start) - amod_bus::unix_now_s();
        if wait > 0.0 {
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs_f64(wait)) => {}
                _ = shutdown.wait() => return Err(FleetError::Interrupted { sim_time_s: 0.0 }),
            }
        }
        Ok(Self {
            timeline: Timeline::starting_at(clock.rule(), start),
            epoch,
        })
    }

    /// The wire number of the run's upper step 0 (the step its first tick
    /// begins, less one).
    pub fn upper_base(&self) -> u64 {
        self.timeline.upper_step_at(self.timeline.first_seq()) - 1
    }

    /// The `n`-th tick of the run (from 1), at simulated time `sim_time_s`;
    /// `last` for the run's last tick.
    pub fn tick(
        &self,
        n: u64,
        sim_time_s: f64,
        config: &FleetConfig,
        warmup: bool,
        last: bool,
    ) -> v1::Tick {
        let seq = self.timeline.nth(n);
        let upper_step = self.timeline.upper_step_ended(seq);
        v1::Tick {
            seq,
            sim_time_ms: millis(sim_time_s),
            lower_due: true,
            upper_due: upper_step.is_some(),
            upper_step: upper_step.unwrap_or(0),
            run_seed: config.seed,
            lockstep: matches!(config.mode, crate::ClockMode::Lockstep { .. }),
            warmup,
            epoch: self.epoch,
            last,
        }
    }
}
