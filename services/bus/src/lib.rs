//! Zenoh plumbing of amod: session configuration from zenoh-style CLI flags,
//! typed publishers and validated subscriptions, liveliness tokens, and a
//! graceful-shutdown signal. Every node of the project goes through here.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use amod_proto::{Name, Validate, ValidationError, encoding_of};
use prost::Message;
use tokio::sync::mpsc;

pub use zenoh::Session;

mod assembler;
mod clock;
mod inbox;
mod presence;
mod report_rejections;
mod run_end;
mod run_gate;
mod shutdown;
pub use assembler::{Assembler, Next, Refused, Slot};
pub use clock::{
    Clock, ClockArgs, ClockError, MAX_LAG_TICKS, MAX_SKEW_TICKS, OFF_CLOCK, WallClock, unix_now_s,
};
pub use inbox::{Admitted, Inbox, NewRun, Stamped, Verdict, verdict};
pub use presence::{Presence, PresenceChange, alive_now, declare_alive, wait_alive};
pub use report_rejections::{REPORT_EVERY, RejectionReporter};
pub use run_end::Runs;
pub use run_gate::{
    Admit, EPOCH_MAX_AGE_S, EPOCH_MAX_LEAD_S, RUN_SILENCE, RunGate, RunRefusal, new_epoch,
};
pub use shutdown::{Shutdown, ShutdownTrigger, trigger_on_signals};

/// A failure of the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The Zenoh configuration is refused.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// Zenoh failed (its errors are boxed trait objects; wrapped here).
    #[error("zenoh: {context}: {message}")]
    Zenoh {
        /// What was being done.
        context: String,
        /// Zenoh's message.
        message: String,
    },
    /// No free loopback port could be had.
    #[error("no free loopback port: {0}")]
    Port(std::io::Error),
}

/// Wraps a zenoh error with what was being done.
pub fn zenoh_error(context: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BusError {
    let context = context.into();
    move |e| BusError::Zenoh {
        context,
        message: e.to_string(),
    }
}

/// The zenoh-style session flags every binary of the project takes.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:7447 (a router or another
    /// node); repeatable.
    #[arg(long = "connect", short = 'e', value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447, so that other nodes can
    /// connect; repeatable.
    #[arg(long = "listen", short = 'l', value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5); --connect and --listen are added to it.
    #[arg(long = "config", short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// User name to authenticate with to a router that asks for one
    /// (Zenoh's user/password authentication; deploy/README.md).
    #[arg(
        long = "zenoh-user",
        env = "AMOD_ZENOH_USER",
        value_name = "NAME",
        requires = "password_file"
    )]
    pub user: Option<String>,
    /// File whose first line is the password of --zenoh-user (a file, so
    /// that the password is in no process listing).
    #[arg(
        long = "zenoh-password-file",
        env = "AMOD_ZENOH_PASSWORD_FILE",
        value_name = "FILE",
        requires = "user"
    )]
    pub password_file: Option<PathBuf>,
}

impl ZenohArgs {
    /// Whether any flag asks for a link outside the process.
    pub fn is_external(&self) -> bool {
        !self.connect.is_empty() || !self.listen.is_empty() || self.config.is_some()
    }

    /// The session configuration: from `--config` if given, else peer mode
    /// with multicast scouting off and nothing listening (reachable from
    /// nowhere) — except that a peer connecting to loopback endpoints listens
    /// on an ephemeral loopback port, so that peers meeting through a common
    /// one (gossip) can link to each other; then `--connect` and `--listen`.
    pub fn to_config(&self) -> Result<zenoh::Config, BusError> {
        for endpoint in &self.connect {
            check_endpoint("--connect", endpoint)?;
        }
        for endpoint in &self.listen {
            check_endpoint("--listen", endpoint)?;
        }
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| BusError::Config(format!("{}: {e}", path.display())))?,
            None => {
                let mut config = zenoh::Config::default();
                insert(&mut config, "mode", "\"peer\"")?;
                if self.connect.is_empty() {
                    // Alone in the process: reachable from nowhere.
                    insert(&mut config, "listen/endpoints", "[]")?;
                } else if self.connect.iter().all(|e| is_loopback(e)) {
                    // Peers that connect to a peer reach the others through
                    // gossip, which needs each of them to listen: on loopback,
                    // an ephemeral loopback port.
                    insert(&mut config, "listen/endpoints", "[\"tcp/127.0.0.1:0\"]")?;
                }
                config
            }
        };
        if self.config.is_none() {
            insert(&mut config, "scouting/multicast/enabled", "false")?;
        }
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            insert(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if let (Some(user), Some(path)) = (&self.user, &self.password_file) {
            let password = std::fs::read_to_string(path).map_err(|e| {
                BusError::Config(format!("--zenoh-password-file {}: {e}", path.display()))
            })?;
            let password = password.lines().next().unwrap_or("").trim();
            if password.is_empty() {
                return Err(BusError::Config(format!(
                    "--zenoh-password-file {}: the first line is empty",
                    path.display()
                )));
            }
            insert(
                &mut config,
                "transport/auth/usrpwd/user",
                &format!("{user:?}"),
            )?;
            insert(
                &mut config,
                "transport/auth/usrpwd/password",
                &format!("{password:?}"),
            )?;
        }
        Ok(config)
    }

    /// Opens a session with [`to_config`](Self::to_config).
    pub async fn open(&self) -> Result<Session, BusError> {
        open(self.to_config()?).await
    }
}

