//! Loading a whole city from a scenario: network, shortest paths, regions,
//! calibrated demand, speed and density.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::builtin;
use crate::demand::{
    self, DemandError, DemandModel, HourlyProfile, IssueTimes, Request, SnappedOd,
};
use crate::graphml::{self, GraphmlError};
use crate::network::{CleaningStats, Network, NetworkError, SpeedModel};
use crate::paths::AllPairs;
use crate::regions::{self, Partition, RegionError};
use crate::scenario::{DemandSource, NetworkSource, ProfileKind, Scenario, ScenarioError};

/// Why a city cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CityError {
    /// The scenario is refused.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The network file cannot be read.
    #[error("cannot read network {}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The network file is malformed.
    #[error("network {}: {cause}", path.display())]
    Graphml {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        cause: GraphmlError,
    },
    /// The network cannot be built.
    #[error(transparent)]
    Network(#[from] NetworkError),
    /// Regions cannot be formed.
    #[error(transparent)]
    Regions(#[from] RegionError),
    /// Demand cannot be read or calibrated.
    #[error(transparent)]
    Demand(#[from] DemandError),
}

/// How long the stages of loading took, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoadTimings {
    /// Reading and building the network (parse, component, travel times).
    pub load_ms: f64,
    /// All-pairs shortest paths.
    pub apsp_ms: f64,
    /// K-means and `L^IJ`.
    pub regions_ms: f64,
    /// Reading, snapping and calibrating demand, and the density.
    pub demand_ms: f64,
}

/// A loaded city: everything a run needs that does not depend on the seed.
#[derive(Debug, Clone)]
pub struct City {
    /// The scenario it was built from.
    pub scenario: Scenario,
    /// The road network (speeds calibrated).
    pub network: Network,
    /// What cleaning removed from the source graph.
    pub cleaning: CleaningStats,
    /// All-pairs fastest paths.
    pub paths: AllPairs,
    /// Regions.
    pub partition: Partition,
    /// `L^IJ`, km.
    pub transfer_km: Vec<Vec<f64>>,
    /// The calibrated demand model.
    pub demand: DemandModel,
    /// The OD table as snapped, when one is used and its ends are snapped
    /// (not with `demand.od_ends = "cell"`: then `spread_od`).
    pub od: Option<SnappedOd>,
    /// The OD table spread over its cells, with `demand.od_ends = "cell"`.
    pub spread_od: Option<demand::SpreadOd>,
    /// The time-of-day profile, when one is used.
    pub profile: Option<HourlyProfile>,
    /// When requests are issued.
    pub issue_times: IssueTimes,
    /// Demand density φ per node (sums to 1).
    pub density: Vec<f64>,
    /// Factor applied to the configured speeds (1 unless calibrated to a load).
    pub speed_factor: f64,
    /// Stage timings.
    pub timings: LoadTimings,
}

fn elapsed_ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1000.0
}

/// Reads and cleans the scenario's road network; the built-in city also
/// returns its activity per node (by dense index).
fn load_network(
    scenario: &Scenario,
    data_dir: Option<&Path>,
) -> Result<(Network, CleaningStats, Option<Vec<f64>>), CityError> {
    let config = &scenario.network;
    let speeds = SpeedModel {
        default_kmh: config.speed_kmh,
        by_highway: config.speed_by_highway.clone(),
    };
    match config.source {
        NetworkSource::Builtin => {
            let city = builtin::generate();
            let (network, cleaning) = Network::from_raw(&city.graph, &speeds)?;
            let mut activity = vec![0.0; network.node_count()];
            for (raw, weight) in city.graph.nodes.iter().zip(&city.activity) {
                if let Some(i) = network.index_of(raw.osm_id) {
                    activity[i as usize] = *weight;
                }
            }
            Ok((network, cleaning, Some(activity)))
        }
        NetworkSource::Graphml => {
            let relative = config.graphml.as_deref().unwrap_or(Path::new(""));
            let path = Scenario::resolve("network.graphml", relative, data_dir)?;
            let text = std::fs::read_to_string(&path).map_err(|cause| CityError::Io {
                path: path.clone(),
                cause,
            })?;
            let raw = graphml::parse(&text).map_err(|cause| CityError::Graphml { path, cause })?;
            let (network, cleaning) = Network::from_raw(&raw, &speeds)?;
            Ok((network, cleaning, None))
        }
    }
}

