//! The GPS monitor: the navigation filter plus every test of this module, wired the way the
//! companion runs them. Sans-IO: feed it IMU samples (with attitude), baro, RSS readings, RSS
//! position fixes and GPS fixes in time order; it returns alarms.
//!
//! Per GPS fix: the innovation against the IMU-propagated prediction is tested by the chi-square
//! gate, the CUSUM of its whitened components and the freeze test; the fix's velocity, by the
//! velocity-step test against the IMU-integrated velocity (its own reference, independent of the
//! filter, so a drag the filter follows still shows). The fix is fused only when no
//! test objects and the CUSUM is below `hold_fraction` of its threshold (so a slow shift is not
//! absorbed by the filter before the CUSUM has seen it). On the first alarm GPS is no longer
//! trusted and the filter rewinds to the last checkpoint before the estimated onset (minus a
//! margin), replaying IMU, baro and RSS since.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::cusum::VectorCusum;
use super::dropout::DropoutTimeout;
use super::freeze::{FreezeParams, FreezeTest};
use super::gate::ChiSquareGate;
use super::gps_free_fork::ForkParams;
use super::rss_consistency::{RssConsistency, RssConsistencyParams};
use super::stats::cusum_threshold;
use super::velocity_step::{VelocityStep, VelocityStepParams};
use super::{Alarm, AlarmKind};
use crate::localize::nav::{
    BridgeError, GpsFix, ImuInput, NavFilter, NavInit, NavInput, NavParams, Rewindable,
    GRAVITY_M_S2,
};
use crate::localize::{Fix, Gbs};

/// Settings of [`GpsMonitor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorParams {
    /// Innovation gate.
    pub gate: ChiSquareGate,
    /// CUSUM reference, in innovation sigmas (half the shift it is tuned for). Default 0.5.
    pub cusum_k: f64,
    /// In-control run length of each of the 12 one-sided CUSUMs, fixes. Default 1e9 (h = 18.8):
    /// with 12 of them at 10 Hz, one false alarm per ~2000 days if the model held exactly; the
    /// margin is for what it does not model (the autopilot's attitude error during manoeuvres).
    pub cusum_arl0_fixes: f64,
    /// Fraction of the CUSUM threshold above which fixes are held back from fusion. Default 0.8.
    /// Lower values absorb less of a slow fault but feed back under H0: a held filter dead-reckons,
    /// and mis-modelled dead-reckoning error pushes the CUSUM up (at 0.5 with h = 15.7, 3 false
    /// alarms in 12 fault-free flights of the default scenario; at 0.8 with h = 18.8, none).
    pub hold_fraction: f64,
    /// Freeze test.
    pub freeze: FreezeParams,
    /// GPS-vs-RSS test.
    pub rss: RssConsistencyParams,
    /// GPS-velocity step against the IMU (its `latency_s` and `vel_sigma_m_s` are taken from the
    /// filter's parameters).
    pub velocity_step: VelocityStepParams,
    /// The same test on a second reference, the companion's strapdown INS
    /// ([`GpsMonitor::on_reference_imu`]); its `latency_s` and `vel_sigma_m_s` are the filter's.
    pub velocity_step_ins: InsReferenceParams,
    /// The GPS-free forks of the companion's INS ([`super::gps_free_fork`]).
    pub gps_free_fork: ForkParams,
    /// Dropout timeout, s. Default 0.5.
    pub dropout_timeout_s: f64,
    /// Receiver fix period, s. Default 0.1.
    pub gps_period_s: f64,
    /// Tests are armed this long after the first fix (filter convergence), s. Default 10.
    pub warmup_s: f64,
    /// The rewind goes this far before the estimated onset, s. Default 0.5.
    pub rewind_margin_s: f64,
    /// History kept for the rewind, s. Default 30 (above the paper's 16.32 s detection delay).
    pub history_s: f64,
    /// Longest IMU interval that is integrated (split into sub-steps of at most
    /// [`NAV_MAX_STEP_S`]), s. Default 0.5. Longer gaps only move the filter's clock.
    pub imu_max_gap_s: f64,
    /// Which tests run (all by default); for ablations and per-test false-alarm counts.
    pub enabled: EnabledTests,
}

