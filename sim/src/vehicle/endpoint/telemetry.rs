//! Telemetry: the messages built from the simulation's state, and the per-link streams
//! that send them at their rates (SET_MESSAGE_INTERVAL).

use mavlink::dialects::common::{self as c, MavMessage as M};
use nalgebra::Vector3;

use super::routing::codec_extra;
use super::{e, VehicleEndpoint, COMPONENT_ID, SIM_EPOCH_UNIX_US, SYSTEM_ID};
use crate::autopilot::{FlightMode, LandedState};
use crate::memo::Last;
use crate::runner::Simulation;
use crate::time::SimTime;
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::units;

#[derive(Debug, Clone, Copy)]
pub(super) struct Stream {
    pub(super) interval_us: Option<u64>,
    pub(super) next_us: u64,
}

/// Default telemetry rates (Hz), close to PX4's for a GCS link.
pub(super) const DEFAULT_RATES: &[(u32, f64)] = &[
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

/// The RSS readings go out as they are taken (one per GBS at the radio rate) unless a client
/// disables them with SET_MESSAGE_INTERVAL(52600, -1).
pub(super) const RSS_ID: u32 = 52600;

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

impl VehicleEndpoint {
    /// Refills [`Self::streams_next_us`] and [`Self::streams_due_us`] from the stream table
    /// (after a change to the table).
    pub(super) fn sync_due(&mut self) {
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

    /// Sends every stream that is due, in (link, id) order, and notes when the next one is.
    ///
    /// A message due on several links in the same poll is built and serialised once: nothing
    /// it is made of changes between the links (`make_message` reads the simulation and the
    /// battery, which a poll does not change), so the later links get the first link's
    /// frame with their own sequence number and CRC, the bytes `make_message` and `encode_v2`
    /// would give. HIGHRES_IMU is the exception (its mean is per link) and is built per link.
    pub(super) fn poll_streams(&mut self, sim: &Simulation, now: SimTime) {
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

    pub(super) fn autopilot_version(&self) -> AnyMessage {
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
    pub(super) fn make_message(&self, sim: &Simulation, id: u32) -> Option<Vec<AnyMessage>> {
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
                let voltage = self.battery.voltage_v();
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
                        battery_remaining: self.battery.remaining_pct(),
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
                // At most 65,535 items: the configuration and uploads are checked against it.
                let total = u16::try_from(ap.mission().len()).unwrap_or(u16::MAX);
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
                let v = self.battery.voltage_v();
                let mut cells = [u16::MAX; 10];
                for c in cells.iter_mut().take(4) {
                    *c = (v / 4.0 * 1000.0) as u16;
                }
                one(
                    out,
                    M::BATTERY_STATUS(c::BATTERY_STATUS_DATA {
                        current_consumed: self.battery.used_mah() as i32,
                        energy_consumed: -1,
                        temperature: i16::MAX,
                        voltages: cells,
                        current_battery: (self.battery_current_a(sim) * 100.0) as i16,
                        id: 0,
                        battery_function: c::MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                        mavtype: c::MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                        battery_remaining: self.battery.remaining_pct(),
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
}
