//! Coordinates: WGS84 longitude/latitude and a local planar projection in metres.

/// Mean Earth radius, metres.
pub const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// A WGS84 position in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LonLat {
    /// Longitude, degrees east.
    pub lon: f64,
    /// Latitude, degrees north.
    pub lat: f64,
}

/// Great-circle distance between two positions, metres (haversine).
pub fn haversine_m(a: LonLat, b: LonLat) -> f64 {
    let (la1, la2) = (a.lat.to_radians(), b.lat.to_radians());
    let dlat = la2 - la1;
    let dlon = (b.lon - a.lon).to_radians();
    let h = (dlat / 2.0).sin().powi(2) + la1.cos() * la2.cos() * (dlon / 2.0).sin().powi(2);
    2.0 * EARTH_RADIUS_M * h.sqrt().min(1.0).asin()
}

/// An equirectangular projection around a reference latitude: accurate to a
/// fraction of a percent over a city, and cheap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalProjection {
    origin: LonLat,
    metres_per_degree_lon: f64,
    metres_per_degree_lat: f64,
}

impl LocalProjection {
    /// A projection centred on `origin`.
    pub fn new(origin: LonLat) -> Self {
        let metres_per_degree_lat = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
        Self {
            origin,
            metres_per_degree_lat,
            metres_per_degree_lon: metres_per_degree_lat * origin.lat.to_radians().cos(),
        }
    }

    /// A projection centred on the mean of `points` (the equator if empty).
    pub fn centred_on(points: impl IntoIterator<Item = LonLat>) -> Self {
        let (mut lon, mut lat, mut n) = (0.0, 0.0, 0usize);
        for p in points {
            lon += p.lon;
            lat += p.lat;
            n += 1;
        }
        let n = n.max(1) as f64;
        Self::new(LonLat {
            lon: lon / n,
            lat: lat / n,
        })
    }

    /// Planar `(x, y)` in metres east and north of the origin.
    pub fn project(&self, p: LonLat) -> [f64; 2] {
        [
            (p.lon - self.origin.lon) * self.metres_per_degree_lon,
            (p.lat - self.origin.lat) * self.metres_per_degree_lat,
        ]
    }

    /// The inverse of [`project`](Self::project).
    pub fn unproject(&self, xy: [f64; 2]) -> LonLat {
        LonLat {
            lon: self.origin.lon + xy[0] / self.metres_per_degree_lon,
            lat: self.origin.lat + xy[1] / self.metres_per_degree_lat,
        }
    }
}

/// Squared planar distance.
pub fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_agrees_with_haversine_over_a_city() {
        let a = LonLat {
            lon: 113.99,
            lat: 22.52,
        };
        let b = LonLat {
            lon: 114.06,
            lat: 22.56,
        };
        let proj = LocalProjection::centred_on([a, b]);
        let planar = dist2(proj.project(a), proj.project(b)).sqrt();
        let great_circle = haversine_m(a, b);
        assert!((planar - great_circle).abs() / great_circle < 2e-3);
        let back = proj.unproject(proj.project(a));
        assert!((back.lon - a.lon).abs() < 1e-12 && (back.lat - a.lat).abs() < 1e-12);
    }
}
