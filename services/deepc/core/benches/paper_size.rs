//! DeePC at the paper's size (T_d = 3000, T_ini = 35, N = 10, R = 5) on
//! synthetic data shaped like the collected data: the offline factorization
//! once, then 50 consecutive online instances (a window sliding one step
//! at a time, so no two alike), each solved by the Clarabel path and by the
//! active-set path, cold and warm-started from the previous step.
//!
//! `cargo bench -p amod-deepc-core`

use std::time::Instant;

#[path = "../support/synthetic.rs"]
mod synthetic;

use amod_deepc_core::{Model, WarmStart};
use synthetic::{data, online_at, paper_dims, paper_weights};

/// Median and p99 of `times` (ms).
fn median_p99(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() * 99 / 100])
}

fn main() {
    let d = paper_dims();
    let weights = paper_weights();
    let data = data(3000 + 200);
    let (train, test) = data.split_at(3000);
    let start = Instant::now();
    let model = Model::new(train, d, weights).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "offline factorization: {:.2} s (Hankel {} columns, rank {}, {} free coordinates)",
        start.elapsed().as_secs_f64(),
        model.columns,
        model.rank(),
        model.free()
    );
    let instances = 50;
    let (mut clarabel, mut cold, mut warm) = (Vec::new(), Vec::new(), Vec::new());
    let mut statuses = std::collections::BTreeMap::new();
    let (mut certified_cold, mut certified_warm, mut worst_gap) = (0, 0, 0.0f64);
    let (mut iterations_cold, mut iterations_warm) = (0, 0);
    let mut carried = WarmStart::default();
    for at in 0..instances {
        let online = online_at(test, at, d);
        let t = Instant::now();
        let reference = model.solve(&online, 10.0);
        clarabel.push(t.elapsed().as_secs_f64() * 1000.0);
        *statuses
            .entry(format!("{:?}", reference.status))
            .or_insert(0) += 1;

        let mut fresh = WarmStart::default();
        let t = Instant::now();
        let plan = model.solve_fast(&online, 10.0, &mut fresh);
        cold.push(t.elapsed().as_secs_f64() * 1000.0);
        certified_cold += usize::from(!fresh.fell_back);
        iterations_cold += fresh.iterations;

        let t = Instant::now();
        let plan_warm = model.solve_fast(&online, 10.0, &mut carried);
        warm.push(t.elapsed().as_secs_f64() * 1000.0);
        certified_warm += usize::from(!carried.fell_back);
        iterations_warm += carried.iterations;
        for p in [&plan, &plan_warm] {
            let gap =
                (p.objective - reference.objective).abs() / reference.objective.abs().max(1.0);
            worst_gap = worst_gap.max(gap);
        }
    }
    let (cm, cp) = median_p99(&mut clarabel);
    let (km, kp) = median_p99(&mut cold);
    let (wm, wp) = median_p99(&mut warm);
    println!(
        "online solve, warm: median {wm:.2} ms, p99 {wp:.2} ms, {instances} solves, {certified_warm} certified ({:.1} linear systems each)",
        iterations_warm as f64 / instances as f64
    );
    println!(
        "online solve, cold: median {km:.2} ms, p99 {kp:.2} ms, {instances} solves, {certified_cold} certified ({:.1} linear systems each)",
        iterations_cold as f64 / instances as f64
    );
    println!(
        "online solve, Clarabel path: median {cm:.1} ms, p99 {cp:.1} ms over {instances} solves (statuses {statuses:?}); {:.0}× the active-set median with a warm start",
        cm / wm
    );
    println!("largest objective gap to the Clarabel path: {worst_gap:.1e} (relative)");
}
