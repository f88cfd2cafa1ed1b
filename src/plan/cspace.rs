//! The configuration space at one inflation: the obstacles grown by `inflation_m` as exact shapes
//! (circles become disks, each polygon edge becomes a capsule, the polygon interior stays
//! blocked), the circles a shortest path may wrap around ("bends": inflated circles and the
//! convex vertices of inflated polygons), a uniform grid that makes segment queries cheap, and
//! the angular intervals of a bend that lie inside other shapes or outside the area.

use std::f64::consts::TAU;

use super::geometry::{
    angle_of, circle_axis_line_angles, circle_circle_angles, circle_segment_angles, cross,
    dist_point_segment, dist_segment_segment, point_in_polygon, unit, V2,
};
use super::world::{Area, World};

/// Distances within this tolerance (m) count as touching, not crossing: tangent segments touch
/// their own bends exactly and would otherwise be rejected by rounding.
pub(crate) const TOUCH_TOL_M: f64 = 1e-7;

/// An inflated circle obstacle.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Disk {
    pub c: V2,
    pub r: f64,
}

/// An inflated polygon edge: all points within `r` of the segment `a b`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Capsule {
    pub a: V2,
    pub b: V2,
    pub r: f64,
}

/// A circle a geodesic may wrap around.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Bend {
    pub c: V2,
    pub r: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ShapeRef {
    Disk(u32),
    Capsule(u32),
}

#[derive(Debug, Clone, Copy)]
struct Aabb {
    min: V2,
    max: V2,
}

impl Aabb {
    fn overlaps(&self, o: &Aabb) -> bool {
        self.min.x <= o.max.x
            && o.min.x <= self.max.x
            && self.min.y <= o.max.y
            && o.min.y <= self.max.y
    }
}

/// Uniform bucket grid over the shapes' bounding boxes.
#[derive(Debug, Clone)]
struct Grid {
    origin: V2,
    cell_m: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<ShapeRef>>,
}

/// See the module documentation.
#[derive(Debug, Clone)]
pub(crate) struct CSpace<'w> {
    pub area: Area,
    pub disks: Vec<Disk>,
    pub capsules: Vec<Capsule>,
    pub polygons: Vec<&'w [V2]>,
    pub bends: Vec<Bend>,
    disk_boxes: Vec<Aabb>,
    capsule_boxes: Vec<Aabb>,
    polygon_boxes: Vec<Aabb>,
    grid: Grid,
}

