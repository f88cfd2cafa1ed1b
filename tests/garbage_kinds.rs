//! Every kind of malformed datagram the frame codec tells apart, sent to the vehicle endpoint
//! and to the companion: each is dropped and counted by its kind (vehicle), neither panics, and
//! a valid request right after it is answered. Writes the kinds tried to
//! target/reliability/garbage_kinds.json (docs/reliability.md).

mod common;

use mavlink::dialects::common::{self as c, MavMessage as M};
use mavlink::Message;
use rcaapf::companion::{Companion, CompanionConfig};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{LinkStats, VehicleEndpoint};

fn param_read(seq: u8) -> Vec<u8> {
    codec::encode_v2(
        &M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "MPC_XY_P".into(),
        })
        .into(),
        255,
        190,
        seq,
    )
}

/// A kind of malformed datagram: its name, a datagram of it, the counter it must raise by one.
type Kind = (&'static str, Vec<u8>, fn(&LinkStats) -> u64);

fn kinds() -> Vec<Kind> {
    let good = param_read(0);
    let n = good.len();
    let mut bad_crc = good.clone();
    bad_crc[n - 1] ^= 0x55;
    let mut flagged = good.clone();
    flagged[2] = 0x02;
    codec::restamp_v2(&mut flagged, 0, c::MavMessage::extra_crc(20));
    // COMMAND_LONG (76) whose command is no MAV_CMD value: a valid frame, fields invalid.
    let mut cmd = vec![0u8; 33];
    cmd[28..30].copy_from_slice(&65_000u16.to_le_bytes());
    cmd[30] = 1;
    cmd[31] = 1;
    let invalid = codec::encode_v2_raw(76, &cmd, c::MavMessage::extra_crc(76), 255, 190, 0);
    vec![
        (
            "garbage (no frame start)",
            b"hello, vehicle\x00\x01".to_vec(),
            |s| s.garbage,
        ),
        ("truncated frame", good[..n / 2].to_vec(), |s| s.truncated),
        ("bad CRC", bad_crc, |s| s.bad_crc),
        (
            "unknown message id",
            codec::encode_v2_raw(9_999, &[1, 2, 3], 0, 255, 190, 0),
            |s| s.unknown_messages,
        ),
        ("invalid fields", invalid, |s| s.invalid_fields),
        ("unknown incompatibility flag", flagged, |s| {
            s.unknown_incompat_flags
        }),
    ]
}

#[test]
fn each_kind_of_malformed_datagram_is_dropped_counted_and_the_next_request_answered() {
    let (_, cfg) = rcaapf::scenario::load(None).unwrap();
    let mut sim = Simulation::new(cfg).unwrap();
    let mut ep = VehicleEndpoint::new(1, &sim);
    let answered = |ep: &mut VehicleEndpoint| {
        let mut n = 0;
        while let Some(out) = ep.poll_transmit() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&out.bytes, &mut frames, &mut errors);
            n += frames
                .iter()
                .filter(|f| matches!(f.message, Ok(AnyMessage::Common(M::PARAM_VALUE(_)))))
                .count();
        }
        n
    };
    let mut tried = Vec::new();
    for (k, (kind, bytes, counter)) in kinds().into_iter().enumerate() {
        answered(&mut ep);
        let before = ep.stats;
        ep.handle_datagram(&mut sim, 0, &bytes);
        assert_eq!(
            counter(&ep.stats),
            counter(&before) + 1,
            "{kind}: {:?}",
            ep.stats
        );
        assert_eq!(answered(&mut ep), 0, "{kind} was answered");
        ep.handle_datagram(&mut sim, 0, &param_read(k as u8 + 1));
        assert_eq!(
            answered(&mut ep),
            1,
            "the request after {kind} went unanswered"
        );
        tried.push(kind);
    }
    // The companion reads the same datagrams (and all of them at once) without panicking, and
    // still answers the vehicle's heartbeat with its own.
    let mut companion = Companion::new(CompanionConfig::default());
    let all: Vec<u8> = kinds().into_iter().flat_map(|(_, b, _)| b).collect();
    for (_, bytes, _) in kinds() {
        companion.handle_datagram(&bytes);
    }
    companion.handle_datagram(&all);
    companion.poll();
    assert!(
        companion.poll_transmit().is_some(),
        "the companion stopped sending"
    );
    common::write_reliability(
        "garbage_kinds",
        &serde_json::json!({
            "figure": "garbage_kinds",
            "value": tried.len(),
            "kinds": tried,
            "test": "tests/garbage_kinds.rs::each_kind_of_malformed_datagram_is_dropped_counted_and_the_next_request_answered",
        }),
    );
}
