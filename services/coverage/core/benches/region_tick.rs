//! One region tick of coverage control (partition + centroids) on the Futian
//! network when `AMOD_DATA_DIR` is set (else the built-in city), in its
//! largest region: many idle vehicles (300) with the scenario's r, and few
//! (10) with an unbounded r. Prints median and p99 over repeated ticks.
//!
//! `cargo bench -p amod-coverage-core`

use std::path::PathBuf;
use std::time::Instant;

use amod_city::{City, Scenario};
use amod_coverage_core::{Coverage, Generator, targets};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn city() -> City {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..");
    let data = std::env::var_os("AMOD_DATA_DIR")
        .map(PathBuf::from)
        .map(|d| if d.is_absolute() { d } else { root.join(d) });
    let file = if data.is_some() {
        "scenarios/shenzhen-futian.toml"
    } else {
        "scenarios/builtin.toml"
    };
    let scenario = Scenario::read(&root.join(file)).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("city: {file}");
    City::load(&scenario, data.as_deref()).unwrap_or_else(|e| panic!("{e}"))
}

fn main() {
    let city = city();
    let members = city.partition.members();
    let Some(region) = members.iter().max_by_key(|m| m.len()) else {
        return;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut coverage = Coverage::new(city.network.node_count());
    for (label, vehicles, r) in [
        (
            "300 idle vehicles, r = scenario",
            300usize,
            city.scenario.lower.radius_s,
        ),
        ("10 idle vehicles, r = unbounded", 10, f64::INFINITY),
    ] {
        let mut times = Vec::new();
        for _ in 0..500 {
            let generators: Vec<Generator> = (0..vehicles)
                .map(|k| Generator {
                    vehicle: k as u32 + 1,
                    node: region[rng.random_range(0..region.len())],
                })
                .collect();
            let start = Instant::now();
            let t = targets(
                &mut coverage,
                &city.network,
                &city.paths,
                &city.density,
                &generators,
                region,
                r,
            );
            times.push(start.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(t);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "{label:<34} region of {} nodes: median {:7.1} µs, p99 {:7.1} µs",
            region.len(),
            times[times.len() / 2],
            times[times.len() * 99 / 100]
        );
    }
}
