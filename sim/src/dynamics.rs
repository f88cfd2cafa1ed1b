//! Rigid-body quadcopter dynamics with first-order motor lag, integrated by fixed-step RK4.
//!
//! Frames: world NED (x north, y east, z down), body FRD (x forward, y right, z down). The
//! attitude quaternion `q` rotates body vectors into NED. Thrust acts along body -z.
//!
//! Equations (per RK4 stage):
//!   p' = v
//!   v' = g e_z + (1/m) (R(q) [0, 0, -sum T_i] + F_drag) + R(q) a_rotor
//!        F_drag = -Cd |v - w| (v - w)                          (bluff body, quadratic)
//!        a_rotor = -mu (T / m g) [u_x, u_y, 0],  u = R(q)^T (v - w)   (rotor drag, body x/y)
//!   q' = 1/2 q (x) [0, w]
//!   J w' = tau - w x J w - c_w w
//!   n_i' = (n_cmd_i - n_i) / tau_m                            T_i = kT n_i^2, Q_i = kQ n_i^2

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};

/// Standard gravity (m/s^2).
pub const GRAVITY_M_S2: f64 = 9.80665;

/// ISA sea-level air density, kg/m^3 (relates `drag_coeff` to PX4's ballistic coefficient).
pub const AIR_DENSITY_KG_M3: f64 = 1.225;

/// The yaw (rad) of `q.euler_angles()` (ZYX), the same bits, without the roll's `atan2`: the
/// compass model and the estimator's heading correction need only the yaw, 50 times a second.
///
/// nalgebra forms the rotation matrix R(q) and, away from gimbal lock (|R_20| < 1), takes
/// pitch = -asin(R_20) and yaw = atan2(R_10 / cos(pitch), R_00 / cos(pitch)) (Slabaugh); at
/// gimbal lock the yaw is 0. The matrix entries are written exactly as nalgebra's
/// `to_rotation_matrix` writes them.
pub fn euler_yaw_rad(q: &UnitQuaternion<f64>) -> f64 {
    let (i, j, k, w) = (q.i, q.j, q.k, q.w);
    let (ww, ii, jj, kk) = (w * w, i * i, j * j, k * k);
    let ij = i * j * 2.0;
    let wk = w * k * 2.0;
    let wj = w * j * 2.0;
    let ik = i * k * 2.0;
    let r20 = ik - wj;
    if r20.abs() < 1.0 {
        let theta_cos = (-r20.asin()).cos();
        let r10 = wk + ij;
        let r00 = ww + ii - jj - kk;
        (r10 / theta_cos).atan2(r00 / theta_cos)
    } else {
        0.0
    }
}

/// Airframe and motor parameters. Defaults: the F450-class frame of bobzwik/Quadcopter_SimCon.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Airframe {
    /// Mass (kg). Default 1.2.
    pub mass_kg: f64,
    /// Principal inertia (kg m^2). Default diag(0.0123, 0.0123, 0.0224).
    pub inertia_kg_m2: [f64; 3],
    /// Distance from the centre to each motor (m). Default 0.16.
    pub arm_m: f64,
    /// Thrust coefficient kT (N/(rad/s)^2). Default 1.076e-5.
    pub thrust_coeff: f64,
    /// Torque coefficient kQ (N m/(rad/s)^2). Default 1.632e-7.
    pub torque_coeff: f64,
    /// Motor speed range (rad/s) when armed. Default 75..925.
    pub motor_speed_min_rad_s: f64,
    pub motor_speed_max_rad_s: f64,
    /// Motor time constant (s). Default 0.015.
    pub motor_tau_s: f64,
    /// Quadratic translational drag coefficient (N/(m/s)^2). Default 0.1.
    pub drag_coeff: f64,
    /// Rotor drag (momentum drag) at hover thrust, 1/s: the body-x/y deceleration per m/s of
    /// body-x/y airspeed, proportional to the thrust (blade flapping and induced drag; Martin &
    /// Salaun 2010). It is what makes a multirotor's accelerometer read its airspeed at low
    /// speed. Default 0.15 (PX4's `EKF2_MCOEF` default).
    pub rotor_drag_per_s: f64,
    /// Linear rotational damping (N m/(rad/s)). Default 1e-4.
    pub rot_damping: f64,
    /// Radius of the vehicle including propellers, for collisions (m). Default 0.3.
    pub radius_m: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Self {
            mass_kg: 1.2,
            inertia_kg_m2: [0.0123, 0.0123, 0.0224],
            arm_m: 0.16,
            thrust_coeff: 1.076e-5,
            torque_coeff: 1.632e-7,
            motor_speed_min_rad_s: 75.0,
            motor_speed_max_rad_s: 925.0,
            motor_tau_s: 0.015,
            drag_coeff: 0.1,
            rotor_drag_per_s: 0.15,
            rot_damping: 1e-4,
            radius_m: 0.3,
        }
    }
}

