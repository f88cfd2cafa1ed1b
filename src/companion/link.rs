//! Client side of the MAVLink protocols the companion (and scripted ground stations) need,
//! sans-IO: commands with acknowledgement and retries, parameter writes confirmed by their
//! echo, mission download and upload. Time is the vehicle's (simulation) time, in µs.

use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_mav::signing::{self, Signing, SigningKey, VerifyError};

pub(crate) fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

/// Retry period of commands, parameter writes and mission transfers (µs of vehicle time).
pub const RETRY_US: u64 = 500_000;
/// Attempts in a row without an answer before giving up: at 20 % loss each way a round trip
/// fails with probability 0.36, ten in a row with 4e-5.
pub const ATTEMPTS: u32 = 10;

/// Frames out, with our identity and sequence numbers.
#[derive(Debug, Clone)]
pub struct Outbox {
    pub system_id: u8,
    pub component_id: u8,
    /// The (system, component) its requests are addressed to. Default (1, 1).
    pub target: (u8, u8),
    seq: u8,
    frames: std::collections::VecDeque<Vec<u8>>,
    /// How long an operation waits for its answer before it asks again (µs of vehicle time).
    /// Default [`RETRY_US`].
    pub retry_us: u64,
}

impl Outbox {
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            target: (1, 1),
            seq: 0,
            frames: Default::default(),
            retry_us: RETRY_US,
        }
    }
    /// Attempts before an operation gives up: [`ATTEMPTS`] at [`RETRY_US`], as many more as a
    /// shorter `retry_us` fits in the same time.
    pub fn max_attempts(&self) -> u32 {
        let t = u64::from(ATTEMPTS) * RETRY_US;
        let n = t.div_ceil(self.retry_us.max(1)).max(u64::from(ATTEMPTS));
        u32::try_from(n).unwrap_or(u32::MAX)
    }
    pub fn send(&mut self, m: impl Into<AnyMessage>) {
        let bytes = codec::encode_v2(&m.into(), self.system_id, self.component_id, self.seq);
        self.seq = self.seq.wrapping_add(1);
        if self.frames.len() >= 4096 {
            self.frames.pop_front();
        }
        self.frames.push_back(bytes);
    }
    pub fn pop(&mut self) -> Option<Vec<u8>> {
        self.frames.pop_front()
    }
}

/// An operation that completes, fails, or is still under way.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress<T> {
    Pending,
    Done(T),
    Failed(String),
}

/// A COMMAND_LONG awaiting its ACK.
#[derive(Debug, Clone)]
pub struct PendingCommand {
    pub command: u16,
    params: [f32; 7],
    sent_us: u64,
    attempts: u32,
}

impl PendingCommand {
    pub fn start(out: &mut Outbox, now_us: u64, command: u16, params: [f32; 7]) -> Self {
        let mut p = Self {
            command,
            params,
            sent_us: now_us,
            attempts: 0,
        };
        p.send(out, now_us);
        p
    }
    /// The command's parameters.
    pub fn params(&self) -> [f32; 7] {
        self.params
    }

    fn send(&mut self, out: &mut Outbox, now_us: u64) {
        let p = self.params;
        out.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: e(self.command as u32),
            target_system: out.target.0,
            target_component: out.target.1,
            confirmation: self.attempts.min(255) as u8,
        }));
        self.sent_us = now_us;
        self.attempts += 1;
    }
    /// Feeds a message; `Done(result)` on our ACK.
    pub fn on_message(&mut self, m: &M) -> Progress<u32> {
        match m {
            M::COMMAND_ACK(a) if a.command as u32 == self.command as u32 => match a.result as u32 {
                5 => Progress::Pending, // IN_PROGRESS
                0 => Progress::Done(0),
                r => Progress::Failed(format!(
                    "command {} refused with MAV_RESULT {r}",
                    self.command
                )),
            },
            _ => Progress::Pending,
        }
    }
    pub fn poll(&mut self, out: &mut Outbox, now_us: u64) -> Progress<u32> {
        if now_us.saturating_sub(self.sent_us) < out.retry_us {
            return Progress::Pending;
        }
        if self.attempts >= out.max_attempts() {
            return Progress::Failed(format!("command {} not acknowledged", self.command));
        }
        self.send(out, now_us);
        Progress::Pending
    }
}

