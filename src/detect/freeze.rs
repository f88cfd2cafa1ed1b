//! Velocity consistency: the displacement the GPS reports against the displacement the IMU
//! propagation predicts. Catches a frozen fix (PX4's `stuck` failure, the paper's delay attack
//! r(t) = r~(t0)) while the vehicle moves.
//!
//! Two criteria, on the displacement between fixes, horizontal and (with
//! [`FreezeTest::update_ned`]) vertical:
//! - *stuck*: the fix repeats (to `repeat_tol_m`) for `min_repeats` consecutive fixes while the
//!   IMU-propagated displacement over those intervals exceeds `min_motion_sigma` standard
//!   deviations and `min_motion_m`. A live receiver with 0.3 m of white noise never repeats to the
//!   millimetre; a moving vehicle never stands still to it either.
//! - *window*: over the last `window_s`, `r = dp_gps - dp_imu` against its covariance
//!   (receiver white noise at both ends, the receiver's slow error over the window, the
//!   propagation's own spread), tested as chi-square with 2 dof (3 with the vertical) at
//!   `p_false_alarm`. This one also catches a freeze disguised by added noise.
//!
//! The vertical matters while climbing or descending with little horizontal motion: a fix
//! frozen or delayed during the climb to the mission altitude repeats or lags only in altitude
//! (a 3.7 s delay at 1.5 m/s of climb steps it back by 5.5 m), which the horizontal criteria
//! cannot see; the campaigns caught such draws 4-6 s late, by the velocity-step test once the
//! vehicle set off.

use std::collections::VecDeque;

use nalgebra::{Vector2, Vector3};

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
    /// Receiver slow error, horizontal per axis, m (1 sigma, stationary). Default 1.5.
    pub gps_gm_sigma_m: f64,
    /// Receiver slow error, vertical, m (1 sigma, stationary). Default 2.5.
    pub gps_gm_sigma_v_m: f64,
    /// Correlation time of the receiver's slow error, s. Default 30.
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
            gps_gm_sigma_v_m: 2.5,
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
    history: VecDeque<Sample>,
    repeats: usize,
    repeat_start_s: f64,
    repeat_disp: Vector3<f64>,
    /// The repeat run's displacement variance per horizontal axis and vertical, and whether
    /// every sample of it repeated in altitude too.
    repeat_var: f64,
    repeat_var_v: f64,
    repeat_vertical: bool,
    /// The 3-D stuck criterion's bound (see [`FreezeTest::stuck_3d`]) and the `min_motion_sigma`
    /// it is for.
    stuck_3d_sigma: Option<(f64, f64)>,
    /// The chi-square thresholds (2 and 3 dof) and the false-alarm probability they are for (a
    /// root search, done again only when `params.p_false_alarm` changes).
    threshold: Option<(f64, [f64; 2])>,
}

/// One fix of [`FreezeTest`]'s window.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t_s: f64,
    /// GPS position (NED m; down 0 without the vertical).
    gps_ned_m: Vector3<f64>,
    /// IMU-propagated displacement since the previous fix (NED m) and its variances, per
    /// horizontal axis and vertical (m^2).
    imu_disp_ned_m: Vector3<f64>,
    var_h_m2: f64,
    var_v_m2: f64,
    /// Whether the vertical is tested.
    vertical: bool,
}

impl FreezeTest {
    /// A test with the given settings.
    pub fn new(params: FreezeParams) -> Self {
        Self {
            params,
            history: VecDeque::new(),
            repeats: 0,
            repeat_start_s: 0.0,
            repeat_disp: Vector3::zeros(),
            repeat_var: 0.0,
            repeat_var_v: 0.0,
            repeat_vertical: false,
            stuck_3d_sigma: None,
            threshold: None,
        }
    }

    /// [`FreezeTest::update_ned`] without the vertical: one fix's horizontal position, the
    /// IMU-propagated horizontal displacement since the previous fix (m) and its variance per
    /// axis (m^2).
    pub fn update(
        &mut self,
        t_s: f64,
        gps_ne_m: Vector2<f64>,
        imu_disp_ne_m: Vector2<f64>,
        imu_disp_var_m2: f64,
    ) -> Option<Alarm> {
        self.push(Sample {
            t_s,
            gps_ned_m: Vector3::new(gps_ne_m.x, gps_ne_m.y, 0.0),
            imu_disp_ned_m: Vector3::new(imu_disp_ne_m.x, imu_disp_ne_m.y, 0.0),
            var_h_m2: imu_disp_var_m2.max(0.0),
            var_v_m2: 0.0,
            vertical: false,
        })
    }

    /// One fix: its time and NED position, the IMU-propagated NED displacement since the
    /// previous fix (m), and that displacement's variance per horizontal axis and vertical
    /// (m^2). The window test then has 3 dof while every fix in it has the vertical.
    pub fn update_ned(
        &mut self,
        t_s: f64,
        gps_ned_m: Vector3<f64>,
        imu_disp_ned_m: Vector3<f64>,
        var_h_m2: f64,
        var_v_m2: f64,
    ) -> Option<Alarm> {
        self.push(Sample {
            t_s,
            gps_ned_m,
            imu_disp_ned_m,
            var_h_m2: var_h_m2.max(0.0),
            var_v_m2: var_v_m2.max(0.0),
            vertical: true,
        })
    }

