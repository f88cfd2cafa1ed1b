//! `rcaapf plan --world FILE.json [--planner paper|robust]` (one plan, JSON on stdout) and
//! `rcaapf bench plan` (compute time of the planners, each against baselines measured in the same
//! run).
//!
//! The world file is read here and only here; [`crate::plan`] sees validated values. Every
//! problem with the file is an error naming the file, the field and the reason (exit code 2).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use crate::campaign::table1::{self, Table1Params};
use crate::plan::{
    apf::{ApfParams, ApfPlanner, AreaRule},
    exact,
    robust::{RobustParams, RobustPlanner},
    world::MAX_COORD_M,
    Area, Endpoint, Inflation, Obstacle, Outcome, PlanError, Planner, World, WorldError, V2,
};

/// Which planner `rcaapf plan` runs.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerArg {
    /// The paper's RCA-APF (eqs. (21)-(28), Algorithm 1).
    Paper,
    /// The robust planner: exact geodesic with a clearance buffer, never trapped.
    Robust,
}

/// Arguments of `rcaapf plan`.
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// World JSON: area, start, goal, obstacles (circles), optional polygons, vehicle radius,
    /// optional margin and planner parameters (see docs/formats.md).
    #[arg(long)]
    pub world: PathBuf,
    /// Planner to run.
    #[arg(long, value_enum, default_value = "robust")]
    pub planner: PlannerArg,
    /// Print the JSON on one line.
    #[arg(long)]
    pub compact: bool,
}

/// A point of the world file.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointFile {
    pub north_m: f64,
    pub east_m: f64,
}

/// The area of the world file.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AreaFile {
    pub north_min_m: f64,
    pub north_max_m: f64,
    pub east_min_m: f64,
    pub east_max_m: f64,
}

/// A circle obstacle of the world file.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CircleFile {
    pub north_m: f64,
    pub east_m: f64,
    pub radius_m: f64,
}

/// A polygon obstacle of the world file: vertices `[north_m, east_m]` in order, not closed.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PolygonFile {
    pub vertices: Vec<[f64; 2]>,
}

/// Optional APF parameters; absent fields keep [`ApfParams::default`].
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ApfFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_att: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_rep: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_add: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_add_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptance_radius_m: Option<f64>,
    /// `stay_inside` (default) or `stop_outside`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area_rule: Option<AreaRuleFile>,
}

/// [`AreaRule`] in the file.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AreaRuleFile {
    StayInside,
    StopOutside,
}

/// Optional robust-planner parameters; absent fields keep [`RobustParams::default`].
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobustFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preferred_buffer_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_buffer_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub buffer_ratio: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_detour_ratio: Option<f64>,
}

/// The `--world` file.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WorldFile {
    /// Free text, ignored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub area: AreaFile,
    pub start: PointFile,
    pub goal: PointFile,
    /// Circle obstacles.
    #[serde(default)]
    pub obstacles: Vec<CircleFile>,
    /// Polygon obstacles.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub polygons: Vec<PolygonFile>,
    pub vehicle_radius_m: f64,
    /// Extra inflation for position uncertainty (m). Default 0.
    #[serde(default)]
    pub margin_m: f64,
    /// GBS sites, recorded for the scenario; the planners do not use them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gbs: Vec<PointFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub apf: Option<ApfFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustFile>,
}

/// A world file turned into validated values.
#[derive(Debug, Clone)]
pub struct LoadedWorld {
    pub world: World,
    pub start: V2,
    pub goal: V2,
    pub apf: ApfPlanner,
    pub robust: RobustPlanner,
}

