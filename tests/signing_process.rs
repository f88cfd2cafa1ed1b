//! MAVLink 2 signing across processes on the loopback: `rcaapf sim --signing-key` refuses a
//! probe set of unsigned, replayed and wrongly signed commands and answers a signed one; a
//! signed `rcaapf companion` syncs with it, one with another key does not; `rcaapf fly
//! --signing-key` flies as without. Every wait is bounded; processes are killed when a test
//! ends.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use common::process::{free_udp_port, gcs_heartbeat, EventLog, Proc};
use common::scratch_dir;

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf_mav::codec::{self, AnyMessage, IFLAG_SIGNED};
use rcaapf_mav::signing::{timestamp_from_unix_us, Signing, SigningKey, SIGNATURE_LEN};
use rcaapf_sim::vehicle::endpoint::SIM_EPOCH_UNIX_US;

const PASSPHRASE: &str = "rcaapf-test-link-key";

fn key_file(dir: &std::path::Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, format!("{text}\n")).expect("key file");
    p
}

/// A ground station signer (link id 5) on the vehicle's signing clock at simulated time 0.
fn signer(passphrase: &str) -> Signing {
    let mut s = Signing::new(SigningKey::from_passphrase(passphrase), 5);
    s.set_clock(timestamp_from_unix_us(SIM_EPOCH_UNIX_US));
    s
}

fn frame(m: M, seq: u8) -> Vec<u8> {
    codec::encode_v2(&AnyMessage::from(m), 255, 190, seq)
}

/// MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION: harmless, and answered with a COMMAND_ACK
/// when taken.
fn request(seq: u8) -> Vec<u8> {
    frame(
        M::COMMAND_LONG(c::COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: c::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            ..Default::default()
        }),
        seq,
    )
}

/// Reads `sock` for `wait`: (COMMAND_ACKs, frames, frames not signed with `checker`'s key).
fn listen(sock: &UdpSocket, checker: &mut Signing, wait: Duration) -> (usize, usize, usize) {
    let mut buf = vec![0u8; 65536];
    let (mut acks, mut frames_n, mut unsigned) = (0, 0, 0);
    let end = Instant::now() + wait;
    while Instant::now() < end {
        let Ok((n, _)) = sock.recv_from(&mut buf) else {
            continue;
        };
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&buf[..n], &mut frames, &mut errors);
        for f in &frames {
            frames_n += 1;
            let raw = &buf[f.raw.clone()];
            if raw[2] != IFLAG_SIGNED {
                unsigned += 1;
            }
            // The vehicle's own frames verify with the key (a fresh timestamp each).
            if checker.verify(raw).is_err() {
                unsigned += 1;
            }
            if matches!(&f.message, Ok(AnyMessage::Common(M::COMMAND_ACK(a)))
                if a.command == c::MavCmd::MAV_CMD_REQUEST_MESSAGE)
            {
                acks += 1;
            }
        }
    }
    (acks, frames_n, unsigned)
}

