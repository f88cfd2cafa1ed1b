//! The mission executor: the mission list, its current item, and the maneuvers each item
//! plans when it starts; an item is reached when its maneuvers are done.

use nalgebra::Vector3;

use super::{navigator, Autopilot, AutopilotEvent, CommandError, FlightMode, LandedState, Leg};
use super::{LocalItem, Maneuver, Severity};
use crate::mission::MissionItem;

impl Autopilot {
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

    pub(super) fn start_mission_at(&mut self, seq: u16, arm: bool) -> Result<(), CommandError> {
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

    pub(super) fn item_reached(&mut self) {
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
    pub(super) fn mission_tick(&mut self) {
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
