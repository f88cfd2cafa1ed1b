//! The autopilot's state estimator, with PX4 EKF2 semantics where they matter for GPS faults:
//! a GPS innovation gate (`EKF2_GPS_P_GATE`, `EKF2_GPS_V_GATE`), dead reckoning on the IMU
//! while GPS is rejected or absent, a reset to GPS after it has been rejected for
//! `EKF2_GPS_RST_TO`, loss of horizontal validity after `EKF2_NOAID_TOUT` without aiding,
//! delayed fusion at `EKF2_GPS_DELAY`, and a switchable source: GPS (`EKF2_GPS_CTRL`) and/or an
//! external position (`EKF2_EV_CTRL`, fed by ODOMETRY / VISION_POSITION_ESTIMATE).
//!
//! Structure: a complementary (Mahony) attitude filter on gyro, accelerometer and compass,
//! whose accelerometer reference is compensated by the translational filter's acceleration;
//! and three decoupled Kalman filters, one per NED axis, with states [position, velocity,
//! accelerometer bias] driven by the IMU's specific force rotated into NED. The axes decouple
//! exactly because every measurement (GPS position and velocity, baro, vision) is per axis.

use std::collections::VecDeque;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::dynamics::GRAVITY_M_S2;
use crate::params::EstimatorParams;
use crate::sensors::{BaroSample, GpsSolution, ImuSample, MagSample};
use crate::time::SimTime;

/// Something worth reporting (STATUSTEXT in the MAVLink layer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EstimatorEvent {
    GpsRejected,
    GpsResumed,
    /// Position reset to GPS after prolonged rejection; the jump (NED, m).
    GpsReset {
        jump_ne_m: [f64; 2],
    },
    HorizontalAidingLost,
    HorizontalAidingRegained,
}

#[derive(Debug, Clone, Copy)]
struct AxisKf {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl AxisKf {
    fn new(pos: f64, vel: f64, var_pos: f64, var_vel: f64) -> Self {
        Self {
            x: Vector3::new(pos, vel, 0.0),
            p: Matrix3::from_diagonal(&Vector3::new(var_pos, var_vel, 0.2f64.powi(2))),
        }
    }

    /// `P = F P F^T + g g^T var_acc` with `F = [[1, dt, -dt^2/2], [0, 1, -dt], [0, 0, 1]]`
    /// and `g = [dt^2/2, dt, 0]`, written out: nalgebra's `f * p * f.transpose()` summed the
    /// same products in the same order (`((F_i0 P_0j) + F_i1 P_1j) + F_i2 P_2j`), so this is
    /// the same bits, without the multiplications by F's zeros and ones (it runs on every
    /// IMU sample, three axes; the dense products were ~1/4 of the estimator's time).
    fn predict(&mut self, acc: f64, dt: f64, var_acc: f64, var_bias_rate: f64) {
        let a = acc - self.x.z;
        self.x.x += self.x.y * dt + 0.5 * a * dt * dt;
        self.x.y += a * dt;
        let f02 = -0.5 * dt * dt;
        let f12 = -dt;
        let p = &self.p;
        // M = F P, by rows (row 2 of F is e_z: M_2j = P_2j).
        let mut m = Matrix3::zeros();
        for j in 0..3 {
            m[(0, j)] = f02 * p[(2, j)] + (dt * p[(1, j)] + p[(0, j)]);
            m[(1, j)] = f12 * p[(2, j)] + p[(1, j)];
            m[(2, j)] = p[(2, j)];
        }
        // P = M F^T + g g^T var_acc (g_2 = 0).
        let g = [0.5 * dt * dt, dt];
        let mut out = Matrix3::zeros();
        for i in 0..3 {
            let c0 = f02 * m[(i, 2)] + (dt * m[(i, 1)] + m[(i, 0)]);
            let c1 = f12 * m[(i, 2)] + m[(i, 1)];
            let c2 = m[(i, 2)];
            if i < 2 {
                out[(i, 0)] = c0 + g[i] * g[0] * var_acc;
                out[(i, 1)] = c1 + g[i] * g[1] * var_acc;
            } else {
                out[(i, 0)] = c0;
                out[(i, 1)] = c1;
            }
            out[(i, 2)] = c2;
        }
        self.p = out;
        self.p[(2, 2)] += var_bias_rate * dt;
    }

    /// Innovation variance of state `i` with noise `r`.
    fn s(&self, i: usize, r: f64) -> f64 {
        self.p[(i, i)] + r
    }