impl<'w> CSpace<'w> {
    /// Grows every obstacle of `world` by `inflation_m` (>= 0).
    pub fn new(world: &'w World, inflation_m: f64) -> CSpace<'w> {
        let area = *world.area();
        let mut disks = Vec::with_capacity(world.circles.len());
        let mut bends = Vec::new();
        for &(_, c, r) in &world.circles {
            disks.push(Disk {
                c,
                r: r + inflation_m,
            });
            bends.push(Bend {
                c,
                r: r + inflation_m,
            });
        }
        let mut capsules = Vec::new();
        let mut polygons = Vec::new();
        for (_, v) in &world.polygons {
            let n = v.len();
            for i in 0..n {
                capsules.push(Capsule {
                    a: v[i],
                    b: v[(i + 1) % n],
                    r: inflation_m,
                });
                // Vertices turn positively (World normalises), so a vertex is convex when the
                // turn from the incoming to the outgoing edge is positive. Reflex vertices are
                // never touched by a geodesic: their circle lies inside the adjacent capsules.
                let prev = v[(i + n - 1) % n];
                let next = v[(i + 1) % n];
                if cross(v[i] - prev, next - v[i]) > 0.0 && inflation_m > 0.0 {
                    bends.push(Bend {
                        c: v[i],
                        r: inflation_m,
                    });
                }
            }
            polygons.push(v.as_slice());
        }
        let disk_boxes: Vec<Aabb> = disks
            .iter()
            .map(|d| Aabb {
                min: d.c - V2::new(d.r, d.r),
                max: d.c + V2::new(d.r, d.r),
            })
            .collect();
        let capsule_boxes: Vec<Aabb> = capsules
            .iter()
            .map(|k| Aabb {
                min: V2::new(k.a.x.min(k.b.x) - k.r, k.a.y.min(k.b.y) - k.r),
                max: V2::new(k.a.x.max(k.b.x) + k.r, k.a.y.max(k.b.y) + k.r),
            })
            .collect();
        let polygon_boxes: Vec<Aabb> = polygons
            .iter()
            .map(|v: &&[V2]| {
                let mut b = Aabb {
                    min: V2::new(f64::INFINITY, f64::INFINITY),
                    max: V2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
                };
                for p in v.iter() {
                    b.min = b.min.inf(p);
                    b.max = b.max.sup(p);
                }
                b
            })
            .collect();
        let grid = Grid::build(&area, &disk_boxes, &capsule_boxes);
        CSpace {
            area,
            disks,
            capsules,
            polygons,
            bends,
            disk_boxes,
            capsule_boxes,
            polygon_boxes,
            grid,
        }
    }

    /// Whether the closed segment `a b` stays in the area and out of every inflated shape
    /// (touching within [`TOUCH_TOL_M`] allowed). Exact: each shape is tested in closed form;
    /// the grid only decides which shapes can be hit.
    ///
    /// `stamp` is scratch space of `shape_count()` entries, zeroed once by the caller, and `tick`
    /// a counter the caller increments per query (so shapes in several cells are tested once).
    pub fn segment_is_free(&self, a: V2, b: V2, stamp: &mut [u32], tick: u32) -> bool {
        if !(self.area.contains(a) && self.area.contains(b)) {
            return false;
        }
        let seg_box = Aabb {
            min: V2::new(a.x.min(b.x), a.y.min(b.y)),
            max: V2::new(a.x.max(b.x), a.y.max(b.y)),
        };
        // A segment entering a polygon crosses one of its capsules, unless it starts inside.
        for (v, bb) in self.polygons.iter().zip(&self.polygon_boxes) {
            if bb.overlaps(&seg_box) && (point_in_polygon(a, v) || point_in_polygon(b, v)) {
                return false;
            }
        }
        let n_disks = self.disks.len();
        let mut free = true;
        self.grid.traverse(a, b, |cell| {
            for s in cell {
                let slot = match *s {
                    ShapeRef::Disk(i) => i as usize,
                    ShapeRef::Capsule(i) => n_disks + i as usize,
                };
                if stamp[slot] == tick {
                    continue;
                }
                stamp[slot] = tick;
                let hit = match *s {
                    ShapeRef::Disk(i) => {
                        let d = &self.disks[i as usize];
                        self.disk_boxes[i as usize].overlaps(&seg_box)
                            && dist_point_segment(d.c, a, b) < d.r - TOUCH_TOL_M
                    }
                    ShapeRef::Capsule(i) => {
                        let k = &self.capsules[i as usize];
                        self.capsule_boxes[i as usize].overlaps(&seg_box)
                            && dist_segment_segment(a, b, k.a, k.b) < k.r - TOUCH_TOL_M
                    }
                };
                if hit {
                    free = false;
                    return false;
                }
            }
            true
        });
        free
    }

    /// Number of shapes (disks + capsules): the size of the `stamp` scratch slice.
    pub fn shape_count(&self) -> usize {
        self.disks.len() + self.capsules.len()
    }

    /// The angular intervals (rad, sorted, merged, within `[0, 2 pi]`) of the circle `(c, r)` that
    /// lie strictly inside another inflated shape or outside the area. A circle equal to a disk of
    /// this space (its own bend) is not blocked by that disk.
    pub fn blocked_intervals(&self, c: V2, r: f64) -> Vec<(f64, f64)> {
        let bbox = Aabb {
            min: c - V2::new(r, r),
            max: c + V2::new(r, r),
        };
        let mut out: Vec<(f64, f64)> = Vec::new();
        let mut angles = Vec::new();
        for (i, d) in self.disks.iter().enumerate() {
            if !self.disk_boxes[i].overlaps(&bbox) {
                continue;
            }
            let dist = (d.c - c).norm();
            if dist <= TOUCH_TOL_M && (d.r - r).abs() <= TOUCH_TOL_M {
                continue; // the bend's own disk
            }
            if dist + r <= d.r - TOUCH_TOL_M {
                return vec![(0.0, TAU)];
            }
            angles.clear();
            circle_circle_angles(c, r, d.c, d.r, &mut angles);
            if angles.len() == 2 {
                push_interval(&mut out, angles[0], angles[1]);
            }
        }
        for (i, k) in self.capsules.iter().enumerate() {
            if !self.capsule_boxes[i].overlaps(&bbox) {
                continue;
            }
            angles.clear();
            let e = k.b - k.a;
            let len = e.norm();
            if len > 0.0 {
                let n = V2::new(-e.y, e.x) / len * k.r;
                circle_segment_angles(c, r, k.a + n, k.b + n, &mut angles);
                circle_segment_angles(c, r, k.a - n, k.b - n, &mut angles);
            }
            circle_circle_angles(c, r, k.a, k.r, &mut angles);
            circle_circle_angles(c, r, k.b, k.r, &mut angles);
            // A capsule ending at the circle's centre (a polygon vertex's bend and its edges'
            // bands): its offset sides touch the circle at the edge's normals, a tangency that
            // rounding may or may not report as crossings; split there explicitly, so the half
            // towards the edge is blocked and the other half is not (one test point would
            // decide the whole circle).
            if len > 0.0 && [k.a, k.b].iter().any(|e| (e - c).norm() <= TOUCH_TOL_M) {
                let n = V2::new(-e.y, e.x);
                angles.push(angle_of(n));
                angles.push(angle_of(-n));
            }
            let inside = |p: V2| dist_point_segment(p, k.a, k.b) < k.r - TOUCH_TOL_M;
            if split_and_test(c, r, &mut angles, inside, &mut out) {
                return vec![(0.0, TAU)];
            }
        }
        for (v, bb) in self.polygons.iter().zip(&self.polygon_boxes) {
            if !bb.overlaps(&bbox) {
                continue;
            }
            // The polygon's interior (the capsules cover only a band around its edges).
            angles.clear();
            for (a, b) in super::geometry::edges(v) {
                circle_segment_angles(c, r, a, b, &mut angles);
            }
            if split_and_test(c, r, &mut angles, |p| point_in_polygon(p, v), &mut out) {
                return vec![(0.0, TAU)];
            }
        }
        // Outside the area.
        angles.clear();
        circle_axis_line_angles(c, r, true, self.area.north_min_m, &mut angles);
        circle_axis_line_angles(c, r, true, self.area.north_max_m, &mut angles);
        circle_axis_line_angles(c, r, false, self.area.east_min_m, &mut angles);
        circle_axis_line_angles(c, r, false, self.area.east_max_m, &mut angles);
        let area = self.area;
        if split_and_test(c, r, &mut angles, |p| !area.contains(p), &mut out) {
            return vec![(0.0, TAU)];
        }
        merge(out)
    }
}

/// Splits the circle at `angles`, tests the midpoint of each piece with `inside`, and appends the
/// pieces that are inside to `out`. Returns true when the whole circle is inside.
fn split_and_test(
    c: V2,
    r: f64,
    angles: &mut [f64],
    inside: impl Fn(V2) -> bool,
    out: &mut Vec<(f64, f64)>,
) -> bool {
    if angles.is_empty() {
        return inside(c + V2::new(r, 0.0));
    }
    for a in angles.iter_mut() {
        *a = a.rem_euclid(TAU);
    }
    angles.sort_by(|a, b| a.total_cmp(b));
    let n = angles.len();
    for i in 0..n {
        let lo = angles[i];
        let hi = if i + 1 < n {
            angles[i + 1]
        } else {
            angles[0] + TAU
        };
        if hi - lo <= 1e-12 {
            continue;
        }
        if inside(c + unit(0.5 * (lo + hi)) * r) {
            push_interval(out, lo, hi);
        }
    }
    false
}

/// Appends the counter-clockwise interval from `lo` to `hi` (unwrapped), split at 2 pi.
fn push_interval(out: &mut Vec<(f64, f64)>, lo: f64, hi: f64) {
    let lo_w = lo.rem_euclid(TAU);
    let len = (hi - lo).clamp(0.0, TAU);
    if lo_w + len <= TAU {
        out.push((lo_w, lo_w + len));
    } else {
        out.push((lo_w, TAU));
        out.push((0.0, lo_w + len - TAU));
    }
}

fn merge(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(v.len());
    for (lo, hi) in v {
        match out.last_mut() {
            Some(last) if lo <= last.1 => last.1 = last.1.max(hi),
            _ => out.push((lo, hi)),
        }
    }
    out
}

/// Whether the arc starting at angle `from` and sweeping `sweep` (>= 0) in direction `s` (+1 from
/// x towards y, -1 the other way) avoids every blocked interval (tolerance ~1e-9 rad at each
/// end, so arcs ending exactly where a blocked interval begins are free).
pub(crate) fn arc_is_free(blocked: &[(f64, f64)], from: f64, sweep: f64, s: f64) -> bool {
    const TOL: f64 = 1e-9;
    if blocked.is_empty() {
        return true;
    }
    let start = if s > 0.0 { from } else { from - sweep };
    let lo = start.rem_euclid(TAU);
    let hi = lo + sweep;
    blocked.iter().all(|&(a, b)| {
        [0.0, TAU].iter().all(|&shift| {
            let (a, b) = (a + shift, b + shift);
            if sweep <= TOL {
                // A point: free unless strictly inside.
                !(lo > a + TOL && lo < b - TOL)
            } else {
                lo.max(a) >= hi.min(b) - TOL
            }
        })
    })
}

impl Grid {
    fn build(area: &Area, disk_boxes: &[Aabb], capsule_boxes: &[Aabb]) -> Grid {
        let n_shapes = disk_boxes.len() + capsule_boxes.len();
        let origin = V2::new(area.north_min_m, area.east_min_m);
        let w = area.north_max_m - area.north_min_m;
        let h = area.east_max_m - area.east_min_m;
        // About two shapes per cell, at most 128 x 128 cells.
        let target_cells = (n_shapes * 8).clamp(1, 128 * 128) as f64;
        let cell_m = ((w * h) / target_cells).sqrt().max(w.max(h) / 128.0);
        let nx = ((w / cell_m).ceil() as usize).clamp(1, 128);
        let ny = ((h / cell_m).ceil() as usize).clamp(1, 128);
        let mut grid = Grid {
            origin,
            cell_m,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for (i, b) in disk_boxes.iter().enumerate() {
            grid.insert(b, ShapeRef::Disk(i as u32));
        }
        for (i, b) in capsule_boxes.iter().enumerate() {
            grid.insert(b, ShapeRef::Capsule(i as u32));
        }
        grid
    }

    fn cell_of(&self, p: V2) -> (usize, usize) {
        let fx = ((p.x - self.origin.x) / self.cell_m).floor();
        let fy = ((p.y - self.origin.y) / self.cell_m).floor();
        (
            (fx.max(0.0) as usize).min(self.nx - 1),
            (fy.max(0.0) as usize).min(self.ny - 1),
        )
    }

    fn insert(&mut self, b: &Aabb, s: ShapeRef) {
        let (x0, y0) = self.cell_of(b.min);
        let (x1, y1) = self.cell_of(b.max);
        for x in x0..=x1 {
            for y in y0..=y1 {
                self.cells[x * self.ny + y].push(s);
            }
        }
    }

    /// Visits the cells the segment `a b` (inside the area) passes through, in order from `a`
    /// (Amanatides & Woo 1987), until `visit` returns false. Shapes partly outside the area sit in
    /// the border cells, which the clamped traversal covers.
    fn traverse(&self, a: V2, b: V2, mut visit: impl FnMut(&[ShapeRef]) -> bool) {
        let (mut ix, mut iy) = self.cell_of(a);
        let (ex, ey) = self.cell_of(b);
        let d = b - a;
        let step_x: isize = if d.x > 0.0 { 1 } else { -1 };
        let step_y: isize = if d.y > 0.0 { 1 } else { -1 };
        let next_boundary = |i: usize, step: isize, o: f64| {
            let edge = if step > 0 { i + 1 } else { i } as f64;
            o + edge * self.cell_m
        };
        let mut t_max_x = if d.x != 0.0 {
            (next_boundary(ix, step_x, self.origin.x) - a.x) / d.x
        } else {
            f64::INFINITY
        };
        let mut t_max_y = if d.y != 0.0 {
            (next_boundary(iy, step_y, self.origin.y) - a.y) / d.y
        } else {
            f64::INFINITY
        };
        let t_dx = if d.x != 0.0 {
            self.cell_m / d.x.abs()
        } else {
            f64::INFINITY
        };
        let t_dy = if d.y != 0.0 {
            self.cell_m / d.y.abs()
        } else {
            f64::INFINITY
        };
        // Bounded loop: at most nx + ny + 2 cells.
        for _ in 0..(self.nx + self.ny + 2) {
            if !visit(&self.cells[ix * self.ny + iy]) {
                return;
            }
            if ix == ex && iy == ey {
                return;
            }
            if t_max_x < t_max_y {
                let nx = ix as isize + step_x;
                if nx < 0 || nx >= self.nx as isize || t_max_x > 1.0 {
                    break;
                }
                ix = nx as usize;
                t_max_x += t_dx;
            } else {
                let ny = iy as isize + step_y;
                if ny < 0 || ny >= self.ny as isize || t_max_y > 1.0 {
                    break;
                }
                iy = ny as usize;
                t_max_y += t_dy;
            }
        }
        // Rounding at a cell corner can stop the walk a cell short: visit the end cell too.
        visit(&self.cells[ex * self.ny + ey]);
    }
}

/// The angle of `p` seen from `c`, in `[0, 2 pi)`.
pub(crate) fn angle_on(c: V2, p: V2) -> f64 {
    angle_of(p - c).rem_euclid(TAU)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::world::Obstacle;

    #[test]
    fn a_polygon_vertex_whose_edge_bands_touch_its_bend_at_the_normals_keeps_its_outer_arc() {
        // Given a triangle whose vertex at (258.7, 561.95) is a tip of a 50-vertex star (where
        // the offset sides of both edge bands touch the vertex's bend exactly at the normals,
        // a tangency rounding reports as no crossing), inflated by 0.5 m.
        let (v, prev, next) = (
            V2::new(258.71202325191655, 561.9522227103307),
            V2::new(291.6485409138474, 582.4921783260803),
            V2::new(263.35518395133687, 529.8951925239213),
        );
        let w = World::new(
            crate::plan::world::Area {
                north_min_m: 0.0,
                north_max_m: 1000.0,
                east_min_m: 0.0,
                east_max_m: 1000.0,
            },
            vec![Obstacle::Polygon {
                vertices_ne_m: vec![prev, v, next],
            }],
            crate::plan::world::Inflation::default(),
        )
        .expect("world");
        let cs = CSpace::new(&w, 0.5);
        let b = cs
            .bends
            .iter()
            .find(|b| (b.c - v).norm() < 1e-9)
            .expect("the vertex's bend");
        // Then the arc facing away from the triangle is free, the one inside blocked.
        let blocked = cs.blocked_intervals(b.c, b.r);
        let away = angle_of(v - (prev + next) * 0.5);
        let inward = angle_of((prev + next) * 0.5 - v);
        let inside = |a: f64| blocked.iter().any(|&(lo, hi)| lo < a && a < hi);
        assert!(!inside(away.rem_euclid(TAU)), "{blocked:?}");
        assert!(inside(inward.rem_euclid(TAU)), "{blocked:?}");
    }

    fn world(obstacles: Vec<Obstacle>) -> World {
        World::square_100_m(obstacles, 1.0)
    }

    #[test]
    fn segment_queries_match_brute_force() {
        // Given a field of circles and a square, and many random segments.
        let mut obs = Vec::new();
        let mut x: u64 = 12345;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 10_000) as f64 / 100.0
        };
        for _ in 0..60 {
            obs.push(Obstacle::Circle {
                center_ne_m: V2::new(rnd(), rnd()),
                radius_m: 1.0 + rnd() / 50.0,
            });
        }
        obs.push(Obstacle::Polygon {
            vertices_ne_m: vec![
                V2::new(40.0, 40.0),
                V2::new(40.0, 60.0),
                V2::new(60.0, 60.0),
                V2::new(60.0, 40.0),
            ],
        });
        let w = world(obs);
        let cs = CSpace::new(&w, 1.0);
        let mut stamp = vec![0u32; cs.shape_count()];
        for tick in 1..2000u32 {
            let (a, b) = (V2::new(rnd(), rnd()), V2::new(rnd(), rnd()));
            // When checked through the grid, then Then it agrees with the exact world check.
            let grid = cs.segment_is_free(a, b, &mut stamp, tick);
            let exact = w.segment_clearance_m(a, b) >= -TOUCH_TOL_M;
            let margin = w.segment_clearance_m(a, b).abs();
            if margin > 1e-6 {
                assert_eq!(grid, exact, "segment {a:?} -> {b:?}");
            }
        }
    }

