//! QGroundControl `.plan` files (JSON): mission items, `plannedHomePosition`, the geofence
//! (inclusion/exclusion circles and polygons) and rally points. Parsed from a string; every
//! error names the field (a JSON path such as `mission.items[2].params[4]`) and the reason.

use serde_json::Value;

use crate::mission::{frame, MissionItem, RawItem};
use rcaapf_mav::geo::{GeoPoint, LocalFrame};
use rcaapf_mav::world::{Obstacle, MAX_OBSTACLE_POINTS};

/// A geofence zone in WGS84.
#[derive(Debug, Clone, PartialEq)]
pub enum FenceZone {
    Circle {
        center: (f64, f64),
        radius_m: f64,
        inclusion: bool,
    },
    Polygon {
        vertices: Vec<(f64, f64)>,
        inclusion: bool,
    },
}

/// A parsed plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub home: GeoPoint,
    pub items: Vec<MissionItem>,
    /// The raw items as in the file (for upload scripts and round trips).
    pub raw_items: Vec<RawItem>,
    pub cruise_speed_m_s: Option<f64>,
    pub fence: Vec<FenceZone>,
    pub rally: Vec<GeoPoint>,
}

/// What is wrong, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("not valid JSON: {0}")]
    Json(String),
    #[error("field `{field}`: {reason}")]
    Field { field: String, reason: String },
    /// A list longer than a MAVLink MISSION_COUNT can announce.
    #[error(
        "field `{field}`: {count} items, more than the {max} a MAVLink MISSION_COUNT can carry"
    )]
    TooManyItems {
        field: &'static str,
        count: usize,
        max: usize,
    },
}

/// Most items of one list (mission, geofence or rally points): MISSION_COUNT's count is a u16.
pub const MAX_LIST_ITEMS: usize = u16::MAX as usize;

fn check_len(field: &'static str, count: usize) -> Result<(), PlanError> {
    if count > MAX_LIST_ITEMS {
        Err(PlanError::TooManyItems {
            field,
            count,
            max: MAX_LIST_ITEMS,
        })
    } else {
        Ok(())
    }
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> PlanError {
    PlanError::Field {
        field: field.into(),
        reason: reason.into(),
    }
}

fn get<'a>(v: &'a Value, key: &str, path: &str) -> Result<&'a Value, PlanError> {
    v.get(key).ok_or_else(|| err(join(path, key), "missing"))
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn num(v: &Value, path: &str) -> Result<f64, PlanError> {
    match v {
        Value::Number(n) => n.as_f64().ok_or_else(|| err(path, "not a number")),
        Value::Null => Ok(f64::NAN),
        other => Err(err(
            path,
            format!("expected a number, found {}", kind(other)),
        )),
    }
}

fn finite(v: &Value, path: &str) -> Result<f64, PlanError> {
    let x = num(v, path)?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(err(path, "must be a finite number"))
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn array<'a>(v: &'a Value, path: &str) -> Result<&'a Vec<Value>, PlanError> {
    v.as_array()
        .ok_or_else(|| err(path, format!("expected an array, found {}", kind(v))))
}

fn lat_lon(v: &Value, path: &str) -> Result<(f64, f64), PlanError> {
    let a = array(v, path)?;
    if a.len() < 2 {
        return Err(err(path, "expected [latitude, longitude]"));
    }
    let lat = finite(&a[0], &format!("{path}[0]"))?;
    let lon = finite(&a[1], &format!("{path}[1]"))?;
    if lat.abs() > 90.0 {
        return Err(err(
            format!("{path}[0]"),
            format!("latitude {lat} is outside [-90, 90]"),
        ));
    }
    if lon.abs() > 180.0 {
        return Err(err(
            format!("{path}[1]"),
            format!("longitude {lon} is outside [-180, 180]"),
        ));
    }
    Ok((lat, lon))
}

