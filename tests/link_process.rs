//! `rcaapf sim` and `rcaapf companion` as processes behind a loopback UDP proxy that drops 20 %
//! of the datagrams each way (5 % duplicated, 5 % reordered): a ground-station-like client's
//! mission uploads, a companion killed and started again mid-recovery, and the autopilot
//! restarted under a running companion. Every wait is bounded; the processes are killed when
//! a test ends.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use common::process::{free_udp_port, Proc};
use common::proxy::Proxy;

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf::companion::link::{Download, Outbox, Progress, Upload};
use rcaapf::fly::{LinkImpairment, ScriptedGcs};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::runner::Simulation;

/// The tests of this file one at a time: each runs `rcaapf sim` at up to five times real time
/// (and a companion) against wall-clock timeouts, so on two cores they would starve each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn lossy() -> LinkImpairment {
    LinkImpairment {
        loss: 0.2,
        duplicate: 0.05,
        reorder: 0.05,
        ..Default::default()
    }
}

/// The vehicle's (system 1, component 1) messages in a datagram.
fn vehicle_messages(bytes: &[u8]) -> Vec<M> {
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    codec::decode_datagram(bytes, &mut frames, &mut errors);
    frames
        .into_iter()
        .filter(|f| (f.header.system_id, f.header.component_id) == (1, 1))
        .filter_map(|f| match f.message {
            Ok(AnyMessage::Common(m)) => Some(m),
            _ => None,
        })
        .collect()
}

/// A ground station on a socket, its protocol clocks on the wall (µs since it started).
struct Gcs {
    sock: UdpSocket,
    to: SocketAddr,
    out: Outbox,
    t0: Instant,
    buf: Vec<u8>,
}

impl Gcs {
    fn new(to: SocketAddr) -> Gcs {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
        sock.set_read_timeout(Some(Duration::from_millis(2)))
            .expect("timeout");
        Gcs {
            sock,
            to,
            out: Outbox::new(255, 190),
            t0: Instant::now(),
            buf: vec![0u8; 65536],
        }
    }
    fn now_us(&self) -> u64 {
        self.t0.elapsed().as_micros() as u64
    }
    fn flush(&mut self) {
        while let Some(b) = self.out.pop() {
            let _ = self.sock.send_to(&b, self.to);
        }
    }
    fn recv(&mut self) -> Vec<M> {
        match self.sock.recv_from(&mut self.buf) {
            Ok((n, _)) => vehicle_messages(&self.buf[..n]),
            Err(_) => Vec::new(),
        }
    }
    /// Runs `op` (an upload or download) to its end within `limit`.
    fn run<T>(
        &mut self,
        limit: Duration,
        mut on_message: impl FnMut(&mut Outbox, u64, &M) -> Progress<T>,
        mut poll: impl FnMut(&mut Outbox, u64) -> Progress<T>,
    ) -> Progress<T> {
        let end = Instant::now() + limit;
        self.flush();
        while Instant::now() < end {
            for m in self.recv() {
                let now = self.now_us();
                match on_message(&mut self.out, now, &m) {
                    Progress::Pending => {}
                    done => {
                        self.flush();
                        return done;
                    }
                }
            }
            let now = self.now_us();
            if let Progress::Failed(why) = poll(&mut self.out, now) {
                return Progress::Failed(why);
            }
            self.flush();
        }
        Progress::Failed("no end within the limit".into())
    }
    fn download(&mut self) -> Progress<Vec<c::MISSION_ITEM_INT_DATA>> {
        let now = self.now_us();
        let d = std::cell::RefCell::new(Download::start(&mut self.out, now, 0));
        self.run(
            Duration::from_secs(20),
            |out, now, m| d.borrow_mut().on_message(out, now, m),
            |out, now| d.borrow_mut().poll(out, now),
        )
    }
    fn upload(&mut self, items: Vec<c::MISSION_ITEM_INT_DATA>) -> Progress<()> {
        let now = self.now_us();
        let u = std::cell::RefCell::new(Upload::start(&mut self.out, now, 0, items).expect("fits"));
        self.run(
            Duration::from_secs(20),
            |out, now, m| u.borrow_mut().on_message(out, now, m),
            |out, now| u.borrow_mut().poll(out, now),
        )
    }
}

