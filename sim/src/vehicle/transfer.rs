#![allow(deprecated)] // The legacy MISSION_ITEM / MISSION_REQUEST / SET_MODE are served on purpose.
//! The MAVLink mission protocol (mission, geofence and rally types), vehicle side, as PX4
//! runs it: MISSION_COUNT -> MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT ... -> MISSION_ACK
//! after the last item; re-requests after 250 ms, abandons after 5 s without progress (the
//! ground station's wall-clock time: in simulated time, these times the run's speed); the
//! previous list stays in force until a complete, valid upload replaces it. Downloads:
//! MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT/MISSION_ITEM_INT pairs. The
//! legacy float MISSION_ITEM / MISSION_REQUEST that older scripts send are accepted too.
//!
//! Under loss: a repeat of an upload's last item after it completed (the ground station
//! did not get the MISSION_ACK) is answered with the same MISSION_ACK again; a repeated
//! MISSION_COUNT starts the transfer anew and ends with its own MISSION_ACK.
//!
//! The geofence held here is the vehicle's map (what a companion downloads and plans around);
//! the simulator's physical obstacles stay those of the scenario.
//!
//! [`MissionStores`] owns the lists and the uploads; what it has to send it returns as
//! [`TransferAction`]s, in order, for the endpoint to carry out.

use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;

use crate::mission::{cmd, MissionItem, RawItem};
use crate::runner::Simulation;
use crate::time::SimTime;
use rcaapf_mav::codec::Frame;
use rcaapf_mav::geo::units;
use rcaapf_mav::world::{Obstacle, MAX_OBSTACLE_POINTS};

pub const MISSION_ACCEPTED: u32 = 0;
pub const MISSION_ERROR: u32 = 1;
pub const MISSION_UNSUPPORTED_FRAME: u32 = 2;
pub const MISSION_UNSUPPORTED: u32 = 3;
pub const MISSION_NO_SPACE: u32 = 4;
pub const MISSION_INVALID: u32 = 5;
pub const MISSION_INVALID_PARAM1: u32 = 6;
pub const MISSION_INVALID_PARAM5_X: u32 = 10;
pub const MISSION_INVALID_PARAM6_Y: u32 = 11;
pub const MISSION_INVALID_PARAM7: u32 = 12;
pub const MISSION_INVALID_SEQUENCE: u32 = 13;
pub const MISSION_OPERATION_CANCELLED: u32 = 15;

/// Longest list accepted per type.
pub const MAX_ITEMS: u16 = 2000;
/// Longest geofence accepted: one item per circle or polygon vertex, at most the planners'
/// [`MAX_OBSTACLE_POINTS`] (a companion plans around every zone of the fence it downloads).
pub const MAX_FENCE_ITEMS: u16 = MAX_OBSTACLE_POINTS as u16;
/// An upload's item is asked for again after this long without it (µs of wall-clock time).
pub const RETRY_US: u64 = 250_000;
/// An upload is abandoned after this long without progress (µs of wall-clock time).
pub const ABORT_US: u64 = 5_000_000;
const RALLY_POINT: u16 = 5100;

/// The last upload of a type that ran to its end: what its MISSION_ACK said, to whom.
#[derive(Debug, Clone, Copy)]
struct Completed {
    count: u16,
    peer: (u8, u8),
    result: u32,
}

#[derive(Debug, Clone)]
struct Upload {
    count: u16,
    next: u16,
    items: Vec<c::MISSION_ITEM_INT_DATA>,
    peer: (u8, u8),
    link: usize,
    last_tx: SimTime,
    last_rx: SimTime,
    legacy: bool,
}

/// What the mission protocol has the endpoint do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum TransferAction {
    /// Send `msg` on `link`.
    Send { link: usize, msg: M },
    /// A STATUSTEXT warning on every link.
    Status(String),
    /// Send MISSION_CURRENT, as it stands, on `link`.
    MissionCurrent { link: usize },
}

