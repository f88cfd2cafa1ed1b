//! The recovery's navigation end to end, in-process (`rcaapf::fly::fly`, lockstep): the
//! companion's drag-aided INS brings the vehicle to the goal after a permanent GPS fault, with
//! the drag the vehicle states (`EKF2_BCOEF_X`, `EKF2_MCOEF`) as its prior, and that prior
//! 20 % off, and in a steady wind; without drag fusion the same flight is lost. Outcomes are
//! judged from the simulation's truth (`FlyReport`).

mod common;

use common::scenario;
use rcaapf::companion::{drag_k_per_m, CompanionConfig, Event};
use rcaapf::detect::AlarmKind;
use rcaapf::fly::{fly, FlyLogs, FlyReport};
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

/// The default scenario's fault: a 25 m offset east at 60 s.
fn offset_at_60() -> GpsFault {
    GpsFault::Offset {
        onset_s: 60.0,
        north_m: 0.0,
        east_m: 25.0,
        down_m: 0.0,
    }
}

fn run(mut cfg: SimConfig, companion: CompanionConfig) -> (FlyReport, FlyLogs) {
    if cfg.faults.is_empty() {
        cfg.faults.push(offset_at_60());
    }
    fly(cfg, companion, 10.0, 2.0, false).expect("flies")
}

/// A column of `estimate.csv` at the first row at or after `t_s`.
fn estimate_at(logs: &FlyLogs, column: &str, t_s: f64) -> f64 {
    let csv = logs.estimate_csv.as_deref().expect("estimate.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == column)
        .unwrap_or_else(|| panic!("no column {column}"));
    let t_col = header.iter().position(|h| *h == "t_s").expect("t_s");
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[t_col].parse().expect("t_s");
        if t >= t_s {
            return f[col].parse().unwrap_or(f64::NAN);
        }
    }
    panic!("no row at {t_s} s");
}

#[test]
fn the_default_fault_is_flown_home_on_drag_aided_navigation_and_lost_without_it() {
    let (with, logs) = run(scenario("no_fault"), CompanionConfig::default());
    assert!(with.reached_goal, "{with:?}");
    let rmse = with.nav_rmse_m.expect("nav rmse");
    assert!(rmse < 4.0, "nav RMSE {rmse} m (measured 1.6 m)");
    // The prior came from the vehicle: EKF2_BCOEF_X 7.35 kg/m^2 is k = 0.0833 1/m, EKF2_MCOEF
    // 0.15 1/s (NavParams' own defaults are 0.05 and 0.15: k tells which was used).
    let k0 = estimate_at(&logs, "est_drag_k_per_m", 1.0);
    assert!(
        (k0 - drag_k_per_m(7.35)).abs() < 1e-4,
        "drag coefficient at 1 s: {k0}"
    );
    let mut no_drag = CompanionConfig::default();
    if let Some(n) = no_drag.recovery_nav.as_mut() {
        n.drag = None;
    }
    let (without, _) = run(scenario("no_fault"), no_drag);
    let rmse_without = without.nav_rmse_m.expect("nav rmse");
    assert!(
        rmse_without > 5.0 * rmse,
        "without drag fusion {rmse_without} m, with {rmse} m (measured 71 m and 1.6 m)"
    );
    assert!(!without.reached_goal, "{without:?}");
}

#[test]
fn a_stated_drag_20_percent_off_still_brings_the_vehicle_home() {
    let cfg = scenario("mistuned_drag_no_fault");
    assert!(
        (cfg.params.ekf.bcoef_x - 8.8).abs() < 1e-5 && (cfg.params.ekf.mcoef - 0.12).abs() < 1e-5
    );
    let (report, _) = run(cfg, CompanionConfig::default());
    assert!(report.reached_goal, "{report:?}");
    let rmse = report.nav_rmse_m.expect("nav rmse");
    assert!(rmse < 5.0, "nav RMSE {rmse} m (measured 1.9 m)");
}

#[test]
fn a_steady_wind_is_learnt_before_the_fault_and_flown_through() {
    let mut cfg = scenario("no_fault");
    cfg.wind.north_m_s = 3.0;
    cfg.wind.east_m_s = -2.0;
    let (report, logs) = run(cfg, CompanionConfig::default());
    assert!(report.reached_goal, "{report:?}");
    for (column, truth) in [("est_wind_n_m_s", 3.0), ("est_wind_e_m_s", -2.0)] {
        let w = estimate_at(&logs, column, 59.0);
        assert!(
            (w - truth).abs() < 0.5,
            "{column} {w} at the fault, truth {truth}"
        );
    }
}

/// The default scenario without its fault, on `seed`, with a consistent drag of
/// (north, east) m/s from `onset_s`: a campaign draw (`rcaapf fly --seed SEED --fault drift:..`).
fn drift_draw(seed: u64, onset_s: f64, north_m_s: f64, east_m_s: f64) -> SimConfig {
    let mut cfg = scenario("no_fault");
    cfg.seed = seed;
    cfg.faults.push(GpsFault::Drift {
        onset_s,
        north_m_s,
        east_m_s,
        down_m_s: 0.0,
    });
    cfg
}

