//! `rcaapf sim` at the edge: exit codes, summaries, and errors that name the file, the field
//! and the reason.

mod common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::process::{free_udp_port, Proc};
use common::{plans_dir, rcaapf, scratch_dir};
use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf_mav::codec;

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

/// The local addresses of the UDP sockets process `pid` holds (from /proc: its fds' socket
/// inodes looked up in /proc/net/udp and udp6), as (address hex, port).
fn udp_binds(pid: u32) -> Vec<(String, u16)> {
    let mut inodes = Vec::new();
    if let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) {
        for fd in fds.flatten() {
            if let Ok(l) = std::fs::read_link(fd.path()) {
                let l = l.to_string_lossy().into_owned();
                if let Some(i) = l.strip_prefix("socket:[").and_then(|r| r.strip_suffix(']')) {
                    inodes.push(i.to_string());
                }
            }
        }
    }
    let mut out = Vec::new();
    for table in ["/proc/net/udp", "/proc/net/udp6"] {
        let text = std::fs::read_to_string(table).unwrap_or_default();
        for line in text.lines().skip(1) {
            let cols: Vec<&str> = line.split_whitespace().collect();
            if cols.len() > 9 && inodes.iter().any(|i| i == cols[9]) {
                let (addr, port) = cols[1].split_once(':').expect("ADDR:PORT");
                out.push((
                    addr.to_string(),
                    u16::from_str_radix(port, 16).expect("hex port"),
                ));
            }
        }
    }
    out
}

/// Whether a /proc/net/udp{,6} local address (hex, host byte order per 32-bit word) is on
/// the loopback: 127.0.0.0/8 (first byte 127 is the last hex pair of IPv4's word) or ::1.
fn loopback_hex(addr: &str) -> bool {
    match addr.len() {
        8 => addr.ends_with("7F"),
        32 => addr == "00000000000000000000000001000000",
        _ => false,
    }
}

#[test]
fn served_links_bind_only_the_loopback_by_default() {
    // Given `rcaapf sim` with its default links, when it serves, then every UDP socket it
    // holds is bound on 127.0.0.0/8. (PX4's fixed local ports: if another process holds one,
    // the sim exits at once and there is nothing to check.)
    let mut sim = Proc::spawn("sim", &["sim", "--speed", "5", "--max-duration", "30"]);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut binds = Vec::new();
    while binds.len() < 3 && Instant::now() < deadline && sim.running() {
        std::thread::sleep(Duration::from_millis(50));
        binds = udp_binds(sim.id());
    }
    if !sim.running() && sim.stderr().contains("cannot bind") {
        eprintln!("a default port is taken: {}", sim.stderr());
        return;
    }
    assert_eq!(binds.len(), 3, "{binds:?}\n{}", sim.stderr());
    for (addr, port) in &binds {
        assert!(
            loopback_hex(addr),
            "bound {addr}:{port} outside the loopback"
        );
    }
    let ports: Vec<u16> = binds.iter().map(|b| b.1).collect();
    for p in [18570, 14580, 14280] {
        assert!(ports.contains(&p), "{ports:?}");
    }
}

#[test]
fn a_sender_of_garbage_alone_gets_no_telemetry() {
    // Given a udpin GCS link, one socket sending garbage and another a valid HEARTBEAT, when
    // the vehicle streams, then the valid sender gets telemetry and the garbage sender none.
    let port = free_udp_port();
    let link = format!("127.0.0.1:{port}");
    let _sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--speed",
            "5",
            "--gcs",
            &format!("udpin:{link}"),
            "--api",
            "none",
            "--onboard",
            "none",
            "--max-duration",
            "60",
        ],
    );
    let junk = UdpSocket::bind("127.0.0.1:0").expect("garbage socket");
    let gcs = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
    for s in [&junk, &gcs] {
        s.set_read_timeout(Some(Duration::from_millis(100)))
            .expect("timeout");
    }
    let hb = codec::encode_v2(
        &M::HEARTBEAT(c::HEARTBEAT_DATA {
            mavtype: c::MavType::MAV_TYPE_GCS,
            ..Default::default()
        })
        .into(),
        255,
        190,
        0,
    );
    let mut buf = [0u8; 2048];
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut gcs_got = 0;
    while gcs_got == 0 && Instant::now() < deadline {
        // A bad-CRC heartbeat, a lone magic byte and noise: nothing valid.
        let mut bad = hb.clone();
        let n = bad.len();
        bad[n - 1] ^= 0x55;
        for d in [&bad[..], &[0xFD][..], b"hello, vehicle"] {
            let _ = junk.send_to(d, &link);
        }
        let _ = gcs.send_to(&hb, &link);
        if gcs.recv_from(&mut buf).is_ok() {
            gcs_got += 1;
        }
    }
    assert!(gcs_got > 0, "the valid sender got nothing");
    let until = Instant::now() + Duration::from_millis(1000);
    while Instant::now() < until {
        assert!(
            junk.recv_from(&mut buf).is_err(),
            "the garbage sender got telemetry"
        );
    }
}
