//! The companion's configuration file (`rcaapf companion --config FILE`, `rcaapf fly
//! --companion-config FILE`, `rcaapf campaign faults --companion-config FILE`): TOML, every key
//! optional, each one overriding [`CompanionConfig::default`]. Unknown keys and bad values are
//! errors ([`ConfigError`], [`ParseError`]) that name the file, the key, the allowed range and
//! the value.
//!
//! ```toml
//! recovery = true
//! odometry_hz = 30.0
//! inflation_sigma = 3.0
//! vehicle_radius_m = 0.5
//! imu_rate_hz = 100.0
//! imu_bridge_error_per_change = 0.5  # error of an IMU interval bridged over lost samples
//! replan_sigma_growth = 1.5
//! learn_gusts_min_m_s = 0.3  # gusts seen before the fault become filter states (0: never)
//! hold_heading = true
//! gps_velocity = true
//! dropout_grace_s = 4.0    # a lost fix must stay lost this long before the take-over
//! approach_alt_m = 15.0    # descend along the recovery route to this (0: mission altitude)
//! rejoin_max_sigma_m = 50.0  # a rejoin from an RSS fix less certain than this does not fly
//!
//! autopilot_system_id = 1     # the only sender whose frames are read
//! autopilot_component_id = 1
//! clock_jump_max_s = 5.0      # a vehicle timestamp further ahead is a clock_jump
//! link_retry_s = 0.1          # requests to the autopilot unanswered this long go again
//!
//! [fast_descent]           # MPC_Z_VEL_MAX_DN / MPC_LAND_SPEED during the recovery
//! enabled = true
//! z_vel_max_dn_m_s = 3.0
//! land_speed_m_s = 1.2
//!
//! [gentle_flight]          # off by default: the autopilot's own limits
//! enabled = false
//! cruise_m_s = 3.0
//! tilt_max_deg = 20.0
//! acc_hor_m_s2 = 2.0
//!
//! [recovery_nav]           # the filter that navigates after the fault
//! enabled = true           # false: navigate on the monitor's filter
//! strapdown = true         # its own attitude and gyro bias (NavParams::ins)
//! los_mixture = true       # eq. (1) LOS/NLOS mixture in the RSS model
//! accel_noise_m_s2_sqrt_hz = 0.05
//! accel_bias_rw_m_s2_sqrt_s = 0.001
//! gyro_noise_rad_s_sqrt_hz = 1.5e-4
//! gyro_bias_rw_rad_s_sqrt_s = 2e-5
//! yaw_ref_sigma_deg = 3.0    # the autopilot's heading as a reference
//! rss_shadow_sigma_db = 2.0
//! rss_corr_dist_m = 20.0
//! rss_gate_sd = 4.0
//! rss_los_posterior = false  # LOS/NLOS mode of each reading by its posterior
//! drag = true              # the accelerometer's drag reading as a velocity (NavParams::drag)
//! drag_accel_sigma_m_s2 = 0.05
//! drag_wind_sigma_m_s = 3.0
//! drag_wind_rw_m_s_sqrt_s = 0.01  # calm air
//! drag_wind_rw_per_gust_per_sqrt_s = 0.2  # in gusts: this times the gusts' spread, if more
//! drag_accel_sigma_min_m_s2 = 0.05  # the adaptive drag noise's floor (at 0.05: only raised)
//! drag_k_rw_per_m_sqrt_s = 1e-5
//! drag_gust_sigma_m_s = 0.0  # gusts as a Gauss-Markov state (0: none)
//! drag_gust_tau_s = 4.0
//! bcoef_rel_sigma = 0.15   # trust in the vehicle's EKF2_BCOEF_X as the drag prior
//! ```
//!
//! The `[monitor]` table (false-alarm targets, windows, which tests run) is described in
//! [`super::config_monitor`].

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::config_monitor::{self, MonitorSection};
use super::CompanionConfig;
use crate::localize::nav::{DragParams, InsParams, LosMixture, NavParams};

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    recovery: Option<bool>,
    odometry_hz: Option<f64>,
    inflation_sigma: Option<f64>,
    vehicle_radius_m: Option<f64>,
    imu_rate_hz: Option<f64>,
    imu_bridge_error_per_change: Option<f64>,
    replan_sigma_growth: Option<f64>,
    learn_gusts_min_m_s: Option<f64>,
    hold_heading: Option<bool>,
    dropout_grace_s: Option<f64>,
    gps_velocity: Option<bool>,
    approach_alt_m: Option<f64>,
    rejoin_max_sigma_m: Option<f64>,
    fast_descent: Option<FastDescent>,
    gentle_flight: Option<Gentle>,
    recovery_nav: Option<RecoveryNav>,
    autopilot_system_id: Option<u8>,
    autopilot_component_id: Option<u8>,
    clock_jump_max_s: Option<f64>,
    link_retry_s: Option<f64>,
    monitor: Option<MonitorSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FastDescent {
    enabled: Option<bool>,
    z_vel_max_dn_m_s: Option<f32>,
    land_speed_m_s: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Gentle {
    enabled: Option<bool>,
    cruise_m_s: Option<f32>,
    tilt_max_deg: Option<f32>,
    acc_hor_m_s2: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RecoveryNav {
    enabled: Option<bool>,
    strapdown: Option<bool>,
    los_mixture: Option<bool>,
    accel_noise_m_s2_sqrt_hz: Option<f64>,
    accel_bias_rw_m_s2_sqrt_s: Option<f64>,
    gyro_noise_rad_s_sqrt_hz: Option<f64>,
    gyro_bias_rw_rad_s_sqrt_s: Option<f64>,
    yaw_ref_sigma_deg: Option<f64>,
    rss_shadow_sigma_db: Option<f64>,
    rss_corr_dist_m: Option<f64>,
    rss_gate_sd: Option<f64>,
    rss_los_posterior: Option<bool>,
    drag: Option<bool>,
    drag_accel_sigma_m_s2: Option<f64>,
    drag_wind_sigma_m_s: Option<f64>,
    drag_wind_rw_m_s_sqrt_s: Option<f64>,
    drag_wind_rw_per_gust_per_sqrt_s: Option<f64>,
    drag_accel_sigma_min_m_s2: Option<f64>,
    drag_k_rw_per_m_sqrt_s: Option<f64>,
    drag_gust_sigma_m_s: Option<f64>,
    drag_gust_tau_s: Option<f64>,
    bcoef_rel_sigma: Option<f64>,
}

/// Why a configuration file was refused. The message carries the cause (there is no source
/// chain, so `{:#}` prints it once).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Its contents are refused.
    #[error("{}: {error}", path.display())]
    Invalid { path: PathBuf, error: ParseError },
}

/// Why a configuration text was refused; every one names its key (`table.key`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// Bad TOML, an unknown key or a value of the wrong type; `key` is the path of the key where
    /// the error is (empty at the top level).
    #[error("{}", keyed(.key, .error.message()))]
    Toml { key: String, error: toml::de::Error },
    /// A number outside its allowed range.
    #[error("{key}: must be {range}, got {value}")]
    OutOfRange {
        key: &'static str,
        range: Range,
        value: f64,
    },
    /// A number of the right sign above [`MAX_VALUE`] (every key's value is a rate, a
    /// distance, a duration, a speed or a noise density far below it).
    #[error("{key}: must be at most {max}, got {value}")]
    TooLarge {
        key: &'static str,
        value: f64,
        max: f64,
    },
    /// A key of a part that is switched off (`switch = false`).
    #[error("{key}: needs {switch} = true")]
    NeedsSwitch {
        key: &'static str,
        switch: &'static str,
    },
}

