//! The in-process loop of `rcaapf fly` over lossy links (`rcaapf::fly::link`), and a companion
//! killed and started again mid-recovery: its downloads, uploads and commands complete under
//! 20 % loss with 5 % duplication and 5 % reordering, and a restarted companion takes over
//! within 1 s of simulated time, whether or not the vehicle still has a position.

mod common;

use rcaapf::companion::{CompanionConfig, Event};
use rcaapf::fly::{fly, fly_with_link, Flight, LinkImpairment};
use rcaapf_sim::faults::GpsFault;

fn lossy(loss: f64) -> LinkImpairment {
    lossy_seeded(loss, None)
}

fn lossy_seeded(loss: f64, seed: Option<u64>) -> LinkImpairment {
    LinkImpairment {
        seed,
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

/// A companion killed mid-recovery and started again: when it started (s), the fresh
/// instance's events, whether the vehicle collided (or the flight ended) during the gap, the
/// fresh companion's horizontal sigma at the end (m), and the report.
struct Restarted {
    restart_s: f64,
    events: Vec<rcaapf::companion::TimedEvent>,
    ended_in_gap: bool,
    /// The fresh companion's first estimate: its horizontal error against the truth and its
    /// sigma (m).
    start_error_m: f64,
    start_sigma_m: f64,
    final_sigma_m: f64,
    report: rcaapf::fly::FlyReport,
}

fn fault(name: &str) -> GpsFault {
    match name {
        "offset" => GpsFault::Offset {
            onset_s: 30.0,
            north_m: 0.0,
            east_m: 25.0,
            down_m: 0.0,
        },
        _ => GpsFault::Dropout { onset_s: 30.0 },
    }
}

fn flight(
    fault_name: &str,
    link: &LinkImpairment,
    checkpoints: bool,
    companion: CompanionConfig,
) -> Flight {
    let mut cfg = common::scenario("no_fault");
    cfg.faults.push(fault(fault_name));
    let f = Flight::new(cfg, companion, 10.0, 0.0, false)
        .expect("config")
        .with_link(link);
    if checkpoints {
        f.with_checkpoints()
    } else {
        f
    }
}

/// The same flight with its companion never killed: its distance from the goal at the end (m).
fn uninterrupted(fault_name: &str, link: &LinkImpairment) -> f64 {
    let mut f = flight(fault_name, link, false, CompanionConfig::default());
    while !f.step() {}
    f.finish().0.final_distance_to_goal_m
}

/// Flies `fault` on the no-fault scenario until the companion has resumed the mission (and
/// 1 s more), kills it for `gap_s`, starts a fresh one (from the last checkpoint with
/// `checkpoints`), and flies to the end.
fn restart(fault_name: &str, link: &LinkImpairment, gap_s: f64, checkpoints: bool) -> Restarted {
    restart_with(
        fault_name,
        link,
        gap_s,
        checkpoints,
        CompanionConfig::default(),
    )
}

fn restart_with(
    fault_name: &str,
    link: &LinkImpairment,
    gap_s: f64,
    checkpoints: bool,
    companion: CompanionConfig,
) -> Restarted {
    let mut f = flight(fault_name, link, checkpoints, companion);
    let mut resumed_s = None;
    while resumed_s.is_none_or(|t| f.time_s() < t + 1.0) {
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
    f.kill_companion();
    let killed_s = f.time_s();
    let mut ended = false;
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
    let (mut start_error_m, mut start_sigma_m) = (f64::NAN, f64::NAN);
    while !ended && !f.step() {
        if let (Some((p, sigma)), true) = (f.companion().estimate(), start_error_m.is_nan()) {
            start_error_m = (p - f.sim().truth().pos_ned_m).xy().norm();
            start_sigma_m = sigma;
        }
    }
    let events = f.events()[first_new..].to_vec();
    let final_sigma_m = f.companion().estimate().map_or(f64::NAN, |(_, s)| s);
    let (report, _) = f.finish();
    Restarted {
        restart_s,
        events,
        ended_in_gap: collided || ended,
        start_error_m,
        start_sigma_m,
        final_sigma_m,
        report,
    }
}

/// The restart's take-over: rejoined within 1 s of simulated time, never monitoring again
/// (the vehicle is off GPS), never failed. Returns how the rejoin started its navigation.
fn check_rejoin(fault_name: &str, loss: f64, gap_s: f64, r: &Restarted) -> String {
    let position = rejoined_within_a_second(fault_name, loss, gap_s, r);
    assert!(
        !names(&r.events).contains(&"failed"),
        "{:?}",
        names(&r.events)
    );
    position
}

/// Rejoined within 1 s of simulated time, never monitoring again (the vehicle is off GPS).
fn rejoined_within_a_second(fault_name: &str, loss: f64, gap_s: f64, r: &Restarted) -> String {
    let n = names(&r.events);
    let (t_s, position) = r
        .events
        .iter()
        .find_map(|e| match &e.event {
            Event::Rejoined { position, .. } => Some((e.t_s, position.clone())),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{fault_name}, gap {gap_s} s, loss {loss}: no rejoin: {n:?}"));
    assert!(
        t_s - r.restart_s <= 1.0,
        "gap {gap_s} s, loss {loss}: rejoined {:.2} s after the restart: {n:?}",
        t_s - r.restart_s
    );
    assert!(!n.contains(&"monitoring"), "{n:?}");
    eprintln!(
        "restart {fault_name} loss {loss} gap {gap_s}: rejoined +{:.2} s from {position} {:.1} m off the truth (sigma {:.1} m), landed {:.1} m from the goal (sigma {:.1} m), {}",
        t_s - r.restart_s,
        r.start_error_m,
        r.start_sigma_m,
        r.report.final_distance_to_goal_m,
        r.final_sigma_m,
        r.report.summary.outcome
    );
    position
}

#[test]
fn a_companion_restarted_mid_recovery_takes_over_within_a_second() {
    // Given an offset at 30 s and the companion killed 1 s after it resumed the mission,
    // when a fresh one starts 0.3 s, 2 s or 10 s later from the checkpoint the killed one
    // wrote each second, over a lossless link and at 20 % loss (on four seeds of the link's
    // draws), then it rejoins within 1 s of simulated time from the checkpoint.
    // - After 0.3 s and 2 s the vehicle still has its position (it dead-reckons for
    //   EKF2_NOAID_TOUT, 5 s): the checkpoint, coasted (and fused with the vehicle's
    //   LOCAL_POSITION_NED when one gets through in time), flies on as the killed companion
    //   would have.
    // - After 10 s the vehicle has been without any position source for 5 s and descends:
    //   the companion starts from the checkpoint moved along a model of that flight (7-9 m
    //   sigma; the RSS geometry alone gives a single-epoch fix of over 100 m sigma, see
    //   `a_companion_restarted_after_the_vehicle_lost_its_position_rejoins_from_rss`).
    // Every flight lands, and on average no more than 4 m farther from the goal than the
    // flights never killed (a single GPS-free landing varies by several metres: the
    // companion's sigma there is 6-10 m).
    let mut figures = Vec::new();
    let (mut restarted_m, mut reference_m) = (Vec::new(), Vec::new());
    for (loss, seed) in [
        (0.0, None),
        (0.2, None),
        (0.2, Some(4)),
        (0.2, Some(2)),
        (0.2, Some(3)),
    ] {
        let link = lossy_seeded(loss, seed);
        let reference = uninterrupted("offset", &link);
        eprintln!(
            "uninterrupted offset loss {loss} link seed {seed:?}: {reference:.1} m from the goal"
        );
        for gap_s in [0.3, 2.0, 10.0] {
            let r = restart("offset", &link, gap_s, true);
            let position = check_rejoin("offset", loss, gap_s, &r);
            figures.push(r.report.final_distance_to_goal_m);
            if r.ended_in_gap {
                continue;
            }
            if gap_s < 5.0 {
                assert!(
                    position == "checkpoint_vehicle" || position == "checkpoint",
                    "{position}"
                );
            } else {
                assert_eq!(position, "checkpoint");
                // The coasted start (7-9 m sigma) brings it home as well.
                assert!(
                    r.report.final_distance_to_goal_m < 15.0,
                    "gap {gap_s} s, loss {loss}, link seed {seed:?}: landed {:.1} m from the goal",
                    r.report.final_distance_to_goal_m
                );
            }
            assert_eq!(
                r.report.summary.outcome, "landed",
                "gap {gap_s} s, loss {loss}, link seed {seed:?}"
            );
            restarted_m.push(r.report.final_distance_to_goal_m);
            reference_m.push(reference);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (d, reference) = (mean(&restarted_m), mean(&reference_m));
    eprintln!(
        "after 0.3, 2 and 10 s gaps: landed {d:.1} m from the goal on average, the flights never killed {reference:.1} m ({} flights)",
        restarted_m.len()
    );
    assert_eq!(restarted_m.len(), 15, "every flight lands");
    assert!(
        d <= reference + 4.0,
        "{d:.1} m from the goal on average, the uninterrupted flights {reference:.1} m"
    );
    let text = format!(
        "companion killed mid-recovery, restarted from its checkpoint after 0.3, 2 and 10 s at 0 and 20 % loss: each took over within 1 s; the 15 flights (lossless, and 20 % loss on four link seeds) all landed, {d:.1} m from the goal on average against {reference:.1} m for the flights never killed"
    );
    common::record_reliability(
        "restart_companion_mid_recovery",
        "restarts",
        6.0,
        "",
        &text,
        "tests/link_loss.rs::a_companion_restarted_mid_recovery_takes_over_within_a_second",
    );
    eprintln!("distances from the goal (m): {figures:.1?}");
}

#[test]
fn a_companion_restarted_after_the_vehicle_lost_its_position_rejoins_from_rss() {
    // Given a GPS dropout at 30 s and the companion killed for 10 s (the vehicle's position
    // times out, it stops sending LOCAL_POSITION_NED and descends), when a fresh companion
    // starts without a checkpoint (none kept, or refused), then it rejoins from an RSS fix
    // within 1 s, at 0 % and 20 % loss; that fix's sigma (146-148 m) is over
    // `rejoin_max_sigma_m`, so it does not fly the vehicle: `failed`, and the vehicle's own
    // failsafe lands it where it is, clear of the obstacles. Allowed to fly from such a fix
    // (the limit raised), the companion flies a plan from 83-283 m off the truth and the
    // vehicle does not land (it crashes or hits an obstacle).
    let mut sigmas_m = Vec::new();
    for loss in [0.0, 0.2] {
        let r = restart("dropout", &lossy(loss), 10.0, false);
        assert_eq!(rejoined_within_a_second("dropout", loss, 10.0, &r), "rss");
        let sigma = r.events.iter().find_map(|e| match &e.event {
            Event::Rejoined { sigma_m, .. } => Some(*sigma_m),
            _ => None,
        });
        eprintln!("dropout loss {loss}: the RSS fix's sigma {sigma:?} m");
        let limit_m = CompanionConfig::default().rejoin_max_sigma_m;
        assert!(sigma.is_some_and(|s| s > limit_m), "{sigma:?}");
        sigmas_m.extend(sigma);
        let reason = r.events.iter().find_map(|e| match &e.event {
            Event::Failed { reason, .. } => Some(reason.clone()),
            _ => None,
        });
        assert!(
            reason
                .as_deref()
                .is_some_and(|w| w.contains("rejoin_max_sigma_m")),
            "{reason:?}"
        );
        assert_eq!(r.report.summary.outcome, "landed", "dropout, loss {loss}");

        let blind = restart_with(
            "dropout",
            &lossy(loss),
            10.0,
            false,
            CompanionConfig {
                rejoin_max_sigma_m: 1e6,
                ..Default::default()
            },
        );
        assert_eq!(check_rejoin("dropout", loss, 10.0, &blind), "rss");
        assert_ne!(
            blind.report.summary.outcome, "landed",
            "flown blind, loss {loss}"
        );
    }
    let (lo, hi) = sigmas_m
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    common::record_reliability(
        "restart_companion_without_position",
        "restarts",
        2.0,
        "",
        &format!(
            "companion restarted without a checkpoint after the vehicle lost its position, at 0 and 20 % loss: the RSS fix's sigma {lo:.0}-{hi:.0} m is over rejoin_max_sigma_m, so it is not flown and both vehicles land in place (flown from it, neither lands)"
        ),
        "tests/link_loss.rs::a_companion_restarted_after_the_vehicle_lost_its_position_rejoins_from_rss",
    );
}

#[test]
fn a_companion_restarted_from_its_checkpoint_after_the_vehicle_lost_its_position_takes_over() {
    // Given a GPS dropout at 30 s and the companion killed for 10 s, when a fresh companion
    // starts with the killed one's checkpoint, then it rejoins within 1 s from the
    // checkpoint (not from the RSS fix), at 0 % and 20 % loss, and the vehicle lands.
    for loss in [0.0, 0.2] {
        let reference_m = uninterrupted("dropout", &lossy(loss));
        eprintln!("uninterrupted dropout loss {loss}: {reference_m:.1} m from the goal");
        let r = restart("dropout", &lossy(loss), 10.0, true);
        assert!(!r.ended_in_gap);
        assert_eq!(check_rejoin("dropout", loss, 10.0, &r), "checkpoint");
        assert_eq!(r.report.summary.outcome, "landed", "dropout, loss {loss}");
        assert!(
            r.report.final_distance_to_goal_m < 15.0,
            "dropout, loss {loss}: landed {:.1} m from the goal",
            r.report.final_distance_to_goal_m
        );
    }
}

#[test]
fn a_companion_restarted_without_a_checkpoint_after_a_short_gap_rejoins_from_the_vehicle() {
    // Given an offset at 30 s and the companion killed for 0.3 s, when a fresh companion
    // starts without a checkpoint, then it rejoins within 1 s from the vehicle's estimate
    // (the vehicle still has its position: it is not taken for lost before its
    // LOCAL_POSITION_NED has had time to come) and the vehicle lands, at 0 % and 20 % loss.
    for (loss, seed) in [(0.0, None), (0.2, None), (0.2, Some(4)), (0.2, Some(2))] {
        let r = restart("offset", &lossy_seeded(loss, seed), 0.3, false);
        assert_eq!(
            check_rejoin("offset", loss, 0.3, &r),
            "vehicle",
            "link seed {seed:?}"
        );
        assert_eq!(
            r.report.summary.outcome, "landed",
            "loss {loss}, link seed {seed:?}"
        );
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
