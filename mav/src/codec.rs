//! MAVLink framing: datagrams -> frames -> messages of the common dialect or the project
//! dialect, and messages -> MAVLink 2 frames. Malformed input (garbage, bad CRC, truncated
//! frames, unknown ids, unknown incompatibility flags) becomes a counted [`DecodeError`],
//! never a panic.
//!
//! A MAVLink 2 frame with `MAVLINK_IFLAG_SIGNED` (0x01) is parsed with its 13-byte signature
//! stepped over, unchecked here: [`crate::signing`] checks it (on the frame's `raw` bytes)
//! where signing is on. A frame with any other incompatibility flag set cannot be understood
//! (the specification: drop it) and is dropped as [`DecodeError::UnknownIncompatFlags`].

use mavlink::dialects::common;
use mavlink_core::{MavlinkVersion, Message};

use crate::dialect;

/// A message of either dialect. Not boxed: a decoded message lives on the stack of the visitor
/// that reads it, and a box would be an allocation per frame on the hot path.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum AnyMessage {
    Common(common::MavMessage),
    Rcaapf(dialect::MavMessage),
}

impl AnyMessage {
    pub fn message_id(&self) -> u32 {
        match self {
            AnyMessage::Common(m) => m.message_id(),
            AnyMessage::Rcaapf(m) => m.message_id(),
        }
    }

    /// The (system, component) the message is addressed to, 0 where it has no such field
    /// (PX4's `forward_message` reads them the same way).
    pub fn target(&self) -> (u8, u8) {
        let (s, c) = match self {
            AnyMessage::Common(m) => (m.target_system_id(), m.target_component_id()),
            AnyMessage::Rcaapf(m) => (m.target_system_id(), m.target_component_id()),
        };
        (s.unwrap_or(0), c.unwrap_or(0))
    }
}

impl From<common::MavMessage> for AnyMessage {
    fn from(m: common::MavMessage) -> Self {
        AnyMessage::Common(m)
    }
}

impl From<dialect::MavMessage> for AnyMessage {
    fn from(m: dialect::MavMessage) -> Self {
        AnyMessage::Rcaapf(m)
    }
}

/// Sender and framing of a received message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeader {
    pub version: u8,
    pub sequence: u8,
    pub system_id: u8,
    pub component_id: u8,
    pub message_id: u32,
}

/// A decoded frame: the header, the raw payload (zero-extended by the parser as needed) and
/// the message when its id is known and its fields valid.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub header: FrameHeader,
    pub payload: Vec<u8>,
    pub message: Result<AnyMessage, DecodeError>,
    /// Where the whole frame (magic byte to CRC, and the signature if any) sat in the
    /// datagram it was decoded from: a router forwards those bytes as they came.
    pub raw: std::ops::Range<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// Bytes that are not the start of a frame (skipped).
    Garbage,
    /// The datagram ended inside a frame.
    Truncated,
    BadCrc,
    UnknownMessage(u32),
    /// Known id, invalid fields (e.g. an enum value out of range).
    InvalidFields(u32),
    /// A MAVLink 2 frame with incompatibility flags other than `MAVLINK_IFLAG_SIGNED` (the
    /// flags byte): skipped as framed.
    UnknownIncompatFlags(u8),
}

/// `MAVLINK_IFLAG_SIGNED`: the one incompatibility flag this codec understands.
pub const IFLAG_SIGNED: u8 = 0x01;

/// Which dialect knows message `id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Known {
    Common,
    Project,
}

/// The dialect that knows `id` and the message's CRC_EXTRA (None: unknown id).
fn lookup(id: u32) -> Option<(Known, u8)> {
    if dialect::MavMessage::default_message_from_id(id).is_some() {
        return Some((Known::Project, dialect::MavMessage::extra_crc(id)));
    }
    // `extra_crc` is 0 for an unknown id (and for a known message or two): only then does the
    // id need the dialect's table to tell.
    let extra = common::MavMessage::extra_crc(id);
    (extra != 0 || common::MavMessage::default_message_from_id(id).is_some())
        .then_some((Known::Common, extra))
}

