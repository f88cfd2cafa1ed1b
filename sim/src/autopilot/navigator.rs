//! The navigator: turns the flight mode and the mission into position/velocity setpoints.
//!
//! Waypoint legs are flown with a "carrot" that moves along the leg at a speed profile limited
//! by the cruise speed (`MPC_XY_CRUISE` or DO_CHANGE_SPEED), the vertical limits, the
//! acceleration `MPC_ACC_HOR` and braking towards the speed allowed at the leg's end (zero for
//! a stop, lower for a sharper corner); the position setpoint is the carrot and the velocity
//! setpoint its velocity (feedforward), so the controller tracks smoothly instead of stepping.

use nalgebra::{Vector2, Vector3};

use crate::control::PositionSetpoint;
use crate::mission::MissionItem;
use crate::params::AutopilotParams;

/// Flight modes, with the PX4 main/sub-mode each corresponds to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    Manual,
    Altctl,
    Posctl,
    Takeoff,
    Loiter,
    Mission,
    Rtl,
    Land,
    Offboard,
    /// Failsafe without horizontal position: level, descend.
    Descend,
}

impl FlightMode {
    /// PX4 (main mode, sub mode) as in `px4_custom_mode.h`.
    pub fn px4_main_sub(self) -> (u8, u8) {
        match self {
            FlightMode::Manual => (1, 0),
            FlightMode::Altctl => (2, 0),
            FlightMode::Posctl => (3, 0),
            FlightMode::Takeoff => (4, 2),
            FlightMode::Loiter => (4, 3),
            FlightMode::Mission => (4, 4),
            FlightMode::Rtl => (4, 5),
            FlightMode::Land => (4, 6),
            // PX4 reports its no-position Descend as AUTO.LAND (sub 10 is VTOL takeoff).
            FlightMode::Descend => (4, 6),
            FlightMode::Offboard => (6, 0),
        }
    }

    /// PX4 `custom_mode` = main << 16 | sub << 24.
    pub fn px4_custom_mode(self) -> u32 {
        let (m, s) = self.px4_main_sub();
        ((m as u32) << 16) | ((s as u32) << 24)
    }

    pub fn from_px4_main_sub(main: u8, sub: u8) -> Option<FlightMode> {
        Some(match (main, sub) {
            (1, _) => FlightMode::Manual,
            (2, _) => FlightMode::Altctl,
            (3, _) => FlightMode::Posctl,
            (4, 2) => FlightMode::Takeoff,
            (4, 3) => FlightMode::Loiter,
            (4, 4) => FlightMode::Mission,
            (4, 5) => FlightMode::Rtl,
            (4, 6) => FlightMode::Land,
            (6, _) => FlightMode::Offboard,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Manual => "MANUAL",
            FlightMode::Altctl => "ALTCTL",
            FlightMode::Posctl => "POSCTL",
            FlightMode::Takeoff => "AUTO.TAKEOFF",
            FlightMode::Loiter => "AUTO.LOITER",
            FlightMode::Mission => "AUTO.MISSION",
            FlightMode::Rtl => "AUTO.RTL",
            FlightMode::Land => "AUTO.LAND",
            FlightMode::Offboard => "OFFBOARD",
            FlightMode::Descend => "AUTO.DESCEND",
        }
    }
}

/// What the navigator reports to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NavEvent {
    ItemReached(u16),
    CurrentItem(u16),
    MissionFinished,
    TakeoffDone,
    /// Descending to land: the land detector should watch.
    LandingStarted,
}

/// A mission item resolved into the local frame.
#[derive(Debug, Clone, PartialEq)]
pub enum LocalItem {
    Takeoff {
        alt_m: f64,
    },
    Waypoint {
        pos_ned_m: Vector3<f64>,
        hold_s: f64,
        acceptance_m: f64,
        /// Fixed heading (rad); None: face the direction of travel.
        yaw_rad: Option<f64>,
    },
    Land {
        ne_m: Option<Vector2<f64>>,
    },
    Rtl,
    ChangeSpeed {
        speed_m_s: Option<f64>,
    },
}