/// A PARAM_SET confirmed by the PARAM_VALUE echo of the same value.
#[derive(Debug, Clone)]
pub struct PendingParam {
    pub name: String,
    value_bits: u32,
    ty: u32,
    sent_us: u64,
    attempts: u32,
}

impl PendingParam {
    /// An INT32 write (carried bytewise).
    pub fn int(out: &mut Outbox, now_us: u64, name: &str, value: i32) -> Self {
        let mut p = Self {
            name: name.to_string(),
            value_bits: value as u32,
            ty: 6,
            sent_us: now_us,
            attempts: 0,
        };
        p.send(out, now_us);
        p
    }
    pub fn real(out: &mut Outbox, now_us: u64, name: &str, value: f32) -> Self {
        let mut p = Self {
            name: name.to_string(),
            value_bits: value.to_bits(),
            ty: 9,
            sent_us: now_us,
            attempts: 0,
        };
        p.send(out, now_us);
        p
    }
    fn send(&mut self, out: &mut Outbox, now_us: u64) {
        out.send(M::PARAM_SET(c::PARAM_SET_DATA {
            param_value: f32::from_bits(self.value_bits),
            target_system: out.target.0,
            target_component: out.target.1,
            param_id: self.name.as_str().into(),
            param_type: e(self.ty),
        }));
        self.sent_us = now_us;
        self.attempts += 1;
    }
    pub fn on_message(&mut self, m: &M) -> Progress<()> {
        match m {
            M::PARAM_VALUE(v) => {
                let name = String::from_utf8_lossy(v.param_id.as_ref())
                    .trim_end_matches('\0')
                    .to_string();
                if name == self.name && v.param_value.to_bits() == self.value_bits {
                    Progress::Done(())
                } else {
                    Progress::Pending
                }
            }
            _ => Progress::Pending,
        }
    }
    pub fn poll(&mut self, out: &mut Outbox, now_us: u64) -> Progress<()> {
        if now_us.saturating_sub(self.sent_us) < out.retry_us {
            return Progress::Pending;
        }
        if self.attempts >= out.max_attempts() {
            return Progress::Failed(format!("parameter {} not confirmed", self.name));
        }
        self.send(out, now_us);
        Progress::Pending
    }
}

/// Downloads one list (mission, fence or rally).
#[derive(Debug, Clone)]
pub struct Download {
    pub mission_type: u8,
    count: Option<u16>,
    items: Vec<c::MISSION_ITEM_INT_DATA>,
    sent_us: u64,
    attempts: u32,
}

impl Download {
    pub fn start(out: &mut Outbox, now_us: u64, mission_type: u8) -> Self {
        let mut d = Self {
            mission_type,
            count: None,
            items: Vec::new(),
            sent_us: now_us,
            attempts: 0,
        };
        d.request(out, now_us);
        d
    }
    fn request(&mut self, out: &mut Outbox, now_us: u64) {
        let t = e(self.mission_type as u32);
        match self.count {
            None => out.send(M::MISSION_REQUEST_LIST(c::MISSION_REQUEST_LIST_DATA {
                target_system: out.target.0,
                target_component: out.target.1,
                mission_type: t,
            })),
            Some(_) => out.send(M::MISSION_REQUEST_INT(c::MISSION_REQUEST_INT_DATA {
                // Below the announced count, a u16, while items are asked for.
                seq: u16::try_from(self.items.len()).unwrap_or(u16::MAX),
                target_system: out.target.0,
                target_component: out.target.1,
                mission_type: t,
            })),
        }
        self.sent_us = now_us;
        self.attempts += 1;
    }
    pub fn on_message(
        &mut self,
        out: &mut Outbox,
        now_us: u64,
        m: &M,
    ) -> Progress<Vec<c::MISSION_ITEM_INT_DATA>> {
        match m {
            M::MISSION_COUNT(cnt)
                if cnt.mission_type as u32 == self.mission_type as u32 && self.count.is_none() =>
            {
                self.count = Some(cnt.count);
                self.attempts = 0;
                if cnt.count == 0 {
                    return Progress::Done(Vec::new());
                }
                self.request(out, now_us);
            }
            M::MISSION_ITEM_INT(it)
                if it.mission_type as u32 == self.mission_type as u32
                    && Some(it.seq as usize) == Some(self.items.len())
                    && self.count.is_some() =>
            {
                self.items.push(it.clone());
                self.attempts = 0;
                if self.count.map(usize::from) == Some(self.items.len()) {
                    out.send(M::MISSION_ACK(c::MISSION_ACK_DATA {
                        target_system: out.target.0,
                        target_component: out.target.1,
                        mavtype: e(0),
                        mission_type: e(self.mission_type as u32),
                        opaque_id: 0,
                    }));
                    return Progress::Done(std::mem::take(&mut self.items));
                }
                self.request(out, now_us);
            }
            _ => {}
        }
        Progress::Pending
    }
    pub fn poll(
        &mut self,
        out: &mut Outbox,
        now_us: u64,
    ) -> Progress<Vec<c::MISSION_ITEM_INT_DATA>> {
        if now_us.saturating_sub(self.sent_us) < out.retry_us {
            return Progress::Pending;
        }
        if self.attempts >= out.max_attempts() {
            return Progress::Failed(format!(
                "download of list type {} timed out",
                self.mission_type
            ));
        }
        self.request(out, now_us);
        Progress::Pending
    }
}

