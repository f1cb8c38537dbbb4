//! The fleet's publishers and subscriptions.

use std::collections::BTreeMap;

use amod_bus::{BusError, Publisher, Rejections, RunRefusal, Session, Subscription};
use amod_proto::Keys;
use amod_proto::keys::Role;
use amod_proto::v1::{self, TargetBatch};
use amod_sim_core::Simulator;

use crate::{Forecast, forecast, wire};

/// What the fleet publishes and hears.
pub(crate) struct Bus {
    pub keys: Keys,
    /// To ask, when a node's token is seen to go, whether it is alive again.
    session: Session,
    clock: Publisher,
    forecast: Publisher,
    pub forecast_mode: Forecast,
    requests: Publisher,
    regions: Vec<Publisher>,
    pub targets: Subscription<TargetBatch>,
    /// Declared only when the policy has an LP node: a subscription nobody
    /// reads would only hold what peers send to it.
    pub lp_targets: Option<Subscription<TargetBatch>>,
    pub rejections: Rejections,
    /// The nodes' own refusal counts (`rejections/<role>/<id>`).
    remote: Subscription<v1::RejectionCounts>,
    /// The region nodes' liveliness tokens: a node that goes away is seen
    /// at once, not only after its silence.
    pub region_nodes: amod_bus::Presence,
    /// The upper-layer node's liveliness tokens.
    planner: amod_bus::Presence,
    /// The snapshots, events and tick last published, to publish again to a
    /// region node that comes back while the fleet waits for it (lockstep).
    pending: Option<PendingTick>,
    /// The latest counts of each node of this run, by report role.
    pub remote_counts: BTreeMap<String, BTreeMap<String, u64>>,
    /// Live mode: the first tick under control; answers to earlier ticks
    /// trail in and are ignored without counting (their number depends on
    /// timing, not on the run). Lockstep waits for every tick instead.
    pub first_controlled: u64,
    /// Live mode: the first tick of the policy under test (after the warm-up).
    pub first_window: u64,
    /// The run's epoch, on every message the fleet publishes; answers of
    /// another run are refused.
    pub epoch: u64,
}

/// What a tick published: see [`Bus::republish`].
#[derive(Debug)]
struct PendingTick {
    snapshots: Vec<v1::RegionVehicles>,
    events: v1::RequestEvents,
    /// `None` when the nodes keep their own clocks.
    tick: Option<v1::Tick>,
}

/// Nodes whose refusal counts the fleet keeps at most (a deployment has
/// one per region, DeePC, LP and their warm-up stand-ins).
pub(crate) const MAX_REPORTING_NODES: usize = 2 * amod_proto::validate::MAX_REGIONS as usize + 8;

/// The role in the run's report of node `id` of key role `role`.
fn report_role(role: &str, id: &str) -> String {
    let (id, warmup) = match id.strip_suffix("-warmup") {
        Some(id) => (id, " (warm-up)"),
        None if id == "warmup" => ("0", " (warm-up)"),
        None => (id, ""),
    };
    let base = match role {
        "coverage" => format!("region/{id}"),
        "deepc" | "lp" if id == "0" => role.to_owned(),
        other => format!("{other}/{id}"),
    };
    format!("{base}{warmup}")
}

/// Whether `batch` answers the run of `epoch`; if not, it is refused and
/// counted under `part` (a batch of another run, or forged).
pub(crate) fn of_this_run(
    rejections: &Rejections,
    epoch: u64,
    batch: &TargetBatch,
    part: impl FnOnce() -> String,
) -> bool {
    if batch.epoch == epoch {
        return true;
    }
    rejections.count(format!("{}: {}", part(), RunRefusal::OtherRun.reason()));
    false
}

/// The region of a region node's liveliness token `key`, if it names one.
fn region_of_token(keys: &Keys, key: &str) -> Option<u32> {
    key.strip_prefix(&keys.all_alive(Role::Coverage).replace('*', ""))?
        .parse()
        .ok()
}