impl WorldFile {
    /// The file form of a generated Table 1 world.
    pub fn from_generated(g: &table1::GeneratedWorld) -> WorldFile {
        let a = g.world.area();
        let inflation = g.world.inflation();
        let mut obstacles = Vec::new();
        let mut polygons = Vec::new();
        for o in g.world.obstacles() {
            match o {
                Obstacle::Circle {
                    center_ne_m,
                    radius_m,
                } => obstacles.push(CircleFile {
                    north_m: center_ne_m.x,
                    east_m: center_ne_m.y,
                    radius_m: *radius_m,
                }),
                Obstacle::Polygon { vertices_ne_m } => polygons.push(PolygonFile {
                    vertices: vertices_ne_m.iter().map(|v| [v.x, v.y]).collect(),
                }),
            }
        }
        WorldFile {
            description: Some(format!(
                "Table 1 world: {} obstacles, run {} (rcaapf campaign table1 --write-worlds)",
                g.n_obstacles, g.run
            )),
            area: AreaFile {
                north_min_m: a.north_min_m,
                north_max_m: a.north_max_m,
                east_min_m: a.east_min_m,
                east_max_m: a.east_max_m,
            },
            start: PointFile {
                north_m: g.start_ne_m.x,
                east_m: g.start_ne_m.y,
            },
            goal: PointFile {
                north_m: g.goal_ne_m.x,
                east_m: g.goal_ne_m.y,
            },
            obstacles,
            polygons,
            vehicle_radius_m: inflation.vehicle_radius_m,
            margin_m: inflation.margin_m,
            gbs: g
                .gbs_ne_m
                .iter()
                .map(|p| PointFile {
                    north_m: p.x,
                    east_m: p.y,
                })
                .collect(),
            apf: None,
            robust: None,
        }
    }

    /// Validates the file's values. `file` only names the file in errors.
    ///
    /// # Errors
    /// A message `FILE: field `PATH`: reason` for the first invalid value.
    pub fn validate(&self, file: &Path) -> anyhow::Result<LoadedWorld> {
        let f = file.display();
        let n_circles = self.obstacles.len();
        // Obstacle `i` of the World is circle `i`, then polygon `i - n_circles`.
        let obstacle_field = |i: usize| {
            if i < n_circles {
                format!("obstacles[{i}]")
            } else {
                format!("polygons[{}]", i - n_circles)
            }
        };
        let mut obstacles: Vec<Obstacle> = self
            .obstacles
            .iter()
            .map(|c| Obstacle::Circle {
                center_ne_m: V2::new(c.north_m, c.east_m),
                radius_m: c.radius_m,
            })
            .collect();
        obstacles.extend(self.polygons.iter().map(|p| Obstacle::Polygon {
            vertices_ne_m: p.vertices.iter().map(|v| V2::new(v[0], v[1])).collect(),
        }));
        let area = Area {
            north_min_m: self.area.north_min_m,
            north_max_m: self.area.north_max_m,
            east_min_m: self.area.east_min_m,
            east_max_m: self.area.east_max_m,
        };
        let inflation = Inflation {
            vehicle_radius_m: self.vehicle_radius_m,
            margin_m: self.margin_m,
        };
        let world = World::new(area, obstacles, inflation).map_err(|e| {
            let (field, reason) = match &e {
                WorldError::AreaNotFinite { field } => (
                    format!("area.{field}"),
                    format!("must be finite and within ±{MAX_COORD_M} m"),
                ),
                WorldError::AreaEmpty { axis, min, max } => (
                    format!("area.{axis}_max_m"),
                    format!("must be greater than {axis}_min_m ({min}), got {max}"),
                ),
                WorldError::BadInflation { field, value_m } => (
                    field.to_string(),
                    format!("must be a finite number in [0, {MAX_COORD_M}], got {value_m}"),
                ),
                WorldError::ObstacleNotFinite { index } => (
                    obstacle_field(*index),
                    format!("coordinates must be finite and within ±{MAX_COORD_M} m"),
                ),
                WorldError::BadRadius { index, radius_m } => (
                    format!("{}.radius_m", obstacle_field(*index)),
                    format!("must be in [0, {MAX_COORD_M}], got {radius_m}"),
                ),
                WorldError::PolygonTooFewVertices { index, count } => (
                    format!("{}.vertices", obstacle_field(*index)),
                    format!("needs at least 3 vertices, got {count}"),
                ),
                WorldError::TooLarge {
                    index,
                    circles,
                    vertices,
                } => (
                    if *vertices == 0 {
                        "obstacles".to_string()
                    } else {
                        format!("{}.vertices", obstacle_field(*index))
                    },
                    format!(
                        "{circles} circles and {vertices} polygon vertices up to here, at most {} \
                         circles and vertices are allowed in all",
                        crate::plan::world::MAX_OBSTACLE_POINTS
                    ),
                ),
                WorldError::PolygonNotSimple { index } => (
                    format!("{}.vertices", obstacle_field(*index)),
                    "the polygon is not simple (edges cross, fold back or repeat a vertex)"
                        .to_string(),
                ),
            };
            anyhow::anyhow!("{f}: field `{field}`: {reason}")
        })?;
        let start = V2::new(self.start.north_m, self.start.east_m);
        let goal = V2::new(self.goal.north_m, self.goal.east_m);
        for (p, which) in [(start, Endpoint::Start), (goal, Endpoint::Goal)] {
            world.check_endpoint(p, which).map_err(|e| {
                let reason = match e {
                    PlanError::NotFinite { .. } => "coordinates must be finite".to_string(),
                    PlanError::OutsideArea { north_m, east_m, .. } => {
                        format!("({north_m}, {east_m}) is outside the area")
                    }
                    PlanError::InObstacle {
                        obstacle,
                        clearance_m,
                        inflation_m,
                        ..
                    } => format!(
                        "inside `{}` once inflated by vehicle_radius_m + margin_m = {inflation_m} m \
                         (clearance {clearance_m:.3} m)",
                        obstacle_field(obstacle)
                    ),
                };
                anyhow::anyhow!("{f}: field `{which}`: {reason}")
            })?;
        }
        let mut ap = ApfParams::default();
        if let Some(a) = &self.apf {
            let set = |dst: &mut f64, v: Option<f64>| {
                if let Some(v) = v {
                    *dst = v;
                }
            };
            set(&mut ap.q_att, a.q_att);
            set(&mut ap.q_rep, a.q_rep);
            set(&mut ap.q_add, a.q_add);
            set(&mut ap.p0_m, a.p0_m);
            set(&mut ap.p_add_m, a.p_add_m);
            set(&mut ap.step_m, a.step_m);
            set(&mut ap.acceptance_radius_m, a.acceptance_radius_m);
            if a.step_m.is_some() && a.acceptance_radius_m.is_none() {
                ap.acceptance_radius_m = ap.step_m;
            }
            if let Some(m) = a.max_steps {
                ap.max_steps = m;
            }
            if let Some(r) = a.area_rule {
                ap.area_rule = match r {
                    AreaRuleFile::StayInside => AreaRule::StayInside,
                    AreaRuleFile::StopOutside => AreaRule::StopOutside,
                };
            }
        }
        let apf = ApfPlanner::new(ap);
        apf.validate()
            .map_err(|e| anyhow::anyhow!("{f}: field `apf.{}`: {}", e.field, e.reason))?;
        let mut rp = RobustParams::default();
        if let Some(r) = &self.robust {
            if let Some(v) = r.preferred_buffer_m {
                rp.preferred_buffer_m = v;
            }
            if let Some(v) = r.min_buffer_m {
                rp.min_buffer_m = v;
            }
            if let Some(v) = r.buffer_ratio {
                rp.buffer_ratio = v;
            }
            if let Some(v) = r.max_detour_ratio {
                rp.max_detour_ratio = v;
            }
        }
        let robust = RobustPlanner::new(rp);
        robust
            .validate()
            .map_err(|e| anyhow::anyhow!("{f}: field `robust.{}`: {}", e.field, e.reason))?;
        Ok(LoadedWorld {
            world,
            start,
            goal,
            apf,
            robust,
        })
    }
}

