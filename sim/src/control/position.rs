//! Position P -> velocity PID -> thrust vector with tilt limit -> attitude setpoint, after PX4's
//! `PositionControl` (`mc_pos_control`), in physical units: the velocity PID outputs an
//! acceleration (m/s^2) and the thrust is that acceleration times the mass.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use crate::dynamics::GRAVITY_M_S2;
use crate::params::PositionControlParams;

/// The estimate the controller flies on (never the truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleKinematics {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    /// Acceleration estimate (NED, m/s^2), for the velocity D term.
    pub acc_ned_m_s2: Vector3<f64>,
}

/// A setpoint. `None` position axes are velocity-controlled: the velocity is then the full
/// setpoint; with a position it is a feedforward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    pub pos_ne_m: Option<Vector2<f64>>,
    pub pos_d_m: Option<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    pub acc_ned_m_s2: Vector3<f64>,
    pub yaw_rad: f64,
}

impl PositionSetpoint {
    pub fn hold(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            pos_ne_m: Some(pos_ned_m.xy()),
            pos_d_m: Some(pos_ned_m.z),
            vel_ned_m_s: Vector3::zeros(),
            acc_ned_m_s2: Vector3::zeros(),
            yaw_rad,
        }
    }
}

/// The attitude and collective thrust the lower loops must produce.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub q_sp: UnitQuaternion<f64>,
    pub thrust_n: f64,
    /// The tilt limit or the thrust limits were active.
    pub saturated: bool,
}

/// Position and velocity control. `update` is `&mut self` for the velocity integrator.
#[derive(Debug, Clone)]
pub struct PositionControl {
    mass_kg: f64,
    thrust_max_n: f64,
    vel_int: Vector3<f64>,
    /// Taking off, not yet flying: the tilt limit is `MPC_TILTMAX_LND`. PX4's
    /// `mc_pos_control` applies it while its takeoff state is short of `flight` and flies
    /// everything else, the landing included, under `MPC_TILTMAX_AIR`: a landing held to
    /// 12 deg cannot hold its point in a 4 m/s wind and drifts downwind.
    pub takeoff_ramp: bool,
}

impl PositionControl {
    /// `thrust_max_n`: collective thrust at full motor speed.
    pub fn new(mass_kg: f64, thrust_max_n: f64) -> Self {
        Self {
            mass_kg,
            thrust_max_n,
            vel_int: Vector3::zeros(),
            takeoff_ramp: false,
        }
    }

    pub fn reset(&mut self) {
        self.vel_int = Vector3::zeros();
    }

    /// Velocity setpoint (NED) from the position error, limited as PX4 limits it.
    pub fn velocity_setpoint(
        &self,
        p: &PositionControlParams,
        state: &VehicleKinematics,
        sp: &PositionSetpoint,
    ) -> Vector3<f64> {
        let mut vel = sp.vel_ned_m_s;
        if let Some(ne) = sp.pos_ne_m {
            let e = ne - state.pos_ned_m.xy();
            vel.x += p.xy_p * e.x;
            vel.y += p.xy_p * e.y;
        }
        if let Some(d) = sp.pos_d_m {
            vel.z += p.z_p * (d - state.pos_ned_m.z);
        }
        let xy = vel.xy();
        let n = xy.norm();
        if n > p.xy_vel_max {
            let s = p.xy_vel_max / n;
            vel.x *= s;
            vel.y *= s;
        }
        vel.z = vel.z.clamp(-p.z_vel_max_up, p.z_vel_max_dn);
        vel
    }

    /// One control cycle: returns the attitude and thrust setpoint.
    pub fn update(
        &mut self,
        p: &PositionControlParams,
        state: &VehicleKinematics,
        sp: &PositionSetpoint,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        self.update_inner(p, state, sp, dt_s, false)
    }

