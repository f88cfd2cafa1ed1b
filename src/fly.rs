//! `rcaapf fly` in-process: the SITL, its MAVLink endpoint, the companion and a scripted
//! ground station in one lockstep loop. The frames between them are the bytes the UDP drivers
//! carry between processes; only the transport differs (an in-memory hand-over, one tick of
//! latency), so a seed reproduces a run bit for bit. [`link`] makes that hand-over lossy
//! (seeded loss, duplication, reordering and delay), and [`Flight::kill_companion`] /
//! [`Flight::start_companion`] stop the companion and start a fresh one mid-flight.

mod forked;
pub mod link;
mod restart;

use mavlink::dialects::common::MavMessage as M;
use nalgebra::Vector2;
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::headless::{Judge, Summary, TruthLog};
use rcaapf_sim::mission::MissionItem;
use rcaapf_sim::runner::{ConfigError, Outcome, SimConfig, Simulation};
use rcaapf_sim::vehicle::endpoint::VehicleEndpoint;

use crate::companion::link::{Outbox, PendingCommand, Progress, Upload};
use crate::companion::{Companion, CompanionConfig, Event, Phase, TimedEvent};
use crate::detect::AlarmKind;
pub use forked::{fly_forked, fly_forked_variants, fly_forked_variants_with_link};
pub use link::{LinkImpairment, LinkStats, LossyLink};

#[path = "fly_signing.rs"]
mod signing;
use signing::FlySigning;
pub use signing::{fly_signed, fly_with_link_signed};

/// Link numbers of the in-process vehicle.
pub const GCS_LINK: usize = 0;
pub const ONBOARD_LINK: usize = 1;

/// The ground station of `rcaapf fly`: uploads the scenario's mission and fence, starts the
/// mission (which arms), and waits for the vehicle to land and disarm.
#[derive(Clone)]
pub struct ScriptedGcs {
    out: Outbox,
    now_us: u64,
    step: u8,
    mission: Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>,
    fence: Vec<mavlink::dialects::common::MISSION_ITEM_INT_DATA>,
    upload: Option<Upload>,
    command: Option<PendingCommand>,
    armed: bool,
    flew: bool,
    done: bool,
    pub statustexts: Vec<(f64, String)>,
}

impl ScriptedGcs {
    /// The lists to upload are the vehicle's own initial ones (the scenario's plan).
    pub fn new(sim: &Simulation) -> Self {
        let ep = VehicleEndpoint::new(1, sim);
        let (mission, fence) = (
            ep.stores_ref().items(0).to_vec(),
            ep.stores_ref().items(1).to_vec(),
        );
        Self {
            out: Outbox::new(255, 190),
            now_us: 0,
            step: 0,
            mission,
            fence,
            upload: None,
            command: None,
            armed: false,
            flew: false,
            done: false,
            statustexts: Vec::new(),
        }
    }
    /// The message ids it acts on: HEARTBEAT (armed), SYSTEM_TIME (its clock), MISSION_ACK
    /// and MISSION_REQUEST_INT (uploads), COMMAND_ACK, STATUSTEXT (kept for the report).
    fn reads(message_id: u32) -> bool {
        matches!(message_id, 0 | 2 | 47 | 51 | 77 | 253)
    }
    pub fn finished(&self) -> bool {
        self.done
    }
    pub fn handle_datagram(&mut self, bytes: &[u8]) {
        // It reads only what it acts on (the telemetry streams are dropped unread), each frame
        // as it is decoded (no list of frames, no payload copies); malformed frames are dropped.
        codec::visit_datagram_where(
            bytes,
            Self::reads,
            |header, _, message| {
                if let Ok(AnyMessage::Common(m)) = &message {
                    self.on_message(header.component_id, m);
                }
            },
            |_| {},
        );
    }
    /// One message it reads, from component `component_id` of the vehicle.
    fn on_message(&mut self, component_id: u8, m: &M) {
        if let M::STATUSTEXT(s) = m {
            let text = String::from_utf8_lossy(s.text.as_ref())
                .trim_end_matches('\0')
                .to_string();
            self.statustexts.push((self.now_us as f64 * 1e-6, text));
        }
        if component_id != 1 {
            return;
        }
        match m {
            M::SYSTEM_TIME(t) => self.now_us = self.now_us.max(t.time_boot_ms as u64 * 1000),
            M::HEARTBEAT(h) => {
                self.armed = h.base_mode.bits() & 128 != 0;
                if self.armed {
                    self.flew = true;
                }
            }
            _ => {}
        }
        let now = self.now_us;
        if let Some(u) = self.upload.as_mut() {
            match u.on_message(&mut self.out, now, m) {
                Progress::Done(()) => {
                    self.upload = None;
                    self.step += 1;
                }
                Progress::Failed(_) => self.upload = None, // retried by poll
                Progress::Pending => {}
            }
        }
        if let Some(c) = self.command.as_mut() {
            if !matches!(c.on_message(m), Progress::Pending) {
                self.command = None;
                self.step += 1;
            }
        }
    }
    pub fn poll(&mut self) {
        let now = self.now_us;
        if now == 0 {
            return;
        }
        if let Some(u) = self.upload.as_mut() {
            if let Progress::Failed(_) = u.poll(&mut self.out, now) {
                self.upload = None;
            }
        }
        if let Some(c) = self.command.as_mut() {
            if let Progress::Failed(_) = c.poll(&mut self.out, now) {
                self.command = None;
            }
        }
        match self.step {
            // Let the estimator converge before arming (as a pilot waits for a fix).
            0 if self.upload.is_none() && now > 3_000_000 => {
                // The scenario's lists fit a MISSION_COUNT (checked when the simulation was made).
                self.upload = Upload::start(&mut self.out, now, 0, self.mission.clone()).ok()
            }
            1 if self.upload.is_none() => {
                self.upload = Upload::start(&mut self.out, now, 1, self.fence.clone()).ok()
            }
            2 if self.command.is_none() => {
                self.command = Some(PendingCommand::start(&mut self.out, now, 300, [0.0; 7]))
            }
            3 if self.flew && !self.armed => self.done = true,
            _ => {}
        }
    }
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.out.pop()
    }
}