/// Refuses, at start, an endpoint Zenoh cannot parse or whose address does
/// not resolve: Zenoh would accept it and retry it for ever, so a typo
/// (`tcp/999.1.1.1:7447`) would leave the node waiting silently.
fn check_endpoint(flag: &str, text: &str) -> Result<(), BusError> {
    use std::net::ToSocketAddrs;
    let bad = |reason: String| BusError::Config(format!("{flag} {text}: {reason}"));
    let endpoint: zenoh::config::EndPoint = text.parse().map_err(|e| {
        bad(format!(
            "not a Zenoh endpoint ({e}); e.g. tcp/127.0.0.1:7447"
        ))
    })?;
    let protocol = endpoint.protocol();
    if matches!(protocol.as_str(), "tcp" | "udp" | "tls" | "quic" | "ws") {
        let address = endpoint.address();
        let resolved = address
            .as_str()
            .to_socket_addrs()
            .map_err(|e| bad(format!("the address does not resolve ({e})")))?;
        if resolved.count() == 0 {
            return Err(bad("the address resolves to nothing".into()));
        }
    }
    Ok(())
}

/// Whether an endpoint names this machine's loopback interface.
fn is_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    address.starts_with("127.")
        || address.starts_with("localhost:")
        || address.starts_with("[::1]:")
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), BusError> {
    config
        .insert_json5(key, value)
        .map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|i| format!("{i:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// Opens a session.
pub async fn open(config: zenoh::Config) -> Result<Session, BusError> {
    zenoh::open(config)
        .await
        .map_err(zenoh_error("opening the session"))
}

/// Configuration of a peer for loopback tests: listens on `listen` (if any)
/// and connects to `connect` (if any), multicast scouting off.
pub fn loopback_args(listen: Option<String>, connect: Option<String>) -> ZenohArgs {
    ZenohArgs {
        connect: connect.into_iter().collect(),
        listen: listen.into_iter().collect(),
        ..ZenohArgs::default()
    }
}

/// A free TCP port on 127.0.0.1 (bound and released; fine for tests).
pub fn free_local_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Two sessions linked over loopback TCP: the first listens on a free port
/// of 127.0.0.1, the second connects to it (for tests, benchmarks and runs
/// whose messages must cross TCP).
pub async fn linked_loopback_sessions() -> Result<(Session, Session), BusError> {
    let endpoint = format!(
        "tcp/127.0.0.1:{}",
        free_local_port().map_err(BusError::Port)?
    );
    let listener = loopback_args(Some(endpoint.clone()), None).open().await?;
    let connector = loopback_args(None, Some(endpoint)).open().await?;
    Ok((listener, connector))
}

// ---------------------------------------------------------------------------
// Publishing

/// Publishes protobuf messages on one key.
#[derive(Debug)]
pub struct Publisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl Publisher {
    /// Declares a publisher on `key`.
    pub async fn new(session: &Session, key: String) -> Result<Self, BusError> {
        let inner = session
            .declare_publisher(key.clone())
            .await
            .map_err(zenoh_error(format!("declaring a publisher on {key}")))?;
        Ok(Self { inner, key })
    }

    /// Encodes and publishes `message`, tagged with its name
    /// ([`encoding_of`]).
    pub async fn put<M: Message + Name>(&self, message: &M) -> Result<(), BusError> {
        self.inner
            .put(message.encode_to_vec())
            .encoding(encoding_of::<M>())
            .await
            .map_err(zenoh_error(format!("publishing on {}", self.key)))
    }

    /// The key.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Publishes `message` on `key` once, without declaring a publisher,
/// tagged with its name ([`encoding_of`]).
pub async fn put<M: Message + Name>(
    session: &Session,
    key: &str,
    message: &M,
) -> Result<(), BusError> {
    session
        .put(key, message.encode_to_vec())
        .encoding(encoding_of::<M>())
        .await
        .map_err(zenoh_error(format!("publishing on {key}")))
}

// ---------------------------------------------------------------------------
// Subscribing

/// Counts of refused messages, by reason; shared by a node's subscriptions.
#[derive(Debug, Clone, Default)]
pub struct Rejections {
    counts: Arc<Mutex<BTreeMap<String, u64>>>,
}

impl Rejections {
    /// Counts one refused message; the first of each reason is logged at
    /// WARN (later ones only counted, so that a flood cannot flood the log).
    pub fn count(&self, reason: impl Into<String>) {
        let reason = reason.into();
        let Ok(mut counts) = self.counts.lock() else {
            return;
        };
        match counts.get_mut(&reason) {
            Some(count) => *count += 1,
            None => {
                tracing::warn!(%reason, "refused a message (further ones of this reason only counted)");
                counts.insert(reason, 1);
            }
        }
    }

    /// The counts so far, by reason.
    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.counts.lock().map(|c| c.clone()).unwrap_or_default()
    }

    /// Total refused.
    pub fn total(&self) -> u64 {
        self.snapshot().values().sum()
    }
}

/// A decoded, structurally valid message and the key it came on.
#[derive(Debug, Clone)]
pub struct Received<M> {
    /// The key expression of the sample.
    pub key: String,
    /// The message.
    pub message: M,
}

/// Messages a [`Subscription`] holds for its reader at most: past it,
/// newer messages are dropped and counted (`queue full`), so that a peer
/// flooding a key the node reads slowly, or not at all, cannot grow it
/// without bound. Far above what a tick brings (one message per region).
pub const SUBSCRIPTION_CAPACITY: usize = 256;

/// A subscription delivering validated messages of type `M`; invalid ones
/// are dropped and counted in its [`Rejections`] (with a warning), and so
/// are messages that find its queue full
/// ([`SUBSCRIPTION_CAPACITY`]).
#[derive(Debug)]
pub struct Subscription<M> {
    receiver: mpsc::Receiver<Received<M>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl<M: Message + Name + Default + Validate + Send + 'static> Subscription<M> {
    /// Subscribes to `key` (may contain wildcards).
    pub async fn new(
        session: &Session,
        key: &str,
        rejections: Rejections,
    ) -> Result<Self, BusError> {
        let (sender, receiver) = mpsc::channel(SUBSCRIPTION_CAPACITY);
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                // Full before decoding: a flood costs no decoding either.
                if sender.capacity() == 0 {
                    queue_full(&rejections, key);
                    return;
                }
                let encoding = std::borrow::Cow::from(sample.encoding());
                if let Err(error) = amod_proto::identity::check::<M>(&encoding) {
                    tracing::debug!(key, %error, "dropped a sample of another message type");
                    rejections.count(format!("{}: {}", key_part(key), error.short()));
                    return;
                }
                let bytes = sample.payload().to_bytes();
                match amod_proto::decode::<M>(&bytes) {
                    Ok(message) => {
                        let received = Received {
                            key: key.to_owned(),
                            message,
                        };
                        if let Err(mpsc::error::TrySendError::Full(_)) = sender.try_send(received) {
                            queue_full(&rejections, key);
                        }
                    }
                    Err(error) => reject(&rejections, key, &error),
                }
            })
            .await
            .map_err(zenoh_error(format!("subscribing to {key}")))?;
        Ok(Self {
            receiver,
            _subscriber: subscriber,
        })
    }

    /// The next message; `None` once the session is closed.
    pub async fn recv(&mut self) -> Option<Received<M>> {
        self.receiver.recv().await
    }

    /// A message if one is waiting.
    pub fn try_recv(&mut self) -> Option<Received<M>> {
        self.receiver.try_recv().ok()
    }
}

