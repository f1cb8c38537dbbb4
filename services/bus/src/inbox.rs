//! The one node loop's intake: every message a node reacts to, admitted
//! once, here, for every node of the project.
//!
//! A node declares a closed `Input` enum (after dora-rs's per-node event
//! enum) and tells its [`Inbox`] which key feeds which variant
//! ([`Inbox::subscribe`]); besides, its clock's ticks
//! ([`Inbox::new`]) and inputs of its own that no peer sends (a timer,
//! liveliness: [`Inbox::local`], [`Inbox::set_alarm`]). [`Inbox::next`]
//! then hands the node its next input, already
//!
//! 1. decoded and validated (by the [`Subscription`] beneath: a message
//!    that fails is dropped and counted there),
//! 2. checked against the node's own clock, for messages numbered by the
//!    fleet's ticks ([`Stamped::tick_seq`], [`Clock::refuses`]),
//! 3. admitted to the run served by its epoch ([`Runs`]; docs/protocol.md,
//!    "Runs and epochs"), with word of a new run ([`Admitted::new_run`]),
//!
//! and counts every refusal under `<key part>: <why>` in the node's
//! [`Rejections`]. After the node took an input in hand, and before it
//! publishes its answer, [`Inbox::settle`] tells the fleet the node's
//! refusals ([`RejectionReporter`]), unconditionally at the run's last
//! tick, so that the fleet holds them when it finishes.
//!
//! The node's logic stays a state machine without I/O: its loop is
//! `while let Some(input) = inbox.next(&mut shutdown).await { … }`.

use std::sync::Arc;

use amod_proto::v1::{
    DemandForecast, RegionReport, RegionVehicles, RejectionCounts, RequestEvents, TargetBatch,
    Tick, TransferPlan,
};
use amod_proto::{Name, Validate};
use futures_util::stream::{BoxStream, SelectAll, StreamExt};
use prost::Message;

use crate::run_gate::Admit;
use crate::{
    BusError, Clock, OFF_CLOCK, Received, RejectionReporter, Rejections, Runs, Session, Shutdown,
    Subscription, key_part,
};

/// What admission reads of a message: the run it belongs to and, for
/// messages numbered by the fleet's ticks, the tick.
pub trait Stamped {
    /// The run's epoch (`Tick.epoch`) the message belongs to.
    fn epoch(&self) -> u64;
    /// The fleet's tick the message belongs to, if it is numbered by one.
    fn tick_seq(&self) -> Option<u64> {
        None
    }
}

macro_rules! stamped {
    ($($message:ty $(, tick $tick:ident)?;)*) => {$(
        impl Stamped for $message {
            fn epoch(&self) -> u64 {
                self.epoch
            }
            $(fn tick_seq(&self) -> Option<u64> {
                Some(self.$tick)
            })?
        }
    )*};
}

stamped! {
    Tick;
    RegionVehicles, tick tick_seq;
    RequestEvents, tick tick_seq;
    RegionReport;
    DemandForecast;
    TransferPlan;
    TargetBatch, tick tick_seq;
    RejectionCounts;
}

/// A run the input is the first message of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NewRun {
    /// Its epoch.
    pub epoch: u64,
    /// Whether the node served another run before: it must then start
    /// afresh before it takes the input in hand (a node that served none
    /// is fresh already, and may hold ticks of its own clock).
    pub after_another: bool,
}

/// An input the node is to take in hand.
#[derive(Debug, Clone, PartialEq)]
pub struct Admitted<I> {
    /// The input.
    pub input: I,
    /// Set when it is the first message of a new run.
    pub new_run: Option<NewRun>,
}

/// What admission says of one message, given the run gate's word.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Take it (the first of a new run when set).
    Take(Option<NewRun>),
    /// Refuse it, counted under this reason.
    Refuse(String),
}

/// The rule of admission, pure: a message of `part` for tick `tick_seq`
/// (if numbered by ticks) and run `epoch`; `off_clock` says whether the
/// node's own clock refuses that tick, `gate` asks the run gate (called
/// only when the clock did not refuse), `served` is the epoch served
/// before (0: none).
pub fn verdict(
    part: &str,
    epoch: u64,
    off_clock: bool,
    served: u64,
    gate: impl FnOnce(u64) -> Admit,
) -> Verdict {
    if off_clock {
        return Verdict::Refuse(format!("{part}: {OFF_CLOCK}"));
    }
    match gate(epoch) {
        Admit::Current => Verdict::Take(None),
        Admit::NewRun => {
            tracing::info!(epoch, "serving a new run");
            Verdict::Take(Some(NewRun {
                epoch,
                after_another: served != 0,
            }))
        }
        Admit::Refused(refusal) => Verdict::Refuse(format!("{part}: {}", refusal.reason())),
    }
}

