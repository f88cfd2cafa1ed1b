//! `rcaapf companion` as a real process over loopback UDP against `rcaapf sim` as another
//! process. Ports are picked by the OS (bound to port 0, read, released), never PX4's
//! defaults, so these tests do not collide with each other or with a running SITL. Every wait
//! is bounded; both processes are killed when a test ends, whether it passes or not.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use common::process::{free_udp_port, gcs_heartbeat, EventLog, Proc};
use common::scratch_dir;

use mavlink::dialects::common as c;
use rcaapf::fly::ScriptedGcs;
use rcaapf_sim::runner::Simulation;

const SYNC_EVENTS: [&str; 4] = [
    "connected",
    "mission_downloaded",
    "fence_downloaded",
    "monitoring",
];

#[test]
fn companion_process_syncs_with_the_sim_process() {
    let port = free_udp_port();
    let dir = scratch_dir("companion-proc");
    let events_file = dir.join("events.jsonl");
    let _ = std::fs::remove_file(&events_file);
    let vehicle = format!("127.0.0.1:{port}");
    // The companion first: it announces itself until the vehicle is up.
    let mut comp = Proc::spawn(
        "companion",
        &[
            "companion",
            "--connect",
            &format!("udpout:{vehicle}"),
            "--events",
            events_file.to_str().expect("utf-8 path"),
        ],
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--speed",
            "5",
            "--gcs",
            "none",
            "--api",
            "none",
            "--onboard",
            &format!("udpin:{vehicle}"),
            "--max-duration",
            "300",
        ],
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut ev = EventLog::default();
    while !ev.has_all(&SYNC_EVENTS) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        ev.drain(&comp);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    assert!(
        ev.has_all(&SYNC_EVENTS),
        "events {:?}\ncompanion stderr: {}\nsim stderr: {}",
        ev.names(),
        comp.stderr(),
        sim.stderr()
    );
    // In order, with the default scenario's lists, on the vehicle's clock.
    let pos = |n: &str| ev.names().iter().position(|x| x == n);
    assert!(pos("connected") < pos("mission_downloaded"));
    assert!(pos("mission_downloaded") < pos("fence_downloaded"));
    assert!(pos("fence_downloaded") < pos("monitoring"));
    assert_eq!(ev.get("mission_downloaded").expect("seen")["items"], 5);
    assert_eq!(ev.get("fence_downloaded").expect("seen")["items"], 12);
    assert_eq!(ev.get("monitoring").expect("seen")["gbs"], 3);
    let t = ev.get("monitoring").expect("seen")["t_s"]
        .as_f64()
        .expect("t_s");
    assert!(t > 0.0 && t < 300.0, "monitoring at vehicle time {t} s");
    // The events file holds the same lines (flushed per batch).
    let text = std::fs::read_to_string(&events_file).expect("events file");
    let from_file: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert!(from_file.len() >= SYNC_EVENTS.len());
    assert_eq!(from_file[..SYNC_EVENTS.len()], ev.all[..SYNC_EVENTS.len()]);
    drop(comp);
    drop(sim);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A loopback relay between the sim's onboard link and a companion in `udpin` mode, injecting
/// garbage and valid frames posing as the autopilot (a SYSTEM_TIME of 4e9 ms, GPS fixes far
/// away) into the companion's port from another socket. The companion must reply to the relay
/// (the source of the vehicle's frames), not to that sender, ignore what it sent, and keep
/// going.
#[test]
fn companion_udpin_replies_to_the_vehicle_and_survives_garbage() {
    let (v_port, c_port) = (free_udp_port(), free_udp_port());
    let vehicle: SocketAddr = format!("127.0.0.1:{v_port}").parse().expect("addr");
    let companion: SocketAddr = format!("127.0.0.1:{c_port}").parse().expect("addr");
    let mut comp = Proc::spawn(
        "companion",
        &[
            "companion",
            "--connect",
            &format!("udpin:{companion}"),
            "--no-recovery",
        ],
    );
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--speed",
            "5",
            "--gcs",
            "none",
            "--api",
            "none",
            "--onboard",
            &format!("udpin:{vehicle}"),
            "--max-duration",
            "300",
        ],
    );
    let relay = UdpSocket::bind("127.0.0.1:0").expect("relay socket");
    relay
        .set_read_timeout(Some(Duration::from_millis(5)))
        .expect("timeout");
    let garbage = UdpSocket::bind("127.0.0.1:0").expect("garbage socket");
    let mut buf = vec![0u8; 65536];
    let (mut to_companion, mut to_vehicle, mut garbage_sent, mut garbage_replies) =
        (0u32, 0u32, 0u32, 0u32);
    garbage
        .set_nonblocking(true)
        .expect("nonblocking garbage socket");
    let mut last_poke = Instant::now() - Duration::from_secs(1);
    let mut last_garbage = Instant::now();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut ev = EventLog::default();
    let mut monitoring_at: Option<Instant> = None;
    let spoofed = |m: c::MavMessage| rcaapf_mav::codec::encode_v2(&m.into(), 1, 1, 0);
    while Instant::now() < deadline {
        // Until the vehicle talks, poke it: serve learns a peer from a valid frame.
        if to_companion == 0 && last_poke.elapsed() > Duration::from_millis(200) {
            last_poke = Instant::now();
            let _ = relay.send_to(&gcs_heartbeat(255, 0), vehicle);
        }
        if let Ok((n, from)) = relay.recv_from(&mut buf) {
            if from == vehicle {
                let _ = relay.send_to(&buf[..n], companion);
                to_companion += 1;
            } else if from == companion {
                let _ = relay.send_to(&buf[..n], vehicle);
                to_vehicle += 1;
            }
        }
        if to_companion > 0 && last_garbage.elapsed() > Duration::from_millis(20) {
            last_garbage = Instant::now();
            let k = garbage_sent as usize;
            // Random bytes, a truncated v2 header, a frame with a bad CRC, an empty datagram,
            // and valid frames posing as the autopilot (system 1, component 1): a SYSTEM_TIME
            // of 4e9 ms and a GPS fix far from the vehicle.
            let junk: Vec<u8> = match k % 6 {
                0 => (0..(k * 37 % 500)).map(|i| (i * 131 + k) as u8).collect(),
                1 => vec![0xFD, 9, 0],
                2 => vec![
                    0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0xAA, 0xBB,
                ],
                3 => spoofed(c::MavMessage::SYSTEM_TIME(c::SYSTEM_TIME_DATA {
                    time_unix_usec: 0,
                    time_boot_ms: 4_000_000_000,
                })),
                4 => spoofed(c::MavMessage::GPS_RAW_INT(c::GPS_RAW_INT_DATA {
                    time_usec: 0,
                    fix_type: c::GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    lat: 10_000_000,
                    lon: 10_000_000,
                    alt: 100_000,
                    eph: 100,
                    epv: 100,
                    satellites_visible: 12,
                    ..Default::default()
                })),
                _ => Vec::new(),
            };
            let _ = garbage.send_to(&junk, companion);
            garbage_sent += 1;
        }
        while garbage.recv_from(&mut buf).is_ok() {
            garbage_replies += 1;
        }
        ev.drain(&comp);
        // Monitoring, then two more seconds of spoofed fixes while monitoring.
        if monitoring_at.is_none() && ev.get("monitoring").is_some() {
            monitoring_at = Some(Instant::now());
        }
        if monitoring_at.is_some_and(|t| t.elapsed() > Duration::from_secs(2)) && garbage_sent >= 50
        {
            break;
        }
        assert!(sim.running(), "sim exited: {}", sim.stderr());
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    assert!(
        ev.has_all(&SYNC_EVENTS),
        "events {:?}; relayed {to_companion} to the companion, {to_vehicle} back\ncompanion stderr: {}\nsim stderr: {}",
        ev.names(),
        comp.stderr(),
        sim.stderr()
    );
    assert!(to_vehicle > 10, "the companion answered {to_vehicle} times");
    assert!(garbage_sent >= 50, "{garbage_sent} garbage datagrams sent");
    assert_eq!(
        garbage_replies, 0,
        "the companion answered the garbage sender"
    );
    // The spoofed frames changed nothing: no fault, no suspicion, no clock jump, and every
    // event on the vehicle's own clock.
    for bad in [
        "fault_detected",
        "alarm",
        "suspect",
        "gps_gap",
        "clock_jump",
    ] {
        assert!(
            ev.get(bad).is_none(),
            "{bad} from spoofed frames: {:?}",
            ev.names()
        );
    }
    for e in &ev.all {
        let t = e["t_s"].as_f64().expect("t_s");
        assert!(t < 1000.0, "event on a spoofed clock: {e}");
    }
    // Still alive after the garbage.
    std::thread::sleep(Duration::from_millis(200));
    assert!(comp.running(), "companion exited: {}", comp.stderr());
}

