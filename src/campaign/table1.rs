//! The paper's Table 1: success of the planner with 10, 25, 50, 75 and 100 random obstacles and
//! three GBSs, 100 worlds each.
//!
//! The paper says only that "the obstacles are randomly distributed" and that success means
//! reaching "the intended destination without incurring collisions or deviating significantly
//! from its planned trajectory". The generator here ([`Table1Params`], all fields documented)
//! draws circle obstacles with uniform centres over a square area and uniform radii, keeps them
//! off the start and the goal (opposite corners), and places three GBSs (which the planners do
//! not use; they are recorded so a world file is a complete Table 1 scenario). Success is the
//! outcome [`Outcome::Reached`]: at the goal, every move collision-free, never outside the area.
//!
//! For each world the campaign also asks [`exact::solvable`] whether any collision-free path
//! exists, and [`exact::shortest_length_m`] how long the shortest is, so that a planner's
//! failures can be told apart from impossible worlds and its paths compared with the optimum.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::plan::{
    apf::ApfPlanner, exact, robust::RobustPlanner, Area, Inflation, Obstacle, Outcome, Planner,
    World, WorldError, V2,
};

/// The obstacle counts of Table 1.
pub const DENSITIES: [usize; 5] = [10, 25, 50, 75, 100];

/// The success rates the paper reports for those counts (%).
pub const PAPER_SUCCESS_PCT: [f64; 5] = [98.0, 85.0, 74.5, 60.0, 50.0];

/// How Table 1 worlds are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Params {
    /// The area (m). Default 0..100 north by 0..100 east.
    pub area: Area,
    /// Start (NE, m). Default (5, 5).
    pub start_ne_m: V2,
    /// Goal (NE, m). Default (95, 95).
    pub goal_ne_m: V2,
    /// Smallest obstacle radius (m). Default 1.0.
    pub radius_min_m: f64,
    /// Largest obstacle radius (m). Default 2.0.
    pub radius_max_m: f64,
    /// Inflation: vehicle radius 0.5 m and a 0.5 m margin by default.
    pub inflation: Inflation,
    /// Obstacles whose inflated edge comes closer than this to the start or the goal are drawn
    /// again (m). Default 2.0.
    pub keep_out_m: f64,
    /// The three GBS sites (NE, m), recorded in world files. Default (0, 0), (0, 100),
    /// (100, 50): a triangle around the area, as in the paper's Fig. 9.
    pub gbs_ne_m: [V2; 3],
}

impl Default for Table1Params {
    fn default() -> Self {
        Table1Params {
            area: Area {
                north_min_m: 0.0,
                north_max_m: 100.0,
                east_min_m: 0.0,
                east_max_m: 100.0,
            },
            start_ne_m: V2::new(5.0, 5.0),
            goal_ne_m: V2::new(95.0, 95.0),
            radius_min_m: 1.0,
            radius_max_m: 2.0,
            inflation: Inflation {
                vehicle_radius_m: 0.5,
                margin_m: 0.5,
            },
            keep_out_m: 2.0,
            gbs_ne_m: [V2::new(0.0, 0.0), V2::new(0.0, 100.0), V2::new(100.0, 50.0)],
        }
    }
}

/// One generated world with its query.
#[derive(Debug, Clone)]
pub struct GeneratedWorld {
    /// Number of obstacles.
    pub n_obstacles: usize,
    /// Index of the world among those with this many obstacles.
    pub run: usize,
    pub world: World,
    pub start_ne_m: V2,
    pub goal_ne_m: V2,
    /// GBS sites (NE, m).
    pub gbs_ne_m: Vec<V2>,
}

/// The RNG of world `run` with `n_obstacles` obstacles: ChaCha8 seeded with the campaign seed, on
/// the stream `n_obstacles << 32 | run`, so a world does not depend on how many others are drawn
/// or in which order.
pub fn world_rng(seed: u64, n_obstacles: usize, run: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(((n_obstacles as u64) << 32) | (run as u64 & 0xffff_ffff));
    rng
}

