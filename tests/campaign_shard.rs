//! `rcaapf campaign faults|table1 --shard K/N`, `campaign merge` and resumed outputs: the merged
//! shards are the unsharded campaign (CSV rows and summary, wall-clock figures cut) for several
//! shard counts; missing, duplicated and mismatched shards are refused with nothing written; a
//! campaign cut off mid-line and run again is the uninterrupted one.

mod common;

use std::path::{Path, PathBuf};

use common::{csv_without, output, scratch_dir};

/// A small fault campaign: 7 draws of two kinds, with and without recovery (28 missions).
const FAULTS: &[&str] = &[
    "campaign",
    "faults",
    "--quiet",
    "--runs",
    "7",
    "--kinds",
    "offset,freeze",
    "--no-recovery-too",
    "--seed",
    "3",
];

/// A small Table 1: 3 worlds per obstacle count (15 worlds).
const TABLE1: &[&str] = &[
    "campaign", "table1", "--quiet", "--runs", "3", "--seed", "2",
];

/// `args` with the value of `--seed` replaced by `seed`.
fn with_seed<'a>(args: &[&'a str], seed: &'a str) -> Vec<&'a str> {
    let mut out = args.to_vec();
    let i = out.iter().position(|a| *a == "--seed").expect("a --seed");
    out[i + 1] = seed;
    out
}

/// Columns that hold wall-clock timings.
const WALL_COLUMNS: &[&str] = &["wall_ms", "compute_ms"];

/// The CSV at `path` with the wall-clock columns cut.
fn csv_cut(path: &Path) -> String {
    csv_without(path, WALL_COLUMNS)
}

