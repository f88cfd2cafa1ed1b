//! Typed parameter groups carrying the PX4 names.
//!
//! Each group is a plain struct with a `Default`; [`ParamTable`] adds name-based access (the
//! parameter protocol and scenario `[params]` tables use it) with type and range checks, so a
//! value set by name is always one the controller can run with.

use std::fmt;

/// A parameter value as MAVLink carries it: PX4 uses INT32 and REAL32 only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int(i32),
    Real(f32),
}

impl ParamValue {
    pub fn as_f64(self) -> f64 {
        match self {
            ParamValue::Int(i) => i as f64,
            ParamValue::Real(r) => r as f64,
        }
    }
}

/// The declared type of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    Int32,
    Real32,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {0}")]
    Unknown(String),
    #[error("parameter {name} is {expected:?}, not {got:?}")]
    WrongType {
        name: String,
        expected: ParamType,
        got: ParamType,
    },
    #[error("parameter {name} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        name: String,
        value: f64,
        min: f64,
        max: f64,
    },
}

/// Static description of one parameter.
#[derive(Debug, Clone, Copy)]
pub struct ParamInfo {
    pub name: &'static str,
    pub ty: ParamType,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
    pub doc: &'static str,
}

/// Name-based access to a parameter group.
pub trait ParamTable {
    fn infos(&self) -> &'static [ParamInfo];
    fn get(&self, name: &str) -> Option<ParamValue>;
    /// Sets a parameter by name.
    ///
    /// # Errors
    /// [`ParamError::Unknown`] when the name is not in this group, `WrongType` when an INT32 is
    /// set with a REAL32 or the reverse (as PX4 ignores such a PARAM_SET), `OutOfRange` outside
    /// the documented range. On error nothing changes.
    fn set(&mut self, name: &str, value: ParamValue) -> Result<(), ParamError>;
}

#[doc(hidden)]
pub trait FieldValue: Copy {
    const TY: ParamType;
    fn to_value(self) -> ParamValue;
    fn from_f64(v: f64) -> Self;
}
impl FieldValue for f64 {
    const TY: ParamType = ParamType::Real32;
    fn to_value(self) -> ParamValue {
        ParamValue::Real(self as f32)
    }
    fn from_f64(v: f64) -> Self {
        v
    }
}
impl FieldValue for i32 {
    const TY: ParamType = ParamType::Int32;
    fn to_value(self) -> ParamValue {
        ParamValue::Int(self)
    }
    fn from_f64(v: f64) -> Self {
        v as i32
    }
}

#[doc(hidden)]
pub fn value_type(v: ParamValue) -> ParamType {
    match v {
        ParamValue::Int(_) => ParamType::Int32,
        ParamValue::Real(_) => ParamType::Real32,
    }
}

macro_rules! px4_params {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( #[doc = $doc:literal] $field:ident : $ty:ident = $default:expr, $px4:literal, $unit:literal, [$min:expr, $max:expr]; )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        pub struct $name {
            $( #[doc = $doc] #[doc = concat!("\n\nPX4: `", $px4, "`, unit: ", $unit, ", range [", stringify!($min), ", ", stringify!($max), "], default ", stringify!($default), ".")] pub $field: $ty, )*
        }
        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }
        impl $crate::params::ParamTable for $name {
            fn infos(&self) -> &'static [$crate::params::ParamInfo] {
                const INFOS: &[$crate::params::ParamInfo] = &[ $( $crate::params::ParamInfo { name: $px4, ty: <$ty as $crate::params::FieldValue>::TY, min: $min as f64, max: $max as f64, unit: $unit, doc: $doc }, )* ];
                INFOS
            }
            fn get(&self, name: &str) -> Option<$crate::params::ParamValue> {
                match name {
                    $( $px4 => Some($crate::params::FieldValue::to_value(self.$field)), )*
                    _ => None,
                }
            }
            fn set(&mut self, name: &str, value: $crate::params::ParamValue) -> Result<(), $crate::params::ParamError> {
                match name {
                    $( $px4 => {
                        let expected = <$ty as $crate::params::FieldValue>::TY;
                        if $crate::params::value_type(value) != expected {
                            return Err($crate::params::ParamError::WrongType { name: name.to_string(), expected, got: $crate::params::value_type(value) });
                        }
                        let v = value.as_f64();
                        if !(v >= $min as f64 && v <= $max as f64) {
                            return Err($crate::params::ParamError::OutOfRange { name: name.to_string(), value: v, min: $min as f64, max: $max as f64 });
                        }
                        self.$field = <$ty as $crate::params::FieldValue>::from_f64(v);
                        Ok(())
                    } )*
                    _ => Err($crate::params::ParamError::Unknown(name.to_string())),
                }
            }
        }
    };
}

