//! A node's refusals, told to the fleet: so that the run's report shows
//! what every node refused, remote ones too (docs/protocol.md,
//! "Rejections").
//!
//! A node publishes [`RejectionCounts`] on `rejections/<role>/<id>`: the
//! messages it refused in the run it serves, by reason, whenever they
//! changed (at most every [`REPORT_EVERY`]) and, unconditionally, at the
//! run's last tick, before its answer to it (so the fleet holds them when
//! it finishes). Counts of a node that served an earlier run are those
//! since the new run began.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use amod_proto::v1::{RejectionCount, RejectionCounts};
use amod_proto::validate::{MAX_REASON_BYTES, MAX_REJECTION_REASONS};

use crate::{BusError, Publisher, Rejections, Session};

/// Least time between two publications of changed counts.
pub const REPORT_EVERY: Duration = Duration::from_secs(1);

/// Publishes a node's refusal counts; see the module's documentation.
#[derive(Debug)]
pub struct RejectionReporter {
    publisher: Publisher,
    rejections: Rejections,
    /// The run reported on (0: none yet).
    epoch: u64,
    /// The counts when that run began (empty for the node's first run).
    baseline: BTreeMap<String, u64>,
    /// The counts last published for it.
    sent: BTreeMap<String, u64>,
    last_sent: Option<Instant>,
}

impl RejectionReporter {
    /// Reports the counts of `rejections` on `key`.
    pub async fn new(
        session: &Session,
        key: String,
        rejections: Rejections,
    ) -> Result<Self, BusError> {
        Ok(Self {
            publisher: Publisher::new(session, key).await?,
            rejections,
            epoch: 0,
            baseline: BTreeMap::new(),
            sent: BTreeMap::new(),
            last_sent: None,
        })
    }

    /// Publishes the counts of the run of `epoch` if they changed since
    /// last published and [`REPORT_EVERY`] has passed, or at once with
    /// `now` (the run's last tick). A failure to publish is logged: the
    /// counts are told again with the next change.
    pub async fn publish(&mut self, epoch: u64, now: bool) {
        let Some(message) = self.due(epoch, now, Instant::now()) else {
            return;
        };
        match self.publisher.put(&message).await {
            Ok(()) => {
                self.last_sent = Some(Instant::now());
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot tell the fleet this node's refusals");
                self.sent.clear();
            }
        }
    }

    /// The message to publish now, if any (and notes it as sent).
    fn due(&mut self, epoch: u64, now: bool, at: Instant) -> Option<RejectionCounts> {
        if epoch == 0 {
            return None;
        }
        if epoch != self.epoch {
            if self.epoch != 0 {
                self.baseline = self.rejections.snapshot();
            }
            self.epoch = epoch;
            self.sent.clear();
        }
        let counts: BTreeMap<String, u64> = self
            .rejections
            .snapshot()
            .into_iter()
            .map(|(reason, count)| {
                let before = self.baseline.get(&reason).copied().unwrap_or(0);
                (reason, count.saturating_sub(before))
            })
            .filter(|&(_, count)| count > 0)
            .collect();
        let recent = self
            .last_sent
            .is_some_and(|sent| at.saturating_duration_since(sent) < REPORT_EVERY);
        // At the run's last tick always, even with nothing refused: the
        // fleet can then tell "none" from "not heard".
        if !now && (counts.is_empty() || counts == self.sent || recent) {
            return None;
        }
        self.sent = counts;
        Some(RejectionCounts {
            epoch,
            counts: self
                .sent
                .iter()
                .take(MAX_REJECTION_REASONS)
                .map(|(reason, &count)| RejectionCount {
                    reason: truncated(reason),
                    count,
                })
                .collect(),
        })
    }
}

/// `reason`, cut to [`MAX_REASON_BYTES`] at a character boundary.
fn truncated(reason: &str) -> String {
    let mut end = reason.len().min(MAX_REASON_BYTES);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    reason[..end].to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A session of its own and a reporter on `rejections/<node>`.
    async fn reporter(node: &str) -> (Session, Rejections, RejectionReporter) {
        let config = crate::loopback_args(None, None)
            .to_config()
            .unwrap_or_else(|e| panic!("{e}"));
        let session = zenoh::open(config).await.unwrap_or_else(|e| panic!("{e}"));
        let rejections = Rejections::default();
        let key = format!("amod/test-report/rejections/{node}");
        let reporter = RejectionReporter::new(&session, key, rejections.clone())
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        (session, rejections, reporter)
    }

    fn counts(message: &RejectionCounts) -> Vec<(&str, u64)> {
        message
            .counts
            .iter()
            .map(|c| (c.reason.as_str(), c.count))
            .collect()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn changed_counts_are_told_at_most_every_second_and_per_run() {
        let (session, rejections, mut reporter) = reporter("lp/0").await;
        let t0 = Instant::now();
        assert_eq!(reporter.due(7, false, t0), None, "nothing refused");
        rejections.count("clock: decode");
        let first = reporter.due(7, false, t0).unwrap_or_default();
        assert_eq!(counts(&first), [("clock: decode", 1)]);
        reporter.last_sent = Some(t0);
        assert_eq!(reporter.due(7, false, t0), None, "unchanged");
        rejections.count("clock: decode");
        assert_eq!(
            reporter.due(7, false, t0 + Duration::from_millis(10)),
            None,
            "too soon"
        );
        let forced = reporter
            .due(7, true, t0 + Duration::from_millis(10))
            .unwrap_or_default();
        assert_eq!(counts(&forced), [("clock: decode", 2)]);
        // A new run counts from its start.
        assert_eq!(reporter.due(8, false, t0), None, "nothing since it began");
        rejections.count("plan: late");
        let next = reporter.due(8, true, t0).unwrap_or_default();
        assert_eq!(next.epoch, 8);
        assert_eq!(counts(&next), [("plan: late", 1)]);
        let _ = session.close().await;
    }

    /// The promise of docs/protocol.md: at the run's last tick the counts
    /// are told whatever they are, so that a clean run says "none" (the
    /// reporter published nothing then, on e70069a) and an unchanged
    /// count is told again.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_last_tick_tells_the_counts_even_none_or_unchanged() {
        let (session, rejections, mut reporter) = reporter("coverage/0").await;
        let t0 = Instant::now();
        let clean = reporter.due(7, true, t0);
        assert_eq!(
            clean,
            Some(RejectionCounts {
                epoch: 7,
                counts: Vec::new()
            }),
            "a clean run's last tick"
        );
        rejections.count("requests: late");
        let told = reporter.due(7, false, t0).unwrap_or_default();
        reporter.last_sent = Some(t0);
        let again = reporter.due(7, true, t0 + Duration::from_millis(1));
        assert_eq!(
            again.as_ref(),
            Some(&told),
            "unchanged, yet told at the end"
        );
        let _ = session.close().await;
    }
}
