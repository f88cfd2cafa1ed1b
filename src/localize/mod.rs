//! RSS localization of the UAV under a GPS fault (paper section 4.1-4.2) and the navigation filter
//! that carries the position through GPS-denied flight.
//!
//! Pure math, no I/O: the estimators take an [`RssEpoch`] (readings plus the known altitude) and
//! return a [`Fix`] (position and covariance) or a [`LocalizeError`].
//!
//! | estimator | paper | cost | solver | covariance |
//! | --- | --- | --- | --- | --- |
//! | [`Estimator::Trilateration`] | eqs. (13)-(20) | ranges, unweighted | closed form (LS for N > 3) | first-order propagation |
//! | [`Estimator::Nls`] | eqs. (8)-(9) | dB, unweighted | LM from the closed form | sandwich |
//! | [`Estimator::Wnls`] | eq. (10) | dB, `C^-1` | LM from the closed form | `(J^T C^-1 J)^-1` |
//! | [`Estimator::Ml`] | eq. (11) | dB, `-log p` | grid, then LM (global) | `(J^T C^-1 J)^-1` |
//! | [`Estimator::Grid`] | below eq. (11) | dB, `-log p` | grid only | `(J^T C^-1 J)^-1 + res^2/12` |
//!
//! [`crlb`] gives the Cramer-Rao bound (Patwari et al. 2003) every unbiased one is measured against.

pub mod crlb;
pub mod grid;
pub mod nav;
pub mod nls;
pub mod rss;
pub mod synth;
pub mod trilateration;

use nalgebra::{Matrix2, Vector2, Vector3};

pub use grid::GridParams;
pub use nls::LmParams;
pub use rss::{Gbs, PathLoss, RssEpoch, RssReading};

/// Why an epoch could not be localised. Every bad input is one of these, never a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizeError {
    /// Fewer readings than unknowns allow.
    #[error("too few RSS readings: {got}, need at least {need}")]
    TooFewReadings { got: usize, need: usize },
    /// A NaN or infinite input.
    #[error("non-finite {what}{}", gbs_suffix(*.gbs_id))]
    NonFinite {
        what: &'static str,
        gbs_id: Option<u8>,
    },
    /// A model parameter out of its range.
    #[error("invalid {what} = {value}{} (must be finite and > 0)", gbs_suffix(*.gbs_id))]
    InvalidParameter {
        what: &'static str,
        gbs_id: Option<u8>,
        value: f64,
    },
    /// Two readings from the same GBS in one epoch.
    #[error("two readings from gbs {gbs_id} in one epoch")]
    DuplicateGbs { gbs_id: u8 },
    /// All GBSs on one line: two mirror solutions, the position is ambiguous.
    #[error("GBSs are collinear: the position is ambiguous (two mirror solutions)")]
    CollinearGbs,
    /// The information matrix is singular at the solution.
    #[error("singular information matrix: the geometry does not fix the position")]
    SingularInformation,
    /// The iterative solver hit its cap.
    #[error("no convergence after {iterations} iterations (last iterate {at:?})")]
    NoConvergence { iterations: usize, at: Vector2<f64> },
}

fn gbs_suffix(id: Option<u8>) -> String {
    id.map(|i| format!(" (gbs {i})")).unwrap_or_default()
}

/// A position fix with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Horizontal position (north, east), metres.
    pub pos_ne_m: Vector2<f64>,
    /// Covariance of `pos_ne_m`, m^2.
    pub cov_ne_m2: Matrix2<f64>,
    /// Solver iterations (0 for the closed form, cost evaluations for the grid).
    pub iterations: usize,
}

/// The five RSS localization estimators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Estimator {
    /// Closed-form trilateration, eqs. (13)-(20).
    Trilateration,
    /// Nonlinear least squares, eqs. (8)-(9).
    Nls,
    /// Weighted nonlinear least squares, eq. (10).
    Wnls,
    /// Maximum likelihood under log-normal shadowing, eq. (11), globally minimised.
    Ml,
    /// Grid search over the ML cost.
    Grid,
}

impl Estimator {
    /// All estimators, in table order.
    pub const ALL: [Estimator; 5] = [
        Estimator::Trilateration,
        Estimator::Nls,
        Estimator::Wnls,
        Estimator::Ml,
        Estimator::Grid,
    ];

    /// The name used in input files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Trilateration => "trilateration",
            Estimator::Nls => "nls",
            Estimator::Wnls => "wnls",
            Estimator::Ml => "ml",
            Estimator::Grid => "grid",
        }
    }
}

impl std::str::FromStr for Estimator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Estimator::ALL
            .into_iter()
            .find(|e| e.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown estimator {s:?}; expected one of trilateration, nls, wnls, ml, grid"
                )
            })
    }
}