pub(crate) use px4_params as px4_params_pub;

px4_params! {
    /// Multicopter position and velocity control (PX4 `mc_pos_control`). Velocity-loop gains are
    /// in PX4's acceleration units (m/s^2 per m/s), so they transfer directly.
    pub struct PositionControlParams {
        /// Horizontal position P gain (1/s).
        xy_p: f64 = 0.95, "MPC_XY_P", "1/s", [0.0, 2.0];
        /// Vertical position P gain (1/s).
        z_p: f64 = 1.0, "MPC_Z_P", "1/s", [0.0, 1.5];
        /// Horizontal velocity P gain.
        xy_vel_p_acc: f64 = 1.8, "MPC_XY_VEL_P_ACC", "1/s", [1.2, 5.0];
        /// Horizontal velocity I gain.
        xy_vel_i_acc: f64 = 0.4, "MPC_XY_VEL_I_ACC", "1/s^2", [0.0, 60.0];
        /// Horizontal velocity D gain.
        xy_vel_d_acc: f64 = 0.2, "MPC_XY_VEL_D_ACC", "-", [0.1, 2.0];
        /// Vertical velocity P gain.
        z_vel_p_acc: f64 = 4.0, "MPC_Z_VEL_P_ACC", "1/s", [2.0, 15.0];
        /// Vertical velocity I gain.
        z_vel_i_acc: f64 = 2.0, "MPC_Z_VEL_I_ACC", "1/s^2", [0.2, 3.0];
        /// Vertical velocity D gain.
        z_vel_d_acc: f64 = 0.0, "MPC_Z_VEL_D_ACC", "-", [0.0, 2.0];
        /// Maximum horizontal velocity (m/s).
        xy_vel_max: f64 = 12.0, "MPC_XY_VEL_MAX", "m/s", [0.0, 20.0];
        /// Default horizontal cruise speed in missions (m/s).
        xy_cruise: f64 = 5.0, "MPC_XY_CRUISE", "m/s", [3.0, 20.0];
        /// Maximum ascent velocity (m/s).
        z_vel_max_up: f64 = 3.0, "MPC_Z_VEL_MAX_UP", "m/s", [0.5, 8.0];
        /// Maximum descent velocity (m/s).
        z_vel_max_dn: f64 = 1.5, "MPC_Z_VEL_MAX_DN", "m/s", [0.5, 4.0];
        /// Maximum tilt in flight (deg).
        tiltmax_air_deg: f64 = 45.0, "MPC_TILTMAX_AIR", "deg", [20.0, 89.0];
        /// Maximum tilt while taking off, until the vehicle flies (deg): no tip-over at lift-off.
        tiltmax_lnd_deg: f64 = 12.0, "MPC_TILTMAX_LND", "deg", [10.0, 89.0];
        /// Minimum collective thrust as a fraction of the maximum.
        thr_min: f64 = 0.05, "MPC_THR_MIN", "norm", [0.05, 1.0];
        /// Maximum collective thrust as a fraction of the maximum.
        thr_max: f64 = 1.0, "MPC_THR_MAX", "norm", [0.0, 1.0];
        /// Horizontal acceleration for auto modes (m/s^2).
        acc_hor: f64 = 3.0, "MPC_ACC_HOR", "m/s^2", [2.0, 15.0];
        /// Maximum upward acceleration in auto modes (m/s^2).
        acc_up_max: f64 = 4.0, "MPC_ACC_UP_MAX", "m/s^2", [1.0, 15.0];
        /// Maximum downward acceleration in auto modes (m/s^2).
        acc_down_max: f64 = 3.0, "MPC_ACC_DOWN_MAX", "m/s^2", [1.0, 15.0];
        /// Jerk limit of auto-mode trajectories (m/s^3).
        jerk_auto: f64 = 4.0, "MPC_JERK_AUTO", "m/s^3", [1.0, 80.0];
        /// Takeoff climb rate (m/s).
        tko_speed: f64 = 1.5, "MPC_TKO_SPEED", "m/s", [1.0, 5.0];
        /// Landing descent rate (m/s).
        land_speed: f64 = 0.7, "MPC_LAND_SPEED", "m/s", [0.6, 4.0];
    }
}

