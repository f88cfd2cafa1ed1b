//! The covariance propagation `P <- F P F^T + Q` over the IMU samples since the last one, its
//! sparse transition, and the schedule of the updates that wait for a current covariance.

use nalgebra::DMatrix;

use super::state::skew;
#[cfg(doc)]
use super::NavParams;
use super::{NavFilter, IB, IBARO, IG, IP, IS, IV};

/// `P <- F P F^T` for a transition `F` given by its diagonal `fd` and off-diagonal entries `fo`
/// (row, column, value): `O(n (n + nnz))` instead of the dense `O(n^3)` (the INS transition has
/// some 60 entries off the diagonal in a 28-state filter). `fp` and `fa` are work buffers.
///
/// Every entry is the first version's sum, term for term (scaled by the diagonal, then the
/// entries of `fo` in order), so the same bits; the work is arranged as contiguous column
/// operations: `G = (F P)^T = P F^T` column by column, which reads the rows of `P` as its columns
/// (`P` is exactly symmetric, see [`NavFilter::symmetrise`]), then `B = (F P) F^T` column by
/// column from `F P = G^T`. (The first version's row pass on `F P` ran at the latency of one
/// add per entry, each on the result of the last.)
pub(super) fn propagate(
    p: &mut DMatrix<f64>,
    fp: &mut DMatrix<f64>,
    fa: &mut DMatrix<f64>,
    fd: &[f64],
    fo: &[(usize, usize, f64)],
) {
    let n = p.nrows();
    // G = (F P)^T: G[:, i] = fd_i P[i, :] + sum v P[j, :], the rows of P read as columns.
    if fp.shape() == p.shape() {
        fp.copy_from(p);
    } else {
        *fp = p.clone();
    }
    apply_transition_columns(fp, p.as_slice(), fd, fo);
    // B = A F^T with A = F P = G^T, into p: B[:, i] = fd_i A[:, i] + sum v A[:, j], from A's
    // columns (contiguous) in a second buffer.
    if fa.shape() != p.shape() {
        *fa = DMatrix::zeros(n, n);
    }
    fp.transpose_to(fa);
    p.copy_from(fa);
    apply_transition_columns(p, fa.as_slice(), fd, fo);
}

/// One pass of [`propagate`]: `dst` holds a copy of the column-major `src`; its column `i`
/// becomes `fd_i src[:, i] + sum over (i, j, v) of v src[:, j]`.
fn apply_transition_columns(
    dst: &mut DMatrix<f64>,
    src: &[f64],
    fd: &[f64],
    fo: &[(usize, usize, f64)],
) {
    let n = dst.nrows();
    for (i, d) in fd.iter().enumerate() {
        if *d != 1.0 {
            dst.column_mut(i).scale_mut(*d);
        }
    }
    let b = dst.as_mut_slice();
    for &(i, j, v) in fo {
        let (bi, aj) = (&mut b[i * n..(i + 1) * n], &src[j * n..(j + 1) * n]);
        for (x, y) in bi.iter_mut().zip(aj) {
            *x += v * y;
        }
    }
}

impl NavFilter {
    /// After a measurement's update, while the covariance is current: the baro innovations
    /// kept ([`NavFilter::fuse_baro_alongside`]) and the drag window when due, so that neither
    /// costs a covariance propagation of its own.
    pub(super) fn fuse_due(&mut self) {
        self.fuse_baro_alongside();
        if self.pending.n == 0 {
            self.close_drag_window();
        }
    }