/// Where the local iterations (NLS, WNLS) start.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Init {
    /// The closed-form trilateration, falling back to the GBS centroid (default).
    #[default]
    Trilateration,
    /// The grid search.
    Grid,
    /// A given horizontal position, metres (e.g. the navigation filter's prediction).
    Point(Vector2<f64>),
}

/// Settings of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveParams {
    /// Levenberg-Marquardt settings (NLS, WNLS, ML).
    pub lm: LmParams,
    /// Grid settings (ML, Grid, and `Init::Grid`).
    pub grid: GridParams,
    /// Start of NLS and WNLS.
    pub init: Init,
}

/// Localises one epoch with the chosen estimator.
///
/// # Errors
/// Any [`LocalizeError`]: invalid readings, collinear GBSs, a singular information matrix at the
/// solution, or no convergence.
pub fn solve(
    epoch: &RssEpoch,
    estimator: Estimator,
    params: &SolveParams,
) -> Result<Fix, LocalizeError> {
    epoch.validate()?;
    let inv_var: Vec<f64> = epoch
        .readings
        .iter()
        .map(|r| 1.0 / (r.sigma_db * r.sigma_db))
        .collect();
    match estimator {
        Estimator::Trilateration => trilateration::trilaterate(epoch),
        Estimator::Nls | Estimator::Wnls => {
            let weights = if estimator == Estimator::Nls {
                vec![1.0; inv_var.len()]
            } else {
                inv_var
            };
            let start = match params.init {
                Init::Trilateration => trilateration::trilaterate(epoch)
                    .map(|f| f.pos_ne_m)
                    .unwrap_or_else(|_| epoch.centroid_ne_m()),
                Init::Grid => grid::grid_search(epoch, &weights, &params.grid).0,
                Init::Point(p) => p,
            };
            let (pos, iterations) = nls::levenberg_marquardt(epoch, &weights, start, &params.lm)?;
            let cov = nls::sandwich_cov_ne(epoch, &weights, &pos)?;
            Ok(Fix {
                pos_ne_m: pos,
                cov_ne_m2: cov,
                iterations,
            })
        }
        Estimator::Ml => {
            let (seed, evals) = grid::grid_search(epoch, &inv_var, &params.grid);
            let (pos, iterations) = nls::levenberg_marquardt(epoch, &inv_var, seed, &params.lm)?;
            let cov = nls::invert_information(&nls::fisher_ne(epoch, &pos))?;
            Ok(Fix {
                pos_ne_m: pos,
                cov_ne_m2: cov,
                iterations: evals + iterations,
            })
        }
        Estimator::Grid => {
            let (pos, evals) = grid::grid_search(epoch, &inv_var, &params.grid);
            let res2 = params.grid.resolution_m * params.grid.resolution_m / 12.0;
            let cov =
                nls::invert_information(&nls::fisher_ne(epoch, &pos))? + Matrix2::identity() * res2;
            Ok(Fix {
                pos_ne_m: pos,
                cov_ne_m2: cov,
                iterations: evals,
            })
        }
    }
}

/// Eq. (1)'s LOS probability of the link from a GBS to a point (`delta` = point minus antenna,
/// NED, m): the elevation above the antenna in degrees.
pub fn los_probability(mixture: &nav::LosMixture, delta_ned_m: &Vector3<f64>) -> f64 {
    let r_h = delta_ned_m.xy().norm().max(1e-6);
    let theta_deg = (-delta_ned_m.z).atan2(r_h).to_degrees();
    1.0 / (1.0 + mixture.a * (-mixture.b * (theta_deg - mixture.a)).exp())
}

/// The maximum-likelihood fix (eq. (11)) of an epoch whose links may be NLOS (eq. (1)): each
/// reading taken as a Gaussian with the LOS/NLOS mixture's mean and variance at the fix's
/// elevation (moment matching: the mean NLOS loss `(1 - p_los) L` added back, the variance
/// `p sigma_los^2 + (1 - p)(sigma_nlos^2 + L^2) - ((1 - p) L)^2`), iterated from the LOS fix
/// `iterations` times. With every link LOS this is [`solve`] with [`Estimator::Ml`]; under NLOS
/// the plain fix is biased towards the GBSs it hears weakly and its inverse Fisher information
/// understates the error many times over (`rcaapf campaign nees`, `rss_snapshot`).
///
/// # Errors
/// As [`solve`].
pub fn solve_ml_mixture(
    epoch: &RssEpoch,
    mixture: &nav::LosMixture,
    params: &SolveParams,
    iterations: usize,
) -> Result<Fix, LocalizeError> {
    let mut fix = solve(epoch, Estimator::Ml, params)?;
    for _ in 0..iterations {
        let at = epoch.pos_ned_m(&fix.pos_ne_m);
        let readings = epoch
            .readings
            .iter()
            .map(|r| {
                let p_los = los_probability(mixture, &(at - r.gbs.pos_ned_m));
                let var = nav::mixture_var_db2(p_los, r.sigma_db, mixture);
                RssReading {
                    rss_dbm: r.rss_dbm + (1.0 - p_los) * mixture.nlos_extra_db,
                    sigma_db: var.max(r.sigma_db * r.sigma_db).sqrt(),
                    ..*r
                }
            })
            .collect();
        let adjusted = RssEpoch {
            readings,
            uav_down_m: epoch.uav_down_m,
        };
        fix = solve(&adjusted, Estimator::Ml, params)?;
    }
    Ok(fix)
}

