//! The Cramer-Rao lower bound of RSS localization (Patwari, Hero, Perkins, Correal and O'Dea,
//! "Relative location estimation in wireless sensor networks", IEEE TSP 51(8), 2003).
//!
//! With log-normal shadowing of `sigma_k` dB, each reading carries `b_k^2 / d_k^2` of information
//! along its line of sight, `b_k = 10 alpha_k / (sigma_k ln 10)`. For the horizontal position of a
//! UAV at known altitude,
//! `F = sum_k b_k^2 (p - p_k)_NE (p - p_k)_NE^T / d_k^4` (`d_k` the 3-D distance of eq. (2)),
//! and every unbiased estimator has `E|p_hat - p|^2 >= trace(F^-1)`.

use nalgebra::{Matrix2, Vector3};

use super::nls::invert_information;
use super::rss::Gbs;
use super::LocalizeError;

/// The Fisher information of the horizontal position at `pos_ned_m` from GBSs with the given
/// shadowing standard deviations (dB), m^-2.
pub fn fisher_ne(sites: &[(Gbs, f64)], pos_ned_m: &Vector3<f64>) -> Matrix2<f64> {
    let mut f = Matrix2::zeros();
    for (gbs, sigma_db) in sites {
        let delta = pos_ned_m - gbs.pos_ned_m;
        let d2 = delta.norm_squared();
        let u = nalgebra::Vector2::new(delta.x, delta.y);
        let b = gbs.path_loss.patwari_b(*sigma_db);
        f += u * u.transpose() * (b * b / (d2 * d2));
    }
    f
}

/// The CRLB on the horizontal position covariance, `F^-1`, m^2.
///
/// # Errors
/// [`LocalizeError::SingularInformation`] when the geometry carries no information along some
/// direction (collinear GBSs with the UAV on their line, fewer than two usable GBSs).
pub fn crlb_ne_m2(
    sites: &[(Gbs, f64)],
    pos_ned_m: &Vector3<f64>,
) -> Result<Matrix2<f64>, LocalizeError> {
    invert_information(&fisher_ne(sites, pos_ned_m))
}

/// The bound on the horizontal RMSE, `sqrt(trace(F^-1))`, metres.
///
/// # Errors
/// As [`crlb_ne_m2`].
pub fn crlb_rmse_m(sites: &[(Gbs, f64)], pos_ned_m: &Vector3<f64>) -> Result<f64, LocalizeError> {
    Ok(crlb_ne_m2(sites, pos_ned_m)?.trace().sqrt())
}
