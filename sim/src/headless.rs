//! Headless flight: a scripted pilot (arm, start the mission, land at its end), a judge that
//! watches the truth, and the truth-log rows. The judge is the only reader of the truth
//! besides the logs.

use std::fmt::Write as _;

use nalgebra::{Vector2, Vector3};

use crate::autopilot::{FlightMode, LandedState};
use crate::runner::{DistanceAnchor, Outcome, Simulation, CLEARANCE_BOUND_MARGIN_M};

/// The scripted ground station of a headless run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PilotState {
    WaitReady,
    Flying,
    Done,
}

#[derive(Debug, Clone)]
pub struct HeadlessPilot {
    state: PilotState,
    took_off: bool,
}

impl Default for HeadlessPilot {
    fn default() -> Self {
        Self::new()
    }
}

impl HeadlessPilot {
    pub fn new() -> Self {
        Self {
            state: PilotState::WaitReady,
            took_off: false,
        }
    }

    /// Acts on the simulation after a step. Ends the run with `Landed` once the vehicle has
    /// flown and is disarmed on the ground.
    pub fn update(&mut self, sim: &mut Simulation) {
        match self.state {
            PilotState::WaitReady => {
                let ap = sim.autopilot();
                if sim.time().as_secs_f64() >= 2.0
                    && ap.estimate().hpos_valid
                    && sim.autopilot_mut().start_mission().is_ok()
                {
                    self.state = PilotState::Flying;
                }
            }
            PilotState::Flying => {
                let ap = sim.autopilot();
                if ap.landed_state() != LandedState::OnGround {
                    self.took_off = true;
                }
                if ap.mission_finished()
                    && ap.armed()
                    && ap.mode() == FlightMode::Loiter
                    && ap.landed_state() == LandedState::InAir
                {
                    // The mission ended in the air: land where it ended, as a GCS script would.
                    let _ = sim.autopilot_mut().land();
                }
                if self.took_off && !sim.autopilot().armed() {
                    sim.finish(Outcome::Landed);
                    self.state = PilotState::Done;
                }
            }
            PilotState::Done => {}
        }
    }
}

/// Figures of a run, judged from the truth.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    pub outcome: String,
    /// Obstacle index for a collision.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle: Option<usize>,
    pub sim_time_s: f64,
    /// From lift-off to landing (or the end of the run).
    pub flight_time_s: f64,
    /// Horizontal distance from the final position to the mission's last waypoint (m).
    pub final_distance_to_last_waypoint_m: f64,
    /// Largest horizontal distance of the truth from the mission's path while in mission (m).
    pub max_tracking_error_m: f64,
    pub max_tilt_deg: f64,
    /// Smallest clearance between the vehicle's edge and any obstacle (m).
    pub min_obstacle_clearance_m: f64,
    /// Largest horizontal distance between the autopilot's estimate and the truth (m).
    pub max_estimate_error_m: f64,
    pub gps_faults: Vec<String>,
    pub seed: u64,
}

/// Watches the truth during a run.
#[derive(Debug, Clone)]
pub struct Judge {
    path_ne: Vec<Vector2<f64>>,
    last_wp: Option<Vector2<f64>>,
    takeoff_t: Option<f64>,
    landed_t: Option<f64>,
    max_track: f64,
    /// The last exact distance to the path: the segments are measured again only when its
    /// upper bound reaches the maximum so far (same maximum, bit for bit).
    track_ref: Option<DistanceAnchor>,
    /// The same for the obstacle clearance, its lower bound and minimum.
    clear_ref: Option<DistanceAnchor>,
    max_tilt: f64,
    /// `max_tilt.cos()`, kept with it: the tilt check runs on every physics tick.
    max_tilt_cos: f64,
    min_clear: f64,
    max_est_err: f64,
}

impl Judge {
    /// The mission path: home, then every position item in order.
    pub fn new(sim: &Simulation) -> Self {
        let frame = sim.autopilot().frame();
        let home = frame.home();
        let mut path_ne = vec![Vector2::zeros()];
        for it in sim.autopilot().mission() {
            if let Some(p) = it.position() {
                path_ne.push(frame.to_ned(p.to_geo(&home)).xy());
            }
            if let crate::mission::MissionItem::Land {
                lat_lon_deg: Some((lat, lon)),
            } = it
            {
                path_ne.push(
                    frame
                        .to_ned(rcaapf_mav::geo::GeoPoint::new(*lat, *lon, home.alt_m))
                        .xy(),
                );
            }
            if let crate::mission::MissionItem::ReturnToLaunch = it {
                path_ne.push(Vector2::zeros());
            }
        }
        let last_wp = (path_ne.len() > 1).then(|| path_ne[path_ne.len() - 1]);
        Self {
            path_ne,
            last_wp,
            takeoff_t: None,
            landed_t: None,
            max_track: 0.0,
            track_ref: None,
            clear_ref: None,
            max_tilt: 0.0,
            max_tilt_cos: 1.0,
            min_clear: f64::INFINITY,
            max_est_err: 0.0,
        }
    }

