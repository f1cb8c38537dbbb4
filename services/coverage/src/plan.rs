//! Carrying out the upper layer's plan in one region, and the coverage
//! targets of the idle vehicles that stay.

use std::collections::BTreeMap;

use amod_city::regions::nearest_by_time;
use amod_coverage_core::Generator;
use amod_proto::v1::{self, RegionVehicles, Tick, TransferPlan};
use rand::Rng;

use crate::node::{Command, RegionNode};

/// The part of a plan one region carries out.
#[derive(Debug, Clone)]
pub(crate) struct PlanInForce {
    /// The upper step it is for.
    pub step: u64,
    /// θ^{IJ} for every J (row I of the ratios).
    pub ratios: Vec<f64>,
    /// floor(u^{IJ}) for every J.
    pub transfer_counts: Vec<u32>,
    /// Every vehicle stays (a failed solve).
    pub stay: bool,
}

impl PlanInForce {
    /// Row `region` of `plan` (whose shape is checked on receipt).
    pub fn of_region(plan: &TransferPlan, region: u32) -> Self {
        let r = plan.regions as usize;
        let i = region as usize;
        Self {
            step: plan.step,
            ratios: plan.ratios[i * r..(i + 1) * r].to_vec(),
            transfer_counts: plan.transfers[i * r..(i + 1) * r]
                .iter()
                .map(|&t| t.max(0.0) as u32)
                .collect(),
            stay: !plan.is_usable(),
        }
    }
}

impl RegionNode {
    /// `floor(u^{IJ})` empty vehicles chosen at random head for the nearest
    /// node of J.
    pub(crate) fn start_transfers(
        &self,
        tick: &Tick,
        snapshot: &RegionVehicles,
        plan: &PlanInForce,
    ) -> Vec<Command> {
        if plan.stay {
            return Vec::new();
        }
        let region = self.region();
        let mut rng =
            amod_city::rng::stream(tick.run_seed, &format!("transfers/{region}/{}", plan.step));
        let mut candidates: Vec<&v1::VehicleState> = snapshot
            .vehicles
            .iter()
            .filter(|v| v.is_empty() && !self.leaving(v))
            .collect();
        candidates.sort_by_key(|v| v.id);
        let mut commands = Vec::new();
        for (j, &count) in plan.transfer_counts.iter().enumerate() {
            if j as u32 == region {
                continue;
            }
            for _ in 0..count {
                if candidates.is_empty() {
                    return commands;
                }
                let v = candidates.swap_remove(rng.random_range(0..candidates.len()));
                if let Some(command) = self.transfer(v, j) {
                    commands.push(command);
                }
            }
        }
        commands
    }

    /// Vehicles that became empty go to J with probability θ^{IJ}.
    pub(crate) fn newly_empty_transfers(
        &self,
        tick: &Tick,
        snapshot: &RegionVehicles,
        plan: &PlanInForce,
        already: &[Command],
    ) -> Vec<Command> {
        if plan.stay {
            return Vec::new();
        }
        let region = self.region();
        let mut rng =
            amod_city::rng::stream(tick.run_seed, &format!("theta/{region}/{}", tick.seq));
        let mut commands = Vec::new();
        let mut fresh: Vec<&v1::VehicleState> = snapshot
            .vehicles
            .iter()
            .filter(|v| v.newly_empty && v.is_idle())
            .filter(|v| !already.iter().any(|c| c.0 == v.id))
            .collect();
        fresh.sort_by_key(|v| v.id);
        for v in fresh {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            for (j, &theta) in plan.ratios.iter().enumerate() {
                acc += theta;
                if u < acc {
                    if j as u32 != region
                        && let Some(command) = self.transfer(v, j)
                    {
                        commands.push(command);
                    }
                    break;
                }
            }
        }
        commands
    }

    /// Already on its way to another region (under a previous transfer).
    fn leaving(&self, v: &v1::VehicleState) -> bool {
        v.target_node != 0
            && self
                .city
                .network
                .index_of(v.target_node)
                .is_some_and(|t| self.city.partition.region_of[t as usize] != self.region())
    }

    fn transfer(&self, v: &v1::VehicleState, to_region: usize) -> Option<Command> {
        let from = self.city.network.index_of(v.next_node)?;
        let target = nearest_by_time(&self.city.paths, from, self.regions.get(to_region)?);
        Some((v.id, target, v1::TargetReason::Relocate))
    }

    /// Coverage targets of the idle vehicles not taken by a transfer.
    pub(crate) fn coverage_targets(
        &mut self,
        snapshot: &RegionVehicles,
        taken: &[u32],
    ) -> Vec<Command> {
        let mut generators: Vec<Generator> = snapshot
            .vehicles
            .iter()
            // A vehicle whose coverage target lies in another region is only
            // passing through: it belongs to its target region's node.
            .filter(|v| v.is_idle() && !taken.contains(&v.id) && !self.leaving(v))
            .filter_map(|v| {
                Some(Generator {
                    vehicle: v.id,
                    node: self.city.network.index_of(v.next_node)?,
                })
            })
            .collect();
        generators.sort_by_key(|g| g.vehicle);
        let targets = amod_coverage_core::targets(
            &mut self.coverage,
            &self.city.network,
            &self.city.paths,
            &self.city.density,
            &generators,
            &self.members,
            self.config.radius_s,
        );
        // A command unless the vehicle already goes there (or stands there).
        let heading: BTreeMap<u32, u64> = snapshot
            .vehicles
            .iter()
            .map(|v| (v.id, v.target_node))
            .collect();
        let network = &self.city.network;
        generators
            .iter()
            .zip(targets)
            .filter(|(g, t)| {
                let going = heading.get(&g.vehicle).copied().unwrap_or(0);
                if going == 0 {
                    t.node != g.node
                } else {
                    going != network.node(t.node).osm_id
                }
            })
            .map(|(_, t)| (t.vehicle, t.node, v1::TargetReason::Coverage))
            .collect()
    }
}
