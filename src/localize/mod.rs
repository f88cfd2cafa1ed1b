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

use nalgebra::{Matrix2, Vector2};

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
