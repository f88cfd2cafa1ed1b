//! Full headless missions on the shipped scenarios, judged from the truth.
mod common;

use std::collections::BTreeMap;

use nalgebra::Vector3;
use rcaapf_sim::autopilot::LandedState;
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::headless::{run_headless, TruthLog};
use rcaapf_sim::mission::MissionItem;
use rcaapf_sim::runner::{SimConfig, Simulation, WindParams};
use rcaapf_sim::scenario::Scenario;

fn plans_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../mission_plans")
}

pub fn load(name: &str) -> SimConfig {
    let dir = plans_dir();
    let text = std::fs::read_to_string(dir.join(name)).expect("scenario file");
    Scenario::parse(&text)
        .expect("parses")
        .to_config(|p| std::fs::read_to_string(dir.join(p)).map_err(|e| e.to_string()))
        .expect("builds")
}

#[test]
fn every_shipped_scenario_parses_and_runs_a_second() {
    let mut n = 0;
    for entry in std::fs::read_dir(plans_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cfg = load(path.file_name().unwrap().to_str().unwrap());
            let mut sim =
                Simulation::new(cfg).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            for _ in 0..500 {
                assert!(sim.step().is_none());
            }
            n += 1;
        }
    }
    assert!(
        n >= 15,
        "default, no_fault, 8 fault kinds, 5 fields: found {n}"
    );
}

#[test]
fn no_fault_mission_passes_every_waypoint_and_lands_at_the_last() {
    // Given the default mission with consumer-grade sensor noise and no fault
    let cfg = load("no_fault.toml");
    let tilt_limit = cfg.params.pos.tiltmax_air_deg.to_radians();
    let acc_rad = cfg.params.nav.acc_rad_m;
    let mut sim = Simulation::new(cfg).unwrap();
    let frame = *sim.autopilot().frame();
    let home = frame.home();
    let wps: Vec<Vector3<f64>> = sim
        .autopilot()
        .mission()
        .iter()
        .filter_map(MissionItem::position)
        .map(|p| frame.to_ned(p.to_geo(&home)))
        .collect();
    assert!(wps.len() >= 3);
    let mut closest = vec![f64::INFINITY; wps.len()];
    let mut max_tilt: f64 = 0.0;
    // When it flies the mission headless
    let summary = run_headless(&mut sim, |s| {
        let p = s.truth().pos_ned_m;
        for (c, w) in closest.iter_mut().zip(&wps) {
            *c = c.min((p - w).xy().norm());
        }
        if !s.truth().on_ground {
            max_tilt = max_tilt.max(s.truth().tilt_rad());
        }
        assert!((s.truth().q_nb.quaternion().norm() - 1.0).abs() < 1e-12);
    });
    // Then it lands, truly passed within the acceptance radius of every waypoint (plus the
    // GPS error the autopilot flies on), stayed under the tilt limit and clear of obstacles
    assert_eq!(summary.outcome, "landed", "{summary:?}");
    for (i, c) in closest.iter().enumerate() {
        assert!(*c < acc_rad + 4.0, "waypoint {i}: closest {c:.2} m");
    }
    assert!(
        summary.final_distance_to_last_waypoint_m < 6.0,
        "{summary:?}"
    );
    assert!(max_tilt < tilt_limit, "tilt {}", max_tilt.to_degrees());
    assert!(summary.min_obstacle_clearance_m > 5.0);
    assert!(summary.max_tracking_error_m < 8.0, "{summary:?}");
}

