//! The world both sides know: obstacles (vertical prisms of unlimited height, as geofence
//! exclusions are), ground base stations with their path-loss model (the paper's eqs. (2) and
//! (4)), and the area the flight must stay in. All in local NED metres.

use nalgebra::{Vector2, Vector3};

/// Largest world the planners take, and largest plan-file geofence: circles plus polygon
/// vertices, over all obstacles. The planners' time and memory grow faster than the square of
/// this size when the obstacles stand in the way (500 circles beside a 500-vertex polygon: 2.3
/// s, 275 MB; 1,000 and 1,000: 22 s, 825 MB); see docs/formats.md, "Size limits".
pub const MAX_OBSTACLE_POINTS: usize = 1_000;

/// An obstacle's footprint.
#[derive(Debug, Clone, PartialEq)]
pub enum Obstacle {
    Circle {
        center_ne_m: Vector2<f64>,
        radius_m: f64,
    },
    /// A simple polygon (vertices in order, not closed).
    Polygon { vertices_ne_m: Vec<Vector2<f64>> },
}

/// The bounding box (south-west, north-east corners, NE m) of `pts` grown by `pad_m` on every
/// side; `None` without points.
pub fn padded_bounds(pts: &[Vector2<f64>], pad_m: f64) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let first = *pts.first()?;
    let (lo, hi) = pts
        .iter()
        .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    Some((lo - Vector2::repeat(pad_m), hi + Vector2::repeat(pad_m)))
}

