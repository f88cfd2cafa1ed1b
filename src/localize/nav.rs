//! The navigation filter for GPS-denied flight: an error-state-free EKF on position, velocity and
//! accelerometer bias, driven by IMU specific force rotated by the attitude, and aided by GPS
//! (while it is trusted), the baro, and the RSS readings directly in dB (eq. (4)).
//!
//! State (NED, metres and seconds):
//!
//! | index | state | model |
//! | --- | --- | --- |
//! | 0-2 | position `p` | `p' = v` |
//! | 3-5 | velocity `v` | `v' = R_nb (f_b - b_a) + g` |
//! | 6-8 | accelerometer bias `b_a` (body) | random walk |
//! | 9-11 | GPS position error `e_gps` | first-order Gauss-Markov (receiver's slow error) |
//! | 12 | baro drift | first-order Gauss-Markov |
//! | 13.. | shadowing of each GBS, dB | Gauss-Markov in distance travelled (Gudmundson 1991) |
//! | then 3 | attitude error `dtheta` (NED), rad, only with [`NavParams::ins`] | `dtheta' = -R_nb db_g` |
//! | then 3 | gyro bias `b_g` (body), rad/s, only with [`NavParams::ins`] | random walk |
//! | then 1 | drag coefficient `k`, 1/m, only with [`NavParams::drag`] | random walk |
//! | then 1 | rotor drag `mu`, 1/s, only with [`NavParams::drag`] | random walk |
//! | then 2 | mean wind (north, east), m/s, only with [`NavParams::drag`] | random walk |
//! | then 2 | gust (north, east), m/s, only with [`NavParams::drag`] | first-order Gauss-Markov |
//!
//! Without [`NavParams::ins`] the specific force is rotated by the attitude given with each IMU
//! sample (the autopilot's). With it the filter is a strapdown INS: it integrates the gyro into
//! its own attitude (initialised from the first given attitude), and the attitude error and gyro
//! bias are estimated from the aiding (GPS velocity and position make the tilt observable, since
//! a tilt error `dtheta` turns into an acceleration error `-[f_n]x dtheta`), with the given
//! attitude's heading as a weak compass reference. This matters after GPS loss: an autopilot
//! attitude filter that absorbed the accelerometer bias into its tilt is only right at the
//! heading it learnt it at, and a GPS fault pulls it before it is rejected; an INS with the tilt
//! and both biases separated, restarted from before the onset, dead-reckons on the gyro alone.
//!
//! With [`NavParams::drag`] the accelerometer is also a velocity sensor (multirotor drag fusion,
//! as PX4's `EKF2_DRAG_CTRL`): a multirotor's thrust acts along body z only, so the body-x/y
//! specific force is the air drag, `f_xy = [R^T (-k |u| u - mu s u)]_xy + b_a,xy` with
//! `u = v - w` the air-relative velocity and `s = -f_z / g` the thrust over the hover thrust:
//! the bluff-body drag (quadratic, PX4's `EKF2_BCOEF_*`) and the rotor drag (linear and
//! proportional to thrust, PX4's `EKF2_MCOEF`), which is what reads a low airspeed. The
//! coefficients `k`, `mu` and the wind `w` are states, learnt while GPS aids the filter; after GPS loss the drag bounds the velocity error and, through it, the tilt
//! error (the `g sigma_b t^3 / 6` growth of pure dead reckoning becomes linear in time).
//!
//! Modelling the receiver's slow error and the shadowing as states is what keeps the filter
//! consistent: both are strongly correlated in time, and fusing them as white noise at 10 Hz would
//! make the covariance shrink far below the true error. The GPS fix is compared with the state at
//! its measurement time, `p - latency v` (PX4's `EKF2_GPS_DELAY` handled to first order).
//!
//! [`Rewindable`] keeps a short history so that, once a detector estimates the fault onset, the
//! filter restarts from the last trusted state before it and replays every other sensor since.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use super::rss::{Gbs, LN_10, MIN_DISTANCE_M};
use crate::work::Work;

/// Standard gravity, m/s^2 (NED, down positive).
pub const GRAVITY_M_S2: f64 = 9.80665;

const IP: usize = 0;
const IV: usize = 3;
const IB: usize = 6;
const IG: usize = 9;
const IBARO: usize = 12;
const IS: usize = 13;

/// Most rows of an update whose products are written out ([`NavFilter::innovation`]); nalgebra
/// hands products with all four dimensions above 5 to matrixmultiply, whose sums differ.
const SMALL_ROWS: usize = 5;

/// The baro's measurement row: `z = -p_d + drift`.
const BARO_H: [(usize, f64); 2] = [(IP + 2, -1.0), (IBARO, 1.0)];

/// Spreads of the gust states [`DragParams::auto_gusts`] sets, m/s: not below the first (a
/// smaller excess is the model's noise), not above the second.
const MIN_AUTO_GUST_M_S: f64 = 0.2;
const MAX_AUTO_GUST_M_S: f64 = 3.0;

/// The drag update leaves the attitude and the IMU biases alone ([`DragParams::corrects_attitude`])
/// once its adaptive noise variance exceeds the model's by this factor. Measured: in calm air
/// (the default campaign) it never does, at 1.3, 2 or 4; in 1 m/s gusts 1.3 kept the roll
/// error before the fault at 0.007 rad, 2 at 0.015, 4 at 0.035.
const GUST_NOISE_RATIO: f64 = 1.3;

/// Filter parameters. Defaults match a consumer MEMS IMU, a u-blox M8-class receiver, a MEMS baro
/// and 2 dB LOS shadowing with a 20 m decorrelation distance.
#[derive(Debug, Clone, PartialEq)]
pub struct NavParams {
    /// Acceleration process noise, m/s^2/sqrt(Hz): accelerometer noise plus the effect of attitude
    /// error on the rotated specific force (`g * attitude error`). Default 0.3 (PX4 `EKF2_ACC_NOISE`
    /// is 0.35 m/s^2 per sample at its filter rate).
    pub accel_noise_m_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk, m/s^2/sqrt(s). Default 0.003 (PX4 `EKF2_ACC_B_NOISE`).
    pub accel_bias_rw_m_s2_sqrt_s: f64,
    /// Initial accelerometer bias standard deviation, m/s^2. Default 0.1.
    pub accel_bias_init_m_s2: f64,
    /// GPS slow error, horizontal, m (1 sigma, stationary). Default 1.5.
    pub gps_gm_sigma_h_m: f64,
    /// GPS slow error, vertical, m. Default 2.5.
    pub gps_gm_sigma_v_m: f64,
    /// GPS slow error correlation time, s. Default 30.
    pub gps_gm_tau_s: f64,
    /// GPS white position noise per axis, m. Default 0.3 (PX4 `EKF2_GPS_P_NOISE` is 0.5).
    pub gps_white_m: f64,
    /// GPS velocity noise per axis, m/s. Default 0.1 (PX4 `EKF2_GPS_V_NOISE` is 0.3).
    pub gps_vel_sigma_m_s: f64,
    /// GPS latency, s. Default 0.1 (PX4 `EKF2_GPS_DELAY` is 110 ms).
    pub gps_latency_s: f64,
    /// Baro white noise, m. Default 0.3 (PX4 `EKF2_BARO_NOISE` 3.5 m is for real props wash).
    pub baro_noise_m: f64,
    /// Baro drift, m (stationary 1 sigma). Default 0.5.
    pub baro_drift_m: f64,
    /// Baro drift correlation time, s. Default 120.
    pub baro_drift_tau_s: f64,
    /// Shadowing standard deviation, dB. Default 2.0.
    pub rss_shadow_sigma_db: f64,
    /// White RSS noise on top of the shadowing, dB. Default 0.5.
    pub rss_white_db: f64,
    /// Shadowing decorrelation distance, m (Gudmundson). Default 20; 0 makes it white.
    pub rss_corr_dist_m: f64,
    /// RSS innovation gate, standard deviations; a reading beyond it (an NLOS jump) is not fused.
    /// Default 4.
    pub rss_gate_sd: f64,
    /// LOS/NLOS mixture of the paper's eq. (1), when the environment is known: each reading
    /// is then predicted with the mixture mean, `P_LOS` mean_LOS + (1 - P_LOS)(mean_LOS - L),
    /// and the link's shadowing state takes the mixture variance as its stationary variance:
    /// the LOS/NLOS state of a link is as spatially correlated as its shadowing, so its
    /// excess must not be fused as white noise. `None` (default): every link is taken as LOS,
    /// and NLOS readings must be caught by the gate.
    pub los_mixture: Option<LosMixture>,
    /// Strapdown mode: the filter's own attitude and gyro bias (see the module documentation).
    /// `None` (default): rotate by the attitude given with each IMU sample.
    pub ins: Option<InsParams>,
    /// With [`NavParams::los_mixture`]: weigh each reading's LOS and NLOS modes by their
    /// posterior (moment-matched), the shadowing state modelling the LOS shadowing only; else
    /// (default) predict with the prior mixture and let the shadowing state carry its variance.
    pub rss_los_posterior: bool,
    /// Drag fusion: the body-x/y specific force measures the air-relative velocity (see the
    /// module documentation). `None` (default): off.
    pub drag: Option<DragParams>,
    /// Longest interval between two covariance propagations, s: the state is integrated on
    /// every IMU sample, the covariance once over the samples since its last propagation (their
    /// mean attitude and specific force in the transition, the exact Gauss-Markov decays, the
    /// exact white-acceleration `Q` of the whole interval), and always before a measurement
    /// reads it. EKF2 likewise runs its covariance at 100 Hz on down-sampled IMU data. 0
    /// propagates on every sample. Default 0.1; between two measurements the covariance getters
    /// ([`NavFilter::pos_cov_m2`], ...) read it as of the last propagation.
    pub cov_interval_s: f64,
    /// Baro fusion interval, s: the innovations of the readings in between (each against the
    /// prediction at its time) are averaged and fused once with the variance of their mean
    /// (the baro's noise is white; its drift is a state), right after the next other
    /// measurement once the interval has passed (the covariance is current then), or on its own
    /// after twice the interval. 0 fuses every reading. Default 0.1.
    pub baro_interval_s: f64,
}

/// Drag fusion ([`NavParams::drag`]): the quadratic (bluff-body) drag `a = -k |u| u` of the
/// air-relative velocity `u` (PX4's `EKF2_BCOEF_*` with `k = rho / (2 BCOEF)`) plus the rotor
/// drag `-mu s u` in body x/y at thrust ratio `s` (PX4's `EKF2_MCOEF`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DragParams {
    /// Initial drag coefficient and its standard deviation, 1/m. Default 0.05 +- 0.05 (an F450
    /// with Cd 0.1 N/(m/s)^2 at 1.2 kg is 0.083).
    pub k_init_per_m: f64,
    pub k_sigma_per_m: f64,
    /// Random walk of the coefficient, 1/m/sqrt(s). Default 1e-5.
    pub k_rw_per_m_sqrt_s: f64,
    /// Initial rotor drag coefficient and its standard deviation, 1/s. Default 0.15 +- 0.15
    /// (PX4's `EKF2_MCOEF` default).
    pub mu_init_per_s: f64,
    pub mu_sigma_per_s: f64,
    /// Random walk of the rotor drag, 1/s/sqrt(s). Default 1e-5.
    pub mu_rw_per_s_sqrt_s: f64,
    /// Initial wind standard deviation per horizontal axis, m/s. Default 3.
    pub wind_sigma_m_s: f64,
    /// Wind random walk, m/s/sqrt(s). Default 0.02.
    pub wind_rw_m_s_sqrt_s: f64,
    /// Gusts on top of the mean wind, per horizontal axis: standard deviation (m/s) and time
    /// constant (s) of a first-order Gauss-Markov process. Default 0 (calm: the states stay
    /// at zero) and 4. A gust changes the drag without changing the ground velocity, so in
    /// gusty air it has to be a state of its own; but it also lets the drag pin the velocity
    /// less: measured on the default scenario (calm), 0.5 m/s took the landing from 3.4 m to
    /// 10.9 m off the goal, and in 1 m/s gusts (`windy_no_fault`) neither setting saved the
    /// flight.
    pub gust_sigma_m_s: f64,
    pub gust_tau_s: f64,
    /// Noise of the averaged body-x/y specific force, m/s^2: the accelerometer's noise over the
    /// window plus the model's error (gusts, rotor drag). Default 0.05.
    pub accel_sigma_m_s2: f64,
    /// Averaging window of the specific force, s (one update per window). Default 0.1. A
    /// window that has lasted this long closes when the covariance is current, so the drag
    /// costs no propagation of its own: on the covariance's interval propagation, just before
    /// a GPS fix's or an RSS epoch's update (so a fix is checked against an air-data reading
    /// it has not corrected), or right after any other update (heading reference, velocity,
    /// position); regardless at twice this.
    pub interval_s: f64,
    /// Time constant of the adaptive drag noise (the innovations' mean square, s); 0: fixed
    /// noise. Default 10.
    pub adaptive_tau_s: f64,
    /// Innovation gate, standard deviations (a touchdown's contact force is not drag).
    /// Default 5.
    pub gate_sd: f64,
    /// Whether the drag update always corrects the attitude, the gyro bias and the
    /// accelerometer bias; false (default): only in calm air, and in gusty air (the adaptive
    /// noise above `GUST_NOISE_RATIO` times the model's) a Schmidt update that leaves them to
    /// the INS and its aiding (the drag then corrects velocity, wind and the coefficients). A
    /// gust the model lacks shows up in the drag, and through the correlations the full update
    /// read it as a tilt: 0.07-0.11 rad of roll error under GPS in `windy_no_fault` before the
    /// fault, 0.007 with the gate. In calm air the full update is what brings the default
    /// campaign home: always Schmidt, 95-97.5 % of the draws per fault kind reached the goal
    /// against 100 %.
    pub corrects_attitude: bool,
    /// Whether gusty air (the adaptive noise as for `corrects_attitude`) switches the gust
    /// states on, with the spread the innovations' excess gives (`sigma_g^2 = excess /
    /// |dh/du_xy|^2`, raised when it grows). Default true; calm air never does.
    pub auto_gusts: bool,
}

