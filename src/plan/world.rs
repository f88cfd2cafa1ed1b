//! The planning world: a rectangular area, circle and polygon obstacles (the SITL world's
//! [`Obstacle`], i.e. MAVLink geofence exclusions in local NED metres) and the inflation that turns
//! the vehicle into a point: obstacles grow by the vehicle radius plus a margin for position
//! uncertainty (the paper's "larger obstacle", section 4.3).
//!
//! A [`World`] can only be built through [`World::new`], which validates it: every `World` has a
//! non-empty finite area, non-negative finite radii and inflation, and simple polygons of at least
//! three vertices, and at most [`MAX_OBSTACLE_POINTS`] circles and polygon vertices in all (the
//! planners' time stays within seconds). Start and goal are checked per query by [`World::check_endpoint`].

use std::fmt;

pub use rcaapf_mav::world::{Obstacle, MAX_OBSTACLE_POINTS};

use super::geometry::{
    dist_point_polygon, dist_point_segment, dist_segment_polygon, polygon_is_simple, signed_area2,
    V2,
};

/// Largest coordinate, radius or inflation of a world (m): 1000 km, far beyond any flight area,
/// small enough for the planners' arithmetic.
pub const MAX_COORD_M: f64 = 1e6;

/// A coordinate a world may hold.
fn coord_ok(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_COORD_M
}

/// The rectangle the vehicle's position must stay in (local NED, m). Mirrors the horizontal part
/// of the SITL's `world::Area`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Area {
    /// Southern edge (m north of the origin).
    pub north_min_m: f64,
    /// Northern edge (m).
    pub north_max_m: f64,
    /// Western edge (m east of the origin).
    pub east_min_m: f64,
    /// Eastern edge (m).
    pub east_max_m: f64,
}

impl Area {
    /// Whether `p` (NE, m) is inside the closed rectangle.
    pub fn contains(&self, p: V2) -> bool {
        p.x >= self.north_min_m
            && p.x <= self.north_max_m
            && p.y >= self.east_min_m
            && p.y <= self.east_max_m
    }

    /// Width along north times width along east (m^2).
    pub fn size_m2(&self) -> f64 {
        (self.north_max_m - self.north_min_m) * (self.east_max_m - self.east_min_m)
    }
}

impl From<&rcaapf_mav::world::Area> for Area {
    fn from(a: &rcaapf_mav::world::Area) -> Self {
        Area {
            north_min_m: a.north_min_m,
            north_max_m: a.north_max_m,
            east_min_m: a.east_min_m,
            east_max_m: a.east_max_m,
        }
    }
}

/// How far every obstacle is grown before planning a point path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inflation {
    /// Radius of the vehicle's footprint (m), >= 0. Default 0.5 (F450-class with props).
    pub vehicle_radius_m: f64,
    /// Extra margin for position uncertainty (m), >= 0. Default 0. The companion sets this from
    /// its position estimate's covariance (e.g. a 2-3 sigma horizontal bound).
    pub margin_m: f64,
}

impl Default for Inflation {
    fn default() -> Self {
        Inflation {
            vehicle_radius_m: 0.5,
            margin_m: 0.0,
        }
    }
}

impl Inflation {
    /// The clearance every returned path keeps from every obstacle (m).
    pub fn total_m(&self) -> f64 {
        self.vehicle_radius_m + self.margin_m
    }
}

/// Why a world description was rejected. Indices refer to the `obstacles` slice passed to
/// [`World::new`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// A bound of the area is NaN or infinite.
    #[error("area: `{field}` must be finite and within ±{MAX_COORD_M} m")]
    AreaNotFinite { field: &'static str },
    /// `min >= max` on an axis.
    #[error("area: `{axis}_min_m` ({min}) must be less than `{axis}_max_m` ({max})")]
    AreaEmpty {
        axis: &'static str,
        min: f64,
        max: f64,
    },
    /// Negative or non-finite vehicle radius or margin.
    #[error("`{field}` must be a finite number in [0, {MAX_COORD_M}] (got {value_m})")]
    BadInflation { field: &'static str, value_m: f64 },
    /// A coordinate of an obstacle is NaN or infinite.
    #[error("obstacle {index}: coordinates must be finite and within ±{MAX_COORD_M} m")]
    ObstacleNotFinite { index: usize },
    /// A circle with a negative (or non-finite) radius.
    #[error("obstacle {index}: `radius_m` must be in [0, {MAX_COORD_M}] (got {radius_m})")]
    BadRadius { index: usize, radius_m: f64 },
    /// A polygon with fewer than three vertices.
    #[error("obstacle {index}: a polygon needs at least 3 vertices (got {count})")]
    PolygonTooFewVertices { index: usize, count: usize },
    /// A self-intersecting polygon, or one with repeated or folded-back vertices.
    #[error("obstacle {index}: the polygon is not simple (its edges cross or fold back)")]
    PolygonNotSimple { index: usize },
    /// The circles and the polygon vertices up to obstacle `index` (the last circle when the
    /// circles alone are too many) are more than [`MAX_OBSTACLE_POINTS`].
    #[error(
        "obstacle {index}: {circles} circles and {vertices} polygon vertices up to here, at most \
         {MAX_OBSTACLE_POINTS} circles and vertices are allowed in all"
    )]
    TooLarge {
        index: usize,
        circles: usize,
        vertices: usize,
    },
}