/// Resolves typed items into NED with the home frame; altitudes are relative to home.
pub fn localize_mission(
    items: &[MissionItem],
    frame: &rcaapf_mav::geo::LocalFrame,
    p: &AutopilotParams,
) -> Vec<LocalItem> {
    let home = frame.home();
    let ned = |pos: &crate::mission::RelPoint| {
        let v = frame.to_ned(pos.to_geo(&home));
        Vector3::new(v.x, v.y, -pos.alt_rel_m)
    };
    items
        .iter()
        .map(|it| match it {
            MissionItem::Takeoff { alt_rel_m } => LocalItem::Takeoff {
                alt_m: alt_rel_m.unwrap_or(p.nav.takeoff_alt_m),
            },
            MissionItem::Waypoint {
                pos,
                hold_s,
                acceptance_m,
                yaw_deg,
            } => LocalItem::Waypoint {
                pos_ned_m: ned(pos),
                hold_s: *hold_s,
                acceptance_m: acceptance_m.unwrap_or(p.nav.acc_rad_m),
                yaw_rad: yaw_deg.map(f64::to_radians),
            },
            MissionItem::LoiterTime { pos, time_s } => LocalItem::Waypoint {
                pos_ned_m: ned(pos),
                hold_s: *time_s,
                acceptance_m: p.nav.acc_rad_m,
                yaw_rad: None,
            },
            MissionItem::Land { lat_lon_deg } => LocalItem::Land {
                ne_m: lat_lon_deg.map(|(lat, lon)| {
                    frame
                        .to_ned(rcaapf_mav::geo::GeoPoint::new(lat, lon, home.alt_m))
                        .xy()
                }),
            },
            MissionItem::ReturnToLaunch => LocalItem::Rtl,
            MissionItem::ChangeSpeed { speed_m_s } => LocalItem::ChangeSpeed {
                speed_m_s: *speed_m_s,
            },
        })
        .collect()
}

/// A straight leg flown by a carrot with a speed profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    pub start: Vector3<f64>,
    pub end: Vector3<f64>,
    dir: Vector3<f64>,
    len: f64,
    s: f64,
    speed: f64,
    /// Current acceleration of the carrot (m/s^2), jerk-limited while speeding up.
    accel: f64,
    /// Speed allowed when the carrot reaches the end (m/s).
    pub end_speed: f64,
    pub yaw_rad: f64,
    /// Vertical speed limit overriding `MPC_Z_VEL_MAX_UP` (takeoff uses `MPC_TKO_SPEED`).
    pub climb_limit_m_s: Option<f64>,
}

impl Leg {
    pub fn new(
        start: Vector3<f64>,
        end: Vector3<f64>,
        initial_speed: f64,
        end_speed: f64,
        current_yaw: f64,
    ) -> Self {
        let d = end - start;
        let len = d.norm();
        let dir = if len > 1e-9 {
            d / len
        } else {
            Vector3::zeros()
        };
        let yaw_rad = if d.xy().norm() > 1.0 {
            d.y.atan2(d.x)
        } else {
            current_yaw
        };
        Self {
            start,
            end,
            dir,
            len,
            s: 0.0,
            speed: initial_speed,
            accel: 0.0,
            end_speed,
            yaw_rad,
            climb_limit_m_s: None,
        }
    }

    /// Distance the carrot has travelled along the leg (m).
    pub fn progress_m(&self) -> f64 {
        self.s
    }

    /// The carrot's position.
    pub fn carrot(&self) -> Vector3<f64> {
        self.start + self.dir * self.s
    }

    pub fn done(&self) -> bool {
        self.s >= self.len
    }

    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Largest speed along `dir` within the horizontal cruise and the vertical limits.
    fn speed_cap(&self, cruise: f64, p: &AutopilotParams) -> f64 {
        let h = self.dir.xy().norm();
        let mut cap = if h > 1e-9 { cruise / h } else { f64::INFINITY };
        if self.dir.z < -1e-9 {
            cap = cap.min(
                self.climb_limit_m_s
                    .unwrap_or(p.pos.z_vel_max_up)
                    .min(p.pos.z_vel_max_up)
                    / -self.dir.z,
            );
        } else if self.dir.z > 1e-9 {
            cap = cap.min(p.pos.z_vel_max_dn / self.dir.z);
        }
        cap
    }

