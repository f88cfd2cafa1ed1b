//! The report's localization section: the RMSE of each RSS estimator of `rcaapf bench localize`
//! ([`crate::localize::solve`]) against the Cramer-Rao bound ([`crate::localize::crlb`]) on the
//! scenario's own GBSs, at points of the flown track, over the shadowing level.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rcaapf_sim::runner::SimConfig;

use crate::localize::crlb::crlb_ne_m2;
use crate::localize::{solve, synth, Estimator, SolveParams};

use super::markdown::table;
use super::plot::{colors, line_chart_svg, LineChart, Series, Stroke};
use super::{Figure, Headline, ReportError, Section};

/// Shadowing levels of the table (dB); the scenario's own is added.
pub const SIGMAS_DB: [f64; 4] = [1.0, 2.0, 4.0, 6.0];

/// One row: a shadowing level, the bound and each estimator's RMSE (m; `None`: never solved).
#[derive(Debug, Clone)]
pub struct Row {
    pub sigma_db: f64,
    pub crlb_m: f64,
    pub rmse_m: Vec<Option<f64>>,
    pub failed: Vec<usize>,
}

/// Monte Carlo of every estimator at `points` (NED m) with `trials` epochs each per shadowing
/// level.
pub fn measure(cfg: &SimConfig, points: &[Vector3<f64>], trials: usize, seed: u64) -> Vec<Row> {
    let mut sigmas = SIGMAS_DB.to_vec();
    let own = cfg.radio.sigma_los_db;
    if own > 0.0 && !sigmas.iter().any(|s| (s - own).abs() < 1e-9) {
        sigmas.push(own);
        sigmas.sort_by(f64::total_cmp);
    }
    let sites = &cfg.world.gbs;
    let params = SolveParams::default();
    let n_est = Estimator::ALL.len();
    let mut rows = Vec::new();
    for (si, &sigma) in sigmas.iter().enumerate() {
        let with_sigma: Vec<_> = sites.iter().map(|g| (*g, sigma)).collect();
        let bounds: Vec<f64> = points
            .iter()
            .filter_map(|p| crlb_ne_m2(&with_sigma, p).ok().map(|c| c.trace()))
            .collect();
        let crlb_m = (bounds.iter().sum::<f64>() / bounds.len().max(1) as f64).sqrt();
        let jobs: Vec<(usize, usize)> = (0..points.len())
            .flat_map(|p| (0..trials).map(move |t| (p, t)))
            .collect();
        let (se, solved, failed) = jobs
            .into_par_iter()
            .map(|(p, t)| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(((si as u64) << 48) | ((p as u64) << 32) | t as u64);
                let truth = points[p];
                let epoch = synth::epoch(sites, &truth, sigma, &mut rng);
                let mut acc = (vec![0.0; n_est], vec![0usize; n_est], vec![0usize; n_est]);
                for (i, est) in Estimator::ALL.into_iter().enumerate() {
                    match solve(&epoch, est, &params) {
                        Ok(fix) => {
                            acc.0[i] += (fix.pos_ne_m - truth.xy()).norm_squared();
                            acc.1[i] += 1;
                        }
                        Err(_) => acc.2[i] += 1,
                    }
                }
                acc
            })
            .reduce(
                || (vec![0.0; n_est], vec![0; n_est], vec![0; n_est]),
                |mut a, b| {
                    for i in 0..n_est {
                        a.0[i] += b.0[i];
                        a.1[i] += b.1[i];
                        a.2[i] += b.2[i];
                    }
                    a
                },
            );
        rows.push(Row {
            sigma_db: sigma,
            crlb_m,
            rmse_m: (0..n_est)
                .map(|i| (solved[i] > 0).then(|| (se[i] / solved[i] as f64).sqrt()))
                .collect(),
            failed,
        });
    }
    rows
}

/// `n` points evenly spaced in time along `track` (t_s, NE m), at the altitude `down_m`.
pub fn points_along(track: &[(f64, crate::plan::V2)], n: usize, down_m: f64) -> Vec<Vector3<f64>> {
    if track.is_empty() || n == 0 {
        return Vec::new();
    }
    (0..n)
        .map(|k| {
            let i = (k * (track.len() - 1)) / n.saturating_sub(1).max(1);
            let p = track[i.min(track.len() - 1)].1;
            Vector3::new(p.x, p.y, down_m)
        })
        .collect()
}