/// The ML fix of one epoch of readings `(gbs id, dBm)` of the stations `gbs` (readings of
/// unknown stations left out), each with shadowing `sigma_db`, at depth `uav_down_m`: with the
/// environment's `mixture` known [`solve_ml_mixture`] (two iterations), else [`solve`] with
/// [`Estimator::Ml`].
///
/// # Errors
/// As [`solve`].
pub fn snapshot_fix(
    gbs: &[Gbs],
    readings: impl IntoIterator<Item = (u8, f64)>,
    sigma_db: f64,
    uav_down_m: f64,
    mixture: Option<nav::LosMixture>,
) -> Result<Fix, LocalizeError> {
    let readings = readings
        .into_iter()
        .filter_map(|(id, rss_dbm)| {
            let g = gbs.iter().find(|g| g.id == id)?;
            Some(RssReading {
                gbs: *g,
                rss_dbm,
                sigma_db,
            })
        })
        .collect();
    let epoch = RssEpoch {
        readings,
        uav_down_m,
    };
    let params = SolveParams::default();
    match mixture {
        Some(m) => solve_ml_mixture(&epoch, &m, &params, 2),
        None => solve(&epoch, Estimator::Ml, &params),
    }
}

#[cfg(test)]
mod mixture_tests {
    use nalgebra::{Vector2, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    use super::*;

    /// Mean horizontal NEES of the plain ML fix and of the mixture fix over `n` epochs drawn
    /// with eq. (1)'s LOS/NLOS links (urban constants, 10 dB NLOS loss, 2 / 4 dB shadowing).
    fn mean_nees(n: usize) -> (f64, f64) {
        let mixture = nav::LosMixture::default();
        let gbs = synth::ring(
            3,
            300.0,
            Vector2::new(0.0, 0.0),
            PathLoss {
                p0_dbm: -30.0,
                alpha: 2.2,
            },
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (los, nlos) = (
            Normal::new(0.0, 2.0).expect("sigma"),
            Normal::new(0.0, 4.0).expect("sigma"),
        );
        let (mut plain, mut mixed, mut k) = (0.0, 0.0, 0usize);
        let nees = |f: &Fix, t: &Vector3<f64>| {
            let e = f.pos_ne_m - t.xy();
            f.cov_ne_m2
                .try_inverse()
                .map(|i| (e.transpose() * i * e)[(0, 0)])
        };
        for _ in 0..n {
            let truth = Vector3::new(
                rng.random_range(-150.0..150.0),
                rng.random_range(-150.0..150.0),
                -rng.random_range(20.0..60.0),
            );
            let readings = gbs
                .iter()
                .map(|g| {
                    let p = los_probability(&mixture, &(truth - g.pos_ned_m));
                    let e = if rng.random::<f64>() < p {
                        los.sample(&mut rng)
                    } else {
                        nlos.sample(&mut rng) - mixture.nlos_extra_db
                    };
                    RssReading {
                        gbs: *g,
                        rss_dbm: g.mean_rss_dbm(&truth) + e,
                        sigma_db: 2.0,
                    }
                })
                .collect();
            let epoch = RssEpoch {
                readings,
                uav_down_m: truth.z,
            };
            let params = SolveParams::default();
            let (Ok(a), Ok(b)) = (
                solve(&epoch, Estimator::Ml, &params),
                solve_ml_mixture(&epoch, &mixture, &params, 2),
            ) else {
                continue;
            };
            if let (Some(x), Some(y)) = (nees(&a, &truth), nees(&b, &truth)) {
                plain += x;
                mixed += y;
                k += 1;
            }
        }
        assert!(k > n / 2, "{k} of {n} epochs solved");
        (plain / k as f64, mixed / k as f64)
    }

    #[test]
    fn the_mixture_fix_claims_a_covariance_near_its_error_where_the_los_fix_understates_it() {
        // A consistent 2-D fix has a mean NEES of 2.
        let (plain, mixed) = mean_nees(400);
        eprintln!("mean NEES: plain {plain}, mixture {mixed}");
        assert!(plain > 6.0, "plain ML fix: mean NEES {plain}");
        assert!(
            mixed < 0.5 * plain && mixed < 4.0,
            "mixture fix: mean NEES {mixed} (plain {plain})"
        );
    }
}