/// The CRC_EXTRA of message `id` in the common or project dialect (None: unknown id).
pub fn crc_extra(id: u32) -> Option<u8> {
    lookup(id).map(|(_, extra)| extra)
}

/// Parses the payload of a message of a known id (`known` from [`lookup`]).
fn parse(
    known: Known,
    version: MavlinkVersion,
    id: u32,
    payload: &[u8],
) -> Result<AnyMessage, DecodeError> {
    if known == Known::Project {
        return dialect::MavMessage::parse(version, id, payload)
            .map(AnyMessage::Rcaapf)
            .map_err(|_| DecodeError::InvalidFields(id));
    }
    common::MavMessage::parse(version, id, payload)
        .map(AnyMessage::Common)
        .map_err(|_| DecodeError::InvalidFields(id))
}

/// MAVLink's checksum (CRC-16/MCRF4XX: polynomial 0x1021 reflected as 0x8408, initial value
/// 0xFFFF, no final XOR; `crc_accumulate` of the MAVLink C library) over `data` and then the
/// message's `extra_crc` byte. Same value as `mavlink_core::calculate_crc` (tested), computed
/// eight bytes at a time with sliced tables ("slicing-by-8", Kounavis and Berry, Intel 2005):
/// the byte-wise table walk was 8 % of a full in-process mission. The last 0..7 bytes go four
/// at a time, then one at a time.
pub fn calculate_crc(data: &[u8], extra_crc: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    let mut chunks = data.chunks_exact(8);
    for c in &mut chunks {
        let lo = crc ^ u16::from_le_bytes([c[0], c[1]]);
        crc = CRC_TABLES[7][(lo & 0xFF) as usize]
            ^ CRC_TABLES[6][(lo >> 8) as usize]
            ^ CRC_TABLES[5][c[2] as usize]
            ^ CRC_TABLES[4][c[3] as usize]
            ^ CRC_TABLES[3][c[4] as usize]
            ^ CRC_TABLES[2][c[5] as usize]
            ^ CRC_TABLES[1][c[6] as usize]
            ^ CRC_TABLES[0][c[7] as usize];
    }
    let mut rest = chunks.remainder();
    if let [b0, b1, b2, b3, tail @ ..] = rest {
        // Four bytes at once with the same tables ("slicing-by-4").
        let lo = crc ^ u16::from_le_bytes([*b0, *b1]);
        crc = CRC_TABLES[3][(lo & 0xFF) as usize]
            ^ CRC_TABLES[2][(lo >> 8) as usize]
            ^ CRC_TABLES[1][*b2 as usize]
            ^ CRC_TABLES[0][*b3 as usize];
        rest = tail;
    }
    for &b in rest {
        crc = crc_byte(crc, b);
    }
    crc_byte(crc, extra_crc)
}

/// One byte through the CRC register (`crc_accumulate`).
fn crc_byte(crc: u16, b: u8) -> u16 {
    (crc >> 8) ^ CRC_TABLES[0][((crc ^ u16::from(b)) & 0xFF) as usize]
}

/// `CRC_TABLES[0][b]`: the CRC register after shifting byte `b` through it from zero;
/// `CRC_TABLES[k][b]`: the same followed by `k` zero bytes.
static CRC_TABLES: [[u16; 256]; 8] = crc_tables();

const fn crc_tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x8408
            } else {
                c >> 1
            };
            bit += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
}

/// Splits a datagram into frames. Valid frames with unknown ids or invalid fields are returned
/// with an error in `message` (their header is still useful); garbage, truncation and CRC
/// failures are returned in `errors`.
pub fn decode_datagram(bytes: &[u8], frames: &mut Vec<Frame>, errors: &mut Vec<DecodeError>) {
    decode_datagram_where(bytes, |_| true, frames, errors);
}

