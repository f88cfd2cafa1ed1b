//! Exact test of whether start and goal lie in the same connected piece of free space.
//!
//! The blocked set is a union of convex pieces: inflated circles (disks), inflated polygon edges
//! (capsules) and the four half-planes beyond the area's sides. Polygon interiors need no piece of
//! their own: start and goal lie outside them, and any loop through an interior can be pushed onto
//! the ring of capsules around it. Intersections of convex pieces are convex, so by the nerve
//! theorem every loop in the blocked set is homologous to a cycle of the overlap graph, drawn as
//! `ref_A -> w_AB -> ref_B -> ...` with `w_AB` a point of `A n B` and each leg inside its piece.
//! Start `s` and goal `g` are separated exactly when some such loop winds an odd number of times
//! around one of them and not the other, i.e. crosses the segment `s g` an odd number of times
//! (Jordan; the parity of crossings is a homology invariant in the plane minus `{s, g}`).
//!
//! The search is a union-find over the pieces that carries, per element, the parity of crossings
//! of its tree path to the root: adding an overlap edge that closes a cycle of odd parity proves
//! separation. Cost O(P log P + overlapping pairs) for P pieces; no sampling, no grid.

use super::cspace::CSpace;
use super::geometry::{closest_on_segment, closest_points_segments, cross, orient, V2};

#[derive(Debug, Clone, Copy)]
enum Piece {
    Disk { c: V2, r: f64 },
    Capsule { a: V2, b: V2, r: f64 },
}

impl Piece {
    fn bbox(&self) -> (V2, V2) {
        match *self {
            Piece::Disk { c, r } => (c - V2::new(r, r), c + V2::new(r, r)),
            Piece::Capsule { a, b, r } => (
                V2::new(a.x.min(b.x) - r, a.y.min(b.y) - r),
                V2::new(a.x.max(b.x) + r, a.y.max(b.y) + r),
            ),
        }
    }

    /// Crossings with `s g` of the leg from this piece's reference point to `w` (inside it).
    fn leg_crossings(&self, w: V2, s: V2, g: V2) -> u32 {
        match *self {
            Piece::Disk { c, .. } => crossings(c, w, s, g),
            Piece::Capsule { a, b, .. } => {
                let q = closest_on_segment(w, a, b);
                crossings(a, q, s, g) + crossings(q, w, s, g)
            }
        }
    }
}

/// A point of the intersection of the disks `(c1, r1)` and `(c2, r2)` on the segment between
/// their centres, or `None` when they do not meet (touching counts as meeting).
fn disk_witness(c1: V2, r1: f64, c2: V2, r2: f64) -> Option<V2> {
    let d = (c2 - c1).norm();
    if d > r1 + r2 {
        return None;
    }
    if d == 0.0 {
        return Some(c1);
    }
    let lo = (d - r2).max(0.0);
    let hi = d.min(r1);
    let t = (0.5 * (d + r1 - r2)).clamp(lo, hi);
    Some(c1 + (c2 - c1) * (t / d))
}

fn witness(p: &Piece, q: &Piece) -> Option<V2> {
    match (*p, *q) {
        (Piece::Disk { c: c1, r: r1 }, Piece::Disk { c: c2, r: r2 }) => {
            disk_witness(c1, r1, c2, r2)
        }
        (Piece::Disk { c, r }, Piece::Capsule { a, b, r: rk })
        | (Piece::Capsule { a, b, r: rk }, Piece::Disk { c, r }) => {
            disk_witness(c, r, closest_on_segment(c, a, b), rk)
        }
        (Piece::Capsule { a, b, r: r1 }, Piece::Capsule { a: c, b: d, r: r2 }) => {
            let (p1, p2) = closest_points_segments(a, b, c, d);
            disk_witness(p1, r1, p2, r2)
        }
    }
}

/// Number of crossings of the segment `p q` with the segment `s g`, counted with a half-open
/// side rule (a point on the line `s g` counts as being on its right), so that the crossings of a
/// closed polyline have the parity of its winding numbers around `s` and `g`.
fn crossings(p: V2, q: V2, s: V2, g: V2) -> u32 {
    let sp = orient(s, g, p) > 0.0;
    let sq = orient(s, g, q) > 0.0;
    if sp == sq {
        return 0;
    }
    let dir = q - p;
    let den = cross(g - s, dir);
    if den == 0.0 {
        return 0;
    }
    let t = cross(p - s, dir) / den;
    u32::from((0.0..=1.0).contains(&t))
}

struct ParityUnionFind {
    parent: Vec<u32>,
    parity: Vec<u8>,
    rank: Vec<u8>,
}