impl Default for DragParams {
    fn default() -> Self {
        Self {
            k_init_per_m: 0.05,
            k_sigma_per_m: 0.05,
            k_rw_per_m_sqrt_s: 1e-5,
            mu_init_per_s: 0.15,
            mu_sigma_per_s: 0.15,
            mu_rw_per_s_sqrt_s: 1e-5,
            wind_sigma_m_s: 3.0,
            wind_rw_m_s_sqrt_s: 0.02,
            gust_sigma_m_s: 0.0,
            gust_tau_s: 4.0,
            accel_sigma_m_s2: 0.05,
            interval_s: 0.1,
            adaptive_tau_s: 10.0,
            gate_sd: 5.0,
            corrects_attitude: false,
            auto_gusts: true,
        }
    }
}

/// The strapdown part of the filter ([`NavParams::ins`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsParams {
    /// Gyro angle random walk, rad/s/sqrt(Hz): the IMU's datasheet figure. Default 1.5e-4 (the
    /// SITL's 0.003 rad/s per sample at 500 Hz is 1.3e-4).
    pub gyro_noise_rad_s_sqrt_hz: f64,
    /// Gyro bias random walk, rad/s/sqrt(s). Default 2e-5 (the SITL's).
    pub gyro_bias_rw_rad_s_sqrt_s: f64,
    /// Initial gyro bias standard deviation, rad/s. Default 0.003.
    pub gyro_bias_init_rad_s: f64,
    /// Initial tilt and heading standard deviations of the given attitude, rad. Default 2 deg
    /// and 5 deg.
    pub tilt_init_rad: f64,
    pub yaw_init_rad: f64,
    /// Noise of the given attitude's heading as a reference, rad. Default 3 deg.
    pub yaw_ref_sigma_rad: f64,
    /// Interval between heading-reference updates, s (the reference is itself filtered, so it is
    /// not fused at the IMU rate). Default 0.5.
    pub yaw_ref_interval_s: f64,
}

impl Default for InsParams {
    fn default() -> Self {
        Self {
            gyro_noise_rad_s_sqrt_hz: 1.5e-4,
            gyro_bias_rw_rad_s_sqrt_s: 2e-5,
            gyro_bias_init_rad_s: 0.003,
            tilt_init_rad: 2f64.to_radians(),
            yaw_init_rad: 5f64.to_radians(),
            yaw_ref_sigma_rad: 3f64.to_radians(),
            yaw_ref_interval_s: 0.5,
        }
    }
}

/// The environment's LOS model (eq. (1)) and NLOS excess loss, as the radio planner knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LosMixture {
    /// Constants a, b of eq. (1) (elevation in degrees). Urban: 9.61, 0.16.
    pub a: f64,
    pub b: f64,
    /// Extra NLOS attenuation (dB). Default 10.
    pub nlos_extra_db: f64,
    /// NLOS shadowing (dB, 1 sigma). Default 4.
    pub sigma_nlos_db: f64,
}

impl Default for LosMixture {
    fn default() -> Self {
        Self {
            a: 9.61,
            b: 0.16,
            nlos_extra_db: 10.0,
            sigma_nlos_db: 4.0,
        }
    }
}

impl Default for NavParams {
    fn default() -> Self {
        Self {
            accel_noise_m_s2_sqrt_hz: 0.3,
            accel_bias_rw_m_s2_sqrt_s: 0.003,
            accel_bias_init_m_s2: 0.1,
            gps_gm_sigma_h_m: 1.5,
            gps_gm_sigma_v_m: 2.5,
            gps_gm_tau_s: 30.0,
            gps_white_m: 0.3,
            gps_vel_sigma_m_s: 0.1,
            gps_latency_s: 0.1,
            baro_noise_m: 0.3,
            baro_drift_m: 0.5,
            baro_drift_tau_s: 120.0,
            rss_shadow_sigma_db: 2.0,
            rss_white_db: 0.5,
            rss_corr_dist_m: 20.0,
            rss_gate_sd: 4.0,
            los_mixture: None,
            ins: None,
            rss_los_posterior: false,
            drag: None,
            cov_interval_s: 0.1,
            baro_interval_s: 0.1,
        }
    }
}

/// One IMU sample with the attitude to rotate it by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    /// Sample time, s.
    pub t_s: f64,
    /// Time since the previous sample, s.
    pub dt_s: f64,
    /// Specific force, body FRD, m/s^2 (`-g` along z at rest).
    pub accel_b_m_s2: Vector3<f64>,
    /// Angular rate, body FRD, rad/s (used by the strapdown mode, [`NavParams::ins`]).
    pub gyro_b_rad_s: Vector3<f64>,
    /// Body-to-NED attitude at the sample (the autopilot's): rotates the specific force, or in
    /// the strapdown mode initialises the attitude and gives the heading reference.
    pub q_nb: UnitQuaternion<f64>,
}

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Arrival time, s.
    pub t_s: f64,
    /// Position, NED m.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, NED m/s, when the receiver reports it.
    pub vel_ned_m_s: Option<Vector3<f64>>,
}

/// An innovation: measurement minus prediction, with its covariance and what is needed to fuse it.
#[derive(Debug, Clone, PartialEq)]
pub struct Innovation {
    /// `z - h(x)`.
    pub nu: DVector<f64>,
    /// `H P H^T + R`. The fusion and [`Innovation::whitened`] use its Cholesky factor as it
    /// was computed with the innovation, not this field.
    pub s: DMatrix<f64>,
    /// Normalised innovation squared `nu^T S^-1 nu` (chi-square with `nu.len()` dof under H0).
    pub nis: f64,
    h: DMatrix<f64>,
    r: DMatrix<f64>,
    /// The Cholesky factor of `s` in its lower triangle (the strict upper one is garbage), or
    /// `None` when `s` is not positive definite: factored once, for the NIS, the fusion and
    /// the whitening.
    l: Option<DMatrix<f64>>,
    /// `H P` at the state it was computed from (`m x n`): the transpose of the `P H^T` the gain
    /// needs, to the bit, since `P` is kept exactly symmetric (see [`NavFilter::symmetrise`]).
    hp: DMatrix<f64>,
}

/// A scalar innovation (one measurement row): `z - h(x)`, `H P H^T + R` and `nu^2 / s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarInnovation {
    /// `z - h(x)`.
    pub nu: f64,
    /// `H P H^T + R`.
    pub s: f64,
    /// Normalised innovation squared (chi-square with 1 dof under H0; infinite when `s` is not
    /// positive).
    pub nis: f64,
}

impl Innovation {
    /// The innovation whitened by the Cholesky factor of `S` (standard normal under H0), or `None`
    /// when `S` is not positive definite.
    pub fn whitened(&self) -> Option<DVector<f64>> {
        // Only the lower triangle is read (as of the zeroed factor `Cholesky::l` it replaces).
        self.l.as_ref()?.solve_lower_triangular(&self.nu)
    }
}

/// The EKF. See the module documentation for the state.
#[derive(Debug, Clone, PartialEq)]
pub struct NavFilter {
    params: NavParams,
    gbs: Vec<Gbs>,
    x: DVector<f64>,
    p: DMatrix<f64>,
    t_s: f64,
    last_accel_ned_m_s2: Vector3<f64>,
    /// The acceleration averaged over the GPS latency (first-order, time constant
    /// `gps_latency_s`): `v - latency a_avg` is the velocity a latency ago.
    accel_avg_ned_m_s2: Vector3<f64>,
    /// Strapdown attitude (body to NED), once initialised.
    q_nb: Option<UnitQuaternion<f64>>,
    /// Time of the last heading-reference update, s.
    last_yaw_ref_s: f64,
    /// Stationary variance of each link's shadowing state, dB^2 (the LOS shadowing, or the
    /// LOS/NLOS mixture's variance at the last reading's elevation).
    shadow_var_db2: Vec<f64>,
    /// Probability that each link is LOS, tracked over time in the posterior mode
    /// ([`NavParams::rss_los_posterior`]): a two-state Markov chain that forgets towards eq. (1)
    /// over the shadowing's decorrelation distance (NaN: not yet read).
    los_prob: Vec<f64>,
    /// Drag fusion: the specific force summed over the current window (body, m/s^2 * s) and
    /// the window's length, s.
    drag_sum_b: Vector3<f64>,
    drag_window_s: f64,
    /// The attitude (body to NED) of the last prediction, for the drag window that closes
    /// after it.
    drag_r_nb: Matrix3<f64>,
    /// Whether the vehicle flies ([`NavFilter::set_airborne`]): on the ground the contact
    /// forces, not the drag, hold it against the wind, and the drag is not fused.
    airborne: bool,
    /// Whether the wind has been initialised from a drag reading ([`NavFilter::init_wind`]).
    wind_initialised: bool,
    /// Mean square of the drag innovations per row, m^2/s^4 ([`DragParams::adaptive_tau_s`]).
    drag_nu2: [f64; 2],
    /// The air velocity each recent drag window read on its own (window middle time, NED m/s).
    airspeeds: VecDeque<(f64, Vector3<f64>)>,
    /// The covariance propagation owed ([`NavParams::cov_interval_s`]).
    pending: PendingCov,
    /// Baro innovations awaiting fusion (sum, count) and the time of the last baro fusion
    /// ([`NavParams::baro_interval_s`]).
    baro_nu_sum_m: f64,
    baro_n: u32,
    last_baro_fuse_s: f64,
    /// Work buffers, so that the 100 Hz prediction and the scalar updates do not allocate.
    scratch: Work<Scratch>,
}

/// The IMU samples integrated into the state since the covariance's last propagation
/// ([`NavParams::cov_interval_s`]): their count, total time, the attitude and NED specific
/// force integrated over it, the distance flown (the shadowing's decorrelation), and the last
/// sample's attitude and force (one pending sample propagates exactly as it always did).
#[derive(Debug, Clone, Default, PartialEq)]
struct PendingCov {
    n: u32,
    dt_s: f64,
    r_nb_dt_s: Matrix3<f64>,
    f_ned_dt_m_s: Vector3<f64>,
    dist_m: f64,
    last_r_nb: Matrix3<f64>,
    last_f_ned_m_s2: Vector3<f64>,
}

/// Work buffers of [`NavFilter`] (in a [`Work`]: not part of its state; a checkpoint of
/// [`Rewindable`] carries none).
#[derive(Debug, Default)]
struct Scratch {
    /// The transition's diagonal, off-diagonal entries (row, column, value) and the entries of
    /// `Q`, of [`NavFilter::predict`].
    fd: Vec<f64>,
    fo: Vec<(usize, usize, f64)>,
    qv: Vec<(usize, usize, f64)>,
    /// `(F P)^T` and `F P`, of [`propagate`].
    fp: DMatrix<f64>,
    fa: DMatrix<f64>,
    /// `H P` and the gain of a scalar update ([`NavFilter::fuse_scalar`]), and which states
    /// a Schmidt update corrects.
    hp: Vec<f64>,
    k: Vec<f64>,
    corrected: Vec<bool>,
    /// The corrected states' indices, of [`update_symmetric`].
    corrected_idx: Vec<usize>,
    /// A drag row's non-zero entries (state, value), of [`NavFilter::fuse_drag`].
    drag_nz: Vec<(usize, f64)>,
    /// `K^T` (m x n, column-major), `K S` (n x m, row-major) and `K (H P)` (n x n) of a
    /// Schmidt update with several rows ([`NavFilter::fuse_rows`]).
    kt: Vec<f64>,
    ks: Vec<f64>,
    khp: Vec<f64>,
    /// `W = L^-1 (H P)` (m x n, column-major) and `L^-1 nu` of an optimal update with several
    /// rows ([`NavFilter::fuse_rows_optimal`]).
    w: Vec<f64>,
    z: Vec<f64>,
}

/// Variance of the eq. (1) LOS/NLOS mixture about its mean, dB^2:
/// `P sl^2 + (1 - P)(sn^2 + L^2) - ((1 - P) L)^2`.
fn mixture_var_db2(p_los: f64, sigma_los_db: f64, m: &LosMixture) -> f64 {
    let (sl, sn, l) = (sigma_los_db, m.sigma_nlos_db, m.nlos_extra_db);
    p_los * sl * sl + (1.0 - p_los) * (sn * sn + l * l) - ((1.0 - p_los) * l).powi(2)
}

/// `P <- F P F^T` for a transition `F` given by its diagonal `fd` and off-diagonal entries `fo`
/// (row, column, value): `O(n (n + nnz))` instead of the dense `O(n^3)` (the INS transition has
/// some 60 entries off the diagonal in a 28-state filter). `fp` and `fa` are work buffers.
///
/// Every entry is the first version's sum, term for term (scaled by the diagonal, then the
/// entries of `fo` in order), so the same bits; the work is arranged as contiguous column
/// operations: `G = (F P)^T = P F^T` column by column, which reads the rows of `P` as its columns
/// (`P` is exactly symmetric, see [`NavFilter::symmetrise`]), then `B = (F P) F^T` column by
/// column from `F P = G^T`. (The first version's row pass on `F P` ran at the latency of one
/// add per entry, each on the result of the last.)
fn propagate(
    p: &mut DMatrix<f64>,
    fp: &mut DMatrix<f64>,
    fa: &mut DMatrix<f64>,
    fd: &[f64],
    fo: &[(usize, usize, f64)],
) {
    let n = p.nrows();
    // G = (F P)^T: G[:, i] = fd_i P[i, :] + sum v P[j, :], the rows of P read as columns.
    if fp.shape() == p.shape() {
        fp.copy_from(p);
    } else {
        *fp = p.clone();
    }
    apply_transition_columns(fp, p.as_slice(), fd, fo);
    // B = A F^T with A = F P = G^T, into p: B[:, i] = fd_i A[:, i] + sum v A[:, j], from A's
    // columns (contiguous) in a second buffer.
    if fa.shape() != p.shape() {
        *fa = DMatrix::zeros(n, n);
    }
    fp.transpose_to(fa);
    p.copy_from(fa);
    apply_transition_columns(p, fa.as_slice(), fd, fo);
}

/// One pass of [`propagate`]: `dst` holds a copy of the column-major `src`; its column `i`
/// becomes `fd_i src[:, i] + sum over (i, j, v) of v src[:, j]`.
fn apply_transition_columns(
    dst: &mut DMatrix<f64>,
    src: &[f64],
    fd: &[f64],
    fo: &[(usize, usize, f64)],
) {
    let n = dst.nrows();
    for (i, d) in fd.iter().enumerate() {
        if *d != 1.0 {
            dst.column_mut(i).scale_mut(*d);
        }
    }
    let b = dst.as_mut_slice();
    for &(i, j, v) in fo {
        let (bi, aj) = (&mut b[i * n..(i + 1) * n], &src[j * n..(j + 1) * n]);
        for (x, y) in bi.iter_mut().zip(aj) {
            *x += v * y;
        }
    }
}

