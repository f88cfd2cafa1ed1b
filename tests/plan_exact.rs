//! The exact references: the topological solvability test agrees with an independent grid
//! search wherever the grid can decide, and the shortest length is a lower bound for any
//! collision-free path.

mod plan_common;

use plan_common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rcaapf::plan::{exact, robust::RobustPlanner, Outcome, Planner, World};

#[test]
fn solvability_agrees_with_grid_search_and_robust_planner() {
    // Given dense random worlds (many of them blocked) with random free start and goal.
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut blocked, mut open) = (0, 0);
    for k in 0..24 {
        let n = 60 + 8 * (k % 6);
        let obstacles: Vec<_> = (0..n)
            .map(|_| {
                circle(
                    rng.random_range(0.0..100.0),
                    rng.random_range(0.0..100.0),
                    rng.random_range(3.0..8.0),
                )
            })
            .collect();
        let world = World::new(area100(), obstacles, inflation()).unwrap();
        let mut free_point = || loop {
            let p = V2::new(rng.random_range(1.0..99.0), rng.random_range(1.0..99.0));
            if world.clearance_at_m(p).0 > 0.5 {
                return p;
            }
        };
        let (s, g) = (free_point(), free_point());
        let solvable = exact::solvable(&world, s, g).unwrap();
        // Then a grid path (a proof that a path exists) implies `solvable` ...
        if grid_connected(&world, s, g, 0.5) {
            assert!(
                solvable,
                "world {k}: grid found a path the exact test missed"
            );
        }
        // ... and `solvable` is backed by a checked path from the robust planner, `unsolvable`
        // by its `no_path`.
        let plan = RobustPlanner::default().plan(&world, s, g).unwrap();
        if solvable {
            open += 1;
            assert_eq!(plan.outcome, Outcome::Reached, "world {k}");
            assert_collision_free(
                &world,
                &plan.waypoints,
                world.inflation().total_m(),
                "exact cross-check",
            );
            let shortest = exact::shortest_length_m(&world, s, g).unwrap().unwrap();
            assert!(
                plan.waypoints_length_m() >= shortest - 1e-6,
                "world {k}: shorter than the shortest"
            );
        } else {
            blocked += 1;
            assert_eq!(plan.outcome, Outcome::NoPath, "world {k}");
            assert_eq!(exact::shortest_length_m(&world, s, g).unwrap(), None);
        }
    }
    // The sample exercises both answers.
    assert!(blocked >= 3 && open >= 3, "blocked {blocked}, open {open}");
}

#[test]
fn shortest_length_of_one_disk_is_analytic() {
    // Tangent - arc - tangent around a disk of radius 10 + 1 m inflation.
    let world = World::new(area100(), vec![circle(50.0, 50.0, 10.0)], inflation()).unwrap();
    let (s, g) = (V2::new(50.0, 20.0), V2::new(50.0, 80.0));
    let r: f64 = 11.0;
    let d: f64 = 30.0;
    let expect = 2.0 * (d * d - r * r).sqrt() + r * (std::f64::consts::PI - 2.0 * (r / d).acos());
    let got = exact::shortest_length_m(&world, s, g).unwrap().unwrap();
    assert!((got - expect).abs() < 1e-9, "{got} vs {expect}");
}
