//! The companion's settings ([`CompanionConfig`]) and their defaults, with the measurements
//! that chose them.

use crate::detect::air_data::WindStepParams;
use crate::detect::monitor::MonitorParams;
use crate::localize::nav::{DragParams, InsParams, LosMixture, NavParams};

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
    /// Error of an IMU interval bridged over samples lost on the link, per unit of change
    /// between the samples around it ([`crate::localize::nav::ImuInput::bridge_error`]; 0: the
    /// guess taken as exact). Default [`crate::localize::nav::BRIDGE_ERROR_PER_CHANGE`].
    pub imu_bridge_error_per_change: f64,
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
    /// least this standard deviation (m/s,
    /// [`WindStep::gust_sigma_m_s`](crate::detect::air_data::WindStep::gust_sigma_m_s)), the
    /// recovery filter raises its gust states to that spread at the take-over (at most 3 m/s,
    /// [`NavFilter::set_gusts`](crate::localize::nav::NavFilter::set_gusts); the drag's own
    /// adaptive noise may have raised them already); in calm air it stays without. Default 0.3;
    /// None: never.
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
    /// A companion rejoining a vehicle that lost its position, with no checkpoint, starts
    /// from a single-epoch RSS fix; with a sigma above this (m) no plan can keep its margin
    /// and the vehicle is left to its no-position failsafe (it descends level and lands where
    /// it is) instead of being flown blind. Default 50: the fix's sigma is 146-148 m in the
    /// restart tests (tests/link_loss.rs), and a GPS-free flight's sigma stays under 15 m.
    pub rejoin_max_sigma_m: f64,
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
    /// The autopilot's system and component: the only frames the companion reads, and the
    /// target of its requests. Default (1, 1).
    pub autopilot_system_id: u8,
    pub autopilot_component_id: u8,
    /// A vehicle timestamp more than this far ahead of the companion's clock (s) is not
    /// adopted at once (event `clock_jump`). Default 5.
    pub clock_jump_max_s: f64,
    /// How long the companion's commands, parameter writes and mission transfers wait for the
    /// autopilot's answer before they ask again (s); they give up after as long as ten tries at
    /// 0.5 s take (5 s). Default 0.1: an onboard link answers within milliseconds, and each
    /// request or answer lost on it costs the take-over this long.
    pub link_retry_s: f64,
}

impl Default for CompanionConfig {
    fn default() -> Self {
        Self {
            recovery: true,
            odometry_hz: 30.0,
            inflation_sigma: 3.0,
            vehicle_radius_m: 0.5,
            imu_rate_hz: 100.0,
            imu_bridge_error_per_change: crate::localize::nav::BRIDGE_ERROR_PER_CHANGE,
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
                // The bias walk sets how fast the drag's velocity reading is claimed to drift
                // once GPS is lost (the bias enters it directly). PX4's 0.003 is a tuning for
                // EKF2; the SITL accelerometer walks at 0.0002. Measured with `rcaapf campaign
                // nees --runs 20`, with the drag noise floored at 0.02: 0.001 flies the calm
                // scenarios' GPS-free recovery with an RMS error of 1.9-2.7 m against 2.0-3.2 m
                // at 0.003, claims a tenth less, and brings the seven older fault kinds home as
                // often (278/280).
                accel_bias_rw_m_s2_sqrt_s: 0.001,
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
            rejoin_max_sigma_m: 50.0,
            fast_descent: Some((3.0, 1.2)),
            gps_velocity: true,
            // Measured on fig12_no_fault (10 draws each of offset, freeze, delay): with the
            // INS, flying the recovery at the autopilot's own 5 m/s beat (3, 20, 2): success
            // 10/0/20 % against 0/0/0 %, collisions 0/30/30 % against 30/40/10 %.
            gentle_flight: None,
            detect_only: false,
            autopilot_system_id: 1,
            autopilot_component_id: 1,
            clock_jump_max_s: 5.0,
            link_retry_s: 0.1,
        }
    }
}
