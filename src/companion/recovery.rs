//! The recovery's geometry and upload: the mission's goal and the fence's obstacles in the
//! local frame, robust plans with the largest margin the estimate's sigma allows, keeping or
//! replacing the flown plan, the plan as a mission, and the estimate streamed as ODOMETRY.

use mavlink::dialects::common::{self as c, MavMessage as M};
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rcaapf_mav::geo::{units, GeoPoint};
use rcaapf_mav::world::Obstacle;

use super::events::{Event, NavSource};
use super::link::{self, e, Upload};
use super::phase::{Phase, Step};
use super::{Companion, Nav, HOLD_RETRY_US, VEHICLE_POS_FRESH_US};
use crate::detect::air_data::WindStep;
use crate::detect::Alarm;
use crate::localize::nav::{NavFilter, NavInit};
use crate::plan::robust::RobustPlanner;
use crate::plan::world::{Area, Inflation, World};
use crate::plan::{Outcome as PlanOutcome, Planner};

/// The goal of the mission: the last position item (NE, m; altitude above home, m) and
/// whether the mission lands there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Goal {
    ne_m: Vector2<f64>,
    alt_m: f64,
    land: bool,
}

impl Companion {
    fn goal(&self) -> Option<Goal> {
        let frame = self.frame?;
        let home = frame.home();
        let items = self.mission.as_ref()?;
        let mut goal = None;
        let mut alt = 0.0;
        for it in items {
            let cmd = it.command as u32;
            let ne = |it: &c::MISSION_ITEM_INT_DATA| {
                frame
                    .to_ned(GeoPoint::new(
                        units::e7_to_deg(it.x),
                        units::e7_to_deg(it.y),
                        home.alt_m,
                    ))
                    .xy()
            };
            match cmd {
                16 | 19 => {
                    alt = it.z as f64;
                    goal = Some(Goal {
                        ne_m: ne(it),
                        alt_m: alt,
                        land: false,
                    });
                }
                21 => {
                    let p = if it.x == 0 && it.y == 0 {
                        goal.map(|g| g.ne_m)
                    } else {
                        Some(ne(it))
                    };
                    if let Some(p) = p {
                        goal = Some(Goal {
                            ne_m: p,
                            alt_m: alt,
                            land: true,
                        });
                    }
                }
                22 => alt = it.z as f64,
                _ => {}
            }
        }
        goal
    }

    fn obstacles(&self) -> Vec<Obstacle> {
        let (Some(frame), Some(fence)) = (self.frame, self.fence.as_ref()) else {
            return Vec::new();
        };
        let home_alt = frame.home().alt_m;
        let ne = |it: &c::MISSION_ITEM_INT_DATA| {
            frame
                .to_ned(GeoPoint::new(
                    units::e7_to_deg(it.x),
                    units::e7_to_deg(it.y),
                    home_alt,
                ))
                .xy()
        };
        let mut out = Vec::new();
        let mut i = 0;
        while i < fence.len() {
            let it = &fence[i];
            match it.command as u32 {
                5004 => {
                    out.push(Obstacle::Circle {
                        center_ne_m: ne(it),
                        radius_m: it.param1 as f64,
                    });
                    i += 1;
                }
                5002 => {
                    let n = (it.param1 as usize).max(1);
                    let verts: Vec<_> = fence[i..(i + n).min(fence.len())].iter().map(ne).collect();
                    out.push(Obstacle::Polygon {
                        vertices_ne_m: verts,
                    });
                    i += n;
                }
                _ => i += 1,
            }
        }
        out
    }

    fn area(&self, obstacles: &[Obstacle], start: Vector2<f64>, goal: Vector2<f64>) -> Area {
        let mut pts = vec![Vector2::zeros(), start, goal];
        for o in obstacles {
            match o {
                Obstacle::Circle {
                    center_ne_m,
                    radius_m,
                } => {
                    pts.push(center_ne_m + Vector2::repeat(*radius_m));
                    pts.push(center_ne_m - Vector2::repeat(*radius_m));
                }
                Obstacle::Polygon { vertices_ne_m } => pts.extend(vertices_ne_m.iter().copied()),
            }
        }
        let (lo, hi) = rcaapf_mav::world::padded_bounds(&pts, 100.0)
            .unwrap_or((Vector2::zeros(), Vector2::zeros()));
        Area {
            north_min_m: lo.x,
            north_max_m: hi.x,
            east_min_m: lo.y,
            east_max_m: hi.y,
        }
    }