/// When the companion's strapdown INS serves as the velocity-step reference, and how the test on
/// it is set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsReferenceParams {
    /// The test's settings. Default [`VelocityStepParams::ins_reference`].
    pub step: VelocityStepParams,
    /// The INS is a reference only while the larger of its roll and pitch error sigmas is under
    /// this, deg. Default 0.3 (reached after the first turns; its tilt converges from ~0.6 deg
    /// at take-off).
    pub max_tilt_sigma_deg: f64,
    /// ... and while the gusts the air-data test measured ([`crate::detect::air_data::WindStep::gust_sigma_m_s`])
    /// are under this, m/s. Default 0.3: in gusts the INS's drag fusion moves its tilt (5 of 25
    /// fault-free flights of the gusty scenario false-alarmed without this condition, over a 20 s
    /// window). Before that test has measured them (it needs 10 s of steady cruise, so not in
    /// the climb nor on the first leg's first seconds), an INS whose drag model has learnt no
    /// gusts ([`crate::localize::nav::DragParams::gust_sigma_m_s`] still 0; it learns them
    /// within seconds of take-off in `windy_no_fault`) counts as in calm air. Measured with
    /// `rcaapf campaign detection --kinds drift --runs 20 --fault-free-runs 100`: 0.2 m/s drags
    /// caught in 18 of 20 draws (13 when waiting for the air-data test's measure; every draw
    /// with its onset before 63 s was missed), 0 false alarms in 19.8 h on each of seeds 1-3;
    /// taking any learnt gusts under this limit instead false-alarmed in 28 of 100
    /// `windy_no_fault` flights, in the climb.
    pub max_gust_sigma_m_s: f64,
    /// Least error of the specific force over an interval bridged across IMU samples lost on
    /// the link ([`ImuInput::bridged`]), m/s^2; more when the samples around the gap differ
    /// ([`ImuInput::bridge_error`]). Default 0.1: in 400 fault-free flights at 20 % link loss
    /// (`rcaapf campaign detection --kinds drift --runs 20 --fault-free-runs 100 --link-loss
    /// 0.2`) no false alarm at 0.05, 0.1 or 0.3; 0.2 m/s drags caught in 11 of 20 draws at 0.05
    /// and 0.1, 5 at 0.3. The INS test's own intervals carry none.
    pub bridged_sample_sigma_m_s2: f64,
}

impl Default for InsReferenceParams {
    fn default() -> Self {
        Self {
            step: VelocityStepParams::ins_reference(),
            max_tilt_sigma_deg: 0.3,
            max_gust_sigma_m_s: 0.3,
            bridged_sample_sigma_m_s2: 0.1,
        }
    }
}

/// The specific force of `imu` rotated by the strapdown attitude of `ins` with the INS's
/// accelerometer bias removed, plus gravity (NED, m/s^2): the reference of the second velocity-step
/// test, `R_nb (f_b - b_a) + g`. `None` (the test's window is emptied) without an INS attitude,
/// while the INS's tilt sigma is above [`InsReferenceParams::max_tilt_sigma_deg`], or unless the
/// measured gusts (`gust_sigma_m_s`) are under [`InsReferenceParams::max_gust_sigma_m_s`]; not
/// measured yet (`None`), unless the INS's drag model has learnt no gusts.
pub fn ins_reference_accel(
    ins: &NavFilter,
    imu: &ImuInput,
    gust_sigma_m_s: Option<f64>,
    p: &InsReferenceParams,
) -> Option<Vector3<f64>> {
    if !calm_air(ins, gust_sigma_m_s, p.max_gust_sigma_m_s) {
        return None;
    }
    let c = ins.attitude_cov_rad2()?;
    let tilt_sigma_deg = c[(0, 0)].max(c[(1, 1)]).max(0.0).sqrt().to_degrees();
    if !(tilt_sigma_deg < p.max_tilt_sigma_deg) {
        return None;
    }
    let q = ins.attitude()?;
    let a = q * (imu.accel_b_m_s2 - ins.accel_bias_m_s2()) + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    a.iter().all(|v| v.is_finite()).then_some(a)
}