/// Why a list cannot be uploaded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UploadError {
    #[error("a list of {count} items: more than the {max} a MAVLink MISSION_COUNT can carry")]
    TooManyItems { count: usize, max: usize },
}

/// Uploads one list; the vehicle keeps its previous list unless this completes.
#[derive(Debug, Clone)]
pub struct Upload {
    pub mission_type: u8,
    items: Vec<c::MISSION_ITEM_INT_DATA>,
    /// `items.len()`, as MISSION_COUNT carries it.
    count: u16,
    sent_us: u64,
    attempts: u32,
    /// Whether the last item has gone out: an accepting MISSION_ACK before it is a late one
    /// of an earlier upload (duplicated or reordered on the link), not this one's.
    last_sent: bool,
    /// The item last sent on request, if any: what a silence repeats.
    sent_seq: Option<u16>,
}

impl Upload {
    /// Sends MISSION_COUNT for `items` and waits for the vehicle's requests.
    ///
    /// # Errors
    /// [`UploadError::TooManyItems`] (nothing sent) for more than 65,535 items.
    pub fn start(
        out: &mut Outbox,
        now_us: u64,
        mission_type: u8,
        items: Vec<c::MISSION_ITEM_INT_DATA>,
    ) -> Result<Self, UploadError> {
        let count = u16::try_from(items.len()).map_err(|_| UploadError::TooManyItems {
            count: items.len(),
            max: u16::MAX as usize,
        })?;
        let mut u = Self {
            mission_type,
            items,
            count,
            sent_us: now_us,
            attempts: 0,
            last_sent: count == 0,
            sent_seq: None,
        };
        u.count(out, now_us);
        Ok(u)
    }
    fn count(&mut self, out: &mut Outbox, now_us: u64) {
        out.send(M::MISSION_COUNT(c::MISSION_COUNT_DATA {
            count: self.count,
            target_system: out.target.0,
            target_component: out.target.1,
            mission_type: e(self.mission_type as u32),
            opaque_id: 0,
        }));
        self.sent_us = now_us;
        self.attempts += 1;
    }
    pub fn on_message(&mut self, out: &mut Outbox, now_us: u64, m: &M) -> Progress<()> {
        match m {
            M::MISSION_REQUEST_INT(r) if r.mission_type as u32 == self.mission_type as u32 => {
                // A request for an item there is not leaves the count of tries as it is.
                let sent = self.send_item(out, now_us, r.seq);
                if sent {
                    self.attempts = 0;
                }
            }
            M::MISSION_ACK(a) if a.mission_type as u32 == self.mission_type as u32 => {
                return match a.mavtype as u32 {
                    0 if !self.last_sent => Progress::Pending,
                    0 => Progress::Done(()),
                    r => Progress::Failed(format!("upload rejected with MAV_MISSION_RESULT {r}")),
                };
            }
            _ => {}
        }
        Progress::Pending
    }
    /// Item `seq` to the vehicle; `false` (nothing sent) when there is no such item.
    fn send_item(&mut self, out: &mut Outbox, now_us: u64, seq: u16) -> bool {
        let Some(it) = self.items.get(usize::from(seq)) else {
            return false;
        };
        let mut it = it.clone();
        it.seq = seq;
        it.target_system = out.target.0;
        it.target_component = out.target.1;
        it.mission_type = e(self.mission_type as u32);
        out.send(M::MISSION_ITEM_INT(it));
        self.sent_us = now_us;
        self.sent_seq = Some(seq);
        self.last_sent |= usize::from(seq) + 1 == self.items.len();
        true
    }