/// The three lists and any upload in progress.
#[derive(Debug, Clone)]
pub struct MissionStores {
    items: [Vec<c::MISSION_ITEM_INT_DATA>; 3],
    upload: [Option<Upload>; 3],
    /// Per type, the upload that completed last (cleared by a new MISSION_COUNT or a clear).
    completed: [Option<Completed>; 3],
    /// [`RETRY_US`] and [`ABORT_US`] in simulated µs ([`Self::scale_timeouts`]).
    retry_us: u64,
    abort_us: u64,
}

fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

fn item_int(seq: u16, mission_type: u8, raw: &RawItem) -> c::MISSION_ITEM_INT_DATA {
    let ll = |v: f64| {
        if v.is_finite() {
            units::deg_to_e7(v)
        } else {
            0
        }
    };
    c::MISSION_ITEM_INT_DATA {
        param1: raw.params[0],
        param2: raw.params[1],
        param3: raw.params[2],
        param4: raw.params[3],
        x: ll(raw.lat_deg),
        y: ll(raw.lon_deg),
        z: raw.alt_m,
        seq,
        command: e(raw.command as u32),
        target_system: 0,
        target_component: 0,
        frame: e(raw.frame as u32),
        current: (seq == 0) as u8,
        autocontinue: 1,
        mission_type: e(mission_type as u32),
    }
}

fn fence_item(seq: u16, command: u16, p1: f32, lat: f64, lon: f64) -> c::MISSION_ITEM_INT_DATA {
    item_int(
        seq,
        1,
        &RawItem {
            command,
            frame: 5,
            params: [p1, 0.0, 0.0, 0.0],
            lat_deg: lat,
            lon_deg: lon,
            alt_m: 0.0,
        },
    )
}

fn raw_of(d: &c::MISSION_ITEM_INT_DATA) -> RawItem {
    let global = matches!(d.frame as u32, 0 | 3 | 5 | 6);
    RawItem {
        command: d.command as u32 as u16,
        frame: d.frame as u32 as u8,
        params: [d.param1, d.param2, d.param3, d.param4],
        lat_deg: if global {
            units::e7_to_deg(d.x)
        } else {
            d.x as f64
        },
        lon_deg: if global {
            units::e7_to_deg(d.y)
        } else {
            d.y as f64
        },
        alt_m: d.z,
    }
}

/// FNV-1a over the items' fields: the list's identity (MISSION_CURRENT.mission_id, opaque_id).
fn list_id(items: &[c::MISSION_ITEM_INT_DATA]) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= *b as u32;
            h = h.wrapping_mul(0x0100_0193);
        }
    };
    for it in items {
        eat(&(it.command as u32).to_le_bytes());
        eat(&(it.frame as u32).to_le_bytes());
        for p in [it.param1, it.param2, it.param3, it.param4, it.z] {
            eat(&p.to_bits().to_le_bytes());
        }
        eat(&it.x.to_le_bytes());
        eat(&it.y.to_le_bytes());
    }
    if items.is_empty() {
        0
    } else {
        h.max(1)
    }
}

impl MissionStores {
    /// The simulation's mission and the world's obstacles as the initial lists.
    pub fn from_sim(sim: &Simulation) -> Self {
        // Sequence numbers are u16: a list ends at 65,535 items ([`Simulation::new`] refuses a
        // configuration with more, so nothing is left out here).
        let mission: Vec<_> = (0..=u16::MAX)
            .zip(sim.autopilot().mission())
            .map(|(i, it)| item_int(i, 0, &it.to_raw()))
            .collect();
        let frame = sim.autopilot().frame();
        let mut fence = Vec::new();
        let mut push = |command: u16, p1: f32, ne: &nalgebra::Vector2<f64>| {
            if let Ok(seq) = u16::try_from(fence.len()) {
                let g = frame.to_geo(nalgebra::Vector3::new(ne.x, ne.y, 0.0));
                fence.push(fence_item(seq, command, p1, g.lat_deg, g.lon_deg));
            }
        };
        for o in &sim.config.world.obstacles {
            match o {
                Obstacle::Circle {
                    center_ne_m,
                    radius_m,
                } => push(cmd::FENCE_CIRCLE_EXCLUSION, *radius_m as f32, center_ne_m),
                Obstacle::Polygon { vertices_ne_m } => {
                    for v in vertices_ne_m {
                        push(
                            cmd::FENCE_POLYGON_VERTEX_EXCLUSION,
                            vertices_ne_m.len() as f32,
                            v,
                        );
                    }
                }
            }
        }
        Self {
            items: [mission, fence, Vec::new()],
            upload: [None, None, None],
            completed: [None, None, None],
            retry_us: RETRY_US,
            abort_us: ABORT_US,
        }
    }

