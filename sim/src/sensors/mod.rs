//! Sensor models. Each takes the truth and its own seeded RNG and returns a measurement; noise
//! parameters are explicit, and every random stream is derived from the run seed and a fixed
//! stream id, so adding a sensor never changes the others' noise.

pub mod baro;
pub mod battery;
pub mod gps;
pub mod imu;
pub mod mag;
pub mod radio;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub use baro::{Baro, BaroParams, BaroSample};
pub use battery::Battery;
pub use gps::{FixType, Gps, GpsParams, GpsSolution};
pub use imu::{Imu, ImuParams, ImuSample};
pub use mag::{Mag, MagParams, MagSample};
pub use radio::{Radio, RadioParams, RssReading};

/// Stream ids for [`stream_rng`].
pub mod streams {
    pub const IMU: u64 = 1;
    pub const BARO: u64 = 2;
    pub const MAG: u64 = 3;
    pub const GPS: u64 = 4;
    pub const RADIO: u64 = 5;
    pub const WIND: u64 = 6;
    pub const FAULTS: u64 = 7;
}

/// The RNG for one stream of one run.
pub fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// A standard normal draw (rand_distr's ziggurat). Inlined: the IMU alone draws twelve per
/// sample, and the call was a sixth of the draw's cost.
#[inline]
pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// First-order Gauss-Markov process with stationary standard deviation `sigma` and time
/// constant `tau_s`: x' = rho x + sigma sqrt(1 - rho^2) n, rho = exp(-dt/tau). Exact
/// discretisation, so the stationary variance is sigma^2 at any step size.
#[derive(Debug, Clone, Copy, Default)]
pub struct GaussMarkov {
    pub value: f64,
}

impl GaussMarkov {
    pub fn start(rng: &mut ChaCha8Rng, sigma: f64) -> Self {
        Self {
            value: sigma * gauss(rng),
        }
    }
    pub fn step(&mut self, rng: &mut ChaCha8Rng, sigma: f64, tau_s: f64, dt_s: f64) -> f64 {
        let rho = if tau_s > 0.0 {
            (-dt_s / tau_s).exp()
        } else {
            0.0
        };
        self.value = rho * self.value + sigma * (1.0 - rho * rho).sqrt() * gauss(rng);
        self.value
    }
}