/// Altitudes of a mission, to compare lists.
fn alts(items: &[c::MISSION_ITEM_INT_DATA]) -> Vec<(u16, i32, i32, f32)> {
    items.iter().map(|i| (i.seq, i.x, i.y, i.z)).collect()
}

fn twenty_uploads(speed: &str) {
    // Given the vehicle behind the lossy proxy at --speed `speed`, when a ground station
    // uploads 20 missions in a row (each its own altitudes), then every one is acknowledged
    // and reads back as uploaded; an upload that failed would leave the previous mission.
    let g_port = free_udp_port();
    let gcs_link: SocketAddr = format!("127.0.0.1:{g_port}").parse().expect("addr");
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--speed",
            speed,
            "--gcs",
            &format!("udpin:{gcs_link}"),
            "--api",
            "none",
            "--onboard",
            "none",
            "--max-duration",
            "900",
        ],
    );
    let proxy = Proxy::start(gcs_link, lossy(), 20);
    let mut gcs = Gcs::new(proxy.addr);
    std::thread::sleep(Duration::from_millis(300));
    assert!(sim.running(), "sim exited: {}", sim.stderr());
    let mut current = match gcs.download() {
        Progress::Done(items) => items,
        p => panic!("first download: {p:?}; sim: {}", sim.stderr()),
    };
    assert!(!current.is_empty());
    let (mut acked, mut failed) = (0, 0);
    for k in 0..20 {
        let mut items = current.clone();
        for (i, it) in items.iter_mut().enumerate() {
            it.z = 20.0 + k as f32 + i as f32 * 0.5;
        }
        match gcs.upload(items.clone()) {
            Progress::Done(()) => acked += 1,
            p => {
                eprintln!("upload {k} at --speed {speed}: {p:?}");
                failed += 1;
            }
        }
        let back = match gcs.download() {
            Progress::Done(items) => items,
            p => panic!("download after upload {k}: {p:?}"),
        };
        let want = if failed == 0 || alts(&back) == alts(&items) {
            &items
        } else {
            &current
        };
        assert_eq!(alts(&back), alts(want), "upload {k}: the vehicle's mission");
        current = back;
        assert!(sim.running(), "sim exited: {}", sim.stderr());
    }
    let s = proxy.stats();
    assert_eq!((acked, failed), (20, 0), "acknowledged and failed uploads");
    for d in s {
        assert!(
            d.dropped > 0 && d.duplicated > 0 && d.reordered > 0,
            "{s:?}"
        );
    }
    eprintln!("--speed {speed}: 20/20 uploads acknowledged through the proxy ({s:?})");
}

#[test]
fn twenty_uploads_through_a_lossy_proxy_at_speed_1_are_all_acknowledged() {
    let _serial = one_at_a_time();
    twenty_uploads("1");
    record_uploads("1");
}

#[test]
fn twenty_uploads_through_a_lossy_proxy_at_speed_5_are_all_acknowledged() {
    let _serial = one_at_a_time();
    twenty_uploads("5");
    record_uploads("5");
}

fn record_uploads(speed: &str) {
    let l = lossy();
    common::record_reliability(
        &format!("loss_uploads_speed_{speed}"),
        "loss_rates",
        l.loss,
        "of the datagrams lost each way",
        &format!(
            "20 of 20 mission uploads acknowledged at --speed {speed}, {} duplicated, {} reordered",
            l.duplicate, l.reorder
        ),
        &format!(
            "tests/link_process.rs::twenty_uploads_through_a_lossy_proxy_at_speed_{speed}_are_all_acknowledged"
        ),
    );
}

/// The companion's events, parsed, as they are printed.
fn drain(p: &Proc, into: &mut Vec<serde_json::Value>) {
    while let Ok(line) = p.lines.try_recv() {
        if let Ok(v) = serde_json::from_str(&line) {
            into.push(v);
        }
    }
}

