//! Drag fusion ([`NavParams::drag`]): the body-x/y specific force averaged over a window read
//! as the air drag, the drag and wind states, the wind's start from one inverted reading and
//! the gust states switched on in gusty air.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::state::skew;
#[cfg(doc)]
use super::{DragParams, NavParams};
use super::{Innovation, NavFilter, GRAVITY_M_S2, IB, IV};

/// Spreads of the gust states [`DragParams::auto_gusts`] sets, m/s: not below the first (a
/// smaller excess is the model's noise), not above the second.
const MIN_AUTO_GUST_M_S: f64 = 0.2;
const MAX_AUTO_GUST_M_S: f64 = 3.0;

/// The drag update leaves the attitude and the IMU biases alone ([`DragParams::corrects_attitude`])
/// once its adaptive noise variance exceeds the model's by this factor. Measured: in calm air
/// (the default campaign) it never does, at 1.3, 2 or 4; in 1 m/s gusts 1.3 kept the roll
/// error before the fault at 0.007 rad, 2 at 0.015, 4 at 0.035.
const GUST_NOISE_RATIO: f64 = 1.3;

impl NavFilter {
    /// Initialises the mean wind from one drag reading by inverting the drag model for the
    /// air velocity (the vertical air velocity taken as the vertical velocity: no vertical
    /// wind), at the first airborne window. An EKF update from the prior (wind 0 +- 3 m/s) would
    /// linearise the quadratic drag at zero airspeed, where it has no slope, and overshoot: in a
    /// 3.6 m/s wind its first step put the wind at 10 m/s and halved the drag coefficient.
    fn init_wind(&mut self, f_mean_b: &Vector3<f64>, r_nb: &Matrix3<f64>, s: f64) {
        let (Some(id), Some(d)) = (self.idrag(), self.params.drag) else {
            return;
        };
        let Some(u_ned) = self.invert_drag(f_mean_b, r_nb, s) else {
            return;
        };
        let w = self.vel_ned_m_s() - u_ned;
        if !(w.x.is_finite() && w.y.is_finite()) {
            return;
        }
        let a = u_ned.xy().norm();
        // What one reading leaves: the speed's share of the coefficients' uncertainty.
        let var = (0.2 * a).max(0.5).min(d.wind_sigma_m_s).powi(2);
        self.reset_state(id + 2, w.x, var);
        self.reset_state(id + 3, w.y, var);
        self.wind_initialised = true;
    }

