//! `rcaapf detect --truth-csv FILE` (the GPS monitor over a flight log) and `rcaapf bench detect`
//! (detection delay per fault kind and magnitude, false alarms per hour, on the SITL's sensor
//! models).
//!
//! Files are read here; the monitor ([`crate::detect::monitor::GpsMonitor`]) sees plain values.
//! Only sensed quantities reach it: IMU, baro, GPS, RSS, and the autopilot's attitude estimate (what
//! a companion gets in MAVLink ATTITUDE); never the truth.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use nalgebra::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::headless::HeadlessPilot;
use rcaapf_sim::runner::{SimConfig, Simulation};
use rcaapf_sim::scenario::Scenario;

use crate::detect::monitor::{GpsMonitor, MonitorParams};
use crate::detect::stats::cusum_delay_limit_samples;
use crate::detect::Alarm;
use crate::localize::nav::{GpsFix, ImuInput, NavInit, NavParams};
use crate::localize::{solve, Estimator, Gbs, RssEpoch, RssReading, SolveParams};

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
) -> anyhow::Result<FlightReport> {
    let nav_params = nav_params_for(&config);
    let gbs: Vec<Gbs> = config.world.gbs.clone();
    let radio = config.radio.clone();
    let mut sim =
        Simulation::new(config).map_err(|e| anyhow::anyhow!("simulator configuration: {}", e.0))?;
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

/// Reads a scenario file (TOML) and its plan, relative to the scenario's folder.
///
/// # Errors
/// An unreadable or invalid file, named.
pub fn load_scenario(path: &Path) -> anyhow::Result<SimConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the scenario", path.display()))?;
    let scenario =
        Scenario::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    scenario
        .to_config(|plan| {
            std::fs::read_to_string(dir.join(plan)).map_err(|e| format!("{plan}: {e}"))
        })
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Arguments of `rcaapf bench detect`.
#[derive(clap::Args, Debug)]
pub struct BenchDetectArgs {
    /// Scenario whose world, mission and sensor models the flights use (its faults are replaced).
    #[arg(long, default_value = "mission_plans/default.toml")]
    pub scenario: PathBuf,
    /// Flights per fault kind and magnitude.
    #[arg(long, default_value_t = 20)]
    pub flights: usize,
    /// Hours of fault-free flight for the false-alarm rate.
    #[arg(long, default_value_t = 10.0)]
    pub hours: f64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Entry point of `rcaapf bench detect`.
///
/// # Errors
/// An unreadable scenario, or a failure to write stdout.
pub fn bench(args: BenchDetectArgs) -> anyhow::Result<ExitCode> {
    let base = load_scenario(&args.scenario)?;
    let onset = 60.0;
    let cases: Vec<(&str, GpsFault)> = vec![
        (
            "offset 20 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 0.0,
                east_m: 20.0,
                down_m: 0.0,
            },
        ),
        (
            "offset 5 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 5.0,
                east_m: 0.0,
                down_m: 0.0,
            },
        ),
        (
            "offset 2 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 2.0,
                east_m: 0.0,
                down_m: 0.0,
            },
        ),
        ("freeze", GpsFault::Freeze { onset_s: onset }),
        (
            "drift 1 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.0,
                east_m_s: 1.0,
                down_m_s: 0.0,
            },
        ),
        (
            "drift 0.5 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.0,
                east_m_s: 0.5,
                down_m_s: 0.0,
            },
        ),
        (
            "drift 0.2 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.2,
                east_m_s: 0.0,
                down_m_s: 0.0,
            },
        ),
        (
            "delay 5 s",
            GpsFault::Delay {
                onset_s: onset,
                delay_s: 5.0,
            },
        ),
        ("dropout", GpsFault::Dropout { onset_s: onset }),
        (
            "noise 5 m",
            GpsFault::Noise {
                onset_s: onset,
                sigma_m: 5.0,
            },
        ),
    ];
    let params = MonitorParams::default();
    let mut out = std::io::stdout().lock();
    writeln!(out, "# rcaapf bench detect: scenario {}, {} flights per row, fault onset {onset} s, seeds from {}", args.scenario.display(), args.flights, args.seed)?;
    writeln!(out, "| fault | detected | median delay s | p95 delay s | max delay s | first alarm kinds | median onset error s |")?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    for (name, fault) in &cases {
        let results: Vec<anyhow::Result<FlightReport>> = (0..args.flights as u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = args.seed + i;
                c.faults = vec![fault.clone()];
                monitor_flight(c, params, true, onset + 60.0)
            })
            .collect();
        let mut delays = Vec::new();
        let mut onset_err = Vec::new();
        let mut kinds: Vec<&str> = Vec::new();
        let mut early = 0;
        for r in results {
            let r = r?;
            match r.alarms.first() {
                Some(a) if a.t_detect_s >= onset => {
                    delays.push(a.t_detect_s - onset);
                    onset_err.push(a.t_onset_est_s - onset);
                    if !kinds.contains(&a.kind.name()) {
                        kinds.push(a.kind.name());
                    }
                }
                Some(_) => early += 1,
                None => {}
            }
        }
        delays.sort_by(f64::total_cmp);
        onset_err.sort_by(f64::total_cmp);
        let detected = format!(
            "{}/{}{}",
            delays.len(),
            args.flights,
            if early > 0 {
                format!(" ({early} early)")
            } else {
                String::new()
            }
        );
        writeln!(
            out,
            "| {name} | {detected} | {:.2} | {:.2} | {:.2} | {} | {:.2} |",
            percentile(&delays, 0.5),
            percentile(&delays, 0.95),
            delays.last().copied().unwrap_or(f64::NAN),
            kinds.join(", "),
            percentile(&onset_err, 0.5),
        )?;
    }
    // Fault-free hours.
    let mut total_s = 0.0;
    let mut false_alarms = Vec::new();
    let mut seed = args.seed + 10_000;
    while total_s < args.hours * 3600.0 {
        let batch: Vec<anyhow::Result<FlightReport>> = (0..8u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = seed + i;
                c.faults.clear();
                monitor_flight(c, params, false, f64::INFINITY)
            })
            .collect();
        seed += 8;
        for r in batch {
            let r = r?;
            total_s += r.monitored_s;
            false_alarms.extend(r.alarms.iter().map(|a| (r.end_s, *a)));
        }
    }
    let hours = total_s / 3600.0;
    writeln!(out)?;
    writeln!(
        out,
        "# fault-free: {hours:.1} h monitored over {} flights, {} false alarms ({:.3} per hour)",
        seed - args.seed - 10_000,
        false_alarms.len(),
        false_alarms.len() as f64 / hours.max(1e-9)
    )?;
    for (_, a) in false_alarms.iter().take(10) {
        writeln!(
            out,
            "#   false alarm: {} at {:.2} s, statistic {:.1} > {:.1}",
            a.kind.name(),
            a.t_detect_s,
            a.statistic,
            a.threshold
        )?;
    }
    // The CUSUM limit beside the measurements: ln(ARL)/KL fixes for the 20 m offset in the
    // innovation's sigma, and for a 1 sigma shift.
    let arl = 3600.0 * 10.0;
    writeln!(
        out,
        "# CUSUM limit ln(ARL)/KL at 10 Hz, ARL = 1 h: e/sigma = 1: {:.2} s, 2: {:.2} s, 5: {:.2} s; paper: 10.45-16.32 s",
        cusum_delay_limit_samples(1.0, 1.0, arl) / 10.0,
        cusum_delay_limit_samples(2.0, 1.0, arl) / 10.0,
        cusum_delay_limit_samples(5.0, 1.0, arl) / 10.0
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `rcaapf detect`.
#[derive(clap::Args, Debug)]
pub struct DetectArgs {
    /// Truth CSV of `rcaapf sim --headless --truth-csv` (only its sensed columns are read).
    #[arg(long, conflicts_with = "tlog", required_unless_present = "tlog")]
    pub truth_csv: Option<PathBuf>,
    /// A MAVLink .tlog (`rcaapf sim --tlog`, `rcaapf fly`'s flight.tlog, or any ground
    /// station's), replayed through the companion's monitor: the vehicle's GPS_RAW_INT,
    /// HIGHRES_IMU, ATTITUDE_QUATERNION, HOME_POSITION and RCAAPF_GBS / RCAAPF_RSS frames.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// Scenario the log was flown in (GBS sites for the RSS columns, sensor models). Without it
    /// the RSS columns are ignored and default sensor models assumed.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
}

/// Splits a .tlog into its frames: each record is an 8-byte big-endian timestamp (µs) and one
/// MAVLink frame, whose length its header gives.
///
/// # Errors
/// A record that is not a MAVLink frame or runs past the end, with its byte offset.
pub fn tlog_frames(bytes: &[u8]) -> Result<Vec<&[u8]>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let f = bytes
            .get(i + 8..)
            .filter(|f| !f.is_empty())
            .ok_or_else(|| format!("offset {i}: truncated record"))?;
        let len = match f[0] {
            0xFD if f.len() >= 3 => 12 + f[1] as usize + if f[2] & 1 != 0 { 13 } else { 0 },
            0xFE if f.len() >= 2 => 8 + f[1] as usize,
            b => {
                return Err(format!(
                    "offset {}: 0x{b:02X} is not the start of a MAVLink frame",
                    i + 8
                ))
            }
        };
        let frame = f
            .get(..len)
            .ok_or_else(|| format!("offset {}: frame runs past the end", i + 8))?;
        out.push(frame);
        i += 8 + len;
    }
    Ok(out)
}

