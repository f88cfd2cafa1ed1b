//! Mission items as MAVLink defines them (MAV_CMD_NAV_*, DO_CHANGE_SPEED), typed.
//!
//! Positions are WGS84 with altitude relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT), the
//! frame QGroundControl plans in; `None` lat/lon means "where the vehicle is" (MAVLink NaN).

use rcaapf_mav::geo::GeoPoint;

/// MAVLink command ids of the supported items.
pub mod cmd {
    pub const NAV_WAYPOINT: u16 = 16;
    pub const NAV_LOITER_TIME: u16 = 19;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const DO_CHANGE_SPEED: u16 = 178;
    pub const FENCE_POLYGON_VERTEX_INCLUSION: u16 = 5001;
    pub const FENCE_POLYGON_VERTEX_EXCLUSION: u16 = 5002;
    pub const FENCE_CIRCLE_INCLUSION: u16 = 5003;
    pub const FENCE_CIRCLE_EXCLUSION: u16 = 5004;
}

/// A horizontal position with altitude above home (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_rel_m: f64,
}

impl RelPoint {
    pub fn to_geo(self, home: &GeoPoint) -> GeoPoint {
        GeoPoint::new(self.lat_deg, self.lon_deg, home.alt_m + self.alt_rel_m)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum MissionItem {
    /// NAV_TAKEOFF: climb to `alt_rel_m` above home (None: `MIS_TAKEOFF_ALT`).
    Takeoff { alt_rel_m: Option<f64> },
    /// NAV_WAYPOINT: param1 hold (s), param2 acceptance radius (m; None: `NAV_ACC_RAD`),
    /// param4 yaw (deg; None, MAVLink NaN: face the direction of travel).
    Waypoint {
        pos: RelPoint,
        hold_s: f64,
        acceptance_m: Option<f64>,
        yaw_deg: Option<f64>,
    },
    /// NAV_LOITER_TIME: hold at `pos` for `time_s`.
    LoiterTime { pos: RelPoint, time_s: f64 },
    /// NAV_LAND at a position (None: where the vehicle is).
    Land { lat_lon_deg: Option<(f64, f64)> },
    /// NAV_RETURN_TO_LAUNCH.
    ReturnToLaunch,
    /// DO_CHANGE_SPEED: new horizontal cruise speed (m/s; None keeps the current one).
    ChangeSpeed { speed_m_s: Option<f64> },
}

impl MissionItem {
    pub fn command(&self) -> u16 {
        match self {
            MissionItem::Takeoff { .. } => cmd::NAV_TAKEOFF,
            MissionItem::Waypoint { .. } => cmd::NAV_WAYPOINT,
            MissionItem::LoiterTime { .. } => cmd::NAV_LOITER_TIME,
            MissionItem::Land { .. } => cmd::NAV_LAND,
            MissionItem::ReturnToLaunch => cmd::NAV_RETURN_TO_LAUNCH,
            MissionItem::ChangeSpeed { .. } => cmd::DO_CHANGE_SPEED,
        }
    }

    /// The position this item flies to, if it has one.
    pub fn position(&self) -> Option<RelPoint> {
        match self {
            MissionItem::Waypoint { pos, .. } | MissionItem::LoiterTime { pos, .. } => Some(*pos),
            _ => None,
        }
    }
}

/// Why a raw MAVLink item cannot become a [`MissionItem`] (maps to MAV_MISSION_RESULT).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ItemError {
    #[error("unsupported command")]
    Unsupported,
    #[error("unsupported frame")]
    UnsupportedFrame,
    #[error("invalid param{0}")]
    InvalidParam(u8),
    #[error("invalid x (latitude)")]
    InvalidX,
    #[error("invalid y (longitude)")]
    InvalidY,
    #[error("invalid z (altitude)")]
    InvalidZ,
}

/// MAVLink frames accepted for mission positions.
pub mod frame {
    pub const GLOBAL: u8 = 0;
    pub const MISSION: u8 = 2;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
}

/// A raw mission item as MAVLink and QGroundControl carry it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawItem {
    pub command: u16,
    pub frame: u8,
    pub params: [f32; 4],
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f32,
}