/// The summary of a mission that climbs to 40 m, flies to a waypoint 120 m out and lands on it
/// in `wind`, and the truth's largest horizontal distance from the landing point while it
/// descends to land below 20 m.
fn land_in_wind(wind: WindParams, seed: u64) -> (rcaapf_sim::headless::Summary, f64) {
    let goal = common::wp(90.0, 80.0, 40.0);
    let MissionItem::Waypoint { pos, .. } = &goal else {
        unreachable!()
    };
    let land = MissionItem::Land {
        lat_lon_deg: Some((pos.lat_deg, pos.lon_deg)),
    };
    let mut cfg = common::config(vec![goal, land]);
    cfg.wind = wind;
    cfg.seed = seed;
    cfg.max_duration_s = 240.0;
    let mut sim = Simulation::new(cfg).unwrap();
    let frame = *sim.autopilot().frame();
    let goal_ne = frame
        .to_ned(
            sim.autopilot().mission()[0]
                .position()
                .unwrap()
                .to_geo(&frame.home()),
        )
        .xy();
    let mut max_off_m: f64 = 0.0;
    let summary = run_headless(&mut sim, |s| {
        let p = s.truth().pos_ned_m;
        if -p.z < 20.0 && s.autopilot().landed_state() == LandedState::Landing {
            max_off_m = max_off_m.max((p.xy() - goal_ne).norm());
        }
    });
    (summary, max_off_m)
}

#[test]
fn a_mission_landing_in_a_steady_wind_holds_the_landing_point() {
    // Given a 4.3 m/s wind from the south-east, steady, then with 1 m/s gusts (the bounds
    // leave room for the GPS error the autopilot flies on: these flights touch down 0.7 m
    // and 2.0 m from the point)
    for (gust_sigma_m_s, seed, touchdown_max_m, off_max_m) in
        [(0.0, 1, 2.0, 2.5), (1.0, 7, 3.0, 3.0)]
    {
        let wind = WindParams {
            north_m_s: 3.5,
            east_m_s: -2.5,
            gust_sigma_m_s,
            ..WindParams::default()
        };
        // When the mission descends onto its landing point
        let (summary, max_off_m) = land_in_wind(wind, seed);
        // Then it holds the point against the wind on the way down, under MPC_TILTMAX_AIR, and
        // touches down on it
        assert_eq!(summary.outcome, "landed", "{summary:?}");
        assert!(
            summary.final_distance_to_last_waypoint_m < touchdown_max_m,
            "gusts {gust_sigma_m_s} m/s: {summary:?}"
        );
        assert!(
            max_off_m < off_max_m,
            "gusts {gust_sigma_m_s} m/s: {max_off_m:.2} m off the landing point below 20 m"
        );
    }
}

fn truth_csv(cfg: SimConfig) -> String {
    let mut sim = Simulation::new(cfg).unwrap();
    let mut log = TruthLog::new(20.0, &sim);
    let mut out = log.header();
    out.push('\n');
    run_headless(&mut sim, |s| {
        log.maybe_row(s, &mut out);
    });
    out
}

#[test]
fn same_seed_same_truth_csv_bit_for_bit() {
    let mut cfg = load("default.toml");
    cfg.max_duration_s = 90.0;
    let a = truth_csv(cfg.clone());
    let b = truth_csv(cfg.clone());
    assert!(a.lines().count() > 1000);
    assert_eq!(a, b);
    cfg.seed += 1;
    assert_ne!(a, truth_csv(cfg));
    // The required columns are all there.
    let header = a.lines().next().unwrap();
    for col in "t_s,north_m,east_m,down_m,vn_m_s,ve_m_s,vd_m_s,roll_rad,pitch_rad,yaw_rad,gps_north_m,gps_east_m,gps_down_m,gps_valid,gps_fault,est_north_m,est_east_m,est_down_m,mode".split(',') {
        assert!(header.split(',').any(|h| h == col), "missing {col}");
    }
    assert!(
        header.contains("rss_gbs1_dbm")
            && header.contains("imu_ax_m_s2")
            && header.contains("baro_alt_m")
    );
}

/// GPS outputs (time us -> position) and the truth at every tick.
struct Trace {
    gps: BTreeMap<u64, (Vector3<f64>, Vector3<f64>)>,
    truth: BTreeMap<u64, Vector3<f64>>,
}