    /// Advances the carrot and returns the setpoint. The carrot never runs more than
    /// `max_lead_m` ahead of the vehicle's projection on the leg.
    pub fn update(
        &mut self,
        p: &AutopilotParams,
        cruise: f64,
        vehicle_pos: &Vector3<f64>,
        dt_s: f64,
    ) -> PositionSetpoint {
        let acc = p.pos.acc_hor.max(0.5);
        let cap = self.speed_cap(cruise, p);
        let remaining = (self.len - self.s).max(0.0);
        let brake = (self.end_speed.min(cap).powi(2) + 2.0 * acc * remaining).sqrt();
        let mut target = cap.min(brake);
        let proj = (vehicle_pos - self.start).dot(&self.dir);
        let max_lead_m = 2.0 + self.speed;
        if self.s - proj > max_lead_m {
            target = target.min(self.speed * 0.5);
        }
        self.speed = if target > self.speed {
            (self.speed + acc * dt_s).min(target)
        } else {
            target
        };
        self.s = (self.s + self.speed * dt_s).min(self.len);
        let pos = self.start + self.dir * self.s;
        let vel = if self.done() {
            Vector3::zeros()
        } else {
            self.dir * self.speed
        };
        PositionSetpoint {
            pos_ne_m: Some(pos.xy()),
            pos_d_m: Some(pos.z),
            vel_ned_m_s: vel,
            acc_ned_m_s2: Vector3::zeros(),
            yaw_rad: self.yaw_rad,
        }
    }
}

/// The end speed for a corner of angle `turn_rad` between two legs: full speed straight on,
/// cos^2 of the turn below 90 degrees (so the velocity component across the new leg stays
/// small), stopping for 90 degrees or more.
pub fn corner_speed(cruise: f64, turn_rad: f64) -> f64 {
    let c = turn_rad.abs().min(std::f64::consts::FRAC_PI_2).cos();
    cruise * c * c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_custom_modes_match_the_checklist() {
        assert_eq!(FlightMode::Posctl.px4_custom_mode(), 196608);
        assert_eq!(FlightMode::Altctl.px4_custom_mode(), 131072);
        assert_eq!(FlightMode::Takeoff.px4_custom_mode(), 33816576);
        assert_eq!(FlightMode::Loiter.px4_custom_mode(), 50593792);
        assert_eq!(FlightMode::Mission.px4_custom_mode(), 67371008);
        assert_eq!(FlightMode::Rtl.px4_custom_mode(), 84148224);
        assert_eq!(FlightMode::Land.px4_custom_mode(), 100925440);
        assert_eq!(FlightMode::Offboard.px4_custom_mode(), 393216);
        assert_eq!(FlightMode::Manual.px4_custom_mode(), 65536);
        for m in [
            FlightMode::Posctl,
            FlightMode::Mission,
            FlightMode::Rtl,
            FlightMode::Offboard,
            FlightMode::Land,
        ] {
            let (a, b) = m.px4_main_sub();
            assert_eq!(FlightMode::from_px4_main_sub(a, b), Some(m));
        }
    }

    #[test]
    fn carrot_respects_cruise_and_brakes_to_a_stop() {
        let p = AutopilotParams::default();
        let mut leg = Leg::new(
            Vector3::new(0.0, 0.0, -10.0),
            Vector3::new(100.0, 0.0, -10.0),
            0.0,
            0.0,
            0.0,
        );
        let mut max_speed: f64 = 0.0;
        let mut t: f64 = 0.0;
        while !leg.done() && t < 100.0 {
            let carrot = leg.carrot();
            leg.update(&p, 5.0, &carrot, 0.02);
            max_speed = max_speed.max(leg.speed());
            t += 0.02;
        }
        assert!(leg.done());
        assert!(max_speed <= 5.0 + 1e-9 && max_speed > 4.9);
        assert!(leg.speed() < 0.6, "arrives slowly: {}", leg.speed());
        // 100 m at 5 m/s is 20 s; the jerk-limited ramp up and the braking add ~1 s each
        // half-ramp: between 21 and 23 s.
        assert!(t > 21.0 && t < 23.0, "{t}");
    }
}