impl Plan {
    /// Parses a QGroundControl plan.
    ///
    /// # Errors
    /// [`PlanError::Json`] for malformed JSON (with line and column), [`PlanError::Field`] for
    /// a missing or invalid field, an unsupported item, a fence polygon with fewer than 3
    /// vertices or a geofence of more than [`MAX_OBSTACLE_POINTS`] circles and polygon
    /// vertices, [`PlanError::TooManyItems`] for a mission, geofence or rally list of more
    /// than [`MAX_LIST_ITEMS`] items.
    pub fn parse(text: &str) -> Result<Plan, PlanError> {
        let root: Value = serde_json::from_str(text).map_err(|e| PlanError::Json(e.to_string()))?;
        if !root.is_object() {
            return Err(err(
                "(root)",
                format!("expected an object, found {}", kind(&root)),
            ));
        }
        if let Some(ft) = root.get("fileType") {
            if ft.as_str() != Some("Plan") {
                return Err(err("fileType", "expected \"Plan\""));
            }
        }
        let mission = get(&root, "mission", "")?;
        let home_v = get(mission, "plannedHomePosition", "mission")?;
        let ha = array(home_v, "mission.plannedHomePosition")?;
        if ha.len() != 3 {
            return Err(err(
                "mission.plannedHomePosition",
                "expected [latitude, longitude, altitude]",
            ));
        }
        let (lat, lon) = lat_lon(home_v, "mission.plannedHomePosition")?;
        let alt = finite(&ha[2], "mission.plannedHomePosition[2]")?;
        let home = GeoPoint::new(lat, lon, alt);

        let cruise_speed_m_s = match mission.get("cruiseSpeed") {
            Some(v) => {
                let c = finite(v, "mission.cruiseSpeed")?;
                if c <= 0.0 {
                    return Err(err("mission.cruiseSpeed", "must be > 0"));
                }
                Some(c)
            }
            None => None,
        };

        let items_v = array(get(mission, "items", "mission")?, "mission.items")?;
        check_len("mission.items", items_v.len())?;
        let mut items = Vec::new();
        let mut raw_items = Vec::new();
        for (i, it) in items_v.iter().enumerate() {
            let path = format!("mission.items[{i}]");
            let ty = get(it, "type", &path)?
                .as_str()
                .ok_or_else(|| err(format!("{path}.type"), "expected a string"))?;
            if ty != "SimpleItem" {
                return Err(err(format!("{path}.type"), format!("unsupported item type {ty:?} (only SimpleItem; convert surveys to waypoints)")));
            }
            let command = finite(get(it, "command", &path)?, &format!("{path}.command"))?;
            let fr = finite(get(it, "frame", &path)?, &format!("{path}.frame"))?;
            let params_v = array(get(it, "params", &path)?, &format!("{path}.params"))?;
            if params_v.len() != 7 {
                return Err(err(
                    format!("{path}.params"),
                    format!("expected 7 values, found {}", params_v.len()),
                ));
            }
            let mut p = [0.0f64; 7];
            for (k, v) in params_v.iter().enumerate() {
                p[k] = num(v, &format!("{path}.params[{k}]"))?;
            }
            if !(0.0..=65535.0).contains(&command) || command.fract() != 0.0 {
                return Err(err(format!("{path}.command"), "not a MAVLink command id"));
            }
            if !(0.0..=255.0).contains(&fr) || fr.fract() != 0.0 {
                return Err(err(format!("{path}.frame"), "not a MAVLink frame"));
            }
            let raw = RawItem {
                command: command as u16,
                frame: fr as u8,
                params: [p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32],
                lat_deg: p[4],
                lon_deg: p[5],
                alt_m: p[6] as f32,
            };
            // MAV_FRAME_MISSION (2) items such as DO_CHANGE_SPEED carry no position.
            let raw_for_parse = if raw.frame == frame::MISSION {
                RawItem {
                    frame: frame::GLOBAL_RELATIVE_ALT,
                    ..raw
                }
            } else {
                raw
            };
            let item = raw_for_parse.to_item(home.alt_m).map_err(|e| {
                let field = match e {
                    crate::mission::ItemError::InvalidParam(k) => {
                        format!("{path}.params[{}]", k - 1)
                    }
                    crate::mission::ItemError::InvalidX => format!("{path}.params[4]"),
                    crate::mission::ItemError::InvalidY => format!("{path}.params[5]"),
                    crate::mission::ItemError::InvalidZ => format!("{path}.params[6]"),
                    crate::mission::ItemError::UnsupportedFrame => format!("{path}.frame"),
                    crate::mission::ItemError::Unsupported => format!("{path}.command"),
                };
                err(field, format!("{e} (command {})", raw.command))
            })?;
            items.push(item);
            raw_items.push(raw);
        }

        let mut fence = Vec::new();
        if let Some(gf) = root.get("geoFence") {
            if let Some(circles) = gf.get("circles") {
                for (i, c) in array(circles, "geoFence.circles")?.iter().enumerate() {
                    let path = format!("geoFence.circles[{i}]");
                    let circle = get(c, "circle", &path)?;
                    let center = lat_lon(
                        get(circle, "center", &format!("{path}.circle"))?,
                        &format!("{path}.circle.center"),
                    )?;
                    let radius_m = finite(
                        get(circle, "radius", &format!("{path}.circle"))?,
                        &format!("{path}.circle.radius"),
                    )?;
                    if radius_m <= 0.0 {
                        return Err(err(
                            format!("{path}.circle.radius"),
                            format!("must be > 0, got {radius_m}"),
                        ));
                    }
                    let inclusion = get(c, "inclusion", &path)?.as_bool().ok_or_else(|| {
                        err(format!("{path}.inclusion"), "expected true or false")
                    })?;
                    fence.push(FenceZone::Circle {
                        center,
                        radius_m,
                        inclusion,
                    });
                }
            }
            if let Some(polys) = gf.get("polygons") {
                for (i, pv) in array(polys, "geoFence.polygons")?.iter().enumerate() {
                    let path = format!("geoFence.polygons[{i}]");
                    let verts_v = array(get(pv, "polygon", &path)?, &format!("{path}.polygon"))?;
                    if verts_v.len() < 3 {
                        return Err(err(
                            format!("{path}.polygon"),
                            format!(
                                "a polygon needs at least 3 vertices, found {}",
                                verts_v.len()
                            ),
                        ));
                    }
                    let vertices = verts_v
                        .iter()
                        .enumerate()
                        .map(|(k, v)| lat_lon(v, &format!("{path}.polygon[{k}]")))
                        .collect::<Result<Vec<_>, _>>()?;
                    let inclusion = get(pv, "inclusion", &path)?.as_bool().ok_or_else(|| {
                        err(format!("{path}.inclusion"), "expected true or false")
                    })?;
                    fence.push(FenceZone::Polygon {
                        vertices,
                        inclusion,
                    });
                }
            }
        }
        // The planners' limit (rcaapf_mav::world): the companion plans around every zone.
        let circles = fence
            .iter()
            .filter(|z| matches!(z, FenceZone::Circle { .. }))
            .count();
        if circles > MAX_OBSTACLE_POINTS {
            return Err(err(
                "geoFence.circles",
                format!("{circles} circles, at most {MAX_OBSTACLE_POINTS} are allowed"),
            ));
        }
        let mut points = circles;
        for (i, z) in fence.iter().enumerate() {
            let FenceZone::Polygon { vertices, .. } = z else {
                continue;
            };
            points += vertices.len();
            if points > MAX_OBSTACLE_POINTS {
                return Err(err(
                    format!("geoFence.polygons[{}].polygon", i - circles),
                    format!(
                        "{circles} circles and {} polygon vertices up to here, at most \
                         {MAX_OBSTACLE_POINTS} circles and vertices are allowed in all",
                        points - circles
                    ),
                ));
            }
        }
        // The vehicle's fence list holds a circle as one item and a polygon as one per vertex.
        let fence_items = fence
            .iter()
            .map(|z| match z {
                FenceZone::Circle { .. } => 1,
                FenceZone::Polygon { vertices, .. } => vertices.len(),
            })
            .sum();
        check_len("geoFence", fence_items)?;
        let mut rally = Vec::new();
        if let Some(rp) = root.get("rallyPoints").and_then(|r| r.get("points")) {
            for (i, p) in array(rp, "rallyPoints.points")?.iter().enumerate() {
                let path = format!("rallyPoints.points[{i}]");
                let (lat, lon) = lat_lon(p, &path)?;
                let alt = array(p, &path)?
                    .get(2)
                    .map(|a| finite(a, &format!("{path}[2]")))
                    .transpose()?
                    .unwrap_or(0.0);
                rally.push(GeoPoint::new(lat, lon, alt));
            }
        }
        check_len("rallyPoints.points", rally.len())?;
        Ok(Plan {
            home,
            items,
            raw_items,
            cruise_speed_m_s,
            fence,
            rally,
        })
    }

