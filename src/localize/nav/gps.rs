//! GPS fusion: a fix's position (against the state a latency ago plus the receiver's slow
//! error) and velocity.

use nalgebra::{DMatrix, DVector, Vector3};

use super::state::vec3_at;
use super::{Innovation, NavFilter, IG, IP, IV};

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Arrival time, s.
    pub t_s: f64,
    /// Position, NED m.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, NED m/s, when the receiver reports it.
    pub vel_ned_m_s: Option<Vector3<f64>>,
}

impl NavFilter {
    /// The innovation of a GPS fix (position, and velocity when present), not yet fused:
    /// `z_p - (p - latency v + e_gps)`, `z_v - v`. A NaN velocity component is not measured
    /// (GPS_RAW_INT carries ground speed and course, no vertical speed) and gets no row.
    pub fn gps_innovation(&mut self, fix: &GpsFix) -> Innovation {
        // A due drag window first, with the covariance current (DragParams::interval_s).
        self.propagate_cov();
        self.close_drag_window();
        let n = self.x.len();
        // The measured velocity axes, in order, in a fixed array.
        let (mut vel_axes, mut n_vel) = ([0usize; 3], 0);
        if let Some(v) = fix.vel_ned_m_s {
            for k in (0..3).filter(|&k| v[k].is_finite()) {
                vel_axes[n_vel] = k;
                n_vel += 1;
            }
        }
        let vel_rows = &vel_axes[..n_vel];
        let rows = 3 + vel_rows.len();
        let mut h = DMatrix::zeros(rows, n);
        let mut nu = DVector::zeros(rows);
        let mut r = DMatrix::zeros(rows, rows);
        let lat = self.params.gps_latency_s;
        let pred = self.pos_ned_m() - self.vel_ned_m_s() * lat + vec3_at(&self.x, IG);
        for k in 0..3 {
            h[(k, IP + k)] = 1.0;
            h[(k, IV + k)] = -lat;
            h[(k, IG + k)] = 1.0;
            nu[k] = fix.pos_ned_m[k] - pred[k];
            r[(k, k)] = self.params.gps_white_m.powi(2);
        }
        if let Some(vz) = fix.vel_ned_m_s {
            // The velocity at the measurement time, `v - latency a` with `a` averaged over the
            // latency (a lag of 0.1 s at 2 m/s^2 is 0.2 m/s, twice the receiver's noise, and
            // would be read as a tilt error; one sample's `a` would turn a touchdown's
            // one-sample deceleration into a 35 m/s velocity).
            let v = self.vel_ned_m_s() - self.accel_avg_ned_m_s2 * lat;
            for (row, &k) in vel_rows.iter().enumerate() {
                h[(3 + row, IV + k)] = 1.0;
                nu[3 + row] = vz[k] - v[k];
                r[(3 + row, 3 + row)] = self.params.gps_vel_sigma_m_s.powi(2);
            }
        }
        self.innovation(h, nu, r)
    }

    /// Fuses a GPS fix unconditionally and returns its innovation.
    pub fn fuse_gps(&mut self, fix: &GpsFix) -> Innovation {
        let innov = self.gps_innovation(fix);
        self.fuse(&innov);
        innov
    }
}
