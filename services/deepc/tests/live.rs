//! The upper-layer node in live mode acts with what it has: a step whose
//! region report never comes is given up once a later step is complete,
//! instead of holding every later plan back.

use std::time::Duration;

use amod_bus::{Rejections, Shutdown, Subscription, ZenohArgs};
use amod_deepc::{PlannerConfig, PlannerMode};
use amod_proto::Keys;
use amod_proto::v1::{RegionReport, Tick, TransferPlan};

mod common;

const R: usize = 2;

fn tick(step: u64) -> Tick {
    common::upper_tick(step, false)
}

fn report(step: u64, region: u32) -> RegionReport {
    common::report(step, region, 10)
}

async fn next_plan(plans: &mut Subscription<TransferPlan>) -> u64 {
    match tokio::time::timeout(Duration::from_secs(10), plans.recv()).await {
        Ok(Some(p)) => p.message.step,
        other => panic!("no plan: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_report_does_not_stall_the_planner_in_live_mode() {
    let fleet = format!("deepc-live-{}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut plans: Subscription<TransferPlan> =
        Subscription::new(&session, &keys.plan(), Rejections::default())
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let (trigger, shutdown) = Shutdown::new();
    let config = PlannerConfig {
        fleet: fleet.clone(),
        regions: R,
        scenario: "test".into(),
        step_s: 600.0,
        mode: PlannerMode::Random,
        warmup_only: false,
        wall_clock: None,
        record: None,
    };
    let node = tokio::spawn(amod_deepc::run(session.clone(), config, shutdown));
    let token = keys.all_alive(amod_proto::keys::Role::Deepc);
    match amod_bus::wait_alive(&session, &token, Duration::from_secs(10)).await {
        Ok(true) => {}
        other => panic!("the node did not come up: {other:?}"),
    }
    let put = |step: u64, regions: &'static [u32]| {
        let session = session.clone();
        let keys = keys.clone();
        async move {
            if let Err(e) = amod_bus::put(&session, &keys.clock(), &tick(step)).await {
                panic!("{e}");
            }
            for &region in regions {
                if let Err(e) =
                    amod_bus::put(&session, &keys.region_report(region), &report(step, region))
                        .await
                {
                    panic!("{e}");
                }
            }
        }
    };
    put(1, &[0, 1]).await;
    assert_eq!(next_plan(&mut plans).await, 2);
    // Region 1's report of step 2 is lost; step 3 is complete.
    put(2, &[0]).await;
    put(3, &[0, 1]).await;
    assert_eq!(next_plan(&mut plans).await, 4);
    // Region 1's report of step 2 trails in: too late, ignored.
    if let Err(e) = amod_bus::put(&session, &keys.region_report(1), &report(2, 1)).await {
        panic!("{e}");
    }
    put(4, &[0, 1]).await;
    assert_eq!(next_plan(&mut plans).await, 5);
    trigger.trigger();
    let output = match node.await {
        Ok(Ok(o)) => o,
        other => panic!("{other:?}"),
    };
    assert_eq!(output.steps_lost, 1);
    assert_eq!(output.plans, 3);
    let _ = session.close().await;
}