    /// Runs the upload timeouts at `speed` simulated seconds per wall-clock second: a ground
    /// station on the other end keeps wall-clock time, so [`RETRY_US`] and [`ABORT_US`] last
    /// `speed` times as long in simulated time. At 1 (the default) they are exactly those; an
    /// infinite speed (an unpaced run) never re-requests nor abandons.
    pub fn scale_timeouts(&mut self, speed: f64) {
        // `as` saturates: infinity gives u64::MAX, never reached.
        self.retry_us = (RETRY_US as f64 * speed).round() as u64;
        self.abort_us = (ABORT_US as f64 * speed).round() as u64;
    }

    pub fn items(&self, mission_type: u8) -> &[c::MISSION_ITEM_INT_DATA] {
        self.items
            .get(mission_type as usize)
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// The number of items of a list, as MISSION_COUNT carries it. A list never holds more
    /// than 65,535 ([`Self::from_sim`] stops there, uploads stop at [`MAX_ITEMS`]).
    pub fn count(&self, mission_type: u8) -> u16 {
        u16::try_from(self.items(mission_type).len()).unwrap_or(u16::MAX)
    }

    pub fn opaque_id(&self, mission_type: u8) -> u32 {
        list_id(self.items(mission_type))
    }

    /// Abandons an upload in progress; true if there was one.
    pub fn abort_upload(&mut self, mission_type: u8) -> bool {
        self.upload
            .get_mut(mission_type as usize)
            .and_then(Option::take)
            .is_some()
    }

    pub fn upload_in_progress(&self, mission_type: u8) -> bool {
        self.upload
            .get(mission_type as usize)
            .is_some_and(Option::is_some)
    }

    /// The MISSION_ACK answering `f` for a list of `mission_type`.
    pub fn ack(&self, f: &Frame, mission_type: u8, result: u32) -> M {
        M::MISSION_ACK(c::MISSION_ACK_DATA {
            target_system: f.header.system_id,
            target_component: f.header.component_id,
            mavtype: e(result),
            mission_type: e(mission_type as u32),
            opaque_id: self.opaque_id(mission_type),
        })
    }
}

/// Validates a complete list of `mission_type`; on success the typed mission (type 0).
///
/// # Errors
/// The MAV_MISSION_RESULT and the offending sequence number.
fn validate(
    mission_type: u8,
    items: &[c::MISSION_ITEM_INT_DATA],
    home_alt_m: f64,
) -> Result<Option<Vec<MissionItem>>, (u32, u16)> {
    match mission_type {
        0 => {
            let mut out = Vec::with_capacity(items.len());
            for it in items {
                let raw = raw_of(it);
                if (5000..=5100).contains(&raw.command) {
                    return Err((MISSION_UNSUPPORTED, it.seq));
                }
                let raw = if raw.frame == 2 {
                    RawItem { frame: 3, ..raw }
                } else {
                    raw
                };
                match raw.to_item(home_alt_m) {
                    Ok(item) => out.push(item),
                    Err(e) => {
                        use crate::mission::ItemError as E;
                        let code = match e {
                            E::Unsupported => MISSION_UNSUPPORTED,
                            E::UnsupportedFrame => MISSION_UNSUPPORTED_FRAME,
                            E::InvalidParam(k) => MISSION_INVALID_PARAM1 + (k as u32 - 1),
                            E::InvalidX => MISSION_INVALID_PARAM5_X,
                            E::InvalidY => MISSION_INVALID_PARAM6_Y,
                            E::InvalidZ => MISSION_INVALID_PARAM7,
                        };
                        return Err((code, it.seq));
                    }
                }
            }
            Ok(Some(out))
        }
        1 | 2 => {
            let mut i = 0;
            while i < items.len() {
                let it = &items[i];
                let raw = raw_of(it);
                if !matches!(raw.frame, 0 | 3 | 5 | 6) {
                    return Err((MISSION_UNSUPPORTED_FRAME, it.seq));
                }
                if !(raw.lat_deg.is_finite() && raw.lat_deg.abs() <= 90.0) {
                    return Err((MISSION_INVALID_PARAM5_X, it.seq));
                }
                if !(raw.lon_deg.is_finite() && raw.lon_deg.abs() <= 180.0) {
                    return Err((MISSION_INVALID_PARAM6_Y, it.seq));
                }
                match (mission_type, raw.command) {
                    (1, cmd::FENCE_CIRCLE_EXCLUSION | cmd::FENCE_CIRCLE_INCLUSION) => {
                        if !(raw.params[0].is_finite() && raw.params[0] > 0.0) {
                            return Err((MISSION_INVALID_PARAM1, it.seq));
                        }
                        i += 1;
                    }
                    (
                        1,
                        cmd::FENCE_POLYGON_VERTEX_EXCLUSION | cmd::FENCE_POLYGON_VERTEX_INCLUSION,
                    ) => {
                        let n = raw.params[0];
                        if !(n.is_finite() && n >= 3.0 && n.fract() == 0.0) {
                            return Err((MISSION_INVALID_PARAM1, it.seq));
                        }
                        let n = n as usize;
                        if i + n > items.len() {
                            return Err((MISSION_INVALID, it.seq));
                        }
                        for v in &items[i..i + n] {
                            let rv = raw_of(v);
                            if rv.command != raw.command || rv.params[0] != raw.params[0] {
                                return Err((MISSION_INVALID, v.seq));
                            }
                            if !(rv.lat_deg.is_finite()
                                && rv.lat_deg.abs() <= 90.0
                                && rv.lon_deg.is_finite()
                                && rv.lon_deg.abs() <= 180.0)
                            {
                                return Err((MISSION_INVALID_PARAM5_X, v.seq));
                            }
                        }
                        i += n;
                    }
                    (2, RALLY_POINT) => i += 1,
                    _ => return Err((MISSION_UNSUPPORTED, it.seq)),
                }
            }
            Ok(None)
        }
        _ => Err((MISSION_UNSUPPORTED, 0)),
    }
}

fn mission_type_of(t: c::MavMissionType) -> u8 {
    t as u32 as u8
}

impl MissionStores {
    fn send_request(&mut self, now: SimTime, mission_type: u8, out: &mut Vec<TransferAction>) {
        let Some(up) = self.upload[mission_type as usize].as_mut() else {
            return;
        };
        up.last_tx = now;
        let (seq, (sys, comp), link, legacy) = (up.next, up.peer, up.link, up.legacy);
        let msg = if legacy {
            M::MISSION_REQUEST(c::MISSION_REQUEST_DATA {
                seq,
                target_system: sys,
                target_component: comp,
                mission_type: e(mission_type as u32),
            })
        } else {
            M::MISSION_REQUEST_INT(c::MISSION_REQUEST_INT_DATA {
                seq,
                target_system: sys,
                target_component: comp,
                mission_type: e(mission_type as u32),
            })
        };
        out.push(TransferAction::Send { link, msg });
    }