    pub fn poll(&mut self, out: &mut Outbox, now_us: u64) -> Progress<()> {
        // The vehicle drives an upload with its requests; we only speak again when it has said
        // nothing for a while: the count again before its first request (a lost MISSION_COUNT;
        // once it has asked, a count would start the transfer over), else the item last sent
        // (a lost item or request: it asks again for the one it needs; after the last one, a
        // lost MISSION_ACK: it acknowledges again).
        if now_us.saturating_sub(self.sent_us) < 2 * out.retry_us {
            return Progress::Pending;
        }
        if self.attempts >= out.max_attempts() {
            return Progress::Failed("upload timed out".into());
        }
        match self.sent_seq {
            // After half the tries in silence (5 s) the vehicle has most likely dropped the
            // transfer, as a vehicle does after 5 s without progress: the count again starts
            // it over.
            Some(seq) if 2 * self.attempts < out.max_attempts() => {
                self.send_item(out, now_us, seq);
                self.attempts += 1;
            }
            _ => {
                self.sent_seq = None;
                self.count(out, now_us);
            }
        }
        Progress::Pending
    }
}

/// A mission item at a position (relative altitude frame).
pub fn waypoint_item(
    command: u16,
    lat_deg: f64,
    lon_deg: f64,
    alt_rel_m: f32,
    params: [f32; 4],
) -> c::MISSION_ITEM_INT_DATA {
    c::MISSION_ITEM_INT_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        x: rcaapf_mav::geo::units::deg_to_e7(lat_deg),
        y: rcaapf_mav::geo::units::deg_to_e7(lon_deg),
        z: alt_rel_m,
        seq: 0,
        command: e(command as u32),
        target_system: 1,
        target_component: 1,
        frame: e(3),
        current: 0,
        autocontinue: 1,
        mission_type: e(0),
    }
}

/// Frames a [`SignedLink`] refused, by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SigningDrops {
    /// Unsigned frames of messages off [`signing::ALLOWED_UNSIGNED`] (MAVLink 1 included).
    pub unsigned: u64,
    /// Frames whose signature does not match the key.
    pub bad_signature: u64,
    /// Frames whose timestamp is not newer than the last accepted one of their (link id,
    /// system, component), or more than 60 s ahead of the local signing clock.
    pub replayed: u64,
}

/// One end of a MAVLink 2 signed link, sans-IO, around a core that speaks unsigned frames
/// (the companion, a scripted ground station): [`SignedLink::admit`] takes out of a received
/// datagram the frames that fail [`Signing::verify`], [`SignedLink::sign`] signs a frame to
/// send. The local signing clock is what [`SignedLink::set_clock`] gives and the newest
/// timestamp accepted from the other side (as pymavlink does): a companion without a clock
/// of its own signs on the vehicle's.
#[derive(Debug, Clone)]
pub struct SignedLink {
    signing: Signing,
    pub drops: SigningDrops,
    frames: Vec<codec::Frame>,
    errors: Vec<codec::DecodeError>,
}

