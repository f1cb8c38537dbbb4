//! The scenario's checks: every value's range and the consistency between
//! keys, each refusal naming its key ([`ScenarioError::Invalid`]).

use super::*;

fn invalid(key: &str, message: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.to_owned(),
        message: message.into(),
    }
}

fn positive(key: &str, value: f64) -> Result<(), ScenarioError> {
    if !(value.is_finite() && value > 0.0) {
        return Err(invalid(
            key,
            format!("must be a positive number (got {value})"),
        ));
    }
    Ok(())
}

fn non_negative(key: &str, value: f64) -> Result<(), ScenarioError> {
    if !(value.is_finite() && value >= 0.0) {
        return Err(invalid(
            key,
            format!("must be zero or positive (got {value})"),
        ));
    }
    Ok(())
}

/// Refuses a value above `max`, the documented bound (docs/scenarios.md):
/// what a 24 GiB machine can hold, or far beyond any city.
fn at_most(key: &str, value: f64, max: f64, what: &str) -> Result<(), ScenarioError> {
    if value > max {
        return Err(invalid(
            key,
            format!("must be at most {max} ({what}; got {value})"),
        ));
    }
    Ok(())
}

/// Upper bounds of the scenario's numbers; see docs/scenarios.md.
pub mod limits {
    /// Seeds of one experiment.
    pub const SEEDS: usize = 10_000;
    /// Any road speed, km/h.
    pub const SPEED_KMH: f64 = 300.0;
    /// Vehicles of a fleet.
    pub const VEHICLES: usize = 100_000;
    /// Requests per hour.
    pub const REQUESTS_PER_HOUR: f64 = 100_000.0;
    /// Requests drawn over a whole run (warm-up, window and tail): each is
    /// kept for the run's metrics.
    pub const REQUESTS_PER_RUN: f64 = 10_000_000.0;
    /// Warm-up and window, each, seconds (30 days).
    pub const SPAN_S: f64 = 30.0 * 86_400.0;
    /// Steps, pool and wait times, radius, seconds (one day).
    pub const DURATION_S: f64 = 86_400.0;
    /// Distances, metres (snap distance, density bandwidth).
    pub const DISTANCE_M: f64 = 100_000.0;
    /// OD grid step, degrees.
    pub const CELL_DEG: f64 = 1.0;
    /// Upper steps of DeePC data.
    pub const T_D: usize = 100_000;
    /// T_ini + N.
    pub const DEPTH: usize = 1_000;
    /// Bytes of the DeePC data's Hankel matrix.
    pub const HANKEL_BYTES: f64 = 2.0 * 1024.0 * 1024.0 * 1024.0;
    /// λ_g, λ_y, α and Q, R entries.
    pub const WEIGHT: f64 = 1e12;
}

fn shares(key: &str, values: &[f64], count: usize) -> Result<(), ScenarioError> {
    if values.len() != count {
        return Err(invalid(
            key,
            format!("has {} entries but regions.count is {count}", values.len()),
        ));
    }
    for (i, &v) in values.iter().enumerate() {
        non_negative(&format!("{key}[{i}]"), v)?;
    }
    let sum: f64 = values.iter().sum();
    if (sum - 1.0).abs() > 1e-6 {
        return Err(invalid(key, format!("must sum to 1 (sums to {sum})")));
    }
    Ok(())
}

