//! The iterative RSS estimators of the paper's eqs. (8)-(11), solved by Levenberg-Marquardt, and
//! the Fisher information they share with the Cramer-Rao bound.
//!
//! All three costs live in the dB domain of eq. (7), `r_k = q_k(w) + e_k` with
//! `q_k(w) = -10 alpha_k log10 d_k(w)`:
//! - NLS, eq. (8)-(9): `sum_k (r_k - q_k(w))^2`, no knowledge of the noise;
//! - WNLS, eq. (10): `(r - q(w))^T C^-1 (r - q(w))` with `C = diag(sigma_k^2)`;
//! - ML, eq. (11): `-log p(r | w)`; under log-normal shadowing (Gaussian in dB) this is the WNLS
//!   cost plus a constant, as the paper notes. What distinguishes [`super::Estimator::Ml`] is that it
//!   is the *global* minimiser (grid-seeded, see [`super::grid`]), where NLS and WNLS are local
//!   Gauss-Newton/LM iterations from a closed-form start.

use nalgebra::{Matrix2, Vector2};

use super::rss::{RssEpoch, LN_10, MIN_DISTANCE_M};
use super::LocalizeError;

/// Levenberg-Marquardt settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmParams {
    /// Iteration cap. Default 500. LM converges in 3-15 iterations on small residuals; on large-residual
    /// NLS problems (unweighted, mixed shadowing) Gauss-Newton is only linearly convergent and can
    /// take a hundred or more.
    pub max_iterations: usize,
    /// Converged when a step is shorter than this, metres. Default 1e-4 m.
    pub step_tol_m: f64,
    /// Initial damping, relative to the diagonal of `J^T W J`. Default 1e-3.
    pub lambda0: f64,
}

impl Default for LmParams {
    fn default() -> Self {
        Self {
            max_iterations: 500,
            step_tol_m: 1e-4,
            lambda0: 1e-3,
        }
    }
}

/// The horizontal gradient of `q_k` (dB per metre) at `pos_ne_m`:
/// `-10 alpha_k / ln(10) * (p - p_k)_NE / d_k^2`, with `d_k` the 3-D distance of eq. (2).
pub fn q_gradient_ne(epoch: &RssEpoch, k: usize, pos_ne_m: &Vector2<f64>) -> Vector2<f64> {
    let r = &epoch.readings[k];
    let d = r
        .gbs
        .distance_m(pos_ne_m, epoch.uav_down_m)
        .max(MIN_DISTANCE_M);
    (pos_ne_m - r.gbs.pos_ne_m()) * (-10.0 * r.gbs.path_loss.alpha / (LN_10 * d * d))
}

/// Residuals `r_k - q_k(w)`, dB.
pub fn residuals_db(epoch: &RssEpoch, pos_ne_m: &Vector2<f64>) -> Vec<f64> {
    epoch
        .readings
        .iter()
        .map(|r| {
            r.r_db()
                - r.gbs
                    .path_loss
                    .q_db(r.gbs.distance_m(pos_ne_m, epoch.uav_down_m))
        })
        .collect()
}

/// Weighted cost `sum_k w_k (r_k - q_k(w))^2`; with `w_k = 1 / sigma_k^2` it is twice the negative
/// log-likelihood of eq. (11) up to a constant.
pub fn cost(epoch: &RssEpoch, weights: &[f64], pos_ne_m: &Vector2<f64>) -> f64 {
    epoch
        .readings
        .iter()
        .zip(weights)
        .map(|(r, w)| {
            let e = r.r_db()
                - r.gbs
                    .path_loss
                    .q_db(r.gbs.distance_m(pos_ne_m, epoch.uav_down_m));
            w * e * e
        })
        .sum()
}

/// The Fisher information of the horizontal position carried by the readings,
/// `F = sum_k grad q_k grad q_k^T / sigma_k^2 = sum_k b_k^2 (p - p_k)(p - p_k)^T / d_k^4`
/// (Patwari et al. 2003, with `b_k = 10 alpha_k / (sigma_k ln 10)`), m^-2.
pub fn fisher_ne(epoch: &RssEpoch, pos_ne_m: &Vector2<f64>) -> Matrix2<f64> {
    let mut f = Matrix2::zeros();
    for (k, r) in epoch.readings.iter().enumerate() {
        let g = q_gradient_ne(epoch, k, pos_ne_m);
        f += g * g.transpose() / (r.sigma_db * r.sigma_db);
    }
    f
}