    /// The air velocity (NED, m/s) one drag reading gives on its own, by inverting the drag
    /// model with the current coefficients, accelerometer bias and attitude: `|f| = (k |u| + mu
    /// s) |u_xy|` is increasing in `|u_xy|` (bisection), the vertical air velocity taken as the
    /// vertical velocity (no vertical wind). `None` without drag fusion or when degenerate.
    fn invert_drag(
        &self,
        f_mean_b: &Vector3<f64>,
        r_nb: &Matrix3<f64>,
        s: f64,
    ) -> Option<Vector3<f64>> {
        let id = self.idrag()?;
        let k = self.x[id].max(0.0);
        let mu = self.x[id + 1].max(0.0);
        let ba = self.accel_bias_m_s2();
        let f_xy = nalgebra::Vector2::new(f_mean_b.x - ba.x, f_mean_b.y - ba.y);
        let v = self.vel_ned_m_s();
        let force = |a: f64| (k * (a * a + v.z * v.z).sqrt() + mu * s) * a;
        let target = f_xy.norm();
        let (mut lo, mut hi) = (0.0, 1.0);
        while force(hi) < target && hi < 64.0 {
            hi *= 2.0;
        }
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if force(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let a = 0.5 * (lo + hi);
        let c = k * (a * a + v.z * v.z).sqrt() + mu * s;
        if !(c > 1e-9) || !a.is_finite() {
            return None;
        }
        let (ux, uy) = (-f_xy.x / c, -f_xy.y / c);
        // The body-z air velocity that makes the NED vertical one v_z.
        let r22 = r_nb[(2, 2)];
        let uz = if r22.abs() > 0.5 {
            (v.z - r_nb[(2, 0)] * ux - r_nb[(2, 1)] * uy) / r22
        } else {
            0.0
        };
        let u = r_nb * Vector3::new(ux, uy, uz);
        u.iter().all(|c| c.is_finite()).then_some(u)
    }

    /// The air velocity (NED, m/s) the drag read on its own in the window whose middle is
    /// nearest `t_s` (within 0.15 s; the last eight windows are kept), for an air-data check of GPS
    /// ([`crate::detect::air_data`]). `None` without drag fusion, on the ground, or when no
    /// window is that close.
    pub fn drag_airspeed_at(&self, t_s: f64) -> Option<Vector3<f64>> {
        self.airspeeds
            .iter()
            .filter(|(t, _)| (t - t_s).abs() <= 0.15)
            .min_by(|a, b| (a.0 - t_s).abs().total_cmp(&(b.0 - t_s).abs()))
            .map(|(_, u)| *u)
    }

    /// Tells the filter whether the vehicle flies (e.g. MAVLink's landed state): the drag is
    /// fused only in the air ([`NavParams::drag`]). Default false.
    pub fn set_airborne(&mut self, airborne: bool) {
        if !airborne {
            self.drag_sum_b = Vector3::zeros();
            self.drag_window_s = 0.0;
            self.airspeeds.clear();
        }
        self.airborne = airborne;
    }

    /// Index of the drag states (coefficient, rotor drag, mean wind north and east, gust north
    /// and east), with drag fusion.
    pub(super) fn idrag(&self) -> Option<usize> {
        self.params.drag.map(|_| self.x.len() - 6)
    }

    /// The wind the drag is taken against: the mean plus the gust (NED, m/s, no vertical part).
    fn wind_of(&self, id: usize) -> Vector3<f64> {
        Vector3::new(
            self.x[id + 2] + self.x[id + 4],
            self.x[id + 3] + self.x[id + 5],
            0.0,
        )
    }

    /// Restarts the drag coefficient's estimate at `k_per_m` with relative standard deviation
    /// `rel_sigma` (e.g. from the vehicle's stated ballistic coefficient), uncorrelated with the
    /// other states. No-op without drag fusion or for a non-positive `k_per_m`.
    pub fn set_drag_coefficient(&mut self, k_per_m: f64, rel_sigma: f64) {
        if let Some(id) = self.idrag() {
            self.restart_state(id, k_per_m, rel_sigma);
        }
    }

    /// Restarts the rotor drag's estimate at `mu_per_s` (e.g. from the vehicle's `EKF2_MCOEF`)
    /// with relative standard deviation `rel_sigma`, as [`NavFilter::set_drag_coefficient`].
    pub fn set_rotor_drag(&mut self, mu_per_s: f64, rel_sigma: f64) {
        if let Some(id) = self.idrag() {
            self.restart_state(id + 1, mu_per_s, rel_sigma);
        }
    }

    /// Raises the gust states' standard deviation per axis to `sigma_m_s` (at most
    /// `MAX_AUTO_GUST_M_S`): their Gauss-Markov process from here on, and their variance
    /// inflated by the difference (the estimates and their correlations kept). With drag
    /// fusion and a finite sigma above the current one, else a no-op.
    pub fn set_gusts(&mut self, sigma_m_s: f64) {
        let (Some(id), Some(d)) = (self.idrag(), self.params.drag) else {
            return;
        };
        let sigma = sigma_m_s.min(MAX_AUTO_GUST_M_S);
        if !(sigma.is_finite() && sigma > d.gust_sigma_m_s) {
            return;
        }
        self.propagate_cov();
        let extra = sigma * sigma - d.gust_sigma_m_s * d.gust_sigma_m_s;
        for g in [id + 4, id + 5] {
            self.p[(g, g)] += extra;
        }
        if let Some(d) = self.params.drag.as_mut() {
            d.gust_sigma_m_s = sigma;
        }
    }

    /// The rotor drag coefficient `mu` (1/s), with drag fusion.
    pub fn rotor_drag_per_s(&self) -> Option<f64> {
        self.idrag().map(|id| self.x[id + 1])
    }

    /// The drag coefficient `k` (1/m) and the wind (NED, m/s, no vertical part), with drag
    /// fusion ([`NavParams::drag`]).
    pub fn drag_k_and_wind(&self) -> Option<(f64, Vector3<f64>)> {
        let id = self.idrag()?;
        Some((self.x[id], self.wind_of(id)))
    }

    /// The drag window ([`DragParams::interval_s`]), once it has lasted the interval: its mean
    /// specific force is fused as the drag (or initialises the wind) and read as an airspeed
    /// ([`NavFilter::drag_airspeed_at`]); a new window starts.
    pub(super) fn close_drag_window(&mut self) {
        let Some(d) = self.params.drag.filter(|_| self.airborne) else {
            return;
        };
        if self.drag_window_s < d.interval_s - 1e-9 {
            return;
        }
        let f_mean_b = self.drag_sum_b / self.drag_window_s;
        let window_s = self.drag_window_s;
        // The attitude as of now: an update since the last prediction may have moved the
        // strapdown attitude (its error state is then zero about the new one).
        let r = match (self.ia(), self.q_nb) {
            (Some(_), Some(q)) => q.to_rotation_matrix().into_inner(),
            _ => self.drag_r_nb,
        };
        self.drag_sum_b = Vector3::zeros();
        self.drag_window_s = 0.0;
        // Thrust over hover thrust, from the measured specific force along body z.
        let s = (-(f_mean_b.z - self.accel_bias_m_s2().z) / GRAVITY_M_S2).max(0.0);
        if let Some(u) = self.invert_drag(&f_mean_b, &r, s) {
            // At the window's middle, as the drag is fused.
            self.airspeeds.push_back((self.t_s - 0.5 * window_s, u));
            if self.airspeeds.len() > 8 {
                self.airspeeds.pop_front();
            }
        }
        if self.wind_initialised {
            self.fuse_drag(&f_mean_b, s, window_s, &r);
        } else {
            self.init_wind(&f_mean_b, &r, s);
        }
    }

    /// Fuses the body-x/y specific force averaged over a window (`f_mean_b`, m/s^2) as the air
    /// drag, gated: `z = [R^T (-k |u| u - mu s u)]_xy + b_a,xy`, `u = v - w`, `s = -f_z / g` (see the module
    /// documentation), `u` taken at the middle of the `window_s` the force was averaged over
    /// (`v - a window / 2`: at 2 m/s^2 and 4 m/s the end of a 0.1 s window reads 0.07 m/s^2 more
    /// drag than its mean, more than the noise). `r_nb` is the attitude used for the last
    /// prediction. Returns the innovation, or `None` without drag fusion or when gated out.
    pub(super) fn fuse_drag(
        &mut self,
        f_mean_b: &Vector3<f64>,
        s: f64,
        window_s: f64,
        r_nb: &Matrix3<f64>,
    ) -> Option<Innovation> {
        let d = self.params.drag?;
        let id = self.idrag()?;
        if !f_mean_b.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.propagate_cov();
        let k = self.x[id].max(0.0);
        let mu = self.x[id + 1].max(0.0);
        let v_mid = self.vel_ned_m_s() - self.accel_avg_ned_m_s2 * (0.5 * window_s);
        let u = v_mid - self.wind_of(id);
        let speed = u.norm();
        // The body-x/y rows of R^T g, g = -k |u| u - mu s u (the rotor drag has no body-z part,
        // and only the x/y rows are measured).
        let g = -k * speed * u - mu * s * u;
        let rt = r_nb.transpose();
        let ba = self.accel_bias_m_s2();
        let pred_b = rt * g + ba;
        // dg/du = -k (|u| I + u u^T / |u|) - mu s I.
        let dg_du = if speed > 1e-6 {
            -k * (Matrix3::identity() * speed + u * u.transpose() / speed)
        } else {
            Matrix3::zeros()
        } - Matrix3::identity() * (mu * s);
        let dh_du = rt * dg_du;
        let dh_dk = rt * (-speed * u);
        let dh_dmu = rt * (-s * u);
        let n = self.x.len();
        let mut h = DMatrix::zeros(2, n);
        let mut nu = DVector::zeros(2);
        for row in 0..2 {
            for j in 0..3 {
                h[(row, IV + j)] = dh_du[(row, j)];
            }
            for (mean, gust, axis) in [(id + 2, id + 4, 0), (id + 3, id + 5, 1)] {
                h[(row, mean)] = -dh_du[(row, axis)];
                h[(row, gust)] = -dh_du[(row, axis)];
            }
            h[(row, id)] = dh_dk[row];
            h[(row, id + 1)] = dh_dmu[row];
            h[(row, IB + row)] = 1.0;
            nu[row] = f_mean_b[row] - pred_b[row];
        }
        if let Some(ia) = self.ia() {
            // R = Exp(dtheta) R_hat: R^T g = R_hat^T g + R_hat^T [g]x dtheta.
            let dh_dth = rt * skew(&g);
            for row in 0..2 {
                for j in 0..3 {
                    h[(row, ia + j)] = dh_dth[(row, j)];
                }
            }
        }
        // Innovation-based adaptive noise (Mehra 1972): E[nu^2] = H P H^T + R, so the excess of
        // the innovations' mean square over H P H^T is noise the model does not have (gusts
        // read as drag): the drag is trusted less in gusty air, not at all differently in calm.
        let mut r = DMatrix::from_diagonal_element(2, 2, d.accel_sigma_m_s2.powi(2));
        // The gust variance the excess would be, per row: a gust moves the row by
        // dh/du_xy (per axis, isotropic), so its share of the row's variance is sigma_g^2
        // |dh/du_xy|^2.
        let (mut gust_var_m2_s2, mut gust_rows) = (0.0, 0.0);
        if d.adaptive_tau_s > 0.0 {
            // Per window: they last one to two intervals (DragParams::interval_s).
            let a = (window_s / d.adaptive_tau_s).min(1.0);
            let mut nz = std::mem::take(&mut self.scratch.drag_nz);
            for row in 0..2 {
                // (H P H^T)_rr over the row's non-zero entries (a dozen of the n), from the
                // columns of the column-major 2 x n `h`.
                nz.clear();
                for (k, column) in h.as_slice().chunks_exact(2).enumerate() {
                    if column[row] != 0.0 {
                        nz.push((k, column[row]));
                    }
                }
                let hph: f64 = nz
                    .iter()
                    .map(|&(k, hk)| hk * nz.iter().map(|&(l, hl)| self.p[(k, l)] * hl).sum::<f64>())
                    .sum();
                self.drag_nu2[row] += (nu[row] * nu[row] - self.drag_nu2[row]) * a;
                let extra = self.drag_nu2[row] - hph;
                // Down to the floor in calm air (DragParams::accel_sigma_min_m_s2).
                let floor = d.accel_sigma_min_m_s2.min(d.accel_sigma_m_s2);
                r[(row, row)] = extra.max(floor.powi(2));
                // The excess over the model's own noise.
                let slope2 = dh_du[(row, 0)].powi(2) + dh_du[(row, 1)].powi(2);
                if slope2 > 1e-6 {
                    let excess = extra - d.accel_sigma_m_s2.powi(2);
                    gust_var_m2_s2 += excess.max(0.0) / slope2;
                    gust_rows += 1.0;
                }
            }
            self.scratch.drag_nz = nz;
        }
        let innov = self.innovation(h, nu, r);
        if innov.nis > d.gate_sd.powi(2) * 2.0 {
            return None;
        }
        // Gusty air: the adaptive noise has grown over the model's (the innovations carry
        // variance the drag model does not explain).
        let base = d.accel_sigma_m_s2.powi(2);
        let gusty = innov.r[(0, 0)].max(innov.r[(1, 1)]) > GUST_NOISE_RATIO * base;
        let schmidt: Option<Vec<usize>> =
            self.ia()
                .filter(|_| !d.corrects_attitude && gusty)
                .map(|ia| {
                    (0..n)
                        .filter(|&i| !(ia..ia + 6).contains(&i) && !(IB..IB + 3).contains(&i))
                        .collect()
                });
        self.fuse_rows(&innov, schmidt.as_deref());
        self.fuse_baro_alongside();
        if d.auto_gusts && gusty {
            // Gusts from here on, as states whose spread the excess measured (only ever
            // raised, by a fifth at least, so their variance is not inflated on every update).
            let sigma = (gust_var_m2_s2 / f64::max(gust_rows, 1.0)).sqrt();
            if sigma > 1.2 * d.gust_sigma_m_s && sigma >= MIN_AUTO_GUST_M_S {
                self.set_gusts(sigma);
            }
        }
        Some(innov)
    }
}