    /// Resets the velocity to `vel` with variance `var`, uncorrelated with the rest.
    fn reset_velocity(&mut self, vel: f64, var: f64) {
        self.x.y = vel;
        for j in [0, 2] {
            self.p[(1, j)] = 0.0;
            self.p[(j, 1)] = 0.0;
        }
        self.p[(1, 1)] = var;
    }

    /// Scalar update of state `i` with innovation `nu` and noise variance `r`.
    fn update(&mut self, i: usize, nu: f64, r: f64) {
        let s = self.s(i, r);
        let k = self.p.column(i) / s;
        self.x += k * nu;
        let kh = Matrix3::from_columns(&[
            if i == 0 { k } else { Vector3::zeros() },
            if i == 1 { k } else { Vector3::zeros() },
            if i == 2 { k } else { Vector3::zeros() },
        ]);
        self.p = (Matrix3::identity() - kh) * self.p;
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

/// The estimate the controllers fly on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    pub acc_ned_m_s2: Vector3<f64>,
    pub q_nb: UnitQuaternion<f64>,
    /// Bias-corrected body rate (rad/s).
    pub omega_b_rad_s: Vector3<f64>,
    /// Estimated gyro bias (rad/s).
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Horizontal position is aided (GPS or vision within `EKF2_NOAID_TOUT`).
    pub hpos_valid: bool,
    /// Position standard deviation (m), horizontal and vertical.
    pub pos_sd_h_m: f64,
    pub pos_sd_v_m: f64,
}

/// GPS fusion status, for SYS_STATUS and the logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GpsStatus {
    pub last_fix: Option<SimTime>,
    pub last_hpos_fused: Option<SimTime>,
    pub hpos_rejected: bool,
    /// Largest horizontal-position test ratio of the last fix (innovation^2 / (gate^2 S)).
    pub hpos_test_ratio: f64,
    pub resets: u32,
    /// Last GPS height fused.
    pub last_hgt_fused: Option<SimTime>,
}

/// Process noise of the GPS height bias, m/s/sqrt(Hz): PX4 EKF2's `gps_hgt_bias_nsd` default.
const GPS_HGT_BIAS_NSD: f64 = 0.13;
/// Innovation gate of the GPS height bias, SD (PX4's bias estimators' default).
const GPS_HGT_BIAS_GATE_SD: f64 = 3.0;
/// Offset detection (PX4's `BiasEstimator`): the bias's process noise is boosted this much
/// while the low-passed signed test ratio exceeds `GPS_HGT_OFFSET_RATIO` or the innovation
/// has kept one sign for `GPS_HGT_SIGN_S`; the low-pass time constant is `GPS_HGT_LPF_S`.
const GPS_HGT_BOOST: f64 = 1000.0;
const GPS_HGT_OFFSET_RATIO: f64 = 0.2;
const GPS_HGT_SIGN_S: f64 = 10.0;
const GPS_HGT_LPF_S: f64 = 10.0;
/// GPS height fusion stops after this long without a fix (a dropout, `EKF2_GPS_CTRL` bit 1
/// off) or with every fix rejected (EKF2's `hgt_fusion_timeout_max`, 5 s); its restart
/// starts the bias afresh from the fix, as EKF2's does.
const GPS_HGT_GAP_S: f64 = 1.0;
const GPS_HGT_REJECT_S: f64 = 5.0;

/// The offset of GPS height from the height reference (the baro, PX4's default
/// `EKF2_HGT_REF`), kept as PX4 EKF2's `HeightBiasEstimator` keeps it for a height source that
/// is not the reference: a random walk observed by each fix's height minus the estimate's
/// (delayed) height, gated, its variance capped at the fix's, its process noise boosted while
/// the innovations say the bias has moved. GPS height is fused with it subtracted and its
/// variance added, so a GPS altitude error that is there from the first fix (the receiver's
/// slow error, a fault injected before take-off) does not lift the height estimate off the
/// ground, and a step in flight goes into the bias within seconds instead of the height.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeightBias {
    /// GPS down minus the estimate's down, m.
    bias_m: f64,
    var_m2: f64,
    /// The last fix seen, and the last one both the bias and the height filter took.
    last: SimTime,
    last_fused: SimTime,
    /// Low-passed signed test ratio, and how long the innovation has not been positive /
    /// not been negative (s).
    ratio_lp: f64,
    since_positive_s: f64,
    since_negative_s: f64,
}

