//! The RSS channel model of the paper, eqs. (2) and (4)-(7), and its inversion to a range.
//!
//! Frames: every position is NED in metres (`pos_ned_m`), so a ground base station on the ground
//! has `down = 0` and a UAV at 60 m altitude has `down = -60`. The paper's `H_u` is the UAV's height
//! above the GBS, which eq. (2) folds into the 3-D distance; here it is simply the down difference.

use nalgebra::{Vector2, Vector3};

use super::LocalizeError;

/// `ln(10)`, which turns the dB slope `10 alpha log10(d)` into a natural-log one.
pub const LN_10: f64 = std::f64::consts::LN_10;

/// Smallest 3-D distance the model is evaluated at, metres. Eq. (4) is only meaningful beyond the
/// 1 m reference distance; this floor just keeps `log10(d)` finite when the UAV sits on a GBS.
pub const MIN_DISTANCE_M: f64 = 1e-3;

/// The log-distance path-loss model of one GBS, eq. (4): `P = P0 - 10 alpha log10(d) + e`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLoss {
    /// Reference received power at `d0 = 1 m`, dBm (the paper's `P0`). Typical -30..-50 dBm.
    pub p0_dbm: f64,
    /// Path-loss exponent (the paper's `alpha_k`), > 0. Measured air-to-ground: 1.5-4.1, mostly 2-2.5.
    pub alpha: f64,
}

impl Default for PathLoss {
    fn default() -> Self {
        Self {
            p0_dbm: -30.0,
            alpha: 2.0,
        }
    }
}

impl PathLoss {
    /// Mean received power at 3-D distance `d_m`, eq. (4) without its error term, dBm.
    pub fn mean_rss_dbm(&self, d_m: f64) -> f64 {
        self.p0_dbm - 10.0 * self.alpha * d_m.max(MIN_DISTANCE_M).log10()
    }

    /// The paper's measurement function `q_RSS = -10 alpha log10(d)`, eq. (6), dB relative to `P0`.
    pub fn q_db(&self, d_m: f64) -> f64 {
        -10.0 * self.alpha * d_m.max(MIN_DISTANCE_M).log10()
    }

    /// Range inversion of eq. (4): `d = 10^((P0 - P) / (10 alpha))`, metres.
    ///
    /// Under log-normal shadowing this is a biased estimate of `d` (its median is `d`, its mean is
    /// `d exp(1 / (2 b^2))`), with relative spread `ln(10) sigma_dB / (10 alpha) = 1 / b`.
    pub fn range_m(&self, rss_dbm: f64) -> f64 {
        10f64.powf((self.p0_dbm - rss_dbm) / (10.0 * self.alpha))
    }

    /// Patwari's `b = 10 alpha / (sigma_dB ln 10)` (Patwari et al., IEEE TSP 2003): the RSS
    /// information per unit of log-range. A single range then has standard deviation `~ d / b`.
    pub fn patwari_b(&self, sigma_db: f64) -> f64 {
        10.0 * self.alpha / (sigma_db * LN_10)
    }
}

/// One ground base station: identifier, position and path-loss model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gbs {
    /// Identifier, as carried in the input files.
    pub id: u32,
    /// Antenna position, NED metres (down = -height above the local origin).
    pub pos_ned_m: Vector3<f64>,
    /// Path-loss model of this GBS, eq. (4).
    pub path_loss: PathLoss,
}

impl Gbs {
    /// Horizontal (north, east) position, metres.
    pub fn pos_ne_m(&self) -> Vector2<f64> {
        Vector2::new(self.pos_ned_m.x, self.pos_ned_m.y)
    }

    /// 3-D distance to a UAV at horizontal position `pos_ne_m` and depth `uav_down_m`, eq. (2).
    pub fn distance_m(&self, pos_ne_m: &Vector2<f64>, uav_down_m: f64) -> f64 {
        let dn = pos_ne_m.x - self.pos_ned_m.x;
        let de = pos_ne_m.y - self.pos_ned_m.y;
        let dd = uav_down_m - self.pos_ned_m.z;
        (dn * dn + de * de + dd * dd).sqrt()
    }

    /// 3-D distance to a UAV at `pos_ned_m`, eq. (2).
    pub fn distance_ned_m(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        (pos_ned_m - self.pos_ned_m).norm()
    }

    /// Noise-free RSS at a UAV at `pos_ned_m`, eq. (4), dBm.
    pub fn mean_rss_dbm(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        self.path_loss.mean_rss_dbm(self.distance_ned_m(pos_ned_m))
    }

    /// Gradient of the mean RSS (dBm) with respect to the UAV's 3-D position, dB/m:
    /// `d q / d p = -10 alpha / ln(10) * (p - p_k) / d_k^2`.
    pub fn rss_gradient_ned(&self, pos_ned_m: &Vector3<f64>) -> Vector3<f64> {
        let delta = pos_ned_m - self.pos_ned_m;
        let d2 = delta.norm_squared().max(MIN_DISTANCE_M * MIN_DISTANCE_M);
        delta * (-10.0 * self.path_loss.alpha / (LN_10 * d2))
    }
}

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
