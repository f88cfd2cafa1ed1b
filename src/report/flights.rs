//! The report's flight section: the paper's Figures 5, 10, 11 and 12 from seeded
//! `rcaapf fly` flights of one scenario (the same route and obstacles, the same seed): without a
//! fault (Fig. 11), with the scenario's GPS fault and no recovery (Fig. 12 a), and with the fault
//! and the companion's recovery (Fig. 12 b; its RSS readings are Fig. 5, its RSS trilateration
//! fixes against the true path Fig. 10), and that flight's position error over time.

use std::collections::BTreeMap;

use rcaapf_sim::runner::SimConfig;

use crate::companion::CompanionConfig;
use crate::detect::flight::mixture_sigma_db;
use crate::fly::{fly, FlyLogs, FlyReport};
use crate::localize::crlb::crlb_rmse_m;
use crate::localize::{solve, Estimator, RssEpoch, RssReading, SolveParams};
use crate::plan::V2;

use super::flight::{config_route_ne_m, flight_map, rss_chart, truth_at};
use super::markdown::{opt, table};
use super::plot::{colors, line_chart_svg, map_svg, LineChart, MapLayer, Series, Stroke, VLine};
use super::{Figure, Headline, ReportError, Section};

/// One flown variant.
pub struct Flown {
    pub label: &'static str,
    pub command: String,
    pub report: FlyReport,
    pub logs: FlyLogs,
}

/// Flies `cfg` (scenario `name`, file `path` for the commands) three ways on `seed`.
///
/// # Errors
/// [`ReportError::Flight`] when the simulator refuses the scenario.
pub fn fly_three(
    name: &str,
    path: &str,
    cfg: &SimConfig,
    seed: u64,
) -> Result<Vec<Flown>, ReportError> {
    let no_fault_path = path.replace(".toml", "_no_fault.toml");
    let variants: [(&'static str, bool, bool, String); 3] = [
        (
            "no fault (Fig. 11)",
            false,
            true,
            format!("rcaapf fly --scenario {no_fault_path} --seed {seed}"),
        ),
        (
            "fault, no recovery (Fig. 12 a)",
            true,
            false,
            format!("rcaapf fly --scenario {path} --seed {seed} --no-recovery"),
        ),
        (
            "fault and recovery (Fig. 12 b)",
            true,
            true,
            format!("rcaapf fly --scenario {path} --seed {seed}"),
        ),
    ];
    let mut out = Vec::new();
    for (label, fault, recovery, command) in variants {
        let mut c = cfg.clone();
        c.seed = seed;
        if !fault {
            c.faults.clear();
        }
        let companion = CompanionConfig {
            recovery,
            ..CompanionConfig::default()
        };
        let (report, logs) =
            fly(c, companion, 10.0, 2.0, false).map_err(|source| ReportError::Flight {
                scenario: name.to_string(),
                source,
            })?;
        out.push(Flown {
            label,
            command,
            report,
            logs,
        });
    }
    Ok(out)
}

/// (t_s, true down m) of the estimate CSV's rows.
fn truth_down(logs: &FlyLogs) -> Vec<(f64, f64)> {
    let Some(csv) = &logs.estimate_csv else {
        return Vec::new();
    };
    csv.lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let t = f.next()?.parse().ok()?;
            let down = f.nth(2)?.parse().ok()?;
            Some((t, down))
        })
        .collect()
}

/// The median true down (m) of the logged rows above 20 m: the cruise altitude.
pub fn cruise_down_m(logs: &FlyLogs) -> Option<f64> {
    let downs: Vec<f64> = truth_down(logs)
        .into_iter()
        .map(|d| d.1)
        .filter(|d| *d < -20.0)
        .collect();
    crate::campaign::faults::median(&downs)
}

