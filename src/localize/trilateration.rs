//! Closed-form trilateration, the paper's eqs. (13)-(20), after Norrdine (2012), "An algebraic
//! solution to the multilateration problem".
//!
//! Each range equation `|p - p_k|^2 = d_k^2` (eqs. (13)-(15)) is linear in the lifted unknown
//! `x = (|p|^2, p)`: `[1, -2 p_k^T] x = d_k^2 - |p_k|^2` (eq. (16)), i.e. `A0 x = b0` with the
//! constraint `x_0 = |p|^2` (eq. (17)).
//! - If `A0` has full column rank (`D + 1`, which needs `N >= D + 1` sites not all on one
//!   hyperplane), the system is solved directly, or in the least-squares sense for `N > D + 1`
//!   (Norrdine's LS form); the constraint is then not enforced.
//! - If its rank is `D` (exactly `D` independent equations: three sites in 3-D, or collinear sites in
//!   2-D), the solution set is the line `x = x_p + t x_h` (particular plus homogeneous solution,
//!   eqs. (18)-(19)) and the constraint gives a quadratic in `t` with two roots: two mirror
//!   solutions (eq. (20) reads the position off as the last `D` components).
//!
//! The RSS estimator [`trilaterate`] uses the 2-D form with the known UAV altitude: each 3-D range
//! is first reduced to a horizontal one, `rho_k^2 = d_k^2 - (h - h_k)^2` (eq. (2)).

use nalgebra::{DMatrix, DVector, Matrix2, SVector, Vector2};

use super::rss::RssEpoch;
use super::{Fix, LocalizeError};

/// Singular values below this fraction of the largest count as zero when ranking `A0`.
pub const RANK_TOL: f64 = 1e-9;

/// The outcome of Norrdine's algebraic solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Norrdine<const D: usize> {
    /// Full-rank `A0`: one (least-squares) solution.
    Unique(SVector<f64, D>),
    /// Rank `D`: the two roots `t_1, t_2` of eqs. (18)-(19), mirror images of each other. When noise
    /// makes the discriminant negative, both are the closest real point (`t = -b / 2a`).
    Pair(SVector<f64, D>, SVector<f64, D>),
}

/// Norrdine's algebraic multilateration in `D` dimensions, eqs. (16)-(20).
///
/// `sites` are the anchor positions and `ranges_sq_m2` the squared ranges to them (squared so that a
/// slightly negative value, from noise, is still a valid right-hand side).
///
/// # Errors
/// [`LocalizeError::TooFewReadings`] for fewer than `D` sites, [`LocalizeError::NonFinite`] for NaN,
/// [`LocalizeError::CollinearGbs`] when `A0` has rank below `D` (no finite solution set).
pub fn norrdine<const D: usize>(
    sites: &[SVector<f64, D>],
    ranges_sq_m2: &[f64],
) -> Result<Norrdine<D>, LocalizeError> {
    let n = sites.len().min(ranges_sq_m2.len());
    if n < D {
        return Err(LocalizeError::TooFewReadings { got: n, need: D });
    }
    let mut a0 = DMatrix::<f64>::zeros(n, D + 1);
    let mut b0 = DVector::<f64>::zeros(n);
    for k in 0..n {
        let (p, r2) = (&sites[k], ranges_sq_m2[k]);
        if !r2.is_finite() || p.iter().any(|v| !v.is_finite()) {
            return Err(LocalizeError::NonFinite {
                what: "range or site",
                gbs_id: None,
            });
        }
        // Eq. (16): row [1, -2 x_k, -2 y_k (, -2 z_k)], right-hand side d_k^2 - |p_k|^2.
        a0[(k, 0)] = 1.0;
        for j in 0..D {
            a0[(k, j + 1)] = -2.0 * p[j];
        }
        b0[k] = r2 - p.norm_squared();
    }
    // Column scaling keeps the rank test independent of the units and the size of the area.
    let scale: Vec<f64> = (0..=D)
        .map(|j| match a0.column(j).norm() {
            s if s > 0.0 => s,
            _ => 1.0,
        })
        .collect();
    let mut a_s = a0.clone();
    for (j, s) in scale.iter().enumerate() {
        a_s.column_mut(j).scale_mut(1.0 / s);
    }
    let svd = a_s.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(LocalizeError::SingularInformation);
    };
    let s_max = svd.singular_values.max();
    if !(s_max.is_finite() && s_max > 0.0) {
        return Err(LocalizeError::CollinearGbs);
    }
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&s| s > RANK_TOL * s_max)
        .count();
    // Minimum-norm particular solution x_p = A0^+ b0 (in scaled coordinates, then unscaled).
    let mut x_p = DVector::<f64>::zeros(D + 1);
    for (i, &s) in svd.singular_values.iter().enumerate() {
        if s > RANK_TOL * s_max {
            let coef = u.column(i).dot(&b0) / s;
            x_p += v_t.row(i).transpose() * coef;
        }
    }
    for j in 0..=D {
        x_p[j] /= scale[j];
    }
    let pos = |x: &DVector<f64>| SVector::<f64, D>::from_fn(|j, _| x[j + 1]);
    match rank {
        r if r == D + 1 => Ok(Norrdine::Unique(pos(&x_p))),
        r if r == D => {
            // Homogeneous solution: the right singular vector of the zero singular value.
            let i0 = (0..svd.singular_values.len())
                .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
                .unwrap_or(D);
            let mut x_h: DVector<f64> = if svd.singular_values.len() == D + 1 {
                v_t.row(i0).transpose()
            } else {
                // Fewer rows than unknowns: complete the basis of the row space.
                null_vector(&a_s)
            };
            for j in 0..=D {
                x_h[j] /= scale[j];
            }
            // Constraint x_0 = |p|^2 on x_p + t x_h: a t^2 + b t + c = 0.
            let (pp, ph) = (pos(&x_p), pos(&x_h));
            let a = ph.norm_squared();
            let b = 2.0 * pp.dot(&ph) - x_h[0];
            let c = pp.norm_squared() - x_p[0];
            if a <= f64::EPSILON * (1.0 + x_h[0].abs()) {
                return Err(LocalizeError::CollinearGbs);
            }
            let disc = (b * b - 4.0 * a * c).max(0.0).sqrt();
            let t1 = (-b + disc) / (2.0 * a);
            let t2 = (-b - disc) / (2.0 * a);
            Ok(Norrdine::Pair(pp + ph * t1, pp + ph * t2))
        }
        _ => Err(LocalizeError::CollinearGbs),
    }
}

