//! A restarted DeePC node resumes from its saved window: with the window on
//! file it ignores reports of steps it has already taken and plans the next
//! step at once (no T_ini steps of waiting), and it keeps the file current.

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Rejections, Shutdown, Subscription, ZenohArgs};
use amod_deepc::data::Step;
use amod_deepc::{Action, DeepcSettings, Notice, Planner, PlannerConfig, PlannerMode, Window};
use amod_deepc_core::{Dims, Model, Sample, Weights};
use amod_proto::Keys;
use amod_proto::v1::{DemandForecast, RegionReport, SolverStatus, Tick, TransferPlan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

const R: usize = 2;

fn steps(n: usize) -> Vec<Step> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    (0..n)
        .map(|k| {
            let total = rng.random_range(10..40);
            let (mut w_o, mut w_d) = (vec![0.0; R], vec![0.0; R]);
            for _ in 0..total {
                w_o[rng.random_range(0..R)] += 1.0;
                w_d[rng.random_range(0..R)] += 1.0;
            }
            let e: Vec<f64> = (0..R)
                .map(|_| rng.random_range(5.0f64..30.0).round())
                .collect();
            let mut u = vec![0.0; R * R];
            for i in 0..R {
                let stay = rng.random_range(0.6..1.0);
                u[i * R + i] = e[i] * stay;
                u[i * R + 1 - i] = e[i] * (1.0 - stay);
            }
            let y = (0..R)
                .map(|i| (w_o[i] * rng.random_range(0.5f64..1.0)).round())
                .collect();
            Step {
                step: k as u64 + 1,
                u,
                w_o,
                w_d,
                y,
                e,
            }
        })
        .collect()
}

/// DeePC settings (T_ini = 4, N = 3) with a model built from `data`.
fn settings(data: &[Step], window_file: Option<std::path::PathBuf>) -> DeepcSettings {
    let samples: Vec<Sample> = data.iter().map(Step::sample).collect();
    let dims = Dims {
        regions: R,
        t_ini: 4,
        horizon: 3,
    };
    let weights = Weights {
        alpha: 150.0,
        q: vec![0.4, 0.6],
        r: vec![0.0, 2.0, 3.0, 0.0],
        lambda_g: 1000.0,
        lambda_y: 0.01,
    };
    let model = match Model::new(&samples, dims, weights) {
        Ok(m) => Arc::new(m),
        Err(e) => panic!("{e}"),
    };
    DeepcSettings {
        model,
        t_ini: 4,
        horizon: 3,
        time_limit_s: 10.0,
        window_file,
        forecast: amod_deepc::ForecastSource::Published,
        solver: amod_deepc::DualSolver::Clarabel,
        instances_file: None,
    }
}

