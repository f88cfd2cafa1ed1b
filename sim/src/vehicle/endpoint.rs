#![allow(deprecated)] // The legacy MISSION_ITEM / MISSION_REQUEST / SET_MODE are served on purpose.
//! The vehicle's MAVLink endpoint as a sans-IO state machine: [`VehicleEndpoint::handle_datagram`]
//! takes what arrived on a link, [`VehicleEndpoint::poll`] produces telemetry and protocol
//! retries on the simulation clock, [`VehicleEndpoint::poll_transmit`] hands out frames. A tokio
//! UDP driver (the `rcaapf` binary) and in-memory tests run the same code.
//!
//! It presents the simulation as a PX4 autopilot: sysid 1, compid 1, MAV_TYPE_QUADROTOR,
//! MAV_AUTOPILOT_PX4, PX4 custom modes, the PX4 command, mission and parameter protocols
//! (`../shared/MAVLINK-VEHICLE.md` lists what pymavlink and MAVSDK need).

use std::collections::{BTreeMap, VecDeque};

use mavlink::dialects::common::{self as c, MavMessage as M};
use nalgebra::{Vector2, Vector3};
use num_traits::FromPrimitive;

use super::transfer::{self, MissionStores};
use crate::autopilot::{AutopilotEvent, CommandError, FlightMode, LandedState, Severity};
use crate::control::PositionSetpoint;
use crate::faults::GpsFault;
use crate::params::{ParamInfo, ParamTable, ParamType, ParamValue};
use crate::runner::Simulation;
use crate::time::SimTime;
use rcaapf_mav::codec::{self, AnyMessage, DecodeError, Frame};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::{units, GeoPoint};

/// `command` returns this when it has sent the ACK itself (before a reply message).
const ALREADY_ACKED: u32 = u32::MAX;

/// Our system and component id.
pub const SYSTEM_ID: u8 = 1;
pub const COMPONENT_ID: u8 = 1;
/// SYSTEM_TIME.time_unix_usec at boot: 2024-03-01T00:00:00Z (the paper's year), so that
/// logs carry plausible dates while every time stays simulation time.
pub const SIM_EPOCH_UNIX_US: u64 = 1_709_251_200_000_000;
/// At most this many frames wait to be sent; the oldest telemetry is dropped beyond it.
pub const OUTBOX_MAX: usize = 8192;

crate::params::px4_params_pub! {
    /// Magnitudes of the GPS faults MAV_CMD_INJECT_FAILURE creates (unit GPS), per failure type.
    pub struct FailureParams {
        /// `wrong`: offset north (m).
        wrong_n_m: f64 = 0.0, "SIM_GPS_WRONG_N", "m", [-10000.0, 10000.0];
        /// `wrong`: offset east (m).
        wrong_e_m: f64 = 25.0, "SIM_GPS_WRONG_E", "m", [-10000.0, 10000.0];
        /// `slow`: drag rate north (m/s).
        slow_n_m_s: f64 = 0.5, "SIM_GPS_SLOW_N", "m/s", [-50.0, 50.0];
        /// `slow`: drag rate east (m/s).
        slow_e_m_s: f64 = 0.0, "SIM_GPS_SLOW_E", "m/s", [-50.0, 50.0];
        /// `delayed`: the delay T of the paper's fault (s).
        delay_s: f64 = 10.0, "SIM_GPS_DELAY", "s", [0.1, 600.0];
        /// `garbage`: extra position noise (m).
        garbage_m: f64 = 15.0, "SIM_GPS_NOISE", "m", [0.0, 1000.0];
        /// `intermittent`: time without fix per cycle (s).
        int_off_s: f64 = 3.0, "SIM_GPS_INT_OFF", "s", [0.1, 600.0];
        /// `intermittent`: time with fix per cycle (s).
        int_on_s: f64 = 2.0, "SIM_GPS_INT_ON", "s", [0.1, 600.0];
    }
}

/// Counters of what arrived and what was dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub datagrams_in: u64,
    pub frames_in: u64,
    pub garbage: u64,
    pub bad_crc: u64,
    pub truncated: u64,
    pub unknown_messages: u64,
    pub invalid_fields: u64,
    pub frames_out: u64,
    pub dropped_out: u64,
    pub ignored_other_target: u64,
}

/// A frame to send: on one link (`Some`), or on every link (`None`), except `skip` (the link
/// a forwarded frame came from).
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub link: Option<usize>,
    pub skip: Option<usize>,
    pub bytes: Vec<u8>,
}

impl Outgoing {
    /// Whether this frame goes out on link `i`.
    pub fn goes_to(&self, i: usize) -> bool {
        self.link.is_none_or(|l| l == i) && self.skip != Some(i)
    }
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    interval_us: Option<u64>,
    next_us: u64,
}

/// Default telemetry rates (Hz), close to PX4's for a GCS link.
const DEFAULT_RATES: &[(u32, f64)] = &[
    (0, 1.0),     // HEARTBEAT
    (1, 1.0),     // SYS_STATUS
    (2, 1.0),     // SYSTEM_TIME
    (24, 5.0),    // GPS_RAW_INT
    (30, 20.0),   // ATTITUDE
    (31, 10.0),   // ATTITUDE_QUATERNION
    (32, 10.0),   // LOCAL_POSITION_NED
    (33, 10.0),   // GLOBAL_POSITION_INT
    (42, 1.0),    // MISSION_CURRENT
    (105, 10.0),  // HIGHRES_IMU
    (108, 10.0),  // SIM_STATE
    (141, 5.0),   // ALTITUDE
    (147, 1.0),   // BATTERY_STATUS
    (242, 0.5),   // HOME_POSITION
    (245, 2.0),   // EXTENDED_SYS_STATE
    (52601, 0.5), // RCAAPF_GBS
];

/// Most recycled frame buffers kept (more than the frames of one poll).
const SPARE_MAX: usize = 256;

/// The RSS readings go out as they are taken (one per GBS at the radio rate) unless a client
/// disables them with SET_MESSAGE_INTERVAL(52600, -1).
const RSS_ID: u32 = 52600;

#[derive(Clone)]
pub struct VehicleEndpoint {
    links: usize,
    seq: u8,
    /// Telemetry streams per (link, message id), sorted by that key: SET_MESSAGE_INTERVAL
    /// sets the rate on the link it came from, as PX4 does per MAVLink instance.
    streams: Vec<((usize, u32), Stream)>,
    /// `next_us` of each stream of `streams` (same index), `u64::MAX` when it is disabled:
    /// what `poll_streams` scans, a flat array of times rather than the table's (key,
    /// `Option` interval, time) rows. Refilled whenever the table changes
    /// ([`Self::sync_due`]).
    streams_next_us: Vec<u64>,
    /// The earliest of `streams_next_us`: `poll` looks at the streams only from then on (it
    /// runs every physics step; most steps have nothing due).
    streams_due_us: u64,
    /// Scratch list of the streams due in one `poll` (kept to reuse its allocation).
    due: Vec<usize>,
    /// Scratch list of the messages of one stream (kept to reuse its allocation).
    msgs: Vec<AnyMessage>,
    /// The stream frames sent in one `poll`, by message id, for the links that want the same
    /// message in the same poll (kept to reuse its allocation).
    sent_streams: Vec<(u32, Vec<u8>)>,
    /// Number of entries of `sent_streams` in use in the current poll (the rest keep their
    /// buffers for the next one).
    sent_len: usize,
    /// Frame buffers handed back by the transport ([`VehicleEndpoint::recycle`]), reused for
    /// the next frames: no allocation per frame once the loop runs.
    spare: Vec<Vec<u8>>,
    /// Per link: whether the RSS readings go out on it (SET_MESSAGE_INTERVAL(52600, -1) turns
    /// them off for the link that asks, as PX4's streams are per link).
    rss_enabled: Vec<bool>,
    outbox: VecDeque<Outgoing>,
    pub stats: LinkStats,
    pub failure: FailureParams,
    stores: MissionStores,
    tlog: Option<Vec<u8>>,
    /// IMU sums at the last HIGHRES_IMU, and the mean since the one before it (specific
    /// force, rate): HIGHRES_IMU reports the mean over its interval, not one sample, so a
    /// stream slower than the IMU does not alias its vibration into a bias.
    imu_prev_sums: BTreeMap<usize, (Vector3<f64>, Vector3<f64>, u64)>,
    imu_mean: Option<(Vector3<f64>, Vector3<f64>)>,
    battery_used_mah: f64,
    /// The battery current's `x^1.5` for the last thrust ratio (bits of x; [`Self::thrust_pow_1_5`]).
    thrust_pow: Last<u64, f64>,
    /// HIGHRES_IMU's pressure power law, for the last barometer altitude (the stream runs
    /// faster than the barometer): bits of the base and exponent.
    pressure_pow: Last<(u64, u64), f64>,
    /// GPS_RAW_INT's position, for the last GPS fix converted (the two links' streams often
    /// report the same fix): bits of the NED position.
    gps_geo: Last<[u64; 3], GeoPoint>,
    /// RCAAPF_GBS's station positions, per station of the world (bits of its north and east):
    /// the stations do not move, the conversion runs once each.
    gbs_geo: std::cell::RefCell<Vec<Last<[u64; 2], GeoPoint>>>,
    last_poll: Option<SimTime>,
    statustext_id: u16,
    frames: Vec<Frame>,
    errors: Vec<DecodeError>,
    /// Scratch frame of [`codec::encode_v2_with`] (not zeroed again for each frame sent).
    frame_scratch: Box<[u8; codec::V2_FRAME_MAX]>,
}

