//! Shared fixtures of the integration tests: the `rcaapf` binary, the shipped scenarios of
//! `mission_plans/`, scratch directories, a unit normal draw, CSVs with columns cut, and (in
//! [`process`]) child processes killed on drop and free loopback UDP ports. Each test file uses
//! what it needs.

#![allow(dead_code)]

pub mod process;
pub mod proxy;

use std::path::{Path, PathBuf};
use std::process::Command;

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The binary under test, ready for its arguments.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rcaapf"))
}

/// Runs `cmd` to its end: (exit code, -1 if killed by a signal; stdout; stderr).
pub fn output(cmd: &mut Command) -> (i32, String, String) {
    let out = cmd.output().expect("runs rcaapf");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `rcaapf ARGS...` run to its end: (exit code, stdout, stderr).
pub fn rcaapf(args: &[&str]) -> (i32, String, String) {
    output(bin().args(args))
}

/// `mission_plans/` of the repository (scenarios, plans, worlds, localize examples).
pub fn plans_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("mission_plans")
}

/// The shipped scenario `mission_plans/NAME.toml`.
pub fn scenario_path(name: &str) -> PathBuf {
    plans_dir().join(format!("{name}.toml"))
}

/// A directory under Cargo's scratch space for integration tests, one per name and test
/// process (created if missing; tests of one process calling it with one name share it).
pub fn scratch_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rcaapf-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// One standard normal draw.
pub fn n01(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The run configuration of the shipped scenario `mission_plans/NAME.toml`.
#[cfg(feature = "sim")]
pub fn scenario(name: &str) -> rcaapf_sim::runner::SimConfig {
    let path = scenario_path(name);
    rcaapf::scenario::load(Some(&path))
        .unwrap_or_else(|e| panic!("{e}"))
        .1
}

/// The run configuration of the built-in default scenario (what `rcaapf fly` flies).
#[cfg(feature = "sim")]
pub fn default_scenario() -> rcaapf_sim::runner::SimConfig {
    rcaapf::scenario::load(None)
        .unwrap_or_else(|e| panic!("{e}"))
        .1
}

/// One CSV line split at the commas outside quotes.
pub fn csv_cells(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    for c in line.chars() {
        match c {
            '"' => {
                quoted = !quoted;
                cur.push(c);
            }
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// The CSV at `path` without the columns named in `drop` (e.g. wall-clock timings), a line
/// per row.
pub fn csv_without(path: &Path, drop: &[&str]) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = csv_cells(lines.next().expect("a header"));
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !drop.contains(&header[i].as_str()))
        .collect();
    let mut out = String::new();
    for l in std::iter::once(header.join(",").as_str()).chain(lines) {
        let c = csv_cells(l);
        let kept: Vec<&str> = keep.iter().map(|&i| c[i].as_str()).collect();
        out.push_str(&kept.join(","));
        out.push('\n');
    }
    out
}

/// Writes one result file of docs/reliability.md into target/reliability/ (`tools/reliability.py`
/// reads them): `figure` (a row of the page), its `value` and `unit`, a `text` beside it and the
/// `test` that measured it. `file` names the file (one per figure and test).
#[allow(dead_code)]
pub fn record_reliability(
    file: &str,
    figure: &str,
    value: f64,
    unit: &str,
    text: &str,
    test: &str,
) {
    write_reliability(
        file,
        &serde_json::json!({
            "figure": figure, "value": value, "unit": unit, "text": text, "test": test,
        }),
    );
}

/// Writes `target/reliability/FILE.json` (a figure of docs/reliability.md with fields of its
/// own: `figure`, `value`, `test` and any others tools/reliability.py reads).
pub fn write_reliability(file: &str, v: &serde_json::Value) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/reliability");
    std::fs::create_dir_all(&dir).expect("target/reliability");
    std::fs::write(dir.join(format!("{file}.json")), v.to_string()).expect("result file");
}
