//! `deploy/compose.yaml` without Docker: its services' very commands, run as
//! local processes, every process a client of the router service's own
//! command (`amod-router` with `deploy/zenoh/router.json5`, which
//! authenticates every client and enforces the access rules) through
//! `deploy/zenoh/client.json5`, with credentials made by
//! `deploy/credentials.sh`. Container paths are mapped to the host through
//! each service's volumes; the compose variables choose a short scenario,
//! the credentials' folder and a fleet name of this test's own. The run must
//! give the metrics of the same run with every node embedded.
//! (`deploy/smoke.sh` runs the same file in Docker.)
//!
//! The binaries are the workspace's (`cargo test --workspace` builds them
//! all before any test runs); after `cargo test -p amod-tests` alone they
//! may be missing or stale.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use amod_bus::Shutdown;
use amod_city::{City, Scenario};
use amod_tests::{binary, workspace_file, workspace_root};
use serde_yaml::Value;
use sim_driver::experiment::{Link, job_settings, run_embedded};
use sim_driver::run::Policy;

/// One service of the compose file, as far as this test needs it.
#[derive(Debug)]
struct Service {
    image: Option<String>,
    command: Vec<String>,
    /// (host, container) pairs.
    volumes: Vec<(String, String)>,
    /// (service, condition).
    depends_on: Vec<(String, String)>,
}

fn fail<T>(what: &str) -> T {
    panic!("deploy/compose.yaml: {what}")
}

fn text(value: &Value, what: &str) -> String {
    match value {
        Value::String(s) => s.clone(),
        _ => fail(&format!("{what} is not a string")),
    }
}

/// `${NAME:-default}` and `${NAME}`, as compose interpolates them.
fn interpolate(input: &str, vars: &HashMap<&str, String>) -> String {
    let mut out = String::new();
    let mut rest = input;
    while let Some(start) = rest.find("${") {
        out.push_str(&rest[..start]);
        let Some(end) = rest[start..].find('}') else {
            return fail(&format!("unclosed variable in {input:?}"));
        };
        let inner = &rest[start + 2..start + end];
        let (name, default) = inner.split_once(":-").unwrap_or((inner, ""));
        out.push_str(vars.get(name).map_or(default, String::as_str));
        rest = &rest[start + end + 1..];
    }
    out.push_str(rest);
    out
}

fn services(vars: &HashMap<&str, String>) -> BTreeMap<String, Service> {
    let path = workspace_file("deploy/compose.yaml");
    let source = match std::fs::read_to_string(&path) {
        Ok(s) => s,
        Err(e) => panic!("{}: {e}", path.display()),
    };
    let mut root: Value = match serde_yaml::from_str(&source) {
        Ok(v) => v,
        Err(e) => fail(&format!("not YAML: {e}")),
    };
    if let Err(e) = root.apply_merge() {
        fail::<()>(&format!("merge keys: {e}"));
    }
    let Some(Value::Mapping(list)) = root.get("services") else {
        return fail("no services");
    };
    let mut out = BTreeMap::new();
    for (name, body) in list {
        let name = text(name, "a service name");
        let image = body.get("image").map(|v| text(v, "image"));
        let command = match body.get("command") {
            Some(Value::Sequence(items)) => items
                .iter()
                .map(|i| interpolate(&text(i, "a command item"), vars))
                .collect(),
            None => Vec::new(),
            Some(_) => fail(&format!("{name}: command is not in the list form")),
        };
        let volumes = match body.get("volumes") {
            Some(Value::Sequence(items)) => items
                .iter()
                .map(|i| {
                    let spec = interpolate(&text(i, "a volume"), vars);
                    let mut parts = spec.split(':');
                    match (parts.next(), parts.next()) {
                        (Some(host), Some(container)) => (host.to_owned(), container.to_owned()),
                        _ => fail(&format!("{name}: volume {spec:?} is not host:container")),
                    }
                })
                .collect(),
            _ => Vec::new(),
        };
        let depends_on = match body.get("depends_on") {
            Some(Value::Mapping(deps)) => deps
                .iter()
                .map(|(d, c)| {
                    let condition = c
                        .get("condition")
                        .map_or_else(|| "service_started".to_owned(), |v| text(v, "condition"));
                    (text(d, "a dependency"), condition)
                })
                .collect(),
            None => Vec::new(),
            Some(_) => fail(&format!("{name}: depends_on is not a mapping")),
        };
        out.insert(
            name,
            Service {
                image,
                command,
                volumes,
                depends_on,
            },
        );
    }
    out
}

