//! A udpin link of `rcaapf sim` under a flood, over loopback UDP: while 40 other senders send
//! 10 datagrams per second each (valid HEARTBEATs and garbage, in turn), and then while one
//! sends 20 datagrams per second packed with PARAM_REQUEST_LIST frames, the ground station
//! that connected first keeps at least 90 % of its ATTITUDE and HEARTBEAT rates, and the
//! mission it flies (the scripted ground station of `rcaapf fly`) ends landed at its goal.
//! Bounded in time; the sim is killed when the test ends.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use common::process::{free_udp_port, gcs_heartbeat, Proc};

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf::fly::{mission_goal, ScriptedGcs};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::runner::Simulation;

const SPEED: f64 = 4.0;
/// Measurement windows (wall seconds after the vehicle is first heard): quiet, flood,
/// amplified requests. The quiet one starts after the arming and the mode change (their
/// extra HEARTBEATs) and every one ends before the landing.
const QUIET: (f64, f64) = (3.0, 8.0);
const FLOOD: (f64, f64) = (8.5, 13.5);
const AMPLIFY: (f64, f64) = (14.5, 19.5);

/// One datagram of PARAM_REQUEST_LIST frames, as large as UDP takes.
fn amplifier_datagram() -> Vec<u8> {
    let req = M::PARAM_REQUEST_LIST(c::PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 0,
    });
    let mut d = Vec::new();
    let mut seq = 0u8;
    loop {
        let f = codec::encode_v2(&AnyMessage::from(req.clone()), 250, 190, seq);
        if d.len() + f.len() > 65_000 {
            return d;
        }
        d.extend_from_slice(&f);
        seq = seq.wrapping_add(1);
    }
}

#[derive(Default, Debug, Clone, Copy)]
struct Counts {
    attitude: u32,
    heartbeat: u32,
}

