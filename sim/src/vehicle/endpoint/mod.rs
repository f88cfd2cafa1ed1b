#![allow(deprecated)] // The legacy MISSION_ITEM / MISSION_REQUEST / SET_MODE are served on purpose.
//! The vehicle's MAVLink endpoint as a sans-IO state machine: [`VehicleEndpoint::handle_datagram`]
//! takes what arrived on a link, [`VehicleEndpoint::poll`] produces telemetry and protocol
//! retries on the simulation clock, [`VehicleEndpoint::poll_transmit`] hands out frames. A tokio
//! UDP driver (the `rcaapf` binary) and in-memory tests run the same code.
//!
//! It presents the simulation as a PX4 autopilot: sysid 1, compid 1, MAV_TYPE_QUADROTOR,
//! MAV_AUTOPILOT_PX4, PX4 custom modes, the PX4 command, mission and parameter protocols
//! (`../shared/MAVLINK-VEHICLE.md` lists what pymavlink and MAVSDK need).
//!
//! This module holds the endpoint's state, its outbox and the poll that ties the parts
//! together: [`routing`] (frames in, peers, forwarding), [`commands`] (COMMAND_LONG/INT),
//! [`params`] (the parameter protocol), [`ftp`] (MAVLink FTP), [`telemetry`] (message
//! builders and streams); the mission protocol is [`super::transfer`]'s.

mod commands;
mod ftp;
mod params;
mod routing;
mod telemetry;

use std::collections::{BTreeMap, VecDeque};

use mavlink::dialects::common::{self as c, MavMessage as M};
use nalgebra::Vector3;
use num_traits::FromPrimitive;

use super::transfer::{MissionStores, TransferAction};
use crate::autopilot::{AutopilotEvent, Severity};
use crate::memo::Last;
use crate::runner::Simulation;
use crate::sensors::Battery;
use crate::time::SimTime;
use rcaapf_mav::codec::{self, AnyMessage, DecodeError, Frame};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::GeoPoint;
use rcaapf_mav::signing::{self, Signing, SigningKey};

pub use commands::FailureParams;
use telemetry::{Stream, DEFAULT_RATES};

/// Our system and component id.
pub const SYSTEM_ID: u8 = 1;
pub const COMPONENT_ID: u8 = 1;
/// SYSTEM_TIME.time_unix_usec at boot: 2024-03-01T00:00:00Z (the paper's year), so that
/// logs carry plausible dates while every time stays simulation time.
pub const SIM_EPOCH_UNIX_US: u64 = 1_709_251_200_000_000;
/// At most this many frames wait to be sent; the oldest telemetry is dropped beyond it.
pub const OUTBOX_MAX: usize = 8192;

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
    /// MAVLink 2 frames with an incompatibility flag other than SIGNED (dropped).
    pub unknown_incompat_flags: u64,
    /// With signing on: unsigned frames of messages off the allow-list (dropped).
    pub unsigned: u64,
    /// With signing on: frames whose signature does not match (another key, a forged or
    /// all-zero signature block, bytes changed after signing; dropped).
    pub bad_signature: u64,
    /// With signing on: frames whose timestamp is not newer than the last accepted one of
    /// their (link id, system, component), or more than 60 s ahead (dropped).
    pub replayed: u64,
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
    /// Some(p): only for peer `p` of `link` (the answer to a request of that peer,
    /// [`VehicleEndpoint::handle_datagram_from`]); None: everyone on the link.
    pub peer: Option<u32>,
    pub bytes: Vec<u8>,
}

impl Outgoing {
    /// Whether this frame goes out on link `i`.
    pub fn goes_to(&self, i: usize) -> bool {
        self.link.is_none_or(|l| l == i) && self.skip != Some(i)
    }
}

/// How an endpoint runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndpointConfig {
    /// Links (GCS, API, onboard...), numbered from 0; at least one is made.
    pub links: usize,
    /// Simulated seconds per wall-clock second of the run (`rcaapf sim --speed`; infinite
    /// when unpaced). The mission protocol's timeouts are the ground station's wall-clock
    /// time: they last `speed` times as long in simulated time
    /// ([`MissionStores::scale_timeouts`]). 1 for in-process runs.
    pub speed: f64,
}

impl EndpointConfig {
    /// `links` links at speed 1.
    pub fn new(links: usize) -> Self {
        Self { links, speed: 1.0 }
    }
}

