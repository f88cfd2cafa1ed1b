//! `rcaapf detect --truth-csv FILE`: alarms as JSON lines, and clear errors (exit 2, naming the
//! file, the line and the column) for malformed logs.

mod common;

use std::fmt::Write as _;

use common::{bin, n01, scenario_path, scratch_dir};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const HEADER: &str = "t_s,north_m,east_m,down_m,vn_m_s,ve_m_s,vd_m_s,roll_rad,pitch_rad,yaw_rad,gps_north_m,gps_east_m,gps_down_m,gps_vn_m_s,gps_ve_m_s,gps_vd_m_s,gps_valid,gps_fault,est_north_m,est_east_m,est_down_m,est_vn_m_s,est_ve_m_s,est_vd_m_s,mode,imu_ax_m_s2,imu_ay_m_s2,imu_az_m_s2,imu_p_rad_s,imu_q_rad_s,imu_r_rad_s,baro_alt_m";

/// A vehicle standing still for 60 s, logged at 50 Hz with a 10 Hz receiver (0.3 m white noise)
/// that goes silent at `gps_off_s`. The truth columns hold garbage: the detector must not read them.
fn log(gps_off_s: f64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut n = || n01(&mut rng);
    let mut s = String::from(HEADER);
    s.push('\n');
    let mut gps = (0.0, 0.0, 0.0);
    for i in 1..=3000 {
        let t = i as f64 * 0.02;
        let valid = t < gps_off_s;
        if i % 5 == 0 && valid {
            gps = (0.3 * n(), 0.3 * n(), 0.3 * n());
        }
        let gps_cols = if t < 0.1 {
            ",,,,,".to_string()
        } else {
            format!("{},{},{},0,0,0", gps.0, gps.1, gps.2)
        };
        let _ = writeln!(
            s,
            "{t},999,999,999,9,9,9,1,1,1,{gps_cols},{},none,0,0,0,0,0,0,LOITER,{},{},{},{},{},{},{}",
            u8::from(valid && t >= 0.1),
            0.05 * n(),
            0.05 * n(),
            -9.80665 + 0.05 * n(),
            0.003 * n(),
            0.003 * n(),
            0.003 * n(),
            0.3 * n()
        );
    }
    s
}

fn run(text: &str, name: &str) -> std::process::Output {
    let dir = scratch_dir("detect-cli");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    bin()
        .args(["detect", "--truth-csv"])
        .arg(&path)
        .output()
        .expect("run")
}

#[test]
fn a_dropout_in_a_log_gives_one_json_alarm_line() {
    let out = run(&log(40.0), "dropout.csv");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let alarms: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert_eq!(alarms.len(), 1, "{text}");
    let a = &alarms[0];
    assert_eq!(a["kind"], "dropout");
    let t = a["t_detect_s"].as_f64().expect("t_detect_s");
    let onset = a["t_onset_est_s"].as_f64().expect("t_onset_est_s");
    assert!((40.4..=40.7).contains(&t), "{a}");
    assert!((onset - 40.0).abs() <= 0.15, "{a}");
}

#[test]
fn a_fault_free_log_gives_no_alarm() {
    let out = run(&log(1e9), "clean.csv");
    assert!(out.status.success());
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// `csv` with the field of column `name` on row `row` (0: the first after the header) set to
/// `value`.
fn with_field(csv: &str, row: usize, name: &str, value: &str) -> String {
    let col = HEADER.split(',').position(|h| h == name).expect("a column");
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    let mut cells: Vec<&str> = lines[row + 1].split(',').collect();
    cells[col] = value;
    lines[row + 1] = cells.join(",");
    lines.join("\n") + "\n"
}

#[test]
fn malformed_logs_exit_2_naming_file_line_and_column() {
    let good = log(1e9);
    let cases = [
        ("empty.csv", String::new(), "empty file"),
        (
            "nocol.csv",
            good.replacen("imu_az_m_s2", "imu_z", 1),
            "missing column `imu_az_m_s2`",
        ),
        (
            "nan.csv",
            good.replacen(",LOITER,", ",LOITER,abc", 1),
            "line 2: field `imu_ax_m_s2`: not a number",
        ),
        (
            "inf.csv",
            with_field(&good, 0, "imu_ax_m_s2", "inf"),
            "line 2: field `imu_ax_m_s2`: must be a finite number in [-1000000000, 1000000000]",
        ),
        (
            "huge.csv",
            with_field(&good, 0, "imu_ax_m_s2", "1e300"),
            "line 2: field `imu_ax_m_s2`: must be a finite number in [-1000000000, 1000000000]",
        ),
        (
            "back.csv",
            good.replacen("\n0.04,", "\n0.01,", 1),
            "line 3: field `t_s`: time goes backwards",
        ),
    ];
    for (name, text, needle) in cases {
        let out = run(&text, name);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(
            err.contains(name) && err.contains(needle),
            "{name}: expected {needle:?} in {err}"
        );
    }
}

/// `rcaapf sim --headless` of a shipped scenario, its truth CSV logged at `log_hz`.
fn sim_log(scenario: &str, log_hz: u32) -> std::path::PathBuf {
    let dir = scratch_dir("detect-cli");
    let path = dir.join(format!("{scenario}-{log_hz}hz.csv"));
    let scen = scenario_path(scenario);
    let out = bin()
        .args(["sim", "--headless", "--scenario"])
        .arg(&scen)
        .arg("--truth-csv")
        .arg(&path)
        .args(["--log-hz", &log_hz.to_string()])
        .output()
        .expect("run sim");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

fn detect_alarms(path: &std::path::Path) -> Vec<serde_json::Value> {
    let out = bin()
        .args(["detect", "--truth-csv"])
        .arg(path)
        .output()
        .expect("run detect");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect()
}

#[test]
fn a_10_hz_sitl_log_replays_honestly() {
    // Given SITL truth CSVs logged at 10 Hz (one IMU sample per 0.1 s row, row intervals of
    // 0.1 s plus float jitter), when they are replayed: the fault-free flight gives no alarm, and
    // the 25 m offset at 60 s is caught at its first fix with the onset there.
    let clean = detect_alarms(&sim_log("no_fault", 10));
    assert!(clean.is_empty(), "false alarms: {clean:?}");
    let faulty = detect_alarms(&sim_log("fault_offset", 10));
    let first = faulty.first().expect("the offset is detected");
    let t = first["t_detect_s"].as_f64().expect("t_detect_s");
    let onset = first["t_onset_est_s"].as_f64().expect("t_onset_est_s");
    assert!((60.0..=60.5).contains(&t), "{first}");
    assert!((onset - 60.0).abs() <= 0.2, "{first}");
}
