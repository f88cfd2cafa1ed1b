//! `rcaapf campaign sweep`: each point's rows are those of `rcaapf campaign faults` with the
//! point's settings in a companion settings file (wall-clock column cut); a bad key or value is
//! refused naming the flag, the key and the allowed range, before anything flies; a sharded
//! sweep merged is the unsharded one; a finished sweep run again flies nothing.

mod common;

use std::path::Path;

use common::{csv_without, output, scratch_dir};

/// The draws of every test: 2 runs of two kinds.
const DRAWS: &[&str] = &[
    "--quiet",
    "--runs",
    "2",
    "--kinds",
    "offset,freeze",
    "--seed",
    "5",
];

/// The variables a shard is taken from without `--shard`.
const SHARD_VARS: [&str; 4] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_COUNT",
    "JOB_COMPLETION_INDEX",
    "RCAAPF_SHARD_COUNT",
];

/// `rcaapf ARGS...` with `env` set and no other shard variable: (exit code, stdout, stderr).
fn rcaapf_env(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    let mut cmd = common::bin();
    cmd.args(args);
    for v in SHARD_VARS {
        cmd.env_remove(v);
    }
    for (k, v) in env {
        cmd.env(k, v);
    }
    output(&mut cmd)
}

/// `rcaapf ARGS...`, which must succeed: its stdout.
fn run_ok(args: &[&str]) -> String {
    let (code, out, err) = rcaapf_env(args, &[]);
    assert_eq!(code, 0, "rcaapf {args:?}: {err}");
    out
}

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// `campaign sweep DRAWS... EXTRA...`.
fn sweep_args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["campaign", "sweep"];
    v.extend_from_slice(DRAWS);
    v.extend_from_slice(extra);
    v
}

/// The CSV at `path` without its wall-clock column (`wall_ms`).
fn csv_cut(path: &Path) -> String {
    csv_without(path, &["wall_ms"])
}

/// The printed table without the wall-clock line.
fn text_cut(text: &str) -> String {
    text.lines()
        .filter(|l| !l.contains(" missions in "))
        .map(|l| format!("{l}\n"))
        .collect()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The manifest's `settings` (what defines the campaign's draws and missions).
fn manifest_settings(path: &Path) -> serde_json::Value {
    let m: serde_json::Value = serde_json::from_str(&read(path)).expect("a manifest");
    m["settings"].clone()
}

#[test]
fn each_point_is_the_fault_campaign_with_its_settings_file() {
    let dir = scratch_dir("sweep-points");
    let base = dir.join("base.toml");
    std::fs::write(
        &base,
        "inflation_sigma = 2.5\n[gentle_flight]\nenabled = false\n",
    )
    .expect("write");
    let out = dir.join("sweep");
    let _ = std::fs::remove_dir_all(&out);
    let text = run_ok(&sweep_args(&[
        "--companion-config",
        s(&base),
        "--set",
        "recovery_nav.rss_gate_sd=3,5.5",
        "--csv",
        s(&out),
    ]));
    assert!(
        text.contains("| point | recovery_nav.rss_gate_sd |"),
        "{text}"
    );
    for (i, v) in ["3", "5.5"].iter().enumerate() {
        let file = dir.join(format!("point{i}.toml"));
        std::fs::write(
            &file,
            format!(
                "inflation_sigma = 2.5\n[gentle_flight]\nenabled = false\n\
                 [recovery_nav]\nrss_gate_sd = {v}\n"
            ),
        )
        .expect("write");
        let csv = dir.join(format!("faults{i}.csv"));
        for f in ["csv", "manifest.json", "rows.jsonl"] {
            let _ = std::fs::remove_file(csv.with_extension(f));
        }
        let mut args = vec!["campaign", "faults"];
        args.extend_from_slice(DRAWS);
        args.extend_from_slice(&["--companion-config", s(&file), "--csv", s(&csv)]);
        run_ok(&args);
        let point = out.join(format!("point-{i}"));
        assert_eq!(
            csv_cut(&point.join("faults.csv")),
            csv_cut(&csv),
            "point {i}"
        );
        assert_eq!(
            manifest_settings(&point.join("faults.manifest.json")),
            manifest_settings(&csv.with_extension("manifest.json")),
            "point {i}"
        );
        // The point's settings file flies the point too.
        let again = point.join("companion.toml");
        assert!(read(&again).contains(&format!("rss_gate_sd = {v}")));
    }
    let table = read(&out.join("sweep.csv"));
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(lines[0].starts_with("point,recovery_nav.rss_gate_sd,recovery,missions,home,success_pct,wilson_low_pct,wilson_high_pct"));
    assert!(lines[1].starts_with("0,3,true,4,"), "{table}");
    assert!(lines[2].starts_with("1,5.5,true,4,"), "{table}");
    let svg = read(&out.join("sweep.svg"));
    assert!(
        svg.starts_with("<svg")
            && svg.contains("recovery_nav.rss_gate_sd")
            && svg.contains("missions (%)")
    );
}

