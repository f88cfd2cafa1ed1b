//! `rcaapf fly`: the main job. The SITL, the companion and a scripted ground station in one
//! process, lockstep; writes the truth CSV, the companion's event log, a .tlog and SVG plots.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use crate::companion::CompanionConfig;
use crate::fly::{fly, FlyLogs, FlyReport};
use anyhow::Context as _;
use nalgebra::Vector2;
use rcaapf_mav::world::{Obstacle, World};
use rcaapf_sim::faults::GpsFault;

#[derive(clap::Args, Debug, Clone)]
pub struct FlyArgs {
    /// Scenario (default: the built-in one: a mission among obstacles with a GPS fault).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Where the truth CSV, events, .tlog and plots go.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Detect and report, but do not act.
    #[arg(long)]
    pub no_recovery: bool,
    /// During the recovery, let the vehicle yaw toward each waypoint (by default it keeps the
    /// heading it had at the fault, under which the companion's INS learnt its tilt and
    /// accelerometer bias).
    #[arg(long)]
    pub free_heading: bool,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Add a GPS fault: KIND[:P1,P2,...]@ONSET_S (see `rcaapf sim --help`).
    #[arg(long = "fault", value_name = "KIND:PARAMS@T")]
    pub faults: Vec<String>,
    /// The goal counts as reached when the vehicle lands within this distance of it (m).
    #[arg(long, default_value_t = 10.0)]
    pub goal_radius: f64,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Companion settings (TOML; the keys of `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
    /// Truth CSV rows per second (0: none).
    #[arg(long, default_value_t = 10.0)]
    pub log_hz: f64,
}

impl Default for FlyArgs {
    fn default() -> Self {
        Self {
            scenario: None,
            out: PathBuf::from("out"),
            no_recovery: false,
            free_heading: false,
            companion_config: None,
            seed: None,
            faults: Vec::new(),
            goal_radius: 10.0,
            json: false,
            log_hz: 10.0,
        }
    }
}

/// # Errors
/// Bad input or unwritable output files.
pub fn run(args: FlyArgs) -> anyhow::Result<ExitCode> {
    let (name, mut cfg) = super::sim::load_config(args.scenario.as_deref())?;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    for f in &args.faults {
        cfg.faults.push(GpsFault::parse_cli(f)?);
    }
    anyhow::ensure!(args.goal_radius > 0.0, "--goal-radius must be > 0");
    let world = cfg.world.clone();
    let mut companion = match &args.companion_config {
        Some(p) => crate::companion::config::load(p)?,
        None => CompanionConfig::default(),
    };
    if args.no_recovery {
        companion.recovery = false;
    }
    if args.free_heading {
        companion.hold_heading = false;
    }
    let t0 = Instant::now();
    let (report, logs) = fly(cfg, companion, args.goal_radius, args.log_hz, true)
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    write_outputs(&args.out, &report, &logs, &world)
        .with_context(|| format!("{}: cannot write the outputs", args.out.display()))?;
    print_summary(&name, &report, wall, &args);
    Ok(ExitCode::SUCCESS)
}

fn print_summary(name: &str, r: &FlyReport, wall_s: f64, args: &FlyArgs) {
    let rtf = r.summary.sim_time_s / wall_s.max(1e-9);
    if args.json {
        let mut v = serde_json::to_value(r).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("scenario".into(), name.into());
            o.insert("real_time_factor".into(), rtf.into());
        }
        println!("{v}");
        return;
    }
    let opt = |v: Option<f64>, unit: &str| {
        v.map(|x| format!("{x:.2} {unit}"))
            .unwrap_or_else(|| "-".into())
    };
    println!(
        "scenario                  {name} (seed {}), recovery {}",
        r.summary.seed,
        if r.recovery { "on" } else { "off" }
    );
    println!(
        "outcome                   {}{}",
        r.summary.outcome,
        r.summary
            .obstacle
            .map(|o| format!(" (obstacle {o})"))
            .unwrap_or_default()
    );
    println!(
        "reached goal              {} (landed within {:.1} m: {:.2} m from it)",
        if r.reached_goal { "yes" } else { "no" },
        r.goal_radius_m,
        r.final_distance_to_goal_m
    );
    println!(
        "gps faults                {}",
        if r.summary.gps_faults.is_empty() {
            "none".into()
        } else {
            r.summary.gps_faults.join(", ")
        }
    );
    println!(
        "detected                  {} at {} (delay {})",
        r.detected_kind.map_or("nothing", |k| k.name()),
        opt(r.detection_time_s, "s"),
        opt(r.detection_delay_s, "s")
    );
    println!(
        "nav error after detection rmse {}, max {}",
        opt(r.nav_rmse_m, "m"),
        opt(r.nav_max_m, "m")
    );
    println!("replans                   {}", r.replans);
    println!(
        "min obstacle clearance    {:.2} m",
        r.summary.min_obstacle_clearance_m
    );
    println!("flight time               {:.1} s", r.summary.flight_time_s);
    println!(
        "real-time factor          {:.0}x ({:.1} s simulated in {:.2} s)",
        rtf, r.summary.sim_time_s, wall_s
    );
    println!("outputs                   {}/ (truth.csv, estimate.csv, events.jsonl, flight.tlog, map.svg, rss.svg, summary.json)", args.out.display());
}

fn write_outputs(
    dir: &std::path::Path,
    r: &FlyReport,
    logs: &FlyLogs,
    world: &World,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    if let Some(csv) = &logs.truth_csv {
        std::fs::write(dir.join("truth.csv"), csv)?;
    }
    if let Some(csv) = &logs.estimate_csv {
        std::fs::write(dir.join("estimate.csv"), csv)?;
    }
    let mut ev = String::new();
    for e in &logs.events {
        let _ = writeln!(ev, "{}", serde_json::to_string(e)?);
    }
    std::fs::write(dir.join("events.jsonl"), ev)?;
    std::fs::write(dir.join("flight.tlog"), &logs.tlog)?;
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(r)?)?;
    std::fs::write(dir.join("map.svg"), map_svg(logs, world))?;
    std::fs::write(dir.join("rss.svg"), rss_svg(logs))?;
    Ok(())
}

/// Paths (true, GPS-reported, estimated, planned) with obstacles and GBSs: the paper's
/// Figures 9-12 in one picture. North up, east right.
fn map_svg(logs: &FlyLogs, world: &World) -> String {
    let mut pts: Vec<Vector2<f64>> = logs.track.iter().map(|t| t.1).collect();
    pts.extend(world.gbs.iter().map(|g| g.pos_ned_m.xy()));
    for o in &world.obstacles {
        match o {
            Obstacle::Circle { center_ne_m, .. } => pts.push(*center_ne_m),
            Obstacle::Polygon { vertices_ne_m } => pts.extend(vertices_ne_m.iter().copied()),
        }
    }
    let (mut lo, mut hi) = (Vector2::repeat(-10.0), Vector2::repeat(10.0));
    for p in &pts {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    lo -= Vector2::repeat(30.0);
    hi += Vector2::repeat(30.0);
    let (w, h) = (800.0, 800.0 * (hi.x - lo.x) / (hi.y - lo.y).max(1.0));
    let s = 800.0 / (hi.y - lo.y).max(1.0);
    let xy = |p: &Vector2<f64>| ((p.y - lo.y) * s, (hi.x - p.x) * s);
    let mut out = format!("<svg xmlns='http://www.w3.org/2000/svg' width='{w:.0}' height='{h:.0}' font-family='sans-serif' font-size='12'><rect width='100%' height='100%' fill='white'/>");
    for o in &world.obstacles {
        match o {
            Obstacle::Circle {
                center_ne_m,
                radius_m,
            } => {
                let (x, y) = xy(center_ne_m);
                let _ = write!(
                    out,
                    "<circle cx='{x:.1}' cy='{y:.1}' r='{:.1}' fill='#999'/>",
                    radius_m * s
                );
            }
            Obstacle::Polygon { vertices_ne_m } => {
                let p: Vec<String> = vertices_ne_m
                    .iter()
                    .map(|v| {
                        let (x, y) = xy(v);
                        format!("{x:.1},{y:.1}")
                    })
                    .collect();
                let _ = write!(out, "<polygon points='{}' fill='#999'/>", p.join(" "));
            }
        }
    }
    for g in &world.gbs {
        let (x, y) = xy(&g.pos_ned_m.xy());
        let _ = write!(out, "<rect x='{:.1}' y='{:.1}' width='10' height='10' fill='purple'/><text x='{:.1}' y='{:.1}'>GBS {}</text>", x - 5.0, y - 5.0, x + 8.0, y - 8.0, g.id);
    }
    let line = |out: &mut String, pts: &[Vector2<f64>], color: &str, dash: &str| {
        if pts.len() < 2 {
            return;
        }
        let p: Vec<String> = pts
            .iter()
            .map(|v| {
                let (x, y) = xy(v);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let _ = write!(out, "<polyline points='{}' fill='none' stroke='{color}' stroke-width='2' stroke-dasharray='{dash}'/>", p.join(" "));
    };
    for plan in &logs.plans {
        line(&mut out, plan, "orange", "6,3");
    }
    line(
        &mut out,
        &logs.track.iter().filter_map(|t| t.2).collect::<Vec<_>>(),
        "red",
        "2,2",
    );
    line(
        &mut out,
        &logs.track.iter().filter_map(|t| t.3).collect::<Vec<_>>(),
        "green",
        "",
    );
    line(
        &mut out,
        &logs.track.iter().map(|t| t.1).collect::<Vec<_>>(),
        "blue",
        "",
    );
    let legend = [
        ("blue", "true path"),
        ("red", "GPS as reported"),
        ("green", "companion estimate"),
        ("orange", "replanned path"),
        ("#999", "obstacles"),
        ("purple", "GBS"),
    ];
    for (i, (c, t)) in legend.iter().enumerate() {
        let y = 20.0 + 16.0 * i as f64;
        let _ = write!(out, "<rect x='10' y='{:.0}' width='12' height='12' fill='{c}'/><text x='28' y='{:.0}'>{t}</text>", y - 10.0, y);
    }
    out.push_str("</svg>\n");
    out
}

/// RSS of each GBS over time (the paper's Figure 5).
fn rss_svg(logs: &FlyLogs) -> String {
    let (w, h) = (800.0, 400.0);
    let t_max = logs.rss.iter().map(|r| r.0).fold(1.0, f64::max);
    let (lo, hi) = logs
        .rss
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r.2), b.max(r.2))
        });
    let (lo, hi) = if lo.is_finite() {
        (lo - 2.0, hi + 2.0)
    } else {
        (-100.0, -40.0)
    };
    let mut out = format!("<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' font-family='sans-serif' font-size='12'><rect width='100%' height='100%' fill='white'/><text x='10' y='15'>RSS (dBm) of each GBS vs time (s): {lo:.0} .. {hi:.0} dBm, 0 .. {t_max:.0} s</text>");
    let colors = [
        "blue", "red", "green", "orange", "purple", "brown", "teal", "black",
    ];
    let mut ids: Vec<u8> = logs.rss.iter().map(|r| r.1).collect();
    ids.sort_unstable();
    ids.dedup();
    for (k, id) in ids.iter().enumerate() {
        let p: Vec<String> = logs
            .rss
            .iter()
            .filter(|r| r.1 == *id)
            .step_by(5)
            .map(|r| {
                format!(
                    "{:.1},{:.1}",
                    40.0 + (w - 60.0) * r.0 / t_max,
                    30.0 + (h - 50.0) * (hi - r.2) / (hi - lo)
                )
            })
            .collect();
        let c = colors[k % colors.len()];
        let _ = write!(out, "<polyline points='{}' fill='none' stroke='{c}' stroke-width='1'/><text x='{}' y='30' fill='{c}'>GBS {id}</text>", p.join(" "), 500 + 60 * k);
    }
    out.push_str("</svg>\n");
    out
}