    /// Vertical control only, attitude level at the setpoint's yaw: PX4's Descend, flown
    /// when there is no horizontal position or velocity to trust (a dead-reckoned velocity
    /// loop would chase its own drift).
    pub fn update_level(
        &mut self,
        p: &PositionControlParams,
        state: &VehicleKinematics,
        sp: &PositionSetpoint,
        dt_s: f64,
    ) -> AttitudeSetpoint {
        self.update_inner(p, state, sp, dt_s, true)
    }

    fn update_inner(
        &mut self,
        p: &PositionControlParams,
        state: &VehicleKinematics,
        sp: &PositionSetpoint,
        dt_s: f64,
        level: bool,
    ) -> AttitudeSetpoint {
        let vel_sp = self.velocity_setpoint(p, state, sp);
        let kp = Vector3::new(p.xy_vel_p_acc, p.xy_vel_p_acc, p.z_vel_p_acc);
        let ki = Vector3::new(p.xy_vel_i_acc, p.xy_vel_i_acc, p.z_vel_i_acc);
        let kd = Vector3::new(p.xy_vel_d_acc, p.xy_vel_d_acc, p.z_vel_d_acc);
        let vel_err = vel_sp - state.vel_ned_m_s;
        let mut acc_sp = sp.acc_ned_m_s2 + kp.component_mul(&vel_err) + self.vel_int
            - kd.component_mul(&state.acc_ned_m_s2);
        if level {
            acc_sp.x = 0.0;
            acc_sp.y = 0.0;
            self.vel_int.x = 0.0;
            self.vel_int.y = 0.0;
        }

        // Force needed (NED): m (a - g e_z); thrust points along it.
        let f = self.mass_kg * (acc_sp - Vector3::new(0.0, 0.0, GRAVITY_M_S2));
        let up = Vector3::new(0.0, 0.0, -1.0);
        let mut dir = if f.norm() > 1e-6 && f.z < 0.0 {
            f.normalize()
        } else {
            up
        };
        let tilt_max = if self.takeoff_ramp {
            p.tiltmax_air_deg.min(p.tiltmax_lnd_deg)
        } else {
            p.tiltmax_air_deg
        }
        .to_radians();
        let tilt = dir.dot(&up).clamp(-1.0, 1.0).acos();
        let tilt_limited = tilt > tilt_max;
        if tilt_limited {
            let horiz = Vector3::new(dir.x, dir.y, 0.0);
            let h = if horiz.norm() > 1e-9 {
                horiz.normalize()
            } else {
                Vector3::x()
            };
            dir = up * tilt_max.cos() + h * tilt_max.sin();
        }
        // Keep the vertical force (altitude first), as PX4 does.
        let mut thrust = f.z / dir.z;
        let (t_min, t_max) = (p.thr_min * self.thrust_max_n, p.thr_max * self.thrust_max_n);
        let thrust_limited = thrust > t_max || thrust < t_min;
        thrust = thrust.clamp(t_min, t_max);

        // Anti-windup: integrate only the axes whose output is not limited in the direction
        // of the error; the integrator is also bounded to a few m/s^2.
        let dv = ki.component_mul(&vel_err) * dt_s;
        let mut int = self.vel_int;
        if !tilt_limited && !level {
            int.x += dv.x;
            int.y += dv.y;
        }
        let z_pushes_further =
            (thrust >= t_max && vel_err.z < 0.0) || (thrust <= t_min && vel_err.z > 0.0);
        if !z_pushes_further {
            int.z += dv.z;
        }
        let lim = Vector3::new(3.0, 3.0, 4.0);
        self.vel_int = Vector3::new(
            int.x.clamp(-lim.x, lim.x),
            int.y.clamp(-lim.y, lim.y),
            int.z.clamp(-lim.z, lim.z),
        );

        AttitudeSetpoint {
            q_sp: attitude_from_thrust_dir(&dir, sp.yaw_rad),
            thrust_n: thrust,
            saturated: tilt_limited || thrust_limited,
        }
    }
}