/// The result of a flight, judged from the truth.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FlyReport {
    #[serde(flatten)]
    pub summary: Summary,
    /// Landed within `goal_radius_m` of the mission's goal, with no collision.
    pub reached_goal: bool,
    pub goal_radius_m: f64,
    pub final_distance_to_goal_m: f64,
    pub fault_onset_s: Option<f64>,
    pub detection_time_s: Option<f64>,
    pub detection_delay_s: Option<f64>,
    /// The test that raised the companion's alarm, by [`AlarmKind::name`] in JSON.
    #[serde(serialize_with = "serialize_alarm_kind")]
    pub detected_kind: Option<AlarmKind>,
    /// Horizontal error of the companion's estimate against the truth from detection on (m).
    pub nav_rmse_m: Option<f64>,
    pub nav_max_m: Option<f64>,
    pub replans: usize,
    /// The companion's phase at the end; in JSON by [`phase_name`].
    #[serde(serialize_with = "serialize_phase")]
    pub companion_phase: Phase,
    pub recovery: bool,
}

/// Why a flight could not fly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlyError {
    /// The simulator refuses the configuration or a fault added to it (its message names the
    /// field, the allowed range and the value).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The simulator refuses the fault of `variants[index]` (named as for `Config`).
    #[error("variants[{index}]: {error}")]
    Variant { index: usize, error: ConfigError },
    /// The flight of `variants[index]` ended without a report (its task panicked).
    #[error("variants[{index}]: the forked flight did not finish")]
    Unfinished { index: usize },
}

/// [`FlyReport::detected_kind`] in JSON: the kind's [`AlarmKind::name`], or `null`.
fn serialize_alarm_kind<S: serde::Serializer>(
    kind: &Option<AlarmKind>,
    s: S,
) -> Result<S::Ok, S::Error> {
    match kind {
        Some(k) => s.serialize_some(k.name()),
        None => s.serialize_none(),
    }
}

/// [`FlyReport::companion_phase`] in the report's JSON and the fault campaign's CSV: the
/// variant's name in lower case without separators (`faultconfirmed`, where the event log's
/// `Phase` serialization writes `fault_confirmed`).
pub fn phase_name(phase: Phase) -> String {
    format!("{phase:?}").to_lowercase()
}

