//! Every refusal reaches the run's report: a peer on the bus publishes
//! garbage on region 0's snapshot key during an embedded run, and the
//! report's `rejections` names the region node that refused it.

// Only the short scenario and the settings of the shared support are used.
#[allow(dead_code, unused_imports)]
mod support;

use amod_bus::{Shutdown, ZenohArgs};
use amod_proto::Keys;
use sim_driver::run::Policy;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_s_refusals_are_in_the_run_s_report_by_role() {
    let (scenario_path, city) = support::short_scenario("rejections");
    let fleet = format!("rejections-{}", std::process::id());
    let session = ZenohArgs::default()
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let (stop_rogue, mut rogue_stop) = Shutdown::new();
    let rogue = {
        let session = session.clone();
        let key = keys.region_vehicles(0);
        tokio::spawn(async move {
            loop {
                let _ = session
                    .put(&key, vec![0xff, 0x01])
                    .encoding(amod_proto::encoding_of::<amod_proto::v1::RegionVehicles>())
                    .await;
                tokio::select! {
                    _ = tokio::time::sleep(std::time::Duration::from_millis(20)) => {}
                    _ = rogue_stop.wait() => return,
                }
            }
        })
    };
    let (_trigger, shutdown) = Shutdown::new();
    let result = sim_driver::launch::run_with_nodes(
        &session,
        &session,
        &city,
        &support::settings(Policy::Lower, &fleet),
        None,
        true,
        shutdown,
        &mut |_, _| {},
    )
    .await;
    stop_rogue.trigger();
    let _ = rogue.await;
    let _ = session.close().await;
    let _ = std::fs::remove_file(scenario_path);
    let (report, _) = result.unwrap_or_else(|e| panic!("{e}"));
    let region0 = report
        .rejections
        .get("region/0")
        .unwrap_or_else(|| panic!("no region/0 in {:?}", report.rejections));
    assert!(
        region0
            .keys()
            .all(|reason| reason.contains("region/0/vehicles")),
        "{region0:?}"
    );
    assert!(region0.values().sum::<u64>() > 0);
    // The other nodes heard nothing wrong, and said so at the last tick.
    for region in 1..city.partition.count() {
        let counts = report.rejections.get(&format!("region/{region}"));
        assert_eq!(counts, Some(&Default::default()), "{:?}", report.rejections);
    }
    assert!(
        report
            .rejections
            .iter()
            .all(|(role, counts)| role == "region/0" || counts.is_empty()),
        "{:?}",
        report.rejections
    );
}
