//! Key expressions. Nothing outside this module spells a topic.
//!
//! Every key lives under `amod/<fleet>/`, where `<fleet>` names one deployment
//! (tests use a unique name each so that parallel runs never hear each other).

use std::fmt;

/// Key expressions of one fleet deployment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

/// A fleet name that cannot be used as a key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid fleet name {name:?}: {reason}")]
pub struct KeyError {
    /// The refused name.
    pub name: String,
    /// Why it was refused.
    pub reason: &'static str,
}

/// The role of a node, as it appears in its liveliness token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// The fleet (our simulator, an external simulator or a real fleet).
    Fleet,
    /// A lower-layer coverage node of one region.
    Coverage,
    /// The upper-layer DeePC node.
    Deepc,
    /// The LP baseline node.
    Lp,
    /// A demand forecaster.
    Forecaster,
    /// A dashboard: it only listens (and holds its token).
    Dashboard,
}

impl Role {
    /// The key chunk of this role.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Fleet => "fleet",
            Role::Coverage => "coverage",
            Role::Deepc => "deepc",
            Role::Lp => "lp",
            Role::Forecaster => "forecaster",
            Role::Dashboard => "dashboard",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Keys {
    /// Keys of the fleet named `fleet`: a non-empty key chunk made of ASCII
    /// letters, digits, `-`, `_` and `.` (so never a wildcard, `@` or `/`).
    pub fn new(fleet: &str) -> Result<Self, KeyError> {
        let refuse = |reason| {
            Err(KeyError {
                name: fleet.to_owned(),
                reason,
            })
        };
        if fleet.is_empty() {
            return refuse("it is empty");
        }
        if !fleet
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
        {
            return refuse("only ASCII letters, digits, '-', '_' and '.' are allowed");
        }
        Ok(Self {
            prefix: format!("amod/{fleet}"),
        })
    }

    /// `amod/<fleet>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Clock ticks, fleet → all.
    pub fn clock(&self) -> String {
        format!("{}/clock", self.prefix)
    }

    /// Vehicle snapshots of region `region`, fleet → region node.
    pub fn region_vehicles(&self, region: u32) -> String {
        format!("{}/region/{region}/vehicles", self.prefix)
    }

    /// Vehicle snapshots of every region (a subscription key, the LP node's).
    pub fn all_region_vehicles(&self) -> String {
        format!("{}/region/*/vehicles", self.prefix)
    }

    /// Request events, fleet → LP node and region nodes.
    pub fn requests(&self) -> String {
        format!("{}/requests", self.prefix)
    }

    /// Upper-step report of region `region`, region node → DeePC.
    pub fn region_report(&self, region: u32) -> String {
        format!("{}/region/{region}/report", self.prefix)
    }

    /// Reports of every region (a subscription key).
    pub fn all_region_reports(&self) -> String {
        format!("{}/region/*/report", self.prefix)
    }

    /// Demand forecast, forecaster → DeePC.
    pub fn forecast(&self) -> String {
        format!("{}/forecast", self.prefix)
    }

    /// Transfer plan, DeePC → region nodes.
    pub fn plan(&self) -> String {
        format!("{}/plan", self.prefix)
    }

    /// Targets of region `region`, region node → fleet.
    pub fn region_targets(&self, region: u32) -> String {
        format!("{}/region/{region}/targets", self.prefix)
    }

    /// Targets of every region (a subscription key).
    pub fn all_region_targets(&self) -> String {
        format!("{}/region/*/targets", self.prefix)
    }

    /// LP baseline targets, LP node → fleet.
    pub fn lp_targets(&self) -> String {
        format!("{}/lp/targets", self.prefix)
    }

    /// Refusal counts of node `id` in role `role`, node → fleet.
    pub fn rejections(&self, role: Role, id: &str) -> String {
        format!("{}/rejections/{role}/{id}", self.prefix)
    }

    /// Refusal counts of every node (a subscription key).
    pub fn all_rejections(&self) -> String {
        format!("{}/rejections/*/*", self.prefix)
    }

    /// The role and id of a `rejections/<role>/<id>` key of this fleet.
    pub fn rejections_of<'k>(&self, key: &'k str) -> Option<(&'k str, &'k str)> {
        let rest = key
            .strip_prefix(&self.prefix)?
            .strip_prefix("/rejections/")?;
        rest.split_once('/')
    }

    /// Liveliness token of node `id` in role `role`.
    pub fn alive(&self, role: Role, id: &str) -> String {
        format!("{}/alive/{role}/{id}", self.prefix)
    }

    /// Every liveliness token of role `role` (a subscription key).
    pub fn all_alive(&self, role: Role) -> String {
        format!("{}/alive/{role}/*", self.prefix)
    }

    /// Every liveliness token of the deployment, of any role (a
    /// subscription key: who is alive).
    pub fn every_alive(&self) -> String {
        format!("{}/alive/**", self.prefix)
    }

    /// The `<role>/<id>` of a liveliness token `key` of this fleet.
    pub fn alive_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(&self.prefix)?.strip_prefix("/alive/")
    }

    /// The region index of a `region/<r>/...` key of this fleet, if it is one.
    pub fn region_of(&self, key: &str) -> Option<u32> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/region/")?;
        let (region, _) = rest.split_once('/')?;
        region.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_fleet_prefix() -> Result<(), KeyError> {
        let keys = Keys::new("test-1")?;
        assert_eq!(keys.clock(), "amod/test-1/clock");
        assert_eq!(keys.region_vehicles(3), "amod/test-1/region/3/vehicles");
        assert_eq!(keys.all_region_vehicles(), "amod/test-1/region/*/vehicles");
        assert_eq!(keys.region_report(0), "amod/test-1/region/0/report");
        assert_eq!(keys.all_region_reports(), "amod/test-1/region/*/report");
        assert_eq!(keys.region_targets(4), "amod/test-1/region/4/targets");
        assert_eq!(keys.lp_targets(), "amod/test-1/lp/targets");
        assert_eq!(keys.plan(), "amod/test-1/plan");
        assert_eq!(keys.forecast(), "amod/test-1/forecast");
        assert_eq!(keys.requests(), "amod/test-1/requests");
        assert_eq!(
            keys.alive(Role::Coverage, "2"),
            "amod/test-1/alive/coverage/2"
        );
        assert_eq!(keys.all_alive(Role::Deepc), "amod/test-1/alive/deepc/*");
        assert_eq!(keys.every_alive(), "amod/test-1/alive/**");
        assert_eq!(
            keys.alive_of("amod/test-1/alive/dashboard/0"),
            Some("dashboard/0")
        );
        assert_eq!(keys.alive_of("amod/other/alive/dashboard/0"), None);
        let counts = keys.rejections(Role::Coverage, "3");
        assert_eq!(counts, "amod/test-1/rejections/coverage/3");
        assert_eq!(keys.rejections_of(&counts), Some(("coverage", "3")));
        assert_eq!(keys.all_rejections(), "amod/test-1/rejections/*/*");
        Ok(())
    }

    #[test]
    fn region_is_parsed_back_from_its_key() -> Result<(), KeyError> {
        let keys = Keys::new("f")?;
        assert_eq!(keys.region_of(&keys.region_targets(7)), Some(7));
        assert_eq!(keys.region_of(&keys.plan()), None);
        assert_eq!(keys.region_of("amod/other/region/1/targets"), None);
        Ok(())
    }

    #[test]
    fn bad_fleet_names_are_refused() {
        for name in ["", "a/b", "*", "a**", "x@y", "$z", "sp ace"] {
            assert!(Keys::new(name).is_err(), "{name:?} accepted");
        }
    }
}