fn serialize_phase<S: serde::Serializer>(phase: &Phase, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&phase_name(*phase))
}

/// One sample of the track: (t_s, truth NE, GPS NE as reported, companion estimate NE).
pub type TrackPoint = (
    f64,
    Vector2<f64>,
    Option<Vector2<f64>>,
    Option<Vector2<f64>>,
);

/// What the run leaves behind for files and plots.
#[derive(Default, Clone)]
pub struct FlyLogs {
    pub truth_csv: Option<String>,
    /// The companion's estimate beside the truth, at the truth log's rate (see
    /// [`ESTIMATE_CSV_HEADER`]).
    pub estimate_csv: Option<String>,
    pub events: Vec<TimedEvent>,
    pub tlog: Vec<u8>,
    /// Sampled at 2 Hz.
    pub track: Vec<TrackPoint>,
    /// (t_s, gbs id, rss dBm), every reading.
    pub rss: Vec<(f64, u8, f64)>,
    pub plans: Vec<Vec<Vector2<f64>>>,
}

/// Columns of `estimate.csv`: the companion's navigation filter against the truth. Attitude
/// and gyro-bias columns are the recovery filter's strapdown state (empty without it), also
/// before the alarm; `sigma_h_m` is the horizontal position standard deviation the filter
/// claims; then the simulated IMU's true gyro bias; then the recovery filter's drag coefficient
/// and wind (empty without drag fusion) beside the airframe's true coefficient (drag / mass) and
/// the true wind.
pub const ESTIMATE_CSV_HEADER: &str =
    "t_s,north_m,east_m,down_m,est_north_m,est_east_m,est_down_m,\
vn_m_s,ve_m_s,est_vn_m_s,est_ve_m_s,sigma_h_m,roll_rad,pitch_rad,yaw_rad,est_roll_rad,\
est_pitch_rad,est_yaw_rad,est_gyro_bias_x_rad_s,est_gyro_bias_y_rad_s,est_gyro_bias_z_rad_s,\
est_accel_bias_x_m_s2,est_accel_bias_y_m_s2,est_accel_bias_z_m_s2,gps_trusted,\
sigma_tilt_rad,sigma_yaw_rad,sigma_gyro_bias_xy_rad_s,gyro_bias_x_rad_s,gyro_bias_y_rad_s,\
gyro_bias_z_rad_s,est_drag_k_per_m,est_wind_n_m_s,est_wind_e_m_s,drag_k_per_m,wind_n_m_s,\
wind_e_m_s,est_rotor_drag_per_s,rotor_drag_per_s,est_gust_sigma_m_s,gust_sigma_m_s";

fn estimate_row(out: &mut String, sim: &Simulation, comp: &Companion) {
    use std::fmt::Write as _;
    let Some(f) = comp.nav_filter() else { return };
    let t = sim.truth();
    let p = f.pos_ned_m();
    let v = f.vel_ned_m_s();
    let c = f.pos_cov_m2();
    let (r, pi, y) = t.q_nb.euler_angles();
    let ins = comp.recovery_filter().unwrap_or(f);
    let att = ins
        .attitude()
        .map(|q| {
            let (a, b, c) = q.euler_angles();
            format!("{a},{b},{c}")
        })
        .unwrap_or_else(|| ",,".into());
    let bg = ins
        .gyro_bias_rad_s()
        .map(|b| format!("{},{},{}", b.x, b.y, b.z))
        .unwrap_or_else(|| ",,".into());
    let ba = f.accel_bias_m_s2();
    let sig = match (ins.attitude_cov_rad2(), ins.gyro_bias_cov()) {
        (Some(a), Some(b)) => format!(
            "{},{},{}",
            (0.5 * (a[(0, 0)] + a[(1, 1)])).max(0.0).sqrt(),
            a[(2, 2)].max(0.0).sqrt(),
            (0.5 * (b[(0, 0)] + b[(1, 1)])).max(0.0).sqrt()
        ),
        _ => ",,".into(),
    };
    let drag = ins
        .drag_k_and_wind()
        .map(|(k, w)| format!("{k},{},{}", w.x, w.y))
        .unwrap_or_else(|| ",,".into());
    let mu = ins
        .rotor_drag_per_s()
        .map(|m| m.to_string())
        .unwrap_or_default();
    let gust = ins
        .params()
        .drag
        .map(|d| d.gust_sigma_m_s.to_string())
        .unwrap_or_default();
    let af = &sim.config.airframe;
    let wind = sim.wind_ned_m_s();
    let _ = writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        sim.time().as_secs_f64(),
        t.pos_ned_m.x,
        t.pos_ned_m.y,
        t.pos_ned_m.z,
        p.x,
        p.y,
        p.z,
        t.vel_ned_m_s.x,
        t.vel_ned_m_s.y,
        v.x,
        v.y,
        (0.5 * (c[(0, 0)] + c[(1, 1)])).max(0.0).sqrt(),
        r,
        pi,
        y,
        att,
        bg,
        ba.x,
        ba.y,
        ba.z,
        u8::from(comp.alarm().is_none()),
        sig,
        sim.imu().gyro_bias().x,
        sim.imu().gyro_bias().y,
        sim.imu().gyro_bias().z,
        drag,
        af.drag_coeff / af.mass_kg,
        wind.x,
        wind.y,
        mu,
        af.rotor_drag_per_s,
        gust,
        sim.config.wind.gust_sigma_m_s,
    );
}

