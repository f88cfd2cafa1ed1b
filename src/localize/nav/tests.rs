//! The written-out products against the first version's dense nalgebra code (kept here and in
//! `fuse_rows_dense`): to the bit where the sums are the same, within rounding where the
//! algebra is (the optimal-gain update); and the decimated covariance against the
//! per-sample one.

use super::covariance::propagate;
use super::*;
use crate::localize::rss::{PathLoss, LN_10, MIN_DISTANCE_M};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The first version of [`propagate`]: `F P` and `F P F^T` allocated, a column per entry.
fn propagate_first(p: &DMatrix<f64>, fd: &[f64], fo: &[(usize, usize, f64)]) -> DMatrix<f64> {
    let n = p.nrows();
    let mut a = p.clone();
    for (i, d) in fd.iter().enumerate() {
        if *d != 1.0 {
            a.row_mut(i).scale_mut(*d);
        }
    }
    for &(i, j, v) in fo {
        for c in 0..n {
            a[(i, c)] += v * p[(j, c)];
        }
    }
    let mut b = a.clone();
    for (i, d) in fd.iter().enumerate() {
        if *d != 1.0 {
            b.column_mut(i).scale_mut(*d);
        }
    }
    for &(i, j, v) in fo {
        let col = a.column(j).clone_owned();
        b.column_mut(i).axpy(v, &col, 1.0);
    }
    b
}

/// The first version of [`NavFilter::innovation`]: dense products.
fn innovation_first(
    f: &NavFilter,
    h: DMatrix<f64>,
    nu: DVector<f64>,
    r: DMatrix<f64>,
) -> Innovation {
    let s = &h * &f.p * h.transpose() + &r;
    let chol = s.clone().cholesky();
    let nis = chol
        .as_ref()
        .map(|c| nu.dot(&c.solve(&nu)))
        .unwrap_or(f64::INFINITY);
    Innovation {
        nu,
        s,
        nis,
        h,
        r,
        hp: DMatrix::zeros(0, 0),
        l: chol.map(|c| c.unpack_dirty()),
    }
}

/// Within rounding: the optimal-gain update ([`NavFilter::fuse_rows_optimal`]) is the Joseph
/// form's algebra, not its sums.
fn close(a: &NavFilter, b: &NavFilter, what: &str) {
    let near = |x: &[f64], y: &[f64], part: &str| {
        for (k, (u, v)) in x.iter().zip(y).enumerate() {
            assert!(
                (u - v).abs() <= 1e-9 * (1.0 + v.abs()),
                "{what}: {part}[{k}] {u} against {v}"
            );
        }
    };
    near(a.x.as_slice(), b.x.as_slice(), "state");
    near(a.p.as_slice(), b.p.as_slice(), "covariance");
    let (qa, qb) = (a.q_nb.expect("strapdown"), b.q_nb.expect("strapdown"));
    assert!(qa.angle_to(&qb) < 1e-9, "{what}: attitude");
}

fn same(a: &NavFilter, b: &NavFilter, what: &str) {
    assert_eq!(a.x.as_slice(), b.x.as_slice(), "{what}: state");
    assert_eq!(a.p.as_slice(), b.p.as_slice(), "{what}: covariance");
    assert_eq!(a.q_nb, b.q_nb, "{what}: attitude");
}

/// A strapdown filter with drag fusion and three GBSs, flown through random IMU samples.
fn flown_filter(rng: &mut ChaCha8Rng) -> NavFilter {
    // Propagated and fused on every sample, as the first versions were.
    let params = NavParams {
        ins: Some(InsParams::default()),
        drag: Some(DragParams::default()),
        cov_interval_s: 0.0,
        baro_interval_s: 0.0,
        ..NavParams::default()
    };
    let gbs = (0..3)
        .map(|k| Gbs {
            id: k + 1,
            pos_ned_m: Vector3::new(
                rng.random_range(-300.0..300.0),
                rng.random_range(-300.0..300.0),
                -10.0,
            ),
            path_loss: PathLoss {
                p0_dbm: -40.0,
                alpha: 2.2,
            },
        })
        .collect();
    let init = NavInit {
        t_s: 0.0,
        pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
        pos_sigma_m: 3.0,
        vel_ned_m_s: Vector3::new(2.0, 1.0, 0.0),
        vel_sigma_m_s: 1.0,
    };
    let mut f = NavFilter::new(params, gbs, init);
    f.set_airborne(true);
    for k in 1..=150 {
        f.predict(&random_imu(rng, k as f64 * 0.01));
    }
    f
}

fn random_imu(rng: &mut ChaCha8Rng, t_s: f64) -> ImuInput {
    ImuInput {
        t_s,
        dt_s: 0.01,
        accel_b_m_s2: Vector3::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            -GRAVITY_M_S2 + rng.random_range(-0.5..0.5),
        ),
        gyro_b_rad_s: Vector3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
        ),
        q_nb: UnitQuaternion::from_euler_angles(0.02, -0.03, rng.random_range(-3.0..3.0)),
    }
}

