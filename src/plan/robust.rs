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
//! [`tangent`](super::tangent) computes exactly (A* over tangent segments and arcs).
//!
//! 1. Buffers `b = preferred, preferred / ratio, ...` down to `min_buffer_m` are tried, largest
//!    first, each capped at half the start's and the goal's clearance (so both stay outside the
//!    grown obstacles). For each, an exact topological test (`topology`) says in microseconds
//!    whether start and goal are connected; the first connected buffer is searched.
//! 2. The geodesic's arcs become chords with sagitta at most `b / 4`; every chord then keeps
//!    `R + 3b/4` from every obstacle (a chord point is within `b / 4` of an arc point that keeps
//!    `R + b`), tangent segments keep `R + b`.
//! 3. Line-of-sight shortcuts, each checked exactly against obstacles grown by `R + b / 2`, give
//!    the waypoints.
//!
//! Guarantees: every segment of `path` and `waypoints` keeps at least `R + b / 2` >= `R`
//! ([`Plan::clearance_m`]). If any path keeping `R + min_buffer_m` exists (and start and goal
//! have clearance above `2 min_buffer_m`), one is returned; otherwise [`Outcome::NoPath`].
//! Its length exceeds the shortest path keeping `R` only by what the buffer costs (about `2 b`
//! per obstacle wrapped), and shortcuts take some of that back. Planning is deterministic and
//! takes milliseconds at 100 obstacles (see `rcaapf bench plan`), so the companion can replan
//! mid-flight from wherever the vehicle is.

use super::cspace::CSpace;
use super::geometry::V2;
use super::shortcut::shortcut;
use super::tangent;
use super::topology;
use super::world::{Endpoint, PlanError, World};
use super::{Outcome, Plan, Planner};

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
}

impl Default for RobustParams {
    fn default() -> Self {
        RobustParams {
            preferred_buffer_m: 0.5,
            min_buffer_m: 0.001,
            buffer_ratio: 4.0,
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
        let mut level = p.preferred_buffer_m.max(min_b);
        let mut last_b = f64::NAN;
        loop {
            let b = level.min(0.5 * slack);
            if b > 0.0 && b != last_b {
                last_b = b;
                stats.buffers_tried += 1;
                let cs = CSpace::new(world, r + b);
                if topology::connected(&cs, start, goal) {
                    let (geo, st) = tangent::shortest_path(&cs, start, goal);
                    stats.expanded += st.expanded;
                    stats.segments_checked += st.segments_checked;
                    if let Some(geo) = geo {
                        let path = geo.polyline(0.25 * b);
                        let check = CSpace::new(world, r + 0.5 * b);
                        let mut stamp = vec![0u32; check.shape_count()];
                        let mut tick = 0u32;
                        let waypoints = shortcut(&path, |a, c| {
                            tick += 1;
                            check.segment_is_free(a, c, &mut stamp, tick)
                        });
                        stats.buffer_m = b;
                        let plan = Plan {
                            outcome: Outcome::Reached,
                            path,
                            waypoints,
                            clearance_m: r + 0.5 * b,
                        };
                        return Ok((plan, stats));
                    }
                }
            }
            if level <= min_b || b <= 0.0 {
                break;
            }
            level = (level / ratio).max(min_b);
        }
        let plan = Plan {
            outcome: Outcome::NoPath,
            path: vec![start],
            waypoints: vec![start],
            clearance_m: r,
        };
        Ok((plan, stats))
    }
}

impl Planner for RobustPlanner {
    fn name(&self) -> &'static str {
        "robust"
    }

    fn plan(&self, world: &World, start: V2, goal: V2) -> Result<Plan, PlanError> {
        self.plan_with_stats(world, start, goal).map(|(p, _)| p)
    }
}
