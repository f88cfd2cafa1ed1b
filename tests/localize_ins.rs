//! The navigation filter's strapdown mode (`NavParams::ins`): it learns the gyro bias while GPS
//! aids it, its dead-reckoning error after GPS loss stays inside its 3-sigma bound, and it does
//! not inherit the error of an autopilot attitude that degrades once GPS is gone (which the
//! mode that rotates by the given attitude does).

mod common;

use common::n01;
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::localize::nav::{
    GpsFix, ImuInput, InsParams, NavFilter, NavInit, NavInput, NavParams, Rewindable, GRAVITY_M_S2,
};

/// Truth: hover for 40 s, then a straight leg north-east at 4 m/s (accelerating over 4 s), level,
/// nose at 30 deg, 60 m up.
fn truth(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let dir = Vector3::new(30f64.to_radians().cos(), 30f64.to_radians().sin(), 0.0);
    let (t0, ta, v) = (40.0, 4.0, 4.0);
    let a = v / ta;
    let p0 = Vector3::new(0.0, 0.0, -60.0);
    if t < t0 {
        (p0, Vector3::zeros(), Vector3::zeros())
    } else if t < t0 + ta {
        let s = t - t0;
        (p0 + dir * (0.5 * a * s * s), dir * (a * s), dir * a)
    } else {
        let s = t - t0 - ta;
        (
            p0 + dir * (0.5 * a * ta * ta + v * s),
            dir * v,
            Vector3::zeros(),
        )
    }
}

const GYRO_BIAS: [f64; 3] = [4e-4, -3e-4, 2e-4];

/// Flies to `t_end_s` with GPS (10 Hz, 1.5 m Gauss-Markov + 0.3 m, velocity 0.1 m/s) until
/// `gps_until_s`; IMU at 250 Hz with accelerometer bias (0.03, -0.12, 0.02) m/s^2 and noise,
/// gyro bias [`GYRO_BIAS`] and noise. The attitude handed to the filter is the autopilot's: it
/// absorbs the accelerometer bias into its tilt while GPS aids it, and after GPS loss its tilt
/// error grows by 0.5 deg over 10 s (a fault's pull and gyro drift, as measured in the SITL).
/// Returns (t, horizontal error, horizontal 1-sigma) every 0.5 s and the final filter.
fn fly(
    params: NavParams,
    seed: u64,
    gps_until_s: f64,
    t_end_s: f64,
) -> (Vec<(f64, f64, f64)>, NavFilter) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q_true = UnitQuaternion::from_euler_angles(0.0, 0.0, 30f64.to_radians());
    let ba = Vector3::new(0.03, -0.12, 0.02);
    let bg = Vector3::from(GYRO_BIAS);
    // The tilt that cancels the accelerometer bias at rest: R_est (f + b) = -g.
    let absorbed = UnitQuaternion::rotation_between(
        &(q_true * (Vector3::new(0.0, 0.0, -GRAVITY_M_S2) + ba)),
        &Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
    )
    .unwrap_or_else(UnitQuaternion::identity);
    let init = NavInit {
        t_s: 0.0,
        pos_ned_m: truth(0.0).0,
        pos_sigma_m: 3.0,
        vel_ned_m_s: Vector3::zeros(),
        vel_sigma_m_s: 0.5,
    };
    let mut nav = Rewindable::new(NavFilter::new(params, Vec::new(), init), 30.0, 0.5);
    let dt = 1.0 / 250.0;
    let mut gm = Vector3::new(
        1.5 * n01(&mut rng),
        1.5 * n01(&mut rng),
        2.5 * n01(&mut rng),
    );
    let mut out = Vec::new();
    let steps = (t_end_s / dt).round() as usize;
    for i in 1..=steps {
        let t = i as f64 * dt;
        let (p, v, a) = truth(t);
        let noise = |rng: &mut ChaCha8Rng, s: f64| Vector3::new(n01(rng), n01(rng), n01(rng)) * s;
        let f_b = q_true.inverse() * (a - Vector3::new(0.0, 0.0, GRAVITY_M_S2))
            + ba
            + noise(&mut rng, 0.05);
        let w_b = bg + noise(&mut rng, 2.5e-3);
        let extra = ((t - gps_until_s).max(0.0) / 10.0).min(1.0) * 0.5f64.to_radians();
        let q_given = UnitQuaternion::from_euler_angles(extra, 0.0, 0.0) * absorbed * q_true;
        nav.push(NavInput::Imu(ImuInput {
            t_s: t,
            dt_s: dt,
            accel_b_m_s2: f_b,
            gyro_b_rad_s: w_b,
            q_nb: q_given,
        }));
        if i % 5 == 0 {
            nav.push(NavInput::Baro {
                t_s: t,
                alt_m: -p.z + 0.3 * n01(&mut rng),
            });
        }
        if i % 25 == 0 && t <= gps_until_s {
            let rho = (-0.1f64 / 30.0).exp();
            let k = (1.0 - rho * rho).sqrt();
            for (j, s) in [1.5, 1.5, 2.5].iter().enumerate() {
                gm[j] = rho * gm[j] + s * k * n01(&mut rng);
            }
            let (p_lag, v_lag, _) = truth(t - 0.1);
            let vel = v_lag + noise(&mut rng, 0.1);
            nav.push(NavInput::Gps(GpsFix {
                t_s: t,
                pos_ned_m: p_lag + gm + noise(&mut rng, 0.3),
                vel_ned_m_s: Some(Vector3::new(vel.x, vel.y, f64::NAN)),
            }));
        }
        if i % 125 == 0 {
            let _ = v;
            let c = nav.filter.pos_cov_m2();
            out.push((
                t,
                (nav.filter.pos_ned_m() - p).xy().norm(),
                (c[(0, 0)] + c[(1, 1)]).sqrt(),
            ));
        }
    }
    (out, nav.filter)
}