/// The mission's goal: its last position (NE, m).
pub fn mission_goal(sim: &Simulation) -> Option<Vector2<f64>> {
    let frame = sim.autopilot().frame();
    let home = frame.home();
    let mut goal = None;
    for it in sim.autopilot().mission() {
        if let Some(p) = it.position() {
            goal = Some(frame.to_ned(p.to_geo(&home)).xy());
        }
        if let MissionItem::Land {
            lat_lon_deg: Some((lat, lon)),
        } = it
        {
            goal = Some(
                frame
                    .to_ned(rcaapf_mav::geo::GeoPoint::new(*lat, *lon, home.alt_m))
                    .xy(),
            );
        }
    }
    goal
}

/// Flies `config` with the companion; `log_hz` > 0 records the truth CSV.
///
/// # Errors
/// [`FlyError::Config`]: a configuration the simulator refuses.
pub fn fly(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    log_hz: f64,
    tlog: bool,
) -> Result<(FlyReport, FlyLogs), FlyError> {
    fly_with_link(
        config,
        companion,
        goal_radius_m,
        log_hz,
        tlog,
        &LinkImpairment::default(),
    )
}

/// [`fly`] over in-process links impaired by `link` (lossless: [`fly`] itself).
///
/// # Errors
/// [`FlyError::Config`]: a configuration the simulator refuses.
pub fn fly_with_link(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    log_hz: f64,
    tlog: bool,
    link: &LinkImpairment,
) -> Result<(FlyReport, FlyLogs), FlyError> {
    fly_with_link_signed(config, companion, goal_radius_m, log_hz, tlog, link, None)
}

/// One flight of [`fly`] in progress: the lockstep loop's components and its running records.
/// `Clone`: a copy flies on independently of the original ([`fly_forked`]).
#[derive(Clone)]
pub struct Flight {
    sim: Simulation,
    ep: VehicleEndpoint,
    comp: Companion,
    gcs: ScriptedGcs,
    judge: Judge,
    goal: Option<Vector2<f64>>,
    goal_radius_m: f64,
    onset: Option<f64>,
    recovery: bool,
    logs: FlyLogs,
    truth_log: Option<TruthLog>,
    csv: Option<String>,
    est_csv: Option<String>,
    est_period_us: u64,
    next_est_us: u64,
    next_track_us: u64,
    /// Horizontal estimate error after the alarm: sum of squares, count, maximum.
    sq_err: f64,
    n_err: usize,
    max_err: f64,
    /// The companion's settings, for [`Flight::start_companion`].
    comp_cfg: CompanionConfig,
    /// The companion is stopped ([`Flight::kill_companion`]): no frames to or from it.
    comp_down: bool,
    /// The simulation's seed (the links' default seed).
    seed: u64,
    links: Option<Box<Links>>,
    signing: Option<Box<FlySigning>>,
    /// The companion's checkpoint ([`Flight::with_checkpoints`]).
    checkpoints: Option<Box<restart::CheckpointStore>>,
}

