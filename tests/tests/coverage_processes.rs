//! `amod-coverage` processes serving a fleet over loopback TCP Zenoh: the
//! fleet listens, one process per region connects; the metrics equal those
//! of the embedded run (all nodes on the fleet's own session).

use std::process::{Command, Stdio};

use sim_driver::run::Policy;

#[allow(dead_code, unused_imports)]
mod support;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn separate_processes_give_the_embedded_metrics() {
    let (embedded, processes) =
        support::embedded_and_processes(Policy::Lower, "coverage", |scenario, fleet, endpoint| {
            (0..5)
                .map(|region| {
                    Command::new(support::binary("amod-coverage"))
                        .args(["--scenario", &scenario.display().to_string()])
                        .args(["--region", &region.to_string(), "--fleet", fleet])
                        .args(["--connect", endpoint])
                        .stdout(Stdio::null())
                        .spawn()
                })
                .collect()
        })
        .await;
    assert!(
        embedded.summary.rebalancing_km > 0.0,
        "coverage moved no vehicle"
    );
    assert_eq!(embedded.rejected_messages, 0);
    assert_eq!(
        support::deterministic(&embedded),
        support::deterministic(&processes)
    );
}