/// Writes `P <- entry(P)` over the column-major `n x n` slice `ps` of a symmetric `P`, each
/// off-diagonal pair set to the mean of its two updated entries (so `P` stays exactly
/// symmetric); with `all` false only the rows and columns of `corrected` states.
///
/// `mixed(p, c, o)` is the entry of a pair of a corrected state `c` and another `o`: with a
/// Schmidt gain (`K`'s row `o` zero) both of its entries reduce to the same `p - K_c (H P)_o`
/// (the other terms are exact zeros), so it is evaluated once and written to both.
fn update_symmetric(
    ps: &mut [f64],
    n: usize,
    all: bool,
    corrected: &[bool],
    cs: &mut Vec<usize>,
    entry: impl Fn(f64, usize, usize) -> f64,
    mixed: impl Fn(f64, usize, usize) -> f64,
) {
    let pair = |ps: &mut [f64], i: usize, j: usize| {
        let (ij, ji) = (j * n + i, i * n + j);
        let mean = 0.5 * (entry(ps[ij], i, j) + entry(ps[ji], j, i));
        ps[ij] = mean;
        ps[ji] = mean;
    };
    // With `all` false, only the pairs with a corrected state: all of a corrected column, the
    // corrected rows of the others (each entry depends on its own old value only, so the order
    // of the pairs does not change a bit).
    cs.clear();
    if !all {
        cs.extend((0..n).filter(|&i| corrected[i]));
    }
    let one = |ps: &mut [f64], c: usize, o: usize| {
        let (co, oc) = (o * n + c, c * n + o);
        let v = mixed(ps[co], c, o);
        ps[co] = v;
        ps[oc] = v;
    };
    for j in 0..n {
        if all {
            for i in 0..j {
                pair(ps, i, j);
            }
        } else if corrected[j] {
            for i in 0..j {
                if corrected[i] {
                    pair(ps, i, j);
                } else {
                    one(ps, j, i);
                }
            }
        } else {
            for &i in cs.iter().take_while(|&&i| i < j) {
                one(ps, i, j);
            }
            continue;
        }
        let jj = j * n + j;
        ps[jj] = entry(ps[jj], j, j);
    }
}

/// `v[i..i + 3]`, copied entry by entry (nalgebra's `into_owned` of a view goes through its
/// iterator allocator, which is not always inlined: ~170 instructions a call).
#[inline]
fn vec3_at(v: &DVector<f64>, i: usize) -> Vector3<f64> {
    let v = &v.as_slice()[i..i + 3];
    Vector3::new(v[0], v[1], v[2])
}

/// The 3 x 3 diagonal block of `p` from `(i, i)`, copied entry by entry (see [`vec3_at`]).
#[inline]
fn mat3_at(p: &DMatrix<f64>, i: usize) -> Matrix3<f64> {
    let (n, ps) = (p.nrows(), p.as_slice());
    let col = |c: usize| &ps[(i + c) * n + i..(i + c) * n + i + 3];
    let (c0, c1, c2) = (col(0), col(1), col(2));
    // Matrix3::new takes the entries row by row.
    Matrix3::new(
        c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2],
    )
}

/// `[v]x`, the cross-product matrix.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// Initial state of [`NavFilter::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavInit {
    /// Time, s.
    pub t_s: f64,
    /// Position, NED m, and its standard deviation per axis.
    pub pos_ned_m: Vector3<f64>,
    pub pos_sigma_m: f64,
    /// Velocity, NED m/s, and its standard deviation per axis.
    pub vel_ned_m_s: Vector3<f64>,
    pub vel_sigma_m_s: f64,
}

impl NavFilter {
    /// A filter at `init`, with shadowing states for the given GBSs (the order of `gbs` is the
    /// order of the shadowing states; RSS readings name their GBS by id).
    pub fn new(params: NavParams, gbs: Vec<Gbs>, init: NavInit) -> Self {
        let n = IS
            + gbs.len()
            + if params.ins.is_some() { 6 } else { 0 }
            + if params.drag.is_some() { 6 } else { 0 };
        let mut x = DVector::zeros(n);
        x.fixed_rows_mut::<3>(IP).copy_from(&init.pos_ned_m);
        x.fixed_rows_mut::<3>(IV).copy_from(&init.vel_ned_m_s);
        let mut p = DMatrix::zeros(n, n);
        let set = |p: &mut DMatrix<f64>, i: usize, var: f64| p[(i, i)] = var;
        for k in 0..3 {
            set(&mut p, IP + k, init.pos_sigma_m.powi(2));
            set(&mut p, IV + k, init.vel_sigma_m_s.powi(2));
            set(&mut p, IB + k, params.accel_bias_init_m_s2.powi(2));
        }
        set(&mut p, IG, params.gps_gm_sigma_h_m.powi(2));
        set(&mut p, IG + 1, params.gps_gm_sigma_h_m.powi(2));
        set(&mut p, IG + 2, params.gps_gm_sigma_v_m.powi(2));
        set(&mut p, IBARO, params.baro_drift_m.powi(2));
        // Before the first reading the elevation is unknown: the mixture at P_LOS = 1/2.
        let shadow_var0 = match params.los_mixture {
            Some(m) if !params.rss_los_posterior => {
                mixture_var_db2(0.5, params.rss_shadow_sigma_db, &m)
            }
            _ => params.rss_shadow_sigma_db.powi(2),
        };
        for k in 0..gbs.len() {
            set(&mut p, IS + k, shadow_var0);
        }
        let shadow_var_db2 = vec![shadow_var0; gbs.len()];
        let n_gbs = gbs.len();
        if let Some(ins) = params.ins {
            let ia = IS + gbs.len();
            set(&mut p, ia, ins.tilt_init_rad.powi(2));
            set(&mut p, ia + 1, ins.tilt_init_rad.powi(2));
            set(&mut p, ia + 2, ins.yaw_init_rad.powi(2));
            for k in 0..3 {
                set(&mut p, ia + 3 + k, ins.gyro_bias_init_rad_s.powi(2));
            }
        }
        if let Some(d) = params.drag {
            let id = n - 6;
            x[id] = d.k_init_per_m;
            x[id + 1] = d.mu_init_per_s;
            set(&mut p, id, d.k_sigma_per_m.powi(2));
            set(&mut p, id + 1, d.mu_sigma_per_s.powi(2));
            set(&mut p, id + 2, d.wind_sigma_m_s.powi(2));
            set(&mut p, id + 3, d.wind_sigma_m_s.powi(2));
            set(&mut p, id + 4, d.gust_sigma_m_s.powi(2));
            set(&mut p, id + 5, d.gust_sigma_m_s.powi(2));
        }
        Self {
            params,
            gbs,
            x,
            p,
            t_s: init.t_s,
            last_accel_ned_m_s2: Vector3::zeros(),
            accel_avg_ned_m_s2: Vector3::zeros(),
            q_nb: None,
            last_yaw_ref_s: f64::NEG_INFINITY,
            shadow_var_db2,
            los_prob: vec![f64::NAN; n_gbs],
            drag_sum_b: Vector3::zeros(),
            drag_window_s: 0.0,
            drag_r_nb: Matrix3::identity(),
            airborne: false,
            wind_initialised: false,
            airspeeds: VecDeque::new(),
            drag_nu2: [0.0; 2],
            pending: PendingCov::default(),
            baro_nu_sum_m: 0.0,
            baro_n: 0,
            last_baro_fuse_s: f64::NEG_INFINITY,
            scratch: Work::default(),
        }
    }

    /// Initialises the mean wind from one drag reading by inverting the drag model for the
    /// air velocity (the vertical air velocity taken as the vertical velocity: no vertical
    /// wind), at the first airborne window. An EKF update from the prior (wind 0 +- 3 m/s) would
    /// linearise the quadratic drag at zero airspeed, where it has no slope, and overshoot: in a
    /// 3.6 m/s wind its first step put the wind at 10 m/s and halved the drag coefficient.
    fn init_wind(&mut self, f_mean_b: &Vector3<f64>, r_nb: &Matrix3<f64>, s: f64) {
        let (Some(id), Some(d)) = (self.idrag(), self.params.drag) else {
            return;
        };
        let Some(u_ned) = self.invert_drag(f_mean_b, r_nb, s) else {
            return;
        };
        let w = self.vel_ned_m_s() - u_ned;
        if !(w.x.is_finite() && w.y.is_finite()) {
            return;
        }
        let a = u_ned.xy().norm();
        // What one reading leaves: the speed's share of the coefficients' uncertainty.
        let var = (0.2 * a).max(0.5).min(d.wind_sigma_m_s).powi(2);
        self.reset_state(id + 2, w.x, var);
        self.reset_state(id + 3, w.y, var);
        self.wind_initialised = true;
    }

    /// The air velocity (NED, m/s) one drag reading gives on its own, by inverting the drag
    /// model with the current coefficients, accelerometer bias and attitude: `|f| = (k |u| + mu
    /// s) |u_xy|` is increasing in `|u_xy|` (bisection), the vertical air velocity taken as the
    /// vertical velocity (no vertical wind). `None` without drag fusion or when degenerate.
    fn invert_drag(
        &self,
        f_mean_b: &Vector3<f64>,
        r_nb: &Matrix3<f64>,
        s: f64,
    ) -> Option<Vector3<f64>> {
        let id = self.idrag()?;
        let k = self.x[id].max(0.0);
        let mu = self.x[id + 1].max(0.0);
        let ba = self.accel_bias_m_s2();
        let f_xy = nalgebra::Vector2::new(f_mean_b.x - ba.x, f_mean_b.y - ba.y);
        let v = self.vel_ned_m_s();
        let force = |a: f64| (k * (a * a + v.z * v.z).sqrt() + mu * s) * a;
        let target = f_xy.norm();
        let (mut lo, mut hi) = (0.0, 1.0);
        while force(hi) < target && hi < 64.0 {
            hi *= 2.0;
        }
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if force(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let a = 0.5 * (lo + hi);
        let c = k * (a * a + v.z * v.z).sqrt() + mu * s;
        if !(c > 1e-9) || !a.is_finite() {
            return None;
        }
        let (ux, uy) = (-f_xy.x / c, -f_xy.y / c);
        // The body-z air velocity that makes the NED vertical one v_z.
        let r22 = r_nb[(2, 2)];
        let uz = if r22.abs() > 0.5 {
            (v.z - r_nb[(2, 0)] * ux - r_nb[(2, 1)] * uy) / r22
        } else {
            0.0
        };
        let u = r_nb * Vector3::new(ux, uy, uz);
        u.iter().all(|c| c.is_finite()).then_some(u)
    }

    /// The air velocity (NED, m/s) the drag read on its own in the window whose middle is
    /// nearest `t_s` (within 0.15 s; the last eight windows are kept), for an air-data check of GPS
    /// ([`crate::detect::air_data`]). `None` without drag fusion, on the ground, or when no
    /// window is that close.
    pub fn drag_airspeed_at(&self, t_s: f64) -> Option<Vector3<f64>> {
        self.airspeeds
            .iter()
            .filter(|(t, _)| (t - t_s).abs() <= 0.15)
            .min_by(|a, b| (a.0 - t_s).abs().total_cmp(&(b.0 - t_s).abs()))
            .map(|(_, u)| *u)
    }

    /// Tells the filter whether the vehicle flies (e.g. MAVLink's landed state): the drag is
    /// fused only in the air ([`NavParams::drag`]). Default false.
    pub fn set_airborne(&mut self, airborne: bool) {
        if !airborne {
            self.drag_sum_b = Vector3::zeros();
            self.drag_window_s = 0.0;
            self.airspeeds.clear();
        }
        self.airborne = airborne;
    }

    /// Index of the drag states (coefficient, rotor drag, mean wind north and east, gust north
    /// and east), with drag fusion.
    fn idrag(&self) -> Option<usize> {
        self.params.drag.map(|_| self.x.len() - 6)
    }

    /// The wind the drag is taken against: the mean plus the gust (NED, m/s, no vertical part).
    fn wind_of(&self, id: usize) -> Vector3<f64> {
        Vector3::new(
            self.x[id + 2] + self.x[id + 4],
            self.x[id + 3] + self.x[id + 5],
            0.0,
        )
    }

    /// Resets the horizontal position to `pos_ne_m` with standard deviation `sigma_m`,
    /// uncorrelated with the rest (a trusted source after a long outage, as EKF2's reset to GPS).
    pub fn reset_horizontal_position(&mut self, pos_ne_m: &nalgebra::Vector2<f64>, sigma_m: f64) {
        if !(pos_ne_m.iter().all(|v| v.is_finite()) && sigma_m.is_finite()) {
            return;
        }
        self.reset_state(IP, pos_ne_m.x, sigma_m * sigma_m);
        self.reset_state(IP + 1, pos_ne_m.y, sigma_m * sigma_m);
    }

    /// Restarts the drag coefficient's estimate at `k_per_m` with relative standard deviation
    /// `rel_sigma` (e.g. from the vehicle's stated ballistic coefficient), uncorrelated with the
    /// other states. No-op without drag fusion or for a non-positive `k_per_m`.
    pub fn set_drag_coefficient(&mut self, k_per_m: f64, rel_sigma: f64) {
        if let Some(id) = self.idrag() {
            self.restart_state(id, k_per_m, rel_sigma);
        }
    }

    /// Restarts the rotor drag's estimate at `mu_per_s` (e.g. from the vehicle's `EKF2_MCOEF`)
    /// with relative standard deviation `rel_sigma`, as [`NavFilter::set_drag_coefficient`].
    pub fn set_rotor_drag(&mut self, mu_per_s: f64, rel_sigma: f64) {
        if let Some(id) = self.idrag() {
            self.restart_state(id + 1, mu_per_s, rel_sigma);
        }
    }

    fn restart_state(&mut self, i: usize, value: f64, rel_sigma: f64) {
        if !(value.is_finite() && value > 0.0 && rel_sigma.is_finite()) {
            return;
        }
        self.reset_state(i, value, (value * rel_sigma.abs()).powi(2));
    }

    /// Sets state `i` to `value` with variance `var`, uncorrelated with the others (`P` stays
    /// exactly symmetric).
    fn reset_state(&mut self, i: usize, value: f64, var: f64) {
        self.propagate_cov();
        let h0 = self.baro_prediction_m();
        self.x[i] = value;
        self.rebase_kept_baro(h0);
        self.p.row_mut(i).fill(0.0);
        self.p.column_mut(i).fill(0.0);
        self.p[(i, i)] = var;
    }

    /// Raises the gust states' standard deviation per axis to `sigma_m_s` (at most
    /// `MAX_AUTO_GUST_M_S`): their Gauss-Markov process from here on, and their variance
    /// inflated by the difference (the estimates and their correlations kept). With drag
    /// fusion and a finite sigma above the current one, else a no-op.
    pub fn set_gusts(&mut self, sigma_m_s: f64) {
        let (Some(id), Some(d)) = (self.idrag(), self.params.drag) else {
            return;
        };
        let sigma = sigma_m_s.min(MAX_AUTO_GUST_M_S);
        if !(sigma.is_finite() && sigma > d.gust_sigma_m_s) {
            return;
        }
        self.propagate_cov();
        let extra = sigma * sigma - d.gust_sigma_m_s * d.gust_sigma_m_s;
        for g in [id + 4, id + 5] {
            self.p[(g, g)] += extra;
        }
        if let Some(d) = self.params.drag.as_mut() {
            d.gust_sigma_m_s = sigma;
        }
    }

    /// The rotor drag coefficient `mu` (1/s), with drag fusion.
    pub fn rotor_drag_per_s(&self) -> Option<f64> {
        self.idrag().map(|id| self.x[id + 1])
    }

    /// The drag coefficient `k` (1/m) and the wind (NED, m/s, no vertical part), with drag
    /// fusion ([`NavParams::drag`]).
    pub fn drag_k_and_wind(&self) -> Option<(f64, Vector3<f64>)> {
        let id = self.idrag()?;
        Some((self.x[id], self.wind_of(id)))
    }

    /// Index of the attitude-error states, in the strapdown mode.
    fn ia(&self) -> Option<usize> {
        self.params.ins.map(|_| IS + self.gbs.len())
    }

    /// The strapdown attitude (body to NED), in the strapdown mode once initialised.
    pub fn attitude(&self) -> Option<UnitQuaternion<f64>> {
        self.q_nb
    }

    /// Gyro bias estimate, body rad/s, in the strapdown mode.
    pub fn gyro_bias_rad_s(&self) -> Option<Vector3<f64>> {
        self.ia().map(|ia| vec3_at(&self.x, ia + 3))
    }

    /// Gyro bias covariance (body, (rad/s)^2), in the strapdown mode.
    pub fn gyro_bias_cov(&self) -> Option<Matrix3<f64>> {
        self.ia().map(|ia| mat3_at(&self.p, ia + 3))
    }

    /// Attitude error covariance (NED, rad^2), in the strapdown mode.
    pub fn attitude_cov_rad2(&self) -> Option<Matrix3<f64>> {
        self.ia().map(|ia| mat3_at(&self.p, ia))
    }

    /// Time of the state, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }
    /// Position estimate, NED m.
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        vec3_at(&self.x, IP)
    }
    /// Velocity estimate, NED m/s.
    pub fn vel_ned_m_s(&self) -> Vector3<f64> {
        vec3_at(&self.x, IV)
    }
    /// Accelerometer bias estimate, body m/s^2.
    pub fn accel_bias_m_s2(&self) -> Vector3<f64> {
        vec3_at(&self.x, IB)
    }
    /// Position covariance, m^2.
    pub fn pos_cov_m2(&self) -> Matrix3<f64> {
        mat3_at(&self.p, IP)
    }
    /// Velocity covariance, (m/s)^2.
    pub fn vel_cov_m2_s2(&self) -> Matrix3<f64> {
        mat3_at(&self.p, IV)
    }
    /// The parameters.
    pub fn params(&self) -> &NavParams {
        &self.params
    }
    /// The last rotated, bias-corrected acceleration, NED m/s^2.
    pub fn accel_ned_m_s2(&self) -> Vector3<f64> {
        self.last_accel_ned_m_s2
    }

