//! Shortest paths among inflated circles and polygons: A* on the tangent (reduced visibility)
//! graph, built lazily.
//!
//! In a plane with convex-cornered obstacles the shortest path is a chain of straight tangent
//! segments and arcs that wrap the obstacles' convex boundary pieces (Lee & Preparata 1984; for
//! disks, Chew 1985). Here those pieces are the "bends" of [`CSpace`]: the inflated circles and,
//! for polygons, circles of the inflation radius around the convex vertices (the offset edges of
//! an inflated polygon are the outer tangents between consecutive vertex circles). A state of the
//! search is the point where a tangent segment arrives on a bend, with the direction in which
//! the path then wraps it (`s = +1` towards increasing angle, `-1` the other way); from there it
//! follows the bend's arc and leaves on a tangent to another bend or to the goal. Departing
//! tangents of a bend are computed and checked once, the first time the bend is expanded; arcs
//! are checked against the bend's blocked intervals. The heuristic (straight distance to the
//! goal) is consistent, so the first time the goal is popped its path is the shortest one in the
//! free space of the `CSpace` (up to the touching tolerance).

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::f64::consts::TAU;

use super::cspace::{angle_on, arc_is_free, CSpace};
use super::geometry::{cross, tangent, unit, V2};

/// One piece of a geodesic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Piece {
    /// Straight from `from` to `to`.
    Segment { from: V2, to: V2 },
    /// Along the circle `(c, r)` from angle `from_rad`, sweeping `sweep_rad >= 0` in direction
    /// `s`.
    Arc {
        c: V2,
        r: f64,
        from_rad: f64,
        sweep_rad: f64,
        s: f64,
    },
}

/// A shortest path: its pieces from start to goal and its exact length.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Geodesic {
    pub pieces: Vec<Piece>,
    pub length_m: f64,
}

impl Geodesic {
    /// The path as a polyline whose chords cut into each wrapped circle by at most `sagitta_m`
    /// (> 0). Starts at the start and ends at the goal.
    #[cfg(test)]
    pub fn polyline(&self, sagitta_m: f64) -> Vec<V2> {
        let mut out: Vec<V2> = Vec::new();
        for piece in &self.pieces {
            match *piece {
                Piece::Segment { from, to } => {
                    push_point(&mut out, from);
                    push_point(&mut out, to);
                }
                Piece::Arc { .. } => {
                    for p in piece.chord_points(sagitta_m) {
                        push_point(&mut out, p);
                    }
                }
            }
        }
        out
    }
}

/// Appends `p` unless it repeats the last point.
pub(crate) fn push_point(out: &mut Vec<V2>, p: V2) {
    if out.last().is_none_or(|q| (p - *q).norm() > 1e-9) {
        out.push(p);
    }
}

impl Piece {
    /// For an arc, its end points and the points between them that split it into chords of
    /// sagitta at most `sagitta_m`; for a segment, its end points.
    pub fn chord_points(&self, sagitta_m: f64) -> Vec<V2> {
        match *self {
            Piece::Segment { from, to } => vec![from, to],
            Piece::Arc {
                c,
                r,
                from_rad,
                sweep_rad,
                s,
            } => {
                // A chord spanning angle d has sagitta r (1 - cos(d / 2)).
                let max_step = if sagitta_m >= r {
                    std::f64::consts::PI
                } else {
                    2.0 * (1.0 - sagitta_m / r).acos()
                };
                let k = (sweep_rad / max_step).ceil().max(1.0) as usize;
                (0..=k)
                    .map(|i| c + unit(from_rad + s * sweep_rad * (i as f64 / k as f64)) * r)
                    .collect()
            }
        }
    }

    /// For an arc split into `k` equal parts, the vertices of the polygon circumscribed about
    /// it: lines tangent to the circle at the arc's ends and at the split points, meeting at
    /// radius `r / cos(sweep / 2k)`. The polyline `arc start, vertices..., arc end` never comes
    /// closer to the centre than `r`. Empty for segments.
    pub fn outer_vertices(&self, k: usize) -> Vec<V2> {
        match *self {
            Piece::Segment { .. } => Vec::new(),
            Piece::Arc {
                c,
                r,
                from_rad,
                sweep_rad,
                s,
            } => {
                let half = 0.5 * sweep_rad / k as f64;
                let rv = r / half.cos();
                (0..k)
                    .map(|i| c + unit(from_rad + s * (2 * i + 1) as f64 * half) * rv)
                    .collect()
            }
        }
    }
}

