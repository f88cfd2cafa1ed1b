//! The RSS channel model of the paper, eqs. (2) and (4)-(7), and its inversion to a range.
//!
//! Frames: every position is NED in metres (`pos_ned_m`), so a ground base station on the ground
//! has `down = 0` and a UAV at 60 m altitude has `down = -60`. The paper's `H_u` is the UAV's height
//! above the GBS, which eq. (2) folds into the 3-D distance; here it is simply the down difference.

use nalgebra::{Vector2, Vector3};

use super::LocalizeError;

pub use rcaapf_mav::world::{Gbs, PathLoss, LN_10, MIN_DISTANCE_M};

/// One RSS reading from one GBS with the standard deviation of its shadowing, dB.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RssReading {
    /// The transmitting GBS.
    pub gbs: Gbs,
    /// Received signal strength, dBm (the paper's `P_k`).
    pub rss_dbm: f64,
    /// Standard deviation of the shadowing term `e_RSS,k` of eq. (4), dB (> 0). Measured
    /// air-to-ground: 2.2-5.3 dB.
    pub sigma_db: f64,
}

impl RssReading {
    /// The paper's `r_RSS,k = P_k - P0`, eq. (5), dB.
    pub fn r_db(&self) -> f64 {
        self.rss_dbm - self.gbs.path_loss.p0_dbm
    }

    /// The inverted range of this reading, metres.
    pub fn range_m(&self) -> f64 {
        self.gbs.path_loss.range_m(self.rss_dbm)
    }
}

/// One localization problem: the readings of one epoch and the UAV's known depth (baro altitude).
#[derive(Debug, Clone, PartialEq)]
pub struct RssEpoch {
    /// The readings, at most one per GBS.
    pub readings: Vec<RssReading>,
    /// The UAV's depth, NED metres (`-altitude`); the paper's `H_u` of eq. (2) is known.
    pub uav_down_m: f64,
}

impl RssEpoch {
    /// Checks the inputs every estimator relies on: at least three readings, finite numbers,
    /// positive `alpha` and `sigma_db`, and GBSs that are not collinear (in the horizontal plane).
    ///
    /// # Errors
    /// [`LocalizeError::TooFewReadings`], [`LocalizeError::NonFinite`],
    /// [`LocalizeError::InvalidParameter`], [`LocalizeError::CollinearGbs`].
    pub fn validate(&self) -> Result<(), LocalizeError> {
        if !self.uav_down_m.is_finite() {
            return Err(LocalizeError::NonFinite {
                what: "uav_down_m",
                gbs_id: None,
            });
        }
        for r in &self.readings {
            let id = Some(r.gbs.id);
            if !r.rss_dbm.is_finite() {
                return Err(LocalizeError::NonFinite {
                    what: "rss_dbm",
                    gbs_id: id,
                });
            }
            if !(r.gbs.pos_ned_m.iter().all(|v| v.is_finite())) {
                return Err(LocalizeError::NonFinite {
                    what: "gbs position",
                    gbs_id: id,
                });
            }
            if !r.gbs.path_loss.p0_dbm.is_finite() {
                return Err(LocalizeError::NonFinite {
                    what: "p0_dbm",
                    gbs_id: id,
                });
            }
            let alpha = r.gbs.path_loss.alpha;
            if !(alpha.is_finite() && alpha > 0.0) {
                return Err(LocalizeError::InvalidParameter {
                    what: "alpha",
                    gbs_id: id,
                    value: alpha,
                });
            }
            if !(r.sigma_db.is_finite() && r.sigma_db > 0.0) {
                return Err(LocalizeError::InvalidParameter {
                    what: "sigma_db",
                    gbs_id: id,
                    value: r.sigma_db,
                });
            }
        }
        if self.readings.len() < 3 {
            return Err(LocalizeError::TooFewReadings {
                got: self.readings.len(),
                need: 3,
            });
        }
        for (i, a) in self.readings.iter().enumerate() {
            if self.readings[..i].iter().any(|b| b.gbs.id == a.gbs.id) {
                return Err(LocalizeError::DuplicateGbs { gbs_id: a.gbs.id });
            }
        }
        let sites: Vec<Vector2<f64>> = self.readings.iter().map(|r| r.gbs.pos_ne_m()).collect();
        if is_collinear(&sites) {
            return Err(LocalizeError::CollinearGbs);
        }
        Ok(())
    }

    /// The UAV's 3-D position for a horizontal position `pos_ne_m`.
    pub fn pos_ned_m(&self, pos_ne_m: &Vector2<f64>) -> Vector3<f64> {
        Vector3::new(pos_ne_m.x, pos_ne_m.y, self.uav_down_m)
    }

    /// Centroid of the GBS sites, metres (a last-resort initial guess).
    pub fn centroid_ne_m(&self) -> Vector2<f64> {
        let n = self.readings.len().max(1) as f64;
        self.readings
            .iter()
            .map(|r| r.gbs.pos_ne_m())
            .sum::<Vector2<f64>>()
            / n
    }
}

/// Relative tolerance of [`is_collinear`]: the sites' spread across their best-fit line must exceed
/// this fraction of the spread along it.
pub const COLLINEAR_TOL: f64 = 1e-6;

/// True when the horizontal sites lie on one line (or one point): the smaller singular value of the
/// centred site matrix is below [`COLLINEAR_TOL`] times the larger. Then every RSS cost is symmetric
/// about that line and the position is ambiguous (two mirror solutions, Norrdine's rank-deficient
/// case of eq. (17)).
pub fn is_collinear(sites_ne_m: &[Vector2<f64>]) -> bool {
    if sites_ne_m.len() < 3 {
        return true;
    }
    let n = sites_ne_m.len() as f64;
    let c = sites_ne_m.iter().sum::<Vector2<f64>>() / n;
    let mut s = nalgebra::Matrix2::<f64>::zeros();
    for p in sites_ne_m {
        let d = p - c;
        s += d * d.transpose();
    }
    let ev = s.symmetric_eigenvalues();
    let (lo, hi) = (ev.min(), ev.max());
    hi <= 0.0 || lo.max(0.0).sqrt() <= COLLINEAR_TOL * hi.sqrt()
}