/// A message come on a feed, before admission.
struct Arrival<I> {
    part: Arc<str>,
    epoch: u64,
    tick_seq: Option<u64>,
    input: I,
}

type Alarm<I> = (tokio::time::Instant, I);

/// A node's intake: see the module's documentation.
pub struct Inbox<I> {
    runs: Runs,
    clock: Clock,
    tick_input: fn(Tick) -> I,
    feeds: SelectAll<BoxStream<'static, Arrival<I>>>,
    local: SelectAll<BoxStream<'static, I>>,
    alarm: Option<Alarm<I>>,
    rejections: Rejections,
    reporter: Option<RejectionReporter>,
    /// Whether the input handed out last was the run's last tick.
    last_tick: bool,
}

impl<I: Send + 'static> Inbox<I> {
    /// An intake fed with `clock`'s ticks (as `tick_input` makes them
    /// inputs), serving the runs `runs` watches, counting refusals in
    /// `rejections`.
    pub fn new(
        runs: Runs,
        clock: Clock,
        tick_input: fn(Tick) -> I,
        rejections: Rejections,
    ) -> Self {
        Self {
            runs,
            clock,
            tick_input,
            feeds: SelectAll::new(),
            local: SelectAll::new(),
            alarm: None,
            rejections,
            reporter: None,
            last_tick: false,
        }
    }

    /// Tells the fleet the node's refusals through `reporter` (see
    /// [`Inbox::settle`]).
    pub fn report_with(mut self, reporter: RejectionReporter) -> Self {
        self.reporter = Some(reporter);
        self
    }

    /// Feeds messages of type `M` on `key` (may hold wildcards) to the node
    /// as `input` makes them. Each feed keeps its own bounded queue
    /// ([`crate::SUBSCRIPTION_CAPACITY`]), so that a flood on one key
    /// cannot crowd out another.
    pub async fn subscribe<M>(
        &mut self,
        session: &Session,
        key: &str,
        input: impl Fn(Received<M>) -> I + Send + 'static,
    ) -> Result<(), BusError>
    where
        M: Message + Name + Default + Validate + Stamped + Send + 'static,
    {
        let subscription: Subscription<M> =
            Subscription::new(session, key, self.rejections.clone()).await?;
        let part: Arc<str> = key_part(key).into();
        let stream = futures_util::stream::unfold(subscription, |mut subscription| async move {
            let received = subscription.recv().await?;
            Some((received, subscription))
        })
        .map(move |received| Arrival {
            part: part.clone(),
            epoch: received.message.epoch(),
            tick_seq: received.message.tick_seq(),
            input: input(received),
        });
        self.feeds.push(stream.boxed());
        Ok(())
    }

    /// Feeds the node's own inputs (no peer sends them: nothing to admit).
    pub fn local(&mut self, inputs: impl futures_util::Stream<Item = I> + Send + 'static) {
        self.local.push(inputs.boxed());
    }

    /// Hands the node `input` at `at` (replacing an alarm set before), or
    /// none with `None`.
    pub fn set_alarm(&mut self, alarm: Option<(tokio::time::Instant, I)>) {
        self.alarm = alarm;
    }

    /// When the alarm set is due, if one is.
    pub fn alarm_at(&self) -> Option<tokio::time::Instant> {
        self.alarm.as_ref().map(|(at, _)| *at)
    }

    /// The next admitted input; `None` at `shutdown` or once the clock's
    /// session is closed.
    pub async fn next(&mut self, shutdown: &mut Shutdown) -> Option<Admitted<I>> {
        self.last_tick = false;
        loop {
            let alarm_at = self.alarm_at();
            let arrival = tokio::select! {
                _ = self.runs.next() => continue,
                tick = self.clock.recv() => {
                    let tick = tick?.message;
                    let own = self.clock.is_own();
                    let (epoch, last) = (tick.epoch, tick.last);
                    let input = (self.tick_input)(tick);
                    if own {
                        // The node's own ticks carry no run (docs/protocol.md).
                        self.note_tick(last);
                        return Some(Admitted { input, new_run: None });
                    }
                    Arrival { part: "clock".into(), epoch, tick_seq: None, input: (input, last) }
                }
                Some(arrival) = self.feeds.next(), if !self.feeds.is_empty() => {
                    let Arrival { part, epoch, tick_seq, input } = arrival;
                    Arrival { part, epoch, tick_seq, input: (input, false) }
                }
                Some(input) = self.local.next(), if !self.local.is_empty() => {
                    return Some(Admitted { input, new_run: None });
                }
                _ = sleep_until_some(alarm_at) => {
                    let (_, input) = self.alarm.take()?;
                    return Some(Admitted { input, new_run: None });
                }
                _ = shutdown.wait() => return None,
            };
            if let Some(admitted) = self.admit(arrival) {
                return Some(admitted);
            }
        }
    }

    /// Admission of one arrival (its input paired with whether it is the
    /// run's last tick); `None` when refused (and counted).
    fn admit(&mut self, arrival: Arrival<(I, bool)>) -> Option<Admitted<I>> {
        let Arrival {
            part,
            epoch,
            tick_seq,
            input: (input, last),
        } = arrival;
        let off_clock = tick_seq.is_some_and(|seq| self.clock.refuses(seq));
        let served = self.runs.epoch();
        match verdict(&part, epoch, off_clock, served, |epoch| {
            self.runs.admit(epoch)
        }) {
            Verdict::Take(new_run) => {
                self.note_tick(last);
                Some(Admitted { input, new_run })
            }
            Verdict::Refuse(reason) => {
                self.rejections.count(reason);
                None
            }
        }
    }

    /// A tick is handed out: the run's last ends the run served.
    fn note_tick(&mut self, last: bool) {
        if last {
            self.runs.end();
            self.last_tick = true;
        }
    }

    /// Tells the fleet the node's refusals, if they changed (at most every
    /// [`crate::REPORT_EVERY`]) or the input last handed out was the run's
    /// last tick; call it after taking an input in hand and before
    /// publishing the answer to it.
    pub async fn settle(&mut self) {
        let epoch = self.runs.epoch();
        if let Some(reporter) = &mut self.reporter {
            reporter.publish(epoch, self.last_tick).await;
        }
    }

    /// Whether the input handed out last was the run's last tick.
    pub fn was_last_tick(&self) -> bool {
        self.last_tick
    }

    /// The epoch of the run served, for the node's answers (0 before any).
    pub fn epoch(&self) -> u64 {
        self.runs.epoch()
    }

    /// The node's refusal counts.
    pub fn rejections(&self) -> &Rejections {
        &self.rejections
    }
}

