//! `rcaapf localize --input FILE.json` (offline RSS localization) and `rcaapf bench localize`
//! (RMSE of every estimator against the Cramer-Rao bound).
//!
//! Files are read here and only here; the estimators in [`crate::localize`] see plain values.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::localize::crlb::crlb_ne_m2;
use crate::localize::{solve, synth, Estimator, Gbs, PathLoss, RssEpoch, RssReading, SolveParams};

/// Arguments of `rcaapf localize`.
#[derive(clap::Args, Debug)]
pub struct LocalizeArgs {
    /// Input JSON: GBS sites and path-loss models, UAV altitude, shadowing sigma, estimator, and
    /// the RSS epochs (see docs/formats.md).
    #[arg(long)]
    pub input: PathBuf,
}

/// One GBS of the input file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GbsIn {
    /// 0-255, as the RCAAPF_RSS and RCAAPF_GBS messages carry it.
    id: u8,
    north_m: f64,
    east_m: f64,
    up_m: f64,
    p0_dbm: f64,
    alpha: f64,
    /// Optional per-GBS shadowing sigma, dB, overriding the file's `sigma_db` (used by `wnls`).
    #[serde(default)]
    sigma_db: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RssIn {
    gbs: u8,
    rss_dbm: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EpochIn {
    t_s: f64,
    rss: Vec<RssIn>,
    /// Optional per-epoch altitude (e.g. from the baro), overriding the file's `uav_up_m`.
    #[serde(default)]
    uav_up_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct InputFile {
    gbs: Vec<GbsIn>,
    uav_up_m: f64,
    sigma_db: f64,
    estimator: String,
    epochs: Vec<EpochIn>,
}

/// One epoch of the output: a position with covariance, or the reason it could not be solved.
#[derive(Debug, Serialize)]
#[serde(untagged)]
enum EpochOut {
    Solved {
        t_s: f64,
        north_m: f64,
        east_m: f64,
        cov_ne: [[f64; 2]; 2],
    },
    Failed {
        t_s: f64,
        error: String,
    },
}

#[derive(Debug, Serialize)]
struct OutputFile {
    epochs: Vec<EpochOut>,
}

/// A validated input: the estimator and one [`RssEpoch`] (or a per-epoch error) per input epoch.
struct Problem {
    estimator: Estimator,
    epochs: Vec<(f64, RssEpoch)>,
}

/// Largest distance of a site or altitude from the origin (m): 1000 km.
const MAX_DISTANCE_M: f64 = 1e6;
/// Widest range of a power or reading (dBm).
const MAX_DBM: f64 = 300.0;
/// Largest shadowing sigma (dB) and path-loss exponent.
const MAX_SIGMA_DB: f64 = 100.0;
const MAX_ALPHA: f64 = 10.0;
/// Largest |t_s| of an epoch (s).
const MAX_T_S: f64 = 1e9;

/// `v` in (0, `max`].
fn positive(file: &Path, field: &str, v: f64, max: f64) -> anyhow::Result<f64> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(v)
    } else {
        bail!(
            "{}: field `{field}`: must be a finite number in (0, {max}], got {v}",
            file.display()
        )
    }
}

/// `v` in [-`max`, `max`].
fn finite(file: &Path, field: &str, v: f64, max: f64) -> anyhow::Result<f64> {
    if v.is_finite() && v.abs() <= max {
        Ok(v)
    } else {
        bail!(
            "{}: field `{field}`: must be a finite number in [-{max}, {max}], got {v}",
            file.display()
        )
    }
}