    /// The exclusion zones as obstacles in the local frame around `frame`'s home.
    pub fn obstacles(&self, frame: &LocalFrame) -> Vec<Obstacle> {
        let alt = frame.home().alt_m;
        let ne = |(lat, lon): (f64, f64)| frame.to_ned(GeoPoint::new(lat, lon, alt)).xy();
        self.fence
            .iter()
            .filter_map(|z| match z {
                FenceZone::Circle {
                    center,
                    radius_m,
                    inclusion: false,
                } => Some(Obstacle::Circle {
                    center_ne_m: ne(*center),
                    radius_m: *radius_m,
                }),
                FenceZone::Polygon {
                    vertices,
                    inclusion: false,
                } => Some(Obstacle::Polygon {
                    vertices_ne_m: vertices.iter().map(|v| ne(*v)).collect(),
                }),
                _ => None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"{
      "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
      "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5, "hoverSpeed": 5,
        "plannedHomePosition": [47.397742, 8.545594, 488],
        "items": [
          {"type": "SimpleItem", "autoContinue": true, "command": 22, "doJumpId": 1, "frame": 3, "params": [0, 0, 0, null, 47.397742, 8.545594, 30]},
          {"type": "SimpleItem", "autoContinue": true, "command": 16, "doJumpId": 2, "frame": 3, "params": [0, 2, 0, null, 47.3986, 8.5456, 30]},
          {"type": "SimpleItem", "autoContinue": true, "command": 178, "doJumpId": 3, "frame": 2, "params": [1, 8, -1, 0, 0, 0, 0]},
          {"type": "SimpleItem", "autoContinue": true, "command": 21, "doJumpId": 4, "frame": 3, "params": [0, 0, 0, null, 47.3986, 8.5460, 0]}
        ]},
      "geoFence": {"version": 2,
        "circles": [{"circle": {"center": [47.3982, 8.5456], "radius": 10}, "inclusion": false, "version": 1}],
        "polygons": [{"polygon": [[47.3990, 8.5450], [47.3990, 8.5452], [47.3992, 8.5452]], "inclusion": false, "version": 1}]},
      "rallyPoints": {"version": 2, "points": [[47.3980, 8.5450, 20]]}
    }"#;

    #[test]
    fn parses_a_qgc_plan() {
        let p = Plan::parse(PLAN).unwrap();
        assert_eq!(p.items.len(), 4);
        assert_eq!(
            p.items[0],
            MissionItem::Takeoff {
                alt_rel_m: Some(30.0)
            }
        );
        assert_eq!(
            p.items[2],
            MissionItem::ChangeSpeed {
                speed_m_s: Some(8.0)
            }
        );
        assert_eq!(p.fence.len(), 2);
        let obs = p.obstacles(&LocalFrame::new(p.home));
        match &obs[0] {
            Obstacle::Circle {
                center_ne_m,
                radius_m,
            } => {
                assert!((center_ne_m.x - 50.5).abs() < 1.0 && *radius_m == 10.0);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(p.rally.len(), 1);
    }

    #[test]
    fn malformed_plans_name_the_field() {
        let cases = [
            (
                PLAN.replace(
                    "\"plannedHomePosition\": [47.397742, 8.545594, 488]",
                    "\"plannedHomePosition\": [47.397742, 8.545594]",
                ),
                "mission.plannedHomePosition",
            ),
            (
                PLAN.replace("47.3986, 8.5456, 30", "147.3986, 8.5456, 30"),
                "mission.items[1].params[4]",
            ),
            (
                PLAN.replace("\"command\": 16", "\"command\": 31000"),
                "mission.items[1].command",
            ),
            (
                PLAN.replace("[0, 2, 0, null, 47.3986", "[0, -2, 0, null, 47.3986"),
                "mission.items[1].params[1]",
            ),
            (
                PLAN.replace("\"radius\": 10", "\"radius\": -1"),
                "geoFence.circles[0].circle.radius",
            ),
            (
                PLAN.replace(
                    "[[47.3990, 8.5450], [47.3990, 8.5452], [47.3992, 8.5452]]",
                    "[[47.3990, 8.5450], [47.3990, 8.5452]]",
                ),
                "geoFence.polygons[0].polygon",
            ),
            (
                PLAN.replace(
                    "\"type\": \"SimpleItem\", \"autoContinue\": true, \"command\": 22",
                    "\"type\": \"ComplexItem\", \"autoContinue\": true, \"command\": 22",
                ),
                "mission.items[0].type",
            ),
            (
                PLAN.replace(
                    "\"frame\": 3, \"params\": [0, 2",
                    "\"frame\": \"x\", \"params\": [0, 2",
                ),
                "mission.items[1].frame",
            ),
        ];
        for (text, field) in cases {
            match Plan::parse(&text) {
                Err(PlanError::Field { field: f, .. }) => assert_eq!(f, field),
                other => panic!("expected an error at {field}, got {other:?}"),
            }
        }
        assert!(matches!(
            Plan::parse("{\"mission\": "),
            Err(PlanError::Json(_))
        ));
        assert!(matches!(Plan::parse("[]"), Err(PlanError::Field { .. })));
    }
}
