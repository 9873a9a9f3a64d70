//! Local NED metres <-> latitude/longitude around the swarm's home, on a
//! local tangent plane (equirectangular). Errors stay below a centimetre
//! within a few kilometres of home, far beyond a formation's extent.

use crate::core::sim::Vec2;

/// WGS-84 equatorial radius, m.
const R: f64 = 6_378_137.0;

#[derive(Debug, Clone, Copy)]
pub struct Geo {
    lat0: f64,
    lon0: f64,
    cos_lat0: f64,
}

impl Geo {
    /// `home` = [lat deg, lon deg, alt m].
    pub fn new(home: [f64; 3]) -> Geo {
        Geo {
            lat0: home[0],
            lon0: home[1],
            cos_lat0: home[0].to_radians().cos(),
        }
    }
    /// (lat, lon) in degrees of a point `p` = (north, east) m from home.
    pub fn to_global(&self, p: Vec2) -> (f64, f64) {
        let lat = self.lat0 + (p.x / R).to_degrees();
        let lon = self.lon0 + (p.y / (R * self.cos_lat0)).to_degrees();
        (lat, lon)
    }
    /// (north, east) m from home of a point in degrees.
    pub fn to_local(&self, lat: f64, lon: f64) -> Vec2 {
        Vec2::new(
            (lat - self.lat0).to_radians() * R,
            (lon - self.lon0).to_radians() * R * self.cos_lat0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let g = Geo::new([47.397742, 8.545594, 488.0]);
        let p = Vec2::new(123.4, -56.7);
        let (la, lo) = g.to_global(p);
        assert!((g.to_local(la, lo) - p).norm() < 1e-6);
        // 1e-7 degrees of latitude is about 1.1 cm.
        let q = g.to_local(47.397742 + 1e-5, 8.545594);
        assert!((q.x - 1.113).abs() < 0.01, "{q}");
    }
}
