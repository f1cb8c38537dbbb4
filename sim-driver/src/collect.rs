//! Data collection for the upper layer: the fleet with coverage control and
//! the random-ratio upper-layer node, all embedded on one session, recording
//! `(u, w, y, e)` for every upper step.

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use amod_deepc::data::CollectedData;

use crate::fleet::{self, ClockMode, FleetError, Progress};
use crate::launch::{self, EmbeddedError};
use crate::run::{self as runs, Policy, RunSettings};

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
    };
    let session = ZenohArgs::default().open().await?;
    let (trigger, nodes_stop) = Shutdown::new();
    let embedded = launch::spawn(
        &session,
        &city,
        settings.policy,
        &settings.fleet,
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
