//! A planner that is never trapped: the potential field's preference for room around obstacles,
//! guided by an exact navigation function.
//!
//! The paper's APF descends `J = J_att + J_add + sum J_rep` (eq. (27)) and stops in any local
//! minimum. Here the attractive term is replaced by the geodesic distance to the goal in the free
//! space, a navigation function in the sense of Rimon & Koditschek (1992) whose only minimum is
//! the goal, and the repulsive term by a hard buffer: obstacles are grown by the world's
//! inflation `R` (vehicle radius + margin) plus a buffer `b`, like the repulsive field's
//! influence distance `p0` keeping the vehicle off their surface. Following the navigation
//! function's steepest descent from the start is the shortest path in that grown space, which
//! `plan::tangent` computes exactly (A* over tangent segments and arcs).
//!
//! 1. Buffers `b = preferred, preferred / ratio, ...` down to `min_buffer_m` are tried, largest
//!    first, each capped at half the start's and the goal's clearance (so both stay outside the
//!    grown obstacles). For each, an exact topological test (`topology`) says in microseconds
//!    whether start and goal are connected; the first connected buffer is searched. Its path is
//!    kept if it is at most `max_detour_ratio` times the straight line or the path at the
//!    smallest buffer (a wide berth is not worth any detour); otherwise smaller buffers follow.
//! 2. Each arc of the geodesic becomes the fewest lines tangent to it from outside (a
//!    circumscribed polygon, each corner turning at most 45 degrees) whose chain is free at
//!    `R + b / 2`; where none is, chords with sagitta at most `b / 4`, which are free by
//!    construction: a chord point is within `b / 4` of an arc point that keeps `R + b` from
//!    every obstacle, so chords keep `R + 3b/4`. Tangent segments keep `R + b`.
//! 3. Line-of-sight shortcuts, each checked exactly against obstacles grown by `R + b / 2`, give
//!    the waypoints.
//!
//! Guarantees: every segment of `path` and `waypoints` keeps at least `R + b / 2` >= `R`
//! ([`Plan::clearance_m`]). If any path keeping `R + min_buffer_m` exists (and start and goal
//! have any positive clearance), one is returned; otherwise [`Outcome::NoPath`].
//! Its length is at most `max_detour_ratio` times the shortest path keeping `R + min_buffer_m`
//! (not counting the chords, which only shorten it, and the shortcuts, which shorten it more). Planning is deterministic and
//! takes milliseconds at 100 obstacles (see `rcaapf bench plan`), so the companion can replan
//! mid-flight from wherever the vehicle is.

use super::cspace::CSpace;
use super::geometry::V2;
use super::shortcut::shortcut;
use super::tangent::{self, push_point};
use super::topology;
use super::world::{Endpoint, PlanError, World};
use super::{check_min, Outcome, ParamError, Plan, Planner};

/// Parameters of [`RobustPlanner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustParams {
    /// Buffer beyond the inflation the planner keeps when the world leaves room for it (m).
    /// Default 0.5, range >= `min_buffer_m`. The robust counterpart of the APF's `p0_m`.
    pub preferred_buffer_m: f64,
    /// Smallest buffer tried (m). Default 0.001, range > 0. Gaps narrower than
    /// `2 (R + min_buffer_m)` count as closed.
    pub min_buffer_m: f64,
    /// Ratio between successive buffers tried. Default 4, range > 1.
    pub buffer_ratio: f64,
    /// Largest detour accepted for a larger buffer: a buffer is used only if its path is at most
    /// this many times as long as the path at the smallest buffer (or as the straight line).
    /// Default 1.05, range >= 1. 1 always takes the shortest path; large values always keep the
    /// preferred buffer where it fits.
    pub max_detour_ratio: f64,
}

impl Default for RobustParams {
    fn default() -> Self {
        RobustParams {
            preferred_buffer_m: 0.5,
            min_buffer_m: 0.001,
            buffer_ratio: 4.0,
            max_detour_ratio: 1.05,
        }
    }
}

/// See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobustPlanner {
    pub params: RobustParams,
}

/// What a robust plan cost, for benchmarks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobustStats {
    /// Buffer used (m), 0 when no path was found.
    pub buffer_m: f64,
    /// Buffers tried (topological tests run).
    pub buffers_tried: u32,
    /// A* states expanded.
    pub expanded: u32,
    /// Tangent segments checked for collisions.
    pub segments_checked: u32,
}

impl RobustPlanner {
    /// A planner with the given parameters.
    pub fn new(params: RobustParams) -> Self {
        RobustPlanner { params }
    }

