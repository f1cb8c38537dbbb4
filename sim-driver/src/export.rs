//! `amod-sim network --export DIR`: what an outside simulator needs of a
//! scenario's city, as three files (docs/protocol.md, "The city,
//! exported"):
//!
//! - `network.graphml`: the cleaned network in OSMnx's GraphML
//!   ([`amod_city::export::network_graphml`]);
//! - `regions.json`: each node's region, `L^IJ`, Φ and the paper match
//!   ([`RegionsFile`], from the [`NetworkReport`] already computed);
//! - `timing.json`: the periods, the warm-up and the tick numbering
//!   ([`TimingFile`]);
//! - `run.json`, `requests.csv`, `fleet.csv`: the run of one seed, for an
//!   outside simulator to replay ([`Replay`]).
//!
//! Building the files is pure (no clock); [`write`] puts them in a
//! directory, each through a temporary file renamed into place, so that a
//! reader never sees half a file.

use std::path::{Path, PathBuf};

use amod_city::regions::PaperMatch;
use amod_city::{City, Scenario};
use amod_proto::ticks::Timeline;
use serde::{Deserialize, Serialize};

use crate::network_report::{NetworkReport, RegionSummary};
use crate::replay::{FLEET_FILE, REQUESTS_FILE, RUN_FILE, Replay};

/// The GraphML file's name in the export directory.
pub const NETWORK_FILE: &str = "network.graphml";
/// The regions file's name.
pub const REGIONS_FILE: &str = "regions.json";
/// The timing file's name.
pub const TIMING_FILE: &str = "timing.json";

/// Why an export cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The directory cannot be created or written into.
    #[error("--export {}: cannot {what}: {cause}", dir.display())]
    Directory {
        /// The directory.
        dir: PathBuf,
        /// `create the directory` or `write into the directory`.
        what: &'static str,
        /// The cause.
        cause: std::io::Error,
    },
    /// A file cannot be written.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A JSON file cannot be serialized.
    #[error("cannot serialize {file}: {cause}")]
    Json {
        /// The file's name.
        file: &'static str,
        /// The cause.
        cause: serde_json::Error,
    },
}

/// One node's region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeRegion {
    /// OSM node id, as on the wire and in `network.graphml`.
    pub id: u64,
    /// Its region (the index of `region/<r>/…`).
    pub region: u32,
}

/// `regions.json`.
#[derive(Debug, Clone, Serialize)]
pub struct RegionsFile {
    /// Scenario name.
    pub scenario: String,
    /// Number of regions R.
    pub count: usize,
    /// The scenario's `regions.order` (region i is the `order[i]`-th k-means
    /// region from the west), `null`: west to east.
    pub order: Option<Vec<usize>>,
    /// Every node's region, in the order of `network.graphml`'s nodes.
    pub nodes: Vec<NodeRegion>,
    /// Every region: index, node count, centroid (WGS84).
    pub regions: Vec<RegionSummary>,
    /// `L^IJ`, km, row I to column J: over the nodes of I, the mean length of
    /// the fastest path to the nearest (by time) node of J; 0 on the diagonal.
    pub l_km: Vec<Vec<f64>>,
    /// Φ^O in use: the scenario's origin shares, to which the demand is
    /// calibrated (and DeePC's default Q).
    pub phi_o: Vec<f64>,
    /// Φ^D in use: the scenario's destination shares.
    pub phi_d: Vec<f64>,
    /// The origin shares the calibrated demand model reaches.
    pub phi_o_model: Vec<f64>,
    /// The destination shares the calibrated demand model reaches.
    pub phi_d_model: Vec<f64>,
    /// DeePC's Q (the scenario's `upper.q`, or Φ^O).
    pub deepc_q: Vec<f64>,
    /// DeePC's R, km (the scenario's `upper.r_km`, or `L^IJ`).
    pub deepc_r_km: Vec<Vec<f64>>,
    /// The numbering of the k-means regions whose `L^IJ` matches the
    /// paper's best (`order` in west-to-east indices), `null` without five
    /// regions.
    pub paper_match: Option<PaperMatch>,
    /// The same figures for the numbering in use.
    pub paper_match_in_use: Option<PaperMatch>,
}

