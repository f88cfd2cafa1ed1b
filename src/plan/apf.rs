//! The paper's RCA-APF planner (section 4.3-4.4, Algorithm 1): descent of an artificial potential
//! on a grid of step `s` with eight moves.
//!
//! With `L_u` the UAV position, `L_g` the goal, `d = |L_u - L_g|` and, for each obstacle, `rho`
//! the distance from `L_u` to the obstacle inflated by the vehicle radius and margin (the paper's
//! "larger obstacle"):
//!
//! - attractive, eqs. (21)-(22): `J_att = q_att d^2 / 2`, `F_att = -q_att (L_u - L_g)`;
//! - additional, eqs. (23)-(24): for `d <= p_add`, `J_add = -q_add (d - p_add)^2 / 2`, so that
//!   `F_add = -grad J_add = q_add (d - p_add) (L_u - L_g) / d`, a pull towards the goal of size
//!   `q_add (p_add - d)`; 0 beyond `p_add`;
//! - repulsive, eqs. (25)-(26): for `rho <= p0`, `J_rep = q_rep (1/rho - 1/p0)^2 / 2`,
//!   `F_rep = q_rep (1/rho - 1/p0) / rho^2` along the outward normal; 0 beyond `p0`;
//! - total, eqs. (27)-(28): `J = sum_obstacles J_rep + J_att + J_add` (one goal).
//!
//! Readings where the paper is ambiguous:
//!
//! - Eqs. (23)-(26) write vector differences (`L_u - L_0`, `(L_u - L_g) - p_add`) where only
//!   distances make sense; the standard reading (Khatib 1986) is taken: `rho` is the distance to
//!   the nearest point of the (inflated) obstacle, not to its centre, and `d - p_add` compares
//!   distances.
//! - Eq. (23) as printed, `+q_add/2 [...]^2`, would push away from the goal inside `p_add`, while
//!   the text says the additional field "pulls it toward the target" and eq. (24) as printed has
//!   exactly that pull. The force (24) is kept and the potential's sign chosen to match it, so
//!   `F_add = -grad J_add` holds. The field is continuous (0 at `d = p_add`) and deepens the well
//!   at the goal, which counters goals placed near obstacles (GNRON).
//! - Algorithm 1 moves the UAV by its choice among eight neighbours on the `[s x s]` grid; the
//!   choice is the neighbour of least total potential `J` (ties: the first in the order N, NE,
//!   E, SE, S, SW, W, NW). Points inside an inflated obstacle have `J = +inf`.
//! - The descent is deterministic, so revisiting a grid point means it will cycle forever:
//!   that is the oscillation test, exact rather than a window heuristic, and the outcome is
//!   [`Outcome::Trapped`]. With no finite move it is trapped too.
//! - Algorithm 1 "breaks" when the UAV would leave `[M x Z]`. [`AreaRule::StayInside`] (default)
//!   never considers moves outside the area; [`AreaRule::StopOutside`] is the literal reading and
//!   ends with [`Outcome::OutOfBounds`] when the best move leaves it.
//! - The paper checks only grid points; here each chosen move is also checked as a segment, and
//!   a move that would cut into an inflated obstacle ends the run with [`Outcome::Collision`]
//!   (the path stops before it), so every returned path is collision-free.
//!
//! The trilateration part of Algorithm 1 (estimating the flown positions from RSS) is
//! localisation, not planning, and lives in `crate::localize`.

use std::collections::HashSet;

use super::cspace::CSpace;
use super::geometry::{dist_point_polygon, V2};
use super::shortcut::shortcut;
use super::world::{Endpoint, PlanError, World};
use super::{check_min, Outcome, ParamError, Plan, Planner};

/// What the APF does with moves that leave the area (Algorithm 1's `[M x Z]` test).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AreaRule {
    /// Moves outside the area are not candidates ("stays inside the area").
    #[default]
    StayInside,
    /// The best move is taken even if it leaves the area, which ends the run (Algorithm 1's
    /// `Break`).
    StopOutside,
}

