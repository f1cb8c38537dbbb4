//! The fleet's publishers and subscriptions.

use amod_bus::{BusError, Publisher, Rejections, Session, Subscription};
use amod_proto::Keys;
use amod_proto::v1::{self, TargetBatch};
use amod_sim_core::Simulator;

use crate::{Forecast, forecast, wire};

/// What the fleet publishes and hears.
pub(crate) struct Bus {
    pub keys: Keys,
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
    /// Live mode: the first tick under control; answers to earlier ticks
    /// trail in and are ignored without counting (their number depends on
    /// timing, not on the run). Lockstep waits for every tick instead.
    pub first_controlled: u64,
    /// Live mode: the first tick of the policy under test (after the warm-up).
    pub first_window: u64,
}

impl Bus {
    /// Declares everything for a city of `regions` regions (the LP node's
    /// targets only with `expect_lp`).
    pub async fn new(
        session: &Session,
        keys: Keys,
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
            rejections,
            keys,
            first_controlled: u64::MAX,
            first_window: u64::MAX,
        })
    }

    /// Publishes the snapshots and request events of `tick` and, with
    /// `with_clock`, the forecast (at an upper step) and the tick itself.
    pub async fn publish_tick(
        &self,
        sim: &mut Simulator,
        tick: &v1::Tick,
        with_clock: bool,
    ) -> Result<(), BusError> {
        for (snapshot, publisher) in wire::snapshots(sim, tick.seq).iter().zip(&self.regions) {
            publisher.put(snapshot).await?;
        }
        sim.clear_newly_empty();
        self.requests
            .put(&wire::request_events(sim, tick.seq))
            .await?;
        if !with_clock {
            // A real fleet publishes neither.
            return Ok(());
        }
        if tick.upper_due {
            // The forecast (the fleet knows its own request stream), before
            // the tick, so the planner holds it when reports arrive.
            let first = tick.upper_step + 1;
            let forecast = forecast::forecast(sim, self.forecast_mode, first, tick.run_seed);
            self.forecast.put(&forecast).await?;
        }
        self.clock.put(tick).await
    }
}