impl RegionsFile {
    /// The regions of `city`, with the figures `report` already computed.
    pub fn new(city: &City, report: &NetworkReport) -> Self {
        let scenario = &city.scenario;
        let nodes = city
            .network
            .nodes()
            .iter()
            .zip(&city.partition.region_of)
            .map(|(node, &region)| NodeRegion {
                id: node.osm_id,
                region,
            })
            .collect();
        Self {
            scenario: scenario.name.clone(),
            count: city.partition.count(),
            order: scenario.regions.order.clone(),
            nodes,
            regions: report.regions.clone(),
            l_km: report.l_km.clone(),
            phi_o: scenario.regions.phi_o.clone(),
            phi_d: scenario.regions.phi_d.clone(),
            phi_o_model: report.phi_o.clone(),
            phi_d_model: report.phi_d.clone(),
            deepc_q: scenario
                .upper
                .q
                .clone()
                .unwrap_or_else(|| scenario.regions.phi_o.clone()),
            deepc_r_km: scenario
                .upper
                .r_km
                .clone()
                .unwrap_or_else(|| report.l_km.clone()),
            paper_match: report.paper_match.clone(),
            paper_match_in_use: report.paper_match_in_use.clone(),
        }
    }
}

/// The warm-up of a run, in `timing.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warmup {
    /// Length, seconds (the scenario's `time.warmup_s`).
    pub s: f64,
    /// Length, upper steps (DeePC needs T_ini of them).
    pub upper_steps: u64,
    /// Length, ticks: ticks `1..=ticks` carry `Tick.warmup = true` in a
    /// run with a collection warm-up.
    pub ticks: u64,
}

/// The evaluation window, in `timing.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Length, seconds.
    pub s: f64,
    /// Start, seconds since the start of the run (the end of the warm-up).
    pub start_s: f64,
    /// End, seconds since the start of the run.
    pub end_s: f64,
    /// The first tick of the window (the policy under test in control).
    pub first_tick: u64,
}

/// The tick numbering, as data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickNumbering {
    /// The first tick's `seq`.
    pub first_seq: u64,
    /// Its simulated time, seconds.
    pub first_time_s: f64,
    /// Seconds between two ticks (T_l): tick s is at `(s - 1) · T_l`.
    pub seconds_per_tick: f64,
    /// Ticks per upper step (T_u / T_l).
    pub ticks_per_upper_step: u64,
    /// The first tick with `upper_due` (upper step 1 ends there).
    pub first_upper_due_seq: u64,
    /// The rule in one line.
    pub rule: String,
}

/// `timing.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingFile {
    /// Scenario name.
    pub scenario: String,
    /// T_l: the lower period and the fleet's tick, seconds.
    pub t_l_s: f64,
    /// T_u: the upper period, seconds.
    pub t_u_s: f64,
    /// N: DeePC's prediction horizon, upper steps.
    pub n: usize,
    /// T_ini: past upper steps that fix DeePC's initial condition.
    pub t_ini: usize,
    /// T_m: the matching pool's period (a request waits at most this long
    /// in the pool), seconds.
    pub t_m_s: f64,
    /// T_w: the longest wait from a request's issue to its pickup, seconds.
    pub t_w_s: f64,
    /// The warm-up.
    pub warmup: Warmup,
    /// The evaluation window.
    pub window: Window,
    /// The scenario's horizon, seconds: warm-up, window and N upper steps
    /// (`amod-sim run` goes on past it until every request of the window is
    /// settled).
    pub horizon_s: f64,
    /// How ticks are numbered.
    pub ticks: TickNumbering,
}

impl TimingFile {
    /// The timing of `scenario`, read from its values (validated: T_u a
    /// whole multiple of T_l, the warm-up a whole number of upper steps).
    pub fn new(scenario: &Scenario) -> Self {
        let t_l = scenario.lower.step_s;
        let t_u = scenario.upper.step_s;
        let run = Timeline::run(scenario.tick_rule(), scenario.warmup_ticks());
        let per_upper = run.rule().ticks_per_upper();
        let warmup_s = scenario.time.warmup_s;
        let warmup_ticks = scenario.warmup_ticks();
        let (start_s, end_s) = scenario.window();
        Self {
            scenario: scenario.name.clone(),
            t_l_s: t_l,
            t_u_s: t_u,
            n: scenario.upper.horizon,
            t_ini: scenario.upper.t_ini,
            t_m_s: scenario.matching.pool_s,
            t_w_s: scenario.matching.max_wait_s,
            warmup: Warmup {
                s: warmup_s,
                upper_steps: (warmup_s / t_u).round() as u64,
                ticks: warmup_ticks,
            },
            window: Window {
                s: scenario.time.window_s,
                start_s,
                end_s,
                first_tick: warmup_ticks + 1,
            },
            horizon_s: scenario.horizon_s(),
            ticks: TickNumbering {
                first_seq: run.first_seq(),
                first_time_s: 0.0,
                seconds_per_tick: t_l,
                ticks_per_upper_step: per_upper,
                first_upper_due_seq: run.first_upper_due_seq(),
                rule: format!(
                    "tick 1 at time 0, tick s at (s-1)*{t_l} s; upper_due at ticks 1 + m*{per_upper} (m >= 1) with upper_step = m"
                ),
            },
        }
    }
}

