//! Scenario keys set from the command line (`--set demand.profile=trips`):
//! applied to the file's TOML before it is read, so an override is checked
//! exactly as the same key written in the file would be.

use super::{Scenario, ScenarioError};
use std::path::Path;

/// One `KEY=VALUE` override of a scenario key.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The dotted key, e.g. `["demand", "profile"]`.
    path: Vec<String>,
    /// The value, parsed as TOML.
    value: toml::Value,
}

impl Override {
    /// Parses `KEY=VALUE`: `KEY` a dotted scenario key (`fleet.vehicles`),
    /// `VALUE` a TOML value (`450`, `0.5`, `[1, 2]`, `"trips"`); a value that is
    /// not TOML is taken as a string, so `demand.profile=trips` works unquoted.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (key, value) = text
            .split_once('=')
            .ok_or_else(|| format!("`{text}` is not KEY=VALUE (e.g. demand.profile=trips)"))?;
        let path: Vec<String> = key.trim().split('.').map(str::to_owned).collect();
        if path.iter().any(|segment| segment.trim().is_empty()) {
            return Err(format!(
                "`{key}` is not a dotted scenario key (e.g. fleet.vehicles)"
            ));
        }
        let value = value.trim();
        let value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut table| table.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_owned()));
        Ok(Self { path, value })
    }

    /// The dotted key.
    pub fn key(&self) -> String {
        self.path.join(".")
    }

    /// Sets the key in `table`, creating the tables on its way.
    fn apply(&self, table: &mut toml::Table) -> Result<(), String> {
        let (last, parents) = self
            .path
            .split_last()
            .ok_or_else(|| "an empty key".to_owned())?;
        let mut here = table;
        for (depth, segment) in parents.iter().enumerate() {
            let entry = here
                .entry(segment.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            here = entry.as_table_mut().ok_or_else(|| {
                format!(
                    "`{}` is a value, not a table of keys",
                    self.path[..=depth].join(".")
                )
            })?;
        }
        here.insert(last.clone(), self.value.clone());
        Ok(())
    }
}

impl Scenario {
    /// Parses scenario TOML with `overrides` applied in order (a later one
    /// wins), then validates it; `origin` names it in errors.
    pub fn from_toml_with(
        text: &str,
        origin: &Path,
        overrides: &[Override],
    ) -> Result<Self, ScenarioError> {
        if overrides.is_empty() {
            return Self::from_toml(text, origin);
        }
        let parse_error = |message: String| ScenarioError::Parse {
            path: origin.to_owned(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| parse_error(e.to_string().trim_end().to_owned()))?;
        for item in overrides {
            item.apply(&mut table)
                .map_err(|message| parse_error(format!("--set {}: {message}", item.key())))?;
        }
        let keys: Vec<String> = overrides.iter().map(Override::key).collect();
        let scenario: Scenario = toml::Value::Table(table).try_into().map_err(|e| {
            parse_error(format!(
                "with --set {}: {}",
                keys.join(", "),
                e.to_string().trim_end()
            ))
        })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads a scenario file, applies `overrides` and validates the result.
    pub fn read_with(path: &Path, overrides: &[Override]) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|cause| ScenarioError::Io {
            path: path.to_owned(),
            cause,
        })?;
        Self::from_toml_with(&text, path, overrides)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::ProfileKind;

    const BASE: &str = "name = \"t\"\n[demand]\nrequests_per_hour = 100.0\n";

    fn read(overrides: &[&str]) -> Result<Scenario, ScenarioError> {
        let overrides: Vec<Override> = overrides
            .iter()
            .map(|text| Override::parse(text).expect("well-formed override"))
            .collect();
        Scenario::from_toml_with(BASE, Path::new("t.toml"), &overrides)
    }

    #[test]
    fn an_override_sets_a_key_of_the_file_or_a_new_one() {
        let scenario = read(&[
            "demand.profile=trips",
            "demand.trips_file=trips.csv",
            "demand.requests_per_hour = 250",
            "fleet.vehicles=450",
            "regions.phi_o=[0.2, 0.2, 0.2, 0.2, 0.2]",
            "name=\"other\"",
        ])
        .expect("valid overrides");
        assert_eq!(scenario.demand.profile, ProfileKind::Trips);
        assert_eq!(scenario.demand.requests_per_hour, 250.0);
        assert_eq!(scenario.fleet.vehicles, 450);
        assert_eq!(scenario.regions.phi_o, vec![0.2; 5]);
        assert_eq!(scenario.name, "other");
        // Later overrides win.
        let twice = read(&["fleet.vehicles=10", "fleet.vehicles=20"]).expect("valid");
        assert_eq!(twice.fleet.vehicles, 20);
    }

    #[test]
    fn a_bad_override_is_refused_with_its_key() {
        for (text, needle) in [
            ("demand.profil=trips", "profil"),
            ("fleet.vehicles=many", "vehicles"),
            ("fleet.vehicles=0", "fleet.vehicles"),
            ("name.first=x", "`name` is a value"),
        ] {
            let error = read(&[text]).expect_err(text).to_string();
            assert!(error.contains(needle), "{text}: {error}");
        }
        for text in ["novalue", "=3", "demand..profile=trips"] {
            assert!(Override::parse(text).is_err(), "{text}");
        }
    }
}
