//! The deterministic lockstep runner: one [`Simulation::step`] is one physics tick; sensors,
//! faults and the autopilot run on the same simulated clock at their own rates. Nothing here
//! reads the wall clock: pacing to real time is the caller's business.

use nalgebra::{Vector3, Vector4};
use rand_chacha::ChaCha8Rng;

use crate::autopilot::{Autopilot, FlightMode};
use crate::dynamics::{Airframe, Dynamics, RigidBodyState};
use crate::faults::{GpsFault, GpsFaultInjector};
use crate::mission::MissionItem;
use crate::params::AutopilotParams;
use crate::sensors::{
    self, streams, Baro, BaroParams, BaroSample, Gps, GpsParams, GpsSolution, Imu, ImuParams,
    ImuSample, Mag, MagParams, Radio, RadioParams, RssReading,
};
use crate::time::{Periodic, SimTime};
use rcaapf_mav::geo::GeoPoint;
use rcaapf_mav::world::World;

/// Wind: a constant part plus Gauss-Markov gusts per axis.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindParams {
    pub north_m_s: f64,
    pub east_m_s: f64,
    pub down_m_s: f64,
    /// Gust standard deviation per horizontal axis (m/s); vertical gets half. Default 0.
    pub gust_sigma_m_s: f64,
    /// Gust time constant (s). Default 4.
    pub gust_tau_s: f64,
}

impl Default for WindParams {
    fn default() -> Self {
        Self {
            north_m_s: 0.0,
            east_m_s: 0.0,
            down_m_s: 0.0,
            gust_sigma_m_s: 0.0,
            gust_tau_s: 4.0,
        }
    }
}

/// The default physics rate (Hz): PX4's Gazebo-classic SITL rate (see [`SimConfig::physics_hz`]).
pub const DEFAULT_PHYSICS_HZ: f64 = 250.0;

/// Everything a run needs. Build it with a scenario ([`crate::scenario`]) or by hand.
#[derive(Debug, Clone)]
pub struct SimConfig {
    pub seed: u64,
    /// Physics (RK4) rate (Hz). Default 250: PX4's Gazebo-classic SITL steps its world at 250 Hz
    /// (`max_step_size` 0.004) with the IMU at the same rate; 500 Hz cost 1.6x the SITL time
    /// for the same campaign results.
    pub physics_hz: f64,
    pub home: GeoPoint,
    pub initial_yaw_rad: f64,
    pub airframe: Airframe,
    pub imu: ImuParams,
    pub baro: BaroParams,
    pub mag: MagParams,
    pub gps: GpsParams,
    pub radio: RadioParams,
    pub wind: WindParams,
    pub params: AutopilotParams,
    pub faults: Vec<GpsFault>,
    pub world: World,
    pub mission: Vec<MissionItem>,
    /// The run ends with `Timeout` after this much simulated time (s).
    pub max_duration_s: f64,
}

impl SimConfig {
    /// Defaults everywhere (F450 airframe, consumer sensors, PX4 parameters, no wind, no
    /// faults, physics at 250 Hz, 30 min limit) for a world and a mission.
    pub fn new(home: GeoPoint, world: World, mission: Vec<MissionItem>) -> Self {
        Self {
            seed: 1,
            physics_hz: DEFAULT_PHYSICS_HZ,
            home,
            initial_yaw_rad: 0.0,
            airframe: Airframe::default(),
            imu: ImuParams::default(),
            baro: BaroParams::default(),
            mag: MagParams::default(),
            gps: GpsParams::default(),
            radio: RadioParams::default(),
            wind: WindParams::default(),
            params: AutopilotParams::default(),
            faults: Vec::new(),
            world,
            mission,
            max_duration_s: 1800.0,
        }
    }