    fn send_item(
        &self,
        link: usize,
        f: &Frame,
        mission_type: u8,
        seq: u16,
        legacy: bool,
        out: &mut Vec<TransferAction>,
    ) {
        let Some(mut it) = self.items(mission_type).get(seq as usize).cloned() else {
            let msg = self.ack(f, mission_type, MISSION_INVALID_SEQUENCE);
            out.push(TransferAction::Send { link, msg });
            return;
        };
        it.target_system = f.header.system_id;
        it.target_component = f.header.component_id;
        it.seq = seq;
        let msg = if legacy {
            let raw = raw_of(&it);
            M::MISSION_ITEM(c::MISSION_ITEM_DATA {
                param1: it.param1,
                param2: it.param2,
                param3: it.param3,
                param4: it.param4,
                x: raw.lat_deg as f32,
                y: raw.lon_deg as f32,
                z: it.z,
                seq,
                command: it.command,
                target_system: it.target_system,
                target_component: it.target_component,
                frame: it.frame,
                current: it.current,
                autocontinue: it.autocontinue,
                mission_type: it.mission_type,
            })
        } else {
            M::MISSION_ITEM_INT(it)
        };
        out.push(TransferAction::Send { link, msg });
    }

    fn commit(
        &mut self,
        sim: &mut Simulation,
        mission_type: u8,
        items: Vec<c::MISSION_ITEM_INT_DATA>,
    ) -> Result<(), (u32, u16)> {
        let home_alt = sim.autopilot().frame().home().alt_m;
        let typed = validate(mission_type, &items, home_alt)?;
        if let Some(mission) = typed {
            sim.autopilot_mut().set_mission(mission);
        }
        self.items[mission_type as usize] = items;
        Ok(())
    }