impl SignedLink {
    /// Signs with `key` on link id `link_id`.
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Self {
            signing: Signing::new(key, link_id),
            drops: SigningDrops::default(),
            frames: Vec::new(),
            errors: Vec::new(),
        }
    }

    /// The local signing clock is at least `timestamp` (10 µs units since 2015-01-01).
    pub fn set_clock(&mut self, timestamp: u64) {
        self.signing.set_clock(timestamp);
    }

    /// `datagram` without the frames refused (counted in [`Self::drops`]) into `out`
    /// (cleared first); bytes that are no frame (garbage, a truncated or corrupt frame) are
    /// left in for the core's own counters. Returns the number of frames accepted.
    pub fn admit(&mut self, datagram: &[u8], out: &mut Vec<u8>) -> usize {
        out.clear();
        self.frames.clear();
        self.errors.clear();
        codec::decode_datagram(datagram, &mut self.frames, &mut self.errors);
        let mut from = 0;
        let mut accepted = 0;
        for f in &self.frames {
            let raw = &datagram[f.raw.clone()];
            match self.signing.verify(raw) {
                Ok(_) => {
                    accepted += 1;
                    if let Some(t) = signing::timestamp_of(raw) {
                        self.signing.set_clock(t);
                    }
                    continue;
                }
                Err(VerifyError::Unsigned { .. }) => self.drops.unsigned += 1,
                Err(VerifyError::BadSignature) => self.drops.bad_signature += 1,
                Err(VerifyError::Replayed { .. } | VerifyError::TooFarAhead { .. }) => {
                    self.drops.replayed += 1
                }
            }
            out.extend_from_slice(&datagram[from..f.raw.start]);
            from = f.raw.end;
        }
        out.extend_from_slice(&datagram[from..]);
        accepted
    }

    /// Signs `frame` (an unsigned MAVLink 2 frame, as [`Outbox`] makes them) in place.
    pub fn sign(&mut self, frame: &mut Vec<u8>) {
        self.signing.sign(frame);
    }
}

#[cfg(test)]
mod signed_link_tests {
    use super::*;

    fn heartbeat(sys: u8, comp: u8, seq: u8) -> Vec<u8> {
        codec::encode_v2(
            &M::HEARTBEAT(c::HEARTBEAT_DATA::default()).into(),
            sys,
            comp,
            seq,
        )
    }

    #[test]
    fn a_signed_link_keeps_only_verified_frames_and_signs_on_the_peers_clock() {
        // Given a vehicle-side signer at clock 5e6 and a companion-side link with no clock,
        // when a datagram holds garbage, a signed heartbeat, an unsigned one, one signed with
        // another key and the signed one again, then only the first signed one and the
        // garbage are left, the refusals counted by cause, and the companion's next frame is
        // signed on the vehicle's clock (the timestamp it accepted).
        let key = SigningKey::from_passphrase("k");
        let mut vehicle = Signing::new(key.clone(), 2);
        vehicle.set_clock(5_000_000);
        let mut other = Signing::new(SigningKey::from_passphrase("other"), 2);
        other.set_clock(6_000_000);
        let mut good = heartbeat(1, 1, 0);
        vehicle.sign(&mut good);
        let mut forged = heartbeat(1, 1, 1);
        other.sign(&mut forged);
        let mut dgram = b"xyz".to_vec();
        for f in [&good, &heartbeat(1, 1, 2), &forged, &good] {
            dgram.extend_from_slice(f);
        }
        let mut link = SignedLink::new(key.clone(), 0);
        let mut out = Vec::new();
        assert_eq!(link.admit(&dgram, &mut out), 1);
        assert_eq!(out, [b"xyz".as_slice(), &good].concat());
        assert_eq!(
            link.drops,
            SigningDrops {
                unsigned: 1,
                bad_signature: 1,
                replayed: 1
            }
        );
        let mut mine = heartbeat(1, 197, 0);
        link.sign(&mut mine);
        assert_eq!(signing::timestamp_of(&mine), Some(5_000_000));
        let mut checker = Signing::new(key, 9);
        checker.set_clock(5_000_000);
        assert!(checker.verify(&mine).is_ok());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The messages waiting in `out`, taken out.
    fn sent(out: &mut Outbox) -> Vec<M> {
        let mut msgs = Vec::new();
        while let Some(bytes) = out.pop() {
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&bytes, &mut frames, &mut errors);
            for f in frames {
                if let Ok(AnyMessage::Common(m)) = f.message {
                    msgs.push(m);
                }
            }
        }
        msgs
    }

