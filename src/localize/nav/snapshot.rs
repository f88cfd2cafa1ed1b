//! A serialisable copy of the filter's state ([`NavSnapshot`]), to carry navigation across a
//! restart of the process that runs it, and the coast across the time nothing was fed to it
//! ([`NavFilter::coast`]).
//!
//! The snapshot holds the state, its covariance and the filter's memory (attitude, drag window,
//! shadowing variances, LOS probabilities); the parameters and the GBS list are the restarted
//! process's own and must match (same state dimension, same GBS ids).

use nalgebra::{DMatrix, DVector, Matrix3, Quaternion, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::{NavFilter, NavParams, IP, IS, IV};
use crate::localize::rss::Gbs;
use crate::work::Work;

/// The filter's state at `t_s`, covariance propagated to it (nothing pending). Non-finite
/// scalars (a time not yet set, a link never read) are `None` (JSON has no NaN).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavSnapshot {
    pub t_s: f64,
    /// The GBS ids, in the order of the shadowing states.
    pub gbs_ids: Vec<u8>,
    pub x: Vec<f64>,
    /// `P`, column-major, `x.len()` squared.
    pub p: Vec<f64>,
    /// Strapdown attitude (body to NED) as `[w, i, j, k]`.
    pub q_nb: Option<[f64; 4]>,
    pub accel_avg_ned_m_s2: [f64; 3],
    pub last_accel_ned_m_s2: [f64; 3],
    pub last_yaw_ref_s: Option<f64>,
    pub shadow_var_db2: Vec<f64>,
    pub los_prob: Vec<Option<f64>>,
    pub airborne: bool,
    pub wind_initialised: bool,
    pub drag_nu2: [f64; 2],
    pub baro_nu_sum_m: f64,
    pub baro_n: u32,
    pub last_baro_fuse_s: Option<f64>,
    /// The gusts' standard deviation the filter took ([`NavFilter::set_gusts`]), with drag
    /// fusion.
    pub gust_sigma_m_s: Option<f64>,
}