/// The six files, built in memory.
#[derive(Debug, Clone)]
pub struct Export {
    /// `network.graphml`.
    pub graphml: String,
    /// `regions.json`.
    pub regions: RegionsFile,
    /// `timing.json`.
    pub timing: TimingFile,
    /// `run.json`, `requests.csv`, `fleet.csv`.
    pub replay: Replay,
}

impl Export {
    /// The export of `city` for the run with `seed`, reusing the figures of
    /// its `report`.
    pub fn new(city: &City, report: &NetworkReport, seed: u64) -> Self {
        Self {
            graphml: amod_city::export::network_graphml(&city.network),
            regions: RegionsFile::new(city, report),
            timing: TimingFile::new(&city.scenario),
            replay: Replay::new(city, seed),
        }
    }
}

/// Creates `dir` if it is missing and checks that files can be made in it:
/// called before any work, so that a wrong path fails at once.
pub fn prepare_dir(dir: &Path) -> Result<(), ExportError> {
    let failed = |what, cause| ExportError::Directory {
        dir: dir.to_owned(),
        what,
        cause,
    };
    std::fs::create_dir_all(dir).map_err(|cause| failed("create the directory", cause))?;
    let probe = dir.join(".amod-export-check");
    std::fs::write(&probe, b"").map_err(|cause| failed("write into the directory", cause))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes the six files into `dir` (created if missing); returns their
/// paths, in the order `network.graphml`, `regions.json`, `timing.json`,
/// `run.json`, `requests.csv`, `fleet.csv`.
pub fn write(dir: &Path, export: &Export) -> Result<Vec<PathBuf>, ExportError> {
    prepare_dir(dir)?;
    let regions = pretty(REGIONS_FILE, &export.regions)?;
    let timing = pretty(TIMING_FILE, &export.timing)?;
    let run = pretty(RUN_FILE, &export.replay.run)?;
    let mut written = Vec::with_capacity(6);
    for (name, text) in [
        (NETWORK_FILE, export.graphml.as_str()),
        (REGIONS_FILE, regions.as_str()),
        (TIMING_FILE, timing.as_str()),
        (RUN_FILE, run.as_str()),
        (REQUESTS_FILE, export.replay.requests_csv.as_str()),
        (FLEET_FILE, export.replay.fleet_csv.as_str()),
    ] {
        let path = dir.join(name);
        let temporary = dir.join(format!(".{name}.tmp"));
        std::fs::write(&temporary, text)
            .and_then(|()| std::fs::rename(&temporary, &path))
            .map_err(|cause| {
                let _ = std::fs::remove_file(&temporary);
                ExportError::Write {
                    path: path.clone(),
                    cause,
                }
            })?;
        written.push(path);
    }
    Ok(written)
}

/// Pretty JSON with a final newline.
fn pretty(file: &'static str, value: &impl Serialize) -> Result<String, ExportError> {
    let mut text =
        serde_json::to_string_pretty(value).map_err(|cause| ExportError::Json { file, cause })?;
    text.push('\n');
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_of_the_paper_values() {
        let timing = TimingFile::new(&Scenario::default());
        assert_eq!((timing.t_l_s, timing.t_u_s), (30.0, 600.0));
        assert_eq!((timing.n, timing.t_ini), (10, 35));
        assert_eq!((timing.t_m_s, timing.t_w_s), (60.0, 240.0));
        assert_eq!(
            timing.warmup,
            Warmup {
                s: 21_000.0,
                upper_steps: 35,
                ticks: 700
            }
        );
        assert_eq!(timing.window.first_tick, 701);
        assert_eq!(timing.window.end_s, 21_000.0 + 10_800.0);
        assert_eq!(timing.ticks.ticks_per_upper_step, 20);
        assert_eq!(timing.ticks.first_upper_due_seq, 21);
        assert_eq!(
            timing.ticks.rule,
            "tick 1 at time 0, tick s at (s-1)*30 s; upper_due at ticks 1 + m*20 (m >= 1) with upper_step = m"
        );
    }

    #[test]
    fn a_directory_that_cannot_be_made_is_an_error_naming_it() {
        let file = std::env::temp_dir().join(format!("amod-export-file-{}", std::process::id()));
        let _ = std::fs::write(&file, b"");
        let dir = file.join("sub");
        let error = prepare_dir(&dir).err().map(|e| e.to_string());
        let _ = std::fs::remove_file(&file);
        assert!(
            error.as_deref().is_some_and(|e| e.starts_with(&format!(
                "--export {}: cannot create the directory",
                dir.display()
            ))),
            "{error:?}"
        );
    }
}
