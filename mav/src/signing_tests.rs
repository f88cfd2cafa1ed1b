use super::*;
use crate::codec::{decode_datagram, encode_v1, encode_v2};
use mavlink::dialects::common as c;

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// The key pymavlink 2.4.50 used: SHA-256 of "rcaapf test passphrase".
const KEY_HEX: &str = "565c548664f829f09206dff5c371383a0918c873292930047797e2ff9007b6ac";
/// pymavlink 2.4.50 (`MAVLink(srcSystem=1, srcComponent=1)`, `signing.link_id = 3`,
/// `signing.timestamp = 0x0123456789AB`): HEARTBEAT(type 2, autopilot 12, base_mode 0,
/// custom_mode 7, system_status 4) then COMMAND_LONG(1, 1, 400, 0, 1.0).
const PYMAVLINK_HEARTBEAT: &str =
    "fd09010000010100000007000000020c000403a48103ab89674523013a83424c34da";
const PYMAVLINK_COMMAND: &str = "fd2001000001014c00000000803f000000000000000000000000000000\
    00000000000000000090010101ec6d03ac8967452301a514a252c1ba";

/// `signed` without its signature block and signed flag, its CRC recomputed.
fn unsigned_of(signed: &[u8]) -> Vec<u8> {
    let mut f = signed[..signed.len() - SIGNATURE_LEN].to_vec();
    f[2] = 0;
    let id = u32::from(f[7]) | (u32::from(f[8]) << 8) | (u32::from(f[9]) << 16);
    let n = f.len();
    let crc = codec::calculate_crc(&f[1..n - 2], codec::crc_extra(id).unwrap());
    f[n - 2..].copy_from_slice(&crc.to_le_bytes());
    f
}

#[test]
fn signatures_match_pymavlink_byte_for_byte() {
    // Given pymavlink's signed HEARTBEAT and COMMAND_LONG (key, link id 3, timestamps
    // 0x0123456789AB and one more), when the same unsigned frames are signed here with the
    // same key, link id and clock, then the bytes are pymavlink's; and pymavlink's verify.
    let key = SigningKey::parse(KEY_HEX).unwrap();
    assert_eq!(key, SigningKey::from_passphrase("rcaapf test passphrase"));
    let mut signer = Signing::new(key.clone(), 3);
    signer.set_clock(0x0123_4567_89AB);
    let mut verifier = Signing::new(key, 0);
    verifier.set_clock(0x0123_4567_89AB);
    for hex in [PYMAVLINK_HEARTBEAT, PYMAVLINK_COMMAND] {
        let theirs = unhex(hex);
        let mut ours = unsigned_of(&theirs);
        assert!(signer.sign(&mut ours));
        assert_eq!(ours, theirs);
        assert_eq!(verifier.verify(&theirs), Ok(Accepted::Signed));
    }
    // The codec parses the signed frames with their signatures as part of the frame.
    let both = [unhex(PYMAVLINK_HEARTBEAT), unhex(PYMAVLINK_COMMAND)].concat();
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    decode_datagram(&both, &mut frames, &mut errors);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(frames[1].raw, unhex(PYMAVLINK_HEARTBEAT).len()..both.len());
}

fn command() -> c::MavMessage {
    c::MavMessage::COMMAND_LONG(c::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: c::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 0.0,
        param2: 21196.0,
        ..Default::default()
    })
}

fn pair() -> (Signing, Signing) {
    let key = SigningKey::from_passphrase("correct horse");
    let mut a = Signing::new(key.clone(), 1);
    let mut b = Signing::new(key, 0);
    a.set_clock(1_000_000);
    b.set_clock(1_000_000);
    (a, b)
}

#[test]
fn unsigned_replayed_wrong_key_and_forged_frames_are_refused() {
    let (mut gcs, mut vehicle) = pair();
    let unsigned = encode_v2(&command().into(), 255, 190, 0);
    assert_eq!(
        vehicle.verify(&unsigned),
        Err(VerifyError::Unsigned { message_id: 76 })
    );
    assert!(matches!(
        vehicle.verify(&encode_v1(&command(), 255, 190, 0)),
        Err(VerifyError::Unsigned { .. })
    ));
    let mut signed = unsigned.clone();
    assert!(gcs.sign(&mut signed));
    assert_eq!(vehicle.verify(&signed), Ok(Accepted::Signed));
    // The same frame again: a replay.
    assert!(matches!(
        vehicle.verify(&signed),
        Err(VerifyError::Replayed {
            last: 1_000_000,
            ..
        })
    ));
    // Signed with another key.
    let mut other = Signing::new(SigningKey::from_passphrase("wrong"), 1);
    other.set_clock(2_000_000);
    let mut forged = unsigned.clone();
    other.sign(&mut forged);
    assert_eq!(vehicle.verify(&forged), Err(VerifyError::BadSignature));
    // The signed flag with an all-zero signature block, and a signed frame with its
    // timestamp raised (the signature no longer covers it).
    let mut zero = unsigned_of(&signed);
    zero[2] = IFLAG_SIGNED;
    zero.extend([0u8; SIGNATURE_LEN]);
    assert_eq!(vehicle.verify(&zero), Err(VerifyError::BadSignature));
    let mut later = signed.clone();
    let n = later.len();
    later[n - 12] = later[n - 12].wrapping_add(5);
    assert_eq!(vehicle.verify(&later), Err(VerifyError::BadSignature));
    // A payload byte changed under a good signature block.
    let mut tampered = signed.clone();
    tampered[14] ^= 1;
    assert_eq!(vehicle.verify(&tampered), Err(VerifyError::BadSignature));
    // The next frame of the sender: fresh, accepted.
    let mut next = unsigned.clone();
    gcs.sign(&mut next);
    assert_eq!(vehicle.verify(&next), Ok(Accepted::Signed));
}

