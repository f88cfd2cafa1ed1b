//! `rcaapf localize --input FILE.json`: output format, per-epoch errors, and clear errors (exit
//! code 2, naming the file and the field) for malformed input.

mod common;

use std::path::PathBuf;

use common::{bin, plans_dir, scratch_dir};

fn example(name: &str) -> PathBuf {
    plans_dir().join("localize").join(name)
}

fn run_json(path: &std::path::Path) -> serde_json::Value {
    let out = bin()
        .args(["localize", "--input"])
        .arg(path)
        .output()
        .expect("run rcaapf");
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

#[test]
fn noise_free_example_is_solved_exactly() {
    // The file's readings are eq. (4) without shadowing along a short track at 60 m.
    let v = run_json(&example("four_gbs_noise_free.json"));
    let truth = [
        (0.0, 50.0, 40.0),
        (1.0, 58.0, 47.0),
        (2.0, 66.0, 55.0),
        (3.0, 75.0, 62.0),
    ];
    let epochs = v["epochs"].as_array().expect("epochs array");
    assert_eq!(epochs.len(), truth.len());
    for (e, (t, n, east)) in epochs.iter().zip(truth) {
        assert_eq!(e["t_s"].as_f64(), Some(t));
        assert!(
            (e["north_m"].as_f64().expect("north_m") - n).abs() < 1e-6,
            "{e}"
        );
        assert!(
            (e["east_m"].as_f64().expect("east_m") - east).abs() < 1e-6,
            "{e}"
        );
        let cov = e["cov_ne"].as_array().expect("cov_ne");
        assert_eq!(cov.len(), 2);
        let c = |i: usize, j: usize| cov[i][j].as_f64().expect("number");
        assert!(c(0, 0) > 0.0 && c(1, 1) > 0.0 && (c(0, 1) - c(1, 0)).abs() < 1e-6 * c(0, 0));
    }
}

#[test]
fn an_unsolvable_epoch_carries_an_error_and_the_rest_still_solve() {
    let v = run_json(&example("four_gbs_ml.json"));
    let epochs = v["epochs"].as_array().expect("epochs array");
    assert_eq!(epochs.len(), 4);
    for (i, e) in epochs.iter().enumerate() {
        if i == 2 {
            // Epoch 2 has only two readings.
            assert!(
                e["error"].as_str().expect("error").contains("too few"),
                "{e}"
            );
            assert!(e.get("north_m").is_none());
        } else {
            assert!(e.get("error").is_none(), "{e}");
            // 2 dB shadowing at ~80 m ranges: within a few tens of metres of the track.
            let n = e["north_m"].as_f64().expect("north_m");
            assert!((0.0..150.0).contains(&n), "{e}");
        }
    }
}

#[test]
fn every_estimator_name_is_accepted() {
    let text = std::fs::read_to_string(example("four_gbs_noise_free.json")).expect("example");
    let dir = scratch_dir("localize-cli");
    for est in ["trilateration", "nls", "wnls", "ml", "grid"] {
        let path = dir.join(format!("{est}.json"));
        std::fs::write(
            &path,
            text.replace("\"trilateration\"", &format!("\"{est}\"")),
        )
        .expect("write");
        let v = run_json(&path);
        let n = v["epochs"][0]["north_m"].as_f64().expect("north_m");
        assert!((n - 50.0).abs() < 0.02, "{est}: {n}");
    }
}

#[test]
fn malformed_inputs_exit_2_naming_file_and_field() {
    let good = std::fs::read_to_string(example("four_gbs_ml.json")).expect("example");
    let dir = scratch_dir("localize-bad");
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "estimator",
            good.replace("\"ml\"", "\"kalman\""),
            "field `estimator`",
        ),
        (
            "alpha",
            good.replacen("\"alpha\": 2.0", "\"alpha\": -1.0", 1),
            "field `gbs[0].alpha`",
        ),
        (
            "sigma",
            good.replace("\"sigma_db\": 2.0", "\"sigma_db\": 0"),
            "field `sigma_db`",
        ),
        (
            "gbs_id",
            good.replacen("\"gbs\": 4", "\"gbs\": 9", 1),
            "field `epochs[0].rss[3].gbs`",
        ),
        (
            "missing",
            good.replacen("\"p0_dbm\": -30,", "", 1),
            "missing field `p0_dbm`",
        ),
        (
            "typo",
            good.replace("\"uav_up_m\"", "\"uav_alt_m\""),
            "unknown field `uav_alt_m`",
        ),
        (
            "type",
            good.replacen("\"alpha\": 2.0", "\"alpha\": \"two\"", 1),
            "gbs[0].alpha",
        ),
        (
            "duplicate",
            good.replacen("\"id\": 2", "\"id\": 1", 1),
            "duplicate GBS id 1",
        ),
        ("truncated", good[..good.len() / 2].to_string(), "EOF"),
    ];
    for (name, text, needle) in cases {
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, &text).expect("write");
        let out = bin()
            .args(["localize", "--input"])
            .arg(&path)
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(&*path.to_string_lossy()),
            "{name}: no file name in {stderr}"
        );
        assert!(
            stderr.contains(needle),
            "{name}: expected {needle:?} in {stderr}"
        );
        assert!(
            out.stdout.is_empty(),
            "{name}: partial output on a bad file"
        );
    }
    let out = bin()
        .args(["localize", "--input", "/nonexistent/rss.json"])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/rss.json"));
}
