//! The autopilot: estimator -> navigator -> position, attitude and rate control -> mixer,
//! driven by the IMU clock as PX4 is (rate loop on every gyro sample, attitude at 250 Hz,
//! position at 50 Hz), plus arming, flight modes, the mission executor and the land detector.
//! It sees only sensor samples and commands; it never reads the truth.

pub mod estimator;
pub mod navigator;

use std::collections::VecDeque;

use nalgebra::{Vector2, Vector3, Vector4};

pub use estimator::{Estimate, Estimator, EstimatorEvent, GpsStatus};
pub use navigator::{FlightMode, Leg, LocalItem, NavEvent};

use crate::control::{
    AttitudeControl, AttitudeSetpoint, Mixer, PositionControl, PositionSetpoint, RateControl,
    VehicleKinematics,
};
use crate::dynamics::{Airframe, GRAVITY_M_S2};
use crate::mission::MissionItem;
use crate::params::AutopilotParams;
use crate::sensors::{BaroSample, GpsSolution, ImuSample, MagSample};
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

    // ----- commands --------------------------------------------------------------------

    /// MAV_CMD_COMPONENT_ARM_DISARM, arm.
    ///
    /// # Errors
    /// Denied when the estimator has no position (unless `force`) or the vehicle is flying.
    pub fn arm(&mut self, force: bool) -> Result<(), CommandError> {
        if self.armed {
            return Ok(());
        }
        if !force {
            if !self.estimator.ready() {
                return Err(CommandError::TemporarilyRejected("estimator not ready"));
            }
            if !self.estimate().hpos_valid {
                return Err(CommandError::Denied("no horizontal position"));
            }
        }
        self.armed = true;
        self.landed = LandedState::OnGround;
        self.pos_ctl.reset();
        self.rate_ctl.reset();
        self.emit(AutopilotEvent::Armed);
        self.status(Severity::Info, "Armed by external command");
        Ok(())
    }

    /// Disarm; in the air only with `force` (PX4's 21196 magic is the caller's business).
    ///
    /// # Errors
    /// Denied in flight without `force`.
    pub fn disarm(&mut self, force: bool) -> Result<(), CommandError> {
        if !self.armed {
            return Ok(());
        }
        if self.landed != LandedState::OnGround && !force {
            return Err(CommandError::Denied("vehicle is flying"));
        }
        self.do_disarm();
        Ok(())
    }

    fn do_disarm(&mut self) {
        self.armed = false;
        self.plan.clear();
        self.pos_sp = None;
        self.motor_cmd = Vector4::zeros();
        self.emit(AutopilotEvent::Disarmed);
        self.status(Severity::Info, "Disarmed");
    }

    fn set_mode_internal(&mut self, mode: FlightMode) {
        let changed = mode != self.mode;
        self.mode = mode;
        if changed {
            self.emit(AutopilotEvent::ModeChanged(mode));
        }
    }

    /// MAV_CMD_DO_SET_MODE and friends.
    ///
    /// # Errors
    /// Denied for Mission without a mission, Offboard without a recent setpoint, and
    /// position modes without a position estimate.
    pub fn set_mode(&mut self, mode: FlightMode) -> Result<(), CommandError> {
        let needs_pos = matches!(
            mode,
            FlightMode::Posctl
                | FlightMode::Loiter
                | FlightMode::Mission
                | FlightMode::Rtl
                | FlightMode::Takeoff
        );
        if needs_pos && !self.estimate().hpos_valid {
            return Err(CommandError::Denied("no horizontal position"));
        }
        match mode {
            FlightMode::Mission => return self.start_mission_at(self.mission_seq, false),
            FlightMode::Offboard => {
                if self
                    .offboard
                    .is_none_or(|o| self.now.0.saturating_sub(o.time.0) >= 500_000)
                {
                    return Err(CommandError::Denied("no offboard setpoint"));
                }
                self.plan.clear();
            }
            FlightMode::Takeoff => return self.takeoff(None),
            FlightMode::Land => self.plan_land(None),
            FlightMode::Rtl => self.plan_rtl(),
            FlightMode::Descend => {
                self.plan = VecDeque::from([Maneuver::Descend {
                    ne: None,
                    yaw: self.yaw(),
                }])
            }
            FlightMode::Altctl => {
                let est = self.estimate();
                self.plan = VecDeque::from([Maneuver::VelocityHold {
                    alt_d_m: est.pos_ned_m.z,
                    yaw: self.yaw(),
                }]);
            }
            FlightMode::Loiter | FlightMode::Posctl | FlightMode::Manual => self.plan_hold_here(),
        }
        self.set_mode_internal(mode);
        Ok(())
    }

    fn plan_hold_here(&mut self) {
        let est = self.estimate();
        let mut pos = est.pos_ned_m;
        // Hold where the vehicle will stop, not where it is (avoid snapping back).
        let v = est.vel_ned_m_s;
        pos += v * (v.norm() / (2.0 * self.params.pos.acc_hor)).min(2.0);
        self.plan = VecDeque::from([Maneuver::Hold {
            pos,
            yaw: self.yaw(),
        }]);
    }

    /// MAV_CMD_NAV_TAKEOFF to `alt_rel_m` above home (None: `MIS_TAKEOFF_ALT`).
    ///
    /// # Errors
    /// Denied when disarmed or without a position.
    pub fn takeoff(&mut self, alt_rel_m: Option<f64>) -> Result<(), CommandError> {
        if !self.armed {
            return Err(CommandError::Denied("not armed"));
        }
        if !self.estimate().hpos_valid {
            return Err(CommandError::Denied("no horizontal position"));
        }
        let alt = alt_rel_m
            .filter(|a| a.is_finite() && *a > 0.0)
            .unwrap_or(self.params.nav.takeoff_alt_m);
        let est = self.estimate();
        self.plan = VecDeque::from([self.climb_maneuver(est.pos_ned_m, alt)]);
        self.set_mode_internal(FlightMode::Takeoff);
        Ok(())
    }

    fn climb_maneuver(&self, from: Vector3<f64>, alt_m: f64) -> Maneuver {
        let target = Vector3::new(from.x, from.y, -alt_m);
        let mut leg = Leg::new(
            Vector3::new(from.x, from.y, from.z.min(0.0)),
            target,
            0.0,
            0.0,
            self.yaw(),
        );
        leg.climb_limit_m_s = Some(self.params.pos.tko_speed);
        Maneuver::Fly {
            leg,
            acceptance_m: self.params.nav.acc_rad_m,
        }
    }

    /// MAV_CMD_NAV_LAND here (or at `ne`).
    pub fn land(&mut self) -> Result<(), CommandError> {
        if !self.armed {
            return Err(CommandError::Denied("not armed"));
        }
        self.plan_land(None);
        self.set_mode_internal(FlightMode::Land);
        Ok(())
    }

    fn plan_land(&mut self, ne: Option<Vector2<f64>>) {
        let est = self.estimate();
        let yaw = self.yaw();
        self.plan.clear();
        let ne = match ne {
            Some(ne) if (ne - est.pos_ned_m.xy()).norm() > self.params.nav.acc_rad_m => {
                let target = Vector3::new(ne.x, ne.y, est.pos_ned_m.z);
                let from = self
                    .pos_sp
                    .map(|sp| self.setpoint_pos(&sp))
                    .unwrap_or(est.pos_ned_m);
                self.plan.push_back(Maneuver::Fly {
                    leg: Leg::new(from, target, 0.0, 0.0, yaw),
                    acceptance_m: self.params.nav.acc_rad_m,
                });
                ne
            }
            Some(ne) => ne,
            None => est.pos_ned_m.xy(),
        };
        self.plan.push_back(Maneuver::Descend { ne: Some(ne), yaw });
    }

    /// MAV_CMD_NAV_RETURN_TO_LAUNCH.
    pub fn rtl(&mut self) -> Result<(), CommandError> {
        if !self.armed {
            return Err(CommandError::Denied("not armed"));
        }
        self.plan_rtl();
        self.set_mode_internal(FlightMode::Rtl);
        Ok(())
    }

    fn plan_rtl(&mut self) {
        let est = self.estimate();
        let yaw = self.yaw();
        let alt = (-est.pos_ned_m.z).max(self.params.nav.rtl_return_alt_m);
        let mut from = est.pos_ned_m;
        self.plan.clear();
        if -from.z < alt - self.params.nav.mc_alt_rad_m {
            self.plan.push_back(self.climb_maneuver(from, alt));
            from.z = -alt;
        }
        let home_at_alt = Vector3::new(0.0, 0.0, -alt);
        self.plan.push_back(Maneuver::Fly {
            leg: Leg::new(from, home_at_alt, 0.0, 0.0, yaw),
            acceptance_m: self.params.nav.acc_rad_m,
        });
        if self.params.nav.rtl_land_delay_s > 0.0 {
            let until = self
                .now
                .plus_micros((self.params.nav.rtl_land_delay_s * 1e6) as u64);
            self.plan.push_back(Maneuver::Wait {
                pos: home_at_alt,
                yaw,
                until,
            });
        }
        self.plan.push_back(Maneuver::Descend {
            ne: Some(Vector2::zeros()),
            yaw,
        });
    }

    /// MAV_CMD_DO_REPOSITION: fly to a point and hold there (AUTO.LOITER).
    ///
    /// # Errors
    /// Denied when disarmed or on the ground.
    pub fn reposition(
        &mut self,
        target: GeoPoint,
        speed_m_s: Option<f64>,
    ) -> Result<(), CommandError> {
        if !self.armed || self.landed == LandedState::OnGround {
            return Err(CommandError::Denied("not flying"));
        }
        if let Some(v) = speed_m_s.filter(|v| v.is_finite() && *v > 0.0) {
            self.mission_cruise = Some(v);
        }
        let est = self.estimate();
        let mut t = self.frame.to_ned(target);
        t.z = -(target.alt_m - self.frame.home().alt_m);
        let from = self
            .pos_sp
            .map(|sp| self.setpoint_pos(&sp))
            .unwrap_or(est.pos_ned_m);
        let leg = Leg::new(
            from,
            t,
            est.vel_ned_m_s.norm().min(self.cruise()),
            0.0,
            self.yaw(),
        );
        let yaw = leg.yaw_rad;
        self.plan = VecDeque::from([
            Maneuver::Fly {
                leg,
                acceptance_m: self.params.nav.acc_rad_m,
            },
            Maneuver::Hold { pos: t, yaw },
        ]);
        self.set_mode_internal(FlightMode::Loiter);
        Ok(())
    }

    /// MAV_CMD_DO_CHANGE_SPEED (horizontal).
    pub fn change_speed(&mut self, speed_m_s: f64) -> Result<(), CommandError> {
        if !(speed_m_s.is_finite() && speed_m_s > 0.0 && speed_m_s <= self.params.pos.xy_vel_max) {
            return Err(CommandError::Denied("speed out of range"));
        }
        self.mission_cruise = Some(speed_m_s);
        Ok(())
    }

    fn cruise(&self) -> f64 {
        self.mission_cruise
            .unwrap_or(self.params.pos.xy_cruise)
            .min(self.params.pos.xy_vel_max)
    }

    /// Replaces the mission (the upload has already been validated). A running mission
    /// restarts its current item from the new list.
    pub fn set_mission(&mut self, items: Vec<MissionItem>) {
        self.local_mission = navigator::localize_mission(&items, &self.frame, &self.params);
        self.mission = items;
        self.mission_seq = 0;
        self.mission_finished = false;
        self.mission_started_item = false;
        self.emit(AutopilotEvent::MissionCurrent(0));
        if self.mode == FlightMode::Mission && self.armed {
            self.plan.clear();
            if self.mission.is_empty() {
                self.plan_hold_here();
                self.set_mode_internal(FlightMode::Loiter);
            }
        }
    }

    /// MISSION_SET_CURRENT.
    ///
    /// # Errors
    /// Denied when `seq` is past the end of the mission.
    pub fn set_current(&mut self, seq: u16) -> Result<(), CommandError> {
        if seq as usize >= self.mission.len() {
            return Err(CommandError::Denied("no such item"));
        }
        self.mission_seq = seq;
        self.mission_finished = false;
        self.mission_started_item = false;
        if self.mode == FlightMode::Mission {
            self.plan.clear();
        }
        self.emit(AutopilotEvent::MissionCurrent(seq));
        Ok(())
    }

    /// MAV_CMD_MISSION_START: switch to AUTO.MISSION and arm (as PX4 does).
    ///
    /// # Errors
    /// Denied without a mission or a position.
    pub fn start_mission(&mut self) -> Result<(), CommandError> {
        let seq = if self.mission_finished {
            0
        } else {
            self.mission_seq
        };
        self.start_mission_at(seq, true)
    }

    fn start_mission_at(&mut self, seq: u16, arm: bool) -> Result<(), CommandError> {
        if self.mission.is_empty() {
            return Err(CommandError::Denied("no mission"));
        }
        if !self.estimate().hpos_valid {
            return Err(CommandError::Denied("no horizontal position"));
        }
        if arm && !self.armed {
            self.arm(false)?;
        }
        let seq = if seq as usize >= self.mission.len() || self.mission_finished {
            0
        } else {
            seq
        };
        self.mission_seq = seq;
        self.mission_finished = false;
        self.mission_started_item = false;
        self.plan.clear();
        self.set_mode_internal(FlightMode::Mission);
        self.emit(AutopilotEvent::MissionCurrent(seq));
        Ok(())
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

    /// An offboard setpoint (SET_POSITION_TARGET_LOCAL_NED).
    pub fn set_offboard_setpoint(&mut self, sp: PositionSetpoint) {
        self.offboard = Some(Offboard { time: self.now, sp });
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

    /// The autopilot's heartbeat: one gyro/accel sample runs the estimator prediction and
    /// the control loops that are due, and leaves new motor commands.
    pub fn on_imu(&mut self, s: &ImuSample) {
        self.now = s.time;
        self.estimator.on_imu(&self.params.ekf, s);
        while let Some(e) = self.estimator.poll_event() {
            let (sev, text) = match e {
                EstimatorEvent::GpsRejected => (
                    Severity::Warning,
                    "EKF: GPS position rejected by the innovation gate".to_string(),
                ),
                EstimatorEvent::GpsResumed => (
                    Severity::Info,
                    "EKF: GPS position fusion resumed".to_string(),
                ),
                EstimatorEvent::GpsReset { jump_ne_m } => (
                    Severity::Warning,
                    format!(
                        "EKF: position reset to GPS, jump N {:.1} m E {:.1} m",
                        jump_ne_m[0], jump_ne_m[1]
                    ),
                ),
                EstimatorEvent::HorizontalAidingLost => (
                    Severity::Critical,
                    "EKF: horizontal position aiding lost".to_string(),
                ),
                EstimatorEvent::HorizontalAidingRegained => (
                    Severity::Info,
                    "EKF: horizontal position aiding regained".to_string(),
                ),
            };
            self.status(sev, text);
        }
        if !self.armed {
            self.motor_cmd = Vector4::zeros();
            return;
        }
        if self.pos_loop.due(s.time) {
            let dt = self.pos_loop.period_s();
            self.position_loop(dt);
        }
        if self.att_loop.due(s.time) {
            self.rate_sp =
                self.att_ctl
                    .update(&self.params.att, &self.estimator.q_nb(), &self.att_sp.q_sp);
        }
        if !self.armed {
            return;
        }
        let idle = self.landed == LandedState::OnGround && self.pos_sp.is_none();
        if idle {
            self.motor_cmd = Vector4::repeat(self.idle_rad_s);
            self.rate_ctl.reset();
            return;
        }
        let on_ground = self.landed == LandedState::OnGround;
        let torque = self.rate_ctl.update(
            &self.params.att,
            &self.rate_sp,
            &self.estimator.omega_b_rad_s(),
            s.dt_s,
            self.mix_saturated,
            on_ground,
        );
        let out = self.mixer.mix(self.att_sp.thrust_n, &torque);
        self.mix_saturated = out.rp_saturated;
        self.motor_cmd = out.motor_cmd_rad_s;
    }

    fn setpoint_pos(&self, sp: &PositionSetpoint) -> Vector3<f64> {
        let est = self.estimate();
        let ne = sp.pos_ne_m.unwrap_or(est.pos_ned_m.xy());
        Vector3::new(ne.x, ne.y, sp.pos_d_m.unwrap_or(est.pos_ned_m.z))
    }

    fn position_loop(&mut self, dt: f64) {
        let est = self.estimate();
        // Failsafe: no horizontal position in a mode that needs one.
        if !est.hpos_valid
            && self.landed != LandedState::OnGround
            && !matches!(
                self.mode,
                FlightMode::Descend | FlightMode::Altctl | FlightMode::Land | FlightMode::Manual
            )
        {
            self.status(Severity::Critical, "Failsafe: no position, descending");
            self.plan = VecDeque::from([Maneuver::Descend {
                ne: None,
                yaw: self.yaw(),
            }]);
            self.set_mode_internal(FlightMode::Descend);
        }
        if self.mode == FlightMode::Mission {
            self.mission_tick();
        }
        let sp = match self.mode {
            FlightMode::Offboard => match self.offboard {
                Some(o) if self.now.0.saturating_sub(o.time.0) < 1_000_000 => Some(o.sp),
                _ => {
                    self.status(Severity::Warning, "Offboard setpoints lost, holding");
                    self.plan_hold_here();
                    self.set_mode_internal(FlightMode::Loiter);
                    self.maneuver_setpoint(dt)
                }
            },
            _ => self.maneuver_setpoint(dt),
        };
        self.pos_sp = sp;
        let kin = VehicleKinematics {
            pos_ned_m: est.pos_ned_m,
            vel_ned_m_s: est.vel_ned_m_s,
            acc_ned_m_s2: est.acc_ned_m_s2,
        };
        match sp {
            Some(sp) => {
                if self.landed == LandedState::OnGround {
                    // Spool up from the ground: only a leg (a take-off's climb, a mission's
                    // first leg) or an offboard setpoint leaves it, never a hold (armed in
                    // LOITER or ALTCTL on the ground it stays there, whatever the estimate's
                    // vertical drift does to the held altitude), and only when the setpoint
                    // asks to climb above where the estimate has the vehicle (not above the
                    // origin: with the estimate 2 m or more under the ground, the climb's
                    // carrot, which leads the vehicle by at most 2 m, stayed at 0 m and the
                    // vehicle on the ground, 56 s on seed 4956192401303279148 of
                    // mission_plans/no_fault.toml).
                    let may_leave = self.mode == FlightMode::Offboard
                        || matches!(self.plan.front(), Some(Maneuver::Fly { .. }));
                    if may_leave
                        && (sp.pos_d_m.is_some_and(|d| d < est.pos_ned_m.z - 0.3)
                            || sp.vel_ned_m_s.z < -0.1)
                    {
                        self.landed = LandedState::Takeoff;
                    } else {
                        self.pos_sp = None;
                        self.att_sp.thrust_n = 0.0;
                        return;
                    }
                }
                let level = self.level_descent();
                self.pos_ctl.landing = self.landed == LandedState::Landing;
                self.att_sp = if level {
                    self.pos_ctl.update_level(&self.params.pos, &kin, &sp, dt)
                } else {
                    self.pos_ctl.update(&self.params.pos, &kin, &sp, dt)
                };
            }
            None => {
                self.pos_ctl.reset();
                self.att_sp.thrust_n = 0.0;
            }
        }
        self.land_detector(dt, &est);
    }

    /// Descending level (no horizontal control): PX4's Descend, and any landing without a
    /// horizontal position to hold (a LAND after GPS loss must not chase a drifting estimate).
    fn level_descent(&self) -> bool {
        match self.plan.front() {
            Some(Maneuver::Descend { ne: None, .. }) => true,
            Some(Maneuver::Descend { .. }) => !self.estimate().hpos_valid,
            _ => false,
        }
    }

    fn land_detector(&mut self, dt: f64, est: &Estimate) {
        let hover = self.mass_kg * GRAVITY_M_S2;
        match self.landed {
            LandedState::Takeoff if -est.pos_ned_m.z > 1.0 => {
                self.landed = LandedState::InAir;
                self.emit(AutopilotEvent::TookOff);
            }
            LandedState::InAir | LandedState::Landing => {
                let descending = self
                    .plan
                    .front()
                    .is_some_and(|m| matches!(m, Maneuver::Descend { .. }));
                self.landed = if descending {
                    LandedState::Landing
                } else {
                    LandedState::InAir
                };
                // PX4-like: no vertical motion while the controller asks for well under hover
                // thrust, for a second.
                // (A level descent has no horizontal velocity to trust: vertical only.)
                let level = self.level_descent();
                // PX4's LNDMC_XY_VEL_MAX is 1.5 m/s.
                let still =
                    est.vel_ned_m_s.z.abs() < 0.25 && (level || est.vel_ned_m_s.xy().norm() < 1.5);
                if descending && still && self.att_sp.thrust_n < 0.7 * hover {
                    self.land_timer_s += dt;
                } else {
                    self.land_timer_s = 0.0;
                }
                if self.land_timer_s >= 1.0 {
                    self.land_timer_s = 0.0;
                    self.landed = LandedState::OnGround;
                    self.landed_since = Some(self.now);
                    self.plan.clear();
                    self.emit(AutopilotEvent::Landed);
                    self.status(Severity::Info, "Landing detected");
                    if self.mode == FlightMode::Mission {
                        self.item_reached();
                    }
                    self.do_disarm();
                }
            }
            _ => {}
        }
    }

    fn maneuver_setpoint(&mut self, dt: f64) -> Option<PositionSetpoint> {
        let est = self.estimate();
        let cruise = self.cruise();
        loop {
            let m = self.plan.front_mut()?;
            match m {
                Maneuver::Hold { pos, yaw } => return Some(PositionSetpoint::hold(*pos, *yaw)),
                Maneuver::VelocityHold { alt_d_m, yaw } => {
                    return Some(PositionSetpoint {
                        pos_ne_m: None,
                        pos_d_m: Some(*alt_d_m),
                        vel_ned_m_s: Vector3::zeros(),
                        acc_ned_m_s2: Vector3::zeros(),
                        yaw_rad: *yaw,
                    })
                }
                Maneuver::Wait { pos, yaw, until } => {
                    if self.now >= *until {
                        self.plan.pop_front();
                        continue;
                    }
                    return Some(PositionSetpoint::hold(*pos, *yaw));
                }
                Maneuver::Fly { leg, acceptance_m } => {
                    let sp = leg.update(&self.params, cruise, &est.pos_ned_m, dt);
                    let to_end = leg.end - est.pos_ned_m;
                    let reached = to_end.xy().norm() <= *acceptance_m
                        && to_end.z.abs() <= self.params.nav.mc_alt_rad_m;
                    if reached && leg.done() {
                        let (end, yaw) = (leg.end, leg.yaw_rad);
                        self.plan.pop_front();
                        if self.plan.is_empty() {
                            if self.mode == FlightMode::Takeoff {
                                self.emit(AutopilotEvent::Status(
                                    Severity::Info,
                                    "Takeoff complete".into(),
                                ));
                                self.set_mode_internal(FlightMode::Loiter);
                            }
                            if self.mode != FlightMode::Mission {
                                self.plan.push_back(Maneuver::Hold { pos: end, yaw });
                            }
                        }
                        if self.mode == FlightMode::Mission && self.plan.is_empty() {
                            return Some(sp);
                        }
                        continue;
                    }
                    return Some(sp);
                }
                Maneuver::Descend { ne, yaw } => {
                    let alt = -est.pos_ned_m.z;
                    let speed = if alt > 10.0 {
                        self.params.pos.z_vel_max_dn
                    } else {
                        self.params.pos.land_speed
                    };
                    return Some(PositionSetpoint {
                        pos_ne_m: *ne,
                        pos_d_m: None,
                        vel_ned_m_s: Vector3::new(0.0, 0.0, speed),
                        acc_ned_m_s2: Vector3::zeros(),
                        yaw_rad: *yaw,
                    });
                }
            }
        }
    }

    fn item_reached(&mut self) {
        let seq = self.mission_seq;
        self.emit(AutopilotEvent::MissionItemReached(seq));
        self.mission_started_item = false;
        if (seq as usize) + 1 < self.mission.len() {
            self.mission_seq = seq + 1;
            self.emit(AutopilotEvent::MissionCurrent(self.mission_seq));
        } else {
            self.mission_finished = true;
            self.emit(AutopilotEvent::MissionFinished);
            self.status(Severity::Info, "Mission finished");
        }
    }

    /// Executes the current mission item: plans its maneuvers on entry, and advances when
    /// they are done.
    fn mission_tick(&mut self) {
        if self.mission_finished {
            if self.plan.is_empty() && self.armed && self.landed != LandedState::OnGround {
                self.plan_hold_here();
                self.set_mode_internal(FlightMode::Loiter);
            }
            return;
        }
        for _ in 0..self.local_mission.len() + 1 {
            if self.mission_started_item {
                if self.plan.is_empty() {
                    self.item_reached();
                    if self.mission_finished {
                        self.plan_hold_here();
                        self.set_mode_internal(FlightMode::Loiter);
                        return;
                    }
                    continue;
                }
                // Reached-on-arrival for waypoints with a hold: report when the Fly is done.
                return;
            }
            self.start_item();
            if !self.plan.is_empty() {
                return;
            }
        }
    }

    fn start_item(&mut self) {
        self.mission_started_item = true;
        let Some(item) = self.local_mission.get(self.mission_seq as usize).cloned() else {
            return;
        };
        let est = self.estimate();
        let yaw = self.yaw();
        let from = self
            .pos_sp
            .map(|sp| self.setpoint_pos(&sp))
            .unwrap_or(est.pos_ned_m);
        let on_ground = self.landed == LandedState::OnGround;
        // Mission from the ground without a takeoff item: climb first (PX4 inserts one).
        if on_ground
            && !matches!(
                item,
                LocalItem::Takeoff { .. } | LocalItem::ChangeSpeed { .. }
            )
        {
            let alt = match &item {
                LocalItem::Waypoint { pos_ned_m, .. } => {
                    (-pos_ned_m.z).max(self.params.nav.takeoff_alt_m)
                }
                _ => self.params.nav.takeoff_alt_m,
            };
            self.plan.push_back(self.climb_maneuver(est.pos_ned_m, alt));
        }
        let cruise = self.cruise();
        match item {
            LocalItem::Takeoff { alt_m } => {
                if on_ground || -est.pos_ned_m.z < alt_m - self.params.nav.mc_alt_rad_m {
                    self.plan
                        .push_back(self.climb_maneuver(est.pos_ned_m, alt_m));
                }
            }
            LocalItem::Waypoint {
                pos_ned_m,
                hold_s,
                acceptance_m,
                yaw_rad,
            } => {
                let start = match self.plan.back() {
                    Some(Maneuver::Fly { leg, .. }) => leg.end,
                    _ => from,
                };
                let next_dir = self.next_leg_dir(pos_ned_m);
                let dir = pos_ned_m - start;
                let end_speed = match next_dir {
                    Some(nd) if hold_s <= 0.0 && dir.norm() > 1e-6 => {
                        let c = (dir.normalize().dot(&nd)).clamp(-1.0, 1.0);
                        navigator::corner_speed(cruise, c.acos())
                    }
                    _ => 0.0,
                };
                // Start the carrot with the vehicle's speed along the new leg.
                let v0 = if on_ground || dir.norm() < 1e-6 {
                    0.0
                } else {
                    est.vel_ned_m_s.dot(&dir.normalize()).clamp(0.0, cruise)
                };
                let mut leg = Leg::new(start, pos_ned_m, v0, end_speed, yaw);
                if let Some(y) = yaw_rad {
                    leg.yaw_rad = y;
                }
                let leg_yaw = leg.yaw_rad;
                self.plan.push_back(Maneuver::Fly { leg, acceptance_m });
                if hold_s > 0.0 {
                    let until = self.now.plus_micros((hold_s * 1e6) as u64);
                    self.plan.push_back(Maneuver::Wait {
                        pos: pos_ned_m,
                        yaw: leg_yaw,
                        until,
                    });
                }
            }
            LocalItem::Land { ne_m: ne } => {
                if on_ground {
                    self.plan.clear();
                } else {
                    self.plan_land(ne);
                }
            }
            LocalItem::Rtl => self.plan_rtl(),
            LocalItem::ChangeSpeed { speed_m_s } => {
                if let Some(v) = speed_m_s {
                    self.mission_cruise = Some(v);
                }
            }
        }
    }

    /// Unit direction of the leg after the current item, if the next position item follows.
    fn next_leg_dir(&self, from: Vector3<f64>) -> Option<Vector3<f64>> {
        for it in self
            .local_mission
            .iter()
            .skip(self.mission_seq as usize + 1)
        {
            match it {
                LocalItem::ChangeSpeed { .. } => continue,
                LocalItem::Waypoint { pos_ned_m, .. } => {
                    let d = pos_ned_m - from;
                    return (d.norm() > 1e-6).then(|| d.normalize());
                }
                _ => return None,
            }
        }
        None
    }
}
