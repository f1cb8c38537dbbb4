//! What every node binary shares: its flags ([`NodeArgs`]) and its `main`
//! ([`node_main`]): load the scenario's city, make the clock and the node's
//! configuration, open the session, stop on SIGINT or SIGTERM, close the
//! session, report an error without a backtrace.
//!
//! The one crate that joins the bus (`amod-bus`, which knows no city) and
//! the city (`amod-city`, which knows no bus) for the node binaries.

use std::future::Future;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use amod_bus::{ClockArgs, Session, Shutdown, WallClock, ZenohArgs};
use amod_city::{City, Scenario};
use anyhow::Context;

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
    amod_bus::process_main(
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
            amod_bus::trigger_on_signals(trigger);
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
