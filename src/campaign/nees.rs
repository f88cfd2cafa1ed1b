//! Filter consistency: the normalised estimation error squared (NEES) of each of the
//! companion's estimators against the simulation's truth, over a Monte Carlo campaign.
//!
//! For an estimate `x` with claimed covariance `P` of a truth `t`, `NEES = (x - t)^T P^-1 (x - t)`;
//! a consistent filter's NEES is chi-square with `d` (the dimension) degrees of freedom, mean
//! `d`. Averaged over `N` independent runs at one time, `N * mean` is chi-square with `N d`
//! degrees of freedom, so the run average lies in `[chi2_0.025(N d) / N, chi2_0.975(N d) / N]`
//! 95 % of the time (Bar-Shalom, Li and Kirubarajan 2001, sec. 5.4.2). The table reports, per
//! filter, the mean NEES over every sample (over `d`: 1 is consistent, above 1 over-confident)
//! and the share of the sampled times whose run average lies in that band.
//!
//! The estimators:
//! - `gps_aided`: the monitor's filter (GPS, baro, RSS; the autopilot's attitude), fault-free
//!   flights; its position covariance is what the GPS gate and CUSUM compare fixes against;
//! - `recovery_aided`: the recovery filter (strapdown, drag) while GPS aids it, fault-free
//!   flights;
//! - `recovery_gps_free`: the recovery filter after a GPS dropout (the fix gone, nothing
//!   misleading), dead-reckoning with the drag, baro and RSS; its sigma sets the recovery
//!   plan's obstacle margin;
//! - `rss_snapshot`: the maximum-likelihood RSS fix of one epoch (eq. (11)) with the inverse
//!   Fisher information as its covariance, at the true altitude, every epoch of the fault-free
//!   flights (what the rejoin and the RSS consistency test use).

use nalgebra::{DMatrix, DVector, Matrix2, Vector2, Vector3};
use rayon::prelude::*;
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

use crate::campaign::faults::sim_seed;
use crate::companion::CompanionConfig;
use crate::detect::stats::chi2_threshold;
use crate::fly::{Flight, FlyError};
use crate::localize::nav::NavFilter;
use crate::report::plot::{colors, LineChart, Series, Stroke};

/// The estimators whose consistency is measured, in table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NeesFilter {
    GpsAided,
    RecoveryAided,
    RecoveryGpsFree,
    RssSnapshot,
}

pub const NEES_FILTERS: [NeesFilter; 4] = [
    NeesFilter::GpsAided,
    NeesFilter::RecoveryAided,
    NeesFilter::RecoveryGpsFree,
    NeesFilter::RssSnapshot,
];

impl NeesFilter {
    pub fn name(self) -> &'static str {
        match self {
            NeesFilter::GpsAided => "gps_aided",
            NeesFilter::RecoveryAided => "recovery_aided",
            NeesFilter::RecoveryGpsFree => "recovery_gps_free",
            NeesFilter::RssSnapshot => "rss_snapshot",
        }
    }
}

/// A campaign.
#[derive(Debug, Clone)]
pub struct NeesConfig {
    /// Flights per scenario (fault-free, and as many with the dropout).
    pub runs: usize,
    pub seed: u64,
    /// The scenarios (name, configuration); their own faults are removed.
    pub scenarios: Vec<(String, SimConfig)>,
    /// The onset of the GPS dropout of the GPS-free flights, s.
    pub dropout_onset_s: f64,
    /// Sampling interval of the filters, s (the RSS snapshot: every epoch).
    pub interval_s: f64,
    pub companion: CompanionConfig,
}

/// One estimate against the truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NeesSample {
    pub filter: NeesFilter,
    pub scenario: usize,
    pub run: usize,
    /// The time index: seconds since take-off (aided filters, snapshots) or since the GPS loss
    /// (GPS-free), rounded to the sampling interval.
    pub t_index: u32,
    /// Position NEES: 3-D (NaN for the 2-D snapshot) and horizontal.
    pub pos_nees: f64,
    pub pos_h_nees: f64,
    /// Horizontal velocity NEES (NaN for the snapshot).
    pub vel_h_nees: f64,
    /// Horizontal error and the claimed horizontal sigma (RMS of the two axes), m.
    pub err_h_m: f64,
    pub sigma_h_m: f64,
}

