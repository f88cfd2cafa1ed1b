//! The IMU prediction: the state integrated over each sample (in the strapdown mode the
//! attitude too), the covariance propagation it owes, and the drag window and heading
//! reference it drives.

use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector3};

use super::rewind::BridgeError;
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

/// A gap longer than this many stream periods since the previous sample is samples lost on
/// the way ([`ImuInput::bridged`]): the stream's own intervals vary by a sample of the IMU
/// (8 and 12 ms for a 100 Hz stream of a 250 Hz IMU).
pub const IMU_GAP_PERIODS: f64 = 1.5;

/// The error of a bridged interval's mean ([`ImuInput::bridge_error`]) per unit of change
/// between the two samples around it. Measured in the SITL's default flight (100 Hz
/// HIGHRES_IMU, `rcaapf fly` seed 4695691143475415472): a sample's mean guessed as the mean of
/// its two neighbours misses by 0.27-0.36 times half their difference (RMS over the flight, the
/// roll and pitch rates, correlation 0.5-0.6), up to 0.17 rad/s in a turn. The tails are
/// heavier than that RMS: at 0.25, 3 of 400 fault-free flights at 20 % link loss (`rcaapf
/// campaign detection --kinds drift --runs 20 --fault-free-runs 100 --link-loss 0.2`) still
/// false-alarmed on the INS velocity-step test, one after a 33 deg braking pitch
/// (`fig12_no_fault`, sim seed 1281254131927943753); at 0.5 none did, and 0.2 m/s drags were
/// caught in 11 of 20 draws against 12.
pub const BRIDGE_ERROR_PER_CHANGE: f64 = 0.5;

/// Whether [`NavFilter::predict`] integrates an interval of `dt_s`: in (0, 0.1] s, plus float
/// jitter (log rows 0.1 s apart come out 0.1 + 2e-14).
pub fn integrated(dt_s: f64) -> bool {
    dt_s > 0.0 && dt_s <= 0.1 + 1e-9
}

impl ImuInput {
    /// This sample, received after `prev` on a stream with period `period_s` whose samples each
    /// report the mean over their own interval (HIGHRES_IMU as an autopilot integrates it
    /// between publications), as the inputs to integrate. When the interval since `prev` spans
    /// more than [`IMU_GAP_PERIODS`] periods, the samples between them were lost and their
    /// means with them: the span they covered, up to one period before this sample, is bridged
    /// by the mean of the two samples around it (the line through the two means at the middles
    /// of their intervals has that mean over the missing span), at their mid attitude, and
    /// this sample covers its own period only. Holding this sample over the whole gap instead
    /// misses the change of the specific force and the rate across the gap (a manoeuvre's tilt
    /// and braking), an error in velocity and attitude that the dead reckoning keeps.
    /// Otherwise (no gap, or `period_s` not positive) this sample alone, as it is.
    pub fn bridged(self, prev: &ImuInput, period_s: f64) -> (Option<ImuInput>, ImuInput) {
        let gap = period_s > 0.0 && self.dt_s > IMU_GAP_PERIODS * period_s;
        if !gap {
            return (None, self);
        }
        let bridge = ImuInput {
            t_s: self.t_s - period_s,
            dt_s: self.dt_s - period_s,
            accel_b_m_s2: 0.5 * (prev.accel_b_m_s2 + self.accel_b_m_s2),
            gyro_b_rad_s: 0.5 * (prev.gyro_b_rad_s + self.gyro_b_rad_s),
            // Half the rotation from one to the other (no slerp: it panics on opposite ones).
            q_nb: prev.q_nb
                * UnitQuaternion::from_scaled_axis(
                    (prev.q_nb.inverse() * self.q_nb).scaled_axis() * 0.5,
                ),
        };
        (
            Some(bridge),
            ImuInput {
                dt_s: period_s,
                ..self
            },
        )
    }

    /// The error of the means [`ImuInput::bridged`] gives the span between `prev` and this
    /// sample, per body axis: `per_change` (default [`BRIDGE_ERROR_PER_CHANGE`]) times the
    /// change between the two. Their own white noise is left out: it is what an interval that
    /// was not lost has too, and the filters' process noise carries it.
    pub fn bridge_error(&self, prev: &ImuInput, per_change: f64) -> BridgeError {
        BridgeError {
            gyro_b_rad_s: (self.gyro_b_rad_s - prev.gyro_b_rad_s).abs() * per_change,
            accel_b_m_s2: (self.accel_b_m_s2 - prev.accel_b_m_s2).abs() * per_change,
        }
    }
}