px4_params! {
    /// Multicopter attitude and rate control (PX4 `mc_att_control`, `mc_rate_control`).
    ///
    /// Unlike PX4, whose rate gains produce a normalised torque, the rate gains here are scaled
    /// by the inertia: torque = J (P e + I int e + D de/dt), so `MC_ROLLRATE_P` is in 1/s.
    pub struct AttitudeControlParams {
        /// Roll angle P gain (1/s).
        roll_p: f64 = 6.5, "MC_ROLL_P", "1/s", [0.0, 12.0];
        /// Pitch angle P gain (1/s).
        pitch_p: f64 = 6.5, "MC_PITCH_P", "1/s", [0.0, 12.0];
        /// Yaw angle P gain (1/s).
        yaw_p: f64 = 2.8, "MC_YAW_P", "1/s", [0.0, 5.0];
        /// Yaw weight of the reduced-attitude controller (Brescianini et al.).
        yaw_weight: f64 = 0.4, "MC_YAW_WEIGHT", "-", [0.0, 1.0];
        /// Maximum roll rate (deg/s).
        rollrate_max_deg_s: f64 = 220.0, "MC_ROLLRATE_MAX", "deg/s", [0.0, 1800.0];
        /// Maximum pitch rate (deg/s).
        pitchrate_max_deg_s: f64 = 220.0, "MC_PITCHRATE_MAX", "deg/s", [0.0, 1800.0];
        /// Maximum yaw rate (deg/s).
        yawrate_max_deg_s: f64 = 200.0, "MC_YAWRATE_MAX", "deg/s", [0.0, 1800.0];
        /// Roll rate P gain (inertia-scaled, 1/s).
        rollrate_p: f64 = 30.0, "MC_ROLLRATE_P", "1/s", [0.0, 60.0];
        /// Roll rate I gain (inertia-scaled, 1/s^2).
        rollrate_i: f64 = 8.0, "MC_ROLLRATE_I", "1/s^2", [0.0, 100.0];
        /// Roll rate D gain (inertia-scaled, -).
        rollrate_d: f64 = 0.3, "MC_ROLLRATE_D", "-", [0.0, 2.0];
        /// Pitch rate P gain (inertia-scaled, 1/s).
        pitchrate_p: f64 = 30.0, "MC_PITCHRATE_P", "1/s", [0.0, 60.0];
        /// Pitch rate I gain (inertia-scaled, 1/s^2).
        pitchrate_i: f64 = 8.0, "MC_PITCHRATE_I", "1/s^2", [0.0, 100.0];
        /// Pitch rate D gain (inertia-scaled, -).
        pitchrate_d: f64 = 0.3, "MC_PITCHRATE_D", "-", [0.0, 2.0];
        /// Yaw rate P gain (inertia-scaled, 1/s).
        yawrate_p: f64 = 8.0, "MC_YAWRATE_P", "1/s", [0.0, 60.0];
        /// Yaw rate I gain (inertia-scaled, 1/s^2).
        yawrate_i: f64 = 2.0, "MC_YAWRATE_I", "1/s^2", [0.0, 100.0];
        /// Yaw rate D gain (inertia-scaled, -).
        yawrate_d: f64 = 0.0, "MC_YAWRATE_D", "-", [0.0, 2.0];
        /// Rate integrator limit (rad/s * s, each axis).
        rate_int_lim: f64 = 0.3, "MC_RR_INT_LIM", "rad", [0.0, 3.0];
    }
}

