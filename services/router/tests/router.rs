//! `amod-router` as a process, started as the deployment starts it: the
//! committed `deploy/zenoh/router.json5` and a dictionary made by
//! `deploy/credentials.sh`, listening on loopback.
//!
//! - a service with its credentials is let in, and what it may publish
//!   reaches the services that may hear it, through the router;
//! - a client without credentials, or with a wrong password, is refused at
//!   the door;
//! - a service publishing on another role's key is dropped by the router
//!   (its ticks never reach the region node that hears the clock);
//! - a configuration that is not a router's, or a missing dictionary, is
//!   refused with a one-line error and no backtrace;
//! - SIGTERM stops it cleanly.
//!
//! This package's own test also makes `cargo test --workspace` build the
//! `amod-router` binary, which `tests/tests/secured.rs` and `deploy.rs` run.

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use amod_bus::{Rejections, Session, Subscription, ZenohArgs};
use amod_proto::Keys;
use amod_proto::v1::Tick;
use amod_tests::workspace_file;

/// The router binary cargo built for this test.
const ROUTER: &str = env!("CARGO_BIN_EXE_amod-router");

/// A router on a loopback port with fresh credentials; killed and its
/// credentials removed on drop.
struct Router {
    child: Child,
    endpoint: String,
    secrets: PathBuf,
}

impl Router {
    /// Starts it; `logs` receives its stderr (piped only where a test reads
    /// it, so that an unread pipe can never fill and block the router).
    fn start(tag: &str, logs: Stdio) -> Self {
        let secrets =
            std::env::temp_dir().join(format!("amod-router-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&secrets);
        amod_tests::make_credentials(&secrets, 5);
        let port = amod_bus::free_local_port().unwrap_or_else(|e| panic!("{e}"));
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let child = Command::new(ROUTER)
            .arg("--config")
            .arg(workspace_file("deploy/zenoh/router.json5"))
            .args(["--listen", &endpoint])
            .arg("--dictionary")
            .arg(secrets.join("dictionary.txt"))
            .env("RUST_LOG", "amod_router=info")
            .stderr(logs)
            .spawn()
            .unwrap_or_else(|e| panic!("{ROUTER}: {e}"));
        let router = Self {
            child,
            endpoint,
            secrets,
        };
        router.wait_listening(port);
        router
    }

    /// Waits until the router accepts TCP connections (10 s at most).
    fn wait_listening(&self, port: u16) {
        assert!(
            amod_tests::listening_within(port, Duration::from_secs(10)),
            "amod-router does not listen on {}",
            self.endpoint
        );
    }

    fn password_file(&self, user: &str) -> PathBuf {
        self.secrets.join(format!("{user}.password"))
    }

    /// A client session as the deployment's services open it
    /// (`deploy/zenoh/client.json5`), as `user` with `password_file`
    /// (`None`: no credentials), giving up after 3 s.
    async fn client(&self, credentials: Option<(&str, PathBuf)>) -> Result<Session, String> {
        let (user, password_file) = credentials.unzip();
        let args = ZenohArgs {
            config: Some(workspace_file("deploy/zenoh/client.json5")),
            connect: vec![self.endpoint.clone()],
            user: user.map(str::to_owned),
            password_file,
            ..ZenohArgs::default()
        };
        let mut config = args.to_config().map_err(|e| e.to_string())?;
        config
            .insert_json5("connect/timeout_ms", "3000")
            .map_err(|e| e.to_string())?;
        amod_bus::open(config).await.map_err(|e| e.to_string())
    }

    /// A client session of the deployment's service `user`.
    async fn service(&self, user: &str) -> Session {
        self.client(Some((user, self.password_file(user))))
            .await
            .unwrap_or_else(|e| panic!("{user}'s credentials were refused: {e}"))
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.secrets);
    }
}

fn tick(seq: u64) -> Tick {
    Tick {
        seq,
        epoch: 1,
        lower_due: true,
        ..Tick::default()
    }
}

/// A tick far from any the fleet publishes: what an intruder would send.
const FORGED_FROM: u64 = 1_000_000;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn services_are_let_in_by_their_credentials_and_heard_only_on_their_own_keys() {
    let router = Router::start("roles", Stdio::inherit());
    let fleet_name = format!("router-test-{}", std::process::id());
    let keys = Keys::new(&fleet_name).unwrap_or_else(|e| panic!("{e}"));
    let fleet = router.service("fleet").await;
    let region = router.service("region-0").await;
    let intruder = router.service("region-1").await;
    let rejections = Rejections::default();
    let mut clock = Subscription::<Tick>::new(&region, &keys.clock(), rejections.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));

