//! Memory under a flood: the resident memory of node processes before and
//! after 100 large messages they must not keep. A benchmark, not a test
//! (memory on a shared machine is measured and reported, not asserted):
//!
//!     cargo build --release --workspace --bins
//!     cargo bench -p amod-tests --bench flood
//!
//! - a region node (`amod-coverage`) serving a run gets 100 snapshots of
//!   ≈ 0.9 MB each for ticks 10^12 + i, with the run's epoch;
//! - a fresh region node (no run yet) gets the same 100;
//! - a fleet (`amod-sim run --policy none --live`) gets 100 `lp/targets`
//!   batches of ≈ 0.9 MB each, which policy `none` never reads.
//!
//! Each line gives the process's VmRSS before, after, and the growth.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use amod_proto::Keys;
use amod_proto::v1::{
    RegionVehicles, RequestEvents, Target, TargetBatch, TargetReason, Tick, VehicleState,
    VehicleStatus,
};

/// Messages in the flood.
const FLOOD: usize = 100;

/// Kills the process when dropped.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The process's resident memory, MB.
fn rss_mb(child: &Child) -> f64 {
    let status =
        std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A snapshot of ≈ 0.9 MB for tick `seq` of region 0 (vehicles on a node
/// of the city, so that it passes every check but the tick's).
fn big_snapshot(seq: u64, epoch: u64, node: u64) -> RegionVehicles {
    RegionVehicles {
        tick_seq: seq,
        region: 0,
        vehicles: (1..=24_000)
            .map(|id| VehicleState {
                id,
                node,
                next_node: node,
                eta_s: 0.0,
                status: VehicleStatus::Idle as i32,
                newly_empty: false,
                target_node: 0,
            })
            .collect(),
        epoch,
        fleet_size: 24_000,
    }
}

fn big_batch(seq: u64, epoch: u64, node: u64) -> TargetBatch {
    TargetBatch {
        tick_seq: seq,
        region: 0,
        targets: (1..=55_000)
            .map(|vehicle_id| Target {
                vehicle_id,
                node,
                reason: TargetReason::Lp as i32,
            })
            .collect(),
        epoch,
    }
}

async fn put<M: prost::Message + prost::Name>(
    session: &amod_bus::Session,
    key: String,
    message: &M,
) {
    if let Err(e) = amod_bus::put(session, &key, message).await {
        eprintln!("put: {e}");
    }
}

fn report(case: &str, before: f64, after: f64) {
    println!(
        "{case:<58} VmRSS {before:7.1} MB -> {after:7.1} MB   growth {:+6.1} MB",
        after - before
    );
}

async fn settle() {
    tokio::time::sleep(Duration::from_secs(2)).await;
}

async fn region_node(scenario: &Path, city: &amod_city::City, serving: bool) {
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = amod_bus::loopback_args(Some(endpoint.clone()), None)
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let fleet = format!("flood-{}-{serving}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let node = Process(
        Command::new(amod_tests::binary("amod-coverage"))
            .args(["--scenario", &scenario.display().to_string()])
            .args(["--region", "0", "--fleet", &fleet, "--connect", &endpoint])
            .stdout(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}")),
    );
    let alive = keys.alive(amod_proto::keys::Role::Coverage, "0");
    for _ in 0..200 {
        if amod_bus::alive_now(&session, &alive)
            .await
            .is_ok_and(|a| !a.is_empty())
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let epoch = amod_bus::new_epoch();
    let osm = city.network.node(city.partition.members()[0][0]).osm_id;
    if serving {
        // Tick 1 of a live run, whole.
        put(
            &session,
            keys.region_vehicles(0),
            &big_snapshot(1, epoch, osm),
        )
        .await;
        let events = RequestEvents {
            tick_seq: 1,
            events: Vec::new(),
            epoch,
        };
        put(&session, keys.requests(), &events).await;
        let tick = Tick {
            seq: 1,
            sim_time_ms: 0,
            lower_due: true,
            run_seed: 1,
            epoch,
            ..Default::default()
        };
        put(&session, keys.clock(), &tick).await;
    }
    settle().await;
    let before = rss_mb(&node.0);
    for i in 0..FLOOD as u64 {
        put(
            &session,
            keys.region_vehicles(0),
            &big_snapshot(1_000_000_000_000 + i, epoch, osm),
        )
        .await;
    }
    settle().await;
    let after = rss_mb(&node.0);
    let case = if serving {
        "region node serving a run, 100 snapshots for ticks 10^12+i"
    } else {
        "fresh region node, 100 snapshots for ticks 10^12+i"
    };
    report(case, before, after);
    drop(node);
    let _ = session.close().await;
}

async fn fleet(scenario: &Path, city: &amod_city::City) {
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet_name = format!("flood-fleet-{}", std::process::id());
    let keys = Keys::new(&fleet_name).unwrap_or_else(|e| panic!("{e}"));
    let fleet = Process(
        Command::new(amod_tests::binary("amod-sim"))
            .args(["run", "--scenario", &scenario.display().to_string()])
            .args([
                "--policy", "none", "--warmup", "idle", "--live", "--speed", "60",
            ])
            .args(["--fleet", &fleet_name, "--listen", &endpoint])
            .stdout(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}")),
    );
    tokio::time::sleep(Duration::from_secs(1)).await;
    let session = amod_bus::loopback_args(None, Some(endpoint))
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    settle().await;
    let before = rss_mb(&fleet.0);
    let osm = city.network.node(0).osm_id;
    for i in 0..FLOOD as u64 {
        put(
            &session,
            keys.lp_targets(),
            &big_batch(1 + i, amod_bus::new_epoch(), osm),
        )
        .await;
    }
    settle().await;
    let after = rss_mb(&fleet.0);
    report(
        "fleet (policy none), 100 unread lp/targets batches",
        before,
        after,
    );
    drop(fleet);
    let _ = session.close().await;
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let scenario = amod_tests::workspace_file("scenarios/builtin.toml");
    let loaded = amod_city::Scenario::read(&scenario).unwrap_or_else(|e| panic!("{e}"));
    let city = amod_city::City::load(&loaded, None).unwrap_or_else(|e| panic!("{e}"));
    let osm = city.network.node(0).osm_id;
    println!(
        "{FLOOD} messages each: snapshots of {:.2} MB, batches of {:.2} MB",
        big_snapshot(1, 1, osm).encoded_len() as f64 / 1e6,
        big_batch(1, 1, osm).encoded_len() as f64 / 1e6
    );
    region_node(&scenario, &city, true).await;
    region_node(&scenario, &city, false).await;
    fleet(&scenario, &city).await;
}

use prost::Message as _;