fn trace(cfg: SimConfig, until_s: f64) -> Trace {
    let mut sim = Simulation::new(cfg).unwrap();
    let mut t = Trace {
        gps: BTreeMap::new(),
        truth: BTreeMap::new(),
    };
    t.truth.insert(0, sim.truth().pos_ned_m);
    let mut pilot = rcaapf_sim::headless::HeadlessPilot::new();
    while sim.time().as_secs_f64() < until_s && sim.step().is_none() {
        t.truth.insert(sim.time().0, sim.truth().pos_ned_m);
        if let Some(g) = sim.new_gps() {
            t.gps.insert(g.time.0, (g.pos_ned_m, g.vel_ned_m_s));
        }
        pilot.update(&mut sim);
    }
    t
}

/// The receiver's own output r~(t) in `faulty`, rebuilt from its truth and the noise seen
/// in the fault-free twin (same seed, so the same noise draws; noise does not depend on
/// the trajectory).
fn r_tilde(
    faulty: &Trace,
    nominal: &Trace,
    t_us: u64,
    latency_us: u64,
    tick_us: u64,
) -> Vector3<f64> {
    let sample = t_us - latency_us;
    // The sensor samples the truth of the end of the previous tick.
    let truth_at = |tr: &Trace| {
        *tr.truth
            .get(&(sample - tick_us))
            .expect("truth at sample time")
    };
    let noise = nominal.gps[&t_us].0 - truth_at(nominal);
    truth_at(faulty) + noise
}

#[test]
fn each_fault_kind_produces_exactly_its_signal_in_flight() {
    let base = load("no_fault.toml");
    let latency_us = (base.gps.latency_s * 1e6).round() as u64;
    let tick_us = (1e6 / base.physics_hz).round() as u64;
    let nominal = trace(base.clone(), 90.0);
    let with = |f: GpsFault| {
        let mut c = base.clone();
        c.faults = vec![f];
        trace(c, 90.0)
    };
    let t0_us = 60_000_000u64;
    // Offset: r = r~ + e after onset, r = r~ before.
    let e = Vector3::new(3.0, 25.0, -1.0);
    let off = with(GpsFault::Offset {
        onset_s: 60.0,
        north_m: e.x,
        east_m: e.y,
        down_m: e.z,
    });
    let mut checked = 0;
    for (&t, &(p, _)) in &off.gps {
        let want = r_tilde(&off, &nominal, t, latency_us, tick_us)
            + if t >= t0_us { e } else { Vector3::zeros() };
        assert!((p - want).norm() < 1e-6, "offset at {t}: {p:?} vs {want:?}");
        checked += (t >= t0_us) as usize;
    }
    assert!(checked > 100, "{checked} faulty fixes checked");
    // Freeze: every output after onset repeats the first one after onset, velocity included.
    let fr = with(GpsFault::Freeze { onset_s: 60.0 });
    let first = fr.gps.range(t0_us..).next().map(|(_, v)| *v).unwrap();
    assert!(fr.gps.range(t0_us..).all(|(_, v)| *v == first));
    assert!(fr.gps.range(t0_us..).count() > 50);
    // Delay T: r = r~(t0) for T, then r~(t - T).
    let big_t_us = 10_000_000u64;
    let de = with(GpsFault::Delay {
        onset_s: 60.0,
        delay_s: 10.0,
    });
    let first_after = *de.gps.range(t0_us..).next().unwrap().0;
    for (&t, &(p, _)) in de.gps.range(t0_us..) {
        let src = if t < t0_us + big_t_us {
            first_after
        } else {
            t - big_t_us
        };
        let want = r_tilde(&de, &nominal, src, latency_us, tick_us);
        assert!((p - want).norm() < 1e-6, "delay at {t}: {p:?} vs {want:?}");
    }
    // Drift: r = r~ + v (t - t0).
    let dr = with(GpsFault::Drift {
        onset_s: 60.0,
        north_m_s: 0.0,
        east_m_s: -0.5,
        down_m_s: 0.0,
    });
    for (&t, &(p, _)) in dr.gps.range(t0_us..) {
        let want = r_tilde(&dr, &nominal, t, latency_us, tick_us)
            + Vector3::new(0.0, -0.5, 0.0) * ((t - t0_us) as f64 * 1e-6);
        assert!((p - want).norm() < 1e-6, "drift at {t}");
    }
    // Dropout: nothing after onset.
    let dp = with(GpsFault::Dropout { onset_s: 60.0 });
    assert_eq!(dp.gps.range(t0_us..).count(), 0);
    assert!(dp.gps.range(..t0_us).count() > 500);
}

