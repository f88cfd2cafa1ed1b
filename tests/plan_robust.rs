//! The robust planner: reaches the goal on worlds built to trap potential fields, says `no_path`
//! exactly when none exists, keeps its clearance on every segment, replans from anywhere, and is
//! deterministic.

mod plan_common;

use plan_common::*;
use rcaapf::campaign::table1::{generate, Table1Params};
use rcaapf::plan::{exact, robust::RobustPlanner, Endpoint, Outcome, Plan, PlanError, Planner};

fn robust(c: &Case) -> Plan {
    RobustPlanner::default()
        .plan(&c.world, c.start, c.goal)
        .expect("valid query")
}

/// Reached, ends exactly at the goal, starts at the start, and both the dense path and the
/// waypoints keep the promised clearance on every segment (independent checker).
fn assert_good(c: &Case, plan: &Plan, what: &str) {
    assert_eq!(plan.outcome, Outcome::Reached, "{what}");
    for line in [&plan.path, &plan.waypoints] {
        assert_eq!(line.first(), Some(&c.start), "{what}: starts at the start");
        assert_eq!(line.last(), Some(&c.goal), "{what}: ends at the goal");
    }
    assert!(plan.clearance_m >= c.world.inflation().total_m());
    assert_collision_free(&c.world, &plan.path, plan.clearance_m, what);
    assert_collision_free(&c.world, &plan.waypoints, plan.clearance_m, what);
    assert!(plan.waypoints.len() <= plan.path.len());
}

#[test]
fn escapes_the_u_shaped_pocket_polygon_and_circles() {
    for (c, what) in [
        (u_pocket(), "polygon U"),
        (u_pocket_of_circles(), "circle U"),
    ] {
        // Given the pocket between start and goal. When planned.
        let plan = robust(&c);
        // Then it goes around the pocket, within 5% of the exact shortest path.
        assert_good(&c, &plan, what);
        let shortest = exact::shortest_length_m(&c.world, c.start, c.goal)
            .unwrap()
            .expect("solvable");
        assert!(
            plan.waypoints_length_m() <= 1.05 * shortest,
            "{what}: {} vs {shortest}",
            plan.waypoints_length_m()
        );
        assert!(
            plan.waypoints.len() <= 6,
            "{what}: {} waypoints",
            plan.waypoints.len()
        );
    }
}

#[test]
fn threads_a_gap_just_wide_enough() {
    // Given a wall across the area whose only gap is 1 cm wider than the vehicle needs.
    let c = narrow_gap(0.01);
    // When planned, Then it passes through the gap keeping at least the inflation.
    let plan = robust(&c);
    assert_good(&c, &plan, "1 cm gap");
    // The gap is the only way: the path crosses east = 50 within the gap.
    let crosses = plan.waypoints.windows(2).any(|w| {
        (w[0].y - 50.0) * (w[1].y - 50.0) <= 0.0 && {
            let t = (50.0 - w[0].y) / (w[1].y - w[0].y);
            (w[0].x + t * (w[1].x - w[0].x) - 50.0).abs() < 0.01
        }
    });
    assert!(crosses, "{:?}", plan.waypoints);
}

#[test]
fn a_gap_just_too_narrow_is_no_path() {
    // Given the same wall with the gap 1 cm narrower than needed.
    let c = narrow_gap(-0.01);
    // Then there is no path, and both the exact test and the planner say so.
    assert!(!exact::solvable(&c.world, c.start, c.goal).unwrap());
    let plan = robust(&c);
    assert_eq!(plan.outcome, Outcome::NoPath);
    assert_eq!(plan.path, vec![c.start]);
}

#[test]
fn reaches_a_goal_behind_a_wall() {
    let c = goal_behind_wall();
    let plan = robust(&c);
    assert_good(&c, &plan, "goal behind wall");
}

#[test]
fn enclosed_goal_is_no_path() {
    let c = goal_in_ring();
    assert!(!exact::solvable(&c.world, c.start, c.goal).unwrap());
    assert_eq!(robust(&c).outcome, Outcome::NoPath);
    // And the other way round (start enclosed).
    let plan = RobustPlanner::default()
        .plan(&c.world, c.goal, c.start)
        .unwrap();
    assert_eq!(plan.outcome, Outcome::NoPath);
}

#[test]
fn plans_around_mixed_geofence_polygons_and_circles() {
    let c = geofence_mix();
    let plan = robust(&c);
    assert_good(&c, &plan, "geofence mix");
    let shortest = exact::shortest_length_m(&c.world, c.start, c.goal)
        .unwrap()
        .unwrap();
    assert!(plan.waypoints_length_m() <= 1.05 * shortest);
}