/// Which end of a query a [`PlanError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    Start,
    Goal,
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

/// Why a query (start, goal) cannot be planned at all. A query that is well formed but has no
/// solution is not an error: it returns a plan whose outcome says so.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// NaN or infinite coordinates.
    #[error("{which}: coordinates must be finite")]
    NotFinite { which: Endpoint },
    /// Outside the area.
    #[error("{which} ({north_m}, {east_m}) is outside the area")]
    OutsideArea {
        which: Endpoint,
        north_m: f64,
        east_m: f64,
    },
    /// Closer to an obstacle than the inflation allows (`clearance_m` < 0 is the depth inside the
    /// inflated obstacle; the companion may lower its margin or fly out first).
    #[error(
        "{which} is inside obstacle {obstacle} once inflated (clearance {clearance_m:.3} m, \
         needs >= 0 with {inflation_m} m inflation)"
    )]
    InObstacle {
        which: Endpoint,
        obstacle: usize,
        clearance_m: f64,
        inflation_m: f64,
    },
}

/// A validated planning world. See the module documentation.
#[derive(Debug, Clone)]
pub struct World {
    area: Area,
    obstacles: Vec<Obstacle>,
    inflation: Inflation,
    /// Circles as (original index, centre, radius m).
    pub(crate) circles: Vec<(usize, V2, f64)>,
    /// Polygons as (original index, vertices turning from x towards y, i.e. positive area).
    pub(crate) polygons: Vec<(usize, Vec<V2>)>,
}

impl World {
    /// Test fixture: a 100 m x 100 m area from the origin, no margin.
    #[cfg(test)]
    pub(crate) fn square_100_m(obstacles: Vec<Obstacle>, vehicle_radius_m: f64) -> World {
        World::new(
            Area {
                north_min_m: 0.0,
                north_max_m: 100.0,
                east_min_m: 0.0,
                east_max_m: 100.0,
            },
            obstacles,
            Inflation {
                vehicle_radius_m,
                margin_m: 0.0,
            },
        )
        .expect("a valid test world")
    }

