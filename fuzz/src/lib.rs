//! What the fuzz targets share: the input format of the two link targets.
//!
//! A link target's input is a list of records `[ctl][len][body: len bytes]` (a record cut
//! short takes what is left). Each record is one datagram handed to the handler:
//! - `ctl & 1 == 0`: the body is the datagram, as it is (garbage, frames, pieces of frames);
//! - `ctl & 1 == 1`: the body is a message, framed here as a valid MAVLink 2 frame (right
//!   CRC, the id's CRC_EXTRA) so that the fuzzer reaches the message handlers: `body[0]`
//!   picks the message id from [`MESSAGE_IDS`] (past its end: the 24-bit id of
//!   `body[1..4]`), the rest is the payload; `(ctl >> 1) & 3` picks the sender from
//!   [`SENDERS`] (3: system and component ids from the body's first two payload bytes).
//!
//! `(ctl >> 3) & 7` is how far time moves on after the datagram (target-defined steps).

// Deprecated messages (PING, SET_MODE, MISSION_ITEM...) are still handled by the vehicle, so
// their ids are fuzzed too.
#![allow(deprecated)]

use mavlink::dialects::common::{self as c};
use mavlink::{Message, MessageData};
use rcaapf_mav::codec;
use rcaapf_mav::dialect;

/// The message ids the vehicle endpoint and the companion act on.
pub const MESSAGE_IDS: &[u32] = &[
    c::HEARTBEAT_DATA::ID,
    c::SYS_STATUS_DATA::ID,
    c::SYSTEM_TIME_DATA::ID,
    c::PING_DATA::ID,
    c::SET_MODE_DATA::ID,
    c::PARAM_REQUEST_READ_DATA::ID,
    c::PARAM_REQUEST_LIST_DATA::ID,
    c::PARAM_VALUE_DATA::ID,
    c::PARAM_SET_DATA::ID,
    c::GPS_RAW_INT_DATA::ID,
    c::ATTITUDE_QUATERNION_DATA::ID,
    c::LOCAL_POSITION_NED_DATA::ID,
    c::MISSION_ITEM_DATA::ID,
    c::MISSION_REQUEST_DATA::ID,
    c::MISSION_SET_CURRENT_DATA::ID,
    c::MISSION_REQUEST_LIST_DATA::ID,
    c::MISSION_COUNT_DATA::ID,
    c::MISSION_CLEAR_ALL_DATA::ID,
    c::MISSION_ITEM_REACHED_DATA::ID,
    c::MISSION_ACK_DATA::ID,
    c::MISSION_REQUEST_INT_DATA::ID,
    c::MISSION_ITEM_INT_DATA::ID,
    c::COMMAND_INT_DATA::ID,
    c::COMMAND_LONG_DATA::ID,
    c::COMMAND_ACK_DATA::ID,
    c::SET_POSITION_TARGET_LOCAL_NED_DATA::ID,
    c::VISION_POSITION_ESTIMATE_DATA::ID,
    c::HIGHRES_IMU_DATA::ID,
    c::FILE_TRANSFER_PROTOCOL_DATA::ID,
    c::HOME_POSITION_DATA::ID,
    c::EXTENDED_SYS_STATE_DATA::ID,
    c::ODOMETRY_DATA::ID,
    dialect::RCAAPF_GBS_DATA::ID,
    dialect::RCAAPF_RSS_DATA::ID,
];

/// Senders of framed records: the autopilot, a ground station, the companion.
pub const SENDERS: [(u8, u8); 3] = [(1, 1), (255, 190), (1, 191)];

/// One record of a link target's input.
pub struct Record {
    pub datagram: Vec<u8>,
    /// Time steps to run after the datagram (0..=7).
    pub steps: u8,
}

/// The CRC_EXTRA of `id` in the project dialect, else in the common one (0 when neither
/// knows it).
pub fn extra_crc(id: u32) -> u8 {
    if dialect::MavMessage::default_message_from_id(id).is_some() {
        dialect::MavMessage::extra_crc(id)
    } else {
        c::MavMessage::extra_crc(id)
    }
}

/// The records of `data` (see the module documentation).
pub fn records(mut data: &[u8]) -> Vec<Record> {
    let mut out = Vec::new();
    let mut seq = 0u8;
    while data.len() >= 2 {
        let (ctl, len) = (data[0], data[1] as usize);
        let body = &data[2..(2 + len).min(data.len())];
        data = &data[(2 + len).min(data.len())..];
        let steps = (ctl >> 3) & 7;
        if ctl & 1 == 0 {
            out.push(Record {
                datagram: body.to_vec(),
                steps,
            });
            continue;
        }
        let Some((&pick, rest)) = body.split_first() else {
            continue;
        };
        let (id, payload) = match MESSAGE_IDS.get(pick as usize) {
            Some(&id) => (id, rest),
            None if rest.len() >= 3 => (
                u32::from_le_bytes([rest[0], rest[1], rest[2], 0]),
                &rest[3..],
            ),
            None => continue,
        };
        let (sys, comp, payload) = match (ctl >> 1) & 3 {
            3 if payload.len() >= 2 => (payload[0], payload[1], &payload[2..]),
            3 => continue,
            s => (SENDERS[s as usize].0, SENDERS[s as usize].1, payload),
        };
        let frame = codec::encode_v2_raw(id, payload, extra_crc(id), sys, comp, seq);
        seq = seq.wrapping_add(1);
        out.push(Record {
            datagram: frame,
            steps,
        });
    }
    out
}

/// `records`' input for one framed message (the seeds' format): `ctl` as in the module
/// documentation with bit 0 set.
pub fn framed_record(ctl: u8, pick: u8, payload: &[u8]) -> Vec<u8> {
    let body_len = (payload.len() + 1).min(255);
    let mut out = vec![ctl | 1, body_len as u8, pick];
    out.extend_from_slice(&payload[..body_len - 1]);
    out
}