    pub fn observe(&mut self, sim: &Simulation) {
        let truth = sim.truth();
        let t = sim.time().as_secs_f64();
        let ap = sim.autopilot();
        let airborne = !truth.on_ground && truth.pos_ned_m.z < -0.05;
        if airborne && self.takeoff_t.is_none() {
            self.takeoff_t = Some(t);
        }
        if self.takeoff_t.is_some() && !ap.armed() && self.landed_t.is_none() {
            self.landed_t = Some(t);
        }
        if airborne {
            // cos(tilt) is the NED z of the body z axis; acos only when it is a new maximum.
            let cos_tilt = crate::dynamics::rotate_z(truth.q_nb.quaternion(), 1.0).z;
            if cos_tilt < self.max_tilt_cos {
                self.max_tilt = truth.tilt_rad();
                self.max_tilt_cos = self.max_tilt.cos();
            }
        }
        if sim.in_mission() && ap.armed() && self.path_ne.len() > 1 {
            let p = truth.pos_ned_m.xy();
            // (Unmoved, the distance is the anchor's: a function of the position alone.)
            let may_exceed = self.track_ref.is_none_or(|a| {
                p != a.pos_ne_m && a.upper_bound_m(&p) + CLEARANCE_BOUND_MARGIN_M >= self.max_track
            });
            if may_exceed {
                let d = self
                    .path_ne
                    .windows(2)
                    .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
                    .fold(f64::INFINITY, f64::min);
                self.track_ref = Some(DistanceAnchor {
                    pos_ne_m: p,
                    d_m: d,
                });
                self.max_track = self.max_track.max(d);
            }
        }
        // Likewise a new minimum clearance is possible only where its lower bound reaches the
        // minimum so far.
        let p = truth.pos_ned_m.xy();
        let may_undercut = self.clear_ref.is_none_or(|a| {
            p != a.pos_ne_m && a.lower_bound_m(&p) - CLEARANCE_BOUND_MARGIN_M <= self.min_clear
        });
        if may_undercut {
            let c = sim.clearance_m();
            self.clear_ref = Some(DistanceAnchor {
                pos_ne_m: p,
                d_m: c,
            });
            self.min_clear = self.min_clear.min(c);
        }
        if ap.armed() {
            let (pos_ned_m, hpos_valid) = ap.estimator().pos_ned_m();
            if hpos_valid {
                self.max_est_err = self
                    .max_est_err
                    .max((pos_ned_m - truth.pos_ned_m).xy().norm());
            }
        }
    }

    pub fn summary(&self, sim: &Simulation) -> Summary {
        let outcome = sim.outcome().unwrap_or(Outcome::Timeout);
        let t = sim.time().as_secs_f64();
        let flight = match self.takeoff_t {
            Some(t0) => self.landed_t.unwrap_or(t) - t0,
            None => 0.0,
        };
        let final_d = self
            .last_wp
            .map(|w| (sim.truth().pos_ned_m.xy() - w).norm())
            .unwrap_or(f64::NAN);
        Summary {
            outcome: outcome.name().to_string(),
            obstacle: match outcome {
                Outcome::Collision { obstacle } => Some(obstacle),
                _ => None,
            },
            sim_time_s: t,
            flight_time_s: flight,
            final_distance_to_last_waypoint_m: final_d,
            max_tracking_error_m: self.max_track,
            max_tilt_deg: self.max_tilt.to_degrees(),
            min_obstacle_clearance_m: if self.min_clear.is_finite() {
                self.min_clear
            } else {
                f64::NAN
            },
            max_estimate_error_m: self.max_est_err,
            gps_faults: sim.faults().faults().map(|f| f.to_string()).collect(),
            seed: sim.config.seed,
        }
    }
}

/// Runs a headless mission to its end, calling `on_step` after every tick (for logging).
pub fn run_headless(sim: &mut Simulation, mut on_step: impl FnMut(&Simulation)) -> Summary {
    let mut pilot = HeadlessPilot::new();
    let mut judge = Judge::new(sim);
    loop {
        let done = sim.step().is_some();
        judge.observe(sim);
        on_step(sim);
        if done {
            break;
        }
        pilot.update(sim);
    }
    judge.summary(sim)
}

