//! The `[monitor]` part of the companion's settings file: the GPS monitor's false-alarm
//! targets, windows and which tests run ([`MonitorParams`]). Every key is optional and
//! overrides [`MonitorParams::default`].
//!
//! ```toml
//! [monitor]
//! gate_p_false_alarm = 1e-9     # per fix, the chi-square innovation gate
//! cusum_k = 0.5                 # CUSUM reference, innovation sigmas
//! cusum_arl0_fixes = 1e9        # in-control run length of each one-sided CUSUM, fixes
//! hold_fraction = 0.8           # fixes are held from fusion above this part of the threshold
//! dropout_timeout_s = 0.5       # no fix for this long is a dropout
//! warmup_s = 10.0               # tests armed this long after the first fix
//! rewind_margin_s = 0.5         # the rewind starts this long before the estimated onset
//! history_s = 30.0              # history kept for the rewind
//!
//! [monitor.tests]               # which tests run
//! gate = true
//! cusum = true
//! freeze = true
//! rss = true                    # GPS against the RSS fixes of the base stations
//! dropout = true
//! velocity_step = true          # GPS velocity against the IMU-integrated velocity
//! velocity_step_ins = true      # the same on the companion's INS (calm air, tilt converged)
//! gps_free_fork = true          # the fix against GPS-free forks of the companion's INS
//!
//! [monitor.rss]
//! min_interval_s = 2.0          # one RSS fix used per this long
//! inflation = 4.0               # on the RSS fix covariance
//! reference = 4.0               # CUSUM reference on the NIS (chi-square 2 dof, mean 2)
//! threshold = 40.0              # CUSUM threshold
//!
//! [monitor.velocity_step]
//! window_s = 8.0
//! p_false_alarm = 1e-7          # per fix, split over the candidate change times
//! accel_noise_m_s2_sqrt_hz = 0.02
//! accel_sample_sigma_m_s2 = 0.3
//! trend_degree = 2              # 1 or 2
//! min_height_m = 5.0
//!
//! [monitor.velocity_step_ins]
//! window_s = 30.0
//! max_after_s = 15.0            # longest time after the candidate change (> 1: the first is 1 s)
//! p_false_alarm = 1e-7
//! accel_noise_m_s2_sqrt_hz = 0.005
//! max_tilt_sigma_deg = 0.3      # the INS is a reference while its tilt sigma is under this
//! max_gust_sigma_m_s = 0.3      # ... and the measured gusts under this
//! bridged_sample_sigma_m_s2 = 0.1  # least error of an IMU interval bridged over lost samples
//!
//! [monitor.gps_free_fork]
//! spawn_period_s = 5.0          # a new fork every this long
//! max_age_s = 30.0              # a fork is dropped this long after its start
//! min_age_s = 5.0               # a fork is compared with the fixes from this age on
//! threshold = 60.0              # NIS of the fix's horizontal position and velocity (4 dof)
//! min_height_m = 5.0            # forks only above this height ...
//! warmup_s = 15.0               # ... once the INS has been above it this long
//!
//! [monitor.freeze]
//! window_s = 1.0
//! p_false_alarm = 1e-9
//! min_repeats = 2
//! min_motion_sigma = 5.0
//! min_motion_m = 0.2
//! ```

use serde::Deserialize;

