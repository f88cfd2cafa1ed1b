//! The runner and the judge skip obstacle and path distances while a Lipschitz bound shows they
//! cannot matter (a collision, a new minimum clearance, a new maximum tracking error). These
//! tests fly through obstacles and check, against the distances taken on every step, that the
//! collision comes at the same step and the judged extremes are the same bits.
mod common;

use nalgebra::Vector2;
use rcaapf_mav::world::{segment_distance, Obstacle};
use rcaapf_sim::headless::run_headless;
use rcaapf_sim::mission::MissionItem;
use rcaapf_sim::runner::{Outcome, Simulation};

use common::{config, wp};

/// Flies `mission` in a world with `obstacles`; returns the judged summary, the outcome, the
/// first step at which the exact clearance was negative (if any) and the step the run ended
/// at, and the exact extremes taken on every step.
fn fly(
    obstacles: Vec<Obstacle>,
    mission: Vec<MissionItem>,
    n_path: usize,
) -> (
    rcaapf_sim::headless::Summary,
    Option<Outcome>,
    Option<u64>,
    u64,
    f64,
    f64,
) {
    let mut cfg = config(mission);
    cfg.world.obstacles = obstacles;
    cfg.max_duration_s = 120.0;
    let world = cfg.world.clone();
    let radius = cfg.airframe.radius_m;
    let mut sim = Simulation::new(cfg).unwrap();
    // The mission path as the judge takes it (home, then the waypoints through WGS84).
    let frame = *sim.autopilot().frame();
    let home = frame.home();
    let path_ne: Vec<Vector2<f64>> = std::iter::once(Vector2::zeros())
        .chain(
            sim.autopilot()
                .mission()
                .iter()
                .filter_map(MissionItem::position)
                .map(|p| frame.to_ned(p.to_geo(&home)).xy()),
        )
        .collect();
    assert_eq!(path_ne.len(), n_path);
    let (mut first_negative, mut steps) = (None, 0u64);
    let (mut min_clear, mut max_track) = (f64::INFINITY, 0.0_f64);
    let summary = run_headless(&mut sim, |s| {
        steps += 1;
        let p = s.truth().pos_ned_m;
        let (c, _) = world.nearest_obstacle(&p, radius);
        if c < 0.0 && first_negative.is_none() {
            first_negative = Some(steps);
        }
        min_clear = min_clear.min(c);
        assert_eq!(s.clearance_m().to_bits(), c.to_bits(), "on demand = exact");
        if s.in_mission() && s.autopilot().armed() {
            let d = path_ne
                .windows(2)
                .map(|w| segment_distance(&p.xy(), &w[0], &w[1]))
                .fold(f64::INFINITY, f64::min);
            max_track = max_track.max(d);
        }
    });
    (
        summary,
        sim.outcome(),
        first_negative,
        steps,
        min_clear,
        max_track,
    )
}

#[test]
fn a_collision_is_caught_at_the_same_step_and_the_judged_extremes_are_exact() {
    // Given a leg north through a circle, past a square to its east
    let obstacles = vec![
        Obstacle::Circle {
            center_ne_m: Vector2::new(40.0, 0.0),
            radius_m: 4.0,
        },
        Obstacle::Polygon {
            vertices_ne_m: vec![
                Vector2::new(20.0, 6.0),
                Vector2::new(20.0, 12.0),
                Vector2::new(26.0, 12.0),
                Vector2::new(26.0, 6.0),
            ],
        },
    ];
    let mission = vec![
        MissionItem::Takeoff {
            alt_rel_m: Some(10.0),
        },
        wp(80.0, 0.0, 10.0),
    ];
    // When it flies headless
    let (summary, outcome, first_negative, steps, min_clear, max_track) =
        fly(obstacles, mission, 2);
    // Then the run ends in the circle on the first step the exact clearance is negative
    assert_eq!(
        outcome,
        Some(Outcome::Collision { obstacle: 0 }),
        "{summary:?}"
    );
    assert_eq!(first_negative, Some(steps));
    // and the judge's extremes are those of the distances taken on every step
    assert_eq!(
        summary.min_obstacle_clearance_m.to_bits(),
        min_clear.to_bits()
    );
    assert_eq!(summary.max_tracking_error_m.to_bits(), max_track.to_bits());
}

#[test]
fn a_mission_past_obstacles_judges_the_same_extremes() {
    // Given a dog-leg between a polygon and a circle (no collision)
    let obstacles = vec![
        Obstacle::Polygon {
            vertices_ne_m: vec![
                Vector2::new(30.0, -15.0),
                Vector2::new(30.0, -5.0),
                Vector2::new(38.0, -5.0),
                Vector2::new(38.0, -15.0),
            ],
        },
        Obstacle::Circle {
            center_ne_m: Vector2::new(60.0, 25.0),
            radius_m: 6.0,
        },
    ];
    let mission = vec![
        MissionItem::Takeoff {
            alt_rel_m: Some(8.0),
        },
        wp(50.0, 0.0, 8.0),
        wp(50.0, 40.0, 8.0),
        MissionItem::Land { lat_lon_deg: None },
    ];
    let (summary, outcome, first_negative, _, min_clear, max_track) = fly(obstacles, mission, 3);
    assert_eq!(outcome, Some(Outcome::Landed), "{summary:?}");
    assert_eq!(first_negative, None);
    assert!(min_clear > 1.0 && min_clear < 10.0, "{min_clear}");
    assert_eq!(
        summary.min_obstacle_clearance_m.to_bits(),
        min_clear.to_bits()
    );
    assert_eq!(summary.max_tracking_error_m.to_bits(), max_track.to_bits());
}