impl RawItem {
    /// Converts to a typed item; `home_alt_m` turns absolute altitudes into relative ones.
    ///
    /// # Errors
    /// [`ItemError`] for NaN or out-of-range values, unsupported commands and frames.
    pub fn to_item(&self, home_alt_m: f64) -> Result<MissionItem, ItemError> {
        let p = self.params;
        let rel_alt = || -> Result<f64, ItemError> {
            if !self.alt_m.is_finite() {
                return Err(ItemError::InvalidZ);
            }
            match self.frame {
                frame::GLOBAL_RELATIVE_ALT | frame::GLOBAL_RELATIVE_ALT_INT => {
                    Ok(self.alt_m as f64)
                }
                frame::GLOBAL | frame::GLOBAL_INT => Ok(self.alt_m as f64 - home_alt_m),
                _ => Err(ItemError::UnsupportedFrame),
            }
        };
        let pos = || -> Result<RelPoint, ItemError> {
            // The frame first: in an unsupported frame x/y are not latitude/longitude.
            if !matches!(
                self.frame,
                frame::GLOBAL
                    | frame::GLOBAL_INT
                    | frame::GLOBAL_RELATIVE_ALT
                    | frame::GLOBAL_RELATIVE_ALT_INT
            ) {
                return Err(ItemError::UnsupportedFrame);
            }
            if !(self.lat_deg.is_finite() && self.lat_deg.abs() <= 90.0) {
                return Err(ItemError::InvalidX);
            }
            if !(self.lon_deg.is_finite() && self.lon_deg.abs() <= 180.0) {
                return Err(ItemError::InvalidY);
            }
            Ok(RelPoint {
                lat_deg: self.lat_deg,
                lon_deg: self.lon_deg,
                alt_rel_m: rel_alt()?,
            })
        };
        let nonneg = |i: usize| -> Result<f64, ItemError> {
            let v = p[i];
            if v.is_nan() {
                Ok(0.0)
            } else if v >= 0.0 && v.is_finite() {
                Ok(v as f64)
            } else {
                Err(ItemError::InvalidParam(i as u8 + 1))
            }
        };
        match self.command {
            cmd::NAV_WAYPOINT => {
                let hold_s = nonneg(0)?;
                let acc = nonneg(1)?;
                let yaw = p[3];
                if yaw.is_infinite() {
                    return Err(ItemError::InvalidParam(4));
                }
                Ok(MissionItem::Waypoint {
                    pos: pos()?,
                    hold_s,
                    acceptance_m: (acc > 0.0).then_some(acc),
                    yaw_deg: yaw.is_finite().then_some(yaw as f64),
                })
            }
            cmd::NAV_LOITER_TIME => Ok(MissionItem::LoiterTime {
                time_s: nonneg(0)?,
                pos: pos()?,
            }),
            cmd::NAV_TAKEOFF => {
                let alt = rel_alt()?;
                Ok(MissionItem::Takeoff {
                    alt_rel_m: (alt > 0.0).then_some(alt),
                })
            }
            cmd::NAV_LAND => {
                let both_nan = self.lat_deg.is_nan() && self.lon_deg.is_nan();
                let zero = self.lat_deg == 0.0 && self.lon_deg == 0.0;
                if both_nan || zero {
                    Ok(MissionItem::Land { lat_lon_deg: None })
                } else {
                    let p = pos()?;
                    Ok(MissionItem::Land {
                        lat_lon_deg: Some((p.lat_deg, p.lon_deg)),
                    })
                }
            }
            cmd::NAV_RETURN_TO_LAUNCH => Ok(MissionItem::ReturnToLaunch),
            cmd::DO_CHANGE_SPEED => {
                let v = p[1];
                if v.is_nan() || v == -1.0 {
                    Ok(MissionItem::ChangeSpeed { speed_m_s: None })
                } else if v > 0.0 && v.is_finite() && v <= 50.0 {
                    Ok(MissionItem::ChangeSpeed {
                        speed_m_s: Some(v as f64),
                    })
                } else {
                    Err(ItemError::InvalidParam(2))
                }
            }
            _ => Err(ItemError::Unsupported),
        }
    }
}