    /// Every sensor noise and bias off.
    pub fn without_noise(mut self) -> Self {
        self.imu = ImuParams {
            rate_hz: self.imu.rate_hz,
            ..ImuParams::ideal()
        };
        self.gps = GpsParams {
            rate_hz: self.gps.rate_hz,
            latency_s: self.gps.latency_s,
            ..GpsParams::ideal()
        };
        self.baro = BaroParams {
            noise_m: 0.0,
            drift_m: 0.0,
            ..self.baro
        };
        self.mag = MagParams {
            heading_noise_rad: 0.0,
            ..self.mag
        };
        self
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Landed and disarmed after the mission.
    Landed,
    /// The vehicle's radius touched obstacle `obstacle` (index in the world).
    Collision {
        obstacle: usize,
    },
    /// The truth left the area.
    OutOfBounds,
    /// Hit the ground too hard or too tilted.
    Crash {
        impact_m_s: f64,
    },
    Timeout,
}

impl Outcome {
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Landed => "landed",
            Outcome::Collision { .. } => "collision",
            Outcome::OutOfBounds => "out_of_bounds",
            Outcome::Crash { .. } => "crash",
            Outcome::Timeout => "timeout",
        }
    }
}

/// Slack (m) of a Lipschitz bound on a distance (the runner's clearance, the judge's
/// clearance and tracking error) before it is trusted to exclude a collision or a new extreme: far above the rounding of the distances it compares (1e-12 m
/// at a kilometre), far below anything physical.
pub const CLEARANCE_BOUND_MARGIN_M: f64 = 1e-6;

/// The last exact value of a 1-Lipschitz distance of the horizontal position (the clearance to
/// the obstacles, whose signed distances each are; the distance to the planned path) and where
/// it was taken: anywhere else the distance lies within `d -+ |p - p_ref|`, so it need be taken
/// again only when that bound reaches what it is compared with (within
/// [`CLEARANCE_BOUND_MARGIN_M`]). The runner's collision check and the judge's extremes use it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceAnchor {
    /// Where the distance was taken, NE m.
    pub pos_ne_m: nalgebra::Vector2<f64>,
    /// The distance there, m.
    pub d_m: f64,
}

impl DistanceAnchor {
    /// The least the distance can be at `p_ne_m`.
    pub fn lower_bound_m(&self, p_ne_m: &nalgebra::Vector2<f64>) -> f64 {
        self.d_m - (p_ne_m - self.pos_ne_m).norm()
    }

    /// The most the distance can be at `p_ne_m`.
    pub fn upper_bound_m(&self, p_ne_m: &nalgebra::Vector2<f64>) -> f64 {
        self.d_m + (p_ne_m - self.pos_ne_m).norm()
    }
}

/// Touchdowns faster than this (m/s) or more tilted than this (rad) are crashes.
pub const CRASH_SPEED_M_S: f64 = 3.0;
pub const CRASH_TILT_RAD: f64 = 0.6;

#[derive(Clone)]
pub struct Simulation {
    pub config: SimConfig,
    dynamics: Dynamics,
    truth: RigidBodyState,
    imu: Imu,
    baro: Baro,
    mag: Mag,
    gps: Gps,
    radio: Radio,
    faults: GpsFaultInjector,
    wind_rng: ChaCha8Rng,
    gust: [sensors::GaussMarkov; 3],
    wind_ned_m_s: Vector3<f64>,
    autopilot: Autopilot,
    time: SimTime,
    tick_us: u64,
    imu_t: Periodic,
    baro_t: Periodic,
    mag_t: Periodic,
    gps_t: Periodic,
    radio_t: Periodic,
    last_imu_time: Option<SimTime>,
    /// Touchdown velocity changes since the last IMU sample ([`RigidBodyState::impact_dv_ned_m_s`]).
    impact_dv_since_imu_m_s: Vector3<f64>,
    last_imu: Option<ImuSample>,
    /// Running sums of the IMU samples (specific force, rate) and their count, for streams
    /// that report the mean over their interval.
    imu_sums: (Vector3<f64>, Vector3<f64>, u64),
    last_baro: Option<BaroSample>,
    last_gps: Option<GpsSolution>,
    rss_latest: Vec<Option<RssReading>>,
    rss_new: Vec<RssReading>,
    gps_new: Option<GpsSolution>,
    /// The last exact clearance (None before the first step): the step takes it again only
    /// when its lower bound comes within [`CLEARANCE_BOUND_MARGIN_M`] of a collision.
    clearance_ref: Option<DistanceAnchor>,
    /// [`rcaapf_mav::world::Obstacle::bounding_circle`] of each of `config.world`'s obstacles, taken
    /// at [`Simulation::new`] (the world is fixed for a run): the per-step clearance skips the
    /// obstacles that cannot be the nearest, with the same result.
    obstacle_bounds: Vec<Option<(nalgebra::Vector2<f64>, f64)>>,
    outcome: Option<Outcome>,
    /// After the run ended: the wreck lies still, the clock and the sensors go on (served
    /// MAVLink keeps talking, as a crashed PX4 SITL vehicle does).
    frozen: bool,
}

