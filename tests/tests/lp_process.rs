//! An `amod-lp` process serving a fleet over loopback TCP Zenoh gives the
//! metrics of the embedded LP node.

use std::process::{Command, Stdio};

use sim_driver::run::Policy;

#[allow(dead_code, unused_imports)]
mod support;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_separate_lp_process_gives_the_embedded_metrics() {
    let (embedded, process) =
        support::embedded_and_processes(Policy::Lp, "lp", |scenario, fleet, endpoint| {
            vec![
                Command::new(support::binary("amod-lp"))
                    .args(["--scenario", &scenario.display().to_string()])
                    .args(["--fleet", fleet, "--connect", endpoint])
                    .stdout(Stdio::null())
                    .spawn(),
            ]
        })
        .await;
    assert!(embedded.summary.rebalancing_km > 0.0, "LP moved no vehicle");
    assert!(embedded.targets_applied > 0);
    assert_eq!(embedded.rejected_messages, 0);
    assert_eq!(
        support::deterministic(&embedded),
        support::deterministic(&process)
    );
}
