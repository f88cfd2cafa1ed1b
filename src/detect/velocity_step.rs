//! IMU velocity consistency: a step in the GPS velocity that the accelerometer did not feel.
//!
//! A consistent spoofer drags the fix at a rate `r` and reports the dragged velocity, so the GPS
//! velocity jumps by `r` at the onset while the vehicle does not accelerate. The navigation filter
//! follows such a drag within a few fixes (its process noise is sized for manoeuvres), so its
//! innovation never shows it; this test therefore keeps its own reference, the horizontal velocity
//! integrated from the rotated specific force alone, `V(t) = int (R_nb f_b + g) dt` (no GPS, no
//! filter), and looks for a step in `d_k = v_gps,k - V(t_k - latency)`.
//!
//! Over the fixes of the last `window_s`, per horizontal axis, with `tau` the time since the
//! window's first fix:
//!
//! `d(tau) = a + b tau + c H(tau - tau_s) + w(tau) + e`                                       (1)
//!
//! - `a`: the integration constant (the unknown initial velocity);
//! - `b`: a constant acceleration error over the window (accelerometer bias, `g` times the tilt
//!   error of the attitude estimate);
//! - `c`: the step at the candidate change time `tau_s`;
//! - `w`: the velocity error of the acceleration error that is not constant, a random walk whose
//!   variance grows by `q_a^2 dt + (sigma_a dt)^2` per IMU interval `dt` (`q_a` the white
//!   acceleration error density; `sigma_a` the error of one point sample held over the interval,
//!   which dominates when the IMU is sparse, e.g. a 10 Hz log): `cov(w_i, w_j) = W(min(t_i, t_j))`;
//! - `e`: the receiver's white velocity noise, `sigma_v` per axis.
//!
//! Generalised least squares (Aitken 1935) with `Sigma = sigma_v^2 I + W`, `X = [1, tau, H]`:
//! `beta = (X^T Sigma^-1 X)^-1 X^T Sigma^-1 d`, `var(c_hat) = [(X^T Sigma^-1 X)^-1]_33`, the same for
//! both axes. The Wald statistic `(c_N^2 + c_E^2) / var(c_hat)` is chi-square with 2 dof under H0
//! (no step); it is tested for each candidate `tau_s` with `after_s` (a grid from `min_after_s` to
//! `max_after_s`) of fixes after it, at `p_false_alarm / number of candidates` each (Bonferroni).
//! The onset estimate is the candidate change time that crossed.
//!
//! The reference's error is what limits the test. With the autopilot's attitude (its complementary
//! filter swings the tilt error by 0.3-0.5 deg over 8-10 s in steady cruise in the SITL) it
//! needs the loose defaults below; with the companion's strapdown INS, bias removed
//! ([`super::monitor::ins_reference_accel`], [`VelocityStepParams::ins_reference`]), a 30 s window
//! and a tenth of the acceleration error hold.
//!
//! The model is checked, not assumed: `tests/detect_velocity_step.rs` measures the statistic's
//! tail under (1), and `rcaapf bench detect` counts false alarms over 10 h of SITL flight, where
//! the reference error is the autopilot's real tilt error (up to ~1 deg).

use std::collections::VecDeque;

use nalgebra::{DMatrix, Vector2, Vector3};

use super::stats::chi2_threshold;
use super::{Alarm, AlarmKind};
use crate::work::Work;

