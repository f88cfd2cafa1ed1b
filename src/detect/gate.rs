//! Per-fix chi-square innovation gate: the normalised innovation squared `nu^T S^-1 nu` is
//! chi-square with `dof` degrees of freedom while the filter's model holds (Bar-Shalom, Li and
//! Kirubarajan 2001, section 5.4); PX4 gates each GPS axis at `EKF2_GPS_P_GATE` = 5 SD.

use super::stats::chi2_threshold;
use super::{Alarm, AlarmKind};

/// The gate. `&self`: it has no memory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChiSquareGate {
    /// Per-fix false-alarm probability the threshold is set for. Default 1e-9 (a 10 Hz receiver
    /// then false-alarms once in ~3 years if the model holds).
    pub p_false_alarm: f64,
}

impl Default for ChiSquareGate {
    fn default() -> Self {
        Self {
            p_false_alarm: 1e-9,
        }
    }
}

impl ChiSquareGate {
    /// The threshold for `dof` degrees of freedom.
    pub fn threshold(&self, dof: usize) -> f64 {
        chi2_threshold(self.p_false_alarm, dof)
    }

    /// Tests one innovation's NIS; an alarm when it exceeds the threshold (onset: this fix).
    pub fn update(&self, t_s: f64, nis: f64, dof: usize) -> Option<Alarm> {
        Self::test(t_s, nis, self.threshold(dof))
    }

    /// [`ChiSquareGate::update`] against a threshold already computed by
    /// [`ChiSquareGate::threshold`] (a root search per call; the monitor keeps its per-dof
    /// thresholds).
    pub fn test(t_s: f64, nis: f64, threshold: f64) -> Option<Alarm> {
        (nis > threshold).then_some(Alarm {
            kind: AlarmKind::Gate,
            t_detect_s: t_s,
            t_onset_est_s: t_s,
            statistic: nis,
            threshold,
        })
    }
}