/// `e^T P^-1 e`, None when `P` is not positive definite.
fn nees(e: &DVector<f64>, p: &DMatrix<f64>) -> Option<f64> {
    let c = p.clone().cholesky()?;
    let v = e.dot(&c.solve(e));
    v.is_finite().then_some(v)
}

fn filter_sample(
    f: &NavFilter,
    truth_pos: &Vector3<f64>,
    truth_vel: &Vector3<f64>,
    which: NeesFilter,
    key: (usize, usize, u32),
) -> Option<NeesSample> {
    let e = f.pos_ned_m() - truth_pos;
    let p = f.pos_cov_m2();
    let ev = f.vel_ned_m_s() - truth_vel;
    let pv = f.vel_cov_m2_s2();
    let e3 = DVector::from_column_slice(e.as_slice());
    let p3 = DMatrix::from_iterator(3, 3, p.iter().copied());
    let e2 = DVector::from_column_slice(&e.as_slice()[..2]);
    let p2 = DMatrix::from_fn(2, 2, |i, j| p[(i, j)]);
    let ev2 = DVector::from_column_slice(&ev.as_slice()[..2]);
    let pv2 = DMatrix::from_fn(2, 2, |i, j| pv[(i, j)]);
    Some(NeesSample {
        filter: which,
        scenario: key.0,
        run: key.1,
        t_index: key.2,
        pos_nees: nees(&e3, &p3)?,
        pos_h_nees: nees(&e2, &p2)?,
        vel_h_nees: nees(&ev2, &pv2).unwrap_or(f64::NAN),
        err_h_m: e.xy().norm(),
        sigma_h_m: (0.5 * (p[(0, 0)] + p[(1, 1)])).max(0.0).sqrt(),
    })
}

/// Flies one mission (with a dropout at `dropout_onset_s` when given) and samples the filters.
fn fly_sampled(
    sim: SimConfig,
    cfg: &NeesConfig,
    scenario: usize,
    run: usize,
    dropout_onset_s: Option<f64>,
) -> Result<Vec<NeesSample>, FlyError> {
    let mut sim = sim;
    sim.faults = dropout_onset_s
        .map(|onset_s| vec![GpsFault::Dropout { onset_s }])
        .unwrap_or_default();
    let mut flight = Flight::new(sim, cfg.companion.clone(), 10.0, 0.0, false)?;
    let mut out = Vec::new();
    let mut next_s = 0.0;
    let mut takeoff_s: Option<f64> = None;
    // Truth at every step, for the RSS epochs (read from the logs after the flight).
    let mut truth_track: Vec<(f64, Vector3<f64>)> = Vec::new();
    let interval_s = cfg.interval_s;
    loop {
        let done = flight.step();
        let t_s = flight.time_s();
        let truth = flight.sim().truth();
        let (pos, vel) = (truth.pos_ned_m, truth.vel_ned_m_s);
        if dropout_onset_s.is_none() {
            truth_track.push((t_s, pos));
        }
        if takeoff_s.is_none() && -pos.z > 2.0 {
            takeoff_s = Some(t_s);
        }
        if t_s + 1e-9 >= next_s {
            next_s += interval_s;
            let comp = flight.companion();
            let airborne = -pos.z > 2.0;
            match (takeoff_s, dropout_onset_s) {
                (Some(t0), None) if airborne && comp.alarm().is_none() => {
                    let k = ((t_s - t0) / interval_s).round() as u32;
                    if let Some(f) = comp.nav_filter() {
                        out.extend(filter_sample(
                            f,
                            &pos,
                            &vel,
                            NeesFilter::GpsAided,
                            (scenario, run, k),
                        ));
                    }
                    if let Some(f) = comp.recovery_filter() {
                        out.extend(filter_sample(
                            f,
                            &pos,
                            &vel,
                            NeesFilter::RecoveryAided,
                            (scenario, run, k),
                        ));
                    }
                }
                (Some(_), Some(onset)) if airborne && comp.alarm().is_some() => {
                    let k = ((t_s - onset) / interval_s).round() as u32;
                    if let Some(f) = comp.nav_filter() {
                        out.extend(filter_sample(
                            f,
                            &pos,
                            &vel,
                            NeesFilter::RecoveryGpsFree,
                            (scenario, run, k),
                        ));
                    }
                }
                _ => {}
            }
        }
        if done {
            break;
        }
    }
    let gbs = flight.companion().gbs_list();
    let sigma_db = cfg.companion.nav.rss_shadow_sigma_db;
    let (_, logs) = flight.finish();
    if let (Some(t0), None) = (takeoff_s, dropout_onset_s) {
        out.extend(snapshot_samples(
            &logs.rss,
            &truth_track,
            &gbs,
            sigma_db,
            cfg.companion.nav.los_mixture,
            t0,
            interval_s,
            scenario,
            run,
        ));
    }
    Ok(out)
}