    /// Plans from the estimate to the goal with [`Companion::best_margin`] and records it.
    pub(super) fn replan(&mut self) -> bool {
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        let t0 = std::time::Instant::now();
        let Some((margin, plan)) = self.best_margin(pos.xy(), sigma) else {
            return false;
        };
        // Wall time of the planner: reported, never used for decisions.
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        self.plan_ne = plan.waypoints.clone();
        self.plan_sigma_m = sigma;
        self.last_plan_us = self.now_us;
        self.emit(Event::Replan {
            phase: self.phase,
            compute_ms: ms,
            inflation_m: margin + self.cfg.vehicle_radius_m,
            sigma_m: sigma,
            waypoints: plan.waypoints.iter().map(|w| [w.x, w.y]).collect(),
        });
        true
    }

    /// A robust plan from `start` to the goal with the largest margin up to
    /// `inflation_sigma sigma`: the full margin when a path keeps it, else the largest that
    /// still leaves a path, by bisection (1/64 of the full margin, 8 planner calls).
    fn best_margin(&self, start: Vector2<f64>, sigma: f64) -> Option<(f64, crate::plan::Plan)> {
        let goal = self.goal()?;
        let obstacles = self.obstacles();
        let area = self.area(&obstacles, start, goal.ne_m);
        let planner = RobustPlanner::default();
        let try_margin = |margin: f64| {
            let world = World::new(
                area,
                obstacles.clone(),
                Inflation {
                    vehicle_radius_m: self.cfg.vehicle_radius_m,
                    margin_m: margin,
                },
            )
            .ok()?;
            let plan = planner.plan(&world, start, goal.ne_m).ok()?;
            (plan.outcome == PlanOutcome::Reached).then_some(plan)
        };
        let full = self.cfg.inflation_sigma * sigma;
        try_margin(full).map(|p| (full, p)).or_else(|| {
            let mut best = try_margin(0.0).map(|p| (0.0, p))?;
            let (mut lo, mut hi) = (0.0, full);
            for _ in 0..6 {
                let mid = 0.5 * (lo + hi);
                match try_margin(mid) {
                    Some(p) => {
                        best = (mid, p);
                        lo = mid;
                    }
                    None => hi = mid,
                }
            }
            Some(best)
        })
    }

    pub(super) fn upload_plan(&mut self) {
        let (Some(frame), Some(goal)) = (self.frame, self.goal()) else {
            return;
        };
        let acc = self.plan_sigma_m.clamp(2.0, 10.0) as f32;
        // Keep the heading the vehicle had at the fault: the accelerometer bias the IMU
        // integration has learnt (as a tilt and a bias in NED) only stays valid while the
        // body does not turn under it.
        let yaw_deg = self.hold_yaw_deg.map(|y| y as f32).unwrap_or(f32::NAN);
        // Descend along the way to the approach altitude (never above the mission's): the
        // landing at the goal is then short, and every second without GPS counts.
        let alt_start = self
            .estimate()
            .map(|(p, _)| -p.z)
            .unwrap_or(goal.alt_m)
            .min(goal.alt_m);
        let seg: Vec<f64> = self
            .plan_ne
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .collect();
        let total: f64 = seg.iter().sum::<f64>().max(1e-6);
        // At most 1 m down per 4 m along: the leg's descent must not be what limits its speed
        // (PX4 slows a leg to keep its vertical speed under MPC_Z_VEL_MAX_DN, 1.5 m/s, against
        // a cruise of 3-5 m/s).
        let alt_end = self
            .cfg
            .approach_alt_m
            .map(|a| a.min(alt_start).max(alt_start - 0.25 * total))
            .unwrap_or(goal.alt_m);
        let mut along = 0.0;
        let mut items: Vec<_> = self
            .plan_ne
            .iter()
            .skip(1)
            .zip(seg.iter())
            .map(|(w, s)| {
                along += s;
                let alt = if self.cfg.approach_alt_m.is_some() {
                    alt_start + (alt_end - alt_start) * (along / total)
                } else {
                    goal.alt_m
                };
                let g = frame.to_geo(Vector3::new(w.x, w.y, 0.0));
                link::waypoint_item(
                    16,
                    g.lat_deg,
                    g.lon_deg,
                    alt as f32,
                    [0.0, acc, 0.0, yaw_deg],
                )
            })
            .collect();
        if goal.land {
            let g = frame.to_geo(Vector3::new(goal.ne_m.x, goal.ne_m.y, 0.0));
            items.push(link::waypoint_item(
                21,
                g.lat_deg,
                g.lon_deg,
                0.0,
                [0.0, 0.0, 0.0, f32::NAN],
            ));
        }
        for (seq, it) in (0..=u16::MAX).zip(items.iter_mut()) {
            it.seq = seq;
        }
        let now = self.now_us;
        match Upload::start(&mut self.out, now, 0, items) {
            Ok(u) => {
                self.upload = Some(u);
                self.step = Some(Step::Upload);
            }
            Err(error) => {
                // The planner would give the same plan again: the recovery cannot go on.
                let reason = format!("recovery plan refused: {error}");
                self.emit(Event::UploadFailed {
                    phase: self.phase,
                    reason: reason.clone(),
                });
                self.fail(&reason);
            }
        }
    }