/// The plan the node publishes after a window saved at step 10 and the
/// reports of step 11, the tick ending step 11 carrying `warmup`.
async fn plan_after_resume(warmup: bool) -> (TransferPlan, Window, u64) {
    let data = steps(300);
    let fleet = format!("resume-{}-{warmup}", std::process::id());
    let file =
        std::env::temp_dir().join(format!("amod-window-{}-{warmup}.json", std::process::id()));
    // The window a previous life of the node left: steps 7..=10 taken.
    let saved = Window {
        epoch: common::epoch(),
        fleet: fleet.clone(),
        last_step: 10,
        past: data[100..104].to_vec(),
        next_u: Some((data[104].u.clone(), data[104].e.clone())),
    };
    if let Err(e) = std::fs::write(&file, serde_json::to_string(&saved).unwrap_or_default()) {
        panic!("{e}");
    }
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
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
        mode: PlannerMode::Deepc(settings(&data, Some(file.clone()))),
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
    let report = |step: u64, region: u32, s: &Step| RegionReport {
        epoch: common::epoch(),
        step,
        region,
        empty_vehicles: s.e[region as usize] as u32,
        requests_from: s.w_o[region as usize] as u32,
        requests_to: s.w_d[region as usize] as u32,
        answered: s.y[region as usize] as u32,
    };
    // A report of a step already taken: ignored.
    for region in 0..R as u32 {
        let _ = amod_bus::put(
            &session,
            &keys.region_report(region),
            &report(9, region, &data[104]),
        )
        .await;
    }
    let next = &data[105..108];
    let forecast = DemandForecast {
        epoch: common::epoch(),
        step: 12,
        regions: R as u32,
        horizon: 3,
        requests_from: next.iter().flat_map(|s| s.w_o.clone()).collect(),
        requests_to: next.iter().flat_map(|s| s.w_d.clone()).collect(),
    };
    let _ = amod_bus::put(&session, &keys.forecast(), &forecast).await;
    let tick = Tick {
        epoch: common::epoch(),
        last: false,
        seq: 220,
        sim_time_ms: 11 * 600_000,
        lower_due: true,
        upper_due: true,
        upper_step: 11,
        run_seed: SEED,
        lockstep: true,
        warmup,
    };
    let _ = amod_bus::put(&session, &keys.clock(), &tick).await;
    for region in 0..R as u32 {
        let _ = amod_bus::put(
            &session,
            &keys.region_report(region),
            &report(11, region, &data[104]),
        )
        .await;
    }
    let plan = match tokio::time::timeout(Duration::from_secs(10), plans.recv()).await {
        Ok(Some(p)) => p.message,
        other => panic!("no plan: {other:?}"),
    };
    trigger.trigger();
    let output = match node.await {
        Ok(Ok(o)) => o,
        other => panic!("{other:?}"),
    };
    let after: Window = match std::fs::read_to_string(&file)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
    {
        Some(w) => w,
        None => panic!("the window file is gone"),
    };
    let _ = std::fs::remove_file(&file);
    let _ = session.close().await;
    (plan, after, output.plans)
}

const SEED: u64 = 7;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restarted_node_resumes_from_its_window() {
    let (plan, after, plans) = plan_after_resume(false).await;
    // The first plan is for step 12, solved: the window was full from the file.
    assert_eq!(plan.step, 12);
    assert_eq!(plan.status, SolverStatus::Solved as i32);
    assert_eq!(plans, 1);
    assert_eq!(after.last_step, 11);
    assert_eq!(after.past.len(), 4);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn during_a_warmup_a_deepc_node_plans_random_ratios_and_keeps_its_past() {
    let (plan, after, _) = plan_after_resume(true).await;
    let mut rng = amod_city::rng::stream(SEED, "random-plan/12");
    let expected = amod_deepc::random_ratios(&mut rng, R);
    assert_eq!(plan.step, 12);
    assert_eq!(plan.ratios, expected, "the data-collection ratios");
    // The past stays, T_ini steps long, for the first DeePC plan after the warm-up.
    assert_eq!(after.last_step, 11);
    assert_eq!(after.past.len(), 4);
    // u = θ · e_11 row-wise, e_11 from the reports of step 11.
    let e = &steps(300)[104].e;
    for (k, u) in plan.optimum.iter().enumerate() {
        assert!((u - expected[k] * e[k / R]).abs() < 1e-9, "u[{k}] = {u}");
    }
}

/// Without Zenoh: the planner in DeePC mode waits for the forecast of the
/// next steps in lockstep; in live mode a forecast that never comes gives
/// a failed plan (everybody stays) once a later step is whole.
#[test]
fn a_lost_forecast_gives_a_failed_plan_once_a_later_step_is_complete() {
    let data = steps(300);
    let config = |fleet: &str| PlannerConfig {
        fleet: fleet.into(),
        regions: R,
        scenario: "test".into(),
        step_s: 600.0,
        mode: PlannerMode::Deepc(settings(&data, None)),
        warmup_only: false,
        wall_clock: None,
        record: None,
    };
    let report = |step: u64, region: u32| common::report(step, region, 10);
    let tick = common::upper_tick;
    let plans = |actions: Vec<Action>| -> Vec<TransferPlan> {
        actions
            .into_iter()
            .filter_map(|a| match a {
                Action::Publish(p) => Some(p),
                _ => None,
            })
            .collect()
    };
    let window = window_after_step_10(&data);
    for lockstep in [true, false] {
        let mut planner = Planner::new(config("unit"), window.clone(), Rejections::default());
        planner.on_tick(&tick(11, lockstep));
        planner.on_report(Some(0), report(11, 0));
        let out = plans(planner.on_report(Some(1), report(11, 1)));
        assert!(out.is_empty(), "waits for the forecast of step 12");
        // Step 12 comes whole; the forecast of step 12 never does.
        planner.on_tick(&tick(12, lockstep));
        planner.on_report(Some(0), report(12, 0));
        // Once step 12 is complete (live: the forecast was lost; lockstep:
        // the fleet went on without the plan), step 11 goes on without it.
        let out = plans(planner.on_report(Some(1), report(12, 1)));
        assert_eq!(out.len(), 1, "goes on without it (lockstep {lockstep})");
        assert_eq!(out[0].step, 12);
        assert_eq!(out[0].status, SolverStatus::Failed as i32);
        assert!(
            out[0]
                .transfers
                .iter()
                .enumerate()
                .all(|(k, &t)| k / R == k % R || t == 0.0)
        );
    }
}

fn planner_config(data: &[Step], forecast: amod_deepc::ForecastSource) -> PlannerConfig {
    PlannerConfig {
        fleet: "unit".into(),
        regions: R,
        scenario: "test".into(),
        step_s: 600.0,
        mode: PlannerMode::Deepc(DeepcSettings {
            forecast,
            ..settings(data, None)
        }),
        warmup_only: false,
        wall_clock: None,
        record: None,
    }
}

/// A window saved after step 10: steps 101..=104 of `data` as the past,
/// step 105's plan as the one in force.
fn window_after_step_10(data: &[Step]) -> Window {
    Window {
        epoch: common::epoch(),
        fleet: "unit".into(),
        last_step: 10,
        past: data[100..104].to_vec(),
        next_u: Some((data[104].u.clone(), data[104].e.clone())),
    }
}

fn notices(actions: &[Action]) -> Vec<Notice> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Warn(n) => Some(n.clone()),
            _ => None,
        })
        .collect()
}