impl City {
    /// Loads the city of `scenario`, resolving relative paths against `data_dir`.
    pub fn load(scenario: &Scenario, data_dir: Option<&Path>) -> Result<Self, CityError> {
        scenario.validate()?;
        let start = Instant::now();
        let (network, cleaning, activity) = load_network(scenario, data_dir)?;
        let load_ms = elapsed_ms(start);
        let mut city = Self::from_network(scenario, network, cleaning, activity, data_dir)?;
        city.timings.load_ms = load_ms;
        Ok(city)
    }

    /// Builds the city of `scenario` on a network already built (its
    /// `network` section is ignored but for the target offered load):
    /// paths, regions, demand. `activity` is the generator's node weight
    /// where there is no OD table (uniform when `None`).
    ///
    /// A network with fixed travel times ([`Network::fixed_travel_times`],
    /// e.g. an exported city) cannot be calibrated: with
    /// `network.offered_load` set it is refused (a
    /// [`ScenarioError::Invalid`] naming the key) before any work, rather
    /// than run at a load the scenario did not ask for.
    pub fn from_network(
        scenario: &Scenario,
        mut network: Network,
        cleaning: CleaningStats,
        activity: Option<Vec<f64>>,
        data_dir: Option<&Path>,
    ) -> Result<Self, CityError> {
        scenario.validate()?;
        check_fixed_times(scenario, &network)?;
        let mut timings = LoadTimings::default();

        let start = Instant::now();
        let mut paths = AllPairs::compute(&network);
        timings.apsp_ms = elapsed_ms(start);

        let start = Instant::now();
        let mut partition =
            regions::partition(&network, scenario.regions.count, scenario.regions.seed)?;
        if let Some(order) = &scenario.regions.order {
            partition = partition.renumbered(order);
        }
        let transfer_km = regions::transfer_lengths_km(&paths, &partition);
        timings.regions_ms = elapsed_ms(start);

        let start = Instant::now();
        let d = &scenario.demand;
        let (od, spread_od) = read_od(scenario, &network, data_dir)?;
        let model = demand_model(scenario, &network, &partition, (&od, &spread_od), activity)?;
        let profile = match &d.trips_file {
            Some(file) => {
                let path = Scenario::resolve("demand.trips_file", file, data_dir)?;
                Some(demand::read_trips_profile(&path)?)
            }
            None => None,
        };
        let mean_rate_per_s = d.requests_per_hour / 3600.0;
        let issue_times = match (d.profile, &profile) {
            (ProfileKind::Trips, Some(profile)) => IssueTimes::Profile {
                mean_rate_per_s,
                profile: Box::new(profile.clone()),
                start_hour: d.window_start_hour - scenario.time.warmup_s / 3600.0,
                mean_over: scenario.window(),
            },
            _ => IssueTimes::Constant {
                rate_per_s: mean_rate_per_s,
            },
        };
        // φ: the model's origin probability (from the data, never from the
        // window's own requests), smoothed. OD data is already smoothed for
        // the generated model; smoothing twice would blur it further.
        let origin_probability = model.origin_probability();
        let already_smooth = d.source == DemandSource::Generated;
        let bandwidth = if already_smooth {
            0.0
        } else {
            d.density_bandwidth_m
        };
        let density = demand::smoothed_density(&network, &origin_probability, bandwidth);
        let speed_factor =
            calibrate_speed(scenario, &model, mean_rate_per_s, &mut network, &mut paths)?;
        timings.demand_ms = elapsed_ms(start);

        Ok(Self {
            scenario: scenario.clone(),
            network,
            cleaning,
            paths,
            partition,
            transfer_km,
            demand: model,
            od,
            spread_od,
            profile,
            issue_times,
            density,
            speed_factor,
            timings,
        })
    }

