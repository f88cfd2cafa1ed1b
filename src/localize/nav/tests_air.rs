//! The drag fusion's claim follows the air: the adaptive drag noise falls to what calm
//! innovations show and rises in gusts, and the mean wind walks faster once gusts are states.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The vehicle's drag: an F450's quadratic coefficient (Cd 0.1 at 1.2 kg) and rotor drag.
const K_PER_M: f64 = 0.1 / 1.2;
const MU_PER_S: f64 = 0.15;

/// Steady flight at 5 m/s north in still air: the attitude (pitched forward by `theta`, the
/// thrust holding the drag, `tan theta = D / g`) and the body specific force
/// `R^T (0, 0, -g)`, whose body-x part is the drag `D cos theta` of the filter's model
/// (`D = -(k |u| + mu s) |u|`, thrust ratio `s = cos theta`).
fn steady_flight() -> (UnitQuaternion<f64>, Vector3<f64>) {
    let mut theta = 0.0f64;
    for _ in 0..20 {
        let drag = -(K_PER_M * 5.0 + MU_PER_S * theta.cos()) * 5.0;
        theta = (drag / GRAVITY_M_S2).atan();
    }
    let q = UnitQuaternion::from_euler_angles(0.0, theta, 0.0);
    let f = q.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_M_S2);
    (q, f)
}

/// A drag filter (the given attitude level) flying north at 5 m/s in still air for `secs`:
/// IMU at 100 Hz ([`steady_flight`], body-x/y noise whose 0.1 s mean, the drag window, has
/// standard deviation `noise_m_s2`: calm air the accelerometer's, gusty air the gusts' drag)
/// and a velocity reading (0.1 m/s) every 0.1 s.
fn flown(drag: DragParams, noise_m_s2: f64, secs: u32) -> NavFilter {
    let params = NavParams {
        drag: Some(drag),
        ..NavParams::default()
    };
    let v = Vector3::new(5.0, 0.0, 0.0);
    let init = NavInit {
        t_s: 0.0,
        pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
        pos_sigma_m: 1.0,
        vel_ned_m_s: v,
        vel_sigma_m_s: 0.1,
    };
    let mut f = NavFilter::new(params, Vec::new(), init);
    // The vehicle's stated drag as the prior, as the companion sets it.
    f.set_drag_coefficient(K_PER_M, 0.15);
    f.set_rotor_drag(MU_PER_S, 0.15);
    f.set_airborne(true);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Per 100 Hz sample: its mean over a 0.1 s window has `noise_m_s2`.
    let half_width = noise_m_s2 * 10f64.sqrt() * 3f64.sqrt();
    let (q_nb, force_b) = steady_flight();
    for k in 1..=secs * 100 {
        let t_s = f64::from(k) * 0.01;
        let mut accel_b_m_s2 = force_b;
        for axis in 0..2 {
            accel_b_m_s2[axis] += rng.random_range(-half_width..half_width);
        }
        f.predict(&ImuInput {
            t_s,
            dt_s: 0.01,
            accel_b_m_s2,
            gyro_b_rad_s: Vector3::zeros(),
            q_nb,
        });
        if k % 10 == 0 {
            f.fuse_velocity_ned(&v, 0.1);
        }
    }
    f
}

/// The drag noise adapted down to 0.02 m/s^2 in calm air.
fn floored() -> DragParams {
    DragParams {
        accel_sigma_min_m_s2: 0.02,
        ..DragParams::default()
    }
}

/// The drag noise at the model's figure, only ever raised from it.
fn raised_only() -> DragParams {
    DragParams {
        accel_sigma_min_m_s2: DragParams::default().accel_sigma_m_s2,
        ..DragParams::default()
    }
}

fn wind_sigma_m_s(f: &NavFilter) -> f64 {
    let id = f.idrag().expect("drag");
    f.p[(id + 2, id + 2)].sqrt()
}

/// The noise the next drag window's update takes, per row (m/s^2)^2, after `flown`.
fn drag_noise(drag: DragParams, noise_m_s2: f64) -> f64 {
    let mut f = flown(drag, noise_m_s2, 30);
    let (q_nb, force) = steady_flight();
    let r_nb = q_nb.to_rotation_matrix().into_inner();
    let innov = f
        .fuse_drag(&force, -force.z / GRAVITY_M_S2, 0.1, &r_nb)
        .expect("a window of the steady flight is not gated out");
    innov.r[(0, 0)].max(innov.r[(1, 1)])
}

#[test]
fn calm_innovations_lower_the_drag_noise_to_its_floor() {
    // 0.005 m/s^2 of noise, a tenth of the model's 0.05: the adaptive noise falls to its
    // floor (0.02); raised only, it stays at the model's.
    let adaptive = drag_noise(floored(), 0.005);
    let fixed = drag_noise(raised_only(), 0.005);
    assert!(
        (adaptive - 0.02f64.powi(2)).abs() < 1e-9,
        "calm air: {adaptive}"
    );
    assert!(
        (fixed - 0.05f64.powi(2)).abs() < 1e-9,
        "calm air, raised only: {fixed}"
    );
}

#[test]
fn gusty_innovations_raise_the_drag_noise_either_way() {
    // 0.3 m/s^2 of noise: both raise the noise towards the innovations' 0.09 (m/s^2)^2.
    for d in [floored(), raised_only()] {
        let r = drag_noise(d, 0.3);
        assert!(r > 0.05 && r < 0.15, "gusty air: {r}");
    }
}

#[test]
fn learnt_gusts_make_the_mean_wind_walk_faster() {
    let d = DragParams {
        auto_gusts: false,
        ..DragParams::default()
    };
    let growth = |gusts: Option<f64>| {
        let mut f = flown(d, 0.005, 5);
        if let Some(s) = gusts {
            f.set_gusts(s);
        }
        f.set_airborne(false);
        let before = wind_sigma_m_s(&f).powi(2);
        for k in 1..=1000 {
            f.predict(&ImuInput {
                t_s: 5.0 + f64::from(k) * 0.01,
                dt_s: 0.01,
                accel_b_m_s2: Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
                gyro_b_rad_s: Vector3::zeros(),
                q_nb: UnitQuaternion::identity(),
            });
        }
        f.propagate_cov();
        wind_sigma_m_s(&f).powi(2) - before
    };
    let (calm, gusty) = (growth(None), growth(Some(1.0)));
    // 10 s of walk: 0.01^2 * 10 in calm air, (0.2 * 1)^2 * 10 in 1 m/s gusts.
    assert!((calm - 1e-3).abs() < 1e-4, "calm growth {calm}");
    assert!((gusty - 0.4).abs() < 0.04, "gusty growth {gusty}");
}