    /// Prediction over one IMU sample: `a = R_nb (f_b - b_a) + g`, `p += v dt + a dt^2 / 2`,
    /// `v += a dt`, Gauss-Markov decay of the GPS error, baro drift and shadowing (the latter over
    /// the distance travelled), and `P = F P F^T + Q`. Samples with `dt_s` outside (0, 0.1] s
    /// only move the clock.
    ///
    /// In the strapdown mode the attitude is first advanced by `(w_b - b_g) dt`, and the
    /// attitude-error rows are `dtheta += -R db_g dt`, `dv += -[R f]x dtheta dt`.
    pub fn predict(&mut self, imu: &ImuInput) {
        let dt = imu.dt_s;
        let ins = self.params.ins;
        if self.q_nb.is_none() && ins.is_some() {
            self.q_nb = Some(imu.q_nb);
        }
        let finite = imu.accel_b_m_s2.iter().all(|v| v.is_finite())
            && (ins.is_none() || imu.gyro_b_rad_s.iter().all(|v| v.is_finite()));
        // 0.1 s plus float jitter (log rows 0.1 s apart come out 0.1 + 2e-14).
        let usable = dt > 0.0 && dt <= 0.1 + 1e-9 && finite;
        if !usable {
            self.t_s = imu.t_s;
            return;
        }
        let ia = self.ia();
        let q_used = match (ia, self.q_nb) {
            (Some(ia), Some(q)) => {
                let w = imu.gyro_b_rad_s - vec3_at(&self.x, ia + 3);
                let q = q * UnitQuaternion::from_scaled_axis(w * dt);
                self.q_nb = Some(q);
                q
            }
            _ => imu.q_nb,
        };
        let r = q_used.to_rotation_matrix().into_inner();
        let f_corr = imu.accel_b_m_s2 - self.accel_bias_m_s2();
        let f_ned = r * f_corr;
        let a = f_ned + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        self.last_accel_ned_m_s2 = a;
        let tau = self.params.gps_latency_s.max(1e-3);
        self.accel_avg_ned_m_s2 += (a - self.accel_avg_ned_m_s2) * (dt / tau).min(1.0);
        let v = self.vel_ned_m_s();
        let speed = v.norm();
        let new_p = self.pos_ned_m() + v * dt + a * (0.5 * dt * dt);
        let new_v = v + a * dt;
        self.x.fixed_rows_mut::<3>(IP).copy_from(&new_p);
        self.x.fixed_rows_mut::<3>(IV).copy_from(&new_v);
        let pr = &self.params;
        let rho_g = (-dt / pr.gps_gm_tau_s.max(1e-6)).exp();
        let rho_b = (-dt / pr.baro_drift_tau_s.max(1e-6)).exp();
        let rho_s = if pr.rss_corr_dist_m > 0.0 {
            (-speed * dt / pr.rss_corr_dist_m).exp()
        } else {
            0.0
        };
        for k in 0..3 {
            self.x[IG + k] *= rho_g;
        }
        self.x[IBARO] *= rho_b;
        let n_s = IS + self.gbs.len();
        for k in IS..n_s {
            self.x[k] *= rho_s;
        }
        for pk in self.los_prob.iter_mut() {
            // Forgets towards 1/2 here; fuse_rss mixes in eq. (1) at the elevation.
            if pk.is_finite() {
                *pk = 0.5 + (*pk - 0.5) * rho_s;
            }
        }
        if let (Some(id), Some(d)) = (self.idrag(), self.params.drag) {
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                self.x[g] *= rho;
            }
        }
        let pd = &mut self.pending;
        pd.n += 1;
        pd.dt_s += dt;
        pd.r_nb_dt_s += r * dt;
        pd.f_ned_dt_m_s += f_ned * dt;
        pd.dist_m += speed * dt;
        pd.last_r_nb = r;
        pd.last_f_ned_m_s2 = f_ned;
        if pd.dt_s >= self.params.cov_interval_s - 1e-9 {
            self.propagate_cov();
        }
        self.t_s = imu.t_s;
        if let Some(d) = self.params.drag.filter(|_| self.airborne) {
            self.drag_sum_b += imu.accel_b_m_s2 * dt;
            self.drag_window_s += dt;
            self.drag_r_nb = r;
            // The window closes once the covariance is current: here when it was just
            // propagated on its interval, else just before the next GPS fix or RSS epoch, or
            // right after another update ([`NavFilter::fuse_due`]), so that the drag costs no
            // propagation of its own; on its own after twice the interval.
            if self.pending.n == 0 || self.drag_window_s >= 2.0 * d.interval_s - 1e-9 {
                self.close_drag_window();
            }
        }
        if let Some(ins) = ins {
            if imu.t_s - self.last_yaw_ref_s >= ins.yaw_ref_interval_s {
                self.last_yaw_ref_s = imu.t_s;
                self.fuse_heading(imu.q_nb.euler_angles().2, ins.yaw_ref_sigma_rad);
            }
        }
    }

    /// The drag window ([`DragParams::interval_s`]), once it has lasted the interval: its mean
    /// specific force is fused as the drag (or initialises the wind) and read as an airspeed
    /// ([`NavFilter::drag_airspeed_at`]); a new window starts.
    fn close_drag_window(&mut self) {
        let Some(d) = self.params.drag.filter(|_| self.airborne) else {
            return;
        };
        if self.drag_window_s < d.interval_s - 1e-9 {
            return;
        }
        let f_mean_b = self.drag_sum_b / self.drag_window_s;
        let window_s = self.drag_window_s;
        // The attitude as of now: an update since the last prediction may have moved the
        // strapdown attitude (its error state is then zero about the new one).
        let r = match (self.ia(), self.q_nb) {
            (Some(_), Some(q)) => q.to_rotation_matrix().into_inner(),
            _ => self.drag_r_nb,
        };
        self.drag_sum_b = Vector3::zeros();
        self.drag_window_s = 0.0;
        // Thrust over hover thrust, from the measured specific force along body z.
        let s = (-(f_mean_b.z - self.accel_bias_m_s2().z) / GRAVITY_M_S2).max(0.0);
        if let Some(u) = self.invert_drag(&f_mean_b, &r, s) {
            // At the window's middle, as the drag is fused.
            self.airspeeds.push_back((self.t_s - 0.5 * window_s, u));
            if self.airspeeds.len() > 8 {
                self.airspeeds.pop_front();
            }
        }
        if self.wind_initialised {
            self.fuse_drag(&f_mean_b, s, window_s, &r);
        } else {
            self.init_wind(&f_mean_b, &r, s);
        }
    }

    /// After a measurement's update, while the covariance is current: the baro innovations
    /// kept ([`NavFilter::fuse_baro_alongside`]) and the drag window when due, so that neither
    /// costs a covariance propagation of its own.
    fn fuse_due(&mut self) {
        self.fuse_baro_alongside();
        if self.pending.n == 0 {
            self.close_drag_window();
        }
    }

    /// Propagates the covariance over the IMU samples integrated since its last propagation
    /// ([`NavParams::cov_interval_s`]): `P <- F P F^T + Q` with the first-order transition of
    /// the whole interval `dt` (the samples' mean attitude `R` and NED specific force `f`),
    /// `Q` of white acceleration, gyro noise and the random walks over `dt`, and the Gauss-Markov
    /// decays `exp(-dt / tau)` (the shadowing's over the distance flown). No-op when nothing
    /// is pending.
    fn propagate_cov(&mut self) {
        let pd = std::mem::take(&mut self.pending);
        if pd.n == 0 {
            return;
        }
        let dt = pd.dt_s;
        let (r, f_ned) = if pd.n == 1 {
            (pd.last_r_nb, pd.last_f_ned_m_s2)
        } else {
            (pd.r_nb_dt_s / dt, pd.f_ned_dt_m_s / dt)
        };
        let ins = self.params.ins;
        let ia = self.ia();
        let n = self.x.len();
        let n_s = IS + self.gbs.len();
        let pr = &self.params;
        let rho_g = (-dt / pr.gps_gm_tau_s.max(1e-6)).exp();
        let rho_b = (-dt / pr.baro_drift_tau_s.max(1e-6)).exp();
        let rho_s = if pr.rss_corr_dist_m > 0.0 {
            (-pd.dist_m / pr.rss_corr_dist_m).exp()
        } else {
            0.0
        };
        // Sparse: the diagonal and the off-diagonal entries of F, and the entries of Q.
        let mut fd = std::mem::take(&mut self.scratch.fd);
        fd.clear();
        fd.resize(n, 1.0);
        let mut fo = std::mem::take(&mut self.scratch.fo);
        fo.clear();
        for k in 0..3 {
            fo.push((IP + k, IV + k, dt));
        }
        // d v / d b_a = -R dt, d p / d b_a = -R dt^2 / 2.
        for i in 0..3 {
            for j in 0..3 {
                fo.push((IV + i, IB + j, -r[(i, j)] * dt));
                fo.push((IP + i, IB + j, -r[(i, j)] * 0.5 * dt * dt));
            }
        }
        for k in 0..3 {
            fd[IG + k] = rho_g;
        }
        fd[IBARO] = rho_b;
        for k in IS..n_s {
            fd[k] = rho_s;
        }
        if let (Some(id), Some(d)) = (self.idrag(), pr.drag) {
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                fd[g] = rho;
            }
        }
        if let Some(ia) = ia {
            let fx = skew(&f_ned);
            for i in 0..3 {
                for j in 0..3 {
                    fo.push((IV + i, ia + j, -fx[(i, j)] * dt));
                    fo.push((IP + i, ia + j, -fx[(i, j)] * 0.5 * dt * dt));
                    fo.push((ia + i, ia + 3 + j, -r[(i, j)] * dt));
                }
            }
        }
        let mut qv = std::mem::take(&mut self.scratch.qv);
        qv.clear();
        let qa = pr.accel_noise_m_s2_sqrt_hz.powi(2);
        for k in 0..3 {
            // White acceleration of PSD qa: exact discretisation for (p, v).
            qv.push((IP + k, IP + k, qa * dt.powi(3) / 3.0));
            qv.push((IP + k, IV + k, qa * dt.powi(2) / 2.0));
            qv.push((IV + k, IP + k, qa * dt.powi(2) / 2.0));
            qv.push((IV + k, IV + k, qa * dt));
            qv.push((IB + k, IB + k, pr.accel_bias_rw_m_s2_sqrt_s.powi(2) * dt));
        }
        let sg = [
            pr.gps_gm_sigma_h_m,
            pr.gps_gm_sigma_h_m,
            pr.gps_gm_sigma_v_m,
        ];
        for k in 0..3 {
            qv.push((IG + k, IG + k, sg[k].powi(2) * (1.0 - rho_g * rho_g)));
        }
        qv.push((
            IBARO,
            IBARO,
            pr.baro_drift_m.powi(2) * (1.0 - rho_b * rho_b),
        ));
        for k in IS..n_s {
            qv.push((k, k, self.shadow_var_db2[k - IS] * (1.0 - rho_s * rho_s)));
        }
        if let (Some(ia), Some(ins)) = (ia, ins) {
            for k in 0..3 {
                qv.push((ia + k, ia + k, ins.gyro_noise_rad_s_sqrt_hz.powi(2) * dt));
                qv.push((
                    ia + 3 + k,
                    ia + 3 + k,
                    ins.gyro_bias_rw_rad_s_sqrt_s.powi(2) * dt,
                ));
            }
        }
        if let (Some(id), Some(d)) = (self.idrag(), pr.drag) {
            qv.push((id, id, d.k_rw_per_m_sqrt_s.powi(2) * dt));
            qv.push((id + 1, id + 1, d.mu_rw_per_s_sqrt_s.powi(2) * dt));
            qv.push((id + 2, id + 2, d.wind_rw_m_s_sqrt_s.powi(2) * dt));
            qv.push((id + 3, id + 3, d.wind_rw_m_s_sqrt_s.powi(2) * dt));
            let rho = (-dt / d.gust_tau_s.max(1e-3)).exp();
            for g in [id + 4, id + 5] {
                qv.push((g, g, d.gust_sigma_m_s.powi(2) * (1.0 - rho * rho)));
            }
        }
        // Zero entries (the diagonal of [f]x, ...) add exact zeros: dropped.
        fo.retain(|e| e.2 != 0.0);
        let sc = &mut *self.scratch;
        propagate(&mut self.p, &mut sc.fp, &mut sc.fa, &fd, &fo);
        for &(i, j, v) in &qv {
            self.p[(i, j)] += v;
        }
        self.scratch.fd = fd;
        self.scratch.fo = fo;
        self.scratch.qv = qv;
        self.symmetrise();
    }

    /// Fuses the body-x/y specific force averaged over a window (`f_mean_b`, m/s^2) as the air
    /// drag, gated: `z = [R^T (-k |u| u - mu s u)]_xy + b_a,xy`, `u = v - w`, `s = -f_z / g` (see the module
    /// documentation), `u` taken at the middle of the `window_s` the force was averaged over
    /// (`v - a window / 2`: at 2 m/s^2 and 4 m/s the end of a 0.1 s window reads 0.07 m/s^2 more
    /// drag than its mean, more than the noise). `r_nb` is the attitude used for the last
    /// prediction. Returns the innovation, or `None` without drag fusion or when gated out.
    fn fuse_drag(
        &mut self,
        f_mean_b: &Vector3<f64>,
        s: f64,
        window_s: f64,
        r_nb: &Matrix3<f64>,
    ) -> Option<Innovation> {
        let d = self.params.drag?;
        let id = self.idrag()?;
        if !f_mean_b.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.propagate_cov();
        let k = self.x[id].max(0.0);
        let mu = self.x[id + 1].max(0.0);
        let v_mid = self.vel_ned_m_s() - self.accel_avg_ned_m_s2 * (0.5 * window_s);
        let u = v_mid - self.wind_of(id);
        let speed = u.norm();
        // The body-x/y rows of R^T g, g = -k |u| u - mu s u (the rotor drag has no body-z part,
        // and only the x/y rows are measured).
        let g = -k * speed * u - mu * s * u;
        let rt = r_nb.transpose();
        let ba = self.accel_bias_m_s2();
        let pred_b = rt * g + ba;
        // dg/du = -k (|u| I + u u^T / |u|) - mu s I.
        let dg_du = if speed > 1e-6 {
            -k * (Matrix3::identity() * speed + u * u.transpose() / speed)
        } else {
            Matrix3::zeros()
        } - Matrix3::identity() * (mu * s);
        let dh_du = rt * dg_du;
        let dh_dk = rt * (-speed * u);
        let dh_dmu = rt * (-s * u);
        let n = self.x.len();
        let mut h = DMatrix::zeros(2, n);
        let mut nu = DVector::zeros(2);
        for row in 0..2 {
            for j in 0..3 {
                h[(row, IV + j)] = dh_du[(row, j)];
            }
            for (mean, gust, axis) in [(id + 2, id + 4, 0), (id + 3, id + 5, 1)] {
                h[(row, mean)] = -dh_du[(row, axis)];
                h[(row, gust)] = -dh_du[(row, axis)];
            }
            h[(row, id)] = dh_dk[row];
            h[(row, id + 1)] = dh_dmu[row];
            h[(row, IB + row)] = 1.0;
            nu[row] = f_mean_b[row] - pred_b[row];
        }
        if let Some(ia) = self.ia() {
            // R = Exp(dtheta) R_hat: R^T g = R_hat^T g + R_hat^T [g]x dtheta.
            let dh_dth = rt * skew(&g);
            for row in 0..2 {
                for j in 0..3 {
                    h[(row, ia + j)] = dh_dth[(row, j)];
                }
            }
        }
        // Innovation-based adaptive noise (Mehra 1972): E[nu^2] = H P H^T + R, so the excess of
        // the innovations' mean square over H P H^T is noise the model does not have (gusts
        // read as drag): the drag is trusted less in gusty air, not at all differently in calm.
        let mut r = DMatrix::from_diagonal_element(2, 2, d.accel_sigma_m_s2.powi(2));
        // The gust variance the excess would be, per row: a gust moves the row by
        // dh/du_xy (per axis, isotropic), so its share of the row's variance is sigma_g^2
        // |dh/du_xy|^2.
        let (mut gust_var_m2_s2, mut gust_rows) = (0.0, 0.0);
        if d.adaptive_tau_s > 0.0 {
            // Per window: they last one to two intervals (DragParams::interval_s).
            let a = (window_s / d.adaptive_tau_s).min(1.0);
            let mut nz = std::mem::take(&mut self.scratch.drag_nz);
            for row in 0..2 {
                // (H P H^T)_rr over the row's non-zero entries (a dozen of the n), from the
                // columns of the column-major 2 x n `h`.
                nz.clear();
                for (k, column) in h.as_slice().chunks_exact(2).enumerate() {
                    if column[row] != 0.0 {
                        nz.push((k, column[row]));
                    }
                }
                let hph: f64 = nz
                    .iter()
                    .map(|&(k, hk)| hk * nz.iter().map(|&(l, hl)| self.p[(k, l)] * hl).sum::<f64>())
                    .sum();
                self.drag_nu2[row] += (nu[row] * nu[row] - self.drag_nu2[row]) * a;
                let extra = self.drag_nu2[row] - hph;
                r[(row, row)] = r[(row, row)].max(extra);
                // The excess over the model's own noise.
                let slope2 = dh_du[(row, 0)].powi(2) + dh_du[(row, 1)].powi(2);
                if slope2 > 1e-6 {
                    let excess = extra - d.accel_sigma_m_s2.powi(2);
                    gust_var_m2_s2 += excess.max(0.0) / slope2;
                    gust_rows += 1.0;
                }
            }
            self.scratch.drag_nz = nz;
        }
        let innov = self.innovation(h, nu, r);
        if innov.nis > d.gate_sd.powi(2) * 2.0 {
            return None;
        }
        // Gusty air: the adaptive noise has grown over the model's (the innovations carry
        // variance the drag model does not explain).
        let base = d.accel_sigma_m_s2.powi(2);
        let gusty = innov.r[(0, 0)].max(innov.r[(1, 1)]) > GUST_NOISE_RATIO * base;
        let schmidt: Option<Vec<usize>> =
            self.ia()
                .filter(|_| !d.corrects_attitude && gusty)
                .map(|ia| {
                    (0..n)
                        .filter(|&i| !(ia..ia + 6).contains(&i) && !(IB..IB + 3).contains(&i))
                        .collect()
                });
        self.fuse_rows(&innov, schmidt.as_deref());
        self.fuse_baro_alongside();
        if d.auto_gusts && gusty {
            // Gusts from here on, as states whose spread the excess measured (only ever
            // raised, by a fifth at least, so their variance is not inflated on every update).
            let sigma = (gust_var_m2_s2 / f64::max(gust_rows, 1.0)).sqrt();
            if sigma > 1.2 * d.gust_sigma_m_s && sigma >= MIN_AUTO_GUST_M_S {
                self.set_gusts(sigma);
            }
        }
        Some(innov)
    }

    /// Fuses a heading reference (rad, e.g. the autopilot's compass-aided yaw) in the strapdown
    /// mode: `z = yaw(q) + dtheta_z` to first order in the tilt. No-op without it.
    pub fn fuse_heading(&mut self, yaw_rad: f64, sigma_rad: f64) -> Option<Innovation> {
        let ia = self.ia()?;
        let q = self.q_nb?;
        if !yaw_rad.is_finite() {
            return None;
        }
        let n = self.x.len();
        let mut h = DMatrix::zeros(1, n);
        h[(0, ia + 2)] = 1.0;
        let nu = DVector::from_element(1, wrap_pi(yaw_rad - q.euler_angles().2));
        let r = DMatrix::from_element(1, 1, sigma_rad.powi(2));
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        Some(innov)
    }

    /// `P <- (P + P^T) / 2`: keeps `P` exactly symmetric, which [`NavFilter::innovation`]
    /// and [`NavFilter::fuse_rows`] rely on (`H P` is then `(P H^T)^T` to the bit).
    fn symmetrise(&mut self) {
        let n = self.p.nrows();
        let ps = self.p.as_mut_slice();
        for j in 0..n {
            for i in 0..j {
                let (ij, ji) = (j * n + i, i * n + j);
                let m = 0.5 * (ps[ij] + ps[ji]);
                ps[ij] = m;
                ps[ji] = m;
            }
        }
    }

    /// The innovation of the rows `h` (`m x n`) with noise `r`. Up to [`SMALL_ROWS`] rows the
    /// products `H P` and `(H P) H^T` run over the non-zero columns of `h` only: for these shapes
    /// nalgebra's dense products are plain loops (it calls matrixmultiply only when all four
    /// dimensions exceed 5) that add the same terms in the same order plus exact zeros, so the
    /// result is the same to the bit. Beyond, the dense products.
    /// The covariance is first propagated to now ([`NavParams::cov_interval_s`]).
    fn innovation(&mut self, h: DMatrix<f64>, nu: DVector<f64>, r: DMatrix<f64>) -> Innovation {
        self.propagate_cov();
        let (m, n) = h.shape();
        let (hp, s) = if m <= SMALL_ROWS {
            let mut hp = DMatrix::zeros(m, n);
            let mut s = DMatrix::zeros(m, m);
            let ps = self.p.as_slice();
            let hs = h.as_slice();
            // Only the non-zero entries of `h`: each sum starts at +0 and never holds -0, so
            // an exact zero term left out changes no bit. Row `a` of `H P` gains `h_ak P[k, :]`,
            // read as the contiguous column `k` (`P` is exactly symmetric).
            // The rows of `H P` are built contiguous (row-major), then stored column-major.
            let mut rows = std::mem::take(&mut self.scratch.hp);
            rows.clear();
            rows.resize(m * n, 0.0);
            for (k, hk) in hs.chunks_exact(m).enumerate() {
                let pk = &ps[k * n..(k + 1) * n];
                for (row, &v) in rows.chunks_exact_mut(n).zip(hk) {
                    if v == 0.0 {
                        continue;
                    }
                    for (x, &pkj) in row.iter_mut().zip(pk) {
                        *x += v * pkj;
                    }
                }
            }
            let hps = hp.as_mut_slice();
            for (a, row) in rows.chunks_exact(n).enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    hps[j * m + a] = x;
                }
            }
            self.scratch.hp = rows;
            for (k, hk) in hs.chunks_exact(m).enumerate() {
                let hpk = &hps[k * m..(k + 1) * m];
                for (b, &v) in hk.iter().enumerate() {
                    if v == 0.0 {
                        continue;
                    }
                    for a in 0..m {
                        s[(a, b)] += hpk[a] * v;
                    }
                }
            }
            s += &r;
            (hp, s)
        } else {
            let hp = &h * &self.p;
            let s = &hp * h.transpose() + &r;
            (hp, s)
        };
        let chol = s.clone().cholesky();
        let nis = chol
            .as_ref()
            .map(|c| nu.dot(&c.solve(&nu)))
            .unwrap_or(f64::INFINITY);
        Innovation {
            nu,
            s,
            nis,
            h,
            r,
            hp,
            l: chol.map(|c| c.unpack_dirty()),
        }
    }

    /// `H P` of one sparse row `h` ((state, value), in increasing state order, no repeats) into
    /// the scratch, and returns `H P H^T`: the sums of [`NavFilter::innovation`], in its order.
    fn scalar_hp(&mut self, h: &[(usize, f64)]) -> f64 {
        self.propagate_cov();
        let n = self.x.len();
        let hp = &mut self.scratch.hp;
        hp.clear();
        hp.resize(n, 0.0);
        let ps = self.p.as_slice();
        for &(k, hk) in h {
            // P[k, :] as the contiguous column k (P is exactly symmetric).
            for (v, p) in hp.iter_mut().zip(&ps[k * n..(k + 1) * n]) {
                *v += hk * p;
            }
        }
        let mut hph = 0.0;
        for &(k, hk) in h {
            hph += hp[k] * hk;
        }
        hph
    }

    /// One scalar measurement `nu = z - h(x)` with the sparse row `h` (as
    /// [`NavFilter::scalar_hp`]) and noise variance `r_var`, fused when `accept` takes its
    /// innovation (and `s > 0`), correcting only `rows` when given (a Schmidt update): the
    /// arithmetic of [`NavFilter::innovation`] and [`NavFilter::fuse_rows`] for `m = 1` (the
    /// Schmidt one term for term, touching only the covariance entries its gain changes; the
    /// optimal one as the rank-one downdate `P - (H P)^T (H P) / s`), without allocating.
    /// Returns the innovation and whether `accept` took it.
    fn fuse_scalar(
        &mut self,
        h: &[(usize, f64)],
        nu: f64,
        r_var: f64,
        rows: Option<&[usize]>,
        accept: impl FnOnce(&ScalarInnovation) -> bool,
    ) -> (ScalarInnovation, bool) {
        let h0 = self.baro_prediction_m();
        let out = self.fuse_scalar_unkept(h, nu, r_var, rows, accept);
        self.rebase_kept_baro(h0);
        out
    }

    /// [`NavFilter::fuse_scalar`] but for the kept baro innovations.
    fn fuse_scalar_unkept(
        &mut self,
        h: &[(usize, f64)],
        nu: f64,
        r_var: f64,
        rows: Option<&[usize]>,
        accept: impl FnOnce(&ScalarInnovation) -> bool,
    ) -> (ScalarInnovation, bool) {
        let s = self.scalar_hp(h) + r_var;
        // The Cholesky factor of [s] (nalgebra's: none unless s > 0), and nu S^-1 nu as its
        // two triangular solves.
        let l = (s > 0.0).then(|| s.sqrt());
        let nis = l.map_or(f64::INFINITY, |l| nu * ((nu / l) / l));
        let innov = ScalarInnovation { nu, s, nis };
        if !accept(&innov) {
            return (innov, false);
        }
        let Some(l) = l else {
            return (innov, true);
        };
        let n = self.x.len();
        if rows.is_none() {
            // The optimal gain: P - (H P)^T (H P) / s, as [`NavFilter::fuse_rows_optimal`].
            let sc = &mut *self.scratch;
            let w = &mut sc.k;
            w.clear();
            w.extend(sc.hp.iter().map(|v| v / l));
            let z = nu / l;
            for i in 0..n {
                self.x[i] += w[i] * z;
            }
            // Whole columns, contiguous: entries (i, j) and (j, i) are the same product taken
            // from the same (symmetric) entry, so P stays exactly symmetric.
            let ps = self.p.as_mut_slice();
            for (col, &wj) in ps.chunks_exact_mut(n).zip(w.iter()) {
                for (p, wi) in col.iter_mut().zip(w.iter()) {
                    *p -= wi * wj;
                }
            }
            self.fold_attitude();
            return (innov, true);
        }
        let sc = &mut *self.scratch;
        let corrected = &mut sc.corrected;
        corrected.clear();
        match rows {
            Some(rows) => {
                corrected.resize(n, false);
                for &i in rows {
                    if i < n {
                        corrected[i] = true;
                    }
                }
            }
            None => corrected.resize(n, true),
        }
        let hp = &sc.hp;
        let k = &mut sc.k;
        k.clear();
        k.extend((0..n).map(|i| if corrected[i] { (hp[i] / l) / l } else { 0.0 }));
        for i in 0..n {
            self.x[i] += k[i] * nu;
        }
        // Joseph form, expanded (as fuse_rows): P - K (H P) - (H P)^T K^T + K S K^T, then
        // symmetrised; both triangles' entries are computed in one pass and their mean written
        // to both, as symmetrise would. With a Schmidt gain only the rows and columns of the
        // corrected states change (elsewhere every term is an exact zero).
        let ps = self.p.as_mut_slice();
        let all = rows.is_none();
        let entry =
            |p: f64, i: usize, j: usize| ((p - k[i] * hp[j]) - k[j] * hp[i]) + (k[i] * s) * k[j];
        let mixed = |p: f64, c: usize, o: usize| p - k[c] * hp[o];
        let cs = &mut sc.corrected_idx;
        update_symmetric(ps, n, all, corrected, cs, entry, mixed);
        self.fold_attitude();
        (innov, true)
    }

    /// The innovation of a GPS fix (position, and velocity when present), not yet fused:
    /// `z_p - (p - latency v + e_gps)`, `z_v - v`. A NaN velocity component is not measured
    /// (GPS_RAW_INT carries ground speed and course, no vertical speed) and gets no row.
    pub fn gps_innovation(&mut self, fix: &GpsFix) -> Innovation {
        // A due drag window first, with the covariance current (DragParams::interval_s).
        self.propagate_cov();
        self.close_drag_window();
        let n = self.x.len();
        // The measured velocity axes, in order, in a fixed array.
        let (mut vel_axes, mut n_vel) = ([0usize; 3], 0);
        if let Some(v) = fix.vel_ned_m_s {
            for k in (0..3).filter(|&k| v[k].is_finite()) {
                vel_axes[n_vel] = k;
                n_vel += 1;
            }
        }
        let vel_rows = &vel_axes[..n_vel];
        let rows = 3 + vel_rows.len();
        let mut h = DMatrix::zeros(rows, n);
        let mut nu = DVector::zeros(rows);
        let mut r = DMatrix::zeros(rows, rows);
        let lat = self.params.gps_latency_s;
        let pred = self.pos_ned_m() - self.vel_ned_m_s() * lat + vec3_at(&self.x, IG);
        for k in 0..3 {
            h[(k, IP + k)] = 1.0;
            h[(k, IV + k)] = -lat;
            h[(k, IG + k)] = 1.0;
            nu[k] = fix.pos_ned_m[k] - pred[k];
            r[(k, k)] = self.params.gps_white_m.powi(2);
        }
        if let Some(vz) = fix.vel_ned_m_s {
            // The velocity at the measurement time, `v - latency a` with `a` averaged over the
            // latency (a lag of 0.1 s at 2 m/s^2 is 0.2 m/s, twice the receiver's noise, and
            // would be read as a tilt error; one sample's `a` would turn a touchdown's
            // one-sample deceleration into a 35 m/s velocity).
            let v = self.vel_ned_m_s() - self.accel_avg_ned_m_s2 * lat;
            for (row, &k) in vel_rows.iter().enumerate() {
                h[(3 + row, IV + k)] = 1.0;
                nu[3 + row] = vz[k] - v[k];
                r[(3 + row, 3 + row)] = self.params.gps_vel_sigma_m_s.powi(2);
            }
        }
        self.innovation(h, nu, r)
    }

    /// Fuses an innovation computed from this state, with the optimal gain (`P - W^T W`, the
    /// Joseph form's algebra for that gain: exactly symmetric, but it is the innovation's
    /// `H P` that keeps `P` positive, so the state must not have moved since). It uses the
    /// Cholesky factor of `S` taken with the innovation: an `innov.s` edited since is not read.
    pub fn fuse(&mut self, innov: &Innovation) {
        self.fuse_rows(innov, None);
        self.fuse_due();
    }

    /// [`NavFilter::fuse`], correcting only the states in `rows` when given (a Schmidt, or
    /// "consider", update: the other states keep their estimate, and the Joseph form keeps the
    /// covariance right for that suboptimal gain).
    ///
    /// Up to [`SMALL_ROWS`] rows the products are written out (nalgebra's for these shapes are
    /// plain loops: the same terms in the same order), `P H^T` is taken from the innovation's
    /// `H P` (its transpose to the bit: `P` is exactly symmetric) instead of computed again, and
    /// a Schmidt gain updates only the rows and columns of the states it corrects.
    fn fuse_rows(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let h0 = self.baro_prediction_m();
        self.fuse_rows_unkept(innov, rows);
        self.rebase_kept_baro(h0);
    }

    /// The baro's prediction `-p_d + drift`, m up (its row is [`BARO_H`]).
    fn baro_prediction_m(&self) -> f64 {
        -self.x[IP + 2] + self.x[IBARO]
    }

    /// After an update moved the state: the kept baro innovations
    /// ([`NavParams::baro_interval_s`]) are against the state before it, each off by the
    /// update's change of the prediction (`h0` before it), which they would count again.
    fn rebase_kept_baro(&mut self, h0_m: f64) {
        if self.baro_n > 0 {
            self.baro_nu_sum_m -= f64::from(self.baro_n) * (self.baro_prediction_m() - h0_m);
        }
    }

    /// [`NavFilter::fuse_rows`] but for the kept baro innovations.
    fn fuse_rows_unkept(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let m = innov.nu.len();
        if m > SMALL_ROWS {
            self.fuse_rows_dense(innov, rows);
            return;
        }
        let Some(l) = innov.l.as_ref() else {
            return;
        };
        if rows.is_none() {
            self.fuse_rows_optimal(innov, l);
            return;
        }
        let n = self.x.len();
        // K^T = S^-1 (H P), i.e. K = P H^T S^-1 (the two triangular solves of
        // `Cholesky::solve_mut`).
        // In the scratch's buffers (a Schmidt update per drag window and RSS epoch).
        let mut kt = std::mem::take(&mut self.scratch.kt);
        let mut corrected = std::mem::take(&mut self.scratch.corrected);
        let mut ks = std::mem::take(&mut self.scratch.ks);
        let mut khp = std::mem::take(&mut self.scratch.khp);
        kt.clear();
        kt.extend_from_slice(innov.hp.as_slice());
        {
            let mut kt = nalgebra::DMatrixViewMut::from_slice(&mut kt, m, n);
            l.solve_lower_triangular_unchecked_mut(&mut kt);
            l.ad_solve_lower_triangular_unchecked_mut(&mut kt);
        }
        corrected.clear();
        corrected.resize(n, true);
        if let Some(rows) = rows {
            for (i, c) in corrected.iter_mut().enumerate() {
                if !rows.contains(&i) {
                    *c = false;
                    kt[i * m..(i + 1) * m].fill(0.0);
                }
            }
        }
        let kts = kt.as_slice();
        let hp = innov.hp.as_slice();
        let s = &innov.s;
        let nu = &innov.nu;
        // Row i of K times the column j of an m-row matrix `v` (column-major), summed as
        // nalgebra's gemv: the first term, then the others in order.
        let dot = |i: usize, v: &[f64], j: usize| {
            let (ki, vj) = (&kts[i * m..(i + 1) * m], &v[j * m..(j + 1) * m]);
            let mut acc = ki[0] * vj[0];
            for a in 1..m {
                acc += ki[a] * vj[a];
            }
            acc
        };
        for i in 0..n {
            let dx = dot(i, nu.as_slice(), 0);
            self.x[i] += dx;
        }
        // Joseph form, expanded: (I - K H) P (I - K H)^T + K R K^T
        // = P - K (H P) - (H P)^T K^T + K S K^T, valid for any gain (the Schmidt one too), in
        // O(n^2 m) for m rows instead of O(n^3); then symmetrised, both triangles in one pass.
        // K S (n x m, row-major), K (H P) (n x n, column-major).
        ks.clear();
        ks.resize(n * m, 0.0);
        for i in 0..n {
            for b in 0..m {
                ks[i * m + b] = dot(i, s.as_slice(), b);
            }
        }
        khp.clear();
        khp.resize(n * n, 0.0);
        for j in 0..n {
            for i in 0..n {
                if corrected[i] {
                    khp[j * n + i] = dot(i, hp, j);
                }
            }
        }
        let all = rows.is_none();
        let ps = self.p.as_mut_slice();
        let entry = |p: f64, i: usize, j: usize| {
            let mut v = (p - khp[j * n + i]) - khp[i * n + j];
            for a in 0..m {
                v += ks[i * m + a] * kts[j * m + a];
            }
            v
        };
        let mixed = |p: f64, c: usize, o: usize| p - khp[o * n + c];
        let cs = &mut self.scratch.corrected_idx;
        update_symmetric(ps, n, all, &corrected, cs, entry, mixed);
        self.scratch.kt = kt;
        self.scratch.corrected = corrected;
        self.scratch.ks = ks;
        self.scratch.khp = khp;
        self.fold_attitude();
    }

    /// [`NavFilter::fuse_rows`] with the optimal gain `K = P H^T S^-1`, for which the Joseph
    /// form is `P - K S K^T = P - W^T W` with `W = L^-1 (H P)` (`S = L L^T`, `l` holding `L` in
    /// its lower triangle): a rank-`m` downdate in `n^2 m` products, both triangles as
    /// contiguous column axpys (the Joseph form's expansion costs about twice that), exactly
    /// symmetric by construction (entry `(i, j)` and `(j, i)` are the same products), and
    /// `x += W^T (L^-1 nu)`.
    fn fuse_rows_optimal(&mut self, innov: &Innovation, l: &DMatrix<f64>) {
        let m = innov.nu.len();
        let n = self.x.len();
        // Forward substitution, column by column of the m x n `H P` (column-major) and of nu.
        let forward = |v: &mut [f64]| {
            for a in 0..m {
                let mut acc = v[a];
                for b in 0..a {
                    acc -= l[(a, b)] * v[b];
                }
                v[a] = acc / l[(a, a)];
            }
        };
        // W and L^-1 nu in the scratch's buffers.
        let mut w = std::mem::take(&mut self.scratch.w);
        w.clear();
        w.extend_from_slice(innov.hp.as_slice());
        for col in w.chunks_exact_mut(m) {
            forward(col);
        }
        let mut z = std::mem::take(&mut self.scratch.z);
        z.clear();
        z.extend_from_slice(innov.nu.as_slice());
        forward(&mut z);
        let ws = w.as_slice();
        for i in 0..n {
            let wi = &ws[i * m..(i + 1) * m];
            let mut dx = 0.0;
            for a in 0..m {
                dx += wi[a] * z[a];
            }
            self.x[i] += dx;
        }
        // Row a of W over the states, contiguous; then column by column of P, one axpy per row:
        // P[i, j] - W[0, i] W[0, j] - W[1, i] W[1, j] - ..., the same products in the same order
        // for (j, i), so P stays exactly symmetric.
        let mut wt = std::mem::take(&mut self.scratch.k);
        wt.clear();
        wt.resize(m * n, 0.0);
        for (i, wi) in ws.chunks_exact(m).enumerate() {
            for (a, &v) in wi.iter().enumerate() {
                wt[a * n + i] = v;
            }
        }
        let ps = self.p.as_mut_slice();
        for (j, col) in ps.chunks_exact_mut(n).enumerate() {
            for row in wt.chunks_exact(n) {
                let wj = row[j];
                for (p, wi) in col.iter_mut().zip(row) {
                    *p -= wi * wj;
                }
            }
        }
        self.scratch.k = wt;
        self.scratch.w = w;
        self.scratch.z = z;
        self.fold_attitude();
    }

    /// [`NavFilter::fuse_rows`] with nalgebra's dense products (more than [`SMALL_ROWS`] rows).
    fn fuse_rows_dense(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let Some(chol) = innov.l.clone().map(nalgebra::Cholesky::pack_dirty) else {
            return;
        };
        // K = P H^T S^-1.
        let pht = &self.p * innov.h.transpose();
        let mut k = chol.solve(&pht.transpose()).transpose();
        if let Some(rows) = rows {
            for i in 0..k.nrows() {
                if !rows.contains(&i) {
                    k.row_mut(i).fill(0.0);
                }
            }
        }
        self.x += &k * &innov.nu;
        let hp = pht.transpose();
        let khp = &k * &hp;
        let ks = &k * &innov.s;
        self.p -= &khp;
        self.p -= khp.transpose();
        self.p.gemm(1.0, &ks, &k.transpose(), 1.0);
        self.symmetrise();
        self.fold_attitude();
    }

    /// Strapdown: moves the attitude error into the attitude (R <- Exp(dtheta) R).
    fn fold_attitude(&mut self) {
        if let (Some(ia), Some(q)) = (self.ia(), self.q_nb) {
            let d = vec3_at(&self.x, ia);
            self.q_nb = Some(UnitQuaternion::from_scaled_axis(d) * q);
            self.x.fixed_rows_mut::<3>(ia).fill(0.0);
        }
    }

    /// Fuses a GPS fix unconditionally and returns its innovation.
    pub fn fuse_gps(&mut self, fix: &GpsFix) -> Innovation {
        let innov = self.gps_innovation(fix);
        self.fuse(&innov);
        innov
    }

    /// Fuses a baro altitude (m above the origin, up positive): `z = -p_d + drift`. With
    /// [`NavParams::baro_interval_s`] the innovation is kept, and the mean of those since the
    /// last fusion is fused once the interval has passed, with the variance of a mean of white
    /// noise (`sigma^2 / count`); the kept innovations are moved by every other update's change
    /// of the prediction, which they would otherwise count again. Returns the fused innovation,
    /// or `None` while it waits or for a non-finite altitude (with the interval 0, the
    /// innovation of every reading, a non-finite one returned but not fused).
    pub fn fuse_baro(&mut self, alt_m: f64) -> Option<ScalarInnovation> {
        let nu = alt_m - self.baro_prediction_m();
        let interval_s = self.params.baro_interval_s;
        if interval_s <= 0.0 {
            let r_var = self.params.baro_noise_m.powi(2);
            return Some(
                self.fuse_scalar(&BARO_H, nu, r_var, None, |_| alt_m.is_finite())
                    .0,
            );
        }
        if !nu.is_finite() {
            return None;
        }
        self.baro_nu_sum_m += nu;
        self.baro_n += 1;
        if self.t_s - self.last_baro_fuse_s < 2.0 * interval_s - 1e-9 {
            return None;
        }
        self.fuse_baro_batch()
    }

    /// Fuses the mean of the baro innovations kept by [`NavFilter::fuse_baro`], if any.
    fn fuse_baro_batch(&mut self) -> Option<ScalarInnovation> {
        if self.baro_n == 0 {
            return None;
        }
        let count = f64::from(self.baro_n);
        let nu_mean = self.baro_nu_sum_m / count;
        let r_var = self.params.baro_noise_m.powi(2) / count;
        self.baro_nu_sum_m = 0.0;
        self.baro_n = 0;
        self.last_baro_fuse_s = self.t_s;
        Some(self.fuse_scalar(&BARO_H, nu_mean, r_var, None, |_| true).0)
    }

    /// After another measurement's update, while the covariance is current: the kept baro
    /// innovations are fused too once [`NavParams::baro_interval_s`] has passed since the last
    /// baro fusion, so that the baro costs no covariance propagation of its own (it waits at
    /// most twice the interval, [`NavFilter::fuse_baro`]).
    fn fuse_baro_alongside(&mut self) {
        let interval_s = self.params.baro_interval_s;
        if interval_s > 0.0
            && self.baro_n > 0
            && self.pending.n == 0
            && self.t_s - self.last_baro_fuse_s >= interval_s - 1e-9
        {
            self.fuse_baro_batch();
        }
    }

    /// Fuses RSS readings `(gbs id, rss dBm)` directly in dB: `z_k = P0 - 10 alpha log10 d_k(p) +
    /// s_k + w_k` (eq. (4), `d_k` the 3-D distance of eq. (2)), one scalar update per reading,
    /// each gated at [`NavParams::rss_gate_sd`]. Returns how many were fused; readings of unknown
    /// GBSs or non-finite values are skipped.
    pub fn fuse_rss(&mut self, readings: &[(u8, f64)]) -> usize {
        // Before the mixture's variance of a link changes: the pending samples' shadowing `Q`
        // is the variance in force while they were integrated. Then a due drag window
        // (DragParams::interval_s).
        self.propagate_cov();
        self.close_drag_window();
        let mut fused = 0;
        for &(id, rss_dbm) in readings {
            let Some(k) = self.gbs.iter().position(|g| g.id == id) else {
                continue;
            };
            if !rss_dbm.is_finite() {
                continue;
            }
            let g = self.gbs[k];
            let pos = self.pos_ned_m();
            let delta = pos - g.pos_ned_m;
            let d = delta.norm().max(MIN_DISTANCE_M);
            let mut pred = g.path_loss.mean_rss_dbm(d) + self.x[IS + k];
            let grad = delta * (-10.0 * g.path_loss.alpha / (LN_10 * d * d));
            let h = [
                (IP, grad[0]),
                (IP + 1, grad[1]),
                (IP + 2, grad[2]),
                (IS + k, 1.0),
            ];
            let mut r_var = self.params.rss_white_db.powi(2);
            if let Some(mx) = self.params.los_mixture {
                // Eq. (1) at the estimate's elevation above the GBS antenna.
                let el = -delta.z;
                let r_h = delta.xy().norm().max(1e-6);
                let theta_deg = el.atan2(r_h).to_degrees();
                let p_los = 1.0 / (1.0 + mx.a * (-mx.b * (theta_deg - mx.a)).exp());
                let l = mx.nlos_extra_db;
                if self.params.rss_los_posterior {
                    // Posterior LOS/NLOS weights of this reading, each mode a Gaussian about
                    // its own mean: the link's state is read off the reading instead of
                    // taking the prior mixture's mean, whose residual for a reading in either
                    // mode is ~(1 - P) L or P L, at face value a position error.
                    let hph = self.scalar_hp(&h);
                    let extra = (mx.sigma_nlos_db.powi(2)
                        - self.params.rss_shadow_sigma_db.powi(2))
                    .max(0.0);
                    let (s_l, s_n) = (hph + r_var, hph + r_var + extra);
                    let (nu_l, nu_n) = (rss_dbm - pred, rss_dbm - (pred - l));
                    let lik = |nu: f64, s: f64| (-0.5 * nu * nu / s).exp() / s.sqrt();
                    // Prior of this reading: the link's tracked state, pulled towards eq. (1)
                    // by what it forgot since the last reading.
                    let tracked = self.los_prob[k];
                    let prior = if tracked.is_finite() {
                        let keep = (2.0 * (tracked - 0.5)).abs();
                        keep * tracked + (1.0 - keep) * p_los
                    } else {
                        p_los
                    };
                    let a = prior * lik(nu_l, s_l);
                    let b = (1.0 - prior) * lik(nu_n, s_n);
                    let w_n = if a + b > 0.0 {
                        b / (a + b)
                    } else {
                        1.0 - prior
                    };
                    self.los_prob[k] = (1.0 - w_n).clamp(0.001, 0.999);
                    pred -= w_n * l;
                    r_var += w_n * extra + w_n * (1.0 - w_n) * l * l;
                } else {
                    pred -= (1.0 - p_los) * l;
                    self.shadow_var_db2[k] =
                        mixture_var_db2(p_los, self.params.rss_shadow_sigma_db, &mx);
                }
            }
            // An RSS reading corrects the position, velocity and its link's shadowing only:
            // through their correlations with a position error of tens of metres, a reading in
            // dB would otherwise also move the tilt and the biases, whose errors then feed back
            // into the dead reckoning (measured: divergence to kilometres on dense_gbs).
            let rows = [IP, IP + 1, IP + 2, IV, IV + 1, IV + 2, IS + k];
            let gate = self.params.rss_gate_sd.powi(2);
            let (_, accepted) =
                self.fuse_scalar(&h, rss_dbm - pred, r_var, Some(&rows), |i| i.nis <= gate);
            if accepted {
                fused += 1;
            }
        }
        self.fuse_due();
        fused
    }

    /// Fuses a velocity measurement (NED, m/s, per-axis sigma), e.g. a zero-velocity update
    /// while the vehicle rests on the ground.
    pub fn fuse_velocity_ned(&mut self, vel_ned_m_s: &Vector3<f64>, sigma_m_s: f64) -> Innovation {
        let n = self.x.len();
        let mut h = DMatrix::zeros(3, n);
        let v = self.vel_ned_m_s();
        for k in 0..3 {
            h[(k, IV + k)] = 1.0;
        }
        let nu = DVector::from_iterator(3, (0..3).map(|k| vel_ned_m_s[k] - v[k]));
        let r = DMatrix::from_diagonal_element(3, 3, sigma_m_s.powi(2));
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        innov
    }

    /// Fuses an external horizontal position fix (e.g. a snapshot RSS [`super::Fix`]) with its
    /// covariance, m and m^2.
    pub fn fuse_position_ne(
        &mut self,
        pos_ne_m: &nalgebra::Vector2<f64>,
        cov_ne_m2: &nalgebra::Matrix2<f64>,
    ) -> Innovation {
        let n = self.x.len();
        let mut h = DMatrix::zeros(2, n);
        h[(0, IP)] = 1.0;
        h[(1, IP + 1)] = 1.0;
        let nu = DVector::from_vec(vec![pos_ne_m.x - self.x[IP], pos_ne_m.y - self.x[IP + 1]]);
        let r = DMatrix::from_fn(2, 2, |i, j| cov_ne_m2[(i, j)]);
        let innov = self.innovation(h, nu, r);
        self.fuse(&innov);
        innov
    }
}

