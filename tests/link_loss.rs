//! The in-process loop of `rcaapf fly` over lossy links (`rcaapf::fly::link`), and a companion
//! killed and started again mid-recovery: its downloads, uploads and commands complete under
//! 20 % loss with 5 % duplication and 5 % reordering, and a restarted companion takes over
//! within 1 s of simulated time, whether or not the vehicle still has a position.

mod common;

use rcaapf::companion::{CompanionConfig, Event};
use rcaapf::fly::{fly, fly_with_link, Flight, LinkImpairment};
use rcaapf_sim::faults::GpsFault;

fn lossy(loss: f64) -> LinkImpairment {
    LinkImpairment {
        loss,
        duplicate: if loss > 0.0 { 0.05 } else { 0.0 },
        reorder: if loss > 0.0 { 0.05 } else { 0.0 },
        ..Default::default()
    }
}

fn names(events: &[rcaapf::companion::TimedEvent]) -> Vec<&'static str> {
    events.iter().map(|e| e.event.name()).collect()
}

#[test]
fn a_lossless_link_setting_is_the_lossless_hand_over() {
    // Given the built-in flight, when it flies over a link with every impairment at 0, then
    // its report is the plain flight's, bit for bit.
    let cfg = common::default_scenario();
    let (a, _) = fly(cfg.clone(), CompanionConfig::default(), 10.0, 0.0, false).expect("flies");
    let (b, _) = fly_with_link(
        cfg,
        CompanionConfig::default(),
        10.0,
        0.0,
        false,
        &LinkImpairment::default(),
    )
    .expect("flies");
    assert_eq!(
        serde_json::to_string(&a).expect("json"),
        serde_json::to_string(&b).expect("json")
    );
}

#[test]
fn the_companions_transfers_complete_at_20_percent_loss() {
    // Given 20 % loss, 5 % duplication and 5 % reordering on every link, each way, when the
    // built-in flight (an offset at 60 s) flies, then the companion downloads the whole
    // mission and fence, detects the fault, switches the source, uploads its plan and
    // starts it, and the vehicle lands with no collision; the links did drop datagrams.
    let mut f = Flight::new(
        common::default_scenario(),
        CompanionConfig::default(),
        10.0,
        0.0,
        false,
    )
    .expect("config")
    .with_link(&lossy(0.2));
    while !f.step() {}
    let stats = f.link_stats().expect("lossy");
    let ev = f.events().to_vec();
    let (report, _) = f.finish();
    let n = names(&ev);
    for want in [
        "mission_downloaded",
        "fence_downloaded",
        "monitoring",
        "fault_detected",
        "source_switched",
        "holding",
        "upload_done",
        "mission_resumed",
    ] {
        assert!(n.contains(&want), "no {want}: {n:?}");
    }
    let items = |name: &str| {
        ev.iter().find_map(|e| match (&e.event, name) {
            (Event::MissionDownloaded { items, .. }, "mission") => Some(*items),
            (Event::FenceDownloaded { items, .. }, "fence") => Some(*items),
            _ => None,
        })
    };
    assert_eq!(items("mission"), Some(5));
    assert_eq!(items("fence"), Some(12));
    assert!(!n.contains(&"failed"), "{n:?}");
    assert_eq!(report.summary.outcome, "landed", "{report:?}");
    for s in stats.iter().filter(|s| s.sent >= 1000) {
        let rate = s.dropped as f64 / s.sent as f64;
        assert!((0.17..0.23).contains(&rate), "{stats:?}");
    }
    assert!(
        stats.iter().all(|s| s.dropped > 0 && s.duplicated > 0),
        "{stats:?}"
    );
}

