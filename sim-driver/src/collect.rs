//! Data collection for the upper layer: the fleet with coverage control and
//! the random-ratio upper-layer node, all embedded on one session, recording
//! `(u, w, y, e)` for every upper step.

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_deepc::DeepcSettings;
use amod_deepc::data::CollectedData;

use crate::fleet::{self, ClockMode, FleetError, Progress};
use crate::launch::{self, EmbeddedError};
use crate::run::{self as runs, Policy, RunSettings, Warmup};

/// Why a collection failed.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The bus.
    #[error(transparent)]
    Bus(#[from] amod_bus::BusError),
    /// The fleet.
    #[error(transparent)]
    Fleet(#[from] FleetError),
    /// An embedded node.
    #[error(transparent)]
    Node(#[from] EmbeddedError),
    /// The planner left nothing.
    #[error("the random planner left no record")]
    NoRecord,
}

/// Sets the scenario's time frame for collecting `steps` upper steps: no
/// warm-up, and one step more than recorded (the first has no plan).
pub fn frame(scenario: &mut Scenario, steps: usize) {
    scenario.time.warmup_s = 0.0;
    scenario.time.window_s = (steps + 1) as f64 * scenario.upper.step_s;
}

/// Collects `steps` upper steps on `city` (whose scenario [`frame`] has set).
pub async fn collect(
    city: Arc<City>,
    seed: u64,
    steps: usize,
    shutdown: Shutdown,
    progress: Progress<'_>,
) -> Result<CollectedData, CollectError> {
    let settings = RunSettings {
        policy: Policy::Random,
        seed,
        vehicles: city.scenario.fleet.vehicles,
        mode: ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(30),
        },
        fleet: format!("collect-{}-{seed}", std::process::id()),
        startup_timeout: Duration::from_secs(30),
        forecast: Default::default(),
        warmup: Warmup::Idle,
        strict: true,
    };
    let session = ZenohArgs::default().open().await?;
    let (trigger, nodes_stop) = Shutdown::new();
    let embedded = launch::spawn(
        &session,
        &city,
        settings.policy,
        &settings.fleet,
        None,
        None,
        &nodes_stop,
    );
    let (mut sim, mut config, _) = runs::prepare(&city, &settings);
    config.control_from_s = 0.0;
    config.end_s = city.scenario.time.window_s + 1.0;
    let result = fleet::run(&session, &mut sim, &config, shutdown, progress).await;
    trigger.trigger();
    let output = embedded.join().await;
    let _ = session.close().await;
    result?;
    let mut data = output?.ok_or(CollectError::NoRecord)?.data;
    data.steps.truncate(steps);
    Ok(data)
}

/// Revision of what a collection records, part of the cache key: raised
/// whenever the simulator or the nodes change the data a collection yields
/// for the same scenario (2: coverage treats vehicles driving to a coverage
/// target as generators; 3: but not those passing through to another
/// region's target).
pub const COLLECTION_REVISION: u32 = 3;

/// Seed of the data collection by default (the scenario's
/// `upper.collection_seed` chooses it; the same data serves every run's seed).
pub const COLLECTION_SEED: u64 = amod_city::scenario::DEFAULT_COLLECTION_SEED;

/// Where collected data is cached: `AMOD_CACHE_DIR`, else `~/.cache/amod`.
pub fn cache_dir() -> std::path::PathBuf {
    match std::env::var_os("AMOD_CACHE_DIR") {
        Some(dir) => dir.into(),
        None => std::env::var_os("HOME")
            .map_or_else(std::env::temp_dir, std::path::PathBuf::from)
            .join(".cache/amod"),
    }
}

/// The cache file of the data a scenario needs: keyed by everything the
/// collection depends on (the whole scenario with its collection time frame
/// and `upper.collection_seed`, the number of steps, the format version and
/// [`COLLECTION_REVISION`], raised when the code changes what is collected).
pub fn cache_path(scenario: &Scenario, steps: usize) -> std::path::PathBuf {
    let hash = cache_key(scenario, steps)
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
    cache_dir().join(format!("deepc-{}-{hash:016x}.json", scenario.name))
}

/// The text [`cache_path`] hashes (FNV-1a): the framed scenario as JSON,
/// with the keys and values of its TOML (serde's form, not `Debug`'s,
/// which may change with the code while the scenario does not), then the
/// steps and the revisions.
fn cache_key(scenario: &Scenario, steps: usize) -> String {
    let mut framed = scenario.clone();
    frame(&mut framed, steps);
    // Cannot fail: a scenario's maps have string keys.
    let content = serde_json::to_string(&framed).unwrap_or_default();
    format!(
        "{content}|{steps}|v{}|r{COLLECTION_REVISION}",
        amod_deepc::data::VERSION
    )
}

/// The collected data for `scenario` (`upper.t_d` steps): from the cache,
/// or collected now (and cached).
pub async fn cached_or_collect(
    scenario: &Scenario,
    data_dir: Option<&std::path::Path>,
    shutdown: Shutdown,
    progress: Progress<'_>,
) -> Result<CollectedData, CacheError> {
    let steps = scenario.upper.t_d;
    let path = cache_path(scenario, steps);
    if let Ok(data) = CollectedData::read(&path)
        && data.steps.len() == steps
    {
        tracing::info!(path = %path.display(), "using cached collected data");
        return Ok(data);
    }
    let mut framed = scenario.clone();
    frame(&mut framed, steps);
    let city = Arc::new(City::load(&framed, data_dir)?);
    let seed = scenario.upper.collection_seed;
    let data = collect(city, seed, steps, shutdown, progress).await?;
    if let Some(dir) = path.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    if let Err(e) = data.write(&path) {
        tracing::warn!(error = %e, "cannot cache the collected data");
    }
    Ok(data)
}

/// Why collected data could not be had.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// Loading the city.
    #[error(transparent)]
    City(#[from] amod_city::CityError),
    /// Collecting.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// Building the model.
    #[error(transparent)]
    Model(#[from] amod_deepc_core::DeepcError),
}

/// The DeePC settings of a city's scenario from collected data (see
/// [`DeepcSettings::for_city`]), kept in memory only.
pub fn deepc_settings(
    city: &City,
    data: &CollectedData,
    alpha: f64,
) -> Result<DeepcSettings, CacheError> {
    Ok(DeepcSettings::for_city(city, data, alpha, None)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn builtin() -> Scenario {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/builtin.toml");
        Scenario::read(std::path::Path::new(path)).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_cache_key_follows_what_is_collected() {
        let scenario = builtin();
        let path = cache_path(&scenario, 3000);
        assert_eq!(cache_path(&scenario.clone(), 3000), path);
        let mut larger = scenario.clone();
        larger.fleet.vehicles += 1;
        assert_ne!(cache_path(&larger, 3000), path);
        let mut reseeded = scenario.clone();
        reseeded.upper.collection_seed += 1;
        assert_ne!(cache_path(&reseeded, 3000), path);
        assert_ne!(cache_path(&scenario, 2999), path);
        // The evaluation's time frame is not what a collection runs on.
        let mut longer = scenario.clone();
        longer.time.window_s *= 2.0;
        longer.time.warmup_s += 600.0;
        assert_eq!(cache_path(&longer, 3000), path);
    }

    #[test]
    fn the_cache_key_is_the_scenario_in_full_not_its_debug_text() {
        let scenario = builtin();
        let key = cache_key(&scenario, 3000);
        let mut parts = key.rsplitn(4, '|');
        let revision = parts.next().unwrap_or_default();
        let version = parts.next().unwrap_or_default();
        let steps = parts.next().unwrap_or_default();
        let content = parts.next().unwrap_or_default();
        assert_eq!(steps, "3000");
        assert_eq!(version, format!("v{}", amod_deepc::data::VERSION));
        assert_eq!(revision, format!("r{COLLECTION_REVISION}"));
        // Lossless: the key gives the framed scenario back, so two
        // scenarios that differ never share a key.
        let back: Scenario = serde_json::from_str(content).unwrap_or_else(|e| panic!("{e}"));
        let mut framed = scenario.clone();
        frame(&mut framed, 3000);
        assert_eq!(back, framed);
        assert!(!content.contains("Scenario {"), "{content}");
    }
}
