//! The IMU prediction: the state integrated over each sample (in the strapdown mode the
//! attitude too), the covariance propagation it owes, and the drag window and heading
//! reference it drives.

use nalgebra::{UnitQuaternion, Vector3};

use super::state::vec3_at;
#[cfg(doc)]
use super::NavParams;
use super::{NavFilter, GRAVITY_M_S2, IBARO, IG, IP, IS, IV};

/// One IMU sample with the attitude to rotate it by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    /// Sample time, s.
    pub t_s: f64,
    /// Time since the previous sample, s.
    pub dt_s: f64,
    /// Specific force, body FRD, m/s^2 (`-g` along z at rest).
    pub accel_b_m_s2: Vector3<f64>,
    /// Angular rate, body FRD, rad/s (used by the strapdown mode, [`NavParams::ins`]).
    pub gyro_b_rad_s: Vector3<f64>,
    /// Body-to-NED attitude at the sample (the autopilot's): rotates the specific force, or in
    /// the strapdown mode initialises the attitude and gives the heading reference.
    pub q_nb: UnitQuaternion<f64>,
}

impl NavFilter {
    /// Prediction over one IMU sample: `a = R_nb (f_b - b_a) + g`, `p += v dt + a dt^2 / 2`,
    /// `v += a dt`, Gauss-Markov decay of the GPS error, baro drift and shadowing (the latter over
    /// the distance travelled), and `P = F P F^T + Q`. Samples with `dt_s` outside (0, 0.1] s
    /// only move the clock.
    ///
    /// In the strapdown mode the attitude is first advanced by `(w_b - b_g) dt`, and the
    /// attitude-error rows are `dtheta += -R db_g dt`, `dv += -[R f]x dtheta dt`.
    pub fn predict(&mut self, imu: &ImuInput) {
        let dt = imu.dt_s;
        let ins = self.params.ins;
        if self.q_nb.is_none() && ins.is_some() {
            self.q_nb = Some(imu.q_nb);
        }
        let finite = imu.accel_b_m_s2.iter().all(|v| v.is_finite())
            && (ins.is_none() || imu.gyro_b_rad_s.iter().all(|v| v.is_finite()));
        // 0.1 s plus float jitter (log rows 0.1 s apart come out 0.1 + 2e-14).
        let usable = dt > 0.0 && dt <= 0.1 + 1e-9 && finite;
        if !usable {
            self.t_s = imu.t_s;
            return;
        }
        let ia = self.ia();
        let q_used = match (ia, self.q_nb) {
            (Some(ia), Some(q)) => {
                let w = imu.gyro_b_rad_s - vec3_at(&self.x, ia + 3);
                let q = q * UnitQuaternion::from_scaled_axis(w * dt);
                self.q_nb = Some(q);
                q
            }
            _ => imu.q_nb,
        };
        let r = q_used.to_rotation_matrix().into_inner();
        let f_corr = imu.accel_b_m_s2 - self.accel_bias_m_s2();
        let f_ned = r * f_corr;
        let a = f_ned + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        self.last_accel_ned_m_s2 = a;
        let tau = self.params.gps_latency_s.max(1e-3);
        self.accel_avg_ned_m_s2 += (a - self.accel_avg_ned_m_s2) * (dt / tau).min(1.0);
        let v = self.vel_ned_m_s();
        let speed = v.norm();
        let new_p = self.pos_ned_m() + v * dt + a * (0.5 * dt * dt);
        let new_v = v + a * dt;
        self.x.fixed_rows_mut::<3>(IP).copy_from(&new_p);
        self.x.fixed_rows_mut::<3>(IV).copy_from(&new_v);
        let pr = &self.params;
        let rho_g = (-dt / pr.gps_gm_tau_s.max(1e-6)).exp();
        let rho_b = (-dt / pr.baro_drift_tau_s.max(1e-6)).exp();
        let rho_s = if pr.rss_corr_dist_m > 0.0 {
            (-speed * dt / pr.rss_corr_dist_m).exp()
        } else {
            0.0
        };
        for k in 0..3 {
            self.x[IG + k] *= rho_g;
        }
        self.x[IBARO] *= rho_b;
        let n_s = IS + self.gbs.len();
        for k in IS..n_s {
            self.x[k] *= rho_s;
        }
        for pk in self.los_prob.iter_mut() {
            // Forgets towards 1/2 here; fuse_rss mixes in eq. (1) at the elevation.
            if pk.is_finite() {
                *pk = 0.5 + (*pk - 0.5) * rho_s;
            }
        }
        if let (Some(id), Some(d)) = (self.idrag(), self.params.drag) {
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                self.x[g] *= rho;
            }
        }
        let pd = &mut self.pending;
        pd.n += 1;
        pd.dt_s += dt;
        pd.r_nb_dt_s += r * dt;
        pd.f_ned_dt_m_s += f_ned * dt;
        pd.dist_m += speed * dt;
        pd.last_r_nb = r;
        pd.last_f_ned_m_s2 = f_ned;
        if pd.dt_s >= self.params.cov_interval_s - 1e-9 {
            self.propagate_cov();
        }
        self.t_s = imu.t_s;
        if let Some(d) = self.params.drag.filter(|_| self.airborne) {
            self.drag_sum_b += imu.accel_b_m_s2 * dt;
            self.drag_window_s += dt;
            self.drag_r_nb = r;
            // The window closes once the covariance is current: here when it was just
            // propagated on its interval, else just before the next GPS fix or RSS epoch, or
            // right after another update ([`NavFilter::fuse_due`]), so that the drag costs no
            // propagation of its own; on its own after twice the interval.
            if self.pending.n == 0 || self.drag_window_s >= 2.0 * d.interval_s - 1e-9 {
                self.close_drag_window();
            }
        }
        if let Some(ins) = ins {
            if imu.t_s - self.last_yaw_ref_s >= ins.yaw_ref_interval_s {
                self.last_yaw_ref_s = imu.t_s;
                self.fuse_heading(imu.q_nb.euler_angles().2, ins.yaw_ref_sigma_rad);
            }
        }
    }

    /// Strapdown: moves the attitude error into the attitude (R <- Exp(dtheta) R).
    pub(super) fn fold_attitude(&mut self) {
        if let (Some(ia), Some(q)) = (self.ia(), self.q_nb) {
            let d = vec3_at(&self.x, ia);
            self.q_nb = Some(UnitQuaternion::from_scaled_axis(d) * q);
            self.x.fixed_rows_mut::<3>(ia).fill(0.0);
        }
    }
}
