//! The autopilot: estimator -> navigator -> position, attitude and rate control -> mixer,
//! driven by the IMU clock as PX4 is (rate loop on every gyro sample, attitude at 250 Hz,
//! position at 50 Hz), plus arming, flight modes, the mission executor and the land detector.
//! It sees only sensor samples and commands; it never reads the truth.
//!
//! This module holds the autopilot's state, its read-outs and its sensor inputs;
//! [`flight_loop`] runs the loops on the IMU clock, [`commander`] arms, switches modes and
//! runs the failsafes, [`mission_executor`] flies the mission item by item, and
//! [`land_detector`] tells when the vehicle has taken off and landed.

pub mod estimator;
pub mod navigator;

mod commander;
mod flight_loop;
mod land_detector;
mod mission_executor;

use std::collections::VecDeque;

use nalgebra::{Vector2, Vector3, Vector4};

pub use estimator::{Estimate, Estimator, EstimatorEvent, GpsStatus};
pub use navigator::{FlightMode, Leg, LocalItem, NavEvent};

use crate::control::{
    AttitudeControl, AttitudeSetpoint, Mixer, PositionControl, PositionSetpoint, RateControl,
};
use crate::dynamics::Airframe;
use crate::mission::MissionItem;
use crate::params::AutopilotParams;
use crate::sensors::{BaroSample, GpsSolution, MagSample};
use crate::time::{Periodic, SimTime};
use rcaapf_mav::geo::{GeoPoint, LocalFrame};

/// MAVLink MAV_LANDED_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandedState {
    OnGround = 1,
    InAir = 2,
    Takeoff = 3,
    Landing = 4,
}

/// Severity of a status message (MAV_SEVERITY).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    Critical = 2,
    Warning = 4,
    Notice = 5,
    Info = 6,
}

/// Everything the autopilot reports; the MAVLink layer turns these into messages.
#[derive(Debug, Clone, PartialEq)]
pub enum AutopilotEvent {
    Armed,
    Disarmed,
    ModeChanged(FlightMode),
    MissionCurrent(u16),
    MissionItemReached(u16),
    MissionFinished,
    TookOff,
    Landed,
    Status(Severity, String),
}