    fn request(seq: u16) -> M {
        M::MISSION_REQUEST_INT(c::MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 191,
            mission_type: e(0),
        })
    }

    #[test]
    fn an_upload_silent_after_a_request_repeats_the_item_not_the_count() {
        // Given an upload the vehicle has asked item 1 of, when it then says nothing for two
        // retry periods (its next request lost), then the item goes again: a MISSION_COUNT
        // would start the transfer over on the vehicle.
        let item = waypoint_item(16, 47.4, 8.5, 20.0, [0.0; 4]);
        let mut out = Outbox::new(1, 191);
        out.retry_us = 100_000;
        let mut u = Upload::start(&mut out, 0, 0, vec![item; 3]).expect("fits");
        assert!(matches!(sent(&mut out)[..], [M::MISSION_COUNT(_)]));
        // Before any request, the silence repeats the count (a lost MISSION_COUNT).
        assert_eq!(u.poll(&mut out, 200_000), Progress::Pending);
        assert!(matches!(sent(&mut out)[..], [M::MISSION_COUNT(_)]));
        for (t_us, seq) in [(210_000, 0), (220_000, 1)] {
            assert_eq!(
                u.on_message(&mut out, t_us, &request(seq)),
                Progress::Pending
            );
            assert!(matches!(&sent(&mut out)[..], [M::MISSION_ITEM_INT(i)] if i.seq == seq));
        }
        assert_eq!(u.poll(&mut out, 419_000), Progress::Pending);
        assert!(sent(&mut out).is_empty(), "within two retry periods");
        assert_eq!(u.poll(&mut out, 420_000), Progress::Pending);
        let again = sent(&mut out);
        assert!(
            matches!(&again[..], [M::MISSION_ITEM_INT(i)] if i.seq == 1),
            "{again:?}"
        );
    }

    #[test]
    fn an_upload_silent_for_half_its_tries_starts_over_with_the_count() {
        // Given an upload the vehicle has asked item 0 of, when it then says nothing at all,
        // then the item goes again each silence until half the tries are spent (5 s), and
        // then the MISSION_COUNT: a vehicle drops a transfer 5 s without progress, and only a
        // count starts it again.
        let item = waypoint_item(16, 47.4, 8.5, 20.0, [0.0; 4]);
        let mut out = Outbox::new(1, 191);
        let mut u = Upload::start(&mut out, 0, 0, vec![item; 3]).expect("fits");
        sent(&mut out);
        assert_eq!(
            u.on_message(&mut out, 10_000, &request(0)),
            Progress::Pending
        );
        sent(&mut out);
        let mut kinds = Vec::new();
        let mut t_us = 10_000;
        for _ in 0..7 {
            t_us += 2 * RETRY_US;
            assert_eq!(u.poll(&mut out, t_us), Progress::Pending);
            kinds.extend(sent(&mut out).iter().map(|m| match m {
                M::MISSION_ITEM_INT(_) => "item",
                M::MISSION_COUNT(_) => "count",
                _ => "other",
            }));
        }
        assert_eq!(
            kinds,
            ["item", "item", "item", "item", "item", "count", "count"]
        );
    }

    #[test]
    fn a_shorter_retry_asks_sooner_and_gives_up_as_late() {
        // Given an Outbox retrying every 0.1 s, when a parameter write is never confirmed,
        // then it is sent again each 0.1 s, and given up after 5 s, as ten tries at the
        // default 0.5 s are.
        let mut out = Outbox::new(1, 191);
        out.retry_us = 100_000;
        assert_eq!(out.max_attempts(), 50);
        let mut p = PendingParam::int(&mut out, 0, "EKF2_GPS_CTRL", 0);
        assert_eq!(sent(&mut out).len(), 1);
        assert_eq!(p.poll(&mut out, 99_999), Progress::Pending);
        assert!(sent(&mut out).is_empty());
        let mut t_us = 100_000;
        let mut failed_at = None;
        while t_us <= 6_000_000 {
            match p.poll(&mut out, t_us) {
                Progress::Failed(_) => {
                    failed_at = Some(t_us);
                    break;
                }
                _ => assert!(matches!(sent(&mut out)[..], [M::PARAM_SET(_)]), "at {t_us}"),
            }
            t_us += 100_000;
        }
        assert_eq!(failed_at, Some(5_000_000));
        assert_eq!(Outbox::new(1, 191).max_attempts(), ATTEMPTS);
    }
}
