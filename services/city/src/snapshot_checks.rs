//! Checks of the fleet's snapshots that need the city (so they are not
//! `amod-proto`'s structural ones): every node that reads snapshots (the
//! region nodes, the LP node, the dashboard) applies them alike.

use std::collections::HashMap;

use amod_proto::v1::{RegionVehicles, VehicleState};

use crate::City;

/// The reason counted for a vehicle whose id exceeds the fleet's size.
pub const VEHICLE_ID_UNKNOWN: &str =
    "vehicle id above the fleet's size (RegionVehicles.fleet_size)";
/// The reason counted for each copy of a vehicle id named twice in one snapshot.
pub const VEHICLE_ID_TWICE: &str = "vehicle id named twice in one snapshot";
/// The reason counted for a vehicle whose next node lies in another region.
pub const VEHICLE_ELSEWHERE: &str = "vehicle whose next node lies in another region";

/// Removes from `snapshot` every vehicle a node must not take: an id above
/// the fleet's size (ids run from 1 to `fleet_size`), an id named twice
/// (every copy: which one is true cannot be told), a next node outside the
/// snapshot's region (the vehicle belongs in another region's snapshot,
/// and counted here it would make `e^I` wrong). Returns one reason per
/// vehicle removed, for the caller to count. The nodes must be known
/// ([`on_known_nodes`]).
pub fn drop_misfiled_vehicles(city: &City, snapshot: &mut RegionVehicles) -> Vec<&'static str> {
    let mut named: HashMap<u32, u32> = HashMap::with_capacity(snapshot.vehicles.len());
    for v in &snapshot.vehicles {
        *named.entry(v.id).or_default() += 1;
    }
    let network = &city.network;
    let region_of = &city.partition.region_of;
    let (fleet_size, region) = (snapshot.fleet_size, snapshot.region);
    let mut refused = Vec::new();
    snapshot.vehicles.retain(|v| {
        let here = network
            .index_of(v.next_node)
            .is_some_and(|n| region_of.get(n as usize) == Some(&region));
        let reason = if v.id > fleet_size {
            Some(VEHICLE_ID_UNKNOWN)
        } else if named.get(&v.id).is_some_and(|&n| n > 1) {
            Some(VEHICLE_ID_TWICE)
        } else if !here {
            Some(VEHICLE_ELSEWHERE)
        } else {
            None
        };
        refused.extend(reason);
        reason.is_none()
    });
    refused
}

/// Whether every vehicle of a snapshot stands on, and heads for, a node of
/// `city` (a check that needs the city, so it is not `amod-proto`'s).
pub fn on_known_nodes(city: &City, vehicles: &[VehicleState]) -> bool {
    let network = &city.network;
    vehicles
        .iter()
        .all(|v| network.index_of(v.node).is_some() && network.index_of(v.next_node).is_some())
}
