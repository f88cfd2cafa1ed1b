//! A step in the apparent wind: GPS velocity against the airspeed the accelerometer's drag reads.
//!
//! A multirotor's body-x/y specific force is its air drag, so (with the drag model of
//! [`crate::localize::nav::DragParams`]) the accelerometer gives the air-relative velocity `u`
//! without GPS. The apparent wind `m = v_gps - u` is then the wind plus whatever the GPS velocity
//! lies by: a spoofer dragging the fix at `d` m/s steps `m` by `d`, where the velocity-step test
//! ([`super::velocity_step`]), which integrates the IMU, cannot tell a slow drag from its own
//! drift. The wind itself changes slowly in calm air and by its gusts otherwise, so the test is
//! two-sided CUSUM (Page 1954) per horizontal axis of the apparent wind against its slow mean,
//! each sample whitened by the apparent wind's own first-order autoregression (its lag-one
//! correlation `rho` and spread, exponentially weighted over `var_tau_s`): `e_k = r_k - rho
//! r_(k-1)` over `sigma sqrt(1 - rho^2)`. Gusts are correlated over seconds (`rho` near 1), so in
//! gusty air a step is worth `sqrt((1 - rho) / (1 + rho))` of what it is in calm air and the
//! test goes quiet instead of crying wolf; in calm air the apparent wind is nearly white.

use nalgebra::Vector2;

use super::{Alarm, AlarmKind};

/// Settings of [`WindStep`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindStepParams {
    /// CUSUM threshold, in standardised units. Default 15.
    pub threshold: f64,
    /// CUSUM reference (allowance), standardised: steps of about twice this are caught fastest.
    /// Default 1.
    pub allowance: f64,
    /// Each standardised sample is clipped to this (a manoeuvre's one-sample spike must not
    /// count as a step). Default 4.
    pub clip: f64,
    /// Time constants of the slow mean and of the mean square, s. Defaults 30 and 60.
    pub mean_tau_s: f64,
    pub var_tau_s: f64,
    /// Floor under the apparent wind's standard deviation, m/s. Default 0.05.
    pub sigma_floor_m_s: f64,
    /// Samples before the test is armed (the mean and spread must be learnt). Default 300
    /// (30 s at 10 Hz).
    pub warmup_samples: usize,
    /// How far before the CUSUM's change point the onset is put, s: for a small step the sum
    /// leaves zero for good seconds after the onset, and the recovery restarts from before it
    /// (too early costs seconds of dead reckoning, too late keeps the lie). Default 5.
    pub onset_margin_s: f64,
    /// A gap longer than this restarts the test, s (the companion feeds it in steady cruise
    /// only, so a turn is a gap). Default 5.
    pub max_gap_s: f64,
}

impl Default for WindStepParams {
    fn default() -> Self {
        Self {
            threshold: 15.0,
            allowance: 1.0,
            clip: 4.0,
            mean_tau_s: 30.0,
            var_tau_s: 60.0,
            sigma_floor_m_s: 0.05,
            warmup_samples: 300,
            max_gap_s: 5.0,
            onset_margin_s: 5.0,
        }
    }
}

/// The test. `&mut` because it keeps the mean, the spread and the CUSUM sums.
#[derive(Debug, Clone, PartialEq)]
pub struct WindStep {
    pub params: WindStepParams,
    mean_m_s: Vector2<f64>,
    var_m2_s2: f64,
    /// Lag-one covariance of the residual, and the last residual.
    cov1_m2_s2: f64,
    prev_r: Option<Vector2<f64>>,
    n: usize,
    last_t_s: Option<f64>,
    /// (upper, lower) sums per axis, and the time each last left zero.
    sums: [(f64, f64); 2],
    since_s: [(f64, f64); 2],
    fired: bool,
}

impl WindStep {
    pub fn new(params: WindStepParams) -> Self {
        Self {
            params,
            mean_m_s: Vector2::zeros(),
            var_m2_s2: 0.0,
            cov1_m2_s2: 0.0,
            prev_r: None,
            n: 0,
            last_t_s: None,
            sums: [(0.0, 0.0); 2],
            since_s: [(0.0, 0.0); 2],
            fired: false,
        }
    }

