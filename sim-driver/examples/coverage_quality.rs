//! Diagnostic: how well the available vehicles cover the demand, per policy.
//!
//! `cargo run --release -p sim-driver --example coverage_quality -- SCENARIO SEED [POLICY ...]`
//! (relative data paths against `AMOD_DATA_DIR`; policies default to `none
//! lower`). Every 15 min of the window it takes the fleet's state and
//! measures, for a request origin drawn from the demand model, the travel
//! time of the nearest available (empty) vehicle, and the share of origins
//! with one within `T_w`; per origin region and overall.

use amod_bus::{Shutdown, ZenohArgs};
use amod_city::{City, Scenario};
use sim_driver::experiment::job_settings;
use sim_driver::run::Policy;
use std::sync::Arc;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "scenarios/builtin.toml".into());
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let mut policies: Vec<Policy> = args
        .map(|p| <Policy as clap::ValueEnum>::from_str(&p, false).map_err(anyhow::Error::msg))
        .collect::<Result<_, _>>()?;
    if policies.is_empty() {
        policies = vec![Policy::None, Policy::Lower];
    }
    let scenario = Scenario::read(std::path::Path::new(&path))?;
    let data = std::env::var_os("AMOD_DATA_DIR").map(std::path::PathBuf::from);
    let city = Arc::new(City::load(&scenario, data.as_deref())?);
    let origin = city.demand.origin_probability();
    let regions = city.partition.count();
    let region_mass: Vec<f64> = (0..regions)
        .map(|r| {
            origin
                .iter()
                .enumerate()
                .filter(|&(q, _)| city.partition.region_of[q] as usize == r)
                .map(|(_, p)| p)
                .sum()
        })
        .collect();
    let max_wait = scenario.matching.max_wait_s;
    let (w0, w1) = scenario.window();
    for policy in policies {
        // Per snapshot: per region (mean nearest time, share within T_w, available vehicles).
        let mut rows: Vec<Vec<(f64, f64, usize)>> = Vec::new();
        let mut t = w0 + 900.0;
        while t < w1 {
            let settings = job_settings(policy, seed, scenario.fleet.vehicles, "quality");
            let session = ZenohArgs::default().open().await?;
            let (trigger, shutdown) = Shutdown::new();
            let embedded = sim_driver::launch::spawn_for_run(
                &session, &city, &settings, None, true, &shutdown,
            );
            let (mut sim, config, _) = sim_driver::run::prepare(&city, &settings);
            sim.set_snapshot_time(t);
            sim_driver::fleet::run(&session, &mut sim, &config, shutdown, &mut |_, _| {}).await?;
            trigger.trigger();
            embedded.join().await?;
            let Some((_, vehicles)) = sim.snapshot() else {
                anyhow::bail!("no snapshot at {t}");
            };
            let available: Vec<(u32, f64)> = vehicles
                .iter()
                .filter(|v| v.status.is_available())
                .map(|v| (v.next, (v.edge_time_s - v.progress_s).max(0.0)))
                .collect();
            let mut per_region = vec![(0.0, 0.0, 0usize); regions];
            for v in &available {
                per_region[city.partition.region_of[v.0 as usize] as usize].2 += 1;
            }
            for (q, &p) in origin.iter().enumerate() {
                if p == 0.0 {
                    continue;
                }
                let nearest = available
                    .iter()
                    .map(|&(node, rest)| rest + f64::from(city.paths.time_s(node, q as u32)))
                    .fold(f64::INFINITY, f64::min);
                let r = city.partition.region_of[q] as usize;
                let w = p / region_mass[r];
                per_region[r].0 += w * nearest.min(3600.0);
                per_region[r].1 += w * f64::from(u8::from(nearest <= max_wait));
            }
            rows.push(per_region);
            t += 900.0;
        }
        let n = rows.len() as f64;
        println!("{} (seed {seed}, {} snapshots):", policy.name(), rows.len());
        let mut overall = (0.0, 0.0);
        for r in 0..regions {
            let time = rows.iter().map(|s| s[r].0).sum::<f64>() / n;
            let within = rows.iter().map(|s| s[r].1).sum::<f64>() / n;
            let count = rows.iter().map(|s| s[r].2 as f64).sum::<f64>() / n;
            overall.0 += region_mass[r] * time;
            overall.1 += region_mass[r] * within;
            println!(
                "  region {r}: nearest empty vehicle {time:6.1} s, within T_w {:5.1} %, {count:5.1} empty",
                100.0 * within
            );
        }
        println!(
            "  all:      nearest empty vehicle {:6.1} s, within T_w {:5.1} %",
            overall.0,
            100.0 * overall.1
        );
    }
    Ok(())
}
