//! The land detector: on the ground, in the air, taking off or landing, from the estimate
//! and the thrust the controller asks for (PX4's land detector, simplified).

use super::{Autopilot, AutopilotEvent, Estimate, FlightMode, LandedState, Maneuver, Severity};
use crate::control::PositionSetpoint;
use crate::dynamics::GRAVITY_M_S2;

impl Autopilot {
    /// Whether the vehicle leaves the ground for setpoint `sp`: only a leg (a take-off's
    /// climb, a mission's first leg) or an offboard setpoint leaves it, never a hold (armed in
    /// LOITER or ALTCTL on the ground it stays there, whatever the estimate's vertical drift
    /// does to the held altitude), and only when the setpoint asks to climb above where the
    /// estimate has the vehicle (not above the origin: with the estimate 2 m or more under the
    /// ground, the climb's carrot, which leads the vehicle by at most 2 m, stayed at 0 m and
    /// the vehicle on the ground, 56 s on seed 4956192401303279148 of
    /// mission_plans/no_fault.toml).
    pub(super) fn leaves_ground(&self, sp: &PositionSetpoint, est: &Estimate) -> bool {
        let may_leave = self.mode == FlightMode::Offboard
            || matches!(self.plan.front(), Some(Maneuver::Fly { .. }));
        may_leave
            && (sp.pos_d_m.is_some_and(|d| d < est.pos_ned_m.z - 0.3) || sp.vel_ned_m_s.z < -0.1)
    }

    /// Descending level (no horizontal control): PX4's Descend, and any landing without a
    /// horizontal position to hold (a LAND after GPS loss must not chase a drifting estimate).
    pub(super) fn level_descent(&self) -> bool {
        match self.plan.front() {
            Some(Maneuver::Descend { ne: None, .. }) => true,
            Some(Maneuver::Descend { .. }) => !self.estimate().hpos_valid,
            _ => false,
        }
    }

    pub(super) fn land_detector(&mut self, dt: f64, est: &Estimate) {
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
}
