//! The companion's navigation checkpoint: what a companion restarted mid-recovery needs to fly
//! on as the killed one would have (the recovery filter with its learnt biases, drag and wind,
//! the plan the vehicle flies and its sigma, the heading held), as a serialisable
//! [`Checkpoint`]. Sans-IO: [`Companion::checkpoint`] takes one, [`Companion::resume_from`]
//! hands one to a fresh companion, which uses it at its rejoin only if it matches the vehicle
//! ([`Companion::checkpoint_fits`]); writing it to disk is the I/O layer's
//! (`rcaapf companion --state-file`).

use nalgebra::{Matrix2, Quaternion, UnitQuaternion, Vector2};
use serde::{Deserialize, Serialize};

use super::phase::{Phase, Step};
use super::{Companion, Nav};
use crate::localize::nav::{NavFilter, NavSnapshot};

/// The format's version; a checkpoint of another is refused.
pub const CHECKPOINT_VERSION: u32 = 1;
/// A checkpoint older than this (vehicle time, µs) is refused: the coast across the gap
/// ([`COAST_ACCEL_SIGMA_M_S2`]) has grown the sigma past use (a 60 s coast: 110 m).
pub const CHECKPOINT_MAX_AGE_US: u64 = 60_000_000;
/// The home positions of checkpoint and vehicle agree to this (deg; 1e-7 is the e7 unit).
const HOME_TOLERANCE_DEG: f64 = 2e-7;
/// What the gap's flight model ([`fly_gap`]) leaves unexplained, as a white acceleration per
/// axis (m/s^2) over the gap: after 10 s gaps the coasted start was 2.4-7.4 m off the truth
/// (four flights, `tests/link_loss.rs`), against the 7.5-8.7 m sigma this gives.
pub const COAST_ACCEL_SIGMA_M_S2: f64 = 0.4;
/// The vehicle's LOCAL_POSITION_NED after the gap, fused as a measurement of the position
/// (m) and velocity (m/s) per axis: the vehicle integrated its IMU across the gap from the
/// killed companion's last estimate (measured: 1.2-1.5 m and 0.1-0.2 m/s from the truth
/// 0.3-2 s into a gap, `tests/link_loss.rs` with `TRACE`).
const VEHICLE_POS_SIGMA_M: f64 = 2.0;
const VEHICLE_VEL_SIGMA_M_S: f64 = 0.3;
/// How long the vehicle flies on without aiding before its position is invalid and it
/// descends level (s): PX4's `EKF2_NOAID_TOUT` default, the simulated vehicle's.
const VEHICLE_NOAID_TOUT_S: f64 = 5.0;
/// The velocity variance (m^2/s^2) of a vehicle in the descent of the no-position failsafe:
/// it brakes to a standstill on its own dead-reckoned velocity (measured: still at 0.4 m/s
/// at the end of a 10 s gap, `tests/link_loss.rs`).
const FAILSAFE_VEL_VAR_M2_S2: f64 = 1.0;
/// PX4's `MPC_XY_CRUISE` (m/s) and `MPC_ACC_HOR` (m/s^2) defaults, the vehicle's flight in
/// the gap when the companion did not set them (`gentle_flight`).
const PX4_CRUISE_M_S: f64 = 5.0;
const PX4_ACC_HOR_M_S2: f64 = 3.0;
/// The period the checkpoint is written at (s; `rcaapf companion --state-file`, and
/// `Flight::with_checkpoints`).
pub const CHECKPOINT_PERIOD_S: f64 = 1.0;
/// The step of the gap's flight model (s).
const MODEL_STEP_S: f64 = 0.1;

