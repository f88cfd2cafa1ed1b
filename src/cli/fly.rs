//! `rcaapf fly`: the main job. The SITL, the companion and a scripted ground station in one
//! process, lockstep; writes the truth CSV, the companion's event log, a .tlog and SVG plots.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use crate::companion::CompanionConfig;
use crate::fly::{fly_with_link_signed, FlyLogs, FlyReport, LinkImpairment};
use anyhow::Context as _;
use rcaapf_mav::world::World;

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
    #[arg(long, default_value_t = 10.0, value_parser = super::flags::positive_up_to(1e6))]
    pub goal_radius: f64,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Companion settings (TOML; the keys of `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
    /// Truth CSV rows per second (0: none).
    #[arg(long, default_value_t = 10.0, value_parser = super::flags::number_in(0.0, 1000.0))]
    pub log_hz: f64,
    /// MAVLink 2 signing of the in-process links (vehicle, companion, ground station) with
    /// the key in FILE (64 hex characters or a passphrase, as `rcaapf sim --signing-key`).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    #[command(flatten)]
    pub link: LinkArgs,
}

/// The in-process links' impairment (`rcaapf fly`, `rcaapf campaign faults` and `sweep`): the
/// vehicle's links to the companion and to the ground station, each way, each direction on
/// its own seeded stream. All 0 (the default): the lossless hand-over, outputs unchanged.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct LinkArgs {
    /// Fraction of the datagrams dropped, in [0, 1).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub link_loss: f64,
    /// Fraction of the delivered datagrams delivered twice, in [0, 1].
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub link_dup: f64,
    /// Fraction of the delivered datagrams held 1-20 ms longer (overtaken by later ones), in
    /// [0, 1].
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub link_reorder: f64,
    /// Latency added to every datagram (s, simulated), in [0, 10].
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub link_delay: f64,
    /// Seed of the link's draws (default: the simulation's seed).
    #[arg(long, value_name = "N")]
    pub link_seed: Option<u64>,
}

impl LinkArgs {
    /// The impairment, checked.
    ///
    /// # Errors
    /// A value out of range, naming the flag and the range.
    pub fn impairment(&self) -> anyhow::Result<LinkImpairment> {
        let p = LinkImpairment {
            loss: self.link_loss,
            duplicate: self.link_dup,
            reorder: self.link_reorder,
            delay_s: self.link_delay,
            seed: self.link_seed,
        };
        p.validate()?;
        Ok(p)
    }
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
            signing_key: None,
            link: LinkArgs::default(),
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
        cfg.faults.push(super::sim::parse_fault(f, cfg.physics_hz)?);
    }
    anyhow::ensure!(
        args.goal_radius.is_finite() && args.goal_radius > 0.0,
        "--goal-radius must be a finite number > 0 (m), got {}",
        args.goal_radius
    );
    anyhow::ensure!(
        (0.0..=1000.0).contains(&args.log_hz),
        "--log-hz must be a finite number in [0, 1000], got {}",
        args.log_hz
    );
    let world = cfg.world.clone();
    let route = crate::report::flight::config_route_ne_m(&cfg);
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
    let link = args.link.impairment()?;
    let signing = super::signing_key::load_opt(args.signing_key.as_deref())?;
    let t0 = Instant::now();
    let (report, logs) = fly_with_link_signed(
        cfg,
        companion,
        args.goal_radius,
        args.log_hz,
        true,
        &link,
        signing,
    )
    .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    write_outputs(&args.out, &report, &logs, &world, &route, &name)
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
    route_ne_m: &[crate::plan::V2],
    name: &str,
) -> anyhow::Result<()> {
    use crate::report::{flight, plot};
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
    let map = flight::flight_map(name, world, route_ne_m, logs, r);
    std::fs::write(dir.join("map.svg"), plot::map_svg(&map)?)?;
    let rss = flight::rss_chart(&format!("{name}: RSS of each GBS"), logs, r, 1);
    std::fs::write(dir.join("rss.svg"), plot::line_chart_svg(&rss)?)?;
    Ok(())
}
