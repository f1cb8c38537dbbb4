//! `Presence` through a Zenoh router, as in a deployment (every node a
//! client of the router): a token alive before the watch began, and listed
//! by a liveliness query first (as every node's startup lists who is
//! there), is seen to arrive and then to go.
//!
//! Without the watch's `history`, Zenoh sent the client the token's
//! undeclaration but not its declaration, and dropped it ("Unknown
//! token"): a region node killed and restarted quickly left no trace in
//! the fleet's report (`deploy/smoke.sh`, check 4).

use std::time::Duration;

use amod_bus::{Presence, PresenceChange, Session, ZenohArgs};

async fn open(mode: &str, listen: Option<&str>, connect: Option<&str>) -> Session {
    let args = ZenohArgs {
        listen: listen.map(str::to_owned).into_iter().collect(),
        connect: connect.map(str::to_owned).into_iter().collect(),
        ..ZenohArgs::default()
    };
    let mut config = args.to_config().unwrap_or_else(|e| panic!("{e}"));
    config
        .insert_json5("mode", &format!("{mode:?}"))
        .unwrap_or_else(|e| panic!("{e}"));
    amod_bus::open(config)
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The next change within 5 s.
async fn next(watch: &mut Presence) -> Option<PresenceChange> {
    tokio::time::timeout(Duration::from_secs(5), watch.recv())
        .await
        .ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_sees_a_token_older_than_its_watch_go() {
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = open("router", Some(&endpoint), None).await;
    let node = open("client", None, Some(&endpoint)).await;
    let key = format!("amod/presence-{}/alive/coverage/2", std::process::id());
    let token = amod_bus::declare_alive(&node, key.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let fleet = open("client", None, Some(&endpoint)).await;
    let pattern = key.replace("/coverage/2", "/coverage/*");
    assert!(
        amod_bus::wait_alive(&fleet, &pattern, Duration::from_secs(5))
            .await
            .unwrap_or_else(|e| panic!("{e}")),
        "the token was never listed"
    );
    let mut watch = Presence::watch(&fleet, &pattern)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let arrival = next(&mut watch).await;
    assert_eq!(
        arrival,
        Some(PresenceChange {
            key: key.clone(),
            alive: true
        }),
        "the token alive before the watch"
    );

    // The node goes (its token undeclared, as when its session ends).
    drop(token);
    let departure = next(&mut watch).await;
    assert_eq!(
        departure,
        Some(PresenceChange {
            key: key.clone(),
            alive: false
        }),
        "the token's departure was not seen"
    );
    for session in [node, fleet, router] {
        let _ = session.close().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forgetting_arrivals_keeps_departures() {
    let (first, second) = amod_bus::linked_loopback_sessions()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let base = format!("amod/forget-{}/alive/coverage", std::process::id());
    let pattern = format!("{base}/*");
    let goes = amod_bus::declare_alive(&first, format!("{base}/0"))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut watch = Presence::watch(&second, &pattern)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    // A second watch tells when the changes below have come.
    let mut witness = Presence::watch(&second, &pattern)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let arrived = next(&mut witness).await;
    assert!(arrived.as_ref().is_some_and(|c| c.alive), "{arrived:?}");
    let _comes = amod_bus::declare_alive(&first, format!("{base}/1"))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    drop(goes);
    for _ in 0..2 {
        let change = next(&mut witness).await;
        assert!(change.is_some(), "the witness saw no more");
    }
    // The watch's callback may run after the witness's: wait until its
    // queue holds the three (token 0 from history, 1 arriving, 0 going).
    let queued = tokio::time::timeout(Duration::from_secs(5), async {
        while watch.queued() < 3 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    assert!(queued.is_ok(), "the watch saw {} changes", watch.queued());
    watch.forget_arrivals();
    let kept: Vec<_> = std::iter::from_fn(|| watch.try_recv()).collect();
    assert_eq!(
        kept,
        vec![PresenceChange {
            key: format!("{base}/0"),
            alive: false
        }],
        "only the departure is kept"
    );
    let _ = first.close().await;
    let _ = second.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_departure_is_told_once_no_token_of_the_key_is_left() {
    let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = open("router", Some(&endpoint), None).await;
    let old = open("client", None, Some(&endpoint)).await;
    let successor = open("client", None, Some(&endpoint)).await;
    let fleet = open("client", None, Some(&endpoint)).await;
    let key = format!("amod/successor-{}/alive/coverage/1", std::process::id());
    let mut watch = Presence::watch(&fleet, &key)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let first = amod_bus::declare_alive(&old, key.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(next(&mut watch).await.is_some_and(|c| c.alive));
    // A successor declares the same key before the old token goes (a
    // killed node's lease outlived by its restart).
    let second = amod_bus::declare_alive(&successor, key.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let _ = amod_bus::alive_now(&fleet, &key).await;
    drop(first);
    let _ = old.close().await;
    let after = tokio::time::timeout(Duration::from_secs(2), watch.recv())
        .await
        .ok();
    assert!(
        after.as_ref().is_none_or(|c| c.alive),
        "a departure told while a token of the key is alive: {after:?}"
    );
    drop(second);
    let gone = next(&mut watch).await;
    assert!(gone.is_some_and(|c| !c.alive), "the last token's departure");
    for session in [successor, fleet, router] {
        let _ = session.close().await;
    }
}
