//! The commander: arming and disarming, flight modes and the maneuvers they plan (take-off,
//! land, return, reposition, hold), and the failsafes (no position, offboard setpoints lost).

use std::collections::VecDeque;

use nalgebra::{Vector2, Vector3, Vector4};

use super::{
    Autopilot, AutopilotEvent, CommandError, Estimate, FlightMode, LandedState, Leg, Maneuver,
    Offboard, Severity,
};
use crate::control::PositionSetpoint;
use rcaapf_mav::geo::GeoPoint;

impl Autopilot {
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

    pub(super) fn do_disarm(&mut self) {
        self.armed = false;
        self.plan.clear();
        self.pos_sp = None;
        self.motor_cmd = Vector4::zeros();
        self.emit(AutopilotEvent::Disarmed);
        self.status(Severity::Info, "Disarmed");
    }

    pub(super) fn set_mode_internal(&mut self, mode: FlightMode) {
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

    pub(super) fn plan_hold_here(&mut self) {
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

    pub(super) fn climb_maneuver(&self, from: Vector3<f64>, alt_m: f64) -> Maneuver {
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

    pub(super) fn plan_land(&mut self, ne: Option<Vector2<f64>>) {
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

    pub(super) fn plan_rtl(&mut self) {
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

    pub(super) fn cruise(&self) -> f64 {
        self.mission_cruise
            .unwrap_or(self.params.pos.xy_cruise)
            .min(self.params.pos.xy_vel_max)
    }

    /// An offboard setpoint (SET_POSITION_TARGET_LOCAL_NED).
    pub fn set_offboard_setpoint(&mut self, sp: PositionSetpoint) {
        self.offboard = Some(Offboard { time: self.now, sp });
    }

    /// Failsafe: no horizontal position in flight, in a mode that needs one: descend level
    /// (DESCEND).
    pub(super) fn no_position_failsafe(&mut self, est: &Estimate) {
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
    }

    /// OFFBOARD's setpoint while it is fresh (under 1 s old); else the failsafe: hold in
    /// LOITER, and None.
    pub(super) fn offboard_setpoint(&mut self) -> Option<PositionSetpoint> {
        match self.offboard {
            Some(o) if self.now.0.saturating_sub(o.time.0) < 1_000_000 => Some(o.sp),
            _ => {
                self.status(Severity::Warning, "Offboard setpoints lost, holding");
                self.plan_hold_here();
                self.set_mode_internal(FlightMode::Loiter);
                None
            }
        }
    }
}
