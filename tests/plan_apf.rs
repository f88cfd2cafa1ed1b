//! The paper's APF (eqs. (21)-(28), Algorithm 1): reaches the goal in open worlds, is trapped
//! where potential fields are known to be trapped, never returns a colliding path, stays in the
//! area, and its force is the negative gradient of its potential.

mod plan_common;

use plan_common::*;
use rcaapf::campaign::table1::{generate, Table1Params};
use rcaapf::plan::{
    apf::{ApfParams, ApfPlanner, AreaRule},
    Outcome, Planner, World,
};

fn apf(c: &Case) -> rcaapf::plan::Plan {
    ApfPlanner::default()
        .plan(&c.world, c.start, c.goal)
        .expect("valid query")
}

#[test]
fn open_world_is_reached_on_the_grid() {
    // Given one circle off the straight line.
    let c = Case {
        world: World::new(area100(), vec![circle(50.0, 45.0, 5.0)], inflation()).unwrap(),
        start: V2::new(10.0, 10.0),
        goal: V2::new(90.0, 85.0),
    };
    let plan = apf(&c);
    assert_eq!(plan.outcome, Outcome::Reached);
    assert_eq!(plan.path[0], c.start);
    assert_eq!(*plan.path.last().unwrap(), c.goal);
    // Every step but the last is one of the eight grid moves of step s.
    let s = ApfParams::default().step_m;
    for w in plan.path[..plan.path.len() - 1].windows(2) {
        let d = w[1] - w[0];
        let (i, j) = (d.x / s, d.y / s);
        assert!((i.round() - i).abs() < 1e-9 && (j.round() - j).abs() < 1e-9);
        assert!(i.abs().round() <= 1.0 && j.abs().round() <= 1.0 && (i.abs() + j.abs()) > 0.5);
    }
    assert_collision_free(
        &c.world,
        &plan.path,
        c.world.inflation().total_m(),
        "apf open",
    );
    assert_collision_free(
        &c.world,
        &plan.waypoints,
        c.world.inflation().total_m(),
        "apf waypoints",
    );
}

#[test]
fn trapped_in_the_u_pocket_and_behind_a_wall() {
    // Given the classic local-minimum worlds (Koren & Borenstein 1991).
    for (c, what) in [
        (u_pocket(), "U polygon"),
        (u_pocket_of_circles(), "U circles"),
        (goal_behind_wall(), "wall"),
    ] {
        // When the paper's planner descends the field.
        let plan = apf(&c);
        // Then it is trapped (oscillation detected), without collision, inside the pocket or
        // in front of the wall, never having passed the obstacle.
        assert_eq!(plan.outcome, Outcome::Trapped, "{what}");
        assert_collision_free(&c.world, &plan.path, c.world.inflation().total_m(), what);
        let end = *plan.path.last().unwrap();
        assert!(
            end.y < 62.0 && (end - c.goal).norm() > 2.0,
            "{what}: ended at {end:?}"
        );
    }
}

#[test]
fn no_path_world_is_trapped_not_reached() {
    let c = goal_in_ring();
    let plan = apf(&c);
    assert_ne!(plan.outcome, Outcome::Reached);
    assert_collision_free(&c.world, &plan.path, c.world.inflation().total_m(), "ring");
}

#[test]
fn stays_inside_the_area_or_stops_when_told_to() {
    // A goal on the area's edge behind a wall that hugs the edge: descent wants to leave.
    let world = World::new(area100(), vec![rect(40.0, 80.0, 100.0, 82.0)], inflation()).unwrap();
    let (start, goal) = (V2::new(80.0, 60.0), V2::new(99.0, 99.0));
    let inside = ApfPlanner::default().plan(&world, start, goal).unwrap();
    for p in &inside.path {
        assert!(world.area().contains(*p));
    }
    let literal = ApfPlanner::new(ApfParams {
        area_rule: AreaRule::StopOutside,
        ..ApfParams::default()
    })
    .plan(&world, start, goal)
    .unwrap();
    for p in &literal.path {
        assert!(world.area().contains(*p));
    }
    assert!(matches!(
        literal.outcome,
        Outcome::OutOfBounds | Outcome::Trapped | Outcome::Reached
    ));
}

#[test]
fn force_is_the_negative_gradient_of_the_potential() {
    // Eqs. (22), (24), (26) against central differences of eqs. (21), (23), (25).
    let c = geofence_mix();
    let p = ApfPlanner::default();
    let h = 1e-5;
    for q in [
        V2::new(12.0, 60.0),
        V2::new(51.0, 56.0),
        V2::new(88.0, 87.0), // inside p_add of the goal
        V2::new(25.0, 30.0),
    ] {
        let f = p.force(&c.world, q, c.goal);
        let gx = (p.potential(&c.world, q + V2::new(h, 0.0), c.goal)
            - p.potential(&c.world, q - V2::new(h, 0.0), c.goal))
            / (2.0 * h);
        let gy = (p.potential(&c.world, q + V2::new(0.0, h), c.goal)
            - p.potential(&c.world, q - V2::new(0.0, h), c.goal))
            / (2.0 * h);
        let tol = 1e-4 * (1.0 + f.norm());
        assert!(
            (f.x + gx).abs() < tol && (f.y + gy).abs() < tol,
            "at {q:?}: F {f:?}, grad ({gx}, {gy})"
        );
    }
    // The additional field pulls towards the goal: inside p_add, J is lower than J_att alone.
    let q = c.goal + V2::new(-2.0, 0.0);
    let no_add = ApfPlanner::new(ApfParams {
        q_add: 0.0,
        ..ApfParams::default()
    });
    assert!(p.potential(&c.world, q, c.goal) < no_add.potential(&c.world, q, c.goal));
}

#[test]
fn random_worlds_paths_are_collision_free_and_deterministic() {
    let params = Table1Params::default();
    let mut reached = 0;
    for run in 0..10 {
        let g = generate(&params, 11, 50, run).unwrap();
        let c = Case {
            world: g.world,
            start: g.start_ne_m,
            goal: g.goal_ne_m,
        };
        let a = apf(&c);
        let b = apf(&c);
        assert_eq!(a, b, "run {run}: same world, same plan");
        assert_collision_free(
            &c.world,
            &a.path,
            c.world.inflation().total_m(),
            "apf random",
        );
        assert_collision_free(
            &c.world,
            &a.waypoints,
            c.world.inflation().total_m(),
            "apf random wp",
        );
        if a.outcome == Outcome::Reached {
            reached += 1;
            assert!(
                (*a.path.last().unwrap() - c.goal).norm()
                    <= ApfParams::default().acceptance_radius_m
            );
        }
    }
    assert!(reached > 0);
}

#[test]
fn invalid_parameters_are_rejected_by_name() {
    let bad = ApfPlanner::new(ApfParams {
        step_m: 0.0,
        ..ApfParams::default()
    });
    assert_eq!(bad.validate().unwrap_err().field, "step_m");
    let bad = ApfPlanner::new(ApfParams {
        acceptance_radius_m: 0.1,
        ..ApfParams::default()
    });
    assert_eq!(bad.validate().unwrap_err().field, "acceptance_radius_m");
    assert!(ApfPlanner::default().validate().is_ok());
}
