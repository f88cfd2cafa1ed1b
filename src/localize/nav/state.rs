//! The state and its covariance: the initial state, where each state sits, the getters, the
//! resets of single states and `P`'s exact symmetry.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use super::rss::mixture_var_db2;
use super::{NavFilter, NavParams, PendingCov, IB, IBARO, IG, IP, IS, IV};
use crate::localize::rss::Gbs;
use crate::work::Work;

/// `v[i..i + 3]`, copied entry by entry (nalgebra's `into_owned` of a view goes through its
/// iterator allocator, which is not always inlined: ~170 instructions a call).
#[inline]
pub(super) fn vec3_at(v: &DVector<f64>, i: usize) -> Vector3<f64> {
    let v = &v.as_slice()[i..i + 3];
    Vector3::new(v[0], v[1], v[2])
}

/// The 3 x 3 diagonal block of `p` from `(i, i)`, copied entry by entry (see [`vec3_at`]).
#[inline]
fn mat3_at(p: &DMatrix<f64>, i: usize) -> Matrix3<f64> {
    let (n, ps) = (p.nrows(), p.as_slice());
    let col = |c: usize| &ps[(i + c) * n + i..(i + c) * n + i + 3];
    let (c0, c1, c2) = (col(0), col(1), col(2));
    // Matrix3::new takes the entries row by row.
    Matrix3::new(
        c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2],
    )
}

/// `[v]x`, the cross-product matrix.
pub(super) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

pub(super) fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// Initial state of [`NavFilter::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavInit {
    /// Time, s.
    pub t_s: f64,
    /// Position, NED m, and its standard deviation per axis.
    pub pos_ned_m: Vector3<f64>,
    pub pos_sigma_m: f64,
    /// Velocity, NED m/s, and its standard deviation per axis.
    pub vel_ned_m_s: Vector3<f64>,
    pub vel_sigma_m_s: f64,
}

impl NavFilter {
    /// A filter at `init`, with shadowing states for the given GBSs (the order of `gbs` is the
    /// order of the shadowing states; RSS readings name their GBS by id).
    pub fn new(params: NavParams, gbs: Vec<Gbs>, init: NavInit) -> Self {
        let n = IS
            + gbs.len()
            + if params.ins.is_some() { 6 } else { 0 }
            + if params.drag.is_some() { 6 } else { 0 };
        let mut x = DVector::zeros(n);
        x.fixed_rows_mut::<3>(IP).copy_from(&init.pos_ned_m);
        x.fixed_rows_mut::<3>(IV).copy_from(&init.vel_ned_m_s);
        let mut p = DMatrix::zeros(n, n);
        let set = |p: &mut DMatrix<f64>, i: usize, var: f64| p[(i, i)] = var;
        for k in 0..3 {
            set(&mut p, IP + k, init.pos_sigma_m.powi(2));
            set(&mut p, IV + k, init.vel_sigma_m_s.powi(2));
            set(&mut p, IB + k, params.accel_bias_init_m_s2.powi(2));
        }
        set(&mut p, IG, params.gps_gm_sigma_h_m.powi(2));
        set(&mut p, IG + 1, params.gps_gm_sigma_h_m.powi(2));
        set(&mut p, IG + 2, params.gps_gm_sigma_v_m.powi(2));
        set(&mut p, IBARO, params.baro_drift_m.powi(2));
        // Before the first reading the elevation is unknown: the mixture at P_LOS = 1/2.
        let shadow_var0 = match params.los_mixture {
            Some(m) if !params.rss_los_posterior => {
                mixture_var_db2(0.5, params.rss_shadow_sigma_db, &m)
            }
            _ => params.rss_shadow_sigma_db.powi(2),
        };
        for k in 0..gbs.len() {
            set(&mut p, IS + k, shadow_var0);
        }
        let shadow_var_db2 = vec![shadow_var0; gbs.len()];
        let n_gbs = gbs.len();
        if let Some(ins) = params.ins {
            let ia = IS + gbs.len();
            set(&mut p, ia, ins.tilt_init_rad.powi(2));
            set(&mut p, ia + 1, ins.tilt_init_rad.powi(2));
            set(&mut p, ia + 2, ins.yaw_init_rad.powi(2));
            for k in 0..3 {
                set(&mut p, ia + 3 + k, ins.gyro_bias_init_rad_s.powi(2));
            }
        }
        if let Some(d) = params.drag {
            let id = n - 6;
            x[id] = d.k_init_per_m;
            x[id + 1] = d.mu_init_per_s;
            set(&mut p, id, d.k_sigma_per_m.powi(2));
            set(&mut p, id + 1, d.mu_sigma_per_s.powi(2));
            set(&mut p, id + 2, d.wind_sigma_m_s.powi(2));
            set(&mut p, id + 3, d.wind_sigma_m_s.powi(2));
            set(&mut p, id + 4, d.gust_sigma_m_s.powi(2));
            set(&mut p, id + 5, d.gust_sigma_m_s.powi(2));
        }
        Self {
            params,
            gbs,
            x,
            p,
            t_s: init.t_s,
            last_accel_ned_m_s2: Vector3::zeros(),
            accel_avg_ned_m_s2: Vector3::zeros(),
            q_nb: None,
            last_yaw_ref_s: f64::NEG_INFINITY,
            shadow_var_db2,
            los_prob: vec![f64::NAN; n_gbs],
            drag_sum_b: Vector3::zeros(),
            drag_window_s: 0.0,
            drag_r_nb: Matrix3::identity(),
            airborne: false,
            wind_initialised: false,
            airspeeds: VecDeque::new(),
            drag_nu2: [0.0; 2],
            pending: PendingCov::default(),
            baro_nu_sum_m: 0.0,
            baro_n: 0,
            last_baro_fuse_s: f64::NEG_INFINITY,
            scratch: Work::default(),
        }
    }