/// Whether the air counts as calm for the INS's GPS-free claims: the gusts the air-data test
/// measured (`gust_sigma_m_s`) under `max_gust_sigma_m_s`, or, until it has measured them (it
/// needs 10 s of steady cruise), an INS whose drag model has learnt no gusts.
pub fn calm_air(ins: &NavFilter, gust_sigma_m_s: Option<f64>, max_gust_sigma_m_s: f64) -> bool {
    let gusts_m_s = gust_sigma_m_s.or(ins
        .params()
        .drag
        .and_then(|d| (d.gust_sigma_m_s == 0.0).then_some(0.0)));
    gusts_m_s.is_some_and(|g| g < max_gust_sigma_m_s)
}

/// A fix's velocity into a velocity-step test (when it runs and the fix has one); below the
/// minimum height its window is emptied instead.
fn step_on_fix(
    test: &mut VelocityStep,
    enabled: bool,
    low: bool,
    t_s: f64,
    vel_ned_m_s: Option<Vector3<f64>>,
) -> Option<Alarm> {
    match vel_ned_m_s.filter(|_| enabled) {
        Some(_) if low => {
            test.clear_window();
            None
        }
        Some(v) => test.update(t_s, v.xy()),
        None => None,
    }
}

/// The longest step [`NavFilter::predict`] integrates, s (it only moves the clock beyond).
pub const NAV_MAX_STEP_S: f64 = 0.1;

/// `imu` split into `n = ceil(dt / NAV_MAX_STEP_S)` equal sub-steps of the same specific force
/// and attitude ending at `imu.t_s` (zero-order hold), when `NAV_MAX_STEP_S < dt <= max_gap_s`
/// (`n` rounded up further if float rounding leaves `dt / n` a few ulps above the limit, as for
/// the 0.1 s + 2e-15 intervals of a 10 Hz log); `imu` itself otherwise.
pub fn imu_substeps(imu: &ImuInput, max_gap_s: f64) -> Vec<ImuInput> {
    substeps(imu, max_gap_s).collect()
}

/// [`imu_substeps`] without the allocation, for [`GpsMonitor::on_imu`].
fn substeps(imu: &ImuInput, max_gap_s: f64) -> impl Iterator<Item = ImuInput> {
    let imu = *imu;
    let dt = imu.dt_s;
    let split = dt > NAV_MAX_STEP_S && dt <= max_gap_s;
    let mut n = 1;
    if split {
        n = (dt / NAV_MAX_STEP_S).ceil().max(1.0) as usize;
        while dt / n as f64 > NAV_MAX_STEP_S {
            n += 1;
        }
    }
    let h = dt / n as f64;
    (0..n).map(move |i| {
        if split {
            ImuInput {
                t_s: imu.t_s - dt + h * (i + 1) as f64,
                dt_s: h,
                ..imu
            }
        } else {
            imu
        }
    })
}

/// Switches for the individual tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnabledTests {
    pub gate: bool,
    pub cusum: bool,
    pub freeze: bool,
    pub rss: bool,
    pub dropout: bool,
    pub velocity_step: bool,
    /// The velocity-step test on the companion's INS ([`GpsMonitor::on_reference_imu`]).
    pub velocity_step_ins: bool,
    /// The fixes against GPS-free forks of the companion's INS ([`super::gps_free_fork`]; run
    /// by the companion, not by the monitor).
    pub gps_free_fork: bool,
}

impl Default for EnabledTests {
    fn default() -> Self {
        Self {
            gate: true,
            cusum: true,
            freeze: true,
            rss: true,
            dropout: true,
            velocity_step: true,
            velocity_step_ins: true,
            gps_free_fork: true,
        }
    }
}

