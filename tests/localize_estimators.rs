//! The RSS estimators of paper section 4.1-4.2: exact recovery, degenerate geometry as errors,
//! covariance against empirical scatter, and the Cramer-Rao bound (Patwari et al. 2003).

use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rcaapf::localize::crlb::{crlb_ne_m2, crlb_rmse_m};
use rcaapf::localize::trilateration::{norrdine, Norrdine};
use rcaapf::localize::{solve, synth, Estimator, Gbs, LocalizeError, PathLoss, SolveParams};

fn pl(p0_dbm: f64, alpha: f64) -> PathLoss {
    PathLoss { p0_dbm, alpha }
}

/// Irregular sites with different heights and path-loss models, so no symmetry hides an error.
fn irregular_sites() -> Vec<Gbs> {
    let raw = [
        (1, 0.0, 0.0, -10.0, -30.0, 2.0),
        (2, 310.0, 40.0, 0.0, -35.0, 2.4),
        (3, 120.0, 280.0, -25.0, -28.0, 1.8),
        (4, -60.0, 190.0, 0.0, -40.0, 3.1),
        (5, 250.0, 330.0, -5.0, -32.0, 2.2),
        (6, 40.0, -150.0, 0.0, -30.0, 2.6),
        (7, 380.0, -90.0, -15.0, -33.0, 2.0),
        (8, -120.0, -40.0, 0.0, -31.0, 2.9),
    ];
    raw.iter()
        .map(|&(id, n, e, d, p0, a)| Gbs {
            id,
            pos_ned_m: Vector3::new(n, e, d),
            path_loss: pl(p0, a),
        })
        .collect()
}

#[test]
fn every_estimator_recovers_the_position_exactly_from_noise_free_readings() {
    // Given noise-free readings of eq. (4) from 3, 4 and 8 GBSs at several UAV positions,
    // when each estimator solves them, then it returns the true position to millimetres.
    let sites = irregular_sites();
    let truths = [
        Vector3::new(100.0, 100.0, -60.0),
        Vector3::new(-30.0, 250.0, -120.0),
        Vector3::new(420.0, -200.0, -35.0),
        Vector3::new(0.5, 0.5, -40.0),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for n in [3, 4, 8] {
        for truth in &truths {
            let epoch = synth::epoch(&sites[..n], truth, 0.0, &mut rng);
            for est in Estimator::ALL {
                let fix = solve(&epoch, est, &SolveParams::default())
                    .unwrap_or_else(|e| panic!("{} N={n} at {truth:?}: {e}", est.name()));
                let err = (fix.pos_ne_m - Vector2::new(truth.x, truth.y)).norm();
                let tol = if est == Estimator::Grid { 0.02 } else { 1e-3 };
                assert!(
                    err < tol,
                    "{} N={n} at {truth:?}: error {err} m",
                    est.name()
                );
                assert!(fix.cov_ne_m2.iter().all(|v| v.is_finite()));
                assert!(
                    fix.cov_ne_m2.determinant() > 0.0,
                    "{}: covariance not positive",
                    est.name()
                );
            }
        }
    }
}

#[test]
fn norrdine_three_anchors_in_3d_give_the_two_mirror_solutions_of_eqs_18_20() {
    // Given three ground anchors and exact 3-D ranges to a point 70 m up (eq. (17) with rank 3),
    // when Norrdine's algebraic solution runs, then it returns the point and its mirror image below
    // the ground plane.
    let sites = [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(300.0, 20.0, 0.0),
        Vector3::new(90.0, 260.0, 0.0),
    ];
    let truth = Vector3::new(120.0, 80.0, -70.0);
    let r2: Vec<f64> = sites.iter().map(|s| (truth - s).norm_squared()).collect();
    match norrdine::<3>(&sites, &r2) {
        Ok(Norrdine::Pair(a, b)) => {
            let mirror = Vector3::new(truth.x, truth.y, -truth.z);
            let ok = ((a - truth).norm() < 1e-6 && (b - mirror).norm() < 1e-6)
                || ((b - truth).norm() < 1e-6 && (a - mirror).norm() < 1e-6);
            assert!(ok, "got {a:?} and {b:?}");
        }
        other => panic!("expected two mirror solutions, got {other:?}"),
    }
    // With a fourth, non-coplanar anchor A0 has full rank and the solution is unique.
    let sites4 = [
        sites[0],
        sites[1],
        sites[2],
        Vector3::new(50.0, 50.0, -40.0),
    ];
    let r2: Vec<f64> = sites4.iter().map(|s| (truth - s).norm_squared()).collect();
    match norrdine::<3>(&sites4, &r2) {
        Ok(Norrdine::Unique(p)) => assert!((p - truth).norm() < 1e-6, "got {p:?}"),
        other => panic!("expected a unique solution, got {other:?}"),
    }
}

#[test]
fn degenerate_inputs_are_error_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let truth = Vector3::new(50.0, 80.0, -60.0);
    // Collinear GBSs: every cost is mirror-symmetric about their line.
    let line: Vec<Gbs> = (0..4)
        .map(|k| Gbs {
            id: k + 1,
            pos_ned_m: Vector3::new(100.0 * k as f64, 0.0, 0.0),
            path_loss: pl(-30.0, 2.0),
        })
        .collect();
    let epoch = synth::epoch(&line, &truth, 1.0, &mut rng);
    for est in Estimator::ALL {
        assert_eq!(
            solve(&epoch, est, &SolveParams::default()),
            Err(LocalizeError::CollinearGbs),
            "{}",
            est.name()
        );
    }
    // Fewer than three readings.
    let sites = irregular_sites();
    let epoch = synth::epoch(&sites[..2], &truth, 1.0, &mut rng);
    for est in Estimator::ALL {
        assert_eq!(
            solve(&epoch, est, &SolveParams::default()),
            Err(LocalizeError::TooFewReadings { got: 2, need: 3 })
        );
    }
    // A NaN reading.
    let mut epoch = synth::epoch(&sites[..4], &truth, 1.0, &mut rng);
    epoch.readings[2].rss_dbm = f64::NAN;
    for est in Estimator::ALL {
        assert!(matches!(
            solve(&epoch, est, &SolveParams::default()),
            Err(LocalizeError::NonFinite { .. })
        ));
    }
    // A non-positive path-loss exponent and a duplicated GBS.
    let mut epoch = synth::epoch(&sites[..4], &truth, 1.0, &mut rng);
    epoch.readings[1].gbs.path_loss.alpha = 0.0;
    assert!(matches!(
        solve(&epoch, Estimator::Ml, &SolveParams::default()),
        Err(LocalizeError::InvalidParameter { what: "alpha", .. })
    ));
    let mut epoch = synth::epoch(&sites[..4], &truth, 1.0, &mut rng);
    epoch.readings[3] = epoch.readings[0];
    assert!(matches!(
        solve(&epoch, Estimator::Nls, &SolveParams::default()),
        Err(LocalizeError::DuplicateGbs { .. })
    ));
}

