//! Every message says what it is (issue 15, defect 5): protobuf alone
//! cannot tell messages apart (an empty `TargetBatch` of the run is a valid
//! empty `RegionVehicles`, field for field), so every publication is tagged
//! with its message's full name in the Zenoh encoding, and a subscription
//! refuses, and counts, a sample tagged as another message or not tagged.

use std::time::Duration;

use amod_bus::{Rejections, Subscription, ZenohArgs};
use amod_proto::Keys;
use amod_proto::v1::{RegionVehicles, TargetBatch};

const EPOCH: u64 = 1_765_000_000_000_000;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sample_of_another_message_type_is_refused_and_counted() {
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let keys =
        Keys::new(&format!("identity-{}", std::process::id())).unwrap_or_else(|e| panic!("{e}"));
    let key = keys.region_vehicles(0);
    let rejections = Rejections::default();
    let mut snapshots: Subscription<RegionVehicles> =
        Subscription::new(&session, &key, rejections.clone())
            .await
            .unwrap_or_else(|e| panic!("{e}"));

    // A region node's (empty) answer, published on the snapshot key: its
    // bytes decode as a snapshot of tick 3 with no vehicle.
    let answer = TargetBatch {
        tick_seq: 3,
        region: 0,
        targets: Vec::new(),
        epoch: EPOCH,
    };
    amod_bus::put(&session, &key, &answer)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    // A real snapshot, once tagged and once not.
    let snapshot = RegionVehicles {
        tick_seq: 4,
        region: 0,
        vehicles: Vec::new(),
        epoch: EPOCH,
        fleet_size: 10,
    };
    session
        .put(&key, prost::Message::encode_to_vec(&snapshot))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    amod_bus::put(&session, &key, &snapshot)
        .await
        .unwrap_or_else(|e| panic!("{e}"));

    let received = tokio::time::timeout(Duration::from_secs(10), snapshots.recv())
        .await
        .unwrap_or_else(|_| panic!("no snapshot came"))
        .unwrap_or_else(|| panic!("the session closed"));
    assert_eq!(received.message, snapshot, "the first sample taken");
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(snapshots.try_recv().is_none(), "a refused sample was taken");
    let counts = rejections.snapshot();
    assert_eq!(
        counts.get("region/0/vehicles: another message type than the key carries"),
        Some(&1),
        "{counts:?}"
    );
    assert_eq!(
        counts.get(
            "region/0/vehicles: untagged (Zenoh encoding must be application/protobuf;<message name>, docs/protocol.md)"
        ),
        Some(&1),
        "{counts:?}"
    );
    let _ = session.close().await;
}