impl EnabledTests {
    /// Only the test of `kind`.
    pub fn only(kind: AlarmKind) -> Self {
        Self {
            gate: kind == AlarmKind::Gate,
            cusum: kind == AlarmKind::Cusum,
            freeze: kind == AlarmKind::Freeze,
            rss: kind == AlarmKind::RssInconsistent,
            dropout: kind == AlarmKind::Dropout,
            velocity_step: kind == AlarmKind::VelocityStep,
            velocity_step_ins: kind == AlarmKind::VelocityStep,
            gps_free_fork: kind == AlarmKind::GpsFreeFork,
        }
    }
}

impl Default for MonitorParams {
    fn default() -> Self {
        Self {
            gate: ChiSquareGate::default(),
            cusum_k: 0.5,
            cusum_arl0_fixes: 1e9,
            hold_fraction: 0.8,
            freeze: FreezeParams::default(),
            rss: RssConsistencyParams::default(),
            velocity_step: VelocityStepParams::default(),
            velocity_step_ins: InsReferenceParams::default(),
            gps_free_fork: ForkParams::default(),
            dropout_timeout_s: 0.5,
            gps_period_s: 0.1,
            warmup_s: 10.0,
            rewind_margin_s: 0.5,
            history_s: 30.0,
            imu_max_gap_s: 0.5,
            enabled: EnabledTests::default(),
        }
    }
}

/// The monitor. `&mut` everywhere: it owns the filter and the tests' memories.
#[derive(Debug, Clone)]
pub struct GpsMonitor {
    params: MonitorParams,
    nav: Rewindable,
    cusum: VectorCusum,
    cusum_h: f64,
    freeze: FreezeTest,
    rss: RssConsistency,
    dropout: DropoutTimeout,
    velocity_step: VelocityStep,
    velocity_step_ins: VelocityStep,
    fired: Vec<AlarmKind>,
    t_first_fix_s: Option<f64>,
    last_fix: Option<GpsFix>,
    post_fix_pos: Option<(Vector3<f64>, f64, f64)>,
    gps_cov_ne_m2: Matrix2<f64>,
    /// The gate's threshold per number of rows ([`GpsMonitor::gate_threshold`]).
    gate_thresholds: Vec<(usize, f64)>,
}

impl GpsMonitor {
    /// A monitor around a new navigation filter.
    pub fn new(params: MonitorParams, nav_params: NavParams, gbs: Vec<Gbs>, init: NavInit) -> Self {
        let gps_var = nav_params.gps_gm_sigma_h_m.powi(2) + nav_params.gps_white_m.powi(2);
        let vs_params = VelocityStepParams {
            latency_s: nav_params.gps_latency_s,
            vel_sigma_m_s: nav_params.gps_vel_sigma_m_s,
            ..params.velocity_step
        };
        let vs_ins_params = VelocityStepParams {
            latency_s: nav_params.gps_latency_s,
            vel_sigma_m_s: nav_params.gps_vel_sigma_m_s,
            ..params.velocity_step_ins.step
        };
        let filter = NavFilter::new(nav_params, gbs, init);
        let cusum_h = cusum_threshold(params.cusum_k, params.cusum_arl0_fixes);
        Self {
            params,
            nav: Rewindable::new(filter, params.history_s, 0.5),
            cusum: VectorCusum::new(6, params.cusum_k, cusum_h),
            cusum_h,
            freeze: FreezeTest::new(params.freeze),
            rss: RssConsistency::new(params.rss),
            dropout: DropoutTimeout::new(params.dropout_timeout_s, params.gps_period_s),
            velocity_step: VelocityStep::new(vs_params),
            velocity_step_ins: VelocityStep::new(vs_ins_params),
            fired: Vec::new(),
            t_first_fix_s: None,
            last_fix: None,
            post_fix_pos: None,
            gps_cov_ne_m2: Matrix2::identity() * gps_var,
            gate_thresholds: Vec::new(),
        }
    }