/// A serialisable copy of a recovering companion's navigation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    /// Vehicle time of the checkpoint (µs since the vehicle's boot).
    pub t_us: u64,
    /// The vehicle's home (lat deg, lon deg, alt m): the same vehicle and boot.
    pub home: [f64; 3],
    pub phase: Phase,
    /// The recovery's step (`switch_source`, `hold`, `plan`, `upload`, `start`, `flying`).
    pub step: Option<Step>,
    pub nav: NavSnapshot,
    /// The plan the vehicle flies (NE, m), and the sigma it was planned with (m).
    pub plan_ne_m: Vec<[f64; 2]>,
    pub plan_sigma_m: f64,
    pub hold_yaw_deg: Option<f64>,
    pub bcoef_kg_m2: Option<f64>,
    pub mcoef_per_s: Option<f64>,
    /// The autopilot's attitude at the checkpoint (`[w, i, j, k]`, ATTITUDE_QUATERNION): the
    /// strapdown attitude is carried across the gap as its rotation from this one.
    pub autopilot_q_nb: Option<[f64; 4]>,
}

impl Companion {
    /// The navigation checkpoint while recovering (the recovery filter navigating, a home
    /// known); `None` otherwise. Reads only: the companion is unchanged.
    pub fn checkpoint(&self) -> Option<Checkpoint> {
        if !matches!(self.phase, Phase::Recovering | Phase::Resumed) {
            return None;
        }
        let (Some(Nav::Filter(f)), Some(home)) = (self.nav.as_ref(), self.home) else {
            return None;
        };
        Some(Checkpoint {
            version: CHECKPOINT_VERSION,
            t_us: self.now_us,
            home: [home.lat_deg, home.lon_deg, home.alt_m],
            phase: self.phase,
            step: self.step,
            nav: f.snapshot(),
            plan_ne_m: self.plan_ne.iter().map(|p| [p.x, p.y]).collect(),
            plan_sigma_m: self.plan_sigma_m,
            hold_yaw_deg: self.hold_yaw_deg,
            bcoef_kg_m2: self.bcoef_kg_m2,
            mcoef_per_s: self.mcoef_per_s,
            autopilot_q_nb: self.q.map(|q| {
                let q = q.quaternion();
                [q.w, q.i, q.j, q.k]
            }),
        })
    }

    /// Hands a checkpoint of a previous instance to this companion (before it has rejoined):
    /// its rejoin uses it if it matches the vehicle, else reports `checkpoint_refused` and
    /// rejoins without it.
    pub fn resume_from(&mut self, cp: Checkpoint) {
        if !self.rejoined {
            self.resume = Some(Box::new(cp));
        }
    }

    /// Whether `cp` is this vehicle's, this boot's, and still of use: the same version and
    /// home, not after the vehicle's clock and at most [`CHECKPOINT_MAX_AGE_US`] before it, a
    /// recovery under way in it (as the vehicle's `EKF2_GPS_CTRL` = 0 says), and a filter of
    /// this companion's settings and GBS list. A new boot restarts the vehicle's clock, so a
    /// checkpoint of an earlier boot is ahead of it or, after as long a flight, far behind.
    pub(super) fn checkpoint_fits(&self, cp: &Checkpoint) -> Result<NavFilter, String> {
        if cp.version != CHECKPOINT_VERSION {
            return Err(format!(
                "version {} (this companion reads {CHECKPOINT_VERSION})",
                cp.version
            ));
        }
        let home = self.home.ok_or("no home position yet")?;
        let same_home = (cp.home[0] - home.lat_deg).abs() <= HOME_TOLERANCE_DEG
            && (cp.home[1] - home.lon_deg).abs() <= HOME_TOLERANCE_DEG
            && (cp.home[2] - home.alt_m).abs() <= 0.01;
        if !same_home {
            return Err("another home position (another vehicle or boot)".into());
        }
        if cp.t_us > self.now_us {
            return Err(format!(
                "taken at {:.3} s, ahead of the vehicle's {:.3} s (another boot)",
                cp.t_us as f64 * 1e-6,
                self.time_s()
            ));
        }
        let age_us = self.now_us - cp.t_us;
        if age_us > CHECKPOINT_MAX_AGE_US {
            return Err(format!(
                "{:.1} s old (at most {} s)",
                age_us as f64 * 1e-6,
                CHECKPOINT_MAX_AGE_US / 1_000_000
            ));
        }
        if !matches!(cp.phase, Phase::Recovering | Phase::Resumed) || self.gps_ctrl_read != Some(0)
        {
            return Err("no recovery under way in it or on the vehicle".into());
        }
        let params = self
            .cfg
            .recovery_nav
            .clone()
            .unwrap_or_else(|| self.cfg.nav.clone());
        NavFilter::from_snapshot(params, self.gbs_list(), &cp.nav).map_err(|e| e.to_string())
    }