/// The region whose node's token went away in `change`, if it names one.
fn departed(keys: &Keys, change: &amod_bus::PresenceChange) -> Option<u32> {
    region_of_token(keys, &change.key).filter(|_| !change.alive)
}

/// Waits until a region node comes or goes (of `region_nodes`, the
/// [`Bus::region_nodes`]): its region, and whether it came.
pub(crate) async fn next_region_change(
    region_nodes: &mut amod_bus::Presence,
    keys: &Keys,
) -> (u32, bool) {
    loop {
        let change = region_nodes.recv().await;
        if let Some(region) = region_of_token(keys, &change.key) {
            return (region, change.alive);
        }
    }
}

impl Bus {
    /// Takes in the refusal counts the nodes told since the last call: the
    /// latest of each node of this run, under its role in the report
    /// (`region/<r>`, `deepc`, `lp`, with ` (warm-up)` for stand-ins).
    /// At most [`MAX_REPORTING_NODES`] nodes are heard.
    pub fn take_remote_counts(&mut self) {
        while let Some(received) = self.remote.try_recv() {
            let Some((role, id)) = self.keys.rejections_of(&received.key) else {
                self.rejections.count("rejections: on an unexpected key");
                continue;
            };
            let counts = received.message;
            if counts.epoch != self.epoch {
                self.rejections
                    .count(format!("rejections: {}", RunRefusal::OtherRun.reason()));
                continue;
            }
            let role = report_role(role, id);
            if !self.remote_counts.contains_key(&role)
                && self.remote_counts.len() >= MAX_REPORTING_NODES
            {
                self.rejections
                    .count("rejections: too many reporting nodes");
                continue;
            }
            self.remote_counts.insert(
                role,
                counts
                    .counts
                    .into_iter()
                    .map(|c| (c.reason, c.count))
                    .collect(),
            );
        }
    }

    /// The regions whose node went away (its liveliness token gone) since
    /// the last call.
    ///
    /// Every departure counts, even when a successor's token is alive by
    /// now: Zenoh tells a token's departure only once no token of its key
    /// is left, so the node was away, however briefly. (A successor alive
    /// already was taken for no departure: a region node killed and
    /// restarted by Docker within a tick left no trace, `deploy/smoke.sh`
    /// check 4.) The span closes when the region is heard again.
    pub async fn departed_regions(&mut self) -> Vec<u32> {
        let mut gone = Vec::new();
        while let Some(change) = self.region_nodes.try_recv() {
            if let Some(region) = departed(&self.keys, &change)
                && !gone.contains(&region)
            {
                gone.push(region);
            }
        }
        gone
    }

    /// Whether a token of `region`'s node is alive now (a failed query
    /// counts as gone): lockstep asks it of a departure seen while it
    /// waits for a tick's answers, and takes one whose successor is alive
    /// already for no departure (the successor answers the tick).
    pub async fn region_alive(&self, region: u32) -> bool {
        let key = self.keys.alive(Role::Coverage, &region.to_string());
        amod_bus::alive_now(&self.session, &key)
            .await
            .is_ok_and(|alive| !alive.is_empty())
    }

    /// Forgets the nodes' arrivals seen so far (their tokens alive when the
    /// watches began), keeping their departures.
    pub fn forget_arrivals(&mut self) {
        self.region_nodes.forget_arrivals();
        self.planner.forget_arrivals();
    }

    /// The upper-layer node's comings (`true`) and goings (`false`) since
    /// the last call.
    pub fn planner_changes(&mut self) -> Vec<bool> {
        let mut changes = Vec::new();
        while let Some(change) = self.planner.try_recv() {
            changes.push(change.alive);
        }
        changes
    }

    /// Whether `batch` answers this run (see [`of_this_run`]).
    pub fn of_this_run(&self, batch: &TargetBatch, part: impl FnOnce() -> String) -> bool {
        of_this_run(&self.rejections, self.epoch, batch, part)
    }