    /// The navigation filter (position and covariance, GPS-free after the first alarm).
    pub fn nav(&self) -> &NavFilter {
        &self.nav.filter
    }
    /// Whether GPS is still trusted (no alarm yet).
    pub fn gps_trusted(&self) -> bool {
        self.nav.gps_trusted
    }
    /// The GPS-velocity step test (its statistic, for diagnostics).
    pub fn velocity_step(&self) -> &VelocityStep {
        &self.velocity_step
    }
    /// The velocity-step test on the companion's INS (its statistic, for diagnostics).
    pub fn velocity_step_ins(&self) -> &VelocityStep {
        &self.velocity_step_ins
    }
    /// The CUSUM threshold in use (innovation sigmas).
    pub fn cusum_threshold(&self) -> f64 {
        self.cusum_h
    }

    /// The gate's threshold for `dof` rows, computed once per dof (the same value every time:
    /// [`ChiSquareGate::threshold`] is a root search of the chi-square tail).
    fn gate_threshold(&mut self, dof: usize) -> f64 {
        if let Some(&(_, t)) = self.gate_thresholds.iter().find(|(d, _)| *d == dof) {
            return t;
        }
        let t = self.params.gate.threshold(dof);
        self.gate_thresholds.push((dof, t));
        t
    }

    fn armed(&self, t_s: f64) -> bool {
        self.t_first_fix_s
            .is_some_and(|t0| t_s - t0 >= self.params.warmup_s)
    }

    /// Latches alarms (one per kind) and, on the first, distrusts GPS and rewinds the filter.
    fn raise(&mut self, candidates: Vec<Alarm>) -> Vec<Alarm> {
        let mut out = Vec::new();
        for a in candidates {
            if !self.fired.contains(&a.kind) {
                self.fired.push(a.kind);
                out.push(a);
            }
        }
        if self.nav.gps_trusted {
            if let Some(onset) = out.iter().map(|a| a.t_onset_est_s).reduce(f64::min) {
                self.nav
                    .rewind_without_gps(onset - self.params.rewind_margin_s);
            }
        }
        out
    }

    /// An IMU sample (with the attitude it is to be rotated by). Returns a dropout alarm when the
    /// fix has been silent too long.
    ///
    /// A sample whose interval exceeds the filter's step limit ([`NAV_MAX_STEP_S`], as in a log
    /// recorded at 10 Hz, where float time stamps make `dt` 0.1 s plus a few ulps) is split into
    /// equal sub-steps holding the same specific force and attitude (zero-order hold), up to
    /// [`MonitorParams::imu_max_gap_s`]; longer gaps only move the filter's clock.
    pub fn on_imu(&mut self, imu: ImuInput) -> Vec<Alarm> {
        for step in substeps(&imu, self.params.imu_max_gap_s) {
            self.nav.push(NavInput::Imu(step));
        }
        if self.params.enabled.velocity_step {
            let a = imu.q_nb * imu.accel_b_m_s2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            self.velocity_step.on_imu(imu.t_s, imu.dt_s, &a);
        }
        self.poll(imu.t_s)
    }

    /// The IMU sample's specific force on the second velocity-step reference
    /// ([`ins_reference_accel`]), or `None` while there is none: the test's reference and window
    /// are emptied, and it tests nothing until they refill. Without these calls (a log replay)
    /// the second test never runs.
    /// `bridged_sigma_m_s2`: the interval spans samples lost on the link
    /// ([`ImuInput::bridged`]), its specific force guessed with this horizontal error
    /// ([`ImuInput::bridge_error`]; at least [`InsReferenceParams::bridged_sample_sigma_m_s2`]).
    pub fn on_reference_imu(
        &mut self,
        t_s: f64,
        dt_s: f64,
        accel_ned_m_s2: Option<Vector3<f64>>,
        bridged_sigma_m_s2: Option<f64>,
    ) {
        if !self.params.enabled.velocity_step_ins {
            return;
        }
        let p = self.params.velocity_step_ins;
        let sigma = match bridged_sigma_m_s2 {
            Some(s) => s.max(p.bridged_sample_sigma_m_s2),
            None => p.step.accel_sample_sigma_m_s2,
        };
        match accel_ned_m_s2 {
            Some(a) => self
                .velocity_step_ins
                .on_imu_with_sample_sigma(t_s, dt_s, &a, sigma),
            None => self.velocity_step_ins.reset(),
        }
    }

