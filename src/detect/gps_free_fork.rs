//! GPS against GPS-free forks of the companion's INS: a spoofer that accelerates the fix away.
//!
//! A velocity ramp moves the fix at `a t` with its velocity consistent; the autopilot follows
//! it, so the vehicle itself accelerates the other way while the GPS velocity shows none. In
//! the residual of the velocity-step test ([`super::velocity_step`]) that is a change of slope,
//! which its trend removes, and a GPS-aided filter takes the acceleration for a tilt error of
//! `a / g` and follows. A copy of the companion's strapdown INS that stops taking GPS at some
//! time `t0` keeps what it knew then (attitude, accelerometer bias, wind and drag) and goes on
//! with the IMU, the drag airspeed, the baro and the RSS readings alone: a ramp that began
//! after `t0` leaves the copy's velocity `a (t - t_onset)` and its position `a (t - t_onset)^2
//! / 2` away from the fix, against the uncertainty the copy claims for itself.
//!
//! Every `spawn_period_s` a new fork is taken from the GPS-aided INS (in calm air and above
//! `min_height_m`: the GPS-free claim is honest there, [`crate::campaign::nees`]); each lives
//! `max_age_s`. At each fix, each fork at least `min_age_s` old gives the normalised innovation
//! squared of the fix's horizontal position and velocity (4 rows, chi-square with 4 dof if the
//! fork's claim holds), `nu^T S^-1 nu`, from [`NavFilter::gps_innovation`] (the receiver's
//! latency and error model included; 2 rows, the position's, for a fix without velocity).
//! The test fires when one exceeds `threshold`; the onset is put at the start of the fork
//! before the youngest that fired (a fork taken just after the onset fires too, having taken
//! only part of the fault in; the one before it is the latest start the fixes contradict
//! whole; a slow ramp can make even that one start after the onset). The rewind dead-reckons
//! from there: at the start of the oldest fork that fired instead, a 0.97 m/s drag of `rcaapf
//! campaign faults --runs 200` landed 10.9 m from the goal against 7.1 m; at the youngest's own
//! start, the sweep's ramps came home a little less often (9, 17, 19 of 20 at 0.02, 0.05, 0.1
//! m/s^2 against 10, 18, 20).
//!
//! A drag (a constant velocity offset) is a step this test sees only as `v` against the fork's
//! velocity sigma (0.1-0.2 m/s after seconds without GPS in calm air): the velocity-step tests
//! are the ones for drags.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector};

use super::{Alarm, AlarmKind};
use crate::localize::nav::{integrated, GpsFix, NavFilter, NavInput, Rewindable};

/// Settings of [`GpsFreeForks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForkParams {
    /// A new fork every this long, s. Default 5.
    pub spawn_period_s: f64,
    /// A fork is dropped this long after its start, s. Default 30 (its claim grows with the
    /// time without GPS; an older one adds little).
    pub max_age_s: f64,
    /// A fork is compared with the fixes from this age on, s. Default 5.
    pub min_age_s: f64,
    /// The NIS (4 dof) a fix must exceed against one fork, default 60 (chi-square tail
    /// 3e-12). Traced calm fault-free flights (the four fault-free scenarios, seeds 1-3)
    /// peaked at 12-23, in turns; none of the 1,200 fault-free flights of `rcaapf campaign
    /// detection --fault-free-runs 100` on seeds 1-3 crossed 60.
    pub threshold: f64,
    /// Forks are taken only above this height over the origin (the INS's estimate), m, and the
    /// forks are dropped below it (the ground stops the vehicle in a way the IMU and the drag
    /// model do not describe). Default 5.
    pub min_height_m: f64,
    /// ... and only once the INS has been above that height this long, s. Default 15: in
    /// the climb the drag model is still learning the air (in `windy_no_fault` it learns the
    /// gusts 3-11 s after take-off, and forks taken before that false-alarmed in 4 of 100
    /// flights).
    pub warmup_s: f64,
}

impl Default for ForkParams {
    fn default() -> Self {
        Self {
            spawn_period_s: 5.0,
            max_age_s: 30.0,
            min_age_s: 5.0,
            threshold: 60.0,
            min_height_m: 5.0,
            warmup_s: 15.0,
        }
    }
}

#[derive(Debug, Clone)]
struct Fork {
    t0_s: f64,
    filter: NavFilter,
}

/// The test. `&mut`: it owns the forks.
#[derive(Debug, Clone)]
pub struct GpsFreeForks {
    /// Settings.
    pub params: ForkParams,
    forks: VecDeque<Fork>,
    last_statistic: f64,
    /// Since when the INS has been above the minimum height (s).
    above_since_s: Option<f64>,
}

impl GpsFreeForks {
    /// A test without forks yet.
    pub fn new(params: ForkParams) -> Self {
        Self {
            params,
            forks: VecDeque::new(),
            last_statistic: 0.0,
            above_since_s: None,
        }
    }

    /// How many forks run.
    pub fn len(&self) -> usize {
        self.forks.len()
    }

