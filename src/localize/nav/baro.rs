//! Baro fusion: `z = -p_d + drift`, the innovations of the readings in between averaged and
//! fused once per [`NavParams::baro_interval_s`], and kept in step with every other update.

#[cfg(doc)]
use super::NavParams;
use super::{NavFilter, ScalarInnovation, IBARO, IP};

/// The baro's measurement row: `z = -p_d + drift`.
const BARO_H: [(usize, f64); 2] = [(IP + 2, -1.0), (IBARO, 1.0)];

impl NavFilter {
    /// The baro's prediction `-p_d + drift`, m up (its row is [`BARO_H`]).
    pub(super) fn baro_prediction_m(&self) -> f64 {
        -self.x[IP + 2] + self.x[IBARO]
    }

    /// After an update moved the state: the kept baro innovations
    /// ([`NavParams::baro_interval_s`]) are against the state before it, each off by the
    /// update's change of the prediction (`h0` before it), which they would count again.
    pub(super) fn rebase_kept_baro(&mut self, h0_m: f64) {
        if self.baro_n > 0 {
            self.baro_nu_sum_m -= f64::from(self.baro_n) * (self.baro_prediction_m() - h0_m);
        }
    }

    /// Fuses a baro altitude (m above the origin, up positive): `z = -p_d + drift`. With
    /// [`NavParams::baro_interval_s`] the innovation is kept, and the mean of those since the
    /// last fusion is fused once the interval has passed, with the variance of a mean of white
    /// noise (`sigma^2 / count`); the kept innovations are moved by every other update's change
    /// of the prediction, which they would otherwise count again. Returns the fused innovation,
    /// or `None` while it waits or for a non-finite altitude (with the interval 0, the
    /// innovation of every reading, a non-finite one returned but not fused).
    pub fn fuse_baro(&mut self, alt_m: f64) -> Option<ScalarInnovation> {
        let nu = alt_m - self.baro_prediction_m();
        let interval_s = self.params.baro_interval_s;
        if interval_s <= 0.0 {
            let r_var = self.params.baro_noise_m.powi(2);
            return Some(
                self.fuse_scalar(&BARO_H, nu, r_var, None, |_| alt_m.is_finite())
                    .0,
            );
        }
        if !nu.is_finite() {
            return None;
        }
        self.baro_nu_sum_m += nu;
        self.baro_n += 1;
        if self.t_s - self.last_baro_fuse_s < 2.0 * interval_s - 1e-9 {
            return None;
        }
        self.fuse_baro_batch()
    }

    /// Fuses the mean of the baro innovations kept by [`NavFilter::fuse_baro`], if any.
    fn fuse_baro_batch(&mut self) -> Option<ScalarInnovation> {
        if self.baro_n == 0 {
            return None;
        }
        let count = f64::from(self.baro_n);
        let nu_mean = self.baro_nu_sum_m / count;
        let r_var = self.params.baro_noise_m.powi(2) / count;
        self.baro_nu_sum_m = 0.0;
        self.baro_n = 0;
        self.last_baro_fuse_s = self.t_s;
        Some(self.fuse_scalar(&BARO_H, nu_mean, r_var, None, |_| true).0)
    }

    /// After another measurement's update, while the covariance is current: the kept baro
    /// innovations are fused too once [`NavParams::baro_interval_s`] has passed since the last
    /// baro fusion, so that the baro costs no covariance propagation of its own (it waits at
    /// most twice the interval, [`NavFilter::fuse_baro`]).
    pub(super) fn fuse_baro_alongside(&mut self) {
        let interval_s = self.params.baro_interval_s;
        if interval_s > 0.0
            && self.baro_n > 0
            && self.pending.n == 0
            && self.t_s - self.last_baro_fuse_s >= interval_s - 1e-9
        {
            self.fuse_baro_batch();
        }
    }
}