/// One input to the filter, as kept in the rewind history.
#[derive(Debug, Clone, PartialEq)]
pub enum NavInput {
    /// An IMU sample (prediction).
    Imu(ImuInput),
    /// A GPS fix.
    Gps(GpsFix),
    /// A baro altitude, m up.
    Baro { t_s: f64, alt_m: f64 },
    /// RSS readings `(gbs id, dBm)`.
    Rss { t_s: f64, readings: Vec<(u8, f64)> },
}

impl NavInput {
    /// The input's time, s.
    pub fn t_s(&self) -> f64 {
        match self {
            NavInput::Imu(i) => i.t_s,
            NavInput::Gps(g) => g.t_s,
            NavInput::Baro { t_s, .. } | NavInput::Rss { t_s, .. } => *t_s,
        }
    }
}

/// A [`NavFilter`] with a short history to rewind to: checkpoints of the state every
/// `checkpoint_interval_s` and the inputs since the oldest one, covering `history_s`.
///
/// Methods are `&mut` because the history is a ring buffer.
#[derive(Debug, Clone)]
pub struct Rewindable {
    /// The live filter.
    pub filter: NavFilter,
    /// Whether GPS fixes are fused (cleared by [`Rewindable::rewind_without_gps`]).
    pub gps_trusted: bool,
    checkpoints: VecDeque<NavFilter>,
    /// The inputs since the oldest checkpoint, each with the time it was logged at: its own,
    /// or the filter's when it came later (an RSS epoch held for the GPS fix beside it), so
    /// that a rewind replays every input applied after its checkpoint.
    inputs: VecDeque<(f64, NavInput)>,
    history_s: f64,
    checkpoint_interval_s: f64,
    /// Whether `inputs` has been given the room its history needs, at the input rate of the
    /// first second ([`Rewindable::push`]): grown by doubling, a deque of thousands of inputs
    /// is copied a dozen times.
    inputs_reserved: bool,
}

