//! Diagnostic: waiting times of the same requests under two policies.
//!
//! `cargo run --release -p sim-driver --example paired_wait -- SCENARIO SEED [nearest|cell]`
//! (relative data paths against `AMOD_DATA_DIR`; the third argument
//! overrides the scenario's `demand.od_ends`). Prints, for `none` and
//! `lower`, the mean wait over all answered requests, and over the requests
//! both answered, with the mean match delay and pickup drive split out; the
//! share of answered requests whose vehicle stood on the origin node when
//! matched (a pickup drive of 0 s); and the same per origin region.

use amod_bus::Shutdown;
use amod_city::scenario::OdEnds;
use amod_city::{City, Scenario};
use sim_driver::experiment::{Link, job_settings, run_embedded};
use sim_driver::run::Policy;
use std::sync::Arc;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "scenarios/builtin.toml".into());
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let mut scenario = Scenario::read(std::path::Path::new(&path))?;
    match args.next().as_deref() {
        None => {}
        Some("nearest") => scenario.demand.od_ends = OdEnds::Nearest,
        Some("cell") => scenario.demand.od_ends = OdEnds::Cell,
        Some(other) => anyhow::bail!("od ends must be `nearest` or `cell`, not `{other}`"),
    }
    let data = std::env::var_os("AMOD_DATA_DIR").map(std::path::PathBuf::from);
    let city = Arc::new(City::load(&scenario, data.as_deref())?);
    let mut outcomes = Vec::new();
    // (origin, issued in the window) of every request: the same stream for both.
    let mut stream: Vec<(u32, bool)> = Vec::new();
    for policy in [Policy::None, Policy::Lower] {
        let settings = job_settings(policy, seed, scenario.fleet.vehicles, "paired");
        let (_trigger, shutdown) = Shutdown::new();
        let (_, sim) = run_embedded(
            &city,
            &settings,
            None,
            Link::Shared,
            shutdown,
            &mut |_, _| {},
        )
        .await?;
        let (w0, w1) = sim.params().window;
        let per_request: Vec<Option<(f64, f64)>> = (0..sim.requests().len())
            .map(|r| {
                let issue = sim.requests()[r].issue_s;
                if issue < w0 || issue >= w1 {
                    return None;
                }
                let (matched, picked, _) = sim.request_outcome(r);
                Some((matched? - issue, picked? - matched?))
            })
            .collect();
        stream = sim
            .requests()
            .iter()
            .map(|r| (r.origin, r.issue_s >= w0 && r.issue_s < w1))
            .collect();
        outcomes.push((policy, per_request));
    }
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    for (policy, o) in &outcomes {
        let waits: Vec<f64> = o.iter().flatten().map(|(d, p)| d + p).collect();
        let delays: Vec<f64> = o.iter().flatten().map(|(d, _)| *d).collect();
        // A pickup drive under a second: the vehicle was already at the origin.
        let at_origin = o.iter().flatten().filter(|(_, p)| *p < 1.0).count();
        println!(
            "{:<6} answered {:5}: mean wait {:6.1} s (match delay {:5.1} s + pickup drive {:6.1} s); \
             vehicle at the origin for {:4} ({:4.1} %)",
            policy.name(),
            waits.len(),
            mean(&waits),
            mean(&delays),
            mean(&waits) - mean(&delays),
            at_origin,
            100.0 * at_origin as f64 / waits.len().max(1) as f64
        );
    }
    let both: Vec<usize> = (0..outcomes[0].1.len())
        .filter(|&r| outcomes[0].1[r].is_some() && outcomes[1].1[r].is_some())
        .collect();
    for (policy, o) in &outcomes {
        let waits: Vec<f64> = both
            .iter()
            .filter_map(|&r| o[r])
            .map(|(d, p)| d + p)
            .collect();
        println!(
            "{:<6} on the {} requests both answered: mean wait {:6.1} s",
            policy.name(),
            both.len(),
            mean(&waits)
        );
    }
    // Per origin region: issued, answered, mean match delay and pickup drive.
    let regions = city.partition.count();
    println!("by origin region: issued | policy answered, delay + drive = wait");
    for region in 0..regions {
        let of_region: Vec<usize> = (0..outcomes[0].1.len())
            .filter(|&r| {
                stream[r].1 && city.partition.region_of[stream[r].0 as usize] as usize == region
            })
            .collect();
        let issued = of_region.len();
        let mut line = format!("region {region}: {issued:5}");
        for (policy, o) in &outcomes {
            let answered: Vec<(f64, f64)> = of_region.iter().filter_map(|&r| o[r]).collect();
            let delay = mean(&answered.iter().map(|a| a.0).collect::<Vec<_>>());
            let drive = mean(&answered.iter().map(|a| a.1).collect::<Vec<_>>());
            line += &format!(
                " | {} {:5} ({:5.1}%), {:5.1} + {:6.1} = {:6.1} s",
                policy.name(),
                answered.len(),
                100.0 * answered.len() as f64 / issued.max(1) as f64,
                delay,
                drive,
                delay + drive
            );
        }
        println!("{line}");
    }
    let only_lower: Vec<f64> = (0..outcomes[1].1.len())
        .filter(|&r| outcomes[0].1[r].is_none())
        .filter_map(|r| outcomes[1].1[r])
        .map(|(d, p)| d + p)
        .collect();
    println!(
        "lower  on the {} requests only it answered: mean wait {:6.1} s",
        only_lower.len(),
        mean(&only_lower)
    );
    Ok(())
}