fn keyed(key: &str, message: &str) -> String {
    if key.is_empty() || key == "." {
        message.to_string()
    } else {
        format!("{key}: {message}")
    }
}

/// The allowed range of a number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// Finite and > 0.
    Positive,
    /// Finite and >= 0.
    NonNegative,
    /// An angle in (0, 90] degrees.
    TiltDeg,
    /// A MAVLink system or component id of one sender: 1 to 255 (0 is broadcast).
    MavId,
    /// A probability in (0, 1).
    Probability,
    /// A fraction in (0, 1].
    UnitFraction,
    /// Finite and > 1.
    AboveOne,
    /// Finite and above the bound.
    Above(f64),
    /// Finite and at most the bound.
    AtMost(f64),
    /// The degree of a polynomial trend: 1 or 2.
    TrendDegree,
    /// A whole number of samples, 1 to 1000.
    Count,
}

impl Range {
    fn contains(self, v: f64) -> bool {
        match self {
            Range::Positive => v.is_finite() && v > 0.0,
            Range::NonNegative => v.is_finite() && v >= 0.0,
            Range::TiltDeg => v > 0.0 && v <= 90.0,
            Range::MavId => (1.0..=255.0).contains(&v),
            Range::Probability => v > 0.0 && v < 1.0,
            Range::UnitFraction => v > 0.0 && v <= 1.0,
            Range::AboveOne => v.is_finite() && v > 1.0,
            Range::Above(b) => v.is_finite() && v > b,
            Range::AtMost(b) => v.is_finite() && v <= b,
            Range::TrendDegree => v == 1.0 || v == 2.0,
            Range::Count => (1.0..=1000.0).contains(&v) && v.fract() == 0.0,
        }
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Range::Above(b) = self {
            return write!(f, "a finite number > {b}");
        }
        if let Range::AtMost(b) = self {
            return write!(f, "a finite number <= {b}");
        }
        f.write_str(match self {
            Range::Positive => "a finite number > 0",
            Range::NonNegative => "a finite number >= 0",
            Range::TiltDeg => "in (0, 90]",
            Range::MavId => "an id in 1..=255",
            Range::Probability => "in (0, 1)",
            Range::UnitFraction => "in (0, 1]",
            Range::AboveOne => "a finite number > 1",
            Range::Above(_) | Range::AtMost(_) => unreachable!("written above"),
            Range::TrendDegree => "1 or 2",
            Range::Count => "an integer in 1..=1000",
        })
    }
}

