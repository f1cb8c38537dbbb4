//! Solves every instance of a DeePC node's record (`amod-deepc
//! --record-instances`, `amod-sim run --deepc-record-instances`) by the
//! Clarabel path and by the fast path (warm-started from the instance
//! before), and by Clarabel at tolerance 1e-10, and counts the plans whose
//! whole vehicles `floor(u*)` differ:
//!
//! `cargo run --release -p amod-deepc-core --example compare_record -- DATA.json RECORD.jsonl`
//!
//! DATA.json is the node's `--data` file (`amod-sim collect`).

#[path = "../support/fixture.rs"]
mod fixture;

use amod_deepc_core::{Model, Sample, WarmStart};
use fixture::{dims_of, numbers, online_of, weights_of};
use serde_json::Value;

/// A step of a data file or a record: `{u, w_o, w_d, y, …}`.
fn sample(s: &Value) -> Sample {
    Sample {
        u: numbers(&s["u"]),
        w_o: numbers(&s["w_o"]),
        w_d: numbers(&s["w_d"]),
        y: numbers(&s["y"]),
    }
}

fn read(path: &str) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| {
        eprintln!("cannot read {path}: {e}");
        std::process::exit(1)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [data_path, record_path] = args.as_slice() else {
        eprintln!("usage: compare_record DATA.json RECORD.jsonl");
        std::process::exit(2);
    };
    let data: Value = serde_json::from_str(&read(data_path)).expect("the data file is JSON");
    let samples: Vec<Sample> = data["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(sample)
        .collect();
    let text = read(record_path);
    let mut lines = text
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).expect("JSON lines"));
    let header = lines.next().expect("a header line");
    let dims = dims_of(&header["dims"]);
    let weights = weights_of(&header["weights"]);
    let model = Model::new(&samples, dims, weights).unwrap_or_else(|e| panic!("{e}"));
    let mut warm = WarmStart::default();
    let (mut plans, mut differing, mut fallbacks) = (0, 0, 0);
    // Against Clarabel at tolerance 1e-10: the fast path, the Clarabel path.
    let (mut fast_off_tight, mut clarabel_off_tight) = (0, 0);
    let (mut largest_u, mut largest_theta) = (0.0f64, 0.0f64);
    for inst in lines {
        let past = inst["past"]
            .as_array()
            .expect("past")
            .iter()
            .map(sample)
            .collect();
        let online = online_of(past, &inst, dims);
        let reference = model.solve(&online, 10.0);
        let fast = model.solve_fast(&online, 10.0, &mut warm);
        let tight = model.solve_to(&online, 60.0, Some(1e-10));
        fast_off_tight += usize::from(fast.transfers != tight.transfers);
        clarabel_off_tight += usize::from(reference.transfers != tight.transfers);
        plans += 1;
        fallbacks += usize::from(warm.fell_back);
        if fast.transfers != reference.transfers {
            differing += 1;
            eprintln!(
                "step {}: floor(u*) {:?} against Clarabel's {:?}",
                inst["step"], fast.transfers, reference.transfers
            );
        }
        if let (Some(a), Some(b)) = (fast.optimum.first(), reference.optimum.first()) {
            for (x, y) in a.iter().zip(b) {
                largest_u = largest_u.max((x - y).abs());
            }
        }
        for (x, y) in fast.ratios.iter().zip(&reference.ratios) {
            largest_theta = largest_theta.max((x - y).abs());
        }
    }
    println!(
        "{plans} plans: floor(u*) differs in {differing}; largest |Δu*| {largest_u:.1e}, largest |Δθ| {largest_theta:.1e}; {fallbacks} fell back to Clarabel; against Clarabel at tolerance 1e-10, floor(u*) differs in {fast_off_tight} (fast path) and {clarabel_off_tight} (Clarabel path)"
    );
}