/// [`decode_datagram`] for a client that reads only some messages: frames whose id `wanted`
/// refuses are stepped over as framed (by their length byte), without checking their CRC or
/// parsing them, as a receiver that drops them unread would. Every frame it keeps is checked
/// and parsed exactly as [`decode_datagram`] does.
pub fn decode_datagram_where(
    bytes: &[u8],
    wanted: impl Fn(u32) -> bool,
    frames: &mut Vec<Frame>,
    errors: &mut Vec<DecodeError>,
) {
    visit_frames_where(
        bytes,
        wanted,
        |header, raw, payload, message| {
            frames.push(Frame {
                header,
                payload: payload.to_vec(),
                message,
                raw,
            })
        },
        |e| errors.push(e),
    );
}

/// [`decode_datagram_where`] without the lists: each kept frame goes to `on_frame` (its
/// header, its payload as received and its message, or the reason it has none) and each
/// error to `on_error`, in the order of the datagram, as they are found. For a client that
/// acts on the messages and keeps no frame: no payload copy, no list to grow per datagram
/// (the companion's reading of the vehicle's streams). Same checks, same parse, same order as
/// [`decode_datagram_where`] (both are built on one walk of the datagram).
pub fn visit_datagram_where(
    bytes: &[u8],
    wanted: impl Fn(u32) -> bool,
    mut on_frame: impl FnMut(FrameHeader, &[u8], Result<AnyMessage, DecodeError>),
    on_error: impl FnMut(DecodeError),
) {
    visit_frames_where(
        bytes,
        wanted,
        |header, _, payload, message| on_frame(header, payload, message),
        on_error,
    );
}

/// [`visit_datagram_where`] that also gives `on_frame` where the whole frame sat in `bytes`
/// (magic byte to CRC, and the signature if any).
#[inline]
fn visit_frames_where(
    bytes: &[u8],
    wanted: impl Fn(u32) -> bool,
    mut on_frame: impl FnMut(
        FrameHeader,
        std::ops::Range<usize>,
        &[u8],
        Result<AnyMessage, DecodeError>,
    ),
    mut on_error: impl FnMut(DecodeError),
) {
    let mut i = 0;
    let mut in_garbage = false;
    while i < bytes.len() {
        let b = &bytes[i..];
        let (version, header_len, len, msgid, sig_len, incompat) = match b[0] {
            0xFD if b.len() >= 10 => {
                let len = b[1] as usize;
                let sig = if b[2] & IFLAG_SIGNED != 0 { 13 } else { 0 };
                (
                    2u8,
                    10usize,
                    len,
                    u32::from(b[7]) | (u32::from(b[8]) << 8) | (u32::from(b[9]) << 16),
                    sig,
                    b[2],
                )
            }
            0xFE if b.len() >= 6 => (1u8, 6usize, b[1] as usize, u32::from(b[5]), 0, 0),
            0xFD | 0xFE => {
                on_error(DecodeError::Truncated);
                return;
            }
            _ => {
                if !in_garbage {
                    on_error(DecodeError::Garbage);
                    in_garbage = true;
                }
                i += 1;
                continue;
            }
        };
        in_garbage = false;
        let total = header_len + len + 2 + sig_len;
        if b.len() < total {
            on_error(DecodeError::Truncated);
            return;
        }
        if incompat & !IFLAG_SIGNED != 0 {
            // Unknown incompatibility flag: the frame's meaning is not known; skip it as
            // framed (its CRC may not even cover the same bytes).
            on_error(DecodeError::UnknownIncompatFlags(incompat));
            i += total;
            continue;
        }
        if !wanted(msgid) {
            i += total;
            continue;
        }
        let Some((known, extra)) = lookup(msgid) else {
            // Unknown message: its CRC cannot be checked; skip the frame as framed.
            on_error(DecodeError::UnknownMessage(msgid));
            i += total;
            continue;
        };
        let crc = calculate_crc(&b[1..header_len + len], extra);
        let got = u16::from_le_bytes([b[header_len + len], b[header_len + len + 1]]);
        if crc != got {
            on_error(DecodeError::BadCrc);
            i += 1; // resynchronise on the next magic byte
            continue;
        }
        let (seq, sys, comp) = if version == 2 {
            (b[4], b[5], b[6])
        } else {
            (b[2], b[3], b[4])
        };
        let payload = &b[header_len..header_len + len];
        let mv = if version == 2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        let message = parse(known, mv, msgid, payload);
        on_frame(
            FrameHeader {
                version,
                sequence: seq,
                system_id: sys,
                component_id: comp,
                message_id: msgid,
            },
            i..i + total,
            payload,
            message,
        );
        i += total;
    }
}

