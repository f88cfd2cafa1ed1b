//! The companion: the RCA-APF resilience loop as an onboard process speaking MAVLink to the
//! autopilot, sans-IO. Datagrams in ([`Companion::handle_datagram`]), frames out
//! ([`Companion::poll_transmit`]), [`Companion::poll`] after each batch. Its clock is the
//! vehicle's: the latest timestamp it has received (HIGHRES_IMU, SYSTEM_TIME), never the wall.
//!
//! Phases: `Connecting -> Syncing -> Nominal (-> Suspect) -> FaultConfirmed -> Recovering ->
//! Resumed -> Landed`, or `Failed`. In order:
//! 1. Syncing: streams requested (IMU and attitude at 100 Hz, GPS at 10 Hz), home, mission and
//!    geofence downloaded with the mission protocol, GBS sites learnt from `RCAAPF_GBS`, the
//!    vehicle's stated drag read (`EKF2_BCOEF_X`, `EKF2_MCOEF`).
//! 2. Nominal: the GPS monitor of [`crate::detect::monitor`] tests every fix against the
//!    IMU-propagated navigation filter, and the air-data test ([`crate::detect::air_data`])
//!    tests its velocity against the drag airspeed of the recovery filter (a strapdown INS with
//!    drag fusion, run beside it on the same inputs); RSS readings and baro are fused all along.
//!    A dropout is given a grace, except a second one (an intermittent receiver).
//! 3. FaultConfirmed: the first alarm rewinds the recovery filter to before the onset and
//!    distrusts GPS (after a dropout, returning fixes that agree are fused again).
//! 4. Recovering: `EKF2_EV_CTRL` = 5 (position and velocity) and `EKF2_GPS_CTRL` = 0 (PARAM_SET, confirmed by echo);
//!    the RSS/IMU estimate streams as ODOMETRY; AUTO.LOITER; the robust planner plans from the
//!    estimate to the mission's goal around the fence inflated by 3 sigma; the new mission is
//!    uploaded (the old one stays if that fails).
//! 5. Resumed: MISSION_START; replans when the uncertainty grows or the vehicle drifts from
//!    the plan.
//!
//! Every transition goes out as STATUSTEXT with the prefix [`STATUS_PREFIX`] and into the
//! event log ([`Companion::drain_events`]).

pub mod config;
pub mod link;

use std::collections::{BTreeMap, VecDeque};

use mavlink::dialects::common::{self as c, MavMessage as M};
use mavlink::MessageData;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::{units, GeoPoint, LocalFrame};
use rcaapf_mav::world::Obstacle;

use crate::detect::air_data::{WindStep, WindStepParams};
use crate::detect::monitor::{GpsMonitor, MonitorParams};
use crate::detect::Alarm;
use crate::localize::nav::{
    DragParams, GpsFix, ImuInput, InsParams, LosMixture, NavFilter, NavInit, NavInput, NavParams,
    Rewindable,
};
use crate::localize::rss::PathLoss;
use crate::localize::Gbs;
use crate::plan::robust::RobustPlanner;
use crate::plan::world::{Area, Inflation, World};
use crate::plan::{Outcome as PlanOutcome, Planner};
use link::{e, Download, Outbox, PendingCommand, PendingParam, Progress, Upload};

/// Every STATUSTEXT of the companion starts with this, so scripts can parse them:
/// `RCAAPF: <event> key=value ...`.
pub const STATUS_PREFIX: &str = "RCAAPF:";
/// MAV_COMP_ID_ONBOARD_COMPUTER.
pub const COMPONENT_ID: u8 = 191;

/// The vehicle parameters that state its drag: PX4's ballistic coefficient (kg/m^2) and rotor
/// momentum drag coefficient (1/s).
const BCOEF_PARAM: &str = "EKF2_BCOEF_X";
const MCOEF_PARAM: &str = "EKF2_MCOEF";
/// Returning fixes gated out this long after a dropout take-over are reset to (s).
const READMIT_RESET_S: f64 = 1.0;
/// The longest an RSS epoch waits for the GPS fix it is fused beside (sim µs): 0.1 s is
/// 0.5 m of flight at 5 m/s, 0.1 dB at 50 m from a GBS against its 2 dB of shadowing.
const RSS_HOLD_US: u64 = 100_000;
/// How often a flown plan's clearance is checked against the grown sigma (sim µs).
const CLEARANCE_CHECK_US: u64 = 200_000;
/// How many times the companion asks for it.
const BCOEF_TRIES: u8 = 3;
/// ISA sea-level air density, kg/m^3.
const AIR_DENSITY_KG_M3: f64 = 1.225;

/// The quadratic drag coefficient `k` (1/m, drag acceleration `k v^2`) of a ballistic
/// coefficient `BCOEF` (kg/m^2, drag acceleration `0.5 rho v^2 / BCOEF`): `k = rho / (2 BCOEF)`.
pub fn drag_k_per_m(bcoef_kg_m2: f64) -> f64 {
    AIR_DENSITY_KG_M3 / (2.0 * bcoef_kg_m2)
}

/// Settings.
#[derive(Debug, Clone)]
pub struct CompanionConfig {
    /// Act on a fault (switch the source, replan); false: detect and report only.
    pub recovery: bool,
    /// ODOMETRY rate while recovering (Hz). Default 30.
    pub odometry_hz: f64,
    /// Obstacles are inflated by this many standard deviations of the position estimate.
    /// Default 3.
    pub inflation_sigma: f64,
    /// Vehicle radius for planning (m). Default 0.5.
    pub vehicle_radius_m: f64,
    /// Requested IMU / attitude stream rate (Hz). Default 100: HIGHRES_IMU carries the mean over
    /// its interval, and measured on fig12_no_fault and no_fault (12 draws of four kinds) 100 Hz
    /// flew as well as 250 Hz at 1.5x the missions per second.
    pub imu_rate_hz: f64,
    pub monitor: MonitorParams,
    /// The monitor's filter: the detectors' residuals come from it. Default: the autopilot's
    /// attitude, the eq. (1) LOS/NLOS mixture.
    pub nav: NavParams,
    /// The filter that navigates after the fault, when different from the monitor's: fed the
    /// same inputs from the start, rewound to before the onset on the alarm. Default: the
    /// strapdown INS ([`NavParams::ins`]) with the LOS/NLOS mixture; None navigates on the
    /// monitor's filter.
    pub recovery_nav: Option<NavParams>,
    /// The air-data check of GPS velocity ([`crate::detect::air_data`]), run on the recovery
    /// filter's drag airspeed. Default on.
    pub air_data: Option<WindStepParams>,
    /// Gusts learnt before the fault: when the air-data test's apparent wind shows gusts of at
    /// least this standard deviation (m/s, [`WindStep::gust_sigma_m_s`]), the recovery filter
    /// raises its gust states to that spread at the take-over (at most 3 m/s,
    /// [`NavFilter::set_gusts`]; the drag's own adaptive noise may have raised them already);
    /// in calm air it stays without. Default 0.3; None: never.
    /// Measured on `windy_no_fault` (40 draws per kind, 250 Hz): with it 5-10 % of the permanent
    /// kinds home and 22.5-50 % collisions, intermittent 82.5 % home; without it 0-5 %,
    /// 42.5-67.5 % and 37.5 %. Calm campaigns read 0.01-0.02 m/s and never take it.
    pub learn_gusts_min_m_s: Option<f64>,
    /// Relative uncertainty of the vehicle's stated drag (`EKF2_BCOEF_X`) as the recovery
    /// filter's prior on its drag coefficient (it is refined in flight while GPS aids).
    /// Default 0.15.
    pub bcoef_rel_sigma: f64,
    /// Replan when the position sigma has grown by this factor since the last plan. Default 1.5.
    pub replan_sigma_growth: f64,
    /// During the recovery, fly gently: (`MPC_XY_CRUISE` m/s, `MPC_TILTMAX_AIR` deg,
    /// `MPC_ACC_HOR` m/s^2). None (default) keeps the autopilot's; e.g. (3, 20, 2).
    pub gentle_flight: Option<(f32, f32, f32)>,
    /// A dropout (no fix) is acted on only if the fix stays away this long (s); a fix that
    /// returns sooner restarts the monitor. Default 4 (under PX4's 5 s `EKF2_NOAID_TOUT`);
    /// 0 acts at once. Measured (default scenario, 40 intermittent draws): recovery on every
    /// gap succeeded in 1 of 40, the autopilot alone in 29 of 40.
    pub dropout_grace_s: f64,
    /// A second dropout within this long (s) of the last one's end is an intermittent receiver:
    /// acted on at once, without the grace (the autopilot's own filter is left to bridge gap
    /// after gap otherwise). Default 120; 0: every gap gets the grace.
    pub intermittent_window_s: f64,
    /// After a dropout take-over, fixes that return and agree with the recovery filter (NIS
    /// under `readmit_gate_sd`^2 per row) are fused again: a receiver that lost the sky, not
    /// one that lies. Default Some(3); None: never.
    pub readmit_gate_sd: Option<f64>,
    /// Fly the recovery at the heading of the fault (waypoint param4). Default true.
    pub hold_heading: bool,
    /// Descend along the recovery route to this altitude above home at the goal (m), so the
    /// landing there is short; None flies at the mission's altitude. Default 15.
    pub approach_alt_m: Option<f64>,
    /// During the recovery, descend faster: (`MPC_Z_VEL_MAX_DN`, `MPC_LAND_SPEED`), m/s.
    /// Default (3, 1.2): touchdown well under the 3 m/s a landing gear takes. None keeps the
    /// autopilot's.
    pub fast_descent: Option<(f32, f32)>,
    /// Test and fuse GPS fixes with their horizontal velocity too (from GPS_RAW_INT speed and
    /// course). Default true.
    pub gps_velocity: bool,
    /// Monitor only (replaying a log): no mission or fence download, no recovery; monitoring
    /// starts once home and the GBS sites are known. Default false.
    pub detect_only: bool,
}