/// Parameters of [`ApfPlanner`] (symbols of section 4.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApfParams {
    /// Attraction gain `q_att` of eq. (21) (1/m^0: `J` is in m^2 per unit gain). Default 1.0,
    /// range > 0.
    pub q_att: f64,
    /// Repulsion gain `q_rep` of eq. (25) (m^2 m^2). Default 100.0, range >= 0.
    pub q_rep: f64,
    /// Additional-field gain `q_add` of eq. (23). Default 10.0, range >= 0.
    pub q_add: f64,
    /// Influence distance `p0` of the repulsive field, eq. (25) (m). Default 3.0, range > 0.
    pub p0_m: f64,
    /// Radius `p_add` of the additional field around the goal, eq. (23) (m). Default 5.0,
    /// range >= 0.
    pub p_add_m: f64,
    /// Grid step `s` (m). Default 0.5, range > 0.
    pub step_m: f64,
    /// Step budget. Default 20000.
    pub max_steps: u32,
    /// Distance to the goal at which it counts as reached (m). Default 0.5 (one step: the
    /// grid's nearest point to the goal is within `s / sqrt(2)`), range >= `s / sqrt(2)`.
    pub acceptance_radius_m: f64,
    /// Moves outside the area. Default [`AreaRule::StayInside`].
    pub area_rule: AreaRule,
}

impl Default for ApfParams {
    fn default() -> Self {
        ApfParams {
            q_att: 1.0,
            q_rep: 100.0,
            q_add: 10.0,
            p0_m: 3.0,
            p_add_m: 5.0,
            step_m: 0.5,
            max_steps: 20_000,
            acceptance_radius_m: 0.5,
            area_rule: AreaRule::StayInside,
        }
    }
}

/// The paper's planner. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ApfPlanner {
    pub params: ApfParams,
}

