//! Decoding with structural validation.
//!
//! prost happily decodes empty bytes into an all-default message and NaN into a
//! `double`, so every message is checked after decoding. The rules (also written
//! at the top of `amod/v1/common.proto`):
//!
//! - the payload is at most [`MAX_PAYLOAD_BYTES`], checked before decoding;
//! - sequence numbers, steps, epochs and ids count from 1: 0 means "not set";
//! - enums must name a known value other than `UNSPECIFIED`;
//! - floating-point fields are finite, counts and ratios are non-negative;
//! - matrices have exactly `R × R` (or `N × R`) entries, with `1 ≤ R ≤` [`MAX_REGIONS`];
//! - transfer counts are whole numbers and every ratio row sums to 1
//!   (within [`RATIO_TOLERANCE`]);
//! - a forecast keeps `Σ_I w^O = Σ_I w^D` at every step (within [`RATIO_TOLERANCE`]
//!   relative), since both count the same requests.

use prost::Message;

use crate::v1::{
    DemandForecast, RegionReport, RegionVehicles, RejectionCounts, RequestEventKind, RequestEvents,
    SolverStatus, TargetBatch, TargetReason, Tick, TransferPlan, VehicleStatus,
};

/// Largest payload accepted, in bytes (checked before decoding).
pub const MAX_PAYLOAD_BYTES: usize = 1 << 20;
/// Largest number of regions a message may describe.
pub const MAX_REGIONS: u32 = 64;
/// Largest forecast horizon, in upper steps.
pub const MAX_HORIZON: u32 = 1024;
/// Most reasons a `RejectionCounts` may list.
pub const MAX_REJECTION_REASONS: usize = 64;
/// Longest reason a `RejectionCounts` may name, in bytes.
pub const MAX_REASON_BYTES: usize = 256;
/// Tolerance on ratio row sums and on the forecast's origin/destination identity.
pub const RATIO_TOLERANCE: f64 = 1e-6;

/// Why a payload was refused. Every variant names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// The payload is larger than the limit.
    #[error("{message}: payload of {size} bytes exceeds the limit of {limit} bytes")]
    TooLarge {
        /// Message type expected.
        message: &'static str,
        /// Payload size.
        size: usize,
        /// The limit.
        limit: usize,
    },
    /// The bytes are not a valid encoding of the message.
    #[error("{message}: payload does not decode: {cause}")]
    Decode {
        /// Message type expected.
        message: &'static str,
        /// prost's error.
        cause: prost::DecodeError,
    },
    /// A required field is left at its default value.
    #[error("required field `{field}` is not set")]
    Missing {
        /// Path of the field, e.g. `Tick.seq`.
        field: String,
    },
    /// An enum field holds a value this version does not know.
    #[error("field `{field}` holds unknown enum value {value}")]
    UnknownEnum {
        /// Path of the field.
        field: String,
        /// The raw value.
        value: i32,
    },
    /// A floating-point field is NaN or infinite.
    #[error("field `{field}` is not finite ({value})")]
    NonFinite {
        /// Path of the field, with the index for repeated fields.
        field: String,
        /// The value.
        value: f64,
    },
    /// A count or ratio is negative.
    #[error("field `{field}` is negative ({value})")]
    Negative {
        /// Path of the field, with the index.
        field: String,
        /// The value.
        value: f64,
    },
    /// A count that must be a whole number is not.
    #[error("field `{field}` is not a whole number ({value})")]
    NotWhole {
        /// Path of the field, with the index.
        field: String,
        /// The value.
        value: f64,
    },
    /// A matrix or vector has the wrong number of entries.
    #[error("field `{field}` has {actual} entries, expected {expected}")]
    WrongSize {
        /// Path of the field.
        field: String,
        /// Entries expected from the message's dimensions.
        expected: usize,
        /// Entries found.
        actual: usize,
    },
    /// A dimension is outside its allowed range.
    #[error("field `{field}` = {value} is outside 1..={max}")]
    OutOfRange {
        /// Path of the field.
        field: String,
        /// The value.
        value: u64,
        /// Largest allowed value.
        max: u64,
    },
    /// A row of ratios does not sum to 1.
    #[error("row {row} of `{field}` sums to {sum}, not 1")]
    RatioRowSum {
        /// Path of the field.
        field: String,
        /// Row index.
        row: usize,
        /// The row's sum.
        sum: f64,
    },
    /// A list names the same entry twice.
    #[error("`{field}` names {entry:?} twice")]
    Repeated {
        /// Path of the list.
        field: String,
        /// The entry named twice.
        entry: String,
    },
    /// Two fields that must agree do not.
    #[error("`{field}` at step {index}: origins sum to {origins}, destinations to {destinations}")]
    OriginsDestinationsDiffer {
        /// Path of the field pair.
        field: String,
        /// Horizon index of the step.
        index: usize,
        /// Σ_I w^O.
        origins: f64,
        /// Σ_I w^D.
        destinations: f64,
    },
}

