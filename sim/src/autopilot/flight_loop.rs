//! The loop that ties the autopilot together, on the IMU clock as PX4 runs it: the estimator
//! on every sample, the position loop at 50 Hz (failsafes, mission, the current maneuver's
//! setpoint, position control, land detector), attitude at 250 Hz, rate control and the mixer
//! on every gyro sample.

use nalgebra::{Vector3, Vector4};

use super::{
    Autopilot, AutopilotEvent, EstimatorEvent, FlightMode, LandedState, Maneuver, Severity,
};
use crate::control::{PositionSetpoint, VehicleKinematics};
use crate::sensors::ImuSample;

impl Autopilot {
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

    pub(super) fn setpoint_pos(&self, sp: &PositionSetpoint) -> Vector3<f64> {
        let est = self.estimate();
        let ne = sp.pos_ne_m.unwrap_or(est.pos_ned_m.xy());
        Vector3::new(ne.x, ne.y, sp.pos_d_m.unwrap_or(est.pos_ned_m.z))
    }

    fn position_loop(&mut self, dt: f64) {
        let est = self.estimate();
        self.no_position_failsafe(&est);
        if self.mode == FlightMode::Mission {
            self.mission_tick();
        }
        let sp = match self.mode {
            FlightMode::Offboard => match self.offboard_setpoint() {
                Some(sp) => Some(sp),
                None => self.maneuver_setpoint(dt),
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
                    if self.leaves_ground(&sp, &est) {
                        self.landed = LandedState::Takeoff;
                    } else {
                        self.pos_sp = None;
                        self.att_sp.thrust_n = 0.0;
                        return;
                    }
                }
                let level = self.level_descent();
                self.pos_ctl.takeoff_ramp = self.landed == LandedState::Takeoff;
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
}
