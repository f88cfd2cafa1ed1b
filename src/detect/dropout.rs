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
    /// Silence of the reports as well (no report at all since the last fix) that raises the
    /// alarm, s, once reports are counted ([`DropoutTimeout::on_report`]). Default 2.
    pub report_timeout_s: f64,
    last_fix_s: Option<f64>,
    /// Reports since the last fix, once reports are counted (`None` before).
    reports: Option<u32>,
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
            report_timeout_s: 2.0,
            last_fix_s: None,
            reports: None,
            fired: false,
        }
    }

    /// Counts the receiver's reports without a fix ([`DropoutTimeout::on_report`]) from now
    /// on, or stops (a lossy link, or a lossless one again).
    pub fn count_reports(&mut self, on: bool) {
        match (on, self.reports) {
            (true, None) => self.reports = Some(0),
            (false, Some(_)) => self.reports = None,
            _ => {}
        }
    }

    /// A report of the receiver without a fix (GPS_RAW_INT with no fix). While reports are
    /// counted, a silence with none of them since the last fix is the link's (its datagrams
    /// lost), not the receiver's: it raises the alarm only after `report_timeout_s`.
    pub fn on_report(&mut self) {
        if let Some(n) = self.reports.as_mut() {
            *n = n.saturating_add(1);
        }
    }

    /// A fix arrived.
    pub fn on_fix(&mut self, t_s: f64) {
        self.last_fix_s = Some(t_s);
        if let Some(n) = self.reports.as_mut() {
            *n = 0;
        }
        self.fired = false;
    }

    /// Checks the clock; fires once per silence (onset: the last fix plus one period).
    pub fn poll(&mut self, t_s: f64) -> Option<Alarm> {
        let last = self.last_fix_s?;
        let silence = t_s - last;
        if self.fired || silence <= self.timeout_s {
            return None;
        }
        let unreported = self.reports == Some(0);
        if unreported && silence <= self.report_timeout_s {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silence_without_reports_is_the_links_until_the_report_timeout() {
        // Given reports counted, when fixes stop and nothing at all comes, then no alarm until
        // 2 s of silence; when a report without a fix comes, then the alarm at once.
        let mut d = DropoutTimeout::default();
        d.count_reports(true);
        d.on_fix(0.1);
        assert!(d.poll(1.0).is_none(), "lost reports are not a dropout");
        assert!(d.poll(2.2).is_some(), "two seconds of nothing is");
        let mut d = DropoutTimeout::default();
        d.count_reports(true);
        d.on_fix(0.1);
        d.on_report();
        let a = d
            .poll(0.61)
            .expect("a report without a fix: the receiver lost it");
        assert!((a.t_onset_est_s - 0.2).abs() < 1e-12);
        // Without reports counted (a lossless link, a log replay), the timeout alone.
        let mut d = DropoutTimeout::default();
        d.on_report();
        d.on_fix(0.1);
        assert!(d.poll(0.61).is_some());
    }
}