/// Whether a whole circle is blocked, and its blocked intervals as (start, end, longer than
/// pi) unit vectors.
type BlockedDirs = (bool, Vec<(V2, V2, bool)>);

const START: u32 = 0;
const GOAL: u32 = 1;

/// A checked tangent segment from one node to another.
#[derive(Debug, Clone, Copy)]
struct Edge {
    to: u32,
    to_s: f64,
    /// Angle of the departure point on the source bend (unused when leaving the start).
    depart_rad: f64,
    /// Angle of the arrival point on the target bend (unused at the goal).
    arrive_rad: f64,
    from_p: V2,
    to_p: V2,
    len: f64,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    edge: u32,
    g: f64,
    parent: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    entry: u32,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, o: &Self) -> Ordering {
        // Min-heap on f; ties broken by insertion order for determinism.
        o.f.total_cmp(&self.f)
            .then_with(|| o.entry.cmp(&self.entry))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Work counters of one search, for benchmarks and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct SearchStats {
    pub expanded: u32,
    pub bends_opened: u32,
    pub segments_checked: u32,
}

struct Search<'a, 'w> {
    cs: &'a CSpace<'w>,
    start: V2,
    goal: V2,
    edges: Vec<Edge>,
    /// Per bend and direction (index 2 k + (s > 0)), the ids of its departing edges.
    out: Vec<Option<Vec<u32>>>,
    blocked: Vec<Option<Vec<(f64, f64)>>>,
    /// The same intervals as (whole circle blocked, [(start, end, longer than pi)] as unit
    /// vectors), to test a point without trigonometry.
    blocked_dirs: Vec<Option<BlockedDirs>>,
    stamp: Vec<u32>,
    tick: u32,
    stats: SearchStats,
}

impl<'a, 'w> Search<'a, 'w> {
    fn node(&self, id: u32) -> (V2, f64) {
        match id {
            START => (self.start, 0.0),
            GOAL => (self.goal, 0.0),
            k => {
                let b = self.cs.bends[(k - 2) as usize];
                (b.c, b.r)
            }
        }
    }

    fn segment_free(&mut self, a: V2, b: V2) -> bool {
        self.tick = self.tick.wrapping_add(1);
        if self.tick == 0 {
            self.stamp.fill(0);
            self.tick = 1;
        }
        self.stats.segments_checked += 1;
        self.cs.segment_is_free(a, b, &mut self.stamp, self.tick)
    }

    /// Adds the checked tangent edge from `from` (direction `s`) to `to` (direction `to_s`).
    fn try_edge(&mut self, from: u32, s: f64, to: u32, to_s: f64) -> Option<u32> {
        let (c1, r1) = self.node(from);
        let (c2, r2) = self.node(to);
        let (p1, p2) = tangent(c1, r1, s, c2, r2, to_s)?;
        // Cheap tests first: both ends in the area and on the free parts of their circles
        // (a tangent point inside a neighbouring obstacle means the segment is blocked too).
        if !(self.cs.area.contains(p1) && self.cs.area.contains(p2)) {
            return None;
        }
        if r1 > 0.0 && self.point_blocked(from, (p1 - c1) / r1) {
            return None;
        }
        if r2 > 0.0 && self.point_blocked(to, (p2 - c2) / r2) {
            return None;
        }
        if !self.segment_free(p1, p2) {
            return None;
        }
        let depart_rad = if r1 > 0.0 { angle_on(c1, p1) } else { 0.0 };
        let arrive_rad = if r2 > 0.0 { angle_on(c2, p2) } else { 0.0 };
        self.edges.push(Edge {
            to,
            to_s,
            depart_rad,
            arrive_rad,
            from_p: p1,
            to_p: p2,
            len: (p2 - p1).norm(),
        });
        Some((self.edges.len() - 1) as u32)
    }

    /// Whether the point of bend `node` in the unit direction `u` lies strictly inside one of
    /// its blocked intervals (by more than ~1e-9 rad).
    fn point_blocked(&mut self, node: u32, u: V2) -> bool {
        const TOL: f64 = 1e-9;
        let k = (node - 2) as usize;
        if self.blocked_dirs[k].is_none() {
            let intervals = self.blocked(node);
            let full = intervals.iter().any(|&(a, b)| b - a >= TAU - 1e-12);
            let dirs = intervals
                .iter()
                .map(|&(a, b)| (unit(a), unit(b), b - a > std::f64::consts::PI))
                .collect();
            self.blocked_dirs[k] = Some((full, dirs));
        }
        let Some((full, dirs)) = self.blocked_dirs[k].as_ref() else {
            return false;
        };
        *full
            || dirs.iter().any(|&(ua, ub, long)| {
                if long {
                    // Inside unless in the complementary interval from b to a (shorter than pi).
                    !(cross(ub, u) >= -TOL && cross(u, ua) >= -TOL)
                } else {
                    cross(ua, u) > TOL && cross(u, ub) > TOL
                }
            })
    }

    fn blocked(&mut self, node: u32) -> &[(f64, f64)] {
        let k = (node - 2) as usize;
        if self.blocked[k].is_none() {
            let b = self.cs.bends[k];
            self.blocked[k] = Some(self.cs.blocked_intervals(b.c, b.r));
        }
        self.blocked[k].as_deref().unwrap_or(&[])
    }

    /// The departing edges of bend node `node` travelled in direction `s`.
    fn departures(&mut self, node: u32, s: f64) -> Vec<u32> {
        let slot = 2 * (node - 2) as usize + usize::from(s > 0.0);
        if let Some(v) = &self.out[slot] {
            return v.clone();
        }
        self.stats.bends_opened += 1;
        let mut ids = Vec::new();
        let fully_blocked = {
            let b = self.blocked(node);
            b.len() == 1 && b[0].0 <= 0.0 && b[0].1 >= TAU
        };
        if !fully_blocked {
            if let Some(e) = self.try_edge(node, s, GOAL, 1.0) {
                ids.push(e);
            }
            let n = self.cs.bends.len() as u32;
            for j in 0..n {
                let to = j + 2;
                if to == node {
                    continue;
                }
                for to_s in [1.0, -1.0] {
                    if let Some(e) = self.try_edge(node, s, to, to_s) {
                        ids.push(e);
                    }
                }
            }
        }
        self.out[slot] = Some(ids.clone());
        ids
    }
}

/// The shortest path from `start` to `goal` in the free space of `cs`, or `None` when the
/// tangent graph does not connect them or when the shortest path is longer than `max_len_m`
/// (the search stops as soon as it can prove that, which makes bounded searches cheap). Both
/// points must be free in `cs`.
pub(crate) fn shortest_path(
    cs: &CSpace<'_>,
    start: V2,
    goal: V2,
    max_len_m: f64,
) -> (Option<Geodesic>, SearchStats) {
    let n_bends = cs.bends.len();
    let mut search = Search {
        cs,
        start,
        goal,
        edges: Vec::new(),
        out: vec![None; 2 * n_bends],
        blocked: vec![None; n_bends],
        blocked_dirs: vec![None; n_bends],
        stamp: vec![0; cs.shape_count()],
        tick: 0,
        stats: SearchStats::default(),
    };
    let mut entries: Vec<Entry> = Vec::new();
    let mut open = BinaryHeap::new();
    let mut closed: Vec<bool> = Vec::new();
    let h = |p: V2| (goal - p).norm();

    // Edges leaving the start: straight to the goal, or to either side of any bend.
    let mut first = Vec::new();
    if let Some(e) = search.try_edge(START, 1.0, GOAL, 1.0) {
        first.push(e);
    }
    for j in 0..n_bends as u32 {
        for to_s in [1.0, -1.0] {
            if let Some(e) = search.try_edge(START, 1.0, j + 2, to_s) {
                first.push(e);
            }
        }
    }
    for e in first {
        let edge = search.edges[e as usize];
        entries.push(Entry {
            edge: e,
            g: edge.len,
            parent: u32::MAX,
        });
        open.push(Open {
            f: edge.len + h(edge.to_p),
            entry: (entries.len() - 1) as u32,
        });
    }

    while let Some(Open { entry, f }) = open.pop() {
        if f > max_len_m {
            break; // every remaining path is longer (the heuristic never overestimates)
        }
        let Entry { edge: eid, g, .. } = entries[entry as usize];
        if closed.len() < search.edges.len() {
            closed.resize(search.edges.len(), false);
        }
        if closed[eid as usize] {
            continue;
        }
        closed[eid as usize] = true;
        search.stats.expanded += 1;
        let edge = search.edges[eid as usize];
        if edge.to == GOAL {
            return (Some(reconstruct(&search, &entries, entry)), search.stats);
        }
        let (_, r) = search.node(edge.to);
        for d in search.departures(edge.to, edge.to_s) {
            let dep = search.edges[d as usize];
            if closed.get(d as usize).copied().unwrap_or(false) {
                continue;
            }
            let sweep = sweep_rad(edge.arrive_rad, dep.depart_rad, edge.to_s);
            if !arc_is_free(search.blocked(edge.to), edge.arrive_rad, sweep, edge.to_s) {
                continue;
            }
            let g2 = g + r * sweep + dep.len;
            entries.push(Entry {
                edge: d,
                g: g2,
                parent: entry,
            });
            open.push(Open {
                f: g2 + h(dep.to_p),
                entry: (entries.len() - 1) as u32,
            });
        }
    }
    (None, search.stats)
}

/// Angle swept from `from` to `to` in direction `s` (>= 0, < 2 pi); tiny negative rounding
/// becomes 0 instead of a full turn.
fn sweep_rad(from: f64, to: f64, s: f64) -> f64 {
    let d = if s > 0.0 { to - from } else { from - to };
    let w = d.rem_euclid(TAU);
    if w > TAU - 1e-9 {
        0.0
    } else {
        w
    }
}

fn reconstruct(search: &Search<'_, '_>, entries: &[Entry], last: u32) -> Geodesic {
    let mut chain = Vec::new();
    let mut cur = last;
    while cur != u32::MAX {
        chain.push(entries[cur as usize]);
        cur = entries[cur as usize].parent;
    }
    chain.reverse();
    let mut pieces = Vec::new();
    let mut length_m = 0.0;
    for (i, e) in chain.iter().enumerate() {
        let edge = search.edges[e.edge as usize];
        if i > 0 {
            let prev = search.edges[chain[i - 1].edge as usize];
            let (c, r) = search.node(prev.to);
            let sweep = sweep_rad(prev.arrive_rad, edge.depart_rad, prev.to_s);
            if sweep > 0.0 {
                pieces.push(Piece::Arc {
                    c,
                    r,
                    from_rad: prev.arrive_rad,
                    sweep_rad: sweep,
                    s: prev.to_s,
                });
                length_m += r * sweep;
            }
        }
        pieces.push(Piece::Segment {
            from: edge.from_p,
            to: edge.to_p,
        });
        length_m += edge.len;
    }
    Geodesic { pieces, length_m }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::world::{Obstacle, World};

    fn world(obstacles: Vec<Obstacle>) -> World {
        World::square_100_m(obstacles, 0.0)
    }

    #[test]
    fn wraps_a_single_disk_with_the_analytic_length() {
        // Given a disk of radius 10 centred between start and goal 60 m apart.
        let w = world(vec![Obstacle::Circle {
            center_ne_m: V2::new(50.0, 50.0),
            radius_m: 10.0,
        }]);
        let cs = CSpace::new(&w, 0.0);
        let (geo, _) = shortest_path(&cs, V2::new(20.0, 50.0), V2::new(80.0, 50.0), f64::INFINITY);
        let geo = geo.expect("path around the disk");
        // Then the length is 2 sqrt(30^2 - 10^2) + 10 (pi - 2 acos(10 / 30)).
        let expect = 2.0 * (900.0f64 - 100.0).sqrt()
            + 10.0 * (std::f64::consts::PI - 2.0 * (10.0f64 / 30.0).acos());
        assert!((geo.length_m - expect).abs() < 1e-9, "{}", geo.length_m);
        // And the polyline stays outside the disk minus the allowed sagitta.
        for p in geo.polyline(0.01) {
            assert!((p - V2::new(50.0, 50.0)).norm() >= 10.0 - 1e-9);
        }
    }

    #[test]
    fn goes_around_a_square_along_its_edges() {
        let w = world(vec![Obstacle::Polygon {
            vertices_ne_m: vec![
                V2::new(40.0, 40.0),
                V2::new(60.0, 40.0),
                V2::new(60.0, 60.0),
                V2::new(40.0, 60.0),
            ],
        }]);
        // Inflated by 2 m: the path from (50, 30) to (50, 70) runs along the offset square.
        let cs = CSpace::new(&w, 2.0);
        let (geo, _) = shortest_path(&cs, V2::new(50.0, 30.0), V2::new(50.0, 70.0), f64::INFINITY);
        let geo = geo.expect("path");
        // Tangent to the vertex circle at (40, 40), quarter-plus turn, 20 m offset edge, back.
        let d = 200.0f64.sqrt();
        let turn = std::f64::consts::FRAC_PI_4 + (2.0 / d).asin();
        let expect = 2.0 * (d * d - 4.0).sqrt() + 20.0 + 2.0 * 2.0 * turn;
        assert!(
            (geo.length_m - expect).abs() < 1e-9,
            "{} vs {expect}",
            geo.length_m
        );
    }
}