impl HeightBias {
    /// Starts at the offset `z_m` (GPS down minus the estimate's) with the fix's variance.
    fn new(z_m: f64, var_m2: f64, time: SimTime) -> Self {
        Self {
            bias_m: z_m,
            var_m2,
            last: time,
            last_fused: time,
            ratio_lp: 0.0,
            since_positive_s: 0.0,
            since_negative_s: 0.0,
        }
    }

    /// Whether GPS height fusion has stopped by `time` (no fix for a while, or every fix
    /// rejected): the next fix restarts it with a new bias.
    fn stopped(&self, time: SimTime) -> bool {
        let t = time.as_secs_f64();
        t - self.last.as_secs_f64() > GPS_HGT_GAP_S
            || t - self.last_fused.as_secs_f64() > GPS_HGT_REJECT_S
    }

    fn offset_detected(&self) -> bool {
        self.ratio_lp.abs() > GPS_HGT_OFFSET_RATIO
            || self.since_positive_s > GPS_HGT_SIGN_S
            || self.since_negative_s > GPS_HGT_SIGN_S
    }

    /// One fix: `z_m` = GPS down minus the estimate's, `obs_var_m2` its variance (the fix's
    /// plus the estimate's), `meas_var_m2` the fix's alone (the bias's variance is capped at it).
    /// Returns whether the bias's gate took it.
    fn fuse(&mut self, z_m: f64, obs_var_m2: f64, meas_var_m2: f64, time: SimTime) -> bool {
        let dt_s = (time.as_secs_f64() - self.last.as_secs_f64()).max(0.0);
        self.last = time;
        let boost = if self.offset_detected() {
            GPS_HGT_BOOST
        } else {
            1.0
        };
        self.var_m2 = (self.var_m2 + GPS_HGT_BIAS_NSD.powi(2) * dt_s * boost).min(meas_var_m2);
        let nu = z_m - self.bias_m;
        let s = self.var_m2 + obs_var_m2;
        let ratio = nu * nu / (GPS_HGT_BIAS_GATE_SD.powi(2) * s);
        let taken = ratio <= 1.0;
        if taken {
            let k = self.var_m2 / s;
            self.bias_m += k * nu;
            self.var_m2 *= 1.0 - k;
        }
        let alpha = dt_s / (dt_s + GPS_HGT_LPF_S);
        self.ratio_lp += (nu.signum() * ratio.min(1.0) - self.ratio_lp) * alpha;
        self.since_positive_s = if nu > 0.0 {
            0.0
        } else {
            self.since_positive_s + dt_s
        };
        self.since_negative_s = if nu < 0.0 {
            0.0
        } else {
            self.since_negative_s + dt_s
        };
        taken
    }
}

#[derive(Debug, Clone)]
pub struct Estimator {
    kf: [AxisKf; 3],
    q: UnitQuaternion<f64>,
    gyro_bias: Vector3<f64>,
    omega: Vector3<f64>,
    acc_lp: Vector3<f64>,
    /// Low-passed velocity corrections of the aiding (m/s^2, NED): the reference for the
    /// accelerometer tilt correction.
    acc_ref: Vector3<f64>,
    prev_vel: Vector3<f64>,
    history: VecDeque<(SimTime, [Vector3<f64>; 3])>,
    initialised_att: bool,
    initialised_pos: bool,
    now: SimTime,
    gps: GpsStatus,
    hpos_rejected_since: Option<SimTime>,
    last_h_aiding: Option<SimTime>,
    /// Start-up gyro calibration in progress: sum, count and duration (s) of still samples.
    gyro_cal: Option<(Vector3<f64>, u32, f64)>,
    /// Last GPS or external velocity fusion: the aiding that makes the tilt observable.
    last_vel_aiding: Option<SimTime>,
    /// Last external velocity fused, and since when each axis's has been rejected.
    last_ev_vel: Option<SimTime>,
    ev_vel_rejected_since: [Option<SimTime>; 3],
    hpos_valid: bool,
    events: VecDeque<EstimatorEvent>,
    /// The last baro altitude (m, up): the height reference, which the height starts from.
    last_baro_alt_m: Option<f64>,
    /// GPS height's offset from the reference, from the first fix fused for height.
    gps_hgt_bias: Option<HeightBias>,
}