impl NavFilter {
    /// The interval `bridge`, bridged over lost IMU samples and predicted with guessed means
    /// ([`ImuInput::bridged`]): their error `error` (body axes, rotated to NED by the attitude)
    /// over the interval, `(sigma dt)^2`, is added to the velocity covariance and, in the
    /// strapdown mode, to the attitude error's. Non-finite input, or an interval that
    /// [`NavFilter::predict`] does not integrate, changes nothing.
    pub fn add_bridge_error(&mut self, bridge: &ImuInput, error: &BridgeError) {
        let dt_s = bridge.dt_s;
        let finite = error
            .gyro_b_rad_s
            .iter()
            .chain(error.accel_b_m_s2.iter())
            .all(|v| v.is_finite());
        if !(integrated(dt_s) && finite) {
            return;
        }
        let r = self
            .q_nb
            .unwrap_or(bridge.q_nb)
            .to_rotation_matrix()
            .into_inner();
        let cov = |sigma: &Vector3<f64>| BridgeError::ned_cov(&(sigma * dt_s), &r);
        let add = |p: &mut DMatrix<f64>, at: usize, m: &Matrix3<f64>| {
            for i in 0..3 {
                for j in 0..3 {
                    p[(at + i, at + j)] += m[(i, j)];
                }
            }
        };
        add(&mut self.p, IV, &cov(&error.accel_b_m_s2));
        if let Some(ia) = self.ia() {
            add(&mut self.p, ia, &cov(&error.gyro_b_rad_s));
        }
    }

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
        let usable = integrated(dt) && finite;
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 100 Hz stream of interval means of a specific force and rate ramping up (a braking
    /// manoeuvre: jerk 5 m/s^3, rate 2 rad/s^2), one sample in five lost at random; the
    /// velocity and the angle integrated from what arrives, against the exact integrals.
    fn integrate_lossy(bridge: bool) -> (f64, f64) {
        let (period, jerk, rate_acc) = (0.01, 5.0, 2.0);
        let mean = |t0: f64, t1: f64, slope: f64| slope * 0.5 * (t0 + t1);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut v, mut angle) = (0.0, 0.0);
        let mut prev: Option<ImuInput> = None;
        let n = 100;
        for k in 1..=n {
            let (t0, t1) = ((k - 1) as f64 * period, k as f64 * period);
            let lost = k < n && rng.random::<f64>() < 0.2;
            if lost {
                continue;
            }
            let Some(p) = prev else {
                prev = Some(ImuInput {
                    t_s: t1,
                    dt_s: period,
                    accel_b_m_s2: Vector3::new(mean(t0, t1, jerk), 0.0, 0.0),
                    gyro_b_rad_s: Vector3::new(0.0, 0.0, mean(t0, t1, rate_acc)),
                    q_nb: UnitQuaternion::identity(),
                });
                v = mean(t0, t1, jerk) * t1;
                angle = mean(t0, t1, rate_acc) * t1;
                continue;
            };
            let s = ImuInput {
                t_s: t1,
                dt_s: t1 - p.t_s,
                accel_b_m_s2: Vector3::new(mean(t0, t1, jerk), 0.0, 0.0),
                gyro_b_rad_s: Vector3::new(0.0, 0.0, mean(t0, t1, rate_acc)),
                q_nb: UnitQuaternion::identity(),
            };
            let (b, s2) = if bridge {
                s.bridged(&p, period)
            } else {
                (None, s)
            };
            for i in b.iter().chain(std::iter::once(&s2)) {
                v += i.accel_b_m_s2.x * i.dt_s;
                angle += i.gyro_b_rad_s.z * i.dt_s;
            }
            prev = Some(s);
        }
        let t = n as f64 * period;
        (
            (v - 0.5 * jerk * t * t).abs(),
            (angle - 0.5 * rate_acc * t * t).abs(),
        )
    }

    #[test]
    fn samples_lost_on_the_link_are_bridged_from_the_two_around_them() {
        let (dv_held, da_held) = integrate_lossy(false);
        let (dv, da) = integrate_lossy(true);
        // Held over the gap, the later sample adds jerk T^2 per lost sample.
        assert!(dv_held > 0.005 && da_held > 0.002, "{dv_held} {da_held}");
        // Bridged, a ramp is integrated exactly.
        assert!(dv < 1e-9 && da < 1e-9, "{dv} {da}");
    }

    #[test]
    fn a_sample_without_a_gap_is_left_as_it_is() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 3.0);
        let prev = ImuInput {
            t_s: 1.0,
            dt_s: 0.008,
            accel_b_m_s2: Vector3::new(1.0, 2.0, -9.0),
            gyro_b_rad_s: Vector3::new(0.1, 0.0, 0.3),
            q_nb: q,
        };
        // 12 ms after an 8 ms one: a 100 Hz stream of a 250 Hz IMU, nothing lost.
        let s = ImuInput {
            t_s: 1.012,
            dt_s: 0.012,
            accel_b_m_s2: Vector3::new(3.0, 0.0, -10.0),
            gyro_b_rad_s: Vector3::new(0.3, 0.2, -0.1),
            q_nb: q.inverse(),
        };
        assert_eq!(s.bridged(&prev, 0.01), (None, s));
        assert_eq!(s.bridged(&prev, 0.0), (None, s));
        // 22 ms: one lost. The bridge ends a period before the sample, at the mean values and
        // the attitude half-way.
        let late = ImuInput {
            t_s: 1.022,
            dt_s: 0.022,
            ..s
        };
        let (b, own) = late.bridged(&prev, 0.01);
        let b = b.expect("a bridge");
        assert!((b.t_s - 1.012).abs() < 1e-12 && (b.dt_s - 0.012).abs() < 1e-12);
        assert!((own.dt_s - 0.01).abs() < 1e-12 && own.t_s == late.t_s);
        assert_eq!(b.accel_b_m_s2, Vector3::new(2.0, 1.0, -9.5));
        let half = q.angle_to(&b.q_nb);
        assert!((half - 0.5 * q.angle_to(&s.q_nb)).abs() < 1e-9, "{half}");
        assert!((b.q_nb.angle_to(&s.q_nb) - half).abs() < 1e-9);
    }
}
