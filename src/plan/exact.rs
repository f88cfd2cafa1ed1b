//! Exact answers used as references: whether any path with the world's clearance exists, and how
//! long the shortest one is.
//!
//! Solvability comes from the topological test in `topology` (an overlap graph of the inflated
//! pieces with crossing parities), independent of any search. The shortest length comes from A*
//! on the tangent graph of the inflated obstacles, which contains every shortest path
//! (Lee & Preparata 1984). Both are exact up to floating-point rounding; paths that only touch
//! the inflated obstacles count as collision-free.

use super::cspace::CSpace;
use super::geometry::V2;
use super::tangent;
use super::topology;
use super::world::{Endpoint, PlanError, World};

/// Whether a collision-free path from `start` to `goal` with the world's clearance exists.
///
/// # Errors
/// [`PlanError`] when an endpoint is not a valid free point.
pub fn solvable(world: &World, start: V2, goal: V2) -> Result<bool, PlanError> {
    world.check_endpoint(start, Endpoint::Start)?;
    world.check_endpoint(goal, Endpoint::Goal)?;
    let cs = CSpace::new(world, world.inflation().total_m());
    Ok(topology::connected(&cs, start, goal))
}

/// Length (m) of the shortest path keeping the world's clearance, or `None` when there is none.
///
/// # Errors
/// [`PlanError`] when an endpoint is not a valid free point.
pub fn shortest_length_m(world: &World, start: V2, goal: V2) -> Result<Option<f64>, PlanError> {
    world.check_endpoint(start, Endpoint::Start)?;
    world.check_endpoint(goal, Endpoint::Goal)?;
    let cs = CSpace::new(world, world.inflation().total_m());
    if !topology::connected(&cs, start, goal) {
        return Ok(None);
    }
    Ok(tangent::shortest_path(&cs, start, goal, f64::INFINITY)
        .0
        .map(|g| g.length_m))
}
