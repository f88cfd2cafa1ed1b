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

mod baro;
mod covariance;
mod drag;
mod external;
mod gps;
mod imu;
mod params;
mod rewind;
mod rss;
mod snapshot;
mod state;
mod update;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_air;

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use crate::localize::rss::Gbs;
use crate::work::Work;

pub use gps::GpsFix;
pub use imu::{integrated, ImuInput, BRIDGE_ERROR_PER_CHANGE};
pub use params::{DragParams, InsParams, LosMixture, NavParams};
pub use rewind::{BridgeError, NavInput, Rewindable};
pub(crate) use rss::mixture_var_db2;
pub use snapshot::{NavSnapshot, SnapshotError};
pub use state::NavInit;
pub use update::{Innovation, ScalarInnovation};

/// Standard gravity, m/s^2 (NED, down positive).
pub const GRAVITY_M_S2: f64 = 9.80665;

const IP: usize = 0;
const IV: usize = 3;
const IB: usize = 6;
const IG: usize = 9;
const IBARO: usize = 12;
const IS: usize = 13;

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
    /// `(F P)^T` and `F P`, of [`propagate`](covariance::propagate).
    fp: DMatrix<f64>,
    fa: DMatrix<f64>,
    /// `H P` and the gain of a scalar update ([`NavFilter::fuse_scalar`]), and which states
    /// a Schmidt update corrects.
    hp: Vec<f64>,
    k: Vec<f64>,
    corrected: Vec<bool>,
    /// The corrected states' indices, of [`update_symmetric`](update::update_symmetric).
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