/// The summary with its wall-clock figures cut: the missions-per-second line, the thread count
/// and seconds of Table 1's first line, the runs/s/core and compute ms columns.
fn summary_cut(text: &str) -> String {
    let mut drop_col: Option<usize> = None;
    let mut out = String::new();
    for line in text.lines() {
        if line.contains(" missions in ") {
            continue;
        }
        let line = match line.find(" threads, ") {
            Some(i) if line.starts_with("Table 1 campaign") => &line[..i],
            _ => line,
        };
        if line.starts_with('|') {
            let cols: Vec<&str> = line.split('|').collect();
            if let Some(i) = cols
                .iter()
                .position(|c| c.trim() == "runs/s/core" || c.trim() == "compute ms (mean, max)")
            {
                drop_col = Some(i);
            }
            let kept: Vec<&str> = cols
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != drop_col)
                .map(|(_, c)| *c)
                .collect();
            out.push_str(&kept.join("|"));
        } else {
            drop_col = None;
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

/// The variables a shard is taken from without `--shard`.
const SHARD_VARS: [&str; 4] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_COUNT",
    "JOB_COMPLETION_INDEX",
    "RCAAPF_SHARD_COUNT",
];

/// `rcaapf ARGS...` with none of [`SHARD_VARS`] set: (exit code, stdout, stderr).
fn rcaapf(args: &[&str]) -> (i32, String, String) {
    let mut cmd = common::bin();
    cmd.args(args);
    for v in SHARD_VARS {
        cmd.env_remove(v);
    }
    output(&mut cmd)
}

/// `rcaapf ARGS... EXTRA...`, which must succeed: its stdout.
fn run_ok(args: &[&str], extra: &[&str]) -> String {
    let all: Vec<&str> = args.iter().chain(extra).copied().collect();
    let (code, out, err) = rcaapf(&all);
    assert_eq!(code, 0, "rcaapf {all:?}: {err}");
    out
}

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// The unsharded campaign `args` into `dir/whole.csv`: (CSV cut, summary cut).
fn whole(args: &[&str], dir: &Path) -> (String, String) {
    let csv = dir.join("whole.csv");
    let text = run_ok(args, &["--csv", s(&csv)]);
    (csv_cut(&csv), summary_cut(&text))
}

/// Flies `args` as `n` shards into `dir/shards-n`, returns that directory.
fn shards(args: &[&str], dir: &Path, n: usize) -> PathBuf {
    let out = dir.join(format!("shards-{n}"));
    for k in 0..n {
        run_ok(args, &["--shard", &format!("{k}/{n}"), "--csv", s(&out)]);
    }
    out
}

fn check_merge_equals_whole(args: &[&str], name: &str) {
    let dir = scratch_dir(name);
    let (csv, text) = whole(args, &dir);
    for n in [1, 2, 4, 7] {
        let sh = shards(args, &dir, n);
        let merged = dir.join(format!("merged-{n}.csv"));
        let out = run_ok(&["campaign", "merge", s(&sh), "--csv", s(&merged)], &[]);
        assert_eq!(csv_cut(&merged), csv, "{n} shards: CSV");
        assert_eq!(summary_cut(&out), text, "{n} shards: summary");
    }
}

#[test]
fn merged_fault_shards_are_the_whole_campaign() {
    check_merge_equals_whole(FAULTS, "shard-faults");
}

#[test]
fn merged_table1_shards_are_the_whole_campaign() {
    check_merge_equals_whole(TABLE1, "shard-table1");
}

#[test]
fn missing_duplicated_and_mismatched_shards_are_refused() {
    let dir = scratch_dir("shard-refused");
    let sh = shards(TABLE1, &dir, 3);
    let manifest = |k: usize| sh.join(format!("table1-shard-{k}-of-3.manifest.json"));
    let out = dir.join("merged.csv");
    let refuse = |inputs: &[&Path], needle: &str| {
        let mut args = vec!["campaign", "merge", "--csv", s(&out)];
        args.extend(inputs.iter().map(|p| s(p)));
        let (code, _, err) = rcaapf(&args);
        assert_ne!(code, 0, "{inputs:?} merged");
        assert!(err.contains(needle), "{inputs:?}: {err}");
        assert!(!out.exists(), "{inputs:?}: wrote {}", out.display());
    };
    // Missing: shard 1 of 3.
    refuse(&[&manifest(0), &manifest(2)], "shards missing: 1 of 3");
    // Duplicated: shard 0 twice.
    refuse(
        &[&manifest(0), &manifest(0), &manifest(1), &manifest(2)],
        "given twice",
    );
    // Another seed: shard 1 flown again with --seed 9 into another directory.
    let other = dir.join("other");
    run_ok(
        &with_seed(TABLE1, "9"),
        &["--shard", "1/3", "--csv", s(&other)],
    );
    let other_1 = other.join("table1-shard-1-of-3.manifest.json");
    refuse(&[&manifest(0), &other_1, &manifest(2)], "seed 9");
    // Another shard count.
    let four = shards(TABLE1, &dir, 4);
    let four_1 = four.join("table1-shard-1-of-4.manifest.json");
    refuse(&[&manifest(0), &four_1, &manifest(2)], "shard count 4");
    // Another binary version.
    let old = dir.join("old");
    std::fs::create_dir_all(&old).unwrap();
    for ext in ["csv", "rows.jsonl", "manifest.json"] {
        let name = format!("table1-shard-2-of-3.{ext}");
        std::fs::copy(sh.join(&name), old.join(&name)).unwrap();
    }
    let m = old.join("table1-shard-2-of-3.manifest.json");
    let text = std::fs::read_to_string(&m).unwrap();
    let version = format!("\"version\": \"{}\"", env!("CARGO_PKG_VERSION"));
    assert!(text.contains(&version), "{text}");
    std::fs::write(&m, text.replace(&version, "\"version\": \"0.0.0-other\"")).unwrap();
    refuse(&[&manifest(0), &manifest(1), &m], "version");
    // Unfinished: shard 1's rows cut short.
    let cut = dir.join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    for ext in ["csv", "rows.jsonl", "manifest.json"] {
        let name = format!("table1-shard-1-of-3.{ext}");
        std::fs::copy(sh.join(&name), cut.join(&name)).unwrap();
    }
    let rows = cut.join("table1-shard-1-of-3.rows.jsonl");
    let text = std::fs::read_to_string(&rows).unwrap();
    std::fs::write(&rows, &text[..text.len() / 2]).unwrap();
    let cut_1 = cut.join("table1-shard-1-of-3.manifest.json");
    refuse(&[&manifest(0), &cut_1, &manifest(2)], "unfinished");
    // Every shard once: merged.
    run_ok(&["campaign", "merge", s(&sh), "--csv", s(&out)], &[]);
    assert!(out.exists());
}

#[test]
fn shard_flags_and_variables_are_checked() {
    let dir = scratch_dir("shard-flags");
    let csv = dir.join("x");
    for (bad, needle) in [
        ("3/3", "--shard 3/3: K is out of range (allowed 0..=2"),
        ("1/0", "--shard: expected K/N with whole numbers 0 <= K < N"),
        ("x", "--shard: expected K/N with whole numbers 0 <= K < N"),
    ] {
        let mut args: Vec<&str> = TABLE1.to_vec();
        args.extend(["--shard", bad, "--csv", s(&csv)]);
        let (code, _, err) = rcaapf(&args);
        assert_ne!(code, 0);
        assert!(err.contains(needle), "{bad}: {err}");
    }
    let (code, _, err) = rcaapf(&[TABLE1, &["--shard", "0/2"]].concat());
    assert_ne!(code, 0);
    assert!(err.contains("needs --csv"), "{err}");
    // From a Slurm array 0-1: task 1 is shard 1 of 2.
    let mut cmd = common::bin();
    cmd.args(TABLE1).args(["--csv", s(&csv)]);
    for v in SHARD_VARS {
        cmd.env_remove(v);
    }
    cmd.env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2");
    let (code, _, err) = output(&mut cmd);
    assert_eq!(code, 0, "{err}");
    assert!(csv.join("table1-shard-1-of-2.csv").is_file());
    let mut cmd = common::bin();
    cmd.args(TABLE1).args(["--csv", s(&csv)]);
    for v in SHARD_VARS {
        cmd.env_remove(v);
    }
    cmd.env("JOB_COMPLETION_INDEX", "5")
        .env("RCAAPF_SHARD_COUNT", "4");
    let (code, _, err) = output(&mut cmd);
    assert_ne!(code, 0);
    assert!(
        err.contains("JOB_COMPLETION_INDEX: 5 is out of range (allowed 0..=3)"),
        "{err}"
    );
}

/// Cuts `path` mid-line at about `frac` of its length.
fn truncate_mid_line(path: &Path, frac: f64) {
    let text = std::fs::read(path).unwrap();
    let mut at = (text.len() as f64 * frac) as usize;
    while at < text.len() && (text[at] == b'\n' || text[at - 1] == b'\n') {
        at += 1;
    }
    std::fs::write(path, &text[..at]).unwrap();
}

/// The rows of `path` (CSV lines after the header), exact.
fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(str::to_string)
        .collect()
}