impl Rewindable {
    /// Wraps a filter. `history_s` (default use 30 s, above the paper's 10.45-16.32 s detection
    /// delay) bounds how far back [`Rewindable::rewind_without_gps`] can go.
    pub fn new(filter: NavFilter, history_s: f64, checkpoint_interval_s: f64) -> Self {
        let history_s = history_s.max(0.0);
        let checkpoint_interval_s = checkpoint_interval_s.max(1e-3);
        // The checkpoints a full history holds (plus the one before it and the newest).
        let kept = (history_s / checkpoint_interval_s).ceil().min(4096.0) as usize + 3;
        let mut checkpoints = VecDeque::with_capacity(kept);
        checkpoints.push_back(filter.clone());
        Self {
            filter,
            gps_trusted: true,
            checkpoints,
            inputs: VecDeque::new(),
            history_s,
            checkpoint_interval_s,
            inputs_reserved: false,
        }
    }

    fn apply(filter: &mut NavFilter, input: &NavInput, gps: bool) {
        match input {
            NavInput::Imu(i) => filter.predict(i),
            NavInput::Gps(g) => {
                if gps {
                    filter.fuse_gps(g);
                }
            }
            NavInput::Baro { alt_m, .. } => {
                filter.fuse_baro(*alt_m);
            }
            NavInput::Rss { readings, .. } => {
                filter.fuse_rss(readings);
            }
        }
    }