/// The section.
///
/// # Errors
/// [`ReportError::Plot`] when the figure cannot be drawn.
pub fn section(
    name: &str,
    cfg: &SimConfig,
    points: &[Vector3<f64>],
    trials: usize,
    seed: u64,
    size: &str,
) -> Result<Section, ReportError> {
    let t0 = std::time::Instant::now();
    let rows = measure(cfg, points, trials, seed);
    let wall_s = t0.elapsed().as_secs_f64();
    let command = format!("rcaapf bench localize --trials {trials} --seed {seed}");
    let mut md = format!(
        "## Localization: RMSE against the Cramer-Rao bound\n\n\
         Size `{size}`: {trials} epochs at each of {} points of the flown track (altitude {:.0} \
         m) per shadowing level, seed {seed}, on the {} GBSs of scenario `{name}`; measured in \
         {wall_s:.1} s. Command for the wider grid (rings, irregular fields, 3-8 GBSs): \
         `{command}`.\n\n\
         Each cell is the horizontal RMSE in metres and, in parentheses, its ratio to the CRLB \
         `sqrt(trace F^-1)` (Patwari et al. 2003) averaged over the points: 1.00 is an \
         efficient estimator, and no unbiased estimator can go below it. Where the bound is a \
         large fraction of the ranges to the GBSs, the estimators are biased (drawn towards the \
         GBSs' area) and can fall below it: the bound is for unbiased estimators. The paper \
         uses trilateration and names NLS, WNLS and ML.\n\n",
        points.len(),
        points.first().map(|p| -p.z).unwrap_or(0.0),
        cfg.world.gbs.len(),
    );
    let mut header = vec!["shadowing sigma dB".to_string(), "CRLB m".to_string()];
    header.extend(Estimator::ALL.iter().map(|e| e.name().to_string()));
    header.push("failed epochs".into());
    let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let mut v = vec![format!("{}", r.sigma_db), format!("{:.2}", r.crlb_m)];
            v.extend(r.rmse_m.iter().map(|m| match m {
                Some(x) => format!("{x:.2} ({:.2})", x / r.crlb_m.max(1e-12)),
                None => "-".into(),
            }));
            let failed: Vec<String> = Estimator::ALL
                .iter()
                .zip(&r.failed)
                .filter(|(_, n)| **n > 0)
                .map(|(e, n)| format!("{} {n}", e.name()))
                .collect();
            v.push(if failed.is_empty() {
                "0".into()
            } else {
                failed.join(", ")
            });
            v
        })
        .collect();
    md.push_str(&table(&header_refs, "rrrrrrrl", &body));
    let mut series: Vec<Series> = Estimator::ALL
        .iter()
        .enumerate()
        .map(|(i, e)| Series {
            label: e.name().into(),
            color: colors::CYCLE[i % colors::CYCLE.len()],
            stroke: Stroke::SolidWithDots,
            points: rows
                .iter()
                .filter_map(|r| r.rmse_m[i].map(|m| (r.sigma_db, m)))
                .collect(),
        })
        .collect();
    series.push(Series {
        label: "CRLB (limit)".into(),
        color: colors::BLACK,
        stroke: Stroke::Dashed,
        points: rows.iter().map(|r| (r.sigma_db, r.crlb_m)).collect(),
    });
    // Up to three times the largest bound: an estimator far above it leaves the plot at the top
    // (its numbers are in the table).
    let crlb_max = rows.iter().map(|r| r.crlb_m).fold(1.0f64, f64::max);
    let y_max = rows
        .iter()
        .flat_map(|r| r.rmse_m.iter().flatten().copied().chain([r.crlb_m]))
        .fold(1.0f64, f64::max)
        .min(3.0 * crlb_max);
    let chart = LineChart {
        title: format!(
            "RSS localization on the {} GBSs of {name}",
            cfg.world.gbs.len()
        ),
        x_label: "shadowing standard deviation (dB)".into(),
        y_label: "horizontal RMSE (m)".into(),
        series,
        x_range: Some((0.0, SIGMAS_DB[3].max(cfg.radio.sigma_los_db) + 0.5)),
        y_range: Some((0.0, y_max * 1.08)),
        ..LineChart::default()
    };
    md.push_str(
        "\n![RMSE of each estimator against the CRLB](figures/localize_crlb.svg)\n\n*RMSE of \
         each estimator over the shadowing level, the CRLB dashed.*\n\n",
    );
    let own = cfg.radio.sigma_los_db;
    let ml = Estimator::ALL
        .iter()
        .position(|e| *e == Estimator::Ml)
        .unwrap_or(3);
    let headline = rows
        .iter()
        .find(|r| (r.sigma_db - own).abs() < 1e-9)
        .map(|r| Headline {
            quantity: format!("RSS localization RMSE, ML, {own} dB shadowing"),
            ours: r.rmse_m[ml]
                .map(|m| format!("{m:.2} m ({:.2} x CRLB)", m / r.crlb_m.max(1e-12)))
                .unwrap_or_else(|| "-".into()),
            paper: "-".into(),
            limit: format!("{:.2} m (CRLB)", r.crlb_m),
            command: command.clone(),
        })
        .into_iter()
        .collect();
    Ok(Section {
        markdown: md,
        figures: vec![Figure {
            file: "localize_crlb.svg".into(),
            svg: line_chart_svg(&chart)?,
        }],
        headline,
    })
}
