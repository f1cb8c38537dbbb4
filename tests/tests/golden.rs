//! The golden files under `tests/golden/`, which the Python packages'
//! tests read too: Rust's one implementation of each rule must give them
//! exactly (clients/python/tests/test_ticks.py checks the Python side).

use amod_bus::WallClock;
use amod_city::Scenario;
use amod_proto::ticks::{TickRule, Timeline};
use serde_json::Value;
use sim_driver::export::TimingFile;

fn golden(name: &str) -> Value {
    let path = amod_tests::workspace_file(&format!("tests/golden/{name}"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn number(case: &Value, key: &str) -> f64 {
    case[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{}: no number {key}", case["name"]))
}

/// A scenario with the case's periods and warm-up, as the export sees it.
fn scenario_of(case: &Value) -> Scenario {
    let mut scenario = Scenario::default();
    scenario.lower.step_s = number(case, "t_l_s");
    scenario.upper.step_s = number(case, "t_u_s");
    scenario.time.warmup_s = number(case, "warmup_s");
    scenario
}

/// The timeline a case names, made as the fleet and the clocks make it.
fn timeline_of(case: &Value, scenario: &Scenario) -> Timeline {
    let rule = scenario.tick_rule();
    match case["timeline"].as_str() {
        Some("run") => Timeline::run(rule, scenario.warmup_ticks()),
        Some("wall") => Timeline::wall(rule),
        Some("starting_at") => Timeline::starting_at(rule, number(case, "first_seq") as u64),
        other => panic!("{}: unknown timeline {other:?}", case["name"]),
    }
}

#[test]
fn every_tick_of_the_golden_timelines_is_numbered_by_the_rule() {
    let file = golden("ticks.json");
    let cases = file["cases"].as_array().cloned().unwrap_or_default();
    assert!(cases.len() >= 5, "the golden file holds its cases");
    for case in &cases {
        let name = &case["name"];
        let scenario = scenario_of(case);
        let timeline = timeline_of(case, &scenario);
        let wall = WallClock::new(scenario.lower.step_s, scenario.upper.step_s, 1.0, 1)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        for row in case["ticks"].as_array().cloned().unwrap_or_default() {
            let seq = row[0].as_u64().unwrap_or_else(|| panic!("{name}: {row}"));
            let ends = row[1].as_u64().unwrap_or_default();
            let at = row[2].as_u64().unwrap_or_default();
            let warmup = row[3].as_bool().unwrap_or_default();
            let got = (
                timeline.upper_step_ended(seq).unwrap_or(0),
                timeline.upper_step_at(seq),
                timeline.is_warmup(seq),
            );
            assert_eq!(got, (ends, at, warmup), "{name}: tick {seq}");
            if case["timeline"] == "wall" {
                // The nodes' own clock: the same rule on its ticks.
                let tick = wall.tick(seq);
                assert_eq!(
                    (tick.upper_due, tick.upper_step),
                    (ends > 0, ends),
                    "{name}: {seq}"
                );
            }
        }
    }
}

/// What the Python packages build the rule from: `timing.json` as
/// `amod-sim export` writes it for the case's periods.
#[test]
fn the_exported_timing_gives_the_golden_excerpt() {
    let file = golden("ticks.json");
    for case in file["cases"].as_array().cloned().unwrap_or_default() {
        let scenario = scenario_of(&case);
        let rule = scenario.tick_rule();
        if case["timeline"] != "run" {
            let per = case["ticks_per_upper"].as_u64();
            assert_eq!(Some(rule.ticks_per_upper()), per, "{}", case["name"]);
            continue;
        }
        let timing =
            serde_json::to_value(TimingFile::new(&scenario)).unwrap_or_else(|e| panic!("{e}"));
        let excerpt = &case["timing"];
        for key in ["first_seq", "ticks_per_upper_step", "first_upper_due_seq"] {
            assert_eq!(
                timing["ticks"][key], excerpt["ticks"][key],
                "{}: ticks.{key}",
                case["name"]
            );
        }
        assert_eq!(timing["warmup"]["ticks"], excerpt["warmup"]["ticks"]);
        assert_eq!(
            TickRule::from_periods(scenario.lower.step_s, scenario.upper.step_s),
            Ok(rule)
        );
    }
}
