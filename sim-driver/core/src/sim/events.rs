//! What happens to a request, as the simulator reports it.

/// What happened to a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestEventKind {
    /// Entered the matching pool.
    Issued,
    /// Matched to a vehicle.
    Matched,
    /// Picked up by its vehicle.
    PickedUp,
    /// Left the pool unmatched.
    Cancelled,
}

/// An event of a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestEvent {
    /// Index of the request in the stream.
    pub request: usize,
    /// What happened.
    pub kind: RequestEventKind,
    /// The vehicle (matched, picked up).
    pub vehicle: Option<usize>,
    /// When, seconds.
    pub time_s: f64,
}