/// Parses and validates the input text. Every structural problem is an error naming the file, the
/// field and the reason; problems of single epochs (too few readings, collinear GBSs) are left to
/// the estimator so that the other epochs still solve.
fn parse_input(file: &Path, text: &str) -> anyhow::Result<Problem> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let input: InputFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        anyhow::anyhow!("{}: field `{path}`: {inner}", file.display())
    })?;
    let estimator: Estimator = input
        .estimator
        .parse()
        .map_err(|e: String| anyhow::anyhow!("{}: field `estimator`: {e}", file.display()))?;
    let sigma_db = positive(file, "sigma_db", input.sigma_db, MAX_SIGMA_DB)?;
    let uav_up_m = finite(file, "uav_up_m", input.uav_up_m, MAX_DISTANCE_M)?;
    let mut sites: HashMap<u8, (Gbs, f64)> = HashMap::new();
    for (i, g) in input.gbs.iter().enumerate() {
        let f = |name: &str| format!("gbs[{i}].{name}");
        let gbs = Gbs {
            id: g.id,
            pos_ned_m: Vector3::new(
                finite(file, &f("north_m"), g.north_m, MAX_DISTANCE_M)?,
                finite(file, &f("east_m"), g.east_m, MAX_DISTANCE_M)?,
                -finite(file, &f("up_m"), g.up_m, MAX_DISTANCE_M)?,
            ),
            path_loss: PathLoss {
                p0_dbm: finite(file, &f("p0_dbm"), g.p0_dbm, MAX_DBM)?,
                alpha: positive(file, &f("alpha"), g.alpha, MAX_ALPHA)?,
            },
        };
        let s = match g.sigma_db {
            Some(s) => positive(file, &f("sigma_db"), s, MAX_SIGMA_DB)?,
            None => sigma_db,
        };
        if sites.insert(g.id, (gbs, s)).is_some() {
            bail!(
                "{}: field `{}`: duplicate GBS id {}",
                file.display(),
                f("id"),
                g.id
            );
        }
    }
    let mut epochs = Vec::with_capacity(input.epochs.len());
    for (i, e) in input.epochs.iter().enumerate() {
        let t_s = finite(file, &format!("epochs[{i}].t_s"), e.t_s, MAX_T_S)?;
        let up = match e.uav_up_m {
            Some(u) => finite(file, &format!("epochs[{i}].uav_up_m"), u, MAX_DISTANCE_M)?,
            None => uav_up_m,
        };
        let mut readings = Vec::with_capacity(e.rss.len());
        for (j, r) in e.rss.iter().enumerate() {
            let Some(&(gbs, s)) = sites.get(&r.gbs) else {
                bail!(
                    "{}: field `epochs[{i}].rss[{j}].gbs`: unknown GBS id {} (not in `gbs`)",
                    file.display(),
                    r.gbs
                );
            };
            let rss_dbm = finite(
                file,
                &format!("epochs[{i}].rss[{j}].rss_dbm"),
                r.rss_dbm,
                MAX_DBM,
            )?;
            readings.push(RssReading {
                gbs,
                rss_dbm,
                sigma_db: s,
            });
        }
        epochs.push((
            t_s,
            RssEpoch {
                readings,
                uav_down_m: -up,
            },
        ));
    }
    Ok(Problem { estimator, epochs })
}

