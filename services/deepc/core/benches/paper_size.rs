//! DeePC at the paper's size (T_d = 3000, T_ini = 35, N = 10, R = 5) on
//! the committed fixture `bench/fixture-builtin.json`
//! (`bench/record-fixture.sh`): the built-in city's collected data and the
//! consecutive online instances of one `upper+lower` run. The offline
//! factorization once, then every instance solved by the Clarabel path (as
//! the node does by default), by the fast path cold (no warm start) and
//! warm (carried from instance to instance, as the node carries it), each
//! pass over all the instances in order; then every plan is checked
//! against Clarabel at tolerance 1e-10.
//!
//! `cargo bench -p amod-deepc-core`

use std::time::Instant;

#[path = "../support/fixture.rs"]
mod fixture;

use amod_deepc_core::{Model, Online, Plan, SolveStatus, WarmStart};
use fixture::fixture;

/// Passes of the fast path over the instances (each pass starts afresh).
const PASSES: usize = 5;

/// Median and p99 of `times` (ms).
fn median_p99(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() * 99 / 100])
}

/// Whether two plans send the same whole numbers of vehicles.
fn same_transfers(a: &Plan, b: &Plan) -> bool {
    a.transfers == b.transfers
}

fn main() {
    let (dims, weights, data, instances) = fixture();
    let start = Instant::now();
    let model = Model::new(&data, dims, weights).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "offline factorization: {:.2} s (T_d {}, Hankel {} columns, rank {}, {} free coordinates; {} consecutive instances of an upper+lower run on the built-in city)",
        start.elapsed().as_secs_f64(),
        data.len(),
        model.columns,
        model.rank(),
        model.free(),
        instances.len(),
    );
    let n = instances.len();
    let time = |f: &mut dyn FnMut(&Online) -> Plan, times: &mut Vec<f64>| -> Vec<Plan> {
        instances
            .iter()
            .map(|online| {
                let t = Instant::now();
                let plan = f(online);
                times.push(t.elapsed().as_secs_f64() * 1000.0);
                plan
            })
            .collect()
    };
    let mut clarabel_times = Vec::new();
    let clarabel = time(&mut |o| model.solve(o, 10.0), &mut clarabel_times);
    let (mut cold_times, mut warm_times) = (Vec::new(), Vec::new());
    let (mut cold_fallbacks, mut warm_fallbacks) = (0, 0);
    let (mut warm_systems, mut warm_factorizations, mut cold_systems) = (0, 0, 0);
    let mut fast = Vec::new();
    for _ in 0..PASSES {
        let _ = time(
            &mut |o| {
                let mut fresh = WarmStart::default();
                let plan = model.solve_fast(o, 10.0, &mut fresh);
                cold_fallbacks += usize::from(fresh.fell_back);
                cold_systems += fresh.iterations;
                plan
            },
            &mut cold_times,
        );
        let mut carried = WarmStart::default();
        fast = time(
            &mut |o| {
                let plan = model.solve_fast(o, 10.0, &mut carried);
                warm_fallbacks += usize::from(carried.fell_back);
                warm_systems += carried.iterations;
                warm_factorizations += carried.factorizations;
                plan
            },
            &mut warm_times,
        );
    }
    // The reference: Clarabel at tolerance 1e-10.
    let (mut worst_gap, mut differing, mut clarabel_differing) = (0.0f64, 0, 0);
    let mut paths_differing = 0;
    let mut reference_statuses = std::collections::BTreeMap::new();
    let mut almost = Vec::new();
    for ((online, plan), default) in instances.iter().zip(&fast).zip(&clarabel) {
        let reference = model.solve_to(online, 60.0, Some(1e-10));
        assert!(reference.status.is_usable(), "{:?}", reference.status);
        *reference_statuses
            .entry(format!("{:?}", reference.status))
            .or_insert(0) += 1;
        let gap = (plan.objective - reference.objective) / reference.objective.abs().max(1.0);
        if reference.status == SolveStatus::Solved {
            worst_gap = worst_gap.max(gap.abs());
        } else {
            // Clarabel's reduced accuracy: how far, and which side.
            almost.push(gap);
        }
        differing += usize::from(!same_transfers(plan, &reference));
        clarabel_differing += usize::from(!same_transfers(default, &reference));
        paths_differing += usize::from(!same_transfers(plan, default));
    }
    let solves = n * PASSES;
    let certified = |fallbacks: usize| {
        if fallbacks == 0 {
            "all certified".to_string()
        } else {
            format!(
                "{} certified, {fallbacks} fell back to Clarabel",
                solves - fallbacks
            )
        }
    };
    let (cm, cp) = median_p99(&mut clarabel_times);
    let (km, kp) = median_p99(&mut cold_times);
    let (wm, wp) = median_p99(&mut warm_times);
    println!(
        "online solve, warm: median {wm:.3} ms, p99 {wp:.3} ms, {solves} solves, {} ({:.2} linear systems and {:.2} factorizations from scratch each; {PASSES} passes over the {n} instances)",
        certified(warm_fallbacks),
        warm_systems as f64 / solves as f64,
        warm_factorizations as f64 / solves as f64,
    );
    println!(
        "online solve, cold: median {km:.3} ms, p99 {kp:.3} ms, {solves} solves, {} ({:.2} linear systems each)",
        certified(cold_fallbacks),
        cold_systems as f64 / solves as f64,
    );
    println!(
        "online solve, Clarabel path: median {cm:.1} ms, p99 {cp:.1} ms, {n} solves; {:.0}× the median of the first line",
        cm / wm
    );
    println!(
        "against Clarabel at tolerance 1e-10 ({reference_statuses:?}): largest objective gap {worst_gap:.1e} where Clarabel solved (relative to max(1, |objective|)); floor(u*) differs in {differing} of {n} plans (Clarabel at its default tolerance: {clarabel_differing} of {n}); the fast path and the Clarabel path send different whole vehicles in {paths_differing} of {n}"
    );
    if !almost.is_empty() {
        let largest = almost.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        let below = almost.iter().filter(|&&g| g <= 0.0).count();
        println!(
            "where Clarabel at 1e-10 only almost solved ({} instances): largest gap {largest:.1e}; the certified objective is at or below Clarabel's (better) in {below} of them",
            almost.len()
        );
    }
}