const HISTORY_S: f64 = 0.5;
/// An external velocity rejected this long, as the only velocity source, is reset to (us).
const EV_VEL_RESET_US: u64 = 1_000_000;
/// Still time averaged by the start-up gyro calibration (s): a duration rather than a sample
/// count, so the calibration takes as long at any IMU rate (it was 1000 samples, 2 s at 500 Hz).
const GYRO_CAL_S: f64 = 2.0;

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Default for Estimator {
    fn default() -> Self {
        Self::new()
    }
}

impl Estimator {
    pub fn new() -> Self {
        Self {
            kf: [AxisKf::new(0.0, 0.0, 100.0, 1.0); 3],
            q: UnitQuaternion::identity(),
            gyro_bias: Vector3::zeros(),
            omega: Vector3::zeros(),
            acc_lp: Vector3::zeros(),
            acc_ref: Vector3::zeros(),
            prev_vel: Vector3::zeros(),
            history: VecDeque::new(),
            initialised_att: false,
            initialised_pos: false,
            now: SimTime::ZERO,
            gps: GpsStatus::default(),
            hpos_rejected_since: None,
            last_h_aiding: None,
            last_vel_aiding: None,
            last_ev_vel: None,
            ev_vel_rejected_since: [None; 3],
            gyro_cal: Some((Vector3::zeros(), 0, 0.0)),
            hpos_valid: false,
            events: VecDeque::new(),
            last_baro_alt_m: None,
            gps_hgt_bias: None,
        }
    }

    pub fn poll_event(&mut self) -> Option<EstimatorEvent> {
        self.events.pop_front()
    }

    pub fn gps_status(&self) -> GpsStatus {
        self.gps
    }

    /// Whether both attitude and position have been initialised.
    pub fn ready(&self) -> bool {
        self.initialised_att && self.initialised_pos
    }

    /// The velocity of [`Estimator::estimate`], without the rest of it (twice per IMU sample).
    fn vel_ned_m_s(&self) -> Vector3<f64> {
        Vector3::new(self.kf[0].x.y, self.kf[1].x.y, self.kf[2].x.y)
    }

    /// The position and horizontal validity of [`Estimator::estimate`] (for the judge, on
    /// every physics step).
    pub fn pos_ned_m(&self) -> (Vector3<f64>, bool) {
        (
            Vector3::new(self.kf[0].x.x, self.kf[1].x.x, self.kf[2].x.x),
            self.hpos_valid,
        )
    }

    /// The attitude of [`Estimator::estimate`] (for the attitude loop, on every IMU sample).
    pub fn q_nb(&self) -> UnitQuaternion<f64> {
        self.q
    }

    /// The bias-corrected body rate of [`Estimator::estimate`] (for the rate loop).
    pub fn omega_b_rad_s(&self) -> Vector3<f64> {
        self.omega
    }

    pub fn estimate(&self) -> Estimate {
        Estimate {
            pos_ned_m: self.pos_ned_m().0,
            vel_ned_m_s: self.vel_ned_m_s(),
            acc_ned_m_s2: self.acc_lp,
            q_nb: self.q,
            omega_b_rad_s: self.omega,
            gyro_bias_rad_s: self.gyro_bias,
            hpos_valid: self.hpos_valid,
            pos_sd_h_m: (0.5 * (self.kf[0].p[(0, 0)] + self.kf[1].p[(0, 0)])).sqrt(),
            pos_sd_v_m: self.kf[2].p[(0, 0)].sqrt(),
        }
    }