#[test]
fn random_table1_worlds_reached_within_1_1_of_shortest_and_collision_free() {
    // Given generated Table 1 worlds with 100 obstacles.
    let params = Table1Params::default();
    for run in 0..12 {
        let g = generate(&params, 42, 100, run).unwrap();
        let c = Case {
            world: g.world,
            start: g.start_ne_m,
            goal: g.goal_ne_m,
        };
        let solvable = exact::solvable(&c.world, c.start, c.goal).unwrap();
        let plan = robust(&c);
        // Then it reaches every solvable world, and only those.
        if !solvable {
            assert_eq!(plan.outcome, Outcome::NoPath, "run {run}");
            continue;
        }
        assert_good(&c, &plan, &format!("run {run}"));
        let shortest = exact::shortest_length_m(&c.world, c.start, c.goal)
            .unwrap()
            .unwrap();
        let ratio = plan.waypoints_length_m() / shortest;
        assert!(
            (1.0 - 1e-9..=1.1).contains(&ratio),
            "run {run}: ratio {ratio}"
        );
    }
}

#[test]
fn replans_from_points_along_its_own_path() {
    // The companion replans mid-flight: from any point of the path, the goal is reached again,
    // and the new path is no longer than the rest of the old one (plus the buffer's cost).
    let params = Table1Params::default();
    let g = generate(&params, 3, 75, 0).unwrap();
    let c = Case {
        world: g.world,
        start: g.start_ne_m,
        goal: g.goal_ne_m,
    };
    let plan = robust(&c);
    assert_eq!(plan.outcome, Outcome::Reached);
    let step = (plan.path.len() / 6).max(1);
    for k in (1..plan.path.len() - 1).step_by(step) {
        let from = plan.path[k];
        let again = RobustPlanner::default()
            .plan(&c.world, from, c.goal)
            .unwrap();
        let sub = Case {
            world: c.world.clone(),
            start: from,
            goal: c.goal,
        };
        assert_good(&sub, &again, &format!("replan from path[{k}]"));
        let rest: f64 = plan.path[k..]
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        assert!(again.waypoints_length_m() <= rest * 1.05 + 1e-6);
    }
}

#[test]
fn larger_margin_means_larger_clearance_or_no_path() {
    // Position uncertainty grows: with a 3 m margin the path keeps 3.5 m from every obstacle.
    let c = geofence_mix();
    let wide = c
        .world
        .with_inflation(rcaapf::plan::Inflation {
            vehicle_radius_m: 0.5,
            margin_m: 3.0,
        })
        .unwrap();
    let plan = RobustPlanner::default()
        .plan(&wide, c.start, c.goal)
        .unwrap();
    assert_eq!(plan.outcome, Outcome::Reached);
    // 3.5 m from every obstacle is 2.5 m beyond the original 1 m inflation.
    assert!(path_clearance(&c.world, &plan.waypoints) >= 2.5 - 1e-6);
    assert!(path_clearance(&wide, &plan.waypoints) >= -1e-6);
}

#[test]
fn invalid_queries_are_errors_naming_the_endpoint() {
    let c = u_pocket();
    let p = RobustPlanner::default();
    // Start inside the U's wall.
    let err = p.plan(&c.world, V2::new(36.0, 50.0), c.goal).unwrap_err();
    assert!(
        matches!(
            err,
            PlanError::InObstacle {
                which: Endpoint::Start,
                obstacle: 0,
                ..
            }
        ),
        "{err}"
    );
    // Goal out of the area.
    let err = p.plan(&c.world, c.start, V2::new(50.0, 101.0)).unwrap_err();
    assert!(matches!(
        err,
        PlanError::OutsideArea {
            which: Endpoint::Goal,
            ..
        }
    ));
    let err = p
        .plan(&c.world, V2::new(f64::NAN, 1.0), c.goal)
        .unwrap_err();
    assert!(matches!(
        err,
        PlanError::NotFinite {
            which: Endpoint::Start
        }
    ));
}

#[test]
fn same_query_same_plan() {
    let params = Table1Params::default();
    let g = generate(&params, 9, 100, 5).unwrap();
    let a = RobustPlanner::default()
        .plan(&g.world, g.start_ne_m, g.goal_ne_m)
        .unwrap();
    let b = RobustPlanner::default()
        .plan(&g.world, g.start_ne_m, g.goal_ne_m)
        .unwrap();
    assert_eq!(a, b);
}
