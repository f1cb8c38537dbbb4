//! A stand-in region node, for tests and benchmarks of the bus: it answers
//! every tick for a set of regions, the way a real region node will, with a
//! trivial policy. It talks to the fleet only over Zenoh.

use std::collections::BTreeMap;

use amod_bus::{BusError, Publisher, Rejections, Session, Shutdown, Subscription};
use amod_proto::Keys;
use amod_proto::keys::Role;
use amod_proto::v1::{self, RegionVehicles, TargetBatch, Tick};

/// What the stand-in answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Behaviour {
    /// An empty batch at every tick.
    Empty,
    /// Every idle vehicle of a region is sent (coverage) to the node of the
    /// region's lowest-id vehicle.
    Gather,
    /// Declares its liveliness tokens but never answers.
    Silent,
}

/// Runs a stand-in node for `regions` of fleet `fleet` until `shutdown`.
pub async fn run(
    session: Session,
    fleet: String,
    regions: Vec<u32>,
    behaviour: Behaviour,
    mut shutdown: Shutdown,
) -> Result<(), BusError> {
    let keys = Keys::new(&fleet).map_err(|e| BusError::Config(e.to_string()))?;
    let rejections = Rejections::default();
    let mut clock: Subscription<Tick> =
        Subscription::new(&session, &keys.clock(), rejections.clone()).await?;
    let mut snapshots_by_region = Vec::new();
    let mut publishers = BTreeMap::new();
    for &r in &regions {
        snapshots_by_region.push((
            r,
            Subscription::<RegionVehicles>::new(
                &session,
                &keys.region_vehicles(r),
                rejections.clone(),
            )
            .await?,
        ));
        publishers.insert(r, Publisher::new(&session, keys.region_targets(r)).await?);
    }
    let mut tokens = Vec::new();
    for &r in &regions {
        tokens.push(
            amod_bus::declare_alive(&session, keys.alive(Role::Coverage, &r.to_string())).await?,
        );
    }
    // Latest snapshot per region.
    let mut latest: BTreeMap<u32, RegionVehicles> = BTreeMap::new();
    loop {
        let tick = tokio::select! {
            tick = clock.recv() => match tick { Some(t) => t.message, None => return Ok(()) },
            _ = shutdown.wait() => return Ok(()),
        };
        if behaviour == Behaviour::Silent {
            continue;
        }
        // The snapshots of a tick are published before it: collect them.
        for (r, subscription) in &mut snapshots_by_region {
            while latest.get(r).is_none_or(|s| s.tick_seq < tick.seq) {
                let snapshot = tokio::select! {
                    s = subscription.recv() => match s { Some(s) => s.message, None => return Ok(()) },
                    _ = shutdown.wait() => return Ok(()),
                };
                latest.insert(*r, snapshot);
            }
        }
        for (&r, publisher) in &publishers {
            let targets = match (behaviour, latest.get(&r)) {
                (Behaviour::Gather, Some(snapshot)) if snapshot.tick_seq == tick.seq => {
                    gather(snapshot)
                }
                _ => Vec::new(),
            };
            publisher
                .put(&TargetBatch {
                    tick_seq: tick.seq,
                    region: r,
                    targets,
                    epoch: tick.epoch,
                })
                .await?;
        }
    }
}

fn gather(snapshot: &RegionVehicles) -> Vec<v1::Target> {
    let Some(anchor) = snapshot.vehicles.iter().min_by_key(|v| v.id) else {
        return Vec::new();
    };
    snapshot
        .vehicles
        .iter()
        .filter(|v| v.is_idle())
        .map(|v| v1::Target {
            vehicle_id: v.id,
            node: anchor.next_node,
            reason: v1::TargetReason::Coverage as i32,
        })
        .collect()
}