/// Settings of [`VelocityStep`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityStepParams {
    /// Window of fixes the model (1) is fitted to, s. Default 8.
    pub window_s: f64,
    /// Shortest and longest time after the candidate change, s, and the grid step between
    /// candidates. Defaults 1.0, 4.0, 0.5 (seven candidates).
    pub min_after_s: f64,
    pub max_after_s: f64,
    pub after_step_s: f64,
    /// Receiver velocity white noise per axis, m/s. Default 0.1.
    pub vel_sigma_m_s: f64,
    /// Time from the receiver's measurement to the fix's arrival, s. Default 0.1.
    pub latency_s: f64,
    /// White acceleration error density `q_a` (attitude-estimate error times `g`, not constant
    /// over the window), m/s^2/sqrt(Hz). Default 0.02.
    pub accel_noise_m_s2_sqrt_hz: f64,
    /// Error of one held point sample of the specific force, m/s^2 (vibration and manoeuvre
    /// content between samples). Default 0.3.
    pub accel_sample_sigma_m_s2: f64,
    /// False-alarm probability per fix, split over the candidates. Default 1e-7 (threshold
    /// 36.1, 6.0 sigma for seven candidates; one false alarm per ~280 h of flight at 10 Hz if
    /// the model held exactly; none in 570 fault-free flights of the four shipped calm and
    /// gusty scenarios, ~22 h, even at 1e-6). At 1e-9 (45.3, 6.7 sigma) drags of 0.2-0.4 m/s
    /// were missed about half the time: 18 of the 32 failures in 2800 campaign draws, against
    /// 11 of 25 at 1e-7 (11 of 18 with the freeze test's vertical too). 1e-6 false-alarmed
    /// once in the 2 h synthetic run of `tests/detect_velocity_step.rs` under its own model.
    pub p_false_alarm: f64,
    /// Degree of the polynomial trend removed with the step: 1 (constant acceleration error
    /// over the window) or 2 (one that also changes linearly). Default 2: the tilt error of the
    /// autopilot's attitude estimate (up to ~1 deg, i.e. 0.17 m/s^2, in the SITL) drifts during
    /// manoeuvres; removing its linear change lets `accel_noise_m_s2_sqrt_hz` stay small.
    pub trend_degree: usize,
    /// Below this height above the origin (the filter's estimate), m, the window is emptied and
    /// nothing is tested: ground contact stops the vehicle without the IMU feeling it in the SITL
    /// (velocity zeroed, attitude levelled), and a real touchdown is no spoofing case. Default 5.
    pub min_height_m: f64,
}

impl Default for VelocityStepParams {
    fn default() -> Self {
        Self {
            window_s: 8.0,
            min_after_s: 1.0,
            max_after_s: 4.0,
            after_step_s: 0.5,
            vel_sigma_m_s: 0.1,
            latency_s: 0.1,
            accel_noise_m_s2_sqrt_hz: 0.02,
            accel_sample_sigma_m_s2: 0.3,
            p_false_alarm: 1e-7,
            trend_degree: 2,
            min_height_m: 5.0,
        }
    }
}

impl VelocityStepParams {
    /// The settings for a reference rotated by an attitude whose error changes slowly (the
    /// companion's strapdown INS, its accelerometer bias removed: [`super::monitor::ins_reference_accel`]),
    /// not the autopilot's: over a 30 s window with candidates 1-15 s after the change, a white
    /// acceleration error of 0.005 m/s^2/sqrt(Hz) and no sample term. The autopilot's attitude
    /// filter in the SITL swings its tilt error by 0.3-0.5 deg over 8-10 s in steady cruise, which
    /// this model does not carry (with that attitude, this model over a 20 s window false-alarmed in
    /// 100 of 100 fault-free flights).
    pub fn ins_reference() -> Self {
        Self {
            window_s: 30.0,
            max_after_s: 15.0,
            after_step_s: 1.0,
            accel_noise_m_s2_sqrt_hz: 0.005,
            accel_sample_sigma_m_s2: 0.0,
            ..Self::default()
        }
    }

    /// The candidate times after the change, s.
    pub fn candidates_after_s(&self) -> Vec<f64> {
        let step = self.after_step_s.max(0.05);
        let mut out = Vec::new();
        let mut a = self.min_after_s.max(step);
        while a <= self.max_after_s + 1e-9 && a < self.window_s {
            out.push(a);
            a += step;
        }
        out
    }