use super::config::{check, ParseError, Range};
use crate::detect::monitor::MonitorParams;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MonitorSection {
    gate_p_false_alarm: Option<f64>,
    cusum_k: Option<f64>,
    cusum_arl0_fixes: Option<f64>,
    hold_fraction: Option<f64>,
    dropout_timeout_s: Option<f64>,
    warmup_s: Option<f64>,
    rewind_margin_s: Option<f64>,
    history_s: Option<f64>,
    tests: Option<Tests>,
    rss: Option<Rss>,
    velocity_step: Option<VelocityStep>,
    velocity_step_ins: Option<VelocityStepIns>,
    gps_free_fork: Option<GpsFreeFork>,
    freeze: Option<Freeze>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Tests {
    gate: Option<bool>,
    cusum: Option<bool>,
    freeze: Option<bool>,
    rss: Option<bool>,
    dropout: Option<bool>,
    velocity_step: Option<bool>,
    velocity_step_ins: Option<bool>,
    gps_free_fork: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Rss {
    min_interval_s: Option<f64>,
    inflation: Option<f64>,
    reference: Option<f64>,
    threshold: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct VelocityStep {
    window_s: Option<f64>,
    p_false_alarm: Option<f64>,
    accel_noise_m_s2_sqrt_hz: Option<f64>,
    accel_sample_sigma_m_s2: Option<f64>,
    trend_degree: Option<f64>,
    min_height_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct VelocityStepIns {
    window_s: Option<f64>,
    max_after_s: Option<f64>,
    p_false_alarm: Option<f64>,
    accel_noise_m_s2_sqrt_hz: Option<f64>,
    max_tilt_sigma_deg: Option<f64>,
    max_gust_sigma_m_s: Option<f64>,
    bridged_sample_sigma_m_s2: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct GpsFreeFork {
    spawn_period_s: Option<f64>,
    max_age_s: Option<f64>,
    min_age_s: Option<f64>,
    threshold: Option<f64>,
    min_height_m: Option<f64>,
    warmup_s: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Freeze {
    window_s: Option<f64>,
    p_false_alarm: Option<f64>,
    min_repeats: Option<f64>,
    min_motion_sigma: Option<f64>,
    min_motion_m: Option<f64>,
}

/// Writes `v` (checked against `range`, named `key`) through `set` when it is given.
fn set(
    v: Option<f64>,
    key: &'static str,
    range: Range,
    mut put: impl FnMut(f64),
) -> Result<(), ParseError> {
    if let Some(v) = v {
        put(check(key, range, v)?);
    }
    Ok(())
}

/// The `[monitor]` part over `p`.
///
/// # Errors
/// A value outside its range, naming its key (`monitor.rss.threshold`, ...).
pub(super) fn apply(s: MonitorSection, p: &mut MonitorParams) -> Result<(), ParseError> {
    use Range::{Count, NonNegative, Positive, Probability, TrendDegree, UnitFraction};
    set(
        s.gate_p_false_alarm,
        "monitor.gate_p_false_alarm",
        Probability,
        |v| p.gate.p_false_alarm = v,
    )?;
    set(s.cusum_k, "monitor.cusum_k", Positive, |v| p.cusum_k = v)?;
    set(
        s.cusum_arl0_fixes,
        "monitor.cusum_arl0_fixes",
        Range::AboveOne,
        |v| p.cusum_arl0_fixes = v,
    )?;
    set(
        s.hold_fraction,
        "monitor.hold_fraction",
        UnitFraction,
        |v| p.hold_fraction = v,
    )?;
    set(
        s.dropout_timeout_s,
        "monitor.dropout_timeout_s",
        Positive,
        |v| p.dropout_timeout_s = v,
    )?;
    set(s.warmup_s, "monitor.warmup_s", NonNegative, |v| {
        p.warmup_s = v
    })?;
    set(
        s.rewind_margin_s,
        "monitor.rewind_margin_s",
        NonNegative,
        |v| p.rewind_margin_s = v,
    )?;
    set(s.history_s, "monitor.history_s", Positive, |v| {
        p.history_s = v
    })?;
    if let Some(t) = s.tests {
        let e = &mut p.enabled;
        for (v, field) in [
            (t.gate, &mut e.gate),
            (t.cusum, &mut e.cusum),
            (t.freeze, &mut e.freeze),
            (t.rss, &mut e.rss),
            (t.dropout, &mut e.dropout),
            (t.velocity_step, &mut e.velocity_step),
            (t.velocity_step_ins, &mut e.velocity_step_ins),
            (t.gps_free_fork, &mut e.gps_free_fork),
        ] {
            if let Some(v) = v {
                *field = v;
            }
        }
    }
    if let Some(r) = s.rss {
        let q = &mut p.rss;
        set(
            r.min_interval_s,
            "monitor.rss.min_interval_s",
            NonNegative,
            |v| q.min_interval_s = v,
        )?;
        set(r.inflation, "monitor.rss.inflation", Positive, |v| {
            q.inflation = v
        })?;
        set(r.reference, "monitor.rss.reference", Positive, |v| {
            q.reference = v
        })?;
        set(r.threshold, "monitor.rss.threshold", Positive, |v| {
            q.threshold = v
        })?;
    }
    if let Some(r) = s.velocity_step {
        let q = &mut p.velocity_step;
        set(
            r.window_s,
            "monitor.velocity_step.window_s",
            Positive,
            |v| q.window_s = v,
        )?;
        set(
            r.p_false_alarm,
            "monitor.velocity_step.p_false_alarm",
            Probability,
            |v| q.p_false_alarm = v,
        )?;
        set(
            r.accel_noise_m_s2_sqrt_hz,
            "monitor.velocity_step.accel_noise_m_s2_sqrt_hz",
            Positive,
            |v| q.accel_noise_m_s2_sqrt_hz = v,
        )?;
        set(
            r.accel_sample_sigma_m_s2,
            "monitor.velocity_step.accel_sample_sigma_m_s2",
            NonNegative,
            |v| q.accel_sample_sigma_m_s2 = v,
        )?;
        set(
            r.trend_degree,
            "monitor.velocity_step.trend_degree",
            TrendDegree,
            |v| q.trend_degree = v as usize,
        )?;
        set(
            r.min_height_m,
            "monitor.velocity_step.min_height_m",
            NonNegative,
            |v| q.min_height_m = v,
        )?;
        // The fit needs candidates after the change inside the window.
        check(
            "monitor.velocity_step.window_s",
            Range::Above(q.max_after_s),
            q.window_s,
        )?;
    }
    if let Some(r) = s.velocity_step_ins {
        let q = &mut p.velocity_step_ins;
        set(
            r.window_s,
            "monitor.velocity_step_ins.window_s",
            Positive,
            |v| q.step.window_s = v,
        )?;
        set(
            r.max_after_s,
            "monitor.velocity_step_ins.max_after_s",
            Range::AboveOne,
            |v| q.step.max_after_s = v,
        )?;
        set(
            r.p_false_alarm,
            "monitor.velocity_step_ins.p_false_alarm",
            Probability,
            |v| q.step.p_false_alarm = v,
        )?;
        set(
            r.accel_noise_m_s2_sqrt_hz,
            "monitor.velocity_step_ins.accel_noise_m_s2_sqrt_hz",
            Positive,
            |v| q.step.accel_noise_m_s2_sqrt_hz = v,
        )?;
        set(
            r.max_tilt_sigma_deg,
            "monitor.velocity_step_ins.max_tilt_sigma_deg",
            Positive,
            |v| q.max_tilt_sigma_deg = v,
        )?;
        set(
            r.max_gust_sigma_m_s,
            "monitor.velocity_step_ins.max_gust_sigma_m_s",
            Positive,
            |v| q.max_gust_sigma_m_s = v,
        )?;
        set(
            r.bridged_sample_sigma_m_s2,
            "monitor.velocity_step_ins.bridged_sample_sigma_m_s2",
            NonNegative,
            |v| q.bridged_sample_sigma_m_s2 = v,
        )?;
        // The fit needs candidates after the change inside the window.
        check(
            "monitor.velocity_step_ins.window_s",
            Range::Above(q.step.max_after_s),
            q.step.window_s,
        )?;
    }
    if let Some(r) = s.gps_free_fork {
        let q = &mut p.gps_free_fork;
        set(
            r.spawn_period_s,
            "monitor.gps_free_fork.spawn_period_s",
            Positive,
            |v| q.spawn_period_s = v,
        )?;
        set(
            r.max_age_s,
            "monitor.gps_free_fork.max_age_s",
            Positive,
            |v| q.max_age_s = v,
        )?;
        set(
            r.min_age_s,
            "monitor.gps_free_fork.min_age_s",
            NonNegative,
            |v| q.min_age_s = v,
        )?;
        set(
            r.threshold,
            "monitor.gps_free_fork.threshold",
            Positive,
            |v| q.threshold = v,
        )?;
        set(
            r.min_height_m,
            "monitor.gps_free_fork.min_height_m",
            NonNegative,
            |v| q.min_height_m = v,
        )?;
        set(
            r.warmup_s,
            "monitor.gps_free_fork.warmup_s",
            NonNegative,
            |v| q.warmup_s = v,
        )?;
        // A fork must live past the age it is first compared at, and at most 20 run at once
        // (each is a whole filter fed every input).
        check(
            "monitor.gps_free_fork.max_age_s",
            Range::Above(q.min_age_s),
            q.max_age_s,
        )?;
        check(
            "monitor.gps_free_fork.max_age_s",
            Range::AtMost(20.0 * q.spawn_period_s),
            q.max_age_s,
        )?;
    }
    if let Some(r) = s.freeze {
        let q = &mut p.freeze;
        set(r.window_s, "monitor.freeze.window_s", Positive, |v| {
            q.window_s = v
        })?;
        set(
            r.p_false_alarm,
            "monitor.freeze.p_false_alarm",
            Probability,
            |v| q.p_false_alarm = v,
        )?;
        set(r.min_repeats, "monitor.freeze.min_repeats", Count, |v| {
            q.min_repeats = v as usize
        })?;
        set(
            r.min_motion_sigma,
            "monitor.freeze.min_motion_sigma",
            NonNegative,
            |v| q.min_motion_sigma = v,
        )?;
        set(
            r.min_motion_m,
            "monitor.freeze.min_motion_m",
            NonNegative,
            |v| q.min_motion_m = v,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::config::parse;
    use super::*;

    #[test]
    fn monitor_keys_override_the_defaults() {
        let c = parse(
            "[monitor]\ncusum_arl0_fixes = 1e7\nwarmup_s = 5.0\n\
             [monitor.tests]\nrss = false\n\
             [monitor.rss]\nthreshold = 30.0\n\
             [monitor.velocity_step]\np_false_alarm = 1e-6\ntrend_degree = 1\n\
             [monitor.velocity_step_ins]\nmax_after_s = 8.0\nmax_gust_sigma_m_s = 0.2\n\
             bridged_sample_sigma_m_s2 = 0.25\n\
             [monitor.freeze]\nmin_repeats = 3\n",
        )
        .expect("valid");
        let m = c.monitor;
        let d = MonitorParams::default();
        assert_eq!(m.cusum_arl0_fixes, 1e7);
        assert_eq!(m.warmup_s, 5.0);
        assert!(!m.enabled.rss && m.enabled.gate && m.enabled.velocity_step);
        assert_eq!(m.rss.threshold, 30.0);
        assert_eq!(m.rss.inflation, d.rss.inflation);
        assert_eq!(m.velocity_step.p_false_alarm, 1e-6);
        assert_eq!(m.velocity_step.trend_degree, 1);
        assert_eq!(m.freeze.min_repeats, 3);
        assert_eq!(m.hold_fraction, d.hold_fraction);
        assert_eq!(m.velocity_step_ins.step.max_after_s, 8.0);
        assert_eq!(m.velocity_step_ins.max_gust_sigma_m_s, 0.2);
        assert_eq!(m.velocity_step_ins.bridged_sample_sigma_m_s2, 0.25);
        assert_eq!(
            m.velocity_step_ins.max_tilt_sigma_deg,
            d.velocity_step_ins.max_tilt_sigma_deg
        );
        let off = parse("[monitor.tests]\nvelocity_step_ins = false\n").expect("valid");
        assert!(!off.monitor.enabled.velocity_step_ins && off.monitor.enabled.velocity_step);
    }

    #[test]
    fn the_default_run_length_restated_is_taken_and_beyond_1e15_refused() {
        let c = parse("[monitor]\ncusum_arl0_fixes = 1e9\n").expect("the default restated");
        assert_eq!(c.monitor, MonitorParams::default());
        let e = parse("[monitor]\ncusum_arl0_fixes = 1e16\n").expect_err("too long");
        assert_eq!(
            e.to_string(),
            "monitor.cusum_arl0_fixes: must be at most 1000000000000000, got 10000000000000000"
        );
    }

    #[test]
    fn an_empty_monitor_table_is_the_default() {
        assert_eq!(
            parse("[monitor]\n").expect("valid").monitor,
            MonitorParams::default()
        );
    }

    #[test]
    fn monitor_errors_name_the_key_and_the_range() {
        for (text, message) in [
            (
                "[monitor]\ngate_p_false_alarm = 1.5\n",
                "monitor.gate_p_false_alarm: must be in (0, 1), got 1.5",
            ),
            (
                "[monitor]\ncusum_arl0_fixes = 0.5\n",
                "monitor.cusum_arl0_fixes: must be a finite number > 1, got 0.5",
            ),
            (
                "[monitor]\nhold_fraction = 0.0\n",
                "monitor.hold_fraction: must be in (0, 1], got 0",
            ),
            (
                "[monitor.rss]\nthreshold = inf\n",
                "monitor.rss.threshold: must be a finite number > 0, got inf",
            ),
            (
                "[monitor.velocity_step]\ntrend_degree = 3\n",
                "monitor.velocity_step.trend_degree: must be 1 or 2, got 3",
            ),
            (
                "[monitor.velocity_step]\nwindow_s = 2.0\n",
                "monitor.velocity_step.window_s: must be a finite number > 4, got 2",
            ),
            (
                "[monitor.velocity_step_ins]\nmax_after_s = 35.0\n",
                "monitor.velocity_step_ins.window_s: must be a finite number > 35, got 30",
            ),
            (
                "[monitor.velocity_step_ins]\nmax_tilt_sigma_deg = -1\n",
                "monitor.velocity_step_ins.max_tilt_sigma_deg: must be a finite number > 0, got -1",
            ),
            (
                "[monitor.velocity_step_ins]\nbridged_sample_sigma_m_s2 = nan\n",
                "monitor.velocity_step_ins.bridged_sample_sigma_m_s2: must be a finite number >= 0, got NaN",
            ),
            (
                "[monitor.freeze]\nmin_repeats = 1.5\n",
                "monitor.freeze.min_repeats: must be an integer in 1..=1000, got 1.5",
            ),
            (
                "[monitor.gps_free_fork]\nmin_age_s = 40.0\n",
                "monitor.gps_free_fork.max_age_s: must be a finite number > 40, got 30",
            ),
            (
                "[monitor.gps_free_fork]\nspawn_period_s = 0.1\n",
                "monitor.gps_free_fork.max_age_s: must be a finite number <= 2, got 30",
            ),
        ] {
            let e = parse(text).expect_err(text);
            assert_eq!(e.to_string(), message, "{text}");
        }
        let e = parse("[monitor.tests]\nbaro = true\n").expect_err("unknown test");
        assert!(e.to_string().starts_with("monitor.tests"), "{e}");
    }
}
