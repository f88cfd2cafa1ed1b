//! Velocity consistency: the displacement the GPS reports against the displacement the IMU
//! propagation predicts. Catches a frozen fix (PX4's `stuck` failure, the paper's delay attack
//! r(t) = r~(t0)) while the vehicle moves.
//!
//! Two criteria, both on the horizontal displacement between fixes:
//! - *stuck*: the fix repeats (to `repeat_tol_m`) for `min_repeats` consecutive fixes while the
//!   IMU-propagated displacement over those intervals exceeds `min_motion_sigma` standard
//!   deviations and `min_motion_m`. A live receiver with 0.3 m of white noise never repeats to the
//!   millimetre; a moving vehicle never stands still to it either.
//! - *window*: over the last `window_s`, `r = dp_gps - dp_imu` against its covariance
//!   (receiver white noise at both ends, the receiver's slow error over the window, the
//!   propagation's own spread), tested as chi-square with 2 dof at `p_false_alarm`. This one also
//!   catches a freeze disguised by added noise.

use std::collections::VecDeque;

use nalgebra::Vector2;

use super::stats::chi2_threshold;
use super::{Alarm, AlarmKind};

/// Settings of [`FreezeTest`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreezeParams {
    /// Two fixes closer than this are "the same fix", m. Default 1e-3.
    pub repeat_tol_m: f64,
    /// Consecutive repeats needed. Default 2.
    pub min_repeats: usize,
    /// IMU displacement needed, in its standard deviations. Default 5.
    pub min_motion_sigma: f64,
    /// IMU displacement needed, m. Default 0.2.
    pub min_motion_m: f64,
    /// Window of the displacement test, s. Default 1.0.
    pub window_s: f64,
    /// Receiver white noise per axis, m. Default 0.3.
    pub gps_white_m: f64,
    /// Receiver slow error: sigma (m) and correlation time (s). Defaults 1.5, 30.
    pub gps_gm_sigma_m: f64,
    pub gps_gm_tau_s: f64,
    /// Per-test false-alarm probability of the window test. Default 1e-9.
    pub p_false_alarm: f64,
}

impl Default for FreezeParams {
    fn default() -> Self {
        Self {
            repeat_tol_m: 1e-3,
            min_repeats: 2,
            min_motion_sigma: 5.0,
            min_motion_m: 0.2,
            window_s: 1.0,
            gps_white_m: 0.3,
            gps_gm_sigma_m: 1.5,
            gps_gm_tau_s: 30.0,
            p_false_alarm: 1e-9,
        }
    }
}

/// The test. `&mut`: it keeps the recent fixes and the IMU displacement since each.
#[derive(Debug, Clone, PartialEq)]
pub struct FreezeTest {
    /// Settings.
    pub params: FreezeParams,
    /// (t, GPS horizontal position, IMU displacement since the previous fix, its variance per axis).
    history: VecDeque<(f64, Vector2<f64>, Vector2<f64>, f64)>,
    repeats: usize,
    repeat_start_s: f64,
    repeat_disp: Vector2<f64>,
    repeat_var: f64,
    /// The chi-square threshold and the false-alarm probability it is for (a root search,
    /// done again only when `params.p_false_alarm` changes).
    threshold: Option<(f64, f64)>,
}

impl FreezeTest {
    /// A test with the given settings.
    pub fn new(params: FreezeParams) -> Self {
        Self {
            params,
            history: VecDeque::new(),
            repeats: 0,
            repeat_start_s: 0.0,
            repeat_disp: Vector2::zeros(),
            repeat_var: 0.0,
            threshold: None,
        }
    }

    /// One fix: its time and horizontal position, the IMU-propagated horizontal displacement since
    /// the previous fix (m), and that displacement's variance per axis (m^2).
    pub fn update(
        &mut self,
        t_s: f64,
        gps_ne_m: Vector2<f64>,
        imu_disp_ne_m: Vector2<f64>,
        imu_disp_var_m2: f64,
    ) -> Option<Alarm> {
        let p = self.params;
        let prev = self.history.back().copied();
        self.history
            .push_back((t_s, gps_ne_m, imu_disp_ne_m, imu_disp_var_m2.max(0.0)));
        while self
            .history
            .front()
            .is_some_and(|h| t_s - h.0 > p.window_s + 1e-9)
        {
            self.history.pop_front();
        }
        let (t_prev, pos_prev) = match prev {
            Some((t, pos, _, _)) => (t, pos),
            None => return None,
        };
        // Stuck criterion.
        if (gps_ne_m - pos_prev).norm() <= p.repeat_tol_m {
            if self.repeats == 0 {
                self.repeat_start_s = t_prev;
                self.repeat_disp = Vector2::zeros();
                self.repeat_var = 0.0;
            }
            self.repeats += 1;
            self.repeat_disp += imu_disp_ne_m;
            self.repeat_var += imu_disp_var_m2.max(0.0);
            let moved = self.repeat_disp.norm();
            let sigma = self.repeat_var.sqrt();
            let need = p.min_motion_m.max(p.min_motion_sigma * sigma);
            if self.repeats >= p.min_repeats && moved > need {
                return Some(Alarm {
                    kind: AlarmKind::Freeze,
                    t_detect_s: t_s,
                    t_onset_est_s: self.repeat_start_s,
                    statistic: moved / sigma.max(1e-9),
                    threshold: need / sigma.max(1e-9),
                });
            }
        } else {
            self.repeats = 0;
        }
        // Window criterion.
        let first = self.history.front().copied()?;
        let span = t_s - first.0;
        if span < 0.5 * p.window_s {
            return None;
        }
        let dp_gps = gps_ne_m - first.1;
        let (dp_imu, var_imu) = self
            .history
            .iter()
            .skip(1)
            .fold((Vector2::zeros(), 0.0), |(d, v), h| (d + h.2, v + h.3));
        let rho = (-span / p.gps_gm_tau_s.max(1e-6)).exp();
        let var =
            2.0 * p.gps_white_m.powi(2) + 2.0 * p.gps_gm_sigma_m.powi(2) * (1.0 - rho) + var_imu;
        let r = dp_gps - dp_imu;
        let nis = r.norm_squared() / var.max(1e-12);
        let threshold = match self.threshold {
            Some((p_fa, t)) if p_fa == p.p_false_alarm => t,
            _ => {
                let t = chi2_threshold(p.p_false_alarm, 2);
                self.threshold = Some((p.p_false_alarm, t));
                t
            }
        };
        (nis > threshold).then_some(Alarm {
            kind: AlarmKind::Freeze,
            t_detect_s: t_s,
            t_onset_est_s: first.0,
            statistic: nis,
            threshold,
        })
    }
}
