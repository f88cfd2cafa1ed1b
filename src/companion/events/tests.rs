use super::*;

fn alarm() -> AlarmFields {
    AlarmFields {
        detect_s: 31.25,
        kind: "gate".to_string(),
        onset_s: 30.5,
        statistic: 42.75,
    }
}

/// One event of every kind.
fn samples() -> Vec<Event> {
    let p = Phase::Recovering;
    vec![
        Event::Connected {
            phase: Phase::Syncing,
        },
        Event::MissionDownloaded {
            phase: Phase::Syncing,
            items: 7,
        },
        Event::FenceDownloaded {
            phase: Phase::Syncing,
            items: 12,
        },
        Event::Monitoring {
            phase: Phase::Nominal,
            gbs: 4,
        },
        Event::Suspect {
            phase: Phase::Suspect,
            reason: "autopilot reports GPS unhealthy".to_string(),
        },
        Event::GpsGap {
            phase: Phase::Nominal,
            detect_s: 20.5,
        },
        Event::GpsBack {
            phase: Phase::Nominal,
        },
        Event::FaultDetected {
            phase: Phase::FaultConfirmed,
            alarm: alarm(),
        },
        Event::Alarm {
            phase: p,
            alarm: alarm(),
        },
        Event::Gusts {
            phase: Phase::FaultConfirmed,
            applied_sigma_m_s: 3.0,
            sigma_m_s: 3.5,
        },
        Event::SourceSwitched {
            phase: p,
            source: NavSource::RssImu,
        },
        Event::Holding { phase: p },
        Event::Replan {
            phase: p,
            compute_ms: 1.25,
            inflation_m: 4.5,
            sigma_m: 1.0,
            waypoints: vec![[0.0, 0.0], [10.5, -3.25]],
        },
        Event::PlanKept {
            phase: Phase::Resumed,
            clearance_m: 6.5,
            sigma_m: 2.25,
        },
        Event::NoPath { phase: p },
        Event::UploadDone {
            phase: p,
            waypoints: 3,
        },
        Event::UploadFailed {
            phase: p,
            reason: "no answer".to_string(),
        },
        Event::MissionResumed {
            phase: Phase::Resumed,
        },
        Event::ItemReached {
            phase: Phase::Resumed,
            seq: 2,
        },
        Event::GpsReadmitted {
            phase: Phase::Resumed,
            nis: 0.75,
        },
        Event::GpsReset {
            phase: Phase::Resumed,
            jump_m: 8.5,
        },
        Event::Rejoined {
            phase: Phase::Recovering,
            after_s: 0.4,
            position: "rss".to_string(),
            sigma_m: 6.5,
            source: NavSource::RssImu,
        },
        Event::Landed {
            phase: Phase::Landed,
        },
        Event::CommandFailed {
            phase: p,
            reason: "denied".to_string(),
        },
        Event::DownloadFailed {
            phase: Phase::Syncing,
            reason: "timeout".to_string(),
        },
        Event::Failed {
            phase: Phase::Failed,
            reason: "EKF2_GPS_CTRL not confirmed".to_string(),
        },
        Event::ClockJump {
            phase: Phase::Nominal,
            adopted: false,
            from_s: 12.5,
            to_s: 4_000_000.0,
        },
        Event::VehicleRebooted {
            phase: Phase::Syncing,
            from_s: 60.0,
            to_s: 1.5,
        },
        Event::FenceTooLarge {
            phase: Phase::Syncing,
            limit: 1_000,
            points: 1_001,
        },
        Event::CheckpointRefused {
            phase: Phase::Syncing,
            reason: "62.0 s old (at most 60 s)".to_string(),
        },
        Event::BadClock {
            phase: Phase::Connecting,
            stamp_s: 1.8e13,
        },
        Event::PeerChanged {
            phase: Phase::Connecting,
        },
    ]
}