impl Airframe {
    pub fn inertia(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.inertia_kg_m2))
    }
    /// Thrust of one motor at its maximum speed (N).
    pub fn motor_thrust_max_n(&self) -> f64 {
        self.thrust_coeff * self.motor_speed_max_rad_s.powi(2)
    }
    pub fn motor_thrust_min_n(&self) -> f64 {
        self.thrust_coeff * self.motor_speed_min_rad_s.powi(2)
    }
    /// Motor positions in the body frame (x, y) for the PX4 quad-X order:
    /// 1 front-right (CCW), 2 rear-left (CCW), 3 front-left (CW), 4 rear-right (CW).
    pub fn motor_xy_m(&self) -> [(f64, f64); 4] {
        let a = self.arm_m * std::f64::consts::FRAC_1_SQRT_2;
        [(a, a), (-a, -a), (a, -a), (-a, a)]
    }
    /// Reaction-torque sign of each motor about body z (+1: its drag torque yaws the body
    /// clockwise seen from above, i.e. positive about FRD z). CCW props push the body CW.
    pub const MOTOR_YAW_DIR: [f64; 4] = [1.0, 1.0, -1.0, -1.0];

    /// Checks that every value is physically meaningful.
    ///
    /// # Errors
    /// [`AirframeError`] naming the first field that is not.
    pub fn validate(&self) -> Result<(), AirframeError> {
        let pos = |v: f64, n: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(AirframeError::OutOfRange {
                    field: n.to_string(),
                    allowed: "a positive number",
                    value: v,
                })
            }
        };
        pos(self.mass_kg, "mass_kg")?;
        for (i, j) in self.inertia_kg_m2.iter().enumerate() {
            pos(*j, &format!("inertia_kg_m2[{i}]"))?;
        }
        pos(self.arm_m, "arm_m")?;
        pos(self.thrust_coeff, "thrust_coeff")?;
        pos(self.torque_coeff, "torque_coeff")?;
        pos(self.motor_speed_max_rad_s, "motor_speed_max_rad_s")?;
        pos(self.motor_tau_s, "motor_tau_s")?;
        pos(self.radius_m, "radius_m")?;
        if !(self.motor_speed_min_rad_s >= 0.0
            && self.motor_speed_min_rad_s < self.motor_speed_max_rad_s)
        {
            return Err(AirframeError::OutOfRange {
                field: "motor_speed_min_rad_s".into(),
                allowed: "in [0, motor_speed_max_rad_s)",
                value: self.motor_speed_min_rad_s,
            });
        }
        for (field, value) in [
            ("drag_coeff", self.drag_coeff),
            ("rotor_drag_per_s", self.rotor_drag_per_s),
            ("rot_damping", self.rot_damping),
        ] {
            if !(value >= 0.0) {
                return Err(AirframeError::OutOfRange {
                    field: field.into(),
                    allowed: ">= 0",
                    value,
                });
            }
        }
        let thrust_to_weight = 4.0 * self.motor_thrust_max_n() / (self.mass_kg * GRAVITY_M_S2);
        if 4.0 * self.motor_thrust_max_n() < 1.2 * self.mass_kg * GRAVITY_M_S2 {
            return Err(AirframeError::CannotLift { thrust_to_weight });
        }
        Ok(())
    }
}