/// A configuration an endpoint cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EndpointConfigError {
    #[error("speed {speed}: must be > 0 (simulated seconds per wall-clock second)")]
    Speed { speed: f64 },
}

/// Most recycled frame buffers kept (more than the frames of one poll).
const SPARE_MAX: usize = 256;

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
    /// The parameter list transfers running, one per requesting (link, peer) ([`params`]).
    param_lists: Vec<params::ParamList>,
    /// When the next PARAM_VALUE of a list transfer is due (µs), and the transfer whose turn
    /// it is (an index of `param_lists`).
    param_next_us: u64,
    param_turn: usize,
    /// The peer the datagram being handled came from ([`VehicleEndpoint::handle_datagram_from`]).
    peer: u32,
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
    /// The flight battery SYS_STATUS and BATTERY_STATUS report.
    battery: Battery,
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
    /// MAVLink 2 signing, when a key is set ([`VehicleEndpoint::set_signing`]).
    signing: Option<Box<EndpointSigning>>,
}

/// The endpoint's signing state: one signer per link (link id = link number, each with its
/// own strictly increasing timestamps) and one verifier for everything received (its replay
/// window spans the links: a frame heard on one link and replayed on another is refused).
#[derive(Debug, Clone)]
struct EndpointSigning {
    signers: Vec<Signing>,
    verifier: Signing,
    /// Unix time (µs) of simulated time 0 for the signing clock.
    epoch_unix_us: u64,
}

impl EndpointSigning {
    /// Every clock at simulated time `now`.
    fn set_clock(&mut self, now: SimTime) {
        let t = signing::timestamp_from_unix_us(self.epoch_unix_us.saturating_add(now.0));
        self.verifier.set_clock(t);
        for s in &mut self.signers {
            s.set_clock(t);
        }
    }
}

fn severity(s: Severity) -> c::MavSeverity {
    c::MavSeverity::from_u32(s as u32).unwrap_or_default()
}

fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

impl VehicleEndpoint {
    /// `links` links (GCS, API, onboard...), numbered from 0, at speed 1
    /// ([`EndpointConfig::new`]). The mission stores start with the simulation's mission and
    /// the world's obstacles as the geofence.
    pub fn new(links: usize, sim: &Simulation) -> Self {
        Self::build(links, sim)
    }

    /// The endpoint of `config`.
    ///
    /// # Errors
    /// [`EndpointConfigError::Speed`] for a speed that is not a number > 0.
    pub fn with_config(
        config: EndpointConfig,
        sim: &Simulation,
    ) -> Result<Self, EndpointConfigError> {
        if !(config.speed > 0.0) {
            return Err(EndpointConfigError::Speed {
                speed: config.speed,
            });
        }
        let mut ep = Self::build(config.links, sim);
        ep.stores.scale_timeouts(config.speed);
        Ok(ep)
    }

