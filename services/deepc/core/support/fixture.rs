//! The committed fixture `bench/fixture-builtin.json` (written by
//! `bench/record-fixture.sh`): the built-in city's collected data at the
//! paper's size and the consecutive instances of one `upper+lower` run; and
//! the pieces of a DeePC node's instance record (its header's `dims` and
//! `weights`, an instance's forecast and `e`) that the fixture shares.
//! Used by the benchmark and the examples (`#[path]`).

#![allow(dead_code)]

use amod_deepc_core::{Dims, Online, Sample, Weights};
use serde_json::Value;

/// An array of numbers (an empty one if `v` is not an array).
pub fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// The sizes of a record's or the fixture's `dims`.
pub fn dims_of(v: &Value) -> Dims {
    let size = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("dims.{k}")) as usize;
    Dims {
        regions: size("regions"),
        t_ini: size("t_ini"),
        horizon: size("horizon"),
    }
}

/// The cost of a record's or the fixture's `weights`.
pub fn weights_of(w: &Value) -> Weights {
    let number = |k: &str| w[k].as_f64().unwrap_or_else(|| panic!("weights.{k}"));
    Weights {
        alpha: number("alpha"),
        q: numbers(&w["q"]),
        r: numbers(&w["r"]),
        lambda_g: number("lambda_g"),
        lambda_y: number("lambda_y"),
    }
}

/// The online inputs of an instance (its `requests_from`, `requests_to`,
/// `N × R` each, and `empty`) with the past `past`.
pub fn online_of(past: Vec<Sample>, instance: &Value, dims: Dims) -> Online {
    let r = dims.regions;
    let from = numbers(&instance["requests_from"]);
    let to = numbers(&instance["requests_to"]);
    Online {
        past,
        forecast: (0..dims.horizon)
            .map(|i| {
                (
                    from[i * r..(i + 1) * r].to_vec(),
                    to[i * r..(i + 1) * r].to_vec(),
                )
            })
            .collect(),
        empty: numbers(&instance["empty"]),
    }
}

/// A fixture sample: `u` (R × R), `w^O`, `w^D`, `y` in one array.
fn sample(v: &Value, r: usize) -> Sample {
    let x = numbers(v);
    let m = r * r;
    Sample {
        u: x[..m].to_vec(),
        w_o: x[m..m + r].to_vec(),
        w_d: x[m + r..m + 2 * r].to_vec(),
        y: x[m + 2 * r..m + 3 * r].to_vec(),
    }
}

/// The fixture's dims, weights, data and instances.
pub fn fixture() -> (Dims, Weights, Vec<Sample>, Vec<Online>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/bench/fixture-builtin.json");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let f: Value = serde_json::from_str(&text).expect("the fixture is JSON");
    let dims = dims_of(&f["dims"]);
    let weights = weights_of(&f["weights"]);
    let r = dims.regions;
    let data = f["data"]
        .as_array()
        .expect("data")
        .iter()
        .map(|s| sample(s, r))
        .collect();
    let instances = f["instances"]
        .as_array()
        .expect("instances")
        .iter()
        .map(|inst| {
            let past = inst["past"]
                .as_array()
                .expect("past")
                .iter()
                .map(|k| sample(&f["past_steps"][k.to_string()], r))
                .collect();
            online_of(past, inst, dims)
        })
        .collect();
    (dims, weights, data, instances)
}