/// A message whose structure can be checked after decoding.
pub trait Validate {
    /// Name of the message type, used in errors.
    const NAME: &'static str;
    /// Checks the structure; the first violation found is returned.
    fn validate(&self) -> Result<(), ValidationError>;
}

/// Decodes `bytes` as `M` and validates it; the size is checked first.
pub fn decode<M: Message + Default + Validate>(bytes: &[u8]) -> Result<M, ValidationError> {
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(ValidationError::TooLarge {
            message: M::NAME,
            size: bytes.len(),
            limit: MAX_PAYLOAD_BYTES,
        });
    }
    let message = M::decode(bytes).map_err(|cause| ValidationError::Decode {
        message: M::NAME,
        cause,
    })?;
    message.validate()?;
    Ok(message)
}

fn required(value: u64, field: impl FnOnce() -> String) -> Result<(), ValidationError> {
    if value == 0 {
        return Err(ValidationError::Missing { field: field() });
    }
    Ok(())
}

/// Checks that a raw enum value is known (`known`) and not its zero value.
fn required_enum(
    value: i32,
    known: bool,
    field: impl Fn() -> String,
) -> Result<(), ValidationError> {
    if !known {
        return Err(ValidationError::UnknownEnum {
            field: field(),
            value,
        });
    }
    if value == 0 {
        return Err(ValidationError::Missing { field: field() });
    }
    Ok(())
}

fn dimension(value: u32, max: u32, field: &str) -> Result<usize, ValidationError> {
    if value == 0 || value > max {
        return Err(ValidationError::OutOfRange {
            field: field.to_owned(),
            value: value.into(),
            max: max.into(),
        });
    }
    Ok(value as usize)
}

/// Checks size, finiteness and non-negativity of a repeated `double`.
fn counts(values: &[f64], expected: usize, field: &str) -> Result<(), ValidationError> {
    if values.len() != expected {
        return Err(ValidationError::WrongSize {
            field: field.to_owned(),
            expected,
            actual: values.len(),
        });
    }
    for (index, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(ValidationError::NonFinite {
                field: format!("{field}[{index}]"),
                value,
            });
        }
        if value < 0.0 {
            return Err(ValidationError::Negative {
                field: format!("{field}[{index}]"),
                value,
            });
        }
    }
    Ok(())
}

fn finite(value: f64, field: impl FnOnce() -> String) -> Result<(), ValidationError> {
    if !value.is_finite() {
        return Err(ValidationError::NonFinite {
            field: field(),
            value,
        });
    }
    Ok(())
}

impl Validate for Tick {
    const NAME: &'static str = "Tick";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.seq, || "Tick.seq".into())?;
        required(self.epoch, || "Tick.epoch".into())?;
        if self.upper_due {
            required(self.upper_step, || "Tick.upper_step".into())?;
        }
        Ok(())
    }
}

impl Validate for RegionVehicles {
    const NAME: &'static str = "RegionVehicles";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.tick_seq, || "RegionVehicles.tick_seq".into())?;
        required(self.epoch, || "RegionVehicles.epoch".into())?;
        required(self.fleet_size.into(), || {
            "RegionVehicles.fleet_size".into()
        })?;
        for (i, vehicle) in self.vehicles.iter().enumerate() {
            let field = |name: &str| format!("RegionVehicles.vehicles[{i}].{name}");
            required(vehicle.id.into(), || field("id"))?;
            required(vehicle.node, || field("node"))?;
            required(vehicle.next_node, || field("next_node"))?;
            required_enum(
                vehicle.status,
                VehicleStatus::try_from(vehicle.status).is_ok(),
                || field("status"),
            )?;
            finite(vehicle.eta_s, || field("eta_s"))?;
            if vehicle.eta_s < 0.0 {
                return Err(ValidationError::Negative {
                    field: field("eta_s"),
                    value: vehicle.eta_s,
                });
            }
        }
        Ok(())
    }
}