    /// Validates and builds a world.
    ///
    /// # Errors
    /// [`WorldError`] naming the offending field or obstacle index.
    pub fn new(
        area: Area,
        obstacles: Vec<Obstacle>,
        inflation: Inflation,
    ) -> Result<World, WorldError> {
        for (field, v) in [
            ("north_min_m", area.north_min_m),
            ("north_max_m", area.north_max_m),
            ("east_min_m", area.east_min_m),
            ("east_max_m", area.east_max_m),
        ] {
            if !coord_ok(v) {
                return Err(WorldError::AreaNotFinite { field });
            }
        }
        if area.north_min_m >= area.north_max_m {
            return Err(WorldError::AreaEmpty {
                axis: "north",
                min: area.north_min_m,
                max: area.north_max_m,
            });
        }
        if area.east_min_m >= area.east_max_m {
            return Err(WorldError::AreaEmpty {
                axis: "east",
                min: area.east_min_m,
                max: area.east_max_m,
            });
        }
        for (field, v) in [
            ("vehicle_radius_m", inflation.vehicle_radius_m),
            ("margin_m", inflation.margin_m),
        ] {
            if !(coord_ok(v) && v >= 0.0) {
                return Err(WorldError::BadInflation { field, value_m: v });
            }
        }
        let is_circle = |o: &Obstacle| matches!(o, Obstacle::Circle { .. });
        let circles = obstacles.iter().filter(|o| is_circle(o)).count();
        if circles > MAX_OBSTACLE_POINTS {
            return Err(WorldError::TooLarge {
                index: obstacles.iter().rposition(is_circle).unwrap_or(0),
                circles,
                vertices: 0,
            });
        }
        let mut vertices = 0usize;
        for (index, o) in obstacles.iter().enumerate() {
            if let Obstacle::Polygon { vertices_ne_m } = o {
                vertices += vertices_ne_m.len();
                if circles + vertices > MAX_OBSTACLE_POINTS {
                    return Err(WorldError::TooLarge {
                        index,
                        circles,
                        vertices,
                    });
                }
            }
        }
        let mut circles = Vec::new();
        let mut polygons = Vec::new();
        for (index, o) in obstacles.iter().enumerate() {
            match o {
                Obstacle::Circle {
                    center_ne_m,
                    radius_m,
                } => {
                    if !(coord_ok(center_ne_m.x) && coord_ok(center_ne_m.y)) {
                        return Err(WorldError::ObstacleNotFinite { index });
                    }
                    if !(coord_ok(*radius_m) && *radius_m >= 0.0) {
                        return Err(WorldError::BadRadius {
                            index,
                            radius_m: *radius_m,
                        });
                    }
                    circles.push((index, *center_ne_m, *radius_m));
                }
                Obstacle::Polygon { vertices_ne_m } => {
                    if vertices_ne_m
                        .iter()
                        .any(|v| !(coord_ok(v.x) && coord_ok(v.y)))
                    {
                        return Err(WorldError::ObstacleNotFinite { index });
                    }
                    if vertices_ne_m.len() < 3 {
                        return Err(WorldError::PolygonTooFewVertices {
                            index,
                            count: vertices_ne_m.len(),
                        });
                    }
                    if !polygon_is_simple(vertices_ne_m) || signed_area2(vertices_ne_m) == 0.0 {
                        return Err(WorldError::PolygonNotSimple { index });
                    }
                    let mut v = vertices_ne_m.clone();
                    if signed_area2(&v) < 0.0 {
                        v.reverse();
                    }
                    polygons.push((index, v));
                }
            }
        }
        Ok(World {
            area,
            obstacles,
            inflation,
            circles,
            polygons,
        })
    }

    /// The planning world of a SITL world (its area's horizontal part and all its obstacles).
    ///
    /// # Errors
    /// As [`World::new`].
    pub fn from_sim(
        world: &rcaapf_mav::world::World,
        inflation: Inflation,
    ) -> Result<World, WorldError> {
        World::new(Area::from(&world.area), world.obstacles.clone(), inflation)
    }

    /// The area the position must stay in.
    pub fn area(&self) -> &Area {
        &self.area
    }

    /// The obstacles as given (not inflated).
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The inflation applied to every obstacle.
    pub fn inflation(&self) -> Inflation {
        self.inflation
    }

    /// The same obstacles with another inflation (e.g. when the position uncertainty changes).
    ///
    /// # Errors
    /// [`WorldError::BadInflation`] for a negative or non-finite value.
    pub fn with_inflation(&self, inflation: Inflation) -> Result<World, WorldError> {
        World::new(self.area, self.obstacles.clone(), inflation)
    }

    /// Clearance of the point `p` (m): its distance to the nearest obstacle minus the inflation,
    /// with the index of that obstacle. Negative inside an inflated obstacle; `+inf` and `None`
    /// without obstacles.
    pub fn clearance_at_m(&self, p: V2) -> (f64, Option<usize>) {
        let mut best = (f64::INFINITY, None);
        for &(i, c, r) in &self.circles {
            let d = (p - c).norm() - r;
            if d < best.0 {
                best = (d, Some(i));
            }
        }
        for (i, v) in &self.polygons {
            let d = dist_point_polygon(p, v);
            if d < best.0 {
                best = (d, Some(*i));
            }
        }
        (best.0 - self.inflation.total_m(), best.1)
    }

    /// Smallest clearance (m) along the closed segment `a b`, computed exactly: the distance from
    /// the segment to each obstacle minus the inflation (distance 0 when it touches or crosses a
    /// polygon; a circle's distance may go negative down to minus its radius).
    pub fn segment_clearance_m(&self, a: V2, b: V2) -> f64 {
        let mut best = f64::INFINITY;
        for &(_, c, r) in &self.circles {
            best = best.min(dist_point_segment(c, a, b) - r);
        }
        for (_, v) in &self.polygons {
            best = best.min(dist_segment_polygon(a, b, v));
        }
        best - self.inflation.total_m()
    }