    fn build(links: usize, sim: &Simulation) -> Self {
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
            param_lists: Vec::new(),
            param_next_us: 0,
            param_turn: 0,
            peer: 0,
            outbox: VecDeque::new(),
            stats: LinkStats::default(),
            failure: FailureParams::default(),
            stores: MissionStores::from_sim(sim),
            tlog: None,
            imu_prev_sums: BTreeMap::new(),
            imu_mean: None,
            battery: Battery::default(),
            pressure_pow: Last::default(),
            gps_geo: Last::default(),
            gbs_geo: std::cell::RefCell::new(Vec::new()),
            last_poll: None,
            statustext_id: 0,
            frames: Vec::new(),
            errors: Vec::new(),
            frame_scratch: Box::new([0; codec::V2_FRAME_MAX]),
            signing: None,
        };
        ep.sync_due();
        ep
    }

    pub fn links(&self) -> usize {
        self.links
    }

    /// Signs everything sent with `key` and accepts only frames signed with it (MAVLink 2
    /// signing, [`rcaapf_mav::signing`]): unsigned frames of messages off
    /// [`signing::ALLOWED_UNSIGNED`], wrongly signed and replayed ones are dropped and counted
    /// ([`LinkStats::unsigned`], [`LinkStats::bad_signature`], [`LinkStats::replayed`]).
    /// The signing clock is the simulation's, simulated time 0 being `epoch_unix_us`
    /// (Unix µs; [`SIM_EPOCH_UNIX_US`] is the one SYSTEM_TIME reports). Link `i` signs with
    /// link id `i`. Frames forwarded between links keep the signature they came with.
    pub fn set_signing(&mut self, key: SigningKey, epoch_unix_us: u64) {
        self.signing = Some(Box::new(EndpointSigning {
            signers: (0..self.links)
                .map(|i| Signing::new(key.clone(), i.min(255) as u8))
                .collect(),
            verifier: Signing::new(key, 0),
            epoch_unix_us,
        }));
    }

    /// Whether signing is on.
    pub fn signing(&self) -> bool {
        self.signing.is_some()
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
    fn send(&mut self, now: SimTime, link: Option<usize>, msg: AnyMessage) {
        self.send_to(now, link, None, msg);
    }

    /// Queues a message for one peer of `link` (`peer`: Some) or everyone on it.
    fn send_to(&mut self, now: SimTime, link: Option<usize>, peer: Option<u32>, msg: AnyMessage) {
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
        self.queue_to(now, link, peer, bytes);
    }

    /// Queues an encoded frame of ours (its sequence number already taken). With signing on,
    /// a frame for every link becomes one signed copy per link.
    fn queue(&mut self, now: SimTime, link: Option<usize>, bytes: Vec<u8>) {
        self.queue_to(now, link, None, bytes);
    }

    /// [`Self::queue`] for one peer of `link` (`peer`: Some) or everyone on it.
    fn queue_to(
        &mut self,
        now: SimTime,
        link: Option<usize>,
        peer: Option<u32>,
        mut bytes: Vec<u8>,
    ) {
        self.log(now, &bytes);
        if let Some(mut s) = self.signing.take() {
            s.set_clock(now);
            let links: std::ops::Range<usize> = match link {
                Some(l) => l..l + 1,
                None => 0..self.links,
            };
            for l in links {
                let mut copy = if link.is_some() {
                    std::mem::take(&mut bytes)
                } else {
                    let mut b = self.buffer();
                    b.extend_from_slice(&bytes);
                    b
                };
                if let Some(signer) = s.signers.get_mut(l) {
                    signer.sign(&mut copy);
                }
                self.push_out(Some(l), peer, copy);
            }
            if link.is_none() {
                self.recycle(bytes);
            }
            self.signing = Some(s);
            return;
        }
        self.push_out(link, peer, bytes);
    }

    /// Puts a frame of ours in the outbox, dropping the oldest beyond [`OUTBOX_MAX`].
    fn push_out(&mut self, link: Option<usize>, peer: Option<u32>, bytes: Vec<u8>) {
        if self.outbox.len() >= OUTBOX_MAX {
            self.outbox.pop_front();
            self.stats.dropped_out += 1;
        }
        self.stats.frames_out += 1;
        self.outbox.push_back(Outgoing {
            link,
            skip: None,
            peer,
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
        self.poll_param_lists(sim, now);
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
        let mut actions = Vec::new();
        self.stores.poll(now, &mut actions);
        self.carry_out(sim, now, actions);
    }

    /// Carries out what the mission protocol asked for, in order.
    fn carry_out(&mut self, sim: &Simulation, now: SimTime, actions: Vec<TransferAction>) {
        for a in actions {
            match a {
                TransferAction::Send { link, msg } => self.send(now, Some(link), msg.into()),
                TransferAction::Status(text) => self.status_text(now, &text),
                TransferAction::MissionCurrent { link } => {
                    if let Some(ms) = self.make_message(sim, 42) {
                        for m in ms {
                            self.send(now, Some(link), m);
                        }
                    }
                }
            }
        }
    }

    fn update_battery(&mut self, sim: &Simulation, dt: f64) {
        let current_a = self.battery_current_a(sim);
        self.battery.drain(current_a, dt);
    }

    /// The battery's current (A) at the autopilot's thrust setpoint.
    fn battery_current_a(&self, sim: &Simulation) -> f64 {
        let ap = sim.autopilot();
        let hover = sim.config.airframe.mass_kg * crate::dynamics::GRAVITY_M_S2;
        self.battery
            .current_a(ap.armed(), || ap.attitude_setpoint().thrust_n / hover)
    }

    /// The mission, fence and rally lists the vehicle holds.
    pub fn stores_ref(&self) -> &MissionStores {
        &self.stores
    }

    /// Queues a STATUSTEXT (warning) on every link.
    pub fn status_text(&mut self, now: SimTime, text: &str) {
        self.statustext(now, c::MavSeverity::MAV_SEVERITY_WARNING, text);
    }
}
