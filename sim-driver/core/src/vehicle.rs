//! A vehicle: where it is on the road graph and what it is doing.

use serde::Serialize;

/// "No node": a vehicle with no destination.
pub const NO_NODE: u32 = u32::MAX;

/// Why a vehicle is relocating (the command it follows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetReason {
    /// Inter-region transfer of the upper layer's plan.
    Relocate,
    /// Intra-region coverage (centroid of the vehicle's cell).
    Coverage,
    /// LP baseline assignment.
    Lp,
}

/// What a vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Empty, not moving under a command.
    Idle,
    /// Empty, driving to a target.
    Relocating(TargetReason),
    /// Matched, driving to the pickup.
    ToPickup,
    /// Carrying a passenger.
    Occupied,
}

impl Status {
    /// Empty (idle or relocating): available for matching.
    pub fn is_available(self) -> bool {
        matches!(self, Status::Idle | Status::Relocating(_))
    }
}

/// A vehicle of the fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// The node it is at, or the last node it passed.
    pub at: u32,
    /// The node it is heading to (`at` when standing).
    pub next: u32,
    /// Travel time of the edge `at → next`, seconds (0 when standing).
    pub edge_time_s: f64,
    /// Length of the edge `at → next`, metres.
    pub edge_length_m: f64,
    /// Time already driven on the edge, seconds.
    pub progress_s: f64,
    /// Where it is going ([`NO_NODE`] when it has nowhere to go).
    pub destination: u32,
    /// What it is doing.
    pub status: Status,
    /// Index of the request it serves (to-pickup or occupied).
    pub request: Option<usize>,
    /// It dropped a passenger since the flag was last cleared.
    pub newly_empty: bool,
}

impl Vehicle {
    /// An idle vehicle standing at `node`.
    pub fn standing(node: u32) -> Self {
        Self {
            at: node,
            next: node,
            edge_time_s: 0.0,
            edge_length_m: 0.0,
            progress_s: 0.0,
            destination: NO_NODE,
            status: Status::Idle,
            request: None,
            newly_empty: false,
        }
    }

    /// Seconds until it reaches [`next`](Self::next).
    pub fn remaining_s(&self) -> f64 {
        (self.edge_time_s - self.progress_s).max(0.0)
    }

    /// Standing at a node (not inside an edge).
    pub fn is_standing(&self) -> bool {
        self.next == self.at
    }
}
