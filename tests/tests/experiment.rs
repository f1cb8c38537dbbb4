//! A shortened `amod-sim experiment` end to end: the built-in city with two
//! regions, test-size hyperparameters (T_d = 80, T_ini = 3, N = 2, a 30-min
//! window), one seed; every run's nodes are on a Zenoh session of their own,
//! linked to the fleet's over loopback TCP.

use std::sync::Arc;

use amod_bus::Shutdown;
use amod_city::{City, Scenario};
use amod_tests::workspace_file;
use sim_driver::experiment::{self, ExperimentConfig, ROWS};

fn short_scenario() -> Scenario {
    let text = std::fs::read_to_string(workspace_file("scenarios/builtin.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let text = text
        .replace("count = 5", "count = 2")
        .replace(
            "phi_o = [0.06, 0.35, 0.22, 0.29, 0.08]",
            "phi_o = [0.4, 0.6]",
        )
        .replace(
            "phi_d = [0.16, 0.28, 0.17, 0.27, 0.12]",
            "phi_d = [0.55, 0.45]",
        );
    let text = format!(
        "{text}\n[time]\nwarmup_s = 1800.0\nwindow_s = 1800.0\n\n[upper]\nt_d = 80\nt_ini = 3\nhorizon = 2\n"
    );
    Scenario::from_toml(&text, std::path::Path::new("short-experiment.toml"))
        .unwrap_or_else(|e| panic!("{e}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_experiment_writes_the_table_of_all_six_rows() {
    let scenario = short_scenario();
    let mut framed = scenario.clone();
    sim_driver::collect::frame(&mut framed, scenario.upper.t_d);
    let collection_city = match City::load(&framed, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let (_trigger, shutdown) = Shutdown::new();
    let data = match sim_driver::collect::collect(
        collection_city,
        7,
        scenario.upper.t_d,
        shutdown.clone(),
        &mut |_, _| {},
    )
    .await
    {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let city = match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let deepc =
        sim_driver::collect::deepc_settings(&city, &data, 150.0).unwrap_or_else(|e| panic!("{e}"));
    let scratch = tempfile::Builder::new()
        .prefix("amod-experiment-")
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot make a scratch directory: {e}"));
    let out = scratch.path().join("out");
    let deepc_alpha0 = match sim_driver::collect::deepc_settings(&city, &data, 0.0) {
        Ok(d) => Some(d),
        Err(e) => panic!("{e}"),
    };
    let config = ExperimentConfig {
        seeds: vec![3],
        jobs: 2,
        deepc,
        deepc_alpha0,
        // Every message of every run crosses loopback TCP.
        link: experiment::Link::LoopbackTcp,
    };
    let mut finished = 0;
    let results = match experiment::run_all(&city, &config, shutdown, &mut |_, _, _, _, _| {
        finished += 1;
    })
    .await
    {
        Ok(o) => o,
        Err(e) => panic!("{e}"),
    };
    let outcomes = &results.outcomes;
    assert_eq!(finished, ROWS.len() + 1, "six rows and the α = 0 run");
    assert!(results.alpha0.is_some());
    assert_eq!(outcomes.len(), ROWS.len());
    let report = |key: &str| match outcomes.iter().find(|o| ROWS[o.row].key == key) {
        Some(o) => o.report.clone(),
        None => panic!("no row {key}"),
    };
    for o in outcomes {
        assert_eq!(o.report.rejected_messages, 0, "{}", ROWS[o.row].label);
        assert!(o.report.summary.requests > 0);
    }
    // Same requests for every row at the seed; the larger fleet is 1.5×.
    let requests = report("none").summary.requests;
    assert!(
        outcomes
            .iter()
            .all(|o| o.report.summary.requests == requests)
    );
    assert_eq!(report("none-x1.5").vehicles, 450);
    // The controllers act: LP and coverage drive empty vehicles, DeePC plans.
    assert!(report("lp").summary.rebalancing_km > 0.0);
    assert!(report("lower").summary.rebalancing_km > report("none").summary.rebalancing_km);
    for key in ["upper", "upper+lower"] {
        let sum_u = report(key).sum_u.unwrap_or_default();
        let total: f64 = sum_u.iter().flatten().sum();
        assert!(total > 0.0, "{key}: Σ u = {total}");
        // The plans' latency is measured over the window's steps.
        let latency = report(key).plan_latency_ms;
        assert!(
            latency.is_some_and(|l| l.median > 0.0 && l.median <= l.max),
            "{key}: plan latency {latency:?}"
        );
    }
    assert!(report("lower").plan_latency_ms.is_none(), "no upper layer");
    // More vehicles, same requests: no fewer answered.
    assert!(report("none-x1.5").summary.answered >= report("none").summary.answered);

    let summary = experiment::write_tables(&out, &city.scenario.name, outcomes)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary.len(), ROWS.len());
    let table = std::fs::read_to_string(out.join("table.md")).unwrap_or_default();
    for row in &ROWS {
        assert!(table.contains(row.label), "table.md lacks {}", row.label);
    }
    assert!(table.contains("By answer rate, ours:"));
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap_or_default();
    assert_eq!(csv.lines().count(), 1 + ROWS.len() * 4, "{csv}");
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap_or_default();
    assert_eq!(runs.lines().count(), 1 + ROWS.len());
    if let Err(e) = sim_driver::figures::experiment_figures(&out, &city, &results) {
        panic!("{e}");
    }
    for figure in sim_driver::figures::EXPERIMENT_FIGURES {
        let bytes = std::fs::read(out.join(figure)).unwrap_or_default();
        assert!(bytes.starts_with(b"\x89PNG"), "{figure} is not a PNG");
    }
}