    /// Queues the MISSION_ACK answering `f` on `link`.
    fn send_ack(
        &self,
        link: usize,
        f: &Frame,
        mission_type: u8,
        result: u32,
        out: &mut Vec<TransferAction>,
    ) {
        let msg = self.ack(f, mission_type, result);
        out.push(TransferAction::Send { link, msg });
    }

    /// Handles a mission-protocol message that arrived on `link`.
    pub fn handle(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        f: &Frame,
        m: &M,
        out: &mut Vec<TransferAction>,
    ) {
        let now = sim.time();
        let (sys, comp) = (f.header.system_id, f.header.component_id);
        let ours = |ts: u8, tc: u8| (ts == 0 || ts == 1) && (tc == 0 || tc == 1);
        match m {
            M::MISSION_COUNT(d) if ours(d.target_system, d.target_component) => {
                let t = mission_type_of(d.mission_type);
                if t > 2 {
                    self.send_ack(link, f, t, MISSION_UNSUPPORTED, out);
                    return;
                }
                self.completed[t as usize] = None;
                if d.count == 0 {
                    self.upload[t as usize] = None;
                    match self.commit(sim, t, Vec::new()) {
                        Ok(()) => self.send_ack(link, f, t, MISSION_ACCEPTED, out),
                        Err((code, _)) => self.send_ack(link, f, t, code, out),
                    }
                    return;
                }
                if d.count > MAX_ITEMS || (t == 1 && d.count > MAX_FENCE_ITEMS) {
                    self.send_ack(link, f, t, MISSION_NO_SPACE, out);
                    return;
                }
                self.upload[t as usize] = Some(Upload {
                    count: d.count,
                    next: 0,
                    items: Vec::with_capacity(d.count as usize),
                    peer: (sys, comp),
                    link,
                    last_tx: now,
                    last_rx: now,
                    legacy: false,
                });
                self.send_request(now, t, out);
            }
            M::MISSION_ITEM_INT(d) if ours(d.target_system, d.target_component) => {
                self.item_received(sim, link, f, d.clone(), false, out)
            }
            M::MISSION_ITEM(d) if ours(d.target_system, d.target_component) => {
                let global = matches!(d.frame as u32, 0 | 3 | 5 | 6);
                let conv = |v: f32| {
                    if global {
                        units::deg_to_e7(v as f64)
                    } else {
                        v as i32
                    }
                };
                let it = c::MISSION_ITEM_INT_DATA {
                    param1: d.param1,
                    param2: d.param2,
                    param3: d.param3,
                    param4: d.param4,
                    x: conv(d.x),
                    y: conv(d.y),
                    z: d.z,
                    seq: d.seq,
                    command: d.command,
                    target_system: d.target_system,
                    target_component: d.target_component,
                    frame: d.frame,
                    current: d.current,
                    autocontinue: d.autocontinue,
                    mission_type: d.mission_type,
                };
                self.item_received(sim, link, f, it, true, out);
            }
            M::MISSION_REQUEST_LIST(d) if ours(d.target_system, d.target_component) => {
                let t = mission_type_of(d.mission_type);
                let count = self.count(t);
                let opaque_id = self.opaque_id(t);
                let msg = M::MISSION_COUNT(c::MISSION_COUNT_DATA {
                    count,
                    target_system: sys,
                    target_component: comp,
                    mission_type: d.mission_type,
                    opaque_id,
                });
                out.push(TransferAction::Send { link, msg });
            }
            M::MISSION_REQUEST_INT(d) if ours(d.target_system, d.target_component) => {
                let t = mission_type_of(d.mission_type);
                self.send_item(link, f, t, d.seq, false, out);
            }
            M::MISSION_REQUEST(d) if ours(d.target_system, d.target_component) => {
                let t = mission_type_of(d.mission_type);
                self.send_item(link, f, t, d.seq, true, out);
            }
            M::MISSION_ACK(_) => {} // end of a download; nothing to do
            M::MISSION_CLEAR_ALL(d) if ours(d.target_system, d.target_component) => {
                let t = mission_type_of(d.mission_type);
                let types: Vec<u8> = if t == 255 {
                    vec![0, 1, 2]
                } else if t <= 2 {
                    vec![t]
                } else {
                    vec![]
                };
                if types.is_empty() {
                    self.send_ack(link, f, t, MISSION_UNSUPPORTED, out);
                    return;
                }
                for ty in types {
                    self.upload[ty as usize] = None;
                    self.completed[ty as usize] = None;
                    let _ = self.commit(sim, ty, Vec::new());
                }
                self.send_ack(link, f, t, MISSION_ACCEPTED, out);
            }
            M::MISSION_SET_CURRENT(d) if ours(d.target_system, d.target_component) => {
                if sim.autopilot_mut().set_current(d.seq).is_err() {
                    out.push(TransferAction::Status(
                        "MISSION_SET_CURRENT: no such item".to_string(),
                    ));
                }
                out.push(TransferAction::MissionCurrent { link });
            }
            _ => {}
        }
    }

