//! `amod-sim run`: one scenario under one policy, over Zenoh.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Shutdown, ZenohArgs};
use anyhow::Context;
use sim_driver::fleet::ClockMode;
use sim_driver::run::{Policy, RunReport, RunSettings, Warmup};

use super::{ScenarioArgs, progress_printer};

/// Arguments of `amod-sim run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Repositioning policy.
    #[arg(long, value_enum, default_value = "none")]
    policy: Policy,
    /// Fleet size (default: the scenario's). A larger fleet is the same
    /// vehicles plus more, placed uniformly at random at the start.
    #[arg(long, value_parser = super::at_least_one)]
    vehicles: Option<usize>,
    /// Seed of the fleet and the requests (default: the scenario's first seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object with the metrics instead of text.
    #[arg(long)]
    json: bool,
    /// Write the time series (empty vehicles per region, states; per minute) as CSV into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Live mode: never wait for the nodes; pace simulated time by the wall clock.
    #[arg(long)]
    live: bool,
    /// In live mode, simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0, requires = "live", value_name = "X", value_parser = super::positive)]
    speed: f64,
    /// In live mode, behave like a real fleet: publish no clock (and no
    /// forecast); the nodes act on their own wall clocks (`--own-clock
    /// --clock-speed X --clock-seed SEED`, X the --speed), which number the
    /// ticks from the Unix epoch. The run starts at the next upper-step
    /// boundary of that clock. Needs `--warmup idle`.
    #[arg(long, requires = "live")]
    no_clock: bool,
    /// Lockstep: longest wait for one tick's answers, seconds.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS", value_parser = super::positive)]
    answer_timeout: f64,
    /// Longest wait for the policy's nodes to come up, seconds.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS", value_parser = super::non_negative)]
    startup_timeout: f64,
    /// Deployment name: every key is under amod/<FLEET>/.
    #[arg(long, default_value = "default", value_name = "NAME")]
    fleet: String,
    /// α of the DeePC objective (default: the scenario's upper.alpha).
    #[arg(long)]
    alpha: Option<f64>,
    /// DeePC's demand forecast: `oracle` (the true future counts), `noisy:<SNR dB>`
    /// (the oracle with Gaussian noise on each OD cell) or `history` (the
    /// mean of the last T_ini steps, from the past only).
    #[arg(long, default_value = "oracle", value_parser = parse_forecast, value_name = "KIND")]
    forecast: ForecastChoice,
    /// What solves DeePC's dual QP at every step: `active-set` (the
    /// certified active-set method, warm-started, falling back to Clarabel;
    /// docs/deepc.md) or `clarabel` (the interior-point reference).
    #[arg(long, value_enum, default_value = "active-set", value_name = "SOLVER")]
    deepc_solver: amod_deepc::DualSolver,
    /// Append every DeePC instance the node solves to FILE (JSON lines,
    /// emptied at start; `amod-deepc --record-instances`): what
    /// `services/deepc/core/bench/record-fixture.sh` makes its fixture of.
    #[arg(long, value_name = "FILE")]
    deepc_record_instances: Option<std::path::PathBuf>,
    /// What controls the fleet during the warm-up before the evaluation
    /// window: `collection`, the data-collection policy (random transfer
    /// ratios and coverage), identical for every policy; or `idle`, nothing.
    #[arg(long, value_enum, default_value = "collection")]
    warmup: Warmup,
    /// Lockstep: stop the run when a region node does not answer a tick
    /// within --answer-timeout. Without it, that region goes uncontrolled,
    /// the run goes on without waiting for it, takes it back when it answers
    /// again, and the report's `degraded` says which region and which ticks.
    #[arg(long)]
    strict: bool,
    /// Serve the live dashboard (docs/dashboard.md) on ADDR, e.g.
    /// 127.0.0.1:8080, from the start of the run to its end: the map, the
    /// plan, the series, which nodes are alive; /api/state for scripts.
    #[arg(long, value_name = "ADDR")]
    dashboard: Option<std::net::SocketAddr>,
    /// Zenoh session. Without --connect/--listen/--config every node runs
    /// inside this process on one isolated session; with them, the policy's
    /// nodes are external processes reached through the given endpoints.
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// The `--forecast` choice.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ForecastChoice {
    /// The true future counts.
    Oracle,
    /// The oracle with Gaussian noise at this SNR, dB.
    Noisy(f64),
    /// The mean of the last T_ini steps (DeePC's own, from the past).
    History,
}

/// Parses `--forecast`: `oracle`, `noisy:<finite SNR dB>` or `history`.
fn parse_forecast(text: &str) -> Result<ForecastChoice, String> {
    match text {
        "oracle" => Ok(ForecastChoice::Oracle),
        "history" => Ok(ForecastChoice::History),
        _ => match text.strip_prefix("noisy:").map(str::parse::<f64>) {
            Some(Ok(snr)) if snr.is_finite() => Ok(ForecastChoice::Noisy(snr)),
            _ => Err(format!(
                "unknown forecast {text:?}: use oracle, noisy:<SNR dB> (e.g. noisy:15) or history"
            )),
        },
    }
}

