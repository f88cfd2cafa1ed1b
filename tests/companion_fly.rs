//! The companion in-process (`rcaapf::fly::fly`: SITL + MAVLink vehicle + companion + scripted
//! ground station, lockstep): determinism, and the protocol of detection and recovery on the
//! default scenario (a 25 m GPS offset east at 60 s). The vehicle's side is read from the
//! flight's .tlog (every frame in and out of the vehicle), not from the companion's word.
//!
//! These tests assert what the companion does and says, not that the vehicle reaches the goal
//! after the fault (the recovery's navigation is still being improved).

mod common;

use common::{default_scenario, scenario};
use mavlink::dialects::common::MavMessage as M;
use rcaapf::companion::{CompanionConfig, Event, TimedEvent};
use rcaapf::fly::{fly, FlyLogs, FlyReport};
use rcaapf_mav::codec::{self, AnyMessage, Frame};

fn run(recovery: bool, tlog: bool) -> (FlyReport, FlyLogs) {
    let companion = CompanionConfig {
        recovery,
        ..CompanionConfig::default()
    };
    fly(default_scenario(), companion, 10.0, 0.0, tlog).expect("flies")
}

/// Frames of a .tlog (8-byte big-endian µs timestamp, then one MAVLink frame), with their time.
fn tlog_frames(tlog: &[u8]) -> Vec<(u64, Frame)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 < tlog.len() {
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&tlog[i..i + 8]);
        let t_us = u64::from_be_bytes(ts);
        let b = &tlog[i + 8..];
        let total = match b[0] {
            0xFD if b.len() >= 10 => 10 + b[1] as usize + 2 + if b[2] & 1 != 0 { 13 } else { 0 },
            0xFE if b.len() >= 6 => 6 + b[1] as usize + 2,
            other => panic!("tlog: no frame at byte {} (0x{other:02x})", i + 8),
        };
        assert!(b.len() >= total, "tlog: truncated frame at byte {}", i + 8);
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&b[..total], &mut frames, &mut errors);
        out.extend(frames.into_iter().map(|f| (t_us, f)));
        i += 8 + total;
    }
    out
}

/// The vehicle's answers about `EKF2_GPS_CTRL` (PARAM_VALUE from 1/1), in order: (t_us, value).
fn gps_ctrl_values(frames: &[(u64, Frame)]) -> Vec<(u64, i32)> {
    frames
        .iter()
        .filter(|(_, f)| (f.header.system_id, f.header.component_id) == (1, 1))
        .filter_map(|(t, f)| match &f.message {
            Ok(AnyMessage::Common(M::PARAM_VALUE(v))) => {
                let name = String::from_utf8_lossy(v.param_id.as_ref())
                    .trim_end_matches('\0')
                    .to_string();
                // INT32 travels bytewise in the float field.
                (name == "EKF2_GPS_CTRL").then(|| (*t, v.param_value.to_bits() as i32))
            }
            _ => None,
        })
        .collect()
}

fn position(events: &[TimedEvent], name: &str) -> Option<usize> {
    events.iter().position(|e| e.event.name() == name)
}

fn names(events: &[TimedEvent]) -> Vec<&str> {
    events.iter().map(|e| e.event.name()).collect()
}

/// Events without the wall-clock field (the planner's compute time).
fn events_json(events: &[TimedEvent]) -> Vec<serde_json::Value> {
    events
        .iter()
        .map(|e| {
            let mut v = serde_json::to_value(e).expect("serialises");
            if let Some(o) = v.as_object_mut() {
                o.remove("compute_ms");
            }
            v
        })
        .collect()
}

#[test]
fn same_seed_same_report_and_events() {
    let (a, la) = run(true, false);
    let (b, lb) = run(true, false);
    let (ja, jb) = (
        serde_json::to_string(&a).expect("serialises"),
        serde_json::to_string(&b).expect("serialises"),
    );
    assert_eq!(ja, jb, "same seed, different reports");
    assert_eq!(events_json(&la.events), events_json(&lb.events));
    // And the seed matters.
    let mut cfg = default_scenario();
    cfg.seed = 2;
    let (c, _) = fly(cfg, CompanionConfig::default(), 10.0, 0.0, false).expect("flies");
    assert_ne!(serde_json::to_string(&c).expect("serialises"), ja);
}