/// Largest value of any key (except a run length, [`Range::AboveOne`], up to
/// [`MAX_RUN_LENGTH`]).
pub const MAX_VALUE: f64 = 1e6;

/// Largest run length (fixes), e.g. `monitor.cusum_arl0_fixes`.
pub const MAX_RUN_LENGTH: f64 = 1e15;

/// `v` if `range` allows it and it is at most [`MAX_VALUE`] ([`MAX_RUN_LENGTH`] for a run
/// length), else the error naming `key`.
pub(super) fn check(key: &'static str, range: Range, v: f64) -> Result<f64, ParseError> {
    let cap = if range == Range::AboveOne {
        MAX_RUN_LENGTH
    } else {
        MAX_VALUE
    };
    if range.contains(v) && v > cap {
        Err(ParseError::TooLarge {
            key,
            value: v,
            max: cap,
        })
    } else if range.contains(v) {
        Ok(v)
    } else {
        Err(ParseError::OutOfRange {
            key,
            range,
            value: v,
        })
    }
}

fn positive(key: &'static str, v: f64) -> Result<f64, ParseError> {
    check(key, Range::Positive, v)
}

fn non_negative(key: &'static str, v: f64) -> Result<f64, ParseError> {
    check(key, Range::NonNegative, v)
}

/// Reads a configuration file over the defaults.
///
/// # Errors
/// [`ConfigError::Read`] for an unreadable file, [`ConfigError::Invalid`] (with the
/// [`ParseError`] naming the key) for bad TOML, an unknown key or an out-of-range value.
pub fn load(path: &Path) -> Result<CompanionConfig, ConfigError> {
    let text =
        crate::files::read_text(path, crate::files::MAX_SETTINGS_BYTES).map_err(|error| {
            ConfigError::Read {
                path: path.to_path_buf(),
                error,
            }
        })?;
    parse(&text).map_err(|error| ConfigError::Invalid {
        path: path.to_path_buf(),
        error,
    })
}

