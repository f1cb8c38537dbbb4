//! The run an outside simulator replays, in `amod-sim network --export DIR`
//! (docs/protocol.md, "The run, exported"): for one seed, the request
//! stream `amod-sim run` issues (`requests.csv`), the fleet's initial nodes
//! (`fleet.csv`) and what they are (`run.json`).
//!
//! The request stream is the one of the whole scenario horizon (warm-up,
//! window, N upper steps). It is prefix-stable: the requests issued before
//! any time t are the same whatever the horizon, so a run of the first hour
//! from time 0 sees exactly the first hour of this file. The fleet is the
//! scenario's `fleet.vehicles` vehicles, placed uniformly at random by the
//! seed, as every policy of `amod-sim run` starts (before any warm-up).

use amod_city::City;
use amod_sim_core::sim::uniform_fleet;
use serde::{Deserialize, Serialize};

/// The request stream's file name in the export directory.
pub const REQUESTS_FILE: &str = "requests.csv";
/// The initial fleet's file name.
pub const FLEET_FILE: &str = "fleet.csv";
/// The run description's file name.
pub const RUN_FILE: &str = "run.json";

/// `run.json`: which run `requests.csv` and `fleet.csv` are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFile {
    /// Scenario name.
    pub scenario: String,
    /// The seed (`amod-sim run --seed`, `Tick.run_seed`).
    pub seed: u64,
    /// Vehicles in `fleet.csv` (ids 1..=vehicles).
    pub vehicles: usize,
    /// Requests in `requests.csv`.
    pub requests: usize,
    /// The stream covers issue times in `[0, horizon_s)`, seconds.
    pub horizon_s: f64,
    /// The columns of `requests.csv`, in order.
    pub requests_columns: Vec<String>,
    /// The columns of `fleet.csv`, in order.
    pub fleet_columns: Vec<String>,
}

/// The three files of a run, built in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// `run.json`.
    pub run: RunFile,
    /// `requests.csv`: `id,issue_s,origin,destination`, one request a line
    /// in issue order; ids from 1, issue time in seconds since the run's
    /// start (shortest round-trip form), nodes as OSM ids.
    pub requests_csv: String,
    /// `fleet.csv`: `vehicle,node`, the wire id (from 1) and the OSM id of
    /// the node it starts idle at.
    pub fleet_csv: String,
}

impl Replay {
    /// The run of `city` with `seed`.
    pub fn new(city: &City, seed: u64) -> Self {
        let osm = |node: u32| city.network.node(node).osm_id;
        let requests = city.requests(seed);
        let requests_csv = csv_text(
            ["id", "issue_s", "origin", "destination"],
            requests.iter().map(|r| {
                [
                    r.id.to_string(),
                    r.issue_s.to_string(),
                    osm(r.origin).to_string(),
                    osm(r.destination).to_string(),
                ]
            }),
        );
        let vehicles = city.scenario.fleet.vehicles;
        let fleet_csv = csv_text(
            ["vehicle", "node"],
            uniform_fleet(city, vehicles, seed)
                .iter()
                .enumerate()
                .map(|(i, &node)| [(i + 1).to_string(), osm(node).to_string()]),
        );
        Self {
            run: RunFile {
                scenario: city.scenario.name.clone(),
                seed,
                vehicles,
                requests: requests.len(),
                horizon_s: city.scenario.horizon_s(),
                requests_columns: ["id", "issue_s", "origin", "destination"]
                    .map(String::from)
                    .to_vec(),
                fleet_columns: ["vehicle", "node"].map(String::from).to_vec(),
            },
            requests_csv,
            fleet_csv,
        }
    }
}

/// CSV text of `header` and `rows` (each value as its Display writes it:
/// the shortest form that reads back to the same number).
fn csv_text<const N: usize>(header: [&str; N], rows: impl Iterator<Item = [String; N]>) -> String {
    let mut writer = csv::Writer::from_writer(Vec::new());
    // Writing into memory cannot fail.
    let _ = writer.write_record(header);
    for row in rows {
        let _ = writer.write_record(&row);
    }
    writer
        .into_inner()
        .ok()
        .and_then(|bytes| String::from_utf8(bytes).ok())
        .unwrap_or_default()
}
