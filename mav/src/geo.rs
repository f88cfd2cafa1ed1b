//! WGS84 geodetic <-> local NED conversions and the MAVLink unit scalings.
//!
//! The local frame is North-East-Down with its origin at the home position (WGS84 latitude,
//! longitude, ellipsoid/AMSL altitude; we treat the MAVLink AMSL altitude as height above the
//! ellipsoid, a constant offset that cancels in the local frame). Conversions go through ECEF
//! exactly, so they stay correct kilometres from home, not only in the flat-earth limit.

use nalgebra::Vector3;

/// WGS84 semi-major axis (m).
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A WGS84 position: latitude and longitude in degrees, altitude in metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl GeoPoint {
    pub fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    /// True when latitude is in [-90, 90], longitude in [-180, 180] and altitude finite.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && self.alt_m.is_finite()
            && self.lat_deg.abs() <= 90.0
            && self.lon_deg.abs() <= 180.0
    }

    fn to_ecef(self) -> Vector3<f64> {
        let (lat, lon) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        let (sl, cl) = lat.sin_cos();
        let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
        Vector3::new(
            (n + self.alt_m) * cl * lon.cos(),
            (n + self.alt_m) * cl * lon.sin(),
            (n * (1.0 - WGS84_E2) + self.alt_m) * sl,
        )
    }

    fn from_ecef(p: Vector3<f64>) -> Self {
        // Iterative solution; converges to < 1e-12 rad in a handful of iterations at UAV heights.
        // An iteration is a pure function of `lat`: once it returns `lat` unchanged, every
        // later one returns the same `lat` and `alt`, so stopping there gives the bits of all
        // eight (at UAV heights the fixed point is reached in two or three).
        let lon = p.y.atan2(p.x);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
        let mut alt = 0.0;
        for _ in 0..8 {
            let sl = lat.sin();
            let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
            alt = r / lat.cos() - n;
            let next = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + alt)));
            if next.to_bits() == lat.to_bits() {
                break;
            }
            lat = next;
        }
        Self {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            alt_m: alt,
        }
    }
}

/// Converts between WGS84 and the local NED frame around a fixed home.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    home: GeoPoint,
    home_ecef: Vector3<f64>,
    /// Rows are the N, E, D unit vectors expressed in ECEF.
    r_ned_ecef: nalgebra::Matrix3<f64>,
}

impl LocalFrame {
    pub fn new(home: GeoPoint) -> Self {
        let (lat, lon) = (home.lat_deg.to_radians(), home.lon_deg.to_radians());
        let (sl, cl) = lat.sin_cos();
        let (so, co) = lon.sin_cos();
        let r_ned_ecef = nalgebra::Matrix3::new(
            -sl * co,
            -sl * so,
            cl, //
            -so,
            co,
            0.0, //
            -cl * co,
            -cl * so,
            -sl,
        );
        Self {
            home,
            home_ecef: home.to_ecef(),
            r_ned_ecef,
        }
    }

    pub fn home(&self) -> GeoPoint {
        self.home
    }

    /// WGS84 -> local NED (m).
    pub fn to_ned(&self, p: GeoPoint) -> Vector3<f64> {
        self.r_ned_ecef * (p.to_ecef() - self.home_ecef)
    }

    /// Local NED (m) -> WGS84.
    pub fn to_geo(&self, pos_ned_m: Vector3<f64>) -> GeoPoint {
        GeoPoint::from_ecef(self.home_ecef + self.r_ned_ecef.transpose() * pos_ned_m)
    }
}