/// The truth log: one row per log period. Columns are fixed for a given GBS list.
#[derive(Clone)]
pub struct TruthLog {
    period_us: u64,
    next_us: u64,
    gbs_ids: Vec<u8>,
    /// [`Simulation::imu_sums`] at the last row: the IMU columns are the mean of the samples
    /// since it.
    imu_sums_at_row: (Vector3<f64>, Vector3<f64>, u64),
}

impl TruthLog {
    /// `log_hz` rows per second.
    pub fn new(log_hz: f64, sim: &Simulation) -> Self {
        let period_us = (1e6 / log_hz.max(0.01)).round() as u64;
        Self {
            period_us,
            next_us: 0,
            gbs_ids: sim.config.world.gbs.iter().map(|g| g.id).collect(),
            imu_sums_at_row: sim.imu_sums(),
        }
    }

    pub fn header(&self) -> String {
        let mut h = String::from(
            "t_s,north_m,east_m,down_m,vn_m_s,ve_m_s,vd_m_s,roll_rad,pitch_rad,yaw_rad,gps_north_m,gps_east_m,gps_down_m,gps_vn_m_s,gps_ve_m_s,gps_vd_m_s,gps_valid,gps_fault,est_north_m,est_east_m,est_down_m,est_vn_m_s,est_ve_m_s,est_vd_m_s,est_roll_rad,est_pitch_rad,est_yaw_rad,mode,imu_ax_m_s2,imu_ay_m_s2,imu_az_m_s2,imu_p_rad_s,imu_q_rad_s,imu_r_rad_s,baro_alt_m,gps_t_s",
        );
        for id in &self.gbs_ids {
            let _ = write!(h, ",rss_gbs{id}_dbm");
        }
        h
    }

    /// Appends a row to `out` (with a newline) when one is due.
    pub fn maybe_row(&mut self, sim: &Simulation, out: &mut String) -> bool {
        let now = sim.time().0;
        if now < self.next_us {
            return false;
        }
        self.next_us = now + self.period_us;
        let t = sim.truth();
        let (r, p, y) = t.euler_rad();
        let f = |v: f64| {
            if v.is_finite() {
                format!("{v}")
            } else {
                String::new()
            }
        };
        let v3 = |v: Option<Vector3<f64>>, out: &mut String| {
            for i in 0..3 {
                let _ = write!(out, ",{}", v.map(|v| f(v[i])).unwrap_or_default());
            }
        };
        let _ = write!(out, "{}", sim.time().as_secs_f64());
        v3(Some(t.pos_ned_m), out);
        v3(Some(t.vel_ned_m_s), out);
        let _ = write!(out, ",{},{},{}", f(r), f(p), f(y));
        let gps = sim.last_gps();
        v3(gps.map(|g| g.pos_ned_m), out);
        v3(gps.map(|g| g.vel_ned_m_s), out);
        let _ = write!(
            out,
            ",{},{}",
            sim.gps_valid() as u8,
            sim.faults().active_label(sim.time())
        );
        let est = sim.autopilot().estimate();
        v3(Some(est.pos_ned_m), out);
        v3(Some(est.vel_ned_m_s), out);
        let (er, ep, ey) = est.q_nb.euler_angles();
        let _ = write!(out, ",{},{},{}", f(er), f(ep), f(ey));
        let _ = write!(out, ",{}", sim.mode_name());
        // The IMU as a logger of integrated samples records it (PX4 integrates between
        // publications): the mean since the last row, so a replay at the row rate integrates
        // the true velocity change. The last sample alone made a 10 Hz log's replay hold a
        // touchdown's one-tick deceleration spike for a whole row (a false alarm in
        // tests/detect_cli.rs once the IMU ran at 250 Hz).
        let sums = sim.imu_sums();
        let (a0, g0, n0) = self.imu_sums_at_row;
        self.imu_sums_at_row = sums;
        let n = sums.2.saturating_sub(n0);
        let (acc, gyro) = if n > 0 {
            let k = 1.0 / n as f64;
            (Some((sums.0 - a0) * k), Some((sums.1 - g0) * k))
        } else {
            let imu = sim.last_imu();
            (imu.map(|s| s.accel_b_m_s2), imu.map(|s| s.gyro_b_rad_s))
        };
        v3(acc, out);
        v3(gyro, out);
        let _ = write!(
            out,
            ",{}",
            sim.last_baro().map(|b| f(b.alt_m)).unwrap_or_default()
        );
        // The last fix's arrival time: a new fix shows even when its values repeat (a frozen
        // receiver), as a log of the receiver's messages shows it.
        let _ = write!(
            out,
            ",{}",
            gps.map(|g| f(g.time.as_secs_f64())).unwrap_or_default()
        );
        for r in sim.rss_latest() {
            let _ = write!(out, ",{}", r.map(|r| f(r.rss_dbm)).unwrap_or_default());
        }
        out.push('\n');
        true
    }
}