    /// One IMU interval of the companion's strapdown INS `ins` (GPS-aided until the alarm) into
    /// the second velocity-step test: its reference [`ins_reference_accel`] at the gusts last
    /// measured, `bridge` the error of an interval bridged over samples lost on the link
    /// (its horizontal part, [`BridgeError::accel_sigma_h_m_s2`]). Nothing is computed while
    /// that test is off.
    pub fn on_ins_imu(
        &mut self,
        ins: &NavFilter,
        imu: &ImuInput,
        gust_sigma_m_s: Option<f64>,
        bridge: Option<&BridgeError>,
    ) {
        if !self.params.enabled.velocity_step_ins {
            return;
        }
        let reference =
            ins_reference_accel(ins, imu, gust_sigma_m_s, &self.params.velocity_step_ins);
        let bridged_sigma = bridge.map(|e| e.accel_sigma_h_m_s2(&imu.q_nb));
        self.on_reference_imu(imu.t_s, imu.dt_s, reference, bridged_sigma);
    }

    /// A GPS report without a fix (see [`DropoutTimeout::on_report`]).
    pub fn on_gps_report(&mut self) {
        self.dropout.on_report();
    }

    /// Whether the dropout test counts reports without a fix ([`DropoutTimeout::count_reports`]).
    pub fn count_gps_reports(&mut self, on: bool) {
        self.dropout.count_reports(on);
    }

    /// A baro altitude, m up.
    pub fn on_baro(&mut self, t_s: f64, alt_m: f64) {
        self.nav.push(NavInput::Baro { t_s, alt_m });
    }

    /// RSS readings `(gbs id, dBm)`, fused into the filter in dB.
    pub fn on_rss(&mut self, t_s: f64, readings: Vec<(u8, f64)>) {
        self.nav.push(NavInput::Rss { t_s, readings });
    }

    /// An RSS snapshot position fix with covariance, tested against the latest GPS fix.
    pub fn on_rss_fix(&mut self, t_s: f64, fix: &Fix) -> Vec<Alarm> {
        let Some(gps) = self.last_fix else {
            return Vec::new();
        };
        if !self.params.enabled.rss
            || !self.armed(t_s)
            || (t_s - gps.t_s).abs() > 2.0 * self.params.gps_period_s
        {
            return Vec::new();
        }
        let g = Vector2::new(gps.pos_ned_m.x, gps.pos_ned_m.y);
        match self
            .rss
            .update(t_s, g, self.gps_cov_ne_m2, fix.pos_ne_m, fix.cov_ne_m2)
        {
            Some(a) => self.raise(vec![a]),
            None => Vec::new(),
        }
    }

    /// Checks the dropout timeout at `t_s` (also done on every IMU sample). A timeout has no
    /// statistics to warm up: it is armed from the first fix (a monitor restarted when a fix
    /// came back must see the next gap at once).
    pub fn poll(&mut self, t_s: f64) -> Vec<Alarm> {
        if !self.params.enabled.dropout || self.t_first_fix_s.is_none() {
            return Vec::new();
        }
        match self.dropout.poll(t_s) {
            Some(a) => self.raise(vec![a]),
            None => Vec::new(),
        }
    }