    // The subscription takes a moment to reach the router: publish until
    // 20 of the fleet's ticks are heard, each after one of the intruder's.
    let mut heard = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seq = 0;
    while heard.iter().filter(|&&s| s < FORGED_FROM).count() < 20 && Instant::now() < deadline {
        seq += 1;
        let forged = amod_bus::put(&intruder, &keys.clock(), &tick(FORGED_FROM + seq)).await;
        forged.unwrap_or_else(|e| panic!("the intruder's put: {e}"));
        amod_bus::put(&fleet, &keys.clock(), &tick(seq))
            .await
            .unwrap_or_else(|e| panic!("the fleet's put: {e}"));
        while let Ok(Some(received)) =
            tokio::time::timeout(Duration::from_millis(50), clock.recv()).await
        {
            heard.push(received.message.seq);
        }
    }
    for session in [fleet, region, intruder] {
        let _ = session.close().await;
    }
    let from_fleet = heard.iter().filter(|&&s| s < FORGED_FROM).count();
    assert!(
        from_fleet >= 20,
        "the region node heard {from_fleet} of the fleet's {seq} ticks through the router"
    );
    let forged: Vec<_> = heard.iter().filter(|&&s| s >= FORGED_FROM).collect();
    assert!(
        forged.is_empty(),
        "region 1's ticks on the clock got through: {forged:?}"
    );
    assert_eq!(rejections.total(), 0, "{:?}", rejections.snapshot());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_the_right_credentials_is_refused() {
    let router = Router::start("strangers", Stdio::inherit());
    assert!(
        router.client(None).await.is_err(),
        "a client without credentials was let in"
    );
    let wrong = router.secrets.join("wrong.password");
    std::fs::write(&wrong, "not-the-password\n").unwrap_or_else(|e| panic!("{e}"));
    for (user, password_file) in [
        ("fleet", wrong.clone()),
        ("nobody", wrong.clone()),
        // Another service's password for the fleet's name.
        ("fleet", router.password_file("deepc")),
    ] {
        let session = router.client(Some((user, password_file.clone()))).await;
        assert!(
            session.is_err(),
            "{user} with {} was let in",
            password_file.display()
        );
    }
    // And the right one still is: the refusals did not just mean a dead router.
    let _ = router.service("fleet").await.close().await;
}

fn router_output(args: &[&str]) -> Output {
    Command::new(ROUTER)
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap_or_else(|e| panic!("{ROUTER}: {e}"))
}

/// Asserts a one-line user error: exit code 1, `error: …` naming `needle`,
/// no panic, no backtrace.
fn assert_user_error(output: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("error: ") && stderr.contains(needle),
        "{stderr}"
    );
    assert!(
        !stderr.contains("panicked") && !stderr.contains("backtrace"),
        "{stderr}"
    );
}

#[test]
fn a_configuration_that_is_not_a_routers_is_refused() {
    let client = workspace_file("deploy/zenoh/client.json5");
    let output = router_output(&["--config", &client.display().to_string()]);
    assert_user_error(&output, "not \"router\"");
    let missing = workspace_file("deploy/zenoh/no-such-file.json5");
    let output = router_output(&["--config", &missing.display().to_string()]);
    assert_user_error(&output, "no-such-file.json5");
}

#[test]
fn a_missing_dictionary_is_refused() {
    let config = workspace_file("deploy/zenoh/router.json5");
    let output = router_output(&[
        "--config",
        &config.display().to_string(),
        "--listen",
        "tcp/127.0.0.1:0",
        "--dictionary",
        "/nonexistent/dictionary.txt",
    ]);
    assert_user_error(
        &output,
        "--dictionary /nonexistent/dictionary.txt: no such file",
    );
}

#[test]
fn sigterm_stops_it_cleanly() {
    let mut router = Router::start("sigterm", Stdio::piped());
    let pid = router.child.id().to_string();
    let sent = Command::new("kill").args(["-TERM", &pid]).status();
    assert!(sent.is_ok_and(|s| s.success()), "kill -TERM {pid}");
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        match router.child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
            other => panic!("the router did not stop on SIGTERM: {other:?}"),
        }
    };
    let mut stderr = String::new();
    if let Some(mut pipe) = router.child.stderr.take() {
        use std::io::Read;
        let _ = pipe.read_to_string(&mut stderr);
    }
    assert!(status.success(), "{status}: {stderr}");
    assert!(stderr.contains("router up"), "{stderr}");
    assert!(stderr.contains("router down"), "{stderr}");
}