/// A unit vector spanning the null space of a rank-deficient wide or square matrix.
fn null_vector(a: &DMatrix<f64>) -> DVector<f64> {
    // The null space of A is that of A^T A (square, (D+1) x (D+1)); take its smallest eigenvector.
    let ata = a.transpose() * a;
    let eig = ata.symmetric_eigen();
    let i0 = (0..eig.eigenvalues.len())
        .min_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]))
        .unwrap_or(0);
    eig.eigenvectors.column(i0).into_owned()
}

/// The paper's RSS trilateration: invert each reading to a range (eq. (4)), reduce it to a
/// horizontal range with the known altitude (eq. (2)), and solve eq. (16) in closed form (least
/// squares for more than three GBSs).
///
/// The covariance is the first-order propagation of the shadowing through the range inversion and
/// the linear solve: `sigma_d = d / b` (Patwari's `b`), `sigma_{b0,k} = 2 d_k sigma_d`, and
/// `cov = M C_b M^T` with `M` the pseudo-inverse of `A0`. The estimator is unweighted and the
/// inverted ranges are biased, so it is not efficient: the benchmark shows by how much.
///
/// # Errors
/// Those of [`RssEpoch::validate`]; [`LocalizeError::CollinearGbs`] when eq. (17) has two mirror
/// solutions.
pub fn trilaterate(epoch: &RssEpoch) -> Result<Fix, LocalizeError> {
    epoch.validate()?;
    let sites: Vec<Vector2<f64>> = epoch.readings.iter().map(|r| r.gbs.pos_ne_m()).collect();
    let rho_sq: Vec<f64> = epoch
        .readings
        .iter()
        .map(|r| {
            let dz = epoch.uav_down_m - r.gbs.pos_ned_m.z;
            let d = r.range_m();
            d * d - dz * dz
        })
        .collect();
    let pos = match norrdine::<2>(&sites, &rho_sq)? {
        Norrdine::Unique(p) => p,
        Norrdine::Pair(..) => return Err(LocalizeError::CollinearGbs),
    };
    if !pos.iter().all(|v| v.is_finite()) {
        return Err(LocalizeError::NonFinite {
            what: "trilateration solution",
            gbs_id: None,
        });
    }
    // First-order covariance: x = M b0 with M = (A0^T A0)^-1 A0^T.
    let n = sites.len();
    let mut a0 = DMatrix::<f64>::zeros(n, 3);
    let mut c_b = DMatrix::<f64>::zeros(n, n);
    for (k, r) in epoch.readings.iter().enumerate() {
        a0[(k, 0)] = 1.0;
        a0[(k, 1)] = -2.0 * sites[k].x;
        a0[(k, 2)] = -2.0 * sites[k].y;
        let d = r.gbs.distance_m(&pos, epoch.uav_down_m);
        let sigma_d = d / r.gbs.path_loss.patwari_b(r.sigma_db);
        c_b[(k, k)] = (2.0 * d * sigma_d).powi(2);
    }
    let m = a0
        .clone()
        .pseudo_inverse(1e-12)
        .map_err(|_| LocalizeError::SingularInformation)?;
    let cov_x = &m * c_b * m.transpose();
    let cov = Matrix2::new(cov_x[(1, 1)], cov_x[(1, 2)], cov_x[(2, 1)], cov_x[(2, 2)]);
    Ok(Fix {
        pos_ne_m: pos,
        cov_ne_m2: cov,
        iterations: 0,
    })
}
