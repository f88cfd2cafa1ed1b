//! The onboard companion builds without the simulator: with the default feature `sim` off, the
//! dependency graph of `rcaapf` holds the shared crate `rcaapf-mav` and not `rcaapf-sim`.
//! (`tests/run.sh` also builds that configuration.)

use std::process::Command;

fn dependencies(features: &[&str]) -> Vec<String> {
    let cargo = env!("CARGO");
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-p",
            "rcaapf",
            "-e",
            "normal,build",
            "--prefix",
            "none",
        ])
        .args(features)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect()
}

#[test]
fn the_companion_alone_does_not_link_the_simulator() {
    let alone = dependencies(&["--no-default-features"]);
    assert!(
        alone.iter().any(|d| d == "rcaapf-mav"),
        "rcaapf-mav missing: {alone:?}"
    );
    assert!(
        !alone.iter().any(|d| d == "rcaapf-sim"),
        "rcaapf-sim linked: {alone:?}"
    );
}

#[test]
fn the_harness_links_both() {
    let full = dependencies(&[]);
    assert!(full.iter().any(|d| d == "rcaapf-sim"));
    assert!(full.iter().any(|d| d == "rcaapf-mav"));
}
