//! Fixtures for the planning tests: hand-made worlds that trap potential fields, and a
//! collision checker written independently of `rcaapf::plan` (its own closed-form distances), so
//! the planners are not judged by their own geometry code.

#![allow(dead_code)]

use nalgebra::Vector2;
use rcaapf::plan::{Area, Inflation, Obstacle, World};

pub type V2 = Vector2<f64>;

pub fn area100() -> Area {
    Area {
        north_min_m: 0.0,
        north_max_m: 100.0,
        east_min_m: 0.0,
        east_max_m: 100.0,
    }
}

/// Vehicle radius 0.5 m + margin 0.5 m: every path must keep 1 m from every obstacle.
pub fn inflation() -> Inflation {
    Inflation {
        vehicle_radius_m: 0.5,
        margin_m: 0.5,
    }
}

pub fn circle(north_m: f64, east_m: f64, radius_m: f64) -> Obstacle {
    Obstacle::Circle {
        center_ne_m: V2::new(north_m, east_m),
        radius_m,
    }
}

pub fn rect(n0: f64, e0: f64, n1: f64, e1: f64) -> Obstacle {
    Obstacle::Polygon {
        vertices_ne_m: vec![
            V2::new(n0, e0),
            V2::new(n1, e0),
            V2::new(n1, e1),
            V2::new(n0, e1),
        ],
    }
}

/// A query: world, start, goal.
pub struct Case {
    pub world: World,
    pub start: V2,
    pub goal: V2,
}

fn case(obstacles: Vec<Obstacle>, start: V2, goal: V2) -> Case {
    Case {
        world: World::new(area100(), obstacles, inflation()).expect("valid fixture"),
        start,
        goal,
    }
}

/// A U-shaped polygon (2 m thick walls, 30 m wide, 22 m deep) whose open side faces the start
/// and whose bottom lies between start and goal: the textbook APF local minimum.
pub fn u_pocket() -> Case {
    let u = Obstacle::Polygon {
        vertices_ne_m: vec![
            V2::new(35.0, 40.0),
            V2::new(35.0, 62.0),
            V2::new(65.0, 62.0),
            V2::new(65.0, 40.0),
            V2::new(63.0, 40.0),
            V2::new(63.0, 60.0),
            V2::new(37.0, 60.0),
            V2::new(37.0, 40.0),
        ],
    };
    case(vec![u], V2::new(50.0, 20.0), V2::new(50.0, 90.0))
}

/// The same pocket drawn with overlapping circles (radius 1.5 m every 2 m).
pub fn u_pocket_of_circles() -> Case {
    let mut obs = Vec::new();
    let mut e = 40.0;
    while e <= 61.0 {
        obs.push(circle(36.0, e, 1.5));
        obs.push(circle(64.0, e, 1.5));
        e += 2.0;
    }
    let mut n = 36.0;
    while n <= 64.0 {
        obs.push(circle(n, 61.0, 1.5));
        n += 2.0;
    }
    case(obs, V2::new(50.0, 20.0), V2::new(50.0, 90.0))
}

/// A wall across the whole area (east 49..51) with one gap centred at north 50 of width
/// `2 (vehicle radius + margin) + extra_m`: just wide enough for small positive `extra_m`,
/// closed for negative.
pub fn narrow_gap(extra_m: f64) -> Case {
    let half = 0.5 * (2.0 * inflation().total_m() + extra_m);
    case(
        vec![
            rect(0.0, 49.0, 50.0 - half, 51.0),
            rect(50.0 + half, 49.0, 100.0, 51.0),
        ],
        V2::new(20.0, 20.0),
        V2::new(80.0, 80.0),
    )
}

/// A 60 m wall (polygon) square across the line from start to goal, the goal 3 m behind it.
pub fn goal_behind_wall() -> Case {
    case(
        vec![rect(20.0, 50.0, 80.0, 52.0)],
        V2::new(50.0, 10.0),
        V2::new(50.0, 56.0),
    )
}