/// The fault was first caught by `kind` (within `max_delay_s` of its onset, when given) and the
/// vehicle reached the goal.
fn assert_caught_and_home(report: &FlyReport, kind: AlarmKind, max_delay_s: Option<(f64, f64)>) {
    assert_eq!(report.detected_kind, Some(kind), "{report:?}");
    if let Some((max_s, measured_s)) = max_delay_s {
        let delay = report.detection_delay_s.expect("delay");
        assert!(
            delay < max_s,
            "caught {delay} s after the onset (measured {measured_s} s)"
        );
    }
    assert!(report.reached_goal, "{report:?}");
}

#[test]
fn a_slow_drag_is_caught_by_the_air_data_test_and_flown_home() {
    // A 0.37 m/s drag from the fault campaign. The velocity-step test (at 1e-7 per fix)
    // catches it first; with both velocity-step tests off (on the autopilot's attitude and on
    // the INS), the air-data test must still catch it on its own.
    let cfg = drift_draw(8194935392876938222, 98.53, -0.25, -0.28);
    let (report, _) = run(cfg.clone(), CompanionConfig::default());
    assert_caught_and_home(&report, AlarmKind::VelocityStep, Some((5.0, 2.5)));

    let mut companion = CompanionConfig::default();
    companion.monitor.enabled.velocity_step = false;
    companion.monitor.enabled.velocity_step_ins = false;
    let (report, _) = run(cfg, companion);
    assert_caught_and_home(&report, AlarmKind::WindStep, Some((10.0, 4.9)));
}

#[test]
fn a_0_34_m_s_drag_during_the_climb_is_caught_by_the_velocity_step_test() {
    // The campaign draw (seed 1, drift run 21) that no test caught at 1e-9: the drag starts
    // during the climb, before the air-data test has seen any steady cruise, and lands 54 m
    // off the goal undetected. At 1e-7 the velocity-step test catches it.
    let cfg = drift_draw(4262196231942151068, 37.83, -0.31, 0.14);
    let (report, _) = run(cfg, CompanionConfig::default());
    assert_caught_and_home(&report, AlarmKind::VelocityStep, None);
}

#[test]
fn fault_free_flights_in_calm_and_gusty_air_raise_no_alarm() {
    for name in ["no_fault", "windy_no_fault"] {
        for seed in 1..=3 {
            let mut cfg = scenario(name);
            cfg.seed = seed;
            let (report, _) =
                fly(cfg, CompanionConfig::default(), 10.0, 0.0, false).expect("flies");
            assert_eq!(
                report.detection_time_s, None,
                "{name} seed {seed}: {report:?}"
            );
            // In 1 m/s gusts the autopilot itself, on GPS, may land off the goal (seed 3:
            // 15.9 m), so only the calm flights are held to it.
            if name == "no_fault" {
                assert!(report.reached_goal, "{name} seed {seed}: {report:?}");
            }
        }
    }
}

#[test]
fn gusts_seen_before_the_fault_become_states_and_calm_air_stays_without() {
    // Given the default fault in 1 m/s gusts, when the companion takes over, then it has
    // measured gusts from the apparent wind and says so, and the recovery
    // filter's tilt under GPS just before the fault is within 0.02 rad (a drag update that
    // corrects the attitude in gusts read them as 0.07-0.11 rad of roll; measured 0.007 now);
    // given calm air with a steady wind, no gusts.
    let (_, logs) = run(scenario("windy_no_fault"), CompanionConfig::default());
    let (gusts, applied): (Vec<f64>, Vec<f64>) = logs
        .events
        .iter()
        .filter_map(|e| match e.event {
            Event::Gusts {
                sigma_m_s,
                applied_sigma_m_s,
                ..
            } => Some((sigma_m_s, applied_sigma_m_s)),
            _ => None,
        })
        .unzip();
    assert_eq!(gusts.len(), 1, "{gusts:?}");
    // The spread of what the drag reading gets wrong: the gusts (1 m/s) and, in them, the
    // drag model learnt wrong (measured 7.2 m/s at 250 Hz physics, 1.4 at 500 Hz).
    assert!(gusts[0] >= 0.5, "gusts {gusts:?} m/s, truth 1");
    // The filter took it capped at 3 m/s, and the event says so.
    assert_eq!(applied.len(), 1, "{applied:?}");
    assert!(
        applied[0] <= 3.0 && applied[0] <= gusts[0] && applied[0] > 0.0,
        "applied {applied:?} of {gusts:?}"
    );
    for t in [55.0, 59.0] {
        let err = (estimate_at(&logs, "roll_rad", t) - estimate_at(&logs, "est_roll_rad", t)).abs();
        assert!(err < 0.02, "roll error {err} rad at {t} s");
    }
    // The drag's adaptive noise switched the gust states on under GPS already.
    let g = estimate_at(&logs, "est_gust_sigma_m_s", 59.0);
    assert!(
        (0.2..=3.0).contains(&g),
        "gust states {g} m/s before the fault"
    );
    let mut calm = scenario("no_fault");
    calm.wind.north_m_s = 3.0;
    calm.wind.east_m_s = -2.0;
    let (report, logs) = run(calm, CompanionConfig::default());
    assert!(report.reached_goal, "{report:?}");
    assert!(logs
        .events
        .iter()
        .all(|e| !matches!(e.event, Event::Gusts { .. })));
    assert_eq!(estimate_at(&logs, "est_gust_sigma_m_s", 100.0), 0.0);
}
