//! The report's campaign sections: the paper's Table 1 ([`crate::campaign::table1`], as
//! `rcaapf campaign table1`) and the fault campaign ([`crate::campaign::faults`], as
//! `rcaapf campaign faults --no-recovery-too`).

use std::collections::BTreeMap;

use crate::campaign::faults::{self as fc, FaultCampaignConfig, FaultRanges, RunResult};
use crate::campaign::table1::{self, Table1Config, WorldResult};
use crate::companion::CompanionConfig;

use super::markdown::{opt, table};
use super::plot::{colors, line_chart_svg, LineChart, Series, Stroke};
use super::{Figure, Headline, ReportError, Section};

/// The Table 1 campaign with both planners.
///
/// # Errors
/// [`ReportError::World`] when the generator's parameters make an invalid world.
pub fn run_table1(runs: usize, seed: u64) -> Result<(Table1Config, Vec<WorldResult>), ReportError> {
    let cfg = Table1Config {
        runs,
        seed,
        ..Table1Config::default()
    };
    let results = table1::run(&cfg, &|| {})?;
    Ok((cfg, results))
}

/// The Table 1 section: both planners' tables, the success rates against the paper's and
/// against the share of worlds where any path exists, and a figure of the three.
pub fn table1_section(
    cfg: &Table1Config,
    results: &[WorldResult],
    size: &str,
    wall_s: f64,
) -> Result<Section, ReportError> {
    let rows = table1::rows(results);
    let command = format!(
        "rcaapf campaign table1 --runs {} --seed {}",
        cfg.runs, cfg.seed
    );
    let p = &cfg.params;
    let mut md = format!(
        "## Table 1: planner success by obstacle count\n\n\
         Size `{size}`: {} worlds per obstacle count, seed {}; measured in {wall_s:.1} s. \
         Command: `{command}` (the same worlds and numbers).\n\n\
         Worlds: {}x{} m, circle obstacles of radius {}-{} m, vehicle radius {} m + margin {} m, \
         start ({}, {}), goal ({}, {}), three GBSs. Success: the path reaches the goal with every \
         segment clear of the inflated obstacles. The physical limit is the share of worlds where \
         any such path exists (`solvable`, decided exactly by the topological test of \
         `src/plan/exact.rs`): no planner can do better.\n\n",
        cfg.runs,
        cfg.seed,
        p.area.north_max_m - p.area.north_min_m,
        p.area.east_max_m - p.area.east_min_m,
        p.radius_min_m,
        p.radius_max_m,
        p.inflation.vehicle_radius_m,
        p.inflation.margin_m,
        p.start_ne_m.x,
        p.start_ne_m.y,
        p.goal_ne_m.x,
        p.goal_ne_m.y,
    );
    for (name, title) in [
        ("paper", "The paper's planner (RCA-APF, eqs. (21)-(28))"),
        ("robust", "The robust planner (what the companion flies)"),
    ] {
        md.push_str(&format!("{title}:\n\n{}\n", table1::markdown(&rows, name)));
    }
    let by = |planner: &str| -> Vec<&table1::Row> {
        rows.iter().filter(|r| r.planner == planner).collect()
    };
    let (paper, robust) = (by("paper"), by("robust"));
    let mut headline = Vec::new();
    // One row per planner: the success at each obstacle count, slash-separated.
    let counts: Vec<String> = table1::DENSITIES.iter().map(|n| n.to_string()).collect();
    let joined = |rs: &[&table1::Row], f: fn(&table1::Row) -> f64| -> String {
        rs.iter()
            .map(|r| format!("{:.0}", f(r)))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let paper_pct: Vec<String> = table1::PAPER_SUCCESS_PCT
        .iter()
        .map(|p| p.to_string())
        .collect();
    let paper_pct = format!("{} %", paper_pct.join(" / "));
    for (name, rs, paper_col) in [
        ("the paper's planner", &paper, paper_pct),
        ("the robust planner", &robust, "-".to_string()),
    ] {
        headline.push(Headline {
            quantity: format!(
                "Table 1 success at {} obstacles, {name}",
                counts.join(" / ")
            ),
            ours: format!("{} %", joined(rs, |r| r.success_pct)),
            paper: paper_col,
            limit: format!("{} % solvable", joined(rs, |r| r.solvable_pct)),
            command: command.clone(),
        });
    }
    let pts = |rs: &[&table1::Row], f: fn(&table1::Row) -> f64| -> Vec<(f64, f64)> {
        rs.iter().map(|r| (r.n_obstacles as f64, f(r))).collect()
    };
    let chart = LineChart {
        title: "Table 1: success by obstacle count".into(),
        x_label: "obstacles in the 100 m x 100 m area (count)".into(),
        y_label: "worlds reached (%)".into(),
        series: vec![
            Series {
                label: "paper (Table 1)".into(),
                color: colors::GREY,
                stroke: Stroke::SolidWithDots,
                points: table1::DENSITIES
                    .iter()
                    .zip(table1::PAPER_SUCCESS_PCT)
                    .map(|(n, p)| (*n as f64, p))
                    .collect(),
            },
            Series {
                label: "paper's planner, ours".into(),
                color: colors::ORANGE,
                stroke: Stroke::SolidWithDots,
                points: pts(&paper, |r| r.success_pct),
            },
            Series {
                label: "robust planner".into(),
                color: colors::BLUE,
                stroke: Stroke::SolidWithDots,
                points: pts(&robust, |r| r.success_pct),
            },
            Series {
                label: "limit: solvable worlds".into(),
                color: colors::BLACK,
                stroke: Stroke::Dashed,
                points: pts(&robust, |r| r.solvable_pct),
            },
        ],
        x_range: Some((0.0, 110.0)),
        y_range: Some((0.0, 105.0)),
        ..LineChart::default()
    };
    md.push_str(
        "![Table 1 success against obstacle count](figures/table1_success.svg)\n\n\
         *Success against obstacle count: the paper's Table 1, the paper's planner as \
         implemented here, the robust planner, and the share of solvable worlds (the limit).*\n\n",
    );
    Ok(Section {
        markdown: md,
        figures: vec![Figure {
            file: "table1_success.svg".into(),
            svg: line_chart_svg(&chart)?,
        }],
        headline,
    })
}

/// The fault campaign on `scenario`, every draw flown with recovery and without.
///
/// # Errors
/// [`ReportError::Campaign`] when the simulator refuses the scenario.
pub fn run_faults(
    runs: usize,
    seed: u64,
    scenario: (String, rcaapf_sim::runner::SimConfig),
) -> Result<(FaultCampaignConfig, Vec<RunResult>), ReportError> {
    let name = scenario.0.clone();
    let cfg = FaultCampaignConfig {
        runs,
        seed,
        kinds: fc::KINDS.to_vec(),
        no_recovery_too: true,
        scenarios: vec![scenario],
        ranges: FaultRanges::default(),
        goal_radius_m: 10.0,
        companion: CompanionConfig::default(),
        link: Default::default(),
    };
    let results = fc::run(&cfg, &|| {}).map_err(|source| ReportError::Campaign {
        scenario: name,
        source,
    })?;
    Ok((cfg, results))
}

/// Home and total runs with recovery `on`, and the Wilson interval clustered by run.
fn success(results: &[RunResult], on: bool) -> (usize, usize, Option<(f64, f64, f64)>) {
    let runs: Vec<&RunResult> = results.iter().filter(|x| x.spec.recovery == on).collect();
    let home = runs.iter().filter(|x| x.report.reached_goal).count();
    let mut by_run: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    for x in &runs {
        let c = by_run.entry(x.spec.run).or_default();
        c.0 += usize::from(x.report.reached_goal);
        c.1 += 1;
    }
    let clusters: Vec<(usize, usize)> = by_run.into_values().collect();
    (
        home,
        runs.len(),
        fc::clustered_wilson_interval(&clusters, 1.96),
    )
}

/// The fault campaign section: success with its Wilson interval, the per-kind table, and the
/// detection delays (a figure of their distribution per kind).
pub fn faults_section(
    cfg: &FaultCampaignConfig,
    results: &[RunResult],
    size: &str,
    wall_s: f64,
) -> Result<Section, ReportError> {
    let command = format!(
        "rcaapf campaign faults --runs {} --seed {} --no-recovery-too",
        cfg.runs, cfg.seed
    );
    let mut md = format!(
        "## Fault campaign: full missions under drawn GPS faults\n\n\
         Size `{size}`: {} draws per fault kind, each flown with recovery and without ({} \
         missions), seed {}, scenario `{}`; measured in {wall_s:.1} s. Command: `{command}`.\n\n\
         Each mission is the SITL, the MAVLink vehicle, the companion and a scripted ground \
         station in lockstep. Faults: {}. Success: landed within {} m of the goal with no \
         collision. Intervals are 95 % Wilson intervals with the runs as clusters (a run's \
         kinds share their seed and beginning).\n\n",
        cfg.runs,
        results.len(),
        cfg.seed,
        cfg.scenarios
            .iter()
            .map(|s| s.0.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        crate::campaign::summary::ranges_text(&cfg.ranges),
        cfg.goal_radius_m,
    );
    let mut summary = Vec::new();
    let mut headline = Vec::new();
    for on in [true, false] {
        let (home, n, ci) = success(results, on);
        let hits = results
            .iter()
            .filter(|x| x.spec.recovery == on && x.collision())
            .count();
        let pct = 100.0 * home as f64 / n.max(1) as f64;
        let interval = ci
            .map(|(lo, hi, _)| format!("{:.1}-{:.1} %", 100.0 * lo, 100.0 * hi))
            .unwrap_or_else(|| "-".into());
        summary.push(vec![
            if on { "on" } else { "off" }.to_string(),
            n.to_string(),
            format!("{home} ({pct:.1} %)"),
            interval.clone(),
            ci.map(|c| format!("{:.2}", c.2))
                .unwrap_or_else(|| "-".into()),
            hits.to_string(),
        ]);
        if on {
            headline.push(Headline {
                quantity: "missions home under GPS faults, recovery on (all kinds)".into(),
                ours: format!("{pct:.1} % ({interval})"),
                paper: "-".into(),
                limit: "100 %".into(),
                command: command.clone(),
            });
        }
    }
    md.push_str(&table(
        &[
            "recovery",
            "missions",
            "home",
            "95 % interval",
            "design effect",
            "collisions",
        ],
        "lrrrrr",
        &summary,
    ));
    md.push_str("\nPer fault kind (`delay`: first alarm minus onset, over the runs whose alarm came at or after the onset; nav RMSE: the companion's horizontal estimate against the truth from the alarm on):\n\n");
    md.push_str(&fc::markdown(&fc::rows(results)));
    let big: Vec<f64> = results
        .iter()
        .filter(|x| x.spec.recovery && x.spec.kind == fc::FaultKind::Offset)
        .filter(|x| x.spec.magnitude >= 20.0 && x.detected())
        .filter_map(|x| x.report.detection_delay_s)
        .collect();
    md.push_str(&format!(
        "\nOffsets of 20 m or more: {} detected, median delay {} s.\n\n",
        big.len(),
        opt(fc::median(&big), 2)
    ));
    // Distribution of the delays per kind (recovery on: one count per draw).
    let mut series = Vec::new();
    for (k, kind) in fc::KINDS.iter().enumerate() {
        let mut d: Vec<f64> = results
            .iter()
            .filter(|x| x.spec.recovery && x.spec.kind == *kind && x.detected())
            .filter_map(|x| x.report.detection_delay_s)
            .collect();
        let n = results
            .iter()
            .filter(|x| x.spec.recovery && x.spec.kind == *kind)
            .count();
        if d.is_empty() || n == 0 {
            continue;
        }
        d.sort_by(f64::total_cmp);
        let mut points = vec![(0.01, 0.0)];
        for (i, v) in d.iter().enumerate() {
            points.push((*v, 100.0 * i as f64 / n as f64));
            points.push((*v, 100.0 * (i + 1) as f64 / n as f64));
        }
        series.push(Series {
            label: kind.name().into(),
            color: colors::CYCLE[k % colors::CYCLE.len()],
            stroke: Stroke::Solid,
            points,
        });
    }
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    for s in &mut series {
        if let Some(last) = s.points.last().copied() {
            s.points.push((x_max, last.1));
        }
    }
    let chart = LineChart {
        title: "Fault campaign: detection delay per fault kind".into(),
        x_label: "detection delay: first alarm minus fault onset (s, log scale; 0 drawn at 0.01)"
            .into(),
        y_label: "draws detected within the delay (%)".into(),
        series,
        x_range: Some((0.01, x_max * 1.2)),
        y_range: Some((0.0, 105.0)),
        x_log_floor: Some(0.01),
        ..LineChart::default()
    };
    md.push_str(
        "![Detection delay distribution per fault kind](figures/faults_delay.svg)\n\n\
         *Share of each kind's draws (recovery on) whose first alarm came within a given delay \
         of the onset; a curve ends below 100 % when some draws were never detected or alarmed \
         early.*\n\n",
    );
    Ok(Section {
        markdown: md,
        figures: vec![Figure {
            file: "faults_delay.svg".into(),
            svg: line_chart_svg(&chart)?,
        }],
        headline,
    })
}