/// Why an [`Airframe`] is not physically meaningful.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AirframeError {
    #[error("{field} must be {allowed}, got {value}")]
    OutOfRange {
        field: String,
        allowed: &'static str,
        value: f64,
    },
    #[error("the motors cannot lift the vehicle (thrust/weight {thrust_to_weight:.2} < 1.2)")]
    CannotLift { thrust_to_weight: f64 },
}

/// The full simulated state (ground truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    /// Body (FRD) to NED rotation.
    pub q_nb: UnitQuaternion<f64>,
    /// Body angular rate (rad/s, FRD).
    pub omega_b_rad_s: Vector3<f64>,
    /// Motor speeds (rad/s).
    pub motor_rad_s: Vector4<f64>,
    /// Acceleration of the last step (NED, m/s^2), for the accelerometer.
    pub acc_ned_m_s2: Vector3<f64>,
    /// Body rate of the last step (rad/s, FRD), for the gyro (zero while resting on the
    /// ground).
    pub gyro_rate_b_rad_s: Vector3<f64>,
    /// On the ground with the weight carried by the ground.
    pub on_ground: bool,
    /// Velocity change of a touchdown in the last step: the ground stopping the vehicle that
    /// came down onto it (NED, m/s; in `acc_ned_m_s2` too). Zero in the air and at rest.
    pub impact_dv_ned_m_s: Vector3<f64>,
}

impl RigidBodyState {
    pub fn at_rest(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            pos_ned_m,
            vel_ned_m_s: Vector3::zeros(),
            q_nb: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            omega_b_rad_s: Vector3::zeros(),
            motor_rad_s: Vector4::zeros(),
            acc_ned_m_s2: Vector3::zeros(),
            gyro_rate_b_rad_s: Vector3::zeros(),
            on_ground: pos_ned_m.z >= 0.0,
            impact_dv_ned_m_s: Vector3::zeros(),
        }
    }

    /// Roll, pitch, yaw (rad), ZYX Euler angles.
    pub fn euler_rad(&self) -> (f64, f64, f64) {
        self.q_nb.euler_angles()
    }

    /// Angle between body -z and world up (rad).
    pub fn tilt_rad(&self) -> f64 {
        let z_b = rotate_z(self.q_nb.quaternion(), 1.0);
        z_b.z.clamp(-1.0, 1.0).acos()
    }

    /// Collective thrust (N) and body torque (N m) of the current motor speeds.
    pub fn motor_wrench(&self, af: &Airframe) -> (f64, Vector3<f64>) {
        wrench(af, &self.motor_rad_s)
    }
}

fn wrench(af: &Airframe, n: &Vector4<f64>) -> (f64, Vector3<f64>) {
    let xy = af.motor_xy_m();
    let mut thrust = 0.0;
    let mut tau = Vector3::zeros();
    for i in 0..4 {
        let t = af.thrust_coeff * n[i] * n[i];
        let q = af.torque_coeff * n[i] * n[i];
        thrust += t;
        // Force (0, 0, -t) at (x, y, 0): torque = r x F = (-y * -t ... ) -> (-y t, x t, 0)
        tau.x += -xy[i].1 * t;
        tau.y += xy[i].0 * t;
        tau.z += Airframe::MOTOR_YAW_DIR[i] * q;
    }
    (thrust, tau)
}

#[derive(Clone, Copy)]
struct Deriv {
    dp: Vector3<f64>,
    dv: Vector3<f64>,
    dq: Quaternion<f64>,
    dw: Vector3<f64>,
    dn: Vector4<f64>,
}