/// The host path of a container path, through the service's volumes: bind
/// mounts relative to `deploy/`, named volumes in `scratch`.
fn host_path(service: &Service, arg: &str, scratch: &Path) -> String {
    for (host, container) in &service.volumes {
        if let Some(rest) = arg
            .strip_prefix(container.as_str())
            .filter(|rest| rest.is_empty() || rest.starts_with('/'))
        {
            let base = if host.starts_with('.') || host.starts_with('/') {
                workspace_file("deploy").join(host)
            } else {
                scratch.join(host)
            };
            return format!("{}{rest}", base.display());
        }
    }
    arg.to_owned()
}

/// The scenario: the built-in city (five regions, like the compose file's
/// five region nodes) with test-size DeePC data (T_d = 400, enough for
/// plans that move vehicles) and a one-hour window.
fn short_scenario(path: &Path) -> Scenario {
    let text = std::fs::read_to_string(workspace_file("scenarios/builtin.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let text = format!(
        "{text}\n[time]\nwarmup_s = 1800.0\nwindow_s = 3600.0\n\n[upper]\nt_d = 400\nt_ini = 3\nhorizon = 2\n"
    );
    if let Err(e) = std::fs::write(path, &text) {
        panic!("{}: {e}", path.display());
    }
    Scenario::read(path).unwrap_or_else(|e| panic!("{e}"))
}

/// Where Compose is installed (`docker compose`, or Debian's Python
/// `docker-compose` 1.29, whose stricter schema matters): whether it accepts
/// the file, alone and with the host-network override.
fn docker_compose_accepts() -> Option<bool> {
    let plugin = Command::new("docker")
        .args(["compose", "version"])
        .output()
        .is_ok_and(|o| o.status.success());
    let standalone = !plugin
        && Command::new("docker-compose")
            .arg("version")
            .output()
            .is_ok_and(|o| o.status.success());
    if !plugin && !standalone {
        return None;
    }
    let accepts = |files: &[&str]| {
        let mut command = if plugin {
            let mut c = Command::new("docker");
            c.arg("compose");
            c
        } else {
            Command::new("docker-compose")
        };
        for file in files {
            command.arg("-f").arg(workspace_file(file));
        }
        command
            .env("AMOD_ZENOH_CONFIG", workspace_file("deploy/zenoh"))
            .args(["config", "--quiet"])
            .status()
            .is_ok_and(|s| s.success())
    };
    Some(
        accepts(&["deploy/compose.yaml"])
            && accepts(&["deploy/compose.yaml", "deploy/compose.host.yaml"]),
    )
}

/// Stops the processes when the test ends, whatever happens.
struct Processes(Vec<(String, Child)>);

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A run report's JSON without its timing keys, and without `sum_u`, which
/// only an embedded DeePC node reports.
fn deterministic(mut json: serde_json::Value) -> serde_json::Value {
    if let Some(map) = json.as_object_mut() {
        map.retain(|k, _| {
            !(k == "wall_s" || k == "sum_u" || k.ends_with("_ms") || k.ends_with("_us"))
        });
    }
    json
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_services_run_as_processes_give_the_embedded_metrics() {
    match docker_compose_accepts() {
        Some(accepted) => assert!(
            accepted,
            "docker compose config refuses deploy/compose.yaml"
        ),
        None => amod_tests::skipped(
            "part of the_compose_services_run_as_processes_give_the_embedded_metrics",
            "no Compose here, so `docker compose config` was not run",
        ),
    }
    let cleanup = tempfile::Builder::new()
        .prefix("amod-deploy-")
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot make a scratch directory: {e}"));
    let scratch = cleanup.path();
    let scenario_path = scratch.join("short.toml");
    let scenario = short_scenario(&scenario_path);
    let fleet = format!("deploy-{}", std::process::id());
    let secrets = scratch.join("secrets");
    let vars = HashMap::from([
        ("AMOD_SCENARIO", scenario_path.display().to_string()),
        ("AMOD_FLEET", fleet.clone()),
        ("AMOD_SECRETS", secrets.display().to_string()),
    ]);
    let compose = services(&vars);
    for (name, service) in &compose {
        assert_eq!(
            service.image.as_deref(),
            Some("amod:latest"),
            "{name}: every service runs the one amod image"
        );
    }
    // Named volumes are directories of the scratch folder.
    for (host, _) in compose.values().flat_map(|s| &s.volumes) {
        if !(host.starts_with('.') || host.starts_with('/'))
            && let Err(e) = std::fs::create_dir_all(scratch.join(host))
        {
            panic!("{e}");
        }
    }

    // Credentials, as deploy/README.md makes them, in the folder that
    // AMOD_SECRETS names.
    amod_tests::make_credentials(&secrets, scenario.regions.count);

    // The router: its service's command, listening on a free loopback port
    // instead of 7447 (--listen replaces the file's endpoints).
    let Some(router) = compose.get("router") else {
        return fail("no router service");
    };
    assert_eq!(
        router.command.first().map(String::as_str),
        Some("amod-router"),
        "the router service runs amod-router"
    );
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut nodes = Processes(Vec::new());
    let mut router_command = Command::new(binary("amod-router"));
    router_command
        .args(
            router.command[1..]
                .iter()
                .map(|a| host_path(router, a, scratch)),
        )
        .args(["--listen", &endpoint])
        .arg("--dictionary")
        .arg(secrets.join("dictionary.txt"))
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null());
    match router_command.spawn() {
        Ok(child) => nodes.0.push(("router".to_owned(), child)),
        Err(e) => panic!("cannot start the router: {e}"),
    }
    let listening = amod_tests::listening_within(port, Duration::from_secs(10));
    assert!(listening, "the router does not listen on {endpoint}");

    // Every other service: its command with host paths, reaching the router
    // here (`--connect` replaces the client file's endpoint).
    let command_of = |name: &str| -> Command {
        let service = &compose[name];
        let Some((program, args)) = service.command.split_first() else {
            return fail(&format!("{name} has no command"));
        };
        let mut command = Command::new(binary(program));
        command
            .args(args.iter().map(|a| host_path(service, a, scratch)))
            .args(["--connect", &endpoint])
            .current_dir(workspace_root())
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null());
        command
    };
    let region_nodes: Vec<&String> = compose
        .iter()
        .filter(|(_, s)| s.command.first().map(String::as_str) == Some("amod-coverage"))
        .map(|(n, _)| n)
        .collect();
    assert_eq!(
        region_nodes.len(),
        scenario.regions.count,
        "one region node per region"
    );
    for name in ["collect", "deepc", "fleet"] {
        assert!(compose.contains_key(name), "no {name} service");
    }
    assert!(
        compose["deepc"]
            .depends_on
            .contains(&("collect".into(), "service_completed_successfully".into())),
        "deepc must wait for the collection to finish"
    );

    // collect (a one-shot job; its output file is what deepc reads), then
    // the nodes, then the fleet, as depends_on orders them. `collect`
    // takes no Zenoh flags of its own: it runs the fleet embedded.
    let collect = &compose["collect"];
    let Some((program, args)) = collect.command.split_first() else {
        return fail("collect has no command");
    };
    let mut collect_command = Command::new(binary(program));
    collect_command
        .args(args.iter().map(|a| host_path(collect, a, scratch)))
        .current_dir(workspace_root())
        .env("RUST_LOG", "warn");
    match tokio::task::spawn_blocking(move || collect_command.output()).await {
        Ok(Ok(o)) if o.status.success() => {}
        Ok(Ok(o)) => panic!(
            "collect failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        ),
        other => panic!("cannot run collect: {other:?}"),
    }
    for name in std::iter::once(&"deepc".to_owned()).chain(region_nodes.iter().copied()) {
        match command_of(name).spawn() {
            Ok(child) => nodes.0.push((name.clone(), child)),
            Err(e) => panic!("cannot start {name}: {e}"),
        }
    }
    let mut fleet_command = command_of("fleet");
    fleet_command.stderr(Stdio::inherit());
    // Off the runtime's workers: this process hosts the router.
    let output = tokio::task::spawn_blocking(move || fleet_command.output()).await;
    let output = match output {
        Ok(Ok(o)) if o.status.success() => o,
        Ok(Ok(o)) => panic!("fleet failed: {}", o.status),
        other => panic!("cannot run the fleet: {other:?}"),
    };
    let deployed: serde_json::Value = serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("the fleet's stdout is not its JSON report: {e}"));

    // SIGTERM stops every node cleanly, the router last.
    for (name, child) in nodes.0.iter_mut().rev() {
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    assert!(status.success(), "{name} stopped with {status}");
                    break;
                }
                Ok(None) if Instant::now() < deadline => {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                other => panic!("{name} did not stop on SIGTERM: {other:?}"),
            }
        }
    }
    drop(nodes);

    // The same run with every node embedded, on data collected here the
    // way `amod-sim run` collects its own (the scenario framed for
    // collection, the collection seed), not on the file `collect` wrote.
    let city = match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let mut framed = scenario.clone();
    sim_driver::collect::frame(&mut framed, scenario.upper.t_d);
    let collection_city = match City::load(&framed, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let (_collect_trigger, collect_shutdown) = Shutdown::new();
    let data = match sim_driver::collect::collect(
        collection_city,
        sim_driver::collect::COLLECTION_SEED,
        scenario.upper.t_d,
        collect_shutdown,
        &mut |_, _| {},
    )
    .await
    {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let deepc = sim_driver::collect::deepc_settings(&city, &data, scenario.upper.alpha)
        .unwrap_or_else(|e| panic!("{e}"));
    let settings = job_settings(Policy::UpperLower, 1, scenario.fleet.vehicles, &fleet);
    let (_trigger, shutdown) = Shutdown::new();
    let embedded = match run_embedded(
        &city,
        &settings,
        Some(deepc),
        Link::Shared,
        shutdown,
        &mut |_, _| {},
    )
    .await
    {
        Ok((report, _)) => report,
        Err(e) => panic!("the embedded run: {e}"),
    };

    let embedded = deterministic(serde_json::to_value(&embedded).unwrap_or_default());
    let deployed = deterministic(deployed);
    assert_eq!(deployed["policy"], "upper+lower");
    assert_eq!(deployed["rejected_messages"], 0);
    assert!(
        deployed["answer_rate"].as_f64().unwrap_or(0.0) > 0.0,
        "nothing answered"
    );
    // The plans moved vehicles between regions: the path through DeePC and
    // the region nodes' transfers was exercised, not only coverage.
    let relocated: u64 = deployed["relocations"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|row| row.as_array())
        .flatten()
        .filter_map(serde_json::Value::as_u64)
        .sum();
    assert!(relocated > 0, "no vehicle was sent to another region");
    assert_eq!(
        deployed, embedded,
        "the compose services give other metrics than the embedded run"
    );
}
