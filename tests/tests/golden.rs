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

#[test]
fn a_clockless_run_starts_at_the_golden_boundary() {
    let file = golden("ticks.json");
    let cases = file["boundaries"]["cases"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert!(cases.len() >= 5, "the golden file holds its boundaries");
    for case in cases {
        let per = case[0].as_u64().unwrap_or(0);
        let rule = TickRule::with_ticks_per_upper(per).unwrap_or_else(|| panic!("{case}"));
        let (now, first) = (case[1].as_u64().unwrap_or(0), case[2].as_u64().unwrap_or(0));
        assert_eq!(rule.next_boundary_after(now), first, "{case}");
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

fn line_city(edge_times_s: &[f64]) -> std::sync::Arc<amod_city::City> {
    amod_city::builtin::line_city(edge_times_s)
        .map(std::sync::Arc::new)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .map(|list| list.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

#[test]
fn the_simulator_matches_the_golden_pools() {
    use amod_sim_core::{RequestEventKind, SimParams, Simulator};
    let file = golden("matching.json");
    let params = SimParams {
        step_s: number(&file, "step_s"),
        pool_s: number(&file, "pool_s"),
        max_wait_s: number(&file, "max_wait_s"),
        window: (0.0, 10_000.0),
        sample_s: 60.0,
    };
    let now_s = number(&file, "now_s");
    let cases = file["cases"].as_array().cloned().unwrap_or_default();
    assert!(cases.len() >= 5, "the golden file holds its cases");
    for case in &cases {
        let name = &case["name"];
        let city = line_city(&numbers(&case["edge_times_s"]));
        let fleet: Vec<u32> = numbers(&case["vehicles"])
            .iter()
            .map(|&n| n as u32)
            .collect();
        let rows = case["requests"].as_array().cloned().unwrap_or_default();
        let ids: Vec<u64> = rows.iter().map(|r| r[0].as_u64().unwrap_or(0)).collect();
        let requests = rows
            .iter()
            .map(|r| amod_city::demand::Request {
                id: r[0].as_u64().unwrap_or(0),
                issue_s: r[1].as_f64().unwrap_or(f64::NAN),
                origin: r[2].as_u64().unwrap_or(0) as u32,
                destination: r[3].as_u64().unwrap_or(0) as u32,
            })
            .collect();
        let mut sim = Simulator::new(city, params.clone(), requests, &fleet);
        sim.advance_to(now_s);
        let mut matched: Vec<(u64, u64)> = sim
            .drain_events()
            .iter()
            .filter(|e| e.kind == RequestEventKind::Matched)
            .map(|e| (ids[e.request], e.vehicle.unwrap_or(usize::MAX) as u64))
            .collect();
        matched.sort_unstable();
        let expected: Vec<(u64, u64)> = case["matched"]
            .as_array()
            .cloned()
            .unwrap_or_default()
            .iter()
            .map(|m| (m[0].as_u64().unwrap_or(0), m[1].as_u64().unwrap_or(0)))
            .collect();
        assert_eq!(matched, expected, "{name}");
        let waiting: Vec<u64> = (0..ids.len())
            .filter(|&r| {
                let (matched, _, cancelled) = sim.request_outcome(r);
                matched.is_none() && cancelled.is_none()
            })
            .map(|r| ids[r])
            .collect();
        let expected: Vec<u64> = numbers(&case["waiting"])
            .iter()
            .map(|&n| n as u64)
            .collect();
        assert_eq!(waiting, expected, "{name}: waiting");
    }
}

#[test]
fn the_built_in_city_has_the_golden_travel_times() {
    let file = golden("paths.json");
    let path = amod_tests::workspace_file(file["scenario"].as_str().unwrap_or_default());
    let scenario = Scenario::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let city = amod_city::City::load(&scenario, None).unwrap_or_else(|e| panic!("{e}"));
    let pairs = file["pairs"].as_array().cloned().unwrap_or_default();
    assert!(pairs.len() >= 10, "the golden file holds its pairs");
    let index = |osm: &Value| {
        let osm = osm.as_u64().unwrap_or_default();
        city.network
            .index_of(osm)
            .unwrap_or_else(|| panic!("no node {osm} in the built-in city"))
    };
    for pair in pairs {
        let (from, to) = (index(&pair[0]), index(&pair[1]));
        let seconds = city.paths.time_s(from, to);
        // The golden value is an f32 written as a double. Within one f32
        // step: the city scales its all-pairs times to the offered load
        // after rounding them to f32 (`AllPairs::scale_times`), while the
        // exported edges carry the scaled times in f64, so a sum along a
        // path may round to the neighbouring f32 (one pair of the twelve).
        let golden = pair[2].as_f64().unwrap_or(f64::NAN) as f32;
        let steps =
            (i64::from(seconds.to_bits() as i32) - i64::from(golden.to_bits() as i32)).abs();
        assert!(steps <= 1, "{pair}: {seconds} s here");
        let mut nodes = vec![from];
        while let Some(&last) = nodes.last()
            && last != to
        {
            nodes.push(city.paths.next_hop(last, to));
        }
        assert_eq!(
            nodes.len() as u64,
            pair[3].as_u64().unwrap_or(0),
            "{pair}: nodes"
        );
    }
}

#[test]
fn the_fleet_forecasts_the_golden_counts() {
    use amod_sim_core::{SimParams, Simulator};
    let file = golden("forecast.json");
    let path = amod_tests::workspace_file(file["scenario"].as_str().unwrap_or_default());
    let scenario = Scenario::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let city = amod_city::City::load(&scenario, None).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(city.partition.count() as f64, number(&file, "regions"));
    assert_eq!(scenario.upper.horizon as f64, number(&file, "horizon"));
    assert_eq!(scenario.upper.step_s, number(&file, "upper_s"));
    // The golden requests name regions: each stands at its region's first node.
    let node_of = |region: u64| {
        let found = city
            .partition
            .region_of
            .iter()
            .position(|&r| u64::from(r) == region);
        found.unwrap_or_else(|| panic!("no node in region {region}")) as u32
    };
    let requests = file["requests"]
        .as_array()
        .cloned()
        .unwrap_or_default()
        .iter()
        .map(|r| amod_city::demand::Request {
            id: r[0].as_u64().unwrap_or(0),
            issue_s: r[1].as_f64().unwrap_or(f64::NAN),
            origin: node_of(r[2].as_u64().unwrap_or(0)),
            destination: node_of(r[3].as_u64().unwrap_or(0)),
        })
        .collect();
    let params = SimParams {
        step_s: 1.0,
        pool_s: 60.0,
        max_wait_s: 240.0,
        window: (0.0, 10_000.0),
        sample_s: 60.0,
    };
    let sim = Simulator::new(std::sync::Arc::new(city), params, requests, &[]);
    let first = number(&file, "first") as u64;
    let forecast = sim_driver::fleet::forecast::oracle_forecast(&sim, first);
    assert_eq!(forecast.step, first);
    assert_eq!(forecast.requests_from, numbers(&file["requests_from"]));
    assert_eq!(forecast.requests_to, numbers(&file["requests_to"]));
}
