//! `amod-sim` end to end: the built-in city's report, and user errors
//! that must end with a message and a non-zero exit, never a panic.

use std::path::Path;
use std::process::{Command, Output};

fn amod_sim(args: &[&str]) -> Output {
    let output = Command::new(env!("CARGO_BIN_EXE_amod-sim"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        // A backtrace must not appear even when the environment asks for one.
        .env("RUST_BACKTRACE", "1")
        .env_remove("AMOD_DATA_DIR")
        .output();
    output.unwrap_or_else(|e| panic!("cannot run amod-sim: {e}"))
}

fn scenario(name: &str) -> String {
    format!("{}/../scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch directory for one test, removed when it is dropped.
fn scratch(test: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("amod-cli-{test}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot make a scratch directory: {e}"))
}

fn write(path: &Path, text: &str) {
    if let Err(e) = std::fs::write(path, text) {
        panic!("cannot write {}: {e}", path.display());
    }
}

/// `amod-sim network` on a scenario written to `scenario` whose network is
/// the GraphML file `graphml`, with `extra` lines in its `[network]` table.
fn network_of_graphml(scenario: &Path, graphml: &Path, extra: &str) -> Output {
    write(
        scenario,
        &format!(
            "[network]\nsource = \"graphml\"\ngraphml = {:?}\n{extra}",
            graphml.display().to_string()
        ),
    );
    amod_sim(&["network", "--scenario", &scenario.display().to_string()])
}

fn assert_user_error(output: &Output, expected: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "exit status {:?}", output.status);
    assert!(
        stderr.contains(expected),
        "stderr lacks {expected:?}:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "panic:\n{stderr}");
    assert!(
        !stderr.to_lowercase().contains("backtrace"),
        "backtrace:\n{stderr}"
    );
}

/// The JSON a successful command printed on stdout.
fn json_of(output: &Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap_or_else(|e| panic!("stdout is not JSON: {e}"))
}

fn number(json: &serde_json::Value, key: &str) -> f64 {
    json[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number `{key}` in {json}"))
}

fn vector(json: &serde_json::Value, key: &str) -> Vec<f64> {
    json[key]
        .as_array()
        .unwrap_or_else(|| panic!("no array `{key}`"))
        .iter()
        .filter_map(|x| x.as_f64())
        .collect()
}

#[test]
fn builtin_city_has_the_paper_size_shares_and_load() {
    let json = json_of(&amod_sim(&[
        "network",
        "--scenario",
        &scenario("builtin.toml"),
        "--json",
    ]));
    let nodes = number(&json, "nodes");
    assert!((1700.0..=2100.0).contains(&nodes), "{nodes} nodes");
    let paper_o = [0.06, 0.35, 0.22, 0.29, 0.08];
    let paper_d = [0.16, 0.28, 0.17, 0.27, 0.12];
    for (key, paper, tolerance) in [
        ("phi_o", paper_o, 0.005),
        ("phi_d", paper_d, 0.005),
        ("phi_o_sampled", paper_o, 0.03),
        ("phi_d_sampled", paper_d, 0.03),
    ] {
        let got = vector(&json, key);
        assert_eq!(got.len(), 5, "{key}");
        for (g, p) in got.iter().zip(paper) {
            assert!((g - p).abs() <= tolerance, "{key}: {got:?}");
        }
    }
    assert!((number(&json, "offered_load") - 0.8).abs() <= 0.03);
    let regions = json["regions"].as_array().map_or(0, |r| r.len());
    assert_eq!(regions, 5);
    let region_nodes: f64 = json["regions"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|r| r["nodes"].as_u64())
        .sum::<u64>() as f64;
    assert_eq!(region_nodes, nodes);
    let l = &json["l_km"];
    for i in 0..5 {
        assert_eq!(l[i][i].as_f64(), Some(0.0));
        for j in 0..5 {
            if i != j {
                assert!(l[i][j].as_f64().is_some_and(|x| x > 0.0));
            }
        }
    }
    assert_eq!(json["elbow"].as_array().map(|e| e.len()), Some(9));
}

#[test]
fn truncated_graphml_is_a_clear_error() {
    let scratch = scratch("truncated");
    let dir = scratch.path();
    let graphml = r#"<?xml version='1.0' encoding='utf-8'?>
<graphml xmlns="http://graphml.graphdrawing.org/xmlns">
  <key id="d0" for="node" attr.name="y" attr.type="string" />
  <key id="d1" for="node" attr.name="x" attr.type="string" />
  <graph edgedefault="directed">
    <node id="1"><data key="d0">22.5</data><data key="d1">114.0</data></node>
    <node id="2"><data key="d0">22.5</data><data key="d1">114.001</data></node>
    <edge source="1" target="2">
"#;
    let network = dir.join("cut.graphml");
    write(&network, graphml);
    let output = network_of_graphml(&dir.join("cut.toml"), &network, "");
    assert_user_error(&output, "truncated");
    assert_user_error(&output, "<edge source=\"1\" target=\"2\">");
}

#[test]
fn unknown_scenario_key_is_named() {
    let scratch = scratch("unknown-key");
    let dir = scratch.path();
    let scenario = dir.join("typo.toml");
    write(&scenario, "[fleet]\nvehicels = 300\n");
    let output = amod_sim(&["network", "--scenario", &scenario.display().to_string()]);
    assert_user_error(&output, "vehicels");
}

#[test]
fn relative_data_path_without_data_dir_says_what_to_do() {
    let output = amod_sim(&["network", "--scenario", &scenario("shenzhen-futian.toml")]);
    assert_user_error(&output, "AMOD_DATA_DIR");
}

#[test]
fn missing_scenario_file_is_a_clear_error() {
    let output = amod_sim(&["network", "--scenario", "/nonexistent/amod.toml"]);
    assert_user_error(&output, "/nonexistent/amod.toml");
}

#[test]
fn set_overrides_a_scenario_key_and_is_checked_like_the_file() {
    let four = [
        "network",
        "--scenario",
        &scenario("builtin.toml"),
        "--json",
        "--set",
        "regions.count=4",
        "--set",
        "regions.phi_o=[0.25, 0.25, 0.25, 0.25]",
        "--set",
        "regions.phi_d=[0.25, 0.25, 0.25, 0.25]",
    ];
    let json = json_of(&amod_sim(&four));
    assert_eq!(json["regions"].as_array().map(|r| r.len()), Some(4));
    assert_eq!(vector(&json, "phi_o").len(), 4);
    let builtin = scenario("builtin.toml");
    for (set, expected) in [
        ("fleet.vehicles=0", "fleet.vehicles"),
        ("demand.profil=trips", "profil"),
        ("regions.count=4", "regions.phi_o"),
    ] {
        let output = amod_sim(&["network", "--scenario", &builtin, "--set", set]);
        assert_user_error(&output, expected);
    }
    let output = amod_sim(&["network", "--scenario", &builtin, "--set", "fleet"]);
    assert_user_error(&output, "KEY=VALUE");
}

/// Mistakes found only after a run would lose its results: they are refused
/// before anything runs.
#[test]
fn a_bad_out_path_or_endpoint_is_refused_before_the_run() {
    let builtin = scenario("builtin.toml");
    let scratch = scratch("bad-out");
    let file = scratch.path().join("a-file");
    write(&file, "");
    let inside_a_file = file.join("series").display().to_string();
    let none = ["run", "--scenario", &builtin, "--policy", "none"];
    let collect = ["collect", "--scenario", &builtin, "--steps", "5"];
    for (command, flags, expected) in [
        (&none, ["--out", &inside_a_file], "--out"),
        (
            &collect,
            ["--out", "/nonexistent/amod/data.json"],
            "/nonexistent/amod does not exist",
        ),
        (
            &none,
            ["--connect", "tcp/999.1.1.1:7447"],
            "tcp/999.1.1.1:7447",
        ),
    ] {
        let args: Vec<&str> = command.iter().copied().chain(flags).collect();
        assert_user_error(&amod_sim(&args), expected);
    }
}

#[test]
fn absurd_scenario_values_are_refused_with_their_key() {
    let builtin = scenario("builtin.toml");
    for (set, key) in [
        ("fleet.vehicles=1000000000000", "fleet.vehicles"),
        ("demand.requests_per_hour=1e12", "demand.requests_per_hour"),
        ("time.window_s=1e13", "time.window_s"),
        ("upper.step_s=1e12", "upper.step_s"),
        ("upper.t_d=1000000000", "upper.t_d"),
    ] {
        let output = amod_sim(&["network", "--scenario", &builtin, "--set", set]);
        assert_user_error(&output, key);
    }
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// `--export DIR` writes the city for an outside simulator; our own importer
/// reads its network.graphml back as the same network, with the same travel
/// times (no speed model, no recalibration), and regions.json and
/// timing.json agree with the city.
#[test]
fn exported_city_reimports_as_the_same_network() {
    use amod_city::scenario::NetworkSource;
    use amod_city::{City, Scenario};

    let scratch = scratch("export");
    let dir = scratch.path();
    // Not there yet: created.
    let out = dir.join("city");
    let output = amod_sim(&[
        "network",
        "--scenario",
        &scenario("builtin.toml"),
        "--export",
        &out.display().to_string(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let builtin = Scenario::read(Path::new(&scenario("builtin.toml")))
        .unwrap_or_else(|e| panic!("builtin.toml: {e}"));
    let city = City::load(&builtin, None).unwrap_or_else(|e| panic!("builtin city: {e}"));

    // The same scenario on the exported file, without the calibration
    // (the times already carry it).
    let graphml = out.join("network.graphml");
    let mut exported = builtin.clone();
    exported.network.source = NetworkSource::Graphml;
    exported.network.graphml = Some(graphml.clone());
    exported.network.offered_load = None;
    let again = City::load(&exported, None).unwrap_or_else(|e| panic!("reimport: {e}"));
    assert!(again.network.fixed_travel_times());
    assert!(!city.network.fixed_travel_times());
    let ids = |c: &City| {
        c.network
            .nodes()
            .iter()
            .map(|n| n.osm_id)
            .collect::<Vec<_>>()
    };
    assert_eq!(ids(&again), ids(&city), "node ids in the same order");
    assert_eq!(ids(&city)[0] / 1_000_000_000_000, 9, "the wire's ids");
    for (a, b) in city.network.nodes().iter().zip(again.network.nodes()) {
        assert_eq!(a.pos, b.pos, "node {}", a.osm_id);
    }
    assert_eq!(city.network.edge_count(), again.network.edge_count());
    let mut worst = 0.0f64;
    for (a, b) in city.network.edges().iter().zip(again.network.edges()) {
        assert_eq!((a.from, a.to), (b.from, b.to));
        assert_eq!(a.length_m, b.length_m);
        assert_eq!(a.highway, b.highway);
        worst = worst.max((a.time_s - b.time_s).abs());
    }
    assert!(worst <= 1e-3, "travel times differ by up to {worst} s");
    assert_eq!(again.partition.region_of, city.partition.region_of);

    // regions.json: every node's region, by OSM id, in the file's order.
    let regions = read_json(&out.join("regions.json"));
    assert_eq!(regions["count"].as_u64(), Some(5));
    let nodes = regions["nodes"].as_array().cloned().unwrap_or_default();
    assert_eq!(nodes.len(), city.network.node_count());
    for ((node, region), entry) in city
        .network
        .nodes()
        .iter()
        .zip(&city.partition.region_of)
        .zip(&nodes)
    {
        assert_eq!(entry["id"].as_u64(), Some(node.osm_id));
        assert_eq!(entry["region"].as_u64(), Some(u64::from(*region)));
    }
    for (i, row) in city.transfer_km.iter().enumerate() {
        for (j, l) in row.iter().enumerate() {
            let got = regions["l_km"][i][j].as_f64().unwrap_or(f64::NAN);
            assert!((got - l).abs() <= 1e-12, "L^{i}{j}: {got} against {l}");
        }
    }
    assert_eq!(vector(&regions, "phi_o"), builtin.regions.phi_o);
    assert!(regions["paper_match"]["order"].is_array());

    // timing.json: the scenario's periods and the tick numbering.
    let timing: sim_driver::export::TimingFile =
        serde_json::from_value(read_json(&out.join("timing.json")))
            .unwrap_or_else(|e| panic!("timing.json: {e}"));
    assert_eq!(timing, sim_driver::export::TimingFile::new(&builtin));
    assert_eq!((timing.t_l_s, timing.t_u_s), (30.0, 600.0));
    assert_eq!((timing.n, timing.t_ini), (10, 35));
    assert_eq!(timing.warmup.ticks, 700);
    assert_eq!(timing.ticks.first_upper_due_seq, 21);

    // run.json, requests.csv, fleet.csv: the run of the scenario's first
    // seed, as `amod-sim run` issues and places it.
    let run: sim_driver::replay::RunFile = serde_json::from_value(read_json(&out.join("run.json")))
        .unwrap_or_else(|e| panic!("run.json: {e}"));
    let requests = city.requests(1);
    assert_eq!((run.seed, run.vehicles), (1, 300));
    assert_eq!(run.requests, requests.len());
    let osm = |node: u32| city.network.node(node).osm_id;
    let rows = csv_rows(&out.join("requests.csv"), "id,issue_s,origin,destination");
    assert_eq!(rows.len(), requests.len());
    for (row, request) in rows.iter().zip(&requests) {
        let issue_s: f64 = row[1].parse().unwrap_or(f64::NAN);
        assert_eq!(row[0], request.id.to_string());
        assert_eq!(
            issue_s.to_bits(),
            request.issue_s.to_bits(),
            "issue time of {}",
            row[0]
        );
        assert_eq!(row[2], osm(request.origin).to_string());
        assert_eq!(row[3], osm(request.destination).to_string());
    }
    let fleet = amod_sim_core::sim::uniform_fleet(&city, 300, 1);
    let rows = csv_rows(&out.join("fleet.csv"), "vehicle,node");
    let expected: Vec<Vec<String>> = fleet
        .iter()
        .enumerate()
        .map(|(i, &n)| vec![(i + 1).to_string(), osm(n).to_string()])
        .collect();
    assert_eq!(rows, expected);
    // Prefix-stable: a run of the first hour from time 0 (no warm-up)
    // issues exactly the first hour of the file.
    let mut hour = builtin.clone();
    hour.time.warmup_s = 0.0;
    hour.time.window_s = 3600.0;
    let short = City::load(&hour, None).unwrap_or_else(|e| panic!("one hour: {e}"));
    let first_hour = short.requests(1);
    assert!(first_hour.len() > 1000 && first_hour.len() < requests.len());
    assert_eq!(first_hour[..], requests[..first_hour.len()]);

    // A scenario that would rescale the file's fixed times is refused.
    let calibrated = dir.join("calibrated.toml");
    let output = network_of_graphml(&calibrated, &graphml, "offered_load = 0.8\n");
    assert_user_error(&output, "network.offered_load");
    assert_user_error(&output, "travel_time");
}

/// The rows of a CSV file with the `header` line, as fields.
fn csv_rows(path: &Path, header: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header), "{}", path.display());
    lines
        .map(|line| line.split(',').map(String::from).collect())
        .collect()
}

#[test]
fn an_export_directory_that_cannot_be_made_is_refused_first() {
    let scratch = scratch("bad-export");
    let file = scratch.path().join("a-file");
    write(&file, "");
    let inside_a_file = file.join("city").display().to_string();
    let output = amod_sim(&[
        "network",
        "--scenario",
        &scenario("builtin.toml"),
        "--export",
        &inside_a_file,
    ]);
    assert_user_error(&output, &format!("--export {inside_a_file}: cannot create"));
    // Refused before the city was loaded: no report on stdout.
    assert!(output.stdout.is_empty());
}