    /// Whether no fork runs.
    pub fn is_empty(&self) -> bool {
        self.forks.is_empty()
    }

    /// The largest NIS at the last fix (0 without a fork old enough).
    pub fn statistic(&self) -> f64 {
        self.last_statistic
    }

    /// Drops every fork (gusts, the ground, a gap: their claims no longer hold).
    pub fn clear(&mut self) {
        self.forks.clear();
        self.last_statistic = 0.0;
    }

    /// Whether the vehicle is in the air, for the forks' drag models
    /// ([`NavFilter::set_airborne`]).
    pub fn set_airborne(&mut self, airborne: bool) {
        for f in self.forks.iter_mut() {
            f.filter.set_airborne(airborne);
        }
    }

    /// One input of the INS, applied to every fork except a GPS fix. An IMU interval the
    /// filter does not integrate (a gap in the stream longer than [`integrated`] takes) drops
    /// every fork: the motion over it is lost to them and their claim does not cover it.
    pub fn on_input(&mut self, input: &NavInput) {
        match input {
            NavInput::Gps(_) => return,
            NavInput::Imu(imu) if !integrated(imu.dt_s) => {
                self.clear();
                return;
            }
            _ => {}
        }
        for f in self.forks.iter_mut() {
            Rewindable::apply_to(&mut f.filter, input, false);
        }
    }

    /// Takes a new fork of `ins` (the GPS-aided INS, the fix at `t_s` fused) when one is due;
    /// drops the forks past their age. `eligible`: whether the air is calm enough for the
    /// forks' claims; when it is not, every fork is dropped. Below the minimum height every
    /// fork is dropped too, and none is taken until the INS has been above it for the warm-up.
    pub fn spawn(&mut self, t_s: f64, ins: &NavFilter, eligible: bool) {
        let p = self.params;
        if -ins.pos_ned_m().z < p.min_height_m || !t_s.is_finite() {
            self.above_since_s = None;
            self.clear();
            return;
        }
        let above_since_s = *self.above_since_s.get_or_insert(t_s);
        if !eligible {
            self.clear();
            return;
        }
        if t_s - above_since_s < p.warmup_s {
            return;
        }
        self.drop_older_than(t_s);
        if self
            .forks
            .back()
            .is_none_or(|f| t_s - f.t0_s >= p.spawn_period_s)
        {
            self.forks.push_back(Fork {
                t0_s: t_s,
                filter: ins.clone(),
            });
        }
    }

    /// Drops the forks older than [`ForkParams::max_age_s`] at `t_s`.
    fn drop_older_than(&mut self, t_s: f64) {
        let max_age_s = self.params.max_age_s;
        while self.forks.front().is_some_and(|f| t_s - f.t0_s > max_age_s) {
            self.forks.pop_front();
        }
    }

    /// One GPS fix, tested against every fork old enough. Returns an alarm when one fork's NIS
    /// exceeds the threshold.
    pub fn update(&mut self, fix: &GpsFix) -> Option<Alarm> {
        let p = self.params;
        self.drop_older_than(fix.t_s);
        let mut best = 0.0f64;
        // The youngest fork that fired (its index).
        let mut fired: Option<usize> = None;
        for (i, f) in self.forks.iter_mut().enumerate() {
            if fix.t_s - f.t0_s < p.min_age_s {
                continue;
            }
            let Some(nis) = horizontal_nis(&mut f.filter, fix) else {
                continue;
            };
            best = best.max(nis);
            if nis > p.threshold {
                fired = Some(i);
            }
        }
        self.last_statistic = best;
        // The onset: the start of the fork before the youngest that fired (the oldest fork's
        // own start when that is the one).
        let onset = fired.map(|i| self.forks[i.saturating_sub(1)].t0_s);
        onset.map(|t0| Alarm {
            kind: AlarmKind::GpsFreeFork,
            t_detect_s: fix.t_s,
            t_onset_est_s: t0,
            statistic: best,
            threshold: p.threshold,
        })
    }
}