impl ParityUnionFind {
    fn new(n: usize) -> Self {
        ParityUnionFind {
            parent: (0..n as u32).collect(),
            parity: vec![0; n],
            rank: vec![0; n],
        }
    }

    /// Root of `x` and the parity of the path from `x` to it (with path compression).
    fn find(&mut self, x: usize) -> (usize, u8) {
        let mut path = Vec::new();
        let mut cur = x;
        while self.parent[cur] as usize != cur {
            path.push(cur);
            cur = self.parent[cur] as usize;
        }
        let root = cur;
        // Recompute parities from the top of the path down, then point everything at the root.
        let mut acc = 0u8;
        for &node in path.iter().rev() {
            acc ^= self.parity[node];
            self.parity[node] = acc;
            self.parent[node] = root as u32;
        }
        (root, if path.is_empty() { 0 } else { self.parity[x] })
    }

    /// Joins `a` and `b` with an edge of parity `p`. Returns false when this closes an odd cycle.
    fn union(&mut self, a: usize, b: usize, p: u8) -> bool {
        let (ra, pa) = self.find(a);
        let (rb, pb) = self.find(b);
        if ra == rb {
            return (pa ^ pb ^ p) == 0;
        }
        let (hi, lo) = if self.rank[ra] >= self.rank[rb] {
            (ra, rb)
        } else {
            (rb, ra)
        };
        self.parent[lo] = hi as u32;
        self.parity[lo] = pa ^ pb ^ p;
        if self.rank[hi] == self.rank[lo] {
            self.rank[hi] += 1;
        }
        true
    }
}

