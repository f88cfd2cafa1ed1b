//! Received signal strength from each ground base station (GBS).
//!
//! RSS (dBm) = P0 - 10 alpha log10(d) - L_NLOS + X, the log-distance model of the paper's eq. (4)
//! with d the 3-D distance of eq. (2), P0 and alpha per GBS. The link is LOS with the
//! probability of eq. (1) (Al-Hourani et al. 2014, elevation angle in degrees,
//! theta = (180/pi) atan(h/r)); NLOS adds `nlos_extra_db`. The shadowing X is log-normal
//! (Gaussian in dB) and spatially correlated after Gudmundson (1991): along the path,
//! X(s + ds) = rho X(s) + sqrt(1 - rho^2) sigma n with rho = exp(-ds / d_corr). The LOS state
//! is drawn from a second correlated Gaussian z thresholded at Phi(z) < P_LOS, so it has the
//! marginal probability of eq. (1) and does not flicker from sample to sample.

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;

use super::gauss;
use crate::dynamics::RigidBodyState;
use crate::time::SimTime;
use rcaapf_mav::world::Gbs;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioParams {
    /// Reading rate per GBS (Hz). Default 10.
    pub rate_hz: f64,
    /// Environment constants a, b of eq. (1). Defaults: urban, a = 9.61, b = 0.16.
    pub los_a: f64,
    pub los_b: f64,
    /// Shadowing in LOS / NLOS (dB, 1 sigma). Defaults 2.0 / 4.0.
    pub sigma_los_db: f64,
    pub sigma_nlos_db: f64,
    /// Extra NLOS attenuation (dB). Default 10.
    pub nlos_extra_db: f64,
    /// Shadowing decorrelation distance (m). Default 20.
    pub corr_dist_m: f64,
    /// Draw LOS/NLOS from eq. (1); when false every link is LOS. Default true.
    pub los_model: bool,
}

impl Default for RadioParams {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            los_a: 9.61,
            los_b: 0.16,
            sigma_los_db: 2.0,
            sigma_nlos_db: 4.0,
            nlos_extra_db: 10.0,
            corr_dist_m: 20.0,
            los_model: true,
        }
    }
}

/// One RSS reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RssReading {
    pub time: SimTime,
    pub gbs_id: u8,
    pub rss_dbm: f64,
    /// Ground truth of the link state (for logs and judging only).
    pub los: bool,
}

/// LOS probability of eq. (1) for a UAV `height_m` above the GBS antenna at horizontal
/// distance `horiz_m`.
pub fn los_probability(a: f64, b: f64, height_m: f64, horiz_m: f64) -> f64 {
    let theta_deg = height_m.atan2(horiz_m.max(1e-9)).to_degrees();
    1.0 / (1.0 + a * (-b * (theta_deg - a)).exp())
}

/// Mean RSS of eq. (4) without shadowing (dBm).
pub fn mean_rss_dbm(gbs: &Gbs, pos_ned_m: &Vector3<f64>) -> f64 {
    let d = (pos_ned_m - gbs.pos_ned_m).norm().max(1.0);
    gbs.path_loss.p0_dbm - 10.0 * gbs.path_loss.alpha * d.log10()
}

/// Standard normal CDF (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs() / std::f64::consts::SQRT_2);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-(x * x) / 2.0).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

#[derive(Debug, Clone)]
struct Link {
    shadow: f64,
    los_z: f64,
    last_pos: Option<Vector3<f64>>,
}

#[derive(Debug, Clone)]
pub struct Radio {
    pub params: RadioParams,
    pub gbs: Vec<Gbs>,
    links: Vec<Link>,
    rng: ChaCha8Rng,
}

impl Radio {
    pub fn new(params: RadioParams, gbs: Vec<Gbs>, mut rng: ChaCha8Rng) -> Self {
        let links = gbs
            .iter()
            .map(|_| Link {
                shadow: gauss(&mut rng),
                los_z: gauss(&mut rng),
                last_pos: None,
            })
            .collect();
        Self {
            params,
            gbs,
            links,
            rng,
        }
    }

