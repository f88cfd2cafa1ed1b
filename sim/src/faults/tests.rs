//! Tests of the fault kinds and the injector.

use super::*;
use crate::sensors::{stream_rng, FixType};

fn nominal(t_s: f64) -> GpsSolution {
    GpsSolution {
        time: SimTime::from_secs_f64(t_s),
        pos_ned_m: Vector3::new(3.0 * t_s, -t_s, -50.0 + 0.1 * t_s),
        vel_ned_m_s: Vector3::new(3.0, -1.0, 0.1),
        eph_m: 1.5,
        epv_m: 2.5,
        s_acc_m_s: 0.1,
        satellites: 14,
        fix_type: FixType::Fix3d,
    }
}

fn run(fault: GpsFault) -> Vec<(f64, Option<GpsSolution>)> {
    let mut inj = GpsFaultInjector::new(vec![fault], stream_rng(1, 7));
    (0..400)
        .map(|i| i as f64 * 0.1)
        .map(|t| {
            (
                t,
                inj.apply(
                    Some(nominal(t)),
                    SimTime::from_secs_f64(t),
                    &nominal(t).pos_ned_m,
                ),
            )
        })
        .collect()
}

#[test]
fn offset_equals_e_after_onset_and_nothing_before() {
    for (t, s) in run(GpsFault::Offset {
        onset_s: 10.0,
        north_m: 20.0,
        east_m: -5.0,
        down_m: 1.0,
    }) {
        let e = s.unwrap().pos_ned_m - nominal(t).pos_ned_m;
        let want = if t >= 10.0 {
            Vector3::new(20.0, -5.0, 1.0)
        } else {
            Vector3::zeros()
        };
        assert!((e - want).norm() < 1e-12, "t={t} e={e:?}");
    }
}

#[test]
fn freeze_holds_the_onset_fix() {
    for (t, s) in run(GpsFault::Freeze { onset_s: 10.0 }) {
        let s = s.unwrap();
        let src = if t >= 10.0 { nominal(10.0) } else { nominal(t) };
        assert!(
            (s.pos_ned_m - src.pos_ned_m).norm() < 1e-12 && s.vel_ned_m_s == src.vel_ned_m_s,
            "t={t}"
        );
        assert_eq!(s.time, SimTime::from_secs_f64(t));
    }
}

#[test]
fn delay_holds_then_equals_r_tilde_of_t_minus_t() {
    let (t0, big_t) = (10.0, 5.0);
    for (t, s) in run(GpsFault::Delay {
        onset_s: t0,
        delay_s: big_t,
    }) {
        let s = s.unwrap();
        let src = if t < t0 {
            nominal(t)
        } else if t < t0 + big_t {
            nominal(t0)
        } else {
            nominal(t - big_t)
        };
        assert!(
            (s.pos_ned_m - src.pos_ned_m).norm() < 1e-9,
            "t={t}: {:?} vs {:?}",
            s.pos_ned_m,
            src.pos_ned_m
        );
    }
}

#[test]
fn ramp_accelerates_to_its_speed_with_position_and_velocity_consistent() {
    // 0.1 m/s^2 east, capped at 1.5 m/s: the cap is reached 15 s after the onset at 5 s.
    let f = GpsFault::Ramp {
        onset_s: 5.0,
        north_m_s2: 0.0,
        east_m_s2: 0.1,
        down_m_s2: 0.0,
        max_speed_m_s: 1.5,
    };
    let out = run(f);
    for (t, s) in &out {
        let s = s.unwrap();
        let dt = (t - 5.0).max(0.0);
        let (want_p, want_v) = if dt <= 15.0 {
            (0.05 * dt * dt, 0.1 * dt)
        } else {
            (0.05 * 225.0 + 1.5 * (dt - 15.0), 1.5)
        };
        let dp = s.pos_ned_m - nominal(*t).pos_ned_m;
        let dv = s.vel_ned_m_s - nominal(*t).vel_ned_m_s;
        assert!(
            (dp.y - want_p).abs() < 1e-9 && dp.x.abs() < 1e-12,
            "t={t} dp={dp:?}"
        );
        assert!((dv.y - want_v).abs() < 1e-9, "t={t} dv={dv:?}");
    }
    // Consistent: the position offset is the integral of the velocity offset.
    let offset = |i: usize| {
        let (t, s) = &out[i];
        (s.unwrap().pos_ned_m - nominal(*t).pos_ned_m).y
    };
    let vel = |i: usize| {
        let (t, s) = &out[i];
        (s.unwrap().vel_ned_m_s - nominal(*t).vel_ned_m_s).y
    };
    for i in 51..399 {
        let trapezoid = 0.5 * (vel(i) + vel(i + 1)) * 0.1;
        assert!(
            (offset(i + 1) - offset(i) - trapezoid).abs() < 1e-9,
            "i={i}"
        );
    }
}