/// Counts a message dropped because its subscription's queue is full.
fn queue_full(rejections: &Rejections, key: &str) {
    rejections.count(format!(
        "{}: queue full ({SUBSCRIPTION_CAPACITY} messages waiting)",
        key_part(key)
    ));
}

fn reject(rejections: &Rejections, key: &str, error: &ValidationError) {
    tracing::debug!(key, %error, "dropped an invalid message");
    rejections.count(format!("{}: {}", key_part(key), short_reason(error)));
}

/// The part of `key` after `amod/<fleet>/`: how every reason names the key
/// (`region/0/vehicles: …`, `plan: …`).
pub fn key_part(key: &str) -> &str {
    key.splitn(3, '/').nth(2).unwrap_or(key)
}

/// A stable, short label of a validation error for counting.
pub fn short_reason(error: &ValidationError) -> &'static str {
    match error {
        ValidationError::TooLarge { .. } => "too large",
        ValidationError::Decode { .. } => "does not decode",
        // Named apart: a fleet written before run epochs sends none.
        ValidationError::Missing { field } if field.ends_with(".epoch") => {
            "missing field epoch (the run's epoch, docs/protocol.md)"
        }
        ValidationError::Missing { .. } => "missing field",
        ValidationError::UnknownEnum { .. } => "unknown enum value",
        ValidationError::NonFinite { .. } => "non-finite number",
        ValidationError::Negative { .. } => "negative entry",
        ValidationError::NotWhole { .. } => "fractional count",
        ValidationError::WrongSize { .. } => "wrong size",
        ValidationError::OutOfRange { .. } => "out of range",
        ValidationError::RatioRowSum { .. } => "ratio row sum",
        ValidationError::OriginsDestinationsDiffer { .. } => "origins differ from destinations",
        ValidationError::Repeated { .. } => "entry named twice",
    }
}

