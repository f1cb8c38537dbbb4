//! The fleet node and a stand-in region node on separate Zenoh sessions
//! linked over loopback TCP: a short lockstep run, its reproducibility, the
//! timeout that names a silent node, and invalid messages dropped and counted.

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Session, Shutdown};
use amod_city::{City, Scenario};
use amod_tests::workspace_file;
use sim_driver::fleet::{self, ClockMode, FleetError, FleetStats};
use sim_driver::run::{self as runs, Policy, RunSettings, Warmup};
use sim_driver::stand_in::{self, Behaviour};

/// The built-in city with a short time frame: 10 min warm-up, 30 min window.
fn short_city() -> Arc<City> {
    let mut scenario =
        Scenario::read(&workspace_file("scenarios/builtin.toml")).unwrap_or_else(|e| panic!("{e}"));
    scenario.time.warmup_s = 600.0;
    scenario.time.window_s = 1800.0;
    scenario.upper.horizon = 1;
    match City::load(&scenario, None) {
        Ok(city) => Arc::new(city),
        Err(e) => panic!("{e}"),
    }
}

/// Two sessions: the fleet's, listening on a free loopback port, and the
/// node's, connected to it.
async fn linked_sessions() -> (Session, Session) {
    amod_bus::linked_loopback_sessions()
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}

fn settings(fleet: &str, timeout: Duration) -> RunSettings {
    RunSettings {
        policy: Policy::None,
        seed: 3,
        vehicles: 300,
        mode: ClockMode::Lockstep {
            answer_timeout: timeout,
        },
        fleet: fleet.to_owned(),
        startup_timeout: Duration::from_secs(10),
        forecast: Default::default(),
        warmup: Warmup::Idle,
        strict: true,
    }
}

/// What a third party publishes on region 0's targets key at every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Rogue {
    Nobody,
    /// Bytes that are no TargetBatch, and one that names no tick.
    Garbage,
    /// A valid, empty batch for the last tick there could ever be.
    FarFuture,
}

