//! MAVLink FTP, answered as a server with no files.

use mavlink::dialects::common::{self as c, MavMessage as M};

use super::VehicleEndpoint;
use crate::time::SimTime;
use rcaapf_mav::codec::Frame;

impl VehicleEndpoint {
    /// MAVLink FTP (FILE_TRANSFER_PROTOCOL) as a server with an empty file system: this
    /// vehicle serves no files (and advertises no MAV_PROTOCOL_CAPABILITY_FTP), but a client
    /// that tries anyway (MAVProxy fetches its parameters over FTP first, then falls back to
    /// PARAM_REQUEST_LIST) hears so at once instead of timing out. ResetSessions is ACKed;
    /// listing the root ends at once (EOF), any other path to list, open, remove, rename,
    /// truncate or checksum is not found; creating or opening to write is refused as
    /// protected (not Fail, which a client retrying an open may take for "already open"); a
    /// read, a write or TerminateSession names no open session (PX4's answers); other
    /// opcodes are unknown. Each reply echoes the request's session and offset, has its
    /// sequence number + 1 and its opcode as `req_opcode`, and a NAK's error code in its
    /// first data byte.
    pub(super) fn ftp_reply(&mut self, now: SimTime, link: usize, f: &Frame, req: &[u8; 251]) {
        const ACK: u8 = 128;
        const NAK: u8 = 129;
        const INVALID_SESSION: u8 = 4;
        const EOF: u8 = 6;
        const UNKNOWN_COMMAND: u8 = 7;
        const FILE_PROTECTED: u8 = 9;
        const FILE_NOT_FOUND: u8 = 10;
        let opcode = req[3];
        if opcode == ACK || opcode == NAK {
            return; // a client's reply: nothing a server answers
        }
        let path_len = usize::from(req[4]).min(251 - 12);
        let path = &req[12..12 + path_len];
        let path = path.split(|&b| b == 0).next().unwrap_or(path);
        let error = match opcode {
            2 => None, // ResetSessions
            3 if path.is_empty() || path == b"/" => Some(EOF),
            3 | 4 | 8 | 10 | 12 | 13 | 14 => Some(FILE_NOT_FOUND),
            6 | 9 | 11 => Some(FILE_PROTECTED), // CreateFile, CreateDirectory, OpenFileWO
            1 | 5 | 7 | 15 => Some(INVALID_SESSION), // Terminate, Read, Write, BurstRead
            _ => Some(UNKNOWN_COMMAND),
        };
        let mut p = [0u8; 251];
        let seq = u16::from_le_bytes([req[0], req[1]]).wrapping_add(1);
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[2] = req[2];
        p[3] = if error.is_some() { NAK } else { ACK };
        p[5] = opcode;
        p[8..12].copy_from_slice(&req[8..12]);
        if let Some(code) = error {
            p[4] = 1;
            p[12] = code;
        }
        let msg = M::FILE_TRANSFER_PROTOCOL(c::FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: f.header.system_id,
            target_component: f.header.component_id,
            payload: p,
        });
        self.send(now, Some(link), msg.into());
    }
}
