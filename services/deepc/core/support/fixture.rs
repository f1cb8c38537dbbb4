//! The committed fixture `bench/fixture-builtin.json` (written by
//! `bench/record-fixture.sh`): the built-in city's collected data at the
//! paper's size and the consecutive instances of one `upper+lower` run.
//! Shared by the benchmark and the `export_duals` example (`#[path]`).

use amod_deepc_core::{Dims, Online, Sample, Weights};
use serde_json::Value;

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array of numbers")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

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
    let size = |k: &str| f["dims"][k].as_u64().expect("a size") as usize;
    let dims = Dims {
        regions: size("regions"),
        t_ini: size("t_ini"),
        horizon: size("horizon"),
    };
    let r = dims.regions;
    let w = &f["weights"];
    let weights = Weights {
        alpha: w["alpha"].as_f64().expect("alpha"),
        q: numbers(&w["q"]),
        r: numbers(&w["r"]),
        lambda_g: w["lambda_g"].as_f64().expect("lambda_g"),
        lambda_y: w["lambda_y"].as_f64().expect("lambda_y"),
    };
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
            let (from, to) = (
                numbers(&inst["requests_from"]),
                numbers(&inst["requests_to"]),
            );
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
                empty: numbers(&inst["empty"]),
            }
        })
        .collect();
    (dims, weights, data, instances)
}