    /// A GPS fix: tested against the IMU-propagated prediction, then fused if nothing objects.
    pub fn on_gps(&mut self, fix: GpsFix) -> Vec<Alarm> {
        let t = fix.t_s;
        if !fix.pos_ned_m.iter().all(|v| v.is_finite()) {
            return Vec::new();
        }
        self.dropout.on_fix(t);
        self.t_first_fix_s.get_or_insert(t);
        let innov = self.nav.filter.gps_innovation(&fix);
        let prior_pos = self.nav.filter.pos_ned_m();
        let prior_cov = self.nav.filter.pos_cov_m2();
        let prior_var = 0.5 * (prior_cov[(0, 0)] + prior_cov[(1, 1)]);
        let (disp, disp_var, disp_var_v) = match self.post_fix_pos {
            Some((p, v, vv)) => (
                prior_pos - p,
                (prior_var - v).max(0.0),
                (prior_cov[(2, 2)] - vv).max(0.0),
            ),
            None => (Vector3::zeros(), 0.0, 0.0),
        };
        let mut candidates = Vec::new();
        // The velocity-step test fills its window from the first fix; it raises once armed.
        let low = -self.nav.filter.pos_ned_m().z < self.params.velocity_step.min_height_m;
        let on = self.params.enabled;
        let vs = step_on_fix(
            &mut self.velocity_step,
            on.velocity_step,
            low,
            t,
            fix.vel_ned_m_s,
        );
        let vs_ins = step_on_fix(
            &mut self.velocity_step_ins,
            on.velocity_step_ins,
            low,
            t,
            fix.vel_ned_m_s,
        );
        if self.armed(t) {
            candidates.extend(vs);
            let gate_threshold = self.gate_threshold(innov.nu.len());
            if let Some(a) = ChiSquareGate::test(t, innov.nis, gate_threshold).filter(|_| on.gate) {
                candidates.push(a);
            }
            if let Some(w) = innov.whitened().filter(|_| on.cusum) {
                if let Some(c) = self.cusum.update(t, w.as_slice()) {
                    candidates.push(Alarm {
                        kind: AlarmKind::Cusum,
                        t_detect_s: t,
                        t_onset_est_s: c.t_onset_est_s,
                        statistic: c.statistic,
                        threshold: self.cusum_h,
                    });
                }
            }
            // The vertical only clear of the ground (the velocity-step test's height): contact
            // stops the vertical motion, which the fault-free flights barely sampled.
            let freeze = if low {
                let g = Vector2::new(fix.pos_ned_m.x, fix.pos_ned_m.y);
                self.freeze
                    .update(t, g, Vector2::new(disp.x, disp.y), disp_var)
            } else {
                self.freeze
                    .update_ned(t, fix.pos_ned_m, disp, disp_var, disp_var_v)
            };
            candidates.extend(freeze.filter(|_| on.freeze));
            // Last: on a fix that trips another test too, that test names the fault (a log
            // replay, which has no INS, names it the same).
            candidates.extend(vs_ins);
        }
        let hold = self.cusum.statistic() > self.params.hold_fraction * self.cusum_h;
        let mut alarms = Vec::new();
        if !candidates.is_empty() {
            alarms = self.raise(candidates);
        } else if self.nav.gps_trusted && !hold {
            self.nav.push(NavInput::Gps(fix));
        }
        self.last_fix = Some(fix);
        let f = &self.nav.filter;
        let c = f.pos_cov_m2();
        self.post_fix_pos = Some((f.pos_ned_m(), 0.5 * (c[(0, 0)] + c[(1, 1)]), c[(2, 2)]));
        alarms
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::nav::{DragParams, InsParams};
    use nalgebra::UnitQuaternion;

    /// 20 m up, at rest.
    fn hover_init() -> NavInit {
        NavInit {
            t_s: 0.0,
            pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
            pos_sigma_m: 1.0,
            vel_ned_m_s: Vector3::zeros(),
            vel_sigma_m_s: 0.2,
        }
    }

    fn ins_filter() -> NavFilter {
        ins_filter_with(None)
    }

    fn ins_filter_with(drag: Option<DragParams>) -> NavFilter {
        let params = NavParams {
            ins: Some(InsParams::default()),
            drag,
            ..NavParams::default()
        };
        NavFilter::new(params, Vec::new(), hover_init())
    }

    fn imu(t_s: f64) -> ImuInput {
        ImuInput {
            t_s,
            dt_s: 0.01,
            accel_b_m_s2: Vector3::new(0.3, -0.2, -GRAVITY_M_S2),
            gyro_b_rad_s: Vector3::zeros(),
            q_nb: UnitQuaternion::from_euler_angles(0.05, -0.02, 0.7),
        }
    }

    #[test]
    fn the_ins_is_a_reference_only_in_calm_air_with_its_tilt_converged() {
        let mut f = ins_filter();
        for k in 1..=20 {
            f.predict(&imu(k as f64 * 0.01));
        }
        // The autopilot's attitude has moved; the INS's gyro felt no rotation.
        let s = ImuInput {
            q_nb: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7),
            ..imu(0.21)
        };
        f.predict(&s);
        let loose = InsReferenceParams {
            max_tilt_sigma_deg: 90.0,
            ..InsReferenceParams::default()
        };
        // No gusts measured yet and no drag model to say the air is calm, or gusts above the
        // limit: no reference.
        assert_eq!(ins_reference_accel(&f, &s, None, &loose), None);
        assert_eq!(ins_reference_accel(&f, &s, Some(0.5), &loose), None);
        // With a drag model that has learnt no gusts, the air counts as calm until measured;
        // once it has learnt gusts, it waits for the measure.
        let mut calm = ins_filter_with(Some(DragParams::default()));
        for k in 1..=20 {
            calm.predict(&imu(k as f64 * 0.01));
        }
        calm.predict(&s);
        assert!(ins_reference_accel(&calm, &s, None, &loose).is_some());
        assert!(ins_reference_accel(&calm, &s, Some(0.5), &loose).is_none());
        let mut gusty = calm.clone();
        gusty.set_gusts(0.25);
        assert_eq!(gusty.params().drag.map(|d| d.gust_sigma_m_s), Some(0.25));
        assert_eq!(ins_reference_accel(&gusty, &s, None, &loose), None);
        assert!(ins_reference_accel(&gusty, &s, Some(0.1), &loose).is_some());
        // Calm: the INS's attitude and bias, not the autopilot's attitude.
        let a = ins_reference_accel(&f, &s, Some(0.1), &loose).expect("a reference");
        let q = f.attitude().expect("an INS attitude");
        let expected =
            q * (s.accel_b_m_s2 - f.accel_bias_m_s2()) + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        assert!((a - expected).norm() < 1e-12, "{a} against {expected}");
        assert!(
            (a - (s.q_nb * s.accel_b_m_s2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2))).norm() > 0.01
        );
        // A tilt not yet learnt (its sigma from the start, above 0.3 deg) is no reference.
        let tilt_deg = f.attitude_cov_rad2().unwrap()[(0, 0)].sqrt().to_degrees();
        assert!(tilt_deg > 0.3, "{tilt_deg}");
        assert_eq!(
            ins_reference_accel(&f, &s, Some(0.1), &InsReferenceParams::default()),
            None
        );
    }

    #[test]
    fn the_second_test_runs_only_while_fed_and_enabled() {
        let init = hover_init();
        let mut m = GpsMonitor::new(
            MonitorParams::default(),
            NavParams::default(),
            Vec::new(),
            init,
        );
        // A level hover (the reference sees no acceleration), GPS velocity steps by 1 m/s at 15 s.
        let a = Vector3::zeros();
        let mut fired = None;
        for k in 1..=3000 {
            let t = k as f64 * 0.01;
            m.on_reference_imu(t, 0.01, Some(a), None);
            if k % 10 == 0 {
                let v = if t >= 15.0 { 1.0 } else { 0.0 };
                let d = m.velocity_step_ins.update(t, Vector2::new(v, 0.0));
                if d.is_some() && fired.is_none() {
                    fired = Some(t);
                }
            }
        }
        let t = fired.expect("the step is found");
        assert!((15.0..16.5).contains(&t), "found at {t}");
        // Without a reference (None), nothing is tested.
        m.on_reference_imu(30.01, 0.01, None, None);
        assert_eq!(
            m.velocity_step_ins.update(30.1, Vector2::new(5.0, 0.0)),
            None
        );
        // Switched off, the reference is never fed.
        let mut p = MonitorParams::default();
        p.enabled.velocity_step_ins = false;
        let mut off = GpsMonitor::new(p, NavParams::default(), Vec::new(), init);
        for k in 1..=300 {
            off.on_reference_imu(k as f64 * 0.01, 0.01, Some(a), None);
        }
        assert_eq!(
            off.velocity_step_ins.update(3.0, Vector2::new(1.0, 0.0)),
            None
        );
    }
}
