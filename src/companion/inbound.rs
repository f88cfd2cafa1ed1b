//! Frames from the autopilot into the companion's state: the vehicle's clock, its telemetry,
//! the replies to pending operations, and the inputs (IMU, baro, GPS, RSS) of the filters.

use mavlink::dialects::common::{self as c, MavMessage as M};
use mavlink::MessageData;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_mav::dialect;
use rcaapf_mav::geo::{units, GeoPoint, LocalFrame};

use super::events::Event;
use super::link::{PendingCommand, Progress};
use super::phase::{Phase, Step};
use super::{
    drag_k_per_m, Companion, Nav, BCOEF_PARAM, CLOCK_BACK_TOLERANCE_US, CLOCK_RESYNC_COUNT,
    LOSSY_LINK_HOLD_US, MAX_BOOT_US, MCOEF_PARAM, READMIT_RESET_S, RSS_HOLD_US,
};
use crate::detect::monitor::calm_air;
use crate::detect::monitor::GpsMonitor;
use crate::detect::Alarm;
use crate::localize::nav::{
    BridgeError, GpsFix, ImuInput, NavFilter, NavInit, NavInput, Rewindable,
};
use crate::localize::rss::PathLoss;
use crate::localize::Gbs;

impl Companion {
    /// The message ids the companion acts on ([`Companion::on_message`], the pending
    /// operations of `link.rs`, [`Companion::on_project_message`]); every other frame on the
    /// link (the vehicle's other telemetry, forwarded traffic) is stepped over unparsed.
    fn reads(message_id: u32) -> bool {
        matches!(
            message_id,
            c::HEARTBEAT_DATA::ID
                | c::SYS_STATUS_DATA::ID
                | c::SYSTEM_TIME_DATA::ID
                | c::PARAM_VALUE_DATA::ID
                | c::GPS_RAW_INT_DATA::ID
                | c::LOCAL_POSITION_NED_DATA::ID
                | c::MISSION_COUNT_DATA::ID
                | c::MISSION_ITEM_INT_DATA::ID
                | c::MISSION_REQUEST_INT_DATA::ID
                | c::MISSION_ACK_DATA::ID
                | c::MISSION_ITEM_REACHED_DATA::ID
                | c::ATTITUDE_QUATERNION_DATA::ID
                | c::HIGHRES_IMU_DATA::ID
                | c::COMMAND_ACK_DATA::ID
                | c::HOME_POSITION_DATA::ID
                | c::EXTENDED_SYS_STATE_DATA::ID
                | dialect::RCAAPF_GBS_DATA::ID
                | dialect::RCAAPF_RSS_DATA::ID
        )
    }

    pub fn handle_datagram(&mut self, bytes: &[u8]) {
        // Each message is handled as it is decoded (decoding reads only `bytes`), with no
        // list of frames or copy of their payloads per datagram; malformed frames are
        // dropped. Only the autopilot's frames are read.
        let autopilot = (
            self.cfg.autopilot_system_id,
            self.cfg.autopilot_component_id,
        );
        codec::visit_datagram_where(
            bytes,
            Self::reads,
            |header, _, message| {
                if (header.system_id, header.component_id) != autopilot {
                    return;
                }
                match &message {
                    Ok(AnyMessage::Common(m)) => self.on_message(m),
                    Ok(AnyMessage::Rcaapf(m)) => self.on_project_message(m),
                    Err(_) => {}
                }
            },
            |_| {},
        );
    }