/// Parses a configuration over the defaults (see the module documentation).
///
/// # Errors
/// Bad TOML, unknown key or out-of-range value, naming the key ([`ParseError`]).
pub fn parse(text: &str) -> Result<CompanionConfig, ParseError> {
    let de = toml::Deserializer::new(text);
    let f: File = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        ParseError::Toml {
            key,
            error: e.into_inner(),
        }
    })?;
    let mut cfg = CompanionConfig::default();
    if let Some(v) = f.recovery {
        cfg.recovery = v;
    }
    if let Some(v) = f.odometry_hz {
        cfg.odometry_hz = positive("odometry_hz", v)?;
    }
    if let Some(v) = f.inflation_sigma {
        cfg.inflation_sigma = non_negative("inflation_sigma", v)?;
    }
    if let Some(v) = f.vehicle_radius_m {
        cfg.vehicle_radius_m = non_negative("vehicle_radius_m", v)?;
    }
    if let Some(v) = f.imu_rate_hz {
        cfg.imu_rate_hz = positive("imu_rate_hz", v)?;
    }
    if let Some(v) = f.imu_bridge_error_per_change {
        cfg.imu_bridge_error_per_change = non_negative("imu_bridge_error_per_change", v)?;
    }
    if let Some(v) = f.replan_sigma_growth {
        cfg.replan_sigma_growth = positive("replan_sigma_growth", v)?;
    }
    if let Some(v) = f.learn_gusts_min_m_s {
        // 0 never takes gusts as states.
        cfg.learn_gusts_min_m_s = (non_negative("learn_gusts_min_m_s", v)? > 0.0).then_some(v);
    }
    if let Some(v) = f.hold_heading {
        cfg.hold_heading = v;
    }
    if let Some(v) = f.approach_alt_m {
        // 0 flies the recovery at the mission's altitude.
        cfg.approach_alt_m = (non_negative("approach_alt_m", v)? > 0.0).then_some(v);
    }
    if let Some(v) = f.rejoin_max_sigma_m {
        cfg.rejoin_max_sigma_m = positive("rejoin_max_sigma_m", v)?;
    }
    if let Some(d) = f.fast_descent {
        if d.enabled == Some(false) {
            cfg.fast_descent = None;
        } else {
            let (z, l) = cfg.fast_descent.unwrap_or((3.0, 1.2));
            let z = d.z_vel_max_dn_m_s.unwrap_or(z);
            let l = d.land_speed_m_s.unwrap_or(l);
            positive("fast_descent.z_vel_max_dn_m_s", z as f64)?;
            positive("fast_descent.land_speed_m_s", l as f64)?;
            cfg.fast_descent = Some((z, l));
        }
    }
    if let Some(v) = f.dropout_grace_s {
        cfg.dropout_grace_s = non_negative("dropout_grace_s", v)?;
    }
    if let Some(v) = f.gps_velocity {
        cfg.gps_velocity = v;
    }
    if let Some(v) = f.autopilot_system_id {
        cfg.autopilot_system_id = check("autopilot_system_id", Range::MavId, f64::from(v))? as u8;
    }
    if let Some(v) = f.autopilot_component_id {
        cfg.autopilot_component_id =
            check("autopilot_component_id", Range::MavId, f64::from(v))? as u8;
    }
    if let Some(v) = f.clock_jump_max_s {
        cfg.clock_jump_max_s = positive("clock_jump_max_s", v)?;
    }
    if let Some(v) = f.link_retry_s {
        // Above a millisecond: a retry each tick would only flood the link.
        cfg.link_retry_s = check("link_retry_s", Range::Above(0.001), v)?;
    }
    if let Some(g) = f.gentle_flight {
        if g.enabled == Some(false) {
            cfg.gentle_flight = None;
        } else {
            // Enabling it without values flies (3, 20, 2).
            let (c, t, a) = cfg.gentle_flight.unwrap_or((3.0, 20.0, 2.0));
            let c = g.cruise_m_s.unwrap_or(c);
            let t = g.tilt_max_deg.unwrap_or(t);
            let a = g.acc_hor_m_s2.unwrap_or(a);
            positive("gentle_flight.cruise_m_s", c as f64)?;
            positive("gentle_flight.acc_hor_m_s2", a as f64)?;
            check("gentle_flight.tilt_max_deg", Range::TiltDeg, f64::from(t))?;
            cfg.gentle_flight = Some((c, t, a));
        }
    }
    if let Some(r) = f.recovery_nav {
        if r.enabled == Some(false) {
            cfg.recovery_nav = None;
        } else {
            let mut p = cfg.recovery_nav.clone().unwrap_or_else(NavParams::default);
            if let Some(s) = r.strapdown {
                p.ins = s.then(|| p.ins.unwrap_or_default());
            }
            if let Some(m) = r.los_mixture {
                p.los_mixture = m.then(|| p.los_mixture.unwrap_or_else(LosMixture::default));
            }
            if let Some(d) = r.drag {
                p.drag = d.then(|| p.drag.unwrap_or_default());
            }
            if let Some(v) = r.accel_noise_m_s2_sqrt_hz {
                p.accel_noise_m_s2_sqrt_hz = positive("recovery_nav.accel_noise_m_s2_sqrt_hz", v)?;
            }
            if let Some(v) = r.accel_bias_rw_m_s2_sqrt_s {
                p.accel_bias_rw_m_s2_sqrt_s =
                    positive("recovery_nav.accel_bias_rw_m_s2_sqrt_s", v)?;
            }
            let ins_key = |key: &'static str, p: &NavParams| -> Result<InsParams, ParseError> {
                p.ins.ok_or(ParseError::NeedsSwitch {
                    key,
                    switch: "strapdown",
                })
            };
            if let Some(v) = r.gyro_noise_rad_s_sqrt_hz {
                let mut i = ins_key("recovery_nav.gyro_noise_rad_s_sqrt_hz", &p)?;
                i.gyro_noise_rad_s_sqrt_hz = positive("recovery_nav.gyro_noise_rad_s_sqrt_hz", v)?;
                p.ins = Some(i);
            }
            if let Some(v) = r.gyro_bias_rw_rad_s_sqrt_s {
                let mut i = ins_key("recovery_nav.gyro_bias_rw_rad_s_sqrt_s", &p)?;
                i.gyro_bias_rw_rad_s_sqrt_s =
                    positive("recovery_nav.gyro_bias_rw_rad_s_sqrt_s", v)?;
                p.ins = Some(i);
            }
            if let Some(v) = r.yaw_ref_sigma_deg {
                let mut i = ins_key("recovery_nav.yaw_ref_sigma_deg", &p)?;
                i.yaw_ref_sigma_rad = positive("recovery_nav.yaw_ref_sigma_deg", v)?.to_radians();
                p.ins = Some(i);
            }
            if let Some(v) = r.rss_shadow_sigma_db {
                p.rss_shadow_sigma_db = positive("recovery_nav.rss_shadow_sigma_db", v)?;
            }
            if let Some(v) = r.rss_corr_dist_m {
                p.rss_corr_dist_m = non_negative("recovery_nav.rss_corr_dist_m", v)?;
            }
            if let Some(v) = r.rss_los_posterior {
                p.rss_los_posterior = v;
            }
            if let Some(v) = r.rss_gate_sd {
                p.rss_gate_sd = positive("recovery_nav.rss_gate_sd", v)?;
            }
            // (value, key, its range, field)
            type SetDrag = fn(&mut DragParams, f64);
            let drag_keys: [(Option<f64>, &'static str, Range, SetDrag); 8] = [
                (
                    r.drag_accel_sigma_m_s2,
                    "recovery_nav.drag_accel_sigma_m_s2",
                    Range::Positive,
                    |d, v| d.accel_sigma_m_s2 = v,
                ),
                (
                    r.drag_wind_sigma_m_s,
                    "recovery_nav.drag_wind_sigma_m_s",
                    Range::Positive,
                    |d, v| d.wind_sigma_m_s = v,
                ),
                (
                    r.drag_wind_rw_m_s_sqrt_s,
                    "recovery_nav.drag_wind_rw_m_s_sqrt_s",
                    Range::NonNegative,
                    |d, v| d.wind_rw_m_s_sqrt_s = v,
                ),
                (
                    r.drag_wind_rw_per_gust_per_sqrt_s,
                    "recovery_nav.drag_wind_rw_per_gust_per_sqrt_s",
                    Range::NonNegative,
                    |d, v| d.wind_rw_per_gust_per_sqrt_s = v,
                ),
                (
                    r.drag_accel_sigma_min_m_s2,
                    "recovery_nav.drag_accel_sigma_min_m_s2",
                    Range::Positive,
                    |d, v| d.accel_sigma_min_m_s2 = v,
                ),
                (
                    r.drag_k_rw_per_m_sqrt_s,
                    "recovery_nav.drag_k_rw_per_m_sqrt_s",
                    Range::NonNegative,
                    |d, v| d.k_rw_per_m_sqrt_s = v,
                ),
                (
                    r.drag_gust_sigma_m_s,
                    "recovery_nav.drag_gust_sigma_m_s",
                    Range::NonNegative,
                    |d, v| d.gust_sigma_m_s = v,
                ),
                (
                    r.drag_gust_tau_s,
                    "recovery_nav.drag_gust_tau_s",
                    Range::Positive,
                    |d, v| d.gust_tau_s = v,
                ),
            ];
            for (value, key, range, set) in drag_keys {
                let Some(v) = value else { continue };
                let mut d = p.drag.ok_or(ParseError::NeedsSwitch {
                    key,
                    switch: "drag",
                })?;
                set(&mut d, check(key, range, v)?);
                p.drag = Some(d);
            }
            if let Some(v) = r.bcoef_rel_sigma {
                cfg.bcoef_rel_sigma = positive("recovery_nav.bcoef_rel_sigma", v)?;
            }
            cfg.recovery_nav = Some(p);
        }
    }
    if let Some(m) = f.monitor {
        config_monitor::apply(m, &mut cfg.monitor)?;
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_default() {
        let c = parse("").expect("empty");
        let d = CompanionConfig::default();
        assert_eq!(c.recovery_nav, d.recovery_nav);
        assert_eq!(c.gentle_flight, d.gentle_flight);
        assert_eq!(c.hold_heading, d.hold_heading);
    }

    #[test]
    fn the_autopilot_ids_and_the_clock_jump_are_settings() {
        let c =
            parse("autopilot_system_id = 7\nautopilot_component_id = 2\nclock_jump_max_s = 2.5\n")
                .expect("valid");
        assert_eq!((c.autopilot_system_id, c.autopilot_component_id), (7, 2));
        assert_eq!(c.clock_jump_max_s, 2.5);
        let e = parse("autopilot_system_id = 0\n").unwrap_err().to_string();
        assert!(
            e.contains("autopilot_system_id") && e.contains("1..=255"),
            "{e}"
        );
        assert!(parse("autopilot_component_id = 256\n").is_err());
        assert!(parse("clock_jump_max_s = 0.0\n").is_err());
        assert_eq!(
            parse("link_retry_s = 0.5\n").expect("valid").link_retry_s,
            0.5
        );
        let e = parse("link_retry_s = 0.0001\n").unwrap_err().to_string();
        assert!(e.contains("link_retry_s") && e.contains("> 0.001"), "{e}");
    }

    #[test]
    fn keys_override_the_defaults() {
        let c = parse(
            "hold_heading = false\n[gentle_flight]\ncruise_m_s = 4.0\n[fast_descent]\n\
             enabled = false\n[recovery_nav]\nstrapdown = false\naccel_noise_m_s2_sqrt_hz = 0.3\n",
        )
        .expect("valid");
        assert!(!c.hold_heading);
        assert_eq!(c.gentle_flight, Some((4.0, 20.0, 2.0)));
        assert_eq!(c.fast_descent, None);
        let n = c.recovery_nav.expect("recovery filter");
        assert_eq!(n.ins, None);
        assert_eq!(n.accel_noise_m_s2_sqrt_hz, 0.3);
    }

    #[test]
    fn errors_name_the_key_the_range_and_the_value() {
        let e = parse("[recovery_nav]\nrss_gate_sd = -1.0\n").expect_err("negative gate");
        assert_eq!(
            e,
            ParseError::OutOfRange {
                key: "recovery_nav.rss_gate_sd",
                range: Range::Positive,
                value: -1.0
            }
        );
        assert_eq!(
            e.to_string(),
            "recovery_nav.rss_gate_sd: must be a finite number > 0, got -1"
        );
        let e = parse("dropout_grace_s = -2.5\n").expect_err("negative grace");
        assert_eq!(
            e.to_string(),
            "dropout_grace_s: must be a finite number >= 0, got -2.5"
        );
        let e = parse("[gentle_flight]\ntilt_max_deg = 95.0\n").expect_err("tilt");
        assert_eq!(
            e.to_string(),
            "gentle_flight.tilt_max_deg: must be in (0, 90], got 95"
        );
        let e = parse("[recovery_nav]\ndrag_gust_tau_s = 0.0\n").expect_err("zero tau");
        assert!(
            matches!(
                e,
                ParseError::OutOfRange {
                    key: "recovery_nav.drag_gust_tau_s",
                    range: Range::Positive,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("odometry_hz = \"fast\"\n").expect_err("string");
        assert!(
            matches!(&e, ParseError::Toml { key, .. } if key == "odometry_hz"),
            "{e}"
        );
        assert!(e.to_string().starts_with("odometry_hz: "), "{e}");
        let e = parse("[recovery_nav]\nspeed = 1\n").expect_err("unknown key");
        assert!(e.to_string().contains("speed"), "{e}");
        let e = parse("[recovery_nav]\nstrapdown = false\ngyro_noise_rad_s_sqrt_hz = 1e-4\n")
            .expect_err("gyro without strapdown");
        assert_eq!(
            e,
            ParseError::NeedsSwitch {
                key: "recovery_nav.gyro_noise_rad_s_sqrt_hz",
                switch: "strapdown"
            }
        );
        assert_eq!(
            e.to_string(),
            "recovery_nav.gyro_noise_rad_s_sqrt_hz: needs strapdown = true"
        );
        let e = parse("[recovery_nav]\ndrag = false\ndrag_wind_sigma_m_s = 2.0\n")
            .expect_err("wind without drag");
        assert_eq!(
            e.to_string(),
            "recovery_nav.drag_wind_sigma_m_s: needs drag = true"
        );
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("rcaapf-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let missing = dir.join("missing.toml");
        let e = load(&missing).expect_err("no file");
        assert!(
            matches!(&e, ConfigError::Read { path, .. } if *path == missing),
            "{e}"
        );
        assert!(
            e.to_string()
                .starts_with(&format!("{}: cannot read: ", missing.display())),
            "{e}"
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "odometry_hz = 0.0\n").expect("write");
        let e = load(&bad).expect_err("zero rate");
        assert_eq!(
            e.to_string(),
            format!(
                "{}: odometry_hz: must be a finite number > 0, got 0",
                bad.display()
            )
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
