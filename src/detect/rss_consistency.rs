//! GPS against an independent RSS position fix: catches a slow drag that the filter follows and the
//! innovation tests therefore never see (the GPS and the filter agree; the radio does not).
//!
//! Residual `r = p_gps - p_rss` with covariance `C_gps + inflation * C_rss`; its NIS is chi-square
//! with 2 dof under H0. A one-sided CUSUM (Page 1954) on `NIS - reference` accumulates a growing
//! drag. The RSS fixes are subsampled to one per `min_interval_s` because shadowing is correlated
//! over tens of metres (Gudmundson 1991); `inflation` absorbs NLOS bias the snapshot covariance does
//! not model.

use nalgebra::{Matrix2, Vector2};

use super::cusum::Cusum;
use super::{Alarm, AlarmKind};

/// Settings of [`RssConsistency`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RssConsistencyParams {
    /// Minimum time between fixes used, s. Default 2.
    pub min_interval_s: f64,
    /// Multiplier on the RSS fix covariance. Default 4 (sigma x 2).
    pub inflation: f64,
    /// CUSUM reference on the NIS (its H0 mean is 2). Default 4.
    pub reference: f64,
    /// CUSUM threshold. Default 40: with chi-square(2) samples the in-control run length is about
    /// `exp(0.4 h)` = 9e6 samples, i.e. ~5000 h at one sample per 2 s.
    pub threshold: f64,
}

impl Default for RssConsistencyParams {
    fn default() -> Self {
        Self {
            min_interval_s: 2.0,
            inflation: 4.0,
            reference: 4.0,
            threshold: 40.0,
        }
    }
}

/// The test. `&mut`: CUSUM sum and the time of the last fix used.
#[derive(Debug, Clone, PartialEq)]
pub struct RssConsistency {
    /// Settings.
    pub params: RssConsistencyParams,
    cusum: Cusum,
    last_s: Option<f64>,
}

impl RssConsistency {
    /// A test with the given settings.
    pub fn new(params: RssConsistencyParams) -> Self {
        Self {
            params,
            cusum: Cusum::new(params.reference, params.threshold),
            last_s: None,
        }
    }

    /// The current CUSUM sum.
    pub fn statistic(&self) -> f64 {
        self.cusum.statistic()
    }

    /// One pair of fixes at `t_s`: the GPS horizontal position with its covariance, and the RSS fix
    /// with its covariance.
    pub fn update(
        &mut self,
        t_s: f64,
        gps_ne_m: Vector2<f64>,
        gps_cov_ne_m2: Matrix2<f64>,
        rss_ne_m: Vector2<f64>,
        rss_cov_ne_m2: Matrix2<f64>,
    ) -> Option<Alarm> {
        if self
            .last_s
            .is_some_and(|t| t_s - t < self.params.min_interval_s)
        {
            return None;
        }
        let s = gps_cov_ne_m2 + rss_cov_ne_m2 * self.params.inflation;
        let inv = s.try_inverse()?;
        let r = gps_ne_m - rss_ne_m;
        let nis = (r.transpose() * inv * r)[(0, 0)];
        if !nis.is_finite() {
            return None;
        }
        self.last_s = Some(t_s);
        self.cusum.update(t_s, nis).map(|c| Alarm {
            kind: AlarmKind::RssInconsistent,
            t_detect_s: t_s,
            t_onset_est_s: c.t_onset_est_s,
            statistic: c.statistic,
            threshold: self.params.threshold,
        })
    }
}