/// Draws world `run` with `n_obstacles` obstacles.
///
/// # Errors
/// [`WorldError`] when `params` make an invalid world (e.g. a negative radius).
pub fn generate(
    params: &Table1Params,
    seed: u64,
    n_obstacles: usize,
    run: usize,
) -> Result<GeneratedWorld, WorldError> {
    let mut rng = world_rng(seed, n_obstacles, run);
    let a = params.area;
    let inflation = params.inflation.total_m();
    let (r_lo, r_hi) = (
        params.radius_min_m.min(params.radius_max_m),
        params.radius_max_m.max(params.radius_min_m),
    );
    let mut obstacles = Vec::with_capacity(n_obstacles);
    while obstacles.len() < n_obstacles {
        let c = V2::new(
            rng.random_range(a.north_min_m..=a.north_max_m),
            rng.random_range(a.east_min_m..=a.east_max_m),
        );
        let r = if r_hi > r_lo {
            rng.random_range(r_lo..=r_hi)
        } else {
            r_lo
        };
        let reach = r + inflation + params.keep_out_m;
        if (c - params.start_ne_m).norm() < reach || (c - params.goal_ne_m).norm() < reach {
            continue;
        }
        obstacles.push(Obstacle::Circle {
            center_ne_m: c,
            radius_m: r,
        });
    }
    Ok(GeneratedWorld {
        n_obstacles,
        run,
        world: World::new(a, obstacles, params.inflation)?,
        start_ne_m: params.start_ne_m,
        goal_ne_m: params.goal_ne_m,
        gbs_ne_m: params.gbs_ne_m.to_vec(),
    })
}

/// Which planners a campaign runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerChoice {
    Paper,
    Robust,
    Both,
}

/// One planner on one world.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerRun {
    /// `paper` or `robust`.
    pub planner: &'static str,
    pub outcome: Outcome,
    /// Length of what the planner hands the autopilot (m): the paper's grid path, the robust
    /// planner's waypoints.
    pub length_m: f64,
    /// Wall-clock time of the `plan` call (ms).
    pub compute_ms: f64,
    /// Smallest clearance of the returned path, checked segment by segment (m). >= 0 for every
    /// path; recorded so the campaign proves it.
    pub min_clearance_m: f64,
}

/// Everything measured on one world.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldResult {
    pub n_obstacles: usize,
    pub run: usize,
    /// Whether any collision-free path exists ([`exact::solvable`]).
    pub solvable: bool,
    /// Length of the shortest collision-free path (m), when one exists.
    pub shortest_m: Option<f64>,
    pub runs: Vec<PlannerRun>,
}

/// Plans on one generated world with the chosen planners.
pub fn evaluate(g: &GeneratedWorld, which: PlannerChoice) -> WorldResult {
    let (s, e) = (g.start_ne_m, g.goal_ne_m);
    // The generator keeps start and goal free, so the exact queries cannot fail; treat a failure
    // as "not solvable" rather than panicking.
    let solvable = exact::solvable(&g.world, s, e).unwrap_or(false);
    let shortest_m = if solvable {
        exact::shortest_length_m(&g.world, s, e).ok().flatten()
    } else {
        None
    };
    let paper = ApfPlanner::default();
    let robust = RobustPlanner::default();
    let mut planners: Vec<&dyn Planner> = Vec::new();
    if matches!(which, PlannerChoice::Paper | PlannerChoice::Both) {
        planners.push(&paper);
    }
    if matches!(which, PlannerChoice::Robust | PlannerChoice::Both) {
        planners.push(&robust);
    }
    let runs = planners
        .into_iter()
        .map(|p| {
            let t0 = Instant::now();
            let plan = p.plan(&g.world, s, e);
            let compute_ms = t0.elapsed().as_secs_f64() * 1e3;
            match plan {
                Ok(plan) => {
                    let flown = if p.name() == "paper" {
                        &plan.path
                    } else {
                        &plan.waypoints
                    };
                    PlannerRun {
                        planner: p.name(),
                        outcome: plan.outcome,
                        length_m: crate::plan::polyline_length_m(flown),
                        compute_ms,
                        min_clearance_m: g
                            .world
                            .path_clearance_m(&plan.path)
                            .min(g.world.path_clearance_m(&plan.waypoints)),
                    }
                }
                Err(_) => PlannerRun {
                    planner: p.name(),
                    outcome: Outcome::NoPath,
                    length_m: 0.0,
                    compute_ms,
                    min_clearance_m: f64::NAN,
                },
            }
        })
        .collect();
    WorldResult {
        n_obstacles: g.n_obstacles,
        run: g.run,
        solvable,
        shortest_m,
        runs,
    }
}

/// Campaign settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Config {
    /// Worlds per obstacle count. Default 100 (as the paper).
    pub runs: usize,
    /// Campaign seed. Default 1.
    pub seed: u64,
    pub planners: PlannerChoice,
    pub params: Table1Params,
}