/// The four directions of the impaired links and a delivery buffer.
#[derive(Clone)]
struct Links {
    to_comp: LossyLink,
    from_comp: LossyLink,
    to_gcs: LossyLink,
    from_gcs: LossyLink,
    due: Vec<Vec<u8>>,
}

impl Flight {
    /// # Errors
    /// [`FlyError::Config`]: a configuration the simulator refuses.
    pub fn new(
        config: SimConfig,
        companion: CompanionConfig,
        goal_radius_m: f64,
        log_hz: f64,
        tlog: bool,
    ) -> Result<Self, FlyError> {
        let onset = config.faults.iter().map(|f| f.onset_s()).reduce(f64::min);
        let recovery = companion.recovery;
        let seed = config.seed;
        let comp_cfg = companion.clone();
        let sim = Simulation::new(config)?;
        let mut ep = VehicleEndpoint::new(2, &sim);
        if tlog {
            ep.enable_tlog();
        }
        let comp = Companion::new(companion);
        let gcs = ScriptedGcs::new(&sim);
        let judge = Judge::new(&sim);
        let goal = mission_goal(&sim);
        let truth_log = (log_hz > 0.0).then(|| TruthLog::new(log_hz, &sim));
        let csv = truth_log.as_ref().map(|l| format!("{}\n", l.header()));
        let est_csv = (log_hz > 0.0).then(|| format!("{ESTIMATE_CSV_HEADER}\n"));
        let est_period_us = if log_hz > 0.0 {
            (1e6 / log_hz) as u64
        } else {
            u64::MAX
        };
        Ok(Self {
            sim,
            ep,
            comp,
            gcs,
            judge,
            goal,
            goal_radius_m,
            onset,
            recovery,
            logs: FlyLogs::default(),
            truth_log,
            csv,
            est_csv,
            est_period_us,
            next_est_us: 0,
            next_track_us: 0,
            sq_err: 0.0,
            n_err: 0,
            max_err: 0.0,
            comp_cfg,
            comp_down: false,
            seed,
            links: None,
            signing: None,
            checkpoints: None,
        })
    }

    /// The flight over links impaired by `p` (each of the four directions on its own stream
    /// of `p.seed`, default the simulation's seed); lossless settings leave it as it is.
    #[must_use]
    pub fn with_link(mut self, p: &LinkImpairment) -> Self {
        if p.is_none() {
            return self;
        }
        let seed = p.seed.unwrap_or(self.seed);
        self.links = Some(Box::new(Links {
            to_comp: LossyLink::new(*p, seed, 0),
            from_comp: LossyLink::new(*p, seed, 1),
            to_gcs: LossyLink::new(*p, seed, 2),
            from_gcs: LossyLink::new(*p, seed, 3),
            due: Vec::new(),
        }));
        self
    }

    /// The datagrams each direction of the impaired links has carried: to the companion, from
    /// it, to the ground station, from it (`None` when lossless).
    pub fn link_stats(&self) -> Option<[LinkStats; 4]> {
        self.links.as_ref().map(|l| {
            [
                l.to_comp.stats,
                l.from_comp.stats,
                l.to_gcs.stats,
                l.from_gcs.stats,
            ]
        })
    }

    /// Stops the companion (as `kill -9` does): nothing reaches it or comes from it until
    /// [`Flight::start_companion`].
    pub fn kill_companion(&mut self) {
        self.comp_down = true;
    }

    /// Starts a fresh companion (nothing of the stopped one kept but its event log, which the
    /// new one's events follow, and, [`Flight::with_checkpoints`], its last checkpoint).
    pub fn start_companion(&mut self) {
        let cfg = CompanionConfig {
            recovery: self.recovery,
            ..self.comp_cfg.clone()
        };
        self.comp = Companion::new(cfg);
        if let Some(cp) = self.checkpoints.as_ref().and_then(|c| c.read()) {
            self.comp.resume_from(cp);
        }
        self.comp_down = false;
    }

    /// The companion (the running instance, or the stopped one while it is down).
    pub fn companion(&self) -> &Companion {
        &self.comp
    }

    /// The simulated time (s).
    pub fn time_s(&self) -> f64 {
        self.sim.time().as_secs_f64()
    }

    /// The companion's events so far (of every instance, in order).
    pub fn events(&self) -> &[TimedEvent] {
        &self.logs.events
    }

