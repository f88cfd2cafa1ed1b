//! Closed-loop flight tests of the cascade controller on the rigid body: physical assertions.
mod common;

use common::*;
use nalgebra::Vector3;
use rcaapf_sim::autopilot::FlightMode;
use rcaapf_sim::control::PositionSetpoint;

#[test]
fn hover_holds_position_within_20_cm_with_noise_off() {
    // Given an ideal-sensor vehicle that took off to 10 m
    let mut sim = rcaapf_sim::runner::Simulation::new(config(vec![]).without_noise()).unwrap();
    takeoff(&mut sim, 10.0, 5.0);
    assert_eq!(sim.autopilot().mode(), FlightMode::Loiter);
    let hold = sim.autopilot().position_setpoint().unwrap();
    let target = Vector3::new(
        hold.pos_ne_m.unwrap().x,
        hold.pos_ne_m.unwrap().y,
        hold.pos_d_m.unwrap(),
    );
    // When it hovers for 20 s, then the truth stays within 0.2 m of the hold point
    let t0 = sim.time().as_secs_f64();
    let mut worst: f64 = 0.0;
    let mut tilt_max: f64 = 0.0;
    run_until(&mut sim, t0 + 20.0, |s| {
        worst = worst.max((s.truth().pos_ned_m - target).norm());
        tilt_max = tilt_max.max(s.truth().tilt_rad());
        assert!((s.truth().q_nb.quaternion().norm() - 1.0).abs() < 1e-12);
    });
    eprintln!(
        "hover: worst error {worst:.4} m over 20 s, max tilt {:.3} deg",
        tilt_max.to_degrees()
    );
    assert!(worst < 0.2, "hover error {worst} m");
    assert!((target.z + 10.0).abs() < 0.9, "hold altitude {}", target.z);
    assert!(tilt_max.to_degrees() < 2.0);
}

#[test]
fn ten_metre_step_settles_without_more_than_10_percent_overshoot() {
    // Given an ideal-sensor vehicle hovering at 10 m
    let mut sim = rcaapf_sim::runner::Simulation::new(config(vec![]).without_noise()).unwrap();
    takeoff(&mut sim, 10.0, 5.0);
    let start = sim.truth().pos_ned_m;
    // When a raw 10 m position step north goes straight into the position controller
    // (an offboard setpoint, refreshed every tick as an offboard computer streams it)
    let target_ned = Vector3::new(start.x + 10.0, start.y, -10.0);
    let sp = PositionSetpoint::hold(target_ned, 0.0);
    sim.autopilot_mut().set_offboard_setpoint(sp);
    sim.autopilot_mut()
        .set_mode(FlightMode::Offboard)
        .expect("offboard accepted with a fresh setpoint");
    let t0 = sim.time().as_secs_f64();
    let (mut max_north, mut tilt_max): (f64, f64) = (f64::MIN, 0.0);
    let tilt_limit = sim.autopilot().params.pos.tiltmax_air_deg.to_radians();
    let mut settle_t = None;
    while sim.time().as_secs_f64() < t0 + 15.0 {
        assert!(sim.step().is_none());
        sim.autopilot_mut().set_offboard_setpoint(sp);
        let d = sim.truth().pos_ned_m.x - start.x;
        max_north = max_north.max(d);
        tilt_max = tilt_max.max(sim.truth().tilt_rad());
        if (d - 10.0).abs() > 0.5 {
            settle_t = None;
        } else if settle_t.is_none() {
            settle_t = Some(sim.time().as_secs_f64() - t0);
        }
    }
    // Then it overshoots by at most 10 %, settles (within 5 %) in a few seconds, and the tilt
    // stays under MPC_TILTMAX_AIR
    let err = (sim.truth().pos_ned_m - target_ned).norm();
    assert!(
        max_north <= 11.0,
        "overshoot {:.1}%",
        (max_north - 10.0) * 10.0
    );
    assert!(err < 0.1, "settled error {err}");
    let settle_t = settle_t.expect("settled");
    assert!(settle_t < 8.0, "settling time {settle_t} s");
    assert!(tilt_max <= tilt_limit, "tilt {} deg", tilt_max.to_degrees());
    eprintln!(
        "step: overshoot {:.2} m, settling {:.2} s, max tilt {:.1} deg",
        max_north - 10.0,
        settle_t,
        tilt_max.to_degrees()
    );
}

#[test]
fn land_after_gps_loss_descends_level_and_disarms() {
    // A LAND commanded after GPS loss must not hold a dead-reckoned position and fly off.
    let mut sim = rcaapf_sim::runner::Simulation::new(config(vec![])).unwrap();
    takeoff(&mut sim, 20.0, 3.0);
    let t = sim.time().as_secs_f64();
    sim.inject_fault(rcaapf_sim::faults::GpsFault::Dropout { onset_s: t });
    sim.autopilot_mut().land().expect("land accepted");
    let start = sim.truth().pos_ned_m;
    let mut max_speed: f64 = 0.0;
    while sim.autopilot().armed() && sim.time().as_secs_f64() < t + 120.0 {
        assert!(sim.step().is_none(), "{:?}", sim.outcome());
        max_speed = max_speed.max(sim.truth().vel_ned_m_s.xy().norm());
    }
    assert!(!sim.autopilot().armed(), "landed and disarmed");
    assert!(sim.truth().on_ground);
    let drift = (sim.truth().pos_ned_m - start).xy().norm();
    assert!(
        drift < 30.0 && max_speed < 5.0,
        "drift {drift:.1} m, max speed {max_speed:.1} m/s"
    );
}