/// Serialises `msg` as a MAVLink 2 frame from `system_id`/`component_id` with `sequence`.
pub fn encode_v2(msg: &AnyMessage, system_id: u8, component_id: u8, sequence: u8) -> Vec<u8> {
    let mut out = Vec::new();
    encode_v2_into(msg, system_id, component_id, sequence, &mut out);
    out
}

/// [`encode_v2`] into `out` (cleared first; the same bytes): a sender that recycles its
/// frame buffers allocates none per frame.
pub fn encode_v2_into(
    msg: &AnyMessage,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    out: &mut Vec<u8>,
) {
    let mut frame = [0u8; V2_FRAME_MAX];
    encode_v2_with(msg, system_id, component_id, sequence, &mut frame, out);
}

/// Longest MAVLink 2 frame without a signature (header, 255-byte payload, CRC).
pub const V2_FRAME_MAX: usize = V2_HEADER_LEN + 255 + 2;

/// [`encode_v2_into`] building the frame in `frame`, a scratch buffer kept by the caller
/// (the same bytes whatever it holds: `ser` writes every payload byte up to the length it
/// returns, and only those, the header and the CRC are read), so that a sender of many
/// frames does not zero a new one for each.
pub fn encode_v2_with(
    msg: &AnyMessage,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    frame: &mut [u8; V2_FRAME_MAX],
    out: &mut Vec<u8>,
) {
    // The frame is built in place: `ser` writes the payload right after the header.
    let payload = &mut frame[V2_HEADER_LEN..V2_HEADER_LEN + 255];
    let (len, id, extra) = match msg {
        AnyMessage::Common(m) => (
            m.ser(MavlinkVersion::V2, payload),
            m.message_id(),
            common::MavMessage::extra_crc(m.message_id()),
        ),
        AnyMessage::Rcaapf(m) => (
            m.ser(MavlinkVersion::V2, payload),
            m.message_id(),
            dialect::MavMessage::extra_crc(m.message_id()),
        ),
    };
    // `ser` has already trimmed the trailing zeros (MAVLink 2 payload truncation);
    // `finish_v2` trims as `encode_v2_raw_into` does, which changes nothing then.
    finish_v2(
        frame,
        len,
        id,
        extra,
        system_id,
        component_id,
        sequence,
        out,
    );
}

/// Length of a MAVLink 2 header (magic to message id).
const V2_HEADER_LEN: usize = 10;

/// Completes a MAVLink 2 frame whose payload (`len` bytes) is in `frame` after the header:
/// trims the payload's trailing zeros (keeping one byte), writes the header and the CRC, and
/// copies the frame to `out` (cleared first).
#[allow(clippy::too_many_arguments)]
fn finish_v2(
    frame: &mut [u8; V2_FRAME_MAX],
    len: usize,
    message_id: u32,
    extra_crc: u8,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    out: &mut Vec<u8>,
) {
    let mut len = len.min(255);
    while len > 1 && frame[V2_HEADER_LEN + len - 1] == 0 {
        len -= 1;
    }
    let id = message_id;
    frame[..V2_HEADER_LEN].copy_from_slice(&[
        0xFD,
        len as u8,
        0,
        0,
        sequence,
        system_id,
        component_id,
        (id & 0xFF) as u8,
        ((id >> 8) & 0xFF) as u8,
        ((id >> 16) & 0xFF) as u8,
    ]);
    let end = V2_HEADER_LEN + len;
    let crc = calculate_crc(&frame[1..end], extra_crc);
    frame[end..end + 2].copy_from_slice(&crc.to_le_bytes());
    out.clear();
    out.extend_from_slice(&frame[..end + 2]);
}