/// Runs the fleet against a stand-in answering for every region, in
/// lockstep or (`live`: simulated seconds per second) live, with `rogue`
/// publishing at every tick.
async fn run_with_stand_in(
    city: &Arc<City>,
    fleet_name: &str,
    behaviour: Behaviour,
    timeout: Duration,
    rogue: Rogue,
    live: Option<f64>,
) -> (Result<FleetStats, FleetError>, amod_sim_core::Simulator) {
    let (fleet_session, node_session) = linked_sessions().await;
    let (trigger, shutdown) = Shutdown::new();
    let regions: Vec<u32> = (0..city.partition.count() as u32).collect();
    let node = tokio::spawn(stand_in::run(
        node_session.clone(),
        fleet_name.to_owned(),
        regions.clone(),
        behaviour,
        shutdown.clone(),
    ));
    if rogue != Rogue::Nobody {
        let keys = amod_proto::Keys::new(fleet_name).unwrap_or_else(|e| panic!("{e}"));
        let session = node_session.clone();
        let mut stop = shutdown.clone();
        tokio::spawn(async move {
            let Ok(clock) = session.declare_subscriber(keys.clock()).await else {
                return;
            };
            loop {
                let tick = tokio::select! {
                    tick = clock.recv_async() => match tick { Ok(t) => t, Err(_) => return },
                    _ = stop.wait() => return,
                };
                // The forged batch carries the run's epoch: only its tick
                // number is wild.
                let epoch = amod_proto::decode::<amod_proto::v1::Tick>(&tick.payload().to_bytes())
                    .map_or(0, |t| t.epoch);
                if rogue == Rogue::Garbage {
                    // Tagged a TargetBatch but none at all, then one that
                    // names no tick, then an untagged one.
                    let tagged = amod_proto::encoding_of::<amod_proto::v1::TargetBatch>();
                    let key = keys.region_targets(0);
                    let _ = session
                        .put(&key, vec![0xff, 0x01])
                        .encoding(tagged.clone())
                        .await;
                    let _ = session.put(&key, Vec::<u8>::new()).encoding(tagged).await;
                    let _ = session.put(&key, Vec::<u8>::new()).await;
                } else {
                    let forged = amod_proto::v1::TargetBatch {
                        tick_seq: u64::MAX,
                        region: 0,
                        targets: Vec::new(),
                        epoch,
                    };
                    let _ = amod_bus::put(&session, &keys.region_targets(0), &forged).await;
                }
            }
        });
    }
    let mut run_settings = settings(fleet_name, timeout);
    if let Some(speed) = live {
        run_settings.mode = ClockMode::Live {
            speed,
            publish_clock: true,
        };
    }
    let (mut sim, mut config, _) = runs::prepare(city, &run_settings);
    config.expected_regions = regions;
    config.control_from_s = 0.0;
    let result = fleet::run(&fleet_session, &mut sim, &config, shutdown, &mut |_, _| {}).await;
    trigger.trigger();
    let _ = node.await;
    let _ = node_session.close().await;
    let _ = fleet_session.close().await;
    (result, sim)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_run_with_a_stand_in_over_tcp_is_reproducible() {
    let city = short_city();
    let fleet = format!("test-lockstep-{}", std::process::id());
    let (first, sim_a) = run_with_stand_in(
        &city,
        &format!("{fleet}-a"),
        Behaviour::Gather,
        Duration::from_secs(10),
        Rogue::Nobody,
        None,
    )
    .await;
    let stats = first.unwrap_or_else(|e| panic!("{e}"));
    // Every tick was answered and the targets were applied.
    assert!(stats.ticks > 50, "{} ticks", stats.ticks);
    assert!(stats.targets_applied > 0);
    assert_eq!(stats.rejected.values().sum::<u64>(), 0);
    let a = sim_a.metrics().clone();
    assert!(
        a.coverage_m > 0.0,
        "the stand-in's coverage targets moved vehicles"
    );
    assert!(a.requests > 0 && a.answered > 0);
    let (second, sim_b) = run_with_stand_in(
        &city,
        &format!("{fleet}-b"),
        Behaviour::Gather,
        Duration::from_secs(10),
        Rogue::Nobody,
        None,
    )
    .await;
    assert!(second.is_ok());
    assert_eq!(
        &a,
        sim_b.metrics(),
        "same scenario, policy and seed must give the same metrics"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_node_stops_the_run_with_an_error_naming_it() {
    let city = short_city();
    let fleet = format!("test-silent-{}", std::process::id());
    let (result, _) = run_with_stand_in(
        &city,
        &fleet,
        Behaviour::Silent,
        Duration::from_millis(500),
        Rogue::Nobody,
        None,
    )
    .await;
    match result {
        Err(FleetError::Silent {
            region, tick, key, ..
        }) => {
            assert_eq!((region, tick), (0, 1));
            assert_eq!(key, format!("amod/{fleet}/region/0/targets"));
        }
        other => panic!("expected a timeout naming region 0, got {other:?}"),
    }
    let message = FleetError::Silent {
        region: 0,
        tick: 1,
        sim_time_s: 0.0,
        timeout: Duration::from_millis(500),
        key: "k".into(),
    }
    .to_string();
    assert!(
        message.contains("region node 0 did not answer tick 1"),
        "{message}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_messages_are_dropped_counted_and_never_applied() {
    let city = short_city();
    let fleet = format!("test-rogue-{}", std::process::id());
    let (result, sim) = run_with_stand_in(
        &city,
        &fleet,
        Behaviour::Empty,
        Duration::from_secs(10),
        Rogue::Garbage,
        None,
    )
    .await;
    let stats = result.unwrap_or_else(|e| panic!("{e}"));
    let rejected: u64 = stats.rejected.values().sum();
    // Two bad payloads per tick, each refused (a few may race the end of the run).
    assert!(
        rejected >= stats.ticks,
        "{rejected} rejected over {} ticks: {:?}",
        stats.ticks,
        stats.rejected
    );
    assert!(stats.rejected.keys().any(|k| k.contains("does not decode")));
    assert!(stats.rejected.keys().any(|k| k.contains("missing field")));
    assert!(stats.rejected.keys().any(|k| k.contains("untagged")));
    // The stand-in sends no targets: nothing was applied, nobody relocated.
    assert_eq!(stats.targets_applied, 0);
    assert_eq!(sim.metrics().coverage_m, 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_for_a_tick_not_issued_is_refused_and_blocks_nothing() {
    let city = short_city();
    let fleet = format!("test-far-future-{}", std::process::id());
    let (result, _) = run_with_stand_in(
        &city,
        &fleet,
        Behaviour::Gather,
        Duration::from_secs(10),
        Rogue::FarFuture,
        Some(600.0),
    )
    .await;
    let stats = result.unwrap_or_else(|e| panic!("{e}"));
    let refused = stats
        .rejected
        .get("region/0/targets: for a tick not issued yet")
        .copied()
        .unwrap_or(0);
    assert!(refused > 0, "{:?}", stats.rejected);
    // Taken, the forged batch would have made every later batch of region
    // 0 stale: about one per tick.
    assert!(
        stats.stale_messages < stats.ticks / 4,
        "{} stale over {} ticks",
        stats.stale_messages,
        stats.ticks
    );
    assert!(stats.targets_applied > 0);
}

/// Lockstep without `strict`: region 0's node never answers for the first
/// 5 simulated minutes, then is replaced by one that does. The run goes on
/// with region 0 uncontrolled, records the span, and takes it back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_region_node_degrades_the_run_and_rejoins() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let city = short_city();
    let fleet_name = format!("test-degraded-{}", std::process::id());
    let (fleet_session, node_session) = linked_sessions().await;
    let (trigger, shutdown) = Shutdown::new();
    let (silent_trigger, silent_shutdown) = Shutdown::new();
    let regions: Vec<u32> = (0..city.partition.count() as u32).collect();
    let others = tokio::spawn(stand_in::run(
        node_session.clone(),
        fleet_name.clone(),
        regions[1..].to_vec(),
        Behaviour::Gather,
        shutdown.clone(),
    ));
    let silent = tokio::spawn(stand_in::run(
        node_session.clone(),
        fleet_name.clone(),
        vec![0],
        Behaviour::Silent,
        silent_shutdown,
    ));
    let five_minutes = Arc::new(AtomicBool::new(false));
    let restart = {
        let (session, name, passed) = (
            node_session.clone(),
            fleet_name.clone(),
            five_minutes.clone(),
        );
        let shutdown = shutdown.clone();
        tokio::spawn(async move {
            while !passed.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            silent_trigger.trigger();
            let _ = silent.await;
            stand_in::run(session, name, vec![0], Behaviour::Gather, shutdown).await
        })
    };
    let mut run_settings = settings(&fleet_name, Duration::from_millis(300));
    run_settings.strict = false;
    let (mut sim, mut config, _) = runs::prepare(&city, &run_settings);
    config.expected_regions = regions;
    config.control_from_s = 0.0;
    let mut progress = |t: f64, _: f64| {
        if t >= 300.0 {
            five_minutes.store(true, Ordering::Relaxed);
        }
    };
    let result = fleet::run(&fleet_session, &mut sim, &config, shutdown, &mut progress).await;
    trigger.trigger();
    let _ = others.await;
    let _ = restart.await;
    let _ = node_session.close().await;
    let _ = fleet_session.close().await;
    let stats = result.unwrap_or_else(|e| panic!("the run must go on: {e}"));
    assert_eq!(stats.degraded.len(), 1, "{:?}", stats.degraded);
    let span = &stats.degraded[0];
    assert_eq!(span.role, "region/0");
    assert_eq!(span.from_tick, 1);
    let back = span
        .to_tick
        .unwrap_or_else(|| panic!("region 0 never answered again: {span:?}"));
    // 5 simulated minutes are 10 ticks; the new node answers once it has
    // subscribed, well before the run's 80 ticks end.
    assert!((10..stats.ticks).contains(&back), "{span:?}");
    assert_eq!(span.ticks, back - span.from_tick + 1);
    assert!(stats.targets_applied > 0);
    assert!(sim.metrics().coverage_m > 0.0);
}

/// Live mode: a region node that never answers shows in `degraded` too
/// (it used to show only as fewer targets).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_region_node_in_live_mode_is_reported_degraded() {
    let city = short_city();
    let fleet_name = format!("test-live-degraded-{}", std::process::id());
    let (fleet_session, node_session) = linked_sessions().await;
    let (trigger, shutdown) = Shutdown::new();
    let regions: Vec<u32> = (0..city.partition.count() as u32).collect();
    let mut nodes = Vec::new();
    for (serves, behaviour) in [
        (regions[1..].to_vec(), Behaviour::Gather),
        (vec![0], Behaviour::Silent),
    ] {
        nodes.push(tokio::spawn(stand_in::run(
            node_session.clone(),
            fleet_name.clone(),
            serves,
            behaviour,
            shutdown.clone(),
        )));
    }
    let mut run_settings = settings(&fleet_name, Duration::from_secs(10));
    run_settings.mode = ClockMode::Live {
        speed: 600.0,
        publish_clock: true,
    };
    let (mut sim, mut config, _) = runs::prepare(&city, &run_settings);
    config.expected_regions = regions;
    config.control_from_s = 0.0;
    let result = fleet::run(&fleet_session, &mut sim, &config, shutdown, &mut |_, _| {}).await;
    trigger.trigger();
    for node in nodes {
        let _ = node.await;
    }
    let _ = node_session.close().await;
    let _ = fleet_session.close().await;
    let stats = result.unwrap_or_else(|e| panic!("{e}"));
    let spans: Vec<_> = stats
        .degraded
        .iter()
        .filter(|d| d.role == "region/0")
        .collect();
    assert_eq!(spans.len(), 1, "{:?}", stats.degraded);
    assert_eq!(spans[0].from_tick, 1);
    assert_eq!(spans[0].to_tick, None);
    assert_eq!(spans[0].ticks, stats.ticks);
    assert!(
        stats.degraded.iter().all(|d| d.role == "region/0"),
        "the answering regions are not degraded: {:?}",
        stats.degraded
    );
    assert!(stats.targets_applied > 0);
}