/// The RSS snapshot fix of every epoch in flight against the truth at its time.
#[allow(clippy::too_many_arguments)]
fn snapshot_samples(
    rss: &[(f64, u8, f64)],
    truth_track: &[(f64, Vector3<f64>)],
    gbs: &[crate::localize::Gbs],
    sigma_db: f64,
    mixture: Option<crate::localize::nav::LosMixture>,
    takeoff_s: f64,
    interval_s: f64,
    scenario: usize,
    run: usize,
) -> Vec<NeesSample> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < rss.len() {
        let t_s = rss[i].0;
        let mut j = i;
        while j < rss.len() && rss[j].0 == t_s {
            j += 1;
        }
        let epoch_rows = &rss[i..j];
        i = j;
        let at = truth_track.partition_point(|(t, _)| *t < t_s);
        let Some((_, truth)) = truth_track.get(at) else {
            continue;
        };
        if -truth.z <= 2.0 || t_s < takeoff_s {
            continue;
        }
        let fix = crate::localize::snapshot_fix(
            gbs,
            epoch_rows.iter().map(|(_, id, dbm)| (*id, *dbm)),
            sigma_db,
            truth.z,
            mixture,
        );
        let Ok(fix) = fix else {
            continue;
        };
        let e: Vector2<f64> = fix.pos_ne_m - truth.xy();
        let c: Matrix2<f64> = fix.cov_ne_m2;
        let Some(n) = nees(
            &DVector::from_column_slice(e.as_slice()),
            &DMatrix::from_iterator(2, 2, c.iter().copied()),
        ) else {
            continue;
        };
        out.push(NeesSample {
            filter: NeesFilter::RssSnapshot,
            scenario,
            run,
            t_index: ((t_s - takeoff_s) / interval_s).round() as u32,
            pos_nees: f64::NAN,
            pos_h_nees: n,
            vel_h_nees: f64::NAN,
            err_h_m: e.norm(),
            sigma_h_m: (0.5 * (c[(0, 0)] + c[(1, 1)])).max(0.0).sqrt(),
        });
    }
    out
}

/// Flies the campaign: per scenario, `runs` fault-free flights and `runs` with a GPS dropout,
/// in parallel. Samples in (scenario, run, dropout) order.
///
/// # Errors
/// A flight that cannot fly.
pub fn run(cfg: &NeesConfig) -> Result<Vec<NeesSample>, FlyError> {
    let jobs: Vec<(usize, usize, bool)> = (0..cfg.scenarios.len())
        .flat_map(|s| (0..cfg.runs).flat_map(move |r| [(s, r, false), (s, r, true)]))
        .collect();
    let per: Vec<Vec<NeesSample>> = jobs
        .into_par_iter()
        .map(|(s, run, dropout)| {
            let mut sim = cfg.scenarios[s].1.clone();
            sim.seed = sim_seed(cfg.seed, run);
            fly_sampled(sim, cfg, s, run, dropout.then_some(cfg.dropout_onset_s))
        })
        .collect::<Result<_, FlyError>>()?;
    Ok(per.into_iter().flatten().collect())
}