impl MissionItem {
    /// Back to the raw form (for mission download), relative-altitude frame.
    pub fn to_raw(&self) -> RawItem {
        let nan = f32::NAN;
        let base = RawItem {
            command: self.command(),
            frame: frame::GLOBAL_RELATIVE_ALT,
            params: [0.0, 0.0, 0.0, nan],
            lat_deg: 0.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        };
        match *self {
            MissionItem::Takeoff { alt_rel_m } => RawItem {
                alt_m: alt_rel_m.unwrap_or(0.0) as f32,
                lat_deg: f64::NAN,
                lon_deg: f64::NAN,
                ..base
            },
            MissionItem::Waypoint {
                pos,
                hold_s,
                acceptance_m,
                yaw_deg,
            } => RawItem {
                params: [
                    hold_s as f32,
                    acceptance_m.unwrap_or(0.0) as f32,
                    0.0,
                    yaw_deg.map(|y| y as f32).unwrap_or(nan),
                ],
                lat_deg: pos.lat_deg,
                lon_deg: pos.lon_deg,
                alt_m: pos.alt_rel_m as f32,
                ..base
            },
            MissionItem::LoiterTime { pos, time_s } => RawItem {
                params: [time_s as f32, 0.0, 0.0, nan],
                lat_deg: pos.lat_deg,
                lon_deg: pos.lon_deg,
                alt_m: pos.alt_rel_m as f32,
                ..base
            },
            MissionItem::Land { lat_lon_deg } => {
                let (lat, lon) = lat_lon_deg.unwrap_or((f64::NAN, f64::NAN));
                RawItem {
                    lat_deg: lat,
                    lon_deg: lon,
                    ..base
                }
            }
            MissionItem::ReturnToLaunch => base,
            MissionItem::ChangeSpeed { speed_m_s } => RawItem {
                params: [1.0, speed_m_s.map(|v| v as f32).unwrap_or(-1.0), -1.0, 0.0],
                ..base
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(lat: f64, lon: f64, alt: f32) -> RawItem {
        RawItem {
            command: cmd::NAV_WAYPOINT,
            frame: frame::GLOBAL_RELATIVE_ALT,
            params: [0.0, 3.0, 0.0, f32::NAN],
            lat_deg: lat,
            lon_deg: lon,
            alt_m: alt,
        }
    }

    #[test]
    fn raw_items_round_trip_and_invalid_ones_are_rejected() {
        let item = wp(47.3, 8.5, 30.0).to_item(488.0).unwrap();
        assert_eq!(
            item,
            MissionItem::Waypoint {
                pos: RelPoint {
                    lat_deg: 47.3,
                    lon_deg: 8.5,
                    alt_rel_m: 30.0
                },
                hold_s: 0.0,
                acceptance_m: Some(3.0),
                yaw_deg: None
            }
        );
        assert_eq!(item.to_raw().to_item(488.0).unwrap(), item);
        assert_eq!(
            wp(f64::NAN, 8.5, 30.0).to_item(0.0),
            Err(ItemError::InvalidX)
        );
        assert_eq!(wp(47.0, 181.0, 30.0).to_item(0.0), Err(ItemError::InvalidY));
        assert_eq!(
            wp(47.0, 8.0, f32::NAN).to_item(0.0),
            Err(ItemError::InvalidZ)
        );
        assert_eq!(
            RawItem {
                command: 9999,
                ..wp(47.0, 8.0, 1.0)
            }
            .to_item(0.0),
            Err(ItemError::Unsupported)
        );
        assert_eq!(
            RawItem {
                frame: 10,
                ..wp(47.0, 8.0, 1.0)
            }
            .to_item(0.0),
            Err(ItemError::UnsupportedFrame)
        );
        assert_eq!(
            RawItem {
                params: [-1.0, 0.0, 0.0, 0.0],
                ..wp(47.0, 8.0, 1.0)
            }
            .to_item(0.0),
            Err(ItemError::InvalidParam(1))
        );
        let abs = RawItem {
            frame: frame::GLOBAL,
            ..wp(47.0, 8.0, 520.0)
        };
        assert_eq!(
            abs.to_item(488.0).unwrap().position().unwrap().alt_rel_m,
            32.0
        );
    }
}
