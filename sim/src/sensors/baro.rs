//! Barometric altimeter: altitude above home with white noise and a slow Gauss-Markov drift.

use rand_chacha::ChaCha8Rng;

use super::{gauss, GaussMarkov};
use crate::dynamics::RigidBodyState;
use crate::time::SimTime;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaroParams {
    /// Sample rate (Hz). Default 50.
    pub rate_hz: f64,
    /// White noise (m, 1 sigma). Default 0.3.
    pub noise_m: f64,
    /// Drift (m, stationary 1 sigma). Default 0.5.
    pub drift_m: f64,
    /// Drift time constant (s). Default 120.
    pub drift_tau_s: f64,
}

impl Default for BaroParams {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            noise_m: 0.3,
            drift_m: 0.5,
            drift_tau_s: 120.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    pub time: SimTime,
    /// Altitude above home (m, up positive).
    pub alt_m: f64,
}

#[derive(Debug, Clone)]
pub struct Baro {
    pub params: BaroParams,
    drift: GaussMarkov,
    rng: ChaCha8Rng,
}

impl Baro {
    pub fn new(params: BaroParams, mut rng: ChaCha8Rng) -> Self {
        let drift = GaussMarkov::start(&mut rng, params.drift_m);
        Self { params, drift, rng }
    }
    pub fn measure(&mut self, time: SimTime, truth: &RigidBodyState, dt_s: f64) -> BaroSample {
        let d = self.drift.step(
            &mut self.rng,
            self.params.drift_m,
            self.params.drift_tau_s,
            dt_s,
        );
        BaroSample {
            time,
            alt_m: -truth.pos_ned_m.z + d + self.params.noise_m * gauss(&mut self.rng),
        }
    }
}