/// Parses world-file text. Syntax and type errors name the file, line, column and field path.
///
/// # Errors
/// A message `FILE:LINE:COL: field `PATH`: reason`.
pub fn parse_world(file: &Path, text: &str) -> anyhow::Result<WorldFile> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let (line, col) = (inner.line(), inner.column());
        let mut msg = inner.to_string();
        let suffix = format!(" at line {line} column {col}");
        if let Some(stripped) = msg.strip_suffix(&suffix) {
            msg = stripped.to_string();
        }
        anyhow::anyhow!("{}:{line}:{col}: field `{path}`: {msg}", file.display())
    })
}

/// Reads, parses and validates a world file.
///
/// # Errors
/// As [`parse_world`] and [`WorldFile::validate`], or when the file cannot be read.
pub fn load_world(file: &Path) -> anyhow::Result<LoadedWorld> {
    let text = crate::files::read_text(file, crate::files::MAX_WORLD_BYTES)
        .with_context(|| format!("{}: cannot read the world file", file.display()))?;
    parse_world(file, &text)?.validate(file)
}

/// The JSON printed by `rcaapf plan`.
#[derive(Debug, Serialize)]
struct PlanOut {
    planner: &'static str,
    outcome: &'static str,
    path: Vec<[f64; 2]>,
    waypoints: Vec<[f64; 2]>,
    /// Length of `path` (m).
    length_m: f64,
    /// Length of `waypoints` (m).
    waypoints_length_m: f64,
    compute_ms: f64,
    /// Clearance the planner guarantees on every segment (m).
    clearance_m: f64,
    /// Smallest clearance of `path` and `waypoints`, recomputed segment by segment (m).
    min_clearance_m: f64,
    /// Shortest collision-free path length (m) for reference, `null` when none exists.
    shortest_m: Option<f64>,
}