#[test]
fn crlb_matches_patwari_for_the_reference_ring() {
    // REFERENCE.md: UAV at the centre of N GBSs on a 500 m ring, 100 m altitude, 4 dB, alpha 2:
    // 277 / 239 / 169 m for N = 3 / 4 / 8. Closed form: F = b^2 N/2 r^2/d^4 I.
    let truth = Vector3::new(0.0, 0.0, -100.0);
    for (n, expected) in [(3, 277.0), (4, 239.0), (8, 169.0)] {
        let sites: Vec<(Gbs, f64)> = synth::ring(n, 500.0, Vector2::zeros(), pl(-30.0, 2.0))
            .into_iter()
            .map(|g| (g, 4.0))
            .collect();
        let rmse = crlb_rmse_m(&sites, &truth).expect("regular ring");
        assert!((rmse - expected).abs() < 1.0, "N={n}: {rmse}");
        let b = 20.0 / (4.0 * std::f64::consts::LN_10);
        let d2: f64 = 500.0 * 500.0 + 100.0 * 100.0;
        let per_axis = 1.0 / (b * b * n as f64 / 2.0 * 500.0 * 500.0 / (d2 * d2));
        assert!((rmse - (2.0 * per_axis).sqrt()).abs() < 1e-6 * rmse);
    }
    // Collinear GBSs with the UAV on their line: no information across it.
    let line: Vec<(Gbs, f64)> = (0..3)
        .map(|k| {
            (
                Gbs {
                    id: k + 1,
                    pos_ned_m: Vector3::new(100.0 * k as f64, 0.0, 0.0),
                    path_loss: pl(-30.0, 2.0),
                },
                2.0,
            )
        })
        .collect();
    assert_eq!(
        crlb_ne_m2(&line, &Vector3::new(50.0, 0.0, -60.0)),
        Err(LocalizeError::SingularInformation)
    );
}

struct Scatter {
    mse_m2: f64,
    mean_pred_trace_m2: f64,
}