    /// Propagates the covariance over the IMU samples integrated since its last propagation
    /// ([`NavParams::cov_interval_s`]): `P <- F P F^T + Q` with the first-order transition of
    /// the whole interval `dt` (the samples' mean attitude `R` and NED specific force `f`),
    /// `Q` of white acceleration, gyro noise and the random walks over `dt`, and the Gauss-Markov
    /// decays `exp(-dt / tau)` (the shadowing's over the distance flown). No-op when nothing
    /// is pending.
    pub(super) fn propagate_cov(&mut self) {
        let pd = std::mem::take(&mut self.pending);
        if pd.n == 0 {
            return;
        }
        let dt = pd.dt_s;
        let (r, f_ned) = if pd.n == 1 {
            (pd.last_r_nb, pd.last_f_ned_m_s2)
        } else {
            (pd.r_nb_dt_s / dt, pd.f_ned_dt_m_s / dt)
        };
        let ins = self.params.ins;
        let ia = self.ia();
        let n = self.x.len();
        let n_s = IS + self.gbs.len();
        let pr = &self.params;
        let rho_g = (-dt / pr.gps_gm_tau_s.max(1e-6)).exp();
        let rho_b = (-dt / pr.baro_drift_tau_s.max(1e-6)).exp();
        let rho_s = if pr.rss_corr_dist_m > 0.0 {
            (-pd.dist_m / pr.rss_corr_dist_m).exp()
        } else {
            0.0
        };
        // Sparse: the diagonal and the off-diagonal entries of F, and the entries of Q.
        let mut fd = std::mem::take(&mut self.scratch.fd);
        fd.clear();
        fd.resize(n, 1.0);
        let mut fo = std::mem::take(&mut self.scratch.fo);
        fo.clear();
        for k in 0..3 {
            fo.push((IP + k, IV + k, dt));
        }
        // d v / d b_a = -R dt, d p / d b_a = -R dt^2 / 2.
        for i in 0..3 {
            for j in 0..3 {
                fo.push((IV + i, IB + j, -r[(i, j)] * dt));
                fo.push((IP + i, IB + j, -r[(i, j)] * 0.5 * dt * dt));
            }
        }
        for k in 0..3 {
            fd[IG + k] = rho_g;
        }
        fd[IBARO] = rho_b;
        for k in IS..n_s {
            fd[k] = rho_s;
        }
        if let (Some(id), Some(d)) = (self.idrag(), pr.drag) {
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                fd[g] = rho;
            }
        }
        if let Some(ia) = ia {
            let fx = skew(&f_ned);
            for i in 0..3 {
                for j in 0..3 {
                    fo.push((IV + i, ia + j, -fx[(i, j)] * dt));
                    fo.push((IP + i, ia + j, -fx[(i, j)] * 0.5 * dt * dt));
                    fo.push((ia + i, ia + 3 + j, -r[(i, j)] * dt));
                }
            }
        }
        let mut qv = std::mem::take(&mut self.scratch.qv);
        qv.clear();
        let qa = pr.accel_noise_m_s2_sqrt_hz.powi(2);
        for k in 0..3 {
            // White acceleration of PSD qa: exact discretisation for (p, v).
            qv.push((IP + k, IP + k, qa * dt.powi(3) / 3.0));
            qv.push((IP + k, IV + k, qa * dt.powi(2) / 2.0));
            qv.push((IV + k, IP + k, qa * dt.powi(2) / 2.0));
            qv.push((IV + k, IV + k, qa * dt));
            qv.push((IB + k, IB + k, pr.accel_bias_rw_m_s2_sqrt_s.powi(2) * dt));
        }
        let sg = [
            pr.gps_gm_sigma_h_m,
            pr.gps_gm_sigma_h_m,
            pr.gps_gm_sigma_v_m,
        ];
        for k in 0..3 {
            qv.push((IG + k, IG + k, sg[k].powi(2) * (1.0 - rho_g * rho_g)));
        }
        qv.push((
            IBARO,
            IBARO,
            pr.baro_drift_m.powi(2) * (1.0 - rho_b * rho_b),
        ));
        for k in IS..n_s {
            qv.push((k, k, self.shadow_var_db2[k - IS] * (1.0 - rho_s * rho_s)));
        }
        if let (Some(ia), Some(ins)) = (ia, ins) {
            for k in 0..3 {
                qv.push((ia + k, ia + k, ins.gyro_noise_rad_s_sqrt_hz.powi(2) * dt));
                qv.push((
                    ia + 3 + k,
                    ia + 3 + k,
                    ins.gyro_bias_rw_rad_s_sqrt_s.powi(2) * dt,
                ));
            }
        }
        if let (Some(id), Some(d)) = (self.idrag(), pr.drag) {
            qv.push((id, id, d.k_rw_per_m_sqrt_s.powi(2) * dt));
            qv.push((id + 1, id + 1, d.mu_rw_per_s_sqrt_s.powi(2) * dt));
            let qw = d.wind_rw_in_air().powi(2);
            qv.push((id + 2, id + 2, qw * dt));
            qv.push((id + 3, id + 3, qw * dt));
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                qv.push((g, g, d.gust_sigma_m_s.powi(2) * (1.0 - rho * rho)));
            }
        }
        // Zero entries (the diagonal of [f]x, ...) add exact zeros: dropped.
        fo.retain(|e| e.2 != 0.0);
        let sc = &mut *self.scratch;
        propagate(&mut self.p, &mut sc.fp, &mut sc.fa, &fd, &fo);
        for &(i, j, v) in &qv {
            self.p[(i, j)] += v;
        }
        self.scratch.fd = fd;
        self.scratch.fo = fo;
        self.scratch.qv = qv;
        self.symmetrise();
    }
}