/// Distance from `p` to the segment `a`-`b` (m).
pub fn segment_distance(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

fn point_in_polygon(p: &Vector2<f64>, v: &[Vector2<f64>]) -> bool {
    let mut inside = false;
    let mut j = v.len().wrapping_sub(1);
    for i in 0..v.len() {
        let (a, b) = (v[i], v[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

impl Obstacle {
    /// A circle (centre, radius, m) containing the obstacle, for a cheap lower bound of its
    /// distance: `|p - c| - r <= signed_distance_m(p)` for every `p`. The radius is grown by a
    /// relative 1e-9 and 1e-6 m so that rounding never makes the bound exceed the distance.
    /// `None` for an empty polygon.
    pub fn bounding_circle(&self) -> Option<(Vector2<f64>, f64)> {
        match self {
            Obstacle::Circle {
                center_ne_m,
                radius_m,
            } => Some((*center_ne_m, *radius_m)),
            Obstacle::Polygon { vertices_ne_m: v } => {
                let (lo, hi) = padded_bounds(v, 0.0)?;
                let c = (lo + hi) * 0.5;
                let r = v.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
                Some((c, r * (1.0 + 1e-9) + 1e-6))
            }
        }
    }

    /// Signed horizontal distance from `p` to the obstacle's boundary (m): negative inside.
    pub fn signed_distance_m(&self, p: &Vector2<f64>) -> f64 {
        match self {
            Obstacle::Circle {
                center_ne_m,
                radius_m,
            } => (p - center_ne_m).norm() - radius_m,
            Obstacle::Polygon { vertices_ne_m: v } => {
                if v.is_empty() {
                    return f64::INFINITY;
                }
                let d = (0..v.len())
                    .map(|i| segment_distance(p, &v[i], &v[(i + 1) % v.len()]))
                    .fold(f64::INFINITY, f64::min);
                if point_in_polygon(p, v) {
                    -d
                } else {
                    d
                }
            }
        }
    }
}

/// `ln(10)`, which turns the dB slope `10 alpha log10(d)` into a natural-log one.
pub const LN_10: f64 = std::f64::consts::LN_10;

/// Smallest 3-D distance the model is evaluated at, metres. Eq. (4) is only meaningful beyond the
/// 1 m reference distance; this floor just keeps `log10(d)` finite when the UAV sits on a GBS.
pub const MIN_DISTANCE_M: f64 = 1e-3;

/// The log-distance path-loss model of one GBS, eq. (4): `P = P0 - 10 alpha log10(d) + e`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLoss {
    /// Reference received power at `d0 = 1 m`, dBm (the paper's `P0`). Typical -30..-50 dBm.
    pub p0_dbm: f64,
    /// Path-loss exponent (the paper's `alpha_k`), > 0. Measured air-to-ground: 1.5-4.1, mostly 2-2.5.
    pub alpha: f64,
}

impl Default for PathLoss {
    fn default() -> Self {
        Self {
            p0_dbm: -30.0,
            alpha: 2.0,
        }
    }
}

impl PathLoss {
    /// Mean received power at 3-D distance `d_m`, eq. (4) without its error term, dBm.
    pub fn mean_rss_dbm(&self, d_m: f64) -> f64 {
        self.p0_dbm - 10.0 * self.alpha * d_m.max(MIN_DISTANCE_M).log10()
    }

    /// The paper's measurement function `q_RSS = -10 alpha log10(d)`, eq. (6), dB relative to `P0`.
    pub fn q_db(&self, d_m: f64) -> f64 {
        -10.0 * self.alpha * d_m.max(MIN_DISTANCE_M).log10()
    }

    /// Range inversion of eq. (4): `d = 10^((P0 - P) / (10 alpha))`, metres.
    ///
    /// Under log-normal shadowing this is a biased estimate of `d` (its median is `d`, its mean is
    /// `d exp(1 / (2 b^2))`), with relative spread `ln(10) sigma_dB / (10 alpha) = 1 / b`.
    pub fn range_m(&self, rss_dbm: f64) -> f64 {
        10f64.powf((self.p0_dbm - rss_dbm) / (10.0 * self.alpha))
    }

    /// Patwari's `b = 10 alpha / (sigma_dB ln 10)` (Patwari et al., IEEE TSP 2003): the RSS
    /// information per unit of log-range. A single range then has standard deviation `~ d / b`.
    pub fn patwari_b(&self, sigma_db: f64) -> f64 {
        10.0 * self.alpha / (sigma_db * LN_10)
    }
}

/// One ground base station: identifier, position and path-loss model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gbs {
    /// Identifier, as carried in the input files and in the RCAAPF_RSS/RCAAPF_GBS messages.
    pub id: u8,
    /// Antenna position, NED metres (down = -height above the local origin).
    pub pos_ned_m: Vector3<f64>,
    /// Path-loss model of this GBS, eq. (4).
    pub path_loss: PathLoss,
}

impl Gbs {
    /// Horizontal (north, east) position, metres.
    pub fn pos_ne_m(&self) -> Vector2<f64> {
        Vector2::new(self.pos_ned_m.x, self.pos_ned_m.y)
    }

    /// 3-D distance to a UAV at horizontal position `pos_ne_m` and depth `uav_down_m`, eq. (2).
    pub fn distance_m(&self, pos_ne_m: &Vector2<f64>, uav_down_m: f64) -> f64 {
        let dn = pos_ne_m.x - self.pos_ned_m.x;
        let de = pos_ne_m.y - self.pos_ned_m.y;
        let dd = uav_down_m - self.pos_ned_m.z;
        (dn * dn + de * de + dd * dd).sqrt()
    }

    /// 3-D distance to a UAV at `pos_ned_m`, eq. (2).
    pub fn distance_ned_m(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        (pos_ned_m - self.pos_ned_m).norm()
    }

    /// Noise-free RSS at a UAV at `pos_ned_m`, eq. (4), dBm.
    pub fn mean_rss_dbm(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        self.path_loss.mean_rss_dbm(self.distance_ned_m(pos_ned_m))
    }

    /// Gradient of the mean RSS (dBm) with respect to the UAV's 3-D position, dB/m:
    /// `d q / d p = -10 alpha / ln(10) * (p - p_k) / d_k^2`.
    pub fn rss_gradient_ned(&self, pos_ned_m: &Vector3<f64>) -> Vector3<f64> {
        let delta = pos_ned_m - self.pos_ned_m;
        let d2 = delta.norm_squared().max(MIN_DISTANCE_M * MIN_DISTANCE_M);
        delta * (-10.0 * self.path_loss.alpha / (LN_10 * d2))
    }
}

/// The flight area in local NED (m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Area {
    pub north_min_m: f64,
    pub north_max_m: f64,
    pub east_min_m: f64,
    pub east_max_m: f64,
    /// Ceiling above home (m). Default 500.
    #[serde(default = "default_ceiling")]
    pub alt_max_m: f64,
}

fn default_ceiling() -> f64 {
    500.0
}

impl Area {
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        p.x >= self.north_min_m
            && p.x <= self.north_max_m
            && p.y >= self.east_min_m
            && p.y <= self.east_max_m
            && -p.z <= self.alt_max_m
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub obstacles: Vec<Obstacle>,
    pub gbs: Vec<Gbs>,
    pub area: Area,
}

impl World {
    /// The first obstacle closer than `radius_m` to `p` (index, signed clearance).
    pub fn collision(&self, p: &Vector3<f64>, radius_m: f64) -> Option<(usize, f64)> {
        let q = p.xy();
        self.obstacles.iter().enumerate().find_map(|(i, o)| {
            let d = o.signed_distance_m(&q);
            (d < radius_m).then_some((i, d))
        })
    }

    /// Clearance from the vehicle's edge to the nearest obstacle (m, negative when touching)
    /// and that obstacle's index.
    pub fn nearest_obstacle(&self, p: &Vector3<f64>, radius_m: f64) -> (f64, Option<usize>) {
        let q = p.xy();
        let mut best = (f64::INFINITY, None);
        for (i, o) in self.obstacles.iter().enumerate() {
            let d = o.signed_distance_m(&q) - radius_m;
            if d < best.0 {
                best = (d, Some(i));
            }
        }
        best
    }

    /// Smallest clearance from the vehicle's edge to any obstacle (m).
    /// The same result as [`World::nearest_obstacle`], bit for bit, with `bounds` the
    /// [`Obstacle::bounding_circle`] of each obstacle (in order): an obstacle whose bound is
    /// already farther than the nearest so far is not measured (a polygon's distance is a loop
    /// over its edges plus a point-in-polygon test; the runner asks on every physics step).
    pub fn nearest_obstacle_bounded(
        &self,
        p: &Vector3<f64>,
        radius_m: f64,
        bounds: &[Option<(Vector2<f64>, f64)>],
    ) -> (f64, Option<usize>) {
        let q = p.xy();
        let mut best = (f64::INFINITY, None);
        for (i, o) in self.obstacles.iter().enumerate() {
            // A circle's bound is its distance: only polygons are worth the pre-check.
            if let (Obstacle::Polygon { .. }, Some(Some((c, r)))) = (o, bounds.get(i)) {
                // Skipped only when strictly farther: nearest_obstacle keeps the first of ties.
                if (q - c).norm() - r - radius_m > best.0 {
                    continue;
                }
            }
            let d = o.signed_distance_m(&q) - radius_m;
            if d < best.0 {
                best = (d, Some(i));
            }
        }
        best
    }

    pub fn clearance_m(&self, p: &Vector3<f64>, radius_m: f64) -> f64 {
        let q = p.xy();
        self.obstacles
            .iter()
            .map(|o| o.signed_distance_m(&q) - radius_m)
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_bounds_cover_the_points_with_the_pad() {
        let pts = [
            Vector2::new(3.0, -2.0),
            Vector2::new(-1.0, 5.0),
            Vector2::new(0.0, 0.0),
        ];
        let (lo, hi) = padded_bounds(&pts, 10.0).expect("points");
        assert_eq!(
            (lo, hi),
            (Vector2::new(-11.0, -12.0), Vector2::new(13.0, 15.0))
        );
        assert!(padded_bounds(&[], 1.0).is_none());
    }

    #[test]
    fn the_bounded_nearest_obstacle_is_the_exact_one() {
        // Given polygons and circles, when the nearest obstacle is asked on a grid of points
        // (inside, on edges, far away), then the bounded search gives the same bits.
        let w = World {
            obstacles: vec![
                Obstacle::Polygon {
                    vertices_ne_m: vec![
                        Vector2::new(0.0, 0.0),
                        Vector2::new(10.0, 0.0),
                        Vector2::new(10.0, 10.0),
                        Vector2::new(0.0, 10.0),
                    ],
                },
                Obstacle::Circle {
                    center_ne_m: Vector2::new(30.0, 5.0),
                    radius_m: 4.0,
                },
                Obstacle::Polygon {
                    vertices_ne_m: vec![
                        Vector2::new(-20.0, -5.0),
                        Vector2::new(-8.0, -30.0),
                        Vector2::new(-2.0, -12.0),
                    ],
                },
                Obstacle::Polygon {
                    vertices_ne_m: vec![],
                },
            ],
            gbs: vec![],
            area: Area {
                north_min_m: -100.0,
                north_max_m: 100.0,
                east_min_m: -100.0,
                east_max_m: 100.0,
                alt_max_m: 100.0,
            },
        };
        let bounds: Vec<_> = w.obstacles.iter().map(|o| o.bounding_circle()).collect();
        for i in -60..=60 {
            for j in -60..=60 {
                let p = Vector3::new(i as f64 * 0.75, j as f64 * 0.75, -5.0);
                let (d0, i0) = w.nearest_obstacle(&p, 0.3);
                let (d1, i1) = w.nearest_obstacle_bounded(&p, 0.3, &bounds);
                assert_eq!((d0.to_bits(), i0), (d1.to_bits(), i1), "{p:?}");
            }
        }
    }

    #[test]
    fn polygon_and_circle_distances() {
        let sq = Obstacle::Polygon {
            vertices_ne_m: vec![
                Vector2::new(0.0, 0.0),
                Vector2::new(10.0, 0.0),
                Vector2::new(10.0, 10.0),
                Vector2::new(0.0, 10.0),
            ],
        };
        assert!((sq.signed_distance_m(&Vector2::new(5.0, 5.0)) + 5.0).abs() < 1e-12);
        assert!((sq.signed_distance_m(&Vector2::new(13.0, 14.0)) - 5.0).abs() < 1e-12);
        let c = Obstacle::Circle {
            center_ne_m: Vector2::new(0.0, 0.0),
            radius_m: 2.0,
        };
        assert!((c.signed_distance_m(&Vector2::new(3.0, 4.0)) - 3.0).abs() < 1e-12);
        let w = World {
            obstacles: vec![sq, c],
            gbs: vec![],
            area: Area {
                north_min_m: -50.0,
                north_max_m: 50.0,
                east_min_m: -50.0,
                east_max_m: 50.0,
                alt_max_m: 100.0,
            },
        };
        assert_eq!(
            w.collision(&Vector3::new(-2.2, 0.0, -5.0), 0.3)
                .map(|c| c.0),
            Some(1)
        );
        assert_eq!(w.collision(&Vector3::new(-3.0, -3.0, -5.0), 0.3), None);
        assert!(!w.area.contains(&Vector3::new(0.0, 0.0, -101.0)));
    }
}