    /// Applies one input (GPS only while trusted), records it, and checkpoints when due.
    pub fn push(&mut self, input: NavInput) {
        let logged_s = input.t_s().max(self.filter.t_s());
        Self::apply(&mut self.filter, &input, self.gps_trusted);
        self.inputs.push_back((logged_s, input));
        let t = self.filter.t_s();
        if self
            .checkpoints
            .back()
            .is_none_or(|c| t - c.t_s() >= self.checkpoint_interval_s)
        {
            self.checkpoints.push_back(self.filter.clone());
        }
        while self.checkpoints.len() > 1 && t - self.checkpoints[1].t_s() > self.history_s {
            self.checkpoints.pop_front();
        }
        let oldest = self.checkpoints.front().map(|c| c.t_s()).unwrap_or(t);
        while self.inputs.front().is_some_and(|(t_i, _)| *t_i <= oldest) {
            self.inputs.pop_front();
        }
        // After the first second: room for the whole history at that second's input rate
        // (with a quarter spare), so that the deque is not copied at each doubling.
        let elapsed_s = t - oldest;
        if !self.inputs_reserved && elapsed_s >= 1.0 {
            self.inputs_reserved = true;
            let span_s = self.history_s + 2.0 * self.checkpoint_interval_s;
            let want = 1.25 * self.inputs.len() as f64 * span_s / elapsed_s;
            if want.is_finite() {
                let want = (want as usize).min(1 << 16);
                self.inputs.reserve(want.saturating_sub(self.inputs.len()));
            }
        }
    }