/// The physics rates a simulation runs at (Hz).
pub const PHYSICS_HZ_RANGE: std::ops::RangeInclusive<f64> = 100.0..=20_000.0;

/// A configuration that cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid configuration: {0}")]
pub struct ConfigError(pub String);

/// Checks one GPS fault as [`Simulation::new`] checks the configuration's (for faults added
/// later, e.g. to a copied run).
///
/// # Errors
/// [`ConfigError`] naming the fault's kind and its invalid value.
pub fn validate_fault(f: &GpsFault) -> Result<(), ConfigError> {
    f.validate()
        .map_err(|e| ConfigError(format!("fault {}: {e}", f.kind_name())))
}

impl Simulation {
    /// # Errors
    /// [`ConfigError`] naming the first invalid value.
    pub fn new(config: SimConfig) -> Result<Self, ConfigError> {
        config
            .airframe
            .validate()
            .map_err(|e| ConfigError(format!("airframe: {e}")))?;
        if !PHYSICS_HZ_RANGE.contains(&config.physics_hz) {
            return Err(ConfigError(format!(
                "physics_hz must be in [100, 20000], got {}",
                config.physics_hz
            )));
        }
        if !config.home.is_valid() {
            return Err(ConfigError(
                "home position is not a valid WGS84 point".into(),
            ));
        }
        for f in &config.faults {
            f.validate_at(config.physics_hz)
                .map_err(|e| ConfigError(format!("fault {}: {e}", f.kind_name())))?;
        }
        // The vehicle lists the mission and the obstacles (one item per circle, one per polygon
        // vertex) as MAVLink lists, whose count is a u16.
        let max = crate::qgc_plan::MAX_LIST_ITEMS;
        if config.mission.len() > max {
            return Err(ConfigError(format!(
                "mission has {} items, at most {max} (a MAVLink MISSION_COUNT)",
                config.mission.len()
            )));
        }
        let fence_items: usize = config
            .world
            .obstacles
            .iter()
            .map(|o| match o {
                rcaapf_mav::world::Obstacle::Circle { .. } => 1,
                rcaapf_mav::world::Obstacle::Polygon { vertices_ne_m } => vertices_ne_m.len(),
            })
            .sum();
        if fence_items > max {
            return Err(ConfigError(format!(
                "the obstacles make {fence_items} fence items, at most {max} (a MAVLink MISSION_COUNT)"
            )));
        }
        let rates = [
            ("imu.rate_hz", config.imu.rate_hz),
            ("gps.rate_hz", config.gps.rate_hz),
            ("baro.rate_hz", config.baro.rate_hz),
            ("mag.rate_hz", config.mag.rate_hz),
        ];
        for (name, r) in rates {
            if !(r > 0.0 && r <= config.physics_hz) {
                return Err(ConfigError(format!(
                    "{name} must be in (0, physics_hz], got {r}"
                )));
            }
        }
        let seed = config.seed;
        let dynamics = Dynamics::new(config.airframe.clone());
        let truth = RigidBodyState::at_rest(Vector3::zeros(), config.initial_yaw_rad);
        let mut autopilot = Autopilot::new(config.params.clone(), &config.airframe, config.home);
        autopilot.set_mission(config.mission.clone());
        let mut wind_rng = sensors::stream_rng(seed, streams::WIND);
        let gs = config.wind.gust_sigma_m_s;
        let gust = [
            sensors::GaussMarkov::start(&mut wind_rng, gs),
            sensors::GaussMarkov::start(&mut wind_rng, gs),
            sensors::GaussMarkov::start(&mut wind_rng, 0.5 * gs),
        ];
        Ok(Self {
            imu: Imu::new(config.imu.clone(), sensors::stream_rng(seed, streams::IMU)),
            baro: Baro::new(
                config.baro.clone(),
                sensors::stream_rng(seed, streams::BARO),
            ),
            mag: Mag::new(config.mag.clone(), sensors::stream_rng(seed, streams::MAG)),
            gps: Gps::new(config.gps.clone(), sensors::stream_rng(seed, streams::GPS)),
            radio: Radio::new(
                config.radio.clone(),
                config.world.gbs.clone(),
                sensors::stream_rng(seed, streams::RADIO),
            ),
            faults: GpsFaultInjector::new(
                config.faults.clone(),
                sensors::stream_rng(seed, streams::FAULTS),
            ),
            imu_t: Periodic::new(config.imu.rate_hz),
            baro_t: Periodic::new(config.baro.rate_hz),
            mag_t: Periodic::new(config.mag.rate_hz),
            gps_t: Periodic::new(config.gps.rate_hz),
            radio_t: Periodic::new(config.radio.rate_hz),
            tick_us: (1e6 / config.physics_hz).round() as u64,
            rss_latest: vec![None; config.world.gbs.len()],
            dynamics,
            truth,
            wind_rng,
            gust,
            wind_ned_m_s: Vector3::zeros(),
            autopilot,
            time: SimTime::ZERO,
            last_imu_time: None,
            impact_dv_since_imu_m_s: Vector3::zeros(),
            last_imu: None,
            imu_sums: (Vector3::zeros(), Vector3::zeros(), 0),
            last_baro: None,
            last_gps: None,
            rss_new: Vec::new(),
            gps_new: None,
            clearance_ref: None,
            obstacle_bounds: config
                .world
                .obstacles
                .iter()
                .map(|o| o.bounding_circle())
                .collect(),
            outcome: None,
            frozen: false,
            config,
        })
    }