#[test]
fn offset_25_m_is_detected_and_the_companion_takes_over() {
    let (r, logs) = run(true, true);
    let ev = &logs.events;
    assert_eq!(r.fault_onset_s, Some(60.0));
    let delay = r.detection_delay_s.expect("detected");
    assert!(
        (0.0..=0.5).contains(&delay),
        "detection delay {delay} s (events {:?})",
        names(ev)
    );
    let i_fault = position(ev, "fault_detected").expect("fault_detected event");
    assert!(
        (ev[i_fault].t_s - 60.0).abs() <= 0.5 + 0.01,
        "fault_detected at {} s",
        ev[i_fault].t_s
    );
    // The recovery sequence, in order, after the detection.
    let mut last = i_fault;
    for name in [
        "source_switched",
        "replan",
        "upload_done",
        "mission_resumed",
    ] {
        let k = ev[last..]
            .iter()
            .position(|e| e.event.name() == name)
            .map(|k| k + last)
            .unwrap_or_else(|| panic!("no {name} after index {last}: {:?}", names(ev)));
        last = k;
    }
    assert!(r.replans >= 1);
    // The replan carries its waypoints.
    let i_replan = position(ev, "replan").expect("replan");
    let Event::Replan { waypoints: wps, .. } = &ev[i_replan].event else {
        panic!("not a replan: {:?}", ev[i_replan]);
    };
    assert!(wps.len() >= 2, "{wps:?}");
    // The vehicle's side: EKF2_GPS_CTRL answered 0 after the onset and stayed 0 to the end.
    // (tlog timestamps are wall-style µs since the epoch: sim time is relative to the first.)
    let frames = tlog_frames(&logs.tlog);
    let t0_us = frames.first().map(|(t, _)| *t).expect("a tlog");
    let vals = gps_ctrl_values(&frames);
    let first_zero = vals
        .iter()
        .position(|(_, v)| *v == 0)
        .unwrap_or_else(|| panic!("EKF2_GPS_CTRL never answered 0: {vals:?}"));
    let t_zero_s = (vals[first_zero].0 - t0_us) as f64 * 1e-6;
    assert!(
        t_zero_s >= 59.9,
        "switched off GPS at {t_zero_s} s, before the onset"
    );
    assert!(vals[first_zero..].iter().all(|(_, v)| *v == 0), "{vals:?}");
    // ... and the companion streams its estimate as ODOMETRY to the vehicle.
    let odometry = frames
        .iter()
        .filter(|(_, f)| f.header.component_id == rcaapf::companion::COMPONENT_ID)
        .filter(|(_, f)| matches!(f.message, Ok(AnyMessage::Common(M::ODOMETRY(_)))))
        .count();
    assert!(odometry > 30, "{odometry} ODOMETRY frames");
}

#[test]
fn without_recovery_it_detects_but_does_not_act() {
    let (r, logs) = run(false, true);
    let ev = &logs.events;
    assert!(!r.recovery);
    assert!(position(ev, "fault_detected").is_some(), "{:?}", names(ev));
    for name in [
        "source_switched",
        "replan",
        "upload_done",
        "mission_resumed",
    ] {
        assert!(
            position(ev, name).is_none(),
            "{name} without recovery: {:?}",
            names(ev)
        );
    }
    assert_eq!(r.replans, 0);
    let frames = tlog_frames(&logs.tlog);
    assert!(
        gps_ctrl_values(&frames).iter().all(|(_, v)| *v != 0),
        "the vehicle was switched off GPS"
    );
    assert!(!frames
        .iter()
        .any(|(_, f)| matches!(f.message, Ok(AnyMessage::Common(M::ODOMETRY(_))))));
}

