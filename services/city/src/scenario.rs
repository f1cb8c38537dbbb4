//! Scenario files (TOML): the network, the demand, the fleet, the time frame
//! and every hyperparameter of the paper, with the paper's values as defaults.
//!
//! Unknown keys are refused (a typo must not silently fall back to a default),
//! and so are out-of-range values, each with the key's name. Relative paths
//! are resolved against the data directory (`--data-dir` or `AMOD_DATA_DIR`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use amod_proto::ticks::TickRule;
use serde::{Deserialize, Serialize};

/// The paper's regional origin shares Φ^O.
pub const PAPER_PHI_O: [f64; 5] = [0.06, 0.35, 0.22, 0.29, 0.08];
/// The paper's regional destination shares Φ^D.
pub const PAPER_PHI_D: [f64; 5] = [0.16, 0.28, 0.17, 0.27, 0.12];

/// Why a scenario is refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read.
    #[error("cannot read scenario {}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The TOML is malformed, or a key is unknown or of the wrong type.
    #[error("scenario {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// A value is out of range or inconsistent with another.
    #[error("scenario key `{key}`: {message}")]
    Invalid {
        /// The key, e.g. `fleet.vehicles`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A relative path is given but no data directory.
    #[error(
        "scenario key `{key}` is the relative path {path:?}, which is resolved against the data directory: pass --data-dir DIR or set AMOD_DATA_DIR"
    )]
    NoDataDir {
        /// The key.
        key: String,
        /// The path.
        path: PathBuf,
    },
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A short name for reports.
    pub name: String,
    /// Seeds of experiments over several runs; the first is the default seed.
    pub seeds: Vec<u64>,
    /// The road network.
    pub network: NetworkConfig,
    /// The regions of the upper layer.
    pub regions: RegionsConfig,
    /// Passenger demand.
    pub demand: DemandConfig,
    /// The fleet.
    pub fleet: FleetSection,
    /// The time frame of a run.
    pub time: TimeConfig,
    /// Matching of requests to vehicles.
    pub matching: MatchingConfig,
    /// Upper layer (DeePC).
    pub upper: UpperConfig,
    /// Lower layer (coverage control).
    pub lower: LowerConfig,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "builtin".into(),
            seeds: vec![1, 2, 3, 4, 5],
            network: NetworkConfig::default(),
            regions: RegionsConfig::default(),
            demand: DemandConfig::default(),
            fleet: FleetSection::default(),
            time: TimeConfig::default(),
            matching: MatchingConfig::default(),
            upper: UpperConfig::default(),
            lower: LowerConfig::default(),
        }
    }
}

/// Where the road network comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum NetworkSource {
    /// The built-in generated city.
    Builtin,
    /// An OSMnx GraphML file (`network.graphml`).
    Graphml,
}

/// `[network]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// `builtin` or `graphml`.
    pub source: NetworkSource,
    /// The GraphML file, for `source = "graphml"`.
    pub graphml: Option<PathBuf>,
    /// Speed of every road without a class-specific speed, km/h.
    pub speed_kmh: f64,
    /// Speeds per OSM highway class, km/h.
    pub speed_by_highway: BTreeMap<String, f64>,
    /// If set, every speed is scaled so that the expected offered load (total
    /// in-vehicle time of the window's requests over fleet time) equals this.
    pub offered_load: Option<f64>,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            source: NetworkSource::Builtin,
            graphml: None,
            speed_kmh: 17.0,
            speed_by_highway: BTreeMap::new(),
            offered_load: None,
        }
    }
}

/// `[regions]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegionsConfig {
    /// Number of regions R.
    pub count: usize,
    /// Seed of k-means++.
    pub seed: u64,
    /// Target regional origin shares Φ^O, region by region in the
    /// scenario's numbering.
    pub phi_o: Vec<f64>,
    /// Target regional destination shares Φ^D.
    pub phi_d: Vec<f64>,
    /// The numbering of the regions: region i is the `order[i]`-th of the
    /// k-means regions counted west to east (by centroid longitude). Unset:
    /// west to east. Set it to number the regions as a reference does (the
    /// paper's: `amod-sim network --json` reports the order whose `L^IJ`
    /// matches the paper's best, `paper_match`).
    pub order: Option<Vec<usize>>,
}

impl Default for RegionsConfig {
    fn default() -> Self {
        Self {
            count: 5,
            seed: 1,
            phi_o: PAPER_PHI_O.to_vec(),
            phi_d: PAPER_PHI_D.to_vec(),
            order: None,
        }
    }
}

/// How origin–destination pairs are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DemandSource {
    /// The real node pairs of `demand.od_file`, calibrated by IPF.
    Od,
    /// Generated on any network: region pair from the calibrated shares, nodes
    /// by a density (from `demand.od_file` when given, otherwise uniform, or the
    /// built-in city's own activity).
    Generated,
}

/// When requests are issued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ProfileKind {
    /// A constant Poisson rate (the paper).
    Constant,
    /// The hourly profile of `demand.trips_file`.
    Trips,
}

