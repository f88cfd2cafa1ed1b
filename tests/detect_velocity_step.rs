//! The GPS-velocity step test on synthetic signals: calibrated under its own model, blind to a
//! constant and a linearly changing acceleration error, firing on a 0.5 m/s drag within ~1 s;
//! and the monitor's IMU sub-stepping for sparse logs.

mod common;

use common::n01;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::detect::monitor::{imu_substeps, NAV_MAX_STEP_S};
use rcaapf::detect::stats::chi2_threshold;
use rcaapf::detect::velocity_step::{VelocityStep, VelocityStepParams};
use rcaapf::detect::AlarmKind;
use rcaapf::localize::nav::ImuInput;

/// A vehicle weaving at up to ~1.6 m/s^2, 100 Hz IMU, 10 Hz GPS velocity (0.1 m/s white noise,
/// 0.1 s latency). `accel_err(t)` is added to what the IMU reports; the GPS velocity steps by
/// `step` at `t_step_s`. Returns every statistic and the first alarm.
fn fly(
    seconds: f64,
    seed: u64,
    accel_err: impl Fn(f64) -> Vector2<f64>,
    step: Vector2<f64>,
    t_step_s: f64,
) -> (Vec<f64>, Option<rcaapf::detect::Alarm>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let p = VelocityStepParams::default();
    let mut test = VelocityStep::new(p);
    let accel = |t: f64| Vector2::new(1.5 * (0.3 * t).sin(), 0.6 * (0.11 * t).cos());
    // Exact velocity of `accel` (integrated analytically).
    let vel = |t: f64| {
        Vector2::new(
            -1.5 / 0.3 * (0.3 * t).cos() + 5.0,
            0.6 / 0.11 * (0.11 * t).sin(),
        )
    };
    let (imu_dt, steps_per_fix) = (0.01, 10);
    let mut stats = Vec::new();
    let mut first = None;
    let n_fix = (seconds * 10.0) as usize;
    for k in 1..=n_fix {
        for j in 0..steps_per_fix {
            let t = (k - 1) as f64 * 0.1 + (j + 1) as f64 * imu_dt;
            // The held sample over (t - dt, t]: the mean acceleration over it plus sensor noise.
            let a = accel(t - 0.5 * imu_dt) + accel_err(t);
            // Reference error as the model has it: white acceleration error of density q_a plus
            // the held-sample error sigma_a, per sample.
            let sd = (p.accel_noise_m_s2_sqrt_hz.powi(2) / imu_dt
                + p.accel_sample_sigma_m_s2.powi(2))
            .sqrt();
            let noise = Vector2::new(n01(&mut rng), n01(&mut rng)) * sd;
            let a3 = Vector3::new(a.x + noise.x, a.y + noise.y, 0.0);
            test.on_imu(t, imu_dt, &a3);
        }
        let t = k as f64 * 0.1;
        let measured_at = t - p.latency_s;
        let mut v = vel(measured_at) + Vector2::new(n01(&mut rng), n01(&mut rng)) * 0.1;
        if t >= t_step_s {
            v += step;
        }
        if let Some(a) = test.update(t, v) {
            first.get_or_insert(a);
        }
        stats.push(test.statistic());
    }
    (stats, first)
}

#[test]
fn silent_for_two_hours_and_calibrated_under_its_model() {
    // Given white GPS velocity noise and a reference error inside the model, when the test runs
    // for 2 h at 10 Hz, then it never fires, and the largest statistic over the candidates
    // exceeds the per-candidate 1e-3 quantile of chi-square(2) in between 1e-3 and 7e-3 of the
    // fixes (at least one candidate's rate, at most the union over the seven).
    let (stats, first) = fly(7200.0, 1, |_| Vector2::zeros(), Vector2::zeros(), 1e9);
    assert!(first.is_none(), "false alarm {first:?}");
    let q = chi2_threshold(1e-3, 2);
    let tested: Vec<&f64> = stats.iter().filter(|s| **s > 0.0).collect();
    assert!(tested.len() > 70_000, "{} fixes tested", tested.len());
    let frac = tested.iter().filter(|s| ***s > q).count() as f64 / tested.len() as f64;
    assert!((1e-3..=7e-3).contains(&frac), "fraction over q: {frac}");
}