/// `R(q) v` for `v = [0, 0, z]`: nalgebra's `v + w t + u x t`, `t = 2 u x v` (`u` the vector
/// part, `w` the scalar part of `q`), with the products by `v`'s zeros left out. Adding or
/// subtracting an exact zero leaves a value unchanged, so this is the same rotation, bit for
/// bit (the sign of a zero result aside). Like nalgebra's, it does not assume |q| = 1 beyond
/// the formula: the RK4 stages rotate by their unnormalised quaternions.
#[inline]
pub(crate) fn rotate_z(q: &Quaternion<f64>, z: f64) -> Vector3<f64> {
    let (ux, uy, uz, w) = (q.i, q.j, q.k, q.w);
    let tx = (uy * z) * 2.0;
    let ty = -(ux * z) * 2.0;
    Vector3::new(tx * w - uz * ty, ty * w + uz * tx, (ux * ty - uy * tx) + z)
}

/// `R(q) v` for `v = [x, y, 0]`, as [`rotate_z`] (nalgebra's formula without `v`'s zero).
#[inline]
pub(crate) fn rotate_xy(q: &Quaternion<f64>, x: f64, y: f64) -> Vector3<f64> {
    let (ux, uy, uz, w) = (q.i, q.j, q.k, q.w);
    let t = Vector3::new(-(uz * y), uz * x, ux * y - uy * x) * 2.0;
    let c = Vector3::new(
        uy * t.z - uz * t.y,
        uz * t.x - ux * t.z,
        ux * t.y - uy * t.x,
    );
    Vector3::new(t.x * w + c.x + x, t.y * w + c.y + y, t.z * w + c.z)
}

/// `q (x) [0, w]`: nalgebra's Hamilton product with the scalar part of the right factor zero,
/// its products left out (same bits, as in [`rotate_z`]).
#[inline]
pub(crate) fn mul_pure(q: &Quaternion<f64>, w: &Vector3<f64>) -> Quaternion<f64> {
    let (qi, qj, qk, qw) = (q.i, q.j, q.k, q.w);
    Quaternion::new(
        -(qi * w.x) - qj * w.y - qk * w.z,
        qw * w.x + qj * w.z - qk * w.y,
        qw * w.y - qi * w.z + qk * w.x,
        qw * w.z + qi * w.y - qj * w.x,
    )
}

/// `q (x) [w, 0, 0, z]` (a rotation about z on the right): nalgebra's Hamilton product with
/// the products by the right factor's zeros left out (same bits, as in [`rotate_z`]).
#[inline]
pub(crate) fn mul_yaw(q: &Quaternion<f64>, w: f64, z: f64) -> Quaternion<f64> {
    let (qi, qj, qk, qw) = (q.i, q.j, q.k, q.w);
    Quaternion::new(
        qw * w - qk * z,
        qi * w + qj * z,
        qj * w - qi * z,
        qw * z + qk * w,
    )
}

/// `from_euler_angles(0, 0, yaw) * q` (a rotation about NED z on the left): nalgebra's
/// quaternion [cos(yaw/2), 0, 0, sin(yaw/2)] (its roll and pitch terms are sin 0 = 0 and
/// cos 0 = 1) and the product, without the zero terms or the two sin_cos of zero (same bits).
#[inline]
pub(crate) fn yaw_mul(yaw_rad: f64, q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (sy, cy) = (yaw_rad * 0.5).sin_cos();
    let (qi, qj, qk, qw) = (q.i, q.j, q.k, q.w);
    UnitQuaternion::new_unchecked(Quaternion::new(
        cy * qw - sy * qk,
        cy * qi - sy * qj,
        cy * qj + sy * qi,
        cy * qk + sy * qw,
    ))
}

/// Precomputed quantities for the integrator.
#[derive(Debug, Clone)]
pub struct Dynamics {
    pub airframe: Airframe,
    /// The principal inertia (kg m^2) and its inverse, as diagonals: `J w` is `j.component_mul(w)`
    /// (the dense 3x3 products with the zeros gave the same bits, at 4x the cost per RK4 stage).
    inertia_diag: Vector3<f64>,
    inertia_inv_diag: Vector3<f64>,
}

/// Outcome of touching the ground in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    pub vertical_speed_m_s: f64,
    pub tilt_rad: f64,
}

