//! Passenger demand: real OD tables snapped to the network, time-of-day
//! profiles, calibration to regional origin/destination shares by iterative
//! proportional fitting, a generator that works on any network, Poisson issue
//! times, and the demand density φ used by coverage control.
//!
//! The code is split by job into private modules: CSV reading, OD tables,
//! the time-of-day profile and issue times, IPF, the model and its two kinds,
//! requests, and the density. Every public item is re-exported here, as
//! `amod_city::demand::X`.

mod cells;
mod csv_input;
mod density;
mod ipf;
mod model;
mod od;
mod profile;
mod requests;

use std::path::PathBuf;

pub use cells::{Cell, CellPair, SpreadOd, spread_od};
pub use density::smoothed_density;
pub use ipf::{IpfResult, ipf};
pub use model::{CALIBRATION_MAX_ITERATIONS, CALIBRATION_TOLERANCE, DemandModel};
pub use od::{OdPair, OdRow, SnappedOd, read_od_csv, snap_od};
pub use profile::{HourlyProfile, IssueTimes, read_trips_profile};
pub use requests::{Request, generate_requests};

/// Why demand could not be read or built.
#[derive(Debug, thiserror::Error)]
pub enum DemandError {
    /// The file cannot be opened or read.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The CSV structure is broken.
    #[error("{}: {cause}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: csv::Error,
    },
    /// A required column is missing from the header.
    #[error("{}: the header has no `{column}` column", path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A field holds an invalid value.
    #[error("{}, line {line}, column `{column}`: {value:?} {problem}", path.display())]
    BadField {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// The column.
        column: &'static str,
        /// The text found.
        value: String,
        /// What is wrong.
        problem: &'static str,
    },
    /// The table is empty or nothing of it lies on the network.
    #[error("{}: no usable row ({reason})", path.display())]
    NothingUsable {
        /// The file.
        path: PathBuf,
        /// Why no row could be used.
        reason: String,
    },
    /// The target shares cannot be reached from the data.
    #[error("calibration to the target shares is impossible: {0}")]
    Calibration(String),
}
