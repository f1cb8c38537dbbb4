//! The upper-layer node: at every upper step it gathers the region reports
//! (`e^I_k`, `w^{O,I}_k`, `w^{D,I}_k`, `y^I_k`) and publishes the transfer
//! plan for the next step. Modes:
//!
//! - **random** (data collection, policy `random`): ratios `θ_{k+1}` drawn at
//!   random — mostly staying, some transfers to every region — and
//!   `u_{k+1} = θ_{k+1} · e_k` row-wise, executed exactly as a DeePC plan
//!   (floor now, θ for vehicles that become empty later) and recorded, so
//!   the data's `u` means what the controller's `u` will mean.
//!
//! Every step's `(u, w, y, e)` is recorded ([`data::CollectedData`]).

pub mod data;

use std::collections::BTreeMap;

use amod_bus::{BusError, Publisher, Rejections, Session, Shutdown, Subscription};
use amod_proto::keys::Role;
use amod_proto::v1::{self, RegionReport, Tick, TransferPlan};
use amod_proto::{KeyError, Keys};
use rand::Rng;
use rand_distr::{Distribution, Exp1};

use crate::data::{CollectedData, Step};

/// Largest share of a region's empty vehicles sent away by a random plan.
pub const RANDOM_MAX_LEAVING: f64 = 0.3;

/// What the node does.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    /// Deployment name.
    pub fleet: String,
    /// Number of regions R.
    pub regions: usize,
    /// Scenario name, for the record.
    pub scenario: String,
    /// Upper step, seconds, for the record.
    pub step_s: f64,
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The fleet name is not a valid key chunk.
    #[error(transparent)]
    Key(#[from] KeyError),
}

/// What the node leaves behind.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerOutput {
    /// The recorded trajectories.
    pub data: CollectedData,
    /// Plans published.
    pub plans: u64,
    /// Refused messages by reason.
    pub rejected: BTreeMap<String, u64>,
}

/// Random ratios for region `i`: stay with probability `1 − s`,
/// `s ~ U(0, RANDOM_MAX_LEAVING)`, the rest spread over the other regions
/// with exponential weights (a flat Dirichlet).
pub fn random_ratios(rng: &mut impl Rng, regions: usize) -> Vec<f64> {
    let mut theta = vec![0.0; regions * regions];
    for i in 0..regions {
        let leaving: f64 = if regions > 1 {
            rng.random_range(0.0..RANDOM_MAX_LEAVING)
        } else {
            0.0
        };
        let weights: Vec<f64> = (0..regions)
            .map(|j| if j == i { 0.0 } else { Exp1.sample(rng) })
            .collect();
        let total: f64 = weights.iter().sum();
        for j in 0..regions {
            theta[i * regions + j] = if j == i {
                1.0 - leaving
            } else if total > 0.0 {
                leaving * weights[j] / total
            } else {
                0.0
            };
        }
        // Exact row sums despite rounding.
        let sum: f64 = theta[i * regions..(i + 1) * regions].iter().sum();
        theta[i * regions + i] += 1.0 - sum;
    }
    theta
}

/// Runs the node (random mode) until `shutdown`; returns what it recorded.
pub async fn run(
    session: Session,
    config: PlannerConfig,
    mut shutdown: Shutdown,
) -> Result<PlannerOutput, PlannerError> {
    let keys = Keys::new(&config.fleet)?;
    let r = config.regions;
    let rejections = Rejections::default();
    let mut reports: Subscription<RegionReport> =
        Subscription::new(&session, &keys.all_region_reports(), rejections.clone()).await?;
    let mut clock: Subscription<Tick> =
        Subscription::new(&session, &keys.clock(), rejections.clone()).await?;
    let plans = Publisher::new(&session, keys.plan()).await?;
    let _token = amod_bus::declare_alive(&session, keys.alive(Role::Deepc, "0")).await?;
    let mut seed = 0u64;
    let mut by_step: BTreeMap<u64, BTreeMap<u32, RegionReport>> = BTreeMap::new();
    // u_k chosen for step k (at the end of step k − 1), waiting for its w and y.
    let mut chosen: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let mut output = PlannerOutput {
        data: CollectedData::new(&config.scenario, r, config.step_s),
        plans: 0,
        rejected: BTreeMap::new(),
    };
    let mut done = 0u64;
    loop {
        tokio::select! {
            tick = clock.recv() => match tick {
                Some(t) => seed = t.message.run_seed,
                None => break,
            },
            report = reports.recv() => {
                let Some(report) = report else { break };
                let key_region = keys.region_of(&report.key);
                let report = report.message;
                if report.region as usize >= r || key_region != Some(report.region) {
                    rejections.count("region/*/report: unknown region or key mismatch");
                    continue;
                }
                if report.step <= done {
                    continue;
                }
                by_step.entry(report.step).or_default().entry(report.region).or_insert(report);
            }
            _ = shutdown.wait() => break,
        }
        while let Some((&step, reports_k)) = by_step.iter().next() {
            if reports_k.len() < r {
                break;
            }
            let reports_k = by_step.remove(&step).unwrap_or_default();
            done = step;
            let column = |f: fn(&RegionReport) -> u32| -> Vec<f64> {
                reports_k.values().map(|x| f(x) as f64).collect()
            };
            let e = column(|x| x.empty_vehicles);
            if let Some((u, e_used)) = chosen.remove(&step) {
                output.data.steps.push(Step {
                    step,
                    u,
                    w_o: column(|x| x.requests_from),
                    w_d: column(|x| x.requests_to),
                    y: column(|x| x.answered),
                    e: e_used,
                });
            }
            let mut rng = amod_city::rng::stream(seed, &format!("random-plan/{}", step + 1));
            let theta = random_ratios(&mut rng, r);
            let u: Vec<f64> = (0..r * r).map(|k| theta[k] * e[k / r]).collect();
            let plan = TransferPlan {
                step: step + 1,
                regions: r as u32,
                transfers: u.iter().map(|x| (x + 1e-9).floor()).collect(),
                ratios: theta,
                status: v1::SolverStatus::Solved as i32,
                objective: 0.0,
                optimum: u.clone(),
                solve_time_us: 0,
            };
            plans.put(&plan).await?;
            output.plans += 1;
            chosen.insert(step + 1, (u, e));
        }
    }
    output.rejected = rejections.snapshot();
    Ok(output)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn random_ratios_are_distributions_mostly_staying() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let theta = random_ratios(&mut rng, 5);
            for i in 0..5 {
                let row = &theta[i * 5..(i + 1) * 5];
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(row.iter().all(|&x| x >= 0.0));
                assert!(row[i] >= 1.0 - RANDOM_MAX_LEAVING - 1e-12);
            }
        }
    }
}