px4_params! {
    /// Navigator (missions, takeoff, RTL).
    pub struct NavigatorParams {
        /// Takeoff altitude above home when a takeoff has no altitude (m).
        takeoff_alt_m: f64 = 2.5, "MIS_TAKEOFF_ALT", "m", [0.0, 500.0];
        /// Default waypoint acceptance radius (m).
        acc_rad_m: f64 = 2.0, "NAV_ACC_RAD", "m", [0.05, 200.0];
        /// Vertical acceptance radius (m).
        mc_alt_rad_m: f64 = 0.8, "NAV_MC_ALT_RAD", "m", [0.05, 10.0];
        /// Return altitude above home for RTL (m).
        rtl_return_alt_m: f64 = 60.0, "RTL_RETURN_ALT", "m", [0.0, 1000.0];
        /// Hover before landing at home in RTL (s).
        rtl_land_delay_s: f64 = 0.0, "RTL_LAND_DELAY", "s", [-1.0, 300.0];
    }
}

px4_params! {
    /// Position estimator (PX4 EKF2 semantics: gates, delays, sources).
    pub struct EstimatorParams {
        /// GPS fusion bitmask: 1 horizontal position, 2 vertical position, 4 velocity (0 = off).
        gps_ctrl: i32 = 7, "EKF2_GPS_CTRL", "bitmask", [0, 15];
        /// External vision bitmask: 1 horizontal position, 2 vertical position, 4 velocity.
        ev_ctrl: i32 = 0, "EKF2_EV_CTRL", "bitmask", [0, 15];
        /// GPS position innovation gate (SD).
        gps_p_gate: f64 = 5.0, "EKF2_GPS_P_GATE", "SD", [1.0, 10.0];
        /// GPS velocity innovation gate (SD).
        gps_v_gate: f64 = 5.0, "EKF2_GPS_V_GATE", "SD", [1.0, 10.0];
        /// Minimum GPS horizontal position noise (m).
        gps_p_noise: f64 = 0.5, "EKF2_GPS_P_NOISE", "m", [0.01, 10.0];
        /// Minimum GPS velocity noise (m/s).
        gps_v_noise: f64 = 0.3, "EKF2_GPS_V_NOISE", "m/s", [0.01, 5.0];
        /// GPS measurement delay relative to the IMU (ms).
        gps_delay_ms: f64 = 110.0, "EKF2_GPS_DELAY", "ms", [0.0, 300.0];
        /// External vision position noise (m).
        evp_noise: f64 = 0.1, "EKF2_EVP_NOISE", "m", [0.01, 10.0];
        /// External vision position gate (SD).
        evp_gate: f64 = 5.0, "EKF2_EVP_GATE", "SD", [1.0, 10.0];
        /// Minimum external vision velocity noise (m/s): the floor under the sender's variance.
        evv_noise: f64 = 0.1, "EKF2_EVV_NOISE", "m/s", [0.01, 2.0];
        /// External vision velocity innovation gate (SD).
        evv_gate: f64 = 3.0, "EKF2_EVV_GATE", "SD", [1.0, 10.0];
        /// Barometer noise (m).
        baro_noise: f64 = 3.5, "EKF2_BARO_NOISE", "m", [0.01, 15.0];
        /// Accelerometer process noise (m/s^2).
        acc_noise: f64 = 0.35, "EKF2_ACC_NOISE", "m/s^2", [0.01, 1.0];
        /// Time without aiding before the horizontal estimate is declared invalid (us).
        noaid_tout_us: i32 = 5_000_000, "EKF2_NOAID_TOUT", "us", [500_000, 50_000_000];
        /// Time a continuously rejected GPS is tolerated before the filter resets to it (us).
        gps_reset_tout_us: i32 = 7_000_000, "EKF2_GPS_RST_TO", "us", [1_000_000, 60_000_000];
        /// Ballistic coefficient along body x (kg/m^2), drag acceleration `0.5 rho v^2 / BCOEF`: set from the scenario's airframe (`0.5 rho m / Cd`, 7.35 for the default F450) as an operator sets it from a flight log; this EKF does not fuse drag, a companion reads it.
        bcoef_x: f64 = 7.35, "EKF2_BCOEF_X", "kg/m^2", [1.0, 200.0];
        /// Ballistic coefficient along body y (kg/m^2), as `EKF2_BCOEF_X`.
        bcoef_y: f64 = 7.35, "EKF2_BCOEF_Y", "kg/m^2", [1.0, 200.0];
        /// Rotor momentum drag coefficient (1/s): set from the scenario's airframe (`rotor_drag_per_s`); read by a companion.
        mcoef: f64 = 0.15, "EKF2_MCOEF", "1/s", [0.0, 1.0];
    }
}

