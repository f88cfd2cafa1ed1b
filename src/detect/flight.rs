//! The GPS monitor over simulated flights: a scenario file loaded into a simulator
//! configuration, the filter's parameters matched to its sensor models, and a headless flight
//! whose sensor streams the monitor sees (never the truth).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use rcaapf_sim::headless::HeadlessPilot;
use rcaapf_sim::runner::{ConfigError, SimConfig, Simulation};

use super::monitor::{GpsMonitor, MonitorParams};
use super::Alarm;
use crate::localize::nav::{GpsFix, ImuInput, NavInit, NavParams};
use crate::localize::{solve, Estimator, Gbs, RssEpoch, RssReading, SolveParams};
use crate::scenario::ScenarioFileError;

/// Why a flight could not be monitored.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The simulator refused the configuration (the value named).
    #[error("simulator configuration: {}", .0 .0)]
    Config(ConfigError),
}

/// Navigation-filter parameters matched to a simulator configuration's sensor models (what a
/// user would copy from the receiver's and the radio's data sheets).
pub fn nav_params_for(config: &SimConfig) -> NavParams {
    NavParams {
        gps_gm_sigma_h_m: config.gps.sigma_h_m.max(0.05),
        gps_gm_sigma_v_m: config.gps.sigma_v_m.max(0.05),
        gps_gm_tau_s: config.gps.tau_s.max(1.0),
        gps_white_m: config.gps.white_m.max(0.05),
        gps_vel_sigma_m_s: config.gps.vel_sigma_m_s.max(0.02),
        gps_latency_s: config.gps.latency_s,
        baro_noise_m: config.baro.noise_m.max(0.05),
        baro_drift_m: config.baro.drift_m.max(0.05),
        baro_drift_tau_s: config.baro.drift_tau_s.max(1.0),
        rss_shadow_sigma_db: config.radio.sigma_los_db.max(0.1),
        rss_corr_dist_m: config.radio.corr_dist_m,
        ..NavParams::default()
    }
}

/// Shadowing standard deviation of a reading under the LOS/NLOS mixture of the paper's eq. (1):
/// LOS with probability `P_LOS` (sigma_LOS), else NLOS (sigma_NLOS and `nlos_extra_db` more loss),
/// `sigma^2 = P sigma_L^2 + (1 - P)(sigma_N^2 + L^2) - ((1 - P) L)^2`, at the filter's position.
pub fn mixture_sigma_db(
    radio: &rcaapf_sim::sensors::RadioParams,
    g: &Gbs,
    pos_ned_m: &Vector3<f64>,
) -> f64 {
    let rel = pos_ned_m - g.pos_ned_m;
    let p_los = if radio.los_model {
        rcaapf_sim::sensors::radio::los_probability(
            radio.los_a,
            radio.los_b,
            -rel.z,
            rel.xy().norm(),
        )
    } else {
        1.0
    };
    let l = radio.nlos_extra_db;
    let var = p_los * radio.sigma_los_db.powi(2)
        + (1.0 - p_los) * (radio.sigma_nlos_db.powi(2) + l * l)
        - ((1.0 - p_los) * l).powi(2);
    var.max(0.25).sqrt()
}

/// What one monitored flight produced.
#[derive(Debug, Clone)]
pub struct FlightReport {
    /// Every alarm, in order.
    pub alarms: Vec<Alarm>,
    /// Simulated time monitored (armed tests), s.
    pub monitored_s: f64,
    /// Flight end time, s.
    pub end_s: f64,
}