/// The goal inside a closed ring of circles: no path at all.
pub fn goal_in_ring() -> Case {
    let ring = (0..16)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 16.0;
            circle(60.0 + 15.0 * a.cos(), 60.0 + 15.0 * a.sin(), 3.5)
        })
        .collect();
    case(ring, V2::new(10.0, 10.0), V2::new(60.0, 60.0))
}

/// Mixed geofence: polygons (a convex pentagon, an L) and circles.
pub fn geofence_mix() -> Case {
    let pentagon = Obstacle::Polygon {
        vertices_ne_m: vec![
            V2::new(30.0, 30.0),
            V2::new(40.0, 25.0),
            V2::new(48.0, 35.0),
            V2::new(42.0, 46.0),
            V2::new(30.0, 42.0),
        ],
    };
    let ell = Obstacle::Polygon {
        vertices_ne_m: vec![
            V2::new(55.0, 50.0),
            V2::new(80.0, 50.0),
            V2::new(80.0, 56.0),
            V2::new(61.0, 56.0),
            V2::new(61.0, 80.0),
            V2::new(55.0, 80.0),
        ],
    };
    case(
        vec![
            pentagon,
            ell,
            circle(20.0, 60.0, 6.0),
            circle(70.0, 30.0, 5.0),
            circle(50.0, 50.0, 3.0),
        ],
        V2::new(5.0, 5.0),
        V2::new(90.0, 90.0),
    )
}

// ---- independent geometry ----

fn seg_point(p: V2, a: V2, b: V2) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

fn cross(o: V2, a: V2, b: V2) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn seg_seg_intersect(a: V2, b: V2, c: V2, d: V2) -> bool {
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    (d1 * d2 <= 0.0) && (d3 * d4 <= 0.0) && !(d1 == 0.0 && d2 == 0.0 && d3 == 0.0 && d4 == 0.0)
}

fn inside(p: V2, v: &[V2]) -> bool {
    // Winding number.
    let mut wn = 0i32;
    for i in 0..v.len() {
        let (a, b) = (v[i], v[(i + 1) % v.len()]);
        if a.y <= p.y {
            if b.y > p.y && cross(a, b, p) > 0.0 {
                wn += 1;
            }
        } else if b.y <= p.y && cross(a, b, p) < 0.0 {
            wn -= 1;
        }
    }
    wn != 0
}