/// Inverse of a 2x2 information matrix, refusing (near-)singular ones.
///
/// # Errors
/// [`LocalizeError::SingularInformation`] when the condition number exceeds 1e12.
pub fn invert_information(f: &Matrix2<f64>) -> Result<Matrix2<f64>, LocalizeError> {
    let ev = f.symmetric_eigenvalues();
    let (lo, hi) = (ev.min(), ev.max());
    if !(hi.is_finite() && hi > 0.0 && lo > hi * 1e-12) {
        return Err(LocalizeError::SingularInformation);
    }
    f.try_inverse().ok_or(LocalizeError::SingularInformation)
}

/// Sandwich covariance of an estimator that minimised `sum w_k e_k^2` while the true noise has
/// variances `sigma_k^2`: `(J^T W J)^-1 J^T W C W J (J^T W J)^-1`. For `W = C^-1` it reduces to
/// the inverse Fisher information.
///
/// # Errors
/// [`LocalizeError::SingularInformation`].
pub fn sandwich_cov_ne(
    epoch: &RssEpoch,
    weights: &[f64],
    pos_ne_m: &Vector2<f64>,
) -> Result<Matrix2<f64>, LocalizeError> {
    let mut h = Matrix2::zeros();
    let mut m = Matrix2::zeros();
    for (k, (r, w)) in epoch.readings.iter().zip(weights).enumerate() {
        let g = q_gradient_ne(epoch, k, pos_ne_m);
        let ggt = g * g.transpose();
        h += ggt * *w;
        m += ggt * (w * w * r.sigma_db * r.sigma_db);
    }
    let h_inv = invert_information(&h)?;
    Ok(h_inv * m * h_inv)
}

/// Minimises `sum_k w_k (r_k - q_k(w))^2` from `start_ne_m` by Levenberg-Marquardt (Gauss-Newton
/// with adaptive damping; Nielsen's update of the damping factor).
///
/// Returns the minimiser and the number of iterations.
///
/// # Errors
/// [`LocalizeError::NoConvergence`] when the iteration cap is hit before a step shrinks below the
/// tolerance; [`LocalizeError::NonFinite`] if the iterate leaves the reals.
pub fn levenberg_marquardt(
    epoch: &RssEpoch,
    weights: &[f64],
    start_ne_m: Vector2<f64>,
    params: &LmParams,
) -> Result<(Vector2<f64>, usize), LocalizeError> {
    let mut p = start_ne_m;
    let mut c = cost(epoch, weights, &p);
    let mut lambda = params.lambda0;
    let mut nu = 2.0;
    for it in 1..=params.max_iterations {
        // Normal equations: J^T W J delta = J^T W e, with J = d q / d w.
        let mut h = Matrix2::zeros();
        let mut g = Vector2::zeros();
        let e = residuals_db(epoch, &p);
        for k in 0..epoch.readings.len() {
            let j = q_gradient_ne(epoch, k, &p);
            h += j * j.transpose() * weights[k];
            g += j * (weights[k] * e[k]);
        }
        let damped = h
            + Matrix2::from_diagonal(&h.diagonal()) * lambda
            + Matrix2::identity() * (1e-12 * h.trace().max(f64::MIN_POSITIVE));
        let Some(delta) = damped.try_inverse().map(|inv| inv * g) else {
            return Err(LocalizeError::SingularInformation);
        };
        let candidate = p + delta;
        let c_new = cost(epoch, weights, &candidate);
        if !c_new.is_finite() || !candidate.iter().all(|v| v.is_finite()) {
            return Err(LocalizeError::NonFinite {
                what: "LM iterate",
                gbs_id: None,
            });
        }
        // Gain ratio: actual over predicted decrease (predicted from the damped quadratic model).
        let predicted = delta.dot(&(g * 2.0 - h * delta));
        if c_new < c {
            let rho = if predicted > 0.0 {
                (c - c_new) / predicted
            } else {
                1.0
            };
            lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            p = candidate;
            c = c_new;
            if delta.norm() < params.step_tol_m {
                return Ok((p, it));
            }
        } else {
            if delta.norm() < params.step_tol_m {
                return Ok((p, it));
            }
            lambda *= nu;
            nu *= 2.0;
        }
    }
    Err(LocalizeError::NoConvergence {
        iterations: params.max_iterations,
        at: p,
    })
}