impl Validate for RequestEvents {
    const NAME: &'static str = "RequestEvents";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.tick_seq, || "RequestEvents.tick_seq".into())?;
        required(self.epoch, || "RequestEvents.epoch".into())?;
        for (i, event) in self.events.iter().enumerate() {
            let field = |name: &str| format!("RequestEvents.events[{i}].{name}");
            required(event.request_id, || field("request_id"))?;
            let kind = RequestEventKind::try_from(event.kind);
            required_enum(event.kind, kind.is_ok(), || field("kind"))?;
            required(event.origin, || field("origin"))?;
            required(event.destination, || field("destination"))?;
            if matches!(
                kind,
                Ok(RequestEventKind::Matched | RequestEventKind::PickedUp)
            ) {
                required(event.vehicle_id.into(), || field("vehicle_id"))?;
            }
        }
        Ok(())
    }
}

impl Validate for RegionReport {
    const NAME: &'static str = "RegionReport";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.step, || "RegionReport.step".into())?;
        required(self.epoch, || "RegionReport.epoch".into())?;
        // A region index is checked against the city by the receiver; here only
        // that it could be one.
        if self.region >= MAX_REGIONS {
            return Err(ValidationError::OutOfRange {
                field: "RegionReport.region".into(),
                value: self.region.into(),
                max: (MAX_REGIONS - 1).into(),
            });
        }
        Ok(())
    }
}

impl Validate for DemandForecast {
    const NAME: &'static str = "DemandForecast";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.step, || "DemandForecast.step".into())?;
        required(self.epoch, || "DemandForecast.epoch".into())?;
        let regions = dimension(self.regions, MAX_REGIONS, "DemandForecast.regions")?;
        let horizon = dimension(self.horizon, MAX_HORIZON, "DemandForecast.horizon")?;
        counts(
            &self.requests_from,
            horizon * regions,
            "DemandForecast.requests_from",
        )?;
        counts(
            &self.requests_to,
            horizon * regions,
            "DemandForecast.requests_to",
        )?;
        let rows = self
            .requests_from
            .chunks(regions)
            .zip(self.requests_to.chunks(regions));
        for (index, (from, to)) in rows.enumerate() {
            let origins: f64 = from.iter().sum();
            let destinations: f64 = to.iter().sum();
            if (origins - destinations).abs() > RATIO_TOLERANCE * origins.max(destinations).max(1.0)
            {
                return Err(ValidationError::OriginsDestinationsDiffer {
                    field: "DemandForecast.requests_from/requests_to".into(),
                    index,
                    origins,
                    destinations,
                });
            }
        }
        Ok(())
    }
}

impl Validate for TransferPlan {
    const NAME: &'static str = "TransferPlan";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.step, || "TransferPlan.step".into())?;
        required(self.epoch, || "TransferPlan.epoch".into())?;
        let regions = dimension(self.regions, MAX_REGIONS, "TransferPlan.regions")?;
        required_enum(
            self.status,
            SolverStatus::try_from(self.status).is_ok(),
            || "TransferPlan.status".into(),
        )?;
        finite(self.objective, || "TransferPlan.objective".into())?;
        let cells = regions * regions;
        counts(&self.transfers, cells, "TransferPlan.transfers")?;
        counts(&self.optimum, cells, "TransferPlan.optimum")?;
        counts(&self.ratios, cells, "TransferPlan.ratios")?;
        for (index, &value) in self.transfers.iter().enumerate() {
            if value.fract() != 0.0 {
                return Err(ValidationError::NotWhole {
                    field: format!("TransferPlan.transfers[{index}]"),
                    value,
                });
            }
        }
        for (row, ratios) in self.ratios.chunks(regions).enumerate() {
            let sum: f64 = ratios.iter().sum();
            if (sum - 1.0).abs() > RATIO_TOLERANCE {
                return Err(ValidationError::RatioRowSum {
                    field: "TransferPlan.ratios".into(),
                    row,
                    sum,
                });
            }
        }
        Ok(())
    }
}

impl Validate for TargetBatch {
    const NAME: &'static str = "TargetBatch";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.tick_seq, || "TargetBatch.tick_seq".into())?;
        required(self.epoch, || "TargetBatch.epoch".into())?;
        for (i, target) in self.targets.iter().enumerate() {
            let field = |name: &str| format!("TargetBatch.targets[{i}].{name}");
            required(target.vehicle_id.into(), || field("vehicle_id"))?;
            required(target.node, || field("node"))?;
            required_enum(
                target.reason,
                TargetReason::try_from(target.reason).is_ok(),
                || field("reason"),
            )?;
        }
        Ok(())
    }
}

