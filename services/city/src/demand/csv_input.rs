//! Reading the CSV tables: open, find the columns by name, parse fields,
//! with errors that name the file, the line and the column.

use std::path::Path;

use super::DemandError;

/// A reader of the CSV at `path` that trims the spaces around every field
/// (`a, b` reads as `a` and `b`).
pub(super) fn open_csv(path: &Path) -> Result<csv::Reader<std::fs::File>, DemandError> {
    let file = std::fs::File::open(path).map_err(|cause| DemandError::Io {
        path: path.to_owned(),
        cause,
    })?;
    Ok(csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(file))
}

/// Column positions by name, refusing a header without one of `columns`.
pub(super) fn columns<const N: usize>(
    reader: &mut csv::Reader<std::fs::File>,
    path: &Path,
    columns: [&'static str; N],
) -> Result<[usize; N], DemandError> {
    let header = reader
        .headers()
        .map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?
        .clone();
    let mut found = [0usize; N];
    for (slot, column) in found.iter_mut().zip(columns) {
        *slot = header
            .iter()
            .position(|h| h == column)
            .ok_or(DemandError::MissingColumn {
                path: path.to_owned(),
                column,
            })?;
    }
    Ok(found)
}

/// Field `index` of `record`; a short row is a bad field, not a panic.
pub(super) fn field<'r>(
    record: &'r csv::StringRecord,
    index: usize,
    path: &Path,
    column: &'static str,
) -> Result<&'r str, DemandError> {
    record.get(index).ok_or_else(|| DemandError::BadField {
        path: path.to_owned(),
        line: record.position().map_or(0, |p| p.line()),
        column,
        value: String::new(),
        problem: "is missing",
    })
}

/// Field `index` of `record` as a finite number.
pub(super) fn number_field(
    record: &csv::StringRecord,
    index: usize,
    path: &Path,
    column: &'static str,
) -> Result<f64, DemandError> {
    let text = field(record, index, path, column)?;
    text.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| DemandError::BadField {
            path: path.to_owned(),
            line: record.position().map_or(0, |p| p.line()),
            column,
            value: text.to_owned(),
            problem: "is not a finite number",
        })
}