    /// One reading per GBS at the vehicle's true position.
    pub fn measure(&mut self, time: SimTime, truth: &RigidBodyState, out: &mut Vec<RssReading>) {
        let p = &self.params;
        for (gbs, link) in self.gbs.iter().zip(self.links.iter_mut()) {
            let pos = truth.pos_ned_m;
            if let Some(last) = link.last_pos {
                let ds = (pos - last).norm();
                let rho = if p.corr_dist_m > 0.0 {
                    (-ds / p.corr_dist_m).exp()
                } else {
                    0.0
                };
                let k = (1.0 - rho * rho).sqrt();
                link.shadow = rho * link.shadow + k * gauss(&mut self.rng);
                link.los_z = rho * link.los_z + k * gauss(&mut self.rng);
            }
            link.last_pos = Some(pos);
            let rel = pos - gbs.pos_ned_m;
            let los = !p.los_model
                || normal_cdf(link.los_z)
                    < los_probability(p.los_a, p.los_b, -rel.z, rel.xy().norm());
            let (sigma, extra) = if los {
                (p.sigma_los_db, 0.0)
            } else {
                (p.sigma_nlos_db, p.nlos_extra_db)
            };
            out.push(RssReading {
                time,
                gbs_id: gbs.id,
                rss_dbm: mean_rss_dbm(gbs, &pos) - extra + sigma * link.shadow,
                los,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::stream_rng;

    #[test]
    fn normal_cdf_reference_values() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.0) - 0.841_344_7).abs() < 2e-7);
        assert!((normal_cdf(-1.959_964) - 0.025).abs() < 2e-7);
    }

    #[test]
    fn los_probability_rises_with_elevation() {
        let lo = los_probability(9.61, 0.16, 60.0, 1000.0);
        let hi = los_probability(9.61, 0.16, 60.0, 30.0);
        assert!(lo < 0.3 && hi > 0.95 && lo < hi, "{lo} {hi}");
    }

    /// Shadowing over many samples: mean ~0, sigma as configured, and the correlation at one
    /// decorrelation distance ~exp(-1) (Gudmundson).
    #[test]
    fn shadowing_statistics_match_the_configuration() {
        let gbs = Gbs {
            id: 1,
            pos_ned_m: Vector3::new(0.0, 0.0, 0.0),
            path_loss: rcaapf_mav::world::PathLoss {
                p0_dbm: -30.0,
                alpha: 2.0,
            },
        };
        let params = RadioParams {
            los_model: false,
            sigma_los_db: 3.0,
            corr_dist_m: 20.0,
            ..RadioParams::default()
        };
        let mut radio = Radio::new(params, vec![gbs.clone()], stream_rng(7, 5));
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 200.0, -60.0), 0.0);
        // Move 1 m per sample in a huge circle around the GBS at constant range.
        let r: f64 = 200.0;
        let n = 200_000;
        let mut x = Vec::with_capacity(n);
        let mut out = Vec::new();
        for i in 0..n {
            let a = i as f64 / r;
            s.pos_ned_m = Vector3::new(r * a.sin(), r * a.cos(), -60.0);
            out.clear();
            radio.measure(SimTime(i as u64), &s, &mut out);
            x.push(out[0].rss_dbm - mean_rss_dbm(&gbs, &s.pos_ned_m));
        }
        let mean = x.iter().sum::<f64>() / n as f64;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let lag = 20; // one chord of ~20 m
        let cov = (0..n - lag)
            .map(|i| (x[i] - mean) * (x[i + lag] - mean))
            .sum::<f64>()
            / (n - lag) as f64;
        let ds = 2.0 * r * (0.5 / r).sin(); // chord per sample
        let rho_expected = (-(lag as f64) * ds / 20.0).exp();
        assert!(mean.abs() < 0.15, "mean {mean}");
        assert!((var.sqrt() - 3.0).abs() < 0.1, "sigma {}", var.sqrt());
        assert!(
            (cov / var - rho_expected).abs() < 0.03,
            "rho {} vs {rho_expected}",
            cov / var
        );
    }

    #[test]
    fn los_share_matches_equation_1() {
        let gbs = Gbs {
            id: 1,
            pos_ned_m: Vector3::zeros(),
            path_loss: rcaapf_mav::world::PathLoss {
                p0_dbm: -30.0,
                alpha: 2.0,
            },
        };
        let params = RadioParams {
            corr_dist_m: 1.0,
            ..RadioParams::default()
        };
        let mut radio = Radio::new(params.clone(), vec![gbs], stream_rng(3, 5));
        let mut s = RigidBodyState::at_rest(Vector3::zeros(), 0.0);
        let (n, mut los, mut out) = (40_000, 0, Vec::new());
        for i in 0..n {
            let a = i as f64 * 0.05; // 5 m steps along a 100 m circle at 60 m height
            s.pos_ned_m = Vector3::new(100.0 * a.cos(), 100.0 * a.sin(), -60.0);
            out.clear();
            radio.measure(SimTime(i), &s, &mut out);
            los += out[0].los as usize;
        }
        let expected = los_probability(params.los_a, params.los_b, 60.0, 100.0);
        assert!(
            (los as f64 / n as f64 - expected).abs() < 0.02,
            "{} vs {expected}",
            los as f64 / n as f64
        );
    }
}