    /// The request stream of a run with `seed`, over the whole horizon
    /// (warm-up, window, and N upper steps after it).
    pub fn requests(&self, seed: u64) -> Vec<Request> {
        let mut rng = crate::rng::stream(seed, "requests");
        demand::generate_requests(
            &self.demand,
            &self.issue_times,
            self.scenario.horizon_s(),
            &mut rng,
        )
    }

    /// The requests issued in the evaluation window.
    pub fn window_requests<'a>(
        &self,
        requests: &'a [Request],
    ) -> impl Iterator<Item = &'a Request> {
        let (start, end) = self.scenario.window();
        requests
            .iter()
            .filter(move |r| r.issue_s >= start && r.issue_s < end)
    }

    /// Offered load of the window's requests: their total fastest-path
    /// in-vehicle time over the fleet's time (vehicles × window).
    pub fn offered_load(&self, requests: &[Request], vehicles: usize) -> f64 {
        let in_vehicle: f64 = self
            .window_requests(requests)
            .map(|r| self.paths.time_s(r.origin, r.destination) as f64)
            .sum();
        in_vehicle / (vehicles as f64 * self.scenario.time.window_s)
    }

    /// The expected offered load over the demand model.
    pub fn expected_offered_load(&self) -> f64 {
        let rate = self.scenario.demand.requests_per_hour / 3600.0;
        self.demand.expected_trip_time_s(&self.paths) * rate / self.scenario.fleet.vehicles as f64
    }

    /// Regional origin and destination shares of some requests.
    pub fn shares_of<'a>(
        &self,
        requests: impl IntoIterator<Item = &'a Request>,
    ) -> (Vec<f64>, Vec<f64>) {
        let r = self.partition.count();
        let (mut o, mut d, mut total) = (vec![0.0; r], vec![0.0; r], 0.0);
        for request in requests {
            o[self.partition.region_of[request.origin as usize] as usize] += 1.0;
            d[self.partition.region_of[request.destination as usize] as usize] += 1.0;
            total += 1.0;
        }
        if total > 0.0 {
            o.iter_mut().chain(d.iter_mut()).for_each(|x| *x /= total);
        }
        (o, d)
    }

    /// Default speed after calibration, km/h.
    pub fn speed_kmh(&self) -> f64 {
        self.network.speeds().default_kmh
    }
}
/// A network with fixed travel times cannot be calibrated: refused with
/// `network.offered_load`; `network.speed_by_highway` is ignored (said).
fn check_fixed_times(scenario: &Scenario, network: &Network) -> Result<(), CityError> {
    if !network.fixed_travel_times() {
        return Ok(());
    }
    if scenario.network.offered_load.is_some() {
        return Err(ScenarioError::Invalid {
            key: "network.offered_load".into(),
            message: "cannot rescale the network's travel times: its file gives every edge a travel_time, which is used as it is (an exported city's times already carry its calibration); remove the key".into(),
        }
        .into());
    }
    if !scenario.network.speed_by_highway.is_empty() {
        tracing::warn!(
            "network.speed_by_highway is ignored: the network file gives every edge a travel_time"
        );
    }
    Ok(())
}

