//! Quaternion attitude control with reduced attitude first and a yaw weight
//! (Brescianini, Hehn, D'Andrea, "Nonlinear quadrocopter attitude control", ETH 2013), as PX4's
//! `AttitudeControl` uses it: tilt errors are corrected at full gain and yaw only as far as
//! `MC_YAW_WEIGHT` allows, so a large yaw error never costs roll/pitch authority.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::dynamics::{mul_yaw, rotate_z};
use crate::params::AttitudeControlParams;

/// Stateless: `update` is `&self`.
#[derive(Debug, Clone, Default)]
pub struct AttitudeControl;

impl AttitudeControl {
    /// Body-rate setpoint (rad/s, FRD) steering attitude `q` (body to NED) to `q_sp`.
    pub fn update(
        &self,
        p: &AttitudeControlParams,
        q: &UnitQuaternion<f64>,
        q_sp: &UnitQuaternion<f64>,
    ) -> Vector3<f64> {
        let e_z = rotate_z(q.quaternion(), 1.0);
        let e_z_d = rotate_z(q_sp.quaternion(), 1.0);
        // Shortest rotation taking the current thrust axis onto the desired one.
        let q_red = rotation_between_half_way(&e_z, &e_z_d);
        let qd_red = q_red * q;
        // The remaining rotation is (nearly) a pure yaw about body z; weight it.
        let mut q_mix = (qd_red.inverse() * q_sp).into_inner();
        if q_mix.w < 0.0 {
            q_mix = -q_mix;
        }
        let w = q_mix.w.clamp(-1.0, 1.0);
        let z = q_mix.k.clamp(-1.0, 1.0);
        let yw = p.yaw_weight;
        let q_mix_w = UnitQuaternion::new_normalize(Quaternion::new(
            (yw * w.acos()).cos(),
            0.0,
            0.0,
            (yw * z.asin()).sin(),
        ));
        // q_mix_w = [w, 0, 0, z]: the product without its zeros (same bits).
        let qd = UnitQuaternion::new_unchecked(mul_yaw(qd_red.quaternion(), q_mix_w.w, q_mix_w.k));
        let mut qe = (q.inverse() * qd).into_inner();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let eq = 2.0 * qe.imag();
        // The yaw gain acts on the weighted error, so divide the weight back out (as PX4 does)
        // to keep MC_YAW_P the yaw bandwidth.
        let yaw_gain = if yw > 1e-4 { p.yaw_p / yw } else { 0.0 };
        let rate_sp = Vector3::new(p.roll_p * eq.x, p.pitch_p * eq.y, yaw_gain * eq.z);
        let max = Vector3::new(
            p.rollrate_max_deg_s,
            p.pitchrate_max_deg_s,
            p.yawrate_max_deg_s,
        )
        .map(f64::to_radians);
        Vector3::new(
            rate_sp.x.clamp(-max.x, max.x),
            rate_sp.y.clamp(-max.y, max.y),
            rate_sp.z.clamp(-max.z, max.z),
        )
    }
}

/// The shortest rotation taking `src` onto `dst`, as PX4's `Quatf(src, dst)` builds it: the
/// half-way quaternion `[src.dst + |src||dst|, src x dst]`, normalised, and for opposite vectors
/// a half turn about an axis perpendicular to `src`. The same rotation as nalgebra's
/// `rotation_between` to rounding, without its `acos` and `sin_cos` (the attitude loop runs on
/// every IMU sample; those were a third of its time).
fn rotation_between_half_way(src: &Vector3<f64>, dst: &Vector3<f64>) -> UnitQuaternion<f64> {
    let cr = src.cross(dst);
    let dot = src.dot(dst);
    let q = if cr.norm() < 1e-5 && dot < 0.0 {
        let a = src.abs();
        let axis = if a.x < a.y {
            if a.x < a.z {
                Vector3::x()
            } else {
                Vector3::z()
            }
        } else if a.y < a.z {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let c = src.cross(&axis);
        Quaternion::new(0.0, c.x, c.y, c.z)
    } else {
        Quaternion::new(
            dot + (src.norm_squared() * dst.norm_squared()).sqrt(),
            cr.x,
            cr.y,
            cr.z,
        )
    };
    UnitQuaternion::new_normalize(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_half_way_rotation_is_nalgebras_rotation_between() {
        // Given pairs of unit vectors over the sphere (and opposite ones), when the half-way
        // rotation is built, then it takes src onto dst and equals nalgebra's to rounding.
        let mut n = 0;
        for i in 0..12 {
            for j in 0..12 {
                let a = UnitQuaternion::from_euler_angles(0.5 * i as f64, 0.3 * j as f64, 0.1)
                    * Vector3::z();
                let b = UnitQuaternion::from_euler_angles(-0.2 * j as f64, 0.7 * i as f64, 0.4)
                    * Vector3::z();
                let q = rotation_between_half_way(&a, &b);
                assert!((q * a - b).norm() < 1e-12, "{a:?} -> {b:?}");
                if let Some(r) = UnitQuaternion::rotation_between(&a, &b) {
                    assert!(q.angle_to(&r) < 1e-7, "{a:?} -> {b:?}");
                    n += 1;
                }
                let q = rotation_between_half_way(&a, &-a);
                assert!((q * a + a).norm() < 1e-12, "half turn of {a:?}");
            }
        }
        assert!(n > 100);
    }

    #[test]
    fn small_errors_give_proportional_rates() {
        let p = AttitudeControlParams::default();
        let c = AttitudeControl;
        let q = UnitQuaternion::identity();
        let r = c.update(&p, &q, &UnitQuaternion::from_euler_angles(0.05, 0.0, 0.0));
        assert!((r.x - p.roll_p * 0.05).abs() < 1e-3 && r.y.abs() < 1e-9);
        let r = c.update(&p, &q, &UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05));
        assert!((r.z - p.yaw_p * 0.05).abs() < 2e-3, "{r:?}");
    }

    #[test]
    fn large_yaw_error_does_not_disturb_tilt_and_rates_are_limited() {
        let p = AttitudeControlParams::default();
        let c = AttitudeControl;
        let q = UnitQuaternion::identity();
        let r = c.update(&p, &q, &UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0));
        assert!(r.x.abs() < 1e-9 && r.y.abs() < 1e-9);
        assert!(r.z.abs() <= p.yawrate_max_deg_s.to_radians() + 1e-12);
        let r = c.update(&p, &q, &UnitQuaternion::from_euler_angles(1.5, 0.0, 0.0));
        assert!((r.x - p.rollrate_max_deg_s.to_radians()).abs() < 1e-12);
    }
}