px4_params! {
    /// System-level parameters.
    pub struct SystemParams {
        /// Enable failure injection (MAV_CMD_INJECT_FAILURE); 0 denies it.
        failure_en: i32 = 1, "SYS_FAILURE_EN", "bool", [0, 1];
    }
}

/// Every autopilot parameter group in one place, addressable by PX4 name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AutopilotParams {
    pub pos: PositionControlParams,
    pub att: AttitudeControlParams,
    pub nav: NavigatorParams,
    pub ekf: EstimatorParams,
    pub sys: SystemParams,
}

impl AutopilotParams {
    fn groups(&self) -> [&dyn ParamTable; 5] {
        [&self.pos, &self.att, &self.nav, &self.ekf, &self.sys]
    }

    /// All parameter descriptions, in a stable order (the PARAM_VALUE index order).
    pub fn infos(&self) -> Vec<ParamInfo> {
        self.groups()
            .iter()
            .flat_map(|g| g.infos().iter().copied())
            .collect()
    }

    pub fn get(&self, name: &str) -> Option<ParamValue> {
        self.groups().iter().find_map(|g| g.get(name))
    }

    pub fn info(&self, name: &str) -> Option<ParamInfo> {
        self.infos().into_iter().find(|i| i.name == name)
    }

    /// # Errors
    /// As [`ParamTable::set`]; `Unknown` when no group has the name.
    pub fn set(&mut self, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let groups: [&mut dyn ParamTable; 5] = [
            &mut self.pos,
            &mut self.att,
            &mut self.nav,
            &mut self.ekf,
            &mut self.sys,
        ];
        for g in groups {
            match g.set(name, value) {
                Err(ParamError::Unknown(_)) => continue,
                other => return other,
            }
        }
        Err(ParamError::Unknown(name.to_string()))
    }

    /// Sets a parameter from a plain number (scenario files), using the declared type.
    ///
    /// # Errors
    /// `Unknown`, `OutOfRange`, or `WrongType` for a fractional value given to an INT32.
    pub fn set_number(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        let info = self
            .info(name)
            .ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        let v = match info.ty {
            ParamType::Int32 if value.fract() == 0.0 => ParamValue::Int(value as i32),
            ParamType::Int32 => {
                return Err(ParamError::WrongType {
                    name: name.to_string(),
                    expected: ParamType::Int32,
                    got: ParamType::Real32,
                })
            }
            ParamType::Real32 => ParamValue::Real(value as f32),
        };
        self.set(name, v)
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Int(i) => write!(f, "{i}"),
            ParamValue::Real(r) => write!(f, "{r}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_get_set_round_trip() {
        let mut p = AutopilotParams::default();
        let infos = p.infos();
        let mut names: Vec<_> = infos.iter().map(|i| i.name).collect();
        names.sort_unstable();
        let n = names.len();
        names.dedup();
        assert_eq!(names.len(), n, "duplicate PX4 names");
        assert!(n >= 40);
        p.set("MPC_XY_CRUISE", ParamValue::Real(7.5)).unwrap();
        assert_eq!(p.pos.xy_cruise, 7.5);
        assert_eq!(p.get("MPC_XY_CRUISE"), Some(ParamValue::Real(7.5)));
        p.set("EKF2_GPS_CTRL", ParamValue::Int(0)).unwrap();
        assert_eq!(p.ekf.gps_ctrl, 0);
    }

    #[test]
    fn bad_sets_change_nothing() {
        let mut p = AutopilotParams::default();
        let before = p.clone();
        assert!(matches!(
            p.set("NOPE", ParamValue::Real(1.0)),
            Err(ParamError::Unknown(_))
        ));
        assert!(matches!(
            p.set("EKF2_GPS_CTRL", ParamValue::Real(1.0)),
            Err(ParamError::WrongType { .. })
        ));
        assert!(matches!(
            p.set("MPC_TILTMAX_AIR", ParamValue::Real(95.0)),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.set("MPC_XY_P", ParamValue::Real(f32::NAN)),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.set_number("SYS_FAILURE_EN", 0.5),
            Err(ParamError::WrongType { .. })
        ));
        assert_eq!(p, before);
    }
}