impl Dynamics {
    pub fn new(airframe: Airframe) -> Self {
        let inertia_diag = Vector3::from(airframe.inertia_kg_m2);
        let inertia_inv_diag = inertia_diag.map(|j| 1.0 / j);
        Self {
            airframe,
            inertia_diag,
            inertia_inv_diag,
        }
    }

    /// Inlined into [`Dynamics::step`]: its four calls per step were 12 % of the step's
    /// instructions in the call and the returned struct alone.
    #[inline(always)]
    fn deriv(
        &self,
        v: &Vector3<f64>,
        q: &Quaternion<f64>,
        w: &Vector3<f64>,
        n: &Vector4<f64>,
        n_cmd: &Vector4<f64>,
        wind_ned_m_s: &Vector3<f64>,
    ) -> Deriv {
        let af = &self.airframe;
        let (thrust, tau) = wrench(af, n);
        let uq = UnitQuaternion::new_unchecked(*q);
        let v_rel = v - wind_ned_m_s;
        let drag = -af.drag_coeff * v_rel.norm() * v_rel;
        let f_thrust = rotate_z(q, -thrust);
        let u_b = uq.inverse() * v_rel;
        let rotor = rotate_xy(q, u_b.x, u_b.y)
            * (-af.rotor_drag_per_s * thrust / (af.mass_kg * GRAVITY_M_S2));
        let dv = Vector3::new(0.0, 0.0, GRAVITY_M_S2) + (f_thrust + drag) / af.mass_kg + rotor;
        let dq = mul_pure(q, w) * 0.5;
        let dw = self.inertia_inv_diag.component_mul(
            &(tau - w.cross(&self.inertia_diag.component_mul(w)) - af.rot_damping * w),
        );
        let dn = (n_cmd - n) / af.motor_tau_s;
        Deriv {
            dp: *v,
            dv,
            dq,
            dw,
            dn,
        }
    }

    /// Advances the state by `dt_s` with motor speed commands `motor_cmd_rad_s` (already
    /// saturated by the mixer, or zero when disarmed) and the wind. Ground contact is applied
    /// after the step; a returned [`Touchdown`] reports the speed of an impact.
    pub fn step(
        &self,
        s: &mut RigidBodyState,
        motor_cmd_rad_s: &Vector4<f64>,
        wind_ned_m_s: &Vector3<f64>,
        dt_s: f64,
    ) -> Option<Touchdown> {
        let (p0, v0, q0, w0, n0) = (
            s.pos_ned_m,
            s.vel_ned_m_s,
            *s.q_nb.quaternion(),
            s.omega_b_rad_s,
            s.motor_rad_s,
        );
        let k1 = self.deriv(&v0, &q0, &w0, &n0, motor_cmd_rad_s, wind_ned_m_s);
        let h = 0.5 * dt_s;
        let k2 = self.deriv(
            &(v0 + k1.dv * h),
            &(q0 + k1.dq * h),
            &(w0 + k1.dw * h),
            &(n0 + k1.dn * h),
            motor_cmd_rad_s,
            wind_ned_m_s,
        );
        let k3 = self.deriv(
            &(v0 + k2.dv * h),
            &(q0 + k2.dq * h),
            &(w0 + k2.dw * h),
            &(n0 + k2.dn * h),
            motor_cmd_rad_s,
            wind_ned_m_s,
        );
        let k4 = self.deriv(
            &(v0 + k3.dv * dt_s),
            &(q0 + k3.dq * dt_s),
            &(w0 + k3.dw * dt_s),
            &(n0 + k3.dn * dt_s),
            motor_cmd_rad_s,
            wind_ned_m_s,
        );
        let c = dt_s / 6.0;
        s.pos_ned_m = p0 + (k1.dp + k2.dp * 2.0 + k3.dp * 2.0 + k4.dp) * c;
        s.vel_ned_m_s = v0 + (k1.dv + k2.dv * 2.0 + k3.dv * 2.0 + k4.dv) * c;
        s.q_nb =
            UnitQuaternion::new_normalize(q0 + (k1.dq + k2.dq * 2.0 + k3.dq * 2.0 + k4.dq) * c);
        s.omega_b_rad_s = w0 + (k1.dw + k2.dw * 2.0 + k3.dw * 2.0 + k4.dw) * c;
        s.motor_rad_s = n0 + (k1.dn + k2.dn * 2.0 + k3.dn * 2.0 + k4.dn) * c;
        s.acc_ned_m_s2 = (s.vel_ned_m_s - v0) / dt_s;
        s.gyro_rate_b_rad_s = s.omega_b_rad_s;
        self.ground_contact(s, &v0, &q0, dt_s)
    }

