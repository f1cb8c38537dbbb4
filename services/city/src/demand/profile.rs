//! Time of day: the hourly profile read from a trips table, and the issue
//! times of requests (a Poisson process, constant or following the profile).

use std::path::Path;

use super::DemandError;
use super::csv_input::{columns, field, open_csv};

/// Relative demand per hour of the day (mean 1 over the 24 hours).
#[derive(Debug, Clone, PartialEq)]
pub struct HourlyProfile {
    /// Relative rate of hours 0..24.
    pub relative_rate: [f64; 24],
    /// Median speed of the trips (distance / duration), km/h, where known.
    pub median_trip_kmh: Option<f64>,
    /// Trips read.
    pub trips: usize,
}

impl HourlyProfile {
    /// A flat profile.
    pub fn flat() -> Self {
        Self {
            relative_rate: [1.0; 24],
            median_trip_kmh: None,
            trips: 0,
        }
    }

    /// Relative rate at `hour_of_day` (any real; wraps at 24).
    pub fn at(&self, hour_of_day: f64) -> f64 {
        let h = hour_of_day.rem_euclid(24.0) as usize;
        self.relative_rate[h.min(23)]
    }
}

fn seconds_of_day(text: &str) -> Option<f64> {
    let mut parts = text.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next().map_or(Some(0.0), |s| s.parse().ok())?;
    (parts.next().is_none()
        && (0.0..24.0).contains(&h)
        && (0.0..60.0).contains(&m)
        && (0.0..61.0).contains(&s))
    .then_some(h * 3600.0 + m * 60.0 + s)
}

/// Reads a trips CSV (`pickup_time`, and optionally `dropoff_time` and
/// `distance_m`) into an hourly profile of pickups.
pub fn read_trips_profile(path: &Path) -> Result<HourlyProfile, DemandError> {
    let mut reader = open_csv(path)?;
    let [pickup] = columns(&mut reader, path, ["pickup_time"])?;
    let optional = columns(&mut reader, path, ["dropoff_time", "distance_m"]).ok();
    let mut counts = [0.0f64; 24];
    let mut speeds = Vec::new();
    let mut trips = 0usize;
    for record in reader.records() {
        let record = record.map_err(|cause| DemandError::Csv {
            path: path.to_owned(),
            cause,
        })?;
        let text = field(&record, pickup, path, "pickup_time")?;
        let t = seconds_of_day(text).ok_or_else(|| DemandError::BadField {
            path: path.to_owned(),
            line: record.position().map_or(0, |p| p.line()),
            column: "pickup_time",
            value: text.to_owned(),
            problem: "is not a time of day HH:MM[:SS]",
        })?;
        counts[(t / 3600.0) as usize % 24] += 1.0;
        trips += 1;
        if let Some([dropoff, distance]) = optional {
            let end = record.get(dropoff).and_then(seconds_of_day);
            let metres = record.get(distance).and_then(|d| d.parse::<f64>().ok());
            if let (Some(end), Some(metres)) = (end, metres) {
                let duration = (end - t).rem_euclid(86_400.0);
                if duration > 60.0 && metres > 0.0 {
                    speeds.push(metres / duration * 3.6);
                }
            }
        }
    }
    let total: f64 = counts.iter().sum();
    if total == 0.0 {
        return Err(DemandError::NothingUsable {
            path: path.to_owned(),
            reason: "no trip".into(),
        });
    }
    let mut relative_rate = [0.0; 24];
    for (r, c) in relative_rate.iter_mut().zip(counts) {
        *r = c * 24.0 / total;
    }
    speeds.sort_by(f64::total_cmp);
    Ok(HourlyProfile {
        relative_rate,
        median_trip_kmh: (!speeds.is_empty()).then(|| speeds[speeds.len() / 2]),
        trips,
    })
}

/// When requests are issued.
#[derive(Debug, Clone, PartialEq)]
pub enum IssueTimes {
    /// A homogeneous Poisson process.
    Constant {
        /// Requests per second.
        rate_per_s: f64,
    },
    /// An inhomogeneous Poisson process following a time-of-day profile,
    /// scaled so that its mean rate over `[0, mean_over_s)` is `mean_rate_per_s`.
    Profile {
        /// Mean requests per second over the reference span.
        mean_rate_per_s: f64,
        /// The profile.
        profile: Box<HourlyProfile>,
        /// Hour of the day at time 0.
        start_hour: f64,
        /// Span over which the mean is taken (the evaluation window), seconds.
        mean_over: (f64, f64),
    },
}

impl IssueTimes {
    /// Rate at time `t`, requests per second.
    pub fn rate_at(&self, t: f64) -> f64 {
        match self {
            IssueTimes::Constant { rate_per_s } => *rate_per_s,
            IssueTimes::Profile {
                mean_rate_per_s,
                profile,
                start_hour,
                mean_over,
            } => {
                let mean = profile_mean(profile, *start_hour, mean_over.0, mean_over.1);
                mean_rate_per_s * profile.at(start_hour + t / 3600.0) / mean.max(1e-12)
            }
        }
    }

    /// The highest rate at any time, requests per second: the rate that
    /// [`generate_requests`](super::generate_requests) thins.
    pub(super) fn max_rate(&self) -> f64 {
        match self {
            IssueTimes::Constant { rate_per_s } => *rate_per_s,
            // `t = h · 3600` for h in 0..24 visits every hour of the day once.
            IssueTimes::Profile { .. } => (0..24)
                .map(|h| self.rate_at(h as f64 * 3600.0))
                .fold(0.0, f64::max),
        }
    }
}

/// Exact mean of a piecewise-constant hourly profile over `[a, b)` seconds
/// after `start_hour`.
fn profile_mean(profile: &HourlyProfile, start_hour: f64, a: f64, b: f64) -> f64 {
    if b <= a {
        return profile.at(start_hour + a / 3600.0);
    }
    let (mut t, mut integral) = (a, 0.0);
    while t < b {
        let hour = start_hour + t / 3600.0;
        let next_boundary = (hour.floor() + 1.0 - start_hour) * 3600.0;
        let end = next_boundary.min(b).max(t + 1e-9);
        integral += profile.at(hour) * (end - t);
        t = end;
    }
    integral / (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_scales_to_the_mean_over_the_window() {
        let mut profile = HourlyProfile::flat();
        profile.relative_rate[8] = 3.0;
        let times = IssueTimes::Profile {
            mean_rate_per_s: 1.0,
            profile: Box::new(profile),
            start_hour: 7.0,
            mean_over: (0.0, 7200.0),
        };
        // Hours 7 and 8 have relative rates 1 and 3: mean 2.
        assert!((times.rate_at(100.0) - 0.5).abs() < 1e-9);
        assert!((times.rate_at(4000.0) - 1.5).abs() < 1e-9);
    }
}