/// Compact JSON of one value.
fn compact<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".to_string())
}

fn round_mm(p: &V2) -> [f64; 2] {
    [(p.x * 1e4).round() / 1e4, (p.y * 1e4).round() / 1e4]
}

/// `rcaapf plan`. Exit code 0 when the goal is reached, 1 for any other outcome, 2 for a bad
/// world file.
///
/// # Errors
/// A bad world file (the caller exits with code 2).
pub fn run(args: PlanArgs) -> anyhow::Result<ExitCode> {
    let w = load_world(&args.world)?;
    let planner: &dyn Planner = match args.planner {
        PlannerArg::Paper => &w.apf,
        PlannerArg::Robust => &w.robust,
    };
    let t0 = Instant::now();
    let plan = planner
        .plan(&w.world, w.start, w.goal)
        .with_context(|| format!("{}: cannot plan", args.world.display()))?;
    let compute_ms = t0.elapsed().as_secs_f64() * 1e3;
    let shortest_m = exact::shortest_length_m(&w.world, w.start, w.goal)
        .ok()
        .flatten();
    let out = PlanOut {
        planner: planner.name(),
        outcome: plan.outcome.as_str(),
        path: plan.path.iter().map(round_mm).collect(),
        waypoints: plan.waypoints.iter().map(round_mm).collect(),
        length_m: plan.length_m(),
        waypoints_length_m: plan.waypoints_length_m(),
        compute_ms,
        clearance_m: plan.clearance_m,
        min_clearance_m: w
            .world
            .path_clearance_m(&plan.path)
            .min(w.world.path_clearance_m(&plan.waypoints)),
        shortest_m,
    };
    let json = if args.compact {
        serde_json::to_string(&out)?
    } else {
        // One key per line, each value compact (a path is one line, not three per point).
        let lines = [
            ("planner", compact(&out.planner)),
            ("outcome", compact(&out.outcome)),
            ("path", compact(&out.path)),
            ("waypoints", compact(&out.waypoints)),
            ("length_m", compact(&out.length_m)),
            ("waypoints_length_m", compact(&out.waypoints_length_m)),
            ("compute_ms", compact(&out.compute_ms)),
            ("clearance_m", compact(&out.clearance_m)),
            ("min_clearance_m", compact(&out.min_clearance_m)),
            ("shortest_m", compact(&out.shortest_m)),
        ]
        .iter()
        .map(|(k, v)| format!("  \"{k}\": {v}"))
        .collect::<Vec<_>>();
        format!("{{\n{}\n}}", lines.join(",\n"))
    };
    println!("{json}");
    Ok(if plan.outcome == Outcome::Reached {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Arguments of `rcaapf bench plan`.
#[derive(clap::Args, Debug)]
pub struct BenchPlanArgs {
    /// Worlds per obstacle count.
    #[arg(long, default_value_t = 40)]
    pub worlds: usize,
    /// Timed repetitions of each plan (the median is kept).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Seed of the Table 1 world generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Smallest obstacle radius of the generator (m); default 1.0.
    #[arg(long)]
    pub radius_min_m: Option<f64>,
    /// Largest obstacle radius of the generator (m); default 2.0.
    #[arg(long)]
    pub radius_max_m: Option<f64>,
    /// Time this world file instead of generated worlds, and print the robust planner's work
    /// counters.
    #[arg(long)]
    pub world: Option<PathBuf>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn time_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(&mut t)
}

fn stats(v: &[f64]) -> (f64, f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    let p = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
    (mean, p(0.5), p(0.95), s[s.len() - 1])
}

/// `rcaapf bench plan`: on Table 1 worlds, single-threaded, the median time of each plan for the
/// paper's APF, the robust planner, the exact shortest-path search and a mid-flight replan (from
/// the middle waypoint of the robust path), printed with ratios to the APF and the exact search.
///
/// # Errors
/// Invalid generator parameters.
pub fn bench(args: BenchPlanArgs) -> anyhow::Result<ExitCode> {
    if args.worlds == 0 {
        bail!("--worlds must be at least 1");
    }
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; time a release build (cargo run --release -- bench plan)");
    }
    if let Some(file) = &args.world {
        let w = load_world(file)?;
        let (world, s, e) = (&w.world, w.start, w.goal);
        let apf_ms = time_ms(args.repeats, || {
            std::hint::black_box(w.apf.plan(world, s, e).ok());
        });
        let exact_ms = time_ms(args.repeats, || {
            std::hint::black_box(exact::shortest_length_m(world, s, e).ok());
        });
        let robust_ms = time_ms(args.repeats, || {
            std::hint::black_box(w.robust.plan(world, s, e).ok());
        });
        let (plan, st) = w
            .robust
            .plan_with_stats(world, s, e)
            .with_context(|| format!("{}: cannot plan", file.display()))?;
        println!(
            "{}: paper APF {apf_ms:.3} ms, exact search {exact_ms:.3} ms, robust {robust_ms:.3} ms \
             ({:.2} x APF, {:.2} x exact); robust: {}, buffer {:.4} m, {} buffers tried, \
             {} states expanded, {} segments checked, {} waypoints",
            file.display(),
            robust_ms / apf_ms,
            robust_ms / exact_ms,
            plan.outcome.as_str(),
            st.buffer_m,
            st.buffers_tried,
            st.expanded,
            st.segments_checked,
            plan.waypoints.len()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let mut params = Table1Params::default();
    if let Some(r) = args.radius_min_m {
        params.radius_min_m = r;
    }
    if let Some(r) = args.radius_max_m {
        params.radius_max_m = r;
    }
    println!(
        "Table 1 worlds, obstacle radius {}-{} m, {} worlds per count, median of {} runs each, one thread",
        params.radius_min_m, params.radius_max_m, args.worlds, args.repeats
    );
    println!(
        "| obstacles | worlds | paper APF ms (mean, p50, p95, max) | exact search ms (mean, p50, p95, max) | \
         robust ms (mean, p50, p95, max) | replan ms (mean, max) | robust / APF (mean) | robust / exact (mean) |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|");
    for n in table1::DENSITIES {
        let (mut apf_t, mut exact_t, mut rob_t, mut replan_t) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for run in 0..args.worlds {
            let g = table1::generate(&params, args.seed, n, run)?;
            let (w, s, e) = (&g.world, g.start_ne_m, g.goal_ne_m);
            let apf = ApfPlanner::default();
            let robust = RobustPlanner::default();
            apf_t.push(time_ms(args.repeats, || {
                std::hint::black_box(apf.plan(w, s, e).ok());
            }));
            exact_t.push(time_ms(args.repeats, || {
                std::hint::black_box(exact::shortest_length_m(w, s, e).ok());
            }));
            rob_t.push(time_ms(args.repeats, || {
                std::hint::black_box(robust.plan(w, s, e).ok());
            }));
            if let Ok(plan) = robust.plan(w, s, e) {
                if plan.outcome == Outcome::Reached && plan.path.len() > 2 {
                    let mid = plan.path[plan.path.len() / 2];
                    if w.check_endpoint(mid, Endpoint::Start).is_ok() {
                        replan_t.push(time_ms(args.repeats, || {
                            std::hint::black_box(robust.plan(w, mid, e).ok());
                        }));
                    }
                }
            }
        }
        let a = stats(&apf_t);
        let x = stats(&exact_t);
        let r = stats(&rob_t);
        let m = stats(&replan_t);
        println!(
            "| {n} | {} | {:.3}, {:.3}, {:.3}, {:.3} | {:.3}, {:.3}, {:.3}, {:.3} | {:.3}, {:.3}, {:.3}, {:.3} | {:.3}, {:.3} | {:.2} | {:.2} |",
            args.worlds, a.0, a.1, a.2, a.3, x.0, x.1, x.2, x.3, r.0, r.1, r.2, r.3, m.0, m.3,
            r.0 / a.0, r.0 / x.0
        );
    }
    Ok(ExitCode::SUCCESS)
}
