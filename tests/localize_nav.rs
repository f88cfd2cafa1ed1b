//! The navigation filter: its error stays inside its 3-sigma bound with GPS and through 60 s of
//! GPS-denied flight on IMU + baro + RSS in dB, and rewinding to the fault onset undoes a faulty
//! GPS it had fused.

#![allow(clippy::needless_range_loop)] // per-axis index loops, as in the filter

mod common;

use common::n01;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::localize::nav::{
    GpsFix, ImuInput, NavFilter, NavInit, NavInput, NavParams, Rewindable, GRAVITY_M_S2,
};
use rcaapf::localize::{synth, PathLoss};

/// Truth: a circle of 80 m radius at 60 m altitude flown at 5 m/s, level, nose along the track.
struct Truth;
impl Truth {
    const R: f64 = 80.0;
    const W: f64 = 5.0 / 80.0;
    fn pos(t: f64) -> Vector3<f64> {
        Vector3::new(
            Self::R * (Self::W * t).cos(),
            Self::R * (Self::W * t).sin(),
            -60.0,
        )
    }
    fn vel(t: f64) -> Vector3<f64> {
        Vector3::new(
            -Self::R * Self::W * (Self::W * t).sin(),
            Self::R * Self::W * (Self::W * t).cos(),
            0.0,
        )
    }
    fn acc(t: f64) -> Vector3<f64> {
        let p = Self::pos(t);
        Vector3::new(-Self::W * Self::W * p.x, -Self::W * Self::W * p.y, 0.0)
    }
    fn q_nb(t: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, Self::W * t + std::f64::consts::FRAC_PI_2)
    }
}

/// Sensor streams with realistic errors: IMU 200 Hz (bias 0.05 m/s^2, noise 0.05 m/s^2, attitude
/// known to 0.3 deg), GPS 10 Hz (Gauss-Markov 1.5 m / 30 s + 0.3 m white, 0.1 s latency), baro
/// 50 Hz, RSS 10 Hz from 6 GBSs with 2 dB Gudmundson shadowing (20 m) + 0.5 dB white.
struct World {
    rng: ChaCha8Rng,
    gbs: Vec<rcaapf::localize::Gbs>,
    gm: Vector3<f64>,
    shadow: Vec<f64>,
    bias_b: Vector3<f64>,
    tilt: UnitQuaternion<f64>,
}

impl World {
    fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gbs = synth::ring(
            6,
            300.0,
            Vector2::zeros(),
            PathLoss {
                p0_dbm: -30.0,
                alpha: 2.2,
            },
        );
        let gm = Vector3::new(
            1.5 * n01(&mut rng),
            1.5 * n01(&mut rng),
            2.5 * n01(&mut rng),
        );
        let shadow = (0..gbs.len()).map(|_| 2.0 * n01(&mut rng)).collect();
        let bias_b = Vector3::new(0.05, -0.04, 0.03);
        let tilt =
            UnitQuaternion::from_euler_angles(0.3f64.to_radians(), -0.2f64.to_radians(), 0.0);
        Self {
            rng,
            gbs,
            gm,
            shadow,
            bias_b,
            tilt,
        }
    }

    fn imu(&mut self, t: f64, dt: f64) -> ImuInput {
        let q = Truth::q_nb(t);
        let f_ned = Truth::acc(t) - Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let noise = Vector3::new(n01(&mut self.rng), n01(&mut self.rng), n01(&mut self.rng)) * 0.05;
        ImuInput {
            t_s: t,
            dt_s: dt,
            accel_b_m_s2: q.inverse() * f_ned + self.bias_b + noise,
            gyro_b_rad_s: Vector3::zeros(),
            q_nb: self.tilt * q,
        }
    }

    fn gps(&mut self, t: f64, dt: f64) -> GpsFix {
        let rho = (-dt / 30.0f64).exp();
        let k = (1.0 - rho * rho).sqrt();
        let sig = [1.5, 1.5, 2.5];
        for i in 0..3 {
            self.gm[i] = rho * self.gm[i] + sig[i] * k * n01(&mut self.rng);
        }
        let white = Vector3::new(n01(&mut self.rng), n01(&mut self.rng), n01(&mut self.rng)) * 0.3;
        let vn = Vector3::new(n01(&mut self.rng), n01(&mut self.rng), n01(&mut self.rng)) * 0.1;
        GpsFix {
            t_s: t,
            pos_ned_m: Truth::pos(t - 0.1) + self.gm + white,
            vel_ned_m_s: Some(Truth::vel(t - 0.1) + vn),
        }
    }

    fn rss(&mut self, t: f64, ds: f64) -> Vec<(u8, f64)> {
        let rho = (-ds / 20.0f64).exp();
        let k = (1.0 - rho * rho).sqrt();
        let p = Truth::pos(t);
        let mut out = Vec::new();
        for (g, s) in self.gbs.iter().zip(self.shadow.iter_mut()) {
            *s = rho * *s + 2.0 * k * n01(&mut self.rng);
            out.push((g.id, g.mean_rss_dbm(&p) + *s + 0.5 * n01(&mut self.rng)));
        }
        out
    }
}

