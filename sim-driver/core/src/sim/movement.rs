//! Movement: every vehicle drives along its fastest path for a step, and
//! arrives (at a pickup, a drop-off or a relocation target) at the exact
//! instant it gets there.

use super::{RequestEvent, RequestEventKind, Simulator};
use crate::vehicle::{NO_NODE, Status, TargetReason};

impl Simulator {
    /// Moves vehicle `i` for `dt` seconds from `t0`, handling arrivals at
    /// their exact instants; `weight` is the share of the step inside the window.
    pub(super) fn advance_vehicle(&mut self, i: usize, t0: f64, dt: f64, weight: f64) {
        let mut budget = dt;
        let mut clock = t0;
        loop {
            let v = &self.vehicles[i];
            if v.is_standing() {
                if v.destination != NO_NODE && v.at == v.destination {
                    self.arrive(i, clock);
                    continue;
                }
                if v.destination == NO_NODE || budget <= 0.0 {
                    break;
                }
                let hop = self.city.paths.next_hop(v.at, v.destination);
                let Some(edge) = self.city.network.edge(v.at, hop) else {
                    // Unreachable on a strongly connected network: stop safely.
                    self.vehicles[i].destination = NO_NODE;
                    break;
                };
                let (time, length) = (edge.time_s, edge.length_m);
                let v = &mut self.vehicles[i];
                v.next = hop;
                v.edge_time_s = time;
                v.edge_length_m = length;
                v.progress_s = 0.0;
            }
            if budget <= 0.0 {
                break;
            }
            let v = &mut self.vehicles[i];
            let remaining = v.remaining_s();
            let drive = remaining.min(budget);
            let metres = v.edge_length_m * drive / v.edge_time_s;
            let status = v.status;
            budget -= drive;
            clock += drive;
            if drive >= remaining {
                v.at = v.next;
                v.progress_s = 0.0;
                v.edge_time_s = 0.0;
                v.edge_length_m = 0.0;
            } else {
                v.progress_s += drive;
            }
            if weight > 0.0 {
                self.metrics.spend(status, drive * weight, metres * weight);
            }
            if status.is_available() && drive > 0.0 {
                self.availability_version += 1;
            }
        }
        if budget > 0.0 && weight > 0.0 {
            self.metrics
                .spend(self.vehicles[i].status, budget * weight, 0.0);
        }
    }

    /// Vehicle `i` stands at its destination at `clock`.
    fn arrive(&mut self, i: usize, clock: f64) {
        let status = self.vehicles[i].status;
        match status {
            Status::Relocating(reason) => {
                if reason == TargetReason::Relocate && self.params.in_window(clock) {
                    let to = self.region_of_node(self.vehicles[i].at);
                    self.metrics.relocations[self.transfer_from[i] as usize][to] += 1;
                }
                let v = &mut self.vehicles[i];
                v.status = Status::Idle;
                v.destination = NO_NODE;
            }
            Status::ToPickup => {
                let Some(r) = self.vehicles[i].request else {
                    self.vehicles[i].status = Status::Idle;
                    self.vehicles[i].destination = NO_NODE;
                    return;
                };
                let request = self.requests[r];
                self.states[r].picked_up_s = Some(clock);
                self.events.push(RequestEvent {
                    request: r,
                    kind: RequestEventKind::PickedUp,
                    vehicle: Some(i),
                    time_s: clock,
                });
                if self.params.in_window(request.issue_s) {
                    self.metrics.picked_up += 1;
                    self.metrics.wait_sum_s += clock - request.issue_s;
                }
                let v = &mut self.vehicles[i];
                v.status = Status::Occupied;
                v.destination = request.destination;
            }
            Status::Occupied => {
                let v = &mut self.vehicles[i];
                v.status = Status::Idle;
                v.destination = NO_NODE;
                v.request = None;
                v.newly_empty = true;
                self.availability_version += 1;
            }
            Status::Idle => self.vehicles[i].destination = NO_NODE,
        }
    }
}
