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

mod checkpoint;
pub mod config;
mod config_monitor;
mod events;
mod inbound;
pub mod link;
mod phase;
mod recovery;
mod settings;

pub use checkpoint::{Checkpoint, CHECKPOINT_MAX_AGE_US};
pub use events::{AlarmFields, Event, NavSource, TimedEvent};
pub use phase::Phase;
pub use settings::CompanionConfig;

use std::collections::{BTreeMap, VecDeque};

use mavlink::dialects::common as c;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::{GeoPoint, LocalFrame};

use crate::detect::air_data::WindStep;
use crate::detect::gps_free_fork::GpsFreeForks;
use crate::detect::monitor::GpsMonitor;
use crate::detect::Alarm;
use crate::localize::nav::{ImuInput, NavFilter, Rewindable};
use link::{Download, Outbox, PendingCommand, PendingParam, Upload};
use phase::Step;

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
/// A vehicle timestamp up to this far behind the clock is on its timeline (the streams
/// interleave, and SYSTEM_TIME carries milliseconds).
const CLOCK_BACK_TOLERANCE_US: u64 = 1_000_000;
/// The latest plausible vehicle timestamp (µs since boot): 10 years (PX4's `hrt_absolute_time`
/// counts from the boot). A later one is a bad clock (corrupt or hostile), refused and counted
/// ([`Companion::bad_clock_stamps`]), whether it would be the first or a new timeline.
pub const MAX_BOOT_US: u64 = 10 * 365 * 86_400 * 1_000_000;
/// Timestamps in a row on a timeline ahead of the clock before the clock adopts it (with the
/// IMU stream at 100 Hz, a fifth of a second of the vehicle's own stream).
const CLOCK_RESYNC_COUNT: u32 = 20;
/// How often a flown plan's clearance is checked against the grown sigma (sim µs).
const CLEARANCE_CHECK_US: u64 = 200_000;
/// How many times the companion asks for it.
const BCOEF_TRIES: u8 = 3;
/// While syncing, how often an unanswered `EKF2_GPS_CTRL` read, and the home position and GBS
/// list still missing, are asked for again (sim µs): a restarted companion on a lossy link
/// takes over within about a second.
const SYNC_RETRY_US: u64 = 100_000;
/// A LOCAL_POSITION_NED at most this old starts a rejoining filter (sim µs); without one the
/// vehicle has no valid position, and an RSS fix starts it.
const VEHICLE_POS_FRESH_US: u64 = 500_000;
/// How often the hold (or the start) of a recovery's flight is commanded again after a refusal
/// or while it is not acknowledged (sim µs).
const HOLD_RETRY_US: u64 = 1_000_000;
/// How long after IMU samples were last found missing the link counts as lossy (sim µs).
const LOSSY_LINK_HOLD_US: u64 = 10_000_000;
/// ISA sea-level air density, kg/m^3.
const AIR_DENSITY_KG_M3: f64 = 1.225;

