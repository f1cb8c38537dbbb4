//! The amod fleet simulator core: vehicles on the road graph, passenger
//! requests, the paper's matching rules and the metrics. Deterministic and
//! pure: inputs in (a city, a request stream, an initial fleet, targets),
//! state and metrics out; no Zenoh, no clock, no I/O.
//!
//! Time advances in fixed steps ([`SimParams::step_s`], 1 s by default).
//! Within a step every vehicle moves continuously along its fastest path, so
//! pickups and drop-offs happen at their exact instants; matching runs at the
//! end of every step.
//!
//! **Matching** (paper section V): a request waits in the pool for at most
//! `T_m`; at every step it is matched to the available vehicle (idle or
//! relocating) that reaches its origin fastest, if that vehicle gets there
//! within `T_w` of the issue time; requests are served in issue order; a
//! relocating vehicle that is matched drops its relocation; a matched request
//! is never cancelled. A request still unmatched when its next chance would
//! come after `T_m` is cancelled.

pub mod metrics;
pub mod sim;
pub mod vehicle;

pub use metrics::{Metrics, StateSample, Summary};
pub use sim::{RequestEvent, RequestEventKind, SimParams, Simulator, TargetError};
pub use vehicle::{Status, TargetReason, Vehicle};