struct Run {
    /// (t, horizontal error per axis, 1-sigma per axis) every 0.1 s.
    samples: Vec<(f64, Vector2<f64>, Vector2<f64>)>,
}

/// Flies `t_end_s` with GPS until `gps_until_s` (a fault of `gps_offset` from `offset_from_s` on),
/// calling `on_tick(t, nav)` every 0.1 s.
fn fly(
    seed: u64,
    gps_until_s: f64,
    t_end_s: f64,
    mut on_tick: impl FnMut(f64, &mut Rewindable),
    offset: Option<(f64, Vector3<f64>)>,
) -> Run {
    let mut w = World::new(seed);
    let init = NavInit {
        t_s: 0.0,
        pos_ned_m: Truth::pos(0.0) + Vector3::new(1.0, -1.0, 0.5),
        pos_sigma_m: 3.0,
        vel_ned_m_s: Truth::vel(0.0),
        vel_sigma_m_s: 0.5,
    };
    let filter = NavFilter::new(NavParams::default(), w.gbs.clone(), init);
    let mut nav = Rewindable::new(filter, 30.0, 0.5);
    let dt = 1.0 / 200.0;
    let mut samples = Vec::new();
    let steps = (t_end_s / dt).round() as usize;
    for i in 1..=steps {
        let t = i as f64 * dt;
        nav.push(NavInput::Imu(w.imu(t, dt)));
        if i % 4 == 0 {
            let alt = 60.0 + 0.3 * n01(&mut w.rng);
            nav.push(NavInput::Baro { t_s: t, alt_m: alt });
        }
        if i % 20 == 0 {
            if t <= gps_until_s {
                let mut fix = w.gps(t, 0.1);
                if let Some((t0, e)) = offset {
                    if t >= t0 {
                        fix.pos_ned_m += e;
                    }
                }
                nav.push(NavInput::Gps(fix));
            }
            let readings = w.rss(t, 0.5);
            nav.push(NavInput::Rss { t_s: t, readings });
            on_tick(t, &mut nav);
            let p = nav.filter.pos_ned_m();
            let c = nav.filter.pos_cov_m2();
            let truth = Truth::pos(t);
            samples.push((
                t,
                Vector2::new(p.x - truth.x, p.y - truth.y),
                Vector2::new(c[(0, 0)].sqrt(), c[(1, 1)].sqrt()),
            ));
        }
    }
    Run { samples }
}

fn inside_3_sigma(run: &Run, from_s: f64, to_s: f64) -> f64 {
    let sel: Vec<_> = run
        .samples
        .iter()
        .filter(|s| s.0 >= from_s && s.0 <= to_s)
        .collect();
    let ok = sel
        .iter()
        .filter(|(_, e, s)| e.x.abs() <= 3.0 * s.x && e.y.abs() <= 3.0 * s.y)
        .count();
    ok as f64 / sel.len().max(1) as f64
}

