//! Writes the dual QP of every instance of the committed fixture, with the
//! fast path's answer and time, for `bench/compare.py` (solvers of other
//! projects on the very same problems):
//!
//! `cargo run --release -p amod-deepc-core --example export_duals -- OUT.json`
//!
//! The file: `hessian` (n × n, row after row), `free` (the first entries
//! without a bound), and per instance `linear`, `objective` (the dual's
//! optimum as the fast path found it: `½ νᵀPν + linearᵀν`) and `warm_ms`
//! (its time, warm-started from the instance before).

#[path = "../support/fixture.rs"]
mod fixture;

use std::time::Instant;

use amod_deepc_core::Model;
use amod_deepc_core::bound_qp::{self, BoundQp, Settings, Workspace};

fn main() {
    let Some(out) = std::env::args().nth(1) else {
        eprintln!("usage: export_duals OUT.json");
        std::process::exit(2);
    };
    let (dims, weights, data, instances) = fixture::fixture();
    let model = Model::new(&data, dims, weights).unwrap_or_else(|e| panic!("{e}"));
    let mut hessian = None;
    let mut free = 0;
    let mut exported = Vec::new();
    let (mut workspace, mut active) = (Workspace::default(), None::<Vec<bool>>);
    for online in &instances {
        let Some(dual) = model.dual_qp(online) else {
            eprintln!("an instance without a usable dual: skipped");
            continue;
        };
        let qp = BoundQp {
            hessian: dual.hessian,
            linear: &dual.linear,
            free: dual.free,
        };
        let t = Instant::now();
        let found =
            bound_qp::solve_in(&qp, active.as_deref(), &Settings::default(), &mut workspace);
        let warm_ms = t.elapsed().as_secs_f64() * 1000.0;
        if !found.certified {
            eprintln!("an instance the active-set method did not certify: skipped");
            continue;
        }
        active = Some(found.active.clone());
        free = dual.free;
        let h = dual.hessian;
        hessian.get_or_insert_with(|| {
            (0..h.nrows())
                .map(|i| (0..h.ncols()).map(|j| h[(i, j)]).collect::<Vec<f64>>())
                .collect::<Vec<_>>()
        });
        exported.push(serde_json::json!({
            "linear": dual.linear,
            "objective": found.value,
            "warm_ms": warm_ms,
        }));
    }
    let hessian_size = hessian.as_ref().map_or(0, Vec::len);
    let file = serde_json::json!({
        "format": "amod-deepc-duals",
        "hessian": hessian.unwrap_or_default(),
        "free": free,
        "instances": exported,
    });
    if let Err(e) = std::fs::write(&out, file.to_string()) {
        eprintln!("cannot write {out}: {e}");
        std::process::exit(1);
    }
    eprintln!(
        "{out}: {} duals of {} multipliers ({free} free)",
        exported.len(),
        hessian_size
    );
}
