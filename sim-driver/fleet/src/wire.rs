//! Every conversion between the simulator core and the wire, in one place:
//! vehicle statuses, request events, ids (dense on the inside, the city's
//! node ids and 1-based vehicle ids on the wire), and target batches
//! checked against the city.

use amod_proto::v1::{self, TargetBatch};
use amod_sim_core::{RequestEventKind, Simulator, Status, TargetReason};

/// One command: dense vehicle index, dense node, reason (`None`: stop).
pub(crate) type Command = (usize, u32, Option<TargetReason>);

/// A vehicle's status on the wire.
pub fn status(s: Status) -> v1::VehicleStatus {
    match s {
        // Driving to a coverage target is staying in the region: idle, as
        // the paper counts it, and a generator of the next coverage tick.
        Status::Idle | Status::Relocating(TargetReason::Coverage) => v1::VehicleStatus::Idle,
        Status::Relocating(_) => v1::VehicleStatus::Relocating,
        Status::ToPickup => v1::VehicleStatus::ToPickup,
        Status::Occupied => v1::VehicleStatus::Occupied,
    }
}

/// A request event's kind on the wire.
pub fn event_kind(k: RequestEventKind) -> v1::RequestEventKind {
    match k {
        RequestEventKind::Issued => v1::RequestEventKind::Issued,
        RequestEventKind::Matched => v1::RequestEventKind::Matched,
        RequestEventKind::PickedUp => v1::RequestEventKind::PickedUp,
        RequestEventKind::Cancelled => v1::RequestEventKind::Cancelled,
    }
}

/// A target's reason from the wire: `None` for a stop, `Err` for a value
/// the simulator does not know.
pub fn target_reason(reason: i32) -> Result<Option<TargetReason>, &'static str> {
    match v1::TargetReason::try_from(reason) {
        Ok(v1::TargetReason::Relocate) => Ok(Some(TargetReason::Relocate)),
        Ok(v1::TargetReason::Coverage) => Ok(Some(TargetReason::Coverage)),
        Ok(v1::TargetReason::Lp) => Ok(Some(TargetReason::Lp)),
        Ok(v1::TargetReason::Stay) => Ok(None),
        _ => Err("unknown reason"),
    }
}

/// A vehicle's id on the wire (1-based: 0 means none).
pub fn vehicle_id(index: usize) -> u32 {
    index as u32 + 1
}

/// Simulated seconds as whole milliseconds on the wire.
pub fn millis(seconds: f64) -> u64 {
    (seconds * 1000.0).round().max(0.0) as u64
}

/// The snapshots of every region at this instant, for `tick`.
pub fn snapshots(sim: &Simulator, tick: &v1::Tick) -> Vec<v1::RegionVehicles> {
    let city = sim.city();
    let osm = |node: u32| city.network.node(node).osm_id;
    let mut out: Vec<v1::RegionVehicles> = (0..city.partition.count() as u32)
        .map(|region| v1::RegionVehicles {
            tick_seq: tick.seq,
            region,
            vehicles: Vec::new(),
            epoch: tick.epoch,
            fleet_size: sim.vehicles().len() as u32,
        })
        .collect();
    for (i, v) in sim.vehicles().iter().enumerate() {
        let region = sim.region_of_vehicle(i) as usize;
        out[region].vehicles.push(v1::VehicleState {
            id: vehicle_id(i),
            node: osm(v.at),
            next_node: osm(v.next),
            eta_s: v.remaining_s(),
            status: status(v.status) as i32,
            newly_empty: v.newly_empty,
            target_node: if v.destination == amod_sim_core::vehicle::NO_NODE {
                0
            } else {
                osm(v.destination)
            },
        });
    }
    out
}

/// The request events since the last call (drained from the simulator),
/// for `tick`.
pub fn request_events(sim: &mut Simulator, tick: &v1::Tick) -> v1::RequestEvents {
    let events = sim.drain_events();
    let city = sim.city();
    let osm = |node: u32| city.network.node(node).osm_id;
    v1::RequestEvents {
        tick_seq: tick.seq,
        epoch: tick.epoch,
        events: events
            .into_iter()
            .map(|e| {
                let request = sim.requests()[e.request];
                v1::RequestEvent {
                    request_id: request.id,
                    kind: event_kind(e.kind) as i32,
                    origin: osm(request.origin),
                    destination: osm(request.destination),
                    issue_time_ms: millis(request.issue_s),
                    vehicle_id: e.vehicle.map_or(0, vehicle_id),
                }
            })
            .collect(),
    }
}

/// Checks the city-level facts of a batch (its region, its vehicles, its
/// nodes) and turns it into dense commands. `region` is `None` for the LP
/// node's batches (fleet-wide).
pub(crate) fn commands(
    sim: &Simulator,
    region: Option<u32>,
    batch: &TargetBatch,
) -> Result<Vec<Command>, &'static str> {
    if let Some(region) = region {
        if batch.region != region {
            return Err("region differs from its key");
        }
        if region as usize >= sim.city().partition.count() {
            return Err("unknown region");
        }
    }
    let vehicles = sim.vehicles().len();
    batch
        .targets
        .iter()
        .map(|t| {
            let vehicle = t.vehicle_id as usize;
            if vehicle == 0 || vehicle > vehicles {
                return Err("unknown vehicle");
            }
            let node = sim.city().network.index_of(t.node).ok_or("unknown node")?;
            Ok((vehicle - 1, node, target_reason(t.reason)?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_vehicles_sent_away_are_relocating_on_the_wire() {
        // The paper's idle vehicles stay in their region, also while they
        // drive to a coverage target: coverage must see them as generators.
        assert_eq!(status(Status::Idle), v1::VehicleStatus::Idle);
        assert_eq!(
            status(Status::Relocating(TargetReason::Coverage)),
            v1::VehicleStatus::Idle
        );
        assert_eq!(
            status(Status::Relocating(TargetReason::Relocate)),
            v1::VehicleStatus::Relocating
        );
        assert_eq!(
            status(Status::Relocating(TargetReason::Lp)),
            v1::VehicleStatus::Relocating
        );
        assert_eq!(status(Status::ToPickup), v1::VehicleStatus::ToPickup);
        assert_eq!(status(Status::Occupied), v1::VehicleStatus::Occupied);
    }

    #[test]
    fn wire_reasons_map_to_the_simulator_and_back() {
        assert_eq!(
            target_reason(v1::TargetReason::Relocate as i32),
            Ok(Some(TargetReason::Relocate))
        );
        assert_eq!(target_reason(v1::TargetReason::Stay as i32), Ok(None));
        assert!(target_reason(99).is_err());
        assert_eq!(vehicle_id(0), 1);
    }
}