/// The scenario's OD table, if it names one: snapped to the network's
/// nodes, or spread over the cells of its ends (`demand.od_ends = "cell"`
/// with OD demand); refused when no row is usable.
fn read_od(
    scenario: &Scenario,
    network: &Network,
    data_dir: Option<&Path>,
) -> Result<(Option<SnappedOd>, Option<demand::SpreadOd>), CityError> {
    let d = &scenario.demand;
    let Some(file) = &d.od_file else {
        return Ok((None, None));
    };
    let path = Scenario::resolve("demand.od_file", file, data_dir)?;
    let rows = demand::read_od_csv(&path)?;
    // Cell ends replace the snapping; otherwise the table is snapped.
    let spread_cells = d.od_ends == crate::scenario::OdEnds::Cell && d.source == DemandSource::Od;
    let (found, reason) = if spread_cells {
        let spread = demand::spread_od(network, &rows, d.snap_max_m, d.od_cell_deg);
        let usable = !spread.pairs.is_empty();
        (
            (None, usable.then_some(spread)),
            "has both ends in a cell of the network or within",
        )
    } else {
        let snapped = demand::snap_od(network, &rows, d.snap_max_m);
        let usable = !snapped.pairs.is_empty();
        ((usable.then_some(snapped), None), "has both ends within")
    };
    if found.0.is_none() && found.1.is_none() {
        return Err(DemandError::NothingUsable {
            path,
            reason: format!(
                "none of its {} rows {reason} {} m of the network",
                rows.len(),
                d.snap_max_m
            ),
        }
        .into());
    }
    Ok(found)
}

/// The demand model: from the OD table's cells or pairs (OD demand), or
/// generated from the table's smoothed ends or from `activity` (uniform
/// without one).
fn demand_model(
    scenario: &Scenario,
    network: &Network,
    partition: &Partition,
    (od, spread_od): (&Option<SnappedOd>, &Option<demand::SpreadOd>),
    activity: Option<Vec<f64>>,
) -> Result<DemandModel, CityError> {
    let d = &scenario.demand;
    let (phi_o, phi_d) = (&scenario.regions.phi_o, &scenario.regions.phi_d);
    let n = network.node_count();
    Ok(match (d.source, od, spread_od) {
        (DemandSource::Od, _, Some(spread)) => {
            DemandModel::from_cells(spread, partition, phi_o, phi_d)?
        }
        (DemandSource::Od, Some(od), None) => {
            DemandModel::from_pairs(&od.pairs, partition, phi_o, phi_d)?
        }
        (_, Some(od), _) => {
            let (mut origins, mut destinations) = (vec![0.0; n], vec![0.0; n]);
            for p in &od.pairs {
                origins[p.origin as usize] += p.trips;
                destinations[p.destination as usize] += p.trips;
            }
            let origins = demand::smoothed_density(network, &origins, d.density_bandwidth_m);
            let destinations =
                demand::smoothed_density(network, &destinations, d.density_bandwidth_m);
            DemandModel::generated(partition, origins, destinations, phi_o, phi_d)?
        }
        (_, None, _) => {
            let weights = activity.unwrap_or_else(|| vec![1.0; n]);
            DemandModel::generated(partition, weights.clone(), weights, phi_o, phi_d)?
        }
    })
}

/// Speed for the target load (`network.offered_load`): offered load is
/// inversely proportional to a uniform speed factor, and fastest paths do
/// not change under it. Scales the network's speeds and the paths' times;
/// returns the factor (1 without a target).
fn calibrate_speed(
    scenario: &Scenario,
    model: &DemandModel,
    mean_rate_per_s: f64,
    network: &mut Network,
    paths: &mut AllPairs,
) -> Result<f64, CityError> {
    let Some(target) = scenario.network.offered_load else {
        return Ok(1.0);
    };
    let load = model.expected_trip_time_s(paths) * mean_rate_per_s / scenario.fleet.vehicles as f64;
    let speed_factor = load / target;
    // Finite inputs can still give a useless factor (a network whose
    // every path is unreachable, or numbers near the bounds).
    if !(speed_factor.is_finite() && speed_factor > 0.0) {
        return Err(ScenarioError::Invalid {
            key: "network.offered_load".into(),
            message: format!(
                "cannot be reached on this network and demand: the expected load at the file's speeds is {load}"
            ),
        }
        .into());
    }
    let speeds = network.speeds().scaled(speed_factor);
    network.set_speeds(&speeds)?;
    paths.scale_times(1.0 / speed_factor);
    Ok(speed_factor)
}