/// A MAVLink 2 frame around a raw payload (for fields the dialect's enums cannot hold, such
/// as the command id of an unknown command being acknowledged). Trailing zeros are trimmed.
pub fn encode_v2_raw(
    message_id: u32,
    payload: &[u8],
    extra_crc: u8,
    system_id: u8,
    component_id: u8,
    sequence: u8,
) -> Vec<u8> {
    let mut out = Vec::new();
    encode_v2_raw_into(
        message_id,
        payload,
        extra_crc,
        system_id,
        component_id,
        sequence,
        &mut out,
    );
    out
}

/// [`encode_v2_raw`] into `out` (cleared first; the same bytes).
pub fn encode_v2_raw_into(
    message_id: u32,
    payload: &[u8],
    extra_crc: u8,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    out: &mut Vec<u8>,
) {
    let len = payload.len().min(255);
    let mut frame = [0u8; V2_FRAME_MAX];
    frame[V2_HEADER_LEN..V2_HEADER_LEN + len].copy_from_slice(&payload[..len]);
    finish_v2(
        &mut frame,
        len,
        message_id,
        extra_crc,
        system_id,
        component_id,
        sequence,
        out,
    );
}

/// Gives an unsigned MAVLink 2 frame of [`encode_v2`] another sequence number and the CRC
/// that goes with it (`extra_crc`: its message's CRC_EXTRA). Frames too short to be one are
/// left as they are.
pub fn restamp_v2(frame: &mut [u8], sequence: u8, extra_crc: u8) {
    let n = frame.len();
    if n < 12 || frame[0] != 0xFD {
        return;
    }
    frame[4] = sequence;
    let crc = calculate_crc(&frame[1..n - 2], extra_crc);
    frame[n - 2..].copy_from_slice(&crc.to_le_bytes());
}