/// The RSS fix by `estimator` of every epoch with a reading from each GBS: (t_s, fix NE m).
/// The altitude is known (the paper's `H_u`): the true one of the nearest logged row. Each
/// reading's sigma is the LOS/NLOS mixture's at the true position
/// ([`crate::cli::detect::mixture_sigma_db`], what the companion's monitor uses at its own).
pub fn rss_fixes(cfg: &SimConfig, logs: &FlyLogs, estimator: Estimator) -> Vec<(f64, V2)> {
    let downs = truth_down(logs);
    let mut epochs: BTreeMap<i64, Vec<(u8, f64)>> = BTreeMap::new();
    for (t, id, dbm) in &logs.rss {
        epochs
            .entry((t * 1e3).round() as i64)
            .or_default()
            .push((*id, *dbm));
    }
    let params = SolveParams::default();
    let mut out = Vec::new();
    for (t_ms, readings) in epochs {
        let t = t_ms as f64 / 1e3;
        let k = downs
            .partition_point(|d| d.0 < t)
            .min(downs.len().saturating_sub(1));
        let down = downs.get(k).map(|d| d.1).unwrap_or(-60.0);
        let Some(truth) = truth_at(logs, t) else {
            continue;
        };
        let pos = nalgebra::Vector3::new(truth.x, truth.y, down);
        let rs: Vec<RssReading> = cfg
            .world
            .gbs
            .iter()
            .filter_map(|g| {
                readings.iter().find(|r| r.0 == g.id).map(|r| RssReading {
                    gbs: *g,
                    rss_dbm: r.1,
                    sigma_db: mixture_sigma_db(&cfg.radio, g, &pos),
                })
            })
            .collect();
        if rs.len() < cfg.world.gbs.len().max(3) {
            continue;
        }
        let epoch = RssEpoch {
            readings: rs,
            uav_down_m: down,
        };
        if let Ok(fix) = solve(&epoch, estimator, &params) {
            out.push((t, fix.pos_ne_m));
        }
    }
    out
}

fn vlines(r: &FlyReport) -> Vec<VLine> {
    let mut v = Vec::new();
    if let Some(t) = r.fault_onset_s {
        v.push(VLine {
            label: format!("fault begins ({t:.1} s)"),
            x: t,
            color: colors::RED,
        });
    }
    if let Some(t) = r.detection_time_s {
        v.push(VLine {
            label: format!("fault detected ({t:.1} s)"),
            x: t,
            color: colors::BLACK,
        });
    }
    v
}

/// (t_s, the companion's claimed horizontal 1-sigma, m) of the estimate CSV's rows.
fn claimed_sigma_m(logs: &FlyLogs) -> Vec<(f64, f64)> {
    let Some(csv) = &logs.estimate_csv else {
        return Vec::new();
    };
    let col = csv
        .lines()
        .next()
        .and_then(|h| h.split(',').position(|c| c == "sigma_h_m"));
    let Some(col) = col else {
        return Vec::new();
    };
    csv.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.first()?.parse().ok()?, f.get(col)?.parse().ok()?))
        })
        .collect()
}

/// Horizontal errors over time: the GPS as reported, and the companion's estimate with the
/// 1-sigma it claims, from the alarm on (the per-epoch RSS fixes are hundreds of metres off and
/// have Fig. 10).
fn error_chart(f: &Flown) -> LineChart {
    let track = &f.logs.track;
    let t_alarm = f.report.detection_time_s.unwrap_or(f64::INFINITY);
    let gps: Vec<(f64, f64)> = track
        .iter()
        .filter_map(|p| p.2.map(|g| (p.0, (g - p.1).norm())))
        .collect();
    let est: Vec<(f64, f64)> = track
        .iter()
        .filter(|p| p.0 >= t_alarm)
        .filter_map(|p| p.3.map(|e| (p.0, (e - p.1).norm())))
        .collect();
    let sigma: Vec<(f64, f64)> = claimed_sigma_m(&f.logs)
        .into_iter()
        .filter(|p| p.0 >= t_alarm)
        .collect();
    let y_max = gps
        .iter()
        .chain(&est)
        .chain(&sigma)
        .map(|p| p.1)
        .fold(5.0f64, f64::max);
    LineChart {
        title: format!("{}: horizontal position error", f.label),
        x_label: "time (s)".into(),
        y_label: "horizontal position error (m)".into(),
        series: vec![
            Series {
                label: "GPS as reported".into(),
                color: colors::RED,
                stroke: Stroke::Solid,
                points: gps,
            },
            Series {
                label: "companion estimate".into(),
                color: colors::GREEN,
                stroke: Stroke::Solid,
                points: est,
            },
            Series {
                label: "companion's own 1-sigma".into(),
                color: colors::GREEN,
                stroke: Stroke::Dashed,
                points: sigma,
            },
        ],
        vlines: vlines(&f.report),
        y_range: Some((0.0, y_max * 1.1)),
        y_decimals: 0,
        ..LineChart::default()
    }
}