/// `[demand]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemandConfig {
    /// `od` or `generated`.
    pub source: DemandSource,
    /// OD table `o_lon,o_lat,d_lon,d_lat,trips`.
    pub od_file: Option<PathBuf>,
    /// Trips table with `pickup_time` (for `profile = "trips"`).
    pub trips_file: Option<PathBuf>,
    /// OD ends farther than this from every node are dropped, metres.
    pub snap_max_m: f64,
    /// Mean rate of requests over the evaluation window, per hour.
    pub requests_per_hour: f64,
    /// `constant` or `trips`.
    pub profile: ProfileKind,
    /// Hour of the day at the start of the evaluation window (for a profile).
    pub window_start_hour: f64,
    /// Standard deviation of the Gaussian kernel smoothing the demand density φ, metres.
    pub density_bandwidth_m: f64,
    /// Where an OD table's ends land: `nearest`, the node nearest the
    /// cell's centre (within `snap_max_m`); or `cell`, a node inside the
    /// cell, drawn by its share of the cell's street length (the nearest
    /// node only where the cell holds none).
    pub od_ends: OdEnds,
    /// The OD grid's step, `[longitude, latitude]` degrees: a cell is its
    /// centre ± half a step (`od_ends = "cell"`).
    pub od_cell_deg: [f64; 2],
}

/// Where an OD table's ends land.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OdEnds {
    /// On the node nearest the cell's centre.
    #[default]
    Nearest,
    /// On the nodes inside the cell, by street length.
    Cell,
}

impl Default for DemandConfig {
    fn default() -> Self {
        Self {
            source: DemandSource::Generated,
            od_file: None,
            trips_file: None,
            snap_max_m: 300.0,
            requests_per_hour: 5500.0 / 3.0,
            profile: ProfileKind::Constant,
            window_start_hour: 8.0,
            density_bandwidth_m: 250.0,
            od_ends: OdEnds::Nearest,
            od_cell_deg: [0.004873, 0.004497],
        }
    }
}

/// `[fleet]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetSection {
    /// Number of vehicles.
    pub vehicles: usize,
}

impl Default for FleetSection {
    fn default() -> Self {
        Self { vehicles: 300 }
    }
}

/// `[time]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeConfig {
    /// The evaluation window, seconds (metrics count only this).
    pub window_s: f64,
    /// Warm-up before the window, seconds (DeePC needs T_ini upper steps).
    pub warmup_s: f64,
}

impl Default for TimeConfig {
    fn default() -> Self {
        Self {
            window_s: 3.0 * 3600.0,
            warmup_s: 35.0 * 600.0,
        }
    }
}

/// `[matching]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchingConfig {
    /// T_m: a request waits at most this long in the pool, seconds.
    pub pool_s: f64,
    /// T_w: the vehicle must reach the origin within this of the issue time, seconds.
    pub max_wait_s: f64,
}

impl Default for MatchingConfig {
    fn default() -> Self {
        Self {
            pool_s: 60.0,
            max_wait_s: 240.0,
        }
    }
}

/// `[upper]`: the DeePC layer (paper table of hyperparameters).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct UpperConfig {
    /// T_u, seconds.
    pub step_s: f64,
    /// T_d: length of the collected data, upper steps.
    pub t_d: usize,
    /// T_ini: past steps that fix the initial condition.
    pub t_ini: usize,
    /// N: prediction horizon, upper steps.
    pub horizon: usize,
    /// λ_g.
    pub lambda_g: f64,
    /// λ_y.
    pub lambda_y: f64,
    /// α.
    pub alpha: f64,
    /// Q; defaults to Φ^O.
    pub q: Option<Vec<f64>>,
    /// R = L^IJ, km; defaults to the lengths measured on the network.
    pub r_km: Option<Vec<Vec<f64>>>,
    /// Seed of the data collection for DeePC: its fleet, requests and random
    /// ratios. One collection serves every run's seed, so this is the one
    /// draw the DeePC rows of a Table rest on.
    pub collection_seed: u64,
}

/// The default [`UpperConfig::collection_seed`].
pub const DEFAULT_COLLECTION_SEED: u64 = 1_000_003;

impl Default for UpperConfig {
    fn default() -> Self {
        Self {
            step_s: 600.0,
            t_d: 3000,
            t_ini: 35,
            horizon: 10,
            lambda_g: 1000.0,
            lambda_y: 0.01,
            alpha: 150.0,
            q: None,
            r_km: None,
            collection_seed: DEFAULT_COLLECTION_SEED,
        }
    }
}

/// `[lower]`: the coverage layer.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LowerConfig {
    /// T_l, seconds: also the fleet's tick.
    pub step_s: f64,
    /// r: radius of the r-limited Voronoi cells, seconds of travel time.
    pub radius_s: f64,
}

impl Default for LowerConfig {
    fn default() -> Self {
        Self {
            step_s: 30.0,
            radius_s: 300.0,
        }
    }
}

mod overrides;
mod validate;

pub use overrides::Override;

/// Largest number of regions (the protocol's limit).
pub const MAX_REGIONS: usize = 64;