    /// The chi-square (2 dof) threshold of each candidate.
    pub fn threshold(&self) -> f64 {
        let n = self.candidates_after_s().len().max(1);
        chi2_threshold(self.p_false_alarm / n as f64, 2)
    }
}

/// One point of the integrated reference: time, horizontal velocity, accumulated variance `W`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RefPoint {
    t_s: f64,
    vel_ne_m_s: Vector2<f64>,
    var_m2_s2: f64,
}

/// One fix in the window: time, residual `d`, reference variance `W` at the measurement time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t_s: f64,
    d_ne_m_s: Vector2<f64>,
    var_m2_s2: f64,
}

/// The test. `&mut`: it integrates the IMU and keeps the window of residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityStep {
    /// Settings.
    pub params: VelocityStepParams,
    threshold: f64,
    reference: VecDeque<RefPoint>,
    window: VecDeque<Sample>,
    last_statistic: f64,
    work: Work<Buffers>,
}

/// Work buffers of [`VelocityStep::best_step`], so that a fix does not allocate (in a
/// [`Work`]: not part of the test's state).
#[derive(Debug, Default)]
struct Buffers {
    /// Per fix: the whitening's Kalman gain and `1 / sqrt(S_i)`.
    gain: Vec<f64>,
    inv_sd: Vec<f64>,
    /// The whitened trend columns, residual axes and candidate step.
    cols: Vec<Vec<f64>>,
    d: [Vec<f64>; 2],
    step: Vec<f64>,
    /// `X^T Sigma^-1 X` and its inverse.
    m: DMatrix<f64>,
    m_inv: DMatrix<f64>,
}

impl VelocityStep {
    /// A test with the given settings.
    pub fn new(params: VelocityStepParams) -> Self {
        Self {
            params,
            threshold: params.threshold(),
            reference: VecDeque::new(),
            window: VecDeque::new(),
            last_statistic: 0.0,
            work: Work::default(),
        }
    }

    /// The chi-square threshold of each candidate.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The largest statistic over the candidates at the last fix (0 before the window fills).
    pub fn statistic(&self) -> f64 {
        self.last_statistic
    }

    /// Forgets the reference and the window (e.g. after a gap in the IMU stream).
    pub fn reset(&mut self) {
        self.reference.clear();
        self.clear_window();
    }

    /// Forgets the window of residuals (not the reference): nothing is tested until it refills.
    pub fn clear_window(&mut self) {
        self.window.clear();
        self.last_statistic = 0.0;
    }

    /// One IMU interval ending at `t_s`, of `dt_s`, with the rotated specific force plus gravity
    /// (`R_nb f_b + g`, NED m/s^2), held over the interval. Non-finite input or a non-positive
    /// interval is ignored; an interval longer than the window restarts the reference.
    pub fn on_imu(&mut self, t_s: f64, dt_s: f64, accel_ned_m_s2: &Vector3<f64>) {
        let sigma = self.params.accel_sample_sigma_m_s2;
        self.on_imu_with_sample_sigma(t_s, dt_s, accel_ned_m_s2, sigma);
    }