    /// Rejoins from a checkpoint that fits: its filter coasted across the gap
    /// ([`NavFilter::coast`], the strapdown attitude carried as the checkpoint's rotation from
    /// the autopilot's, applied to the autopilot's attitude now). A fresh LOCAL_POSITION_NED
    /// is then fused as a measurement of position and velocity ([`VEHICLE_POS_SIGMA_M`]).
    /// Without one, the vehicle flew on for
    /// [`VEHICLE_NOAID_TOUT_S`] after the checkpoint and then braked to the level descent of
    /// PX4's no-position failsafe, drifting with the wind: coasted at the checkpoint's
    /// velocity to then, and at the wind's (the filter's) from then on. The checkpoint's plan,
    /// its sigma and the held heading are taken on. Returns `(sigma_m, held)`: held when the
    /// vehicle no longer flies the checkpoint's plan (the recovery's flight starts again from
    /// the hold).
    pub(super) fn rejoin_from_checkpoint(
        &mut self,
        cp: &Checkpoint,
        mut f: NavFilter,
        fresh: bool,
    ) -> (f64, bool) {
        let held = !fresh || !matches!(cp.step, Some(Step::Flying)) || cp.plan_ne_m.len() < 2;
        let quat =
            |q: [f64; 4]| UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]));
        let attitude = match (f.attitude(), cp.autopilot_q_nb, self.q) {
            (Some(ins), Some(ap), Some(now)) => Some(ins * quat(ap).inverse() * now),
            _ => None,
        };
        // The gap's flight as the vehicle flies it: the checkpoint's plan (a mission under
        // way) or a stop (a hold), until its position times out (if the gap is that long);
        // then the failsafe's stop.
        let now_s = self.time_s();
        // The killed companion's last ODOMETRY (the vehicle's last aiding) came within a
        // checkpoint period after the checkpoint: half a period, on average.
        let lost_s = (f.t_s() + 0.5 * CHECKPOINT_PERIOD_S + VEHICLE_NOAID_TOUT_S).min(now_s);
        let flying = matches!(cp.step, Some(Step::Flying)) && cp.plan_ne_m.len() >= 2;
        let plan: Vec<Vector2<f64>> = if flying {
            cp.plan_ne_m
                .iter()
                .map(|p| Vector2::new(p[0], p[1]))
                .collect()
        } else {
            Vec::new()
        };
        let (cruise, acc) = self
            .cfg
            .gentle_flight
            .map_or((PX4_CRUISE_M_S, PX4_ACC_HOR_M_S2), |(c, _, a)| {
                (c as f64, a as f64)
            });
        let (p, v) = fly_gap(
            f.pos_ned_m().xy(),
            f.vel_ned_m_s().xy(),
            &plan,
            cruise,
            acc,
            lost_s - f.t_s(),
        );
        f.coast(lost_s, COAST_ACCEL_SIGMA_M_S2, attitude);
        f.set_horizontal_motion(&p, &v);
        if !fresh && now_s > lost_s {
            let (p, _) = fly_gap(p, v, &[], cruise, acc, now_s - lost_s);
            f.coast(now_s, COAST_ACCEL_SIGMA_M_S2, attitude);
            f.set_horizontal_motion(&p, &Vector2::zeros());
            // Stopped: the velocity is the vehicle's dead-reckoned standstill, its error
            // independent of where the gap left the position.
            f.reset_horizontal_velocity(&Vector2::zeros(), FAILSAFE_VEL_VAR_M2_S2);
        } else {
            f.coast(now_s, COAST_ACCEL_SIGMA_M_S2, attitude);
        }
        if let (true, Some(p)) = (fresh, self.vehicle_pos_ned) {
            f.fuse_position_ne(
                &Vector2::new(p.x, p.y),
                &Matrix2::from_diagonal_element(VEHICLE_POS_SIGMA_M.powi(2)),
            );
            if let Some(v) = self
                .vehicle_vel_ned
                .filter(|v| v.iter().all(|c| c.is_finite()))
            {
                f.fuse_velocity_ned(&v, VEHICLE_VEL_SIGMA_M_S);
            }
        }
        if self.bcoef_kg_m2.is_none() {
            self.bcoef_kg_m2 = cp.bcoef_kg_m2;
        }
        if self.mcoef_per_s.is_none() {
            self.mcoef_per_s = cp.mcoef_per_s;
        }
        // The plan only while the vehicle still flies it; a held vehicle gets a new one.
        if !held {
            self.plan_ne = cp
                .plan_ne_m
                .iter()
                .map(|p| Vector2::new(p[0], p[1]))
                .collect();
            self.plan_sigma_m = cp.plan_sigma_m;
        }
        self.hold_yaw_deg = cp.hold_yaw_deg;
        let c = f.pos_cov_m2();
        let sigma = (0.5 * (c[(0, 0)] + c[(1, 1)])).max(0.0).sqrt();
        self.nav = Some(Nav::Filter(Box::new(f)));
        (sigma, held)
    }
}