impl Validate for RejectionCounts {
    const NAME: &'static str = "RejectionCounts";
    fn validate(&self) -> Result<(), ValidationError> {
        required(self.epoch, || "RejectionCounts.epoch".into())?;
        let field = "RejectionCounts.counts";
        if self.counts.len() > MAX_REJECTION_REASONS {
            return Err(ValidationError::OutOfRange {
                field: field.into(),
                value: self.counts.len() as u64,
                max: MAX_REJECTION_REASONS as u64,
            });
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, count) in self.counts.iter().enumerate() {
            let reason = &count.reason;
            if reason.is_empty() {
                return Err(ValidationError::Missing {
                    field: format!("{field}[{i}].reason"),
                });
            }
            if reason.len() > MAX_REASON_BYTES {
                return Err(ValidationError::OutOfRange {
                    field: format!("{field}[{i}].reason (bytes)"),
                    value: reason.len() as u64,
                    max: MAX_REASON_BYTES as u64,
                });
            }
            required(count.count, || format!("{field}[{i}].count"))?;
            if !seen.insert(reason.as_str()) {
                return Err(ValidationError::Repeated {
                    field: field.into(),
                    entry: reason.clone(),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::v1::{Target, VehicleState};

    /// Any run's epoch (the structure only asks for one).
    const EPOCH: u64 = 1_800_000_000_000_000;

    fn plan(regions: u32) -> TransferPlan {
        let r = regions as usize;
        let identity: Vec<f64> = (0..r * r)
            .map(|i| if i / r == i % r { 1.0 } else { 0.0 })
            .collect();
        TransferPlan {
            epoch: EPOCH,
            step: 1,
            regions,
            transfers: vec![0.0; r * r],
            ratios: identity,
            status: SolverStatus::Solved as i32,
            objective: -12.5,
            optimum: vec![0.5; r * r],
            solve_time_us: 10,
        }
    }

    fn forecast() -> DemandForecast {
        DemandForecast {
            epoch: EPOCH,
            step: 3,
            regions: 2,
            horizon: 2,
            requests_from: vec![1.0, 2.0, 3.0, 0.0],
            requests_to: vec![2.0, 1.0, 1.5, 1.5],
        }
    }

    fn round_trip<M: Message + Default + Validate>(message: &M) -> Result<M, ValidationError> {
        decode::<M>(&message.encode_to_vec())
    }

    #[test]
    fn valid_messages_pass() {
        assert!(round_trip(&plan(5)).is_ok());
        assert!(round_trip(&forecast()).is_ok());
        let tick = Tick {
            seq: 1,
            sim_time_ms: 30_000,
            lower_due: true,
            epoch: EPOCH,
            ..Default::default()
        };
        assert_eq!(round_trip(&tick), Ok(tick));
    }

    #[test]
    fn oversized_payload_is_refused_before_decoding() {
        // Not even a valid encoding: the size check must come first.
        let bytes = vec![0xff; MAX_PAYLOAD_BYTES + 1];
        assert!(matches!(
            decode::<Tick>(&bytes),
            Err(ValidationError::TooLarge { message: "Tick", size, .. }) if size == MAX_PAYLOAD_BYTES + 1
        ));
    }

    #[test]
    fn undecodable_bytes_are_refused() {
        // Field 1, wire type 2 (length-delimited) claiming 100 bytes that are not there.
        let bytes = [0x0a, 100, 1, 2];
        assert!(matches!(
            decode::<TransferPlan>(&bytes),
            Err(ValidationError::Decode {
                message: "TransferPlan",
                ..
            })
        ));
    }

    #[test]
    fn empty_payload_is_a_missing_required_field() {
        // prost decodes empty bytes into a default message: it must not pass.
        assert_eq!(
            decode::<Tick>(&[]),
            Err(ValidationError::Missing {
                field: "Tick.seq".into()
            })
        );
        let batch = TargetBatch {
            epoch: EPOCH,
            tick_seq: 4,
            region: 0,
            targets: vec![Target {
                vehicle_id: 7,
                node: 42,
                reason: TargetReason::Unspecified as i32,
            }],
        };
        assert_eq!(
            round_trip(&batch),
            Err(ValidationError::Missing {
                field: "TargetBatch.targets[0].reason".into()
            })
        );
    }

    #[test]
    fn unknown_enum_value_is_refused() {
        let snapshot = RegionVehicles {
            epoch: EPOCH,
            tick_seq: 1,
            region: 2,
            fleet_size: 10,
            vehicles: vec![VehicleState {
                id: 1,
                node: 5,
                next_node: 6,
                eta_s: 3.0,
                status: 99,
                newly_empty: false,
                target_node: 0,
            }],
        };
        assert_eq!(
            round_trip(&snapshot),
            Err(ValidationError::UnknownEnum {
                field: "RegionVehicles.vehicles[0].status".into(),
                value: 99
            })
        );
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        let mut bad = plan(2);
        bad.optimum[3] = f64::NAN;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::NonFinite { field, .. }) if field == "TransferPlan.optimum[3]"
        ));
        let mut bad = plan(2);
        bad.objective = f64::INFINITY;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::NonFinite { field, .. }) if field == "TransferPlan.objective"
        ));
        let mut snapshot = RegionVehicles {
            epoch: EPOCH,
            tick_seq: 1,
            region: 0,
            fleet_size: 10,
            vehicles: vec![VehicleState {
                id: 1,
                node: 5,
                next_node: 6,
                eta_s: f64::NEG_INFINITY,
                status: VehicleStatus::Idle as i32,
                newly_empty: false,
                target_node: 0,
            }],
        };
        assert!(matches!(
            round_trip(&snapshot),
            Err(ValidationError::NonFinite { field, .. }) if field == "RegionVehicles.vehicles[0].eta_s"
        ));
        snapshot.vehicles[0].eta_s = 1.0;
        assert!(round_trip(&snapshot).is_ok());
    }

    #[test]
    fn matrices_of_the_wrong_size_are_refused() {
        let mut bad = plan(3);
        bad.ratios.pop();
        assert_eq!(
            round_trip(&bad),
            Err(ValidationError::WrongSize {
                field: "TransferPlan.ratios".into(),
                expected: 9,
                actual: 8
            })
        );
        let mut bad = forecast();
        bad.requests_to.push(0.0);
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::WrongSize { field, expected: 4, actual: 5 }) if field == "DemandForecast.requests_to"
        ));
        let mut bad = plan(2);
        bad.regions = 0;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::OutOfRange { field, value: 0, .. }) if field == "TransferPlan.regions"
        ));
    }

    #[test]
    fn negative_entries_are_refused() {
        let mut bad = plan(2);
        bad.transfers[1] = -1.0;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::Negative { field, .. }) if field == "TransferPlan.transfers[1]"
        ));
        let mut bad = forecast();
        bad.requests_from[2] = -0.5;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::Negative { field, .. }) if field == "DemandForecast.requests_from[2]"
        ));
    }

    #[test]
    fn fractional_transfers_are_refused() {
        let mut bad = plan(2);
        bad.transfers[1] = 2.5;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::NotWhole { field, .. }) if field == "TransferPlan.transfers[1]"
        ));
    }

    #[test]
    fn ratio_rows_must_sum_to_one() {
        let mut bad = plan(2);
        bad.ratios = vec![0.5, 0.5, 0.3, 0.6];
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::RatioRowSum { row: 1, .. })
        ));
        // Within the tolerance is fine.
        let mut ok = plan(2);
        ok.ratios = vec![0.5, 0.5 + 1e-9, 0.25, 0.75];
        assert!(round_trip(&ok).is_ok());
    }

    #[test]
    fn forecast_must_keep_origins_equal_to_destinations() {
        let mut bad = forecast();
        bad.requests_to[3] = 2.0;
        assert!(matches!(
            round_trip(&bad),
            Err(ValidationError::OriginsDestinationsDiffer { index: 1, .. })
        ));
    }

    #[test]
    fn rejection_counts_are_bounded_and_name_each_reason_once() {
        use crate::v1::RejectionCount;
        let count = |reason: &str, count| RejectionCount {
            reason: reason.into(),
            count,
        };
        let mut counts = RejectionCounts {
            epoch: EPOCH,
            counts: vec![count("clock: decode", 3), count("plan: late", 1)],
        };
        assert!(round_trip(&counts).is_ok());
        counts.counts.push(count("clock: decode", 1));
        assert!(matches!(
            round_trip(&counts),
            Err(ValidationError::Repeated { .. })
        ));
        counts.counts = vec![count("x", 0)];
        assert!(matches!(
            round_trip(&counts),
            Err(ValidationError::Missing { .. })
        ));
        counts.counts = (0..=MAX_REJECTION_REASONS)
            .map(|i| count(&i.to_string(), 1))
            .collect();
        assert!(matches!(
            round_trip(&counts),
            Err(ValidationError::OutOfRange { .. })
        ));
        counts.counts = vec![count(&"r".repeat(MAX_REASON_BYTES + 1), 1)];
        assert!(matches!(
            round_trip(&counts),
            Err(ValidationError::OutOfRange { .. })
        ));
    }
}