    /// IMU sample: attitude propagation and the translational prediction.
    pub fn on_imu(&mut self, p: &EstimatorParams, s: &ImuSample) {
        self.now = s.time;
        let dt = s.dt_s;
        if !self.initialised_att {
            // Level from the accelerometer; heading waits for the compass.
            let f = s.accel_b_m_s2;
            let roll = (-f.y).atan2(-f.z);
            let pitch = f.x.atan2((f.y * f.y + f.z * f.z).sqrt());
            self.q = UnitQuaternion::from_euler_angles(roll, pitch, self.q.euler_angles().2);
            self.initialised_att = true;
        }
        if dt <= 0.0 || dt > 0.1 {
            return;
        }
        // Start-up gyro calibration, as PX4 does at boot: while the vehicle stands still on the
        // ground, the mean gyro reading is its bias (2 s: ~1e-4 rad/s).
        if let Some((sum, n, t_s)) = self.gyro_cal.as_mut() {
            let still =
                s.gyro_b_rad_s.norm() < 0.05 && (s.accel_b_m_s2.norm() - GRAVITY_M_S2).abs() < 0.3;
            if still {
                *sum += s.gyro_b_rad_s;
                *n += 1;
                *t_s += dt;
                // Half a sample of slack: the sum of dt's is not exactly GYRO_CAL_S.
                if *t_s >= GYRO_CAL_S - 0.5 * dt {
                    self.gyro_bias = *sum / *n as f64;
                    self.gyro_cal = None;
                }
            } else {
                self.gyro_cal = None; // moved: fall back to the in-flight estimate
            }
        }
        // Velocity change since the end of the last prediction: the aiding corrections alone.
        // Low-passed, they are the error of the IMU-derived acceleration, i.e. what a tilt
        // error causes.
        let vel = self.vel_ned_m_s();
        let corr_rate = (vel - self.prev_vel) / dt;
        let beta = dt / (dt + 0.5);
        self.acc_ref += (corr_rate - self.acc_ref) * beta;
        // A tilt error of ~6 degrees at most: larger corrections are resets or faults, not
        // attitude errors, and must not tilt the estimate further.
        let n = self.acc_ref.norm();
        if n > 1.0 {
            self.acc_ref /= n;
        }

        // Mahony correction: the measured specific force against the one expected from the
        // IMU-derived acceleration plus the aiding correction. The f_b parts cancel exactly,
        // so manoeuvres do not pull the attitude; only the aiding does.
        let f_meas = s.accel_b_m_s2;
        let bias = Vector3::new(self.kf[0].x.z, self.kf[1].x.z, self.kf[2].x.z);
        // Without velocity aiding the tilt is not observable (a multicopter's accelerometer
        // cannot tell a tilt from an acceleration), so the attitude runs on the gyro alone,
        // with the bias learnt while aided. Assuming "unaccelerated" here would couple the
        // attitude to the velocity controller and run away; and an external position alone
        // (a companion's estimate integrated on this attitude) must not steer the tilt either:
        // that loop drifts away together (measured: hundreds of metres in a minute with it,
        // tens without). An external velocity does aid it ([`Estimator::on_external_velocity`]):
        // the companion's comes from its own INS and drag reading, not from this attitude.
        let aided = self
            .last_vel_aiding
            .is_some_and(|t| s.time.0.saturating_sub(t.0) < 1_000_000);
        let v_hat = f_meas + self.q.inverse() * (self.acc_ref - bias);
        let mut corr = Vector3::zeros();
        if aided && f_meas.norm() > 1.0 && v_hat.norm() > 1.0 {
            let e = f_meas.normalize().cross(&v_hat.normalize());
            corr += e * 0.5;
            self.gyro_bias -= e * 0.005 * dt;
        }
        self.omega = s.gyro_b_rad_s - self.gyro_bias;
        let w = self.omega + corr;
        self.q = UnitQuaternion::new_normalize(
            self.q.into_inner() * UnitQuaternion::from_scaled_axis(w * dt).into_inner(),
        );

        // Translational prediction.
        let acc_ned = self.q * s.accel_b_m_s2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let var_acc = p.acc_noise.powi(2);
        for i in 0..3 {
            self.kf[i].predict(acc_ned[i], dt, var_acc, 1e-5);
        }
        let a = acc_ned - bias;
        let alpha = dt / (dt + 0.02);
        self.acc_lp += (a - self.acc_lp) * alpha;
        self.prev_vel = self.vel_ned_m_s();

        self.history
            .push_back((s.time, [self.kf[0].x, self.kf[1].x, self.kf[2].x]));
        while self
            .history
            .front()
            .is_some_and(|(t, _)| s.time.as_secs_f64() - t.as_secs_f64() > HISTORY_S)
        {
            self.history.pop_front();
        }
        self.update_validity(p);
    }

    /// At position initialisation (a first GPS fix or external position): the height from
    /// the reference, the baro (EKF2 likewise), when it has been read; and no history, as the
    /// states before this one are not positions (the delayed fusion of the next fixes measured
    /// against them, and the GPS height bias started from the uninitialised height's zero).
    fn start_height_and_history(&mut self, p: &EstimatorParams) {
        if let Some(alt_m) = self.last_baro_alt_m {
            self.kf[2].x.x = -alt_m;
            self.kf[2].p[(0, 0)] = p.baro_noise.powi(2);
        }
        self.history.clear();
    }