    /// The ground is the plane down = 0 (flat terrain at home altitude). It pushes back but
    /// never pulls: the vehicle rests on it while its thrust is below its weight.
    ///
    /// What the ground does within the step shows in the step's acceleration (the IMU's
    /// truth): a touchdown's velocity change is a deceleration an inertial navigator must feel,
    /// or it keeps flying at the touchdown velocity.
    ///
    /// `q0` is the attitude at the start of the step (normalised here, only when it is used:
    /// in the air, the common case, this is one comparison).
    fn ground_contact(
        &self,
        s: &mut RigidBodyState,
        v0: &Vector3<f64>,
        q0: &Quaternion<f64>,
        dt_s: f64,
    ) -> Option<Touchdown> {
        if s.pos_ned_m.z < 0.0 {
            s.on_ground = false;
            s.impact_dv_ned_m_s = Vector3::zeros();
            return None;
        }
        let v_free = s.vel_ned_m_s;
        let af = &self.airframe;
        let (thrust, _) = s.motor_wrench(af);
        let lifting =
            thrust * rotate_z(s.q_nb.quaternion(), 1.0).z.abs() > af.mass_kg * GRAVITY_M_S2;
        let impact = (!s.on_ground).then(|| Touchdown {
            vertical_speed_m_s: s.vel_ned_m_s.z.max(0.0),
            tilt_rad: s.tilt_rad(),
        });
        s.pos_ned_m.z = 0.0;
        if s.vel_ned_m_s.z > 0.0 {
            s.vel_ned_m_s.z = 0.0;
        }
        if !lifting {
            // Resting: friction stops sliding, and the airframe tips level onto its legs at
            // up to 20 deg/s from where it was at the start of the step (the motors' torque
            // does not turn it on the ground), a rate the gyro sees. (Settling level within a
            // step would be a gyro spike the still-armed rate controller answers with full
            // torque.)
            s.on_ground = true;
            s.vel_ned_m_s = Vector3::zeros();
            s.omega_b_rad_s = Vector3::zeros();
            let q0 = UnitQuaternion::new_normalize(*q0);
            let yaw = euler_yaw_rad(&q0);
            let to_level =
                (q0.inverse() * UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)).scaled_axis();
            let max_step = 20f64.to_radians() * dt_s;
            let step = if to_level.norm() > max_step {
                to_level * (max_step / to_level.norm())
            } else {
                to_level
            };
            s.q_nb = q0 * UnitQuaternion::from_scaled_axis(step);
            s.gyro_rate_b_rad_s = step / dt_s;
        }
        s.acc_ned_m_s2 = (s.vel_ned_m_s - v0) / dt_s;
        s.impact_dv_ned_m_s = if impact.is_some() {
            s.vel_ned_m_s - v_free
        } else {
            Vector3::zeros()
        };
        impact
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover_speed(af: &Airframe) -> f64 {
        (af.mass_kg * GRAVITY_M_S2 / (4.0 * af.thrust_coeff)).sqrt()
    }