#[test]
fn propagation_is_the_first_versions_to_the_bit() {
    // Given a flown filter's covariance and a random sparse transition (some zero entries,
    // repeated rows), when propagated in place and by the first version, then the same bits.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let f = flown_filter(&mut rng);
    let n = f.p.nrows();
    for _ in 0..50 {
        let fd: Vec<f64> = (0..n)
            .map(|_| {
                if rng.random_bool(0.3) {
                    rng.random_range(0.9..1.0)
                } else {
                    1.0
                }
            })
            .collect();
        let fo: Vec<(usize, usize, f64)> = (0..60)
            .map(|_| {
                let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                (i, j, rng.random_range(-0.1..0.1))
            })
            .filter(|(i, j, _)| i != j)
            .collect();
        let reference = propagate_first(&f.p, &fd, &fo);
        let (mut p, mut fp, mut fa) = (f.p.clone(), DMatrix::zeros(0, 0), DMatrix::zeros(0, 0));
        propagate(&mut p, &mut fp, &mut fa, &fd, &fo);
        assert_eq!(p.as_slice(), reference.as_slice());
    }
}

#[test]
fn updates_match_the_first_versions() {
    // Given filters flown through random IMU samples (the covariance full of correlations),
    // when a baro altitude, an RSS reading (Schmidt), a GPS fix with horizontal velocity (5
    // rows) and a heading are fused by the written-out code and by the first version's dense
    // products, then state, covariance and attitude are the same bits for the Schmidt
    // update, and within 1e-9 (relative) for the optimal-gain ones.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..20 {
        let mut f = flown_filter(&mut rng);
        for step in 0..20 {
            f.predict(&random_imu(&mut rng, 1.5 + step as f64 * 0.01));
            let n = f.x.len();

            // Baro (full scalar update).
            let alt = -f.x[IP + 2] + rng.random_range(-1.0..1.0);
            let mut reference = f.clone();
            let mut h = DMatrix::zeros(1, n);
            h[(0, IP + 2)] = -1.0;
            h[(0, IBARO)] = 1.0;
            let nu = DVector::from_element(1, alt - (-reference.x[IP + 2] + reference.x[IBARO]));
            let r = DMatrix::from_element(1, 1, reference.params.baro_noise_m.powi(2));
            let innov = innovation_first(&reference, h, nu, r);
            reference.fuse_rows_dense(&innov, None);
            let got = f.fuse_baro(alt).expect("fused on every reading");
            assert_eq!(got.nis, innov.nis, "trial {trial}: baro nis");
            f.fuse_baro(f64::NAN);
            close(&f, &reference, "baro");

            // RSS of GBS 2 (a Schmidt update of position, velocity and its shadowing).
            let mut reference = f.clone();
            let g = reference.gbs[1];
            let delta = reference.pos_ned_m() - g.pos_ned_m;
            let d = delta.norm().max(MIN_DISTANCE_M);
            let pred = g.path_loss.mean_rss_dbm(d) + reference.x[IS + 1];
            let rss = pred + rng.random_range(-2.0..2.0);
            let grad = delta * (-10.0 * g.path_loss.alpha / (LN_10 * d * d));
            let mut h = DMatrix::zeros(1, n);
            for j in 0..3 {
                h[(0, IP + j)] = grad[j];
            }
            h[(0, IS + 1)] = 1.0;
            let r = DMatrix::from_element(1, 1, reference.params.rss_white_db.powi(2));
            let innov = innovation_first(&reference, h, DVector::from_element(1, rss - pred), r);
            let rows = [IP, IP + 1, IP + 2, IV, IV + 1, IV + 2, IS + 1];
            if innov.nis <= reference.params.rss_gate_sd.powi(2) {
                reference.fuse_rows_dense(&innov, Some(&rows));
            }
            f.fuse_rss(&[(2, rss)]);
            same(&f, &reference, "rss");

            // GPS with horizontal velocity: 5 rows through innovation and fuse_rows.
            let fix = GpsFix {
                t_s: f.t_s,
                pos_ned_m: f.pos_ned_m()
                    + Vector3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                    ),
                vel_ned_m_s: Some(Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    f64::NAN,
                )),
            };
            let mut reference = f.clone();
            let innov = f.gps_innovation(&fix);
            let dense = innovation_first(
                &reference,
                innov.h.clone(),
                innov.nu.clone(),
                innov.r.clone(),
            );
            assert_eq!(innov.s.as_slice(), dense.s.as_slice(), "gps S");
            assert_eq!(innov.nis, dense.nis, "gps nis");
            reference.fuse_rows_dense(&dense, None);
            f.fuse(&innov);
            close(&f, &reference, "gps");

            // Heading (one row through the general path).
            let mut reference = f.clone();
            let yaw = rng.random_range(-3.0..3.0);
            let innov = f.fuse_heading(yaw, 0.05).expect("strapdown");
            let dense = innovation_first(
                &reference,
                innov.h.clone(),
                innov.nu.clone(),
                innov.r.clone(),
            );
            reference.fuse_rows_dense(&dense, None);
            close(&f, &reference, "heading");
        }
    }
}