/// The consistency of one estimator over the campaign.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NeesRow {
    pub filter: NeesFilter,
    pub samples: usize,
    pub runs: usize,
    /// Mean NEES over every sample, divided by its dimension (1: consistent).
    pub pos_nees_per_dof: Option<f64>,
    pub pos_h_nees_per_dof: f64,
    pub vel_h_nees_per_dof: Option<f64>,
    /// RMS horizontal error and RMS claimed horizontal sigma (per axis), m.
    pub rms_err_m: f64,
    pub rms_sigma_m: f64,
    /// Share of the sampled times (with at least half the runs) whose run-averaged horizontal
    /// position NEES lies in its 95 % chi-square band.
    pub in_band: f64,
    /// Share above the band (over-confident) and below it.
    pub above_band: f64,
    pub below_band: f64,
    pub times: usize,
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// The 95 % band of the mean of `n` chi-square draws with `dof` degrees of freedom each.
pub fn band(n: usize, dof: usize) -> (f64, f64) {
    let k = n * dof;
    (
        chi2_threshold(0.975, k) / n as f64,
        chi2_threshold(0.025, k) / n as f64,
    )
}

/// One row per estimator with samples, in table order.
pub fn rows(samples: &[NeesSample]) -> Vec<NeesRow> {
    rows_of(samples, None)
}

/// One row per estimator with samples of scenario `scenario` (all: None), in table order.
pub fn rows_of(samples: &[NeesSample], scenario: Option<usize>) -> Vec<NeesRow> {
    rows_where(samples, |s| scenario.is_none_or(|sc| s.scenario == sc))
}

/// The bins of time since the GPS loss of [`gps_free_by_time`], s.
pub const SINCE_LOSS_BINS_S: [(u32, u32); 5] =
    [(0, 10), (10, 30), (30, 60), (60, 120), (120, u32::MAX)];

/// The GPS-free recovery filter's row per bin of time since the loss ([`SINCE_LOSS_BINS_S`],
/// in sampling intervals of 1 s), with the bin; bins without samples left out.
pub fn gps_free_by_time(samples: &[NeesSample]) -> Vec<((u32, u32), NeesRow)> {
    SINCE_LOSS_BINS_S
        .iter()
        .filter_map(|&(lo, hi)| {
            rows_where(samples, |s| {
                s.filter == NeesFilter::RecoveryGpsFree && (lo..hi).contains(&s.t_index)
            })
            .into_iter()
            .next()
            .map(|r| ((lo, hi), r))
        })
        .collect()
}