    fn update_validity(&mut self, p: &EstimatorParams) {
        let valid = self
            .last_h_aiding
            .is_some_and(|t| self.now.0.saturating_sub(t.0) <= p.noaid_tout_us.max(0) as u64);
        if valid != self.hpos_valid {
            self.events.push_back(if valid {
                EstimatorEvent::HorizontalAidingRegained
            } else {
                EstimatorEvent::HorizontalAidingLost
            });
            self.hpos_valid = valid;
        }
    }

    /// The state at `t` (the newest history entry not after it), for delayed fusion.
    fn delayed_state(&self, t: SimTime) -> [Vector3<f64>; 3] {
        let mut out = [self.kf[0].x, self.kf[1].x, self.kf[2].x];
        for (ht, x) in self.history.iter().rev() {
            out = *x;
            if *ht <= t {
                break;
            }
        }
        out
    }

    pub fn on_mag(&mut self, s: &MagSample) {
        if !self.initialised_att || !self.initialised_pos {
            let (roll, pitch, _) = self.q.euler_angles();
            self.q = UnitQuaternion::from_euler_angles(roll, pitch, s.heading_rad);
            return;
        }
        let e = wrap_pi(s.heading_rad - crate::dynamics::euler_yaw_rad(&self.q));
        // Small rotation about NED z, applied on the left (world frame): gain 0.05 per sample.
        self.q = crate::dynamics::yaw_mul(0.05 * e, &self.q);
    }

    pub fn on_baro(&mut self, p: &EstimatorParams, s: &BaroSample) {
        self.last_baro_alt_m = Some(s.alt_m);
        if !self.initialised_pos {
            return;
        }
        let r = p.baro_noise.powi(2);
        let nu = -s.alt_m - self.kf[2].x.x;
        if nu * nu < 25.0 * self.kf[2].s(0, r) {
            self.kf[2].update(0, nu, r);
        }
    }