impl Default for CompanionConfig {
    fn default() -> Self {
        Self {
            recovery: true,
            odometry_hz: 30.0,
            inflation_sigma: 3.0,
            vehicle_radius_m: 0.5,
            imu_rate_hz: 100.0,
            monitor: MonitorParams::default(),
            // The LOS/NLOS mixture of eq. (1) with the urban constants the radio survey gives
            // (the SITL's defaults): measured on default, fault_freeze, fault_dropout and
            // dense_gbs, it halves the navigation RMSE after a fault (109/122/133/45 m with every
            // link taken as LOS, 54/52/52/30 m with the mixture). Skipping the links likelier
            // NLOS than 0.3 or 0.5 instead was worse (167-195 m).
            nav: NavParams {
                los_mixture: Some(LosMixture::default()),
                ..NavParams::default()
            },
            recovery_nav: Some(NavParams {
                los_mixture: Some(LosMixture::default()),
                ins: Some(InsParams::default()),
                // With its own attitude the filter needs far less than the 0.3 that covers the
                // autopilot's attitude error, but more than the SITL accelerometer's 0.002: the
                // tilt/bias split a hover cannot observe shows at every yaw change. Measured on
                // the default scenario (as the monitor's filter): 0.01-0.03 diverged at the
                // first yaw change, 0.05 held.
                accel_noise_m_s2_sqrt_hz: 0.05,
                drag: Some(DragParams::default()),
                ..NavParams::default()
            }),
            bcoef_rel_sigma: 0.15,
            air_data: Some(WindStepParams::default()),
            learn_gusts_min_m_s: Some(0.3),
            replan_sigma_growth: 1.5,
            hold_heading: true,
            dropout_grace_s: 4.0,
            intermittent_window_s: 120.0,
            readmit_gate_sd: Some(3.0),
            approach_alt_m: Some(15.0),
            fast_descent: Some((3.0, 1.2)),
            gps_velocity: true,
            // Measured on fig12_no_fault (10 draws each of offset, freeze, delay): with the
            // INS, flying the recovery at the autopilot's own 5 m/s beat (3, 20, 2): success
            // 10/0/20 % against 0/0/0 %, collisions 0/30/30 % against 30/40/10 %.
            gentle_flight: None,
            detect_only: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Connecting,
    Syncing,
    Nominal,
    /// The autopilot's own EKF rejects GPS while the companion's tests have not fired.
    Suspect,
    FaultConfirmed,
    Recovering,
    Resumed,
    Landed,
    Failed,
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Event {
    /// Vehicle time (s).
    pub t_s: f64,
    pub event: &'static str,
    pub phase: Phase,
    #[serde(flatten)]
    pub detail: serde_json::Map<String, serde_json::Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    SwitchSource,
    Hold,
    Plan,
    Upload,
    Start,
    Flying,
}

#[derive(Clone)]
enum Nav {
    Monitor(Box<GpsMonitor>),
    /// After a restart mid-recovery: a GPS-free filter started from the autopilot's estimate.
    Filter(Box<NavFilter>),
}

impl Nav {
    fn filter(&self) -> &NavFilter {
        match self {
            Nav::Monitor(m) => m.nav(),
            Nav::Filter(f) => f,
        }
    }
}

/// The goal of the mission: the last position item (NE, m; altitude above home, m) and
/// whether the mission lands there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Goal {
    ne_m: Vector2<f64>,
    alt_m: f64,
    land: bool,
}

#[derive(Clone)]
pub struct Companion {
    pub cfg: CompanionConfig,
    out: Outbox,
    now_us: u64,
    phase: Phase,
    home: Option<GeoPoint>,
    frame: Option<LocalFrame>,
    mission: Option<Vec<c::MISSION_ITEM_INT_DATA>>,
    fence: Option<Vec<c::MISSION_ITEM_INT_DATA>>,
    gbs: BTreeMap<u8, dialect::RCAAPF_GBS_DATA>,
    gbs_count: Option<u8>,
    nav: Option<Nav>,
    /// The navigation filter for the recovery ([`CompanionConfig::recovery_nav`]), run beside
    /// the monitor's from the start and rewound to before the onset on the alarm.
    recovery_nav: Option<Box<Rewindable>>,
    /// A dropout alarm waiting out its grace: the alarm and when it came (s).
    gps_gap: Option<(Alarm, f64)>,
    /// The air-data test ([`CompanionConfig::air_data`]).
    wind_step: Option<WindStep>,
    /// When the last dropout within the grace ended (s).
    last_gap_end_s: Option<f64>,
    /// GPS fixes fused again after a dropout take-over ([`CompanionConfig::readmit_gate_sd`]).
    gps_readmitted: u64,
    /// Since when returning fixes have been gated out after a dropout take-over (s), and how
    /// many.
    readmit_rejected: Option<(f64, usize)>,
    last_zupt_s: f64,
    q: Option<UnitQuaternion<f64>>,
    last_imu_us: Option<u64>,
    last_baro_alt: Option<f64>,
    last_gps_us: Option<u64>,
    rss_batch: Option<(u64, Vec<(u8, f64)>)>,
    vehicle_seen: bool,
    armed: bool,
    landed_state: u8,
    was_flying: bool,
    gps_health: bool,
    vehicle_pos_ned: Option<Vector3<f64>>,
    vehicle_vel_ned: Option<Vector3<f64>>,
    setup_queue: VecDeque<(u16, [f32; 7])>,
    setup: Option<PendingCommand>,
    gps_ctrl_read: Option<i32>,
    read_sent_us: Option<u64>,
    /// The vehicle's `EKF2_BCOEF_X` (kg/m^2), for the recovery filter's drag model; asked
    /// [`BCOEF_TRIES`] times (a vehicle without it leaves the filter to learn the drag).
    bcoef_kg_m2: Option<f64>,
    /// The vehicle's `EKF2_MCOEF` (1/s), likewise.
    mcoef_per_s: Option<f64>,
    bcoef_tries: u8,
    download: Option<Download>,
    upload: Option<Upload>,
    /// Parameter writes still to make, in order: (name, INT32 value or REAL32 value).
    param_queue: VecDeque<(&'static str, Result<i32, f32>)>,
    params: Option<PendingParam>,
    command: Option<PendingCommand>,
    step: Option<Step>,
    alarm: Option<Alarm>,
    next_odom_us: u64,
    next_hb_us: u64,
    plan_ne: Vec<Vector2<f64>>,
    plan_sigma_m: f64,
    last_plan_us: u64,
    /// When the plan's clearance was last checked against the grown sigma (sim µs).
    last_clearance_check_us: u64,
    events: Vec<Event>,
    rejoined: bool,
    /// Heading to keep during the recovery (deg).
    hold_yaw_deg: Option<f64>,
}

fn detail(pairs: &[(&str, serde_json::Value)]) -> serde_json::Map<String, serde_json::Value> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

impl Companion {
    pub fn new(cfg: CompanionConfig) -> Self {
        let wind_step = cfg.air_data.map(WindStep::new);
        Self {
            cfg,
            out: Outbox::new(1, COMPONENT_ID),
            now_us: 0,
            phase: Phase::Connecting,
            home: None,
            frame: None,
            mission: None,
            fence: None,
            gbs: BTreeMap::new(),
            gbs_count: None,
            nav: None,
            q: None,
            last_imu_us: None,
            last_baro_alt: None,
            last_gps_us: None,
            rss_batch: None,
            vehicle_seen: false,
            armed: false,
            landed_state: 1,
            was_flying: false,
            gps_health: true,
            vehicle_pos_ned: None,
            vehicle_vel_ned: None,
            setup_queue: VecDeque::new(),
            setup: None,
            gps_ctrl_read: None,
            bcoef_kg_m2: None,
            mcoef_per_s: None,
            bcoef_tries: 0,
            read_sent_us: None,
            download: None,
            upload: None,
            param_queue: VecDeque::new(),
            params: None,
            command: None,
            step: None,
            alarm: None,
            recovery_nav: None,
            gps_gap: None,
            last_gap_end_s: None,
            wind_step,
            gps_readmitted: 0,
            readmit_rejected: None,
            last_zupt_s: f64::NEG_INFINITY,
            next_odom_us: 0,
            next_hb_us: 0,
            plan_ne: Vec::new(),
            plan_sigma_m: 0.0,
            last_plan_us: 0,
            last_clearance_check_us: 0,
            events: Vec::new(),
            rejoined: false,
            hold_yaw_deg: None,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn time_s(&self) -> f64 {
        self.now_us as f64 * 1e-6
    }
    pub fn alarm(&self) -> Option<&Alarm> {
        self.alarm.as_ref()
    }
    /// Switches the recovery on or off, as `CompanionConfig::recovery` does, while no alarm has
    /// reached the companion yet (the setting matters only from the first alarm on: the
    /// dropout grace, the take-over); `false`, and nothing changed, after one.
    pub fn set_recovery_before_alarm(&mut self, on: bool) -> bool {
        if self.alarm.is_some() || self.gps_gap.is_some() || self.last_gap_end_s.is_some() {
            return false;
        }
        self.cfg.recovery = on;
        true
    }
    /// The companion's position estimate (NED, m) and its horizontal sigma (m).
    pub fn estimate(&self) -> Option<(Vector3<f64>, f64)> {
        let f = self.nav.as_ref()?.filter();
        let p = f.pos_cov_m2();
        Some((
            f.pos_ned_m(),
            (0.5 * (p[(0, 0)] + p[(1, 1)])).max(0.0).sqrt(),
        ))
    }
    /// The companion's navigation filter, once monitoring.
    pub fn nav_filter(&self) -> Option<&NavFilter> {
        Some(self.nav.as_ref()?.filter())
    }
    /// The recovery filter while it runs beside the monitor's (before the alarm); after the
    /// alarm it is [`Companion::nav_filter`].
    pub fn recovery_filter(&self) -> Option<&NavFilter> {
        match (&self.recovery_nav, &self.nav) {
            (Some(r), _) => Some(&r.filter),
            (None, Some(Nav::Filter(f))) => Some(f),
            _ => None,
        }
    }
    /// The current plan's waypoints (NE, m).
    pub fn plan(&self) -> &[Vector2<f64>] {
        &self.plan_ne
    }
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.out.pop()
    }
    pub fn drain_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    fn set_phase(&mut self, p: Phase) {
        self.phase = p;
    }

    fn emit(&mut self, event: &'static str, pairs: &[(&str, serde_json::Value)]) {
        let d = detail(pairs);
        let mut text = format!("{STATUS_PREFIX} {event}");
        for (k, v) in &d {
            let s = match v {
                serde_json::Value::Number(n) => n
                    .as_f64()
                    .map(|x| format!("{x:.2}"))
                    .unwrap_or_else(|| n.to_string()),
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            text.push_str(&format!(" {k}={s}"));
        }
        let sev = if matches!(event, "fault_detected" | "failed") {
            c::MavSeverity::MAV_SEVERITY_CRITICAL
        } else {
            c::MavSeverity::MAV_SEVERITY_NOTICE
        };
        let chunk_id = (self.events.len() as u16).wrapping_add(1).max(1);
        for msg in codec::statustext(sev, &text, chunk_id) {
            self.out.send(msg);
        }
        self.events.push(Event {
            t_s: self.time_s(),
            event,
            phase: self.phase,
            detail: d,
        });
    }

    // ----- input -------------------------------------------------------------------------

    /// The message ids the companion acts on ([`Companion::on_message`], the pending
    /// operations of `link.rs`, [`Companion::on_project_message`]); every other frame on the
    /// link (the vehicle's other telemetry, forwarded traffic) is stepped over unparsed.
    fn reads(message_id: u32) -> bool {
        matches!(
            message_id,
            c::HEARTBEAT_DATA::ID
                | c::SYS_STATUS_DATA::ID
                | c::SYSTEM_TIME_DATA::ID
                | c::PARAM_VALUE_DATA::ID
                | c::GPS_RAW_INT_DATA::ID
                | c::LOCAL_POSITION_NED_DATA::ID
                | c::MISSION_COUNT_DATA::ID
                | c::MISSION_ITEM_INT_DATA::ID
                | c::MISSION_REQUEST_INT_DATA::ID
                | c::MISSION_ACK_DATA::ID
                | c::MISSION_ITEM_REACHED_DATA::ID
                | c::ATTITUDE_QUATERNION_DATA::ID
                | c::HIGHRES_IMU_DATA::ID
                | c::COMMAND_ACK_DATA::ID
                | c::HOME_POSITION_DATA::ID
                | c::EXTENDED_SYS_STATE_DATA::ID
                | dialect::RCAAPF_GBS_DATA::ID
                | dialect::RCAAPF_RSS_DATA::ID
        )
    }

    pub fn handle_datagram(&mut self, bytes: &[u8]) {
        // Each message is handled as it is decoded (decoding reads only `bytes`), with no
        // list of frames or copy of their payloads per datagram; malformed frames are
        // dropped, as before.
        codec::visit_datagram_where(
            bytes,
            Self::reads,
            |header, _, message| {
                if (header.system_id, header.component_id) != (1, 1) {
                    return;
                }
                match &message {
                    Ok(AnyMessage::Common(m)) => self.on_message(m),
                    Ok(AnyMessage::Rcaapf(m)) => self.on_project_message(m),
                    Err(_) => {}
                }
            },
            |_| {},
        );
    }

    fn advance_time(&mut self, t_us: u64) {
        self.now_us = self.now_us.max(t_us);
    }

    fn on_project_message(&mut self, m: &dialect::MavMessage) {
        match m {
            dialect::MavMessage::RCAAPF_GBS(g) => {
                self.gbs_count = Some(g.count);
                self.gbs.insert(g.gbs_id, g.clone());
            }
            dialect::MavMessage::RCAAPF_RSS(r) => {
                self.advance_time(r.time_usec);
                match self.rss_batch.as_mut() {
                    Some((t, v)) if *t == r.time_usec => v.push((r.gbs_id, r.rss_dbm as f64)),
                    _ => {
                        self.flush_rss();
                        // Room for one reading per GBS (the batch is an epoch's readings).
                        let mut readings =
                            Vec::with_capacity(self.gbs_count.map_or(1, usize::from).max(1));
                        readings.push((r.gbs_id, r.rss_dbm as f64));
                        self.rss_batch = Some((r.time_usec, readings));
                    }
                }
            }
        }
    }

    fn flush_rss(&mut self) {
        let Some((t, readings)) = self.rss_batch.take() else {
            return;
        };
        let t_s = t as f64 * 1e-6;
        if let Some(r) = self.recovery_nav.as_mut() {
            r.push(NavInput::Rss {
                t_s,
                readings: readings.clone(),
            });
        }
        match self.nav.as_mut() {
            Some(Nav::Monitor(m)) => m.on_rss(t_s, readings),
            Some(Nav::Filter(f)) => {
                f.fuse_rss(&readings);
            }
            None => {}
        }
    }

    fn on_message(&mut self, m: &M) {
        // Pending operations see every message first.
        if let Some(p) = self.setup.as_mut() {
            if !matches!(p.on_message(m), Progress::Pending) {
                self.setup = None;
                self.next_setup();
            }
        }
        if let Some(p) = self.params.as_mut() {
            if p.on_message(m) == Progress::Done(()) {
                let name = p.name.clone();
                self.params = None;
                self.next_param();
                self.on_param_confirmed(&name);
            }
        }
        if let Some(cmd) = self.command.as_mut() {
            match cmd.on_message(m) {
                Progress::Done(_) => {
                    let c = cmd.command;
                    self.command = None;
                    self.on_command_done(c);
                }
                Progress::Failed(why) => {
                    self.command = None;
                    self.emit("command_failed", &[("reason", why.into())]);
                }
                Progress::Pending => {}
            }
        }
        if let Some(d) = self.download.as_mut() {
            let now = self.now_us;
            match d.on_message(&mut self.out, now, m) {
                Progress::Done(items) => {
                    let t = d.mission_type;
                    self.download = None;
                    self.on_download(t, items);
                }
                Progress::Failed(why) => {
                    self.download = None;
                    self.emit("download_failed", &[("reason", why.into())]);
                }
                Progress::Pending => {}
            }
        }
        if let Some(u) = self.upload.as_mut() {
            let now = self.now_us;
            match u.on_message(&mut self.out, now, m) {
                Progress::Done(()) => {
                    self.upload = None;
                    self.emit(
                        "upload_done",
                        &[("waypoints", (self.plan_ne.len().saturating_sub(1)).into())],
                    );
                    self.step = Some(Step::Start);
                    self.command = Some(PendingCommand::start(&mut self.out, now, 300, [0.0; 7]));
                }
                Progress::Failed(why) => {
                    self.upload = None;
                    self.emit("upload_failed", &[("reason", why.into())]);
                    self.step = Some(Step::Plan); // try again with a fresh plan
                }
                Progress::Pending => {}
            }
        }
        match m {
            M::HEARTBEAT(h) => {
                self.armed = h.base_mode.bits() & 128 != 0;
                if !self.vehicle_seen {
                    self.vehicle_seen = true;
                    self.start_sync();
                }
            }
            M::SYSTEM_TIME(t) => self.advance_time(t.time_boot_ms as u64 * 1000),
            M::HOME_POSITION(h) if self.home.is_none() => {
                let home = GeoPoint::new(
                    units::e7_to_deg(h.latitude),
                    units::e7_to_deg(h.longitude),
                    h.altitude as f64 * 1e-3,
                );
                self.home = Some(home);
                self.frame = Some(LocalFrame::new(home));
            }
            M::ATTITUDE_QUATERNION(a) => {
                self.q = Some(UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
                    a.q1 as f64,
                    a.q2 as f64,
                    a.q3 as f64,
                    a.q4 as f64,
                )));
            }
            M::EXTENDED_SYS_STATE(s) => {
                self.landed_state = s.landed_state as u8;
                if self.landed_state == 2 {
                    self.was_flying = true;
                }
            }
            M::SYS_STATUS(s) => {
                let healthy = s.onboard_control_sensors_health.bits() & 32 != 0;
                if self.phase == Phase::Nominal && !healthy && self.gps_health {
                    self.set_phase(Phase::Suspect);
                    self.emit(
                        "suspect",
                        &[("reason", "autopilot reports GPS unhealthy".into())],
                    );
                } else if self.phase == Phase::Suspect && healthy {
                    self.set_phase(Phase::Nominal);
                }
                self.gps_health = healthy;
            }
            M::LOCAL_POSITION_NED(p) => {
                self.vehicle_pos_ned = Some(Vector3::new(p.x as f64, p.y as f64, p.z as f64));
                self.vehicle_vel_ned = Some(Vector3::new(p.vx as f64, p.vy as f64, p.vz as f64));
            }
            M::PARAM_VALUE(v) => {
                let name = String::from_utf8_lossy(v.param_id.as_ref())
                    .trim_end_matches('\0')
                    .to_string();
                if name == "EKF2_GPS_CTRL" && self.gps_ctrl_read.is_none() {
                    self.gps_ctrl_read = Some(v.param_value.to_bits() as i32);
                }
                // The vehicle's stated drag: the recovery filter's prior while GPS still aids it.
                let value = v.param_value as f64;
                let fresh = match name.as_str() {
                    BCOEF_PARAM => self.bcoef_kg_m2.is_none(),
                    MCOEF_PARAM => self.mcoef_per_s.is_none(),
                    _ => false,
                };
                if fresh && value.is_finite() && value > 0.0 {
                    let sigma = self.cfg.bcoef_rel_sigma;
                    let filter = self
                        .recovery_nav
                        .as_mut()
                        .filter(|r| r.gps_trusted)
                        .map(|r| &mut r.filter);
                    if name == BCOEF_PARAM {
                        self.bcoef_kg_m2 = Some(value);
                        if let Some(f) = filter {
                            f.set_drag_coefficient(drag_k_per_m(value), sigma);
                        }
                    } else {
                        self.mcoef_per_s = Some(value);
                        if let Some(f) = filter {
                            f.set_rotor_drag(value, sigma);
                        }
                    }
                }
            }
            M::MISSION_ITEM_REACHED(r) => {
                if matches!(self.phase, Phase::Resumed) {
                    self.emit("item_reached", &[("seq", r.seq.into())]);
                }
            }
            M::HIGHRES_IMU(i) => self.on_imu(i),
            M::GPS_RAW_INT(g) => {
                self.on_gps(g);
                // The radio's readings of the same epoch right after the fix: the filters
                // propagate their covariance once for both.
                self.flush_rss();
            }
            _ => {}
        }
    }

    /// The vehicle's stated drag (`EKF2_BCOEF_X`, `EKF2_MCOEF`, as far as read) as `f`'s prior.
    fn apply_vehicle_drag(&self, f: &mut NavFilter) {
        let sigma = self.cfg.bcoef_rel_sigma;
        if let Some(b) = self.bcoef_kg_m2 {
            f.set_drag_coefficient(drag_k_per_m(b), sigma);
        }
        if let Some(m) = self.mcoef_per_s {
            f.set_rotor_drag(m, sigma);
        }
    }

    fn send_bcoef_read(&mut self) {
        self.bcoef_tries = self.bcoef_tries.saturating_add(1);
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: BCOEF_PARAM.into(),
            }));
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: MCOEF_PARAM.into(),
            }));
    }

    fn next_setup(&mut self) {
        if let Some((cmd, p)) = self.setup_queue.pop_front() {
            self.setup = Some(PendingCommand::start(&mut self.out, self.now_us, cmd, p));
        }
    }

    fn next_param(&mut self) {
        if let Some((name, v)) = self.param_queue.pop_front() {
            self.params = Some(match v {
                Ok(i) => PendingParam::int(&mut self.out, self.now_us, name, i),
                Err(r) => PendingParam::real(&mut self.out, self.now_us, name, r),
            });
        }
    }

    fn start_sync(&mut self) {
        self.set_phase(Phase::Syncing);
        let now = self.now_us;
        let iv = (1e6 / self.cfg.imu_rate_hz).round() as f32;
        let cmds = [
            (511u16, [105.0, iv, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [31.0, iv, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [24.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [32.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (512, [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (512, [52601.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ];
        self.setup_queue.extend(cmds);
        self.next_setup();
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "EKF2_GPS_CTRL".into(),
            }));
        self.send_bcoef_read();
        self.read_sent_us = Some(now);
        if !self.cfg.detect_only {
            self.download = Some(Download::start(&mut self.out, now, 0));
        }
        self.emit("connected", &[]);
    }

    fn on_download(&mut self, mission_type: u8, items: Vec<c::MISSION_ITEM_INT_DATA>) {
        let now = self.now_us;
        match mission_type {
            0 => {
                self.emit("mission_downloaded", &[("items", items.len().into())]);
                self.mission = Some(items);
                self.download = Some(Download::start(&mut self.out, now, 1));
            }
            _ => {
                self.emit("fence_downloaded", &[("items", items.len().into())]);
                self.fence = Some(items);
            }
        }
    }

    fn synced(&self) -> bool {
        if self.cfg.detect_only {
            return self.home.is_some()
                && self.gbs_count.is_some_and(|n| self.gbs.len() >= n as usize);
        }
        self.home.is_some()
            && self.mission.is_some()
            && self.fence.is_some()
            && self.gbs_count.is_some_and(|n| self.gbs.len() >= n as usize)
            && self.gps_ctrl_read.is_some()
    }

    fn gbs_list(&self) -> Vec<Gbs> {
        self.gbs
            .values()
            .map(|g| Gbs {
                id: g.gbs_id,
                pos_ned_m: Vector3::new(g.north_m as f64, g.east_m as f64, -(g.up_m as f64)),
                path_loss: PathLoss {
                    p0_dbm: g.p0_dbm as f64,
                    alpha: g.alpha as f64,
                },
            })
            .collect()
    }

    fn on_imu(&mut self, i: &c::HIGHRES_IMU_DATA) {
        self.advance_time(i.time_usec);
        let Some(q) = self.q else { return };
        let prev = self.last_imu_us.replace(i.time_usec);
        let Some(prev) = prev else { return };
        if i.time_usec <= prev {
            return;
        }
        // The readings wait for the next GPS fix (at most RSS_HOLD_US; without GPS they go in
        // on their own).
        if self
            .rss_batch
            .as_ref()
            .is_some_and(|(t, _)| i.time_usec.saturating_sub(*t) >= RSS_HOLD_US)
        {
            self.flush_rss();
        }
        let imu = ImuInput {
            t_s: i.time_usec as f64 * 1e-6,
            dt_s: (i.time_usec - prev) as f64 * 1e-6,
            accel_b_m_s2: Vector3::new(i.xacc as f64, i.yacc as f64, i.zacc as f64),
            gyro_b_rad_s: Vector3::new(i.xgyro as f64, i.ygyro as f64, i.zgyro as f64),
            q_nb: q,
        };
        let home_alt = self.home.map(|h| h.alt_m);
        let baro = home_alt.map(|h| i.pressure_alt as f64 - h);
        let baro_new = baro.filter(|b| self.last_baro_alt != Some(*b));
        if baro_new.is_some() {
            self.last_baro_alt = baro_new;
        }
        let mut alarms = Vec::new();
        // The drag is air drag only in the air: MAV_LANDED_STATE_IN_AIR, or TAKEOFF / LANDING
        // clear of the ground (the descent at the goal is flown on it too).
        let clear = self.last_baro_alt.is_some_and(|a| a > 1.0);
        let airborne = self.landed_state == 2 || (matches!(self.landed_state, 3 | 4) && clear);
        match self.nav.as_mut() {
            Some(Nav::Monitor(m)) => {
                alarms = m.on_imu(imu);
                if let Some(b) = baro_new {
                    m.on_baro(imu.t_s, b);
                }
                if let Some(r) = self.recovery_nav.as_mut() {
                    r.filter.set_airborne(airborne);
                    r.push(NavInput::Imu(imu));
                    if let Some(b) = baro_new {
                        r.push(NavInput::Baro {
                            t_s: imu.t_s,
                            alt_m: b,
                        });
                    }
                }
            }
            Some(Nav::Filter(f)) => {
                f.set_airborne(airborne);
                f.predict(&imu);
                if let Some(b) = baro_new {
                    f.fuse_baro(b);
                }
                // Zero-velocity update while resting on the ground (within 0.5 m of home
                // altitude, the IMU still): without it the INS keeps the drift it had at
                // touchdown, the vehicle's EV-fused estimate moves with it, and its land
                // detector never sees it stop.
                let still = imu.gyro_b_rad_s.norm() < 0.05
                    && (imu.accel_b_m_s2.norm() - crate::localize::nav::GRAVITY_M_S2).abs() < 0.3;
                let low = self.last_baro_alt.is_some_and(|a| a < 0.5);
                if still && low && imu.t_s - self.last_zupt_s >= 0.1 {
                    self.last_zupt_s = imu.t_s;
                    f.fuse_velocity_ned(&Vector3::zeros(), 0.05);
                }
            }
            None => {}
        }
        self.on_alarms(alarms);
    }

    fn new_monitor(&self, init: NavInit) -> Nav {
        Nav::Monitor(Box::new(GpsMonitor::new(
            self.cfg.monitor,
            self.cfg.nav.clone(),
            self.gbs_list(),
            init,
        )))
    }

    /// An alarm's fields for the event log and STATUSTEXT.
    fn alarm_fields(a: &Alarm) -> [(&'static str, serde_json::Value); 4] {
        [
            ("kind", a.kind.name().into()),
            ("onset_s", a.t_onset_est_s.into()),
            ("detect_s", a.t_detect_s.into()),
            ("statistic", a.statistic.into()),
        ]
    }

    fn on_gps(&mut self, g: &c::GPS_RAW_INT_DATA) {
        if (g.fix_type as u32) < 3 || self.last_gps_us == Some(g.time_usec) {
            return;
        }
        self.last_gps_us = Some(g.time_usec);
        let Some(frame) = self.frame else { return };
        let pos = frame.to_ned(GeoPoint::new(
            units::e7_to_deg(g.lat),
            units::e7_to_deg(g.lon),
            g.alt as f64 * 1e-3,
        ));
        let t_s = g.time_usec as f64 * 1e-6;
        if self.nav.is_none() {
            if self.synced() && self.q.is_some() && self.gps_ctrl_read != Some(0) {
                let init = NavInit {
                    t_s,
                    pos_ned_m: pos,
                    pos_sigma_m: 3.0,
                    vel_ned_m_s: Vector3::zeros(),
                    vel_sigma_m_s: 1.0,
                };
                self.nav = Some(self.new_monitor(init));
                self.recovery_nav = self.cfg.recovery_nav.clone().map(|p| {
                    let mut f = NavFilter::new(p, self.gbs_list(), init);
                    self.apply_vehicle_drag(&mut f);
                    Box::new(Rewindable::new(f, self.cfg.monitor.history_s, 0.5))
                });
                self.set_phase(Phase::Nominal);
                self.emit("monitoring", &[("gbs", self.gbs.len().into())]);
            }
            return;
        }
        if self.gps_gap.is_some() && self.alarm.is_none() {
            // The fix is back within the grace: a fresh monitor from here (it latched the
            // dropout and stopped trusting GPS), the recovery filter's velocity to start from.
            self.gps_gap = None;
            let vel = self
                .recovery_nav
                .as_ref()
                .map(|r| r.filter.vel_ned_m_s())
                .unwrap_or_else(Vector3::zeros);
            let init = NavInit {
                t_s,
                pos_ned_m: pos,
                pos_sigma_m: 3.0,
                vel_ned_m_s: vel,
                vel_sigma_m_s: 0.5,
            };
            self.nav = Some(self.new_monitor(init));
            self.last_gap_end_s = Some(t_s);
            self.emit("gps_back", &[]);
        }
        if let (Some(Nav::Filter(f)), Some(a), Some(gate)) = (
            self.nav.as_mut(),
            self.alarm.as_ref(),
            self.cfg.readmit_gate_sd,
        ) {
            if a.kind == crate::detect::AlarmKind::Dropout && !self.rejoined {
                let fix = GpsFix {
                    t_s,
                    pos_ned_m: pos,
                    vel_ned_m_s: None,
                };
                let innov = f.gps_innovation(&fix);
                if innov.nis < gate * gate * innov.nu.len() as f64 {
                    f.fuse(&innov);
                    self.readmit_rejected = None;
                    self.gps_readmitted += 1;
                    if self.gps_readmitted == 1 {
                        self.emit("gps_readmitted", &[("nis", innov.nis.into())]);
                    }
                } else {
                    // The receiver only lost the sky: if its fixes keep coming and keep
                    // disagreeing, it is the dead reckoning that drifted (gusts): reset to them,
                    // as EKF2 resets to a GPS it has rejected for EKF2_GPS_RST_TO.
                    let (since, n) = self.readmit_rejected.get_or_insert((t_s, 0));
                    *n += 1;
                    if t_s - *since >= READMIT_RESET_S && *n as f64 >= 5.0 * READMIT_RESET_S {
                        let lat = self.cfg.nav.gps_latency_s;
                        let p_now = pos + f.vel_ned_m_s() * lat;
                        let jump = (p_now.xy() - f.pos_ned_m().xy()).norm();
                        f.reset_horizontal_position(&p_now.xy(), self.cfg.nav.gps_gm_sigma_h_m);
                        self.readmit_rejected = None;
                        self.emit("gps_reset", &[("jump_m", jump.into())]);
                    }
                }
            }
        }
        if let Some(Nav::Monitor(m)) = self.nav.as_mut() {
            // GPS_RAW_INT carries ground speed and course, no vertical speed (NaN: unmeasured).
            let v = g.vel as f64 * 0.01;
            let cog = (g.cog as f64 * 0.01).to_radians();
            let vel = (self.cfg.gps_velocity && g.vel != u16::MAX && g.cog != u16::MAX)
                .then(|| Vector3::new(v * cog.cos(), v * cog.sin(), f64::NAN));
            let fix = GpsFix {
                t_s,
                pos_ned_m: pos,
                vel_ned_m_s: vel,
            };
            if let Some(r) = self.recovery_nav.as_mut() {
                r.push(NavInput::Gps(fix));
            }
            let mut alarms = m.on_gps(fix);
            // The air-data check: GPS velocity (at its measurement time) against the airspeed
            // the recovery filter's drag reading gives.
            if let (Some(v), Some(r), Some(w)) =
                (vel, self.recovery_nav.as_ref(), self.wind_step.as_mut())
            {
                let lat = self.cfg.nav.gps_latency_s;
                // Only in steady cruise: the drag coefficients are learnt there, and a
                // manoeuvre's transients (tilting, the averaging window) are not wind.
                let steady = r.filter.accel_ned_m_s2().xy().norm() < 0.3;
                if let Some(u) = r.filter.drag_airspeed_at(t_s - lat) {
                    if steady && u.xy().norm() > 2.0 {
                        if let Some(a) = w.update(t_s, Vector2::new(v.x - u.x, v.y - u.y)) {
                            alarms.push(a);
                        }
                    }
                }
            }
            self.on_alarms(alarms);
        }
    }

    fn on_alarms(&mut self, alarms: Vec<Alarm>) {
        if alarms.is_empty() {
            return;
        }
        if self.alarm.is_some() {
            // Later alarms (the monitor latches one per kind) are reported, not acted on.
            for a in alarms {
                self.emit("alarm", &Self::alarm_fields(&a));
            }
            return;
        }
        let a = alarms
            .iter()
            .min_by(|x, y| x.t_detect_s.total_cmp(&y.t_detect_s))
            .cloned()
            .unwrap_or_else(|| alarms[0]);
        // A fix that stops coming is not a fix that lies: give it `dropout_grace_s` to come
        // back before taking over (the autopilot dead-reckons a short gap itself).
        if a.kind == crate::detect::AlarmKind::Dropout
            && self.cfg.dropout_grace_s > 0.0
            && self.cfg.recovery
        {
            let intermittent = self.cfg.intermittent_window_s > 0.0
                && self
                    .last_gap_end_s
                    .is_some_and(|t| self.time_s() - t <= self.cfg.intermittent_window_s);
            if !intermittent {
                if self.gps_gap.is_none() {
                    self.emit("gps_gap", &[("detect_s", a.t_detect_s.into())]);
                    self.gps_gap = Some((a, self.time_s()));
                }
                return;
            }
        }
        self.act_on_alarm(a);
    }

    /// The first alarm taken as a permanent fault.
    fn act_on_alarm(&mut self, a: Alarm) {
        self.gps_gap = None;
        self.set_phase(Phase::FaultConfirmed);
        self.emit("fault_detected", &Self::alarm_fields(&a));
        // Navigate on the recovery filter from here on, restarted from before the onset (a
        // log replay keeps the monitor, for the alarms that follow).
        if let Some(mut r) = self.recovery_nav.take().filter(|_| !self.cfg.detect_only) {
            r.rewind_without_gps(a.t_onset_est_s - self.cfg.monitor.rewind_margin_s);
            let gusts = self
                .wind_step
                .as_ref()
                .and_then(WindStep::gust_sigma_m_s)
                .filter(|s| self.cfg.learn_gusts_min_m_s.is_some_and(|m| *s >= m));
            if let Some(sigma) = gusts {
                r.filter.set_gusts(sigma);
                // What the air-data test measured, and what the filter took (capped).
                let applied = r.filter.params().drag.map_or(0.0, |d| d.gust_sigma_m_s);
                self.emit(
                    "gusts",
                    &[
                        ("sigma_m_s", sigma.into()),
                        ("applied_sigma_m_s", applied.into()),
                    ],
                );
            }
            self.nav = Some(Nav::Filter(Box::new(r.filter)));
        }
        self.alarm = Some(a);
        self.hold_yaw_deg = self
            .q
            .filter(|_| self.cfg.hold_heading)
            .map(|q| q.euler_angles().2.to_degrees());
        if self.cfg.recovery {
            self.begin_recovery();
        }
    }

    fn begin_recovery(&mut self) {
        self.set_phase(Phase::Recovering);
        self.step = Some(Step::SwitchSource);
        let now = self.now_us;
        // External position on first, then GPS off, each confirmed before the next.
        // EV horizontal position (bit 0) and velocity (bit 2).
        self.param_queue = VecDeque::from([("EKF2_EV_CTRL", Ok(5)), ("EKF2_GPS_CTRL", Ok(0))]);
        // Fly the recovery gently: every manoeuvre a dead-reckoned vehicle makes is error its
        // estimate has to absorb (measured: 45-degree, 11 m/s chases ran the estimate away).
        if let Some((cruise, tilt, acc)) = self.cfg.gentle_flight {
            self.param_queue.extend([
                ("MPC_XY_CRUISE", Err(cruise)),
                ("MPC_TILTMAX_AIR", Err(tilt)),
                ("MPC_ACC_HOR", Err(acc)),
            ]);
        }
        // Come down quickly at the goal: the descent is time without GPS too (60 m at PX4's
        // 1.5 / 0.7 m/s is 47 s).
        if let Some((down, land)) = self.cfg.fast_descent {
            self.param_queue.extend([
                ("MPC_Z_VEL_MAX_DN", Err(down)),
                ("MPC_LAND_SPEED", Err(land)),
            ]);
        }
        self.params = None;
        self.next_param();
        self.next_odom_us = now;
    }

    fn on_param_confirmed(&mut self, name: &str) {
        if name == "EKF2_GPS_CTRL" && self.step == Some(Step::SwitchSource) {
            self.emit("source_switched", &[("source", "rss_imu".into())]);
            self.step = Some(Step::Hold);
            let now = self.now_us;
            self.command = Some(PendingCommand::start(
                &mut self.out,
                now,
                176,
                [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
            ));
        }
    }

    fn on_command_done(&mut self, cmd: u16) {
        match (self.step, cmd) {
            (Some(Step::Hold), 176) => {
                self.emit("holding", &[]);
                self.step = Some(Step::Plan);
            }
            (Some(Step::Start), 300) => {
                self.step = Some(Step::Flying);
                self.set_phase(Phase::Resumed);
                self.emit("mission_resumed", &[]);
            }
            _ => {}
        }
    }

    // ----- planning ----------------------------------------------------------------------

    fn goal(&self) -> Option<Goal> {
        let frame = self.frame?;
        let home = frame.home();
        let items = self.mission.as_ref()?;
        let mut goal = None;
        let mut alt = 0.0;
        for it in items {
            let cmd = it.command as u32;
            let ne = |it: &c::MISSION_ITEM_INT_DATA| {
                frame
                    .to_ned(GeoPoint::new(
                        units::e7_to_deg(it.x),
                        units::e7_to_deg(it.y),
                        home.alt_m,
                    ))
                    .xy()
            };
            match cmd {
                16 | 19 => {
                    alt = it.z as f64;
                    goal = Some(Goal {
                        ne_m: ne(it),
                        alt_m: alt,
                        land: false,
                    });
                }
                21 => {
                    let p = if it.x == 0 && it.y == 0 {
                        goal.map(|g| g.ne_m)
                    } else {
                        Some(ne(it))
                    };
                    if let Some(p) = p {
                        goal = Some(Goal {
                            ne_m: p,
                            alt_m: alt,
                            land: true,
                        });
                    }
                }
                22 => alt = it.z as f64,
                _ => {}
            }
        }
        goal
    }

    fn obstacles(&self) -> Vec<Obstacle> {
        let (Some(frame), Some(fence)) = (self.frame, self.fence.as_ref()) else {
            return Vec::new();
        };
        let home_alt = frame.home().alt_m;
        let ne = |it: &c::MISSION_ITEM_INT_DATA| {
            frame
                .to_ned(GeoPoint::new(
                    units::e7_to_deg(it.x),
                    units::e7_to_deg(it.y),
                    home_alt,
                ))
                .xy()
        };
        let mut out = Vec::new();
        let mut i = 0;
        while i < fence.len() {
            let it = &fence[i];
            match it.command as u32 {
                5004 => {
                    out.push(Obstacle::Circle {
                        center_ne_m: ne(it),
                        radius_m: it.param1 as f64,
                    });
                    i += 1;
                }
                5002 => {
                    let n = (it.param1 as usize).max(1);
                    let verts: Vec<_> = fence[i..(i + n).min(fence.len())].iter().map(ne).collect();
                    out.push(Obstacle::Polygon {
                        vertices_ne_m: verts,
                    });
                    i += n;
                }
                _ => i += 1,
            }
        }
        out
    }

    fn area(&self, obstacles: &[Obstacle], start: Vector2<f64>, goal: Vector2<f64>) -> Area {
        let mut pts = vec![Vector2::zeros(), start, goal];
        for o in obstacles {
            match o {
                Obstacle::Circle {
                    center_ne_m,
                    radius_m,
                } => {
                    pts.push(center_ne_m + Vector2::repeat(*radius_m));
                    pts.push(center_ne_m - Vector2::repeat(*radius_m));
                }
                Obstacle::Polygon { vertices_ne_m } => pts.extend(vertices_ne_m.iter().copied()),
            }
        }
        let (lo, hi) = rcaapf_mav::world::padded_bounds(&pts, 100.0)
            .unwrap_or((Vector2::zeros(), Vector2::zeros()));
        Area {
            north_min_m: lo.x,
            north_max_m: hi.x,
            east_min_m: lo.y,
            east_max_m: hi.y,
        }
    }

    /// Plans from the estimate to the goal with [`Companion::best_margin`] and records it.
    fn replan(&mut self) -> bool {
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        let t0 = std::time::Instant::now();
        let Some((margin, plan)) = self.best_margin(pos.xy(), sigma) else {
            return false;
        };
        // Wall time of the planner: reported, never used for decisions.
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        self.plan_ne = plan.waypoints.clone();
        self.plan_sigma_m = sigma;
        self.last_plan_us = self.now_us;
        let wps: Vec<serde_json::Value> = plan
            .waypoints
            .iter()
            .map(|w| serde_json::json!([w.x, w.y]))
            .collect();
        self.emit(
            "replan",
            &[
                ("sigma_m", sigma.into()),
                ("inflation_m", (margin + self.cfg.vehicle_radius_m).into()),
                ("waypoints", serde_json::Value::Array(wps)),
                ("compute_ms", ms.into()),
            ],
        );
        true
    }

    /// A robust plan from `start` to the goal with the largest margin up to
    /// `inflation_sigma sigma`: the full margin when a path keeps it, else the largest that
    /// still leaves a path, by bisection (1/64 of the full margin, 8 planner calls).
    fn best_margin(&self, start: Vector2<f64>, sigma: f64) -> Option<(f64, crate::plan::Plan)> {
        let goal = self.goal()?;
        let obstacles = self.obstacles();
        let area = self.area(&obstacles, start, goal.ne_m);
        let planner = RobustPlanner::default();
        let try_margin = |margin: f64| {
            let world = World::new(
                area,
                obstacles.clone(),
                Inflation {
                    vehicle_radius_m: self.cfg.vehicle_radius_m,
                    margin_m: margin,
                },
            )
            .ok()?;
            let plan = planner.plan(&world, start, goal.ne_m).ok()?;
            (plan.outcome == PlanOutcome::Reached).then_some(plan)
        };
        let full = self.cfg.inflation_sigma * sigma;
        try_margin(full).map(|p| (full, p)).or_else(|| {
            let mut best = try_margin(0.0).map(|p| (0.0, p))?;
            let (mut lo, mut hi) = (0.0, full);
            for _ in 0..6 {
                let mid = 0.5 * (lo + hi);
                match try_margin(mid) {
                    Some(p) => {
                        best = (mid, p);
                        lo = mid;
                    }
                    None => hi = mid,
                }
            }
            Some(best)
        })
    }

    fn upload_plan(&mut self) {
        let (Some(frame), Some(goal)) = (self.frame, self.goal()) else {
            return;
        };
        let acc = self.plan_sigma_m.clamp(2.0, 10.0) as f32;
        // Keep the heading the vehicle had at the fault: the accelerometer bias the IMU
        // integration has learnt (as a tilt and a bias in NED) only stays valid while the
        // body does not turn under it.
        let yaw_deg = self.hold_yaw_deg.map(|y| y as f32).unwrap_or(f32::NAN);
        // Descend along the way to the approach altitude (never above the mission's): the
        // landing at the goal is then short, and every second without GPS counts.
        let alt_start = self
            .estimate()
            .map(|(p, _)| -p.z)
            .unwrap_or(goal.alt_m)
            .min(goal.alt_m);
        let seg: Vec<f64> = self
            .plan_ne
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .collect();
        let total: f64 = seg.iter().sum::<f64>().max(1e-6);
        // At most 1 m down per 4 m along: the leg's descent must not be what limits its speed
        // (PX4 slows a leg to keep its vertical speed under MPC_Z_VEL_MAX_DN, 1.5 m/s, against
        // a cruise of 3-5 m/s).
        let alt_end = self
            .cfg
            .approach_alt_m
            .map(|a| a.min(alt_start).max(alt_start - 0.25 * total))
            .unwrap_or(goal.alt_m);
        let mut along = 0.0;
        let mut items: Vec<_> = self
            .plan_ne
            .iter()
            .skip(1)
            .zip(seg.iter())
            .map(|(w, s)| {
                along += s;
                let alt = if self.cfg.approach_alt_m.is_some() {
                    alt_start + (alt_end - alt_start) * (along / total)
                } else {
                    goal.alt_m
                };
                let g = frame.to_geo(Vector3::new(w.x, w.y, 0.0));
                link::waypoint_item(
                    16,
                    g.lat_deg,
                    g.lon_deg,
                    alt as f32,
                    [0.0, acc, 0.0, yaw_deg],
                )
            })
            .collect();
        if goal.land {
            let g = frame.to_geo(Vector3::new(goal.ne_m.x, goal.ne_m.y, 0.0));
            items.push(link::waypoint_item(
                21,
                g.lat_deg,
                g.lon_deg,
                0.0,
                [0.0, 0.0, 0.0, f32::NAN],
            ));
        }
        for (i, it) in items.iter_mut().enumerate() {
            it.seq = i as u16;
        }
        let now = self.now_us;
        self.upload = Some(Upload::start(&mut self.out, now, 0, items));
        self.step = Some(Step::Upload);
    }

    /// The rest of the current plan from the estimate on: the estimate, then the waypoints
    /// after the plan segment nearest to it.
    fn remaining_plan(&self) -> Vec<Vector2<f64>> {
        let Some((pos, _)) = self.estimate() else {
            return Vec::new();
        };
        let p = pos.xy();
        let nearest = self
            .plan_ne
            .windows(2)
            .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        let mut out = vec![p];
        if let Some(i) = nearest {
            out.extend(self.plan_ne.iter().skip(i + 1).copied());
        }
        out
    }

    /// Clearance of the rest of the plan from the fence obstacles (m, vehicle radius taken off,
    /// no margin); `+inf` without a plan or obstacles.
    fn remaining_clearance_m(&self) -> f64 {
        let Some(goal) = self.goal() else {
            return f64::INFINITY;
        };
        let path = self.remaining_plan();
        if path.len() < 2 {
            return f64::INFINITY;
        }
        let obstacles = self.obstacles();
        let area = self.area(&obstacles, path[0], goal.ne_m);
        World::new(
            area,
            obstacles,
            Inflation {
                vehicle_radius_m: self.cfg.vehicle_radius_m,
                margin_m: 0.0,
            },
        )
        .map(|w| w.path_clearance_m(&path))
        .unwrap_or(f64::INFINITY)
    }

    /// Whether the current plan is kept although its margin shrank under the grown sigma: when
    /// the rest of it is still free of the obstacles, a new plan must keep more clearance and
    /// must not be more than 20 % longer. The dead-reckoning error grows with the cube of the
    /// time without GPS, so a detour for margin at today's sigma is paid for with a larger
    /// sigma at its end; and every upload restarts the mission (the vehicle slows to its
    /// first waypoint).
    fn keep_plan(&mut self) -> bool {
        if self.plan_ne.len() < 2 || self.off_plan() {
            return false;
        }
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        let current = self.remaining_clearance_m();
        let Some((margin, plan)) = self.best_margin(pos.xy(), sigma) else {
            return true; // no path at all: the current one is as good as any
        };
        let len = |p: &[Vector2<f64>]| p.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
        let longer = len(&plan.waypoints) > 1.2 * len(&self.remaining_plan());
        if current < 0.0 || (margin > current + 1.0 && !longer) {
            return false;
        }
        self.plan_sigma_m = sigma;
        self.last_plan_us = self.now_us;
        self.emit(
            "plan_kept",
            &[("sigma_m", sigma.into()), ("clearance_m", current.into())],
        );
        true
    }

    fn off_plan(&self) -> bool {
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        if self.plan_ne.len() < 2 {
            return false;
        }
        let p = pos.xy();
        let d = self
            .plan_ne
            .windows(2)
            .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
            .fold(f64::INFINITY, f64::min);
        d > 3.0 * sigma + 10.0
    }

    // ----- clock-driven work -------------------------------------------------------------

    pub fn poll(&mut self) {
        let now = self.now_us;
        if let Some((a, t0)) = self.gps_gap {
            if self.time_s() - t0 >= self.cfg.dropout_grace_s {
                self.act_on_alarm(a);
            }
        }
        if now >= self.next_hb_us {
            self.next_hb_us = now + 1_000_000;
            self.out.send(M::HEARTBEAT(c::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: c::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: c::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: c::MavModeFlag::empty(),
                system_status: c::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
        if !self.vehicle_seen {
            return;
        }
        if let Some(p) = self.setup.as_mut() {
            if let Progress::Failed(_) = p.poll(&mut self.out, now) {
                self.setup = None;
                self.next_setup();
            }
        }
        if self.gps_ctrl_read.is_none()
            && self
                .read_sent_us
                .is_some_and(|t| now.saturating_sub(t) > link::RETRY_US)
        {
            self.out
                .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: 1,
                    target_component: 1,
                    param_id: "EKF2_GPS_CTRL".into(),
                }));
            self.read_sent_us = Some(now);
        }
        if (self.bcoef_kg_m2.is_none() || self.mcoef_per_s.is_none())
            && self.bcoef_tries > 0
            && self.bcoef_tries < BCOEF_TRIES
            && self
                .read_sent_us
                .is_some_and(|t| now.saturating_sub(t) > link::RETRY_US)
        {
            self.send_bcoef_read();
            self.read_sent_us = Some(now);
        }
        if let Some(d) = self.download.as_mut() {
            if let Progress::Failed(why) = d.poll(&mut self.out, now) {
                let t = d.mission_type;
                self.download = Some(Download::start(&mut self.out, now, t));
                let _ = why;
            }
        }
        if let Some(p) = self.params.as_mut() {
            if let Progress::Failed(why) = p.poll(&mut self.out, now) {
                self.params = None;
                self.param_queue.clear();
                self.fail(&why);
            }
        }
        if let Some(cmd) = self.command.as_mut() {
            if let Progress::Failed(why) = cmd.poll(&mut self.out, now) {
                self.command = None;
                self.emit("command_failed", &[("reason", why.into())]);
            }
        }
        if let Some(u) = self.upload.as_mut() {
            if let Progress::Failed(why) = u.poll(&mut self.out, now) {
                self.upload = None;
                self.emit("upload_failed", &[("reason", why.into())]);
                self.step = Some(Step::Plan);
            }
        }
        // Rejoin after a restart: the autopilot is already off GPS.
        if self.nav.is_none() && self.synced() && self.gps_ctrl_read == Some(0) && !self.rejoined {
            if let (Some(p), Some(_)) = (self.vehicle_pos_ned, self.q) {
                // From the vehicle's estimate (the previous instance's, fed to it as EV), on
                // the recovery filter's model (the INS with drag) when there is one; the wind
                // is learnt again from the first airborne drag reading.
                let vel = self
                    .vehicle_vel_ned
                    .filter(|v| v.iter().all(|c| c.is_finite()));
                let init = NavInit {
                    t_s: self.time_s(),
                    pos_ned_m: p,
                    pos_sigma_m: 5.0,
                    vel_ned_m_s: vel.unwrap_or_else(Vector3::zeros),
                    vel_sigma_m_s: if vel.is_some() { 0.5 } else { 2.0 },
                };
                let params = self
                    .cfg
                    .recovery_nav
                    .clone()
                    .unwrap_or_else(|| self.cfg.nav.clone());
                let mut f = NavFilter::new(params, self.gbs_list(), init);
                self.apply_vehicle_drag(&mut f);
                self.nav = Some(Nav::Filter(Box::new(f)));
                self.rejoined = true;
                self.set_phase(Phase::Resumed);
                self.step = Some(Step::Flying);
                self.next_odom_us = now;
                self.emit("rejoined", &[("source", "rss_imu".into())]);
            }
        }
        let recovering = matches!(
            self.step,
            Some(
                Step::SwitchSource
                    | Step::Hold
                    | Step::Plan
                    | Step::Upload
                    | Step::Start
                    | Step::Flying
            )
        );
        if recovering && now >= self.next_odom_us {
            self.next_odom_us = now + (1e6 / self.cfg.odometry_hz) as u64;
            self.send_odometry();
        }
        match self.step {
            Some(Step::Plan) if self.command.is_none() => {
                if self.keep_plan() {
                    self.step = Some(Step::Flying);
                } else if self.replan() {
                    self.upload_plan();
                } else if now.saturating_sub(self.last_plan_us) > 5_000_000 {
                    self.last_plan_us = now;
                    self.emit("no_path", &[]);
                }
            }
            Some(Step::Flying) => {
                // The cheap conditions first: the clearance check builds a world, and this runs
                // on every tick; it runs at CLEARANCE_CHECK_US (it was 7 % of a mission's
                // instructions at the SITL's 500 Hz; the sigma grows over tens of seconds).
                let recent = now.saturating_sub(self.last_plan_us) < 10_000_000;
                if !recent && self.armed && self.landed_state == 2 {
                    let due =
                        now.saturating_sub(self.last_clearance_check_us) >= CLEARANCE_CHECK_US;
                    let growth = self.cfg.replan_sigma_growth * self.plan_sigma_m.max(1.0);
                    let grown = self
                        .estimate()
                        .map(|(_, s)| s)
                        .filter(|s| due && *s > growth);
                    let tight = grown.is_some_and(|s| {
                        self.last_clearance_check_us = now;
                        self.remaining_clearance_m() < self.cfg.inflation_sigma * s
                    });
                    if tight || self.off_plan() {
                        self.step = Some(Step::Plan);
                    }
                }
                if self.was_flying
                    && !self.armed
                    && self.landed_state == 1
                    && self.phase != Phase::Landed
                {
                    self.set_phase(Phase::Landed);
                    self.emit("landed", &[]);
                }
            }
            _ => {}
        }
        if self.phase == Phase::FaultConfirmed
            && !self.cfg.recovery
            && self.was_flying
            && !self.armed
            && self.landed_state == 1
        {
            self.set_phase(Phase::Landed);
            self.emit("landed", &[]);
        }
    }

    fn fail(&mut self, why: &str) {
        self.set_phase(Phase::Failed);
        self.step = None;
        self.emit("failed", &[("reason", why.to_string().into())]);
    }

    fn send_odometry(&mut self) {
        let Some(nav) = self.nav.as_ref() else { return };
        let f = nav.filter();
        let (p, v, cov) = (f.pos_ned_m(), f.vel_ned_m_s(), f.pos_cov_m2());
        let vcov = f.vel_cov_m2_s2();
        let mut pose_cov = [0.0f32; 21];
        pose_cov[0] = cov[(0, 0)] as f32;
        pose_cov[6] = cov[(1, 1)] as f32;
        pose_cov[11] = cov[(2, 2)] as f32;
        let mut vel_cov = [0.0f32; 21];
        vel_cov[0] = vcov[(0, 0)] as f32;
        vel_cov[6] = vcov[(1, 1)] as f32;
        vel_cov[11] = vcov[(2, 2)] as f32;
        let q = self.q.unwrap_or_else(UnitQuaternion::identity);
        let qq = q.quaternion();
        self.out.send(M::ODOMETRY(c::ODOMETRY_DATA {
            time_usec: self.now_us,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            q: [qq.w as f32, qq.i as f32, qq.j as f32, qq.k as f32],
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            rollspeed: f32::NAN,
            pitchspeed: f32::NAN,
            yawspeed: f32::NAN,
            pose_covariance: pose_cov,
            velocity_covariance: vel_cov,
            frame_id: e(1),
            // The velocity is NED, as the position.
            child_frame_id: e(1),
            reset_counter: 0,
            estimator_type: e(2),
            quality: -1,
        }));
    }
}
