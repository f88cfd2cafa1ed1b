//! Body-rate PID scaled by the inertia.

use nalgebra::{Matrix3, Vector3};

use crate::params::AttitudeControlParams;

/// tau = J (P e + I int e - D w_dot) + w x J w, per axis gains from `MC_*RATE_{P,I,D}`.
///
/// `update` is `&mut self` because of the integrator and the derivative's memory.
#[derive(Debug, Clone)]
pub struct RateControl {
    inertia: Matrix3<f64>,
    /// The inertia's diagonal when it is diagonal (principal axes, as every airframe here):
    /// `J v` is then `j.component_mul(v)`, the same bits as the dense product (whose terms
    /// by the zeros add exact zeros) at a third of its cost.
    inertia_diag: Option<Vector3<f64>>,
    integral: Vector3<f64>,
    prev_rate: Option<Vector3<f64>>,
    rate_dot_filt: Vector3<f64>,
}

impl RateControl {
    pub fn new(inertia: Matrix3<f64>) -> Self {
        let off_diagonal_zero = (0..3).all(|i| (0..3).all(|j| i == j || inertia[(i, j)] == 0.0));
        Self {
            inertia,
            inertia_diag: off_diagonal_zero.then(|| inertia.diagonal()),
            integral: Vector3::zeros(),
            prev_rate: None,
            rate_dot_filt: Vector3::zeros(),
        }
    }

    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
        self.prev_rate = None;
        self.rate_dot_filt = Vector3::zeros();
    }

    /// Torque (N m, body FRD) for the rate setpoint, given the measured rate (gyro). When the
    /// mixer saturated on the last cycle (`saturated`), or the vehicle is landed, the
    /// integrator is frozen (anti-windup).
    pub fn update(
        &mut self,
        p: &AttitudeControlParams,
        rate_sp: &Vector3<f64>,
        rate: &Vector3<f64>,
        dt_s: f64,
        saturated: bool,
        landed: bool,
    ) -> Vector3<f64> {
        let kp = Vector3::new(p.rollrate_p, p.pitchrate_p, p.yawrate_p);
        let ki = Vector3::new(p.rollrate_i, p.pitchrate_i, p.yawrate_i);
        let kd = Vector3::new(p.rollrate_d, p.pitchrate_d, p.yawrate_d);
        let err = rate_sp - rate;
        if let Some(prev) = self.prev_rate {
            // Derivative on the measurement, low-passed at ~30 Hz (PX4 filters D too).
            let raw = (rate - prev) / dt_s;
            let alpha = dt_s / (dt_s + 1.0 / (2.0 * std::f64::consts::PI * 30.0));
            self.rate_dot_filt += (raw - self.rate_dot_filt) * alpha;
        }
        self.prev_rate = Some(*rate);
        if landed {
            self.integral = Vector3::zeros();
        } else if !saturated {
            // Integrate less the larger the error (PX4's i-term reduction): a fast slew, where
            // the error is large but transient, must not wind up the integrator.
            let lim = p.rate_int_lim;
            let i_factor = err.map(|e| (1.0 - (e / 400f64.to_radians()).powi(2)).max(0.0));
            self.integral =
                (self.integral + err.component_mul(&i_factor) * dt_s).map(|v| v.clamp(-lim, lim));
        }
        let acc = kp.component_mul(&err) + ki.component_mul(&self.integral)
            - kd.component_mul(&self.rate_dot_filt);
        match self.inertia_diag {
            Some(j) => j.component_mul(&acc) + rate.cross(&j.component_mul(rate)),
            None => self.inertia * acc + rate.cross(&(self.inertia * rate)),
        }
    }
}
