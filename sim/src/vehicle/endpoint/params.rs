//! The parameter protocol: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET answered
//! with PARAM_VALUE, over the autopilot's parameters and the failure-injection ones.

use mavlink::dialects::common::{self as c, MavMessage as M};

use super::{e, VehicleEndpoint};
use crate::params::{ParamInfo, ParamTable, ParamType, ParamValue};
use crate::runner::Simulation;
use crate::time::SimTime;

/// Interval between two PARAM_VALUEs of a list transfer on one link: 200 per second, a
/// 74-parameter list in 0.37 s. PX4 paces its list the same way (a few per send tick, bounded
/// by the link's bandwidth) rather than queueing it at once.
pub(super) const PARAM_LIST_INTERVAL_US: u64 = 5_000;
/// Most PARAM_VALUEs of a list transfer sent in one poll when polls come late.
const PARAM_LIST_BURST_MAX: usize = 4;

/// Most parameter list transfers running at once (one per requesting peer); a request
/// beyond it ends the transfer that started first.
pub const PARAM_LISTS_MAX: usize = 64;

/// A parameter list transfer running for one peer of one link: the next index to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ParamList {
    link: usize,
    /// The requesting peer ([`VehicleEndpoint::handle_datagram_from`]; 0: the whole link).
    peer: u32,
    next_index: usize,
}

impl VehicleEndpoint {
    /// PARAM_REQUEST_LIST from the current datagram's peer on `link`: starts a paced
    /// transfer of every parameter's PARAM_VALUE to that peer (sent from
    /// [`Self::poll_param_lists`]). One transfer per peer: a request while its transfer runs
    /// restarts it from index 0, keeping the pace, instead of adding another.
    pub(super) fn param_request_list(&mut self, sim: &Simulation, link: usize) {
        let now = sim.time().0;
        if link >= self.links {
            return;
        }
        let peer = self.peer;
        if self.param_lists.is_empty() {
            self.param_next_us = now;
        }
        if let Some(l) = self
            .param_lists
            .iter_mut()
            .find(|l| (l.link, l.peer) == (link, peer))
        {
            l.next_index = 0;
            return;
        }
        if self.param_lists.len() >= PARAM_LISTS_MAX {
            self.param_lists.remove(0);
        }
        self.param_lists.push(ParamList {
            link,
            peer,
            next_index: 0,
        });
    }

    /// Sends the PARAM_VALUEs of the running list transfers that are due: one every
    /// [`PARAM_LIST_INTERVAL_US`] in all, the transfers taking turns (so what requests
    /// return per second is bounded however many peers ask), at most
    /// [`PARAM_LIST_BURST_MAX`] per poll.
    pub(super) fn poll_param_lists(&mut self, sim: &Simulation, now: SimTime) {
        if self.param_lists.is_empty() {
            return;
        }
        let infos = self.param_infos(sim);
        let mut sent = 0;
        while !self.param_lists.is_empty() {
            let k = self.param_turn % self.param_lists.len();
            let l = self.param_lists[k];
            if l.next_index >= infos.len() {
                self.param_lists.remove(k);
                continue;
            }
            if self.param_next_us > now.0 || sent >= PARAM_LIST_BURST_MAX {
                break;
            }
            let peer = (l.peer != 0).then_some(l.peer);
            self.param_value_to(
                sim,
                now,
                Some(l.link),
                peer,
                &infos[l.next_index],
                l.next_index,
                infos.len(),
            );
            sent += 1;
            self.param_lists[k].next_index += 1;
            self.param_turn = k + 1;
            // Late polls do not build up a backlog to send in one burst later.
            self.param_next_us = (self.param_next_us + PARAM_LIST_INTERVAL_US)
                .max(now.0.saturating_sub(PARAM_LIST_INTERVAL_US));
        }
    }

    /// PARAM_REQUEST_READ: the PARAM_VALUE asked for (by index, or by name when the index is
    /// negative) on `link`, or a warning naming the unknown parameter.
    pub(super) fn param_request_read(
        &mut self,
        sim: &Simulation,
        link: usize,
        d: &c::PARAM_REQUEST_READ_DATA,
    ) {
        let now = sim.time();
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
        self.param_value_to(sim, now, link, None, info, index, count);
    }

    /// [`Self::param_value`] to one peer of `link` (`peer`: Some), or all on it.
    #[allow(clippy::too_many_arguments)]
    fn param_value_to(
        &mut self,
        sim: &Simulation,
        now: SimTime,
        link: Option<usize>,
        peer: Option<u32>,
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
        self.send_to(now, link, peer, msg.into());
    }

    pub(super) fn param_set(&mut self, sim: &mut Simulation, link: usize, d: &c::PARAM_SET_DATA) {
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
}

fn char_array_str(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}
