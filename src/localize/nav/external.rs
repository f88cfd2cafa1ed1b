//! The other aiding: a heading reference (strapdown mode), a velocity (a zero-velocity update
//! on the ground) and an external horizontal position fix.

use nalgebra::{DMatrix, DVector, Vector3};

use super::state::wrap_pi;
use super::{Innovation, NavFilter, IP, IV};

impl NavFilter {
    /// Fuses a heading reference (rad, e.g. the autopilot's compass-aided yaw) in the strapdown
    /// mode: `z = yaw(q) + dtheta_z` to first order in the tilt. No-op without it.
    pub fn fuse_heading(&mut self, yaw_rad: f64, sigma_rad: f64) -> Option<Innovation> {
        let ia = self.ia()?;
        let q = self.q_nb?;
        if !yaw_rad.is_finite() {
            return None;
        }
        let n = self.x.len();
        let mut h = DMatrix::zeros(1, n);
        h[(0, ia + 2)] = 1.0;
        let nu = DVector::from_element(1, wrap_pi(yaw_rad - q.euler_angles().2));
        let r = DMatrix::from_element(1, 1, sigma_rad.powi(2));
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        Some(innov)
    }

    /// Fuses a velocity measurement (NED, m/s, per-axis sigma), e.g. a zero-velocity update
    /// while the vehicle rests on the ground.
    pub fn fuse_velocity_ned(&mut self, vel_ned_m_s: &Vector3<f64>, sigma_m_s: f64) -> Innovation {
        let n = self.x.len();
        let mut h = DMatrix::zeros(3, n);
        let v = self.vel_ned_m_s();
        for k in 0..3 {
            h[(k, IV + k)] = 1.0;
        }
        let nu = DVector::from_iterator(3, (0..3).map(|k| vel_ned_m_s[k] - v[k]));
        let r = DMatrix::from_diagonal_element(3, 3, sigma_m_s.powi(2));
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        innov
    }

    /// Fuses an external horizontal position fix (e.g. a snapshot RSS [`crate::localize::Fix`]) with its
    /// covariance, m and m^2.
    pub fn fuse_position_ne(
        &mut self,
        pos_ne_m: &nalgebra::Vector2<f64>,
        cov_ne_m2: &nalgebra::Matrix2<f64>,
    ) -> Innovation {
        let n = self.x.len();
        let mut h = DMatrix::zeros(2, n);
        h[(0, IP)] = 1.0;
        h[(1, IP + 1)] = 1.0;
        let nu = DVector::from_vec(vec![pos_ne_m.x - self.x[IP], pos_ne_m.y - self.x[IP + 1]]);
        let r = DMatrix::from_fn(2, 2, |i, j| cov_ne_m2[(i, j)]);
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        innov
    }
}
