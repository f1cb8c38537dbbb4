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
        let ratio = u.step_s / self.lower.step_s;
        if (ratio - ratio.round()).abs() > 1e-9 {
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
        positive("lower.radius_s", self.lower.radius_s)?;
        Ok(())
    }
}