#[test]
fn blind_to_constant_and_linearly_changing_acceleration_errors() {
    // A 0.2 m/s^2 accelerometer bias (a 1.2 deg tilt error), one that grows by 0.05 m/s^2 per
    // minute, and a slow 0.1 m/s^2 oscillation (period 120 s): the trend terms take them,
    // nothing fires in 10 min.
    let err = |t: f64| {
        Vector2::new(0.2, -0.15)
            + Vector2::new(0.05, 0.03) * (t / 60.0)
            + Vector2::new(0.1, 0.1) * (std::f64::consts::TAU * t / 120.0).sin()
    };
    let (_, first) = fly(600.0, 2, err, Vector2::zeros(), 1e9);
    assert!(first.is_none(), "false alarm {first:?}");
}

#[test]
fn a_half_metre_per_second_drag_fires_within_seconds() {
    // The sim's consistent drag: the GPS velocity steps by 0.5 m/s at 300 s, with the model's
    // full reference error. Over 20 seeds the first alarm comes within 3 s (median within 1.5 s)
    // and puts the onset within 0.5 s of the step.
    let mut delays = Vec::new();
    for seed in 10..30 {
        let (_, first) = fly(
            330.0,
            seed,
            |_| Vector2::new(0.1, 0.0),
            Vector2::new(0.0, 0.5),
            300.0,
        );
        let a = first.unwrap_or_else(|| panic!("seed {seed}: not detected"));
        assert_eq!(a.kind, AlarmKind::VelocityStep);
        assert!(
            a.t_detect_s >= 300.0 && a.t_detect_s <= 303.0,
            "seed {seed}: {a:?}"
        );
        assert!((a.t_onset_est_s - 300.0).abs() <= 0.5, "seed {seed}: {a:?}");
        assert!(a.statistic > a.threshold);
        delays.push(a.t_detect_s - 300.0);
    }
    delays.sort_by(f64::total_cmp);
    assert!(delays[delays.len() / 2] <= 1.5, "delays {delays:?}");
}

#[test]
fn non_finite_input_is_ignored() {
    let mut test = VelocityStep::new(VelocityStepParams::default());
    for k in 1..=100 {
        let t = k as f64 * 0.1;
        test.on_imu(t, 0.1, &Vector3::new(f64::NAN, 0.0, 0.0));
        test.on_imu(t, 0.1, &Vector3::zeros());
        assert!(test.update(t, Vector2::new(f64::NAN, 0.0)).is_none());
        assert!(test.update(t, Vector2::new(0.0, 0.0)).is_none());
    }
    assert!(test.statistic().is_finite());
}

#[test]
fn sparse_imu_intervals_are_split_into_filter_steps() {
    let imu = |dt_s: f64| ImuInput {
        t_s: 20.0,
        dt_s,
        accel_b_m_s2: Vector3::new(0.1, 0.2, -9.8),
        gyro_b_rad_s: Vector3::zeros(),
        q_nb: UnitQuaternion::identity(),
    };
    // A 10 Hz log: 0.1 s plus float jitter (the filter's predict() skips anything above 0.1 s).
    for dt in [0.1 + 2e-15, 0.35, 0.5] {
        let steps = imu_substeps(&imu(dt), 0.5);
        assert!(steps.len() >= 2, "{dt}: {steps:?}");
        assert!(steps
            .iter()
            .all(|s| s.dt_s > 0.0 && s.dt_s <= NAV_MAX_STEP_S));
        let total: f64 = steps.iter().map(|s| s.dt_s).sum();
        assert!((total - dt).abs() < 1e-12, "{dt}: {total}");
        let last = steps.last().map(|s| s.t_s).unwrap_or(f64::NAN);
        assert!((last - 20.0).abs() < 1e-12);
        assert!(steps.iter().all(|s| s.accel_b_m_s2 == imu(dt).accel_b_m_s2));
    }
    // Within the filter's step, and gaps beyond the limit, pass through unchanged.
    for dt in [0.002, 0.1, 0.75] {
        assert_eq!(imu_substeps(&imu(dt), 0.5), vec![imu(dt)]);
    }
}