    /// The stuck criterion in 3-D: the run's displacement whitened per axis, `|d_h|^2 / var_h +
    /// d_v^2 / var_v`, against the chi-square (3 dof) quantile of the same tail as
    /// `min_motion_sigma` has in 2 dof (`exp(-k^2 / 2)`: 5 sigma in 2 dof is 5.29 in 3), and the
    /// 3-D distance against `min_motion_m`. Returns (statistic, bound) in sigmas when it fires.
    fn stuck_3d(&mut self) -> Option<(f64, f64)> {
        let p = self.params;
        let k = match self.stuck_3d_sigma {
            Some((k2, k3)) if k2 == p.min_motion_sigma => k3,
            _ => {
                let tail = (-0.5 * p.min_motion_sigma * p.min_motion_sigma).exp();
                let k3 = chi2_threshold(tail, 3).sqrt();
                self.stuck_3d_sigma = Some((p.min_motion_sigma, k3));
                k3
            }
        };
        let d = self.repeat_disp;
        let z2 = (d.x * d.x + d.y * d.y) / self.repeat_var.max(1e-18)
            + d.z * d.z / self.repeat_var_v.max(1e-18);
        let z = z2.sqrt();
        (d.norm() > p.min_motion_m && z > k).then_some((z, k))
    }

    fn push(&mut self, sample: Sample) -> Option<Alarm> {
        let p = self.params;
        let t_s = sample.t_s;
        let prev = self.history.back().copied();
        self.history.push_back(sample);
        while self
            .history
            .front()
            .is_some_and(|h| t_s - h.t_s > p.window_s + 1e-9)
        {
            self.history.pop_front();
        }
        let prev = prev?;
        // Stuck criterion: the horizontal fix repeats; while the altitude repeats too (every
        // sample of the run with the vertical), the displacement it is held against is 3-D.
        let step = sample.gps_ned_m - prev.gps_ned_m;
        if step.xy().norm() <= p.repeat_tol_m {
            if self.repeats == 0 {
                self.repeat_start_s = prev.t_s;
                self.repeat_disp = Vector3::zeros();
                self.repeat_var = 0.0;
                self.repeat_var_v = 0.0;
                self.repeat_vertical = true;
            }
            self.repeats += 1;
            self.repeat_disp += sample.imu_disp_ned_m;
            self.repeat_var += sample.var_h_m2;
            self.repeat_var_v += sample.var_v_m2;
            self.repeat_vertical &= sample.vertical && step.z.abs() <= p.repeat_tol_m;
            let alarm = if self.repeat_vertical {
                self.stuck_3d()
            } else {
                // The horizontal displacement against its own bound (the first version's
                // arithmetic, term for term).
                let d = self.repeat_disp;
                let moved = Vector2::new(d.x, d.y).norm();
                let sigma = self.repeat_var.sqrt();
                let need = p.min_motion_m.max(p.min_motion_sigma * sigma);
                (moved > need).then_some((moved / sigma.max(1e-9), need / sigma.max(1e-9)))
            };
            if let Some((statistic, threshold)) = alarm.filter(|_| self.repeats >= p.min_repeats) {
                return Some(Alarm {
                    kind: AlarmKind::Freeze,
                    t_detect_s: t_s,
                    t_onset_est_s: self.repeat_start_s,
                    statistic,
                    threshold,
                });
            }
        } else {
            self.repeats = 0;
        }
        // Window criterion.
        let first = self.history.front().copied()?;
        let span = t_s - first.t_s;
        if span < 0.5 * p.window_s {
            return None;
        }
        let dp_gps = sample.gps_ned_m - first.gps_ned_m;
        let (dp_imu, var_h, var_v) = self
            .history
            .iter()
            .skip(1)
            .fold((Vector3::zeros(), 0.0, 0.0), |(d, vh, vv), h| {
                (d + h.imu_disp_ned_m, vh + h.var_h_m2, vv + h.var_v_m2)
            });
        let vertical = self.history.iter().all(|h| h.vertical);
        let rho = (-span / p.gps_gm_tau_s.max(1e-6)).exp();
        let white = 2.0 * p.gps_white_m.powi(2);
        let var_h = white + 2.0 * p.gps_gm_sigma_m.powi(2) * (1.0 - rho) + var_h;
        let r = dp_gps - dp_imu;
        let mut nis = (r.x * r.x + r.y * r.y) / var_h.max(1e-12);
        if vertical {
            let var_v = white + 2.0 * p.gps_gm_sigma_v_m.powi(2) * (1.0 - rho) + var_v;
            nis += r.z * r.z / var_v.max(1e-12);
        }
        let thresholds = match self.threshold {
            Some((p_fa, t)) if p_fa == p.p_false_alarm => t,
            _ => {
                let t = [
                    chi2_threshold(p.p_false_alarm, 2),
                    chi2_threshold(p.p_false_alarm, 3),
                ];
                self.threshold = Some((p.p_false_alarm, t));
                t
            }
        };
        let threshold = thresholds[usize::from(vertical)];
        (nis > threshold).then_some(Alarm {
            kind: AlarmKind::Freeze,
            t_detect_s: t_s,
            t_onset_est_s: first.t_s,
            statistic: nis,
            threshold,
        })
    }
}
