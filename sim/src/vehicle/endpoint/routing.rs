//! Frames in: decoding, the targets that are ours, forwarding to the other links (MAVLink
//! routing as PX4 does it), and the dispatch of each message to the part that handles it.

use mavlink::dialects::common::MavMessage as M;
use nalgebra::{Vector2, Vector3};

use super::{Outgoing, VehicleEndpoint, COMPONENT_ID, OUTBOX_MAX, SYSTEM_ID};
use crate::autopilot::FlightMode;
use crate::control::PositionSetpoint;
use crate::runner::Simulation;
use crate::time::SimTime;
use rcaapf_mav::codec::{self, AnyMessage, DecodeError, Frame};
use rcaapf_mav::dialect;
use rcaapf_mav::signing::VerifyError;

impl VehicleEndpoint {
    /// A datagram that arrived on `link`.
    pub fn handle_datagram(&mut self, sim: &mut Simulation, link: usize, bytes: &[u8]) {
        self.handle_datagram_from(sim, link, 0, bytes);
    }

    /// A datagram that arrived on `link` from peer `peer` (a number the transport gives each
    /// sender of a link, 0 for the link as a whole): what answers a request of that peer
    /// alone (a parameter list transfer) goes to it only ([`Outgoing::peer`]).
    pub fn handle_datagram_from(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        peer: u32,
        bytes: &[u8],
    ) {
        self.peer = peer;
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
                DecodeError::UnknownIncompatFlags(_) => self.stats.unknown_incompat_flags += 1,
            }
        }
        if let Some(s) = self.signing.as_mut() {
            s.set_clock(now);
        }
        for f in &frames {
            if !self.signature_ok(bytes, f) {
                continue;
            }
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
                if self.signing.is_some() {
                    // Signed frames go on with their signature (the other side checks it).
                    out.extend_from_slice(bytes.get(f.raw.clone()).unwrap_or_default());
                } else {
                    forward_into(f, bytes, &mut out);
                }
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
                        peer: None,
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

    /// Whether frame `f` of `datagram` passes the signing check (always, with signing off);
    /// a refused frame is counted by cause.
    fn signature_ok(&mut self, datagram: &[u8], f: &Frame) -> bool {
        let Some(s) = self.signing.as_mut() else {
            return true;
        };
        match s
            .verifier
            .verify(datagram.get(f.raw.clone()).unwrap_or_default())
        {
            Ok(_) => true,
            Err(VerifyError::Unsigned { .. }) => {
                self.stats.unsigned += 1;
                false
            }
            Err(VerifyError::BadSignature) => {
                self.stats.bad_signature += 1;
                false
            }
            Err(VerifyError::Replayed { .. } | VerifyError::TooFarAhead { .. }) => {
                self.stats.replayed += 1;
                false
            }
        }
    }

    pub(super) fn for_us(&mut self, sys: u8, comp: u8) -> bool {
        let ok = (sys == 0 || sys == SYSTEM_ID) && (comp == 0 || comp == COMPONENT_ID);
        if !ok {
            self.stats.ignored_other_target += 1;
        }
        ok
    }

    fn handle_message(&mut self, sim: &mut Simulation, link: usize, f: &Frame, m: &M) {
        let now = sim.time();
        match m {
            M::HEARTBEAT(_) | M::PING(_) | M::SYSTEM_TIME(_) => {}
            M::FILE_TRANSFER_PROTOCOL(d) if self.for_us(d.target_system, d.target_component) => {
                self.ftp_reply(now, link, f, &d.payload);
            }
            M::COMMAND_LONG(d) if self.for_us(d.target_system, d.target_component) => {
                self.command_long(sim, link, f, d);
            }
            M::COMMAND_INT(d) if self.for_us(d.target_system, d.target_component) => {
                self.command_int(sim, link, f, d);
            }
            M::SET_MODE(d) if (d.target_system == SYSTEM_ID || d.target_system == 0) => {
                let main = ((d.custom_mode >> 16) & 0xFF) as u8;
                let sub = ((d.custom_mode >> 24) & 0xFF) as u8;
                if let Some(mode) = FlightMode::from_px4_main_sub(main, sub) {
                    let _ = sim.autopilot_mut().set_mode(mode);
                }
            }
            M::PARAM_REQUEST_LIST(d) if self.for_us(d.target_system, d.target_component) => {
                self.param_request_list(sim, link);
            }
            M::PARAM_REQUEST_READ(d) if self.for_us(d.target_system, d.target_component) => {
                self.param_request_read(sim, link, d);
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
                let mut actions = Vec::new();
                self.stores.handle(sim, link, f, m, &mut actions);
                self.carry_out(sim, now, actions);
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
                    // MAV_FRAME_LOCAL_NED (1), ESTIM_NED (18), LOCAL_FRD (20): the NED-like local
                    // frames; LOCAL_FLU (21) and the others are not taken.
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

pub(super) fn codec_extra(id: u32) -> u8 {
    use mavlink_core::Message;
    if dialect::MavMessage::default_message_from_id(id).is_some() {
        dialect::MavMessage::extra_crc(id)
    } else {
        M::extra_crc(id)
    }
}

/// A message timestamp (µs since boot) taken at face value when plausible, else now.
fn stamp(now: SimTime, usec: u64) -> SimTime {
    if usec > 0 && usec <= now.0 && now.0 - usec < 1_000_000 {
        SimTime(usec)
    } else {
        now
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common as c;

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