/// One row per estimator with samples that `keep`, in table order.
pub fn rows_where(samples: &[NeesSample], keep: impl Fn(&NeesSample) -> bool) -> Vec<NeesRow> {
    let mut out = Vec::new();
    for filter in NEES_FILTERS {
        let of: Vec<&NeesSample> = samples
            .iter()
            .filter(|s| s.filter == filter && keep(s))
            .collect();
        if of.is_empty() {
            continue;
        }
        let mut runs: Vec<(usize, usize)> = of.iter().map(|s| (s.scenario, s.run)).collect();
        runs.sort_unstable();
        runs.dedup();
        // Per (scenario, time): the run average of the horizontal NEES (the snapshot: per
        // run, the mean of its epochs at that time first).
        let mut by_time: std::collections::BTreeMap<(usize, u32), Vec<(usize, f64)>> =
            Default::default();
        for s in &of {
            by_time
                .entry((s.scenario, s.t_index))
                .or_default()
                .push((s.run, s.pos_h_nees));
        }
        let runs_per_scenario = |sc: usize| runs.iter().filter(|(s, _)| *s == sc).count();
        let (mut inside, mut above, mut below, mut times) = (0usize, 0usize, 0usize, 0usize);
        for ((sc, _), v) in &by_time {
            let mut per_run: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
            for (r, x) in v {
                let e = per_run.entry(*r).or_insert((0.0, 0));
                e.0 += x;
                e.1 += 1;
            }
            let n = per_run.len();
            if 2 * n < runs_per_scenario(*sc) || n == 0 {
                continue;
            }
            let avg = per_run.values().map(|(s, c)| s / *c as f64).sum::<f64>() / n as f64;
            let (lo, hi) = band(n, 2);
            times += 1;
            if avg > hi {
                above += 1;
            } else if avg < lo {
                below += 1;
            } else {
                inside += 1;
            }
        }
        let share = |k: usize| {
            if times == 0 {
                f64::NAN
            } else {
                k as f64 / times as f64
            }
        };
        out.push(NeesRow {
            filter,
            samples: of.len(),
            runs: runs.len(),
            pos_nees_per_dof: mean(of.iter().map(|s| s.pos_nees)).map(|m| m / 3.0),
            pos_h_nees_per_dof: mean(of.iter().map(|s| s.pos_h_nees)).unwrap_or(f64::NAN) / 2.0,
            vel_h_nees_per_dof: mean(of.iter().map(|s| s.vel_h_nees)).map(|m| m / 2.0),
            rms_err_m: mean(of.iter().map(|s| s.err_h_m * s.err_h_m))
                .map_or(f64::NAN, |m| (m / 2.0).sqrt()),
            rms_sigma_m: mean(of.iter().map(|s| s.sigma_h_m * s.sigma_h_m))
                .map_or(f64::NAN, f64::sqrt),
            in_band: share(inside),
            above_band: share(above),
            below_band: share(below),
            times,
        });
    }
    out
}

/// The GPS-free recovery filter per scenario against the time since the GPS loss: the RMS
/// horizontal error per axis over the runs (solid) beside the RMS sigma it claims (dashed), each
/// second with at least half the runs still flying. A consistent filter's two lines coincide.
pub fn gps_free_chart(samples: &[NeesSample], scenarios: &[String]) -> LineChart {
    let mut series = Vec::new();
    for (i, name) in scenarios.iter().enumerate() {
        let of: Vec<&NeesSample> = samples
            .iter()
            .filter(|s| s.filter == NeesFilter::RecoveryGpsFree && s.scenario == i)
            .collect();
        let runs = {
            let mut r: Vec<usize> = of.iter().map(|s| s.run).collect();
            r.sort_unstable();
            r.dedup();
            r.len()
        };
        let mut by_t: std::collections::BTreeMap<u32, (f64, f64, usize)> = Default::default();
        for s in &of {
            let e = by_t.entry(s.t_index).or_default();
            e.0 += s.err_h_m * s.err_h_m / 2.0;
            e.1 += s.sigma_h_m * s.sigma_h_m;
            e.2 += 1;
        }
        let kept: Vec<(f64, f64, f64)> = by_t
            .iter()
            .filter(|(_, (_, _, n))| 2 * n >= runs && *n > 0)
            .map(|(t, (e2, s2, n))| (*t as f64, (e2 / *n as f64).sqrt(), (s2 / *n as f64).sqrt()))
            .collect();
        let color = colors::CYCLE[i % colors::CYCLE.len()];
        series.push(Series {
            label: format!("{name}: RMS error"),
            color,
            stroke: Stroke::Solid,
            points: kept.iter().map(|(t, e, _)| (*t, *e)).collect(),
        });
        series.push(Series {
            label: format!("{name}: claimed sigma"),
            color,
            stroke: Stroke::Dashed,
            points: kept.iter().map(|(t, _, s)| (*t, *s)).collect(),
        });
    }
    series.retain(|s| !s.points.is_empty());
    LineChart {
        title: "GPS-free recovery filter: error against claimed sigma".into(),
        x_label: "time since the GPS loss (s)".into(),
        y_label: "horizontal position, per axis (m)".into(),
        series,
        x_decimals: 0,
        y_decimals: 0,
        ..LineChart::default()
    }
}

