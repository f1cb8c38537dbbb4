//! The node's files: the rolling window it resumes from, and the record
//! of the DeePC instances it solved.

use std::path::Path;

use crate::data::CollectedData;
use crate::{DeepcSettings, INSTANCES_FORMAT, Instance, PlannerError, Record, Window};

/// Starts the instance record at `path` for this run of the node, headed
/// by the model's sizes and weights (the data is the node's --data file).
pub(crate) fn start_instances(path: &Path, settings: &DeepcSettings) -> Result<(), PlannerError> {
    let (dims, weights) = (settings.model.dims(), settings.model.weights());
    let header = serde_json::json!({
        "format": INSTANCES_FORMAT,
        "version": 1,
        "dims": { "regions": dims.regions, "t_ini": dims.t_ini, "horizon": dims.horizon },
        "weights": {
            "alpha": weights.alpha, "q": weights.q, "r": weights.r,
            "lambda_g": weights.lambda_g, "lambda_y": weights.lambda_y,
        },
    });
    std::fs::write(path, format!("{header}\n")).map_err(|source| PlannerError::Record {
        path: path.to_path_buf(),
        source,
    })
}

/// The window saved in `path` for `fleet`, if there is one.
pub(crate) fn load_window(path: &Path, fleet: &str) -> Option<Window> {
    let window = std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<Window>(&t).ok())
        .filter(|w| w.fleet == fleet)?;
    tracing::info!(last_step = window.last_step, path = %path.display(), "resuming from the saved window");
    Some(window)
}

/// Saves `window` into `path` (written aside, then renamed: a crash never
/// leaves half a file).
pub(crate) fn save_window(path: &Path, window: &Window) {
    let tmp = path.with_extension("tmp");
    let written = serde_json::to_string(window)
        .map_err(std::io::Error::other)
        .and_then(|text| std::fs::write(&tmp, text))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = written {
        tracing::warn!(path = %path.display(), error = %e, "cannot save the window");
    }
}

/// Appends `instance` to the record at `path` as one JSON line.
pub(crate) fn append_instance(path: &Path, instance: &Instance) {
    use std::io::Write;
    let written = serde_json::to_string(instance)
        .map_err(std::io::Error::other)
        .and_then(|line| {
            let mut file = std::fs::OpenOptions::new().append(true).open(path)?;
            writeln!(file, "{line}")
        });
    if let Err(e) = written {
        tracing::warn!(path = %path.display(), error = %e, "cannot record the instance");
    }
}

/// Rewrites the record file when the steps recorded differ from the
/// `written` ones (a step more, or a new run started afresh); returns the
/// steps now in the file. Written aside, then renamed: a reader never sees
/// half a file. A failure is logged, and tried again at the next step.
pub(crate) fn keep_record(record: &Record, data: &CollectedData, written: usize) -> usize {
    let steps = record
        .steps
        .map_or(data.steps.len(), |cap| data.steps.len().min(cap));
    if steps == written {
        return written;
    }
    let kept = CollectedData {
        steps: data.steps[..steps].to_vec(),
        ..data.clone_header()
    };
    let tmp = record.path.with_extension("tmp");
    let done = kept
        .write(&tmp)
        .map_err(|e| e.to_string())
        .and_then(|()| std::fs::rename(&tmp, &record.path).map_err(|e| e.to_string()));
    match done {
        Ok(()) => steps,
        Err(error) => {
            tracing::warn!(path = %record.path.display(), %error, "cannot write the record");
            written
        }
    }
}