/// Serialises `msg` as a MAVLink 1 frame (for tests of v1 acceptance; the vehicle sends v2).
pub fn encode_v1(
    msg: &common::MavMessage,
    system_id: u8,
    component_id: u8,
    sequence: u8,
) -> Vec<u8> {
    let mut payload = [0u8; 255];
    let len = msg.ser(MavlinkVersion::V1, &mut payload);
    let id = msg.message_id();
    let mut out = vec![0xFE, len as u8, sequence, system_id, component_id, id as u8];
    out.extend_from_slice(&payload[..len]);
    let crc = calculate_crc(&out[1..], common::MavMessage::extra_crc(id));
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// STATUSTEXT for `text`: one message when it fits in 50 bytes, else 50-byte chunks sharing
/// `chunk_id` (MAVLink's STATUSTEXT chunking; the last chunk's trailing zeros end the text).
pub fn statustext(
    severity: common::MavSeverity,
    text: &str,
    chunk_id: u16,
) -> Vec<common::MavMessage> {
    let bytes = text.as_bytes();
    if bytes.len() <= 50 {
        return vec![common::MavMessage::STATUSTEXT(common::STATUSTEXT_DATA {
            severity,
            text: text.into(),
            id: 0,
            chunk_seq: 0,
        })];
    }
    bytes
        .chunks(50)
        .enumerate()
        .map(|(k, chunk)| {
            let mut arr = [0u8; 50];
            arr[..chunk.len()].copy_from_slice(chunk);
            common::MavMessage::STATUSTEXT(common::STATUSTEXT_DATA {
                severity,
                text: arr.into(),
                id: chunk_id,
                chunk_seq: k as u8,
            })
        })
        .collect()
}

/// Little-endian field readers for raw payloads (zero-extended: MAVLink 2 trims trailing
/// zeros). Used to answer messages whose enum fields hold values the dialect does not know.
pub fn payload_u16(p: &[u8], offset: usize) -> u16 {
    let b = |i: usize| p.get(offset + i).copied().unwrap_or(0);
    u16::from_le_bytes([b(0), b(1)])
}

pub fn payload_u8(p: &[u8], offset: usize) -> u8 {
    p.get(offset).copied().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dirty_scratch_frame_gives_the_bytes_of_a_zeroed_one() {
        // encode_v2_with must not read what an earlier, longer frame left in its scratch.
        let msgs: Vec<AnyMessage> = vec![
            common::MavMessage::ODOMETRY(common::ODOMETRY_DATA {
                time_usec: 42,
                x: 3.0,
                pose_covariance: [0.5; 21],
                velocity_covariance: [0.25; 21],
                ..Default::default()
            })
            .into(),
            heartbeat().into(),
            common::MavMessage::ATTITUDE(common::ATTITUDE_DATA {
                time_boot_ms: 7,
                roll: 0.125,
                ..Default::default()
            })
            .into(),
            common::MavMessage::ATTITUDE(common::ATTITUDE_DATA::default()).into(),
            dialect::MavMessage::RCAAPF_RSS(dialect::RCAAPF_RSS_DATA {
                time_usec: 9,
                rss_dbm: -70.5,
                gbs_id: 2,
            })
            .into(),
        ];
        let mut scratch = [0xAAu8; V2_FRAME_MAX];
        let mut out = Vec::new();
        for (k, m) in msgs.iter().enumerate() {
            encode_v2_with(m, 1, 1, k as u8, &mut scratch, &mut out);
            assert_eq!(out, encode_v2(m, 1, 1, k as u8), "{m:?}");
        }
    }

    fn heartbeat() -> common::MavMessage {
        common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA {
            custom_mode: 7,
            ..Default::default()
        })
    }

    #[test]
    fn crc_matches_the_mavlink_crate_on_every_length() {
        // Given byte strings of every length a frame can have (0..=300) and every extra byte
        // class, when both checksums run, then they agree.
        let mut x: u32 = 7;
        for len in 0..=300usize {
            let data: Vec<u8> = (0..len)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (x >> 16) as u8
                })
                .collect();
            for extra in [0u8, 50, 124, 255] {
                assert_eq!(
                    calculate_crc(&data, extra),
                    mavlink_core::calculate_crc(&data, extra),
                    "len {len} extra {extra}"
                );
            }
        }
        // The check value of CRC-16/MCRF4XX ("123456789" without an extra byte is 0x6F91):
        // feeding '9' as the extra byte gives the same register.
        assert_eq!(calculate_crc(b"12345678", b'9'), 0x6F91);
    }

    #[test]
    fn a_reader_of_some_ids_gets_exactly_those_frames() {
        // Given a datagram with a heartbeat, an RSS reading and a second heartbeat, when a
        // client that reads only heartbeats decodes it, then it gets both heartbeats, parsed
        // as decode_datagram parses them, and no error for the frame it stepped over.
        let rss = dialect::MavMessage::RCAAPF_RSS(dialect::RCAAPF_RSS_DATA {
            time_usec: 42,
            rss_dbm: -71.5,
            gbs_id: 2,
        });
        let mut dgram = encode_v2(&heartbeat().into(), 1, 1, 0);
        dgram.extend(encode_v2(&rss.into(), 1, 1, 1));
        dgram.extend(encode_v2(&heartbeat().into(), 1, 1, 2));
        let (mut all, mut some, mut errors) = (Vec::new(), Vec::new(), Vec::new());
        decode_datagram(&dgram, &mut all, &mut errors);
        decode_datagram_where(&dgram, |id| id == 0, &mut some, &mut errors);
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(some, vec![all[0].clone(), all[2].clone()]);
    }

    #[test]
    fn a_restamped_frame_is_the_frame_encoded_with_that_sequence() {
        // Given a frame encoded with sequence 3, when it is restamped with 200, then it is
        // byte for byte the frame encoded with 200 (and it still decodes).
        let m: AnyMessage = heartbeat().into();
        let mut f = encode_v2(&m, 1, 1, 3);
        restamp_v2(&mut f, 200, common::MavMessage::extra_crc(0));
        assert_eq!(f, encode_v2(&m, 1, 1, 200));
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        decode_datagram(&f, &mut frames, &mut errors);
        assert!(errors.is_empty() && frames[0].header.sequence == 200);
    }

    #[test]
    fn round_trip_v2_v1_and_project_dialect() {
        let mut frames = Vec::new();
        let mut errors = Vec::new();
        let mut datagram = encode_v2(&heartbeat().into(), 1, 1, 3);
        datagram.extend(encode_v1(&heartbeat(), 255, 0, 4));
        let rss = dialect::MavMessage::RCAAPF_RSS(dialect::RCAAPF_RSS_DATA {
            time_usec: 42,
            rss_dbm: -71.5,
            gbs_id: 2,
        });
        datagram.extend(encode_v2(&rss.clone().into(), 1, 1, 5));
        decode_datagram(&datagram, &mut frames, &mut errors);
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].message, Ok(heartbeat().into()));
        assert_eq!(
            (frames[1].header.version, frames[1].header.system_id),
            (1, 255)
        );
        assert_eq!(frames[2].message, Ok(rss.into()));
    }

    /// `frame` with incompatibility flags `flags` and its CRC recomputed (heartbeat's extra).
    fn with_incompat(frame: &[u8], flags: u8) -> Vec<u8> {
        let mut f = frame.to_vec();
        f[2] = flags;
        let n = f.len();
        let crc = calculate_crc(&f[1..n - 2], common::MavMessage::extra_crc(0));
        f[n - 2..].copy_from_slice(&crc.to_le_bytes());
        f
    }

    #[test]
    fn unknown_incompatibility_flags_are_dropped_and_signed_frames_parsed() {
        // Given a heartbeat whose incompat byte has a bit other than SIGNED (CRC good), when
        // decoded, then it is dropped with its cause and the next frame still decodes.
        let good = encode_v2(&heartbeat().into(), 1, 1, 0);
        for flags in [0x02u8, 0x80, 0x03] {
            let mut dgram = with_incompat(&good, flags);
            if flags & IFLAG_SIGNED != 0 {
                dgram.extend([0u8; 13]);
            }
            dgram.extend(&good);
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            decode_datagram(&dgram, &mut frames, &mut errors);
            assert_eq!(errors, vec![DecodeError::UnknownIncompatFlags(flags)]);
            assert_eq!(frames.len(), 1, "flags {flags:#x}");
            assert_eq!(frames[0].raw.start, dgram.len() - good.len());
        }
        // A signed frame (signing not configured): parsed, its 13-byte signature stepped over.
        let mut signed = with_incompat(&good, IFLAG_SIGNED);
        signed.extend([0u8; 13]);
        signed.extend(&good);
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        decode_datagram(&signed, &mut frames, &mut errors);
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].raw, 0..good.len() + 13);
        assert_eq!(frames[0].message, Ok(heartbeat().into()));
    }

    #[test]
    fn garbage_bad_crc_and_truncation_are_counted_not_fatal() {
        let good = encode_v2(&heartbeat().into(), 1, 1, 0);
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        let mut dgram = b"hello world".to_vec();
        dgram.extend(&bad);
        dgram.extend(&good);
        dgram.extend(&good[..good.len() - 3]);
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        decode_datagram(&dgram, &mut frames, &mut errors);
        assert_eq!(frames.len(), 1, "the one good frame survives");
        assert!(
            errors.contains(&DecodeError::Garbage)
                && errors.contains(&DecodeError::BadCrc)
                && errors.contains(&DecodeError::Truncated),
            "{errors:?}"
        );
        // Every prefix and random junk: no panic.
        for k in 0..good.len() {
            decode_datagram(&good[..k], &mut frames, &mut errors);
        }
        let mut x: u32 = 12345;
        for _ in 0..2000 {
            let junk: Vec<u8> = (0..64)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (x >> 16) as u8
                })
                .collect();
            decode_datagram(&junk, &mut frames, &mut errors);
        }
    }
}