#[test]
fn ramp_parses_and_its_parameters_are_checked() {
    assert_eq!(
        GpsFault::parse_cli("ramp:0,0.05,3@60").unwrap(),
        GpsFault::Ramp {
            onset_s: 60.0,
            north_m_s2: 0.0,
            east_m_s2: 0.05,
            down_m_s2: 0.0,
            max_speed_m_s: 3.0,
        }
    );
    assert!(matches!(
        GpsFault::parse_cli("ramp:0,0,0.02,1@60").unwrap(),
        GpsFault::Ramp { down_m_s2, .. } if down_m_s2 == 0.02
    ));
    for (spec, want) in [
        (
            "ramp:0,0,3@60",
            "acceleration must be at least 1e-4 m/s^2 in magnitude, got 0",
        ),
        (
            "ramp:0,0.1,0@60",
            "max_speed_m_s must be in (0, 100] m/s, got 0",
        ),
        (
            "ramp:0,20,1@60",
            "east_m_s2 must be in [-10, 10] m/s^2, got 20",
        ),
        (
            "ramp:0,inf,1@60",
            "east_m_s2 must be in [-10, 10] m/s^2, got inf",
        ),
    ] {
        let e = GpsFault::parse_cli(spec).expect_err(spec).to_string();
        assert!(e.ends_with(want), "{spec}: {e}");
    }
    assert!(matches!(
        GpsFault::parse_cli("ramp:0.1,1@60"),
        Err(FaultParseError::Arity { .. })
    ));
}

#[test]
fn drift_grows_linearly_and_dropout_drops() {
    for (t, s) in run(GpsFault::Drift {
        onset_s: 5.0,
        north_m_s: 0.5,
        east_m_s: 0.0,
        down_m_s: 0.0,
    }) {
        let e = s.unwrap().pos_ned_m - nominal(t).pos_ned_m;
        assert!((e.x - 0.5 * (t - 5.0).max(0.0)).abs() < 1e-9);
    }
    for (t, s) in run(GpsFault::Dropout { onset_s: 5.0 }) {
        assert_eq!(s.is_some(), t < 5.0);
    }
    let on: Vec<bool> = run(GpsFault::Intermittent {
        onset_s: 0.0,
        off_s: 1.0,
        on_s: 1.0,
    })
    .iter()
    .map(|(_, s)| s.is_some())
    .collect();
    assert!(!on[0] && !on[9] && on[10] && on[19] && !on[20]);
}

#[test]
fn drift_toward_pulls_away_from_target_and_stops_at_the_distance() {
    let f = GpsFault::DriftToward {
        onset_s: 0.0,
        target_north_m: 0.0,
        target_east_m: 100.0,
        speed_m_s: 2.0,
    };
    let mut inj = GpsFaultInjector::new(vec![f], stream_rng(1, 7));
    let start = Vector3::new(0.0, 0.0, -50.0);
    let mut s = nominal(0.0);
    s.pos_ned_m = start;
    let out = inj
        .apply(Some(s), SimTime::from_secs_f64(10.0), &start)
        .unwrap();
    assert!((out.pos_ned_m - Vector3::new(0.0, -20.0, -50.0)).norm() < 1e-9);
    let out = inj
        .apply(Some(s), SimTime::from_secs_f64(100.0), &start)
        .unwrap();
    assert!((out.pos_ned_m - Vector3::new(0.0, -100.0, -50.0)).norm() < 1e-9);
}

#[test]
fn cli_form_parses_and_rejects() {
    assert_eq!(
        GpsFault::parse_cli("offset:20,0@60").unwrap(),
        GpsFault::Offset {
            onset_s: 60.0,
            north_m: 20.0,
            east_m: 0.0,
            down_m: 0.0
        }
    );
    assert_eq!(
        GpsFault::parse_cli("delay:5@30").unwrap(),
        GpsFault::Delay {
            onset_s: 30.0,
            delay_s: 5.0
        }
    );
    assert_eq!(
        GpsFault::parse_cli("freeze@12.5").unwrap(),
        GpsFault::Freeze { onset_s: 12.5 }
    );
    assert!(matches!(
        GpsFault::parse_cli("offset:20@60"),
        Err(FaultParseError::Arity { .. })
    ));
    assert!(matches!(
        GpsFault::parse_cli("jam@60"),
        Err(FaultParseError::UnknownKind { .. })
    ));
    assert!(matches!(
        GpsFault::parse_cli("offset:20,0"),
        Err(FaultParseError::Syntax(_))
    ));
    assert!(matches!(
        GpsFault::parse_cli("delay:-1@3"),
        Err(FaultParseError::Invalid { .. })
    ));
    assert!(matches!(
        GpsFault::parse_cli("noise:x@3"),
        Err(FaultParseError::Syntax(_))
    ));
}