/// Waits (30 s at most) until the companion `comp` is monitoring its vehicle.
fn wait_for_monitoring(comp: &Proc) {
    let mut ev = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while find(&ev, "monitoring").is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        drain(comp, &mut ev);
    }
    assert!(
        find(&ev, "monitoring").is_some(),
        "{:?} {}",
        names(&ev),
        comp.stderr()
    );
}

fn find<'a>(ev: &'a [serde_json::Value], name: &str) -> Option<&'a serde_json::Value> {
    ev.iter().find(|v| v["event"] == name)
}

fn names(ev: &[serde_json::Value]) -> Vec<String> {
    ev.iter()
        .map(|v| v["event"].as_str().unwrap_or("?").to_string())
        .collect()
}

#[test]
fn a_companion_restarted_behind_a_lossy_proxy_takes_over_within_a_second() {
    let _serial = one_at_a_time();
    // Given the vehicle (--speed 5, an offset at 30 s) and a udpout companion behind the
    // lossy proxy, both with `--state-file`, when the companion is killed after it resumed
    // the mission and a fresh one starts 2 s of simulated time later (from a new port), then
    // the vehicle answers it and it rejoins within 1 s of simulated time of its first vehicle
    // timestamp, from the checkpoint the killed one wrote (fused with the vehicle's position).
    let (v_port, g_port) = (free_udp_port(), free_udp_port());
    let vehicle: SocketAddr = format!("127.0.0.1:{v_port}").parse().expect("addr");
    let gcs_link: SocketAddr = format!("127.0.0.1:{g_port}").parse().expect("addr");
    let scenario = common::scenario_path("no_fault");
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--scenario",
            scenario.to_str().expect("utf-8"),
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
    let proxy = Proxy::start(vehicle, lossy(), 7);
    let connect = format!("udpout:{}", proxy.addr);
    let state = common::scratch_dir("restart-state").join("nav.json");
    let _ = std::fs::remove_file(&state);
    let state = state.to_str().expect("utf-8").to_string();
    let comp_args = ["companion", "--connect", &connect, "--state-file", &state];
    let mut comp = Proc::spawn("companion", &comp_args);
    let mut gcs = ScriptedGcs::new(&Simulation::new(common::scenario("no_fault")).expect("cfg"));
    let sock = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
    sock.set_read_timeout(Some(Duration::from_millis(5)))
        .expect("timeout");
    let mut buf = vec![0u8; 65536];
    let mut step = |gcs: &mut ScriptedGcs| {
        for _ in 0..256 {
            let Ok((n, _)) = sock.recv_from(&mut buf) else {
                break;
            };
            gcs.handle_datagram(&buf[..n]);
        }
        gcs.poll();
        while let Some(b) = gcs.poll_transmit() {
            let _ = sock.send_to(&b, gcs_link);
        }
    };
    // The ground station's heartbeat makes it a peer of the sim's GCS link.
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
    let mut ev = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(90);
    while find(&ev, "mission_resumed").is_none() && Instant::now() < deadline {
        let _ = sock.send_to(&hb, gcs_link);
        step(&mut gcs);
        drain(&comp, &mut ev);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    assert!(find(&ev, "mission_resumed").is_some(), "{:?}", names(&ev));
    // A second of vehicle time more: a checkpoint written after the resume.
    let until = Instant::now() + Duration::from_millis(200);
    while Instant::now() < until {
        step(&mut gcs);
    }
    drop(comp);
    assert!(
        std::path::Path::new(&state).exists(),
        "no checkpoint in {state}"
    );
    // 2 s of simulated time at --speed 5.
    let until = Instant::now() + Duration::from_millis(400);
    while Instant::now() < until {
        step(&mut gcs);
    }
    let comp = Proc::spawn("companion (restarted)", &comp_args);
    let mut ev = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while find(&ev, "rejoined").is_none() && Instant::now() < deadline {
        step(&mut gcs);
        drain(&comp, &mut ev);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
    }
    let r = find(&ev, "rejoined").unwrap_or_else(|| panic!("{:?}", names(&ev)));
    let after = r["after_s"].as_f64().expect("after_s");
    assert!(
        after <= 1.0,
        "rejoined {after} s after the first timestamp: {r}"
    );
    assert!(find(&ev, "monitoring").is_none(), "{:?}", names(&ev));
    // From the checkpoint, with the vehicle's LOCAL_POSITION_NED fused when one came through
    // the lossy proxy before the rejoin ("checkpoint_vehicle"), else coasted ("checkpoint").
    assert!(
        r["position"] == "checkpoint_vehicle" || r["position"] == "checkpoint",
        "{r} {:?}",
        names(&ev)
    );
    eprintln!(
        "restarted companion rejoined {after:.2} s after its first vehicle timestamp, from {}",
        r["position"]
    );
}

#[test]
fn an_autopilot_restarted_under_a_running_companion_is_synced_again_within_two_seconds() {
    let _serial = one_at_a_time();
    // Given `rcaapf sim` (udpin) and a udpout companion synced to it, when the sim is killed
    // and a new one starts on the same port (a new boot, its timestamps from 0), then the
    // companion, which the new vehicle does not know, is heard by it again, reports
    // vehicle_rebooted and has downloaded the mission and fence again within 2 s of
    // simulated time of it.
    reboot_under_companion(false);
}

#[test]
fn an_autopilot_restarted_under_a_udpin_companion_is_synced_again_within_two_seconds() {
    let _serial = one_at_a_time();
    // Given a udpin companion and `rcaapf sim` sending to it (udpout, from its onboard
    // link's source port), when the sim is killed and a new one starts, then the companion
    // takes the new boot's frames, reports vehicle_rebooted and is synced again within 2 s
    // of simulated time of it.
    reboot_under_companion(true);
}

fn reboot_under_companion(companion_udpin: bool) {
    reboot_under_companion_checked(companion_udpin);
    let side = if companion_udpin { "udpin" } else { "udpout" };
    common::record_reliability(
        &format!("restart_autopilot_{side}"),
        "restarts",
        1.0,
        "",
        &format!("an autopilot reboot under a {side} companion, in sync again within 2 s"),
        &format!("tests/link_process.rs::an_autopilot_restarted_under_a_{}companion_is_synced_again_within_two_seconds", if companion_udpin { "udpin_" } else { "running_" }),
    );
}

fn reboot_under_companion_checked(companion_udpin: bool) {
    let port = free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let (onboard, connect) = if companion_udpin {
        (format!("udpout:{addr}"), format!("udpin:{addr}"))
    } else {
        (format!("udpin:{addr}"), format!("udpout:{addr}"))
    };
    let sim_args = [
        "sim",
        "--speed",
        "5",
        "--gcs",
        "none",
        "--api",
        "none",
        "--onboard",
        &onboard,
        "--max-duration",
        "300",
    ];
    let sim = Proc::spawn("sim", &sim_args);
    let comp = Proc::spawn(
        "companion",
        &["companion", "--connect", &connect, "--no-recovery"],
    );
    wait_for_monitoring(&comp);
    // Let the first boot run a few seconds more, so the new boot's clock is behind.
    std::thread::sleep(Duration::from_secs(2));
    drop(sim);
    std::thread::sleep(Duration::from_millis(300));
    let mut sim = Proc::spawn("sim (restarted)", &sim_args);
    let mut ev = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let done = |ev: &[serde_json::Value]| {
        let i = ev.iter().position(|v| v["event"] == "vehicle_rebooted");
        i.is_some_and(|i| ev[i..].iter().any(|v| v["event"] == "fence_downloaded"))
    };
    while !done(&ev) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        drain(&comp, &mut ev);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
    }
    assert!(done(&ev), "{:?}\n{}", names(&ev), comp.stderr());
    let t = |name: &str| {
        let i = ev
            .iter()
            .position(|v| v["event"] == "vehicle_rebooted")
            .expect("seen");
        ev[i..].iter().find(|v| v["event"] == name).expect("seen")["t_s"]
            .as_f64()
            .expect("t_s")
    };
    let in_sync_s = t("fence_downloaded") - t("vehicle_rebooted");
    assert!(
        (0.0..=2.0).contains(&in_sync_s),
        "in sync {in_sync_s} s after the reboot: {:?}",
        names(&ev)
    );
    let rebooted = find(&ev, "vehicle_rebooted").expect("seen");
    assert!(
        rebooted["to_s"].as_f64() < rebooted["from_s"].as_f64(),
        "{rebooted}"
    );
    eprintln!("back in sync {in_sync_s:.2} s after the reboot");
}