    #[test]
    fn blocked_intervals_of_a_polygon_vertex_are_its_interior_side() {
        // A unit-inflated square: the bend at the vertex (0,0) is free only on the outer quarter.
        let w = world(vec![Obstacle::Polygon {
            vertices_ne_m: vec![
                V2::new(10.0, 10.0),
                V2::new(20.0, 10.0),
                V2::new(20.0, 20.0),
                V2::new(10.0, 20.0),
            ],
        }]);
        let cs = CSpace::new(&w, 1.0);
        assert_eq!(cs.bends.len(), 4);
        let blocked = cs.blocked_intervals(V2::new(10.0, 10.0), 1.0);
        // Free: angles between pi and 3pi/2 (pointing -x and -y).
        let free_mid = 1.25 * std::f64::consts::PI;
        assert!(arc_is_free(&blocked, free_mid - 0.7, 1.4, 1.0));
        assert!(!arc_is_free(&blocked, free_mid - 0.9, 1.8, 1.0));
        assert!(!arc_is_free(&blocked, 0.1, 0.2, 1.0));
    }

    #[test]
    fn blocked_intervals_of_overlapping_disks_and_walls() {
        let w = world(vec![
            Obstacle::Circle {
                center_ne_m: V2::new(50.0, 50.0),
                radius_m: 2.0,
            },
            Obstacle::Circle {
                center_ne_m: V2::new(54.0, 50.0),
                radius_m: 2.0,
            },
        ]);
        let cs = CSpace::new(&w, 1.0);
        let b = cs.blocked_intervals(V2::new(50.0, 50.0), 3.0);
        // Towards +x (angle 0) the other disk blocks; towards -x the arc is free.
        assert!(!arc_is_free(&b, -0.1, 0.2, 1.0));
        assert!(arc_is_free(&b, std::f64::consts::PI - 0.5, 1.0, -1.0));
        // A bend near the southern boundary is blocked below it.
        let b = cs.blocked_intervals(V2::new(1.0, 50.0), 3.0);
        assert!(!arc_is_free(&b, std::f64::consts::PI - 0.1, 0.2, 1.0));
        assert!(arc_is_free(&b, -0.3, 0.6, 1.0));
    }
}
