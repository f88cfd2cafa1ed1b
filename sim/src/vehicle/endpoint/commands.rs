//! COMMAND_LONG / COMMAND_INT: the commands the vehicle runs, their COMMAND_ACK, and the
//! GPS failures MAV_CMD_INJECT_FAILURE creates.

use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;

use super::super::transfer;
use super::telemetry::{Stream, DEFAULT_RATES, RSS_ID};
use super::{e, VehicleEndpoint, COMPONENT_ID, SYSTEM_ID};
use crate::autopilot::{CommandError, FlightMode};
use crate::faults::GpsFault;
use crate::runner::Simulation;
use crate::time::SimTime;
use rcaapf_mav::codec::{self, Frame};
use rcaapf_mav::geo::{units, GeoPoint};

/// `command` returns this when it has sent the ACK itself (before a reply message).
const ALREADY_ACKED: u32 = u32::MAX;

crate::params::px4_params_pub! {
    /// Magnitudes of the GPS faults MAV_CMD_INJECT_FAILURE creates (unit GPS), per failure type.
    pub struct FailureParams {
        /// `wrong`: offset north (m).
        wrong_n_m: f64 = 0.0, "SIM_GPS_WRONG_N", "m", [-10000.0, 10000.0];
        /// `wrong`: offset east (m).
        wrong_e_m: f64 = 25.0, "SIM_GPS_WRONG_E", "m", [-10000.0, 10000.0];
        /// `wrong`: offset down (m).
        wrong_d_m: f64 = 0.0, "SIM_GPS_WRONG_D", "m", [-10000.0, 10000.0];
        /// `slow`: drag rate north (m/s).
        slow_n_m_s: f64 = 0.5, "SIM_GPS_SLOW_N", "m/s", [-50.0, 50.0];
        /// `slow`: drag rate east (m/s).
        slow_e_m_s: f64 = 0.0, "SIM_GPS_SLOW_E", "m/s", [-50.0, 50.0];
        /// `slow`: drag rate down (m/s).
        slow_d_m_s: f64 = 0.0, "SIM_GPS_SLOW_D", "m/s", [-50.0, 50.0];
        /// `slow`: above 0, a ramp accelerating at this rate (m/s^2) up to the drag rate; 0: at once.
        slow_acc_m_s2: f64 = 0.0, "SIM_GPS_SLOW_ACC", "m/s^2", [0.0, 10.0];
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

impl VehicleEndpoint {
    /// COMMAND_LONG: runs the command and ACKs it on `link`.
    pub(super) fn command_long(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        f: &Frame,
        d: &c::COMMAND_LONG_DATA,
    ) {
        let now = sim.time();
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

    /// COMMAND_INT: runs the command and ACKs it on `link`.
    pub(super) fn command_int(
        &mut self,
        sim: &mut Simulation,
        link: usize,
        f: &Frame,
        d: &c::COMMAND_INT_DATA,
    ) {
        let now = sim.time();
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

    /// Frames whose enum fields hold values the dialect does not know: answer commands and
    /// mission items honestly instead of leaving the sender to time out.
    pub(super) fn handle_invalid(&mut self, sim: &mut Simulation, link: usize, f: &Frame, id: u32) {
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
                        let msg = self.stores.ack(f, mtype, result);
                        self.send(now, Some(link), msg.into());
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
            self.queue(now, Some(link), bytes);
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
                        down_m: fp.wrong_d_m,
                    },
                    5 => {
                        let v = [fp.slow_n_m_s, fp.slow_e_m_s, fp.slow_d_m_s];
                        let speed_m_s = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                        if fp.slow_acc_m_s2 > 0.0 && speed_m_s > 0.0 {
                            let k = fp.slow_acc_m_s2 / speed_m_s;
                            GpsFault::Ramp {
                                onset_s,
                                north_m_s2: v[0] * k,
                                east_m_s2: v[1] * k,
                                down_m_s2: v[2] * k,
                                max_speed_m_s: speed_m_s,
                            }
                        } else {
                            GpsFault::Drift {
                                onset_s,
                                north_m_s: v[0],
                                east_m_s: v[1],
                                down_m_s: v[2],
                            }
                        }
                    }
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