    /// The vehicle's truth.
    pub fn sim(&self) -> &Simulation {
        &self.sim
    }

    /// The simulated time the next [`Flight::step`] will take the simulation to (s).
    pub fn next_step_time_s(&self) -> f64 {
        self.sim.next_step_time().as_secs_f64()
    }

    /// Schedules a GPS fault (as the scenario's faults are): from its onset on it acts. The
    /// flight is then [`fly`]'s with the fault in `config.faults` from the start only while the
    /// onset is still ahead (`next_step_time_s() <= onset`, as [`fly_forked`] copies it).
    ///
    /// # Errors
    /// [`FlyError::Config`]: a fault the simulator refuses (named, as `Simulation::new`
    /// names it).
    pub fn add_fault(&mut self, fault: rcaapf_sim::faults::GpsFault) -> Result<(), FlyError> {
        rcaapf_sim::runner::validate_fault(&fault)?;
        let t0 = fault.onset_s();
        self.onset = Some(self.onset.map_or(t0, |o| o.min(t0)));
        // (Into the injector only: `config.faults` is read once, by `Simulation::new`.)
        self.sim.inject_fault(fault);
        Ok(())
    }

    /// Sets the companion's `recovery` (and the report's) while no alarm has reached it yet;
    /// `false`, and nothing changed, after one (see [`fly_forked_variants`]).
    pub fn set_recovery(&mut self, on: bool) -> bool {
        if on == self.recovery {
            return true;
        }
        if !self.comp.set_recovery_before_alarm(on) {
            return false;
        }
        self.recovery = on;
        true
    }

    /// One tick of the lockstep loop; `true` once the flight has ended.
    pub fn step(&mut self) -> bool {
        let Self {
            sim,
            ep,
            comp,
            gcs,
            judge,
            logs,
            signing,
            ..
        } = self;
        let done = sim.step().is_some();
        judge.observe(sim);
        if let (Some(l), Some(s)) = (self.truth_log.as_mut(), self.csv.as_mut()) {
            l.maybe_row(sim, s);
        }
        for r in sim.new_rss() {
            logs.rss.push((r.time.as_secs_f64(), r.gbs_id, r.rss_dbm));
        }
        ep.poll(sim);
        let comp_up = !self.comp_down;
        match self.links.as_deref_mut() {
            None => {
                while let Some(o) = ep.poll_transmit() {
                    if let Some(s) = signing.as_deref_mut() {
                        s.deliver(sim, &o, gcs, comp, comp_up);
                    } else {
                        if o.goes_to(GCS_LINK) {
                            gcs.handle_datagram(&o.bytes);
                        }
                        if o.goes_to(ONBOARD_LINK) && comp_up {
                            comp.handle_datagram(&o.bytes);
                        }
                    }
                    ep.recycle(o.bytes);
                }
                if comp_up {
                    comp.poll();
                }
                gcs.poll();
                while let Some(mut b) = comp.poll_transmit() {
                    if comp_up {
                        if let Some(s) = signing.as_deref_mut() {
                            s.comp.sign(&mut b);
                        }
                        ep.handle_datagram(sim, ONBOARD_LINK, &b);
                    }
                }
                while let Some(mut b) = gcs.poll_transmit() {
                    if let Some(s) = signing.as_deref_mut() {
                        s.gcs.sign(&mut b);
                    }
                    ep.handle_datagram(sim, GCS_LINK, &b);
                }
            }
            Some(l) => {
                let now_us = sim.time().0;
                while let Some(o) = ep.poll_transmit() {
                    if o.goes_to(GCS_LINK) {
                        l.to_gcs.send(now_us, &o.bytes);
                    }
                    if o.goes_to(ONBOARD_LINK) {
                        l.to_comp.send(now_us, &o.bytes);
                    }
                    ep.recycle(o.bytes);
                }
                l.to_gcs.deliver(now_us, &mut l.due);
                for b in l.due.drain(..) {
                    match signing.as_deref_mut() {
                        Some(s) => s.to_gcs(sim, &b, gcs),
                        None => gcs.handle_datagram(&b),
                    }
                }
                l.to_comp.deliver(now_us, &mut l.due);
                for b in l.due.drain(..) {
                    if comp_up {
                        match signing.as_deref_mut() {
                            Some(s) => s.to_comp(sim, &b, comp),
                            None => comp.handle_datagram(&b),
                        }
                    }
                }
                if comp_up {
                    comp.poll();
                }
                gcs.poll();
                while let Some(mut b) = comp.poll_transmit() {
                    if comp_up {
                        if let Some(s) = signing.as_deref_mut() {
                            s.comp.sign(&mut b);
                        }
                        l.from_comp.send(now_us, &b);
                    }
                }
                while let Some(mut b) = gcs.poll_transmit() {
                    if let Some(s) = signing.as_deref_mut() {
                        s.gcs.sign(&mut b);
                    }
                    l.from_gcs.send(now_us, &b);
                }
                l.from_comp.deliver(now_us, &mut l.due);
                for b in l.due.drain(..) {
                    ep.handle_datagram(sim, ONBOARD_LINK, &b);
                }
                l.from_gcs.deliver(now_us, &mut l.due);
                for b in l.due.drain(..) {
                    ep.handle_datagram(sim, GCS_LINK, &b);
                }
            }
        }
        let events = comp.drain_events();
        // Most steps have none: no iterator to build and drop.
        if !events.is_empty() {
            for ev in events {
                if matches!(ev.event, Event::Replan { .. }) {
                    logs.plans.push(comp.plan().to_vec());
                }
                logs.events.push(ev);
            }
        }
        let truth = sim.truth().pos_ned_m;
        if comp.alarm().is_some() && sim.autopilot().armed() {
            // The estimate's position (Companion::estimate without its sigma).
            if let Some(p) = comp.nav_filter().map(|f| f.pos_ned_m()) {
                let d = (p - truth).xy().norm();
                self.sq_err += d * d;
                self.n_err += 1;
                self.max_err = self.max_err.max(d);
            }
        }
        let now_us = sim.time().0;
        if let Some(c) = self.checkpoints.as_deref_mut().filter(|_| comp_up) {
            c.maybe_write(comp, now_us);
        }
        if let Some(s) = self.est_csv.as_mut().filter(|_| now_us >= self.next_est_us) {
            self.next_est_us = now_us + self.est_period_us;
            estimate_row(s, sim, comp);
        }
        if now_us >= self.next_track_us {
            self.next_track_us = now_us + 500_000;
            logs.track.push((
                sim.time().as_secs_f64(),
                truth.xy(),
                sim.last_gps()
                    .filter(|_| sim.gps_valid())
                    .map(|g| g.pos_ned_m.xy()),
                comp.estimate().map(|(p, _)| p.xy()),
            ));
        }
        if done {
            return true;
        }
        if gcs.finished() {
            sim.finish(Outcome::Landed);
            return true;
        }
        false
    }

