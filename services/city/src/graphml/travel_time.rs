//! OSMnx's edge `travel_time`: read and checked like a `length`, and given
//! to every edge of a file or to none (see the parent module, *Travel
//! times*).

use std::collections::HashMap;

use super::{GraphmlError, number};

/// The longest travel time an edge may have, seconds (one day): past it an
/// edge is no street of a city, and the file is more likely wrong.
pub const MAX_EDGE_TIME_S: f64 = 86_400.0;

/// The edge's `travel_time`, if it has one: a finite number in
/// `0..=MAX_EDGE_TIME_S` (a list of numbers counts as its smallest, like a
/// length). Zero is accepted (OSMnx gives zero-length edges a zero time);
/// the network floors it like any time ([`crate::network::MIN_EDGE_TIME_S`]).
pub(super) fn read(
    source: &str,
    target: &str,
    data: &HashMap<String, String>,
) -> Result<Option<f64>, GraphmlError> {
    let Some(text) = data.get("travel_time") else {
        return Ok(None);
    };
    let seconds = number(text).ok_or_else(|| GraphmlError::NotANumber {
        element: format!("<edge source=\"{source}\" target=\"{target}\">"),
        attribute: "travel_time".to_owned(),
        value: text.clone(),
    })?;
    if !(0.0..=MAX_EDGE_TIME_S).contains(&seconds) {
        return Err(GraphmlError::BadTravelTime {
            source_id: source.to_owned(),
            target_id: target.to_owned(),
            seconds,
        });
    }
    Ok(Some(seconds))
}

/// Which edges of a file carry a travel time.
#[derive(Debug, Default)]
pub(super) struct Census {
    edges: usize,
    with: usize,
    /// Source and target of the first edge without one.
    first_without: Option<(String, String)>,
}

impl Census {
    /// Counts one edge of the file.
    pub(super) fn count(&mut self, source: &str, target: &str, travel_time_s: Option<f64>) {
        self.edges += 1;
        match travel_time_s {
            Some(_) => self.with += 1,
            None if self.first_without.is_none() => {
                self.first_without = Some((source.to_owned(), target.to_owned()));
            }
            None => {}
        }
    }

    /// Refuses a file where some edges have a travel time and others not.
    pub(super) fn all_or_none(self) -> Result<(), GraphmlError> {
        match self.first_without {
            Some((source_id, target_id)) if self.with > 0 => Err(GraphmlError::PartialTravelTime {
                source_id,
                target_id,
                with: self.with,
                edges: self.edges,
            }),
            _ => Ok(()),
        }
    }
}
