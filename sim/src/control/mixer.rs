//! Quad-X mixer with roll/pitch priority over collective thrust and yaw.

use nalgebra::{Vector3, Vector4};

use crate::dynamics::Airframe;

const ROLL: [f64; 4] = [-1.0, 1.0, 1.0, -1.0];
const PITCH: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

/// Maps a collective thrust and body torque to motor speed commands.
#[derive(Debug, Clone)]
pub struct Mixer {
    kt: f64,
    arm_xy_m: f64,
    /// kQ / kT (m): yaw torque per newton of thrust difference.
    yaw_arm_m: f64,
    yaw_dir: [f64; 4],
    t_min_n: f64,
    t_max_n: f64,
    n_min: f64,
    n_max: f64,
}

/// The mixer's output, with what it had to give up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixerOutput {
    pub motor_cmd_rad_s: Vector4<f64>,
    /// Roll/pitch torque had to be scaled down (the rate integrators should freeze).
    pub rp_saturated: bool,
    /// Share of the requested yaw torque that was applied, in [0, 1].
    pub yaw_fraction: f64,
    /// The collective was moved to make room for roll/pitch.
    pub thrust_shifted: bool,
}

impl Mixer {
    pub fn new(af: &Airframe) -> Self {
        Self {
            kt: af.thrust_coeff,
            arm_xy_m: af.arm_m * std::f64::consts::FRAC_1_SQRT_2,
            yaw_arm_m: af.torque_coeff / af.thrust_coeff,
            yaw_dir: Airframe::MOTOR_YAW_DIR,
            t_min_n: af.motor_thrust_min_n(),
            t_max_n: af.motor_thrust_max_n(),
            n_min: af.motor_speed_min_rad_s,
            n_max: af.motor_speed_max_rad_s,
        }
    }

    /// Mixes `thrust_n` (collective, >= 0) and `torque_b_nm` into motor speeds.
    ///
    /// Priority when saturated, as PX4's multicopter mixer without air-mode: roll and pitch
    /// are kept (scaled down only if their spread alone exceeds the motor range), the
    /// collective is shifted to make room for them, and yaw gets what headroom is left.
    pub fn mix(&self, thrust_n: f64, torque_b_nm: &Vector3<f64>) -> MixerOutput {
        let thrust_n = if thrust_n.is_finite() {
            thrust_n.max(0.0)
        } else {
            0.0
        };
        let tau = torque_b_nm.map(|t| if t.is_finite() { t } else { 0.0 });
        let mut rp = [0.0; 4];
        for i in 0..4 {
            rp[i] = (ROLL[i] * tau.x + PITCH[i] * tau.y) / (4.0 * self.arm_xy_m);
        }
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in rp {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let span = hi - lo;
        let avail = self.t_max_n - self.t_min_n;
        let mut rp_saturated = false;
        if span > avail {
            let k = avail / span;
            for v in &mut rp {
                *v *= k;
            }
            lo *= k;
            hi *= k;
            rp_saturated = true;
        }
        let base_req = thrust_n / 4.0;
        let base = base_req.clamp(
            self.t_min_n - lo,
            (self.t_max_n - hi).max(self.t_min_n - lo),
        );
        let thrust_shifted = (base - base_req).abs() > 1e-12;
        // Yaw: the largest k in [0, 1] keeping every motor in range.
        let mut k = 1.0_f64;
        let mut y = [0.0; 4];
        for i in 0..4 {
            y[i] = self.yaw_dir[i] * tau.z / (4.0 * self.yaw_arm_m);
            let t = base + rp[i];
            if y[i] > 0.0 {
                k = k.min(((self.t_max_n - t) / y[i]).max(0.0));
            } else if y[i] < 0.0 {
                k = k.min(((self.t_min_n - t) / y[i]).max(0.0));
            }
        }
        let mut cmd = Vector4::zeros();
        for i in 0..4 {
            let t = (base + rp[i] + k * y[i]).clamp(self.t_min_n, self.t_max_n);
            cmd[i] = (t / self.kt).sqrt().clamp(self.n_min, self.n_max);
        }
        MixerOutput {
            motor_cmd_rad_s: cmd,
            rp_saturated,
            yaw_fraction: k,
            thrust_shifted,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::RigidBodyState;

    #[test]
    fn unsaturated_mix_reproduces_the_requested_wrench() {
        let af = Airframe::default();
        let mixer = Mixer::new(&af);
        let tau = Vector3::new(0.05, -0.03, 0.01);
        let out = mixer.mix(12.0, &tau);
        let mut s = RigidBodyState::at_rest(Vector3::zeros(), 0.0);
        s.motor_rad_s = out.motor_cmd_rad_s;
        let (t, w) = s.motor_wrench(&af);
        assert!((t - 12.0).abs() < 1e-9);
        assert!((w - tau).norm() < 1e-9, "{w:?}");
        assert!(!out.rp_saturated && out.yaw_fraction == 1.0);
    }

    #[test]
    fn saturation_keeps_roll_pitch_before_yaw() {
        let af = Airframe::default();
        let mixer = Mixer::new(&af);
        // Near full thrust with a roll torque and a large yaw request.
        let tau = Vector3::new(0.4, 0.0, 0.2);
        let out = mixer.mix(4.0 * af.motor_thrust_max_n() * 0.97, &tau);
        let mut s = RigidBodyState::at_rest(Vector3::zeros(), 0.0);
        s.motor_rad_s = out.motor_cmd_rad_s;
        let (_, w) = s.motor_wrench(&af);
        assert!((w.x - 0.4).abs() < 1e-9, "roll kept: {w:?}");
        assert!(out.thrust_shifted);
        assert!(out.yaw_fraction < 1.0 && w.z < 0.2);
        for n in out.motor_cmd_rad_s.iter() {
            assert!(*n <= af.motor_speed_max_rad_s && *n >= af.motor_speed_min_rad_s);
        }
    }

    #[test]
    fn nan_inputs_give_idle_not_nan() {
        let mixer = Mixer::new(&Airframe::default());
        let out = mixer.mix(f64::NAN, &Vector3::new(f64::NAN, 0.0, f64::INFINITY));
        assert!(out.motor_cmd_rad_s.iter().all(|n| n.is_finite()));
    }
}