/// A pure function's value remembered for its last input (`K`, the input's bits): the same
/// value, computed once per input.
#[derive(Debug, Clone)]
struct Last<K: Copy, V: Copy>(std::cell::Cell<Option<(K, V)>>);

impl<K: Copy, V: Copy> Default for Last<K, V> {
    fn default() -> Self {
        Self(std::cell::Cell::new(None))
    }
}

impl<K: Copy + PartialEq, V: Copy> Last<K, V> {
    /// The value for `key`: the remembered one when `key` is the last, else `f()` (remembered).
    fn get_or(&self, key: K, f: impl FnOnce() -> V) -> V {
        match self.0.get() {
            Some((k, v)) if k == key => v,
            _ => {
                let v = f();
                self.0.set(Some((key, v)));
                v
            }
        }
    }
}

fn flight_mode_base(mode: FlightMode, armed: bool) -> u8 {
    let mut b = 1u8; // CUSTOM_MODE_ENABLED
    if armed {
        b |= 128;
    }
    b |= match mode {
        FlightMode::Manual => 64,
        FlightMode::Altctl => 64 | 16,
        FlightMode::Posctl => 64 | 16 | 8,
        FlightMode::Offboard => 16 | 8,
        _ => 4 | 8 | 16,
    };
    b
}

fn severity(s: Severity) -> c::MavSeverity {
    c::MavSeverity::from_u32(s as u32).unwrap_or_default()
}

fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

impl VehicleEndpoint {
    /// `links` links (GCS, API, onboard...), numbered from 0. The mission stores start with
    /// the simulation's mission and the world's obstacles as the geofence.
    pub fn new(links: usize, sim: &Simulation) -> Self {
        let mut streams = Vec::new();
        for link in 0..links.max(1) {
            for &(id, hz) in DEFAULT_RATES {
                streams.push((
                    (link, id),
                    Stream {
                        interval_us: Some((1e6 / hz) as u64),
                        next_us: 0,
                    },
                ));
            }
        }
        streams.sort_by_key(|(k, _)| *k);
        let mut ep = Self {
            links: links.max(1),
            seq: 0,
            streams,
            streams_next_us: Vec::new(),
            streams_due_us: 0,
            due: Vec::new(),
            msgs: Vec::new(),
            sent_streams: Vec::new(),
            sent_len: 0,
            spare: Vec::new(),
            rss_enabled: vec![true; links.max(1)],
            outbox: VecDeque::new(),
            stats: LinkStats::default(),
            failure: FailureParams::default(),
            stores: MissionStores::from_sim(sim),
            tlog: None,
            imu_prev_sums: BTreeMap::new(),
            imu_mean: None,
            battery_used_mah: 0.0,
            thrust_pow: Last::default(),
            pressure_pow: Last::default(),
            gps_geo: Last::default(),
            gbs_geo: std::cell::RefCell::new(Vec::new()),
            last_poll: None,
            statustext_id: 0,
            frames: Vec::new(),
            errors: Vec::new(),
            frame_scratch: Box::new([0; codec::V2_FRAME_MAX]),
        };
        ep.sync_due();
        ep
    }

    /// Refills [`Self::streams_next_us`] and [`Self::streams_due_us`] from the stream table
    /// (after a change to the table).
    fn sync_due(&mut self) {
        self.streams_next_us = self
            .streams
            .iter()
            .map(|(_, s)| s.interval_us.map_or(u64::MAX, |_| s.next_us))
            .collect();
        self.streams_due_us = self
            .streams_next_us
            .iter()
            .copied()
            .min()
            .unwrap_or(u64::MAX);
    }

    pub fn links(&self) -> usize {
        self.links
    }

    /// Start recording a `.tlog` (8-byte big-endian µs timestamp + frame, every frame in and
    /// out); take it with [`VehicleEndpoint::take_tlog`].
    pub fn enable_tlog(&mut self) {
        self.tlog.get_or_insert_with(Vec::new);
    }

