//! OD tables: reading the CSV of point-to-point flows and snapping it to
//! the network's nodes.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::DemandError;
use super::csv_input::{columns, number_field, open_csv};
use crate::network::Network;

/// One row of an OD table: flows between two points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdRow {
    /// Origin longitude.
    pub o_lon: f64,
    /// Origin latitude.
    pub o_lat: f64,
    /// Destination longitude.
    pub d_lon: f64,
    /// Destination latitude.
    pub d_lat: f64,
    /// Number of trips (any non-negative weight).
    pub trips: f64,
}

/// The most trips one OD row may hold.
pub const MAX_TRIPS_PER_ROW: f64 = 1e9;

/// Reads an OD CSV with the columns `o_lon,o_lat,d_lon,d_lat,trips`
/// (`trips` in [0, [`MAX_TRIPS_PER_ROW`]]).
pub fn read_od_csv(path: &Path) -> Result<Vec<OdRow>, DemandError> {
    let mut reader = open_csv(path)?;
    let cols = columns(
        &mut reader,
        path,
        ["o_lon", "o_lat", "d_lon", "d_lat", "trips"],
    )?;
    let names = ["o_lon", "o_lat", "d_lon", "d_lat", "trips"];
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?;
        let mut v = [0.0; 5];
        for k in 0..5 {
            v[k] = number_field(&record, cols[k], path, names[k])?;
        }
        // Past MAX_TRIPS_PER_ROW the sums of a table could overflow to ∞ and
        // the calibrated shares become NaN.
        let problem = if v[4] < 0.0 {
            Some("is negative")
        } else if v[4] > MAX_TRIPS_PER_ROW {
            Some("is above 1e9 trips, the most one OD row may hold")
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(DemandError::BadField {
                path: path.to_owned(),
                line: record.position().map_or(0, |p| p.line()),
                column: "trips",
                value: v[4].to_string(),
                problem,
            });
        }
        rows.push(OdRow {
            o_lon: v[0],
            o_lat: v[1],
            d_lon: v[2],
            d_lat: v[3],
            trips: v[4],
        });
    }
    Ok(rows)
}

/// A weighted origin–destination node pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdPair {
    /// Origin node (dense index).
    pub origin: u32,
    /// Destination node (dense index).
    pub destination: u32,
    /// Weight (trips).
    pub trips: f64,
}

/// An OD table snapped to the network's nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct SnappedOd {
    /// Pairs of distinct nodes with their trips, sorted by (origin, destination).
    pub pairs: Vec<OdPair>,
    /// Trips with both ends snapped to distinct nodes.
    pub trips_kept: f64,
    /// Trips with both ends snapped to the same node (not a trip on the network).
    pub trips_same_node: f64,
    /// Trips of rows with at least one end too far from the network.
    pub trips_dropped: f64,
    /// Row ends farther than the threshold from every node.
    pub ends_dropped: u64,
    /// Rows in the table.
    pub rows: usize,
}

/// Snaps every end of `rows` to the nearest node; an end farther than `max_m`
/// drops its row. Repeated points (grid cell centres) are snapped once.
pub fn snap_od(network: &Network, rows: &[OdRow], max_m: f64) -> SnappedOd {
    let projection = network.projection();
    let mut memo: HashMap<(u64, u64), Option<u32>> = HashMap::new();
    let mut snap = |lon: f64, lat: f64| -> Option<u32> {
        *memo
            .entry((lon.to_bits(), lat.to_bits()))
            .or_insert_with(|| {
                let (node, d) =
                    network.nearest_node(projection.project(crate::geo::LonLat { lon, lat }));
                (d <= max_m).then_some(node)
            })
    };
    let mut flows: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let mut out = SnappedOd {
        pairs: Vec::new(),
        trips_kept: 0.0,
        trips_same_node: 0.0,
        trips_dropped: 0.0,
        ends_dropped: 0,
        rows: rows.len(),
    };
    for row in rows {
        let o = snap(row.o_lon, row.o_lat);
        let d = snap(row.d_lon, row.d_lat);
        out.ends_dropped += u64::from(o.is_none()) + u64::from(d.is_none());
        match (o, d) {
            (Some(o), Some(d)) if o == d => out.trips_same_node += row.trips,
            (Some(o), Some(d)) => {
                out.trips_kept += row.trips;
                *flows.entry((o, d)).or_default() += row.trips;
            }
            _ => out.trips_dropped += row.trips,
        }
    }
    out.pairs = positive_flows(flows, |origin, destination, trips| OdPair {
        origin,
        destination,
        trips,
    });
    out
}

/// The flows with trips, as pairs made by `pair(origin, destination,
/// trips)`, in (origin, destination) order: how node and cell tables alike
/// keep their flows.
pub(super) fn positive_flows<P>(
    flows: BTreeMap<(u32, u32), f64>,
    pair: impl Fn(u32, u32, f64) -> P,
) -> Vec<P> {
    flows
        .into_iter()
        .filter(|&(_, trips)| trips > 0.0)
        .map(|((origin, destination), trips)| pair(origin, destination, trips))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(rows: &str) -> Result<Vec<OdRow>, DemandError> {
        let path =
            std::env::temp_dir().join(format!("amod-od-{}-{}.csv", std::process::id(), rows.len()));
        std::fs::write(&path, format!("o_lon,o_lat,d_lon,d_lat,trips\n{rows}")).map_err(
            |cause| DemandError::Io {
                path: path.clone(),
                cause,
            },
        )?;
        let result = read_od_csv(&path);
        let _ = std::fs::remove_file(&path);
        result
    }

    #[test]
    fn trips_beyond_the_bound_or_negative_are_refused_with_the_line() {
        let fine = "114.0,22.5,114.01,22.5,3\n";
        assert_eq!(read(fine).map(|rows| rows.len()).ok(), Some(1));
        for bad in [
            "114.0,22.5,114.01,22.5,1e308\n",
            "114.0,22.5,114.01,22.5,-1\n",
        ] {
            let error = read(&format!("{fine}{bad}")).err().map(|e| e.to_string());
            assert!(
                error
                    .as_deref()
                    .is_some_and(|e| e.contains("line 3, column `trips`")),
                "{bad}: {error:?}"
            );
        }
    }
}
