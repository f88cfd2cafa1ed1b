//! The text a campaign prints: the fault campaign's table and success rates, Table 1's
//! tables, computed from the jobs' stored outcomes ([`crate::campaign::records`]) so that a
//! run, a resumed run and merged shards print the same. Each settings line is rendered once
//! from the campaign's settings and kept in its manifest; the wall-clock figures (seconds,
//! missions per second, threads) are the only numbers that come from the run itself.

use std::fmt::Write;

use crate::campaign::table1::{self, Table1Config, WorldResult};

#[cfg(feature = "sim")]
use crate::campaign::{
    faults::{self as fc, FaultCampaignConfig, FaultKind, Row, KINDS},
    records::FaultOutcome,
};

/// Aggregates `results` by kind (in [`KINDS`] order) and recovery (on first).
#[cfg(feature = "sim")]
pub fn rows_of(results: &[FaultOutcome]) -> Vec<Row> {
    let mut out = Vec::new();
    for kind in KINDS {
        for recovery in [true, false] {
            let rs: Vec<&FaultOutcome> = results
                .iter()
                .filter(|r| r.kind == kind.name() && r.recovery == recovery)
                .collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.len();
            let pct = |k: usize| 100.0 * k as f64 / n as f64;
            let delays: Vec<f64> = rs
                .iter()
                .filter(|r| r.detected())
                .filter_map(|r| r.detection_delay_s)
                .collect();
            let rmse: Vec<f64> = rs
                .iter()
                .filter(|r| r.detected())
                .filter_map(|r| r.nav_rmse_m)
                .collect();
            let mut outcomes: Vec<(String, usize)> = Vec::new();
            for r in &rs {
                let o = &r.outcome;
                match outcomes.iter_mut().find(|(name, _)| name == o) {
                    Some((_, c)) => *c += 1,
                    None => outcomes.push((o.clone(), 1)),
                }
            }
            outcomes.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
            let wall: f64 = rs.iter().map(|r| r.wall_s).sum();
            out.push(Row {
                kind,
                recovery,
                runs: n,
                success_pct: pct(rs.iter().filter(|r| r.reached_goal).count()),
                collision_pct: pct(rs.iter().filter(|r| r.collision).count()),
                detected_pct: pct(rs.iter().filter(|r| r.detected()).count()),
                early_alarms: rs.iter().filter(|r| r.early_alarm()).count(),
                delay_median_s: fc::median(&delays),
                delay_p95_s: fc::percentile(&delays, 0.95),
                nav_rmse_median_m: fc::median(&rmse),
                outcomes,
                runs_per_s_per_core: n as f64 / wall.max(1e-9),
            });
        }
    }
    out
}

/// The ranges the faults are drawn from, as the campaign's outputs state them.
#[cfg(feature = "sim")]
pub fn ranges_text(r: &crate::campaign::faults::FaultRanges) -> String {
    format!(
        "onset {}-{} s, offset {}-{} m, drift {}-{} m/s, ramp {}-{} m/s^2 up to {}-{} m/s, \
         delay {}-{} s, noise {}-{} m, intermittent off {}-{} s on {}-{} s, vertical offset \
         {}-{} m, vertical drift {}-{} m/s, freeze, dropout",
        r.onset_s.0,
        r.onset_s.1,
        r.offset_m.0,
        r.offset_m.1,
        r.drift_m_s.0,
        r.drift_m_s.1,
        r.ramp_m_s2.0,
        r.ramp_m_s2.1,
        r.ramp_max_speed_m_s.0,
        r.ramp_max_speed_m_s.1,
        r.delay_s.0,
        r.delay_s.1,
        r.noise_m.0,
        r.noise_m.1,
        r.intermittent_off_s.0,
        r.intermittent_off_s.1,
        r.intermittent_on_s.0,
        r.intermittent_on_s.1,
        r.vertical_offset_m.0,
        r.vertical_offset_m.1,
        r.vertical_drift_m_s.0,
        r.vertical_drift_m_s.1,
    )
}

/// The fault campaign's settings line.
#[cfg(feature = "sim")]
pub fn faults_settings_line(cfg: &FaultCampaignConfig) -> String {
    format!(
        "Fault campaign: seed {}, {} draws per kind, recovery on{}; scenarios {}; {}; \
         success = landed within {} m of the goal, no collision",
        cfg.seed,
        cfg.runs,
        if cfg.no_recovery_too { " and off" } else { "" },
        cfg.scenarios
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        ranges_text(&cfg.ranges),
        cfg.goal_radius_m
    ) + &if cfg.link.is_none() {
        String::new()
    } else {
        format!("; {}", cfg.link.describe())
    }
}