    /// The rest of the current plan from the estimate on: the estimate, then the waypoints
    /// after the plan segment nearest to it.
    fn remaining_plan(&self) -> Vec<Vector2<f64>> {
        let Some((pos, _)) = self.estimate() else {
            return Vec::new();
        };
        let p = pos.xy();
        let nearest = self
            .plan_ne
            .windows(2)
            .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        let mut out = vec![p];
        if let Some(i) = nearest {
            out.extend(self.plan_ne.iter().skip(i + 1).copied());
        }
        out
    }

    /// Clearance of the rest of the plan from the fence obstacles (m, vehicle radius taken off,
    /// no margin); `+inf` without a plan or obstacles.
    pub(super) fn remaining_clearance_m(&self) -> f64 {
        let Some(goal) = self.goal() else {
            return f64::INFINITY;
        };
        let path = self.remaining_plan();
        if path.len() < 2 {
            return f64::INFINITY;
        }
        let obstacles = self.obstacles();
        let area = self.area(&obstacles, path[0], goal.ne_m);
        World::new(
            area,
            obstacles,
            Inflation {
                vehicle_radius_m: self.cfg.vehicle_radius_m,
                margin_m: 0.0,
            },
        )
        .map(|w| w.path_clearance_m(&path))
        .unwrap_or(f64::INFINITY)
    }

    /// Whether the current plan is kept although its margin shrank under the grown sigma: when
    /// the rest of it is still free of the obstacles, a new plan must keep more clearance and
    /// must not be more than 20 % longer. The dead-reckoning error grows with the cube of the
    /// time without GPS, so a detour for margin at today's sigma is paid for with a larger
    /// sigma at its end; and every upload restarts the mission (the vehicle slows to its
    /// first waypoint).
    pub(super) fn keep_plan(&mut self) -> bool {
        if self.plan_ne.len() < 2 || self.off_plan() {
            return false;
        }
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        let current = self.remaining_clearance_m();
        let Some((margin, plan)) = self.best_margin(pos.xy(), sigma) else {
            return true; // no path at all: the current one is as good as any
        };
        let len = |p: &[Vector2<f64>]| p.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
        let longer = len(&plan.waypoints) > 1.2 * len(&self.remaining_plan());
        if current < 0.0 || (margin > current + 1.0 && !longer) {
            return false;
        }
        self.plan_sigma_m = sigma;
        self.last_plan_us = self.now_us;
        self.emit(Event::PlanKept {
            phase: self.phase,
            clearance_m: current,
            sigma_m: sigma,
        });
        true
    }

    pub(super) fn off_plan(&self) -> bool {
        let Some((pos, sigma)) = self.estimate() else {
            return false;
        };
        if self.plan_ne.len() < 2 {
            return false;
        }
        let p = pos.xy();
        let d = self
            .plan_ne
            .windows(2)
            .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
            .fold(f64::INFINITY, f64::min);
        d > 3.0 * sigma + 10.0
    }