/// A forecast numbered by the tick's upper step (one too low) used to stall
/// a lockstep run for good without a word (issue 15, defect 2): the node
/// now says which forecast it waits for, gives the wait up, and plans that
/// step without one (nobody moves), so the run goes on.
#[test]
fn a_forecast_one_step_off_is_named_and_its_wait_given_up() {
    let data = steps(300);
    let config = planner_config(&data, amod_deepc::ForecastSource::Published);
    let window = window_after_step_10(&data);
    let mut planner = Planner::new(config, window, Rejections::default());
    // The forecast of the integrator: numbered 11, the tick's upper_step.
    let off_by_one = DemandForecast {
        epoch: common::epoch(),
        step: 11,
        regions: R as u32,
        horizon: 3,
        requests_from: vec![5.0; 3 * R],
        requests_to: vec![5.0; 3 * R],
    };
    planner.on_forecast(off_by_one);
    planner.on_tick(&common::upper_tick(11, true));
    planner.on_report(Some(0), common::report(11, 0, 10));
    let actions = planner.on_report(Some(1), common::report(11, 1, 10));
    assert!(
        actions.is_empty(),
        "the plan waits for the forecast of step 12"
    );
    assert_eq!(planner.awaiting_forecast(), Some(12));
    planner.give_up_forecast(12);
    let actions = planner.next_actions().unwrap_or_default();
    let said = notices(&actions);
    assert_eq!(
        said,
        [Notice::ForecastMissing {
            step: 12,
            held: vec![11]
        }]
    );
    let text = said[0].to_string();
    assert!(text.contains("upper_step + 1"), "{text}");
    assert!(text.contains("--history-forecast"), "{text}");
    let plan = actions
        .iter()
        .find_map(|a| match a {
            Action::Publish(p) => Some(p),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no plan in {actions:?}"));
    assert_eq!((plan.step, plan.status), (12, SolverStatus::Failed as i32));
    assert_eq!(
        planner.awaiting_forecast(),
        None,
        "nothing left to wait for"
    );
}

/// A run without warm-up: DeePC has no past, and every plan failed without
/// a word (issue 15, defect 3). It now says once what it lacks, and plans
/// as soon as T_ini steps are recorded.
#[test]
fn a_run_without_warm_up_is_told_what_deepc_lacks() {
    let data = steps(300);
    let config = planner_config(&data, amod_deepc::ForecastSource::History);
    let mut planner = Planner::new(config, Window::default(), Rejections::default());
    let mut said = Vec::new();
    let mut statuses = Vec::new();
    for step in 1..=6 {
        planner.on_tick(&common::upper_tick(step, true));
        planner.on_report(Some(0), common::report(step, 0, 10));
        let actions = planner.on_report(Some(1), common::report(step, 1, 12));
        said.extend(notices(&actions));
        statuses.extend(actions.iter().filter_map(|a| match a {
            Action::Publish(p) => Some(p.status),
            _ => None,
        }));
    }
    assert_eq!(
        said,
        [Notice::PastTooShort {
            step: 2,
            have: 1,
            need: 4
        }],
        "said once, at the first plan"
    );
    assert!(said[0].to_string().contains("Tick.warmup"), "{}", said[0]);
    let failed = SolverStatus::Failed as i32;
    assert_eq!(statuses[..3], [failed; 3], "steps 2..=4: no past yet");
    assert!(
        statuses[3..].iter().all(|&s| s != failed),
        "planned once T_ini steps are recorded: {statuses:?}"
    );
}

/// With an instance record asked for, every DeePC step also hands out the
/// instance it solved, and that instance alone gives the published plan.
#[test]
fn a_recorded_instance_reproduces_its_plan() {
    let data = steps(300);
    let mut deepc = settings(&data, None);
    deepc.instances_file = Some(std::env::temp_dir().join("never-written-by-the-planner.jsonl"));
    let model = deepc.model.clone();
    let config = PlannerConfig {
        fleet: "unit".into(),
        regions: R,
        scenario: "test".into(),
        step_s: 600.0,
        mode: PlannerMode::Deepc(deepc),
        warmup_only: false,
        wall_clock: None,
        record: None,
    };
    let window = window_after_step_10(&data);
    let mut planner = Planner::new(config, window, Rejections::default());
    let next = &data[105..108];
    planner.on_forecast(DemandForecast {
        epoch: common::epoch(),
        step: 12,
        regions: R as u32,
        horizon: 3,
        requests_from: next.iter().flat_map(|s| s.w_o.clone()).collect(),
        requests_to: next.iter().flat_map(|s| s.w_d.clone()).collect(),
    });
    planner.on_tick(&common::upper_tick(11, true));
    planner.on_report(Some(0), common::report(11, 0, 10));
    let actions = planner.on_report(Some(1), common::report(11, 1, 10));
    let plan = actions.iter().find_map(|a| match a {
        Action::Publish(p) => Some(p.clone()),
        _ => None,
    });
    let instance = actions.iter().find_map(|a| match a {
        Action::RecordInstance(i) => Some(i.clone()),
        _ => None,
    });
    let (Some(plan), Some(instance)) = (plan, instance) else {
        panic!("a plan and its instance: {actions:?}");
    };
    assert_eq!(plan.status, SolverStatus::Solved as i32);
    assert_eq!(instance.step, 12);
    assert_eq!(instance.past.len(), 4);
    assert_eq!(instance.past.last().map(|s| s.step), Some(11));
    assert_eq!(instance.empty, vec![10.0; R]);
    let online = amod_deepc_core::Online {
        past: instance.past.iter().map(Step::sample).collect(),
        forecast: (0..3)
            .map(|i| {
                (
                    instance.requests_from[i * R..(i + 1) * R].to_vec(),
                    instance.requests_to[i * R..(i + 1) * R].to_vec(),
                )
            })
            .collect(),
        empty: instance.empty.clone(),
    };
    let again = model.solve(&online, 10.0);
    assert_eq!(again.optimum[0], plan.optimum);
    assert_eq!(again.ratios, plan.ratios);
    // The plan carries the objective at its optimum.
    assert_eq!(plan.objective, again.objective);
    assert!(plan.objective != 0.0);
}