#[test]
fn the_replay_window_is_per_stream_and_bounded_ahead() {
    let (mut gcs, mut vehicle) = pair();
    // A frame far ahead of the local clock is refused; 60 s ahead is accepted.
    let mut far = Signing::new(SigningKey::from_passphrase("correct horse"), 2);
    far.set_clock(1_000_000 + AHEAD_MAX + 1);
    let mut f = encode_v2(&command().into(), 255, 190, 0);
    far.sign(&mut f);
    assert_eq!(
        vehicle.verify(&f),
        Err(VerifyError::TooFarAhead {
            timestamp: 1_000_000 + AHEAD_MAX + 1,
            local: 1_000_000
        })
    );
    // Without a clock of its own (never set), a side takes any fresh timestamp.
    let mut clockless = Signing::new(SigningKey::from_passphrase("correct horse"), 0);
    assert_eq!(clockless.verify(&f), Ok(Accepted::Signed));
    let mut edge = Signing::new(SigningKey::from_passphrase("correct horse"), 2);
    edge.set_clock(1_000_000 + AHEAD_MAX);
    let mut f = encode_v2(&command().into(), 255, 190, 0);
    edge.sign(&mut f);
    assert_eq!(vehicle.verify(&f), Ok(Accepted::Signed));
    // Each (link id, system, component) keeps its own last timestamp: a stream first heard
    // with a timestamp older than another stream's is accepted.
    let mut hb = encode_v2(
        &c::MavMessage::HEARTBEAT(Default::default()).into(),
        255,
        190,
        1,
    );
    gcs.sign(&mut hb);
    assert_eq!(vehicle.verify(&hb), Ok(Accepted::Signed));
    let mut comp = encode_v2(
        &c::MavMessage::HEARTBEAT(Default::default()).into(),
        1,
        197,
        0,
    );
    let mut companion = Signing::new(SigningKey::from_passphrase("correct horse"), 1);
    companion.set_clock(500);
    companion.sign(&mut comp);
    assert_eq!(vehicle.verify(&comp), Ok(Accepted::Signed));
}

#[test]
fn timestamps_strictly_increase_and_follow_the_clock() {
    let (mut a, _) = pair();
    let ts = |f: &[u8]| {
        let mut t = [0u8; 8];
        t[..6].copy_from_slice(&f[f.len() - 12..f.len() - 6]);
        u64::from_le_bytes(t)
    };
    let hb: crate::codec::AnyMessage = c::MavMessage::HEARTBEAT(Default::default()).into();
    let mut got = Vec::new();
    for k in 0..3 {
        let mut f = encode_v2(&hb, 1, 1, k);
        assert!(a.sign(&mut f));
        got.push(ts(&f));
    }
    a.set_clock(5); // back in time: ignored
    a.set_clock(2_000_000);
    let mut f = encode_v2(&hb, 1, 1, 3);
    a.sign(&mut f);
    got.push(ts(&f));
    assert_eq!(got, vec![1_000_000, 1_000_001, 1_000_002, 2_000_000]);
    // Frames that cannot be signed are left alone.
    let mut signed = f.clone();
    assert!(!a.sign(&mut signed) && signed == f, "already signed");
    let mut v1 = encode_v1(&command(), 1, 1, 0);
    let before = v1.clone();
    assert!(!a.sign(&mut v1) && v1 == before);
    assert_eq!(
        timestamp_from_unix_us(SIGNING_EPOCH_UNIX_S * 1_000_000 + 1_000),
        100
    );
}

#[test]
fn radio_status_alone_passes_unsigned() {
    let (_, mut vehicle) = pair();
    let radio = c::MavMessage::RADIO_STATUS(c::RADIO_STATUS_DATA::default());
    assert_eq!(
        vehicle.verify(&encode_v2(&radio.into(), 51, 68, 0)),
        Ok(Accepted::AllowedUnsigned)
    );
    assert!(vehicle.verify(b"\xFD").is_err());
    assert!(vehicle.verify(&[]).is_err());
}

#[test]
fn key_files_hold_hex_or_a_passphrase() {
    let hex = SigningKey::parse(&format!("  {}\nignored\n", KEY_HEX.to_uppercase())).unwrap();
    assert_eq!(hex.0.to_vec(), unhex(KEY_HEX));
    // MAVProxy's passphrase_to_key: SHA-256 of the ASCII passphrase.
    assert_eq!(
        SigningKey::parse("rcaapf test passphrase\n").unwrap(),
        SigningKey(unhex(KEY_HEX).try_into().unwrap())
    );
    // 63 hex characters: a passphrase, not a key.
    assert_eq!(
        SigningKey::parse(&KEY_HEX[..63]).unwrap(),
        SigningKey::from_passphrase(&KEY_HEX[..63])
    );
    assert_eq!(SigningKey::parse(" \n"), Err(KeyError::Empty));
    assert_eq!(SigningKey::parse(""), Err(KeyError::Empty));
    assert_eq!(
        SigningKey::parse("clé"),
        Err(KeyError::NotAscii { index: 2 })
    );
    assert_eq!(format!("{hex:?}"), "SigningKey(..)");
}