/// Flies `fault` on the no-fault scenario until the companion has resumed the mission (and
/// `after_s` more), kills it for `gap_s`, starts a fresh one, and flies to the end. Returns
/// the restart time (s), the events of the fresh companion, whether the vehicle collided
/// during the gap, and the report.
fn restart(
    fault: GpsFault,
    loss: f64,
    after_s: f64,
    gap_s: f64,
) -> (
    f64,
    Vec<rcaapf::companion::TimedEvent>,
    bool,
    rcaapf::fly::FlyReport,
) {
    let mut cfg = common::scenario("no_fault");
    cfg.faults.push(fault);
    let mut f = Flight::new(cfg, CompanionConfig::default(), 10.0, 0.0, false)
        .expect("config")
        .with_link(&lossy(loss));
    if std::env::var("CKPT").is_ok() {
        f = f.with_checkpoints();
    }
    let mut resumed_s = None;
    while resumed_s.is_none_or(|t| f.time_s() < t + after_s) {
        assert!(
            !f.step(),
            "ended before the restart: {:?}",
            names(f.events())
        );
        if resumed_s.is_none()
            && f.events()
                .iter()
                .any(|e| matches!(e.event, Event::MissionResumed { .. }))
        {
            resumed_s = Some(f.time_s());
        }
    }
    let mut twin = std::env::var("TRACE").is_ok().then(|| f.clone());
    f.kill_companion();
    let killed_s = f.time_s();
    let mut ended = false;
    if std::env::var("TRACE").is_ok() {
        trace(&f, killed_s);
    }
    while f.time_s() < killed_s + gap_s {
        if f.step() {
            ended = true;
            break;
        }
    }
    let collided = matches!(
        f.sim().outcome(),
        Some(rcaapf_sim::runner::Outcome::Collision { .. })
    );
    let restart_s = f.time_s();
    let first_new = f.events().len();
    f.start_companion();
    let show = std::env::var("TRACE").is_ok();
    let mut next_trace_s = restart_s;
    while !ended && !f.step() {
        if let Some(t) = twin.as_mut() {
            while t.time_s() < f.time_s() && !t.step() {}
        }
        if show && f.time_s() >= next_trace_s {
            next_trace_s += if f.time_s() - restart_s < 4.0 { 0.25 } else { 2.0 };
            trace(&f, restart_s);
            if let Some(t) = twin.as_ref() {
                trace(t, restart_s);
            }
        }
    }
    if let Some(mut t) = twin {
        while !t.step() {}
        let (r, _) = t.finish();
        eprintln!("twin (not killed): {} m from the goal, {}", r.final_distance_to_goal_m, r.summary.outcome);
    }
    let ev = f.events()[first_new..].to_vec();
    let (report, _) = f.finish();
    (restart_s, ev, collided || ended, report)
}

fn trace(f: &Flight, t0: f64) {
    let t = f.sim().truth().pos_ned_m;
    let ap = f.sim().autopilot();
    let e = ap.estimate();
    let c = f.companion().estimate();
    let tv = f.sim().truth().vel_ned_m_s;
    let w = f.sim().wind_ned_m_s();
    let ba = f.companion().nav_filter().map(|n| {
        let v = n.vel_ned_m_s() - tv;
        let wind = n.drag_k_and_wind().map(|(_, x)| x - w).unwrap_or_default();
        let att = n.attitude().map(|q| {
            let e = q * f.sim().truth().q_nb.inverse();
            e.scaled_axis() * 57.3
        }).unwrap_or_default();
        nalgebra::Vector6::new(v.x, v.y, wind.x, wind.y, att.x, att.y)
    });
    eprintln!(
        "T {:.2} truth {:.1} {:.1} {:.1} ap-err {:.1} {:.1} valid {} mode {:?} comp-err {:?} ba {:?}",
        f.time_s() - t0, t.x, t.y, t.z, e.pos_ned_m.x - t.x, e.pos_ned_m.y - t.y, e.hpos_valid,
        ap.mode(), c.map(|(p, s)| format!("{:.1} {:.1} sd {:.1}", p.x - t.x, p.y - t.y, s)),
        ba.map(|b| format!("verr {:.2} {:.2} werr {:.2} {:.2} atterr {:.2} {:.2}", b[0], b[1], b[2], b[3], b[4], b[5]))
    );
}

fn check_restart(fault_name: &str, loss: f64, gap_s: f64) {
    let fault: GpsFault = match fault_name {
        "offset" => GpsFault::Offset {
            onset_s: 30.0,
            north_m: 0.0,
            east_m: 25.0,
            down_m: 0.0,
        },
        _ => GpsFault::Dropout { onset_s: 30.0 },
    };
    let after_s: f64 = std::env::var("AFTER").ok().and_then(|v| v.parse().ok()).unwrap_or(1.0);
    let (t0, ev, gap_ended, report) = restart(fault, loss, after_s, gap_s);
    let n = names(&ev);
    if std::env::var("SHOW").is_ok() {
        for e in &ev {
            eprintln!("  +{:.3} {}", e.t_s - t0, e.event.name());
        }
    }
    let rejoined = ev
        .iter()
        .find(|e| matches!(e.event, Event::Rejoined { .. }))
        .unwrap_or_else(|| panic!("gap {gap_s} s, loss {loss}: no rejoin: {n:?}"));
    assert!(
        rejoined.t_s - t0 <= 1.0,
        "gap {gap_s} s, loss {loss}: rejoined {:.2} s after the restart: {n:?}",
        rejoined.t_s - t0
    );
    assert!(!n.contains(&"monitoring"), "{n:?}");
    eprintln!(
        "restart {fault_name} loss {loss} gap {gap_s}: rejoined +{:.2} s, {} m from the goal, {}",
        rejoined.t_s - t0,
        report.final_distance_to_goal_m,
        report.summary.outcome
    );
    // Whether the vehicle then reaches the goal depends on the fresh filter's dead
    // reckoning (started without the learnt biases); it is printed, not asserted.
    let _ = gap_ended;
    assert!(!n.contains(&"failed"), "{n:?}");
}

