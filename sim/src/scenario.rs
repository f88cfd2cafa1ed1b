//! Scenario files (TOML; documented in `docs/formats.md`): which `.plan` to fly, the
//! ground base stations, sensor/radio/wind models, GPS faults, parameter overrides and the
//! seed. Parsed from strings: the caller supplies the file text and a resolver for the plan
//! it names, so the binary can serve files from disk or from the embedded defaults.

use std::collections::BTreeMap;

use nalgebra::{Vector2, Vector3};

use crate::dynamics::{Airframe, AIR_DENSITY_KG_M3};
use crate::faults::GpsFault;
use crate::qgc_plan::{Plan, PlanError};
use crate::runner::{SimConfig, WindParams};
use crate::sensors::{BaroParams, GpsParams, ImuParams, MagParams, RadioParams};
use rcaapf_mav::geo::{GeoPoint, LocalFrame};
use rcaapf_mav::world::{Area, Gbs, PathLoss, World};

/// A ground base station as written in a scenario: local (north/east) or WGS84 (lat/lon).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GbsSpec {
    pub id: u8,
    #[serde(default)]
    pub north_m: Option<f64>,
    #[serde(default)]
    pub east_m: Option<f64>,
    #[serde(default)]
    pub lat_deg: Option<f64>,
    #[serde(default)]
    pub lon_deg: Option<f64>,
    /// Antenna height above home (m). Default 10.
    #[serde(default = "default_gbs_up")]
    pub up_m: f64,
    /// Received power at 1 m (dBm). Default -30.
    #[serde(default = "default_p0")]
    pub p0_dbm: f64,
    /// Path-loss exponent. Default 2.0.
    #[serde(default = "default_alpha")]
    pub alpha: f64,
}

fn default_gbs_up() -> f64 {
    10.0
}
fn default_p0() -> f64 {
    -30.0
}
fn default_alpha() -> f64 {
    2.0
}
fn default_physics() -> f64 {
    crate::runner::DEFAULT_PHYSICS_HZ
}
fn default_duration() -> f64 {
    1800.0
}

/// The scenario file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Path of the `.plan`, relative to the scenario file.
    pub plan: String,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_physics")]
    pub physics_hz: f64,
    #[serde(default = "default_duration")]
    pub max_duration_s: f64,
    #[serde(default)]
    pub initial_yaw_deg: f64,
    /// Flight area in local NED; default: the bounding box of home, mission, fence and GBSs
    /// grown by 100 m.
    #[serde(default)]
    pub area: Option<Area>,
    #[serde(default)]
    pub gbs: Vec<GbsSpec>,
    #[serde(default)]
    pub airframe: Airframe,
    #[serde(default)]
    pub imu: ImuParams,
    #[serde(default)]
    pub baro: BaroParams,
    #[serde(default)]
    pub mag: MagParams,
    #[serde(default)]
    pub gps: GpsParams,
    #[serde(default)]
    pub radio: RadioParams,
    #[serde(default)]
    pub wind: WindParams,
    #[serde(default)]
    pub faults: Vec<GpsFault>,
    /// PX4 parameter overrides by name, e.g. `MPC_XY_CRUISE = 8.0`.
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("{0}")]
    Toml(String),
    #[error("field `{field}`: {reason}")]
    Field { field: String, reason: String },
    #[error("plan {path}: {source}")]
    Plan { path: String, source: PlanError },
    #[error("plan {path}: {reason}")]
    PlanUnreadable { path: String, reason: String },
}

fn field(f: impl Into<String>, r: impl Into<String>) -> ScenarioError {
    ScenarioError::Field {
        field: f.into(),
        reason: r.into(),
    }
}

fn check_positive(name: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(field(name, format!("must be a positive number, got {v}")))
    }
}