fn check_resume(args: &[&str], name: &str, stem: &str) {
    let dir = scratch_dir(name);
    let (csv, text) = whole(args, &dir);
    let resumed = dir.join(format!("{stem}.csv"));
    run_ok(args, &["--csv", s(&resumed)]);
    let rows = dir.join(format!("{stem}.rows.jsonl"));
    // Killed part-way: both files end in a torn line.
    truncate_mid_line(&rows, 0.4);
    truncate_mid_line(&resumed, 0.6);
    let before = lines(&resumed);
    let out = run_ok(args, &["--csv", s(&resumed)]);
    assert_eq!(csv_cut(&resumed), csv, "resumed CSV");
    assert_eq!(summary_cut(&out), text, "resumed summary");
    // The rows kept were not flown again: their wall-clock columns are the first run's.
    let after = lines(&resumed);
    let kept = before[..before.len() - 1]
        .iter()
        .filter(|l| after.contains(l))
        .count();
    assert!(kept > 0, "no row kept");
    let mut jobs: Vec<String> = std::fs::read_to_string(&rows)
        .unwrap()
        .lines()
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    let n = jobs.len();
    jobs.sort();
    jobs.dedup();
    assert_eq!(jobs.len(), n, "a job stored twice");
    // Run again, complete: nothing flies, the same output.
    let again = run_ok(args, &["--csv", s(&resumed)]);
    assert_eq!(lines(&resumed), after);
    assert_eq!(summary_cut(&again), text);
    // Another campaign on the same output is refused.
    let mut other = with_seed(args, "11");
    other.extend(["--csv", s(&resumed)]);
    let (code, _, err) = rcaapf(&other);
    assert_ne!(code, 0);
    assert!(err.contains("holds another campaign"), "{err}");
}

#[test]
fn a_resumed_fault_campaign_is_the_uninterrupted_one() {
    check_resume(FAULTS, "shard-resume-faults", "cut");
}

#[test]
fn a_resumed_table1_campaign_is_the_uninterrupted_one() {
    check_resume(TABLE1, "shard-resume-table1", "cut");
}

#[test]
fn a_fault_campaign_killed_while_flying_resumes_to_the_uninterrupted_one() {
    let dir = scratch_dir("shard-killed");
    let (csv, text) = whole(FAULTS, &dir);
    let out = dir.join("killed.csv");
    let rows = dir.join("killed.rows.jsonl");
    let mut cmd = common::bin();
    cmd.args(FAULTS).args(["--csv", s(&out)]);
    for v in SHARD_VARS {
        cmd.env_remove(v);
    }
    let mut child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawns rcaapf");
    // Killed once its first group of missions is stored (or when it has ended).
    let t0 = std::time::Instant::now();
    while t0.elapsed() < std::time::Duration::from_secs(60) {
        let stored = std::fs::read_to_string(&rows).unwrap_or_default();
        if stored.lines().count() > 0 || child.try_wait().expect("waits").is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    let resumed = run_ok(FAULTS, &["--csv", s(&out)]);
    assert_eq!(csv_cut(&out), csv, "resumed CSV");
    assert_eq!(summary_cut(&resumed), text, "resumed summary");
    let stored = std::fs::read_to_string(&rows).unwrap();
    assert_eq!(
        stored.lines().count(),
        lines(&out).len(),
        "one stored job per row"
    );
}
