//! `rcaapf campaign faults`: deterministic per seed whatever the thread count, rows consistent
//! with the runs, and the command line's exit codes.

mod common;

use common::{rcaapf, scratch_dir};
use rcaapf::campaign::faults::{self, FaultCampaignConfig, FaultKind, FaultRanges, RunResult};

fn config(no_recovery_too: bool) -> FaultCampaignConfig {
    FaultCampaignConfig {
        runs: 2,
        seed: 11,
        kinds: vec![FaultKind::Offset, FaultKind::Freeze],
        no_recovery_too,
        scenarios: vec![rcaapf::scenario::load(None).expect("built-in scenario")],
        ranges: FaultRanges::default(),
        goal_radius_m: 10.0,
        companion: rcaapf::companion::CompanionConfig::default(),
        link: Default::default(),
    }
}

/// Everything but the wall time.
fn rows_of(results: &[RunResult]) -> Vec<String> {
    results
        .iter()
        .map(|r| {
            let line = faults::csv_row(r, "default");
            line.rsplit_once(',')
                .map(|(a, _)| a.to_string())
                .unwrap_or(line)
        })
        .collect()
}

fn on_threads(n: usize, cfg: &FaultCampaignConfig) -> Vec<RunResult> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("pool")
        .install(|| faults::run(cfg, &|| {}).expect("runs"))
}

#[test]
fn same_seed_same_campaign_on_1_and_2_threads() {
    let cfg = config(true);
    let a = on_threads(1, &cfg);
    let b = on_threads(2, &cfg);
    assert_eq!(a.len(), 8);
    assert_eq!(rows_of(&a), rows_of(&b));
    // Paired draws: the run without recovery flies the same fault on the same seed.
    for pair in a.chunks(2) {
        assert_eq!(pair[0].spec.fault, pair[1].spec.fault);
        assert_eq!(pair[0].spec.sim_seed, pair[1].spec.sim_seed);
        assert!(pair[0].spec.recovery && !pair[1].spec.recovery);
        assert_eq!(pair[0].report.recovery, pair[0].spec.recovery);
    }
    // The kinds' draws of one run share their seed (and so their fault-free beginning, flown
    // once); the runs differ.
    let jobs = faults::jobs(&cfg);
    for j in &jobs {
        let same_run = jobs.iter().filter(|k| k.run == j.run);
        assert!(same_run.clone().all(|k| k.sim_seed == j.sim_seed));
        assert!(same_run.clone().any(|k| k.kind != j.kind));
    }
    assert_ne!(
        jobs[0].sim_seed,
        jobs.iter().find(|k| k.run == 1).expect("run 1").sim_seed
    );
    // A different campaign seed draws different faults.
    let mut other = cfg.clone();
    other.seed = 12;
    assert_ne!(faults::jobs(&other), faults::jobs(&cfg));
}

#[test]
fn each_result_is_its_own_draw_flown_from_the_start() {
    // The groups' reports are scattered back into job order: every result must carry its own
    // fault and, for a sample, be the flight `fly` flies from the start on its seed.
    let cfg = config(true);
    let results = on_threads(2, &cfg);
    assert_eq!(results.len(), faults::jobs(&cfg).len());
    for (r, spec) in results.iter().zip(faults::jobs(&cfg)) {
        assert_eq!(r.spec, spec);
        assert_eq!(r.report.summary.gps_faults, vec![spec.fault.to_string()]);
        assert_eq!(r.report.fault_onset_s, Some(spec.fault.onset_s()));
        assert_eq!(r.report.recovery, spec.recovery);
        assert_eq!(r.report.summary.seed, spec.sim_seed);
    }
    for r in &results {
        let (_, mut sim) = cfg.scenarios[r.spec.scenario].clone();
        sim.seed = r.spec.sim_seed;
        sim.faults = vec![r.spec.fault.clone()];
        let companion = rcaapf::companion::CompanionConfig {
            recovery: r.spec.recovery,
            ..cfg.companion.clone()
        };
        let (alone, _) =
            rcaapf::fly::fly(sim, companion, cfg.goal_radius_m, 0.0, false).expect("flies");
        assert_eq!(
            serde_json::to_string(&alone).expect("json"),
            serde_json::to_string(&r.report).expect("json"),
            "{:?}",
            r.spec
        );
    }
}

#[test]
fn rows_agree_with_the_runs() {
    let results = on_threads(2, &config(true));
    let rows = faults::rows(&results);
    assert_eq!(rows.len(), 4, "2 kinds x recovery on/off");
    for row in &rows {
        let rs: Vec<_> = results
            .iter()
            .filter(|r| r.spec.kind == row.kind && r.spec.recovery == row.recovery)
            .collect();
        assert_eq!(row.runs, rs.len());
        let n = rs.len() as f64;
        let ok = rs.iter().filter(|r| r.report.reached_goal).count() as f64;
        assert!((row.success_pct - 100.0 * ok / n).abs() < 1e-9);
        let hit = rs.iter().filter(|r| r.collision()).count() as f64;
        assert!((row.collision_pct - 100.0 * hit / n).abs() < 1e-9);
        assert_eq!(row.outcomes.iter().map(|o| o.1).sum::<usize>(), rs.len());
        assert!(row.runs_per_s_per_core > 0.0);
        let det = rs.iter().filter(|r| r.detected()).count() as f64;
        assert!((row.detected_pct - 100.0 * det / n).abs() < 1e-9);
        let early = rs.iter().filter(|r| r.early_alarm()).count();
        assert_eq!(row.early_alarms, early);
        assert!(det as usize + early <= rs.len());
        match row.delay_median_s {
            Some(d) => assert!(det > 0.0 && d >= 0.0),
            None => assert_eq!(det, 0.0),
        }
    }
    let md = faults::markdown(&rows);
    assert_eq!(md.lines().count(), 2 + rows.len());
}

#[test]
fn cli_table_csv_and_errors() {
    let dir = scratch_dir("campaign-faults");
    let csv = dir.join("runs.csv");
    let (code, out, err) = rcaapf(&[
        "campaign",
        "faults",
        "--runs",
        "1",
        "--kinds",
        "offset,dropout",
        "--quiet",
        "--csv",
        csv.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| offset | on | 1 |"), "{out}");
    assert!(out.contains("| dropout | on | 1 |"), "{out}");
    let text = std::fs::read_to_string(&csv).expect("csv");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], faults::CSV_HEADER);
    assert_eq!(lines.len(), 3, "{text}");
    // The quoted fault re-parses; the columns line up with the header.
    let cols = faults::CSV_HEADER.split(',').count();
    for l in &lines[1..] {
        let (head, rest) = l.split_once(",\"").expect("quoted fault");
        let (fault, tail) = rest.split_once("\",").expect("closing quote");
        rcaapf_sim::faults::GpsFault::parse_cli(fault).expect("a --fault spec");
        assert_eq!(
            head.split(',').count() + 1 + tail.split(',').count(),
            cols,
            "{l}"
        );
    }
    for (args, what) in [
        (vec!["campaign", "faults", "--runs", "0"], "--runs"),
        (vec!["campaign", "faults", "--kinds", "bogus"], "bogus"),
        (
            vec!["campaign", "faults", "--goal-radius=-1"],
            "--goal-radius",
        ),
        (
            vec!["campaign", "faults", "--scenario", "/nonexistent/x.toml"],
            "/nonexistent/x.toml",
        ),
    ] {
        let (code, _, err) = rcaapf(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(what), "{args:?}: {err}");
    }
    let (code, _, err) = rcaapf(&["companion", "--connect", "tcp:1.2.3.4:5"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--connect"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
