//! RSS fusion in dB (eq. (4)): one gated Schmidt update per reading, with the LOS/NLOS
//! mixture of eq. (1) when the environment is known.

#[cfg(doc)]
use super::NavParams;
use super::{LosMixture, NavFilter, IP, IS, IV};
use crate::localize::rss::{LN_10, MIN_DISTANCE_M};

/// Variance of the eq. (1) LOS/NLOS mixture about its mean, dB^2:
/// `P sl^2 + (1 - P)(sn^2 + L^2) - ((1 - P) L)^2`.
pub(crate) fn mixture_var_db2(p_los: f64, sigma_los_db: f64, m: &LosMixture) -> f64 {
    let (sl, sn, l) = (sigma_los_db, m.sigma_nlos_db, m.nlos_extra_db);
    p_los * sl * sl + (1.0 - p_los) * (sn * sn + l * l) - ((1.0 - p_los) * l).powi(2)
}

impl NavFilter {
    /// Fuses RSS readings `(gbs id, rss dBm)` directly in dB: `z_k = P0 - 10 alpha log10 d_k(p) +
    /// s_k + w_k` (eq. (4), `d_k` the 3-D distance of eq. (2)), one scalar update per reading,
    /// each gated at [`NavParams::rss_gate_sd`]. Returns how many were fused; readings of unknown
    /// GBSs or non-finite values are skipped.
    pub fn fuse_rss(&mut self, readings: &[(u8, f64)]) -> usize {
        // Before the mixture's variance of a link changes: the pending samples' shadowing `Q`
        // is the variance in force while they were integrated. Then a due drag window
        // (DragParams::interval_s).
        self.propagate_cov();
        self.close_drag_window();
        let mut fused = 0;
        for &(id, rss_dbm) in readings {
            let Some(k) = self.gbs.iter().position(|g| g.id == id) else {
                continue;
            };
            if !rss_dbm.is_finite() {
                continue;
            }
            let g = self.gbs[k];
            let pos = self.pos_ned_m();
            let delta = pos - g.pos_ned_m;
            let d = delta.norm().max(MIN_DISTANCE_M);
            let mut pred = g.path_loss.mean_rss_dbm(d) + self.x[IS + k];
            let grad = delta * (-10.0 * g.path_loss.alpha / (LN_10 * d * d));
            let h = [
                (IP, grad[0]),
                (IP + 1, grad[1]),
                (IP + 2, grad[2]),
                (IS + k, 1.0),
            ];
            let mut r_var = self.params.rss_white_db.powi(2);
            if let Some(mx) = self.params.los_mixture {
                // Eq. (1) at the estimate's elevation above the GBS antenna.
                let p_los = crate::localize::los_probability(&mx, &delta);
                let l = mx.nlos_extra_db;
                if self.params.rss_los_posterior {
                    // Posterior LOS/NLOS weights of this reading, each mode a Gaussian about
                    // its own mean: the link's state is read off the reading instead of
                    // taking the prior mixture's mean, whose residual for a reading in either
                    // mode is ~(1 - P) L or P L, at face value a position error.
                    let hph = self.scalar_hp(&h);
                    let extra = (mx.sigma_nlos_db.powi(2)
                        - self.params.rss_shadow_sigma_db.powi(2))
                    .max(0.0);
                    let (s_l, s_n) = (hph + r_var, hph + r_var + extra);
                    let (nu_l, nu_n) = (rss_dbm - pred, rss_dbm - (pred - l));
                    let lik = |nu: f64, s: f64| (-0.5 * nu * nu / s).exp() / s.sqrt();
                    // Prior of this reading: the link's tracked state, pulled towards eq. (1)
                    // by what it forgot since the last reading.
                    let tracked = self.los_prob[k];
                    let prior = if tracked.is_finite() {
                        let keep = (2.0 * (tracked - 0.5)).abs();
                        keep * tracked + (1.0 - keep) * p_los
                    } else {
                        p_los
                    };
                    let a = prior * lik(nu_l, s_l);
                    let b = (1.0 - prior) * lik(nu_n, s_n);
                    let w_n = if a + b > 0.0 {
                        b / (a + b)
                    } else {
                        1.0 - prior
                    };
                    self.los_prob[k] = (1.0 - w_n).clamp(0.001, 0.999);
                    pred -= w_n * l;
                    r_var += w_n * extra + w_n * (1.0 - w_n) * l * l;
                } else {
                    pred -= (1.0 - p_los) * l;
                    self.shadow_var_db2[k] =
                        mixture_var_db2(p_los, self.params.rss_shadow_sigma_db, &mx);
                }
            }
            // An RSS reading corrects the position, velocity and its link's shadowing only:
            // through their correlations with a position error of tens of metres, a reading in
            // dB would otherwise also move the tilt and the biases, whose errors then feed back
            // into the dead reckoning (measured: divergence to kilometres on dense_gbs).
            let rows = [IP, IP + 1, IP + 2, IV, IV + 1, IV + 2, IS + k];
            let gate = self.params.rss_gate_sd.powi(2);
            let (_, accepted) =
                self.fuse_scalar(&h, rss_dbm - pred, r_var, Some(&rows), |i| i.nis <= gate);
            if accepted {
                fused += 1;
            }
        }
        self.fuse_due();
        fused
    }
}
