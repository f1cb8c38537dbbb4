//! DeePC's data recorded from the bus (issue 16): `amod-deepc --random
//! --record FILE` serving a run of any fleet writes the very file
//! `amod-sim collect` writes for the same scenario and seed, and
//! `amod-deepc --data FILE` plans from it.
//!
//! The fleet here is `amod-sim run --policy random` with its nodes as
//! processes (five `amod-coverage --expect-plan` and the recording
//! `amod-deepc`): the recorder sees only the bus, as it would with an
//! external simulator or a real fleet.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use amod_bus::{Rejections, Subscription};
use amod_deepc::data::CollectedData;
use amod_proto::Keys;
use amod_proto::v1::{RegionReport, Tick, TransferPlan};

#[allow(dead_code, unused_imports)]
mod support;
use support::Processes;

/// Upper steps recorded: enough for a Hankel matrix of full row rank at
/// T_ini = 2, N = 1 (117 rows, 148 columns), so that any past is matched.
const STEPS: usize = 150;
const SEED: &str = "7";

/// The flags every node process of a run takes.
fn node_flags<'a>(scenario: &'a str, fleet: &'a str, endpoint: &'a str) -> [&'a str; 6] {
    [
        "--scenario",
        scenario,
        "--fleet",
        fleet,
        "--connect",
        endpoint,
    ]
}

fn spawn(name: &str, args: &[&str]) -> Child {
    Command::new(support::binary(name))
        .args(args)
        .stdout(Stdio::null())
        .env("RUST_LOG", "warn")
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"))
}

/// The built-in city framed as `amod-sim collect --steps STEPS` frames it
/// (no warm-up, one step more than recorded), with a small DeePC (T_ini 2,
/// N 1) so that the recorded steps are enough to plan from.
fn scenario(dir: &Path) -> PathBuf {
    let path = dir.join("recorder.toml");
    let text = std::fs::read_to_string(amod_tests::workspace_file("scenarios/builtin.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let window_s = (STEPS + 1) as f64 * 600.0;
    let text = format!(
        "{text}\n[time]\nwarmup_s = 0.0\nwindow_s = {window_s:.1}\n\n[upper]\nt_ini = 2\nhorizon = 1\n"
    );
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_run_gives_the_collected_file_and_deepc_plans_from_it() {
    let scratch = support::scratch("recorder");
    let dir = scratch.path();
    let scenario = scenario(dir).display().to_string();
    let (collected, recorded) = (dir.join("A.json"), dir.join("B.json"));

    let status = Command::new(support::binary("amod-sim"))
        .args([
            "collect",
            "--scenario",
            &scenario,
            "--seed",
            SEED,
            "--steps",
        ])
        .arg(STEPS.to_string())
        .arg("--out")
        .arg(&collected)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .status();
    assert!(status.is_ok_and(|s| s.success()), "amod-sim collect failed");

    // The same run, recorded from the bus by a node on its own.
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet = format!("recorder-{}", std::process::id());
    let common = node_flags(&scenario, &fleet, &endpoint);
    let mut nodes = Processes(Vec::new());
    for region in 0..5 {
        let region = region.to_string();
        let mut args = vec!["--region", &region, "--expect-plan"];
        args.extend(common);
        nodes.0.push(spawn("amod-coverage", &args));
    }
    let record = recorded.display().to_string();
    let steps = STEPS.to_string();
    let mut args = vec!["--random", "--record", &record, "--record-steps", &steps];
    args.extend(common);
    nodes.0.push(spawn("amod-deepc", &args));
    let status = Command::new(support::binary("amod-sim"))
        .args([
            "run",
            "--scenario",
            &scenario,
            "--policy",
            "random",
            "--seed",
            SEED,
        ])
        .args(["--warmup", "idle", "--fleet", &fleet, "--listen", &endpoint])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .status();
    assert!(status.is_ok_and(|s| s.success()), "amod-sim run failed");
    drop(nodes);

    let a = std::fs::read(&collected).unwrap_or_else(|e| panic!("{e}"));
    let b = std::fs::read(&recorded).unwrap_or_else(|e| panic!("{e}"));
    let data = CollectedData::read(&recorded).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(data.steps.len(), STEPS);
    assert!(a == b, "the recorded file differs from the collected one");

    // amod-deepc plans from the recorded file.
    let (session, endpoint) = support::listening_session().await;
    let fleet = format!("recorded-{}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let mut plans: Subscription<TransferPlan> =
        Subscription::new(&session, &keys.plan(), Rejections::default())
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let common = node_flags(&scenario, &fleet, &endpoint);
    let mut args = vec!["--data", &record, "--history-forecast"];
    args.extend(common);
    let _planner = Processes(vec![spawn("amod-deepc", &args)]);
    let token = keys.all_alive(amod_proto::keys::Role::Deepc);
    match amod_bus::wait_alive(&session, &token, Duration::from_secs(30)).await {
        Ok(true) => {}
        other => panic!("amod-deepc --data B.json did not come up: {other:?}"),
    }
    // Four upper steps of reports, from the recorded steps themselves: the
    // plan for step 3 is DeePC's first (T_ini = 2).
    let epoch = amod_bus::new_epoch();
    let mut last = None;
    for (k, step) in data.steps[40..44].iter().enumerate() {
        let upper_step = k as u64 + 1;
        let tick = Tick {
            seq: 1 + 20 * upper_step,
            sim_time_ms: upper_step * 600_000,
            lower_due: true,
            upper_due: true,
            upper_step,
            run_seed: 7,
            lockstep: true,
            warmup: false,
            epoch,
            last: false,
        };
        amod_bus::put(&session, &keys.clock(), &tick)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        for region in 0..5u32 {
            let i = region as usize;
            let report = RegionReport {
                step: upper_step,
                region,
                empty_vehicles: step.e[i] as u32,
                requests_from: step.w_o[i] as u32,
                requests_to: step.w_d[i] as u32,
                answered: step.y[i] as u32,
                epoch,
            };
            amod_bus::put(&session, &keys.region_report(region), &report)
                .await
                .unwrap_or_else(|e| panic!("{e}"));
        }
        let plan = tokio::time::timeout(Duration::from_secs(30), plans.recv())
            .await
            .unwrap_or_else(|_| panic!("no plan for step {}", upper_step + 1))
            .unwrap_or_else(|| panic!("the session closed"));
        assert_eq!(plan.message.step, upper_step + 1);
        last = Some(plan.message);
    }
    let plan = last.unwrap_or_else(|| panic!("no plan"));
    assert!(plan.is_usable(), "DeePC's first plan: {plan:?}");
    assert!(plan.objective != 0.0, "{plan:?}");
    let _ = session.close().await;
}
