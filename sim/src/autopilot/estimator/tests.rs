use super::*;
use crate::sensors::FixType;

fn fix(t_s: f64, pos: Vector3<f64>) -> GpsSolution {
    GpsSolution {
        time: SimTime::from_secs_f64(t_s),
        pos_ned_m: pos,
        vel_ned_m_s: Vector3::zeros(),
        eph_m: 1.0,
        epv_m: 1.5,
        s_acc_m_s: 0.1,
        satellites: 12,
        fix_type: FixType::Fix3d,
    }
}

fn at_rest_imu(t_s: f64, dt: f64) -> ImuSample {
    ImuSample {
        time: SimTime::from_secs_f64(t_s),
        accel_b_m_s2: Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
        gyro_b_rad_s: Vector3::zeros(),
        dt_s: dt,
    }
}

/// Runs a stationary vehicle with GPS at `pos(t)`; returns the estimator.
fn run(p: &EstimatorParams, t_end: f64, gps_pos: impl Fn(f64) -> Vector3<f64>) -> Estimator {
    let mut e = Estimator::new();
    let dt = 0.004;
    let n = (t_end / dt) as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        e.on_imu(p, &at_rest_imu(t, dt));
        if k % 25 == 0 {
            e.on_gps(p, &fix(t, gps_pos(t)));
        }
        while e.poll_event().is_some() {}
    }
    e
}

#[test]
fn converges_to_a_consistent_gps() {
    let p = EstimatorParams::default();
    let e = run(&p, 10.0, |_| Vector3::new(5.0, -3.0, -10.0));
    let est = e.estimate();
    assert!(
        (est.pos_ned_m - Vector3::new(5.0, -3.0, -10.0)).norm() < 0.05,
        "{:?}",
        est.pos_ned_m
    );
    assert!(est.hpos_valid && !e.gps_status().hpos_rejected);
}

#[test]
fn large_jump_is_rejected_then_reset_after_the_timeout() {
    let p = EstimatorParams::default();
    let jump_at = 10.0;
    let pos = |t: f64| {
        if t < jump_at {
            Vector3::zeros()
        } else {
            Vector3::new(30.0, 0.0, 0.0)
        }
    };
    // 3 s after the jump: still rejected, dead reckoning holds the old position.
    let e = run(&p, jump_at + 3.0, pos);
    assert!(e.gps_status().hpos_rejected);
    assert!(
        e.estimate().pos_ned_m.x.abs() < 0.5,
        "{:?}",
        e.estimate().pos_ned_m
    );
    // After EKF2_GPS_RST_TO (7 s) the filter resets to GPS.
    let e = run(&p, jump_at + 8.0, pos);
    assert_eq!(e.gps_status().resets, 1);
    assert!((e.estimate().pos_ned_m.x - 30.0).abs() < 0.5);
}

#[test]
fn gps_off_leaves_dead_reckoning_and_aiding_times_out() {
    let p = EstimatorParams {
        gps_ctrl: 7,
        ..EstimatorParams::default()
    };
    let mut e = run(&p, 5.0, |_| Vector3::zeros());
    assert!(e.estimate().hpos_valid);
    let p_off = EstimatorParams { gps_ctrl: 0, ..p };
    for k in 0..2000 {
        let t = 5.0 + k as f64 * 0.004;
        e.on_imu(&p_off, &at_rest_imu(t, 0.004));
        if k % 25 == 0 {
            e.on_gps(&p_off, &fix(t, Vector3::new(100.0, 0.0, 0.0)));
        }
    }
    assert!(!e.estimate().hpos_valid, "no aiding for 8 s");
    assert!(
        e.estimate().pos_ned_m.x.abs() < 1.0,
        "GPS not fused when EKF2_GPS_CTRL = 0"
    );
    // External vision takes over.
    let p_ev = EstimatorParams {
        gps_ctrl: 0,
        ev_ctrl: 1,
        ..p
    };
    for k in 0..500 {
        let t = 13.0 + k as f64 * 0.004;
        e.on_imu(&p_ev, &at_rest_imu(t, 0.004));
        if k % 10 == 0 {
            e.on_external_position(
                &p_ev,
                SimTime::from_secs_f64(t),
                &Vector3::new(0.5, 0.5, f64::NAN),
                &Vector3::repeat(0.04),
            );
        }
    }
    let est = e.estimate();
    assert!(est.hpos_valid);
    assert!(
        (est.pos_ned_m.x - 0.5).abs() < 0.1 && (est.pos_ned_m.y - 0.5).abs() < 0.1,
        "{:?}",
        est.pos_ned_m
    );
}