#[test]
fn a_flooded_udpin_link_keeps_the_ground_stations_telemetry_and_mission() {
    let port = free_udp_port();
    let link: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let scenario = common::scenario_path("no_fault");
    let mut sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--scenario",
            scenario.to_str().expect("utf-8"),
            "--speed",
            &SPEED.to_string(),
            "--gcs",
            &format!("udpin:{link}"),
            "--api",
            "none",
            "--onboard",
            "none",
            "--max-duration",
            "600",
        ],
    );
    let sim_cfg = Simulation::new(common::scenario("no_fault")).expect("config");
    let goal = mission_goal(&sim_cfg).expect("a mission goal");
    let mut gcs = ScriptedGcs::new(&sim_cfg);
    let sock = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
    sock.set_nonblocking(true).expect("nonblocking");
    let flooders: Vec<UdpSocket> = (0..40)
        .map(|_| UdpSocket::bind("127.0.0.1:0").expect("flood socket"))
        .collect();
    let amplifier = UdpSocket::bind("127.0.0.1:0").expect("amplifier socket");
    let amp = amplifier_datagram();
    let mut buf = vec![0u8; 65536];
    let mut heard_at: Option<Instant> = None;
    let mut windows = [Counts::default(); 3];
    let (mut flood_sent, mut amp_sent, mut hb_seq) = (0u64, 0u64, 0u8);
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    let mut last_ned: Option<(f32, f32)> = None;
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline && !gcs.finished() {
        if last_hb.elapsed() >= Duration::from_millis(250) {
            last_hb = Instant::now();
            let _ = sock.send_to(&gcs_heartbeat(255, hb_seq), link);
            hb_seq = hb_seq.wrapping_add(1);
        }
        let t = heard_at.map_or(-1.0, |h| h.elapsed().as_secs_f64());
        // The flood: 400 datagrams per second in all, evenly spread, valid and garbage.
        if t >= QUIET.1 && t < AMPLIFY.0 - 0.5 {
            let due = ((t - QUIET.1) * 400.0) as u64;
            while flood_sent < due {
                let k = (flood_sent % 40) as usize;
                let bytes = if (flood_sent / 40) % 2 == 0 {
                    gcs_heartbeat(100 + k as u8, flood_sent as u8)
                } else {
                    (0..64).map(|i| (i * 37 + k) as u8).collect()
                };
                let _ = flooders[k].send_to(&bytes, link);
                flood_sent += 1;
            }
        }
        if t >= AMPLIFY.0 - 0.5 && t < AMPLIFY.1 {
            let due = ((t - (AMPLIFY.0 - 0.5)) * 20.0) as u64;
            while amp_sent < due {
                let _ = amplifier.send_to(&amp, link);
                amp_sent += 1;
            }
        }
        let mut got = 0;
        while got < 512 {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                break;
            };
            got += 1;
            if from != link {
                continue;
            }
            let now = *heard_at.get_or_insert_with(Instant::now);
            let t = now.elapsed().as_secs_f64();
            gcs.handle_datagram(&buf[..n]);
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&buf[..n], &mut frames, &mut errors);
            for f in &frames {
                let w = [QUIET, FLOOD, AMPLIFY]
                    .iter()
                    .position(|(a, b)| t >= *a && t < *b);
                match &f.message {
                    Ok(AnyMessage::Common(M::ATTITUDE(_))) => {
                        if let Some(w) = w {
                            windows[w].attitude += 1;
                        }
                    }
                    Ok(AnyMessage::Common(M::HEARTBEAT(_))) if f.header.system_id == 1 => {
                        if let Some(w) = w {
                            windows[w].heartbeat += 1;
                        }
                    }
                    Ok(AnyMessage::Common(M::LOCAL_POSITION_NED(p))) => last_ned = Some((p.x, p.y)),
                    _ => {}
                }
            }
        }
        gcs.poll();
        while let Some(b) = gcs.poll_transmit() {
            let _ = sock.send_to(&b, link);
        }
        if got == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
        assert!(sim.running(), "sim exited: {}", sim.stderr());
    }
    let [quiet, flood, amplified] = windows;
    eprintln!(
        "quiet {quiet:?}, flood {flood:?} ({flood_sent} datagrams), amplified {amplified:?} \
         ({amp_sent} datagrams of {} bytes)",
        amp.len()
    );
    assert!(
        flood_sent >= 1500 && amp_sent >= 80,
        "{flood_sent} {amp_sent}"
    );
    assert!(quiet.attitude >= 200, "{quiet:?}");
    // (A count may be one short at a window's edge: the "- 1.0".)
    for (what, w) in [("flood", flood), ("amplified requests", amplified)] {
        assert!(
            f64::from(w.attitude) >= 0.9 * f64::from(quiet.attitude) - 1.0,
            "{what}: ATTITUDE {} of {} in 5 s",
            w.attitude,
            quiet.attitude
        );
        assert!(
            f64::from(w.heartbeat) >= 0.9 * f64::from(quiet.heartbeat) - 1.0,
            "{what}: HEARTBEAT {} of {} in 5 s",
            w.heartbeat,
            quiet.heartbeat
        );
    }
    assert!(gcs.finished(), "the mission did not end: {}", sim.stderr());
    let (x, y) = last_ned.expect("LOCAL_POSITION_NED");
    let d = ((f64::from(x) - goal.x).powi(2) + (f64::from(y) - goal.y).powi(2)).sqrt();
    assert!(d < 10.0, "landed {d:.1} m from the goal");
    let test =
        "tests/link_flood.rs::a_flooded_udpin_link_keeps_the_ground_stations_telemetry_and_mission";
    common::record_reliability(
        "flood_senders",
        "flood_rates",
        400.0,
        "datagrams/s",
        &format!(
            "40 other senders at 10 each on a udpin link, {flood_sent} datagrams; the ground station kept {} of {} ATTITUDE and {} of {} HEARTBEAT in 5 s",
            flood.attitude, quiet.attitude, flood.heartbeat, quiet.heartbeat
        ),
        test,
    );
    common::record_reliability(
        "flood_amplified",
        "amplification_held",
        20.0,
        "datagrams/s of PARAM_REQUEST_LIST",
        &format!(
            "{amp_sent} datagrams of {} bytes; the ground station kept {} of {} ATTITUDE and {} of {} HEARTBEAT in 5 s",
            amp.len(), amplified.attitude, quiet.attitude, amplified.heartbeat, quiet.heartbeat
        ),
        test,
    );
}