fn scatter(
    est: Estimator,
    sites: &[Gbs],
    truth: &Vector3<f64>,
    sigma_db: f64,
    trials: usize,
    seed: u64,
) -> Scatter {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut se, mut tr) = (0.0, 0.0);
    for _ in 0..trials {
        let epoch = synth::epoch(sites, truth, sigma_db, &mut rng);
        let fix = solve(&epoch, est, &SolveParams::default()).expect("solvable");
        se += (fix.pos_ne_m - Vector2::new(truth.x, truth.y)).norm_squared();
        tr += fix.cov_ne_m2.trace();
    }
    Scatter {
        mse_m2: se / trials as f64,
        mean_pred_trace_m2: tr / trials as f64,
    }
}

#[test]
fn covariance_matches_empirical_scatter_and_no_estimator_beats_the_crlb() {
    // Given the efficient regime (UAV inside 5 GBSs at ~150 m, 1 dB shadowing, CRLB ~ 10 m),
    // when each estimator solves the same 1500 independent epochs, then
    // - its reported covariance matches its empirical MSE within 20 %,
    // - its MSE is not below the CRLB (8 % allowance: three standard deviations of a 1500-trial
    //   MSE estimate), and
    // - the efficient ones (NLS, WNLS, ML, grid) are within 1.15x of the CRLB in RMSE.
    let sites = irregular_sites()[..5].to_vec();
    let truth = Vector3::new(140.0, 130.0, -60.0);
    let sigma_db = 1.0;
    let with_sigma: Vec<(Gbs, f64)> = sites.iter().map(|g| (*g, sigma_db)).collect();
    let crlb = crlb_ne_m2(&with_sigma, &truth)
        .expect("good geometry")
        .trace();
    for est in Estimator::ALL {
        let s = scatter(est, &sites, &truth, sigma_db, 1500, 10);
        let ratio_cov = s.mean_pred_trace_m2 / s.mse_m2;
        assert!(
            (0.8..1.25).contains(&ratio_cov),
            "{}: predicted/empirical = {ratio_cov}",
            est.name()
        );
        assert!(
            s.mse_m2 > 0.92 * crlb,
            "{}: MSE {} below CRLB {crlb}",
            est.name(),
            s.mse_m2
        );
        if est != Estimator::Trilateration {
            let eff = (s.mse_m2 / crlb).sqrt();
            assert!(eff < 1.15, "{}: RMSE/CRLB = {eff}", est.name());
        }
    }
}

#[test]
fn weighting_helps_when_gbs_noise_differs() {
    // Given GBSs of very different shadowing (1 dB and 6 dB), when NLS (unweighted) and WNLS
    // (C^-1, eq. (10)) solve the same epochs, then WNLS is more accurate, and its covariance, unlike
    // NLS's, is the CRLB.
    let sites = irregular_sites();
    let truth = Vector3::new(140.0, 100.0, -60.0);
    let sigmas = [1.0, 5.0, 1.0, 5.0, 1.0, 5.0, 1.0, 5.0];
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let (mut se_nls, mut se_wnls) = (0.0, 0.0);
    let trials = 400;
    for _ in 0..trials {
        let mut epoch = synth::epoch(&sites, &truth, 1.0, &mut rng);
        for (r, s) in epoch.readings.iter_mut().zip(sigmas) {
            // Rescale the unit-variance draw to this GBS's sigma.
            let mean = r.gbs.mean_rss_dbm(&truth);
            r.rss_dbm = mean + (r.rss_dbm - mean) * s;
            r.sigma_db = s;
        }
        let t = Vector2::new(truth.x, truth.y);
        se_nls += (solve(&epoch, Estimator::Nls, &SolveParams::default())
            .expect("nls")
            .pos_ne_m
            - t)
            .norm_squared();
        se_wnls += (solve(&epoch, Estimator::Wnls, &SolveParams::default())
            .expect("wnls")
            .pos_ne_m
            - t)
            .norm_squared();
    }
    assert!(se_wnls < 0.8 * se_nls, "WNLS {se_wnls} vs NLS {se_nls}");
    let with_sigma: Vec<(Gbs, f64)> = sites.iter().zip(sigmas).map(|(g, s)| (*g, s)).collect();
    let crlb = crlb_ne_m2(&with_sigma, &truth).expect("geometry").trace();
    let eff = se_wnls / trials as f64 / crlb;
    assert!((0.9..1.3).contains(&eff), "WNLS MSE / CRLB = {eff}");
}