/// Moves in the order N, NE, E, SE, S, SW, W, NW (north = +x, east = +y).
const MOVES: [(i64, i64); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

impl ApfPlanner {
    /// A planner with the given parameters.
    pub fn new(params: ApfParams) -> Self {
        ApfPlanner { params }
    }

    /// Checks every parameter against its documented range.
    ///
    /// # Errors
    /// [`ParamError`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), ParamError> {
        let q = &self.params;
        check_min("q_att", q.q_att, 0.0, true)?;
        check_min("q_rep", q.q_rep, 0.0, false)?;
        check_min("q_add", q.q_add, 0.0, false)?;
        check_min("p0_m", q.p0_m, 0.0, true)?;
        check_min("p_add_m", q.p_add_m, 0.0, false)?;
        check_min("step_m", q.step_m, 0.0, true)?;
        check_min(
            "acceptance_radius_m",
            q.acceptance_radius_m,
            q.step_m * std::f64::consts::FRAC_1_SQRT_2,
            false,
        )?;
        if q.max_steps == 0 {
            return Err(ParamError {
                field: "max_steps",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }

    /// Total potential `J` of eq. (27) at `p` (m^2 per unit gain); `+inf` inside an inflated
    /// obstacle.
    pub fn potential(&self, world: &World, p: V2, goal: V2) -> f64 {
        let q = &self.params;
        let d = (p - goal).norm();
        // Eq. (21).
        let mut j = 0.5 * q.q_att * d * d;
        // Eq. (23), with the sign that makes eq. (24) its negative gradient.
        if d <= q.p_add_m {
            j -= 0.5 * q.q_add * (d - q.p_add_m).powi(2);
        }
        let inflation = world.inflation().total_m();
        let mut rep = |rho: f64| {
            if rho <= 0.0 {
                j = f64::INFINITY;
            } else if rho <= q.p0_m {
                // Eq. (25).
                j += 0.5 * q.q_rep * (1.0 / rho - 1.0 / q.p0_m).powi(2);
            }
        };
        for &(_, c, r) in &world.circles {
            rep((p - c).norm() - r - inflation);
        }
        for (_, v) in &world.polygons {
            rep(dist_point_polygon(p, v) - inflation);
        }
        j
    }

    /// Total force `F` of eq. (28) at `p` (the negative gradient of [`Self::potential`]),
    /// evaluated analytically; zero-length inside an obstacle. For plots and tests: the planner
    /// itself compares potentials of the eight neighbours.
    pub fn force(&self, world: &World, p: V2, goal: V2) -> V2 {
        let q = &self.params;
        let e = p - goal;
        let d = e.norm();
        // Eq. (22).
        let mut f = -e * q.q_att;
        // Eq. (24).
        if d <= q.p_add_m && d > 0.0 {
            f += e * (q.q_add * (d - q.p_add_m) / d);
        }
        let inflation = world.inflation().total_m();
        let mut rep = |rho: f64, outward: V2| {
            if rho > 0.0 && rho <= q.p0_m {
                // Eq. (26).
                f += outward * (q.q_rep * (1.0 / rho - 1.0 / q.p0_m) / (rho * rho));
            }
        };
        for &(_, c, r) in &world.circles {
            let v = p - c;
            let n = v.norm();
            if n > 0.0 {
                rep(n - r - inflation, v / n);
            }
        }
        for (_, v) in &world.polygons {
            let (mut best, mut near) = (f64::INFINITY, p);
            for (a, b) in super::geometry::edges(v) {
                let c = super::geometry::closest_on_segment(p, a, b);
                let dd = (p - c).norm();
                if dd < best {
                    best = dd;
                    near = c;
                }
            }
            if best > 0.0 && !super::geometry::point_in_polygon(p, v) {
                rep(best - inflation, (p - near) / best);
            }
        }
        f
    }
}

impl Planner for ApfPlanner {
    fn name(&self) -> &'static str {
        "paper"
    }

    fn plan(&self, world: &World, start: V2, goal: V2) -> Result<Plan, PlanError> {
        world.check_endpoint(start, Endpoint::Start)?;
        world.check_endpoint(goal, Endpoint::Goal)?;
        let q = &self.params;
        let s = q.step_m;
        let inflation = world.inflation().total_m();
        let area = *world.area();
        let mut path = vec![start];
        let mut visited: HashSet<(i64, i64)> = HashSet::new();
        let mut cell = (0i64, 0i64);
        visited.insert(cell);
        let at = |c: (i64, i64)| start + V2::new(c.0 as f64, c.1 as f64) * s;
        let outcome = 'descent: {
            for _ in 0..q.max_steps {
                let here = at(cell);
                if (here - goal).norm() <= q.acceptance_radius_m {
                    if (here - goal).norm() > 0.0 && world.segment_is_free(here, goal, 0.0) {
                        path.push(goal);
                    }
                    break 'descent Outcome::Reached;
                }
                let mut best: Option<((i64, i64), f64)> = None;
                for (di, dj) in MOVES {
                    let c = (cell.0 + di, cell.1 + dj);
                    let p = at(c);
                    if q.area_rule == AreaRule::StayInside && !area.contains(p) {
                        continue;
                    }
                    let j = self.potential(world, p, goal);
                    if best.is_none_or(|(_, bj)| j < bj) {
                        best = Some((c, j));
                    }
                }
                let Some((next, j)) = best else {
                    break 'descent Outcome::Trapped;
                };
                if !j.is_finite() {
                    break 'descent Outcome::Trapped;
                }
                let p = at(next);
                if !area.contains(p) {
                    break 'descent Outcome::OutOfBounds;
                }
                if world.segment_clearance_m(here, p) < 0.0 {
                    break 'descent Outcome::Collision;
                }
                if !visited.insert(next) {
                    break 'descent Outcome::Trapped;
                }
                path.push(p);
                cell = next;
            }
            Outcome::StepLimit
        };
        // Waypoints keep the clearance the path has (>= inflation, checked move by move).
        let check = CSpace::new(world, inflation + 1e-6);
        let mut stamp = vec![0u32; check.shape_count()];
        let mut tick = 0u32;
        let waypoints = shortcut(&path, |a, b| {
            tick += 1;
            check.segment_is_free(a, b, &mut stamp, tick)
        });
        Ok(Plan {
            outcome,
            path,
            waypoints,
            clearance_m: inflation,
        })
    }
}