/// Checks the flags, runs the scenario (with the policy's nodes in this
/// process unless the Zenoh flags name external ones), writes the time
/// series if asked, and prints the report on stdout.
pub async fn run(args: &RunArgs) -> anyhow::Result<()> {
    if args.no_clock && args.warmup == Warmup::Collection {
        anyhow::bail!(
            "--no-clock needs --warmup idle: nodes on their own clocks cannot be told that a warm-up is in progress"
        );
    }
    if let Some(dir) = &args.out {
        super::check_out_dir(dir)?;
    }
    // Listening first: a taken port is told before anything runs.
    let dashboard_listener = match args.dashboard {
        Some(addr) => Some(amod_dashboard::bind(addr).await?),
        None => None,
    };
    let city = Arc::new(args.scenario.load()?);
    let settings = RunSettings {
        policy: args.policy,
        seed: args.seed.unwrap_or(city.scenario.seeds[0]),
        vehicles: args.vehicles.unwrap_or(city.scenario.fleet.vehicles),
        mode: if args.live {
            ClockMode::Live {
                speed: args.speed,
                publish_clock: !args.no_clock,
            }
        } else {
            ClockMode::Lockstep {
                answer_timeout: Duration::from_secs_f64(args.answer_timeout),
            }
        },
        fleet: args.fleet.clone(),
        startup_timeout: Duration::from_secs_f64(args.startup_timeout),
        // `history` is DeePC's own forecast (set on its settings below):
        // the fleet then publishes the oracle, which DeePC ignores.
        forecast: match args.forecast {
            ForecastChoice::Noisy(snr_db) => sim_driver::fleet::Forecast::Noisy { snr_db },
            _ => sim_driver::fleet::Forecast::Oracle,
        },
        warmup: args.warmup,
        strict: args.strict,
    };
    let (trigger, shutdown) = Shutdown::new();
    amod_bus::trigger_on_signals(trigger);
    // DeePC needs collected data: cached, or collected first.
    let deepc = if args.policy.uses_deepc() && !args.zenoh.is_external() {
        let data = args.scenario.deepc_data(&city, &shutdown).await?;
        let alpha = args.alpha.unwrap_or(city.scenario.upper.alpha);
        let mut settings = sim_driver::collect::deepc_settings(&city, &data, alpha)?;
        if args.forecast == ForecastChoice::History {
            settings.forecast = amod_deepc::ForecastSource::History;
        }
        settings.solver = args.deepc_solver;
        settings.instances_file = args.deepc_record_instances.clone();
        Some(settings)
    } else {
        None
    };
    let session = args.zenoh.open().await?;
    // The dashboard is a node like the others, on this session; it stops
    // when the run does.
    let (dashboard_stop, dashboard_shutdown) = Shutdown::new();
    let dashboard = dashboard_listener.map(|listener| {
        tokio::spawn(amod_dashboard::serve(
            listener,
            session.clone(),
            city.clone(),
            args.fleet.clone(),
            dashboard_shutdown,
        ))
    });
    let mut progress =
        progress_printer(format!("{} seed {}", settings.policy.name(), settings.seed));
    // Without external endpoints the policy's nodes run here, on this
    // session; the warm-up's stand-ins always do.
    let result = sim_driver::launch::run_with_nodes(
        &session,
        &session,
        &city,
        &settings,
        deepc,
        !args.zenoh.is_external(),
        shutdown,
        &mut progress,
    )
    .await;
    dashboard_stop.trigger();
    if let Some(dashboard) = dashboard {
        match dashboard.await {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!("the dashboard failed: {e}"),
            Err(e) => tracing::warn!("the dashboard stopped abnormally: {e}"),
        }
    }
    let _ = session.close().await;
    let (report, sim) = result?;
    if let Some(dir) = &args.out {
        sim_driver::run::write_series(dir, &sim)
            .with_context(|| format!("cannot write the time series into {}", dir.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_text(&report);
    }
    Ok(())
}

/// Prints the report as text on stdout: a title line and four indented
/// lines of metrics.
fn print_text(report: &RunReport) {
    println!(
        "{} | {} | seed {} | {} vehicles\n  requests {}  answered {}  cancelled {}\n  answer rate {:.1} %  mean wait {:.1} s  rebalancing {:.1} km  VUR {:.1} %  (serving share {:.1} %)\n  cancelled by region {:?}\n  rejected messages {}  ticks {}  wall {:.2} s (warm-up {:.2} s)",
        report.scenario,
        report.policy,
        report.seed,
        report.vehicles,
        report.summary.requests,
        report.summary.answered,
        report.summary.cancelled,
        100.0 * report.summary.answer_rate,
        report.summary.mean_wait_s,
        report.summary.rebalancing_km,
        100.0 * report.summary.vur,
        100.0 * report.summary.serving_share,
        report.summary.cancelled_by_region,
        report.rejected_messages,
        report.ticks,
        report.wall_s,
        report.warmup_wall_ms / 1000.0
    );
}