/// `rcaapf detect --tlog`: alarms of the companion's GPS monitor over a recorded flight, as
/// JSON lines, one per alarm (the monitor latches one per kind; it rewinds on the first).
fn run_tlog(path: &Path) -> anyhow::Result<ExitCode> {
    use crate::companion::{Companion, CompanionConfig, Event};
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let frames = tlog_frames(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut comp = Companion::new(CompanionConfig {
        recovery: false,
        detect_only: true,
        ..CompanionConfig::default()
    });
    for f in frames {
        comp.handle_datagram(f);
        comp.poll();
        while comp.poll_transmit().is_some() {}
        for ev in comp.drain_events() {
            if let Event::FaultDetected { alarm, .. } | Event::Alarm { alarm, .. } = ev.event {
                let mut o = serde_json::Map::new();
                o.insert("kind".into(), alarm.kind.into());
                o.insert("t_detect_s".into(), alarm.detect_s.into());
                o.insert("t_onset_est_s".into(), alarm.onset_s.into());
                o.insert("statistic".into(), alarm.statistic.into());
                println!("{}", serde_json::Value::Object(o));
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Sensed columns the detector needs.
const NEEDED: [&str; 12] = [
    "t_s",
    "gps_north_m",
    "gps_east_m",
    "gps_down_m",
    "gps_valid",
    "imu_ax_m_s2",
    "imu_ay_m_s2",
    "imu_az_m_s2",
    "imu_p_rad_s",
    "imu_q_rad_s",
    "imu_r_rad_s",
    "baro_alt_m",
];

/// Attitude from the gyro, levelled by the accelerometer at start and corrected by a Mahony term
/// against the GPS-derived acceleration while GPS is trusted, used when the log carries no
/// `est_roll_rad,est_pitch_rad,est_yaw_rad` columns. Heading starts at zero: the
/// `initial_yaw_rad` of the default scenarios. On a 10 Hz log (one IMU sample per row) this is
/// too coarse: the IMU-based tests then false-alarm during take-off (see README).
struct GyroAttitude {
    q: UnitQuaternion<f64>,
    init: bool,
}

impl GyroAttitude {
    fn update(
        &mut self,
        accel_b: &Vector3<f64>,
        gyro_b: &Vector3<f64>,
        acc_ref_ned: &Vector3<f64>,
        dt: f64,
    ) {
        if !self.init {
            let f = accel_b;
            let roll = (-f.y).atan2(-f.z);
            let pitch = f.x.atan2((f.y * f.y + f.z * f.z).sqrt());
            self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
            self.init = true;
            return;
        }
        let f_exp = self.q.inverse()
            * (acc_ref_ned - Vector3::new(0.0, 0.0, crate::localize::nav::GRAVITY_M_S2));
        let corr = if accel_b.norm() > 1.0 {
            accel_b.normalize().cross(&f_exp.normalize()) * 0.5
        } else {
            Vector3::zeros()
        };
        self.q *= UnitQuaternion::from_scaled_axis((gyro_b + corr) * dt);
    }
}

/// Entry point of `rcaapf detect`: prints one JSON object per alarm.
///
/// # Errors
/// An unreadable or malformed CSV (missing column, unparsable number), named with its line.
pub fn run(args: DetectArgs) -> anyhow::Result<ExitCode> {
    if let Some(t) = &args.tlog {
        return run_tlog(t);
    }
    let Some(file) = args.truth_csv.as_ref() else {
        bail!("give --truth-csv FILE or --tlog FILE");
    };
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("{}: cannot read the truth CSV", file.display()))?;
    let (config, gbs) = match &args.scenario {
        Some(p) => {
            let c = load_scenario(p)?;
            let g: Vec<Gbs> = c.world.gbs.clone();
            (Some(c), g)
        }
        None => (None, Vec::new()),
    };
    let nav_params = config.as_ref().map(nav_params_for).unwrap_or_default();
    let mut lines = text.lines().enumerate();
    let Some((_, header)) = lines.next() else {
        bail!("{}: empty file (expected a header line)", file.display());
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut idx = HashMap::new();
    for name in NEEDED {
        let Some(i) = cols.iter().position(|c| *c == name) else {
            bail!("{}: line 1: missing column `{name}`", file.display());
        };
        idx.insert(name, i);
    }
    let rss_cols: Vec<(u8, usize)> = gbs
        .iter()
        .filter_map(|g| {
            cols.iter()
                .position(|c| *c == format!("rss_gbs{}_dbm", g.id))
                .map(|i| (g.id, i))
        })
        .collect();
    let est_att_cols = match (
        cols.iter().position(|c| *c == "est_roll_rad"),
        cols.iter().position(|c| *c == "est_pitch_rad"),
        cols.iter().position(|c| *c == "est_yaw_rad"),
    ) {
        (Some(a), Some(b), Some(c)) => Some((a, b, c)),
        _ => None,
    };
    // Without the autopilot's attitude the tilt error of our own gyro integration reaches
    // degrees, far beyond the velocity-step test's model (g times it is the reference error it
    // allows for): that test is off then.
    let mut params = MonitorParams::default();
    params.enabled.velocity_step = est_att_cols.is_some();
    let mut monitor: Option<GpsMonitor> = None;
    let mut att = GyroAttitude {
        q: UnitQuaternion::identity(),
        init: false,
    };
    let mut prev_t: Option<f64> = None;
    let mut prev_gps: Option<Vector3<f64>> = None;
    let mut prev_gps_vel: Option<(f64, Vector3<f64>)> = None;
    let mut acc_ref = Vector3::zeros();
    let mut last_baro = f64::NAN;
    let mut out = std::io::stdout().lock();
    for (n, line) in lines {
        let lineno = n + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let num = |name: &str| -> anyhow::Result<Option<f64>> {
            let i = idx[name];
            let Some(s) = fields.get(i) else {
                bail!("{}: line {lineno}: missing field `{name}`", file.display());
            };
            let s = s.trim();
            if s.is_empty() {
                return Ok(None);
            }
            s.parse::<f64>().map(Some).map_err(|_| {
                anyhow::anyhow!(
                    "{}: line {lineno}: field `{name}`: not a number: {s:?}",
                    file.display()
                )
            })
        };
        let Some(t) = num("t_s")? else {
            bail!("{}: line {lineno}: field `t_s`: empty", file.display());
        };
        let dt = prev_t.map(|p| t - p).unwrap_or(0.0);
        if dt < 0.0 {
            bail!(
                "{}: line {lineno}: field `t_s`: time goes backwards ({t} after {})",
                file.display(),
                t - dt
            );
        }
        prev_t = Some(t);
        let v3 = |a: &str, b: &str, c: &str| -> anyhow::Result<Option<Vector3<f64>>> {
            Ok(match (num(a)?, num(b)?, num(c)?) {
                (Some(x), Some(y), Some(z)) => Some(Vector3::new(x, y, z)),
                _ => None,
            })
        };
        let accel = v3("imu_ax_m_s2", "imu_ay_m_s2", "imu_az_m_s2")?;
        let gyro = v3("imu_p_rad_s", "imu_q_rad_s", "imu_r_rad_s")?;
        let gps = v3("gps_north_m", "gps_east_m", "gps_down_m")?;
        let gps_valid = num("gps_valid")?.unwrap_or(0.0) > 0.5;
        let (Some(accel), Some(gyro)) = (accel, gyro) else {
            continue;
        };
        // The autopilot's attitude estimate when the log has it (MAVLink ATTITUDE), else our own.
        let est_att = match est_att_cols {
            Some((a, b, c)) => {
                let g = |i: usize| fields.get(i).and_then(|s| s.trim().parse::<f64>().ok());
                match (g(a), g(b), g(c)) {
                    (Some(r), Some(p), Some(y)) => Some(UnitQuaternion::from_euler_angles(r, p, y)),
                    _ => None,
                }
            }
            None => None,
        };
        match est_att {
            Some(q) => att.q = q,
            None => att.update(&accel, &gyro, &acc_ref, dt),
        }
        // A new fix is a row whose GPS values differ from the previous row's (the log repeats the
        // last fix between fixes); a frozen fix therefore shows as "no new fix" and is caught by
        // the dropout timeout, or by the freeze test when the log rate equals the fix rate.
        let new_fix = match (gps, gps_valid) {
            (Some(p), true) => prev_gps != Some(p),
            _ => false,
        };
        let Some(m) = monitor.as_mut() else {
            if let (true, Some(p)) = (new_fix && dt > 0.0, gps) {
                let init = NavInit {
                    t_s: t,
                    pos_ned_m: p,
                    pos_sigma_m: 3.0,
                    vel_ned_m_s: Vector3::zeros(),
                    vel_sigma_m_s: 1.0,
                };
                monitor = Some(GpsMonitor::new(
                    params,
                    nav_params.clone(),
                    gbs.clone(),
                    init,
                ));
                prev_gps = Some(p);
            }
            continue;
        };
        let mut alarms = m.on_imu(ImuInput {
            t_s: t,
            dt_s: dt,
            accel_b_m_s2: accel,
            gyro_b_rad_s: gyro,
            q_nb: att.q,
        });
        if let Some(b) = num("baro_alt_m")? {
            if b != last_baro {
                last_baro = b;
                m.on_baro(t, b);
            }
        }
        let readings: Vec<(u8, f64)> = rss_cols
            .iter()
            .filter_map(|(id, i)| {
                fields
                    .get(*i)
                    .and_then(|s| s.trim().parse::<f64>().ok())
                    .map(|v| (*id, v))
            })
            .collect();
        if !readings.is_empty() {
            m.on_rss(t, readings);
        }
        if new_fix {
            if let Some(p) = gps {
                let vel = match (
                    cols.iter().position(|c| *c == "gps_vn_m_s"),
                    cols.iter().position(|c| *c == "gps_ve_m_s"),
                    cols.iter().position(|c| *c == "gps_vd_m_s"),
                ) {
                    (Some(a), Some(b), Some(c)) => {
                        let g = |i: usize| fields.get(i).and_then(|s| s.trim().parse::<f64>().ok());
                        match (g(a), g(b), g(c)) {
                            (Some(x), Some(y), Some(z)) => Some(Vector3::new(x, y, z)),
                            _ => None,
                        }
                    }
                    _ => None,
                };
                if let (Some(v), Some((tp, vp))) = (vel, prev_gps_vel) {
                    if t - tp > 1e-3 && m.gps_trusted() {
                        let a = (v - vp) / (t - tp);
                        acc_ref += (a - acc_ref) * 0.3;
                    }
                }
                if let Some(v) = vel {
                    prev_gps_vel = Some((t, v));
                }
                alarms.extend(m.on_gps(GpsFix {
                    t_s: t,
                    pos_ned_m: p,
                    vel_ned_m_s: vel,
                }));
                prev_gps = Some(p);
            }
        }
        for a in alarms {
            serde_json::to_writer(
                &mut out,
                &serde_json::json!({
                    "kind": a.kind.name(),
                    "t_detect_s": a.t_detect_s,
                    "t_onset_est_s": a.t_onset_est_s,
                    "statistic": a.statistic,
                    "threshold": a.threshold,
                }),
            )?;
            writeln!(out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
