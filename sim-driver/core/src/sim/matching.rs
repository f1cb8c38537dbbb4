//! Matching: the pool of waiting requests against the available vehicles,
//! by the paper's rules (nearest in time within `T_w`, issue order,
//! cancellation after `T_m`).

use super::{RequestEvent, RequestEventKind, Simulator};
use crate::vehicle::Status;

impl Simulator {
    /// Groups the available vehicles by the node they are at or heading to.
    fn rebuild_buckets(&mut self) {
        if self.buckets_version == self.availability_version {
            // Only assignments since: their vehicles are skipped by status.
            return;
        }
        self.buckets_version = self.availability_version;
        let n = self.city.network.node_count();
        self.bucket_start.iter_mut().for_each(|c| *c = 0);
        for v in &self.vehicles {
            if v.status.is_available() {
                self.bucket_start[v.next as usize + 1] += 1;
            }
        }
        for k in 0..n {
            self.bucket_start[k + 1] += self.bucket_start[k];
        }
        self.bucket_fill.copy_from_slice(&self.bucket_start);
        let fill = &mut self.bucket_fill;
        self.bucket_vehicles.clear();
        self.bucket_vehicles
            .resize(self.bucket_start[n] as usize, 0);
        for (i, v) in self.vehicles.iter().enumerate() {
            if v.status.is_available() {
                let slot = &mut fill[v.next as usize];
                self.bucket_vehicles[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }

    /// The available vehicle reaching `origin` fastest within `budget_s`
    /// (ties: lowest index), with its arrival time from now.
    fn nearest_available(&self, origin: u32, budget_s: f64) -> Option<(usize, f64)> {
        let mut best: Option<(f64, usize)> = None;
        for &(node, time) in &self.reach[origin as usize] {
            let time = time as f64;
            if time > budget_s || best.is_some_and(|(eta, _)| time > eta) {
                break;
            }
            let bucket = self.bucket_start[node as usize] as usize
                ..self.bucket_start[node as usize + 1] as usize;
            for &vi in &self.bucket_vehicles[bucket] {
                let v = &self.vehicles[vi as usize];
                if !v.status.is_available() {
                    continue;
                }
                let eta = v.remaining_s() + time;
                let better = best.is_none_or(|(b, bi)| eta < b || (eta == b && (vi as usize) < bi));
                if eta <= budget_s && better {
                    best = Some((eta, vi as usize));
                }
            }
        }
        best.map(|(eta, vi)| (vi, eta))
    }

    /// Matches the pool at `now`, in issue order: each request to the
    /// available vehicle that reaches its origin fastest within `T_w` of its
    /// issue; one whose next chance would come after `T_m` is cancelled, the
    /// others wait.
    pub(super) fn match_pending(&mut self, now: f64) {
        self.rebuild_buckets();
        let pending = std::mem::take(&mut self.pending);
        let mut still = Vec::with_capacity(pending.len());
        for (r, tried) in pending {
            let request = self.requests[r];
            let budget = request.issue_s + self.params.max_wait_s - now;
            // Unchanged vehicles and a smaller budget: the last failure stands.
            let found = (budget >= 0.0 && tried != self.availability_version)
                .then(|| self.nearest_available(request.origin, budget))
                .flatten();
            if let Some((vi, _)) = found {
                self.assign(vi, r, now);
            } else if now + self.params.step_s > request.issue_s + self.params.pool_s + 1e-9 {
                self.cancel(r, now);
            } else {
                still.push((r, self.availability_version));
            }
        }
        self.pending = still;
    }

    /// Vehicle `vi` is matched to request `r` at `now` and drives to its origin.
    fn assign(&mut self, vi: usize, r: usize, now: f64) {
        let request = self.requests[r];
        let v = &mut self.vehicles[vi];
        v.status = Status::ToPickup;
        v.request = Some(r);
        v.destination = request.origin;
        self.states[r].matched_s = Some(now);
        self.events.push(RequestEvent {
            request: r,
            kind: RequestEventKind::Matched,
            vehicle: Some(vi),
            time_s: now,
        });
        if self.params.in_window(request.issue_s) {
            self.metrics.answered += 1;
        }
    }

    /// Request `r` leaves the pool unmatched at `now`.
    fn cancel(&mut self, r: usize, now: f64) {
        let request = self.requests[r];
        self.states[r].cancelled_s = Some(now);
        self.events.push(RequestEvent {
            request: r,
            kind: RequestEventKind::Cancelled,
            vehicle: None,
            time_s: now,
        });
        if self.params.in_window(request.issue_s) {
            self.metrics.cancelled += 1;
            let region = self.region_of_node(request.origin);
            self.metrics.cancelled_by_region[region] += 1;
        }
    }
}