    /// Declares everything for a city of `regions` regions (the LP node's
    /// targets only with `expect_lp`), for the run of `epoch`.
    pub async fn new(
        session: &Session,
        keys: Keys,
        epoch: u64,
        regions: usize,
        forecast_mode: Forecast,
        expect_lp: bool,
    ) -> Result<Self, BusError> {
        let rejections = Rejections::default();
        let mut region_publishers = Vec::with_capacity(regions);
        for r in 0..regions as u32 {
            region_publishers.push(Publisher::new(session, keys.region_vehicles(r)).await?);
        }
        Ok(Self {
            session: session.clone(),
            clock: Publisher::new(session, keys.clock()).await?,
            forecast: Publisher::new(session, keys.forecast()).await?,
            forecast_mode,
            requests: Publisher::new(session, keys.requests()).await?,
            regions: region_publishers,
            targets: Subscription::new(session, &keys.all_region_targets(), rejections.clone())
                .await?,
            lp_targets: if expect_lp {
                Some(Subscription::new(session, &keys.lp_targets(), rejections.clone()).await?)
            } else {
                None
            },
            remote: Subscription::new(session, &keys.all_rejections(), rejections.clone()).await?,
            region_nodes: amod_bus::Presence::watch(session, &keys.all_alive(Role::Coverage))
                .await?,
            planner: amod_bus::Presence::watch(session, &keys.all_alive(Role::Deepc)).await?,
            pending: None,
            remote_counts: BTreeMap::new(),
            rejections,
            keys,
            first_controlled: u64::MAX,
            first_window: u64::MAX,
            epoch,
        })
    }

    /// Publishes the snapshots and request events of `tick` and, with
    /// `with_clock`, the forecast (at an upper step) and the tick itself.
    pub async fn publish_tick(
        &mut self,
        sim: &mut Simulator,
        tick: &v1::Tick,
        with_clock: bool,
    ) -> Result<(), BusError> {
        let snapshots = wire::snapshots(sim, tick);
        for (snapshot, publisher) in snapshots.iter().zip(&self.regions) {
            publisher.put(snapshot).await?;
        }
        sim.clear_newly_empty();
        let events = wire::request_events(sim, tick);
        self.requests.put(&events).await?;
        self.pending = Some(PendingTick {
            snapshots,
            events,
            tick: with_clock.then_some(*tick),
        });
        if !with_clock {
            // A real fleet publishes neither.
            return Ok(());
        }
        if tick.upper_due {
            // The forecast (the fleet knows its own request stream), before
            // the tick, so the planner holds it when reports arrive.
            let first = tick.upper_step + 1;
            let forecast = forecast::forecast(sim, self.forecast_mode, first, tick.run_seed);
            self.forecast
                .put(&v1::DemandForecast {
                    epoch: tick.epoch,
                    ..forecast
                })
                .await?;
        }
        self.clock.put(tick).await
    }

    /// Publishes again what a region node needs of the last tick: its
    /// region's snapshot, the events and the tick (for a node that came
    /// back while the fleet waits for it; the nodes that have it already
    /// take the copies as stale).
    pub async fn republish(&self, region: u32) -> Result<(), BusError> {
        let Some(pending) = &self.pending else {
            return Ok(());
        };
        if let (Some(snapshot), Some(publisher)) = (
            pending.snapshots.get(region as usize),
            self.regions.get(region as usize),
        ) {
            publisher.put(snapshot).await?;
        }
        self.requests.put(&pending.events).await?;
        if let Some(tick) = &pending.tick {
            self.clock.put(tick).await?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::report_role;

    #[test]
    fn node_keys_name_their_role_in_the_report() {
        assert_eq!(report_role("coverage", "3"), "region/3");
        assert_eq!(report_role("coverage", "3-warmup"), "region/3 (warm-up)");
        assert_eq!(report_role("deepc", "0"), "deepc");
        assert_eq!(report_role("deepc", "warmup"), "deepc (warm-up)");
        assert_eq!(report_role("lp", "0"), "lp");
        assert_eq!(report_role("forecaster", "x"), "forecaster/x");
    }
}
