//! Synthetic RSS readings from the paper's model, eq. (4), for tests and benchmarks: the caller
//! passes the truth and a seeded RNG, and gets readings back.

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use super::rss::{Gbs, PathLoss, RssEpoch, RssReading};

/// `n` GBSs evenly spaced on a ring of `radius_m` around `centre_ne_m`, on the ground, all with the
/// same path-loss model; ids 1..=n, the first due north of the centre.
pub fn ring(n: usize, radius_m: f64, centre_ne_m: Vector2<f64>, path_loss: PathLoss) -> Vec<Gbs> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            Gbs {
                id: k as u8 + 1,
                pos_ned_m: Vector3::new(
                    centre_ne_m.x + radius_m * a.cos(),
                    centre_ne_m.y + radius_m * a.sin(),
                    0.0,
                ),
                path_loss,
            }
        })
        .collect()
}

/// One epoch of readings at the UAV position `pos_ned_m`: `P_k = P0 - 10 alpha log10 d_k + e_k` with
/// `e_k ~ N(0, sigma_db^2)` independent (eq. (4)). `sigma_db = 0` gives the noise-free readings.
pub fn epoch<R: Rng + ?Sized>(
    gbs: &[Gbs],
    pos_ned_m: &Vector3<f64>,
    sigma_db: f64,
    rng: &mut R,
) -> RssEpoch {
    let noise = Normal::new(0.0, sigma_db.max(0.0)).ok();
    let readings = gbs
        .iter()
        .map(|g| {
            let e = match (&noise, sigma_db > 0.0) {
                (Some(n), true) => n.sample(rng),
                _ => 0.0,
            };
            RssReading {
                gbs: *g,
                rss_dbm: g.mean_rss_dbm(pos_ned_m) + e,
                // A noise-free epoch still needs a positive sigma for the weights and covariances.
                sigma_db: if sigma_db > 0.0 { sigma_db } else { 1.0 },
            }
        })
        .collect();
    RssEpoch {
        readings,
        uav_down_m: pos_ned_m.z,
    }
}