impl Default for Table1Config {
    fn default() -> Self {
        Table1Config {
            runs: 100,
            seed: 1,
            planners: PlannerChoice::Both,
            params: Table1Params::default(),
        }
    }
}

/// Runs the campaign on all cores. `progress` is called once per finished world, from any
/// thread. Results are in the order (density, run) whatever the scheduling.
///
/// # Errors
/// [`WorldError`] when the generator's parameters make an invalid world.
pub fn run(
    cfg: &Table1Config,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<WorldResult>, WorldError> {
    let all: Vec<usize> = (0..jobs(cfg).len()).collect();
    let done = run_jobs(cfg, &all, &|_, _| progress())?;
    Ok(done.into_iter().map(|(_, w)| w).collect())
}

/// The campaign's worlds in table order: (obstacle count, run), density by density.
pub fn jobs(cfg: &Table1Config) -> Vec<(usize, usize)> {
    DENSITIES
        .iter()
        .flat_map(|&n| (0..cfg.runs).map(move |r| (n, r)))
        .collect()
}

/// Plans on the worlds `wanted` (indices into [`jobs`]) on all cores; `on_done` gets each
/// (job index, result) as it ends, from any thread. Returns them in job order.
///
/// # Errors
/// [`WorldError`] when the generator's parameters make an invalid world.
pub fn run_jobs(
    cfg: &Table1Config,
    wanted: &[usize],
    on_done: &(dyn Fn(usize, &WorldResult) + Sync),
) -> Result<Vec<(usize, WorldResult)>, WorldError> {
    let all = jobs(cfg);
    wanted
        .par_iter()
        .map(|&i| {
            let (n, r) = all[i];
            let g = generate(&cfg.params, cfg.seed, n, r)?;
            let res = evaluate(&g, cfg.planners);
            on_done(i, &res);
            Ok((i, res))
        })
        .collect()
}

/// The CSV header of [`csv_lines`].
pub const CSV_HEADER: &str = "n_obstacles,run,solvable,shortest_m,planner,outcome,length_m,length_ratio,compute_ms,min_clearance_m";

/// The CSV lines (no newlines) of one world: one per planner.
pub fn csv_lines(w: &WorldResult) -> Vec<String> {
    w.runs
        .iter()
        .map(|r| {
            let shortest = w.shortest_m.map(|s| format!("{s:.4}")).unwrap_or_default();
            let ratio = match (w.shortest_m, r.outcome) {
                (Some(s), Outcome::Reached) => format!("{:.5}", r.length_m / s),
                _ => String::new(),
            };
            format!(
                "{},{},{},{},{},{},{:.4},{},{:.4},{:.4}",
                w.n_obstacles,
                w.run,
                w.solvable,
                shortest,
                r.planner,
                r.outcome.as_str(),
                r.length_m,
                ratio,
                r.compute_ms,
                r.min_clearance_m
            )
        })
        .collect()
}

/// One row of the table: one planner at one obstacle count.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub n_obstacles: usize,
    pub planner: &'static str,
    pub worlds: usize,
    /// Share of worlds reached (%).
    pub success_pct: f64,
    /// Share of worlds where any path exists (%).
    pub solvable_pct: f64,
    /// Share of solvable worlds reached (%).
    pub success_on_solvable_pct: f64,
    /// Mean over reached worlds of length / shortest length; `None` without any.
    pub mean_length_ratio: Option<f64>,
    /// Largest such ratio.
    pub max_length_ratio: Option<f64>,
    pub mean_compute_ms: f64,
    pub max_compute_ms: f64,
    /// Worlds per non-reached outcome, in [`Outcome::ALL`] order.
    pub failures: Vec<(Outcome, usize)>,
    /// Smallest path clearance seen over all worlds (m): >= 0 means no path ever collided.
    pub min_clearance_m: f64,
    /// The paper's figure for this count (%).
    pub paper_pct: Option<f64>,
}