    /// The gusts' standard deviation per horizontal axis the apparent wind shows (m/s): the
    /// square root of its lag-one covariance at the 10 Hz of the fixes, which white noise
    /// (the receiver's, the drag reading's) does not reach and a Gauss-Markov gust of a few
    /// seconds keeps nearly whole (`exp(-0.1 / 4)` = 0.975 of its variance). It is the spread
    /// of whatever the drag reading gets wrong for seconds at a time: the gusts, and a drag
    /// model mislearnt in them (`windy_no_fault`, 1 m/s gusts: 1.4 m/s read at 500 Hz physics,
    /// 7.2 at 250 Hz, where the coefficient was learnt at 0.03 or below for the true 0.083).
    /// `None` before 100 samples of steady cruise.
    pub fn gust_sigma_m_s(&self) -> Option<f64> {
        (self.n >= 100).then(|| self.cov1_m2_s2.max(0.0).sqrt())
    }

    fn restart(&mut self) {
        let params = self.params;
        *self = Self::new(params);
    }

    /// The largest CUSUM sum now, standardised.
    pub fn statistic(&self) -> f64 {
        self.sums.iter().map(|(a, b)| a.max(*b)).fold(0.0, f64::max)
    }

    /// One apparent-wind sample (GPS velocity minus drag airspeed, NE m/s) at `t_s`. Returns an
    /// alarm once, when a sum crosses the threshold; the onset is when that sum last left zero.
    pub fn update(&mut self, t_s: f64, apparent_wind_ne_m_s: Vector2<f64>) -> Option<Alarm> {
        if !apparent_wind_ne_m_s.iter().all(|v| v.is_finite()) || self.fired {
            return None;
        }
        let p = self.params;
        if self
            .last_t_s
            .is_some_and(|t0| !(t_s > t0 && t_s - t0 <= p.max_gap_s))
        {
            self.restart();
        }
        let dt = self.last_t_s.map(|t0| t_s - t0).unwrap_or(0.0);
        self.last_t_s = Some(t_s);
        if self.n == 0 {
            self.mean_m_s = apparent_wind_ne_m_s;
            self.n = 1;
            return None;
        }
        let r = apparent_wind_ne_m_s - self.mean_m_s;
        let rho = if self.var_m2_s2 > 0.0 {
            (self.cov1_m2_s2 / self.var_m2_s2).clamp(0.0, 0.99)
        } else {
            0.0
        };
        let e = self.prev_r.map(|q| r - q * rho).unwrap_or(r);
        let sigma = (self.var_m2_s2 * (1.0 - rho * rho))
            .sqrt()
            .max(p.sigma_floor_m_s);
        let mut alarm = None;
        if self.n >= p.warmup_samples {
            for axis in 0..2 {
                let z = (e[axis] / sigma).clamp(-p.clip, p.clip);
                let (up, down) = &mut self.sums[axis];
                let (t_up, t_down) = &mut self.since_s[axis];
                if *up <= 0.0 {
                    *t_up = t_s;
                }
                if *down <= 0.0 {
                    *t_down = t_s;
                }
                *up = (*up + z - p.allowance).max(0.0);
                *down = (*down - z - p.allowance).max(0.0);
                for (sum, since) in [(*up, *t_up), (*down, *t_down)] {
                    if sum > p.threshold && alarm.is_none() {
                        alarm = Some(Alarm {
                            kind: AlarmKind::WindStep,
                            t_detect_s: t_s,
                            t_onset_est_s: since - p.onset_margin_s,
                            statistic: sum,
                            threshold: p.threshold,
                        });
                    }
                }
            }
        }
        if alarm.is_some() {
            self.fired = true;
            return alarm;
        }
        // Learn the slow mean and the spread only from samples the test does not object to.
        if self.statistic() < 0.5 * p.threshold {
            let a_mean = (dt / p.mean_tau_s.max(1e-6)).min(1.0);
            let a_var = (dt / p.var_tau_s.max(1e-6)).min(1.0);
            let r2 = 0.5 * r.norm_squared();
            // Until armed, an equal-weight average so the spread is learnt quickly.
            let a_var = if self.n < p.warmup_samples {
                1.0 / (self.n as f64 + 1.0)
            } else {
                a_var
            };
            self.mean_m_s += r * a_mean;
            self.var_m2_s2 += (r2 - self.var_m2_s2) * a_var;
            if let Some(q) = self.prev_r {
                self.cov1_m2_s2 += (0.5 * r.dot(&q) - self.cov1_m2_s2) * a_var;
            }
        }
        self.prev_r = Some(r);
        self.n += 1;
        None
    }
}
