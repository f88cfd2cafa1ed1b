//! `rcaapf detect --tlog`: a recorded MAVLink flight replayed through the companion's monitor.

mod common;

use std::path::Path;

use common::{bin, output, scenario_path, scratch_dir};

fn tlog_of(scenario: &str, dir: &Path) -> std::path::PathBuf {
    let out = dir.join(scenario);
    let (code, _, err) = output(
        bin()
            .args(["fly", "--no-recovery", "--log-hz", "0", "--scenario"])
            .arg(scenario_path(scenario))
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(code, 0, "{err}");
    out.join("flight.tlog")
}

fn detect(tlog: &Path) -> (i32, String, String) {
    output(bin().args(["detect", "--tlog"]).arg(tlog))
}

#[test]
fn an_offset_in_a_recorded_flight_is_found_and_a_clean_flight_stays_silent() {
    let dir = scratch_dir("detect-tlog");
    // The default scenario: a 25 m offset at 60 s.
    let (code, out, err) = detect(&tlog_of("default", &dir));
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert_eq!(lines.len(), 1, "{out}");
    let t = lines[0]["t_detect_s"].as_f64().unwrap();
    assert!((60.0..60.5).contains(&t), "detected at {t}");
    assert!(lines[0]["t_onset_est_s"].as_f64().unwrap() <= t);
    // A freeze trips several tests: one line per alarm, each kind once, the freeze first.
    let (code, out, err) = detect(&tlog_of("fault_freeze", &dir));
    assert_eq!(code, 0, "{err}");
    let kinds: Vec<String> = out
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("JSON line");
            assert!(v["t_detect_s"].as_f64().unwrap() >= 60.0, "{l}");
            v["kind"].as_str().unwrap().to_string()
        })
        .collect();
    assert!(kinds.len() >= 2 && kinds[0] == "freeze", "{out}");
    let mut unique = kinds.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), kinds.len(), "a kind reported twice: {out}");
    let (code, out, _) = detect(&tlog_of("no_fault", &dir));
    assert_eq!(code, 0);
    assert!(
        out.trim().is_empty(),
        "false alarm on a fault-free flight: {out}"
    );
    // Malformed files: exit 2 naming the file and the offset.
    let bad = dir.join("bad.tlog");
    let mut bytes = vec![0u8; 8];
    bytes.extend_from_slice(b"not mavlink at all");
    std::fs::write(&bad, bytes).unwrap();
    let (code, _, err) = detect(&bad);
    assert_eq!(code, 2);
    assert!(
        err.contains("bad.tlog") && err.contains("offset 8"),
        "{err}"
    );
}

/// The first alarm of the live companion in a flight's event log: (kind, detection time s). A
/// lost fix (`gps_gap`) is the monitor's dropout alarm, whatever the grace makes of it.
fn live_first_alarm(events: &Path) -> (String, f64) {
    let text = std::fs::read_to_string(events).expect("events.jsonl");
    text.lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("JSON"))
        .find_map(|v| match v["event"].as_str()? {
            "gps_gap" => Some(("dropout".to_string(), v["detect_s"].as_f64()?)),
            "fault_detected" | "alarm" => {
                Some((v["kind"].as_str()?.to_string(), v["detect_s"].as_f64()?))
            }
            _ => None,
        })
        .expect("an alarm in the live flight")
}

/// A .tlog replays through the companion itself (detect-only): it raises the live companion's
/// alarm. A truth CSV holds no companion INS, so its replay runs the monitor's tests without
/// the two that rest on it (the velocity-step test on the INS, the GPS-free forks) and is
/// compared with the live companion running the same tests; the live companion with every
/// test alarms no later (those two only add alarms: in `fault_drift` the INS test fires 0.3 s
/// before the test on the autopilot's attitude).
#[test]
fn every_shipped_fault_scenario_replays_from_its_tlog_and_truth_csv_to_the_live_alarm() {
    let dir = scratch_dir("detect-tlog-live");
    let log_tests = dir.join("log_tests.toml");
    std::fs::write(
        &log_tests,
        "[monitor.tests]\nvelocity_step_ins = false\ngps_free_fork = false\n",
    )
    .unwrap();
    for kind in [
        "offset",
        "drift",
        "drift_toward",
        "freeze",
        "delay",
        "dropout",
        "noise",
        "intermittent",
    ] {
        let name = format!("fault_{kind}");
        // The flight into `out`, with the companion settings `config` if any.
        let fly_into = |out: &Path, config: Option<&Path>| {
            let mut cmd = bin();
            cmd.args(["fly", "--scenario"]).arg(scenario_path(&name));
            if let Some(c) = config {
                cmd.arg("--companion-config").arg(c);
            }
            let (code, _, err) = output(cmd.arg("--out").arg(out));
            assert_eq!(code, 0, "{name}: {err}");
            live_first_alarm(&out.join("events.jsonl"))
        };
        let all = dir.join(format!("{name}_all"));
        let (live_all_kind, live_all_s) = fly_into(&all, None);
        let out = dir.join(&name);
        let (live_kind, live_s) = fly_into(&out, Some(&log_tests));
        assert!(
            live_all_s <= live_s + 1e-9,
            "{name}: every test {live_all_s} s, the log's tests {live_s} s"
        );
        // The 10 Hz truth CSV: IMU means over each row, the fixes' arrival times.
        let (code, replay, err) = output(
            bin()
                .args(["detect", "--truth-csv"])
                .arg(out.join("truth.csv"))
                .arg("--scenario")
                .arg(scenario_path(&name)),
        );
        assert_eq!(code, 0, "{name}: {err}");
        let first: serde_json::Value =
            serde_json::from_str(replay.lines().next().expect("an alarm from the CSV"))
                .expect("JSON");
        let t = first["t_detect_s"].as_f64().unwrap();
        assert_eq!(first["kind"], live_kind.as_str(), "{name} (CSV): {replay}");
        assert!(
            (t - live_s).abs() <= 0.1 + 1e-9,
            "{name} (CSV): live {live_s} s, replay {t} s"
        );
        let (code, replay, err) = output(
            bin()
                .args(["detect", "--tlog"])
                .arg(all.join("flight.tlog"))
                .arg("--scenario")
                .arg(scenario_path(&name)),
        );
        assert_eq!(code, 0, "{name}: {err}");
        let first: serde_json::Value =
            serde_json::from_str(replay.lines().next().expect("an alarm in the replay"))
                .expect("JSON");
        let t = first["t_detect_s"].as_f64().unwrap();
        assert_eq!(first["kind"], live_all_kind.as_str(), "{name}: {replay}");
        // Within one 10 Hz row of the live alarm.
        assert!(
            (t - live_all_s).abs() <= 0.1 + 1e-9,
            "{name}: live {live_all_s} s, replay {t} s"
        );
    }
}
