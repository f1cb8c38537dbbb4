//! What every node binary shares: its flags ([`NodeArgs`]) and its `main`
//! ([`node_main`]): load the scenario's city, make the clock and the node's
//! configuration, open the session, stop on SIGINT or SIGTERM, close the
//! session, report an error without a backtrace.

use std::collections::HashMap;
use std::future::Future;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use amod_city::{City, Scenario};
use amod_proto::v1::RegionVehicles;
use anyhow::Context;

use crate::{ClockArgs, Session, Shutdown, WallClock, ZenohArgs};

/// The flags every node takes (`#[command(flatten)]` them into its own).
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Scenario file (TOML): the same as the fleet's.
    #[arg(long, value_name = "FILE")]
    pub scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    pub fleet: String,
    /// Where the node's ticks come from.
    #[command(flatten)]
    pub clock: ClockArgs,
    /// The Zenoh session.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// What a node's configuration is made from (before any session opens).
#[derive(Debug)]
pub struct NodeSetup {
    /// The scenario read from `--scenario`.
    pub scenario: Scenario,
    /// Its city, loaded.
    pub city: Arc<City>,
    /// The deployment name.
    pub fleet: String,
    /// The node's own clock (`--own-clock`), if asked for.
    pub wall_clock: Option<WallClock>,
}

/// What a node's body is given by [`node_main`].
#[derive(Debug)]
pub struct NodeContext {
    /// The scenario's city.
    pub city: Arc<City>,
    /// The open session (closed by [`node_main`] when the body returns).
    pub session: Session,
    /// Fires on SIGINT or SIGTERM.
    pub shutdown: Shutdown,
}

/// The whole `main` of a node binary: loads the city of `args.scenario`
/// and makes the clock; makes the node's configuration with `configure`
/// (a mistake is reported before anything opens, and a signal meanwhile
/// stops the process at once); then opens the session, runs `body` until
/// it returns (a signal fires its shutdown), closes the session and exits
/// 0, or reports the error (`error: …`, exit code 1).
pub fn node_main<C, P, F, Fut>(args: NodeArgs, configure: P, body: F) -> ExitCode
where
    P: FnOnce(&NodeSetup) -> anyhow::Result<C>,
    F: FnOnce(C, NodeContext) -> Fut,
    Fut: Future<Output = anyhow::Result<()>>,
{
    crate::process_main(
        async move {
            let scenario = Scenario::read(&args.scenario)?;
            let city = City::load(&scenario, args.data_dir.as_deref())
                .with_context(|| format!("cannot load the city of {}", args.scenario.display()))?;
            let wall_clock = args
                .clock
                .wall_clock(scenario.lower.step_s, scenario.upper.step_s)?;
            let setup = NodeSetup {
                scenario,
                city: Arc::new(city),
                fleet: args.fleet,
                wall_clock,
            };
            let config = configure(&setup)?;
            // Signals handled from before the node is reachable.
            let (trigger, shutdown) = Shutdown::new();
            crate::trigger_on_signals(trigger);
            let session = args.zenoh.open().await?;
            let context = NodeContext {
                city: setup.city,
                session: session.clone(),
                shutdown,
            };
            let result = body(config, context).await;
            let _ = session.close().await;
            result
        },
        |_: &anyhow::Error| 1,
    )
}

/// The reason counted for a vehicle whose id exceeds the fleet's size.
pub const VEHICLE_ID_UNKNOWN: &str =
    "vehicle id above the fleet's size (RegionVehicles.fleet_size)";
/// The reason counted for each copy of a vehicle id named twice in one snapshot.
pub const VEHICLE_ID_TWICE: &str = "vehicle id named twice in one snapshot";
/// The reason counted for a vehicle whose next node lies in another region.
pub const VEHICLE_ELSEWHERE: &str = "vehicle whose next node lies in another region";

/// Removes from `snapshot` every vehicle a node must not take: an id above
/// the fleet's size (ids run from 1 to `fleet_size`), an id named twice
/// (every copy: which one is true cannot be told), a next node outside the
/// snapshot's region (the vehicle belongs in another region's snapshot,
/// and counted here it would make `e^I` wrong). Returns one reason per
/// vehicle removed, for the caller to count. The nodes must be known
/// ([`on_known_nodes`]).
pub fn drop_misfiled_vehicles(city: &City, snapshot: &mut RegionVehicles) -> Vec<&'static str> {
    let mut named: HashMap<u32, u32> = HashMap::with_capacity(snapshot.vehicles.len());
    for v in &snapshot.vehicles {
        *named.entry(v.id).or_default() += 1;
    }
    let network = &city.network;
    let region_of = &city.partition.region_of;
    let (fleet_size, region) = (snapshot.fleet_size, snapshot.region);
    let mut refused = Vec::new();
    snapshot.vehicles.retain(|v| {
        let here = network
            .index_of(v.next_node)
            .is_some_and(|n| region_of.get(n as usize) == Some(&region));
        let reason = if v.id > fleet_size {
            Some(VEHICLE_ID_UNKNOWN)
        } else if named.get(&v.id).is_some_and(|&n| n > 1) {
            Some(VEHICLE_ID_TWICE)
        } else if !here {
            Some(VEHICLE_ELSEWHERE)
        } else {
            None
        };
        refused.extend(reason);
        reason.is_none()
    });
    refused
}

/// Whether every vehicle of a snapshot stands on, and heads for, a node of
/// `city` (a check that needs the city, so it is not `amod-proto`'s).
pub fn on_known_nodes(city: &City, vehicles: &[amod_proto::v1::VehicleState]) -> bool {
    let network = &city.network;
    vehicles
        .iter()
        .all(|v| network.index_of(v.node).is_some() && network.index_of(v.next_node).is_some())
}