#[test]
fn signed_sim_refuses_unsigned_replayed_and_wrong_key_commands() {
    let dir = scratch_dir("signing-proc");
    let key = key_file(&dir, "link.key", PASSPHRASE);
    let port = free_udp_port();
    let vehicle: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let sim = Proc::spawn(
        "sim",
        &[
            "sim",
            "--speed",
            "5",
            "--gcs",
            &format!("udpin:{vehicle}"),
            "--api",
            "none",
            "--onboard",
            "none",
            "--signing-key",
            key.to_str().expect("utf-8"),
            "--max-duration",
            "40",
        ],
    );
    let sock = UdpSocket::bind("127.0.0.1:0").expect("socket");
    sock.set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let mut good = signer(PASSPHRASE);
    let mut checker = Signing::new(SigningKey::from_passphrase(PASSPHRASE), 0);
    checker.set_clock(timestamp_from_unix_us(SIM_EPOCH_UNIX_US + 3_600_000_000));
    // An unsigned HEARTBEAT makes no peer: nothing comes back.
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut heard = 0;
    while Instant::now() < deadline && heard == 0 {
        let _ = sock.send_to(&gcs_heartbeat(255, 0), vehicle);
        heard = listen(&sock, &mut checker, Duration::from_millis(200)).1;
    }
    assert_eq!(heard, 0, "an unsigned sender became a peer");
    // A signed one does.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seq = 1u8;
    while Instant::now() < deadline && heard == 0 {
        let mut hb = gcs_heartbeat(255, seq);
        good.sign(&mut hb);
        seq += 1;
        let _ = sock.send_to(&hb, vehicle);
        heard = listen(&sock, &mut checker, Duration::from_millis(200)).1;
    }
    assert!(
        heard > 0,
        "no telemetry for a signed sender: {}",
        sim.stderr()
    );
    // The probe set: unsigned, MAVLink 1, another key, the signed flag with a zero signature
    // block, and (after a correctly signed one) that signed frame again.
    let mut wrong = signer("another-key");
    let mut other_key = request(20);
    wrong.sign(&mut other_key);
    let mut zero = request(21);
    zero[2] = IFLAG_SIGNED;
    let n = zero.len();
    let crc = codec::calculate_crc(&zero[1..n - 2], codec::crc_extra(76).expect("known"));
    zero[n - 2..].copy_from_slice(&crc.to_le_bytes());
    zero.extend([0u8; SIGNATURE_LEN]);
    let v1 = codec::encode_v1(
        &M::COMMAND_LONG(c::COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: c::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            ..Default::default()
        }),
        255,
        190,
        22,
    );
    let probes = [request(19), v1, other_key, zero];
    for p in &probes {
        sock.send_to(p, vehicle).expect("send");
    }
    let (acks, frames_n, bad) = listen(&sock, &mut checker, Duration::from_millis(1500));
    assert_eq!(acks, 0, "a probe was acknowledged");
    assert!(frames_n > 20, "telemetry kept flowing: {frames_n}");
    assert_eq!(bad, 0, "every frame of the vehicle is signed with the key");
    let mut signed = request(23);
    good.sign(&mut signed);
    sock.send_to(&signed, vehicle).expect("send");
    let (acks, ..) = listen(&sock, &mut checker, Duration::from_millis(1500));
    assert_eq!(acks, 1, "the signed request is acknowledged once");
    sock.send_to(&signed, vehicle).expect("send");
    let (acks, ..) = listen(&sock, &mut checker, Duration::from_millis(1500));
    assert_eq!(acks, 0, "the replayed request is refused");
    // 0 of the 5 probes accepted; the counters say why (printed when the run ends at 40 s).
    let mut sim = sim;
    let end = Instant::now() + Duration::from_secs(15);
    while sim.running() && Instant::now() < end {
        let _ = listen(&sock, &mut checker, Duration::from_millis(100));
    }
    let err = sim.stderr();
    let count = |what: &str| -> u64 {
        let at = err
            .find(&format!("{what} "))
            .unwrap_or_else(|| panic!("no {what} in {err}"));
        err[at + what.len() + 1..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|d| d.parse().ok())
            .unwrap_or_else(|| panic!("no count after {what} in {err}"))
    };
    assert!(count("unsigned") >= 3, "{err}"); // heartbeats, the unsigned and v1 probes
    assert_eq!(count("bad signature"), 2, "{err}");
    assert_eq!(count("replayed"), 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rcaapf companion` (udpout) against `rcaapf sim` (onboard udpin), both with `key`; the
/// companion's events after at most `wait`.
fn companion_events(sim_key: &str, comp_key: &str, wait: Duration) -> Vec<String> {
    let dir = scratch_dir("signing-companion");
    let sim_key = key_file(&dir, &format!("sim-{}.key", sim_key.len()), sim_key);
    let comp_key = key_file(&dir, &format!("comp-{}.key", comp_key.len()), comp_key);
    let vehicle = format!("127.0.0.1:{}", free_udp_port());
    let mut comp = Proc::spawn(
        "companion",
        &[
            "companion",
            "--connect",
            &format!("udpout:{vehicle}"),
            "--signing-key",
            comp_key.to_str().expect("utf-8"),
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
            "--signing-key",
            sim_key.to_str().expect("utf-8"),
            "--max-duration",
            "300",
        ],
    );
    let deadline = Instant::now() + wait;
    let mut ev = EventLog::default();
    while Instant::now() < deadline && ev.get("monitoring").is_none() {
        std::thread::sleep(Duration::from_millis(50));
        ev.drain(&comp);
        assert!(sim.running(), "sim exited: {}", sim.stderr());
        assert!(comp.running(), "companion exited: {}", comp.stderr());
    }
    ev.names()
}

#[test]
fn a_signed_companion_syncs_and_one_with_another_key_is_ignored() {
    let names = companion_events(PASSPHRASE, PASSPHRASE, Duration::from_secs(30));
    for e in [
        "connected",
        "mission_downloaded",
        "fence_downloaded",
        "monitoring",
    ] {
        assert!(names.iter().any(|n| n == e), "no {e}: {names:?}");
    }
    // Another key: the vehicle never answers it, the companion never connects.
    let names = companion_events(PASSPHRASE, "not-the-key", Duration::from_secs(4));
    assert!(!names.iter().any(|n| n == "connected"), "{names:?}");
}

#[test]
fn a_signed_fly_flies_as_an_unsigned_one() {
    // The in-process flight with every link signed: the same flight, bit for bit (the truth
    // CSV), as without signing.
    let dir = scratch_dir("signing-fly");
    let key = key_file(&dir, "fly.key", PASSPHRASE);
    let run = |signed: bool| {
        let out = dir.join(if signed { "signed" } else { "plain" });
        let mut args = vec![
            "fly".to_string(),
            "--out".into(),
            out.to_str().expect("utf-8").into(),
        ];
        if signed {
            args.extend(["--signing-key".into(), key.to_str().expect("utf-8").into()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, stdout, stderr) = common::rcaapf(&args);
        assert_eq!(code, 0, "{stdout}\n{stderr}");
        assert!(stdout.contains("reached goal              yes"), "{stdout}");
        std::fs::read(out.join("truth.csv")).expect("truth.csv")
    };
    assert_eq!(run(true), run(false));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unusable_key_file_exits_2_naming_the_flag_and_the_file() {
    let dir = scratch_dir("signing-bad-key");
    let empty = key_file(&dir, "empty.key", "");
    let missing = dir.join("missing.key");
    for (cmd, path) in [("sim", &missing), ("companion", &empty), ("fly", &missing)] {
        let path = path.to_str().expect("utf-8");
        let out = dir.join("out");
        let mut args = vec![cmd, "--signing-key", path];
        if cmd == "fly" {
            args.extend(["--out", out.to_str().expect("utf-8")]);
        }
        let (code, _, stderr) = common::rcaapf(&args);
        assert_eq!(code, 2, "{cmd}: {stderr}");
        assert!(
            stderr.contains("--signing-key") && stderr.contains(path),
            "{cmd}: {stderr}"
        );
    }
    // --signing-epoch alone is refused by the argument parser.
    let (code, _, stderr) = common::rcaapf(&["sim", "--signing-epoch", "1"]);
    assert_eq!(code, 2, "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