/// The time the truth first leaves the ground, flown headless, and the estimate's height
/// error (m, down) when the mission starts.
fn liftoff_s(cfg: SimConfig) -> (Option<f64>, f64) {
    let mut sim = Simulation::new(cfg).unwrap();
    let mut pilot = rcaapf_sim::headless::HeadlessPilot::new();
    let mut err_at_start_m = f64::NAN;
    while sim.time().as_secs_f64() < 40.0 && sim.step().is_none() {
        if sim.truth().pos_ned_m.z < -0.5 {
            return (Some(sim.time().as_secs_f64()), err_at_start_m);
        }
        let was_armed = sim.autopilot().armed();
        pilot.update(&mut sim);
        if !was_armed && sim.autopilot().armed() {
            err_at_start_m = sim.autopilot().estimate().pos_ned_m.z - sim.truth().pos_ned_m.z;
        }
    }
    (None, err_at_start_m)
}

#[test]
fn an_estimate_metres_under_the_ground_still_takes_off() {
    // Given a height estimate that sits metres under the ground at the start of the mission:
    // a baro drifted low (5 m stationary sigma, near constant: the first of seeds 1.. whose
    // estimate is 2.5 m under or more). A take-off that waited for the height estimate to
    // clear the ground would never leave it.
    let base = load("no_fault.toml");
    let nominal = liftoff_s(base.clone()).0.expect("takes off");
    let (low, err_m) = (1..200u64)
        .find_map(|seed| {
            let mut cfg = base.clone();
            cfg.seed = seed;
            cfg.baro.drift_m = 5.0;
            cfg.baro.drift_tau_s = 1e5;
            let (t, err_m) = liftoff_s(cfg);
            (err_m > 2.5).then_some((t, err_m))
        })
        .expect("a seed whose estimate starts 2.5 m under the ground");
    // When the mission starts, then it leaves the ground about when it does without the error
    // (the climb's setpoint is taken above the estimate, not above the origin)
    let low = low.expect("takes off within 40 s");
    assert!(
        low < nominal + 3.0,
        "{low} s against {nominal} s ({err_m} m under)"
    );
}

#[test]
fn armed_in_loiter_on_the_ground_it_stays_there_as_the_estimate_sinks() {
    // Given a vehicle armed in LOITER on the ground, whose GPS then reads 3 m lower (the
    // estimate sinks under the held altitude, so the hold point is "above" it)
    let mut cfg = load("no_fault.toml");
    cfg.faults = vec![GpsFault::Offset {
        onset_s: 8.0,
        north_m: 0.0,
        east_m: 0.0,
        down_m: 3.0,
    }];
    let mut sim = Simulation::new(cfg).unwrap();
    let mut armed = false;
    let mut highest_m: f64 = 0.0;
    while sim.time().as_secs_f64() < 40.0 && sim.step().is_none() {
        if !armed && sim.time().as_secs_f64() >= 3.0 {
            sim.autopilot_mut().arm(false).expect("arms");
            sim.autopilot_mut()
                .set_mode(rcaapf_sim::autopilot::FlightMode::Loiter)
                .expect("loiter");
            armed = true;
        }
        highest_m = highest_m.max(-sim.truth().pos_ned_m.z);
    }
    // Then it never leaves the ground (a hold asks for no take-off; before, it rose 0.84 m)
    assert!(armed && sim.autopilot().armed());
    assert!(highest_m < 0.05, "rose {highest_m} m");
    // And a take-off command from there still climbs
    sim.autopilot_mut().takeoff(Some(10.0)).expect("takes off");
    while sim.time().as_secs_f64() < 55.0 && sim.step().is_none() {}
    assert!(
        -sim.truth().pos_ned_m.z > 5.0,
        "{:?}",
        sim.truth().pos_ned_m
    );
}