/// The per-epoch RSS CRLB (`sqrt(trace F^-1)`, m) at each point of the true track, each
/// GBS's shadowing the LOS/NLOS mixture's there.
fn crlb_along(cfg: &SimConfig, logs: &FlyLogs) -> Vec<(f64, f64)> {
    let downs = truth_down(logs);
    logs.track
        .iter()
        .filter_map(|p| {
            let k = downs
                .partition_point(|d| d.0 < p.0)
                .min(downs.len().saturating_sub(1));
            let down = downs.get(k).map(|d| d.1).unwrap_or(-60.0);
            let pos = nalgebra::Vector3::new(p.1.x, p.1.y, down);
            let sites: Vec<_> = cfg
                .world
                .gbs
                .iter()
                .map(|g| (*g, mixture_sigma_db(&cfg.radio, g, &pos)))
                .collect();
            crlb_rmse_m(&sites, &pos).ok().map(|c| (p.0, c))
        })
        .collect()
}

fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

/// The section: the flights' table and the figures.
///
/// # Errors
/// [`ReportError::Plot`] when a figure cannot be drawn.
pub fn section(
    name: &str,
    cfg: &SimConfig,
    flown: &[Flown],
    size: &str,
    seed: u64,
    wall_s: f64,
) -> Result<Section, ReportError> {
    let route = config_route_ne_m(cfg);
    let mut md = format!(
        "## Figures 5, 10, 11 and 12: one seeded flight\n\n\
         Size `{size}` (the same at every size): scenario `{name}`, seed {seed}, three flights \
         of the same route among the same obstacles; measured in {wall_s:.1} s. Commands (each \
         writes the same flight's CSVs and map.svg, rss.svg):\n\n"
    );
    for f in flown {
        md.push_str(&format!("- {}: `{}`\n", f.label, f.command));
    }
    let rows: Vec<Vec<String>> = flown
        .iter()
        .map(|f| {
            let r = &f.report;
            vec![
                f.label.to_string(),
                format!(
                    "{}{}",
                    r.summary.outcome,
                    r.summary
                        .obstacle
                        .map(|o| format!(" (obstacle {o})"))
                        .unwrap_or_default()
                ),
                if r.reached_goal { "yes" } else { "no" }.into(),
                format!("{:.1}", r.final_distance_to_goal_m),
                opt(r.fault_onset_s, 1),
                opt(r.detection_time_s, 1),
                opt(r.detection_delay_s, 2),
                opt(r.nav_rmse_m, 2),
                r.replans.to_string(),
                format!("{:.2}", r.summary.min_obstacle_clearance_m),
            ]
        })
        .collect();
    md.push('\n');
    md.push_str(&table(
        &[
            "flight",
            "outcome",
            "goal reached",
            "final distance to goal m",
            "fault onset s",
            "alarm s",
            "delay s",
            "nav RMSE after alarm m",
            "replans",
            "min obstacle clearance m",
        ],
        "llrrrrrrrr",
        &rows,
    ));
    md.push('\n');
    let mut figures = Vec::new();
    let mut headline = Vec::new();
    let files = [
        "fig11_no_fault.svg",
        "fig12a_no_recovery.svg",
        "fig12b_recovery.svg",
    ];
    for (f, file) in flown.iter().zip(files) {
        let map = flight_map(
            &format!("{name}: {}", f.label),
            &cfg.world,
            &route,
            &f.logs,
            &f.report,
        );
        figures.push(Figure {
            file: file.into(),
            svg: map_svg(&map)?,
        });
        md.push_str(&format!(
            "![{}](figures/{file})\n\n*{}: the true path, the GPS position as the autopilot \
             received it, the mission's route, the companion's replanned path and estimate, \
             start, goal, where the fault began and where it was detected, the GBS sites.*\n\n",
            f.label, f.label
        ));
    }
    if let Some(f) = flown.last() {
        let rss = rss_chart(
            &format!("Fig. 5: RSS of each GBS ({})", f.label),
            &f.logs,
            &f.report,
            1,
        );
        figures.push(Figure {
            file: "fig5_rss.svg".into(),
            svg: line_chart_svg(&rss)?,
        });
        md.push_str(
            "![RSS of each GBS over time](figures/fig5_rss.svg)\n\n*Fig. 5: the received \
             signal strength of each GBS over the flight with recovery, as the companion \
             received it (log-normal shadowing, LOS/NLOS).*\n\n",
        );
        let tri = rss_fixes(cfg, &f.logs, Estimator::Trilateration);
        let ml = rss_fixes(cfg, &f.logs, Estimator::Ml);
        let mut map = flight_map(
            &format!("Fig. 10: true path and RSS fixes ({})", f.label),
            &cfg.world,
            &route,
            &f.logs,
            &f.report,
        );
        map.layers
            .retain(|l| l.label == "true path" || l.label.starts_with("companion"));
        // The view: the GBSs, the true path and the middle 90 % of the ML fixes on each axis.
        let pct = |v: Vec<f64>, q: f64| crate::campaign::faults::percentile(&v, q);
        let axis = |k: usize| -> Option<(f64, f64)> {
            let v: Vec<f64> = ml.iter().map(|p| p.1[k]).collect();
            let w: Vec<f64> = f
                .logs
                .track
                .iter()
                .map(|t| t.1[k])
                .chain(cfg.world.gbs.iter().map(|g| g.pos_ned_m[k]))
                .collect();
            let lo = pct(v.clone(), 0.05)?.min(pct(w.clone(), 0.0)?);
            let hi = pct(v, 0.95)?.max(pct(w, 1.0)?);
            Some((lo - 30.0, hi + 30.0))
        };
        if let (Some(n), Some(e)) = (axis(0), axis(1)) {
            map.view_ne_m = Some((V2::new(n.0, e.0), V2::new(n.1, e.1)));
        }
        for (label, color, fixes) in [
            ("RSS trilateration fix (eqs. 13-20)", colors::PINK, &tri),
            ("RSS ML fix (eq. 11)", colors::BROWN, &ml),
        ] {
            map.layers.insert(
                0,
                MapLayer {
                    label: label.into(),
                    color,
                    stroke: Stroke::Dots,
                    points_ne_m: fixes.iter().map(|p| p.1).collect(),
                },
            );
        }
        figures.push(Figure {
            file: "fig10_rss_fixes.svg".into(),
            svg: map_svg(&map)?,
        });
        let errors = |fixes: &[(f64, V2)]| -> Vec<f64> {
            fixes
                .iter()
                .filter_map(|(t, p)| truth_at(&f.logs, *t).map(|q| (p - q).norm()))
                .collect()
        };
        let median = |v: Vec<f64>| crate::campaign::faults::median(&v);
        let crlb: Vec<f64> = crlb_along(cfg, &f.logs).iter().map(|c| c.1).collect();
        md.push_str(&format!(
            "![True path and RSS fixes](figures/fig10_rss_fixes.svg)\n\n\
             *Fig. 10: the true path against the RSS fix of each epoch, by the paper's \
             closed-form trilateration (eqs. (13)-(20)) and by maximum likelihood (eq. (11)), at \
             the known altitude, and the companion's estimate (RSS fused with the IMU) from the \
             alarm on; the map shows the middle 90 % of the ML fixes on each axis. Median error over {} epochs: trilateration {} m, ML {} m; the per-epoch \
             CRLB along the path, median: {} m. The far GBSs are mostly out of line of sight at this \
             altitude (extra loss), which biases single-epoch fixes.*\n\n",
            ml.len(),
            opt(median(errors(&tri)), 1),
            opt(median(errors(&ml)), 1),
            opt(median(crlb.clone()), 1)
        ));
        figures.push(Figure {
            file: "position_error.svg".into(),
            svg: line_chart_svg(&error_chart(f))?,
        });
        md.push_str(
            "![Horizontal position error over time](figures/position_error.svg)\n\n*Position \
             error against the truth over the flight with recovery: the GPS as reported (the \
             offset appears at the onset), and from the alarm on the companion's estimate \
             (RSS fused with the IMU) with the 1-sigma its filter claims. The RSS fixes of \
             single epochs are in Fig. 10.*\n\n",
        );
        headline.push(Headline {
            quantity: "Fig. 12 flight: companion position error after the alarm (RMSE)".into(),
            ours: format!("{} m", opt(f.report.nav_rmse_m, 2)),
            paper: "-".into(),
            limit: format!(
                "{} m for one RSS epoch alone (CRLB, RMS); the filter adds the IMU",
                opt(rms(&crlb), 1)
            ),
            command: f.command.clone(),
        });
        let outcome = |f: &Flown| {
            if f.report.reached_goal {
                "goal".to_string()
            } else {
                f.report.summary.outcome.clone()
            }
        };
        if let [a, b, c] = flown {
            headline.insert(
                0,
                Headline {
                    quantity: "Figs. 11, 12 a, 12 b: no fault / fault without / with recovery"
                        .into(),
                    ours: format!("{} / {} / {}", outcome(a), outcome(b), outcome(c)),
                    paper: "goal / off course / goal".into(),
                    limit: "-".into(),
                    command: c.command.clone(),
                },
            );
        }
    }
    Ok(Section {
        markdown: md,
        figures,
        headline,
    })
}
