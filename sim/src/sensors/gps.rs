//! GNSS receiver: position with time-correlated (Gauss-Markov) error plus white noise, Doppler
//! velocity with white noise, eph/epv, satellites and fix type, delivered after a latency.
//!
//! The output is the receiver's solution in the local NED frame (`GpsSolution`); the MAVLink
//! layer converts it to WGS84 for GPS_RAW_INT. GPS faults ([`crate::faults`]) act on this
//! output, the "r~(t)" of the paper's threat model (section 3.3).

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;

use super::{gauss, GaussMarkov};
use crate::dynamics::RigidBodyState;
use crate::time::SimTime;

/// Receiver model. Defaults: a consumer u-blox M8-class receiver (REFERENCE.md: ~2 m per axis
/// total, 5-10 Hz), 10 Hz, 100 ms latency.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsParams {
    /// Output rate (Hz). Default 10.
    pub rate_hz: f64,
    /// Latency from measurement to output (s). Default 0.1.
    pub latency_s: f64,
    /// Horizontal correlated error per axis (m, stationary 1 sigma). Default 1.5.
    pub sigma_h_m: f64,
    /// Vertical correlated error (m, 1 sigma). Default 2.5.
    pub sigma_v_m: f64,
    /// Correlation time of the position error (s). Default 30.
    pub tau_s: f64,
    /// White position noise per axis on top (m, 1 sigma). Default 0.3.
    pub white_m: f64,
    /// Velocity noise per axis (m/s, 1 sigma). Default 0.1.
    pub vel_sigma_m_s: f64,
    /// Satellites used. Default 14.
    pub satellites: u8,
}

impl Default for GpsParams {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            latency_s: 0.1,
            sigma_h_m: 1.5,
            sigma_v_m: 2.5,
            tau_s: 30.0,
            white_m: 0.3,
            vel_sigma_m_s: 0.1,
            satellites: 14,
        }
    }
}

impl GpsParams {
    pub fn ideal() -> Self {
        Self {
            sigma_h_m: 0.0,
            sigma_v_m: 0.0,
            white_m: 0.0,
            vel_sigma_m_s: 0.0,
            ..Self::default()
        }
    }
}

/// GPS fix type as MAVLink's GPS_FIX_TYPE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FixType {
    NoGps = 0,
    NoFix = 1,
    Fix2d = 2,
    Fix3d = 3,
}

/// One receiver output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSolution {
    /// When the solution was output (arrival at the autopilot).
    pub time: SimTime,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    /// Horizontal and vertical accuracy the receiver claims (m, 1 sigma).
    pub eph_m: f64,
    pub epv_m: f64,
    /// Speed accuracy (m/s).
    pub s_acc_m_s: f64,
    pub satellites: u8,
    pub fix_type: FixType,
}

#[derive(Debug, Clone)]
pub struct Gps {
    pub params: GpsParams,
    err: [GaussMarkov; 3],
    queue: VecDeque<GpsSolution>,
    rng: ChaCha8Rng,
}

impl Gps {
    pub fn new(params: GpsParams, mut rng: ChaCha8Rng) -> Self {
        let err = [
            GaussMarkov::start(&mut rng, params.sigma_h_m),
            GaussMarkov::start(&mut rng, params.sigma_h_m),
            GaussMarkov::start(&mut rng, params.sigma_v_m),
        ];
        Self {
            params,
            err,
            queue: VecDeque::new(),
            rng,
        }
    }

    /// Samples the truth now; the solution comes out of [`Gps::poll`] after the latency.
    pub fn sample(&mut self, time: SimTime, truth: &RigidBodyState, dt_s: f64) {
        let p = self.params.clone();
        let sig = [p.sigma_h_m, p.sigma_h_m, p.sigma_v_m];
        let mut e = Vector3::zeros();
        for i in 0..3 {
            e[i] = self.err[i].step(&mut self.rng, sig[i], p.tau_s, dt_s)
                + p.white_m * gauss(&mut self.rng);
        }
        let ev = Vector3::new(
            gauss(&mut self.rng),
            gauss(&mut self.rng),
            gauss(&mut self.rng),
        ) * p.vel_sigma_m_s;
        let out_time = time.plus_micros((p.latency_s.max(0.0) * 1e6).round() as u64);
        self.queue.push_back(GpsSolution {
            time: out_time,
            pos_ned_m: truth.pos_ned_m + e,
            vel_ned_m_s: truth.vel_ned_m_s + ev,
            eph_m: (p.sigma_h_m.powi(2) + p.white_m.powi(2)).sqrt().max(0.01),
            epv_m: (p.sigma_v_m.powi(2) + p.white_m.powi(2)).sqrt().max(0.01),
            s_acc_m_s: p.vel_sigma_m_s.max(0.01),
            satellites: p.satellites,
            fix_type: FixType::Fix3d,
        });
    }

    /// The next solution whose output time has come.
    pub fn poll(&mut self, now: SimTime) -> Option<GpsSolution> {
        if self.queue.front().is_some_and(|s| s.time <= now) {
            self.queue.pop_front()
        } else {
            None
        }
    }
}