    /// A GPS solution arriving now; its measurement time is taken as now - `EKF2_GPS_DELAY`.
    pub fn on_gps(&mut self, p: &EstimatorParams, s: &GpsSolution) {
        self.gps.last_fix = Some(s.time);
        if !self.initialised_pos {
            if p.gps_ctrl & 1 != 0 {
                for i in 0..3 {
                    self.kf[i] = AxisKf::new(
                        s.pos_ned_m[i],
                        s.vel_ned_m_s[i],
                        s.eph_m.max(p.gps_p_noise).powi(2),
                        0.25,
                    );
                }
                self.start_height_and_history(p);
                self.prev_vel = s.vel_ned_m_s;
                self.initialised_pos = true;
                self.last_h_aiding = Some(s.time);
                self.gps.last_hpos_fused = Some(s.time);
            }
            return;
        }
        let t_meas = SimTime(
            s.time
                .0
                .saturating_sub((p.gps_delay_ms.max(0.0) * 1e3) as u64),
        );
        let x_del = self.delayed_state(t_meas);
        if p.gps_ctrl & 4 != 0 {
            let r = s.s_acc_m_s.max(p.gps_v_noise).powi(2);
            let nus: Vec<f64> = (0..3).map(|i| s.vel_ned_m_s[i] - x_del[i].y).collect();
            let ratio = (0..3)
                .map(|i| nus[i] * nus[i] / (p.gps_v_gate.powi(2) * self.kf[i].s(1, r)))
                .fold(0.0, f64::max);
            if ratio <= 1.0 {
                for i in 0..3 {
                    self.kf[i].update(1, nus[i], r);
                }
                self.last_h_aiding = Some(s.time);
                self.last_vel_aiding = Some(s.time);
            }
        }
        if p.gps_ctrl & 1 != 0 {
            let r = s.eph_m.max(p.gps_p_noise).powi(2);
            let nu = [s.pos_ned_m.x - x_del[0].x, s.pos_ned_m.y - x_del[1].x];
            let ratio = (0..2)
                .map(|i| nu[i] * nu[i] / (p.gps_p_gate.powi(2) * self.kf[i].s(0, r)))
                .fold(0.0, f64::max);
            self.gps.hpos_test_ratio = ratio;
            if ratio <= 1.0 {
                for (i, nu_i) in nu.iter().enumerate() {
                    self.kf[i].update(0, *nu_i, r);
                }
                if self.gps.hpos_rejected {
                    self.events.push_back(EstimatorEvent::GpsResumed);
                }
                self.gps.hpos_rejected = false;
                self.hpos_rejected_since = None;
                self.gps.last_hpos_fused = Some(s.time);
                self.last_h_aiding = Some(s.time);
            } else {
                if !self.gps.hpos_rejected {
                    self.events.push_back(EstimatorEvent::GpsRejected);
                }
                self.gps.hpos_rejected = true;
                let since = *self.hpos_rejected_since.get_or_insert(s.time);
                // Only reset to GPS when no other source aids the horizontal position.
                let ev_aiding = p.ev_ctrl & 1 != 0
                    && self
                        .last_h_aiding
                        .is_some_and(|t| s.time.0.saturating_sub(t.0) < 1_000_000);
                if s.time.0.saturating_sub(since.0) >= p.gps_reset_tout_us.max(0) as u64
                    && !ev_aiding
                {
                    let jump = [
                        s.pos_ned_m.x - self.kf[0].x.x,
                        s.pos_ned_m.y - self.kf[1].x.x,
                    ];
                    for i in 0..2 {
                        // Reset to the fix moved forward by the motion since the measurement.
                        let moved = self.kf[i].x.x - x_del[i].x;
                        self.kf[i].x.x = s.pos_ned_m[i] + moved;
                        self.kf[i].p.fill(0.0);
                        self.kf[i].p[(0, 0)] = r;
                        self.kf[i].p[(1, 1)] = 0.25;
                        self.kf[i].p[(2, 2)] = 0.01;
                    }
                    self.history.clear();
                    self.acc_ref = Vector3::zeros();
                    self.prev_vel = Vector3::new(self.kf[0].x.y, self.kf[1].x.y, self.kf[2].x.y);
                    self.gps.resets += 1;
                    self.gps.hpos_rejected = false;
                    self.hpos_rejected_since = None;
                    self.gps.last_hpos_fused = Some(s.time);
                    self.last_h_aiding = Some(s.time);
                    self.events
                        .push_back(EstimatorEvent::GpsReset { jump_ne_m: jump });
                }
            }
        }
        if p.gps_ctrl & 2 != 0 && s.pos_ned_m.z.is_finite() {
            // Height: the fix less its bias against the baro reference; the bias is updated
            // after the innovation is formed and before the filter is (EKF2's order). A fix
            // the bias refuses counts as failing even when the height filter's wider gate
            // takes it: between the two gates (3 and 5 SD) a step would otherwise pull the
            // height for minutes with the bias frozen and the restart never due.
            let r = s.epv_m.max(p.gps_p_noise).powi(2);
            let z_m = s.pos_ned_m.z - x_del[2].x;
            let fresh = HeightBias::new(z_m, r, s.time);
            let bias = self.gps_hgt_bias.get_or_insert(fresh);
            if bias.stopped(s.time) {
                *bias = fresh;
            }
            let nu = z_m - bias.bias_m;
            let r_h = r + bias.var_m2;
            let bias_took = bias.fuse(z_m, r + self.kf[2].p[(0, 0)], r, s.time);
            if nu * nu <= p.gps_p_gate.powi(2) * self.kf[2].s(0, r_h) {
                self.kf[2].update(0, nu, r_h);
                self.gps.last_hgt_fused = Some(s.time);
                if bias_took {
                    bias.last_fused = s.time;
                }
            }
        }
        self.update_validity(p);
    }

    /// An external position (vision / companion) measured at `time` with per-axis variance.
    /// Fused when `EKF2_EV_CTRL` enables it, gated at `EKF2_EVP_GATE`. Returns whether it
    /// was fused. NaN components are skipped.
    pub fn on_external_position(
        &mut self,
        p: &EstimatorParams,
        time: SimTime,
        pos_ned_m: &Vector3<f64>,
        var_ned_m2: &Vector3<f64>,
    ) -> bool {
        if p.ev_ctrl & 3 == 0 {
            return false;
        }
        if !self.initialised_pos {
            if p.ev_ctrl & 1 != 0 && pos_ned_m.iter().all(|v| v.is_finite()) {
                for i in 0..3 {
                    self.kf[i] = AxisKf::new(
                        pos_ned_m[i],
                        0.0,
                        var_ned_m2[i].max(p.evp_noise.powi(2)),
                        1.0,
                    );
                }
                self.start_height_and_history(p);
                self.initialised_pos = true;
                self.last_h_aiding = Some(time);
                return true;
            }
            return false;
        }
        let t = if time > self.now { self.now } else { time };
        let x_del = self.delayed_state(t);
        let mut fused = false;
        let axes: &[usize] = match (p.ev_ctrl & 1 != 0, p.ev_ctrl & 2 != 0) {
            (true, true) => &[0, 1, 2],
            (true, false) => &[0, 1],
            (false, true) => &[2],
            (false, false) => &[],
        };
        for &i in axes {
            if !pos_ned_m[i].is_finite() {
                continue;
            }
            let r = if var_ned_m2[i].is_finite() {
                var_ned_m2[i].max(p.evp_noise.powi(2))
            } else {
                p.evp_noise.powi(2)
            };
            let nu = pos_ned_m[i] - x_del[i].x;
            if nu * nu <= p.evp_gate.powi(2) * self.kf[i].s(0, r) {
                self.kf[i].update(0, nu, r);
                fused |= i < 2;
            }
        }
        if fused {
            self.last_h_aiding = Some(self.now);
            self.update_validity(p);
        }
        fused
    }