impl Scenario {
    /// Checks every value's range and the consistency between keys.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.seeds.is_empty() {
            return Err(invalid("seeds", "needs at least one seed"));
        }
        at_most(
            "seeds",
            self.seeds.len() as f64,
            limits::SEEDS as f64,
            "seeds of one experiment",
        )?;
        self.validate_bounds()?;
        self.validate_network()?;
        self.validate_regions()?;
        self.validate_demand()?;
        self.validate_time()?;
        self.validate_upper()?;
        positive("lower.radius_s", self.lower.radius_s)?;
        Ok(())
    }

    /// The network's source and speeds.
    fn validate_network(&self) -> Result<(), ScenarioError> {
        let n = &self.network;
        match (n.source, &n.graphml) {
            (NetworkSource::Graphml, None) => {
                return Err(invalid(
                    "network.graphml",
                    "is required when network.source = \"graphml\"",
                ));
            }
            (NetworkSource::Builtin, Some(_)) => {
                return Err(invalid(
                    "network.graphml",
                    "is only used with network.source = \"graphml\"",
                ));
            }
            _ => {}
        }
        positive("network.speed_kmh", n.speed_kmh)?;
        for (class, &kmh) in &n.speed_by_highway {
            positive(&format!("network.speed_by_highway.{class}"), kmh)?;
        }
        if let Some(load) = n.offered_load
            && !(load.is_finite() && load > 0.0 && load <= 10.0)
        {
            return Err(invalid(
                "network.offered_load",
                format!("must be in (0, 10] (got {load})"),
            ));
        }
        Ok(())
    }

    /// The regions: their count, shares and order.
    fn validate_regions(&self) -> Result<(), ScenarioError> {
        let r = &self.regions;
        if r.count == 0 || r.count > MAX_REGIONS {
            return Err(invalid(
                "regions.count",
                format!("must be in 1..={MAX_REGIONS} (got {})", r.count),
            ));
        }
        shares("regions.phi_o", &r.phi_o, r.count)?;
        shares("regions.phi_d", &r.phi_d, r.count)?;
        if let Some(order) = &r.order {
            let mut seen = order.clone();
            seen.sort_unstable();
            if seen != (0..r.count).collect::<Vec<_>>() {
                return Err(invalid(
                    "regions.order",
                    format!(
                        "must hold each of 0..{} once (got {order:?})",
                        r.count.saturating_sub(1)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The demand model's files and numbers.
    fn validate_demand(&self) -> Result<(), ScenarioError> {
        let d = &self.demand;
        if d.source == DemandSource::Od && d.od_file.is_none() {
            return Err(invalid(
                "demand.od_file",
                "is required when demand.source = \"od\"",
            ));
        }
        if d.profile == ProfileKind::Trips && d.trips_file.is_none() {
            return Err(invalid(
                "demand.trips_file",
                "is required when demand.profile = \"trips\"",
            ));
        }
        positive("demand.snap_max_m", d.snap_max_m)?;
        positive("demand.requests_per_hour", d.requests_per_hour)?;
        if !(0.0..24.0).contains(&d.window_start_hour) {
            return Err(invalid(
                "demand.window_start_hour",
                format!("must be in [0, 24) (got {})", d.window_start_hour),
            ));
        }
        non_negative("demand.density_bandwidth_m", d.density_bandwidth_m)?;
        positive("demand.od_cell_deg[0]", d.od_cell_deg[0])?;
        positive("demand.od_cell_deg[1]", d.od_cell_deg[1])?;
        Ok(())
    }

    /// The fleet, the time frame, matching and the two layers' periods
    /// (the tick rule's).
    fn validate_time(&self) -> Result<(), ScenarioError> {
        if self.fleet.vehicles == 0 {
            return Err(invalid("fleet.vehicles", "must be at least 1 (got 0)"));
        }
        positive("time.window_s", self.time.window_s)?;
        non_negative("time.warmup_s", self.time.warmup_s)?;
        positive("matching.pool_s", self.matching.pool_s)?;
        positive("matching.max_wait_s", self.matching.max_wait_s)?;
        let u = &self.upper;
        positive("upper.step_s", u.step_s)?;
        positive("lower.step_s", self.lower.step_s)?;
        if self.lower.step_s.fract() != 0.0 {
            return Err(invalid(
                "lower.step_s",
                format!(
                    "must be a whole number of seconds, the simulator's step (got {})",
                    self.lower.step_s
                ),
            ));
        }
        // The tick rule's own check (positive steps were checked above).
        if amod_proto::ticks::TickRule::from_periods(self.lower.step_s, u.step_s).is_err() {
            return Err(invalid(
                "upper.step_s",
                format!(
                    "must be a whole multiple of lower.step_s ({} s)",
                    self.lower.step_s
                ),
            ));
        }
        let steps = self.time.warmup_s / u.step_s;
        if (steps - steps.round()).abs() > 1e-9 {
            return Err(invalid(
                "time.warmup_s",
                format!(
                    "must be a whole number of upper steps (upper.step_s = {} s), so that control starts at a step (got {})",
                    u.step_s, self.time.warmup_s
                ),
            ));
        }
        Ok(())
    }

    /// DeePC's sizes and weights.
    fn validate_upper(&self) -> Result<(), ScenarioError> {
        let (u, r) = (&self.upper, &self.regions);
        for (key, value) in [
            ("upper.t_d", u.t_d),
            ("upper.t_ini", u.t_ini),
            ("upper.horizon", u.horizon),
        ] {
            if value == 0 {
                return Err(invalid(key, "must be at least 1 (got 0)"));
            }
        }
        if u.t_d < u.t_ini + u.horizon {
            return Err(invalid(
                "upper.t_d",
                format!("must be at least t_ini + horizon = {}", u.t_ini + u.horizon),
            ));
        }
        positive("upper.lambda_g", u.lambda_g)?;
        positive("upper.lambda_y", u.lambda_y)?;
        non_negative("upper.alpha", u.alpha)?;
        if let Some(q) = &u.q {
            if q.len() != r.count {
                return Err(invalid(
                    "upper.q",
                    format!("has {} entries but regions.count is {}", q.len(), r.count),
                ));
            }
            for (i, &v) in q.iter().enumerate() {
                non_negative(&format!("upper.q[{i}]"), v)?;
            }
        }
        if let Some(l) = &u.r_km {
            if l.len() != r.count || l.iter().any(|row| row.len() != r.count) {
                return Err(invalid("upper.r_km", format!("must be {0} × {0}", r.count)));
            }
            for (i, row) in l.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    non_negative(&format!("upper.r_km[{i}][{j}]"), v)?;
                }
            }
        }
        Ok(())
    }

    /// The upper bounds: a value past them would fail an allocation (or run
    /// for ever) instead of being refused with its key.
    fn validate_bounds(&self) -> Result<(), ScenarioError> {
        let n = &self.network;
        at_most("network.speed_kmh", n.speed_kmh, limits::SPEED_KMH, "km/h")?;
        for (class, &kmh) in &n.speed_by_highway {
            let key = format!("network.speed_by_highway.{class}");
            at_most(&key, kmh, limits::SPEED_KMH, "km/h")?;
        }
        let d = &self.demand;
        let metres = "metres";
        at_most(
            "demand.snap_max_m",
            d.snap_max_m,
            limits::DISTANCE_M,
            metres,
        )?;
        let bandwidth = d.density_bandwidth_m;
        at_most(
            "demand.density_bandwidth_m",
            bandwidth,
            limits::DISTANCE_M,
            metres,
        )?;
        for (i, &step) in d.od_cell_deg.iter().enumerate() {
            let key = format!("demand.od_cell_deg[{i}]");
            at_most(&key, step, limits::CELL_DEG, "degrees")?;
        }
        let rate = d.requests_per_hour;
        at_most(
            "demand.requests_per_hour",
            rate,
            limits::REQUESTS_PER_HOUR,
            "per hour",
        )?;
        let vehicles = self.fleet.vehicles as f64;
        at_most(
            "fleet.vehicles",
            vehicles,
            limits::VEHICLES as f64,
            "vehicles",
        )?;
        let t = &self.time;
        at_most("time.window_s", t.window_s, limits::SPAN_S, "30 days")?;
        at_most("time.warmup_s", t.warmup_s, limits::SPAN_S, "30 days")?;
        let day = "one day";
        let m = &self.matching;
        at_most("matching.pool_s", m.pool_s, limits::DURATION_S, day)?;
        at_most("matching.max_wait_s", m.max_wait_s, limits::DURATION_S, day)?;
        let u = &self.upper;
        at_most("upper.step_s", u.step_s, limits::DURATION_S, day)?;
        at_most("lower.step_s", self.lower.step_s, limits::DURATION_S, day)?;
        at_most(
            "lower.radius_s",
            self.lower.radius_s,
            limits::DURATION_S,
            day,
        )?;
        let run_s = t.warmup_s + t.window_s + u.horizon as f64 * u.step_s;
        let requests = rate * run_s / 3600.0;
        if requests > limits::REQUESTS_PER_RUN {
            return Err(invalid(
                "demand.requests_per_hour",
                format!(
                    "gives {requests:.3e} requests over the run's {run_s} s (warm-up, window and tail), more than the {:.0e} a run can keep",
                    limits::REQUESTS_PER_RUN
                ),
            ));
        }
        at_most("upper.t_d", u.t_d as f64, limits::T_D as f64, "upper steps")?;
        let depth = u.t_ini + u.horizon;
        at_most(
            "upper.t_ini",
            depth as f64,
            limits::DEPTH as f64,
            "with upper.horizon",
        )?;
        let regions = self.regions.count.min(MAX_REGIONS);
        let signals = regions * regions + 3 * regions - 1;
        let columns = (u.t_d + 1).saturating_sub(depth);
        let hankel = (depth * signals) as f64 * columns as f64 * 8.0;
        if hankel > limits::HANKEL_BYTES {
            return Err(invalid(
                "upper.t_d",
                format!(
                    "gives a Hankel matrix of {:.1} GiB ((t_ini + horizon) · (R² + 3R − 1) rows × (t_d − t_ini − horizon + 1) columns), more than the 2 GiB allowed",
                    hankel / 1024f64.powi(3)
                ),
            ));
        }
        let weight = "a weight";
        at_most("upper.lambda_g", u.lambda_g, limits::WEIGHT, weight)?;
        at_most("upper.lambda_y", u.lambda_y, limits::WEIGHT, weight)?;
        at_most("upper.alpha", u.alpha, limits::WEIGHT, weight)?;
        for (i, &v) in u.q.iter().flatten().enumerate() {
            at_most(&format!("upper.q[{i}]"), v, limits::WEIGHT, weight)?;
        }
        for (i, row) in u.r_km.iter().flatten().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                at_most(&format!("upper.r_km[{i}][{j}]"), v, limits::WEIGHT, "km")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refusal(text: &str) -> Option<(String, String)> {
        match Scenario::from_toml(text, Path::new("test.toml")) {
            Err(ScenarioError::Invalid { key, message }) => Some((key, message)),
            _ => None,
        }
    }

    #[test]
    fn values_no_machine_can_hold_are_refused_with_their_key() {
        for (text, key) in [
            ("[fleet]\nvehicles = 1000000000000", "fleet.vehicles"),
            (
                "[demand]\nrequests_per_hour = 1e12",
                "demand.requests_per_hour",
            ),
            ("[time]\nwindow_s = 1e13", "time.window_s"),
            ("[upper]\nstep_s = 1e12", "upper.step_s"),
            ("[upper]\nt_d = 1000000000", "upper.t_d"),
            ("[upper]\nt_ini = 995", "upper.t_ini"),
            ("[upper]\nalpha = 1e300", "upper.alpha"),
            ("[network]\nspeed_kmh = 1e6", "network.speed_kmh"),
            ("[lower]\nradius_s = 1e9", "lower.radius_s"),
            (
                "seeds = [1]\n[demand]\nsnap_max_m = 1e9",
                "demand.snap_max_m",
            ),
            // Each within its own bound, together too many requests.
            (
                "[demand]\nrequests_per_hour = 90000.0\n[time]\nwindow_s = 2592000.0",
                "demand.requests_per_hour",
            ),
            // 5 regions, depth 110: 4290 rows × 99 891 columns, 3.2 GiB.
            ("[upper]\nt_d = 100000\nt_ini = 100", "upper.t_d"),
        ] {
            let refused = refusal(text);
            assert_eq!(
                refused.as_ref().map(|(k, _)| k.as_str()),
                Some(key),
                "{text:?}: {refused:?}"
            );
        }
        // The bounds leave room: a month-long window, 60 000 steps of data.
        let long = "[time]\nwindow_s = 2592000.0\n[upper]\nt_d = 60000";
        assert_eq!(refusal(long), None);
    }
}