/// Distance from the segment `a b` to obstacle `o` (0 when touching or inside).
pub fn segment_distance(o: &Obstacle, a: V2, b: V2) -> f64 {
    match o {
        Obstacle::Circle {
            center_ne_m,
            radius_m,
        } => (seg_point(*center_ne_m, a, b) - radius_m).max(-radius_m),
        Obstacle::Polygon { vertices_ne_m: v } => {
            if inside(a, v) || inside(b, v) {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for i in 0..v.len() {
                let (c, d) = (v[i], v[(i + 1) % v.len()]);
                if seg_seg_intersect(a, b, c, d) {
                    return 0.0;
                }
                best = best
                    .min(seg_point(a, c, d))
                    .min(seg_point(b, c, d))
                    .min(seg_point(c, a, b))
                    .min(seg_point(d, a, b));
            }
            best
        }
    }
}

/// Smallest clearance (distance minus inflation) of a polyline, segment by segment.
pub fn path_clearance(world: &World, path: &[V2]) -> f64 {
    let r = world.inflation().total_m();
    let mut best = f64::INFINITY;
    for w in path.windows(2) {
        for o in world.obstacles() {
            best = best.min(segment_distance(o, w[0], w[1]) - r);
        }
    }
    best
}

/// Asserts that every segment of `path` keeps `clearance_m` from every obstacle (1 um rounding
/// allowed) and that every point lies in the area.
pub fn assert_collision_free(world: &World, path: &[V2], clearance_m: f64, what: &str) {
    assert!(!path.is_empty(), "{what}: empty path");
    for p in path {
        assert!(world.area().contains(*p), "{what}: {p:?} outside the area");
    }
    let r = world.inflation().total_m();
    for (i, w) in path.windows(2).enumerate() {
        for (k, o) in world.obstacles().iter().enumerate() {
            let d = segment_distance(o, w[0], w[1]);
            assert!(
                d >= clearance_m - 1e-6,
                "{what}: segment {i} {:?} -> {:?} is {d:.6} m from obstacle {k} (needs {clearance_m} = inflation {r} + buffer)",
                w[0],
                w[1]
            );
        }
    }
}

/// Whether a grid search (cell `h` m, centres with clearance >= `h`, 8-connected) joins
/// `start` and `goal`. Every such grid path is a real collision-free path (clearance is
/// 1-Lipschitz, consecutive centres are at most `h sqrt 2` apart), so a `true` here proves that a
/// path exists. Start and goal join their nearest free cell by a checked segment.
pub fn grid_connected(world: &World, start: V2, goal: V2, h: f64) -> bool {
    let a = world.area();
    let nx = ((a.north_max_m - a.north_min_m) / h) as usize;
    let ny = ((a.east_max_m - a.east_min_m) / h) as usize;
    let centre = |i: usize, j: usize| {
        V2::new(
            a.north_min_m + (i as f64 + 0.5) * h,
            a.east_min_m + (j as f64 + 0.5) * h,
        )
    };
    let r = world.inflation().total_m();
    // Rasterise: a cell is free when its centre keeps `h` beyond the inflation from every
    // obstacle; only cells in an obstacle's grown bounding box need testing against it.
    let mut free = vec![true; nx * ny];
    for o in world.obstacles() {
        let (lo, hi) = match o {
            Obstacle::Circle {
                center_ne_m,
                radius_m,
            } => (
                *center_ne_m - V2::new(*radius_m, *radius_m),
                *center_ne_m + V2::new(*radius_m, *radius_m),
            ),
            Obstacle::Polygon { vertices_ne_m: v } => (
                V2::new(
                    v.iter().map(|p| p.x).fold(f64::INFINITY, f64::min),
                    v.iter().map(|p| p.y).fold(f64::INFINITY, f64::min),
                ),
                V2::new(
                    v.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max),
                    v.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max),
                ),
            ),
        };
        let grow = r + 2.0 * h;
        let cell =
            |v: f64, min: f64, n: usize| (((v - min) / h).floor().max(0.0) as usize).min(n - 1);
        for i in cell(lo.x - grow, a.north_min_m, nx)..=cell(hi.x + grow, a.north_min_m, nx) {
            for j in cell(lo.y - grow, a.east_min_m, ny)..=cell(hi.y + grow, a.east_min_m, ny) {
                let p = centre(i, j);
                if segment_distance(o, p, p) - r < h {
                    free[i * ny + j] = false;
                }
            }
        }
    }
    let seg_ok = |p: V2, q: V2| {
        world
            .obstacles()
            .iter()
            .all(|o| segment_distance(o, p, q) - r > 0.0)
    };
    let attach = |p: V2| -> Vec<usize> {
        let (pi, pj) = (
            ((p.x - a.north_min_m) / h) as isize,
            ((p.y - a.east_min_m) / h) as isize,
        );
        let mut out = Vec::new();
        for di in -2..=2 {
            for dj in -2..=2 {
                let (i, j) = (pi + di, pj + dj);
                if i >= 0 && j >= 0 && (i as usize) < nx && (j as usize) < ny {
                    let k = i as usize * ny + j as usize;
                    if free[k] && seg_ok(p, centre(i as usize, j as usize)) {
                        out.push(k);
                    }
                }
            }
        }
        out
    };
    let targets: std::collections::HashSet<usize> = attach(goal).into_iter().collect();
    let mut seen = vec![false; nx * ny];
    let mut stack = attach(start);
    for &k in &stack {
        seen[k] = true;
    }
    while let Some(k) = stack.pop() {
        if targets.contains(&k) {
            return true;
        }
        let (i, j) = ((k / ny) as isize, (k % ny) as isize);
        for di in -1..=1 {
            for dj in -1..=1 {
                let (ni, nj) = (i + di, j + dj);
                if ni >= 0 && nj >= 0 && (ni as usize) < nx && (nj as usize) < ny {
                    let n = ni as usize * ny + nj as usize;
                    if free[n] && !seen[n] {
                        seen[n] = true;
                        stack.push(n);
                    }
                }
            }
        }
    }
    false
}