    /// An external velocity (NED, m/s, with its variance), fused per axis when `EKF2_EV_CTRL`
    /// bit 2 is set (PX4's EV velocity fusion), against the state at its time, its variance
    /// floored at `EKF2_EVV_NOISE` and gated at `EKF2_EVV_GATE`. Without it the velocity comes
    /// from the IMU alone between external positions, and an unaided tilt error drives it off
    /// (the position then lags the external one). A fused one also aids the tilt, as a GPS
    /// velocity does (see [`Estimator::on_imu`]).
    pub fn on_external_velocity(
        &mut self,
        p: &EstimatorParams,
        time: SimTime,
        vel_ned_m_s: &Vector3<f64>,
        var_ned_m2_s2: &Vector3<f64>,
    ) -> bool {
        if p.ev_ctrl & 4 == 0 || !self.initialised_pos {
            return false;
        }
        let t = if time > self.now { self.now } else { time };
        let x_del = self.delayed_state(t);
        let mut fused = false;
        // As EKF2 does, reset the velocity to the EV's when its fusion starts without GPS
        // velocity, and when it has been rejected for EV_VEL_RESET_US as the only velocity
        // source (EKF2 waits up to 7 s; 1 s here): the filter's own velocity, dead-reckoned
        // through a gap, can be a metre per second off and would reject every EV after it.
        let starting = p.gps_ctrl & 4 == 0
            && self
                .last_ev_vel
                .is_none_or(|t0| self.now.0.saturating_sub(t0.0) > EV_VEL_RESET_US);
        for i in 0..3 {
            if !vel_ned_m_s[i].is_finite() {
                continue;
            }
            // EKF2's floor: the sender's variance, but never under EKF2_EVV_NOISE (a companion
            // claiming 1 cm/s made every manoeuvre's lag an outlier and the velocity ran off).
            let r = if var_ned_m2_s2[i].is_finite() {
                var_ned_m2_s2[i].max(p.evv_noise.powi(2))
            } else {
                p.evv_noise.powi(2)
            };
            let nu = vel_ned_m_s[i] - x_del[i].y;
            let stuck = p.gps_ctrl & 4 == 0
                && self.ev_vel_rejected_since[i]
                    .is_some_and(|t0| self.now.0.saturating_sub(t0.0) >= EV_VEL_RESET_US);
            if starting || stuck {
                // The delayed state's velocity becomes the EV's; the change since then is kept.
                let v_now = self.kf[i].x.y + nu;
                self.kf[i].reset_velocity(v_now, r);
                self.ev_vel_rejected_since[i] = None;
                fused = true;
            } else if nu * nu <= p.evv_gate.powi(2) * self.kf[i].s(1, r) {
                self.kf[i].update(1, nu, r);
                self.ev_vel_rejected_since[i] = None;
                fused = true;
            } else if self.ev_vel_rejected_since[i].is_none() {
                self.ev_vel_rejected_since[i] = Some(self.now);
            }
        }
        if fused {
            self.last_ev_vel = Some(self.now);
        }
        if fused {
            // A velocity from outside this filter's attitude makes the tilt observable, as GPS
            // velocity does (EKF2 fuses EV velocity into its whole state): without it the
            // attitude ran on the gyro alone for the rest of the flight (measured 0.2 deg/s,
            // 20 deg after 100 s, on a freeze at 33 s).
            self.last_vel_aiding = Some(self.now);
        }
        fused
    }
}

#[cfg(test)]
mod tests;