impl Scenario {
    /// Parses scenario TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads and validates a scenario file.
    pub fn read(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|cause| ScenarioError::Io {
            path: path.to_owned(),
            cause,
        })?;
        Self::from_toml(&text, path)
    }

    /// Resolves a path of the scenario: absolute paths stay, relative ones are
    /// taken against `data_dir`.
    pub fn resolve(
        key: &str,
        path: &Path,
        data_dir: Option<&Path>,
    ) -> Result<PathBuf, ScenarioError> {
        if path.is_absolute() {
            return Ok(path.to_owned());
        }
        match data_dir {
            Some(dir) => Ok(dir.join(path)),
            None => Err(ScenarioError::NoDataDir {
                key: key.to_owned(),
                path: path.to_owned(),
            }),
        }
    }

    /// Total simulated time: warm-up, window, and N upper steps after it so
    /// that forecasts and the last plans see real demand.
    pub fn horizon_s(&self) -> f64 {
        self.time.warmup_s + self.time.window_s + self.upper.horizon as f64 * self.upper.step_s
    }

    /// The tick rule of its `T_l` and `T_u` (docs/protocol.md, "Ticks");
    /// a validated scenario makes T_u a whole number of T_l.
    pub fn tick_rule(&self) -> TickRule {
        // An unvalidated scenario (built in code) with bad periods gets
        // the default rule rather than a panic.
        TickRule::from_periods(self.lower.step_s, self.upper.step_s).unwrap_or_default()
    }

    /// Ticks of the warm-up (a whole number: see the validation).
    pub fn warmup_ticks(&self) -> u64 {
        TickRule::ticks_in(self.time.warmup_s, self.lower.step_s)
    }

    /// The evaluation window `[start, end)`, seconds since the start of the run.
    pub fn window(&self) -> (f64, f64) {
        (self.time.warmup_s, self.time.warmup_s + self.time.window_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_file_gives_the_paper_defaults() -> Result<(), ScenarioError> {
        let s = parse("")?;
        assert_eq!(s, Scenario::default());
        assert_eq!(s.upper.t_ini, 35);
        assert_eq!(s.upper.lambda_g, 1000.0);
        assert_eq!(s.matching.max_wait_s, 240.0);
        assert_eq!(s.regions.phi_o, PAPER_PHI_O.to_vec());
        Ok(())
    }

    #[test]
    fn unknown_keys_are_refused_with_their_name() {
        for (text, name) in [
            ("vehicles = 3", "vehicles"),
            ("[fleet]\nvehicels = 300", "vehicels"),
            ("[upper]\nlambda = 1.0", "lambda"),
            ("[nonsense]\n", "nonsense"),
        ] {
            match parse(text) {
                Err(ScenarioError::Parse { message, .. }) => {
                    assert!(message.contains(name), "{message}")
                }
                other => panic!("{text:?} gave {other:?}"),
            }
        }
    }

    #[test]
    fn out_of_range_values_are_refused_with_their_key() {
        for (text, key) in [
            ("[fleet]\nvehicles = 0", "fleet.vehicles"),
            ("[network]\nspeed_kmh = -3.0", "network.speed_kmh"),
            ("[network]\noffered_load = 0.0", "network.offered_load"),
            (
                "[regions]\nphi_o = [0.5, 0.5, 0.0, 0.0, 0.1]",
                "regions.phi_o",
            ),
            ("[regions]\ncount = 3", "regions.phi_o"),
            ("[regions]\norder = [0, 1, 2, 3]", "regions.order"),
            ("[regions]\norder = [0, 1, 2, 3, 3]", "regions.order"),
            ("[regions]\norder = [1, 2, 3, 4, 5]", "regions.order"),
            ("[matching]\npool_s = nan", "matching.pool_s"),
            ("[upper]\nstep_s = 45.0", "upper.step_s"),
            ("[upper]\nt_d = 20", "upper.t_d"),
            ("[time]\nwarmup_s = 900.0", "time.warmup_s"),
            ("[network]\nsource = \"graphml\"", "network.graphml"),
            ("[demand]\nsource = \"od\"", "demand.od_file"),
            (
                "[demand]\nwindow_start_hour = 25.0",
                "demand.window_start_hour",
            ),
        ] {
            match parse(text) {
                Err(ScenarioError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text:?}"),
                other => panic!("{text:?} gave {other:?}"),
            }
        }
    }

    #[test]
    fn relative_paths_need_a_data_dir() {
        let p = Path::new("shenzhen/od.csv");
        assert!(matches!(
            Scenario::resolve("demand.od_file", p, None),
            Err(ScenarioError::NoDataDir { .. })
        ));
        assert_eq!(
            Scenario::resolve("demand.od_file", p, Some(Path::new("/data"))).ok(),
            Some(PathBuf::from("/data/shenzhen/od.csv"))
        );
        assert_eq!(
            Scenario::resolve("demand.od_file", Path::new("/abs.csv"), None).ok(),
            Some(PathBuf::from("/abs.csv"))
        );
    }
}