    fn item_received(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        f: &Frame,
        mut it: c::MISSION_ITEM_INT_DATA,
        legacy: bool,
        out: &mut Vec<TransferAction>,
    ) {
        let now = sim.time();
        let t = mission_type_of(it.mission_type);
        if t > 2 {
            return;
        }
        let peer = (f.header.system_id, f.header.component_id);
        let Some(up) = self.upload[t as usize].as_mut() else {
            // No upload in progress. A repeat of the last item of the upload that completed,
            // from its peer, means our MISSION_ACK was lost: the same ACK again. Any other
            // late item: nothing to do.
            if let Some(done) = self.completed[t as usize] {
                if done.peer == peer && it.seq.checked_add(1) == Some(done.count) {
                    self.send_ack(link, f, t, done.result, out);
                }
            }
            return;
        };
        if peer != up.peer {
            return;
        }
        up.last_rx = now;
        up.legacy |= legacy;
        if it.seq != up.next {
            // Duplicate or out of order: ask again for the one we need.
            self.send_request(now, t, out);
            return;
        }
        it.target_system = 0;
        it.target_component = 0;
        up.items.push(it);
        up.next += 1;
        if up.next < up.count {
            self.send_request(now, t, out);
            return;
        }
        let Some(done) = self.upload[t as usize].take() else {
            return;
        };
        let (count, peer) = (done.count, done.peer);
        let result = self.commit(sim, t, done.items);
        self.completed[t as usize] = Some(Completed {
            count,
            peer,
            result: result.map_or_else(|(code, _)| code, |()| MISSION_ACCEPTED),
        });
        match result {
            Ok(()) => self.send_ack(link, f, t, MISSION_ACCEPTED, out),
            Err((code, seq)) => {
                self.send_ack(link, f, t, code, out);
                out.push(TransferAction::Status(format!("Mission upload rejected at item {seq} (MAV_MISSION_RESULT {code}); previous kept")));
            }
        }
    }

    /// Retries and timeouts of uploads in progress, at `now`.
    pub fn poll(&mut self, now: SimTime, out: &mut Vec<TransferAction>) {
        for t in 0..3u8 {
            let Some(up) = self.upload[t as usize].as_ref() else {
                continue;
            };
            if now.0.saturating_sub(up.last_rx.0) > self.abort_us {
                self.upload[t as usize] = None;
                out.push(TransferAction::Status(
                    "Mission upload timed out; previous mission kept".to_string(),
                ));
                let _ = MISSION_OPERATION_CANCELLED;
                let _ = MISSION_ERROR;
            } else if now.0.saturating_sub(up.last_tx.0) > self.retry_us {
                self.send_request(now, t, out);
            }
        }
    }
}
