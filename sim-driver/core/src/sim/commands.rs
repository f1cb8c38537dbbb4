//! Commands: targets for the empty vehicles, and why one is refused.

use super::Simulator;
use crate::vehicle::{NO_NODE, Status, TargetReason};

/// Why a command was not applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TargetError {
    /// No such vehicle.
    #[error("vehicle index {0} does not exist")]
    UnknownVehicle(usize),
    /// No such node.
    #[error("node index {0} does not exist")]
    UnknownNode(u32),
    /// The vehicle is serving a passenger (it was matched after the snapshot
    /// the command was computed from).
    #[error("vehicle index {vehicle} is busy ({status:?})")]
    Busy {
        /// The vehicle.
        vehicle: usize,
        /// Its status.
        status: Status,
    },
}

impl Simulator {
    /// Commands vehicle `vehicle` to drive to `node` for `reason`, or, with
    /// `None`, to stop (at the end of the edge it is on). Only empty vehicles
    /// take commands; one already at `node` simply becomes idle there.
    pub fn apply_target(
        &mut self,
        vehicle: usize,
        node: u32,
        reason: Option<TargetReason>,
    ) -> Result<(), TargetError> {
        if vehicle >= self.vehicles.len() {
            return Err(TargetError::UnknownVehicle(vehicle));
        }
        if node as usize >= self.city.network.node_count() {
            return Err(TargetError::UnknownNode(node));
        }
        let region = self.region_of_vehicle(vehicle);
        let v = &mut self.vehicles[vehicle];
        if !v.status.is_available() {
            return Err(TargetError::Busy {
                vehicle,
                status: v.status,
            });
        }
        match reason {
            None => {
                v.status = Status::Idle;
                v.destination = if v.is_standing() { NO_NODE } else { v.next };
            }
            Some(_) if v.is_standing() && v.at == node => {
                v.status = Status::Idle;
                v.destination = NO_NODE;
            }
            Some(reason) => {
                if reason == TargetReason::Relocate
                    && v.status != Status::Relocating(TargetReason::Relocate)
                {
                    self.transfer_from[vehicle] = region;
                }
                v.status = Status::Relocating(reason);
                v.destination = node;
            }
        }
        Ok(())
    }
}