    pub fn time(&self) -> SimTime {
        self.time
    }
    pub fn dt_s(&self) -> f64 {
        self.tick_us as f64 * 1e-6
    }
    pub fn truth(&self) -> &RigidBodyState {
        &self.truth
    }
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }
    pub fn autopilot_mut(&mut self) -> &mut Autopilot {
        &mut self.autopilot
    }
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }
    /// After the run has ended: keep the clock, the sensors and the autopilot running with the
    /// vehicle lying where it ended, disarmed; [`Simulation::step`] then returns `None` again
    /// and [`Simulation::outcome`] keeps the outcome.
    pub fn continue_after_end(&mut self) {
        if self.outcome.is_some() && !self.frozen {
            self.frozen = true;
            self.truth.vel_ned_m_s = Vector3::zeros();
            self.truth.omega_b_rad_s = Vector3::zeros();
            self.truth.acc_ned_m_s2 = Vector3::zeros();
            self.truth.pos_ned_m.z = self.truth.pos_ned_m.z.min(0.0);
            let _ = self.autopilot.disarm(true);
        }
    }

    /// Ends the run (the driver decides when a mission is over).
    pub fn finish(&mut self, outcome: Outcome) {
        self.outcome.get_or_insert(outcome);
    }
    pub fn wind_ned_m_s(&self) -> Vector3<f64> {
        self.wind_ned_m_s
    }
    pub fn faults(&self) -> &GpsFaultInjector {
        &self.faults
    }
    /// Schedules a GPS fault now or later (scenario, command line, MAVLink).
    pub fn inject_fault(&mut self, fault: GpsFault) {
        self.faults.add(fault);
    }
    pub fn clear_faults(&mut self) {
        self.faults.clear();
    }
    /// The GPS solution the autopilot received last (after faults).
    pub fn last_gps(&self) -> Option<GpsSolution> {
        self.last_gps
    }
    /// The GPS solution delivered during the last step, if any.
    pub fn new_gps(&self) -> Option<GpsSolution> {
        self.gps_new
    }
    /// The IMU model (its true biases, for judging estimators).
    pub fn imu(&self) -> &Imu {
        &self.imu
    }
    pub fn last_imu(&self) -> Option<ImuSample> {
        self.last_imu
    }
    /// Running sums of every IMU sample so far: (specific force, angular rate, count). The
    /// difference of two snapshots over its count is the mean over that interval, as an
    /// autopilot's sensor stream reports it (PX4 integrates its IMU between publications).
    pub fn imu_sums(&self) -> (Vector3<f64>, Vector3<f64>, u64) {
        self.imu_sums
    }
    pub fn last_baro(&self) -> Option<BaroSample> {
        self.last_baro
    }
    /// The latest reading of each GBS (in world order).
    pub fn rss_latest(&self) -> &[Option<RssReading>] {
        &self.rss_latest
    }
    /// The RSS readings taken during the last step.
    pub fn new_rss(&self) -> &[RssReading] {
        &self.rss_new
    }
    /// Clearance between the vehicle's edge and the nearest obstacle after the last step (m;
    /// negative: a collision; infinite before the first step). Taken on demand (the step
    /// itself only needs to know that it is positive, see `clearance_ref`).
    pub fn clearance_m(&self) -> f64 {
        let Some(a) = self.clearance_ref else {
            return f64::INFINITY;
        };
        // Taken by the step at this very position: the same function of it.
        if a.pos_ne_m == self.truth.pos_ned_m.xy() {
            return a.d_m;
        }
        self.config
            .world
            .nearest_obstacle_bounded(
                &self.truth.pos_ned_m,
                self.config.airframe.radius_m,
                &self.obstacle_bounds,
            )
            .0
    }

    /// A lower bound of [`Simulation::clearance_m`] that costs no obstacle distance: the last
    /// exact clearance less the horizontal distance moved since (1-Lipschitz). `-inf` before
    /// the first step.
    fn clearance_lower_bound_m(&self) -> f64 {
        self.clearance_ref.map_or(f64::NEG_INFINITY, |a| {
            a.lower_bound_m(&self.truth.pos_ned_m.xy())
        })
    }
    /// Whether a GPS fix reached the autopilot within the last 0.5 s.
    pub fn gps_valid(&self) -> bool {
        self.last_gps
            .is_some_and(|g| self.time.0.saturating_sub(g.time.0) <= 500_000)
    }

    /// The time the next [`Simulation::step`] advances the clock to, while the run goes on
    /// (once it has ended, `step` no longer advances it).
    pub fn next_step_time(&self) -> SimTime {
        self.time.plus_micros(self.tick_us)
    }

    /// Advances one physics tick. Returns the outcome once the run has ended (and keeps
    /// returning it).
    pub fn step(&mut self) -> Option<Outcome> {
        if self.outcome.is_some() && !self.frozen {
            return self.outcome;
        }
        self.time = self.time.plus_micros(self.tick_us);
        let now = self.time;
        self.rss_new.clear();
        self.gps_new = None;

        // Sensors sample the truth of the start of this tick; the autopilot reacts at once.
        if self.gps_t.due(now) {
            self.gps.sample(now, &self.truth, self.gps_t.period_s());
        }
        // The faults act on delivered solutions only (without one there is nothing to apply
        // them to, whatever is active).
        let nominal = self.gps.poll(now);
        if nominal.is_some() {
            if let Some(s) = self.faults.apply(nominal, now, &self.truth.pos_ned_m) {
                self.last_gps = Some(s);
                self.gps_new = Some(s);
                self.autopilot.on_gps(&s);
            }
        }
        if self.baro_t.due(now) {
            let s = self.baro.measure(now, &self.truth, self.baro_t.period_s());
            self.last_baro = Some(s);
            self.autopilot.on_baro(&s);
        }
        if self.mag_t.due(now) {
            let s = self.mag.measure(now, &self.truth);
            self.autopilot.on_mag(&s);
        }
        if self.radio_t.due(now) {
            self.radio.measure(now, &self.truth, &mut self.rss_new);
            for r in &self.rss_new {
                if let Some(i) = self.config.world.gbs.iter().position(|g| g.id == r.gbs_id) {
                    self.rss_latest[i] = Some(*r);
                }
            }
        }
        if self.imu_t.due(now) {
            let dt = self
                .last_imu_time
                .map(|t| (now.0 - t.0) as f64 * 1e-6)
                .unwrap_or(self.imu_t.period_s());
            self.last_imu_time = Some(now);
            // The accelerometer integrates over its interval: a touchdown's stop within it
            // shows in its sample spread over the interval, whichever physics step it came in
            // (a point sample of the step's acceleration misses it, or when taken in that very
            // step counts the step's spike over the whole interval). An interval of one step
            // is its own mean.
            let one_step = self.impact_dv_since_imu_m_s == self.truth.impact_dv_ned_m_s
                && (dt - self.dt_s()).abs() < 1e-9;
            let s = if self.impact_dv_since_imu_m_s == Vector3::zeros() || one_step {
                self.imu.measure(now, &self.truth, dt)
            } else {
                let mut felt = self.truth;
                felt.acc_ned_m_s2 +=
                    self.impact_dv_since_imu_m_s / dt - self.truth.impact_dv_ned_m_s / self.dt_s();
                self.imu.measure(now, &felt, dt)
            };
            self.impact_dv_since_imu_m_s = Vector3::zeros();
            self.last_imu = Some(s);
            self.imu_sums.0 += s.accel_b_m_s2;
            self.imu_sums.1 += s.gyro_b_rad_s;
            self.imu_sums.2 += 1;
            self.autopilot.on_imu(&s);
        }

        // Wind.
        let dt = self.dt_s();
        let w = &self.config.wind;
        let (gs, tau) = (w.gust_sigma_m_s, w.gust_tau_s);
        let g = if gs > 0.0 {
            Vector3::new(
                self.gust[0].step(&mut self.wind_rng, gs, tau, dt),
                self.gust[1].step(&mut self.wind_rng, gs, tau, dt),
                self.gust[2].step(&mut self.wind_rng, 0.5 * gs, tau, dt),
            )
        } else {
            Vector3::zeros()
        };
        self.wind_ned_m_s = Vector3::new(w.north_m_s, w.east_m_s, w.down_m_s) + g;

        let cmd: Vector4<f64> = if self.autopilot.armed() {
            self.autopilot.motor_cmd_rad_s()
        } else {
            Vector4::zeros()
        };
        if self.frozen {
            return None;
        }
        let touchdown = self
            .dynamics
            .step(&mut self.truth, &cmd, &self.wind_ned_m_s, dt);
        self.impact_dv_since_imu_m_s += self.truth.impact_dv_ned_m_s;

        if let Some(td) = touchdown {
            if td.vertical_speed_m_s > CRASH_SPEED_M_S || td.tilt_rad > CRASH_TILT_RAD {
                self.outcome = Some(Outcome::Crash {
                    impact_m_s: td.vertical_speed_m_s,
                });
            }
        }
        // The obstacle distances only when the clearance bound comes near zero (exact: a
        // collision is clearance < 0, and the bound is below the clearance by the margin that
        // covers its rounding).
        let mut collision = None;
        if self.clearance_lower_bound_m() <= CLEARANCE_BOUND_MARGIN_M {
            let (clearance, nearest) = self.config.world.nearest_obstacle_bounded(
                &self.truth.pos_ned_m,
                self.config.airframe.radius_m,
                &self.obstacle_bounds,
            );
            self.clearance_ref = Some(DistanceAnchor {
                pos_ne_m: self.truth.pos_ned_m.xy(),
                d_m: clearance,
            });
            if clearance < 0.0 {
                collision = nearest;
            }
        }
        if let Some(i) = collision {
            self.outcome = Some(Outcome::Collision { obstacle: i });
        } else if !self.config.world.area.contains(&self.truth.pos_ned_m) {
            self.outcome = Some(Outcome::OutOfBounds);
        } else if now.as_secs_f64() >= self.config.max_duration_s {
            self.outcome.get_or_insert(Outcome::Timeout);
        }
        self.outcome
    }

    /// The current flight mode's name, for logs.
    pub fn mode_name(&self) -> &'static str {
        if self.autopilot.armed() {
            self.autopilot.mode().name()
        } else {
            "DISARMED"
        }
    }

    /// Whether the autopilot is in a mission-type mode.
    pub fn in_mission(&self) -> bool {
        self.autopilot.mode() == FlightMode::Mission
    }
}