/// The table, Markdown.
pub fn markdown(rows: &[NeesRow]) -> String {
    let labelled: Vec<(String, &NeesRow)> = rows
        .iter()
        .map(|r| (r.filter.name().to_string(), r))
        .collect();
    markdown_labelled("filter", &labelled)
}

/// The GPS-free rows per time since the loss, Markdown.
pub fn markdown_by_time(rows: &[((u32, u32), NeesRow)]) -> String {
    let labelled: Vec<(String, &NeesRow)> = rows
        .iter()
        .map(|((lo, hi), r)| {
            let bin = if *hi == u32::MAX {
                format!("{lo} s and more")
            } else {
                format!("{lo}-{hi} s")
            };
            (bin, r)
        })
        .collect();
    markdown_labelled("since the loss", &labelled)
}

fn markdown_labelled(first: &str, rows: &[(String, &NeesRow)]) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let mut s = format!(
        "| {first} | runs | samples | position NEES/dof (3-D) | horizontal NEES/dof | \
         horizontal velocity NEES/dof | RMS error per axis m | RMS claimed sigma m | \
         times in 95 % band | above | below |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (label, r) in rows {
        s += &format!(
            "| {} | {} | {} | {} | {:.2} | {} | {:.2} | {:.2} | {:.0} % of {} | {:.0} % | {:.0} % |\n",
            label,
            r.runs,
            r.samples,
            opt(r.pos_nees_per_dof),
            r.pos_h_nees_per_dof,
            opt(r.vel_h_nees_per_dof),
            r.rms_err_m,
            r.rms_sigma_m,
            100.0 * r.in_band,
            r.times,
            100.0 * r.above_band,
            100.0 * r.below_band,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_of_a_mean_of_chi_squares_narrows_around_the_dimension() {
        let (lo1, hi1) = band(1, 2);
        assert!(
            (lo1 - 0.0506).abs() < 1e-3 && (hi1 - 7.378).abs() < 1e-2,
            "{lo1} {hi1}"
        );
        let (lo, hi) = band(50, 2);
        assert!(lo < 2.0 && hi > 2.0 && hi - lo < 1.2, "{lo} {hi}");
    }

    #[test]
    fn nees_of_an_error_of_one_sigma_per_axis_is_the_dimension() {
        let e = DVector::from_vec(vec![2.0, -3.0]);
        let p = DMatrix::from_diagonal(&DVector::from_vec(vec![4.0, 9.0]));
        assert!((nees(&e, &p).expect("pd") - 2.0).abs() < 1e-12);
        let singular = DMatrix::zeros(2, 2);
        assert!(nees(&e, &singular).is_none());
    }

    fn sample(run: usize, t: u32, h: f64) -> NeesSample {
        NeesSample {
            filter: NeesFilter::GpsAided,
            scenario: 0,
            run,
            t_index: t,
            pos_nees: 1.5 * h,
            pos_h_nees: h,
            vel_h_nees: h,
            err_h_m: 1.0,
            sigma_h_m: 1.0,
        }
    }

    #[test]
    fn an_over_confident_filter_lands_above_the_band() {
        // 20 runs whose horizontal NEES is 2 (consistent) or 8 (sigma half the error).
        let ok: Vec<NeesSample> = (0..20)
            .flat_map(|r| (0..10).map(move |t| sample(r, t, 2.0)))
            .collect();
        let row = &rows(&ok)[0];
        assert_eq!((row.in_band, row.times, row.runs), (1.0, 10, 20));
        assert!((row.pos_h_nees_per_dof - 1.0).abs() < 1e-12);
        let bad: Vec<NeesSample> = (0..20)
            .flat_map(|r| (0..10).map(move |t| sample(r, t, 8.0)))
            .collect();
        let row = &rows(&bad)[0];
        assert_eq!((row.in_band, row.above_band), (0.0, 1.0));
    }
}