fn check_nonneg(name: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(field(
            name,
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

/// `v` in `[lo, hi]` (so finite), or an error naming `name` and the range.
fn check_in(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), ScenarioError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(field(
            name,
            format!("must be in [{lo}, {hi}], got {}", crate::faults::Shown(v)),
        ))
    }
}

/// Largest distance from home a scenario's positions may have (m): 1000 km, far beyond any
/// flight, small enough for the local frame's arithmetic.
pub const MAX_DISTANCE_M: f64 = 1e6;

impl Scenario {
    /// Parses the TOML text.
    ///
    /// # Errors
    /// [`ScenarioError::Toml`] (with line, column and key) for syntax errors, unknown keys
    /// and wrong types.
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        toml::from_str(text).map_err(|e| ScenarioError::Toml(e.to_string().trim_end().to_string()))
    }

    fn validate(&self) -> Result<(), ScenarioError> {
        let physics = crate::runner::PHYSICS_HZ_RANGE;
        check_in(
            "physics_hz",
            self.physics_hz,
            *physics.start(),
            *physics.end(),
        )?;
        check_positive("max_duration_s", self.max_duration_s)?;
        check_in("initial_yaw_deg", self.initial_yaw_deg, -360.0, 360.0)?;
        self.airframe
            .validate()
            .map_err(|e| field("airframe", e.to_string()))?;
        for (n, v) in [
            ("airframe.drag_coeff", self.airframe.drag_coeff),
            ("airframe.rotor_drag_per_s", self.airframe.rotor_drag_per_s),
            ("airframe.rot_damping", self.airframe.rot_damping),
        ] {
            check_nonneg(n, v)?;
        }
        // The sensors sample at most once per physics step.
        for (n, v) in [
            ("imu.rate_hz", self.imu.rate_hz),
            ("gps.rate_hz", self.gps.rate_hz),
            ("baro.rate_hz", self.baro.rate_hz),
            ("mag.rate_hz", self.mag.rate_hz),
        ] {
            if !(v > 0.0 && v <= self.physics_hz) {
                return Err(field(
                    n,
                    format!(
                        "must be a positive number up to physics_hz, in (0, {}], got {v}",
                        self.physics_hz
                    ),
                ));
            }
        }
        for (n, v) in [
            ("imu.accel_noise_m_s2", self.imu.accel_noise_m_s2),
            ("imu.gyro_noise_rad_s", self.imu.gyro_noise_rad_s),
            (
                "imu.accel_bias_rw_m_s2_sqrt_s",
                self.imu.accel_bias_rw_m_s2_sqrt_s,
            ),
            (
                "imu.gyro_bias_rw_rad_s_sqrt_s",
                self.imu.gyro_bias_rw_rad_s_sqrt_s,
            ),
            ("imu.accel_bias_init_m_s2", self.imu.accel_bias_init_m_s2),
            ("imu.gyro_bias_init_rad_s", self.imu.gyro_bias_init_rad_s),
        ] {
            check_nonneg(n, v)?;
        }
        for (n, v) in [
            ("gps.latency_s", self.gps.latency_s),
            ("gps.sigma_h_m", self.gps.sigma_h_m),
            ("gps.sigma_v_m", self.gps.sigma_v_m),
            ("gps.tau_s", self.gps.tau_s),
            ("gps.white_m", self.gps.white_m),
            ("gps.vel_sigma_m_s", self.gps.vel_sigma_m_s),
        ] {
            check_nonneg(n, v)?;
        }
        if self.gps.latency_s > 1.0 {
            return Err(field("gps.latency_s", "must be <= 1 s"));
        }
        check_nonneg("baro.noise_m", self.baro.noise_m)?;
        check_nonneg("baro.drift_m", self.baro.drift_m)?;
        check_positive("baro.drift_tau_s", self.baro.drift_tau_s)?;
        check_nonneg("mag.heading_noise_rad", self.mag.heading_noise_rad)?;
        check_nonneg("radio.rate_hz", self.radio.rate_hz)?;
        for (n, v) in [
            ("radio.sigma_los_db", self.radio.sigma_los_db),
            ("radio.sigma_nlos_db", self.radio.sigma_nlos_db),
            ("radio.nlos_extra_db", self.radio.nlos_extra_db),
            ("radio.corr_dist_m", self.radio.corr_dist_m),
            ("radio.los_a", self.radio.los_a),
            ("radio.los_b", self.radio.los_b),
        ] {
            check_nonneg(n, v)?;
        }
        for (n, v) in [
            ("wind.north_m_s", self.wind.north_m_s),
            ("wind.east_m_s", self.wind.east_m_s),
            ("wind.down_m_s", self.wind.down_m_s),
        ] {
            if !v.is_finite() {
                return Err(field(n, format!("must be a finite number, got {v}")));
            }
        }
        check_nonneg("wind.gust_sigma_m_s", self.wind.gust_sigma_m_s)?;
        check_positive("wind.gust_tau_s", self.wind.gust_tau_s)?;
        let mut ids = std::collections::BTreeSet::new();
        for (i, g) in self.gbs.iter().enumerate() {
            let f = |k: &str| format!("gbs[{i}].{k}");
            if !ids.insert(g.id) {
                return Err(field(f("id"), format!("duplicate GBS id {}", g.id)));
            }
            let local = g.north_m.is_some() || g.east_m.is_some();
            let geo = g.lat_deg.is_some() || g.lon_deg.is_some();
            match (local, geo) {
                (true, true) => {
                    return Err(field(
                        format!("gbs[{i}]"),
                        "give either north_m/east_m or lat_deg/lon_deg, not both",
                    ))
                }
                (false, false) => {
                    return Err(field(
                        format!("gbs[{i}]"),
                        "needs north_m/east_m or lat_deg/lon_deg",
                    ))
                }
                (true, false) if g.north_m.is_none() || g.east_m.is_none() => {
                    return Err(field(format!("gbs[{i}]"), "needs both north_m and east_m"))
                }
                (false, true) if g.lat_deg.is_none() || g.lon_deg.is_none() => {
                    return Err(field(format!("gbs[{i}]"), "needs both lat_deg and lon_deg"))
                }
                _ => {}
            }
            for (k, v) in [
                ("north_m", g.north_m),
                ("east_m", g.east_m),
                ("lat_deg", g.lat_deg),
                ("lon_deg", g.lon_deg),
            ] {
                if let Some(v) = v {
                    if !v.is_finite() {
                        return Err(field(f(k), format!("must be a finite number, got {v}")));
                    }
                }
            }
            if g.lat_deg.is_some_and(|v| v.abs() > 90.0) {
                return Err(field(f("lat_deg"), "outside [-90, 90]"));
            }
            if g.lon_deg.is_some_and(|v| v.abs() > 180.0) {
                return Err(field(f("lon_deg"), "outside [-180, 180]"));
            }
            for (k, v) in [("north_m", g.north_m), ("east_m", g.east_m)] {
                if let Some(v) = v {
                    check_in(&f(k), v, -MAX_DISTANCE_M, MAX_DISTANCE_M)?;
                }
            }
            if !g.p0_dbm.is_finite() {
                return Err(field(
                    f("p0_dbm"),
                    format!("must be a finite number, got {}", g.p0_dbm),
                ));
            }
            check_positive(&f("alpha"), g.alpha)?;
            check_in(&f("up_m"), g.up_m, 0.0, MAX_DISTANCE_M)?;
        }
        for (i, flt) in self.faults.iter().enumerate() {
            flt.validate_at(self.physics_hz)
                .map_err(|r| field(format!("faults[{i}]"), r.to_string()))?;
        }
        for (name, v) in &self.params {
            if !v.is_finite() {
                return Err(field(
                    format!("params.{name}"),
                    format!("must be a finite number, got {v}"),
                ));
            }
        }
        if let Some(a) = &self.area {
            for (n, v) in [
                ("area.north_min_m", a.north_min_m),
                ("area.north_max_m", a.north_max_m),
                ("area.east_min_m", a.east_min_m),
                ("area.east_max_m", a.east_max_m),
                ("area.alt_max_m", a.alt_max_m),
            ] {
                check_in(n, v, -MAX_DISTANCE_M, MAX_DISTANCE_M)?;
            }
            if !(a.north_min_m < a.north_max_m && a.east_min_m < a.east_max_m && a.alt_max_m > 0.0)
            {
                return Err(field(
                    "area",
                    "needs north_min_m < north_max_m, east_min_m < east_max_m and alt_max_m > 0",
                ));
            }
        }
        Ok(())
    }

    /// Builds the run configuration; `resolve_plan` returns the text of the plan this
    /// scenario names (the caller decides where files come from).
    ///
    /// # Errors
    /// Any invalid field, an unreadable or malformed plan, an unknown or out-of-range
    /// parameter, or a plan with no mission items.
    pub fn to_config<E: std::fmt::Display>(
        &self,
        resolve_plan: impl Fn(&str) -> Result<String, E>,
    ) -> Result<SimConfig, ScenarioError> {
        self.validate()?;
        let text = resolve_plan(&self.plan).map_err(|e| ScenarioError::PlanUnreadable {
            path: self.plan.clone(),
            reason: e.to_string(),
        })?;
        let plan = Plan::parse(&text).map_err(|source| ScenarioError::Plan {
            path: self.plan.clone(),
            source,
        })?;
        if plan.items.is_empty() {
            return Err(ScenarioError::Plan {
                path: self.plan.clone(),
                source: PlanError::Field {
                    field: "mission.items".into(),
                    reason: "the mission is empty".into(),
                },
            });
        }
        let frame = LocalFrame::new(plan.home);
        let gbs: Vec<Gbs> = self
            .gbs
            .iter()
            .map(|g| {
                let ne = match (g.north_m, g.east_m, g.lat_deg, g.lon_deg) {
                    (Some(n), Some(e), _, _) => Vector3::new(n, e, 0.0),
                    (_, _, Some(lat), Some(lon)) => {
                        frame.to_ned(GeoPoint::new(lat, lon, plan.home.alt_m))
                    }
                    _ => Vector3::zeros(),
                };
                Gbs {
                    id: g.id,
                    pos_ned_m: Vector3::new(ne.x, ne.y, -g.up_m),
                    path_loss: PathLoss {
                        p0_dbm: g.p0_dbm,
                        alpha: g.alpha,
                    },
                }
            })
            .collect();
        let obstacles = plan.obstacles(&frame);
        let mut params = crate::params::AutopilotParams::default();
        if self.airframe.drag_coeff > 0.0 {
            // The vehicle's drag as PX4 states it (EKF2_BCOEF_*), unless [params] says otherwise.
            let bcoef = (0.5 * AIR_DENSITY_KG_M3 * self.airframe.mass_kg
                / self.airframe.drag_coeff)
                .clamp(1.0, 200.0);
            params.ekf.bcoef_x = bcoef;
            params.ekf.bcoef_y = bcoef;
        }
        params.ekf.mcoef = self.airframe.rotor_drag_per_s.clamp(0.0, 1.0);
        if let Some(c) = plan.cruise_speed_m_s {
            params.pos.xy_cruise = c.clamp(3.0, 20.0);
        }
        for (name, v) in &self.params {
            params
                .set_number(name, *v)
                .map_err(|e| field(format!("params.{name}"), e.to_string()))?;
        }
        let area = match self.area {
            Some(a) => a,
            None => {
                let mut pts: Vec<Vector2<f64>> = vec![Vector2::zeros()];
                let home = plan.home;
                for it in &plan.items {
                    if let Some(p) = it.position() {
                        pts.push(frame.to_ned(p.to_geo(&home)).xy());
                    }
                }
                for g in &gbs {
                    pts.push(g.pos_ned_m.xy());
                }
                for o in &obstacles {
                    match o {
                        rcaapf_mav::world::Obstacle::Circle { center_ne_m, .. } => {
                            pts.push(*center_ne_m)
                        }
                        rcaapf_mav::world::Obstacle::Polygon { vertices_ne_m } => {
                            pts.extend(vertices_ne_m.iter().copied())
                        }
                    }
                }
                let (lo, hi) = rcaapf_mav::world::padded_bounds(&pts, 100.0)
                    .unwrap_or((Vector2::zeros(), Vector2::zeros()));
                Area {
                    north_min_m: lo.x,
                    north_max_m: hi.x,
                    east_min_m: lo.y,
                    east_max_m: hi.y,
                    alt_max_m: 500.0,
                }
            }
        };
        let mut cfg = SimConfig::new(
            plan.home,
            World {
                obstacles,
                gbs,
                area,
            },
            plan.items.clone(),
        );
        cfg.seed = self.seed;
        cfg.physics_hz = self.physics_hz;
        cfg.max_duration_s = self.max_duration_s;
        cfg.initial_yaw_rad = self.initial_yaw_deg.to_radians();
        cfg.airframe = self.airframe.clone();
        cfg.imu = self.imu.clone();
        cfg.baro = self.baro.clone();
        cfg.mag = self.mag.clone();
        cfg.gps = self.gps.clone();
        cfg.radio = self.radio.clone();
        cfg.wind = self.wind.clone();
        cfg.params = params;
        cfg.faults = self.faults.clone();
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"{"fileType":"Plan","mission":{"plannedHomePosition":[47.0,8.0,400],"items":[
        {"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.0005,8.0,20]}]},
        "geoFence":{"circles":[{"circle":{"center":[47.0002,8.0003],"radius":5},"inclusion":false}],"polygons":[]}}"#;

    fn resolve(name: &str) -> Result<String, std::io::Error> {
        if name == "p.plan" {
            Ok(PLAN.to_string())
        } else {
            Err(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no such file",
            ))
        }
    }

    #[test]
    fn scenario_builds_a_config() {
        let s = Scenario::parse(
            r#"
            plan = "p.plan"
            seed = 42
            [[gbs]]
            id = 1
            north_m = 0
            east_m = 100
            [[faults]]
            kind = "offset"
            onset_s = 30
            north_m = 20
            east_m = 0
            [params]
            MPC_XY_CRUISE = 7.0
            EKF2_GPS_CTRL = 7
            "#,
        )
        .unwrap();
        let c = s.to_config(resolve).unwrap();
        assert_eq!(c.seed, 42);
        assert_eq!(c.world.gbs[0].pos_ned_m, Vector3::new(0.0, 100.0, -10.0));
        assert_eq!(c.world.obstacles.len(), 1);
        assert_eq!(c.params.pos.xy_cruise, 7.0);
        assert_eq!(c.faults.len(), 1);
        assert!(c.world.area.contains(&Vector3::new(55.0, 0.0, -20.0)));
    }

    #[test]
    fn bad_scenarios_name_the_field() {
        let bad = |text: &str| {
            Scenario::parse(text)
                .and_then(|s| s.to_config(resolve).map(|_| ()))
                .unwrap_err()
                .to_string()
        };
        assert!(bad("plan = \"p.plan\"\nbogus = 1").contains("bogus"));
        assert!(bad("plan = \"p.plan\"\n[gps]\nrate_hz = -5").contains("gps.rate_hz"));
        assert!(bad("plan = \"p.plan\"\n[[faults]]\nkind = \"jam\"\nonset_s = 1").contains("jam"));
        assert!(
            bad("plan = \"p.plan\"\n[[faults]]\nkind = \"delay\"\nonset_s = 1\ndelay_s = 0")
                .contains("faults[0]")
        );
        assert!(bad("plan = \"p.plan\"\n[params]\nNOT_A_PARAM = 1").contains("params.NOT_A_PARAM"));
        assert!(bad("plan = \"p.plan\"\n[params]\nMPC_TILTMAX_AIR = 120").contains("outside"));
        assert!(bad("plan = \"missing.plan\"").contains("missing.plan"));
        assert!(bad("plan = \"p.plan\"\n[[gbs]]\nid = 1\nnorth_m = 3").contains("gbs[0]"));
        assert!(bad("plan = 3").contains("plan"));
    }
}
