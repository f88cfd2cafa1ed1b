//! Path planning in the horizontal plane around inflated circle and polygon obstacles.
//!
//! Two planners share one interface, [`Planner::plan`] `(world, start, goal) -> Plan`:
//!
//! - [`apf::ApfPlanner`], the paper's RCA-APF planner (section 4.3-4.4, eqs. (21)-(28),
//!   Algorithm 1): descent of an attractive + additional + repulsive potential on a grid of step
//!   `s` with eight moves. Like every potential field it can be trapped in a local minimum
//!   (Koren & Borenstein 1991); it says so with [`Outcome::Trapped`].
//! - [`robust::RobustPlanner`], which keeps the field's local intent (stay clear of obstacles
//!   where there is room) but follows a global navigation function, the exact geodesic distance to
//!   the goal in the inflated free space, so it is never trapped: it returns
//!   [`Outcome::Reached`] whenever a path with the required clearance exists, and
//!   [`Outcome::NoPath`] only when none does, which [`exact::solvable`] decides exactly.
//!
//! The world ([`World`]) holds a rectangular area and obstacles in local NED metres, the same
//! [`Obstacle`] type as the SITL world (a MAVLink geofence's circle and polygon exclusions map
//! onto it one to one), inflated by the vehicle radius plus a margin for position uncertainty
//! ([`Inflation`]). Every returned path and waypoint list keeps at least that clearance on every
//! segment ([`Plan::clearance_m`]), checked in closed form, not by sampling.
//!
//! Everything here is pure computation: no files, clocks, threads or randomness. The CLI in
//! `crate::cli::plan` reads world files; `crate::campaign` times and repeats plans.
//!
//! ```
//! use rcaapf::plan::{robust::RobustPlanner, Area, Inflation, Obstacle, Outcome, Planner, World};
//! use nalgebra::Vector2;
//!
//! let area = Area { north_min_m: 0.0, north_max_m: 100.0, east_min_m: 0.0, east_max_m: 100.0 };
//! let obstacles = vec![Obstacle::Circle { center_ne_m: Vector2::new(50.0, 50.0), radius_m: 10.0 }];
//! let inflation = Inflation { vehicle_radius_m: 0.5, margin_m: 2.0 };
//! let world = World::new(area, obstacles, inflation).expect("valid world");
//! let plan = RobustPlanner::default()
//!     .plan(&world, Vector2::new(10.0, 50.0), Vector2::new(90.0, 50.0))
//!     .expect("start and goal are free");
//! assert_eq!(plan.outcome, Outcome::Reached);
//! assert!(world.path_clearance_m(&plan.waypoints) >= 0.0);
//! ```

pub mod apf;
mod cspace;
pub mod exact;
pub mod geometry;
pub mod robust;
mod shortcut;
mod tangent;
mod topology;
pub mod world;

pub use geometry::V2;
pub use world::{Area, Endpoint, Inflation, Obstacle, PlanError, World, WorldError};

/// How a plan ended. Serialised (by the CLI) in `snake_case`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// The path ends within the acceptance radius of the goal, collision-free.
    Reached,
    /// The APF descent revisited a grid cell (oscillation) or had no finite move: a local
    /// minimum. The path ends where it was trapped.
    Trapped,
    /// The APF's chosen move would cut into an inflated obstacle; the path ends before it.
    Collision,
    /// The APF's chosen move left the area (only with [`apf::AreaRule::StopOutside`]).
    OutOfBounds,
    /// The APF used its whole step budget.
    StepLimit,
    /// No path with the required clearance exists (robust planner only). The path is the start.
    NoPath,
}

impl Outcome {
    /// The JSON spelling: `reached`, `trapped`, `collision`, `out_of_bounds`, `step_limit`,
    /// `no_path`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Outcome::Reached => "reached",
            Outcome::Trapped => "trapped",
            Outcome::Collision => "collision",
            Outcome::OutOfBounds => "out_of_bounds",
            Outcome::StepLimit => "step_limit",
            Outcome::NoPath => "no_path",
        }
    }

    /// All outcomes, in declaration order.
    pub const ALL: [Outcome; 6] = [
        Outcome::Reached,
        Outcome::Trapped,
        Outcome::Collision,
        Outcome::OutOfBounds,
        Outcome::StepLimit,
        Outcome::NoPath,
    ];
}

/// A planner's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// How it ended.
    pub outcome: Outcome,
    /// The path from the start (NE, m), never empty. APF: the grid points it moved through
    /// (plus the goal when reached). Robust: the geodesic with each arc replaced by a few lines
    /// tangent to it from outside (where they are free) or by chords. When `outcome` is
    /// `Reached` it ends at the goal (the APF: within its acceptance radius, at the goal itself
    /// when the last hop there is free).
    pub path: Vec<V2>,
    /// The same route reduced to line-of-sight waypoints (first = start, last = end of `path`).
    /// This is what an autopilot flies.
    pub waypoints: Vec<V2>,
    /// Clearance from every obstacle that every segment of `path` and `waypoints` keeps (m):
    /// the world's inflation, plus for the robust planner half the buffer it could afford.
    pub clearance_m: f64,
}

impl Plan {
    /// Length of `path` (m).
    pub fn length_m(&self) -> f64 {
        polyline_length_m(&self.path)
    }

    /// Length of `waypoints` (m).
    pub fn waypoints_length_m(&self) -> f64 {
        polyline_length_m(&self.waypoints)
    }
}

/// Sum of segment lengths (m).
pub fn polyline_length_m(points: &[V2]) -> f64 {
    points
        .windows(2)
        .fold(0.0, |acc, w| acc + (w[1] - w[0]).norm())
}

/// A planner parameter out of its documented range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` {reason}")]
pub struct ParamError {
    /// The parameter's field name.
    pub field: &'static str,
    /// What is wrong with it (e.g. "must be > 0, got -1").
    pub reason: String,
}

/// Checks `value` against `lo` (inclusive unless `strict`), naming `field` in the error.
pub(crate) fn check_min(
    field: &'static str,
    value: f64,
    lo: f64,
    strict: bool,
) -> Result<(), ParamError> {
    let ok = value.is_finite() && if strict { value > lo } else { value >= lo };
    if ok {
        Ok(())
    } else {
        Err(ParamError {
            field,
            reason: format!(
                "must be a finite number {} {lo}, got {value}",
                if strict { ">" } else { ">=" }
            ),
        })
    }
}

/// A path planner. Implementations are plain parameter structs: `plan` takes `&self`, keeps no
/// state between calls and is deterministic, so one planner can serve many threads.
pub trait Planner {
    /// Short name for tables and logs (`paper`, `robust`).
    fn name(&self) -> &'static str;

    /// Plans from `start` to `goal` (NE, m) in `world`.
    ///
    /// # Errors
    /// [`PlanError`] when `start` or `goal` is not finite, outside the area, or inside an
    /// inflated obstacle. A well-formed query without a solution is not an error: see
    /// [`Plan::outcome`].
    fn plan(&self, world: &World, start: V2, goal: V2) -> Result<Plan, PlanError>;
}