/// The attitude whose body -z axis is `thrust_dir` (unit, NED) and whose heading is `yaw_rad`.
pub fn attitude_from_thrust_dir(thrust_dir: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let b_z = -thrust_dir;
    let y_c = Vector3::new(-yaw_rad.sin(), yaw_rad.cos(), 0.0);
    let mut b_x = y_c.cross(&b_z);
    if b_x.norm() < 1e-9 {
        b_x = Vector3::x();
    }
    let b_x = b_x.normalize();
    let b_y = b_z.cross(&b_x);
    let m = Matrix3::from_columns(&[b_x, b_y, b_z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_setpoint_is_level_with_weight_thrust() {
        let p = PositionControlParams::default();
        let mut c = PositionControl::new(1.2, 36.8);
        let state = VehicleKinematics {
            pos_ned_m: Vector3::new(0.0, 0.0, -5.0),
            vel_ned_m_s: Vector3::zeros(),
            acc_ned_m_s2: Vector3::zeros(),
        };
        let out = c.update(
            &p,
            &state,
            &PositionSetpoint::hold(state.pos_ned_m, 0.7),
            0.02,
        );
        assert!((out.thrust_n - 1.2 * GRAVITY_M_S2).abs() < 1e-9);
        let (r, pi, y) = out.q_sp.euler_angles();
        assert!(r.abs() < 1e-12 && pi.abs() < 1e-12 && (y - 0.7).abs() < 1e-12);
    }

    #[test]
    fn tilt_never_exceeds_the_limit_for_any_demand() {
        let p = PositionControlParams::default();
        let mut c = PositionControl::new(1.2, 36.8);
        for &(n, e, d) in &[
            (1000.0, 0.0, 0.0),
            (0.0, -1000.0, -50.0),
            (500.0, 500.0, 100.0),
            (-1e6, 3.0, -1e6),
        ] {
            let state = VehicleKinematics {
                pos_ned_m: Vector3::zeros(),
                vel_ned_m_s: Vector3::zeros(),
                acc_ned_m_s2: Vector3::zeros(),
            };
            let out = c.update(
                &p,
                &state,
                &PositionSetpoint::hold(Vector3::new(n, e, d), 0.0),
                0.02,
            );
            let tilt = (out.q_sp * Vector3::z()).z.acos();
            assert!(tilt <= p.tiltmax_air_deg.to_radians() + 1e-9, "{tilt}");
            assert!(out.thrust_n <= 36.8 + 1e-9);
        }
    }

    #[test]
    fn the_takeoff_tilt_limit_holds_during_the_takeoff_ramp_only() {
        // A point 50 m north asks for the full tilt: MPC_TILTMAX_LND while taking off,
        // MPC_TILTMAX_AIR in flight (a landing included).
        let p = PositionControlParams::default();
        let state = VehicleKinematics {
            pos_ned_m: Vector3::new(0.0, 0.0, -5.0),
            vel_ned_m_s: Vector3::zeros(),
            acc_ned_m_s2: Vector3::zeros(),
        };
        let sp = PositionSetpoint::hold(Vector3::new(50.0, 0.0, -5.0), 0.0);
        let tilt_deg = |takeoff_ramp: bool| {
            let mut c = PositionControl::new(1.2, 36.8);
            c.takeoff_ramp = takeoff_ramp;
            let out = c.update(&p, &state, &sp, 0.02);
            (out.q_sp * Vector3::z()).z.acos().to_degrees()
        };
        assert!(
            (tilt_deg(true) - p.tiltmax_lnd_deg).abs() < 1e-6,
            "{}",
            tilt_deg(true)
        );
        assert!(
            (tilt_deg(false) - p.tiltmax_air_deg).abs() < 1e-6,
            "{}",
            tilt_deg(false)
        );
    }

    #[test]
    fn thrust_direction_convention() {
        // Accelerating north needs nose down (negative pitch) in NED/FRD.
        let q = attitude_from_thrust_dir(&Vector3::new(0.3, 0.0, -1.0).normalize(), 0.0);
        let (_, pitch, _) = q.euler_angles();
        assert!(pitch < 0.0);
    }
}
