//! The accelerometer feels a touchdown whatever the physics rate: the ground's stop within an
//! IMU interval shows in that interval's sample.

use nalgebra::Vector3;
use rcaapf_sim::headless::run_headless;
use rcaapf_sim::runner::{SimConfig, Simulation};
use rcaapf_sim::scenario::Scenario;

fn no_fault_at(physics_hz: f64) -> SimConfig {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../mission_plans");
    let text = std::fs::read_to_string(dir.join("no_fault.toml")).expect("scenario file");
    let mut cfg = Scenario::parse(&text)
        .expect("parses")
        .to_config(|p| std::fs::read_to_string(dir.join(p)).map_err(|e| e.to_string()))
        .expect("builds")
        .without_noise();
    cfg.physics_hz = physics_hz;
    cfg
}

/// The vertical velocity change the IMU's samples integrate to over the touchdown (from 1 s
/// before it to 0.5 s after), and the truth's.
fn touchdown_dv(physics_hz: f64) -> (f64, f64) {
    let mut sim = Simulation::new(no_fault_at(physics_hz)).expect("sim");
    let g = Vector3::new(0.0, 0.0, rcaapf_sim::dynamics::GRAVITY_M_S2);
    // (time, IMU vertical acceleration * dt, truth vertical velocity) per IMU sample.
    let mut rows: Vec<(f64, f64, f64)> = Vec::new();
    let mut last_t = None;
    let mut was_flying = false;
    let mut touchdown_s = None;
    run_headless(&mut sim, |sim| {
        let Some(s) = sim.last_imu() else { return };
        if last_t != Some(s.time) {
            last_t = Some(s.time);
            let a = sim.truth().q_nb * s.accel_b_m_s2 + g;
            rows.push((
                s.time.0 as f64 * 1e-6,
                a.z * s.dt_s,
                sim.truth().vel_ned_m_s.z,
            ));
        }
        let t = sim.time().0 as f64 * 1e-6;
        was_flying |= -sim.truth().pos_ned_m.z > 5.0;
        if was_flying && touchdown_s.is_none() && sim.truth().on_ground {
            touchdown_s = Some(t);
        }
    });
    let td = touchdown_s.expect("a touchdown");
    let span: Vec<_> = rows
        .iter()
        .filter(|(t, _, _)| (td - 1.0..td + 0.5).contains(t))
        .collect();
    let felt: f64 = span.iter().skip(1).map(|r| r.1).sum();
    let truth = span.last().unwrap().2 - span.first().unwrap().2;
    (felt, truth)
}

#[test]
fn a_touchdown_shows_in_the_accelerometer_at_four_physics_steps_per_sample() {
    for physics_hz in [250.0, 1000.0] {
        let (felt, truth) = touchdown_dv(physics_hz);
        assert!(
            truth < -0.3,
            "{physics_hz} Hz: a descent stopped ({truth} m/s)"
        );
        assert!(
            (felt - truth).abs() < 0.05,
            "{physics_hz} Hz: the IMU integrates to {felt} m/s, the truth changed by {truth}"
        );
    }
}
