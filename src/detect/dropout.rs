//! GPS dropout: no fix for longer than a timeout.

use super::{Alarm, AlarmKind};

/// The timeout test. `&mut` because it remembers the last fix and whether it has fired.
#[derive(Debug, Clone, PartialEq)]
pub struct DropoutTimeout {
    /// Silence that raises the alarm, s. Default 0.5 (five missed fixes at 10 Hz; PX4 declares the
    /// GPS lost after `EKF2_NOAID_TOUT` = 5 s of no aiding, which is for dead reckoning, not alarms).
    pub timeout_s: f64,
    /// The receiver's nominal fix period, s, for the onset estimate. Default 0.1.
    pub nominal_period_s: f64,
    last_fix_s: Option<f64>,
    fired: bool,
}

impl Default for DropoutTimeout {
    fn default() -> Self {
        Self::new(0.5, 0.1)
    }
}

impl DropoutTimeout {
    /// A timeout of `timeout_s` for a receiver with fix period `nominal_period_s`.
    pub fn new(timeout_s: f64, nominal_period_s: f64) -> Self {
        Self {
            timeout_s,
            nominal_period_s,
            last_fix_s: None,
            fired: false,
        }
    }

    /// A fix arrived.
    pub fn on_fix(&mut self, t_s: f64) {
        self.last_fix_s = Some(t_s);
        self.fired = false;
    }

    /// Checks the clock; fires once per silence (onset: the last fix plus one period).
    pub fn poll(&mut self, t_s: f64) -> Option<Alarm> {
        let last = self.last_fix_s?;
        let silence = t_s - last;
        if self.fired || silence <= self.timeout_s {
            return None;
        }
        self.fired = true;
        Some(Alarm {
            kind: AlarmKind::Dropout,
            t_detect_s: t_s,
            t_onset_est_s: last + self.nominal_period_s,
            statistic: silence,
            threshold: self.timeout_s,
        })
    }
}