    #[test]
    fn sparse_rotations_are_the_bits_of_nalgebras() {
        // The integrator's shortcuts for vectors and quaternions with zeros must match the
        // general products bit for bit, for unnormalised quaternions too (RK4 stages).
        for k in 0..3000 {
            let f = k as f64;
            let q = Quaternion::new(
                (f * 0.37).sin(),
                (f * 0.11).cos() * 0.7,
                (f * 0.53).sin() * 1.3,
                (f * 0.07).cos() - 0.2,
            );
            let uq = UnitQuaternion::new_unchecked(q);
            let (x, y, z) = (
                (f * 0.3).sin() * 7.0,
                (f * 0.9).cos() * 3.0,
                -(f * 0.01) - 1.0,
            );
            let w = Vector3::new((f * 0.2).cos(), (f * 0.4).sin() * 2.0, (f * 0.05).sin());
            let bits = |v: Vector3<f64>| v.map(|c| (c + 0.0).to_bits());
            assert_eq!(bits(rotate_z(&q, z)), bits(uq * Vector3::new(0.0, 0.0, z)));
            assert_eq!(
                bits(rotate_xy(&q, x, y)),
                bits(uq * Vector3::new(x, y, 0.0))
            );
            let (a, b) = (mul_pure(&q, &w), q * Quaternion::new(0.0, w.x, w.y, w.z));
            assert_eq!(
                a.coords.map(|c| (c + 0.0).to_bits()),
                b.coords.map(|c| (c + 0.0).to_bits())
            );
            let (a, b) = (
                yaw_mul(z, &uq).into_inner(),
                (UnitQuaternion::from_euler_angles(0.0, 0.0, z) * uq).into_inner(),
            );
            assert_eq!(
                a.coords.map(|c| (c + 0.0).to_bits()),
                b.coords.map(|c| (c + 0.0).to_bits())
            );
            let (a, b) = (mul_yaw(&q, x, y), q * Quaternion::new(x, 0.0, 0.0, y));
            assert_eq!(
                a.coords.map(|c| (c + 0.0).to_bits()),
                b.coords.map(|c| (c + 0.0).to_bits())
            );
        }
    }