    /// [`VelocityStep::on_imu`] with the error of this interval's specific force given
    /// (`sample_sigma_m_s2` in place of [`VelocityStepParams::accel_sample_sigma_m_s2`]), e.g.
    /// for an interval bridged over samples lost on the link.
    pub fn on_imu_with_sample_sigma(
        &mut self,
        t_s: f64,
        dt_s: f64,
        accel_ned_m_s2: &Vector3<f64>,
        sample_sigma_m_s2: f64,
    ) {
        if dt_s.is_nan()
            || dt_s <= 0.0
            || !t_s.is_finite()
            || !accel_ned_m_s2.iter().all(|v| v.is_finite())
        {
            return;
        }
        if dt_s > self.params.window_s {
            self.reset();
        }
        let p = self.params;
        let prev = self.reference.back().copied().unwrap_or(RefPoint {
            t_s: t_s - dt_s,
            vel_ne_m_s: Vector2::zeros(),
            var_m2_s2: 0.0,
        });
        let var_step =
            p.accel_noise_m_s2_sqrt_hz.powi(2) * dt_s + (sample_sigma_m_s2 * dt_s).powi(2);
        self.reference.push_back(RefPoint {
            t_s,
            vel_ne_m_s: prev.vel_ne_m_s + accel_ned_m_s2.xy() * dt_s,
            var_m2_s2: prev.var_m2_s2 + var_step,
        });
        // Keep what the latency needs, plus a margin.
        let keep_s = p.latency_s.max(0.0) + 1.0;
        while self.reference.len() > 2 && self.reference[1].t_s < t_s - keep_s {
            self.reference.pop_front();
        }
    }