    pub(super) fn send_odometry(&mut self) {
        let Some(nav) = self.nav.as_ref() else { return };
        let f = nav.filter();
        let (p, v, cov) = (f.pos_ned_m(), f.vel_ned_m_s(), f.pos_cov_m2());
        let vcov = f.vel_cov_m2_s2();
        let mut pose_cov = [0.0f32; 21];
        pose_cov[0] = cov[(0, 0)] as f32;
        pose_cov[6] = cov[(1, 1)] as f32;
        pose_cov[11] = cov[(2, 2)] as f32;
        let mut vel_cov = [0.0f32; 21];
        vel_cov[0] = vcov[(0, 0)] as f32;
        vel_cov[6] = vcov[(1, 1)] as f32;
        vel_cov[11] = vcov[(2, 2)] as f32;
        let q = self.q.unwrap_or_else(UnitQuaternion::identity);
        let qq = q.quaternion();
        self.out.send(M::ODOMETRY(c::ODOMETRY_DATA {
            time_usec: self.now_us,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            q: [qq.w as f32, qq.i as f32, qq.j as f32, qq.k as f32],
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            rollspeed: f32::NAN,
            pitchspeed: f32::NAN,
            yawspeed: f32::NAN,
            pose_covariance: pose_cov,
            velocity_covariance: vel_cov,
            frame_id: e(1),
            // The velocity is NED, as the position.
            child_frame_id: e(1),
            reset_counter: 0,
            estimator_type: e(2),
            quality: -1,
        }));
    }

    /// Navigation after the alarm: the recovery filter, restarted from before the onset
    /// without GPS, with the gusts the air-data test measured.
    pub(super) fn hand_over_navigation(&mut self, a: &Alarm) {
        // The GPS-free forks served the detection only.
        self.forks = None;
        // Navigate on the recovery filter from here on, restarted from before the onset (a
        // log replay keeps the monitor, for the alarms that follow).
        if let Some(mut r) = self.recovery_nav.take().filter(|_| !self.cfg.detect_only) {
            r.rewind_without_gps(a.t_onset_est_s - self.cfg.monitor.rewind_margin_s);
            let gusts = self
                .wind_step
                .as_ref()
                .and_then(WindStep::gust_sigma_m_s)
                .filter(|s| self.cfg.learn_gusts_min_m_s.is_some_and(|m| *s >= m));
            if let Some(sigma) = gusts {
                r.filter.set_gusts(sigma);
                // What the air-data test measured, and what the filter took (capped).
                let applied = r.filter.params().drag.map_or(0.0, |d| d.gust_sigma_m_s);
                self.emit(Event::Gusts {
                    phase: self.phase,
                    applied_sigma_m_s: applied,
                    sigma_m_s: sigma,
                });
            }
            self.nav = Some(Nav::Filter(Box::new(r.filter)));
        }
    }