/// A shipped scenario flown in-process with `companion` (no truth log, no tlog).
fn fly_scenario(name: &str, companion: CompanionConfig) -> (FlyReport, FlyLogs) {
    fly(scenario(name), companion, 10.0, 0.0, false).expect("flies")
}

/// The time of the first event `name`, s.
fn first_event_s(logs: &FlyLogs, name: &str) -> Option<f64> {
    logs.events
        .iter()
        .find(|e| e.event.name() == name)
        .map(|e| e.t_s)
}

#[test]
fn a_lost_fix_gets_its_grace_and_a_returning_one_restarts_the_monitor() {
    let grace = CompanionConfig::default().dropout_grace_s;
    assert!(grace > 0.0);
    // Permanent dropout at 60 s: `gps_gap` at the alarm, the take-over `grace` later.
    let (_, logs) = fly_scenario("fault_dropout", CompanionConfig::default());
    let t = |name: &str| first_event_s(&logs, name);
    let gap = t("gps_gap").expect("gps_gap");
    let det = t("fault_detected").expect("fault_detected");
    assert!((60.0..61.0).contains(&gap), "gap at {gap}");
    assert!(
        (det - gap - grace).abs() < 0.05,
        "taken over at {det}, gap at {gap}"
    );
    assert!(t("source_switched").is_some_and(|s| s >= det));
    // Intermittent (3 s off, 2 s on from 60 s): every gap shorter than the grace. With
    // `intermittent_window_s` 0 the fix comes back each time and the companion never takes
    // over.
    let patient = CompanionConfig {
        intermittent_window_s: 0.0,
        ..CompanionConfig::default()
    };
    let (_, logs) = fly_scenario("fault_intermittent", patient);
    let names: Vec<&str> = logs.events.iter().map(|e| e.event.name()).collect();
    assert!(
        names.contains(&"gps_gap") && names.contains(&"gps_back"),
        "{names:?}"
    );
    assert!(!names.contains(&"fault_detected"), "{names:?}");
    assert!(!names.contains(&"source_switched"), "{names:?}");
    // By default the first gap gets the grace and the second, within the window, is taken as
    // an intermittent receiver at once; the fixes that come back and agree are fused again.
    let (report, logs) = fly_scenario("fault_intermittent", CompanionConfig::default());
    let t = |name: &str| first_event_s(&logs, name);
    let back = t("gps_back").expect("gps_back");
    let det = t("fault_detected").expect("fault_detected");
    assert!(back < det, "back at {back}, taken over at {det}");
    assert!(
        (65.0..66.0).contains(&det),
        "taken over at {det}: the second gap starts at 65 s"
    );
    let readmit = t("gps_readmitted").expect("gps_readmitted");
    assert!(readmit > det && t("source_switched").is_some_and(|s| s >= det));
    assert!(report.reached_goal, "{report:?}");
}

#[test]
fn the_monitor_table_of_the_settings_file_reaches_the_live_monitor() {
    // Every test off: the 25 m offset of the default scenario goes unreported.
    let off = rcaapf::companion::config::parse(
        "[monitor.tests]\ngate = false\ncusum = false\nfreeze = false\nrss = false\n\
         dropout = false\nvelocity_step = false\nvelocity_step_ins = false\n\
         gps_free_fork = false\n",
    )
    .expect("valid settings");
    let (report, logs) = fly(default_scenario(), off, 10.0, 0.0, false).expect("flies");
    assert!(
        report.detection_delay_s.is_none(),
        "{:?}",
        names(&logs.events)
    );
    assert!(first_event_s(&logs, "fault_detected").is_none());
    // The gate alone still catches it on the first faulty fix.
    let gate_only = rcaapf::companion::config::parse(
        "[monitor.tests]\ncusum = false\nfreeze = false\nrss = false\ndropout = false\n\
         velocity_step = false\nvelocity_step_ins = false\ngps_free_fork = false\n",
    )
    .expect("valid settings");
    let (report, _) = fly(default_scenario(), gate_only, 10.0, 0.0, false).expect("flies");
    let delay = report.detection_delay_s.expect("detected by the gate");
    assert!(delay < 0.5, "gate alone: {delay} s");
}
