//! Shared fixtures of the integration tests: the `rcaapf` binary, the shipped scenarios of
//! `mission_plans/`, scratch directories, a unit normal draw, and (in [`process`]) child
//! processes killed on drop and free loopback UDP ports. Each test file uses what it needs.

#![allow(dead_code)]

pub mod process;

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