#[test]
fn error_stays_inside_3_sigma_with_gps_and_through_60_s_without() {
    // Given a circling flight with GPS for 40 s, then 60 s with IMU + baro + RSS only,
    // when the filter runs on the sensor streams of 4 seeds,
    // then the horizontal error is inside the 3-sigma bound on >= 97 % of the samples in each phase,
    // and the GPS-denied error stays bounded (RSS, not dead reckoning, holds it: with shadowing
    // correlated over 20 m and 5 m/s, about one independent RSS snapshot every 4 s, the steady
    // state is ~23 m per axis; dead reckoning alone would be past 100 m after 60 s).
    for seed in 1..=4 {
        let run = fly(seed, 40.0, 100.0, |_, _| {}, None);
        let with_gps = inside_3_sigma(&run, 5.0, 40.0);
        let denied = inside_3_sigma(&run, 40.1, 100.0);
        assert!(
            with_gps >= 0.97,
            "seed {seed}: {with_gps} inside 3 sigma with GPS"
        );
        assert!(
            denied >= 0.97,
            "seed {seed}: {denied} inside 3 sigma without GPS"
        );
        let late: Vec<f64> = run
            .samples
            .iter()
            .filter(|s| s.0 > 70.0)
            .map(|s| s.1.norm_squared())
            .collect();
        let rms_late = (late.iter().sum::<f64>() / late.len() as f64).sqrt();
        let sigma_end = run.samples.last().map(|s| s.2.norm()).unwrap_or(0.0);
        let sig_late = run
            .samples
            .iter()
            .filter(|s| s.0 > 70.0)
            .map(|s| s.2.norm())
            .sum::<f64>()
            / late.len() as f64;
        // 30 s hold only ~8 independent shadowing realisations, so allow 2x the reported sigma.
        assert!(
            rms_late < 2.0 * sig_late,
            "seed {seed}: RMS error {rms_late} m vs reported {sig_late} m"
        );
        assert!(
            sigma_end < 40.0,
            "seed {seed}: final horizontal sigma {sigma_end} m"
        );
        let with_gps_worst = run
            .samples
            .iter()
            .filter(|s| s.0 > 5.0 && s.0 <= 40.0)
            .map(|s| s.1.norm())
            .fold(0.0, f64::max);
        assert!(
            with_gps_worst < 6.0,
            "seed {seed}: error with GPS reached {with_gps_worst} m"
        );
    }
}

#[test]
fn rewinding_to_the_onset_undoes_a_fused_gps_offset() {
    // Given a 15 m GPS offset from t = 30 s that the filter fuses (nothing gates it; the IMU and the
    // receiver-error states let only ~4 m of it into the position in 2 s) until a
    // detector fires at t = 32 s with onset estimate 30 s,
    // when the filter rewinds to the last state before the onset and replays IMU/baro/RSS,
    // then its error a few seconds later is the GPS-denied error, not the 15 m offset.
    let offset = Vector3::new(15.0, 0.0, 0.0);
    let mut restarted = None;
    let run = fly(
        7,
        1e9,
        40.0,
        |t, nav| {
            if (t - 32.0).abs() < 1e-9 {
                let p_before = nav.filter.pos_ned_m();
                restarted = Some(nav.rewind_without_gps(30.0));
                // Rewinding moved the estimate back towards the truth.
                let truth = Truth::pos(t);
                assert!(
                    (nav.filter.pos_ned_m() - truth).xy().norm() < (p_before - truth).xy().norm()
                );
            }
        },
        Some((30.0, offset)),
    );
    let t0 = restarted.expect("rewound");
    assert!((29.0..=30.0).contains(&t0), "restarted from {t0}");
    let err_31 = run
        .samples
        .iter()
        .find(|s| (s.0 - 31.9).abs() < 1e-6)
        .map(|s| s.1.norm())
        .unwrap_or(0.0);
    let err_35 = run
        .samples
        .iter()
        .find(|s| (s.0 - 35.0).abs() < 1e-6)
        .map(|s| s.1.norm())
        .unwrap_or(f64::MAX);
    assert!(
        err_31 > 3.0,
        "the offset had been fused: error {err_31} m before the rewind"
    );
    assert!(err_35 < 2.0, "error {err_35} m after the rewind");
}
