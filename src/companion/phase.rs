//! The phase machine: synchronisation with the vehicle, the alarm policy (dropout grace,
//! intermittent receivers), the take-over's parameter and command sequence, and the clock-driven
//! work of [`Companion::poll`].

use std::collections::VecDeque;

use mavlink::dialects::common::{self as c, MavMessage as M};

use super::events::{Event, NavSource};
use super::link::{self, Download, PendingCommand, PendingParam, Progress};
use super::{
    Companion, BCOEF_PARAM, BCOEF_TRIES, CLEARANCE_CHECK_US, HOLD_RETRY_US, MCOEF_PARAM,
    SYNC_RETRY_US,
};
use crate::detect::Alarm;

/// The companion's phase (see the module documentation of [`crate::companion`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Connecting,
    Syncing,
    Nominal,
    /// The autopilot's own EKF rejects GPS while the companion's tests have not fired.
    Suspect,
    FaultConfirmed,
    Recovering,
    Resumed,
    Landed,
    Failed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Step {
    SwitchSource,
    Hold,
    Plan,
    Upload,
    Start,
    Flying,
}

impl Companion {
    fn send_bcoef_read(&mut self) {
        self.bcoef_tries = self.bcoef_tries.saturating_add(1);
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.out.target.0,
                target_component: self.out.target.1,
                param_id: BCOEF_PARAM.into(),
            }));
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.out.target.0,
                target_component: self.out.target.1,
                param_id: MCOEF_PARAM.into(),
            }));
    }

    pub(super) fn next_setup(&mut self) {
        if let Some((cmd, p)) = self.setup_queue.pop_front() {
            self.setup = Some(PendingCommand::start(&mut self.out, self.now_us, cmd, p));
        }
    }

    pub(super) fn next_param(&mut self) {
        if let Some((name, v)) = self.param_queue.pop_front() {
            self.params = Some(match v {
                Ok(i) => PendingParam::int(&mut self.out, self.now_us, name, i),
                Err(r) => PendingParam::real(&mut self.out, self.now_us, name, r),
            });
        }
    }

    pub(super) fn start_sync(&mut self) {
        self.set_phase(Phase::Syncing);
        let now = self.now_us;
        let iv = (1e6 / self.cfg.imu_rate_hz).round() as f32;
        let cmds = [
            (511u16, [105.0, iv, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [31.0, iv, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [24.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (511, [32.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (512, [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (512, [52601.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ];
        self.setup_queue.extend(cmds);
        self.next_setup();
        self.out
            .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.out.target.0,
                target_component: self.out.target.1,
                param_id: "EKF2_GPS_CTRL".into(),
            }));
        self.send_bcoef_read();
        self.read_sent_us = Some(now);
        self.gps_ctrl_sent_us = Some(now);
        if !self.cfg.detect_only {
            self.download = Some(Download::start(&mut self.out, now, 0));
        }
        self.emit(Event::Connected { phase: self.phase });
    }

    pub(super) fn on_download(&mut self, mission_type: u8, items: Vec<c::MISSION_ITEM_INT_DATA>) {
        let now = self.now_us;
        match mission_type {
            0 => {
                self.emit(Event::MissionDownloaded {
                    phase: self.phase,
                    items: items.len(),
                });
                self.mission = Some(items);
                self.download = Some(Download::start(&mut self.out, now, 1));
            }
            _ => {
                self.emit(Event::FenceDownloaded {
                    phase: self.phase,
                    items: items.len(),
                });
                // One item per circle or polygon vertex (the return point aside).
                let points = items
                    .iter()
                    .filter(|it| matches!(it.command as u32, 5001..=5004))
                    .count();
                let limit = crate::plan::world::MAX_OBSTACLE_POINTS;
                if points > limit {
                    self.emit(Event::FenceTooLarge {
                        phase: self.phase,
                        limit,
                        points,
                    });
                }
                self.fence = Some(items);
            }
        }
    }

    pub(super) fn synced(&self) -> bool {
        if self.cfg.detect_only {
            return self.home.is_some()
                && self.gbs_count.is_some_and(|n| self.gbs.len() >= n as usize);
        }
        self.home.is_some()
            && self.mission.is_some()
            && self.fence.is_some()
            && self.gbs_count.is_some_and(|n| self.gbs.len() >= n as usize)
            && self.gps_ctrl_read.is_some()
    }

    pub(super) fn on_alarms(&mut self, alarms: Vec<Alarm>) {
        if alarms.is_empty() {
            return;
        }
        if self.alarm.is_some() {
            // Later alarms (the monitor latches one per kind) are reported, not acted on.
            for a in alarms {
                self.emit(Event::Alarm {
                    phase: self.phase,
                    alarm: (&a).into(),
                });
            }
            return;
        }
        let a = alarms
            .iter()
            .min_by(|x, y| x.t_detect_s.total_cmp(&y.t_detect_s))
            .cloned()
            .unwrap_or_else(|| alarms[0]);
        // A fix that stops coming is not a fix that lies: give it `dropout_grace_s` to come
        // back before taking over (the autopilot dead-reckons a short gap itself).
        if a.kind == crate::detect::AlarmKind::Dropout
            && self.cfg.dropout_grace_s > 0.0
            && self.cfg.recovery
        {
            let intermittent = self.cfg.intermittent_window_s > 0.0
                && self
                    .last_gap_end_s
                    .is_some_and(|t| self.time_s() - t <= self.cfg.intermittent_window_s);
            if !intermittent {
                if self.gps_gap.is_none() {
                    self.emit(Event::GpsGap {
                        phase: self.phase,
                        detect_s: a.t_detect_s,
                    });
                    self.gps_gap = Some((a, self.time_s()));
                }
                return;
            }
        }
        self.act_on_alarm(a);
    }

    /// The first alarm taken as a permanent fault.
    fn act_on_alarm(&mut self, a: Alarm) {
        self.gps_gap = None;
        self.set_phase(Phase::FaultConfirmed);
        self.emit(Event::FaultDetected {
            phase: self.phase,
            alarm: (&a).into(),
        });
        self.hand_over_navigation(&a);
        self.alarm = Some(a);
        self.hold_yaw_deg = self
            .q
            .filter(|_| self.cfg.hold_heading)
            .map(|q| q.euler_angles().2.to_degrees());
        if self.cfg.recovery {
            self.begin_recovery();
        }
    }

    fn begin_recovery(&mut self) {
        self.set_phase(Phase::Recovering);
        self.step = Some(Step::SwitchSource);
        let now = self.now_us;
        // External position on first, then GPS off, each confirmed before the next.
        // EV horizontal position (bit 0) and velocity (bit 2).
        self.param_queue = VecDeque::from([("EKF2_EV_CTRL", Ok(5)), ("EKF2_GPS_CTRL", Ok(0))]);
        // Fly the recovery gently: every manoeuvre a dead-reckoned vehicle makes is error its
        // estimate has to absorb (measured: 45-degree, 11 m/s chases ran the estimate away).
        if let Some((cruise, tilt, acc)) = self.cfg.gentle_flight {
            self.param_queue.extend([
                ("MPC_XY_CRUISE", Err(cruise)),
                ("MPC_TILTMAX_AIR", Err(tilt)),
                ("MPC_ACC_HOR", Err(acc)),
            ]);
        }
        // Come down quickly at the goal: the descent is time without GPS too (60 m at PX4's
        // 1.5 / 0.7 m/s is 47 s).
        if let Some((down, land)) = self.cfg.fast_descent {
            self.param_queue.extend([
                ("MPC_Z_VEL_MAX_DN", Err(down)),
                ("MPC_LAND_SPEED", Err(land)),
            ]);
        }
        self.params = None;
        self.next_param();
        self.next_odom_us = now;
    }

    pub(super) fn on_param_confirmed(&mut self, name: &str) {
        if name == "EKF2_GPS_CTRL" && self.step == Some(Step::SwitchSource) {
            self.emit(Event::SourceSwitched {
                phase: self.phase,
                source: NavSource::RssImu,
            });
            self.step = Some(Step::Hold);
            let now = self.now_us;
            self.command_hold(now);
        }
    }

    pub(super) fn on_command_done(&mut self, cmd: u16) {
        match (self.step, cmd) {
            (Some(Step::Hold), 176) => {
                self.emit(Event::Holding { phase: self.phase });
                self.step = Some(Step::Plan);
            }
            (Some(Step::Start), 300) => {
                self.step = Some(Step::Flying);
                self.set_phase(Phase::Resumed);
                self.emit(Event::MissionResumed { phase: self.phase });
            }
            _ => {}
        }
    }

    pub fn poll(&mut self) {
        let now = self.now_us;
        if let Some((a, t0)) = self.gps_gap {
            if self.time_s() - t0 >= self.cfg.dropout_grace_s {
                self.act_on_alarm(a);
            }
        }
        if now >= self.next_hb_us {
            self.next_hb_us = now.saturating_add(1_000_000);
            self.out.send(M::HEARTBEAT(c::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: c::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: c::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: c::MavModeFlag::empty(),
                system_status: c::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
        if !self.vehicle_seen {
            return;
        }
        if let Some(p) = self.setup.as_mut() {
            if let Progress::Failed(_) = p.poll(&mut self.out, now) {
                self.setup = None;
                self.next_setup();
            }
        }
        if self.gps_ctrl_read.is_none()
            && self
                .gps_ctrl_sent_us
                .is_some_and(|t| now.saturating_sub(t) > SYNC_RETRY_US)
        {
            self.out
                .send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: self.out.target.0,
                    target_component: self.out.target.1,
                    param_id: "EKF2_GPS_CTRL".into(),
                }));
            self.gps_ctrl_sent_us = Some(now);
        }
        self.request_missing(now);
        if (self.bcoef_kg_m2.is_none() || self.mcoef_per_s.is_none())
            && self.bcoef_tries > 0
            && self.bcoef_tries < BCOEF_TRIES
            && self
                .read_sent_us
                .is_some_and(|t| now.saturating_sub(t) > link::RETRY_US)
        {
            self.send_bcoef_read();
            self.read_sent_us = Some(now);
        }
        if let Some(d) = self.download.as_mut() {
            if let Progress::Failed(why) = d.poll(&mut self.out, now) {
                let t = d.mission_type;
                self.download = Some(Download::start(&mut self.out, now, t));
                let _ = why;
            }
        }
        if let Some(p) = self.params.as_mut() {
            if let Progress::Failed(why) = p.poll(&mut self.out, now) {
                self.params = None;
                self.param_queue.clear();
                self.fail(&why);
            }
        }
        if let Some(cmd) = self.command.as_mut() {
            if let Progress::Failed(why) = cmd.poll(&mut self.out, now) {
                self.command = None;
                self.emit(Event::CommandFailed {
                    phase: self.phase,
                    reason: why,
                });
            }
        }
        if let Some(u) = self.upload.as_mut() {
            if let Progress::Failed(why) = u.poll(&mut self.out, now) {
                self.upload = None;
                self.emit(Event::UploadFailed {
                    phase: self.phase,
                    reason: why,
                });
                self.step = Some(Step::Plan);
            }
        }
        // Rejoin after a restart: the autopilot is already off GPS. Only what navigation needs
        // is waited for (home, the GBS list, the attitude); the mission and fence come on.
        if self.nav.is_none()
            && !self.cfg.detect_only
            && self.gps_ctrl_read == Some(0)
            && !self.rejoined
            && self.home.is_some()
            && self.q.is_some()
            && self.gbs_count.is_some_and(|n| self.gbs.len() >= n as usize)
        {
            self.rejoin(now);
        }
        let recovering = matches!(
            self.step,
            Some(
                Step::SwitchSource
                    | Step::Hold
                    | Step::Plan
                    | Step::Upload
                    | Step::Start
                    | Step::Flying
            )
        );
        if recovering && now >= self.next_odom_us {
            self.next_odom_us = now.saturating_add((1e6 / self.cfg.odometry_hz) as u64);
            self.send_odometry();
        }
        match self.step {
            // A hold or start refused (a vehicle without a position yet) or never acknowledged:
            // asked again every HOLD_RETRY_US.
            Some(Step::Hold)
                if self.command.is_none()
                    && now.saturating_sub(self.hold_sent_us) >= HOLD_RETRY_US =>
            {
                self.command_hold(now);
            }
            Some(Step::Start)
                if self.command.is_none()
                    && now.saturating_sub(self.hold_sent_us) >= HOLD_RETRY_US =>
            {
                self.hold_sent_us = now;
                self.command = Some(PendingCommand::start(&mut self.out, now, 300, [0.0; 7]));
            }
            Some(Step::Plan)
                if self.command.is_none() && self.mission.is_some() && self.fence.is_some() =>
            {
                if self.keep_plan() {
                    self.step = Some(Step::Flying);
                } else if self.replan() {
                    self.upload_plan();
                } else if now.saturating_sub(self.last_plan_us) > 5_000_000 {
                    self.last_plan_us = now;
                    self.emit(Event::NoPath { phase: self.phase });
                }
            }
            Some(Step::Flying) => {
                // The cheap conditions first: the clearance check builds a world, and this runs
                // on every tick; it runs at CLEARANCE_CHECK_US (it was 7 % of a mission's
                // instructions at the SITL's 500 Hz; the sigma grows over tens of seconds).
                let recent = now.saturating_sub(self.last_plan_us) < 10_000_000;
                if !recent && self.armed && self.landed_state == 2 {
                    let due =
                        now.saturating_sub(self.last_clearance_check_us) >= CLEARANCE_CHECK_US;
                    let growth = self.cfg.replan_sigma_growth * self.plan_sigma_m.max(1.0);
                    let grown = self
                        .estimate()
                        .map(|(_, s)| s)
                        .filter(|s| due && *s > growth);
                    let tight = grown.is_some_and(|s| {
                        self.last_clearance_check_us = now;
                        self.remaining_clearance_m() < self.cfg.inflation_sigma * s
                    });
                    if tight || self.off_plan() {
                        self.step = Some(Step::Plan);
                    }
                }
                if self.was_flying
                    && !self.armed
                    && self.landed_state == 1
                    && self.phase != Phase::Landed
                {
                    self.set_phase(Phase::Landed);
                    self.emit(Event::Landed { phase: self.phase });
                }
            }
            _ => {}
        }
        if self.phase == Phase::FaultConfirmed
            && !self.cfg.recovery
            && self.was_flying
            && !self.armed
            && self.landed_state == 1
        {
            self.set_phase(Phase::Landed);
            self.emit(Event::Landed { phase: self.phase });
        }
    }

    /// AUTO.LOITER, the first step of a recovery's flight.
    pub(super) fn command_hold(&mut self, now: u64) {
        self.hold_sent_us = now;
        self.command = Some(PendingCommand::start(
            &mut self.out,
            now,
            176,
            [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
        ));
    }

    /// While syncing: the home position and the GBS list asked for again (REQUEST_MESSAGE)
    /// every [`SYNC_RETRY_US`] while missing (the set-up's one request may be lost).
    fn request_missing(&mut self, now: u64) {
        // From the first poll on the vehicle's clock (a sync begun on a HEARTBEAT may start
        // before any timestamp has set it).
        if !self.clock_set {
            return;
        }
        let t0 = *self.sync_started_us.get_or_insert(now);
        // (A world without GBS answers with none: asked for 10 s, no longer.)
        if now.saturating_sub(t0.max(self.last_request_us)) < SYNC_RETRY_US
            || now.saturating_sub(t0) > 10_000_000
        {
            return;
        }
        let gbs_missing = self.gbs_count.is_none_or(|n| self.gbs.len() < n as usize);
        for (missing, id) in [(self.home.is_none(), 242.0), (gbs_missing, 52601.0)] {
            if missing {
                self.last_request_us = now;
                // Fire and forget: the reply is the message itself.
                let _ = PendingCommand::start(
                    &mut self.out,
                    now,
                    512,
                    [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
            }
        }
    }

    pub(super) fn fail(&mut self, why: &str) {
        self.set_phase(Phase::Failed);
        self.step = None;
        self.emit(Event::Failed {
            phase: self.phase,
            reason: why.to_string(),
        });
    }
}