    /// Resets the horizontal position to `pos_ne_m` with standard deviation `sigma_m`,
    /// uncorrelated with the rest (a trusted source after a long outage, as EKF2's reset to GPS).
    pub fn reset_horizontal_position(&mut self, pos_ne_m: &nalgebra::Vector2<f64>, sigma_m: f64) {
        if !(pos_ne_m.iter().all(|v| v.is_finite()) && sigma_m.is_finite()) {
            return;
        }
        self.reset_state(IP, pos_ne_m.x, sigma_m * sigma_m);
        self.reset_state(IP + 1, pos_ne_m.y, sigma_m * sigma_m);
    }

    pub(super) fn restart_state(&mut self, i: usize, value: f64, rel_sigma: f64) {
        if !(value.is_finite() && value > 0.0 && rel_sigma.is_finite()) {
            return;
        }
        self.reset_state(i, value, (value * rel_sigma.abs()).powi(2));
    }

    /// Sets state `i` to `value` with variance `var`, uncorrelated with the others (`P` stays
    /// exactly symmetric).
    pub(super) fn reset_state(&mut self, i: usize, value: f64, var: f64) {
        self.propagate_cov();
        let h0 = self.baro_prediction_m();
        self.x[i] = value;
        self.rebase_kept_baro(h0);
        self.p.row_mut(i).fill(0.0);
        self.p.column_mut(i).fill(0.0);
        self.p[(i, i)] = var;
    }

    /// Index of the attitude-error states, in the strapdown mode.
    pub(super) fn ia(&self) -> Option<usize> {
        self.params.ins.map(|_| IS + self.gbs.len())
    }

    /// The strapdown attitude (body to NED), in the strapdown mode once initialised.
    pub fn attitude(&self) -> Option<UnitQuaternion<f64>> {
        self.q_nb
    }

    /// Gyro bias estimate, body rad/s, in the strapdown mode.
    pub fn gyro_bias_rad_s(&self) -> Option<Vector3<f64>> {
        self.ia().map(|ia| vec3_at(&self.x, ia + 3))
    }

    /// Gyro bias covariance (body, (rad/s)^2), in the strapdown mode.
    pub fn gyro_bias_cov(&self) -> Option<Matrix3<f64>> {
        self.ia().map(|ia| mat3_at(&self.p, ia + 3))
    }

    /// Attitude error covariance (NED, rad^2), in the strapdown mode.
    pub fn attitude_cov_rad2(&self) -> Option<Matrix3<f64>> {
        self.ia().map(|ia| mat3_at(&self.p, ia))
    }
    /// Time of the state, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }
    /// Position estimate, NED m.
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        vec3_at(&self.x, IP)
    }
    /// Velocity estimate, NED m/s.
    pub fn vel_ned_m_s(&self) -> Vector3<f64> {
        vec3_at(&self.x, IV)
    }
    /// Accelerometer bias estimate, body m/s^2.
    pub fn accel_bias_m_s2(&self) -> Vector3<f64> {
        vec3_at(&self.x, IB)
    }
    /// Position covariance, m^2.
    pub fn pos_cov_m2(&self) -> Matrix3<f64> {
        mat3_at(&self.p, IP)
    }
    /// Velocity covariance, (m/s)^2.
    pub fn vel_cov_m2_s2(&self) -> Matrix3<f64> {
        mat3_at(&self.p, IV)
    }
    /// The parameters.
    pub fn params(&self) -> &NavParams {
        &self.params
    }
    /// The last rotated, bias-corrected acceleration, NED m/s^2.
    pub fn accel_ned_m_s2(&self) -> Vector3<f64> {
        self.last_accel_ned_m_s2
    }

    /// `P <- (P + P^T) / 2`: keeps `P` exactly symmetric, which [`NavFilter::innovation`]
    /// and [`NavFilter::fuse_rows`] rely on (`H P` is then `(P H^T)^T` to the bit).
    pub(super) fn symmetrise(&mut self) {
        let n = self.p.nrows();
        let ps = self.p.as_mut_slice();
        for j in 0..n {
            for i in 0..j {
                let (ij, ji) = (j * n + i, i * n + j);
                let m = 0.5 * (ps[ij] + ps[ji]);
                ps[ij] = m;
                ps[ji] = m;
            }
        }
    }
}