    /// The reference at `t_s`, linearly interpolated; `None` outside the kept history.
    fn reference_at(&self, t_s: f64) -> Option<(Vector2<f64>, f64)> {
        let first = self.reference.front()?;
        let last = self.reference.back()?;
        if t_s < first.t_s - 1e-9 || t_s > last.t_s + 1e-9 {
            return None;
        }
        let i = self.reference.partition_point(|r| r.t_s < t_s);
        let b = self.reference.get(i).copied().unwrap_or(*last);
        let a = if i == 0 { b } else { self.reference[i - 1] };
        let span = b.t_s - a.t_s;
        let u = if span > 1e-12 {
            ((t_s - a.t_s) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        Some((
            a.vel_ne_m_s + (b.vel_ne_m_s - a.vel_ne_m_s) * u,
            a.var_m2_s2 + (b.var_m2_s2 - a.var_m2_s2) * u,
        ))
    }

    /// One fix arriving at `t_s` with its horizontal velocity, NED m/s. Returns an alarm when
    /// a candidate step of the model (1) is significant.
    pub fn update(&mut self, t_s: f64, vel_ne_m_s: Vector2<f64>) -> Option<Alarm> {
        if !vel_ne_m_s.iter().all(|v| v.is_finite()) {
            return None;
        }
        let p = self.params;
        let (v_ref, var) = self.reference_at(t_s - p.latency_s)?;
        if self.window.back().is_some_and(|s| t_s <= s.t_s) {
            return None;
        }
        self.window.push_back(Sample {
            t_s,
            d_ne_m_s: vel_ne_m_s - v_ref,
            var_m2_s2: var,
        });
        while self
            .window
            .front()
            .is_some_and(|s| t_s - s.t_s > p.window_s + 1e-9)
        {
            self.window.pop_front();
        }
        let (stat, t_change) = self.best_step()?;
        self.last_statistic = stat;
        (stat > self.threshold).then_some(Alarm {
            kind: AlarmKind::VelocityStep,
            t_detect_s: t_s,
            t_onset_est_s: t_change,
            statistic: stat,
            threshold: self.threshold,
        })
    }

    /// The largest Wald statistic over the candidates and the change time it puts the step at.
    ///
    /// Whitening by `Sigma = sigma_v^2 I + W(min(t_i, t_j))` in `O(n)` per column: `Sigma` is
    /// the covariance of a random walk `w` (increments `W_i - W_(i-1)`, `W_0 = 0`) seen in white
    /// noise of variance `sigma_v^2`, so `L^-1 x` (`L` its Cholesky factor) is the normalised
    /// innovation sequence of the scalar Kalman filter of that model (the innovations form of
    /// the factorisation, `Sigma = U D U^T` with `U` unit lower triangular, `L = U D^(1/2)`;
    /// Kailath, Sayed and Hassibi 2000, ch. 4): prior variance `P_i^- = P_(i-1)^+ + W_i -
    /// W_(i-1)`, `S_i = P_i^- + sigma_v^2`, gain `K_i = P_i^- / S_i`, `P_i^+ = P_i^- sigma_v^2 /
    /// S_i`; a column `x` whitens to `(x_i - m_i) / sqrt(S_i)` with `m_(i+1) = m_i + K_i (x_i -
    /// m_i)`, `m_1 = 0`. The gains do not depend on the column: computed once per fix. The dense
    /// Cholesky this replaces (n ~ 80: an n x n factorisation per fix) is kept in the tests as
    /// the reference (`whitening_matches_the_dense_cholesky`).
    fn best_step(&mut self) -> Option<(f64, f64)> {
        let p = self.params;
        let n = self.window.len();
        let first = self.window.front()?;
        let last = self.window.back()?;
        let span = last.t_s - first.t_s;
        // The window must reach back far enough for the shortest candidate plus a baseline.
        if n < 8 || span < p.min_after_s + 1.0 {
            return None;
        }
        let w0 = first.var_m2_s2;
        let sv2 = p.vel_sigma_m_s.powi(2).max(1e-12);
        let work = &mut *self.work;
        // Per fix: the Kalman gain and 1 / sqrt(S_i).
        let (gain, inv_sd) = (&mut work.gain, &mut work.inv_sd);
        gain.clear();
        inv_sd.clear();
        let (mut w_prev, mut p_post) = (0.0, 0.0);
        for s in &self.window {
            // W(t_i): reference variance since the window start.
            let w = (s.var_m2_s2 - w0).max(0.0);
            let p_prior = p_post + (w - w_prev);
            w_prev = w;
            let s_i = p_prior + sv2;
            if !(s_i > 0.0) {
                return None;
            }
            gain.push(p_prior / s_i);
            inv_sd.push(1.0 / s_i.sqrt());
            p_post = p_prior * sv2 / s_i;
        }
        // From `k0` on: before it a column that is zero there whitens to zeros.
        let whiten_from = |x: &mut [f64], k0: usize| {
            let mut m = 0.0;
            for i in k0..x.len() {
                let e = x[i] - m;
                m += gain[i] * e;
                x[i] = e * inv_sd[i];
            }
        };
        let whiten = |x: &mut [f64]| whiten_from(x, 0);
        let deg = p.trend_degree.clamp(1, 2);
        let span_s = span.max(1e-6);
        let m_dim = deg + 2;
        // Whitened columns: the trend (tau scaled to the window for conditioning), the two
        // residual axes, and the step of the candidate (last).
        let cols = &mut work.cols;
        cols.resize_with(deg + 1, Vec::new);
        for (k, c) in cols.iter_mut().enumerate() {
            c.clear();
            c.extend(
                self.window
                    .iter()
                    .map(|s| ((s.t_s - first.t_s) / span_s).powi(k as i32)),
            );
            whiten(c);
        }
        let cols = &*cols;
        for (axis, c) in work.d.iter_mut().enumerate() {
            c.clear();
            c.extend(self.window.iter().map(|s| s.d_ne_m_s[axis]));
            whiten(c);
        }
        let d = &work.d;
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        // The trend's block of X^T Sigma^-1 X and X^T Sigma^-1 d, the same for every candidate.
        let m = &mut work.m;
        if m.shape() != (m_dim, m_dim) {
            *m = DMatrix::zeros(m_dim, m_dim);
        }
        let m_inv = &mut work.m_inv;
        if m_inv.shape() != (m_dim, m_dim) {
            *m_inv = DMatrix::zeros(m_dim, m_dim);
        }
        let mut xty = [[0.0; 4]; 2];
        for i in 0..=deg {
            for j in 0..=i {
                let v = dot(&cols[i], &cols[j]);
                m[(i, j)] = v;
                m[(j, i)] = v;
            }
            for axis in 0..2 {
                xty[axis][i] = dot(&cols[i], &d[axis]);
            }
        }
        let step = &mut work.step;
        step.clear();
        step.resize(n, 0.0);
        let mut best: Option<(f64, f64)> = None;
        for after in p.candidates_after_s() {
            let t_split = last.t_s - after;
            // The step starts at the first fix after the split; it needs a baseline before it.
            let k0 = self.window.partition_point(|s| s.t_s <= t_split + 1e-9);
            if k0 < 4 || n - k0 < 2 {
                continue;
            }
            // The whitened step is zero before k0: its products there (exact zeros) are left
            // out of the sums, which changes no bit of them.
            step[k0..].fill(1.0);
            whiten_from(step, k0);
            let st = &step[k0..];
            let last_col = m_dim - 1;
            for (i, c) in cols.iter().enumerate() {
                let v = dot(&c[k0..], st);
                m[(i, last_col)] = v;
                m[(last_col, i)] = v;
            }
            m[(last_col, last_col)] = dot(st, st);
            for axis in 0..2 {
                xty[axis][last_col] = dot(st, &d[axis][k0..]);
            }
            m_inv.copy_from(m);
            if !m_inv.try_inverse_mut() {
                continue;
            }
            let var_c = m_inv[(last_col, last_col)];
            if var_c.is_nan() || var_c <= 0.0 {
                continue;
            }
            let mut stat = 0.0;
            for y in &xty {
                // The last row of `M^-1 y`, summed as nalgebra's gemv: the first term, then
                // the others in order.
                let mut c = m_inv[(last_col, 0)] * y[0];
                for (j, yj) in y.iter().enumerate().take(m_dim).skip(1) {
                    c += m_inv[(last_col, j)] * yj;
                }
                stat += c * c / var_c;
            }
            if best.is_none_or(|b| stat > b.0) {
                best = Some((stat, self.window[k0].t_s));
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The first version of [`VelocityStep::best_step`]: the dense `n x n` covariance, its
    /// Cholesky factor and triangular solves. The reference of the O(n) whitening.
    fn best_step_dense(vs: &VelocityStep) -> Option<(f64, f64)> {
        let p = vs.params;
        let n = vs.window.len();
        let first = vs.window.front()?;
        let last = vs.window.back()?;
        let span = last.t_s - first.t_s;
        if n < 8 || span < p.min_after_s + 1.0 {
            return None;
        }
        let w0 = first.var_m2_s2;
        let sv2 = p.vel_sigma_m_s.powi(2).max(1e-12);
        let sigma = DMatrix::from_fn(n, n, |i, j| {
            let w = (vs.window[i.min(j)].var_m2_s2 - w0).max(0.0);
            w + if i == j { sv2 } else { 0.0 }
        });
        let chol = sigma.cholesky()?;
        let l = chol.l();
        let whiten = |col: DMatrix<f64>| l.solve_lower_triangular(&col);
        let tau: Vec<f64> = vs.window.iter().map(|s| s.t_s - first.t_s).collect();
        let deg = p.trend_degree.clamp(1, 2);
        let span_s = span.max(1e-6);
        let mut cols: Vec<DMatrix<f64>> = Vec::with_capacity(deg + 2);
        for k in 0..=deg {
            cols.push(whiten(DMatrix::from_fn(n, 1, |i, _| {
                (tau[i] / span_s).powi(k as i32)
            }))?);
        }
        let d = whiten(DMatrix::from_fn(n, 2, |i, k| vs.window[i].d_ne_m_s[k]))?;
        let m_dim = deg + 2;
        let mut best: Option<(f64, f64)> = None;
        for after in p.candidates_after_s() {
            let t_split = last.t_s - after;
            let k0 = vs.window.partition_point(|s| s.t_s <= t_split + 1e-9);
            if k0 < 4 || n - k0 < 2 {
                continue;
            }
            let step = whiten(DMatrix::from_fn(n, 1, |i, _| f64::from(u8::from(i >= k0))))?;
            let all: Vec<&DMatrix<f64>> = cols.iter().chain(std::iter::once(&step)).collect();
            let m = DMatrix::from_fn(m_dim, m_dim, |i, j| all[i].dot(all[j]));
            let Some(m_inv) = m.try_inverse() else {
                continue;
            };
            let var_c = m_inv[(m_dim - 1, m_dim - 1)];
            if var_c.is_nan() || var_c <= 0.0 {
                continue;
            }
            let mut stat = 0.0;
            for axis in 0..2 {
                let y = d.column(axis);
                let xty = DVector::from_fn(m_dim, |i, _| all[i].column(0).dot(&y));
                let c = (&m_inv * xty)[m_dim - 1];
                stat += c * c / var_c;
            }
            if best.is_none_or(|b| stat > b.0) {
                best = Some((stat, vs.window[k0].t_s));
            }
        }
        best
    }

    #[test]
    fn whitening_matches_the_dense_cholesky() {
        // Given random windows (length 8-120 fixes, jittered 10 Hz, random reference variance
        // growth from negligible to dominant, residuals with and without a step, both trend
        // degrees), when the statistic is computed by the O(n) Kalman whitening and by the dense
        // Cholesky of the first version, then they agree to rounding and put the step at the
        // same fix.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut compared = 0;
        for trial in 0..400 {
            let params = VelocityStepParams {
                trend_degree: 1 + trial % 2,
                vel_sigma_m_s: rng.random_range(0.02..0.5),
                ..VelocityStepParams::default()
            };
            let mut vs = VelocityStep::new(params);
            let n = rng.random_range(8..=120);
            let q_scale = 10f64.powf(rng.random_range(-6.0..-1.0));
            let (mut t, mut var) = (rng.random_range(0.0..100.0), rng.random_range(0.0..1.0));
            let step = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                * f64::from(u8::from(rng.random_bool(0.5)));
            let t_step = t + rng.random_range(0.0..12.0);
            for _ in 0..n {
                t += rng.random_range(0.08..0.12);
                var += q_scale * rng.random_range(0.0..2.0);
                let mut d = Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
                if t >= t_step {
                    d += step;
                }
                vs.window.push_back(Sample {
                    t_s: t,
                    d_ne_m_s: d,
                    var_m2_s2: var,
                });
            }
            let fast = vs.best_step();
            let dense = best_step_dense(&vs);
            match (fast, dense) {
                (Some((a, ta)), Some((b, tb))) => {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                        "trial {trial}: {a} against {b}"
                    );
                    assert_eq!(ta, tb, "trial {trial}");
                    compared += 1;
                }
                (None, None) => {}
                other => panic!("trial {trial}: {other:?}"),
            }
        }
        assert!(compared > 300, "{compared}");
    }

    #[test]
    fn an_interval_bridged_over_lost_samples_weighs_less() {
        // The same step in the same residuals; one reference has 0.5 s bridged across lost
        // samples just before the step, with a held-sample error of 0.3 m/s^2.
        let p = VelocityStepParams::ins_reference();
        let stat = |bridged: bool| {
            let mut vs = VelocityStep::new(p);
            let mut last = 0.0;
            for k in 1..=2500 {
                let t = k as f64 * 0.01;
                let sigma = if bridged && (14.5..15.0).contains(&t) {
                    0.3
                } else {
                    0.0
                };
                vs.on_imu_with_sample_sigma(t, 0.01, &Vector3::zeros(), sigma);
                if k % 10 == 0 {
                    let v = if t >= 15.0 { 0.12 } else { 0.0 };
                    vs.update(t, Vector2::new(v, 0.0));
                    if (t - 20.0).abs() < 1e-9 {
                        last = vs.statistic();
                    }
                }
            }
            last
        };
        let (clean, bridged) = (stat(false), stat(true));
        assert!(bridged < 0.9 * clean, "bridged {bridged} against {clean}");
    }
}