/// Whether `s` and `g` (both free points of `cs`) can be joined by a path in the free space of
/// `cs`. Touching pieces count as closing the gap between them.
pub(crate) fn connected(cs: &CSpace<'_>, s: V2, g: V2) -> bool {
    let mut pieces: Vec<Piece> = cs
        .disks
        .iter()
        .map(|d| Piece::Disk { c: d.c, r: d.r })
        .collect();
    pieces.extend(
        cs.capsules
            .iter()
            .filter(|k| k.r > 0.0 || k.a != k.b)
            .map(|k| Piece::Capsule {
                a: k.a,
                b: k.b,
                r: k.r,
            }),
    );
    let n = pieces.len();
    // Nodes n..n+4 are the half-planes north (x >= max), east, south, west.
    let mut uf = ParityUnionFind::new(n + 4);
    let area = cs.area;
    // Adjacent walls meet in a corner quadrant outside the area; their legs stay outside the
    // area, so they cross `s g` zero times.
    for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0)] {
        uf.union(n + a, n + b, 0);
    }
    for (i, p) in pieces.iter().enumerate() {
        let (lo, hi) = p.bbox();
        let walls = [
            (hi.x >= area.north_max_m, V2::new(1.0, 0.0)),
            (hi.y >= area.east_max_m, V2::new(0.0, 1.0)),
            (lo.x <= area.north_min_m, V2::new(-1.0, 0.0)),
            (lo.y <= area.east_min_m, V2::new(0.0, -1.0)),
        ];
        for (k, (maybe, dir)) in walls.iter().enumerate() {
            if !maybe {
                continue;
            }
            // The point of the piece furthest along `dir`; it is beyond the wall when they meet.
            let (w, leg) = match *p {
                Piece::Disk { c, r } => {
                    let w = c + dir * r;
                    (w, crossings(c, w, s, g))
                }
                Piece::Capsule { a, b, r } => {
                    let e = if a.dot(dir) >= b.dot(dir) { a } else { b };
                    let w = e + dir * r;
                    (w, crossings(a, e, s, g) + crossings(e, w, s, g))
                }
            };
            let beyond = match k {
                0 => w.x >= area.north_max_m,
                1 => w.y >= area.east_max_m,
                2 => w.x <= area.north_min_m,
                _ => w.y <= area.east_min_m,
            };
            if beyond && !uf.union(i, n + k, (leg & 1) as u8) {
                return false;
            }
        }
    }
    // Sweep over the pieces sorted by their southern bound to find overlapping pairs.
    let boxes: Vec<(V2, V2)> = pieces.iter().map(Piece::bbox).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| boxes[a].0.x.total_cmp(&boxes[b].0.x));
    for (oi, &i) in order.iter().enumerate() {
        for &j in &order[oi + 1..] {
            if boxes[j].0.x > boxes[i].1.x {
                break;
            }
            if boxes[j].0.y > boxes[i].1.y || boxes[i].0.y > boxes[j].1.y {
                continue;
            }
            if let Some(w) = witness(&pieces[i], &pieces[j]) {
                let legs = pieces[i].leg_crossings(w, s, g) + pieces[j].leg_crossings(w, s, g);
                if !uf.union(i, j, (legs & 1) as u8) {
                    return false;
                }
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::world::{Obstacle, World};

    fn world(obstacles: Vec<Obstacle>) -> World {
        World::square_100_m(obstacles, 0.0)
    }

    fn circle(n: f64, e: f64, r: f64) -> Obstacle {
        Obstacle::Circle {
            center_ne_m: V2::new(n, e),
            radius_m: r,
        }
    }

    #[test]
    fn ring_of_disks_separates_its_inside() {
        // Given twelve overlapping disks on a ring of radius 20 around (50, 50).
        let ring: Vec<Obstacle> = (0..12)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 12.0;
                circle(50.0 + 20.0 * a.cos(), 50.0 + 20.0 * a.sin(), 6.0)
            })
            .collect();
        let w = world(ring.clone());
        let cs = CSpace::new(&w, 0.0);
        // Then the centre is cut off from the outside, but two points inside are connected.
        assert!(!connected(&cs, V2::new(50.0, 50.0), V2::new(5.0, 5.0)));
        assert!(connected(&cs, V2::new(50.0, 50.0), V2::new(55.0, 45.0)));
        assert!(connected(&cs, V2::new(95.0, 95.0), V2::new(5.0, 5.0)));
        // And with one disk removed the ring opens.
        let w = world(ring[1..].to_vec());
        let cs = CSpace::new(&w, 0.0);
        assert!(connected(&cs, V2::new(50.0, 50.0), V2::new(5.0, 5.0)));
    }

    #[test]
    fn wall_of_disks_across_the_area_separates_its_sides() {
        // Disks of radius 3 every 5 m along east = 50, from the south to the north edge.
        let wall: Vec<Obstacle> = (0..=20)
            .map(|k| circle(k as f64 * 5.0, 50.0, 3.0))
            .collect();
        let w = world(wall.clone());
        let cs = CSpace::new(&w, 0.0);
        assert!(!connected(&cs, V2::new(50.0, 10.0), V2::new(50.0, 90.0)));
        assert!(connected(&cs, V2::new(10.0, 10.0), V2::new(90.0, 10.0)));
        // A 2 m gap at the north end (disk 20 removed, disk 19 at 95 m reaches 98 m < 100 m).
        let w = world(wall[..20].to_vec());
        let cs = CSpace::new(&w, 0.0);
        assert!(connected(&cs, V2::new(50.0, 10.0), V2::new(50.0, 90.0)));
        // Still open inflated by 1.9 m, closed at 2 m, where disk 19 touches the wall.
        assert!(connected(
            &CSpace::new(&w, 1.9),
            V2::new(50.0, 10.0),
            V2::new(50.0, 90.0)
        ));
        let cs = CSpace::new(&w, 2.0);
        assert!(!connected(&cs, V2::new(50.0, 10.0), V2::new(50.0, 90.0)));
    }

    #[test]
    fn polygon_box_around_the_goal() {
        // A square ring made of four thin rectangles around (50, 50) with the goal inside.
        let rect = |n0: f64, e0: f64, n1: f64, e1: f64| Obstacle::Polygon {
            vertices_ne_m: vec![
                V2::new(n0, e0),
                V2::new(n1, e0),
                V2::new(n1, e1),
                V2::new(n0, e1),
            ],
        };
        let obs = vec![
            rect(40.0, 40.0, 41.0, 60.0),
            rect(59.0, 40.0, 60.0, 60.0),
            rect(40.0, 40.0, 60.0, 41.0),
            rect(40.0, 59.0, 60.0, 60.0),
        ];
        let w = world(obs.clone());
        assert!(!connected(
            &CSpace::new(&w, 0.0),
            V2::new(50.0, 50.0),
            V2::new(5.0, 5.0)
        ));
        // With one side pulled 2 m away from the corner, a gap opens; inflated by 1.5 m it closes.
        let mut open = obs;
        open[3] = rect(43.0, 59.0, 60.0, 60.0);
        let w = world(open);
        assert!(connected(
            &CSpace::new(&w, 0.0),
            V2::new(50.0, 50.0),
            V2::new(5.0, 5.0)
        ));
        assert!(!connected(
            &CSpace::new(&w, 1.5),
            V2::new(50.0, 50.0),
            V2::new(5.0, 5.0)
        ));
    }
}
