//! The collected-data file: versioned JSON.
//!
//! ```json
//! { "format": "amod-deepc-data", "version": 1, "scenario": "shenzhen-futian",
//!   "regions": 5, "step_s": 600.0,
//!   "steps": [ { "step": 2, "u": [25 numbers, row-major I→J], "w_o": [5], "w_d": [5],
//!                "y": [5], "e": [5] }, ... ] }
//! ```
//!
//! Step k holds `u_k` (vehicles planned from I to J for step k, `θ_k · e`
//! row-wise, the diagonal staying), `w^O_k`, `w^D_k` (requests issued during
//! step k by origin / destination region), `y_k` (requests matched during step
//! k by origin region) and `e` (the empty vehicles per region at the start of
//! step k, from which `u_k` was formed).

use std::path::Path;

use amod_deepc_core::Sample;
use serde::{Deserialize, Serialize};

/// The `format` field.
pub const FORMAT: &str = "amod-deepc-data";
/// The `version` field this build reads and writes.
pub const VERSION: u32 = 1;

/// One upper step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Index of the upper step.
    pub step: u64,
    /// u_k, R × R row-major.
    pub u: Vec<f64>,
    /// w^O_k.
    pub w_o: Vec<f64>,
    /// w^D_k.
    pub w_d: Vec<f64>,
    /// y_k.
    pub y: Vec<f64>,
    /// e at the start of the step.
    pub e: Vec<f64>,
}

impl Step {
    /// The step as a DeePC sample (`u`, `w^O`, `w^D`, `y`).
    pub fn sample(&self) -> Sample {
        Sample {
            u: self.u.clone(),
            w_o: self.w_o.clone(),
            w_d: self.w_d.clone(),
            y: self.y.clone(),
        }
    }
}

/// A whole collection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectedData {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// Scenario name.
    pub scenario: String,
    /// R.
    pub regions: usize,
    /// T_u, seconds.
    pub step_s: f64,
    /// The steps, in order.
    pub steps: Vec<Step>,
}

/// Why a data file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// I/O.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// Not our JSON.
    #[error("{path}: not an amod data file: {cause}")]
    Json {
        /// The file.
        path: String,
        /// The cause.
        cause: serde_json::Error,
    },
    /// Another format or version.
    #[error("{path}: format {format:?} version {version}, expected {FORMAT:?} version {VERSION}")]
    Version {
        /// The file.
        path: String,
        /// Found.
        format: String,
        /// Found.
        version: u32,
    },
}

impl CollectedData {
    /// An empty collection.
    pub fn new(scenario: &str, regions: usize, step_s: f64) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            scenario: scenario.into(),
            regions,
            step_s,
            steps: Vec::new(),
        }
    }

    /// The steps as DeePC samples.
    pub fn samples(&self) -> Vec<Sample> {
        self.steps.iter().map(Step::sample).collect()
    }

    /// The same file's header (format, scenario, R, T_u) without its steps.
    pub fn clone_header(&self) -> Self {
        Self {
            format: self.format.clone(),
            version: self.version,
            scenario: self.scenario.clone(),
            regions: self.regions,
            step_s: self.step_s,
            steps: Vec::new(),
        }
    }

    /// Writes the file.
    pub fn write(&self, path: &Path) -> Result<(), DataError> {
        let io = |cause| DataError::Io {
            path: path.display().to_string(),
            cause,
        };
        let text = serde_json::to_string(self).map_err(|cause| DataError::Json {
            path: path.display().to_string(),
            cause,
        })?;
        std::fs::write(path, text).map_err(io)
    }

    /// Reads a file, refusing other formats and versions.
    pub fn read(path: &Path) -> Result<Self, DataError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|cause| DataError::Io {
            path: name.clone(),
            cause,
        })?;
        let data: CollectedData = serde_json::from_str(&text).map_err(|cause| DataError::Json {
            path: name.clone(),
            cause,
        })?;
        if data.format != FORMAT || data.version != VERSION {
            return Err(DataError::Version {
                path: name,
                format: data.format,
                version: data.version,
            });
        }
        Ok(data)
    }
}