    #[test]
    fn euler_yaw_is_the_bits_of_nalgebras_euler_angles() {
        // Sweep attitudes, with the gimbal-lock edges, for the compass's yaw-only shortcut.
        let mut qs = vec![
            UnitQuaternion::identity(),
            UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.3),
            UnitQuaternion::from_euler_angles(0.2, -std::f64::consts::FRAC_PI_2, -1.0),
        ];
        for k in 0..2000 {
            let f = k as f64;
            let (r, p, y) = (
                (f * 0.37).sin() * 3.1,
                (f * 0.11).cos() * 1.6,
                f * 0.731 - 700.0,
            );
            let q = UnitQuaternion::from_euler_angles(r, p, y);
            qs.push(q);
            // Slightly non-unit, as an integrated attitude is between normalisations.
            qs.push(UnitQuaternion::new_unchecked(
                q.into_inner() * (1.0 + 1e-12 * f),
            ));
        }
        for q in qs {
            assert_eq!(
                euler_yaw_rad(&q).to_bits(),
                q.euler_angles().2.to_bits(),
                "{q:?}"
            );
        }
    }

    #[test]
    fn hover_speed_matches_reference() {
        // REFERENCE.md: hover ~523 rad/s, thrust/weight ~3.1.
        let af = Airframe::default();
        assert!((hover_speed(&af) - 522.9).abs() < 1.0);
        let tw = 4.0 * af.motor_thrust_max_n() / (af.mass_kg * GRAVITY_M_S2);
        assert!((tw - 3.13).abs() < 0.05, "{tw}");
    }

    #[test]
    fn free_fall_matches_analytic_and_stops_at_ground() {
        let dynamics = Dynamics::new(Airframe {
            drag_coeff: 0.0,
            rotor_drag_per_s: 0.0,
            ..Airframe::default()
        });
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -20.0), 0.0);
        let dt = 0.002;
        for _ in 0..500 {
            dynamics.step(&mut s, &Vector4::zeros(), &Vector3::zeros(), dt);
        }
        // 1 s of free fall: 4.903 m, 9.807 m/s (RK4 is exact for constant acceleration).
        assert!((s.pos_ned_m.z - (-20.0 + 0.5 * GRAVITY_M_S2)).abs() < 1e-9);
        assert!((s.vel_ned_m_s.z - GRAVITY_M_S2).abs() < 1e-9);
        let mut touchdown = None;
        for _ in 0..2000 {
            touchdown =
                touchdown.or(dynamics.step(&mut s, &Vector4::zeros(), &Vector3::zeros(), dt));
        }
        assert_eq!(s.pos_ned_m.z, 0.0);
        assert!(s.on_ground);
        let td = touchdown.expect("an impact was reported");
        assert!((td.vertical_speed_m_s - (2.0 * GRAVITY_M_S2 * 20.0).sqrt()).abs() < 0.1);
    }

    #[test]
    fn rotor_drag_decelerates_the_body_x_y_airspeed_in_proportion_to_thrust() {
        let af = Airframe {
            drag_coeff: 0.0,
            rotor_drag_per_s: 0.15,
            ..Airframe::default()
        };
        let n = hover_speed(&af);
        let dynamics = Dynamics::new(af);
        let accel = |vel: Vector3<f64>, wind: Vector3<f64>, n: f64| {
            let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -10.0), 0.0);
            s.vel_ned_m_s = vel;
            s.motor_rad_s = Vector4::repeat(n);
            let dt = 1e-4;
            dynamics.step(&mut s, &Vector4::repeat(n), &wind, dt);
            (s.vel_ned_m_s - vel) / dt
        };
        // At hover thrust: -0.15 1/s x 2 m/s airspeed, along body x only.
        let a = accel(Vector3::new(2.0, 0.0, 0.0), Vector3::zeros(), n);
        assert!(
            (a.x + 0.3).abs() < 1e-3 && a.y.abs() < 1e-9 && a.z.abs() < 1e-3,
            "{a}"
        );
        // Air moving past a hovering vehicle is the same airspeed.
        let b = accel(Vector3::zeros(), Vector3::new(-2.0, 0.0, 0.0), n);
        assert!((b - a).norm() < 1e-3, "{b} against {a}");
        // Half the thrust (motor speed / sqrt 2), half the rotor drag.
        let c = accel(
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::zeros(),
            n / 2f64.sqrt(),
        );
        assert!((c.x + 0.15).abs() < 1e-3, "{c}");
    }

    #[test]
    fn hover_thrust_holds_altitude_and_quaternion_stays_unit() {
        let af = Airframe::default();
        let n = hover_speed(&af);
        let dynamics = Dynamics::new(af);
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -10.0), 0.3);
        s.motor_rad_s = Vector4::repeat(n);
        for _ in 0..5000 {
            dynamics.step(&mut s, &Vector4::repeat(n), &Vector3::zeros(), 0.002);
            assert!((s.q_nb.quaternion().norm() - 1.0).abs() < 1e-12);
        }
        assert!((s.pos_ned_m.z + 10.0).abs() < 1e-6, "{}", s.pos_ned_m.z);
        assert!(s.omega_b_rad_s.norm() < 1e-9);
    }

    #[test]
    fn differential_thrust_rolls_right_and_yaw_sign_is_consistent() {
        let af = Airframe::default();
        let n = hover_speed(&af);
        let dynamics = Dynamics::new(af.clone());
        // More thrust on the left motors (2 rear-left, 3 front-left) rolls right (+x body).
        let cmd = Vector4::new(n - 20.0, n + 20.0, n + 20.0, n - 20.0);
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -10.0), 0.0);
        s.motor_rad_s = cmd;
        dynamics.step(&mut s, &cmd, &Vector3::zeros(), 0.002);
        assert!(s.omega_b_rad_s.x > 0.0 && s.omega_b_rad_s.y.abs() < 1e-9);
        // Faster CCW motors (1, 2) yaw the body clockwise (+z FRD).
        let cmd = Vector4::new(n + 20.0, n + 20.0, n - 20.0, n - 20.0);
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -10.0), 0.0);
        s.motor_rad_s = cmd;
        dynamics.step(&mut s, &cmd, &Vector3::zeros(), 0.002);
        assert!(s.omega_b_rad_s.z > 0.0 && s.omega_b_rad_s.x.abs() < 1e-9);
    }
}