/// Arms at 3 s, takes off to `alt_m` at 4 s and flies to `until_s`, calling `each` after
/// every step (before that step's arming or take-off command): the simulation at the end.
fn fly_takeoff(
    cfg: SimConfig,
    alt_m: f64,
    until_s: f64,
    mut each: impl FnMut(&mut Simulation),
) -> Simulation {
    let mut sim = Simulation::new(cfg).unwrap();
    let (mut armed, mut commanded) = (false, false);
    while sim.time().as_secs_f64() < until_s && sim.step().is_none() {
        each(&mut sim);
        let t = sim.time().as_secs_f64();
        if !armed && t >= 3.0 {
            sim.autopilot_mut().arm(false).expect("arms");
            armed = true;
        }
        if !commanded && t >= 4.0 {
            sim.autopilot_mut().takeoff(Some(alt_m)).expect("takes off");
            commanded = true;
        }
    }
    sim
}

/// [`fly_takeoff`] to 25 s: the truth's highest and final altitude (m) and the estimate's
/// height error on the ground just before arming (m).
fn takeoff_to(cfg: SimConfig, alt_m: f64) -> (f64, f64, f64) {
    let mut ground_err_m = f64::NAN;
    let mut highest_m: f64 = 0.0;
    let sim = fly_takeoff(cfg, alt_m, 25.0, |sim| {
        if !sim.autopilot().armed() {
            ground_err_m = sim.autopilot().estimate().pos_ned_m.z - sim.truth().pos_ned_m.z;
        }
        highest_m = highest_m.max(-sim.truth().pos_ned_m.z);
    });
    (highest_m, -sim.truth().pos_ned_m.z, ground_err_m)
}

#[test]
fn a_gps_altitude_wrong_from_the_first_fix_does_not_move_the_height() {
    // Given a GPS that reads 10 m too high from the start (a fault injected before take-off,
    // or the receiver's slow error at its worst), against the same flight without it
    // When the vehicle arms on the ground and takes off to 2.5 m
    let (highest_m, final_m, ground_err_m) = takeoff_to(with_height_offset(-10.0, 0.0), 2.5);
    let (free_highest_m, free_final_m, free_ground_err_m) = takeoff_to(load("no_fault.toml"), 2.5);
    // Then the height starts from the baro and the GPS's offset goes into its bias (EKF2's
    // baro height reference): the estimate on the ground and the flight are those without
    // the fault (before, the estimate sat 3.9 m up, above the take-off altitude, and the
    // vehicle stayed on the ground for 120 s of a mission)
    assert!(
        (ground_err_m - free_ground_err_m).abs() < 0.3,
        "estimate {ground_err_m} m off on the ground, {free_ground_err_m} m without the fault"
    );
    assert!(
        (highest_m - free_highest_m).abs() < 0.5 && (final_m - free_final_m).abs() < 0.5,
        "climbed to {highest_m} m, holds at {final_m} m; without the fault {free_highest_m} \
         and {free_final_m} m"
    );
}

/// Takes off to 20 m (armed at 3 s, take-off at 4 s) and hovers to `until_s`, calling `act`
/// after each step: the estimate's height error (m, down) at the end, and when GPS height
/// was last fused (s).
fn hover_height(cfg: SimConfig, until_s: f64, act: impl FnMut(&mut Simulation)) -> (f64, f64) {
    let sim = fly_takeoff(cfg, 20.0, until_s, act);
    assert!(
        -sim.truth().pos_ned_m.z > 15.0,
        "{:?}",
        sim.truth().pos_ned_m
    );
    let last_hgt_s = sim
        .autopilot()
        .gps_status()
        .last_hgt_fused
        .map_or(f64::NAN, |t| t.as_secs_f64());
    (
        sim.autopilot().estimate().pos_ned_m.z - sim.truth().pos_ned_m.z,
        last_hgt_s,
    )
}

fn hover_height_err_m(cfg: SimConfig, until_s: f64, act: impl FnMut(&mut Simulation)) -> f64 {
    hover_height(cfg, until_s, act).0
}

