//! The air-data test (`detect::air_data::WindStep`) on synthetic apparent winds: quiet on white
//! noise and on correlated gusts for an hour, a small step caught in seconds in calm air with its
//! onset put before the truth, and the same step left alone in gusty air.

mod common;

use common::n01;
use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::detect::air_data::{WindStep, WindStepParams};
use rcaapf::detect::AlarmKind;

const DT_S: f64 = 0.1;

/// Feeds `seconds` of apparent wind: a mean (2, -1) m/s, first-order Gauss-Markov gusts of
/// `gust_sigma` (time constant 4 s), white noise of `white_sigma`, and a step `step` from
/// `step_at_s`. Returns the first alarm's (detection, onset) times.
fn run(
    seed: u64,
    seconds: f64,
    white_sigma: f64,
    gust_sigma: f64,
    step: Vector2<f64>,
    step_at_s: f64,
) -> Option<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut test = WindStep::new(WindStepParams::default());
    let rho = (-DT_S / 4.0f64).exp();
    let mut gust = Vector2::new(gust_sigma * n01(&mut rng), gust_sigma * n01(&mut rng));
    let steps = (seconds / DT_S) as usize;
    for i in 1..=steps {
        let t = i as f64 * DT_S;
        let k = (1.0 - rho * rho).sqrt() * gust_sigma;
        gust = gust * rho + Vector2::new(k * n01(&mut rng), k * n01(&mut rng));
        let white = Vector2::new(white_sigma * n01(&mut rng), white_sigma * n01(&mut rng));
        let m = Vector2::new(2.0, -1.0)
            + gust
            + white
            + if t >= step_at_s {
                step
            } else {
                Vector2::zeros()
            };
        if let Some(a) = test.update(t, m) {
            assert_eq!(a.kind, AlarmKind::WindStep);
            return Some((a.t_detect_s, a.t_onset_est_s));
        }
    }
    None
}

#[test]
fn an_hour_of_calm_or_gusty_apparent_wind_raises_no_alarm() {
    for seed in 1..=3 {
        assert_eq!(
            run(seed, 3600.0, 0.12, 0.0, Vector2::zeros(), f64::INFINITY),
            None,
            "calm, seed {seed}"
        );
        assert_eq!(
            run(seed, 3600.0, 0.12, 1.0, Vector2::zeros(), f64::INFINITY),
            None,
            "gusty, seed {seed}"
        );
    }
}

#[test]
fn a_slow_drag_is_caught_in_calm_air_with_its_onset_before_the_truth() {
    // A spoofer dragging the fix at 0.37 m/s (the campaign's undetected draw before this test
    // existed), from 100 s, with calm-air noise of 0.12 m/s per sample.
    let step = Vector2::new(-0.25, -0.28);
    for seed in 1..=5 {
        let (t_detect, t_onset) =
            run(seed, 200.0, 0.12, 0.0, step, 100.0).expect("the drag is caught");
        assert!(
            (100.0..103.0).contains(&t_detect),
            "seed {seed}: caught at {t_detect} s"
        );
        assert!(
            t_onset <= 100.0,
            "seed {seed}: onset put at {t_onset} s, after the truth"
        );
    }
}

#[test]
fn in_gusty_air_the_same_drag_is_not_a_number_of_sigmas() {
    let step = Vector2::new(-0.25, -0.28);
    for seed in 1..=3 {
        assert_eq!(
            run(seed, 200.0, 0.12, 1.0, step, 100.0),
            None,
            "seed {seed}"
        );
    }
}

#[test]
fn the_gusts_spread_is_read_from_the_lag_one_covariance() {
    // Given two minutes of apparent wind with 1 m/s Gauss-Markov gusts (4 s) under 0.12 m/s of
    // white noise, and the same noise alone, when the test has seen them, then the gusts' sigma
    // it reads is 1 m/s within 25 %, and under 0.1 m/s without gusts.
    for (gust_sigma, lo, hi) in [(1.0, 0.75, 1.25), (0.0, 0.0, 0.1)] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut test = WindStep::new(WindStepParams::default());
        let rho = (-DT_S / 4.0f64).exp();
        let k = (1.0 - rho * rho).sqrt() * gust_sigma;
        let mut gust = Vector2::new(gust_sigma * n01(&mut rng), gust_sigma * n01(&mut rng));
        assert_eq!(test.gust_sigma_m_s(), None);
        for i in 1..=1200 {
            gust = gust * rho + Vector2::new(k * n01(&mut rng), k * n01(&mut rng));
            let white = Vector2::new(0.12 * n01(&mut rng), 0.12 * n01(&mut rng));
            assert!(test
                .update(i as f64 * DT_S, Vector2::new(2.0, -1.0) + gust + white)
                .is_none());
        }
        let s = test.gust_sigma_m_s().expect("enough samples");
        assert!((lo..hi).contains(&s), "gusts {gust_sigma}: read {s}");
    }
}