/// The whole loop over UDP: `rcaapf sim` (no fault scenario plus a 25 m offset at 30 s), the
/// companion process, and the in-process scripted ground station of `rcaapf fly` on the sim's
/// GCS link (upload mission and fence, start). The companion process detects the fault and
/// runs the recovery protocol. (Whether the vehicle then reaches the goal is not asserted.)
#[test]
fn companion_process_recovers_from_an_offset_over_udp() {
    let (v_port, g_port) = (free_udp_port(), free_udp_port());
    let vehicle: SocketAddr = format!("127.0.0.1:{v_port}").parse().expect("addr");
    let gcs_link: SocketAddr = format!("127.0.0.1:{g_port}").parse().expect("addr");
    let scenario_path = common::scenario_path("no_fault");
    let scenario = scenario_path.to_str().expect("UTF-8 path");
    let mut comp = Proc::spawn(
        "companion",
        &["companion", "--connect", &format!("udpout:{vehicle}")],
    );
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--scenario",
            scenario,
            "--fault",
            "offset:0,25@30",
            "--speed",
            "5",
            "--gcs",
            &format!("udpin:{gcs_link}"),
            "--api",
            "none",
            "--onboard",
            &format!("udpin:{vehicle}"),
            "--max-duration",
            "400",
        ],
    );
    // The ground station uploads the scenario's own lists, read from the same file.
    let cfg = common::scenario("no_fault");
    let mut gcs = ScriptedGcs::new(&Simulation::new(cfg).expect("config"));
    let sock = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
    sock.set_read_timeout(Some(Duration::from_millis(5)))
        .expect("timeout");
    let mut buf = vec![0u8; 65536];
    let mut heard = false;
    let mut last_poke = Instant::now() - Duration::from_secs(1);
    let wanted = [
        "fault_detected",
        "source_switched",
        "replan",
        "upload_done",
        "mission_resumed",
    ];
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut ev = EventLog::default();
    while Instant::now() < deadline && !ev.has_all(&wanted) {
        if !heard && last_poke.elapsed() > Duration::from_millis(200) {
            last_poke = Instant::now();
            let _ = sock.send_to(&gcs_heartbeat(255, 0), gcs_link);
        }
        // A bounded burst per turn, so the deadline is checked even under a steady stream.
        for _ in 0..256 {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                break;
            };
            if from == gcs_link {
                heard = true;
                gcs.handle_datagram(&buf[..n]);
            }
        }
        gcs.poll();
        while let Some(b) = gcs.poll_transmit() {
            let _ = sock.send_to(&b, gcs_link);
        }
        ev.drain(&comp);
        assert!(
            sim.running(),
            "sim exited; companion events {:?}: {}",
            ev.names(),
            sim.stderr()
        );
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    assert!(
        ev.has_all(&wanted),
        "events {:?}\ncompanion stderr: {}\nsim stderr: {}",
        ev.names(),
        comp.stderr(),
        sim.stderr()
    );
    let names = ev.names();
    let pos = |n: &str| names.iter().position(|x| x == n).expect("seen");
    for w in wanted.windows(2) {
        assert!(pos(w[0]) < pos(w[1]), "{} after {}: {names:?}", w[0], w[1]);
    }
    let f = ev.get("fault_detected").expect("seen");
    let t = f["t_s"].as_f64().expect("t_s");
    assert!(
        (30.0..=30.5 + 0.1).contains(&t),
        "detected at vehicle time {t} s (onset 30 s): {f}"
    );
    // Kill the companion mid-recovery and start another: it syncs again, reads that the
    // autopilot is off GPS (EKF2_GPS_CTRL = 0) and rejoins instead of monitoring GPS; the
    // mission and fence are downloaded too.
    drop(comp);
    let killed = Instant::now();
    let mut comp = Proc::spawn(
        "companion (restarted)",
        &["companion", "--connect", &format!("udpout:{vehicle}")],
    );
    let mut ev = EventLog::default();
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline && !ev.has_all(&["rejoined", "fence_downloaded"]) {
        // A bounded burst per turn, so the deadline is checked even under a steady stream.
        for _ in 0..256 {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                break;
            };
            if from == gcs_link {
                gcs.handle_datagram(&buf[..n]);
            }
        }
        gcs.poll();
        while let Some(b) = gcs.poll_transmit() {
            let _ = sock.send_to(&b, gcs_link);
        }
        ev.drain(&comp);
        assert!(
            sim.running(),
            "sim exited {:.2} s after the restart; restarted companion's events {:?}: {}",
            killed.elapsed().as_secs_f64(),
            ev.names(),
            sim.stderr()
        );
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    let names = ev.names();
    assert!(
        ev.get("rejoined").is_some(),
        "restarted companion: {names:?}\n{}",
        comp.stderr()
    );
    assert!(ev.get("monitoring").is_none(), "{names:?}");
    let pos = |n: &str| names.iter().position(|x| x == n);
    // It rejoins on what navigation needs (home, GBS, attitude), not waiting for the lists.
    assert!(pos("connected") < pos("rejoined"), "{names:?}");
    assert!(pos("fence_downloaded").is_some(), "{names:?}");
}
