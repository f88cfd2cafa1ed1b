//! The detectors one by one, on synthetic signals: each fires on its fault, with a delay near its
//! statistical limit and a sensible onset estimate, and stays silent on fault-free input.

mod common;

use common::n01;
use nalgebra::{Matrix2, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::detect::cusum::Cusum;
use rcaapf::detect::dropout::DropoutTimeout;
use rcaapf::detect::freeze::{FreezeParams, FreezeTest};
use rcaapf::detect::gate::ChiSquareGate;
use rcaapf::detect::rss_consistency::{RssConsistency, RssConsistencyParams};
use rcaapf::detect::stats::{
    chi2_sf, chi2_threshold, cusum_arl0, cusum_delay_limit_samples, cusum_threshold,
};
use rcaapf::detect::AlarmKind;

#[test]
fn chi_square_quantiles_match_tables() {
    // Textbook values (Abramowitz & Stegun table 26.8).
    for (p, dof, x) in [
        (0.05, 1, 3.841),
        (0.01, 2, 9.210),
        (0.001, 3, 16.266),
        (0.05, 6, 12.592),
        (1e-6, 2, 27.631),
    ] {
        let t = chi2_threshold(p, dof);
        assert!((t - x).abs() < 2e-3, "chi2({dof}) at {p}: {t} vs {x}");
        assert!((chi2_sf(x, dof) / p - 1.0).abs() < 1e-3);
    }
}

#[test]
fn cusum_run_lengths_match_siegmund_and_lorden() {
    // Given unit Gaussian samples, k = 0.5, h = 4 (Siegmund ARL0 ~ 336 samples),
    // when the CUSUM runs until it fires 400 times, then the mean run length is within 15 %.
    let (k, h) = (0.5, 4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut runs = Vec::new();
    while runs.len() < 400 {
        let mut c = Cusum::new(k, h);
        let mut n = 0usize;
        loop {
            n += 1;
            if c.update(n as f64, n01(&mut rng)).is_some() {
                break;
            }
        }
        runs.push(n as f64);
    }
    let mean = runs.iter().sum::<f64>() / runs.len() as f64;
    let arl = cusum_arl0(k, h);
    assert!(
        (mean / arl - 1.0).abs() < 0.15,
        "ARL0 {mean} vs Siegmund {arl}"
    );
    // Given a mean shift of 1 sigma at sample 200 and h for ARL0 = 1e6, then the mean delay is near
    // (h + 1.166) / (mu - k), below Lorden's ln(ARL)/KL scale, and the onset estimate is close.
    let h = cusum_threshold(0.5, 1e6);
    let mut delays = Vec::new();
    let mut onset_err = Vec::new();
    for _ in 0..300 {
        let mut c = Cusum::new(0.5, h);
        for n in 1.. {
            let x = n01(&mut rng) + if n >= 200 { 1.0 } else { 0.0 };
            if let Some(cross) = c.update(n as f64, x) {
                if n >= 200 {
                    delays.push((n - 200) as f64);
                    onset_err.push(cross.t_onset_est_s - 200.0);
                }
                break;
            }
        }
    }
    let mean_delay = delays.iter().sum::<f64>() / delays.len() as f64;
    let expected = (h + 1.166) / 0.5;
    assert!(
        (mean_delay / expected - 1.0).abs() < 0.2,
        "delay {mean_delay} vs {expected}"
    );
    assert!(mean_delay < cusum_delay_limit_samples(1.0, 1.0, 1e6) * 1.2);
    onset_err.sort_by(|a, b| a.total_cmp(b));
    let median = onset_err[onset_err.len() / 2];
    assert!(median.abs() <= 6.0, "median onset error {median} samples");
}

#[test]
fn gate_fires_on_a_jump_only() {
    let gate = ChiSquareGate::default();
    let t6 = gate.threshold(6);
    assert!((50.0..70.0).contains(&t6), "threshold {t6}");
    assert!(gate.update(1.0, 6.0, 6).is_none());
    let a = gate.update(2.0, 400.0, 6).expect("a 20 sigma jump");
    assert_eq!(
        (a.kind, a.t_detect_s, a.t_onset_est_s),
        (AlarmKind::Gate, 2.0, 2.0)
    );
}

#[test]
fn freeze_fires_within_a_few_fixes_while_moving_and_never_when_the_fix_lives() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // Moving at 2 m/s north, fixes at 10 Hz with 0.3 m white noise, IMU displacement known to 2 cm.
    let mut test = FreezeTest::new(FreezeParams::default());
    let mut fired = None;
    let mut frozen = Vector2::zeros();
    for k in 0..600 {
        let t = k as f64 * 0.1;
        let truth = Vector2::new(2.0 * t, 0.0);
        let live = truth + Vector2::new(n01(&mut rng), n01(&mut rng)) * 0.3;
        let fix = if t < 50.0 {
            frozen = live;
            live
        } else {
            frozen
        };
        let imu = Vector2::new(0.2, 0.0) + Vector2::new(n01(&mut rng), n01(&mut rng)) * 0.02;
        if let Some(a) = test.update(t, fix, imu, 0.02 * 0.02) {
            fired = Some(a);
            break;
        }
    }
    let a = fired.expect("freeze detected");
    assert_eq!(a.kind, AlarmKind::Freeze);
    assert!(
        a.t_detect_s > 49.95 && a.t_detect_s <= 50.35,
        "detected at {}",
        a.t_detect_s
    );
    assert!(
        (a.t_onset_est_s - 49.9).abs() < 0.15,
        "onset {}",
        a.t_onset_est_s
    );
    // Hovering (IMU displacement ~0) with a live fix, and moving with a live fix: silent for 1 h.
    for speed in [0.0, 5.0] {
        let mut test = FreezeTest::new(FreezeParams::default());
        for k in 0..36_000 {
            let t = k as f64 * 0.1;
            let fix =
                Vector2::new(speed * t, 0.0) + Vector2::new(n01(&mut rng), n01(&mut rng)) * 0.3;
            let imu =
                Vector2::new(speed * 0.1, 0.0) + Vector2::new(n01(&mut rng), n01(&mut rng)) * 0.02;
            assert!(
                test.update(t, fix, imu, 0.02 * 0.02).is_none(),
                "false alarm at {t} s, {speed} m/s"
            );
        }
    }
}

/// Flying at `vel_ned_m_s` (a climb is NED down negative): fixes at 10 Hz with the receiver's
/// model (0.3 m white noise per axis over a first-order Gauss-Markov slow error of 1.5 m
/// horizontal, 2.5 m vertical, 30 s), the IMU displacement known to 2 cm. `fix_at(t, live,
/// log)` gives the reported fix. Returns the first alarm and how many fixes raised one.
fn fly_fixes(
    seconds: f64,
    seed: u64,
    vel_ned_m_s: Vector3<f64>,
    vertical: bool,
    params: FreezeParams,
    fix_at: impl Fn(f64, Vector3<f64>, &[(f64, Vector3<f64>)]) -> Vector3<f64>,
) -> (Option<rcaapf::detect::Alarm>, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut test = FreezeTest::new(params);
    let sigma = Vector3::new(1.5, 1.5, 2.5);
    let rho: f64 = (-0.1f64 / 30.0).exp();
    let mut slow = Vector3::new(n01(&mut rng), n01(&mut rng), n01(&mut rng)).component_mul(&sigma);
    let mut live_log: Vec<(f64, Vector3<f64>)> = Vec::new();
    let (mut first, mut count) = (None, 0);
    for k in 0..(seconds * 10.0) as usize {
        let t = k as f64 * 0.1;
        let kick = Vector3::new(n01(&mut rng), n01(&mut rng), n01(&mut rng));
        slow = slow * rho + kick.component_mul(&sigma) * (1.0 - rho * rho).sqrt();
        let noise = Vector3::new(n01(&mut rng), n01(&mut rng), n01(&mut rng)) * 0.3;
        let live = vel_ned_m_s * t + slow + noise;
        live_log.push((t, live));
        let fix = fix_at(t, live, &live_log);
        let imu =
            vel_ned_m_s * 0.1 + Vector3::new(n01(&mut rng), n01(&mut rng), n01(&mut rng)) * 0.02;
        let a = if vertical {
            test.update_ned(t, fix, imu, 0.02 * 0.02, 0.02 * 0.02)
        } else {
            test.update(t, fix.xy(), imu.xy(), 0.02 * 0.02)
        };
        if let Some(a) = a {
            first.get_or_insert(a);
            count += 1;
        }
    }
    (first, count)
}

/// The fixes logged so far: (time, live fix).
type FixLog = [(f64, Vector3<f64>)];

/// The last live fix before `t0` from `t0` on.
fn frozen_from(t0: f64) -> impl Fn(f64, Vector3<f64>, &FixLog) -> Vector3<f64> {
    move |t, live, log| {
        if t < t0 {
            live
        } else {
            log.iter()
                .rev()
                .find(|(s, _)| *s < t0 - 1e-9)
                .map_or(live, |(_, p)| *p)
        }
    }
}

#[test]
fn freeze_and_delay_during_a_climb_are_caught_in_altitude_and_a_live_climb_is_silent() {
    let p = FreezeParams::default();
    let up = Vector3::new(0.0, 0.0, -1.5);
    let caught_at_30 = |a: Option<rcaapf::detect::Alarm>, what: &str| {
        let a = a.unwrap_or_else(|| panic!("{what}: not caught"));
        assert_eq!(a.kind, AlarmKind::Freeze);
        assert!(
            a.t_detect_s > 29.95 && a.t_detect_s <= 30.35,
            "{what}: detected at {}",
            a.t_detect_s
        );
    };
    // Frozen at 30 s while climbing at 1.5 m/s straight up: nothing moves horizontally, so the
    // horizontal criteria cannot see it; the vertical ones do within a few fixes.
    caught_at_30(
        fly_fixes(60.0, 3, up, true, p, frozen_from(30.0)).0,
        "climb, frozen",
    );
    assert!(fly_fixes(60.0, 3, up, false, p, frozen_from(30.0))
        .0
        .is_none());
    // Delayed by 3.7 s from 30 s on (the paper's delay attack): the altitude steps back 5.5 m.
    let delayed = |t: f64, live: Vector3<f64>, log: &[(f64, Vector3<f64>)]| {
        if t < 30.0 {
            live
        } else {
            log.iter()
                .rev()
                .find(|(s, _)| *s <= t - 3.7 + 1e-9)
                .map_or(live, |(_, p)| *p)
        }
    };
    caught_at_30(fly_fixes(60.0, 4, up, true, p, delayed).0, "climb, delayed");
    assert!(fly_fixes(60.0, 4, up, false, p, delayed).0.is_none());
    // Cruising at 2 m/s with only the horizontal fix frozen (the altitude live): the horizontal
    // stuck criterion still catches it at once.
    let horizontal_only = |t: f64, live: Vector3<f64>, log: &[(f64, Vector3<f64>)]| {
        let f = frozen_from(30.0)(t, live, log);
        Vector3::new(f.x, f.y, live.z)
    };
    let cruise = Vector3::new(2.0, 0.0, 0.0);
    caught_at_30(
        fly_fixes(60.0, 8, cruise, true, p, horizontal_only).0,
        "cruise, frozen horizontally",
    );
    // A live fix climbing, descending or hovering: silent for an hour each; and the window test
    // calibrated under the receiver's model: at 1e-2 per fix, about 1 % of the fixes over the
    // 3-dof threshold (measured 0.92 % climbing).
    for (seed, rate) in [(5, 1.5), (6, -1.0), (7, 0.0)] {
        let v = Vector3::new(0.0, 0.0, -rate);
        let (a, _) = fly_fixes(3600.0, seed, v, true, p, |_, live, _| live);
        assert!(a.is_none(), "false alarm at {rate} m/s: {a:?}");
        let loose = FreezeParams {
            p_false_alarm: 1e-2,
            ..p
        };
        let (_, n) = fly_fixes(3600.0, seed, v, true, loose, |_, live, _| live);
        let frac = n as f64 / 36_000.0;
        assert!(
            (0.006..=0.015).contains(&frac),
            "{frac} of the fixes at {rate} m/s"
        );
    }
}

#[test]
fn dropout_fires_once_after_the_timeout() {
    let mut d = DropoutTimeout::new(0.5, 0.1);
    assert!(d.poll(10.0).is_none(), "no fix yet: nothing to time out");
    for k in 0..100 {
        d.on_fix(k as f64 * 0.1);
        assert!(d.poll(k as f64 * 0.1 + 0.05).is_none());
    }
    assert!(d.poll(9.9 + 0.5).is_none());
    let a = d.poll(9.9 + 0.51).expect("timeout");
    assert_eq!(a.kind, AlarmKind::Dropout);
    assert!((a.t_onset_est_s - 10.0).abs() < 1e-9);
    assert!(d.poll(12.0).is_none(), "fires once per silence");
}

#[test]
fn rss_consistency_catches_a_slow_drag_and_is_silent_for_10_hours() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let gps_cov = Matrix2::identity() * 2.34;
    let rss_sigma = 15.0;
    let rss_cov = Matrix2::identity() * rss_sigma * rss_sigma;
    // Fault-free: 10 h of fixes at 10 Hz (subsampled to one per 2 s inside).
    let mut test = RssConsistency::new(RssConsistencyParams::default());
    for k in 0..360_000 {
        let t = k as f64 * 0.1;
        let gps = Vector2::new(n01(&mut rng), n01(&mut rng)) * 1.53;
        let rss = Vector2::new(n01(&mut rng), n01(&mut rng)) * rss_sigma;
        assert!(
            test.update(t, gps, gps_cov, rss, rss_cov).is_none(),
            "false alarm at {t} s"
        );
    }
    // A 0.5 m/s drag from t = 100 s: against a 15 m RSS fix (30 m after the x2 inflation) the
    // residual needs ~2-3 minutes to stand out; this test is the backstop for drags the innovation
    // tests were fooled by, not the fast path.
    let mut test = RssConsistency::new(RssConsistencyParams::default());
    let mut hit = None;
    for k in 0..20_000 {
        let t = k as f64 * 0.1;
        let drag = if t > 100.0 { 0.5 * (t - 100.0) } else { 0.0 };
        let gps = Vector2::new(drag, 0.0) + Vector2::new(n01(&mut rng), n01(&mut rng)) * 1.53;
        let rss = Vector2::new(n01(&mut rng), n01(&mut rng)) * rss_sigma;
        if let Some(a) = test.update(t, gps, gps_cov, rss, rss_cov) {
            hit = Some(a);
            break;
        }
    }
    let a = hit.expect("drag detected");
    assert!(
        a.t_detect_s > 100.0 && a.t_detect_s < 300.0,
        "detected at {}",
        a.t_detect_s
    );
    assert!(a.t_onset_est_s > 100.0 && a.t_onset_est_s < a.t_detect_s);
}