/// The quadratic drag coefficient `k` (1/m, drag acceleration `k v^2`) of a ballistic
/// coefficient `BCOEF` (kg/m^2, drag acceleration `0.5 rho v^2 / BCOEF`): `k = rho / (2 BCOEF)`.
pub fn drag_k_per_m(bcoef_kg_m2: f64) -> f64 {
    AIR_DENSITY_KG_M3 / (2.0 * bcoef_kg_m2)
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

#[derive(Clone)]
pub struct Companion {
    pub cfg: CompanionConfig,
    out: Outbox,
    now_us: u64,
    /// Whether a vehicle timestamp has set `now_us`.
    clock_set: bool,
    /// A timeline off the clock's: its latest timestamp (us) and how many in a row followed it.
    clock_candidate: Option<(u64, u32)>,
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
    /// The fixes against GPS-free forks of the recovery filter (`[monitor.gps_free_fork]`),
    /// while GPS is trusted.
    forks: Option<Box<GpsFreeForks>>,
    /// The gusts the air-data test measured last (m/s), kept across its restarts at turns: the
    /// INS is a velocity-step reference only in calm air ([`crate::detect::monitor::ins_reference_accel`]).
    last_gust_sigma_m_s: Option<f64>,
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
    /// The latest IMU sample integrated (the far side of a gap, [`ImuInput::bridged`]).
    last_imu: Option<ImuInput>,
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
    events: Vec<TimedEvent>,
    rejoined: bool,
    /// Heading to keep during the recovery (deg).
    hold_yaw_deg: Option<f64>,
    /// When the unanswered `EKF2_GPS_CTRL` read was last sent (sim µs).
    gps_ctrl_sent_us: Option<u64>,
    /// The first poll of the sync on the vehicle's clock, and when home and the GBS list were
    /// last asked for (sim µs).
    sync_started_us: Option<u64>,
    last_request_us: u64,
    /// The latest RSS epoch heard before navigation started: (sim µs, (gbs id, dBm)).
    last_rss: Option<(u64, Vec<(u8, f64)>)>,
    /// When the latest LOCAL_POSITION_NED came (sim µs).
    vehicle_pos_us: Option<u64>,
    /// When the hold (or the start) of the recovery's flight was last commanded (sim µs).
    hold_sent_us: u64,
    /// Until when the link counts as lossy (IMU samples found missing), sim µs.
    lossy_until_us: Option<u64>,
    /// The first vehicle timestamp (sim µs).
    first_stamp_us: u64,
    /// The epoch of the latest RSS reading taken (sim µs).
    last_rss_us: Option<u64>,
    /// A previous instance's checkpoint, for the rejoin ([`Companion::resume_from`]).
    resume: Option<Box<Checkpoint>>,
    /// Vehicle timestamps refused as a bad clock (over [`MAX_BOOT_US`]), and whether the
    /// latest one was.
    bad_clock_stamps: u64,
    in_bad_clock: bool,
}

impl Companion {
    pub fn new(cfg: CompanionConfig) -> Self {
        let wind_step = cfg.air_data.map(WindStep::new);
        let forks = (cfg.monitor.enabled.gps_free_fork && cfg.recovery_nav.is_some())
            .then(|| Box::new(GpsFreeForks::new(cfg.monitor.gps_free_fork)));
        let mut out = Outbox::new(1, COMPONENT_ID);
        out.target = (cfg.autopilot_system_id, cfg.autopilot_component_id);
        out.retry_us = (cfg.link_retry_s * 1e6).round().max(1.0) as u64;
        Self {
            cfg,
            out,
            now_us: 0,
            clock_set: false,
            clock_candidate: None,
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
            last_imu: None,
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
            forks,
            last_gust_sigma_m_s: None,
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
            gps_ctrl_sent_us: None,
            sync_started_us: None,
            last_request_us: 0,
            last_rss: None,
            vehicle_pos_us: None,
            hold_sent_us: 0,
            lossy_until_us: None,
            first_stamp_us: 0,
            last_rss_us: None,
            resume: None,
            bad_clock_stamps: 0,
            in_bad_clock: false,
        }
    }

    /// Vehicle timestamps refused as a bad clock: later than [`MAX_BOOT_US`].
    pub fn bad_clock_stamps(&self) -> u64 {
        self.bad_clock_stamps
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
    /// The GPS monitor, while GPS is watched (before the alarm or the recovery).
    pub fn monitor(&self) -> Option<&GpsMonitor> {
        match self.nav.as_ref()? {
            Nav::Monitor(m) => Some(m),
            Nav::Filter(_) => None,
        }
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
    pub fn drain_events(&mut self) -> Vec<TimedEvent> {
        std::mem::take(&mut self.events)
    }

    fn set_phase(&mut self, p: Phase) {
        self.phase = p;
    }

    /// The I/O layer took the vehicle's frames from a new address (`rcaapf companion`'s udpin
    /// pin moved: a vehicle restarted on another port). Its clock need not have gone back
    /// behind the companion's (a new boot that took longer to come up than the old one had
    /// flown), so it is taken as a new vehicle: everything learnt of the old one is dropped
    /// (settings and the event log kept), `peer_changed` reported, the clock set by the next
    /// timestamp and the sync started again by the next frame. A recovery under way is handed
    /// on as a checkpoint ([`Companion::resume_from`]): the rejoin uses it if it fits the
    /// vehicle (the same boot on a new port), else reports `checkpoint_refused`.
    pub fn peer_changed(&mut self) {
        let cp = self.checkpoint();
        let events = std::mem::take(&mut self.events);
        *self = Companion::new(self.cfg.clone());
        self.events = events;
        self.emit(Event::PeerChanged { phase: self.phase });
        if let Some(cp) = cp {
            self.resume_from(cp);
        }
    }

    /// A new boot of the autopilot at `to_us`: everything learnt of the old one is dropped
    /// (settings and the event log kept), the clock re-based on the new boot, and syncing
    /// starts again (heartbeat, streams, home, GBS, mission, fence).
    fn on_reboot(&mut self, to_us: u64) {
        let from_s = self.time_s();
        let events = std::mem::take(&mut self.events);
        *self = Companion::new(self.cfg.clone());
        self.events = events;
        self.clock_set = true;
        self.now_us = to_us;
        self.first_stamp_us = to_us;
        self.emit(Event::VehicleRebooted {
            phase: self.phase,
            from_s,
            to_s: self.time_s(),
        });
        self.vehicle_seen = true;
        self.start_sync();
    }
}