    /// The report and the records of an ended flight.
    pub fn finish(self) -> (FlyReport, FlyLogs) {
        let Self {
            sim,
            mut ep,
            comp,
            judge,
            mut logs,
            ..
        } = self;
        logs.tlog = ep.take_tlog();
        logs.truth_csv = self.csv;
        logs.estimate_csv = self.est_csv;
        let summary = judge.summary(&sim);
        let final_d = self
            .goal
            .map(|g| (sim.truth().pos_ned_m.xy() - g).norm())
            .unwrap_or(f64::NAN);
        let alarm = comp.alarm().cloned();
        let reached_goal = summary.outcome == "landed" && final_d <= self.goal_radius_m;
        let (n_err, onset) = (self.n_err, self.onset);
        let report = FlyReport {
            reached_goal,
            goal_radius_m: self.goal_radius_m,
            final_distance_to_goal_m: final_d,
            fault_onset_s: onset,
            detection_time_s: alarm.as_ref().map(|a| a.t_detect_s),
            detection_delay_s: match (&alarm, onset) {
                (Some(a), Some(t0)) => Some(a.t_detect_s - t0),
                _ => None,
            },
            detected_kind: alarm.as_ref().map(|a| a.kind),
            nav_rmse_m: (n_err > 0).then(|| (self.sq_err / n_err as f64).sqrt()),
            nav_max_m: (n_err > 0).then_some(self.max_err),
            replans: logs.plans.len(),
            companion_phase: comp.phase(),
            recovery: self.recovery,
            summary,
        };
        (report, logs)
    }
}