/// Why a command was refused (maps to MAV_RESULT DENIED / TEMPORARILY_REJECTED).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    #[error("denied: {0}")]
    Denied(&'static str),
    #[error("temporarily rejected: {0}")]
    TemporarilyRejected(&'static str),
}

#[derive(Debug, Clone, PartialEq)]
enum Maneuver {
    Hold {
        pos: Vector3<f64>,
        yaw: f64,
    },
    /// Horizontal velocity hold at zero with altitude hold (ALTCTL without sticks).
    VelocityHold {
        alt_d_m: f64,
        yaw: f64,
    },
    Fly {
        leg: Leg,
        acceptance_m: f64,
    },
    Wait {
        pos: Vector3<f64>,
        yaw: f64,
        until: SimTime,
    },
    Descend {
        ne: Option<Vector2<f64>>,
        yaw: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Offboard {
    time: SimTime,
    sp: PositionSetpoint,
}

#[derive(Clone)]
pub struct Autopilot {
    pub params: AutopilotParams,
    frame: LocalFrame,
    mass_kg: f64,
    estimator: Estimator,
    pos_ctl: PositionControl,
    att_ctl: AttitudeControl,
    rate_ctl: RateControl,
    mixer: Mixer,
    idle_rad_s: f64,
    armed: bool,
    mode: FlightMode,
    landed: LandedState,
    mission: Vec<MissionItem>,
    local_mission: Vec<LocalItem>,
    mission_seq: u16,
    mission_started_item: bool,
    mission_finished: bool,
    mission_cruise: Option<f64>,
    plan: VecDeque<Maneuver>,
    att_sp: AttitudeSetpoint,
    rate_sp: Vector3<f64>,
    pos_sp: Option<PositionSetpoint>,
    mix_saturated: bool,
    motor_cmd: Vector4<f64>,
    pos_loop: Periodic,
    att_loop: Periodic,
    land_timer_s: f64,
    landed_since: Option<SimTime>,
    offboard: Option<Offboard>,
    events: VecDeque<AutopilotEvent>,
    now: SimTime,
}

const EVENT_QUEUE_MAX: usize = 256;

impl Autopilot {
    pub fn new(params: AutopilotParams, airframe: &Airframe, home: GeoPoint) -> Self {
        let thrust_max = 4.0 * airframe.motor_thrust_max_n();
        Self {
            params,
            frame: LocalFrame::new(home),
            mass_kg: airframe.mass_kg,
            estimator: Estimator::new(),
            pos_ctl: PositionControl::new(airframe.mass_kg, thrust_max),
            att_ctl: AttitudeControl,
            rate_ctl: RateControl::new(airframe.inertia()),
            mixer: Mixer::new(airframe),
            idle_rad_s: airframe.motor_speed_min_rad_s,
            armed: false,
            mode: FlightMode::Loiter,
            landed: LandedState::OnGround,
            mission: Vec::new(),
            local_mission: Vec::new(),
            mission_seq: 0,
            mission_started_item: false,
            mission_finished: false,
            mission_cruise: None,
            plan: VecDeque::new(),
            att_sp: AttitudeSetpoint {
                q_sp: nalgebra::UnitQuaternion::identity(),
                thrust_n: 0.0,
                saturated: false,
            },
            rate_sp: Vector3::zeros(),
            pos_sp: None,
            mix_saturated: false,
            motor_cmd: Vector4::zeros(),
            pos_loop: Periodic::new(50.0),
            att_loop: Periodic::new(250.0),
            land_timer_s: 0.0,
            landed_since: None,
            offboard: None,
            events: VecDeque::new(),
            now: SimTime::ZERO,
        }
    }

    // ----- read-outs -------------------------------------------------------------------

    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }
    pub fn estimate(&self) -> Estimate {
        self.estimator.estimate()
    }
    /// The estimator, for the cheap parts of [`Autopilot::estimate`].
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }
    pub fn gps_status(&self) -> GpsStatus {
        self.estimator.gps_status()
    }
    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn mode(&self) -> FlightMode {
        self.mode
    }
    pub fn landed_state(&self) -> LandedState {
        self.landed
    }
    pub fn mission(&self) -> &[MissionItem] {
        &self.mission
    }
    pub fn mission_seq(&self) -> u16 {
        self.mission_seq
    }
    pub fn mission_finished(&self) -> bool {
        self.mission_finished
    }
    pub fn motor_cmd_rad_s(&self) -> Vector4<f64> {
        self.motor_cmd
    }
    pub fn attitude_setpoint(&self) -> AttitudeSetpoint {
        self.att_sp
    }
    pub fn position_setpoint(&self) -> Option<PositionSetpoint> {
        self.pos_sp
    }
    pub fn poll_event(&mut self) -> Option<AutopilotEvent> {
        self.events.pop_front()
    }

    fn emit(&mut self, e: AutopilotEvent) {
        if self.events.len() >= EVENT_QUEUE_MAX {
            self.events.pop_front();
        }
        self.events.push_back(e);
    }

    fn status(&mut self, sev: Severity, text: impl Into<String>) {
        self.emit(AutopilotEvent::Status(sev, text.into()));
    }

    fn yaw(&self) -> f64 {
        crate::dynamics::euler_yaw_rad(&self.estimator.q_nb())
    }

    /// An external position (vision / companion), see [`Estimator::on_external_position`].
    pub fn on_external_position(
        &mut self,
        time: SimTime,
        pos_ned_m: &Vector3<f64>,
        var_ned_m2: &Vector3<f64>,
    ) -> bool {
        self.estimator
            .on_external_position(&self.params.ekf, time, pos_ned_m, var_ned_m2)
    }

    /// An external velocity (NED), see [`Estimator::on_external_velocity`].
    pub fn on_external_velocity(
        &mut self,
        time: SimTime,
        vel_ned_m_s: &Vector3<f64>,
        var_ned_m2_s2: &Vector3<f64>,
    ) -> bool {
        self.estimator
            .on_external_velocity(&self.params.ekf, time, vel_ned_m_s, var_ned_m2_s2)
    }

    // ----- sensors ---------------------------------------------------------------------

    pub fn on_gps(&mut self, s: &GpsSolution) {
        self.estimator.on_gps(&self.params.ekf, s);
    }
    pub fn on_baro(&mut self, s: &BaroSample) {
        self.estimator.on_baro(&self.params.ekf, s);
    }
    pub fn on_mag(&mut self, s: &MagSample) {
        self.estimator.on_mag(s);
    }
}