// ---------------------------------------------------------------------------
// Process entry

/// The log filter of every binary when `RUST_LOG` is not set: warnings,
/// except Zenoh's "Scouting delay elapsed before start conditions are
/// met", which it prints whenever a `--connect` endpoint does not answer
/// within the scouting delay — a node started before its fleet or router,
/// the usual order. It is no failure (Zenoh keeps trying in the
/// background, docs/protocol.md), and a user reading it took it for one;
/// `RUST_LOG=warn` shows it again.
pub const DEFAULT_LOG_FILTER: &str = "warn,zenoh::net::runtime::orchestrator=error";

/// The body of every binary's `main`: logs to stderr (`RUST_LOG`, default
/// [`DEFAULT_LOG_FILTER`]), runs `body` on a multi-threaded runtime, and reports an error
/// itself (`error: …` with its causes, no backtrace) with the exit code
/// `exit_code` gives it (1 is the usual).
pub fn process_main<F, E>(body: F, exit_code: impl Fn(&E) -> u8) -> std::process::ExitCode
where
    F: std::future::Future<Output = Result<(), E>>,
    E: std::fmt::Display,
{
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG_FILTER)),
        )
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(body) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::from(exit_code(&error))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_an_isolated_peer() -> Result<(), BusError> {
        let config = ZenohArgs::default().to_config()?;
        let get = |key: &str| config.get_json(key).unwrap_or_default();
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("listen/endpoints"), "[]");
        let args = loopback_args(
            Some("tcp/127.0.0.1:7000".into()),
            Some("tcp/127.0.0.1:7001".into()),
        );
        let config = args.to_config()?;
        assert!(
            config
                .get_json("listen/endpoints")
                .unwrap_or_default()
                .contains("7000")
        );
        assert!(
            config
                .get_json("connect/endpoints")
                .unwrap_or_default()
                .contains("7001")
        );
        Ok(())
    }

    #[test]
    fn an_endpoint_that_cannot_be_parsed_or_resolved_is_refused_at_start() {
        for (connect, needle) in [
            ("tcp/999.1.1.1:7447", "does not resolve"),
            ("tcp/127.0.0.1", "does not resolve"),
            ("127.0.0.1:7447", "not a Zenoh endpoint"),
        ] {
            let args = loopback_args(None, Some(connect.into()));
            let error = args.to_config().err().map(|e| e.to_string());
            assert!(
                error
                    .as_deref()
                    .is_some_and(|e| e.contains(needle) && e.contains(connect)),
                "{connect}: {error:?}"
            );
        }
        let listen = loopback_args(Some("tcp/300.0.0.1:7447".into()), None);
        assert!(listen.to_config().is_err());
        for fine in ["tcp/127.0.0.1:7447", "tcp/localhost:7447", "tcp/[::1]:7447"] {
            assert!(
                loopback_args(None, Some(fine.into())).to_config().is_ok(),
                "{fine}"
            );
        }
    }

    #[tokio::test]
    async fn shutdown_reaches_every_clone() {
        let (trigger, shutdown) = Shutdown::new();
        let mut a = shutdown.clone();
        let waiter = tokio::spawn(async move { a.wait().await });
        trigger.trigger();
        assert!(waiter.await.is_ok());
        assert!(shutdown.is_triggered());
    }
}