    /// Rejoins a recovery after a restart, the autopilot already off GPS: navigation from the
    /// vehicle's estimate (a LOCAL_POSITION_NED at most [`VEHICLE_POS_FRESH_US`] old) or,
    /// without one (the vehicle stops sending it once its position is invalid), from an RSS
    /// fix of the latest epoch at the baro altitude; ODOMETRY from the next poll on. From the
    /// vehicle's estimate the vehicle flies on with its mission (replanned when the checks
    /// say so); from an RSS fix the recovery's flight starts again from the hold (hold, plan,
    /// upload, start), as after an alarm.
    pub(super) fn rejoin(&mut self, now: u64) {
        let fresh = self
            .vehicle_pos_us
            .is_some_and(|t| now.saturating_sub(t) <= VEHICLE_POS_FRESH_US)
            && self.vehicle_pos_ned.is_some();
        if let Some(cp) = self.resume.take() {
            match self.checkpoint_fits(&cp) {
                Ok(f) => {
                    let (sigma_m, held) = self.rejoin_from_checkpoint(&cp, f, fresh);
                    let position = if fresh {
                        "checkpoint_vehicle"
                    } else {
                        "checkpoint"
                    };
                    self.finish_rejoin(now, position, sigma_m, held);
                    return;
                }
                Err(reason) => self.emit(Event::CheckpointRefused {
                    phase: self.phase,
                    reason,
                }),
            }
        }
        let (pos, sigma_m, vel, position) = match (fresh, self.vehicle_pos_ned) {
            (true, Some(p)) => {
                let vel = self
                    .vehicle_vel_ned
                    .filter(|v| v.iter().all(|c| c.is_finite()));
                (p, 5.0, vel, "vehicle")
            }
            _ => {
                // A vehicle that still has its position sends it at 10 Hz: the RSS path (and
                // its `rejoin_max_sigma_m` refusal, which is final) only once none has come
                // for VEHICLE_POS_FRESH_US since the first timestamp.
                if now.saturating_sub(self.first_stamp_us) < VEHICLE_POS_FRESH_US {
                    return;
                }
                let Some((ne, sigma)) = self.rss_fix() else {
                    return;
                };
                let down = -self.last_baro_alt.unwrap_or(0.0);
                (Vector3::new(ne.x, ne.y, down), sigma, None, "rss")
            }
        };
        // From the vehicle's estimate (the previous instance's, fed to it as EV) or the RSS
        // fix, on the recovery filter's model (the INS with drag) when there is one; the wind
        // is learnt again from the first airborne drag reading.
        let init = NavInit {
            t_s: self.time_s(),
            pos_ned_m: pos,
            pos_sigma_m: sigma_m,
            vel_ned_m_s: vel.unwrap_or_else(Vector3::zeros),
            vel_sigma_m_s: if vel.is_some() { 0.5 } else { 3.0 },
        };
        let params = self
            .cfg
            .recovery_nav
            .clone()
            .unwrap_or_else(|| self.cfg.nav.clone());
        let mut f = NavFilter::new(params, self.gbs_list(), init);
        self.apply_vehicle_drag(&mut f);
        self.nav = Some(Nav::Filter(Box::new(f)));
        // A vehicle that still has its position flies on with its mission (the previous
        // instance's plan); one that lost it (descending level) is held, and planned for.
        self.finish_rejoin(now, position, sigma_m, position == "rss");
        // ... unless the fix is too uncertain to fly on: no ODOMETRY, no command, the vehicle
        // left to its failsafe's level descent (a plan from a fix 150 m off flies into the
        // obstacles its margin cannot cover).
        let limit_m = self.cfg.rejoin_max_sigma_m;
        if position == "rss" && sigma_m > limit_m {
            self.fail(&format!(
                "the RSS fix's sigma is {sigma_m:.0} m, over rejoin_max_sigma_m ({limit_m} m): \
                 the vehicle is left to its no-position failsafe"
            ));
        }
    }

    /// The rejoin's phase, event and first step, navigation set: `held` starts the
    /// recovery's flight again from the hold, else the vehicle flies on with its mission.
    fn finish_rejoin(&mut self, now: u64, position: &str, sigma_m: f64, held: bool) {
        self.rejoined = true;
        self.next_odom_us = now;
        self.set_phase(if held {
            Phase::Recovering
        } else {
            Phase::Resumed
        });
        self.emit(Event::Rejoined {
            phase: self.phase,
            after_s: now.saturating_sub(self.first_stamp_us) as f64 * 1e-6,
            position: position.to_string(),
            sigma_m,
            source: NavSource::RssImu,
        });
        // The hold waits for the estimate to reach the autopilot (a vehicle that lost its
        // position refuses it until then); retried every HOLD_RETRY_US until acknowledged.
        if held {
            self.step = Some(Step::Hold);
            self.hold_sent_us = now.saturating_sub(HOLD_RETRY_US - 300_000);
        } else {
            self.step = Some(Step::Flying);
        }
    }

    /// An RSS fix of the latest epoch (ML, at the baro altitude, [`crate::localize::solve_ml_mixture`]
    /// with the LOS/NLOS mixture of the settings): its position (NE, m) and
    /// horizontal sigma (m, at least 3).
    fn rss_fix(&self) -> Option<(Vector2<f64>, f64)> {
        let (_, readings) = self.last_rss.as_ref()?;
        let gbs = self.gbs_list();
        // With the environment's LOS/NLOS mixture known, each reading is taken with the
        // mixture's mean and variance (taking every link as LOS understates the fix's error
        // many times over: `rcaapf campaign nees`, rss_snapshot).
        let fix = crate::localize::snapshot_fix(
            &gbs,
            readings.iter().copied(),
            self.cfg.nav.rss_shadow_sigma_db,
            -self.last_baro_alt?,
            self.cfg.nav.los_mixture,
        )
        .ok()?;
        let c = fix.cov_ne_m2;
        let sigma = (0.5 * (c[(0, 0)] + c[(1, 1)])).max(0.0).sqrt();
        (fix.pos_ne_m.iter().all(|v| v.is_finite()) && sigma.is_finite())
            .then_some((fix.pos_ne_m, sigma.max(3.0)))
    }
}