/// Sleeps until `at`, or for ever without one.
async fn sleep_until_some(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_gate::RunRefusal;

    #[test]
    fn a_message_off_the_own_clock_is_refused_before_the_run_gate_is_asked() {
        let verdict = verdict("requests", 7, true, 0, |_| panic!("gate asked"));
        assert_eq!(verdict, Verdict::Refuse(format!("requests: {OFF_CLOCK}")));
    }

    #[test]
    fn the_run_gate_decides_and_a_new_run_says_whether_another_was_served() {
        assert_eq!(
            verdict("plan", 7, false, 7, |_| Admit::Current),
            Verdict::Take(None)
        );
        assert_eq!(
            verdict("plan", 7, false, 0, |_| Admit::NewRun),
            Verdict::Take(Some(NewRun {
                epoch: 7,
                after_another: false
            }))
        );
        assert_eq!(
            verdict("plan", 8, false, 7, |_| Admit::NewRun),
            Verdict::Take(Some(NewRun {
                epoch: 8,
                after_another: true
            }))
        );
    }

    #[test]
    fn a_refusal_is_named_by_its_key_part_then_why() {
        assert_eq!(
            verdict("region/*/vehicles", 9, false, 7, |_| Admit::Refused(
                RunRefusal::OtherRun
            )),
            Verdict::Refuse(format!(
                "region/*/vehicles: {}",
                RunRefusal::OtherRun.reason()
            ))
        );
    }
}