/// Flies `config` headless (scripted pilot, the mission of the config) and runs the GPS monitor
/// on its sensor streams, with an ML snapshot RSS fix every `rss_fix_period_s`. Stops at
/// `stop_after_first_alarm` or when the run ends.
pub fn monitor_flight(
    config: SimConfig,
    params: MonitorParams,
    stop_after_first_alarm: bool,
    max_s: f64,
) -> Result<FlightReport, FlightError> {
    let nav_params = nav_params_for(&config);
    let gbs: Vec<Gbs> = config.world.gbs.clone();
    let radio = config.radio.clone();
    let mut sim = Simulation::new(config).map_err(FlightError::Config)?;
    let mut pilot = HeadlessPilot::new();
    let mut monitor: Option<GpsMonitor> = None;
    let mut alarms = Vec::new();
    let mut last_imu_t = None;
    let mut last_baro_t = None;
    let mut last_fix_s = -1e9;
    let mut latest_rss: HashMap<u8, f64> = HashMap::new();
    let mut first_monitored = None;
    let solve_params = SolveParams::default();
    loop {
        if sim.step().is_some() {
            break;
        }
        pilot.update(&mut sim);
        let t = sim.time().as_secs_f64();
        if t > max_s {
            break;
        }
        if monitor.is_none() {
            // Start on the first fix once the autopilot's attitude is initialised.
            if let (Some(fix), true) = (sim.new_gps(), sim.autopilot().estimate().hpos_valid) {
                let init = NavInit {
                    t_s: t,
                    pos_ned_m: fix.pos_ned_m,
                    pos_sigma_m: 3.0,
                    vel_ned_m_s: fix.vel_ned_m_s,
                    vel_sigma_m_s: 0.5,
                };
                monitor = Some(GpsMonitor::new(
                    params,
                    nav_params.clone(),
                    gbs.clone(),
                    init,
                ));
                first_monitored = Some(t + params.warmup_s);
            }
            continue;
        }
        let Some(m) = monitor.as_mut() else { continue };
        let mut new_alarms = Vec::new();
        if let Some(imu) = sim.last_imu() {
            if last_imu_t != Some(imu.time) {
                last_imu_t = Some(imu.time);
                let q: UnitQuaternion<f64> = sim.autopilot().estimate().q_nb;
                new_alarms.extend(m.on_imu(ImuInput {
                    t_s: imu.time.as_secs_f64(),
                    dt_s: imu.dt_s,
                    accel_b_m_s2: imu.accel_b_m_s2,
                    gyro_b_rad_s: imu.gyro_b_rad_s,
                    q_nb: q,
                }));
            }
        }
        if let Some(b) = sim.last_baro() {
            if last_baro_t != Some(b.time) {
                last_baro_t = Some(b.time);
                m.on_baro(b.time.as_secs_f64(), b.alt_m);
            }
        }
        if !sim.new_rss().is_empty() {
            let readings: Vec<(u8, f64)> = sim
                .new_rss()
                .iter()
                .map(|r| (r.gbs_id, r.rss_dbm))
                .collect();
            for (id, v) in &readings {
                latest_rss.insert(*id, *v);
            }
            m.on_rss(t, readings);
        }
        if let Some(fix) = sim.new_gps() {
            new_alarms.extend(m.on_gps(GpsFix {
                t_s: t,
                pos_ned_m: fix.pos_ned_m,
                vel_ned_m_s: Some(fix.vel_ned_m_s),
            }));
            last_fix_s = t;
        }
        // One ML snapshot per second from the latest readings at the filter's altitude.
        if gbs.len() >= 3 && (t - last_fix_s).abs() < 1e-9 && (t * 10.0).round() as i64 % 10 == 0 {
            let pos = m.nav().pos_ned_m();
            let readings: Vec<RssReading> = gbs
                .iter()
                .filter_map(|g| {
                    latest_rss.get(&g.id).map(|v| RssReading {
                        gbs: *g,
                        rss_dbm: *v,
                        sigma_db: mixture_sigma_db(&radio, g, &pos),
                    })
                })
                .collect();
            let epoch = RssEpoch {
                readings,
                uav_down_m: pos.z,
            };
            if let Ok(fix) = solve(&epoch, Estimator::Ml, &solve_params) {
                new_alarms.extend(m.on_rss_fix(t, &fix));
            }
        }
        if !new_alarms.is_empty() {
            alarms.extend(new_alarms);
            if stop_after_first_alarm {
                break;
            }
        }
    }
    let end_s = sim.time().as_secs_f64();
    let monitored_s = first_monitored
        .map(|t0| (end_s - t0).max(0.0))
        .unwrap_or(0.0);
    Ok(FlightReport {
        alarms,
        monitored_s,
        end_s,
    })
}

/// Reads a scenario file (TOML) and its plan, relative to the scenario's folder
/// ([`crate::scenario::load`]).
///
/// # Errors
/// An unreadable or invalid file, named.
pub fn load_scenario(path: &Path) -> Result<SimConfig, ScenarioFileError> {
    crate::scenario::load(Some(path)).map(|(_, cfg)| cfg)
}
