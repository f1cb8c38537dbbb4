//! The dashboard against a real run, in a real browser (issue 17): a short
//! live run of `lower` (`amod-sim run --dashboard`, its five region nodes
//! as processes), Debian's headless Chromium on the page. The page loads
//! with no console errors and shows every vehicle and region, its series
//! advance, and a region node SIGKILLed mid-run turns red within its
//! liveliness lease; `/api/state` agrees with the fleet's own counts (its
//! `--out` series) at the same ticks. Without Chromium the browser part is
//! skipped and says so; the `/api/state` part runs anyway.

mod browser;
#[allow(dead_code, unused_imports)]
mod support;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use support::{Processes, binary};

const SCENARIO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/builtin.toml");
/// Warm-up 20 ticks (idle), window 40, one upper step after: a minute of
/// wall time at 40x.
const SPEED: &str = "40";
/// The liveliness lease (Zenoh's default), and a tick of publication slack.
const LEASE: Duration = Duration::from_secs(10);
const KILL_AT_TICK: u64 = 30;

fn get_json(agent: &ureq::Agent, url: &str) -> Option<Value> {
    agent.get(url).call().ok()?.body_mut().read_json().ok()
}

/// One sample of `/api/state`: the tick of its vehicles and their counts.
#[derive(Debug, Clone, PartialEq)]
struct Counts {
    idle_or_relocating: u64,
    to_pickup: u64,
    occupied: u64,
    empty_per_region: Vec<u64>,
}

fn counts_of(state: &Value) -> Option<(u64, Counts)> {
    let tick = state["vehicles_tick"].as_u64()?;
    let by = &state["counts_by_state"];
    let n = |k: &str| by[k].as_u64().unwrap_or(0);
    Some((
        tick,
        Counts {
            idle_or_relocating: n("idle") + n("relocating"),
            to_pickup: n("to_pickup"),
            occupied: n("occupied"),
            empty_per_region: state["empty_per_region"]
                .as_array()?
                .iter()
                .filter_map(Value::as_u64)
                .collect(),
        },
    ))
}

/// The fleet's own counts by minute, from its `--out` series.
fn fleet_counts(dir: &Path) -> BTreeMap<u64, Counts> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let rows = |text: &str| -> Vec<Vec<f64>> {
        text.lines()
            .skip(1)
            .map(|l| l.split(',').filter_map(|x| x.parse().ok()).collect())
            .collect()
    };
    let empty = rows(&read("empty_by_region.csv"));
    let states = rows(&read("states.csv"));
    let mut out = BTreeMap::new();
    for (e, s) in empty.iter().zip(&states) {
        // minute,in_window,region_0..region_4,total / minute,in_window,idle,relocating,to_pickup,occupied
        let minute = s[0];
        if minute < 0.0 || minute.fract() != 0.0 {
            continue;
        }
        out.insert(
            minute as u64,
            Counts {
                idle_or_relocating: (s[2] + s[3]) as u64,
                to_pickup: s[4] as u64,
                occupied: s[5] as u64,
                empty_per_region: e[2..e.len() - 1].iter().map(|&x| x as u64).collect(),
            },
        );
    }
    out
}

fn kill(child: &Child, signal: &str) {
    let _ = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status();
}

