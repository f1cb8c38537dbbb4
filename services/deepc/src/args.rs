//! The flags of the `amod-deepc` binary.

use std::path::PathBuf;

use amod_node::{NodeArgs, NodeSetup};
use anyhow::Context;

use crate::data::CollectedData;
use crate::{DeepcSettings, ForecastSource, PlannerConfig, PlannerMode, Record};

/// The amod upper-layer node: at every upper step, from the region reports
/// and the demand forecast, the DeePC transfer plan for the next step (or,
/// with --random, random ratios for data collection). During a run's warm-up
/// it plans random ratios whatever its mode, so that its past is real
/// data-collection data. Runs until SIGINT or SIGTERM.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "amod-deepc", version, about, long_about = None)]
pub struct Args {
    /// Collected data (from `amod-sim collect`); required unless --random.
    #[arg(long, value_name = "FILE", required_unless_present_any = ["random", "warmup_only"])]
    pub data: Option<PathBuf>,
    /// Plan random ratios (the data-collection policy) instead of DeePC.
    #[arg(long)]
    pub random: bool,
    /// Serve only a run's warm-up (random plans), then fall silent: stands
    /// in for a policy without an upper layer (e.g. `lower`). Implies --random.
    #[arg(long)]
    pub warmup_only: bool,
    /// α of the objective (default: the scenario's upper.alpha).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Forecast from the node's own past (the mean of the last T_ini steps)
    /// instead of the `forecast` topic.
    #[arg(long)]
    pub history_forecast: bool,
    /// What solves the dual QP at every step: `active-set` (certified,
    /// warm-started, falling back to Clarabel) or `clarabel` (the
    /// interior-point reference).
    #[arg(long, value_enum, default_value = "active-set", value_name = "SOLVER")]
    pub solver: crate::DualSolver,
    /// Append every DeePC instance solved to FILE (JSON lines: the step,
    /// the past T_ini steps, the forecast, e), emptied at start: the
    /// fixtures of `cargo bench -p amod-deepc-core` are made this way.
    #[arg(long, value_name = "FILE")]
    pub record_instances: Option<PathBuf>,
    /// Keep the rolling window in FILE, and resume from it at start.
    #[arg(long, value_name = "FILE")]
    pub window: Option<PathBuf>,
    /// Record DeePC's data from the bus into FILE: the (u, w, y, e) of every
    /// upper step of the run served, in the format `amod-sim collect`
    /// writes, rewritten after every step. With --random against any fleet
    /// (ours, an external simulator, a real one), FILE is the data file
    /// `amod-deepc --data FILE` plans from (docs/deepc.md, "Recording").
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// With --record: keep the first N upper steps only.
    #[arg(long, value_name = "N", requires = "record")]
    pub record_steps: Option<usize>,
    /// The flags every node takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

impl Args {
    /// The node's configuration: reads the data and builds the DeePC model
    /// unless the node plans at random.
    pub fn config(&self, node: &NodeSetup) -> anyhow::Result<PlannerConfig> {
        let upper = &node.scenario.upper;
        let mode = if self.random || self.warmup_only {
            PlannerMode::Random
        } else {
            let path = self
                .data
                .as_deref()
                .context("--data FILE is required without --random")?;
            let data = CollectedData::read(path)?;
            let alpha = self.alpha.unwrap_or(upper.alpha);
            let mut settings =
                DeepcSettings::for_city(&node.city, &data, alpha, self.window.clone())
                    .with_context(|| {
                        format!("cannot build the DeePC model from {}", path.display())
                    })?;
            settings.solver = self.solver;
            settings.instances_file = self.record_instances.clone();
            if self.history_forecast {
                settings.forecast = ForecastSource::History;
            } else if node.wall_clock.is_some() {
                tracing::warn!(
                    "--own-clock without --history-forecast: a fleet without a clock publishes no forecast, so the node waits for one from another publisher on the forecast topic"
                );
            }
            PlannerMode::Deepc(settings)
        };
        Ok(PlannerConfig {
            fleet: node.fleet.clone(),
            regions: node.city.partition.count(),
            scenario: node.scenario.name.clone(),
            step_s: upper.step_s,
            mode,
            warmup_only: self.warmup_only,
            wall_clock: node.wall_clock.clone(),
            record: self.record.clone().map(|path| Record {
                path,
                steps: self.record_steps,
            }),
        })
    }
}