    /// A vehicle timestamp: the clock follows it while it stays within
    /// [`CompanionConfig::clock_jump_max_s`] ahead of the clock and at most
    /// [`CLOCK_BACK_TOLERANCE_US`] behind it (streams interleave; SYSTEM_TIME is in ms). A
    /// timestamp outside that window is not adopted and starts a candidate timeline, reported
    /// as `clock_jump`; the candidate is adopted (reported again, `adopted: true`) once
    /// [`CLOCK_RESYNC_COUNT`] timestamps in a row follow it forward with none on the clock's
    /// own timeline between them (a vehicle that was silent for a while). A timeline behind the
    /// clock kept to in the same way is a new boot of the autopilot: reported
    /// (`vehicle_rebooted`), the clock re-based on it and the vehicle synced again from scratch
    /// ([`Companion::on_reboot`]). The first timestamp sets the clock. A timestamp over
    /// [`MAX_BOOT_US`] is none of these: refused, counted, and reported (`bad_clock`) at the
    /// first of a run. Returns whether
    /// `t_us` is on the clock's timeline (a message stamped off it is not used).
    fn advance_time(&mut self, t_us: u64) -> bool {
        if t_us > MAX_BOOT_US {
            self.bad_clock_stamps += 1;
            if !self.in_bad_clock {
                self.in_bad_clock = true;
                self.emit(Event::BadClock {
                    phase: self.phase,
                    stamp_s: t_us as f64 * 1e-6,
                });
            }
            return false;
        }
        self.in_bad_clock = false;
        if !self.clock_set {
            self.clock_set = true;
            self.now_us = t_us;
            self.first_stamp_us = t_us;
            return true;
        }
        let ahead_max_us = (self.cfg.clock_jump_max_s * 1e6) as u64;
        let on_timeline = |now_us: u64| {
            t_us <= now_us.saturating_add(ahead_max_us)
                && t_us.saturating_add(CLOCK_BACK_TOLERANCE_US) >= now_us
        };
        if on_timeline(self.now_us) {
            self.now_us = self.now_us.max(t_us);
            self.clock_candidate = None;
            return true;
        }
        match self.clock_candidate {
            Some((last_us, n)) if on_timeline(last_us) => {
                let (last_us, n) = (last_us.max(t_us), n + 1);
                self.clock_candidate = Some((last_us, n));
                if n >= CLOCK_RESYNC_COUNT && last_us < self.now_us {
                    // Behind the clock and kept to: the autopilot booted again.
                    self.on_reboot(last_us);
                    return false;
                }
                if n >= CLOCK_RESYNC_COUNT && last_us > self.now_us {
                    let (from_s, to_us) = (self.time_s(), last_us);
                    self.clock_candidate = None;
                    self.now_us = to_us;
                    let phase = self.phase;
                    self.emit(Event::ClockJump {
                        phase,
                        adopted: true,
                        from_s,
                        to_s: to_us as f64 * 1e-6,
                    });
                    return true;
                }
            }
            _ => {
                self.clock_candidate = Some((t_us, 1));
                let phase = self.phase;
                self.emit(Event::ClockJump {
                    phase,
                    adopted: false,
                    from_s: self.time_s(),
                    to_s: t_us as f64 * 1e-6,
                });
            }
        }
        false
    }

    fn on_project_message(&mut self, m: &dialect::MavMessage) {
        match m {
            dialect::MavMessage::RCAAPF_GBS(g) => {
                self.gbs_count = Some(g.count);
                self.gbs.insert(g.gbs_id, g.clone());
            }
            dialect::MavMessage::RCAAPF_RSS(r) => {
                if !self.advance_time(r.time_usec) {
                    return;
                }
                // A reading of an older epoch (overtaken on the link) or one this epoch already
                // has (duplicated) is not fused again.
                let late = self.last_rss_us.is_some_and(|t| r.time_usec < t);
                let again = self.rss_batch.as_ref().is_some_and(|(t, v)| {
                    *t == r.time_usec && v.iter().any(|(id, _)| *id == r.gbs_id)
                });
                if late || again {
                    return;
                }
                self.last_rss_us = Some(r.time_usec);
                match self.rss_batch.as_mut() {
                    Some((t, v)) if *t == r.time_usec => v.push((r.gbs_id, r.rss_dbm as f64)),
                    _ => {
                        self.flush_rss();
                        // Room for one reading per GBS (the batch is an epoch's readings).
                        let mut readings =
                            Vec::with_capacity(self.gbs_count.map_or(1, usize::from).max(1));
                        readings.push((r.gbs_id, r.rss_dbm as f64));
                        self.rss_batch = Some((r.time_usec, readings));
                    }
                }
            }
        }
    }

    fn flush_rss(&mut self) {
        let Some((t, readings)) = self.rss_batch.take() else {
            return;
        };
        let t_s = t as f64 * 1e-6;
        if let Some(r) = self.recovery_nav.as_mut() {
            let input = NavInput::Rss {
                t_s,
                readings: readings.clone(),
            };
            if let Some(forks) = self.forks.as_mut() {
                forks.on_input(&input);
            }
            r.push(input);
        }
        match self.nav.as_mut() {
            Some(Nav::Monitor(m)) => m.on_rss(t_s, readings),
            Some(Nav::Filter(f)) => {
                f.fuse_rss(&readings);
            }
            // Kept for a rejoin without the vehicle's position (an RSS fix starts it).
            None => self.last_rss = Some((t, readings)),
        }
    }