/// MAVLink integer unit scalings (degE7, mm, cm/s, cdeg). Each `to_*` rounds to nearest and
/// saturates at the integer type's range; each `from_*` is exact.
pub mod units {
    pub fn deg_to_e7(deg: f64) -> i32 {
        (deg * 1e7).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
    pub fn e7_to_deg(e7: i32) -> f64 {
        e7 as f64 * 1e-7
    }
    pub fn m_to_mm(m: f64) -> i32 {
        (m * 1e3).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
    pub fn mm_to_m(mm: i32) -> f64 {
        mm as f64 * 1e-3
    }
    pub fn m_s_to_cm_s(m_s: f64) -> i16 {
        (m_s * 100.0)
            .round()
            .clamp(i16::MIN as f64, i16::MAX as f64) as i16
    }
    pub fn cm_s_to_m_s(cm_s: i16) -> f64 {
        cm_s as f64 * 0.01
    }
    /// Heading in centidegrees in [0, 35999] (MAVLink `hdg`), from any angle in radians.
    pub fn rad_to_cdeg_heading(rad: f64) -> u16 {
        let deg = rad.to_degrees().rem_euclid(360.0);
        ((deg * 100.0).round() as u32 % 36000) as u16
    }
    pub fn cdeg_to_rad(cdeg: u16) -> f64 {
        (cdeg as f64 * 0.01).to_radians()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_geo_round_trip_within_a_millimetre_at_10_km() {
        let frame = LocalFrame::new(GeoPoint::new(47.397742, 8.545594, 488.0));
        for &(n, e, d) in &[
            (0.0, 0.0, 0.0),
            (100.0, -50.0, -60.0),
            (10_000.0, 7_000.0, -120.0),
        ] {
            let p = Vector3::new(n, e, d);
            let back = frame.to_ned(frame.to_geo(p));
            assert!((back - p).norm() < 1e-3, "{p:?} -> {back:?}");
        }
    }

    #[test]
    fn from_ecef_stops_at_the_fixed_point_with_the_bits_of_eight_iterations() {
        // The early exit must not change a bit: compare with the fixed eight iterations.
        fn eight(p: Vector3<f64>) -> GeoPoint {
            let lon = p.y.atan2(p.x);
            let r = (p.x * p.x + p.y * p.y).sqrt();
            let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
            let mut alt = 0.0;
            for _ in 0..8 {
                let sl = lat.sin();
                let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
                alt = r / lat.cos() - n;
                lat = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + alt)));
            }
            GeoPoint {
                lat_deg: lat.to_degrees(),
                lon_deg: lon.to_degrees(),
                alt_m: alt,
            }
        }
        for home in [
            GeoPoint::new(47.397742, 8.545594, 488.0),
            GeoPoint::new(-33.9, 151.2, 20.0),
            GeoPoint::new(0.1, -0.1, 0.0),
            GeoPoint::new(78.2, 15.6, 1500.0),
        ] {
            let frame = LocalFrame::new(home);
            for k in 0..400 {
                let f = k as f64;
                let ned = Vector3::new(
                    (f * 37.1) % 3000.0 - 1500.0,
                    (f * 53.7) % 3000.0 - 1500.0,
                    -(f * 1.9) % 400.0,
                );
                let ecef = frame.home_ecef + frame.r_ned_ecef.transpose() * ned;
                let (a, b) = (GeoPoint::from_ecef(ecef), eight(ecef));
                assert_eq!(a.lat_deg.to_bits(), b.lat_deg.to_bits(), "{ned:?}");
                assert_eq!(a.lon_deg.to_bits(), b.lon_deg.to_bits(), "{ned:?}");
                assert_eq!(a.alt_m.to_bits(), b.alt_m.to_bits(), "{ned:?}");
            }
        }
    }

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let frame = LocalFrame::new(GeoPoint::new(45.0, 0.0, 0.0));
        let ned = frame.to_ned(GeoPoint::new(46.0, 0.0, 0.0));
        // Meridian arc between 45 and 46 deg on WGS84: 111_141 m; the chord is ~1.4 m shorter
        // and dips "down" by ~970 m below the home tangent plane (earth curvature).
        assert!((ned.norm() - 111_139.7).abs() < 2.0, "{ned:?}");
        assert!(ned.y.abs() < 1e-6);
        assert!((ned.z - 970.0).abs() < 5.0, "{ned:?}");
    }

    #[test]
    fn mavlink_units_round_trip() {
        for deg in [-179.9999999, -47.3977419, 0.0, 8.5455938, 90.0] {
            assert!((units::e7_to_deg(units::deg_to_e7(deg)) - deg).abs() <= 0.5e-7);
        }
        for m in [-1000.123, 0.0, 488.0005, 2_000_000.0] {
            assert!((units::mm_to_m(units::m_to_mm(m)) - m).abs() <= 0.5e-3 + 1e-9);
        }
        for v in [-12.34, 0.0, 3.005, 300.0] {
            assert!((units::cm_s_to_m_s(units::m_s_to_cm_s(v)) - v).abs() <= 0.005 + 1e-12);
        }
        assert_eq!(units::m_s_to_cm_s(1e6), i16::MAX);
        assert_eq!(
            units::rad_to_cdeg_heading(-std::f64::consts::FRAC_PI_2),
            27000
        );
        assert_eq!(units::rad_to_cdeg_heading(2.0 * std::f64::consts::PI), 0);
        let r = units::cdeg_to_rad(units::rad_to_cdeg_heading(1.0));
        assert!((r - 1.0).abs() < 0.0001);
    }
}
