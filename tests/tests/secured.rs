//! The deployment's router (`amod-router` with `deploy/zenoh/router.json5`
//! and credentials from `deploy/credentials.sh`) as processes on loopback:
//! a client without credentials is refused at the door; a client with a
//! region node's credentials publishing targets, a plan and ticks on other
//! roles' keys changes nothing (the router drops them: no node even sees
//! them); the router killed mid-run and restarted 2 s later, a lockstep and
//! a live run complete (the regions degraded while it was away, and in
//! live mode back after).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use amod_bus::{Session, Shutdown, ZenohArgs};
use amod_proto::Keys;
use amod_proto::v1::{SolverStatus, Target, TargetBatch, TargetReason, Tick, TransferPlan};
use sim_driver::fleet::ClockMode;
use sim_driver::run::{self as runs, Policy, RunReport, Warmup};

#[allow(dead_code, unused_imports)]
mod support;
use support::{Forged, Processes};

/// A deployment on loopback: credentials, the router, five region nodes.
struct Deployment {
    secrets: PathBuf,
    endpoint: String,
    port: u16,
    router: Option<Child>,
    _nodes: Processes,
}

impl Deployment {
    fn start(scenario: &Path, fleet: &str, tag: &str) -> Self {
        let secrets =
            std::env::temp_dir().join(format!("amod-{tag}-secrets-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&secrets);
        amod_tests::make_credentials(&secrets, 5);
        let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut deployment = Self {
            secrets,
            endpoint,
            port,
            router: None,
            _nodes: Processes(Vec::new()),
        };
        deployment.start_router();
        let client = amod_tests::workspace_file("deploy/zenoh/client.json5");
        for region in 0..5 {
            let user = format!("region-{region}");
            let node = Command::new(support::binary("amod-coverage"))
                .args(["--scenario", &scenario.display().to_string()])
                .args(["--region", &region.to_string(), "--fleet", fleet])
                .args(["--config", &client.display().to_string()])
                .args(["--connect", &deployment.endpoint])
                .args(["--zenoh-user", &user])
                .arg("--zenoh-password-file")
                .arg(deployment.password(&user))
                .stdout(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("amod-coverage: {e}"));
            deployment._nodes.0.push(node);
        }
        deployment
    }

    fn password(&self, user: &str) -> PathBuf {
        self.secrets.join(format!("{user}.password"))
    }

    fn start_router(&mut self) {
        let router = Command::new(support::binary("amod-router"))
            .arg("--config")
            .arg(amod_tests::workspace_file("deploy/zenoh/router.json5"))
            .args(["--listen", &self.endpoint])
            .arg("--dictionary")
            .arg(self.secrets.join("dictionary.txt"))
            .spawn()
            .unwrap_or_else(|e| panic!("amod-router: {e}"));
        self.router = Some(router);
        assert!(
            amod_tests::listening_within(self.port, Duration::from_secs(5)),
            "amod-router does not listen on {}",
            self.endpoint
        );
    }

    fn kill_router(&mut self) {
        if let Some(mut router) = self.router.take() {
            let _ = router.kill();
            let _ = router.wait();
        }
    }

    /// A client session of `user` (`None`: without credentials), giving up
    /// after 3 s without the router.
    async fn session(&self, user: Option<&str>) -> Result<Session, amod_bus::BusError> {
        let args = ZenohArgs {
            config: Some(amod_tests::workspace_file("deploy/zenoh/client.json5")),
            connect: vec![self.endpoint.clone()],
            user: user.map(str::to_owned),
            password_file: user.map(|u| self.password(u)),
            ..ZenohArgs::default()
        };
        let mut config = args.to_config()?;
        config
            .insert_json5("connect/timeout_ms", "3000")
            .map_err(|e| amod_bus::BusError::Config(e.to_string()))?;
        amod_bus::open(config).await
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        self.kill_router();
        let _ = std::fs::remove_dir_all(&self.secrets);
    }
}

/// With region 1's credentials, at every tick: a batch sending every
/// vehicle of region 0 to one node, a plan moving 50 vehicles, and a tick
/// far ahead, all with the run's epoch.
fn spawn_intruder(session: Session, keys: Keys, node: u64, stop: Shutdown) {
    support::forge_on_every_tick(session, keys, stop, move |keys, tick| {
        let batch = TargetBatch {
            tick_seq: tick.seq,
            region: 0,
            targets: (1..=300)
                .map(|vehicle_id| Target {
                    vehicle_id,
                    node,
                    reason: TargetReason::Coverage as i32,
                })
                .collect(),
            epoch: tick.epoch,
        };
        let mut ratios = vec![0.0; 25];
        for i in 0..5 {
            ratios[i * 5 + i] = 1.0;
        }
        let mut transfers = vec![0.0; 25];
        transfers[1] = 50.0;
        let plan = TransferPlan {
            step: tick.upper_step.max(1) + 1,
            regions: 5,
            transfers: transfers.clone(),
            ratios,
            status: SolverStatus::Solved as i32,
            optimum: transfers,
            epoch: tick.epoch,
            ..Default::default()
        };
        let ahead = Tick {
            seq: tick.seq + 3,
            ..*tick
        };
        vec![
            Forged::new(keys.region_targets(0), &batch),
            Forged::new(keys.plan(), &plan),
            Forged::new(keys.clock(), &ahead),
        ]
    });
}

async fn run_fleet(
    session: &Session,
    city: &std::sync::Arc<amod_city::City>,
    fleet: &str,
    mode: ClockMode,
) -> RunReport {
    run_fleet_watched(session, city, fleet, mode, &mut |_, _| {}).await
}

async fn run_fleet_watched(
    session: &Session,
    city: &std::sync::Arc<amod_city::City>,
    fleet: &str,
    mode: ClockMode,
    progress: &mut (dyn FnMut(f64, f64) + Send),
) -> RunReport {
    let mut settings = support::settings(Policy::Lower, fleet);
    settings.warmup = Warmup::Idle;
    settings.strict = false;
    settings.mode = mode;
    let (_trigger, shutdown) = Shutdown::new();
    match runs::run(session, city.clone(), &settings, shutdown, progress).await {
        Ok((report, _)) => report,
        Err(e) => panic!("the fleet's run: {e}"),
    }
}

fn outcome(report: &RunReport) -> serde_json::Value {
    let mut json = support::deterministic(report);
    if let Some(map) = json.as_object_mut() {
        map.remove("degraded");
    }
    json
}

const LOCKSTEP: ClockMode = ClockMode::Lockstep {
    answer_timeout: Duration::from_secs(10),
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_refuses_strangers_and_drops_other_roles_messages() {
    let (scenario, city) = support::short_scenario("secured");
    let fleet = format!("secured-{}", std::process::id());
    let deployment = Deployment::start(&scenario, &fleet, "secured");
    assert!(
        deployment.session(None).await.is_err(),
        "a client without credentials was let in"
    );
    let wrong = deployment.secrets.join("wrong.password");
    let _ = std::fs::write(&wrong, "not-the-password\n");
    let _ = std::fs::copy(&wrong, deployment.password("region-0-wrong"));
    assert!(
        deployment.session(Some("region-0-wrong")).await.is_err(),
        "a client with an unknown user was let in"
    );
    let fleet_session = deployment
        .session(Some("fleet"))
        .await
        .unwrap_or_else(|e| panic!("the fleet's credentials: {e}"));
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let clean = run_fleet(&fleet_session, &city, &fleet, LOCKSTEP).await;
    let intruder = deployment
        .session(Some("region-1"))
        .await
        .unwrap_or_else(|e| panic!("region 1's credentials: {e}"));
    let (stop, intruder_stop) = Shutdown::new();
    let node = city.network.node(0).osm_id;
    spawn_intruder(intruder.clone(), keys, node, intruder_stop);
    let attacked = run_fleet(&fleet_session, &city, &fleet, LOCKSTEP).await;
    stop.trigger();
    let _ = intruder.close().await;
    let _ = fleet_session.close().await;
    let _ = std::fs::remove_file(scenario);
    assert!(clean.targets_applied > 0);
    assert_eq!(
        outcome(&clean),
        outcome(&attacked),
        "the intruder changed the run"
    );
    // Dropped by the router: nobody even saw them.
    // Every node told its counts at the last tick, none of them refused.
    assert!(
        attacked.rejections.values().all(|counts| counts.is_empty()),
        "{:?}",
        attacked.rejections
    );
}

/// A run on the deployment whose router is killed once the simulation is
/// 300 s past the warm-up and started again 2 s later.
async fn outlive_the_router(tag: &str, mode: ClockMode) -> RunReport {
    let (scenario, city) = support::short_scenario(tag);
    let fleet = format!("{tag}-{}", std::process::id());
    let mut deployment = Deployment::start(&scenario, &fleet, tag);
    let session = deployment
        .session(Some("fleet"))
        .await
        .unwrap_or_else(|e| panic!("the fleet's credentials: {e}"));
    let (kill, mut killed) = tokio::sync::watch::channel(false);
    let router = tokio::spawn(async move {
        let _ = killed.wait_for(|k| *k).await;
        deployment.kill_router();
        tokio::time::sleep(Duration::from_secs(2)).await;
        deployment.start_router();
        deployment
    });
    // The short scenario's warm-up is 600 s.
    let mut progress = move |sim_s: f64, _: f64| {
        if sim_s >= 900.0 {
            kill.send_replace(true);
        }
    };
    let run = run_fleet_watched(&session, &city, &fleet, mode, &mut progress);
    let report = tokio::time::timeout(Duration::from_secs(240), run)
        .await
        .unwrap_or_else(|_| panic!("the run did not end after the router came back"));
    let deployment = router.await.unwrap_or_else(|e| panic!("{e}"));
    drop(deployment);
    let _ = session.close().await;
    let _ = std::fs::remove_file(scenario);
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lockstep_run_outlives_its_router() {
    let report = outlive_the_router(
        "router-kill-lockstep",
        ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(5),
        },
    )
    .await;
    assert!(report.ticks > 0);
    assert!(
        !report.degraded.is_empty(),
        "the router's absence left no trace"
    );
    eprintln!(
        "lockstep, degraded while the router was away: {:?}",
        report.degraded
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_run_outlives_its_router() {
    // 150 simulated seconds a second: the run lasts 16 s.
    let live = ClockMode::Live {
        speed: 150.0,
        publish_clock: true,
    };
    let report = outlive_the_router("router-kill-live", live).await;
    assert!(report.ticks > 0);
    assert!(
        !report.degraded.is_empty(),
        "the router's absence left no trace"
    );
    // The regions are back once the router is: every span closed.
    assert!(
        report.degraded.iter().all(|d| d.to_tick.is_some()),
        "a region never came back: {:?}",
        report.degraded
    );
    eprintln!(
        "live, degraded while the router was away: {:?}",
        report.degraded
    );
}
