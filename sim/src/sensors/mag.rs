//! Compass, reduced to the heading it gives the estimator (declination already applied).

use rand_chacha::ChaCha8Rng;

use super::gauss;
use crate::dynamics::RigidBodyState;
use crate::time::SimTime;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MagParams {
    /// Sample rate (Hz). Default 50.
    pub rate_hz: f64,
    /// Heading noise (rad, 1 sigma). Default 0.02.
    pub heading_noise_rad: f64,
}

impl Default for MagParams {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            heading_noise_rad: 0.02,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    pub time: SimTime,
    pub heading_rad: f64,
}

#[derive(Debug, Clone)]
pub struct Mag {
    pub params: MagParams,
    rng: ChaCha8Rng,
}

impl Mag {
    pub fn new(params: MagParams, rng: ChaCha8Rng) -> Self {
        Self { params, rng }
    }
    pub fn measure(&mut self, time: SimTime, truth: &RigidBodyState) -> MagSample {
        let yaw = crate::dynamics::euler_yaw_rad(&truth.q_nb);
        MagSample {
            time,
            heading_rad: yaw + self.params.heading_noise_rad * gauss(&mut self.rng),
        }
    }
}
