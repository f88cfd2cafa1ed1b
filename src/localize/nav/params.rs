//! The filter's parameters: the noise of each sensor and process, the optional strapdown and
//! drag parts, and the covariance and baro schedules.

#[cfg(doc)]
use super::NavFilter;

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
    /// Wind random walk in calm air, m/s/sqrt(s). Default 0.01: the wind's uncertainty at the
    /// GPS loss grows by this walk into a velocity error the drag cannot see. Measured with
    /// `rcaapf campaign nees --runs 20` (calm scenarios, the drag noise floored at 0.02): 0.02
    /// claims ~2 times the error after a minute without GPS; 0.01 and 0.003 claim 1.4-1.8
    /// times it (horizontal NEES per dof 0.46-0.57 and 0.47-0.54). 0.006 and below cost the
    /// default fault campaign (`rcaapf campaign faults --runs 40`, seven kinds) two
    /// collisions, both in one flight whose position error at the fault was 2.7 sigma: the
    /// recovery plan's margin is 3 sigma at the time of planning and is replanned as the sigma
    /// grows, and a slowly growing sigma no longer triggers that replan.
    pub wind_rw_m_s_sqrt_s: f64,
    /// In gusty air (gust states on, [`DragParams::gust_sigma_m_s`] above 0) the mean wind
    /// walks at `max(wind_rw_m_s_sqrt_s, this * gust_sigma_m_s)`, 1/sqrt(s): the claim
    /// follows the air the innovations measured. Default 0.2: in `windy_no_fault` (1 m/s
    /// gusts, 8 dropout flights, the drag noise floored at 0.015) the GPS-free filter's horizontal NEES per dof was 2.5 at 0.1,
    /// 0.91 at 0.2 and 0.72 at 0.3 (RMS error 36, 27 and 30 m); the calm walk alone leaves
    /// it at 6. 0: the calm walk in any air.
    pub wind_rw_per_gust_per_sqrt_s: f64,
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
    /// Smallest noise the adaptive drag noise may take, m/s^2: the noise is the innovations'
    /// mean square less `H P H^T` (Mehra 1972), down to this in calm air and up without bound
    /// in gusts. At or above `accel_sigma_m_s2` the noise is only ever raised from it. Default
    /// 0.05 (only raised). In calm air the innovations are ~0.009 m/s^2 RMS, and 0.05 claims
    /// the drag coefficients, the wind and so the velocity at the GPS loss ~3 times worse than
    /// they are. Measured on `fig12_no_fault` (8 dropout flights, calm wind walk 0.003):
    /// horizontal RMS error and claimed sigma 1.37 / 3.36 m at 0.05, 1.39 / 2.85 at 0.02, 1.58
    /// / 2.78 at 0.015, 1.94 / 2.74 at 0.012 (the model's error in manoeuvres comes faster than
    /// the noise adapts); at 0.02 a companion restarted mid-recovery from its checkpoint 2 s
    /// after the kill lands 12 m from the goal where the flight never killed lands 6 m from it
    /// (`tests/link_loss.rs`). The gusty-air tests stay against `accel_sigma_m_s2`.
    pub accel_sigma_min_m_s2: f64,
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
            wind_rw_m_s_sqrt_s: 0.01,
            wind_rw_per_gust_per_sqrt_s: 0.2,
            gust_sigma_m_s: 0.0,
            gust_tau_s: 4.0,
            accel_sigma_m_s2: 0.05,
            interval_s: 0.1,
            adaptive_tau_s: 10.0,
            accel_sigma_min_m_s2: 0.05,
            gate_sd: 5.0,
            corrects_attitude: false,
            auto_gusts: true,
        }
    }
}

impl DragParams {
    /// The mean wind's random walk in the air the filter has learnt, m/s/sqrt(s): the calm
    /// `wind_rw_m_s_sqrt_s`, or in gusts `wind_rw_per_gust_per_sqrt_s * gust_sigma_m_s` when
    /// that is more.
    pub fn wind_rw_in_air(&self) -> f64 {
        self.wind_rw_m_s_sqrt_s
            .max(self.wind_rw_per_gust_per_sqrt_s * self.gust_sigma_m_s)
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
