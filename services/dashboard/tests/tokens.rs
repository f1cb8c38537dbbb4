//! Two dashboards on one deployment, over loopback Zenoh: each holds a
//! liveliness token of its own, so that one going away is seen as one
//! going away (they shared `alive/dashboard/0`: the other's token vanished
//! with it, or hid that the first was gone).

use std::sync::Arc;
use std::time::Duration;

use amod_bus::{Session, Shutdown};
use amod_city::{City, Scenario};
use amod_proto::Keys;
use amod_proto::keys::Role;

fn city() -> Arc<City> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/builtin.toml");
    let scenario = Scenario::read(std::path::Path::new(path)).expect("builtin scenario");
    Arc::new(City::load(&scenario, None).expect("builtin city"))
}

/// The distinct keys of the dashboards' tokens alive now, as seen from
/// `session` (two tokens on one key are one key: one name for two nodes).
async fn dashboards(session: &Session, keys: &Keys) -> Vec<String> {
    let alive = amod_bus::alive_now(session, &keys.all_alive(Role::Dashboard))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let distinct: std::collections::BTreeSet<String> = alive.into_iter().collect();
    distinct.into_iter().collect()
}

/// Polls until `want` dashboards' tokens are alive (10 s at most).
async fn until_dashboards(session: &Session, keys: &Keys, want: usize) -> Vec<String> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let alive = dashboards(session, keys).await;
        if alive.len() == want || tokio::time::Instant::now() >= deadline {
            return alive;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_dashboards_hold_tokens_of_their_own() {
    let city = city();
    let fleet = format!("dashboard-tokens-{}", std::process::id());
    let keys = Keys::new(&fleet).unwrap_or_else(|e| panic!("{e}"));
    let (first_session, second_session) = amod_bus::linked_loopback_sessions()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut stops = Vec::new();
    let mut runs = Vec::new();
    for session in [first_session.clone(), second_session.clone()] {
        let listener = amod_dashboard::bind("127.0.0.1:0".parse().expect("an address"))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        let (stop, shutdown) = Shutdown::new();
        stops.push(stop);
        let (city, fleet) = (city.clone(), fleet.clone());
        runs.push(tokio::spawn(amod_dashboard::serve(
            listener, session, city, fleet, shutdown,
        )));
    }
    let both = until_dashboards(&second_session, &keys, 2).await;
    assert_eq!(both.len(), 2, "two dashboards, tokens {both:?}");

    // The first stops: the second's token stays, the first's is gone.
    stops[0].trigger();
    let first = runs.remove(0).await.unwrap_or_else(|e| panic!("{e}"));
    assert!(first.is_ok(), "{first:?}");
    let left = until_dashboards(&second_session, &keys, 1).await;
    assert_eq!(left.len(), 1, "one dashboard left, tokens {left:?}");
    assert!(both.contains(&left[0]), "{left:?} not among {both:?}");

    stops[1].trigger();
    let _ = runs.remove(0).await;
    let _ = first_session.close().await;
    let _ = second_session.close().await;
}
