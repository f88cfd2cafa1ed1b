//! `rcaapf plan` and `rcaapf campaign table1` end to end: JSON out, exit codes, and errors that
//! name the file, the field and the reason.

mod common;

use std::path::{Path, PathBuf};

use common::{bin, plans_dir, scratch_dir};

fn worlds_dir() -> PathBuf {
    plans_dir().join("worlds")
}

fn tmp(name: &str, text: &str) -> PathBuf {
    let p = scratch_dir("plan-cli").join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn plan(world: &Path, planner: &str) -> (i32, serde_json::Value, String) {
    let out = bin()
        .args(["plan", "--world"])
        .arg(world)
        .args(["--planner", planner, "--compact"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), json, stderr)
}

#[test]
fn example_worlds_plan_as_documented() {
    // (file, planner, exit code, outcome)
    for (file, planner, code, outcome) in [
        ("u_pocket.json", "robust", 0, "reached"),
        ("u_pocket.json", "paper", 1, "trapped"),
        ("goal_behind_wall.json", "robust", 0, "reached"),
        ("goal_behind_wall.json", "paper", 1, "trapped"),
        ("narrow_gap.json", "robust", 0, "reached"),
        ("no_path.json", "robust", 1, "no_path"),
        ("geofence_mix.json", "robust", 0, "reached"),
        ("table1_n100_r0.json", "robust", 0, "reached"),
    ] {
        let (c, json, err) = plan(&worlds_dir().join(file), planner);
        assert_eq!(c, code, "{file} {planner}: {err}");
        assert_eq!(json["outcome"], outcome, "{file} {planner}");
        assert_eq!(json["planner"], planner);
        let path = json["path"].as_array().unwrap();
        assert!(!path.is_empty());
        assert!(
            json["min_clearance_m"].as_f64().unwrap() >= -1e-6,
            "{file} {planner}"
        );
        assert!(json["compute_ms"].as_f64().unwrap() >= 0.0);
        assert!(json["length_m"].as_f64().unwrap() >= 0.0);
        if outcome == "reached" {
            let wp = json["waypoints"].as_array().unwrap();
            assert!(wp.len() >= 2 && wp.len() <= path.len());
        }
    }
}

#[test]
fn default_output_is_valid_json_too() {
    let out = bin()
        .args(["plan", "--world"])
        .arg(worlds_dir().join("geofence_mix.json"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["outcome"], "reached");
    assert_eq!(json["planner"], "robust");
}

#[test]
fn malformed_worlds_exit_2_naming_file_field_and_reason() {
    let base = r#"{"area":{"north_min_m":0,"north_max_m":100,"east_min_m":0,"east_max_m":100},
        "start":{"north_m":5,"east_m":5},"goal":{"north_m":95,"east_m":95},
        "obstacles":[{"north_m":50,"east_m":50,"radius_m":3}],"vehicle_radius_m":0.5}"#;
    let cases = [
        (
            "neg_radius.json",
            base.replace("\"radius_m\":3", "\"radius_m\":-1"),
            "obstacles[0].radius_m",
        ),
        (
            "start_inside.json",
            base.replace("\"north_m\":5,\"east_m\":5", "\"north_m\":50,\"east_m\":51"),
            "start",
        ),
        (
            "goal_out.json",
            base.replace(
                "\"north_m\":95,\"east_m\":95",
                "\"north_m\":95,\"east_m\":105",
            ),
            "goal",
        ),
        (
            "typo.json",
            base.replace("vehicle_radius_m", "vehicle_radius"),
            "vehicle_radius",
        ),
        (
            "bad_type.json",
            base.replace("\"radius_m\":3", "\"radius_m\":\"3\""),
            "obstacles[0].radius_m",
        ),
        (
            "bad_param.json",
            base.replace(
                "\"vehicle_radius_m\":0.5",
                "\"vehicle_radius_m\":0.5,\"apf\":{\"step_m\":-1}",
            ),
            "apf.step_m",
        ),
        ("syntax.json", base.replace("}]", "]"), "obstacles"),
    ];
    for (name, text, field) in cases {
        let p = tmp(name, &text);
        let (code, _, err) = plan(&p, "robust");
        assert_eq!(code, 2, "{name}: {err}");
        assert!(
            err.contains(name),
            "{name}: message does not name the file: {err}"
        );
        assert!(
            err.contains(field),
            "{name}: message does not name `{field}`: {err}"
        );
    }
    // Serde errors also give line and column.
    let (_, _, err) = plan(
        &tmp(
            "bad_type2.json",
            &base.replace("\"radius_m\":3", "\"radius_m\":\"3\""),
        ),
        "paper",
    );
    assert!(err.contains("bad_type2.json:3:"), "{err}");
    let (code, _, err) = plan(Path::new("/nonexistent/world.json"), "robust");
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/world.json"));
}

#[test]
fn campaign_writes_worlds_that_plan_reads() {
    let dir = scratch_dir("campaign-cli");
    let csv = dir.join("t1.csv");
    let out = bin()
        .args([
            "campaign",
            "table1",
            "--runs",
            "2",
            "--seed",
            "3",
            "--quiet",
            "--write-worlds",
        ])
        .arg(&dir)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("Paper planner") && stdout.contains("Robust planner"));
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), 1 + 5 * 2 * 2);
    let (code, json, err) = plan(&dir.join("table1_n50_r1.json"), "robust");
    assert_eq!(code, 0, "{err}");
    assert_eq!(json["outcome"], "reached");
}