/// Aggregates results into rows, per obstacle count then planner.
pub fn rows(results: &[WorldResult]) -> Vec<Row> {
    let mut out = Vec::new();
    for (k, &n) in DENSITIES.iter().enumerate() {
        let here: Vec<&WorldResult> = results.iter().filter(|r| r.n_obstacles == n).collect();
        if here.is_empty() {
            continue;
        }
        let names: Vec<&'static str> = here[0].runs.iter().map(|r| r.planner).collect();
        for name in names {
            let runs: Vec<(&WorldResult, &PlannerRun)> = here
                .iter()
                .filter_map(|w| w.runs.iter().find(|r| r.planner == name).map(|r| (*w, r)))
                .collect();
            let worlds = runs.len();
            let pct = |k: usize, of: usize| {
                if of == 0 {
                    0.0
                } else {
                    100.0 * k as f64 / of as f64
                }
            };
            let reached = runs
                .iter()
                .filter(|(_, r)| r.outcome == Outcome::Reached)
                .count();
            let solvable = runs.iter().filter(|(w, _)| w.solvable).count();
            let reached_solvable = runs
                .iter()
                .filter(|(w, r)| w.solvable && r.outcome == Outcome::Reached)
                .count();
            let ratios: Vec<f64> = runs
                .iter()
                .filter(|(_, r)| r.outcome == Outcome::Reached)
                .filter_map(|(w, r)| w.shortest_m.map(|s| r.length_m / s))
                .collect();
            let times: Vec<f64> = runs.iter().map(|(_, r)| r.compute_ms).collect();
            let failures = Outcome::ALL
                .iter()
                .filter(|o| **o != Outcome::Reached)
                .map(|o| (*o, runs.iter().filter(|(_, r)| r.outcome == *o).count()))
                .filter(|(_, c)| *c > 0)
                .collect();
            out.push(Row {
                n_obstacles: n,
                planner: name,
                worlds,
                success_pct: pct(reached, worlds),
                solvable_pct: pct(solvable, worlds),
                success_on_solvable_pct: pct(reached_solvable, solvable),
                mean_length_ratio: (!ratios.is_empty())
                    .then(|| ratios.iter().sum::<f64>() / ratios.len() as f64),
                max_length_ratio: ratios.iter().copied().reduce(f64::max),
                mean_compute_ms: times.iter().sum::<f64>() / times.len().max(1) as f64,
                max_compute_ms: times.iter().copied().fold(0.0, f64::max),
                failures,
                min_clearance_m: runs
                    .iter()
                    .map(|(_, r)| r.min_clearance_m)
                    .fold(f64::INFINITY, f64::min),
                paper_pct: Some(PAPER_SUCCESS_PCT[k]),
            });
        }
    }
    out
}

/// The rows of one planner as a Markdown table, the paper's figure beside each success rate.
pub fn markdown(rows: &[Row], planner: &str) -> String {
    let mut s = String::new();
    s.push_str(
        "| obstacles | GBSs | worlds | success | paper | solvable | success on solvable | \
         length / shortest (mean, max) | compute ms (mean, max) | failures |\n",
    );
    s.push_str("|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---|\n");
    for r in rows.iter().filter(|r| r.planner == planner) {
        let ratio = match (r.mean_length_ratio, r.max_length_ratio) {
            (Some(m), Some(x)) => format!("{m:.3}, {x:.3}"),
            _ => "-".to_string(),
        };
        let failures = if r.failures.is_empty() {
            "-".to_string()
        } else {
            r.failures
                .iter()
                .map(|(o, c)| format!("{} {c}", o.as_str()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s.push_str(&format!(
            "| {} | 3 | {} | {:.1}% | {} | {:.1}% | {:.1}% | {} | {:.2}, {:.2} | {} |\n",
            r.n_obstacles,
            r.worlds,
            r.success_pct,
            r.paper_pct
                .map(|p| format!("{p}%"))
                .unwrap_or_else(|| "-".into()),
            r.solvable_pct,
            r.success_on_solvable_pct,
            ratio,
            r.mean_compute_ms,
            r.max_compute_ms,
            failures,
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_worlds_keep_start_and_goal_free_and_are_reproducible() {
        let p = Table1Params::default();
        for n in [10, 100] {
            let a = generate(&p, 7, n, 3).unwrap();
            let b = generate(&p, 7, n, 3).unwrap();
            assert_eq!(a.world.obstacles(), b.world.obstacles());
            assert_eq!(a.world.obstacles().len(), n);
            assert!(a.world.clearance_at_m(a.start_ne_m).0 >= p.keep_out_m);
            assert!(a.world.clearance_at_m(a.goal_ne_m).0 >= p.keep_out_m);
            let c = generate(&p, 8, n, 3).unwrap();
            assert_ne!(a.world.obstacles(), c.world.obstacles());
        }
    }
}