    fn on_message(&mut self, m: &M) {
        // Pending operations see every message first.
        if let Some(p) = self.setup.as_mut() {
            if !matches!(p.on_message(m), Progress::Pending) {
                self.setup = None;
                self.next_setup();
            }
        }
        if let Some(p) = self.params.as_mut() {
            if p.on_message(m) == Progress::Done(()) {
                let name = p.name.clone();
                self.params = None;
                self.next_param();
                self.on_param_confirmed(&name);
            }
        }
        if let Some(cmd) = self.command.as_mut() {
            match cmd.on_message(m) {
                Progress::Done(_) => {
                    let c = cmd.command;
                    self.command = None;
                    self.on_command_done(c);
                }
                Progress::Failed(why) => {
                    self.command = None;
                    self.emit(Event::CommandFailed {
                        phase: self.phase,
                        reason: why,
                    });
                }
                Progress::Pending => {}
            }
        }
        if let Some(d) = self.download.as_mut() {
            let now = self.now_us;
            match d.on_message(&mut self.out, now, m) {
                Progress::Done(items) => {
                    let t = d.mission_type;
                    self.download = None;
                    self.on_download(t, items);
                }
                Progress::Failed(why) => {
                    self.download = None;
                    self.emit(Event::DownloadFailed {
                        phase: self.phase,
                        reason: why,
                    });
                }
                Progress::Pending => {}
            }
        }
        if let Some(u) = self.upload.as_mut() {
            let now = self.now_us;
            match u.on_message(&mut self.out, now, m) {
                Progress::Done(()) => {
                    self.upload = None;
                    self.emit(Event::UploadDone {
                        phase: self.phase,
                        waypoints: self.plan_ne.len().saturating_sub(1),
                    });
                    self.step = Some(Step::Start);
                    self.hold_sent_us = now;
                    self.command = Some(PendingCommand::start(&mut self.out, now, 300, [0.0; 7]));
                }
                Progress::Failed(why) => {
                    self.upload = None;
                    self.emit(Event::UploadFailed {
                        phase: self.phase,
                        reason: why,
                    });
                    self.step = Some(Step::Plan); // try again with a fresh plan
                }
                Progress::Pending => {}
            }
        }
        // Any frame of the autopilot starts the sync (a restarted companion on a lossy link
        // does not wait for the 1 Hz HEARTBEAT).
        if !self.vehicle_seen {
            self.vehicle_seen = true;
            self.start_sync();
        }
        match m {
            M::HEARTBEAT(h) => {
                self.armed = h.base_mode.bits() & 128 != 0;
            }
            M::SYSTEM_TIME(t) => {
                self.advance_time(t.time_boot_ms as u64 * 1000);
            }
            M::HOME_POSITION(h) if self.home.is_none() => {
                let home = GeoPoint::new(
                    units::e7_to_deg(h.latitude),
                    units::e7_to_deg(h.longitude),
                    h.altitude as f64 * 1e-3,
                );
                self.home = Some(home);
                self.frame = Some(LocalFrame::new(home));
            }
            M::ATTITUDE_QUATERNION(a) => {
                self.q = Some(UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
                    a.q1 as f64,
                    a.q2 as f64,
                    a.q3 as f64,
                    a.q4 as f64,
                )));
            }
            M::EXTENDED_SYS_STATE(s) => {
                self.landed_state = s.landed_state as u8;
                if self.landed_state == 2 {
                    self.was_flying = true;
                }
            }
            M::SYS_STATUS(s) => {
                let healthy = s.onboard_control_sensors_health.bits() & 32 != 0;
                if self.phase == Phase::Nominal && !healthy && self.gps_health {
                    self.set_phase(Phase::Suspect);
                    self.emit(Event::Suspect {
                        phase: self.phase,
                        reason: "autopilot reports GPS unhealthy".to_string(),
                    });
                } else if self.phase == Phase::Suspect && healthy {
                    self.set_phase(Phase::Nominal);
                }
                self.gps_health = healthy;
            }
            M::LOCAL_POSITION_NED(p) => {
                self.vehicle_pos_us = Some(self.now_us);
                self.vehicle_pos_ned = Some(Vector3::new(p.x as f64, p.y as f64, p.z as f64));
                self.vehicle_vel_ned = Some(Vector3::new(p.vx as f64, p.vy as f64, p.vz as f64));
            }
            M::PARAM_VALUE(v) => {
                let name = String::from_utf8_lossy(v.param_id.as_ref())
                    .trim_end_matches('\0')
                    .to_string();
                if name == "EKF2_GPS_CTRL" && self.gps_ctrl_read.is_none() {
                    self.gps_ctrl_read = Some(v.param_value.to_bits() as i32);
                }
                // The vehicle's stated drag: the recovery filter's prior while GPS still aids it.
                let value = v.param_value as f64;
                let fresh = match name.as_str() {
                    BCOEF_PARAM => self.bcoef_kg_m2.is_none(),
                    MCOEF_PARAM => self.mcoef_per_s.is_none(),
                    _ => false,
                };
                if fresh && value.is_finite() && value > 0.0 {
                    let sigma = self.cfg.bcoef_rel_sigma;
                    let filter = self
                        .recovery_nav
                        .as_mut()
                        .filter(|r| r.gps_trusted)
                        .map(|r| &mut r.filter);
                    if name == BCOEF_PARAM {
                        self.bcoef_kg_m2 = Some(value);
                        if let Some(f) = filter {
                            f.set_drag_coefficient(drag_k_per_m(value), sigma);
                        }
                    } else {
                        self.mcoef_per_s = Some(value);
                        if let Some(f) = filter {
                            f.set_rotor_drag(value, sigma);
                        }
                    }
                }
            }
            M::MISSION_ITEM_REACHED(r) => {
                if matches!(self.phase, Phase::Resumed) {
                    self.emit(Event::ItemReached {
                        phase: self.phase,
                        seq: r.seq,
                    });
                }
            }
            M::HIGHRES_IMU(i) => self.on_imu(i),
            M::GPS_RAW_INT(g) => {
                self.on_gps(g);
                // The radio's readings of the same epoch right after the fix: the filters
                // propagate their covariance once for both.
                self.flush_rss();
            }
            _ => {}
        }
    }

    /// The vehicle's stated drag (`EKF2_BCOEF_X`, `EKF2_MCOEF`, as far as read) as `f`'s prior.
    pub(super) fn apply_vehicle_drag(&self, f: &mut NavFilter) {
        let sigma = self.cfg.bcoef_rel_sigma;
        if let Some(b) = self.bcoef_kg_m2 {
            f.set_drag_coefficient(drag_k_per_m(b), sigma);
        }
        if let Some(m) = self.mcoef_per_s {
            f.set_rotor_drag(m, sigma);
        }
    }

    /// The ground base stations the vehicle announced.
    pub fn gbs_list(&self) -> Vec<Gbs> {
        self.gbs
            .values()
            .map(|g| Gbs {
                id: g.gbs_id,
                pos_ned_m: Vector3::new(g.north_m as f64, g.east_m as f64, -(g.up_m as f64)),
                path_loss: PathLoss {
                    p0_dbm: g.p0_dbm as f64,
                    alpha: g.alpha as f64,
                },
            })
            .collect()
    }

    fn on_imu(&mut self, i: &c::HIGHRES_IMU_DATA) {
        if !self.advance_time(i.time_usec) {
            return;
        }
        let Some(q) = self.q else { return };
        // A sample older than the latest (overtaken on the link, or repeated) is dropped, and
        // the latest kept: its interval has been integrated.
        if self.last_imu_us.is_some_and(|t| i.time_usec <= t) {
            return;
        }
        let prev = self.last_imu_us.replace(i.time_usec);
        let Some(prev) = prev else { return };
        self.watch_link_loss(i.time_usec - prev);
        // The readings wait for the next GPS fix (at most RSS_HOLD_US; without GPS they go in
        // on their own).
        if self
            .rss_batch
            .as_ref()
            .is_some_and(|(t, _)| i.time_usec.saturating_sub(*t) >= RSS_HOLD_US)
        {
            self.flush_rss();
        }
        let imu = ImuInput {
            t_s: i.time_usec as f64 * 1e-6,
            dt_s: (i.time_usec - prev) as f64 * 1e-6,
            accel_b_m_s2: Vector3::new(i.xacc as f64, i.yacc as f64, i.zacc as f64),
            gyro_b_rad_s: Vector3::new(i.xgyro as f64, i.ygyro as f64, i.zgyro as f64),
            q_nb: q,
        };
        // Samples lost on the link: their span bridged from the two around it, with the
        // error of that guess.
        let (bridge, imu) = match self.last_imu.replace(imu) {
            Some(p) => match imu.bridged(&p, 1.0 / self.cfg.imu_rate_hz) {
                (Some(b), own) => {
                    let per_change = self.cfg.imu_bridge_error_per_change;
                    (Some((b, imu.bridge_error(&p, per_change))), own)
                }
                (None, own) => (None, own),
            },
            None => (None, imu),
        };
        let home_alt = self.home.map(|h| h.alt_m);
        let baro = home_alt.map(|h| i.pressure_alt as f64 - h);
        let baro_new = baro.filter(|b| self.last_baro_alt != Some(*b));
        if baro_new.is_some() {
            self.last_baro_alt = baro_new;
        }
        let mut alarms = Vec::new();
        if let Some(b) = bridge {
            alarms = self.integrate_imu(b.0, None, Some(b.1));
        }
        alarms.extend(self.integrate_imu(imu, baro_new, None));
        self.on_alarms(alarms);
    }

    /// One IMU input (and a new baro altitude beside it) into the navigation filters; the
    /// monitor's alarms. `bridge`: the input spans samples lost on the link, with the error of
    /// its guessed means ([`ImuInput::bridge_error`]).
    fn integrate_imu(
        &mut self,
        imu: ImuInput,
        baro_new: Option<f64>,
        bridge: Option<BridgeError>,
    ) -> Vec<Alarm> {
        let mut alarms = Vec::new();
        // The drag is air drag only in the air: MAV_LANDED_STATE_IN_AIR, or TAKEOFF / LANDING
        // clear of the ground (the descent at the goal is flown on it too).
        let clear = self.last_baro_alt.is_some_and(|a| a > 1.0);
        let airborne = self.landed_state == 2 || (matches!(self.landed_state, 3 | 4) && clear);
        match self.nav.as_mut() {
            Some(Nav::Monitor(m)) => {
                alarms = m.on_imu(imu);
                if let Some(b) = baro_new {
                    m.on_baro(imu.t_s, b);
                }
                if let Some(r) = self.recovery_nav.as_mut() {
                    r.filter.set_airborne(airborne);
                    let inputs = [
                        Some(NavInput::Imu(imu)),
                        bridge.map(|error| NavInput::BridgeError { bridge: imu, error }),
                        baro_new.map(|b| NavInput::Baro {
                            t_s: imu.t_s,
                            alt_m: b,
                        }),
                    ];
                    let mut forks = self.forks.as_mut().filter(|f| !f.is_empty());
                    if let Some(f) = forks.as_mut() {
                        f.set_airborne(airborne);
                    }
                    for input in inputs.into_iter().flatten() {
                        if let Some(f) = forks.as_mut() {
                            f.on_input(&input);
                        }
                        r.push(input);
                    }
                    // The second velocity-step reference: this INS, GPS-aided until the alarm.
                    m.on_ins_imu(&r.filter, &imu, self.last_gust_sigma_m_s, bridge.as_ref());
                }
            }
            Some(Nav::Filter(f)) => {
                f.set_airborne(airborne);
                f.predict(&imu);
                if let Some(error) = bridge {
                    f.add_bridge_error(&imu, &error);
                }
                if let Some(b) = baro_new {
                    f.fuse_baro(b);
                }
                // Zero-velocity update while resting on the ground (within 0.5 m of home
                // altitude, the IMU still): without it the INS keeps the drift it had at
                // touchdown, the vehicle's EV-fused estimate moves with it, and its land
                // detector never sees it stop.
                let still = imu.gyro_b_rad_s.norm() < 0.05
                    && (imu.accel_b_m_s2.norm() - crate::localize::nav::GRAVITY_M_S2).abs() < 0.3;
                let low = self.last_baro_alt.is_some_and(|a| a < 0.5);
                if still && low && imu.t_s - self.last_zupt_s >= 0.1 {
                    self.last_zupt_s = imu.t_s;
                    f.fuse_velocity_ned(&Vector3::zeros(), 0.05);
                }
            }
            None => {}
        }
        alarms
    }

    /// IMU samples missing from the requested stream (a gap over 2.5 periods) are the link's
    /// loss: for [`LOSSY_LINK_HOLD_US`] from then the dropout test wants a report without a
    /// fix before it takes a silence of fixes for the receiver's.
    fn watch_link_loss(&mut self, dt_us: u64) {
        let period_us = 1e6 / self.cfg.imu_rate_hz;
        let lossy = (dt_us as f64) > 2.5 * period_us;
        if lossy {
            self.lossy_until_us = Some(self.now_us + LOSSY_LINK_HOLD_US);
        }
        let counting = self.lossy_until_us.is_some_and(|t| self.now_us < t);
        if let Some(Nav::Monitor(m)) = self.nav.as_mut() {
            m.count_gps_reports(counting);
        }
    }

    fn new_monitor(&self, init: NavInit) -> Nav {
        Nav::Monitor(Box::new(GpsMonitor::new(
            self.cfg.monitor,
            self.cfg.nav.clone(),
            self.gbs_list(),
            init,
        )))
    }

    fn on_gps(&mut self, g: &c::GPS_RAW_INT_DATA) {
        // A fix older than the latest (overtaken on the link) is not used.
        if self.last_gps_us.is_some_and(|t| g.time_usec < t) && (g.fix_type as u32) >= 3 {
            return;
        }
        // A report without a fix: on a lossy link, the silence of fixes that follows is the
        // receiver's only with one of these in it (else the link lost the fixes).
        if (g.fix_type as u32) < 3 {
            if let Some(Nav::Monitor(m)) = self.nav.as_mut() {
                m.on_gps_report();
            }
        }
        if (g.fix_type as u32) < 3 || self.last_gps_us == Some(g.time_usec) {
            return;
        }
        self.last_gps_us = Some(g.time_usec);
        let Some(frame) = self.frame else { return };
        let pos = frame.to_ned(GeoPoint::new(
            units::e7_to_deg(g.lat),
            units::e7_to_deg(g.lon),
            g.alt as f64 * 1e-3,
        ));
        let t_s = g.time_usec as f64 * 1e-6;
        if self.nav.is_none() {
            if self.synced() && self.q.is_some() && self.gps_ctrl_read != Some(0) {
                let init = NavInit {
                    t_s,
                    pos_ned_m: pos,
                    pos_sigma_m: 3.0,
                    vel_ned_m_s: Vector3::zeros(),
                    vel_sigma_m_s: 1.0,
                };
                self.nav = Some(self.new_monitor(init));
                self.recovery_nav = self.cfg.recovery_nav.clone().map(|p| {
                    let mut f = NavFilter::new(p, self.gbs_list(), init);
                    self.apply_vehicle_drag(&mut f);
                    Box::new(Rewindable::new(f, self.cfg.monitor.history_s, 0.5))
                });
                self.set_phase(Phase::Nominal);
                self.emit(Event::Monitoring {
                    phase: self.phase,
                    gbs: self.gbs.len(),
                });
            }
            return;
        }
        if self.gps_gap.is_some() && self.alarm.is_none() {
            // The fix is back within the grace: a fresh monitor from here (it latched the
            // dropout and stopped trusting GPS), the recovery filter's velocity to start from.
            self.gps_gap = None;
            let vel = self
                .recovery_nav
                .as_ref()
                .map(|r| r.filter.vel_ned_m_s())
                .unwrap_or_else(Vector3::zeros);
            let init = NavInit {
                t_s,
                pos_ned_m: pos,
                pos_sigma_m: 3.0,
                vel_ned_m_s: vel,
                vel_sigma_m_s: 0.5,
            };
            self.nav = Some(self.new_monitor(init));
            self.last_gap_end_s = Some(t_s);
            self.emit(Event::GpsBack { phase: self.phase });
        }
        if let (Some(Nav::Filter(f)), Some(a), Some(gate)) = (
            self.nav.as_mut(),
            self.alarm.as_ref(),
            self.cfg.readmit_gate_sd,
        ) {
            if a.kind == crate::detect::AlarmKind::Dropout && !self.rejoined {
                let fix = GpsFix {
                    t_s,
                    pos_ned_m: pos,
                    vel_ned_m_s: None,
                };
                let innov = f.gps_innovation(&fix);
                if innov.nis < gate * gate * innov.nu.len() as f64 {
                    f.fuse(&innov);
                    self.readmit_rejected = None;
                    self.gps_readmitted += 1;
                    if self.gps_readmitted == 1 {
                        self.emit(Event::GpsReadmitted {
                            phase: self.phase,
                            nis: innov.nis,
                        });
                    }
                } else {
                    // The receiver only lost the sky: if its fixes keep coming and keep
                    // disagreeing, it is the dead reckoning that drifted (gusts): reset to them,
                    // as EKF2 resets to a GPS it has rejected for EKF2_GPS_RST_TO.
                    let (since, n) = self.readmit_rejected.get_or_insert((t_s, 0));
                    *n += 1;
                    if t_s - *since >= READMIT_RESET_S && *n as f64 >= 5.0 * READMIT_RESET_S {
                        let lat = self.cfg.nav.gps_latency_s;
                        let p_now = pos + f.vel_ned_m_s() * lat;
                        let jump = (p_now.xy() - f.pos_ned_m().xy()).norm();
                        f.reset_horizontal_position(&p_now.xy(), self.cfg.nav.gps_gm_sigma_h_m);
                        self.readmit_rejected = None;
                        self.emit(Event::GpsReset {
                            phase: self.phase,
                            jump_m: jump,
                        });
                    }
                }
            }
        }
        if let Some(Nav::Monitor(m)) = self.nav.as_mut() {
            // GPS_RAW_INT carries ground speed and course, no vertical speed (NaN: unmeasured).
            let v = g.vel as f64 * 0.01;
            let cog = (g.cog as f64 * 0.01).to_radians();
            let vel = (self.cfg.gps_velocity && g.vel != u16::MAX && g.cog != u16::MAX)
                .then(|| Vector3::new(v * cog.cos(), v * cog.sin(), f64::NAN));
            let fix = GpsFix {
                t_s,
                pos_ned_m: pos,
                vel_ned_m_s: vel,
            };
            // The fix against the GPS-free forks first (they never take it), then a new fork
            // of the INS with it fused, in calm air while GPS is trusted.
            let mut fork_alarm = None;
            if let Some(r) = self.recovery_nav.as_mut() {
                if let Some(forks) = self.forks.as_mut() {
                    fork_alarm = forks.update(&fix);
                }
                r.push(NavInput::Gps(fix));
                if let Some(forks) = self.forks.as_mut() {
                    let calm = calm_air(
                        &r.filter,
                        self.last_gust_sigma_m_s,
                        self.cfg.monitor.velocity_step_ins.max_gust_sigma_m_s,
                    );
                    forks.spawn(t_s, &r.filter, calm && m.gps_trusted());
                }
            }
            let mut alarms = m.on_gps(fix);
            alarms.extend(fork_alarm.filter(|_| m.gps_trusted()));
            // The air-data check: GPS velocity (at its measurement time) against the airspeed
            // the recovery filter's drag reading gives.
            if let (Some(v), Some(r), Some(w)) =
                (vel, self.recovery_nav.as_ref(), self.wind_step.as_mut())
            {
                let lat = self.cfg.nav.gps_latency_s;
                // Only in steady cruise: the drag coefficients are learnt there, and a
                // manoeuvre's transients (tilting, the averaging window) are not wind.
                let steady = r.filter.accel_ned_m_s2().xy().norm() < 0.3;
                if let Some(u) = r.filter.drag_airspeed_at(t_s - lat) {
                    if steady && u.xy().norm() > 2.0 {
                        if let Some(a) = w.update(t_s, Vector2::new(v.x - u.x, v.y - u.y)) {
                            alarms.push(a);
                        }
                        if let Some(g) = w.gust_sigma_m_s() {
                            self.last_gust_sigma_m_s = Some(g);
                        }
                    }
                }
            }
            self.on_alarms(alarms);
        }
    }
}

#[cfg(test)]
mod tests;