    /// Restarts from the last checkpoint at or before `t_onset_s` (the last trusted state), replays
    /// every recorded input since then except GPS, and stops fusing GPS. Returns the time of the
    /// state it restarted from (earlier than asked when the history does not reach back that far).
    pub fn rewind_without_gps(&mut self, t_onset_s: f64) -> f64 {
        self.gps_trusted = false;
        while self.checkpoints.len() > 1
            && self.checkpoints.back().is_some_and(|c| c.t_s() > t_onset_s)
        {
            self.checkpoints.pop_back();
        }
        let Some(start) = self.checkpoints.back().cloned() else {
            return self.filter.t_s();
        };
        let t0 = start.t_s();
        let mut f = start;
        for (_, input) in self.inputs.iter().filter(|(t_i, _)| *t_i > t0) {
            Self::apply(&mut f, input, false);
        }
        self.filter = f;
        // From here on the history is GPS-free; restart it from the replayed state.
        self.checkpoints.clear();
        self.checkpoints.push_back(self.filter.clone());
        self.inputs.clear();
        t0
    }
}

#[cfg(test)]
mod tests {
    //! The written-out products against the first version's dense nalgebra code (kept here and in
    //! `fuse_rows_dense`): to the bit where the sums are the same, within rounding where the
    //! algebra is (the optimal-gain update); and the decimated covariance against the
    //! per-sample one.
    use super::*;
    use crate::localize::rss::PathLoss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The first version of [`propagate`]: `F P` and `F P F^T` allocated, a column per entry.
    fn propagate_first(p: &DMatrix<f64>, fd: &[f64], fo: &[(usize, usize, f64)]) -> DMatrix<f64> {
        let n = p.nrows();
        let mut a = p.clone();
        for (i, d) in fd.iter().enumerate() {
            if *d != 1.0 {
                a.row_mut(i).scale_mut(*d);
            }
        }
        for &(i, j, v) in fo {
            for c in 0..n {
                a[(i, c)] += v * p[(j, c)];
            }
        }
        let mut b = a.clone();
        for (i, d) in fd.iter().enumerate() {
            if *d != 1.0 {
                b.column_mut(i).scale_mut(*d);
            }
        }
        for &(i, j, v) in fo {
            let col = a.column(j).clone_owned();
            b.column_mut(i).axpy(v, &col, 1.0);
        }
        b
    }

    /// The first version of [`NavFilter::innovation`]: dense products.
    fn innovation_first(
        f: &NavFilter,
        h: DMatrix<f64>,
        nu: DVector<f64>,
        r: DMatrix<f64>,
    ) -> Innovation {
        let s = &h * &f.p * h.transpose() + &r;
        let chol = s.clone().cholesky();
        let nis = chol
            .as_ref()
            .map(|c| nu.dot(&c.solve(&nu)))
            .unwrap_or(f64::INFINITY);
        Innovation {
            nu,
            s,
            nis,
            h,
            r,
            hp: DMatrix::zeros(0, 0),
            l: chol.map(|c| c.unpack_dirty()),
        }
    }

    /// Within rounding: the optimal-gain update ([`NavFilter::fuse_rows_optimal`]) is the Joseph
    /// form's algebra, not its sums.
    fn close(a: &NavFilter, b: &NavFilter, what: &str) {
        let near = |x: &[f64], y: &[f64], part: &str| {
            for (k, (u, v)) in x.iter().zip(y).enumerate() {
                assert!(
                    (u - v).abs() <= 1e-9 * (1.0 + v.abs()),
                    "{what}: {part}[{k}] {u} against {v}"
                );
            }
        };
        near(a.x.as_slice(), b.x.as_slice(), "state");
        near(a.p.as_slice(), b.p.as_slice(), "covariance");
        let (qa, qb) = (a.q_nb.expect("strapdown"), b.q_nb.expect("strapdown"));
        assert!(qa.angle_to(&qb) < 1e-9, "{what}: attitude");
    }

    fn same(a: &NavFilter, b: &NavFilter, what: &str) {
        assert_eq!(a.x.as_slice(), b.x.as_slice(), "{what}: state");
        assert_eq!(a.p.as_slice(), b.p.as_slice(), "{what}: covariance");
        assert_eq!(a.q_nb, b.q_nb, "{what}: attitude");
    }

    /// A strapdown filter with drag fusion and three GBSs, flown through random IMU samples.
    fn flown_filter(rng: &mut ChaCha8Rng) -> NavFilter {
        // Propagated and fused on every sample, as the first versions were.
        let params = NavParams {
            ins: Some(InsParams::default()),
            drag: Some(DragParams::default()),
            cov_interval_s: 0.0,
            baro_interval_s: 0.0,
            ..NavParams::default()
        };
        let gbs = (0..3)
            .map(|k| Gbs {
                id: k + 1,
                pos_ned_m: Vector3::new(
                    rng.random_range(-300.0..300.0),
                    rng.random_range(-300.0..300.0),
                    -10.0,
                ),
                path_loss: PathLoss {
                    p0_dbm: -40.0,
                    alpha: 2.2,
                },
            })
            .collect();
        let init = NavInit {
            t_s: 0.0,
            pos_ned_m: Vector3::new(0.0, 0.0, -20.0),
            pos_sigma_m: 3.0,
            vel_ned_m_s: Vector3::new(2.0, 1.0, 0.0),
            vel_sigma_m_s: 1.0,
        };
        let mut f = NavFilter::new(params, gbs, init);
        f.set_airborne(true);
        for k in 1..=150 {
            f.predict(&random_imu(rng, k as f64 * 0.01));
        }
        f
    }

    fn random_imu(rng: &mut ChaCha8Rng, t_s: f64) -> ImuInput {
        ImuInput {
            t_s,
            dt_s: 0.01,
            accel_b_m_s2: Vector3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                -GRAVITY_M_S2 + rng.random_range(-0.5..0.5),
            ),
            gyro_b_rad_s: Vector3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            ),
            q_nb: UnitQuaternion::from_euler_angles(0.02, -0.03, rng.random_range(-3.0..3.0)),
        }
    }

    #[test]
    fn propagation_is_the_first_versions_to_the_bit() {
        // Given a flown filter's covariance and a random sparse transition (some zero entries,
        // repeated rows), when propagated in place and by the first version, then the same bits.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let f = flown_filter(&mut rng);
        let n = f.p.nrows();
        for _ in 0..50 {
            let fd: Vec<f64> = (0..n)
                .map(|_| {
                    if rng.random_bool(0.3) {
                        rng.random_range(0.9..1.0)
                    } else {
                        1.0
                    }
                })
                .collect();
            let fo: Vec<(usize, usize, f64)> = (0..60)
                .map(|_| {
                    let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                    (i, j, rng.random_range(-0.1..0.1))
                })
                .filter(|(i, j, _)| i != j)
                .collect();
            let reference = propagate_first(&f.p, &fd, &fo);
            let (mut p, mut fp, mut fa) = (f.p.clone(), DMatrix::zeros(0, 0), DMatrix::zeros(0, 0));
            propagate(&mut p, &mut fp, &mut fa, &fd, &fo);
            assert_eq!(p.as_slice(), reference.as_slice());
        }
    }

    #[test]
    fn updates_match_the_first_versions() {
        // Given filters flown through random IMU samples (the covariance full of correlations),
        // when a baro altitude, an RSS reading (Schmidt), a GPS fix with horizontal velocity (5
        // rows) and a heading are fused by the written-out code and by the first version's dense
        // products, then state, covariance and attitude are the same bits for the Schmidt
        // update, and within 1e-9 (relative) for the optimal-gain ones.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..20 {
            let mut f = flown_filter(&mut rng);
            for step in 0..20 {
                f.predict(&random_imu(&mut rng, 1.5 + step as f64 * 0.01));
                let n = f.x.len();

                // Baro (full scalar update).
                let alt = -f.x[IP + 2] + rng.random_range(-1.0..1.0);
                let mut reference = f.clone();
                let mut h = DMatrix::zeros(1, n);
                h[(0, IP + 2)] = -1.0;
                h[(0, IBARO)] = 1.0;
                let nu =
                    DVector::from_element(1, alt - (-reference.x[IP + 2] + reference.x[IBARO]));
                let r = DMatrix::from_element(1, 1, reference.params.baro_noise_m.powi(2));
                let innov = innovation_first(&reference, h, nu, r);
                reference.fuse_rows_dense(&innov, None);
                let got = f.fuse_baro(alt).expect("fused on every reading");
                assert_eq!(got.nis, innov.nis, "trial {trial}: baro nis");
                f.fuse_baro(f64::NAN);
                close(&f, &reference, "baro");

                // RSS of GBS 2 (a Schmidt update of position, velocity and its shadowing).
                let mut reference = f.clone();
                let g = reference.gbs[1];
                let delta = reference.pos_ned_m() - g.pos_ned_m;
                let d = delta.norm().max(MIN_DISTANCE_M);
                let pred = g.path_loss.mean_rss_dbm(d) + reference.x[IS + 1];
                let rss = pred + rng.random_range(-2.0..2.0);
                let grad = delta * (-10.0 * g.path_loss.alpha / (LN_10 * d * d));
                let mut h = DMatrix::zeros(1, n);
                for j in 0..3 {
                    h[(0, IP + j)] = grad[j];
                }
                h[(0, IS + 1)] = 1.0;
                let r = DMatrix::from_element(1, 1, reference.params.rss_white_db.powi(2));
                let innov =
                    innovation_first(&reference, h, DVector::from_element(1, rss - pred), r);
                let rows = [IP, IP + 1, IP + 2, IV, IV + 1, IV + 2, IS + 1];
                if innov.nis <= reference.params.rss_gate_sd.powi(2) {
                    reference.fuse_rows_dense(&innov, Some(&rows));
                }
                f.fuse_rss(&[(2, rss)]);
                same(&f, &reference, "rss");

                // GPS with horizontal velocity: 5 rows through innovation and fuse_rows.
                let fix = GpsFix {
                    t_s: f.t_s,
                    pos_ned_m: f.pos_ned_m()
                        + Vector3::new(
                            rng.random_range(-2.0..2.0),
                            rng.random_range(-2.0..2.0),
                            rng.random_range(-2.0..2.0),
                        ),
                    vel_ned_m_s: Some(Vector3::new(
                        rng.random_range(-3.0..3.0),
                        rng.random_range(-3.0..3.0),
                        f64::NAN,
                    )),
                };
                let mut reference = f.clone();
                let innov = f.gps_innovation(&fix);
                let dense = innovation_first(
                    &reference,
                    innov.h.clone(),
                    innov.nu.clone(),
                    innov.r.clone(),
                );
                assert_eq!(innov.s.as_slice(), dense.s.as_slice(), "gps S");
                assert_eq!(innov.nis, dense.nis, "gps nis");
                reference.fuse_rows_dense(&dense, None);
                f.fuse(&innov);
                close(&f, &reference, "gps");

                // Heading (one row through the general path).
                let mut reference = f.clone();
                let yaw = rng.random_range(-3.0..3.0);
                let innov = f.fuse_heading(yaw, 0.05).expect("strapdown");
                let dense = innovation_first(
                    &reference,
                    innov.h.clone(),
                    innov.nu.clone(),
                    innov.r.clone(),
                );
                reference.fuse_rows_dense(&dense, None);
                close(&f, &reference, "heading");
            }
        }
    }

    #[test]
    fn decimated_covariance_follows_the_per_sample_one() {
        // Given two strapdown drag filters fed the same 60 s of random IMU samples at 100 Hz,
        // GPS fixes at 10 Hz and baro at 50 Hz, one propagating its covariance and fusing the
        // baro on every sample, the other propagating every 0.1 s (the default), when compared
        // after each fix, then their position and velocity sigmas agree within 1 % and their
        // estimates within 0.01 sigma (both fuse each drag window just before the fix: 0.003
        // measured); with the baro averaged over 0.1 s too (the default), the estimates within
        // 0.25 sigma (the mean of the innovations is a different estimator: 0.086 measured).
        for (baro_interval_s, est_bound) in [(0.0, 0.01), (0.1, 0.25)] {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let every = flown_filter(&mut rng);
            let mut decimated = every.clone();
            decimated.params.cov_interval_s = 0.1;
            decimated.params.baro_interval_s = baro_interval_s;
            let mut f = [every, decimated];
            let (mut worst_sigma, mut worst_est) = (0.0f64, 0.0f64);
            for k in 151..=6150u32 {
                let t = f64::from(k) * 0.01;
                let imu = random_imu(&mut rng, t);
                let alt = -f[0].x[IP + 2] + rng.random_range(-0.3..0.3);
                let noise = Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
                let fix = GpsFix {
                    t_s: t,
                    pos_ned_m: f[0].pos_ned_m() + noise,
                    vel_ned_m_s: Some(f[0].vel_ned_m_s()),
                };
                for g in f.iter_mut() {
                    g.predict(&imu);
                    if k % 2 == 0 {
                        g.fuse_baro(alt);
                    }
                    if k % 10 == 0 {
                        g.fuse_gps(&fix);
                    }
                }
                // After the first seconds, once the averaged baro has had a few batches.
                if k % 10 == 0 && t >= 3.0 {
                    for (a, b) in [
                        (f[0].pos_cov_m2(), f[1].pos_cov_m2()),
                        (f[0].vel_cov_m2_s2(), f[1].vel_cov_m2_s2()),
                    ] {
                        for i in 0..3 {
                            let e = (b[(i, i)] / a[(i, i)]).sqrt().ln().abs();
                            worst_sigma = worst_sigma.max(e);
                        }
                    }
                    let d = f[1].pos_ned_m() - f[0].pos_ned_m();
                    for i in 0..3 {
                        worst_est = worst_est.max(d[i].abs() / f[0].pos_cov_m2()[(i, i)].sqrt());
                    }
                }
            }
            assert!(
                worst_sigma < 0.01,
                "baro {baro_interval_s}: sigma off by {worst_sigma}"
            );
            assert!(
                worst_est < est_bound,
                "baro {baro_interval_s}: estimates {worst_est} sigma apart"
            );
        }
    }
}