    /// Smallest clearance (m) along a polyline, segment by segment; `+inf` for fewer than two
    /// points without obstacles, and the point clearance for a single point.
    pub fn path_clearance_m(&self, path: &[V2]) -> f64 {
        match path {
            [] => f64::INFINITY,
            [p] => self.clearance_at_m(*p).0,
            _ => path
                .windows(2)
                .map(|w| self.segment_clearance_m(w[0], w[1]))
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// Whether the segment stays in the area and keeps a clearance of at least `-tol_m`.
    pub fn segment_is_free(&self, a: V2, b: V2, tol_m: f64) -> bool {
        self.area.contains(a) && self.area.contains(b) && self.segment_clearance_m(a, b) >= -tol_m
    }

    /// Checks that `p` can start or end a plan: finite, inside the area, clearance >= 0.
    ///
    /// # Errors
    /// [`PlanError`] saying which condition fails.
    pub fn check_endpoint(&self, p: V2, which: Endpoint) -> Result<(), PlanError> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(PlanError::NotFinite { which });
        }
        if !self.area.contains(p) {
            return Err(PlanError::OutsideArea {
                which,
                north_m: p.x,
                east_m: p.y,
            });
        }
        let (clearance_m, obstacle) = self.clearance_at_m(p);
        if let (true, Some(obstacle)) = (clearance_m < 0.0, obstacle) {
            return Err(PlanError::InObstacle {
                which,
                obstacle,
                clearance_m,
                inflation_m: self.inflation.total_m(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area() -> Area {
        Area {
            north_min_m: 0.0,
            north_max_m: 100.0,
            east_min_m: 0.0,
            east_max_m: 100.0,
        }
    }

    #[test]
    fn rejects_malformed_worlds_with_the_offending_index() {
        let bad_radius = vec![
            Obstacle::Circle {
                center_ne_m: V2::new(1.0, 1.0),
                radius_m: 1.0,
            },
            Obstacle::Circle {
                center_ne_m: V2::new(1.0, 1.0),
                radius_m: -1.0,
            },
        ];
        assert_eq!(
            World::new(area(), bad_radius, Inflation::default()).unwrap_err(),
            WorldError::BadRadius {
                index: 1,
                radius_m: -1.0
            }
        );
        let bow = vec![Obstacle::Polygon {
            vertices_ne_m: vec![
                V2::new(0.0, 0.0),
                V2::new(4.0, 4.0),
                V2::new(4.0, 0.0),
                V2::new(0.0, 4.0),
            ],
        }];
        assert_eq!(
            World::new(area(), bow, Inflation::default()).unwrap_err(),
            WorldError::PolygonNotSimple { index: 0 }
        );
        let mut empty = area();
        empty.east_max_m = -1.0;
        assert!(matches!(
            World::new(empty, vec![], Inflation::default()),
            Err(WorldError::AreaEmpty { axis: "east", .. })
        ));
        let neg = Inflation {
            vehicle_radius_m: 0.5,
            margin_m: -0.1,
        };
        assert!(matches!(
            World::new(area(), vec![], neg),
            Err(WorldError::BadInflation {
                field: "margin_m",
                ..
            })
        ));
    }

    #[test]
    fn endpoints_and_clearances() {
        let w = World::new(
            area(),
            vec![
                Obstacle::Circle {
                    center_ne_m: V2::new(50.0, 50.0),
                    radius_m: 5.0,
                },
                Obstacle::Polygon {
                    vertices_ne_m: vec![
                        V2::new(10.0, 10.0),
                        V2::new(10.0, 20.0),
                        V2::new(20.0, 20.0),
                        V2::new(20.0, 10.0),
                    ],
                },
            ],
            Inflation {
                vehicle_radius_m: 0.5,
                margin_m: 1.5,
            },
        )
        .unwrap();
        assert!((w.clearance_at_m(V2::new(50.0, 60.0)).0 - 3.0).abs() < 1e-12);
        assert!(matches!(
            w.check_endpoint(V2::new(50.0, 56.5), Endpoint::Start),
            Err(PlanError::InObstacle { obstacle: 0, .. })
        ));
        assert!(matches!(
            w.check_endpoint(V2::new(15.0, 15.0), Endpoint::Goal),
            Err(PlanError::InObstacle { obstacle: 1, .. })
        ));
        assert!(matches!(
            w.check_endpoint(V2::new(101.0, 15.0), Endpoint::Goal),
            Err(PlanError::OutsideArea { .. })
        ));
        assert!(w
            .check_endpoint(V2::new(50.0, 57.5), Endpoint::Start)
            .is_ok());
        // A segment through the polygon has clearance -inflation, one passing 3 m east of it +1.
        assert!(
            (w.segment_clearance_m(V2::new(5.0, 15.0), V2::new(25.0, 15.0)) + 2.0).abs() < 1e-12
        );
        assert!(
            (w.segment_clearance_m(V2::new(5.0, 23.0), V2::new(25.0, 23.0)) - 1.0).abs() < 1e-12
        );
    }
}