/// Why a [`NavSnapshot`] does not fit a filter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SnapshotError {
    #[error("snapshot has {got} states and a {got_p}-entry covariance, the filter {want} states")]
    Dimension {
        got: usize,
        got_p: usize,
        want: usize,
    },
    #[error("snapshot's GBS ids {got:?} are not the filter's {want:?}")]
    Gbs { got: Vec<u8>, want: Vec<u8> },
    #[error("snapshot holds a non-finite state, covariance or time")]
    NonFinite,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl NavFilter {
    /// The state as a [`NavSnapshot`] (the covariance propagated over the pending samples on a
    /// copy: `self` is untouched).
    pub fn snapshot(&self) -> NavSnapshot {
        let mut f = self.clone();
        f.propagate_cov();
        NavSnapshot {
            t_s: f.t_s,
            gbs_ids: f.gbs.iter().map(|g| g.id).collect(),
            x: f.x.as_slice().to_vec(),
            p: f.p.as_slice().to_vec(),
            q_nb: f.q_nb.map(|q| {
                let q = q.quaternion();
                [q.w, q.i, q.j, q.k]
            }),
            accel_avg_ned_m_s2: arr3(&f.accel_avg_ned_m_s2),
            last_accel_ned_m_s2: arr3(&f.last_accel_ned_m_s2),
            last_yaw_ref_s: finite(f.last_yaw_ref_s),
            shadow_var_db2: f.shadow_var_db2.clone(),
            los_prob: f.los_prob.iter().map(|p| finite(*p)).collect(),
            airborne: f.airborne,
            wind_initialised: f.wind_initialised,
            drag_nu2: f.drag_nu2,
            baro_nu_sum_m: f.baro_nu_sum_m,
            baro_n: f.baro_n,
            last_baro_fuse_s: finite(f.last_baro_fuse_s),
            gust_sigma_m_s: f.params.drag.map(|d| d.gust_sigma_m_s),
        }
    }

    /// A filter with `params` and `gbs` in the state of `s` (an open drag window and the
    /// recent airspeeds are not carried: they start empty).
    ///
    /// # Errors
    /// [`SnapshotError`]: a state dimension or GBS list other than the one `params` and `gbs`
    /// give, or a non-finite entry.
    pub fn from_snapshot(
        params: NavParams,
        gbs: Vec<Gbs>,
        s: &NavSnapshot,
    ) -> Result<Self, SnapshotError> {
        let init = super::NavInit {
            t_s: s.t_s,
            pos_ned_m: Vector3::zeros(),
            pos_sigma_m: 1.0,
            vel_ned_m_s: Vector3::zeros(),
            vel_sigma_m_s: 1.0,
        };
        let mut f = NavFilter::new(params, gbs, init);
        let want: Vec<u8> = f.gbs.iter().map(|g| g.id).collect();
        if s.gbs_ids != want
            || s.shadow_var_db2.len() != want.len()
            || s.los_prob.len() != want.len()
        {
            return Err(SnapshotError::Gbs {
                got: s.gbs_ids.clone(),
                want,
            });
        }
        let n = f.x.len();
        if s.x.len() != n || s.p.len() != n * n {
            return Err(SnapshotError::Dimension {
                got: s.x.len(),
                got_p: s.p.len(),
                want: n,
            });
        }
        let all_finite = s.t_s.is_finite()
            && s.x
                .iter()
                .chain(&s.p)
                .chain(&s.shadow_var_db2)
                .all(|v| v.is_finite())
            && s.q_nb.is_none_or(|q| q.iter().all(|v| v.is_finite()));
        if !all_finite {
            return Err(SnapshotError::NonFinite);
        }
        f.x = DVector::from_column_slice(&s.x);
        f.p = DMatrix::from_column_slice(n, n, &s.p);
        f.symmetrise();
        f.t_s = s.t_s;
        f.q_nb = s
            .q_nb
            .map(|[w, i, j, k]| UnitQuaternion::new_normalize(Quaternion::new(w, i, j, k)));
        f.accel_avg_ned_m_s2 = Vector3::from(s.accel_avg_ned_m_s2);
        f.last_accel_ned_m_s2 = Vector3::from(s.last_accel_ned_m_s2);
        f.last_yaw_ref_s = s.last_yaw_ref_s.unwrap_or(f64::NEG_INFINITY);
        f.shadow_var_db2 = s.shadow_var_db2.clone();
        f.los_prob = s.los_prob.iter().map(|p| p.unwrap_or(f64::NAN)).collect();
        f.airborne = s.airborne;
        f.wind_initialised = s.wind_initialised;
        f.drag_nu2 = s.drag_nu2;
        f.baro_nu_sum_m = s.baro_nu_sum_m;
        f.baro_n = s.baro_n;
        f.last_baro_fuse_s = s.last_baro_fuse_s.unwrap_or(f64::NEG_INFINITY);
        if let (Some(d), Some(g)) = (f.params.drag.as_mut(), s.gust_sigma_m_s) {
            if g.is_finite() && g > 0.0 {
                d.gust_sigma_m_s = g;
            }
        }
        f.drag_r_nb = Matrix3::identity();
        f.scratch = Work::default();
        Ok(f)
    }

    /// Carries the state to `t_s` across a time without IMU samples (the process that ran the
    /// filter was down): position moved on at the velocity, `p += v dt`, and the covariance
    /// grown by a white acceleration of `accel_sigma_m_s2` per axis over `dt` (the manoeuvres
    /// flown meanwhile, unseen): `P_pp += s^2 dt^3 / 3`, `P_pv += s^2 dt^2 / 2`,
    /// `P_vv += s^2 dt` on top of `F P F^T` with `F = [[I, dt I], [0, I]]`. The shadowing
    /// states decay as in [`NavFilter::predict`], over the distance flown at the velocity. In the strapdown mode the gyro was not integrated: the attitude becomes
    /// `attitude` (the caller's carried estimate) with the gyro bias's uncertainty integrated
    /// over `dt` added to its covariance, or without one is taken again from the next IMU
    /// sample's with its initial uncertainty; the gyro bias is kept. No-op for `t_s` not after
    /// the state's time.
    pub fn coast(
        &mut self,
        t_s: f64,
        accel_sigma_m_s2: f64,
        attitude: Option<UnitQuaternion<f64>>,
    ) {
        self.propagate_cov();
        let dt = t_s - self.t_s;
        if !(dt > 0.0 && dt.is_finite() && accel_sigma_m_s2.is_finite()) {
            return;
        }
        let n = self.x.len();
        let v = self.vel_ned_m_s();
        let p_new = self.pos_ned_m() + v * dt;
        self.x.fixed_rows_mut::<3>(IP).copy_from(&p_new);
        // F P F^T with F = I + dt E_pv and the shadowing's Gauss-Markov decay over the
        // distance flown, `exp(-|v| dt / rss_corr_dist_m)`.
        let corr = self.params.rss_corr_dist_m;
        let rho_s = if corr > 0.0 {
            (-v.xy().norm() * dt / corr).exp()
        } else {
            0.0
        };
        let mut f = DMatrix::<f64>::identity(n, n);
        for k in 0..3 {
            f[(IP + k, IV + k)] = dt;
        }
        let shadow = IS..IS + self.gbs.len();
        for k in shadow.clone() {
            f[(k, k)] = rho_s;
            self.x[k] *= rho_s;
        }
        self.p = &f * &self.p * f.transpose();
        let q = accel_sigma_m_s2.powi(2);
        for k in 0..3 {
            self.p[(IP + k, IP + k)] += q * dt.powi(3) / 3.0;
            self.p[(IP + k, IV + k)] += q * dt.powi(2) / 2.0;
            self.p[(IV + k, IP + k)] += q * dt.powi(2) / 2.0;
            self.p[(IV + k, IV + k)] += q * dt;
        }
        for (k, var) in shadow.zip(self.shadow_var_db2.clone()) {
            self.p[(k, k)] += (1.0 - rho_s * rho_s) * var;
        }
        if let (Some(ia), Some(ins)) = (self.ia(), self.params.ins) {
            match attitude {
                Some(q) => {
                    for k in 0..3 {
                        let bias_var = self.p[(ia + 3 + k, ia + 3 + k)];
                        self.p[(ia + k, ia + k)] += bias_var * dt * dt;
                    }
                    self.q_nb = Some(q);
                }
                None => {
                    for (k, sd) in [
                        (ia, ins.tilt_init_rad),
                        (ia + 1, ins.tilt_init_rad),
                        (ia + 2, ins.yaw_init_rad),
                    ] {
                        self.x[k] = 0.0;
                        self.p.row_mut(k).fill(0.0);
                        self.p.column_mut(k).fill(0.0);
                        self.p[(k, k)] = sd * sd;
                    }
                    self.q_nb = None;
                }
            }
        }
        self.drag_sum_b = Vector3::zeros();
        self.drag_window_s = 0.0;
        self.airspeeds.clear();
        // The kept baro innovations are of readings before the gap, against the state before
        // the coast moved it: fused after it, they would pin the height where it was.
        self.baro_nu_sum_m = 0.0;
        self.baro_n = 0;
        self.symmetrise();
        self.t_s = t_s;
    }

    /// Sets the horizontal velocity to `vel_ne_m_s` with variance `var_m2_s2` per axis,
    /// uncorrelated with the rest (a source that measured the motion the filter did not see,
    /// as [`NavFilter::reset_horizontal_position`] for the position).
    pub fn reset_horizontal_velocity(&mut self, vel_ne_m_s: &Vector2<f64>, var_m2_s2: f64) {
        if !(vel_ne_m_s.iter().all(|v| v.is_finite()) && var_m2_s2.is_finite()) {
            return;
        }
        for k in 0..2 {
            self.reset_state(IV + k, vel_ne_m_s[k], var_m2_s2);
        }
    }

    /// Moves the horizontal position and velocity to `pos_ne_m`, `vel_ne_m_s`, the covariance
    /// kept: a model of the motion the filter did not see (the coast's mean), its uncertainty
    /// the coast's.
    pub fn set_horizontal_motion(&mut self, pos_ne_m: &Vector2<f64>, vel_ne_m_s: &Vector2<f64>) {
        if !(pos_ne_m
            .iter()
            .chain(vel_ne_m_s.iter())
            .all(|v| v.is_finite()))
        {
            return;
        }
        self.propagate_cov();
        for k in 0..2 {
            self.x[IP + k] = pos_ne_m[k];
            self.x[IV + k] = vel_ne_m_s[k];
        }
    }

    /// The horizontal velocity's variance (m^2/s^2, the mean of north and east).
    pub fn horizontal_vel_var_m2_s2(&self) -> f64 {
        0.5 * (self.p[(IV, IV)] + self.p[(IV + 1, IV + 1)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::nav::{ImuInput, NavInit};
    use crate::localize::rss::PathLoss;

    fn filter() -> NavFilter {
        let gbs = vec![Gbs {
            id: 4,
            pos_ned_m: Vector3::new(50.0, 0.0, -5.0),
            path_loss: PathLoss {
                p0_dbm: -40.0,
                alpha: 2.5,
            },
        }];
        let init = NavInit {
            t_s: 10.0,
            pos_ned_m: Vector3::new(1.0, 2.0, -30.0),
            pos_sigma_m: 2.0,
            vel_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
            vel_sigma_m_s: 0.5,
        };
        let mut f = NavFilter::new(NavParams::default(), gbs, init);
        for k in 1..=7 {
            f.predict(&imu(10.0 + 0.01 * k as f64));
        }
        f.fuse_rss(&[(4, -75.0)]);
        f
    }

    fn imu(t_s: f64) -> ImuInput {
        ImuInput {
            t_s,
            dt_s: 0.01,
            accel_b_m_s2: Vector3::new(0.1, 0.0, -9.8),
            gyro_b_rad_s: Vector3::zeros(),
            q_nb: UnitQuaternion::identity(),
        }
    }

    #[test]
    fn a_snapshot_read_back_from_json_is_the_filter() {
        // Given a filter with samples pending, when it is snapshot and rebuilt from it, then
        // its state and covariance are the snapshot's, bit for bit, it predicts the next
        // sample's state as the original does, and the snapshot survives JSON.
        let mut f = filter();
        let s = f.snapshot();
        let back: NavSnapshot =
            serde_json::from_str(&serde_json::to_string(&s).expect("json")).expect("parses");
        // JSON numbers read back to the last bit or one off it: the rebuilt filter is compared
        // with the snapshot itself.
        let mut g =
            NavFilter::from_snapshot(NavParams::default(), f.gbs.clone(), &s).expect("fits");
        assert_eq!(g.snapshot(), s);
        let close = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs().max(1.0))
        };
        assert!(close(&back.x, &s.x) && close(&back.p, &s.p) && back.gbs_ids == s.gbs_ids);
        f.predict(&imu(10.08));
        g.predict(&imu(10.08));
        assert_eq!(f.pos_ned_m(), g.pos_ned_m());
        assert_eq!(f.vel_ned_m_s(), g.vel_ned_m_s());
        // Another GBS list or another model (no INS): refused.
        assert!(matches!(
            NavFilter::from_snapshot(NavParams::default(), Vec::new(), &s),
            Err(SnapshotError::Gbs { .. })
        ));
        let other = NavParams {
            ins: Some(crate::localize::nav::InsParams::default()),
            ..Default::default()
        };
        assert!(matches!(
            NavFilter::from_snapshot(other, f.gbs.clone(), &s),
            Err(SnapshotError::Dimension { .. })
        ));
    }

    #[test]
    fn a_coast_moves_at_the_velocity_and_grows_the_covariance_by_the_unseen_acceleration() {
        // Given a filter, when it coasts 4 s with a 0.5 m/s^2 white acceleration, then its
        // position moved by v dt and each horizontal position variance grew by
        // P_vv dt^2 + 2 P_pv dt + s^2 dt^3 / 3, its velocity variance by s^2 dt.
        let mut f = filter();
        f.propagate_cov();
        let (p0, v0) = (f.pos_ned_m(), f.vel_ned_m_s());
        let (pp, pv, vv) = (f.p[(IP, IP)], f.p[(IP, IV)], f.p[(IV, IV)]);
        let dt = 4.0;
        f.coast(f.t_s + dt, 0.5, None);
        assert!((f.pos_ned_m() - (p0 + v0 * dt)).norm() < 1e-9);
        let want = pp + vv * dt * dt + 2.0 * pv * dt + 0.25 * dt.powi(3) / 3.0;
        assert!(
            (f.p[(IP, IP)] - want).abs() < 1e-9,
            "{} {want}",
            f.p[(IP, IP)]
        );
        assert!((f.p[(IV, IV)] - (vv + 0.25 * dt)).abs() < 1e-9);
        assert!(f.t_s == 14.07);
    }

    #[test]
    fn baro_readings_kept_before_a_coast_are_not_fused_after_it() {
        // Given a filter keeping baro innovations between its fusions (the default
        // interval), holding one reading at its own height when the process stopped, when it
        // coasts 10 s (a vehicle that descended 15 m meanwhile), then the next update fuses
        // nothing kept from before the gap (which would claim the old height within half a
        // metre, and the vertical velocity would run to tens of m/s to follow the baro),
        // and the first readings after the gap bring the height within 2 m of the baro.
        let mut f = filter();
        assert!(f.params.baro_interval_s > 0.0);
        let h0 = f.baro_prediction_m();
        f.last_baro_fuse_s = f.t_s;
        assert!(f.fuse_baro(h0).is_none(), "kept, not fused yet");
        assert_eq!(f.baro_n, 1);
        let t0 = f.t_s;
        f.coast(t0 + 10.0, 0.4, None);
        let var_coasted_m2 = f.p[(IP + 2, IP + 2)];
        assert!(var_coasted_m2 > 25.0, "{var_coasted_m2}");
        // The next update (an RSS reading) fuses what is kept alongside: nothing from before
        // the gap, so the height keeps most of the coast's uncertainty (the RSS reading sees
        // a little of it) until a new baro reading comes.
        f.fuse_rss(&[(4, -75.0)]);
        assert!(
            f.p[(IP + 2, IP + 2)] > 0.25 * var_coasted_m2,
            "height variance {:.2} m^2 after the first update, {var_coasted_m2:.2} coasted",
            f.p[(IP + 2, IP + 2)]
        );
        // 0.5 s of samples, a baro reading with each and an RSS reading every 0.1 s (whose
        // update fuses the kept baro innovations alongside).
        let t1 = f.t_s;
        for k in 1..=50 {
            let t = t1 + 0.01 * k as f64;
            f.predict(&ImuInput {
                accel_b_m_s2: Vector3::new(0.0, 0.0, -9.80665),
                ..imu(t)
            });
            f.fuse_baro(h0 - 15.0);
            if k % 10 == 0 {
                f.fuse_rss(&[(4, -75.0)]);
            }
        }
        let err_m = (f.baro_prediction_m() - (h0 - 15.0)).abs();
        assert!(
            err_m < 2.0,
            "height {err_m:.2} m off the baro after the gap"
        );
    }
}