/// Entry point of `rcaapf localize`.
///
/// # Errors
/// An unreadable or malformed input file (the binary exits with code 2). Epochs that cannot be
/// solved are not errors: they carry `"error"` in the output.
pub fn run(args: LocalizeArgs) -> anyhow::Result<ExitCode> {
    let text = crate::files::read_text(&args.input, crate::files::MAX_LOCALIZE_BYTES)
        .with_context(|| format!("{}: cannot read the input file", args.input.display()))?;
    let problem = parse_input(&args.input, &text)?;
    let params = SolveParams::default();
    let epochs: Vec<EpochOut> = problem
        .epochs
        .iter()
        .map(
            |(t_s, epoch)| match solve(epoch, problem.estimator, &params) {
                Ok(fix) => EpochOut::Solved {
                    t_s: *t_s,
                    north_m: fix.pos_ne_m.x,
                    east_m: fix.pos_ne_m.y,
                    cov_ne: [
                        [fix.cov_ne_m2[(0, 0)], fix.cov_ne_m2[(0, 1)]],
                        [fix.cov_ne_m2[(1, 0)], fix.cov_ne_m2[(1, 1)]],
                    ],
                },
                Err(e) => EpochOut::Failed {
                    t_s: *t_s,
                    error: e.to_string(),
                },
            },
        )
        .collect();
    let mut out = std::io::stdout().lock();
    serde_json::to_writer(&mut out, &OutputFile { epochs })?;
    writeln!(out)?;
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `rcaapf bench localize`.
#[derive(clap::Args, Debug)]
pub struct BenchLocalizeArgs {
    /// Monte Carlo trials per table row.
    #[arg(long, default_value_t = 2000)]
    pub trials: usize,
    /// Seed of the shadowing draws (ChaCha8, one stream per row and trial).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// One benchmark geometry: a GBS layout (for a given N) and the UAV position.
struct Geometry {
    name: &'static str,
    sites: fn(usize) -> Vec<Gbs>,
    truth_ned_m: Vector3<f64>,
    /// Shadowing sigma of GBS k as a multiple of the row's sigma (1 everywhere but `mixed`).
    sigma_scale: fn(usize) -> f64,
}

fn default_pl() -> PathLoss {
    PathLoss {
        p0_dbm: -30.0,
        alpha: 2.0,
    }
}

fn ring500(n: usize) -> Vec<Gbs> {
    synth::ring(n, 500.0, Vector2::zeros(), default_pl())
}

fn ring150(n: usize) -> Vec<Gbs> {
    synth::ring(n, 150.0, Vector2::zeros(), default_pl())
}

/// Irregular sites of different heights and path-loss exponents in a 400 m field.
fn field(n: usize) -> Vec<Gbs> {
    let raw = [
        (0.0, 0.0, -10.0, -30.0, 2.0),
        (310.0, 40.0, 0.0, -35.0, 2.4),
        (120.0, 280.0, -25.0, -28.0, 1.8),
        (-60.0, 190.0, 0.0, -40.0, 3.1),
        (250.0, 330.0, -5.0, -32.0, 2.2),
        (40.0, -150.0, 0.0, -30.0, 2.6),
        (380.0, -90.0, -15.0, -33.0, 2.0),
        (-120.0, -40.0, 0.0, -31.0, 2.9),
    ];
    raw.iter()
        .take(n)
        .enumerate()
        .map(|(k, &(nn, e, d, p0, a))| Gbs {
            id: k as u8 + 1,
            pos_ned_m: Vector3::new(nn, e, d),
            path_loss: PathLoss {
                p0_dbm: p0,
                alpha: a,
            },
        })
        .collect()
}

fn unit_scale(_k: usize) -> f64 {
    1.0
}

fn alternate_scale(k: usize) -> f64 {
    if k.is_multiple_of(2) {
        1.0
    } else {
        2.0
    }
}

fn geometries() -> Vec<Geometry> {
    vec![
        Geometry {
            name: "ring500-centre",
            sites: ring500,
            truth_ned_m: Vector3::new(0.0, 0.0, -100.0),
            sigma_scale: unit_scale,
        },
        Geometry {
            name: "ring150-offset",
            sites: ring150,
            truth_ned_m: Vector3::new(40.0, -30.0, -60.0),
            sigma_scale: unit_scale,
        },
        Geometry {
            name: "ring150-outside",
            sites: ring150,
            truth_ned_m: Vector3::new(230.0, 60.0, -60.0),
            sigma_scale: unit_scale,
        },
        Geometry {
            name: "field-mixed",
            sites: field,
            truth_ned_m: Vector3::new(140.0, 100.0, -60.0),
            sigma_scale: alternate_scale,
        },
    ]
}

/// Per-estimator accumulators of one row.
#[derive(Default, Clone, Copy)]
struct Acc {
    se_m2: f64,
    pred_trace_m2: f64,
    solved: usize,
    failed: usize,
    nanos: u128,
}

fn trial_seed(seed: u64, row: u64, trial: u64) -> u64 {
    // SplitMix64 of the triple: independent, reproducible streams.
    let mut z = seed
        .wrapping_add(row.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(trial.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Entry point of `rcaapf bench localize`: RMSE / CRLB of each estimator per geometry, N and sigma.
///
/// # Errors
/// Only on a failure to write stdout.
pub fn bench(args: BenchLocalizeArgs) -> anyhow::Result<ExitCode> {
    let trials = args.trials.max(1);
    let sigmas = [1.0, 2.0, 4.0, 6.0];
    let ns = [3usize, 4, 8];
    let params = SolveParams::default();
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "# rcaapf bench localize: {trials} trials per row, seed {}; cells are RMSE / CRLB (1.00 = efficient)",
        args.seed
    )?;
    writeln!(
        out,
        "# crlb = sqrt(trace F^-1) (Patwari et al. 2003); crlb/d = crlb over the mean 3-D GBS range;"
    )?;
    writeln!(out, "# ml cov = mean reported trace / empirical MSE of ML; fail = epochs rejected, per estimator")?;
    writeln!(
        out,
        "| geometry | N | sigma dB | crlb m | crlb/d | trilateration | nls | wnls | ml | grid | ml cov | fail |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    let mut totals = [Acc::default(); 5];
    // Worst RMSE / CRLB in the efficient regime: ML and WNLS everywhere, NLS where the shadowing is
    // equal for all GBSs (unweighted NLS is not efficient otherwise, by construction).
    let mut worst_ml: f64 = 0.0;
    let mut worst_wnls: f64 = 0.0;
    let mut worst_nls: f64 = 0.0;
    let mut row_id = 0u64;
    for geo in geometries() {
        for &n in &ns {
            let sites = (geo.sites)(n);
            for &sigma in &sigmas {
                row_id += 1;
                let sig_k: Vec<f64> = (0..n).map(|k| sigma * (geo.sigma_scale)(k)).collect();
                let with_sigma: Vec<(Gbs, f64)> =
                    sites.iter().copied().zip(sig_k.iter().copied()).collect();
                let Ok(crlb) = crlb_ne_m2(&with_sigma, &geo.truth_ned_m) else {
                    writeln!(
                        out,
                        "| {} | {n} | {sigma} | singular | | | | | | | | |",
                        geo.name
                    )?;
                    continue;
                };
                let crlb_mse = crlb.trace();
                let mean_d = sites
                    .iter()
                    .map(|g| g.distance_ned_m(&geo.truth_ned_m))
                    .sum::<f64>()
                    / n as f64;
                let truth_ne = Vector2::new(geo.truth_ned_m.x, geo.truth_ned_m.y);
                let accs = (0..trials as u64)
                    .into_par_iter()
                    .map(|t| {
                        let mut rng = ChaCha8Rng::seed_from_u64(trial_seed(args.seed, row_id, t));
                        let mut epoch = synth::epoch(&sites, &geo.truth_ned_m, 1.0, &mut rng);
                        for (r, s) in epoch.readings.iter_mut().zip(&sig_k) {
                            let mean = r.gbs.mean_rss_dbm(&geo.truth_ned_m);
                            r.rss_dbm = mean + (r.rss_dbm - mean) * s;
                            r.sigma_db = *s;
                        }
                        let mut acc = [Acc::default(); 5];
                        for (i, est) in Estimator::ALL.into_iter().enumerate() {
                            let t0 = Instant::now();
                            let res = solve(&epoch, est, &params);
                            acc[i].nanos += t0.elapsed().as_nanos();
                            match res {
                                Ok(fix) => {
                                    acc[i].se_m2 += (fix.pos_ne_m - truth_ne).norm_squared();
                                    acc[i].pred_trace_m2 += fix.cov_ne_m2.trace();
                                    acc[i].solved += 1;
                                }
                                Err(_) => acc[i].failed += 1,
                            }
                        }
                        acc
                    })
                    .reduce(
                        || [Acc::default(); 5],
                        |mut a, b| {
                            for i in 0..5 {
                                a[i].se_m2 += b[i].se_m2;
                                a[i].pred_trace_m2 += b[i].pred_trace_m2;
                                a[i].solved += b[i].solved;
                                a[i].failed += b[i].failed;
                                a[i].nanos += b[i].nanos;
                            }
                            a
                        },
                    );
                let ratio = |a: &Acc| {
                    if a.solved == 0 {
                        f64::NAN
                    } else {
                        (a.se_m2 / a.solved as f64 / crlb_mse).sqrt()
                    }
                };
                let rel = crlb_mse.sqrt() / mean_d;
                if rel <= EFFICIENT_REL {
                    worst_ml = worst_ml.max(ratio(&accs[3]));
                    worst_wnls = worst_wnls.max(ratio(&accs[2]));
                    if sig_k.iter().all(|s| *s == sigma) {
                        worst_nls = worst_nls.max(ratio(&accs[1]));
                    }
                }
                let ml = &accs[3];
                let ml_cov = (ml.pred_trace_m2 / ml.se_m2.max(f64::MIN_POSITIVE)).max(0.0);
                let failed: Vec<String> = Estimator::ALL
                    .iter()
                    .zip(&accs)
                    .filter(|(_, a)| a.failed > 0)
                    .map(|(e, a)| format!("{} {}", e.name(), a.failed))
                    .collect();
                let failed = if failed.is_empty() {
                    "0".to_string()
                } else {
                    failed.join(", ")
                };
                writeln!(
                    out,
                    "| {} | {n} | {sigma} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {failed} |",
                    geo.name,
                    crlb_mse.sqrt(),
                    rel,
                    ratio(&accs[0]),
                    ratio(&accs[1]),
                    ratio(&accs[2]),
                    ratio(&accs[3]),
                    ratio(&accs[4]),
                    ml_cov,
                )?;
                for i in 0..5 {
                    totals[i].nanos += accs[i].nanos;
                    totals[i].solved += accs[i].solved + accs[i].failed;
                }
            }
        }
    }
    writeln!(out)?;
    writeln!(
        out,
        "# efficient regime (crlb/d <= {EFFICIENT_REL}): worst RMSE / CRLB: ml {worst_ml:.3}, wnls {worst_wnls:.3}, \
         nls (equal sigma) {worst_nls:.3}; target <= 1.15"
    )?;
    writeln!(out, "| estimator | mean solve time us (1 core) |")?;
    writeln!(out, "|---|---|")?;
    for (i, est) in Estimator::ALL.into_iter().enumerate() {
        let us = totals[i].nanos as f64 / 1e3 / totals[i].solved.max(1) as f64;
        writeln!(out, "| {} | {us:.1} |", est.name())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The benchmark's working definition of the efficient regime: the bound is at most this fraction
/// of the mean range, so the cost is close to quadratic over the estimator's spread.
pub const EFFICIENT_REL: f64 = 0.10;
