//! A touchdown is not a GPS fault: the ground stops the vehicle within a physics step, and the
//! fixes that arrive next were measured a latency earlier, in the descent.

mod common;

use rcaapf::companion::CompanionConfig;
use rcaapf::detect::AlarmKind;
use rcaapf::fly::fly;

/// `windy_no_fault` on the simulation seed of draw 1 of seed 2's fault-free flights in
/// `rcaapf campaign detection`: the vehicle touches down at about 188.9 s; with the fix tests
/// running to the ground the gate fires on the 189.0 s fix (NIS 51).
#[test]
fn the_touchdown_of_a_fault_free_landing_raises_no_alarm() {
    let run = |quiet_m: f64| {
        let mut sim = common::scenario("windy_no_fault");
        sim.seed = 6_834_557_900_787_689_463;
        let mut comp = CompanionConfig::default();
        comp.monitor.landing_quiet_height_m = quiet_m;
        fly(sim, comp, 10.0, 0.0, false).expect("flight").0
    };
    let quiet = run(1.0);
    assert_eq!(quiet.detection_time_s, None, "{quiet:?}");
    assert!(quiet.reached_goal, "{} m", quiet.final_distance_to_goal_m);
    let loud = run(0.0);
    assert_eq!(loud.detected_kind, Some(AlarmKind::Gate), "{loud:?}");
    let t = loud.detection_time_s.expect("a time");
    assert!(t > 185.0, "the alarm at touchdown, not at {t} s");
}