    pub fn take_tlog(&mut self) -> Vec<u8> {
        self.tlog.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn log(&mut self, now: SimTime, bytes: &[u8]) {
        if let Some(t) = self.tlog.as_mut() {
            t.extend_from_slice(&(SIM_EPOCH_UNIX_US + now.0).to_be_bytes());
            t.extend_from_slice(bytes);
        }
    }

    pub fn poll_transmit(&mut self) -> Option<Outgoing> {
        self.outbox.pop_front()
    }

    pub fn pending(&self) -> usize {
        self.outbox.len()
    }

    /// Hands back the buffer of a frame from [`VehicleEndpoint::poll_transmit`] once it has
    /// been delivered, for the endpoint to write a later frame into (optional: a transport
    /// that keeps or drops its frames works the same, allocating a buffer per frame).
    pub fn recycle(&mut self, bytes: Vec<u8>) {
        if self.spare.len() < SPARE_MAX {
            self.spare.push(bytes);
        }
    }

    /// An empty frame buffer: a recycled one when there is one.
    fn buffer(&mut self) -> Vec<u8> {
        let mut b = self.spare.pop().unwrap_or_default();
        b.clear();
        b
    }

    /// Queues a message.
    pub(crate) fn send(&mut self, now: SimTime, link: Option<usize>, msg: AnyMessage) {
        let mut bytes = self.buffer();
        codec::encode_v2_with(
            &msg,
            SYSTEM_ID,
            COMPONENT_ID,
            self.seq,
            &mut self.frame_scratch,
            &mut bytes,
        );
        self.seq = self.seq.wrapping_add(1);
        self.queue(now, link, bytes);
    }

    /// Queues an encoded frame of ours (its sequence number already taken).
    fn queue(&mut self, now: SimTime, link: Option<usize>, bytes: Vec<u8>) {
        self.log(now, &bytes);
        if self.outbox.len() >= OUTBOX_MAX {
            self.outbox.pop_front();
            self.stats.dropped_out += 1;
        }
        self.stats.frames_out += 1;
        self.outbox.push_back(Outgoing {
            link,
            skip: None,
            bytes,
        });
    }

    fn statustext(&mut self, now: SimTime, sev: c::MavSeverity, text: &str) {
        if text.len() > 50 {
            self.statustext_id = self.statustext_id.wrapping_add(1).max(1);
        }
        for msg in codec::statustext(sev, text, self.statustext_id) {
            self.send(now, None, msg.into());
        }
    }

    // ----- input -------------------------------------------------------------------------

    /// A datagram that arrived on `link`.
    pub fn handle_datagram(&mut self, sim: &mut Simulation, link: usize, bytes: &[u8]) {
        let now = sim.time();
        self.stats.datagrams_in += 1;
        let mut frames = std::mem::take(&mut self.frames);
        let mut errors = std::mem::take(&mut self.errors);
        frames.clear();
        errors.clear();
        codec::decode_datagram(bytes, &mut frames, &mut errors);
        for err in &errors {
            match err {
                DecodeError::Garbage => self.stats.garbage += 1,
                DecodeError::Truncated => self.stats.truncated += 1,
                DecodeError::BadCrc => self.stats.bad_crc += 1,
                DecodeError::UnknownMessage(_) => self.stats.unknown_messages += 1,
                DecodeError::InvalidFields(_) => self.stats.invalid_fields += 1,
            }
        }
        for f in &frames {
            self.stats.frames_in += 1;
            // MAVLink routing as PX4 does with forwarding on: frames from other components
            // (a companion, a second GCS) go out on the other links too, except those
            // addressed to this autopilot itself (PX4's `forward_message` keeps them: a
            // companion's MISSION_ACK closing its mission download, forwarded to the GCS
            // link, was taken there for the answer to the GCS's own upload).
            let forward = (f.header.system_id, f.header.component_id) != (SYSTEM_ID, COMPONENT_ID)
                && self.links > 1
                && f.message
                    .as_ref()
                    .is_ok_and(|m| m.target() != (SYSTEM_ID, COMPONENT_ID));
            if forward || self.tlog.is_some() {
                // One copy, into a recycled buffer, for the tlog and the forward.
                let mut out = self.buffer();
                forward_into(f, bytes, &mut out);
                let bytes = out;
                self.log(now, &bytes);
                if forward {
                    if self.outbox.len() >= OUTBOX_MAX {
                        self.outbox.pop_front();
                        self.stats.dropped_out += 1;
                    }
                    self.outbox.push_back(Outgoing {
                        link: None,
                        skip: Some(link),
                        bytes,
                    });
                } else {
                    self.recycle(bytes);
                }
            }
            match &f.message {
                Ok(AnyMessage::Common(m)) => self.handle_message(sim, link, f, m),
                Ok(AnyMessage::Rcaapf(_)) => {}
                Err(DecodeError::InvalidFields(id)) => {
                    self.stats.invalid_fields += 1;
                    self.handle_invalid(sim, link, f, *id);
                }
                Err(_) => self.stats.unknown_messages += 1,
            }
        }
        self.frames = frames;
        self.errors = errors;
    }

    fn for_us(&mut self, sys: u8, comp: u8) -> bool {
        let ok = (sys == 0 || sys == SYSTEM_ID) && (comp == 0 || comp == COMPONENT_ID);
        if !ok {
            self.stats.ignored_other_target += 1;
        }
        ok
    }

    /// Frames whose enum fields hold values the dialect does not know: answer commands and
    /// mission items honestly instead of leaving the sender to time out.
    fn handle_invalid(&mut self, sim: &mut Simulation, link: usize, f: &Frame, id: u32) {
        let now = sim.time();
        let p = &f.payload;
        match id {
            76 | 75 => {
                // COMMAND_LONG / COMMAND_INT: command u16 at 28, targets at 30/31.
                let (cmd, ts, tc) = (
                    codec::payload_u16(p, 28),
                    codec::payload_u8(p, 30),
                    codec::payload_u8(p, 31),
                );
                if self.for_us(ts, tc) {
                    self.ack(now, link, f, cmd, 3); // MAV_RESULT_UNSUPPORTED
                }
            }
            73 | 39 => {
                // MISSION_ITEM(_INT): seq at 28, command at 30, targets 32/33, mission_type 37.
                let (ts, tc, mtype) = (
                    codec::payload_u8(p, 32),
                    codec::payload_u8(p, 33),
                    codec::payload_u8(p, 37),
                );
                if self.for_us(ts, tc) {
                    let result = transfer::MISSION_UNSUPPORTED;
                    if self.stores.abort_upload(mtype) {
                        self.mission_ack(now, link, f, mtype, result);
                        self.statustext(
                            now,
                            c::MavSeverity::MAV_SEVERITY_WARNING,
                            "Mission upload rejected: unsupported command",
                        );
                    }
                }
            }
            _ => {}
        }
    }

    fn ack(&mut self, now: SimTime, link: usize, f: &Frame, command: u16, result: u32) {
        if c::MavCmd::from_u32(command as u32).is_none() {
            // COMMAND_ACK payload: command u16, result u8, then the extensions progress u8,
            // result_param2 i32, target_system u8, target_component u8.
            let mut p = [0u8; 10];
            p[..2].copy_from_slice(&command.to_le_bytes());
            p[2] = result as u8;
            p[8] = f.header.system_id;
            p[9] = f.header.component_id;
            let extra = <M as mavlink_core::Message>::extra_crc(77);
            let bytes = codec::encode_v2_raw(77, &p, extra, SYSTEM_ID, COMPONENT_ID, self.seq);
            self.seq = self.seq.wrapping_add(1);
            self.log(now, &bytes);
            self.stats.frames_out += 1;
            self.outbox.push_back(Outgoing {
                link: Some(link),
                skip: None,
                bytes,
            });
            return;
        }
        let msg = M::COMMAND_ACK(c::COMMAND_ACK_DATA {
            command: e(command as u32),
            result: e(result),
            progress: 0,
            result_param2: 0,
            target_system: f.header.system_id,
            target_component: f.header.component_id,
        });
        self.send(now, Some(link), msg.into());
    }

    pub(crate) fn mission_ack(
        &mut self,
        now: SimTime,
        link: usize,
        f: &Frame,
        mission_type: u8,
        result: u32,
    ) {
        let msg = M::MISSION_ACK(c::MISSION_ACK_DATA {
            target_system: f.header.system_id,
            target_component: f.header.component_id,
            mavtype: e(result),
            mission_type: e(mission_type as u32),
            opaque_id: self.stores.opaque_id(mission_type),
        });
        self.send(now, Some(link), msg.into());
    }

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
    fn ftp_reply(&mut self, now: SimTime, link: usize, f: &Frame, req: &[u8; 251]) {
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

    fn handle_message(&mut self, sim: &mut Simulation, link: usize, f: &Frame, m: &M) {
        let now = sim.time();
        match m {
            M::HEARTBEAT(_) | M::PING(_) | M::SYSTEM_TIME(_) => {}
            M::FILE_TRANSFER_PROTOCOL(d) if self.for_us(d.target_system, d.target_component) => {
                self.ftp_reply(now, link, f, &d.payload);
            }
            M::COMMAND_LONG(d) if self.for_us(d.target_system, d.target_component) => {
                let cmd = d.command as u32 as u16;
                let params = [
                    d.param1, d.param2, d.param3, d.param4, d.param5, d.param6, d.param7,
                ];
                let pos = geo_from_float(sim, d.param5 as f64, d.param6 as f64, d.param7);
                let r = self.command(sim, link, f, cmd, params, pos);
                if r != ALREADY_ACKED {
                    self.ack(now, link, f, cmd, r);
                }
            }
            M::COMMAND_INT(d) if self.for_us(d.target_system, d.target_component) => {
                let cmd = d.command as u32 as u16;
                let params = [
                    d.param1, d.param2, d.param3, d.param4, d.x as f32, d.y as f32, d.z,
                ];
                let pos = geo_from_int(sim, d.x, d.y, d.z, d.frame as u32 as u8);
                let r = self.command(sim, link, f, cmd, params, pos);
                if r != ALREADY_ACKED {
                    self.ack(now, link, f, cmd, r);
                }
            }
            M::SET_MODE(d) if (d.target_system == SYSTEM_ID || d.target_system == 0) => {
                let main = ((d.custom_mode >> 16) & 0xFF) as u8;
                let sub = ((d.custom_mode >> 24) & 0xFF) as u8;
                if let Some(mode) = FlightMode::from_px4_main_sub(main, sub) {
                    let _ = sim.autopilot_mut().set_mode(mode);
                }
            }
            M::PARAM_REQUEST_LIST(d) if self.for_us(d.target_system, d.target_component) => {
                let infos = self.param_infos(sim);
                for (i, info) in infos.iter().enumerate() {
                    self.param_value(sim, now, Some(link), info, i, infos.len());
                }
            }
            M::PARAM_REQUEST_READ(d) if self.for_us(d.target_system, d.target_component) => {
                let infos = self.param_infos(sim);
                let name = char_array_str(d.param_id.as_ref());
                let idx = if d.param_index >= 0 {
                    Some(d.param_index as usize).filter(|i| *i < infos.len())
                } else {
                    infos.iter().position(|i| i.name == name)
                };
                match idx {
                    Some(i) => self.param_value(sim, now, Some(link), &infos[i], i, infos.len()),
                    None => self.statustext(
                        now,
                        c::MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("unknown parameter {name}"),
                    ),
                }
            }
            M::PARAM_SET(d) if self.for_us(d.target_system, d.target_component) => {
                self.param_set(sim, link, d);
            }
            M::MISSION_COUNT(_)
            | M::MISSION_ITEM_INT(_)
            | M::MISSION_ITEM(_)
            | M::MISSION_REQUEST_LIST(_)
            | M::MISSION_REQUEST_INT(_)
            | M::MISSION_REQUEST(_)
            | M::MISSION_ACK(_)
            | M::MISSION_CLEAR_ALL(_)
            | M::MISSION_SET_CURRENT(_) => {
                transfer::handle(self, sim, link, f, m);
            }
            M::ODOMETRY(d) => {
                // Pose covariance: upper triangle of 6x6, row-major: xx at 0, yy at 6, zz at 11.
                let var = Vector3::new(
                    d.pose_covariance[0] as f64,
                    d.pose_covariance[6] as f64,
                    d.pose_covariance[11] as f64,
                );
                let frame = d.frame_id as u32;
                if frame == 1 || frame == 18 || frame == 20 {
                    // LOCAL_NED, MAV_FRAME_LOCAL_FRD, MAV_FRAME_LOCAL_FLU? only NED-like local frames.
                    let pos = Vector3::new(d.x as f64, d.y as f64, d.z as f64);
                    let t = stamp(now, d.time_usec);
                    sim.autopilot_mut().on_external_position(t, &pos, &var);
                    // Twist in the child frame: local NED as is, body FRD rotated by the
                    // estimated attitude.
                    let v = Vector3::new(d.vx as f64, d.vy as f64, d.vz as f64);
                    let vvar = Vector3::new(
                        d.velocity_covariance[0] as f64,
                        d.velocity_covariance[6] as f64,
                        d.velocity_covariance[11] as f64,
                    );
                    let child = d.child_frame_id as u32;
                    let v_ned = match child {
                        1 => Some(v),
                        12 => Some(sim.autopilot().estimate().q_nb * v),
                        _ => None,
                    };
                    if let Some(v_ned) = v_ned.filter(|v| v.iter().all(|c| c.is_finite())) {
                        sim.autopilot_mut().on_external_velocity(t, &v_ned, &vvar);
                    }
                }
            }
            M::VISION_POSITION_ESTIMATE(d) => {
                let var = Vector3::new(
                    d.covariance[0] as f64,
                    d.covariance[6] as f64,
                    d.covariance[11] as f64,
                );
                let pos = Vector3::new(d.x as f64, d.y as f64, d.z as f64);
                sim.autopilot_mut()
                    .on_external_position(stamp(now, d.usec), &pos, &var);
            }
            M::SET_POSITION_TARGET_LOCAL_NED(d)
                if (d.target_system == SYSTEM_ID || d.target_system == 0) =>
            {
                let mask = d.type_mask.bits();
                let pos_ok = mask & 0b111 == 0;
                let vel = if mask & 0b111000 == 0 {
                    Vector3::new(d.vx as f64, d.vy as f64, d.vz as f64)
                } else {
                    Vector3::zeros()
                };
                let yaw = if mask & 1024 == 0 && d.yaw.is_finite() {
                    d.yaw as f64
                } else {
                    sim.autopilot().estimate().q_nb.euler_angles().2
                };
                let sp = PositionSetpoint {
                    pos_ne_m: pos_ok.then(|| Vector2::new(d.x as f64, d.y as f64)),
                    pos_d_m: pos_ok.then_some(d.z as f64),
                    vel_ned_m_s: vel,
                    acc_ned_m_s2: Vector3::zeros(),
                    yaw_rad: yaw,
                };
                if sp.vel_ned_m_s.iter().all(|v| v.is_finite())
                    && sp.pos_ne_m.is_none_or(|p| p.iter().all(|v| v.is_finite()))
                    && sp.pos_d_m.is_none_or(f64::is_finite)
                {
                    sim.autopilot_mut().set_offboard_setpoint(sp);
                }
            }
            _ => {}
        }
    }

    // ----- commands ----------------------------------------------------------------------

    /// Executes a command; returns the MAV_RESULT.
    fn command(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        f: &Frame,
        cmd: u16,
        p: [f32; 7],
        pos: Option<GeoPoint>,
    ) -> u32 {
        const ACCEPTED: u32 = 0;
        const TEMP_REJECTED: u32 = 1;
        const DENIED: u32 = 2;
        const UNSUPPORTED: u32 = 3;
        const FAILED: u32 = 4;
        let now = sim.time();
        let res = |r: Result<(), CommandError>| match r {
            Ok(()) => ACCEPTED,
            Err(CommandError::Denied(_)) => DENIED,
            Err(CommandError::TemporarilyRejected(_)) => TEMP_REJECTED,
        };
        let home_alt = sim.autopilot().frame().home().alt_m;
        match cmd {
            400 => {
                let force = (p[1] - 21196.0).abs() < 0.5;
                let r = if p[0] >= 0.5 {
                    sim.autopilot_mut().arm(force)
                } else {
                    sim.autopilot_mut().disarm(force)
                };
                if let Err(e) = &r {
                    self.statustext(
                        now,
                        c::MavSeverity::MAV_SEVERITY_CRITICAL,
                        &format!("Arming/disarming {e}"),
                    );
                }
                res(r)
            }
            22 => {
                let alt = if p[6].is_finite() {
                    Some(p[6] as f64 - home_alt)
                } else {
                    None
                };
                res(sim.autopilot_mut().takeoff(alt))
            }
            21 => res(sim.autopilot_mut().land()),
            20 => res(sim.autopilot_mut().rtl()),
            17 => res(sim.autopilot_mut().set_mode(FlightMode::Loiter)),
            176 => {
                if (p[0] as u32) & 1 == 0 {
                    return DENIED;
                }
                match FlightMode::from_px4_main_sub(
                    p[1] as u8,
                    if p[2].is_finite() { p[2] as u8 } else { 0 },
                ) {
                    Some(FlightMode::Takeoff) => res(sim.autopilot_mut().takeoff(None)),
                    Some(mode) => res(sim.autopilot_mut().set_mode(mode)),
                    None => DENIED,
                }
            }
            300 => {
                if sim.autopilot().mission().is_empty() {
                    return DENIED;
                }
                if p[0].is_finite() && p[0] >= 1.0 {
                    let _ = sim.autopilot_mut().set_current(p[0] as u16);
                }
                res(sim.autopilot_mut().start_mission())
            }
            192 => {
                let Some(mut target) = pos else { return DENIED };
                let est = sim.autopilot().estimate();
                let here = sim.autopilot().frame().to_geo(est.pos_ned_m);
                if !target.lat_deg.is_finite() || !target.lon_deg.is_finite() {
                    target.lat_deg = here.lat_deg;
                    target.lon_deg = here.lon_deg;
                }
                if !target.alt_m.is_finite() {
                    target.alt_m = home_alt - est.pos_ned_m.z;
                }
                if !target.is_valid() {
                    return DENIED;
                }
                let speed = (p[0].is_finite() && p[0] > 0.0).then_some(p[0] as f64);
                res(sim.autopilot_mut().reposition(target, speed))
            }
            178 => {
                if !(p[1].is_finite() && p[1] > 0.0) {
                    return if p[1] == -1.0 { ACCEPTED } else { DENIED };
                }
                res(sim.autopilot_mut().change_speed(p[1] as f64))
            }
            512 => {
                let id = p[0] as u32;
                match self.make_message(sim, id) {
                    Some(msgs) => {
                        // ACK first (MAVSDK expects it before the message).
                        self.ack(now, link, f, cmd, ACCEPTED);
                        for m in msgs {
                            self.send(now, Some(link), m);
                        }
                        ALREADY_ACKED
                    }
                    None => UNSUPPORTED,
                }
            }
            520 => {
                self.ack(now, link, f, cmd, ACCEPTED);
                let v = self.autopilot_version();
                self.send(now, Some(link), v);
                ALREADY_ACKED
            }
            410 => {
                self.ack(now, link, f, cmd, ACCEPTED);
                if let Some(ms) = self.make_message(sim, 242) {
                    for m in ms {
                        self.send(now, Some(link), m);
                    }
                }
                ALREADY_ACKED
            }
            511 => {
                let id = p[0] as u32;
                let interval = p[1];
                if id == RSS_ID {
                    if let Some(e) = self.rss_enabled.get_mut(link) {
                        *e = interval >= 0.0;
                    }
                    return ACCEPTED;
                }
                if self.make_message(sim, id).is_none() {
                    return UNSUPPORTED;
                }
                let default = DEFAULT_RATES
                    .iter()
                    .find(|(i, _)| *i == id)
                    .map(|(_, hz)| (1e6 / hz) as u64);
                let iv = if interval < 0.0 {
                    None
                } else if interval == 0.0 {
                    default
                } else {
                    Some((interval as u64).max(1000))
                };
                let stream = Stream {
                    interval_us: iv,
                    next_us: now.0,
                };
                match self.streams.binary_search_by_key(&(link, id), |(k, _)| *k) {
                    Ok(i) => self.streams[i].1 = stream,
                    Err(i) => self.streams.insert(i, ((link, id), stream)),
                }
                self.sync_due();
                ACCEPTED
            }
            420 => {
                if sim.autopilot().params.sys.failure_en == 0 {
                    self.statustext(
                        now,
                        c::MavSeverity::MAV_SEVERITY_WARNING,
                        "Failure injection disabled (SYS_FAILURE_EN = 0)",
                    );
                    return DENIED;
                }
                if p[0] as u32 != 4 {
                    return UNSUPPORTED;
                }
                let onset_s = now.as_secs_f64();
                let fp = &self.failure;
                let fault = match p[1] as u32 {
                    0 => {
                        sim.clear_faults();
                        self.statustext(
                            now,
                            c::MavSeverity::MAV_SEVERITY_INFO,
                            "GPS failure cleared",
                        );
                        return ACCEPTED;
                    }
                    1 => GpsFault::Dropout { onset_s },
                    2 => GpsFault::Freeze { onset_s },
                    3 => GpsFault::Noise {
                        onset_s,
                        sigma_m: fp.garbage_m,
                    },
                    4 => GpsFault::Offset {
                        onset_s,
                        north_m: fp.wrong_n_m,
                        east_m: fp.wrong_e_m,
                        down_m: 0.0,
                    },
                    5 => GpsFault::Drift {
                        onset_s,
                        north_m_s: fp.slow_n_m_s,
                        east_m_s: fp.slow_e_m_s,
                        down_m_s: 0.0,
                    },
                    6 => GpsFault::Delay {
                        onset_s,
                        delay_s: fp.delay_s,
                    },
                    7 => GpsFault::Intermittent {
                        onset_s,
                        off_s: fp.int_off_s,
                        on_s: fp.int_on_s,
                    },
                    _ => return UNSUPPORTED,
                };
                let text = format!("Injected GPS failure: {}", fault.kind_name());
                sim.inject_fault(fault);
                self.statustext(now, c::MavSeverity::MAV_SEVERITY_WARNING, &text);
                ACCEPTED
            }
            _ => {
                let _ = FAILED;
                UNSUPPORTED
            }
        }
    }

    // ----- parameters --------------------------------------------------------------------

    fn param_infos(&self, sim: &Simulation) -> Vec<ParamInfo> {
        let mut v = sim.autopilot().params.infos();
        v.extend_from_slice(self.failure.infos());
        v
    }

    fn param_get(&self, sim: &Simulation, name: &str) -> Option<ParamValue> {
        sim.autopilot()
            .params
            .get(name)
            .or_else(|| self.failure.get(name))
    }

    fn param_value(
        &mut self,
        sim: &Simulation,
        now: SimTime,
        link: Option<usize>,
        info: &ParamInfo,
        index: usize,
        count: usize,
    ) {
        let Some(v) = self.param_get(sim, info.name) else {
            return;
        };
        let (value, ty) = match v {
            // INT32 travels bytewise in the float field (PX4, MAVSDK).
            ParamValue::Int(i) => (f32::from_bits(i as u32), 6u32),
            ParamValue::Real(r) => (r, 9u32),
        };
        let msg = M::PARAM_VALUE(c::PARAM_VALUE_DATA {
            param_value: value,
            param_count: count as u16,
            param_index: index as u16,
            param_id: info.name.into(),
            param_type: e(ty),
        });
        self.send(now, link, msg.into());
    }

    fn param_set(&mut self, sim: &mut Simulation, link: usize, d: &c::PARAM_SET_DATA) {
        let now = sim.time();
        let name = char_array_str(d.param_id.as_ref());
        let infos = self.param_infos(sim);
        let Some(index) = infos.iter().position(|i| i.name == name) else {
            self.statustext(
                now,
                c::MavSeverity::MAV_SEVERITY_WARNING,
                &format!("unknown parameter {name}"),
            );
            return;
        };
        let info = infos[index];
        let ty = d.param_type as u32;
        let value = match (info.ty, ty) {
            (ParamType::Int32, 6) => Some(ParamValue::Int(d.param_value.to_bits() as i32)),
            (ParamType::Real32, 9) => Some(ParamValue::Real(d.param_value)),
            _ => None,
        };
        let result = match value {
            None => Err(format!("parameter {name}: wrong type {ty}")),
            Some(v) => {
                let r = if self.failure.get(name.as_str()).is_some() {
                    self.failure.set(&name, v)
                } else {
                    sim.autopilot_mut().params.set(&name, v)
                };
                r.map_err(|e| e.to_string())
            }
        };
        if let Err(text) = result {
            self.statustext(now, c::MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
        // Echo the value now in force (the new one, or the unchanged one on error).
        let n = infos.len();
        self.param_value(sim, now, None, &info, index, n);
        let _ = link;
    }

    // ----- output ------------------------------------------------------------------------

    /// Runs on the simulation clock: autopilot events, streams, RSS readings, mission
    /// transfer retries. Call after every simulation step (or at least every millisecond).
    pub fn poll(&mut self, sim: &mut Simulation) {
        let now = sim.time();
        let dt = self
            .last_poll
            .map(|t| now.0.saturating_sub(t.0) as f64 * 1e-6)
            .unwrap_or(0.0);
        self.last_poll = Some(now);
        self.update_battery(sim, dt);
        while let Some(ev) = sim.autopilot_mut().poll_event() {
            match ev {
                AutopilotEvent::Status(sev, text) => self.statustext(now, severity(sev), &text),
                AutopilotEvent::MissionItemReached(seq) => self.send(
                    now,
                    None,
                    M::MISSION_ITEM_REACHED(c::MISSION_ITEM_REACHED_DATA { seq }).into(),
                ),
                AutopilotEvent::MissionCurrent(_) | AutopilotEvent::MissionFinished => {
                    if let Some(ms) = self.make_message(sim, 42) {
                        for m in ms {
                            self.send(now, None, m);
                        }
                    }
                }
                AutopilotEvent::ModeChanged(_)
                | AutopilotEvent::Armed
                | AutopilotEvent::Disarmed => {
                    if let Some(ms) = self.make_message(sim, 0) {
                        for m in ms {
                            self.send(now, None, m);
                        }
                    }
                }
                AutopilotEvent::TookOff | AutopilotEvent::Landed => {
                    if let Some(ms) = self.make_message(sim, 245) {
                        for m in ms {
                            self.send(now, None, m);
                        }
                    }
                }
            }
        }
        if now.0 >= self.streams_due_us {
            self.poll_streams(sim, now);
        }
        let all = self.rss_enabled.iter().all(|e| *e);
        if self.rss_enabled.iter().any(|e| *e) {
            for i in 0..sim.new_rss().len() {
                let r = sim.new_rss()[i];
                let msg: AnyMessage = dialect::MavMessage::RCAAPF_RSS(dialect::RCAAPF_RSS_DATA {
                    time_usec: r.time.0,
                    rss_dbm: r.rss_dbm as f32,
                    gbs_id: r.gbs_id,
                })
                .into();
                if all {
                    self.send(now, None, msg);
                } else {
                    for link in 0..self.rss_enabled.len() {
                        if self.rss_enabled[link] {
                            self.send(now, Some(link), msg.clone());
                        }
                    }
                }
            }
        }
        transfer::poll(self, sim);
    }

    /// Sends every stream that is due, in (link, id) order, and notes when the next one is.
    ///
    /// A message due on several links in the same poll is built and serialised once: nothing
    /// it is made of changes between the links (`make_message` reads the simulation and the
    /// battery, which a poll does not change), so the later links get the first link's
    /// frame with their own sequence number and CRC, the bytes `make_message` and `encode_v2`
    /// would give. HIGHRES_IMU is the exception (its mean is per link) and is built per link.
    fn poll_streams(&mut self, sim: &Simulation, now: SimTime) {
        let mut due = std::mem::take(&mut self.due);
        let mut sent = std::mem::take(&mut self.sent_streams);
        let mut msgs = std::mem::take(&mut self.msgs);
        self.sent_len = 0;
        due.clear();
        // The due streams in table order, (link, id), and the earliest time of the others.
        let mut next_due_us = u64::MAX;
        for (i, &t_us) in self.streams_next_us.iter().enumerate() {
            if t_us <= now.0 {
                due.push(i);
            } else {
                next_due_us = next_due_us.min(t_us);
            }
        }
        // `make_message` and `queue` leave the table as it is: the indices stay valid.
        for (k, &i) in due.iter().enumerate() {
            let ((link, id), s) = &mut self.streams[i];
            let (link, id) = (*link, *id);
            let iv = s.interval_us.unwrap_or(u64::MAX);
            s.next_us = if s.next_us + iv <= now.0 {
                now.0 + iv
            } else {
                s.next_us + iv
            };
            self.streams_next_us[i] = s.next_us;
            next_due_us = next_due_us.min(s.next_us);
            if id == 105 {
                // The mean since this link's previous HIGHRES_IMU.
                let (a, g, n) = sim.imu_sums();
                let prev = self.imu_prev_sums.entry(link).or_insert((a, g, n));
                let (pa, pg, pn) = *prev;
                self.imu_mean = (n > pn).then(|| {
                    let k = 1.0 / (n - pn) as f64;
                    ((a - pa) * k, (g - pg) * k)
                });
                *prev = (a, g, n);
            }
            if id != 105 && sent[..self.sent_len].iter().any(|(i, _)| *i == id) {
                let extra = codec_extra(id);
                for k in 0..self.sent_len {
                    if sent[k].0 != id {
                        continue;
                    }
                    let mut bytes = self.buffer();
                    bytes.extend_from_slice(&sent[k].1);
                    codec::restamp_v2(&mut bytes, self.seq, extra);
                    self.seq = self.seq.wrapping_add(1);
                    self.queue(now, Some(link), bytes);
                }
                continue;
            }
            msgs.clear();
            if self.make_message_into(sim, id, &mut msgs) {
                for m in &msgs {
                    let mut bytes = self.buffer();
                    codec::encode_v2_with(
                        m,
                        SYSTEM_ID,
                        COMPONENT_ID,
                        self.seq,
                        &mut self.frame_scratch,
                        &mut bytes,
                    );
                    self.seq = self.seq.wrapping_add(1);
                    if id != 105 && due[k + 1..].iter().any(|&j| self.streams[j].0 .1 == id) {
                        // A later link of this poll wants it too: kept in this poll's list,
                        // reusing the buffer an earlier poll left.
                        if let Some((i, b)) = sent.get_mut(self.sent_len) {
                            *i = id;
                            b.clear();
                            b.extend_from_slice(&bytes);
                        } else {
                            sent.push((id, bytes.clone()));
                        }
                        self.sent_len += 1;
                    }
                    self.queue(now, Some(link), bytes);
                }
            }
        }
        self.streams_due_us = next_due_us;
        self.due = due;
        self.sent_streams = sent;
        self.msgs = msgs;
    }

    fn update_battery(&mut self, sim: &Simulation, dt: f64) {
        let current_a = self.battery_current_a(sim);
        self.battery_used_mah += current_a * dt / 3.6;
    }

    /// Battery current (A): 0.4 disarmed, 1 + 14 (thrust / hover thrust)^1.5 armed.
    fn battery_current_a(&self, sim: &Simulation) -> f64 {
        let ap = sim.autopilot();
        let hover = sim.config.airframe.mass_kg * crate::dynamics::GRAVITY_M_S2;
        if ap.armed() {
            1.0 + 14.0 * self.thrust_pow_1_5((ap.attitude_setpoint().thrust_n / hover).max(0.0))
        } else {
            0.4
        }
    }

    /// `x.powf(1.5)`, remembered for the last `x`: it runs every physics step, and the thrust
    /// setpoint changes only when the controller runs.
    fn thrust_pow_1_5(&self, x: f64) -> f64 {
        self.thrust_pow.get_or(x.to_bits(), || x.powf(1.5))
    }

    fn autopilot_version(&self) -> AnyMessage {
        // MISSION_FLOAT 1, PARAM_FLOAT 2, MISSION_INT 4, COMMAND_INT 8, SET_POSITION_TARGET_LOCAL_NED
        // 128, PARAM_ENCODE_BYTEWISE 4096, MAVLINK2 8192, MISSION_FENCE 16384, MISSION_RALLY 32768.
        let caps = 1u64 | 2 | 4 | 8 | 128 | 4096 | 8192 | 16384 | 32768;
        M::AUTOPILOT_VERSION(c::AUTOPILOT_VERSION_DATA {
            capabilities: c::MavProtocolCapability::from_bits_truncate(caps),
            uid: 0x5243_4141_5046_0001,
            flight_sw_version: (1 << 24) | (15 << 16) | 255,
            middleware_sw_version: 0,
            os_sw_version: 0,
            board_version: 0,
            vendor_id: 0,
            product_id: 0,
            flight_custom_version: *b"rcaapf\0\0",
            middleware_custom_version: [0; 8],
            os_custom_version: [0; 8],
            uid2: [0; 18],
        })
        .into()
    }

    fn sys_status_bits(sim: &Simulation) -> (u32, u32) {
        let present = 1
            | 2
            | 4
            | 8
            | 32
            | 1024
            | 2048
            | 4096
            | 8192
            | 16384
            | 32768
            | 0x20_0000
            | 0x200_0000
            | 0x1000_0000;
        let ap = sim.autopilot();
        let gps_ok =
            sim.gps_valid() && !ap.gps_status().hpos_rejected && ap.params.ekf.gps_ctrl & 1 != 0;
        let mut health = present;
        if !gps_ok {
            health &= !32;
        }
        if !(gps_ok && ap.estimate().hpos_valid) {
            health &= !0x1000_0000;
        }
        (present, health)
    }

    /// The message(s) with this id, built from the current state (None: not produced).
    pub(crate) fn make_message(&self, sim: &Simulation, id: u32) -> Option<Vec<AnyMessage>> {
        let mut out = Vec::new();
        self.make_message_into(sim, id, &mut out).then_some(out)
    }

    /// [`Self::make_message`] appending to `out` (false: not produced): the streams reuse
    /// one list instead of allocating one per message.
    fn make_message_into(&self, sim: &Simulation, id: u32, out: &mut Vec<AnyMessage>) -> bool {
        let ap = sim.autopilot();
        let now = sim.time();
        let frame = ap.frame();
        let home = frame.home();
        let est = ap.estimate();
        let boot_ms = now.as_millis_u32();
        fn one(out: &mut Vec<AnyMessage>, m: M) -> bool {
            out.push(AnyMessage::Common(m));
            true
        }
        match id {
            0 => {
                let armed = ap.armed();
                one(
                    out,
                    M::HEARTBEAT(c::HEARTBEAT_DATA {
                        custom_mode: ap.mode().px4_custom_mode(),
                        mavtype: c::MavType::MAV_TYPE_QUADROTOR,
                        autopilot: c::MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: c::MavModeFlag::from_bits_truncate(flight_mode_base(
                            ap.mode(),
                            armed,
                        )),
                        system_status: if armed {
                            c::MavState::MAV_STATE_ACTIVE
                        } else {
                            c::MavState::MAV_STATE_STANDBY
                        },
                        mavlink_version: 3,
                    }),
                )
            }
            1 => {
                let (present, health) = Self::sys_status_bits(sim);
                let voltage = self.battery_voltage_v();
                one(
                    out,
                    M::SYS_STATUS(c::SYS_STATUS_DATA {
                        onboard_control_sensors_present: c::MavSysStatusSensor::from_bits_truncate(
                            present,
                        ),
                        onboard_control_sensors_enabled: c::MavSysStatusSensor::from_bits_truncate(
                            present,
                        ),
                        onboard_control_sensors_health: c::MavSysStatusSensor::from_bits_truncate(
                            health,
                        ),
                        load: 200,
                        voltage_battery: (voltage * 1000.0) as u16,
                        current_battery: (self.battery_current_a(sim) * 100.0) as i16,
                        battery_remaining: self.battery_remaining_pct(),
                        ..Default::default()
                    }),
                )
            }
            2 => one(
                out,
                M::SYSTEM_TIME(c::SYSTEM_TIME_DATA {
                    time_unix_usec: SIM_EPOCH_UNIX_US + now.0,
                    time_boot_ms: boot_ms,
                }),
            ),
            24 => {
                let gps = sim.last_gps();
                let fresh = sim.gps_valid();
                let (lat, lon, alt, vel, cog, eph, epv, sats, fix, hacc, vacc, velacc) = match gps {
                    Some(g) if fresh => {
                        let key = g.pos_ned_m.map(f64::to_bits).into();
                        let geo = self.gps_geo.get_or(key, || frame.to_geo(g.pos_ned_m));
                        let v = g.vel_ned_m_s;
                        let gs = v.xy().norm();
                        (
                            units::deg_to_e7(geo.lat_deg),
                            units::deg_to_e7(geo.lon_deg),
                            units::m_to_mm(home.alt_m - g.pos_ned_m.z),
                            (gs * 100.0).round().min(65534.0) as u16,
                            // Course of the measured velocity at any speed (a receiver's
                            // heading of motion is noisy when slow, never undefined): with
                            // the ground speed it gives back the velocity vector.
                            units::rad_to_cdeg_heading(v.y.atan2(v.x)),
                            (g.eph_m * 100.0).min(65534.0) as u16,
                            (g.epv_m * 100.0).min(65534.0) as u16,
                            g.satellites,
                            g.fix_type as u32,
                            (g.eph_m * 1000.0) as u32,
                            (g.epv_m * 1000.0) as u32,
                            (g.s_acc_m_s * 1000.0) as u32,
                        )
                    }
                    _ => (0, 0, 0, 0, 0, u16::MAX, u16::MAX, 0, 1, 0, 0, 0),
                };
                one(
                    out,
                    M::GPS_RAW_INT(c::GPS_RAW_INT_DATA {
                        time_usec: gps.map(|g| g.time.0).unwrap_or(now.0),
                        lat,
                        lon,
                        alt,
                        eph,
                        epv,
                        vel,
                        cog,
                        fix_type: e(fix),
                        satellites_visible: sats,
                        alt_ellipsoid: alt,
                        h_acc: hacc,
                        v_acc: vacc,
                        vel_acc: velacc,
                        hdg_acc: 0,
                        yaw: 0,
                    }),
                )
            }
            30 => {
                let (r, p, y) = est.q_nb.euler_angles();
                let w = est.omega_b_rad_s;
                one(
                    out,
                    M::ATTITUDE(c::ATTITUDE_DATA {
                        time_boot_ms: boot_ms,
                        roll: r as f32,
                        pitch: p as f32,
                        yaw: y as f32,
                        rollspeed: w.x as f32,
                        pitchspeed: w.y as f32,
                        yawspeed: w.z as f32,
                    }),
                )
            }
            31 => {
                let q = est.q_nb.quaternion();
                let w = est.omega_b_rad_s;
                one(
                    out,
                    M::ATTITUDE_QUATERNION(c::ATTITUDE_QUATERNION_DATA {
                        time_boot_ms: boot_ms,
                        q1: q.w as f32,
                        q2: q.i as f32,
                        q3: q.j as f32,
                        q4: q.k as f32,
                        rollspeed: w.x as f32,
                        pitchspeed: w.y as f32,
                        yawspeed: w.z as f32,
                        repr_offset_q: [0.0; 4],
                    }),
                )
            }
            32 => {
                if !est.hpos_valid {
                    return true;
                }
                let (p, v) = (est.pos_ned_m, est.vel_ned_m_s);
                one(
                    out,
                    M::LOCAL_POSITION_NED(c::LOCAL_POSITION_NED_DATA {
                        time_boot_ms: boot_ms,
                        x: p.x as f32,
                        y: p.y as f32,
                        z: p.z as f32,
                        vx: v.x as f32,
                        vy: v.y as f32,
                        vz: v.z as f32,
                    }),
                )
            }
            33 => {
                if !est.hpos_valid {
                    return true;
                }
                let geo = frame.to_geo(est.pos_ned_m);
                let v = est.vel_ned_m_s;
                one(
                    out,
                    M::GLOBAL_POSITION_INT(c::GLOBAL_POSITION_INT_DATA {
                        time_boot_ms: boot_ms,
                        lat: units::deg_to_e7(geo.lat_deg),
                        lon: units::deg_to_e7(geo.lon_deg),
                        alt: units::m_to_mm(home.alt_m - est.pos_ned_m.z),
                        relative_alt: units::m_to_mm(-est.pos_ned_m.z),
                        vx: units::m_s_to_cm_s(v.x),
                        vy: units::m_s_to_cm_s(v.y),
                        vz: units::m_s_to_cm_s(v.z),
                        hdg: units::rad_to_cdeg_heading(crate::dynamics::euler_yaw_rad(&est.q_nb)),
                    }),
                )
            }
            42 => {
                let total = ap.mission().len() as u16;
                let state = if total == 0 {
                    1
                } else if ap.mission_finished() {
                    5
                } else if ap.mode() == FlightMode::Mission && ap.armed() {
                    3
                } else if ap.mission_seq() > 0 {
                    4
                } else {
                    2
                };
                one(
                    out,
                    M::MISSION_CURRENT(c::MISSION_CURRENT_DATA {
                        seq: ap.mission_seq(),
                        total,
                        mission_state: e(state),
                        mission_mode: (ap.mode() == FlightMode::Mission) as u8,
                        mission_id: self.stores.opaque_id(0),
                        fence_id: self.stores.opaque_id(1),
                        rally_points_id: self.stores.opaque_id(2),
                    }),
                )
            }
            105 => {
                let Some(imu) = sim.last_imu() else {
                    return false;
                };
                let baro = sim.last_baro();
                let (a, g) = self
                    .imu_mean
                    .unwrap_or((imu.accel_b_m_s2, imu.gyro_b_rad_s));
                // A 0.5 gauss field pointing north, dip ignored, in the body frame.
                let m_b = est.q_nb.inverse() * Vector3::new(0.5, 0.0, 0.0);
                let alt = baro.map(|b| b.alt_m).unwrap_or(0.0);
                let (base, exponent) = (1.0 - 2.25577e-5 * (home.alt_m + alt), 5.25588f64);
                let pressure_hpa = 1013.25
                    * self
                        .pressure_pow
                        .get_or((base.to_bits(), exponent.to_bits()), || base.powf(exponent));
                one(
                    out,
                    M::HIGHRES_IMU(c::HIGHRES_IMU_DATA {
                        time_usec: imu.time.0,
                        xacc: a.x as f32,
                        yacc: a.y as f32,
                        zacc: a.z as f32,
                        xgyro: g.x as f32,
                        ygyro: g.y as f32,
                        zgyro: g.z as f32,
                        xmag: m_b.x as f32,
                        ymag: m_b.y as f32,
                        zmag: m_b.z as f32,
                        abs_pressure: pressure_hpa as f32,
                        diff_pressure: 0.0,
                        pressure_alt: (home.alt_m + alt) as f32,
                        temperature: 25.0,
                        fields_updated: c::HighresImuUpdatedFlags::from_bits_truncate(0x1FFF),
                        id: 0,
                    }),
                )
            }
            108 => {
                let t = sim.truth();
                let q = t.q_nb.quaternion();
                let (r, p, y) = t.euler_rad();
                let geo = frame.to_geo(t.pos_ned_m);
                let a_b = t.q_nb.inverse() * t.acc_ned_m_s2;
                let w = t.omega_b_rad_s;
                one(
                    out,
                    M::SIM_STATE(c::SIM_STATE_DATA {
                        q1: q.w as f32,
                        q2: q.i as f32,
                        q3: q.j as f32,
                        q4: q.k as f32,
                        roll: r as f32,
                        pitch: p as f32,
                        yaw: y as f32,
                        xacc: a_b.x as f32,
                        yacc: a_b.y as f32,
                        zacc: a_b.z as f32,
                        xgyro: w.x as f32,
                        ygyro: w.y as f32,
                        zgyro: w.z as f32,
                        lat: geo.lat_deg as f32,
                        lon: geo.lon_deg as f32,
                        alt: (home.alt_m - t.pos_ned_m.z) as f32,
                        std_dev_horz: 0.0,
                        std_dev_vert: 0.0,
                        vn: t.vel_ned_m_s.x as f32,
                        ve: t.vel_ned_m_s.y as f32,
                        vd: t.vel_ned_m_s.z as f32,
                        lat_int: units::deg_to_e7(geo.lat_deg),
                        lon_int: units::deg_to_e7(geo.lon_deg),
                    }),
                )
            }
            141 => {
                let alt_local = -est.pos_ned_m.z;
                one(
                    out,
                    M::ALTITUDE(c::ALTITUDE_DATA {
                        time_usec: now.0,
                        altitude_monotonic: (home.alt_m
                            + sim.last_baro().map(|b| b.alt_m).unwrap_or(alt_local))
                            as f32,
                        altitude_amsl: (home.alt_m + alt_local) as f32,
                        altitude_local: alt_local as f32,
                        altitude_relative: alt_local as f32,
                        altitude_terrain: f32::NAN,
                        bottom_clearance: f32::NAN,
                    }),
                )
            }
            147 => {
                let v = self.battery_voltage_v();
                let mut cells = [u16::MAX; 10];
                for c in cells.iter_mut().take(4) {
                    *c = (v / 4.0 * 1000.0) as u16;
                }
                one(
                    out,
                    M::BATTERY_STATUS(c::BATTERY_STATUS_DATA {
                        current_consumed: self.battery_used_mah as i32,
                        energy_consumed: -1,
                        temperature: i16::MAX,
                        voltages: cells,
                        current_battery: (self.battery_current_a(sim) * 100.0) as i16,
                        id: 0,
                        battery_function: c::MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                        mavtype: c::MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                        battery_remaining: self.battery_remaining_pct(),
                        time_remaining: 0,
                        charge_state: c::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                        voltages_ext: [0; 4],
                        mode: c::MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
                        fault_bitmask: c::MavBatteryFault::empty(),
                    }),
                )
            }
            148 => {
                out.push(self.autopilot_version());
                true
            }
            242 => one(
                out,
                M::HOME_POSITION(c::HOME_POSITION_DATA {
                    latitude: units::deg_to_e7(home.lat_deg),
                    longitude: units::deg_to_e7(home.lon_deg),
                    altitude: units::m_to_mm(home.alt_m),
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    q: [1.0, 0.0, 0.0, 0.0],
                    approach_x: 0.0,
                    approach_y: 0.0,
                    approach_z: 0.0,
                    time_usec: now.0,
                }),
            ),
            245 => {
                let landed = match ap.landed_state() {
                    LandedState::OnGround => 1,
                    LandedState::InAir => 2,
                    LandedState::Takeoff => 3,
                    LandedState::Landing => 4,
                };
                one(
                    out,
                    M::EXTENDED_SYS_STATE(c::EXTENDED_SYS_STATE_DATA {
                        vtol_state: c::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                        landed_state: e(landed),
                    }),
                )
            }
            52601 => {
                let gbs = &sim.config.world.gbs;
                let mut cache = self.gbs_geo.borrow_mut();
                cache.truncate(gbs.len());
                cache.resize_with(gbs.len(), Last::default);
                out.extend(gbs.iter().zip(cache.iter()).map(|(g, last)| {
                    let key = [g.pos_ned_m.x.to_bits(), g.pos_ned_m.y.to_bits()];
                    let geo = last.get_or(key, || {
                        frame.to_geo(Vector3::new(g.pos_ned_m.x, g.pos_ned_m.y, 0.0))
                    });
                    dialect::MavMessage::RCAAPF_GBS(dialect::RCAAPF_GBS_DATA {
                        lat: units::deg_to_e7(geo.lat_deg),
                        lon: units::deg_to_e7(geo.lon_deg),
                        north_m: g.pos_ned_m.x as f32,
                        east_m: g.pos_ned_m.y as f32,
                        up_m: -g.pos_ned_m.z as f32,
                        p0_dbm: g.path_loss.p0_dbm as f32,
                        alpha: g.path_loss.alpha as f32,
                        gbs_id: g.id,
                        count: gbs.len() as u8,
                    })
                    .into()
                }));
                true
            }
            _ => false,
        }
    }

    fn battery_voltage_v(&self) -> f64 {
        // 4S 5000 mAh LiPo: 16.8 V full, ~14.0 V empty, roughly linear in between.
        16.8 - 2.8 * (self.battery_used_mah / 5000.0).clamp(0.0, 1.0)
    }

    fn battery_remaining_pct(&self) -> i8 {
        (100.0 * (1.0 - self.battery_used_mah / 5000.0)).clamp(0.0, 100.0) as i8
    }

    /// The mission, fence and rally lists the vehicle holds.
    pub fn stores_ref(&self) -> &MissionStores {
        &self.stores
    }

    pub(crate) fn stores(&mut self) -> &mut MissionStores {
        &mut self.stores
    }

    /// Queues a STATUSTEXT (warning) on every link.
    pub fn status_text(&mut self, now: SimTime, text: &str) {
        self.statustext(now, c::MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    pub(crate) fn status(&mut self, now: SimTime, text: &str) {
        self.statustext(now, c::MavSeverity::MAV_SEVERITY_WARNING, text);
    }
}

/// The bytes [`reframe_into`] gives for `f` (decoded from `datagram`) into `out` (cleared
/// first): the frame as it came
/// when they are the same (MAVLink 1, or MAVLink 2 with no incompatibility or compatibility
/// flag, hence no signature: the header fields, the payload and, checked on decode with the
/// same CRC_EXTRA, the CRC are what `reframe_into` writes), without computing the CRC again.
fn forward_into(f: &Frame, datagram: &[u8], out: &mut Vec<u8>) {
    match datagram.get(f.raw.clone()) {
        Some(raw) if f.header.version == 1 || raw.get(2..4) == Some(&[0, 0]) => {
            out.clear();
            out.extend_from_slice(raw);
        }
        _ => reframe_into(f, out),
    }
}

/// A received frame re-serialised into `out` (cleared first) for the tlog and forwarding (the
/// bytes as they came, minus any signature).
fn reframe_into(f: &Frame, out: &mut Vec<u8>) {
    let id = f.header.message_id;
    let extra = codec_extra(id);
    out.clear();
    out.reserve(10 + f.payload.len() + 2);
    if f.header.version == 1 {
        out.extend_from_slice(&[
            0xFE,
            f.payload.len() as u8,
            f.header.sequence,
            f.header.system_id,
            f.header.component_id,
            id as u8,
        ]);
        out.extend_from_slice(&f.payload);
        let crc = codec::calculate_crc(&out[1..], extra);
        out.extend_from_slice(&crc.to_le_bytes());
    } else {
        out.extend_from_slice(&[
            0xFD,
            f.payload.len() as u8,
            0,
            0,
            f.header.sequence,
            f.header.system_id,
            f.header.component_id,
            (id & 0xFF) as u8,
            ((id >> 8) & 0xFF) as u8,
            ((id >> 16) & 0xFF) as u8,
        ]);
        out.extend_from_slice(&f.payload);
        let crc = codec::calculate_crc(&out[1..], extra);
        out.extend_from_slice(&crc.to_le_bytes());
    }
}

fn codec_extra(id: u32) -> u8 {
    use mavlink_core::Message;
    if dialect::MavMessage::default_message_from_id(id).is_some() {
        dialect::MavMessage::extra_crc(id)
    } else {
        M::extra_crc(id)
    }
}

fn char_array_str(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// A message timestamp (µs since boot) taken at face value when plausible, else now.
fn stamp(now: SimTime, usec: u64) -> SimTime {
    if usec > 0 && usec <= now.0 && now.0 - usec < 1_000_000 {
        SimTime(usec)
    } else {
        now
    }
}

fn geo_from_float(sim: &Simulation, lat: f64, lon: f64, alt_amsl: f32) -> Option<GeoPoint> {
    let _ = sim;
    Some(GeoPoint::new(lat, lon, alt_amsl as f64))
}

fn geo_from_int(sim: &Simulation, x: i32, y: i32, z: f32, frame: u8) -> Option<GeoPoint> {
    let home_alt = sim.autopilot().frame().home().alt_m;
    let alt = match frame {
        0 | 5 => z as f64,
        3 | 6 => z as f64 + home_alt,
        _ => return None,
    };
    let lat = if x == i32::MAX {
        f64::NAN
    } else {
        units::e7_to_deg(x)
    };
    let lon = if y == i32::MAX {
        f64::NAN
    } else {
        units::e7_to_deg(y)
    };
    Some(GeoPoint::new(lat, lon, alt))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forwarded_frames_are_the_bytes_of_the_reframing() {
        // Given datagrams of MAVLink 1 and 2 frames (one with a signature, one with a
        // compatibility flag, an ODOMETRY as the companion sends it) behind some garbage,
        // When each decoded frame is forwarded, Then its bytes are the re-serialisation's.
        let odo = M::ODOMETRY(c::ODOMETRY_DATA {
            time_usec: 123_456_789,
            x: 1.5,
            y: -2.25,
            z: -10.0,
            q: [1.0, 0.0, 0.0, 0.0],
            vx: 0.5,
            pose_covariance: [0.1; 21],
            velocity_covariance: [0.2; 21],
            ..Default::default()
        });
        let hb = M::HEARTBEAT(c::HEARTBEAT_DATA::default());
        let v2 = codec::encode_v2(&odo.clone().into(), 1, 197, 42);
        let mut signed = codec::encode_v2(&hb.clone().into(), 255, 190, 7);
        signed[2] = 0x01;
        let crc = codec::calculate_crc(&signed[1..signed.len() - 2], codec_extra(0));
        let n = signed.len();
        signed[n - 2..].copy_from_slice(&crc.to_le_bytes());
        signed.extend_from_slice(&[0xAB; 13]);
        let mut compat = codec::encode_v2(&hb.clone().into(), 255, 190, 8);
        compat[3] = 0x04;
        let crc = codec::calculate_crc(&compat[1..compat.len() - 2], codec_extra(0));
        let n = compat.len();
        compat[n - 2..].copy_from_slice(&crc.to_le_bytes());
        let v1 = codec::encode_v1(&hb, 255, 190, 9);
        let mut datagram = vec![0x00, 0x11];
        for f in [&v2, &signed, &compat, &v1, &v2] {
            datagram.extend_from_slice(f);
        }
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&datagram, &mut frames, &mut errors);
        assert_eq!(frames.len(), 5, "{errors:?}");
        for f in &frames {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            forward_into(f, &datagram, &mut a);
            reframe_into(f, &mut b);
            assert_eq!(a, b, "{:?}", f.header);
        }
        // The unflagged frames are forwarded as they came.
        assert_eq!(&datagram[frames[0].raw.clone()], &v2[..]);
        assert_eq!(&datagram[frames[3].raw.clone()], &v1[..]);
    }
}
