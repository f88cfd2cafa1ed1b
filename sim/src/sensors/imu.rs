//! Accelerometer and gyroscope: white noise plus a random-walk bias (per axis, body FRD).

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;

use super::gauss;
use crate::dynamics::{RigidBodyState, GRAVITY_M_S2};
use crate::time::SimTime;

/// IMU noise model. Defaults are a consumer MEMS IMU (ICM-42688 class) sampled at 250 Hz, the
/// rate of PX4's Gazebo-classic SITL IMU; its white noise is that of the same part read at
/// 500 Hz (0.05 m/s^2 and 0.003 rad/s per sample there), i.e. the same noise density
/// (2.2e-3 m/s^2/sqrt(Hz), 1.3e-4 rad/s/sqrt(Hz)), which is what the companion's INS assumes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuParams {
    /// Sample rate (Hz). Default 250 (the rate loop runs on each gyro sample, as in PX4).
    pub rate_hz: f64,
    /// Accelerometer white noise per sample (m/s^2, 1 sigma). Default 0.0354 (0.05 sqrt(250/500):
    /// the density of 0.05 per sample at 500 Hz). Set it with `rate_hz`: the density is
    /// `accel_noise_m_s2 / sqrt(rate_hz)`.
    pub accel_noise_m_s2: f64,
    /// Gyro white noise per sample (rad/s, 1 sigma). Default 0.00212 (0.003 sqrt(250/500), as
    /// for the accelerometer).
    pub gyro_noise_rad_s: f64,
    /// Accelerometer bias random walk (m/s^2/sqrt(s)). Default 0.0002 (in-run stability of a
    /// consumer MEMS part; a bias that wanders faster could not be flown dead-reckoned at all).
    pub accel_bias_rw_m_s2_sqrt_s: f64,
    /// Gyro bias random walk (rad/s/sqrt(s)). Default 0.00002 (about 4 deg/h after an hour).
    pub gyro_bias_rw_rad_s_sqrt_s: f64,
    /// Initial accelerometer bias (m/s^2, 1 sigma per axis). Default 0.05.
    pub accel_bias_init_m_s2: f64,
    /// Initial gyro bias (rad/s, 1 sigma per axis). Default 0.002.
    pub gyro_bias_init_rad_s: f64,
}

impl Default for ImuParams {
    fn default() -> Self {
        Self {
            rate_hz: 250.0,
            accel_noise_m_s2: 0.05 * std::f64::consts::FRAC_1_SQRT_2,
            gyro_noise_rad_s: 0.003 * std::f64::consts::FRAC_1_SQRT_2,
            accel_bias_rw_m_s2_sqrt_s: 0.0002,
            gyro_bias_rw_rad_s_sqrt_s: 0.00002,
            accel_bias_init_m_s2: 0.05,
            gyro_bias_init_rad_s: 0.002,
        }
    }
}

impl ImuParams {
    /// No noise and no bias: for tests that want the ideal sensor.
    pub fn ideal() -> Self {
        Self {
            accel_noise_m_s2: 0.0,
            gyro_noise_rad_s: 0.0,
            accel_bias_rw_m_s2_sqrt_s: 0.0,
            gyro_bias_rw_rad_s_sqrt_s: 0.0,
            accel_bias_init_m_s2: 0.0,
            gyro_bias_init_rad_s: 0.0,
            ..Self::default()
        }
    }
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub time: SimTime,
    /// Specific force (m/s^2, body FRD): what an accelerometer reads (-g along z at rest).
    pub accel_b_m_s2: Vector3<f64>,
    pub gyro_b_rad_s: Vector3<f64>,
    /// Time since the previous sample (s).
    pub dt_s: f64,
}

#[derive(Debug, Clone)]
pub struct Imu {
    pub params: ImuParams,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    rng: ChaCha8Rng,
}

#[inline]
fn gvec(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * sigma
}

impl Imu {
    pub fn new(params: ImuParams, mut rng: ChaCha8Rng) -> Self {
        let accel_bias = gvec(&mut rng, params.accel_bias_init_m_s2);
        let gyro_bias = gvec(&mut rng, params.gyro_bias_init_rad_s);
        Self {
            params,
            accel_bias,
            gyro_bias,
            rng,
        }
    }

    /// Measures the truth. `dt_s` is the time since the last sample (for the bias walk).
    pub fn measure(&mut self, time: SimTime, truth: &RigidBodyState, dt_s: f64) -> ImuSample {
        let p = &self.params;
        let sq = dt_s.max(0.0).sqrt();
        // The twelve draws of a sample in one loop (one inlined ziggurat, in the order of the
        // four `gvec` calls it replaces: accelerometer walk, gyro walk, accelerometer noise,
        // gyro noise).
        let mut n = [0.0; 12];
        for v in &mut n {
            *v = gauss(&mut self.rng);
        }
        let g3 = |k: usize, sigma: f64| Vector3::new(n[k], n[k + 1], n[k + 2]) * sigma;
        self.accel_bias += g3(0, p.accel_bias_rw_m_s2_sqrt_s * sq);
        self.gyro_bias += g3(3, p.gyro_bias_rw_rad_s_sqrt_s * sq);
        let f_ned = truth.acc_ned_m_s2 - Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let f_b = truth.q_nb.inverse() * f_ned;
        let an = g3(6, p.accel_noise_m_s2);
        let gn = g3(9, p.gyro_noise_rad_s);
        ImuSample {
            time,
            accel_b_m_s2: f_b + self.accel_bias + an,
            gyro_b_rad_s: truth.gyro_rate_b_rad_s + self.gyro_bias + gn,
            dt_s,
        }
    }

    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.gyro_bias
    }

    pub fn accel_bias(&self) -> Vector3<f64> {
        self.accel_bias
    }
}
