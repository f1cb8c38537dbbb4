//! The assignment of the LP baseline (Alonso-Mora et al. 2017; docs/lp.md):
//! every lower-layer tick, idle vehicles are assigned to pending unassigned
//! requests so that exactly `min(#vehicles, #requests)` pairs are formed and
//! their total travel time is least.
//!
//! The linear program of that problem is a bipartite assignment, whose
//! constraint matrix is totally unimodular: its optimum is integral, and an
//! assignment algorithm finds it exactly. We use the Kuhn–Munkres (Hungarian)
//! algorithm of the `pathfinding` crate on integer costs (travel times in
//! whole milliseconds, so no floating-point tie decides the optimum), with the
//! smaller side as rows, so a rectangular problem needs no padding.

use pathfinding::kuhn_munkres::{Weights, kuhn_munkres_min};

/// Largest travel time accepted, seconds (11.6 days: far beyond any city);
/// in milliseconds an `i64` holds the sum of 9.2 · 10⁹ such costs, far more
/// than any assignment has pairs.
pub const MAX_COST_S: f64 = 1.0e6;

/// Why an assignment cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignError {
    /// A cost is not a finite number in `[0, MAX_COST_S]`.
    #[error(
        "cost of vehicle {vehicle} to request {request} is {cost}: travel times must be finite, in [0, {MAX_COST_S}] s"
    )]
    BadCost {
        /// Row (vehicle index).
        vehicle: usize,
        /// Column (request index).
        request: usize,
        /// The value.
        cost: f64,
    },
    /// The cost slice does not have `vehicles × requests` entries.
    #[error("{len} costs given for {vehicles} vehicles × {requests} requests")]
    Shape {
        /// Entries given.
        len: usize,
        /// Vehicles.
        vehicles: usize,
        /// Requests.
        requests: usize,
    },
}

/// An optimal assignment.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// `(vehicle, request)` index pairs, sorted by vehicle; each vehicle and
    /// each request appears at most once, and there are `min(#vehicles,
    /// #requests)` pairs.
    pub pairs: Vec<(usize, usize)>,
    /// Total travel time of the pairs, seconds (from the millisecond costs).
    pub total_s: f64,
}

/// Integer costs in milliseconds, viewed with the smaller side as rows.
struct Costs {
    ms: Vec<i64>,
    requests: usize,
    rows: usize,
    columns: usize,
    /// Rows are requests (more vehicles than requests).
    transposed: bool,
}

impl Weights<i64> for Costs {
    fn rows(&self) -> usize {
        self.rows
    }

    fn columns(&self) -> usize {
        self.columns
    }

    fn at(&self, row: usize, col: usize) -> i64 {
        let (vehicle, request) = if self.transposed {
            (col, row)
        } else {
            (row, col)
        };
        self.ms[vehicle * self.requests + request]
    }

    fn neg(&self) -> Self {
        Costs {
            ms: self.ms.iter().map(|c| -c).collect(),
            requests: self.requests,
            rows: self.rows,
            columns: self.columns,
            transposed: self.transposed,
        }
    }
}

/// The least-total-time assignment of `vehicles` to `requests`, from the
/// row-major travel times `costs_s[v · requests + q]` (seconds).
pub fn assign(
    costs_s: &[f64],
    vehicles: usize,
    requests: usize,
) -> Result<Assignment, AssignError> {
    if costs_s.len() != vehicles * requests {
        return Err(AssignError::Shape {
            len: costs_s.len(),
            vehicles,
            requests,
        });
    }
    let mut ms = Vec::with_capacity(costs_s.len());
    for (k, &cost) in costs_s.iter().enumerate() {
        if !(cost.is_finite() && (0.0..=MAX_COST_S).contains(&cost)) {
            return Err(AssignError::BadCost {
                vehicle: k / requests.max(1),
                request: k % requests.max(1),
                cost,
            });
        }
        ms.push((cost * 1000.0).round() as i64);
    }
    if vehicles == 0 || requests == 0 {
        return Ok(Assignment {
            pairs: Vec::new(),
            total_s: 0.0,
        });
    }
    let transposed = vehicles > requests;
    let costs = Costs {
        ms,
        requests,
        rows: vehicles.min(requests),
        columns: vehicles.max(requests),
        transposed,
    };
    let (total_ms, columns) = kuhn_munkres_min(&costs);
    let mut pairs: Vec<(usize, usize)> = columns
        .into_iter()
        .enumerate()
        .map(|(row, col)| if transposed { (col, row) } else { (row, col) })
        .collect();
    pairs.sort_unstable();
    Ok(Assignment {
        pairs,
        total_s: total_ms as f64 / 1000.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The least total over every injective map of the smaller side into the larger.
    fn brute_force(costs: &[f64], vehicles: usize, requests: usize) -> f64 {
        fn go(
            row: usize,
            used: &mut Vec<bool>,
            cost: &dyn Fn(usize, usize) -> f64,
            rows: usize,
        ) -> f64 {
            if row == rows {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for col in 0..used.len() {
                if !used[col] {
                    used[col] = true;
                    best = best.min(cost(row, col) + go(row + 1, used, cost, rows));
                    used[col] = false;
                }
            }
            best
        }
        let ms = |v: usize, q: usize| (costs[v * requests + q] * 1000.0).round() / 1000.0;
        if vehicles <= requests {
            go(0, &mut vec![false; requests], &ms, vehicles)
        } else {
            go(0, &mut vec![false; vehicles], &|q, v| ms(v, q), requests)
        }
    }

    #[test]
    fn optimal_against_brute_force_on_random_rectangles() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..300 {
            let vehicles = rng.random_range(0..7);
            let requests = rng.random_range(0..7);
            let costs: Vec<f64> = (0..vehicles * requests)
                .map(|_| {
                    // Some ties on purpose.
                    if rng.random_bool(0.3) {
                        60.0
                    } else {
                        rng.random_range(0.0..400.0)
                    }
                })
                .collect();
            let a = assign(&costs, vehicles, requests).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(a.pairs.len(), vehicles.min(requests));
            let mut seen_v = vec![false; vehicles];
            let mut seen_q = vec![false; requests];
            let mut total = 0.0;
            for &(v, q) in &a.pairs {
                assert!(!seen_v[v] && !seen_q[q], "a vehicle or request twice");
                seen_v[v] = true;
                seen_q[q] = true;
                total += (costs[v * requests + q] * 1000.0).round() / 1000.0;
            }
            assert!((total - a.total_s).abs() < 1e-6);
            let best = brute_force(&costs, vehicles, requests);
            assert!(
                (a.total_s - best).abs() < 1e-6,
                "{vehicles}×{requests}: {} vs brute force {best}",
                a.total_s
            );
        }
    }

    #[test]
    fn a_known_answer() {
        // Two vehicles, three requests: the greedy choice (v0 → q0 at 1 s)
        // forces v1 → q1 at 100 s; the optimum pays 2 + 3.
        let costs = [1.0, 2.0, 50.0, 3.0, 100.0, 80.0];
        let a = assign(&costs, 2, 3).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a.pairs, vec![(0, 1), (1, 0)]);
        assert!((a.total_s - 5.0).abs() < 1e-9);
    }

    #[test]
    fn bad_input_is_refused() {
        assert!(matches!(
            assign(&[1.0, f64::NAN], 1, 2),
            Err(AssignError::BadCost { request: 1, .. })
        ));
        assert!(matches!(
            assign(&[-1.0], 1, 1),
            Err(AssignError::BadCost { .. })
        ));
        assert!(matches!(
            assign(&[1.0], 2, 1),
            Err(AssignError::Shape { .. })
        ));
    }
}
