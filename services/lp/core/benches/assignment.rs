//! The LP baseline's assignment at the sizes a Futian tick sees: up to 300
//! idle vehicles against tens of pending requests, and a square worst case.
//! Prints median and p99 over repeated solves.
//!
//! `cargo bench -p amod-lp-core`

use std::time::Instant;

use amod_lp_core::assign;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (vehicles, requests) in [(300usize, 10usize), (300, 60), (100, 100), (300, 300)] {
        let mut times = Vec::new();
        for _ in 0..50 {
            let costs: Vec<f64> = (0..vehicles * requests)
                .map(|_| rng.random_range(0.0..900.0))
                .collect();
            let start = Instant::now();
            let a = assign(&costs, vehicles, requests);
            times.push(start.elapsed().as_secs_f64() * 1e6);
            assert!(a.is_ok_and(|a| a.pairs.len() == vehicles.min(requests)));
        }
        times.sort_by(f64::total_cmp);
        println!(
            "{vehicles} vehicles × {requests} requests: median {:.0} µs, p99 {:.0} µs",
            times[times.len() / 2],
            times[times.len() * 99 / 100]
        );
    }
}