/// What `rcaapf campaign faults` prints: `settings_line`, the wall-clock line (`flown`
/// missions in `wall_s` on `threads`), the table, the success rates with their clustered Wilson intervals, the
/// detection of large offsets and the column notes. `results` in job order.
#[cfg(feature = "sim")]
pub fn faults_text(
    settings_line: &str,
    results: &[FaultOutcome],
    flown: usize,
    wall_s: f64,
    threads: usize,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{settings_line}");
    let _ = writeln!(
        s,
        "{} missions in {:.1} s on {} threads: {:.1} missions/s\n",
        flown,
        wall_s,
        threads,
        flown as f64 / wall_s.max(1e-9)
    );
    s.push_str(&fc::markdown(&rows_of(results)));
    for recovery in [true, false] {
        let runs: Vec<_> = results.iter().filter(|x| x.recovery == recovery).collect();
        let home = runs.iter().filter(|x| x.reached_goal).count();
        let hits = runs.iter().filter(|x| x.collision).count();
        // Clustered by run: a run's kinds share their seed and their beginning.
        let mut by_run: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
        for x in &runs {
            let c = by_run.entry(x.run).or_default();
            c.0 += usize::from(x.reached_goal);
            c.1 += 1;
        }
        let clusters: Vec<(usize, usize)> = by_run.into_values().collect();
        if let Some((lo, hi, deff)) = fc::clustered_wilson_interval(&clusters, 1.96) {
            let _ = writeln!(
                s,
                "\nAll kinds, recovery {}: {home}/{} home ({:.2} %, 95 % Wilson interval {:.2}-{:.2} %; runs as clusters, design effect {:.2}), {hits} collisions",
                if recovery { "on" } else { "off" },
                runs.len(),
                100.0 * home as f64 / runs.len() as f64,
                100.0 * lo,
                100.0 * hi,
                deff
            );
        }
    }
    // One count per draw: the run without recovery saw the same fault up to the alarm.
    let offset = FaultKind::Offset.name();
    let big_runs = || {
        results
            .iter()
            .filter(|x| x.recovery)
            .filter(move |x| x.kind == offset && x.magnitude >= 20.0)
    };
    let big: Vec<f64> = big_runs()
        .filter(|x| x.detected())
        .filter_map(|x| x.detection_delay_s)
        .collect();
    let n_big = big_runs().count();
    if n_big > 0 {
        let _ = writeln!(
            s,
            "\nOffsets of 20 m or more: {}/{} detected, median delay {} s (target <= 0.5 s)",
            big.len(),
            n_big,
            fc::median(&big)
                .map(|d| format!("{d:.2}"))
                .unwrap_or_else(|| "-".into())
        );
    }
    let _ = writeln!(
        s,
        "Detection delay: first alarm minus onset, over the runs whose alarm came at or after \
         the onset; nav RMSE: the companion's horizontal estimate against the truth from \
         detection on. Fly one run of the built-in scenario again: rcaapf fly --scenario \
         mission_plans/no_fault.toml --seed SIM_SEED --fault FAULT (CSV columns)."
    );
    s
}

/// Table 1's settings line, up to the wall-clock figures [`table1_text`] appends.
pub fn table1_settings_line(cfg: &Table1Config) -> String {
    let p = &cfg.params;
    format!(
        "Table 1 campaign: seed {}, {} worlds per count, area {}x{} m, obstacle radius {}-{} m, \
         vehicle radius {} m + margin {} m, start ({}, {}), goal ({}, {})",
        cfg.seed,
        cfg.runs,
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
    )
}

/// What `rcaapf campaign table1` prints: the settings line with `threads` and `wall_s`, a table
/// per planner and the smallest clearance. `results` in job order.
pub fn table1_text(
    settings_line: &str,
    results: &[WorldResult],
    wall_s: f64,
    threads: usize,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{settings_line}; {threads} threads, {wall_s:.1} s");
    let rows = table1::rows(results);
    for (name, title) in [
        ("paper", "Paper planner (RCA-APF, eqs. (21)-(28))"),
        ("robust", "Robust planner"),
    ] {
        if rows.iter().any(|r| r.planner == name) {
            let _ = writeln!(s, "\n{title}\n");
            s.push_str(&table1::markdown(&rows, name));
        }
    }
    let worst = rows
        .iter()
        .map(|r| r.min_clearance_m)
        .fold(f64::INFINITY, f64::min);
    let _ = writeln!(
        s,
        "\nSmallest clearance of any returned path, checked segment by segment: {worst:.4} m"
    );
    s
}