#[test]
fn bad_keys_and_values_are_refused_naming_them() {
    let dir = scratch_dir("sweep-refused");
    let out = dir.join("never");
    let cases: [(&str, &[&str]); 4] = [
        (
            "monitor.false_alarm_per_h=0.1,0.01",
            &["--set monitor.false_alarm_per_h=0.1: ", "unknown field `false_alarm_per_h`", "gate_p_false_alarm"],
        ),
        (
            "recovery_nav.rss_gate_sd=4,-1",
            &["--set recovery_nav.rss_gate_sd=-1: recovery_nav.rss_gate_sd: must be a finite number > 0, got -1"],
        ),
        (
            "gentle_flight.tilt_max_deg=30,95",
            &["--set gentle_flight.tilt_max_deg=95: gentle_flight.tilt_max_deg: must be in (0, 90], got 95"],
        ),
        (
            "odometry_hz=\"fast\"",
            &["--set odometry_hz=\"fast\": odometry_hz: "],
        ),
    ];
    for (set, wanted) in cases {
        let (code, _, err) = rcaapf_env(&sweep_args(&["--set", set, "--csv", s(&out)]), &[]);
        assert_ne!(code, 0, "--set {set} was taken");
        for w in wanted {
            assert!(err.contains(w), "--set {set}: {err:?} lacks {w:?}");
        }
        assert!(!out.exists(), "--set {set}: wrote {}", out.display());
    }
    let (code, _, err) = rcaapf_env(&sweep_args(&["--set", "recovery=true,false"]), &[]);
    assert_ne!(code, 0);
    assert!(err.contains("--set recovery: "), "{err}");
}

#[test]
fn sharded_sweep_merged_is_the_unsharded_one() {
    let dir = scratch_dir("sweep-shards");
    let (whole, sharded) = (dir.join("whole"), dir.join("sharded"));
    for d in [&whole, &sharded] {
        let _ = std::fs::remove_dir_all(d);
    }
    let grid = ["--set", "inflation_sigma=2,3"];
    let mut args = grid.to_vec();
    args.extend_from_slice(&["--csv", s(&whole)]);
    let whole_text = run_ok(&sweep_args(&args));
    // Shard 0 by flag, shard 1 from a Slurm array's variables.
    let mut args = grid.to_vec();
    args.extend_from_slice(&["--csv", s(&sharded)]);
    let mut shard0 = args.clone();
    shard0.extend_from_slice(&["--shard", "0/2"]);
    run_ok(&sweep_args(&shard0));
    let (code, _, err) = rcaapf_env(
        &sweep_args(&args),
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(sharded
        .join("point-1/faults-shard-1-of-2.manifest.json")
        .is_file());
    assert!(!sharded.join("sweep.csv").exists());
    let merged_text = run_ok(&["campaign", "sweep", "--merge", s(&sharded)]);
    assert_eq!(text_cut(&merged_text), text_cut(&whole_text));
    assert_eq!(
        read(&sharded.join("sweep.csv")),
        read(&whole.join("sweep.csv"))
    );
    for i in 0..2 {
        let p = format!("point-{i}/faults.csv");
        assert_eq!(csv_cut(&sharded.join(&p)), csv_cut(&whole.join(&p)), "{p}");
    }
    // `campaign merge DIR` joins a sweep too.
    let again = run_ok(&["campaign", "merge", s(&sharded)]);
    assert_eq!(text_cut(&again), text_cut(&whole_text));
    // A finished sweep run again flies nothing and prints the same table.
    let mut args = grid.to_vec();
    args.extend_from_slice(&["--csv", s(&whole)]);
    let rerun = run_ok(&sweep_args(&args));
    assert!(rerun.contains("\n0 missions in "), "{rerun}");
    assert_eq!(text_cut(&rerun), text_cut(&whole_text));
    // Another grid in the same directory is refused.
    let (code, _, err) = rcaapf_env(
        &sweep_args(&["--set", "inflation_sigma=2,4", "--csv", s(&whole)]),
        &[],
    );
    assert_ne!(code, 0);
    assert!(err.contains("sweep.json: holds another sweep"), "{err}");
}