/// The vehicle's horizontal flight over `dt_s` from `p`, `v` (NE, m and m/s), as PX4 flies a
/// mission or a stop: towards the waypoint after the plan segment nearest to it (the next one
/// within 2 m of it) at `cruise_m_s`, or to a standstill without a plan, the velocity changed
/// at most `acc_m_s2`. Returns the position and velocity at the end.
fn fly_gap(
    mut p: Vector2<f64>,
    mut v: Vector2<f64>,
    plan: &[Vector2<f64>],
    cruise_m_s: f64,
    acc_m_s2: f64,
    dt_s: f64,
) -> (Vector2<f64>, Vector2<f64>) {
    let mut t = 0.0;
    while t < dt_s {
        let h = MODEL_STEP_S.min(dt_s - t);
        let target = if plan.len() >= 2 {
            let i = plan
                .windows(2)
                .map(|w| rcaapf_mav::world::segment_distance(&p, &w[0], &w[1]))
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(0, |(i, _)| i);
            let mut j = i + 1;
            while j + 1 < plan.len() && (plan[j] - p).norm() < 2.0 {
                j += 1;
            }
            Some(plan[j])
        } else {
            None
        };
        let want = match target {
            Some(w) => {
                let d = w - p;
                let n = d.norm();
                // Slowing to stop at the last waypoint: v^2 = 2 a d.
                let speed = cruise_m_s.min((2.0 * acc_m_s2 * n).sqrt());
                if n > 1e-6 {
                    d * (speed / n)
                } else {
                    Vector2::zeros()
                }
            }
            None => Vector2::zeros(),
        };
        let dv = want - v;
        let max = acc_m_s2 * h;
        let dv = if dv.norm() > max {
            dv * (max / dv.norm())
        } else {
            dv
        };
        let v_next = v + dv;
        p += (v + v_next) * (0.5 * h);
        v = v_next;
        t += h;
    }
    (p, v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::companion::CompanionConfig;
    use crate::localize::nav::NavInit;
    use nalgebra::Vector3;
    use rcaapf_mav::dialect;
    use rcaapf_mav::geo::GeoPoint;

    fn gbs(id: u8) -> dialect::RCAAPF_GBS_DATA {
        dialect::RCAAPF_GBS_DATA {
            lat: 0,
            lon: 0,
            north_m: 10.0 * id as f32,
            east_m: 0.0,
            up_m: 5.0,
            p0_dbm: -40.0,
            alpha: 2.5,
            gbs_id: id,
            count: 2,
        }
    }

    /// A companion at `now_s` on the vehicle's clock, home set, `EKF2_GPS_CTRL` read as
    /// `gps_ctrl`, two GBSs known.
    fn companion(now_s: f64, gps_ctrl: i32) -> Companion {
        let mut c = Companion::new(CompanionConfig::default());
        c.home = Some(GeoPoint::new(47.0, 8.0, 400.0));
        c.now_us = (now_s * 1e6) as u64;
        c.gps_ctrl_read = Some(gps_ctrl);
        for id in [1, 2] {
            c.gbs.insert(id, gbs(id));
        }
        c.gbs_count = Some(2);
        c
    }

    fn recovering(now_s: f64) -> Companion {
        let mut c = companion(now_s, 0);
        let params = c
            .cfg
            .recovery_nav
            .clone()
            .unwrap_or_else(|| c.cfg.nav.clone());
        let init = NavInit {
            t_s: now_s,
            pos_ned_m: Vector3::new(5.0, -3.0, -30.0),
            pos_sigma_m: 2.0,
            vel_ned_m_s: Vector3::new(4.0, 1.0, 0.0),
            vel_sigma_m_s: 0.3,
        };
        c.nav = Some(Nav::Filter(Box::new(NavFilter::new(
            params,
            c.gbs_list(),
            init,
        ))));
        c.phase = Phase::Resumed;
        c.step = Some(Step::Flying);
        c.plan_ne = vec![Vector2::new(5.0, -3.0), Vector2::new(100.0, 50.0)];
        c
    }

    #[test]
    fn a_checkpoint_is_taken_only_while_recovering_and_survives_json() {
        // Given a companion syncing and one recovering, when each is asked for a checkpoint,
        // then only the recovering one gives one, and it reads back from JSON unchanged.
        assert!(companion(50.0, 0).checkpoint().is_none());
        let cp = recovering(50.0).checkpoint().expect("recovering");
        let json = serde_json::to_string(&cp).expect("json");
        let back: Checkpoint = serde_json::from_str(&json).expect("parses");
        // (JSON numbers read back to the last bit or one off it.)
        let close = |a: &[f64], b: &[f64]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs().max(1.0))
        };
        assert!(close(&back.nav.x, &cp.nav.x) && close(&back.nav.p, &cp.nav.p));
        assert_eq!(back.nav.gbs_ids, cp.nav.gbs_ids);
        assert_eq!((back.phase, back.step), (cp.phase, cp.step));
        assert_eq!(back.t_us, 50_000_000);
        assert_eq!(back.plan_ne_m, vec![[5.0, -3.0], [100.0, 50.0]]);
    }

    #[test]
    fn a_checkpoint_of_another_vehicle_boot_or_time_is_refused() {
        // Given a checkpoint taken at 50 s, when a restarted companion checks it, then it fits
        // 5 s later on the same vehicle with GPS off; it is refused with the reason for
        // another home, a clock behind it (another boot), 61 s later, a vehicle on GPS,
        // another version, and another GBS list.
        let cp = recovering(50.0).checkpoint().expect("recovering");
        assert!(companion(55.0, 0).checkpoint_fits(&cp).is_ok());
        let refused = |c: &Companion, cp: &Checkpoint, why: &str| {
            let e = c.checkpoint_fits(cp).expect_err(why);
            assert!(e.contains(why), "{e}");
        };
        let mut other = companion(55.0, 0);
        other.home = Some(GeoPoint::new(47.0001, 8.0, 400.0));
        refused(&other, &cp, "another home");
        refused(&companion(40.0, 0), &cp, "another boot");
        refused(&companion(111.0, 0), &cp, "s old");
        refused(&companion(55.0, 1), &cp, "no recovery under way");
        let mut v2 = cp.clone();
        v2.version = 2;
        refused(&companion(55.0, 0), &v2, "version 2");
        let mut three = companion(55.0, 0);
        three.gbs.insert(3, gbs(3));
        refused(&three, &cp, "GBS ids");
    }

    #[test]
    fn a_vehicle_at_a_new_address_is_synced_again_with_the_recovery_handed_on() {
        // Given a recovering companion, when its vehicle's frames come from a new address,
        // then it starts again from connecting (the clock unset), reports peer_changed, and
        // keeps its recovery as a checkpoint for the rejoin.
        let mut c = recovering(50.0);
        c.peer_changed();
        assert_eq!(c.phase, Phase::Connecting);
        assert!(!c.clock_set && c.nav.is_none());
        assert_eq!(c.resume.as_ref().map(|cp| cp.t_us), Some(50_000_000));
        let ev = c.drain_events();
        assert!(
            ev.iter().any(|e| e.event.name() == "peer_changed"),
            "{ev:?}"
        );
    }

    #[test]
    fn a_rejoin_from_a_fitting_checkpoint_flies_on_with_its_plan_and_reports_it() {
        // Given a checkpoint taken at 50 s while flying the plan, when a restarted companion
        // rejoins at 50.5 s with the vehicle's position fresh, then it navigates from the
        // checkpoint moved along the plan (not from the vehicle's position with 5 m sigma),
        // flies on (resumed) with the checkpoint's plan, and reports `checkpoint_vehicle`.
        let cp = recovering(50.0).checkpoint().expect("recovering");
        let mut c = companion(50.5, 0);
        c.q = Some(nalgebra::UnitQuaternion::identity());
        c.vehicle_pos_us = Some(c.now_us);
        c.vehicle_pos_ned = Some(Vector3::new(7.0, -2.5, -30.0));
        c.vehicle_vel_ned = Some(Vector3::new(4.0, 1.0, 0.0));
        c.resume_from(cp);
        c.rejoin(c.now_us);
        let (pos, sigma) = c.estimate().expect("navigating");
        assert!((pos.xy() - Vector2::new(7.0, -2.5)).norm() < 1.5, "{pos}");
        assert!(sigma < 2.5, "{sigma}");
        assert_eq!(c.phase, Phase::Resumed);
        assert_eq!(c.plan_ne.len(), 2);
        let ev = c.drain_events();
        let position = ev.iter().find_map(|e| match &e.event {
            crate::companion::Event::Rejoined { position, .. } => Some(position.clone()),
            _ => None,
        });
        assert_eq!(position.as_deref(), Some("checkpoint_vehicle"), "{ev:?}");
    }

    #[test]
    fn the_gap_model_flies_the_plan_at_cruise_and_stops_without_one() {
        // Given a vehicle at rest at the start of a straight 100 m plan north, when 10 s pass
        // at 5 m/s cruise and 3 m/s^2, then it has flown 10 s less the acceleration's 5/6 s at
        // cruise (45.8 m) and flies north at 5 m/s; without a plan, from 5 m/s east, it stops
        // in 5/3 s, 4.2 m on.
        let plan = [Vector2::new(0.0, 0.0), Vector2::new(100.0, 0.0)];
        let (p, v) = fly_gap(Vector2::zeros(), Vector2::zeros(), &plan, 5.0, 3.0, 10.0);
        assert!((p.x - 45.83).abs() < 0.2 && p.y.abs() < 1e-9, "{p}");
        assert!((v.x - 5.0).abs() < 1e-9, "{v}");
        let (p, v) = fly_gap(
            Vector2::zeros(),
            Vector2::new(0.0, 5.0),
            &[],
            5.0,
            3.0,
            10.0,
        );
        assert!((p.y - 25.0 / 6.0).abs() < 0.2, "{p}");
        assert!(v.norm() < 1e-9, "{v}");
    }
}