fn ins_params() -> NavParams {
    NavParams {
        ins: Some(InsParams::default()),
        accel_noise_m_s2_sqrt_hz: 0.05,
        ..NavParams::default()
    }
}

#[test]
fn strapdown_learns_the_gyro_bias_and_stays_inside_its_3_sigma_without_gps() {
    for seed in 1..=3 {
        let (run, f) = fly(ins_params(), seed, 60.0, 90.0);
        let bg = f.gyro_bias_rad_s().expect("strapdown mode");
        let err = bg - Vector3::from(GYRO_BIAS);
        // Roll and pitch gyro biases are observable through the tilt; a hover and one leg
        // leave yaw to the heading reference.
        assert!(
            err.x.abs() < 1e-4 && err.y.abs() < 1e-4,
            "seed {seed}: gyro bias error {err:?} rad/s"
        );
        let outage: Vec<_> = run.iter().filter(|s| s.0 > 60.0).collect();
        let inside = outage.iter().filter(|s| s.1 <= 3.0 * s.2).count();
        assert!(
            inside == outage.len(),
            "seed {seed}: {inside}/{} samples inside 3 sigma",
            outage.len()
        );
        let last = outage.last().expect("samples");
        assert!(
            last.1 < 15.0,
            "seed {seed}: {:.1} m after 30 s without GPS",
            last.1
        );
    }
}

#[test]
fn strapdown_does_not_inherit_a_degrading_autopilot_attitude() {
    for seed in 1..=3 {
        let (ins, _) = fly(ins_params(), seed, 60.0, 90.0);
        let (given, _) = fly(NavParams::default(), seed, 60.0, 90.0);
        let e_ins = ins.last().expect("samples").1;
        let e_given = given.last().expect("samples").1;
        assert!(
            e_ins < 0.5 * e_given,
            "seed {seed}: 30 s after GPS loss, strapdown {e_ins:.1} m vs given attitude {e_given:.1} m"
        );
    }
}
