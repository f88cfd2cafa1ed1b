//! The GPS monitor on the SITL's sensor streams (IMU, baro, GPS, RSS, and the autopilot's attitude
//! estimate): silent on fault-free flights of every shipped scenario, and firing on the shipped
//! fault scenarios within their detection-delay targets.

mod common;

use common::plans_dir;
use rcaapf::detect::flight::{load_scenario, monitor_flight};
use rcaapf::detect::monitor::MonitorParams;
use rcaapf::detect::AlarmKind;

fn scenario(name: &str) -> rcaapf_sim::runner::SimConfig {
    load_scenario(&plans_dir().join(name)).expect("shipped scenario loads")
}

#[test]
fn silent_on_fault_free_flights_of_every_shipped_scenario() {
    // Given each shipped scenario with its faults removed (seed 2, not the scenarios' own),
    // when the monitor runs over the whole flight, then no test fires.
    let mut names: Vec<String> = std::fs::read_dir(plans_dir())
        .expect("mission_plans")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 2, "shipped scenarios: {names:?}");
    let mut flown_s = 0.0;
    for name in &names {
        {
            let seed = 2;
            let mut c = scenario(name);
            c.faults.clear();
            c.seed = seed;
            let r = monitor_flight(c, MonitorParams::default(), false, 600.0).expect("flies");
            assert!(
                r.alarms.is_empty(),
                "{name} seed {seed}: false alarms {:?}",
                r.alarms
            );
            assert!(
                r.monitored_s > 30.0,
                "{name}: only {} s monitored",
                r.monitored_s
            );
            flown_s += r.monitored_s;
        }
    }
    assert!(flown_s > 300.0);
}

fn first_alarm(name: &str) -> (f64, rcaapf::detect::Alarm) {
    let c = scenario(name);
    let onset = c
        .faults
        .first()
        .map(|f| f.onset_s())
        .expect("a fault scenario");
    let r = monitor_flight(c, MonitorParams::default(), true, onset + 120.0).expect("flies");
    let a = *r
        .alarms
        .first()
        .unwrap_or_else(|| panic!("{name}: no alarm"));
    assert!(
        a.t_detect_s >= onset,
        "{name}: alarm before the onset {a:?}"
    );
    (onset, a)
}

#[test]
fn offset_is_caught_by_the_gate_at_once() {
    // default.toml: a 25 m offset east at 60 s; target median 0.5 s for 20 m.
    let (onset, a) = first_alarm("default.toml");
    assert_eq!(a.kind, AlarmKind::Gate);
    assert!(a.t_detect_s - onset <= 0.5, "{a:?}");
    assert!((a.t_onset_est_s - onset).abs() <= 0.2, "{a:?}");
}

#[test]
fn freeze_and_dropout_are_caught_within_a_second() {
    for (name, kind) in [
        ("fault_freeze.toml", AlarmKind::Freeze),
        ("fault_dropout.toml", AlarmKind::Dropout),
    ] {
        let (onset, a) = first_alarm(name);
        assert_eq!(a.kind, kind, "{name}: {a:?}");
        assert!(a.t_detect_s - onset <= 1.0, "{name}: {a:?}");
        assert!((a.t_onset_est_s - onset).abs() <= 0.3, "{name}: {a:?}");
    }
}

#[test]
fn noise_delay_and_intermittent_faults_are_caught() {
    for name in [
        "fault_noise.toml",
        "fault_delay.toml",
        "fault_intermittent.toml",
        "fault_offset.toml",
    ] {
        let (onset, a) = first_alarm(name);
        assert!(a.t_detect_s - onset <= 5.0, "{name}: {a:?}");
    }
}
