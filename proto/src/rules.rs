//! What the wire's values mean, where more than one node needs to know:
//! written once here rather than in every node.

use crate::v1::{SolverStatus, TransferPlan, VehicleState, VehicleStatus};

impl VehicleState {
    /// Empty: idle or relocating (answer-available in the paper's terms).
    pub fn is_empty(&self) -> bool {
        self.status == VehicleStatus::Idle as i32 || self.status == VehicleStatus::Relocating as i32
    }

    /// Idle on the wire (which includes driving to a coverage target).
    pub fn is_idle(&self) -> bool {
        self.status == VehicleStatus::Idle as i32
    }
}

impl TransferPlan {
    /// Whether the plan is to be carried out: solved or almost solved. Any
    /// other status means every vehicle stays.
    pub fn is_usable(&self) -> bool {
        matches!(
            SolverStatus::try_from(self.status),
            Ok(SolverStatus::Solved | SolverStatus::AlmostSolved)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_means_idle_or_relocating() {
        let with = |status: VehicleStatus| VehicleState {
            status: status as i32,
            ..Default::default()
        };
        assert!(with(VehicleStatus::Idle).is_empty());
        assert!(with(VehicleStatus::Relocating).is_empty());
        assert!(!with(VehicleStatus::ToPickup).is_empty());
        assert!(!with(VehicleStatus::Occupied).is_empty());
        assert!(with(VehicleStatus::Idle).is_idle());
        assert!(!with(VehicleStatus::Relocating).is_idle());
    }

    #[test]
    fn only_solved_plans_are_carried_out() {
        let with = |status: SolverStatus| TransferPlan {
            status: status as i32,
            ..Default::default()
        };
        assert!(with(SolverStatus::Solved).is_usable());
        assert!(with(SolverStatus::AlmostSolved).is_usable());
        assert!(!with(SolverStatus::Failed).is_usable());
        assert!(!with(SolverStatus::Infeasible).is_usable());
    }
}