/// A distinct number per kind: a kind added to [`Event`] fails to compile here until it has a
/// sample.
fn kind_index(e: &Event) -> usize {
    match e {
        Event::Connected { .. } => 0,
        Event::MissionDownloaded { .. } => 1,
        Event::FenceDownloaded { .. } => 2,
        Event::Monitoring { .. } => 3,
        Event::Suspect { .. } => 4,
        Event::GpsGap { .. } => 5,
        Event::GpsBack { .. } => 6,
        Event::FaultDetected { .. } => 7,
        Event::Alarm { .. } => 8,
        Event::Gusts { .. } => 9,
        Event::SourceSwitched { .. } => 10,
        Event::Holding { .. } => 11,
        Event::Replan { .. } => 12,
        Event::PlanKept { .. } => 13,
        Event::NoPath { .. } => 14,
        Event::UploadDone { .. } => 15,
        Event::UploadFailed { .. } => 16,
        Event::MissionResumed { .. } => 17,
        Event::ItemReached { .. } => 18,
        Event::GpsReadmitted { .. } => 19,
        Event::GpsReset { .. } => 20,
        Event::Rejoined { .. } => 21,
        Event::Landed { .. } => 22,
        Event::CommandFailed { .. } => 23,
        Event::DownloadFailed { .. } => 24,
        Event::Failed { .. } => 25,
        Event::ClockJump { .. } => 26,
        Event::VehicleRebooted { .. } => 27,
        Event::CheckpointRefused { .. } => 28,
        Event::BadClock { .. } => 29,
        Event::PeerChanged { .. } => 30,
        Event::FenceTooLarge { .. } => 31,
    }
}

#[test]
fn every_event_round_trips_through_json() {
    let mut seen = [false; 32];
    for (i, event) in samples().into_iter().enumerate() {
        seen[kind_index(&event)] = true;
        let line = TimedEvent {
            t_s: 12.5 + i as f64,
            event,
        };
        let json = serde_json::to_string(&line).expect("serialises");
        let back: TimedEvent = serde_json::from_str(&json).expect("deserialises");
        assert_eq!(back, line, "{json}");
        assert_eq!(serde_json::to_string(&back).expect("serialises"), json);
        let v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
        assert_eq!(v["event"], line.event.name(), "{json}");
        assert_eq!(
            v["phase"],
            serde_json::to_value(line.event.phase()).expect("phase")
        );
    }
    assert!(seen.iter().all(|s| *s), "a kind without a sample: {seen:?}");
}

#[test]
fn a_line_is_the_time_the_name_the_phase_then_the_fields() {
    let replan = TimedEvent {
        t_s: 12.5,
        event: samples().swap_remove(12),
    };
    assert_eq!(
        serde_json::to_string(&replan).expect("serialises"),
        r#"{"t_s":12.5,"event":"replan","phase":"recovering","compute_ms":1.25,"inflation_m":4.5,"sigma_m":1.0,"waypoints":[[0.0,0.0],[10.5,-3.25]]}"#
    );
    let fault = TimedEvent {
        t_s: 31.25,
        event: samples().swap_remove(7),
    };
    assert_eq!(
        serde_json::to_string(&fault).expect("serialises"),
        r#"{"t_s":31.25,"event":"fault_detected","phase":"fault_confirmed","detect_s":31.25,"kind":"gate","onset_s":30.5,"statistic":42.75}"#
    );
    let connected = TimedEvent {
        t_s: 0.004,
        event: samples().swap_remove(0),
    };
    assert_eq!(
        serde_json::to_string(&connected).expect("serialises"),
        r#"{"t_s":0.004,"event":"connected","phase":"syncing"}"#
    );
}

#[test]
fn a_non_finite_number_is_written_as_null() {
    let e = TimedEvent {
        t_s: 1.0,
        event: Event::GpsReadmitted {
            phase: Phase::Resumed,
            nis: f64::NAN,
        },
    };
    assert_eq!(
        serde_json::to_string(&e).expect("serialises"),
        r#"{"t_s":1.0,"event":"gps_readmitted","phase":"resumed","nis":null}"#
    );
    assert_eq!(e.event.status_text(), "RCAAPF: gps_readmitted nis=null");
}

#[test]
fn the_status_text_has_the_fields_numbers_to_two_decimals() {
    let s = samples();
    assert_eq!(
        s[12].status_text(),
        "RCAAPF: replan compute_ms=1.25 inflation_m=4.50 sigma_m=1.00 \
         waypoints=[[0.0,0.0],[10.5,-3.25]]"
    );
    assert_eq!(
        s[7].status_text(),
        "RCAAPF: fault_detected detect_s=31.25 kind=gate onset_s=30.50 statistic=42.75"
    );
    assert_eq!(s[18].status_text(), "RCAAPF: item_reached seq=2.00");
    assert_eq!(
        s[10].status_text(),
        "RCAAPF: source_switched source=rss_imu"
    );
    assert_eq!(s[11].status_text(), "RCAAPF: holding");
}