#[test]
fn the_dashboard_shows_a_live_run_in_a_real_browser() {
    let browser_parts = browser::find();
    if let Err(why) = &browser_parts {
        // Shown even though the test passes (an eprintln! would be captured).
        amod_tests::skipped(
            "the browser part of the_dashboard_shows_a_live_run_in_a_real_browser",
            why,
        );
    }
    let scratch = support::scratch("dashboard");
    let text = std::fs::read_to_string(SCENARIO).unwrap_or_else(|e| panic!("{e}"));
    let scenario = scratch.path().join("short.toml");
    std::fs::write(
        &scenario,
        format!("{text}\n[time]\nwarmup_s = 600.0\nwindow_s = 1200.0\n\n[upper]\nhorizon = 1\n"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let series = scratch.path().join("series");
    let fleet = format!("test-dashboard-{}", std::process::id());
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let http_port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let base = format!("http://127.0.0.1:{http_port}");

    // The fleet with its dashboard, listening; the region nodes connect.
    let mut run = Command::new(binary("amod-sim"));
    run.args([
        "run", "--policy", "lower", "--seed", "3", "--live", "--speed", SPEED,
    ])
    .args([
        "--warmup", "idle", "--json", "--fleet", &fleet, "--listen", &endpoint,
    ])
    .args(["--dashboard", &format!("127.0.0.1:{http_port}")])
    .arg("--scenario")
    .arg(&scenario)
    .arg("--out")
    .arg(&series)
    .env("RUST_LOG", "warn")
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::inherit());
    let mut fleet_process = Processes(vec![run.spawn().unwrap_or_else(|e| panic!("{e}"))]);
    let mut nodes = Processes(Vec::new());
    for region in 0..5 {
        let node = Command::new(binary("amod-coverage"))
            .args([
                "--region",
                &region.to_string(),
                "--fleet",
                &fleet,
                "--connect",
                &endpoint,
            ])
            .arg("--scenario")
            .arg(&scenario)
            .env("RUST_LOG", "error")
            .stdin(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"));
        nodes.0.push(node);
    }
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_global(Some(Duration::from_secs(5)))
        .build()
        .into();
    // Serving from the first second: before the nodes are even up.
    let deadline = Instant::now() + Duration::from_secs(60);
    while get_json(&agent, &format!("{base}/api/state")).is_none() {
        assert!(
            Instant::now() < deadline,
            "the dashboard does not serve on {base}"
        );
        if let Ok(Some(status)) = fleet_process.0[0].try_wait() {
            panic!("the run stopped before its dashboard served: {status}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let browser = browser_parts
        .as_ref()
        .ok()
        .map(|(chromium, driver)| browser::Browser::start(chromium, driver, 1400, 900));
    let mut checked_page = false;
    if let Some(browser) = &browser {
        browser.open(&format!("{base}/"));
    }

    let mut samples: BTreeMap<u64, Counts> = BTreeMap::new();
    let mut killed_at: Option<Instant> = None;
    let mut gone_after: Option<Duration> = None;
    let mut page_gone_after: Option<Duration> = None;
    let mut page_points: Vec<(u64, u64)> = Vec::new();
    let exited = loop {
        if let Ok(Some(status)) = fleet_process.0[0].try_wait() {
            break status;
        }
        let Some(state) = get_json(&agent, &format!("{base}/api/state")) else {
            std::thread::sleep(Duration::from_millis(100));
            continue;
        };
        if let Some((tick, counts)) = counts_of(&state) {
            samples.entry(tick).or_insert(counts);
            if killed_at.is_none() && tick >= KILL_AT_TICK {
                kill(&nodes.0[2], "-KILL");
                killed_at = Some(Instant::now());
            }
        }
        let gone = state["nodes_alive"].as_array().is_some_and(|list| {
            list.iter()
                .any(|n| n["node"] == "coverage/2" && n["alive"] == false)
        });
        if let (Some(at), true, None) = (killed_at, gone, gone_after) {
            gone_after = Some(at.elapsed());
        }
        if let Some(browser) = &browser {
            let facts = browser.eval(
                "return [Number(document.body.dataset.updates || 0), \
                 Number(document.getElementById('chart-answer-rate').dataset.points || 0), \
                 document.querySelector('#nodes li[data-node=\"coverage/2\"]')?.dataset.alive || ''];",
            );
            let updates = facts[0].as_u64().unwrap_or(0);
            let points = facts[1].as_u64().unwrap_or(0);
            page_points.push((updates, points));
            if let (Some(at), Some("false"), None) = (killed_at, facts[2].as_str(), page_gone_after)
            {
                page_gone_after = Some(at.elapsed());
                // The page while the run goes on: its picture, and its log
                // (read before the run ends, when the stream is cut).
                let ready = browser.eval("return document.body.dataset.ready === 'true' && [document.getElementById('vehicle-count').textContent, document.getElementById('region-count').textContent, document.getElementById('phase').textContent];");
                assert_eq!(
                    ready[0].as_str(),
                    Some("300"),
                    "vehicles on the map: {ready}"
                );
                assert_eq!(ready[1].as_str(), Some("5"), "regions on the map: {ready}");
                let shot = scratch.path().with_extension("png");
                std::fs::write(&shot, browser.screenshot()).unwrap_or_else(|e| panic!("{e}"));
                let kept = std::env::temp_dir().join("amod-dashboard-test.png");
                let _ = std::fs::copy(&shot, &kept);
                let _ = std::fs::remove_file(&shot);
                eprintln!("dashboard test: screenshot written to {}", kept.display());
                let log = browser.log();
                let severe: Vec<&(String, String)> =
                    log.iter().filter(|(level, _)| level == "SEVERE").collect();
                assert!(severe.is_empty(), "console errors on the page: {severe:?}");
                eprintln!(
                    "dashboard test: {} browser log entries, none SEVERE",
                    log.len()
                );
                checked_page = true;
            }
        }
        std::thread::sleep(Duration::from_millis(150));
    };
    assert!(exited.success(), "the run failed: {exited}");
    let mut stdout = String::new();
    if let Some(mut out) = fleet_process.0[0].stdout.take() {
        use std::io::Read;
        let _ = out.read_to_string(&mut stdout);
    }
    let report: Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"));

    // A node killed mid-run is shown as gone within its lease.
    let gone_after = gone_after.unwrap_or_else(|| panic!("region node 2 was never shown gone"));
    assert!(gone_after <= LEASE, "shown gone after {gone_after:?}");
    eprintln!("dashboard test: region node 2 SIGKILLed, /api/state says gone after {gone_after:?}");
    if browser.is_some() {
        let page = page_gone_after.unwrap_or_else(|| panic!("the page never showed region 2 gone"));
        assert!(
            page <= LEASE + Duration::from_secs(1),
            "page shows gone after {page:?}"
        );
        assert!(checked_page);
        // The series advanced while the page was open.
        let first = page_points
            .iter()
            .find(|p| p.1 > 0)
            .copied()
            .unwrap_or_default();
        let last = page_points.last().copied().unwrap_or_default();
        assert!(
            last.0 > first.0 + 10 && last.1 > first.1 + 10,
            "updates, points: {first:?} → {last:?}"
        );
        eprintln!(
            "dashboard test: page shows gone after {page:?}; updates {} → {}, answer-rate points {} → {}",
            first.0, last.0, first.1, last.1
        );
    }

    // /api/state = the fleet's own counts at the same tick: tick s is at
    // (s - 1) · 30 s, the fleet samples every minute (the warm-up's
    // minutes, 10, before minute 0 of its series).
    let fleet_minutes = fleet_counts(&series);
    let mut compared = 0;
    for (&tick, counts) in &samples {
        let seconds = (tick - 1) * 30;
        if seconds % 60 != 0 || seconds < 600 {
            continue;
        }
        let minute = (seconds - 600) / 60;
        let Some(own) = fleet_minutes.get(&minute) else {
            continue;
        };
        assert_eq!(counts, own, "tick {tick} (minute {minute} of the window)");
        compared += 1;
    }
    assert!(
        compared >= 10,
        "only {compared} ticks compared of {}",
        samples.len()
    );
    eprintln!(
        "dashboard test: /api/state = the fleet's counts at {compared} ticks; answer rate {}",
        report["answer_rate"]
    );
}
