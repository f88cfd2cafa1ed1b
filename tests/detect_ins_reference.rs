//! The velocity-step test on the companion's strapdown INS: a slow consistent drag that the
//! test on the autopilot's attitude cannot tell from that attitude's own error.

mod common;

use rcaapf::companion::CompanionConfig;
use rcaapf::detect::AlarmKind;
use rcaapf::fly::{fly, FlyReport};
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

/// `sim` on simulation seed `seed` with the one GPS fault `fault` (`--fault` syntax), flown with
/// the companion `comp`.
fn fly_fault(mut sim: SimConfig, seed: u64, fault: &str, comp: CompanionConfig) -> FlyReport {
    sim.seed = seed;
    sim.faults = vec![GpsFault::parse_cli(fault).expect("fault")];
    fly(sim, comp, 10.0, 0.0, false).expect("flight").0
}

/// `r` was caught by `kind` within `max_delay_s` of the onset and landed at the goal.
fn assert_caught_and_home(r: &FlyReport, kind: AlarmKind, max_delay_s: f64) {
    assert_eq!(r.detected_kind, Some(kind), "{r:?}");
    let delay = r.detection_delay_s.expect("a delay");
    assert!(
        (0.0..max_delay_s).contains(&delay),
        "detected {delay} s after the onset"
    );
    assert!(
        r.reached_goal,
        "{} m from the goal",
        r.final_distance_to_goal_m
    );
}

/// A 0.25 m/s drag from 96.94 s in the default mission (draw 30 of the drift kind in
/// `rcaapf campaign faults`, seed 1): caught by the INS test about 10 s in, and the vehicle lands
/// at the goal; with that test off nothing catches it and the vehicle lands 22 m off.
#[test]
fn a_quarter_metre_per_second_drag_is_caught_only_on_the_ins_reference() {
    let run = |ins_test: bool| {
        let mut comp = CompanionConfig::default();
        comp.monitor.enabled.velocity_step_ins = ins_test;
        fly_fault(
            common::scenario("no_fault"),
            8_918_480_499_072_747_911,
            "drift:-0.09,0.23,0@96.94",
            comp,
        )
    };
    assert_caught_and_home(&run(true), AlarmKind::VelocityStep, 15.0);
    let without = run(false);
    assert_eq!(without.detected_kind, None, "{without:?}");
    assert!(
        !without.reached_goal,
        "{} m",
        without.final_distance_to_goal_m
    );
}

/// A 0.2 m/s drag from 53.72 s, on the first leg (draw 5 of `rcaapf campaign detection`, seed
/// 1): the air-data test has not yet measured the gusts (it needs 10 s of steady cruise), and
/// the INS counts as in calm air because its drag model has learnt none. Caught about 9 s in
/// and home; waiting for the measure instead, the test's window opens after the onset, the
/// drag is never seen and the vehicle lands about 25 m from the goal.
#[test]
fn a_drag_on_the_first_leg_is_caught_before_the_gusts_are_measured() {
    let r = fly_fault(
        common::default_scenario(),
        101_478_862_953_102_148,
        "drift:0.0484,-0.1941,0@53.72",
        CompanionConfig::default(),
    );
    assert_caught_and_home(&r, AlarmKind::VelocityStep, 15.0);
}

/// A velocity ramp of 0.1 m/s^2 from 51.11 s, up to 1.03 m/s (draw 0 of the ramp kind in
/// `rcaapf campaign faults`, seed 1): the velocity-step tests remove a change of slope with
/// their trend, and the INS, GPS-aided, takes the acceleration for a tilt error. A fork of the
/// INS that stopped taking GPS before the onset sees the fix leave it: caught about 8 s in and
/// home. With that test off nothing catches the ramp in time and the vehicle, led off its
/// course, does not come home.
#[test]
fn a_velocity_ramp_is_caught_by_a_gps_free_fork_of_the_ins() {
    let run = |forks: bool| {
        let mut comp = CompanionConfig::default();
        comp.monitor.enabled.gps_free_fork = forks;
        fly_fault(
            common::default_scenario(),
            6_581_224_978_391_876_863,
            "ramp:-0.0246,-0.099,0,1.03@51.11",
            comp,
        )
    };
    assert_caught_and_home(&run(true), AlarmKind::GpsFreeFork, 12.0);
    let without = run(false);
    assert!(!without.reached_goal, "{without:?}");
}
