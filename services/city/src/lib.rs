//! The amod city model: road network, shortest paths, regions, demand and
//! scenarios. Pure: no Zenoh, no clock (timings of loading aside), no output.
//!
//! The usual entry point is [`City::load`] with a [`Scenario`].

pub mod builtin;
pub mod city;
pub mod demand;
pub mod export;
pub mod geo;
pub mod graphml;
pub mod network;
pub mod paths;
pub mod regions;
pub mod rng;
pub mod scenario;
pub mod snapshot_checks;

pub use city::{City, CityError, LoadTimings};
pub use network::{Network, SpeedModel};
pub use paths::AllPairs;
pub use regions::Partition;
pub use scenario::Scenario;
