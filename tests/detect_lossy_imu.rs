//! The velocity-step test on the companion's INS over a link that loses a fifth of its
//! datagrams: IMU intervals bridged over lost samples carry the error of their guess into the
//! INS's covariance and into the test's reference, so a turn flown through lost samples is
//! not a fault, and a slow drag still is.

mod common;

use rcaapf::companion::CompanionConfig;
use rcaapf::detect::AlarmKind;
use rcaapf::fly::{fly_with_link, FlyReport, LinkImpairment};
use rcaapf_sim::faults::GpsFault;

fn lossy(seed: u64, fault: Option<&str>, comp: CompanionConfig) -> FlyReport {
    let mut sim = common::scenario("no_fault");
    sim.seed = seed;
    sim.faults = fault
        .map(|f| vec![GpsFault::parse_cli(f).expect("fault")])
        .unwrap_or_default();
    let link = LinkImpairment {
        loss: 0.2,
        ..LinkImpairment::default()
    };
    fly_with_link(sim, comp, 10.0, 0.0, false, &link)
        .expect("flight")
        .0
}

/// Fault-free, 20 % loss (draw 25 of `rcaapf campaign detection`, seed 1): the turn at 75 s
/// loses a few IMU samples; taken as exact, their bridge leaves the INS 0.6 deg off in pitch
/// against a claimed 0.13 deg and the INS test fires at 87.7 s.
#[test]
fn a_turn_flown_through_lost_imu_samples_raises_no_alarm() {
    let seed = 4_695_691_143_475_415_472;
    let with = lossy(seed, None, CompanionConfig::default());
    assert_eq!(with.detection_time_s, None, "{with:?}");
    assert!(with.reached_goal, "{} m", with.final_distance_to_goal_m);
    let exact = CompanionConfig {
        imu_bridge_error_per_change: 0.0,
        ..CompanionConfig::default()
    };
    let without = lossy(seed, None, exact);
    assert_eq!(
        without.detected_kind,
        Some(AlarmKind::VelocityStep),
        "{without:?}"
    );
}

/// A 0.23 m/s drag from 98.53 s at 20 % loss (draw 29 of the drift kind in
/// `rcaapf campaign faults --link-loss 0.2`): caught on the INS reference and the vehicle lands
/// at the goal; with every bridged interval weighed at 0.3 m/s^2 it goes undetected and the
/// vehicle lands 21 m off.
#[test]
fn a_slow_drag_over_a_lossy_link_is_caught() {
    let (seed, fault) = (5_295_771_976_517_746_011, "drift:-0.15,-0.17,0@98.53");
    let with = lossy(seed, Some(fault), CompanionConfig::default());
    assert_eq!(
        with.detected_kind,
        Some(AlarmKind::VelocityStep),
        "{with:?}"
    );
    let delay = with.detection_delay_s.expect("a delay");
    assert!((0.0..10.0).contains(&delay), "detected {delay} s in");
    assert!(with.reached_goal, "{} m", with.final_distance_to_goal_m);
    let mut heavy = CompanionConfig::default();
    heavy.monitor.velocity_step_ins.bridged_sample_sigma_m_s2 = 0.3;
    let without = lossy(seed, Some(fault), heavy);
    assert_eq!(without.detected_kind, None, "{without:?}");
    assert!(
        !without.reached_goal,
        "{} m",
        without.final_distance_to_goal_m
    );
}