    /// Checks every parameter against its documented range.
    ///
    /// # Errors
    /// [`ParamError`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), ParamError> {
        let p = &self.params;
        check_min("min_buffer_m", p.min_buffer_m, 0.0, true)?;
        check_min(
            "preferred_buffer_m",
            p.preferred_buffer_m,
            p.min_buffer_m,
            false,
        )?;
        check_min("buffer_ratio", p.buffer_ratio, 1.0, true)?;
        check_min("max_detour_ratio", p.max_detour_ratio, 1.0, false)?;
        Ok(())
    }

    /// [`Planner::plan`], also returning what it cost.
    ///
    /// # Errors
    /// As [`Planner::plan`].
    pub fn plan_with_stats(
        &self,
        world: &World,
        start: V2,
        goal: V2,
    ) -> Result<(Plan, RobustStats), PlanError> {
        world.check_endpoint(start, Endpoint::Start)?;
        world.check_endpoint(goal, Endpoint::Goal)?;
        let r = world.inflation().total_m();
        let mut stats = RobustStats::default();
        if (goal - start).norm() <= 1e-9 {
            let plan = Plan {
                outcome: Outcome::Reached,
                path: vec![start, goal],
                waypoints: vec![start, goal],
                clearance_m: r,
            };
            return Ok((plan, stats));
        }
        let slack = world
            .clearance_at_m(start)
            .0
            .min(world.clearance_at_m(goal).0);
        let p = self.params;
        let min_b = p.min_buffer_m.max(1e-9);
        let ratio = if p.buffer_ratio > 1.0 {
            p.buffer_ratio
        } else {
            4.0
        };
        // Buffers to try, largest first, each capped at half the endpoints' slack.
        let mut levels: Vec<f64> = Vec::new();
        let mut level = p.preferred_buffer_m.max(min_b);
        loop {
            let b = level.min(0.5 * slack);
            if b > 0.0 && levels.last() != Some(&b) {
                levels.push(b);
            }
            if level <= min_b {
                break;
            }
            level = (level / ratio).max(min_b);
        }
        let attempt = |b: f64, max_len_m: f64, stats: &mut RobustStats| {
            stats.buffers_tried += 1;
            let cs = CSpace::new(world, r + b);
            if !topology::connected(&cs, start, goal) {
                return None;
            }
            let (geo, st) = tangent::shortest_path(&cs, start, goal, max_len_m);
            stats.expanded += st.expanded;
            stats.segments_checked += st.segments_checked;
            geo
        };
        let straight_m = (goal - start).norm();
        let detour = p.max_detour_ratio.max(1.0);
        let smallest = levels.last().copied();
        // 1. The preferred buffer, if its path is within the detour of the straight line (a
        //    bounded search: it gives up as soon as the path would be longer).
        // 2. Otherwise the path at the smallest buffer (the reference), then the buffers in
        //    between, largest first, each bounded by the detour over the reference.
        let mut chosen: Option<(tangent::Geodesic, f64)> = None;
        if let Some(&first) = levels.first() {
            if levels.len() > 1 {
                chosen = attempt(first, detour * straight_m, &mut stats).map(|g| (g, first));
            }
        }
        if chosen.is_none() {
            if let Some(b_min) = smallest {
                if let Some(reference) = attempt(b_min, f64::INFINITY, &mut stats) {
                    let bound = detour * reference.length_m;
                    chosen = levels[..levels.len() - 1]
                        .iter()
                        .find_map(|&b| attempt(b, bound, &mut stats).map(|g| (g, b)))
                        .or(Some((reference, b_min)));
                }
            }
        }
        let Some((geo, b)) = chosen else {
            let plan = Plan {
                outcome: Outcome::NoPath,
                path: vec![start],
                waypoints: vec![start],
                clearance_m: r,
            };
            return Ok((plan, stats));
        };
        let check = CSpace::new(world, r + 0.5 * b);
        let mut stamp = vec![0u32; check.shape_count()];
        let mut tick = 0u32;
        let mut free = |a: V2, c: V2| {
            tick = tick.wrapping_add(1);
            if tick == 0 {
                stamp.fill(0);
                tick = 1;
            }
            check.segment_is_free(a, c, &mut stamp, tick)
        };
        let path = route(&geo, b, &mut free);
        let waypoints = shortcut(&path, &mut free);
        stats.buffer_m = b;
        let plan = Plan {
            outcome: Outcome::Reached,
            path,
            waypoints,
            clearance_m: r + 0.5 * b,
        };
        Ok((plan, stats))
    }
}

/// The geodesic as a polyline that keeps `R + b / 2` (`free` checks a segment at that
/// clearance). Each arc becomes the fewest lines tangent to it from outside (each turning at most
/// 45 degrees, so the detour is at most 5.5% of the arc) whose chain is free, or, where none is,
/// chords of sagitta `b / 4`, which are free by construction (see the module documentation).
fn route(geo: &tangent::Geodesic, b: f64, free: &mut impl FnMut(V2, V2) -> bool) -> Vec<V2> {
    let mut out: Vec<V2> = Vec::new();
    for piece in &geo.pieces {
        let ends = piece.chord_points(f64::INFINITY);
        let (Some(&first), Some(&last)) = (ends.first(), ends.last()) else {
            continue;
        };
        let tangent::Piece::Arc { sweep_rad, .. } = *piece else {
            push_point(&mut out, first);
            push_point(&mut out, last);
            continue;
        };
        push_point(&mut out, first);
        let chords = piece.chord_points(0.25 * b);
        let k_min = (sweep_rad / std::f64::consts::FRAC_PI_4).ceil().max(1.0) as usize;
        let k_max = chords.len().saturating_sub(2).max(k_min);
        let outer = (k_min..=k_max.min(k_min + 6)).find_map(|k| {
            let v = piece.outer_vertices(k);
            let mut prev = first;
            for &p in v.iter().chain(std::iter::once(&last)) {
                if !free(prev, p) {
                    return None;
                }
                prev = p;
            }
            Some(v)
        });
        match outer {
            Some(v) if sweep_rad > 1e-9 => {
                for p in v {
                    push_point(&mut out, p);
                }
            }
            _ => {
                for p in chords {
                    push_point(&mut out, p);
                }
            }
        }
        push_point(&mut out, last);
    }
    out
}

impl Planner for RobustPlanner {
    fn name(&self) -> &'static str {
        "robust"
    }

    fn plan(&self, world: &World, start: V2, goal: V2) -> Result<Plan, PlanError> {
        self.plan_with_stats(world, start, goal).map(|(p, _)| p)
    }
}
