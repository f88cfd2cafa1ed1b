//! The vehicle endpoint with MAVLink 2 signing on: everything it sends is signed (one link id
//! per link), and of what it receives only frames signed with its key, with a fresh
//! timestamp, are acted on; the rest is dropped and counted by cause.
mod common;

use mavlink::dialects::common::{self as c, MavMessage as M};
use rcaapf_mav::codec::{self, AnyMessage, IFLAG_SIGNED};
use rcaapf_mav::signing::{timestamp_from_unix_us, Accepted, Signing, SigningKey, SIGNATURE_LEN};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{VehicleEndpoint, SIM_EPOCH_UNIX_US};

fn key() -> SigningKey {
    SigningKey::from_passphrase("rcaapf-link-key")
}

fn vehicle(links: usize, signing: bool) -> (Simulation, VehicleEndpoint) {
    let sim = Simulation::new(common::config(vec![])).unwrap();
    let mut ep = VehicleEndpoint::new(links, &sim);
    if signing {
        ep.set_signing(key(), SIM_EPOCH_UNIX_US);
    }
    (sim, ep)
}

/// A ground station signing with `key` on link id 7, its clock at the vehicle's.
fn gcs(key: SigningKey, sim: &Simulation) -> Signing {
    let mut s = Signing::new(key, 7);
    s.set_clock(timestamp_from_unix_us(SIM_EPOCH_UNIX_US + sim.time().0));
    s
}

fn arm() -> M {
    M::COMMAND_LONG(c::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: c::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        ..Default::default()
    })
}

fn frame(m: M, seq: u8) -> Vec<u8> {
    codec::encode_v2(&AnyMessage::from(m), 255, 190, seq)
}

/// Runs the vehicle for `s` seconds; returns what it sent (link, bytes).
fn run(sim: &mut Simulation, ep: &mut VehicleEndpoint, s: f64) -> Vec<(Option<usize>, Vec<u8>)> {
    let end = sim.time().as_secs_f64() + s;
    let mut out = Vec::new();
    while sim.time().as_secs_f64() < end {
        sim.step();
        ep.poll(sim);
        while let Some(o) = ep.poll_transmit() {
            out.push((o.link, o.bytes));
        }
    }
    out
}

/// The COMMAND_ACK results for MAV_CMD_COMPONENT_ARM_DISARM in `sent`.
fn arm_acks(sent: &[(Option<usize>, Vec<u8>)]) -> usize {
    let mut n = 0;
    for (_, b) in sent {
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(b, &mut frames, &mut errors);
        n += frames
            .iter()
            .filter(|f| {
                matches!(&f.message, Ok(AnyMessage::Common(M::COMMAND_ACK(a)))
                    if a.command == c::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
            })
            .count();
    }
    n
}

#[test]
fn every_frame_sent_is_signed_per_link_and_verifies() {
    // Given a 3-link vehicle with signing on, when it runs, then every frame it sends is
    // signed, carries the link id of the one link it goes to, verifies with the key, and the
    // timestamps of each link strictly increase.
    let (mut sim, mut ep) = vehicle(3, true);
    let sent = run(&mut sim, &mut ep, 2.0);
    assert!(sent.len() > 100, "{}", sent.len());
    let mut last = [None::<u64>; 3];
    let mut checker = Signing::new(key(), 0);
    checker.set_clock(timestamp_from_unix_us(SIM_EPOCH_UNIX_US + sim.time().0));
    for (link, b) in &sent {
        let link = link.expect("one link per signed frame");
        assert_eq!(b[2], IFLAG_SIGNED);
        assert_eq!(b[b.len() - SIGNATURE_LEN] as usize, link);
        let mut t = [0u8; 8];
        t[..6].copy_from_slice(&b[b.len() - 12..b.len() - 6]);
        let t = u64::from_le_bytes(t);
        assert!(
            last[link].is_none_or(|l| t > l),
            "link {link}: {t} after {last:?}"
        );
        last[link] = Some(t);
        assert_eq!(checker.verify(b), Ok(Accepted::Signed));
    }
    // Without a key: nothing signed.
    let (mut sim, mut ep) = vehicle(3, false);
    let sent = run(&mut sim, &mut ep, 1.0);
    assert!(sent.iter().all(|(_, b)| b[2] == 0));
}

#[test]
fn unsigned_replayed_and_wrong_key_commands_are_refused_and_counted() {
    // Given a vehicle with signing on, when a probe set of ARM commands arrives (unsigned,
    // MAVLink 1, signed with another key, the signed flag with a zero signature, and a
    // correctly signed one sent twice), then only the first correctly signed one is
    // acknowledged, and each refusal is counted by cause.
    let (mut sim, mut ep) = vehicle(1, true);
    run(&mut sim, &mut ep, 0.5);
    let mut good = gcs(key(), &sim);
    let mut wrong = gcs(SigningKey::from_passphrase("not-the-key"), &sim);
    let unsigned = frame(arm(), 1);
    let v1 = codec::encode_v1(&arm(), 255, 190, 2);
    let mut other_key = frame(arm(), 3);
    wrong.sign(&mut other_key);
    let mut zero = frame(arm(), 4);
    zero[2] = IFLAG_SIGNED;
    let n = zero.len();
    let crc = codec::calculate_crc(&zero[1..n - 2], codec::crc_extra(76).unwrap());
    zero[n - 2..].copy_from_slice(&crc.to_le_bytes());
    zero.extend([0u8; SIGNATURE_LEN]);
    let mut signed = frame(arm(), 5);
    good.sign(&mut signed);
    for probe in [&unsigned, &v1, &other_key, &zero] {
        ep.handle_datagram(&mut sim, 0, probe);
    }
    let sent = run(&mut sim, &mut ep, 0.2);
    assert_eq!(arm_acks(&sent), 0, "no probe acknowledged");
    assert!(!sim.autopilot().armed());
    assert_eq!(
        (
            ep.stats.unsigned,
            ep.stats.bad_signature,
            ep.stats.frames_in
        ),
        (2, 2, 0)
    );
    ep.handle_datagram(&mut sim, 0, &signed);
    let sent = run(&mut sim, &mut ep, 0.2);
    assert_eq!(arm_acks(&sent), 1, "the signed command is acknowledged");
    // The same signed frame again, on the link it came from: a replay.
    ep.handle_datagram(&mut sim, 0, &signed);
    let sent = run(&mut sim, &mut ep, 0.2);
    assert_eq!(arm_acks(&sent), 0);
    assert_eq!(ep.stats.replayed, 1);
    // RADIO_STATUS, on the allow-list, passes unsigned.
    let radio = frame(M::RADIO_STATUS(c::RADIO_STATUS_DATA::default()), 6);
    ep.handle_datagram(&mut sim, 0, &radio);
    assert_eq!(ep.stats.frames_in, 2);
}

#[test]
fn signed_frames_are_forwarded_with_their_signature() {
    // Given a 2-link vehicle with signing on, when a ground station's signed HEARTBEAT comes
    // in on link 0, then link 1 gets it byte for byte (its signature intact).
    let (mut sim, mut ep) = vehicle(2, true);
    let mut g = gcs(key(), &sim);
    let mut hb = frame(M::HEARTBEAT(c::HEARTBEAT_DATA::default()), 9);
    g.sign(&mut hb);
    ep.handle_datagram(&mut sim, 0, &hb);
    let mut forwarded = Vec::new();
    while let Some(o) = ep.poll_transmit() {
        if o.skip == Some(0) {
            forwarded.push(o.bytes);
        }
    }
    assert_eq!(forwarded, vec![hb]);
}
