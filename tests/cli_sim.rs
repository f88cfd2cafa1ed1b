//! `rcaapf sim` at the edge: exit codes, summaries, and errors that name the file, the field
//! and the reason.

mod common;

use common::{plans_dir, rcaapf, scratch_dir};

#[test]
fn headless_json_summary_and_truth_csv() {
    let dir = scratch_dir("cli-ok");
    let csv = dir.join("truth.csv");
    let scenario = plans_dir().join("no_fault.toml");
    let (code, out, err) = rcaapf(&[
        "sim",
        "--headless",
        "--scenario",
        scenario.to_str().unwrap(),
        "--json",
        "--truth-csv",
        csv.to_str().unwrap(),
        "--log-hz",
        "5",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    assert_eq!(v["outcome"], "landed");
    assert!(v["real_time_factor"].as_f64().unwrap() > 10.0);
    assert!(v["flight_time_s"].as_f64().unwrap() > 100.0);
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows = text.lines().count() - 1;
    let sim_s = v["sim_time_s"].as_f64().unwrap();
    assert!(
        (rows as f64 - sim_s * 5.0).abs() < 3.0,
        "{rows} rows for {sim_s} s at 5 Hz"
    );
}

#[test]
fn a_fault_from_the_command_line_changes_the_flight_and_a_collision_still_exits_0() {
    let scenario = plans_dir().join("no_fault.toml");
    let (code, out, err) = rcaapf(&[
        "sim",
        "--headless",
        "--scenario",
        scenario.to_str().unwrap(),
        "--json",
        "--fault",
        "offset:0,25@60",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["gps_faults"][0], "offset@60");
    assert_ne!(
        v["outcome"], "landed",
        "a 25 m offset diverts the vehicle: {v}"
    );
}

#[test]
fn bad_inputs_exit_2_naming_file_field_and_reason() {
    let dir = scratch_dir("cli-bad");
    let good_plan = std::fs::read_to_string(plans_dir().join("default.plan")).unwrap();
    std::fs::write(dir.join("ok.plan"), &good_plan).unwrap();
    std::fs::write(
        dir.join("bad.plan"),
        good_plan.replacen("\"radius\": 10.0", "\"radius\": -3", 1),
    )
    .unwrap();
    std::fs::write(dir.join("trunc.plan"), &good_plan[..good_plan.len() / 2]).unwrap();
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        ("unknown_key.toml", "plan = \"ok.plan\"\nsede = 3\n".into(), vec!["unknown_key.toml", "sede"]),
        ("bad_value.toml", "plan = \"ok.plan\"\n[gps]\nrate_hz = 0\n".into(), vec!["bad_value.toml", "gps.rate_hz", "positive"]),
        ("bad_plan.toml", "plan = \"bad.plan\"\n".into(), vec!["bad_plan.toml", "bad.plan", "geoFence.circles[0].circle.radius", "> 0"]),
        ("trunc_plan.toml", "plan = \"trunc.plan\"\n".into(), vec!["trunc.plan", "JSON"]),
        ("missing_plan.toml", "plan = \"nope.plan\"\n".into(), vec!["missing_plan.toml", "nope.plan"]),
        ("bad_param.toml", "plan = \"ok.plan\"\n[params]\nMPC_TILTMAX_AIR = 120\n".into(), vec!["params.MPC_TILTMAX_AIR", "outside"]),
        ("bad_fault.toml", "plan = \"ok.plan\"\n[[faults]]\nkind = \"offset\"\nonset_s = -1\nnorth_m = 1\neast_m = 1\n".into(), vec!["faults[0]", "onset_s"]),
        ("garbage.toml", "\u{0}\u{1}not toml at all [[[".into(), vec!["garbage.toml"]),
    ];
    for (name, text, needles) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let (code, _, err) = rcaapf(&["sim", "--headless", "--scenario", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {err}");
        for n in needles {
            assert!(err.contains(n), "{name}: {n:?} not in {err:?}");
        }
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
    let (code, _, err) = rcaapf(&["sim", "--headless", "--fault", "jam@3"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown kind") && err.contains("jam"), "{err}");
    let (code, _, err) = rcaapf(&["sim", "--headless", "--scenario", "/nonexistent/x.toml"]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/x.toml"), "{err}");
}

#[test]
fn no_arguments_flies_the_built_in_default_scenario() {
    let (code, out, err) = rcaapf(&[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("scenario") && out.contains("default") && out.contains("outcome"),
        "{out}"
    );
    assert!(out.contains("real-time factor"));
}