#[test]
fn a_udpin_companion_repins_a_vehicle_restarted_on_another_source_port() {
    let _serial = one_at_a_time();
    // Given a udpin companion and `rcaapf sim` reaching it through a relay (so the vehicle's
    // source port is the relay's), when the sim and its relay are killed and a new sim starts
    // behind a new relay (a new boot from another source port, its clock not behind the
    // companion's by then), then the companion drops the new address's frames while the old
    // one has been silent under 3 s of wall time (REPIN_SILENCE), then pins it, reports
    // peer_changed and is synced again (mission and fence downloaded) within REPIN_SILENCE +
    // 3 s of wall time of the old vehicle's end; it logs the new address.
    let port = free_udp_port();
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("address");
    let relay = Proxy::start(addr, LinkImpairment::default(), 1);
    let sim_args = |to: SocketAddr| {
        [
            "sim".to_string(),
            "--speed".into(),
            "5".into(),
            "--gcs".into(),
            "none".into(),
            "--api".into(),
            "none".into(),
            "--onboard".into(),
            format!("udpout:{to}"),
            "--max-duration".into(),
            "300".into(),
        ]
    };
    let spawn_sim = |name: &'static str, to: SocketAddr| {
        let a = sim_args(to);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        Proc::spawn(name, &a)
    };
    let sim = spawn_sim("sim", relay.addr);
    let comp = Proc::spawn(
        "companion",
        &[
            "companion",
            "--connect",
            &format!("udpin:{addr}"),
            "--no-recovery",
        ],
    );
    wait_for_monitoring(&comp);
    std::thread::sleep(Duration::from_secs(2));
    drop(sim);
    let old_end = Instant::now();
    drop(relay);
    let relay = Proxy::start(addr, LinkImpairment::default(), 2);
    let mut sim = spawn_sim("sim (restarted)", relay.addr);
    let mut ev = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let done = |ev: &[serde_json::Value]| {
        let i = ev.iter().position(|v| v["event"] == "peer_changed");
        i.is_some_and(|i| ev[i..].iter().any(|v| v["event"] == "fence_downloaded"))
    };
    while !done(&ev) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
        drain(&comp, &mut ev);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
    }
    let wall_s = old_end.elapsed().as_secs_f64();
    assert!(done(&ev), "{:?}\n{}", names(&ev), comp.stderr());
    let silence_s = rcaapf::cli::companion::REPIN_SILENCE.as_secs_f64();
    assert!(
        (silence_s..=silence_s + 3.0).contains(&wall_s),
        "in sync {wall_s:.2} s of wall time after the old vehicle ended"
    );
    let new_peer = relay.upstream_from.to_string();
    assert!(
        comp.stderr().contains(&format!("vehicle at {new_peer}")),
        "{}",
        comp.stderr()
    );
    eprintln!(
        "re-pinned to {new_peer} and in sync {wall_s:.2} s of wall time after the old vehicle ended"
    );
    common::record_reliability(
        "restart_vehicle_new_port",
        "restarts",
        1.0,
        "",
        "a vehicle restarted on another source port under a udpin companion: re-pinned after the 3 s silence and in sync again within 3 s more",
        "tests/link_process.rs::a_udpin_companion_repins_a_vehicle_restarted_on_another_source_port",
    );
}
