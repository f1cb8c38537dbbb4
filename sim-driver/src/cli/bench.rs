//! `amod-sim bench`: the simulator's speed, with and without the bus.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use amod_bus::{Session, Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use anyhow::Context;
use serde::Serialize;
use sim_driver::fleet::{self, ClockMode};
use sim_driver::run::{self as runs, Policy, RunSettings, Warmup};
use sim_driver::stand_in::{self, Behaviour};

/// Arguments of `amod-sim bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Scenario file (TOML), e.g. scenarios/shenzhen-futian.toml.
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Directory against which the scenario's relative data paths are resolved.
    #[arg(long, value_name = "DIR", env = "AMOD_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object per case instead of a table.
    #[arg(long)]
    json: bool,
    /// Skip the long cases (3000 vehicles, 500 simulated hours).
    #[arg(long)]
    quick: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bus {
    /// The simulator core alone.
    None,
    /// The fleet node over Zenoh, nobody answering (policy `none`).
    Fleet,
    /// A stand-in region node answering every tick on the same session.
    StandInSameSession,
    /// A stand-in region node on a second session over loopback TCP.
    StandInTcp,
}

struct Case {
    name: &'static str,
    vehicles_factor: usize,
    demand_factor: f64,
    window_h: Option<f64>,
    bus: Bus,
}

#[derive(Debug, Serialize)]
struct Figures {
    case: &'static str,
    vehicles: usize,
    requests: u64,
    simulated_h: f64,
    answer_rate: f64,
    wall_s: f64,
    warmup_wall_s: f64,
    window_wall_s: f64,
    ticks: u64,
    bus_per_tick_us: f64,
}

fn scaled(base: &Scenario, case: &Case) -> Scenario {
    let mut s = base.clone();
    s.fleet.vehicles *= case.vehicles_factor;
    s.demand.requests_per_hour *= case.demand_factor;
    if let Some(h) = case.window_h {
        s.time.window_s = h * 3600.0;
        s.time.warmup_s = 0.0;
    }
    s
}

async fn measure(city: Arc<City>, case: &Case, seed: u64) -> anyhow::Result<Figures> {
    let settings = RunSettings {
        policy: Policy::None,
        seed,
        vehicles: city.scenario.fleet.vehicles,
        mode: ClockMode::Lockstep {
            answer_timeout: Duration::from_secs(10),
        },
        fleet: format!("bench-{}", std::process::id()),
        startup_timeout: Duration::from_secs(10),
        forecast: Default::default(),
        warmup: Warmup::Idle,
        strict: true,
    };
    let (mut sim, mut config, _) = runs::prepare(&city, &settings);
    let window_start = sim.params().window.0;
    let simulated_h = config.end_s / 3600.0;
    let start = Instant::now();
    let (warmup, ticks, bus_per_tick_us) = if case.bus == Bus::None {
        sim.advance_to(window_start);
        let warmup = start.elapsed();
        sim.advance_to(config.end_s);
        (warmup, 0, 0.0)
    } else {
        let (trigger, shutdown) = Shutdown::new();
        let (fleet_session, node_session): (Session, Session) = if case.bus == Bus::StandInTcp {
            // The fleet listens on a free loopback port; the stand-in connects.
            amod_bus::linked_loopback_sessions().await?
        } else {
            let session = ZenohArgs::default().open().await?;
            (session.clone(), session)
        };
        if matches!(case.bus, Bus::StandInSameSession | Bus::StandInTcp) {
            let regions: Vec<u32> = (0..city.partition.count() as u32).collect();
            tokio::spawn(stand_in::run(
                node_session.clone(),
                config.fleet.clone(),
                regions.clone(),
                Behaviour::Empty,
                shutdown.clone(),
            ));
            config.expected_regions = regions;
            config.control_from_s = 0.0;
        }
        let stats = fleet::run(&fleet_session, &mut sim, &config, shutdown, &mut |_, _| {}).await?;
        trigger.trigger();
        let _ = node_session.close().await;
        let _ = fleet_session.close().await;
        let per_tick = stats.bus.as_secs_f64() * 1e6 / stats.ticks.max(1) as f64;
        (stats.warmup, stats.ticks, per_tick)
    };
    let wall = start.elapsed();
    Ok(Figures {
        case: case.name,
        vehicles: city.scenario.fleet.vehicles,
        requests: sim.metrics().requests,
        simulated_h,
        answer_rate: sim.metrics().summary().answer_rate,
        wall_s: wall.as_secs_f64(),
        warmup_wall_s: warmup.as_secs_f64(),
        window_wall_s: (wall - warmup.min(wall)).as_secs_f64(),
        ticks,
        bus_per_tick_us,
    })
}

/// Runs every benchmark case and prints the figures.
pub async fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let base = Scenario::read(&args.scenario)?;
    let mut cases = vec![
        Case {
            name: "none, core only",
            vehicles_factor: 1,
            demand_factor: 1.0,
            window_h: None,
            bus: Bus::None,
        },
        Case {
            name: "none, fleet node over zenoh",
            vehicles_factor: 1,
            demand_factor: 1.0,
            window_h: None,
            bus: Bus::Fleet,
        },
        Case {
            name: "stand-in answering every tick, same session",
            vehicles_factor: 1,
            demand_factor: 1.0,
            window_h: None,
            bus: Bus::StandInSameSession,
        },
        Case {
            name: "stand-in answering every tick, loopback tcp",
            vehicles_factor: 1,
            demand_factor: 1.0,
            window_h: None,
            bus: Bus::StandInTcp,
        },
    ];
    if !args.quick {
        cases.extend([
            Case {
                name: "3000 vehicles, 10x demand, core only",
                vehicles_factor: 10,
                demand_factor: 10.0,
                window_h: None,
                bus: Bus::None,
            },
            Case {
                name: "3000 vehicles, 10x demand, fleet node over zenoh",
                vehicles_factor: 10,
                demand_factor: 10.0,
                window_h: None,
                bus: Bus::Fleet,
            },
            Case {
                name: "500 simulated hours, fleet node over zenoh",
                vehicles_factor: 1,
                demand_factor: 1.0,
                window_h: Some(500.0),
                bus: Bus::Fleet,
            },
        ]);
    }
    if !args.json {
        println!(
            "{:<50} {:>8} {:>8} {:>9} {:>8} {:>9} {:>9} {:>7} {:>10}",
            "case",
            "vehicles",
            "requests",
            "sim h",
            "wall s",
            "warm-up s",
            "window s",
            "ticks",
            "bus µs/tick"
        );
    }
    for case in &cases {
        let scenario = scaled(&base, case);
        let city = Arc::new(
            City::load(&scenario, args.data_dir.as_deref())
                .with_context(|| format!("cannot load {}", args.scenario.display()))?,
        );
        let f = measure(city, case, args.seed).await?;
        if args.json {
            println!("{}", serde_json::to_string(&f)?);
        } else {
            println!(
                "{:<50} {:>8} {:>8} {:>9.1} {:>8.3} {:>9.3} {:>9.3} {:>7} {:>10.1}",
                f.case,
                f.vehicles,
                f.requests,
                f.simulated_h,
                f.wall_s,
                f.warmup_wall_s,
                f.window_wall_s,
                f.ticks,
                f.bus_per_tick_us
            );
        }
    }
    Ok(())
}