fn with_height_offset(down_m: f64, onset_s: f64) -> SimConfig {
    let mut cfg = load("no_fault.toml");
    cfg.faults = vec![GpsFault::Offset {
        onset_s,
        north_m: 0.0,
        east_m: 0.0,
        down_m,
    }];
    cfg
}

#[test]
fn a_gps_altitude_step_in_flight_goes_into_the_bias_not_the_height() {
    // Given a hover at 20 m whose GPS altitude steps 13 or 17 m up at 20 s (inside the height
    // filter's 5 SD gate, outside the bias's 3 SD one), on seeds 1-20
    let mut worst: (f64, u64, f64) = (0.0, 0, 0.0);
    for seed in 1..=20u64 {
        let mut base = load("no_fault.toml");
        base.seed = seed;
        let free = hover_height_err_m(base.clone(), 50.0, |_| {});
        for down_m in [-13.0, -17.0] {
            let mut cfg = with_height_offset(down_m, 20.0);
            cfg.seed = seed;
            let step = hover_height_err_m(cfg, 50.0, |_| {});
            if (step - free).abs() > worst.0 {
                worst = ((step - free).abs(), seed, down_m);
            }
        }
    }
    // When 30 s have passed, then the height is that of the flight without the step: a bias
    // refusing every fix for 5 s restarts from the fix (before, the height filter's wider
    // gate kept taking the fixes, the restart never came, and the height stayed 2.3-3.6 m off
    // for minutes: 3.05 m on seed 3 with the 17 m step)
    assert!(
        worst.0 < 0.5,
        "{:.2} m from the step-free flight (seed {}, step {} m)",
        worst.0,
        worst.1,
        worst.2
    );
}

#[test]
fn gps_height_fusion_restarts_with_a_new_bias() {
    // Given a hover whose GPS height fusion is turned off (EKF2_GPS_CTRL 7 -> 5) from 30 to
    // 60 s, while the GPS altitude steps 12 m up at 40 s
    let toggle = |sim: &mut Simulation| {
        let t = sim.time().as_secs_f64();
        sim.autopilot_mut().params.ekf.gps_ctrl = if (30.0..60.0).contains(&t) { 5 } else { 7 };
    };
    let free = hover_height_err_m(load("no_fault.toml"), 61.0, toggle);
    let (step, last_hgt_s) = hover_height(with_height_offset(-12.0, 40.0), 61.0, toggle);
    assert!(last_hgt_s > 60.5, "GPS height last fused at {last_hgt_s} s");
    // When it is turned back on, then it starts from a new bias, as EKF2's restart does: a
    // second later the height is that of the flight without the step (0.000 m apart; with
    // the old bias kept, 0.37 m apart and back within 0.1 m only after 10 s)
    assert!(
        (step - free).abs() < 0.15,
        "height error {step} m, {free} m without the step"
    );
}

#[test]
fn a_gps_altitude_step_the_bias_takes_is_absorbed_in_seconds() {
    // Given a hover at 20 m whose GPS altitude steps 10 m up at 20 s (inside the bias's gate:
    // it takes the fixes, at first with the small variance it had settled to), on seeds 1-20
    let mut worst: (f64, u64) = (0.0, 0);
    for seed in 1..=20u64 {
        let mut base = load("no_fault.toml");
        base.seed = seed;
        let free = hover_height_err_m(base.clone(), 28.0, |_| {});
        let mut cfg = with_height_offset(-10.0, 20.0);
        cfg.seed = seed;
        let step = hover_height_err_m(cfg, 28.0, |_| {});
        if (step - free).abs() > worst.0 {
            worst = ((step - free).abs(), seed);
        }
    }
    // When 8 s have passed, then the height is within 1.3 m of the step-free flight's: the
    // bias's process noise is boosted while its innovations show the offset (PX4's offset
    // detection; measured 0.80 m at worst, 2.08 m without the boost)
    assert!(
        worst.0 < 1.3,
        "{:.2} m from the step-free flight (seed {})",
        worst.0,
        worst.1
    );
}
