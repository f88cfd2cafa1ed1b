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

/// A parameter list transfer running on one link: the next index to send and when.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ParamList {
    next_index: usize,
    next_us: u64,
}

impl VehicleEndpoint {
    /// PARAM_REQUEST_LIST: starts a paced transfer of every parameter's PARAM_VALUE on `link`
    /// (sent from [`Self::poll_param_lists`]). One transfer per link: the PARAM_VALUEs go to
    /// everyone on the link whoever asked (any sysid/compid), so a request while one runs
    /// restarts it from index 0, keeping its pace, instead of adding another.
    pub(super) fn param_request_list(&mut self, sim: &Simulation, link: usize) {
        let now = sim.time().0;
        let Some(slot) = self.param_lists.get_mut(link) else {
            return;
        };
        let next_us = slot.map_or(now, |l| l.next_us);
        *slot = Some(ParamList {
            next_index: 0,
            next_us,
        });
    }

    /// Sends the PARAM_VALUEs of the running list transfers that are due: one every
    /// [`PARAM_LIST_INTERVAL_US`] per link, at most [`PARAM_LIST_BURST_MAX`] per poll.
    pub(super) fn poll_param_lists(&mut self, sim: &Simulation, now: SimTime) {
        if self.param_lists.iter().all(Option::is_none) {
            return;
        }
        let infos = self.param_infos(sim);
        for link in 0..self.param_lists.len() {
            let mut sent = 0;
            while let Some(mut l) = self.param_lists[link] {
                if l.next_index >= infos.len() {
                    self.param_lists[link] = None;
                    break;
                }
                if l.next_us > now.0 || sent >= PARAM_LIST_BURST_MAX {
                    break;
                }
                self.param_value(
                    sim,
                    now,
                    Some(link),
                    &infos[l.next_index],
                    l.next_index,
                    infos.len(),
                );
                sent += 1;
                l.next_index += 1;
                // Late polls do not build up a backlog to send in one burst later.
                l.next_us = (l.next_us + PARAM_LIST_INTERVAL_US)
                    .max(now.0.saturating_sub(PARAM_LIST_INTERVAL_US));
                self.param_lists[link] = Some(l);
            }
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
