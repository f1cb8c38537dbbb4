//! The upper-layer node's logic without Zenoh and without timing
//! (`Planner`): a step is planned once every region reported, in order;
//! partial steps, stale reports and lost forecasts.

use amod_bus::Rejections;
use amod_deepc::{Action, Notice, Planner, PlannerConfig, PlannerMode, Window};
use amod_proto::v1::{RegionReport, SolverStatus, Tick, TransferPlan};

mod common;

const R: usize = 2;

fn config() -> PlannerConfig {
    PlannerConfig {
        fleet: "unit".into(),
        regions: R,
        scenario: "unit".into(),
        step_s: 600.0,
        mode: PlannerMode::Random,
        warmup_only: false,
        wall_clock: None,
        record: None,
    }
}

fn tick(step: u64, lockstep: bool) -> Tick {
    common::upper_tick(step, lockstep)
}

fn report(step: u64, region: u32) -> RegionReport {
    common::report(step, region, 10 + region)
}

fn plans(actions: &[Action]) -> Vec<&TransferPlan> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Publish(p) => Some(p),
            _ => None,
        })
        .collect()
}

#[test]
fn a_step_is_planned_once_every_region_reported() {
    let mut planner = Planner::new(config(), Window::default(), Rejections::default());
    assert!(plans(&planner.on_tick(&tick(1, true))).is_empty());
    assert!(plans(&planner.on_report(Some(1), report(1, 1))).is_empty());
    let actions = planner.on_report(Some(0), report(1, 0));
    let plan = plans(&actions);
    assert_eq!(plan.len(), 1);
    assert_eq!(plan[0].step, 2, "the plan is for the next step");
    assert_eq!(plan[0].status, SolverStatus::Solved as i32);
    // A random plan's u is θ · e row-wise, and its transfers are floor(u).
    for i in 0..R {
        let e = (10 + i) as f64;
        for j in 0..R {
            let k = i * R + j;
            assert!((plan[0].optimum[k] - plan[0].ratios[k] * e).abs() < 1e-12);
            assert_eq!(plan[0].transfers[k], (plan[0].optimum[k] + 1e-9).floor());
        }
    }
    let output = planner.output();
    assert_eq!(output.data.steps.len(), 1);
    assert_eq!(output.data.steps[0].e, vec![10.0, 11.0]);
}

#[test]
fn stale_and_mismatched_reports_change_nothing() {
    let mut planner = Planner::new(config(), Window::default(), Rejections::default());
    planner.on_tick(&tick(1, true));
    planner.on_report(Some(0), report(1, 0));
    planner.on_report(Some(1), report(1, 1));
    // Step 1 is over: its reports again are ignored.
    assert!(planner.on_report(Some(0), report(1, 0)).is_empty());
    // A report on another region's key, or of a region the city lacks.
    assert!(planner.on_report(Some(1), report(2, 0)).is_empty());
    assert!(planner.on_report(Some(5), report(2, 5)).is_empty());
    let output = planner.output();
    assert_eq!(output.plans, 1);
    assert_eq!(output.rejected.values().sum::<u64>(), 2);
}

/// A partial step waits for its last report until a later step is
/// complete, then it is given up and said so: live, the report was lost; in
/// lockstep, the fleet went on without the plan (a region node restarted
/// within the step does not report it), and waiting for good would stall
/// every later plan without a word (issue 15).
#[test]
fn a_partial_step_is_given_up_once_a_later_one_is_complete() {
    for lockstep in [true, false] {
        let mut planner = Planner::new(config(), Window::default(), Rejections::default());
        planner.on_tick(&tick(1, lockstep));
        let actions = planner.on_report(Some(0), report(1, 0));
        assert!(actions.is_empty(), "step 1 waits for region 1");
        // Region 1's report of step 1 never comes; step 2 comes whole.
        planner.on_tick(&tick(2, lockstep));
        planner.on_report(Some(0), report(2, 0));
        let actions = planner.on_report(Some(1), report(2, 1));
        let steps: Vec<u64> = plans(&actions).iter().map(|p| p.step).collect();
        assert_eq!(steps, [3], "step 1 is given up, step 2 planned");
        assert!(actions.contains(&Action::Warn(Notice::ReportsMissing {
            step: 1,
            missing: vec![1]
        })));
        assert_eq!(planner.output().steps_lost, 1);
        // Its report, late, changes nothing.
        assert!(planner.on_report(Some(1), report(1, 1)).is_empty());
    }
}

#[test]
fn a_resumed_planner_ignores_the_steps_it_already_took() {
    let window = Window {
        fleet: "unit".into(),
        last_step: 4,
        ..Window::default()
    };
    let mut planner = Planner::new(config(), window, Rejections::default());
    planner.on_tick(&tick(4, true));
    planner.on_report(Some(0), report(4, 0));
    assert!(plans(&planner.on_report(Some(1), report(4, 1))).is_empty());
    planner.on_tick(&tick(5, true));
    planner.on_report(Some(0), report(5, 0));
    let actions = planner.on_report(Some(1), report(5, 1));
    assert_eq!(
        plans(&actions).iter().map(|p| p.step).collect::<Vec<_>>(),
        [6]
    );
}

/// docs/deepc.md: the first step of a run has no plan and is recorded as
/// step 1 with `u = diag(e)`, `e` its end counts; the next step records
/// the plan made at the end of step 1 and the `e` it was formed from.
#[test]
fn the_first_step_is_recorded_with_everybody_staying() {
    let mut planner = Planner::new(config(), Window::default(), Rejections::default());
    let mut plan = Vec::new();
    for step in 1..=2 {
        planner.on_tick(&tick(step, true));
        for region in 0..R as u32 {
            let actions = planner.on_report(Some(region), report(step, region));
            plan.extend(plans(&actions).into_iter().cloned());
        }
    }
    let steps = &planner.recorded().steps;
    assert_eq!(steps.iter().map(|s| s.step).collect::<Vec<_>>(), [1, 2]);
    let e: Vec<f64> = (0..R).map(|i| (10 + i) as f64).collect();
    assert_eq!(steps[0].e, e);
    let diagonal: Vec<f64> = (0..R * R)
        .map(|k| if k / R == k % R { e[k / R] } else { 0.0 })
        .collect();
    assert_eq!(steps[0].u, diagonal, "nobody was sent anywhere");
    assert_eq!(
        steps[1].u, plan[0].optimum,
        "step 2 records the plan for it"
    );
    assert_eq!(steps[1].e, e, "formed from the counts at the end of step 1");
}