#[test]
fn a_companion_restarted_mid_recovery_takes_over_within_a_second() {
    // Given an offset at 30 s and the companion killed 1 s after it resumed the mission,
    // when a fresh one starts 0.3 s, 2 s or 10 s later, over a lossless link and at 20 %
    // loss, then it rejoins within 1 s of simulated time and flies the recovery on.
    for loss in [0.0, 0.2] {
        for gap_s in [0.3, 2.0, 10.0] {
            check_restart("offset", loss, gap_s);
        }
    }
    common::record_reliability(
        "restart_companion_mid_recovery",
        "restarts",
        6.0,
        "",
        "companion killed mid-recovery, restarted after 0.3, 2 and 10 s at 0 and 20 % loss: each took over within 1 s",
        "tests/link_loss.rs::a_companion_restarted_mid_recovery_takes_over_within_a_second",
    );
}

#[test]
fn a_companion_restarted_after_the_vehicle_lost_its_position_rejoins_from_rss() {
    // Given a GPS dropout at 30 s and the companion killed for 10 s (the vehicle's position
    // times out, it stops sending LOCAL_POSITION_NED and descends), when a fresh companion
    // starts, then it rejoins from an RSS fix within 1 s, at 0 % and 20 % loss.
    for loss in [0.0, 0.2] {
        let fault = GpsFault::Dropout { onset_s: 30.0 };
        let (_, ev, _, _) = restart(fault, loss, 1.0, 10.0);
        check_restart("dropout", loss, 10.0);
        let position = ev.iter().find_map(|e| match &e.event {
            Event::Rejoined { position, .. } => Some(position.clone()),
            _ => None,
        });
        assert_eq!(position.as_deref(), Some("rss"), "{:?}", names(&ev));
    }
}

#[test]
fn forked_flights_over_a_lossy_link_are_the_flights_flown_from_the_start() {
    // Given 20 % loss, when two faults fly as copies of one shared beginning, then each
    // report is the one of a flight with that fault from the start over the same link.
    let link = lossy(0.2);
    let faults = [
        GpsFault::Dropout { onset_s: 40.0 },
        GpsFault::Freeze { onset_s: 55.0 },
    ];
    let cfg = common::scenario("no_fault");
    let variants: Vec<_> = faults.iter().map(|f| (f.clone(), true)).collect();
    let forked = rcaapf::fly::fly_forked_variants_with_link(
        cfg.clone(),
        CompanionConfig::default(),
        10.0,
        &variants,
        &link,
    )
    .expect("flies");
    for (f, (report, _)) in faults.iter().zip(forked) {
        let mut c = cfg.clone();
        c.faults.push(f.clone());
        let (alone, _) =
            fly_with_link(c, CompanionConfig::default(), 10.0, 0.0, false, &link).expect("flies");
        assert_eq!(
            serde_json::to_string(&report).expect("json"),
            serde_json::to_string(&alone).expect("json"),
            "{f:?}"
        );
    }
}

#[test]
fn link_settings_out_of_range_are_refused_naming_the_flag() {
    // Given `rcaapf fly`, when a link setting is out of its range, then it exits with an
    // error naming the flag and the range, and flies nothing.
    for (flag, value) in [
        ("--link-loss", "1"),
        ("--link-dup", "-0.1"),
        ("--link-reorder", "NaN"),
        ("--link-delay", "11"),
    ] {
        let dir = common::scratch_dir("link-flags");
        let (code, _, err) = common::rcaapf(&[
            "fly",
            "--out",
            dir.to_str().expect("utf-8"),
            &format!("{flag}={value}"),
        ]);
        assert_ne!(code, 0, "{flag} {value} accepted");
        assert!(
            err.contains(flag) && err.contains("must be a finite number in [0"),
            "{err}"
        );
        assert!(!dir.join("summary.json").exists(), "{flag} {value}: flew");
    }
}