/// The NIS of the fix's horizontal rows (position north and east, and the velocity's when the
/// fix has them) against `filter`'s prediction; `None` when it cannot be formed.
fn horizontal_nis(filter: &mut NavFilter, fix: &GpsFix) -> Option<f64> {
    let innov = filter.gps_innovation(fix);
    // Rows: position N, E, D, then the measured velocity axes in order (N, E for a fix
    // without vertical speed).
    let (mut rows, mut n) = ([0usize, 1, 0, 0], 2);
    if let Some(v) = fix.vel_ned_m_s {
        let mut row = 3;
        for k in 0..3 {
            if v[k].is_finite() {
                if k < 2 {
                    rows[n] = row;
                    n += 1;
                }
                row += 1;
            }
        }
    }
    let rows = &rows[..n];
    if rows.iter().any(|&r| r >= innov.nu.len()) {
        return None;
    }
    let nu = DVector::from_iterator(n, rows.iter().map(|&r| innov.nu[r]));
    let s = DMatrix::from_fn(n, n, |i, j| innov.s[(rows[i], rows[j])]);
    let l = s.cholesky()?;
    let w = l.l().solve_lower_triangular(&nu)?;
    let nis = w.norm_squared();
    nis.is_finite().then_some(nis)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::nav::{ImuInput, InsParams, NavInit, NavParams, GRAVITY_M_S2};
    use nalgebra::{UnitQuaternion, Vector3};

    fn ins() -> NavFilter {
        // The companion's recovery filter's strapdown noise, without the drag model.
        let params = NavParams {
            ins: Some(InsParams::default()),
            accel_noise_m_s2_sqrt_hz: 0.05,
            ..NavParams::default()
        };
        NavFilter::new(
            params,
            Vec::new(),
            NavInit {
                t_s: 0.0,
                pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
                pos_sigma_m: 1.0,
                vel_ned_m_s: Vector3::zeros(),
                vel_sigma_m_s: 0.1,
            },
        )
    }

    fn level_imu(t_s: f64, accel_n_m_s2: f64) -> ImuInput {
        ImuInput {
            t_s,
            dt_s: 0.01,
            accel_b_m_s2: Vector3::new(accel_n_m_s2, 0.0, -GRAVITY_M_S2),
            gyro_b_rad_s: Vector3::zeros(),
            q_nb: UnitQuaternion::identity(),
        }
    }

    /// A hover at 20 m; from 40 s the vehicle accelerates north at `a` m/s^2 (what the IMU
    /// feels) while the GPS keeps reporting the hover (what a ramp of `a` south makes the
    /// autopilot fly). Returns the first alarm.
    fn run(a: f64, params: ForkParams) -> Option<Alarm> {
        let mut aided = ins();
        let mut test = GpsFreeForks::new(params);
        for k in 1..=6000 {
            let t = k as f64 * 0.01;
            let acc = if t > 40.0 { a } else { 0.0 };
            let imu = NavInput::Imu(level_imu(t, acc));
            Rewindable::apply_to(&mut aided, &imu, true);
            test.on_input(&imu);
            if k % 10 == 0 {
                let fix = GpsFix {
                    t_s: t,
                    pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
                    vel_ned_m_s: Some(Vector3::new(0.0, 0.0, f64::NAN)),
                };
                if let Some(alarm) = test.update(&fix) {
                    return Some(alarm);
                }
                aided.fuse_gps(&fix);
                test.spawn(t, &aided, true);
            }
        }
        None
    }

    #[test]
    fn a_ramp_the_imu_feels_and_the_gps_hides_is_caught_by_an_older_fork() {
        // (A level hover cannot tell a tilt error from an acceleration: the forks' claim grows
        // with the tilt they have not learnt, and 0.2 m/s^2 stays at a NIS of 43 here.)
        let alarm = run(0.5, ForkParams::default()).expect("an alarm");
        assert_eq!(alarm.kind, AlarmKind::GpsFreeFork);
        assert!(
            (40.0..50.0).contains(&alarm.t_detect_s),
            "at {}",
            alarm.t_detect_s
        );
        // The fork before the youngest that fired: before the onset, within two periods.
        assert!(
            (30.0..=40.0).contains(&alarm.t_onset_est_s),
            "onset {}",
            alarm.t_onset_est_s
        );
        // Without the acceleration the forks agree with the fixes.
        assert_eq!(run(0.0, ForkParams::default()), None);
    }

    #[test]
    fn forks_are_dropped_in_gusts_and_near_the_ground() {
        let mut test = GpsFreeForks::new(ForkParams::default());
        let f = ins();
        // None during the warm-up above the minimum height.
        test.spawn(0.0, &f, true);
        test.spawn(14.9, &f, true);
        assert!(test.is_empty());
        test.spawn(15.0, &f, true);
        test.spawn(21.0, &f, true);
        assert_eq!(test.len(), 2);
        test.spawn(22.0, &f, false);
        assert!(test.is_empty());
        test.spawn(23.0, &f, true);
        assert_eq!(test.len(), 1);
        // Past its age a fork goes.
        test.spawn(59.0, &f, true);
        assert_eq!(test.len(), 1);
        let low = NavFilter::new(
            f.params().clone(),
            Vec::new(),
            NavInit {
                t_s: 0.0,
                pos_ned_m: Vector3::new(0.0, 0.0, -1.0),
                pos_sigma_m: 1.0,
                vel_ned_m_s: Vector3::zeros(),
                vel_sigma_m_s: 0.1,
            },
        );
        test.spawn(50.0, &low, true);
        assert!(test.is_empty());
        // Back up, after the warm-up again; an IMU interval the filter does not integrate
        // drops them too.
        test.spawn(70.0, &f, true);
        assert!(test.is_empty());
        test.spawn(85.0, &f, true);
        assert_eq!(test.len(), 1);
        test.on_input(&NavInput::Imu(ImuInput {
            dt_s: 0.3,
            ..level_imu(86.0, 0.0)
        }));
        assert!(test.is_empty());
    }
}