#[test]
fn decimated_covariance_follows_the_per_sample_one() {
    // Given two strapdown drag filters fed the same 60 s of random IMU samples at 100 Hz,
    // GPS fixes at 10 Hz and baro at 50 Hz, one propagating its covariance and fusing the
    // baro on every sample, the other propagating every 0.1 s (the default), when compared
    // after each fix, then their position and velocity sigmas agree within 1 % and their
    // estimates within 0.01 sigma (both fuse each drag window just before the fix: 0.003
    // measured); with the baro averaged over 0.1 s too (the default), the estimates within
    // 0.25 sigma (the mean of the innovations is a different estimator: 0.086 measured).
    for (baro_interval_s, est_bound) in [(0.0, 0.01), (0.1, 0.25)] {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let every = flown_filter(&mut rng);
        let mut decimated = every.clone();
        decimated.params.cov_interval_s = 0.1;
        decimated.params.baro_interval_s = baro_interval_s;
        let mut f = [every, decimated];
        let (mut worst_sigma, mut worst_est) = (0.0f64, 0.0f64);
        for k in 151..=6150u32 {
            let t = f64::from(k) * 0.01;
            let imu = random_imu(&mut rng, t);
            let alt = -f[0].x[IP + 2] + rng.random_range(-0.3..0.3);
            let noise = Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let fix = GpsFix {
                t_s: t,
                pos_ned_m: f[0].pos_ned_m() + noise,
                vel_ned_m_s: Some(f[0].vel_ned_m_s()),
            };
            for g in f.iter_mut() {
                g.predict(&imu);
                if k % 2 == 0 {
                    g.fuse_baro(alt);
                }
                if k % 10 == 0 {
                    g.fuse_gps(&fix);
                }
            }
            // After the first seconds, once the averaged baro has had a few batches.
            if k % 10 == 0 && t >= 3.0 {
                for (a, b) in [
                    (f[0].pos_cov_m2(), f[1].pos_cov_m2()),
                    (f[0].vel_cov_m2_s2(), f[1].vel_cov_m2_s2()),
                ] {
                    for i in 0..3 {
                        let e = (b[(i, i)] / a[(i, i)]).sqrt().ln().abs();
                        worst_sigma = worst_sigma.max(e);
                    }
                }
                let d = f[1].pos_ned_m() - f[0].pos_ned_m();
                for i in 0..3 {
                    worst_est = worst_est.max(d[i].abs() / f[0].pos_cov_m2()[(i, i)].sqrt());
                }
            }
        }
        assert!(
            worst_sigma < 0.01,
            "baro {baro_interval_s}: sigma off by {worst_sigma}"
        );
        assert!(
            worst_est < est_bound,
            "baro {baro_interval_s}: estimates {worst_est} sigma apart"
        );
    }
}

#[test]
fn a_bridged_interval_adds_its_error_to_the_attitude_and_velocity_covariance() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut f = flown_filter(&mut rng);
    let before = f.clone();
    let ia = f.ia().expect("strapdown");
    let prev = random_imu(&mut rng, 1.51);
    let mut next = random_imu(&mut rng, 1.55);
    next.dt_s = 0.04;
    // A roll-rate swing of 0.4 rad/s across three lost samples, the force unchanged.
    next.gyro_b_rad_s = prev.gyro_b_rad_s + Vector3::new(0.4, 0.0, 0.0);
    next.accel_b_m_s2 = prev.accel_b_m_s2;
    let error = next.bridge_error(&prev, BRIDGE_ERROR_PER_CHANGE);
    assert_eq!(error.gyro_b_rad_s, Vector3::new(0.2, 0.0, 0.0));
    assert_eq!(error.accel_b_m_s2, Vector3::zeros());
    let (bridge, _) = next.bridged(&prev, 0.01);
    let bridge = bridge.expect("a gap of four periods");
    f.add_bridge_error(&bridge, &error);
    // The roll axis rotated to NED by the filter's attitude: (0.2 rad/s * 0.03 s)^2.
    let r = f
        .attitude()
        .expect("attitude")
        .to_rotation_matrix()
        .into_inner();
    let axis = r.column(0);
    let added = &f.p - &before.p;
    for i in 0..3 {
        for j in 0..3 {
            let want = 0.006f64.powi(2) * axis[i] * axis[j];
            assert!((added[(ia + i, ia + j)] - want).abs() < 1e-15, "{i} {j}");
            assert_eq!(
                added[(IV + i, IV + j)],
                0.0,
                "no force error: velocity unchanged"
            );
        }
    }
    assert_eq!(f.p, f.p.transpose(), "exactly symmetric");
    assert_eq!(f.x, before.x, "the state is not moved");
    // Outside what the prediction integrates, nothing.
    let mut g = before.clone();
    let long = ImuInput {
        dt_s: 0.5,
        ..bridge
    };
    g.add_bridge_error(&long, &error);
    assert_eq!(g.p, before.p);
}
