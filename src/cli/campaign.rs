//! `rcaapf campaign table1`: the paper's Table 1 over generated worlds, on all cores, with a
//! progress bar; Markdown tables on stdout, optional per-world CSV and world files.
//! `rcaapf campaign faults`: full missions under drawn GPS faults ([`crate::campaign::faults`]).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use crate::campaign::table1::{self, PlannerChoice, Table1Config, Table1Params};
use crate::cli::plan::WorldFile;

/// `rcaapf campaign ...`
#[derive(clap::Subcommand, Debug)]
pub enum CampaignCommand {
    /// The paper's Table 1: 10, 25, 50, 75, 100 random obstacles, 3 GBSs, `--runs` worlds each.
    Table1(Table1Args),
    /// Full missions under drawn GPS faults (offset, drift, freeze, delay, dropout, noise,
    /// intermittent) with the companion, per kind: success, collision, detection, delay,
    /// navigation error, runs per second.
    #[cfg(feature = "sim")]
    Faults(FaultsArgs),
}

/// Which planners the campaign runs.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum CampaignPlanner {
    Paper,
    Robust,
    Both,
}

/// Arguments of `rcaapf campaign table1`.
#[derive(clap::Args, Debug)]
pub struct Table1Args {
    /// Worlds per obstacle count.
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    /// Campaign seed: world `run` with `n` obstacles uses ChaCha8 seeded with it on stream
    /// `n << 32 | run`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Planners to run.
    #[arg(long, value_enum, default_value = "both")]
    pub planner: CampaignPlanner,
    /// Write one CSV row per world and planner to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write every generated world as a `rcaapf plan --world` file into this directory
    /// (`table1_n{obstacles}_r{run}.json`).
    #[arg(long)]
    pub write_worlds: Option<PathBuf>,
    /// Smallest obstacle radius of the generator (m); default 1.0.
    #[arg(long)]
    pub radius_min_m: Option<f64>,
    /// Largest obstacle radius of the generator (m); default 2.0.
    #[arg(long)]
    pub radius_max_m: Option<f64>,
    /// Margin for position uncertainty added to the 0.5 m vehicle radius (m); default 0.5.
    #[arg(long)]
    pub margin_m: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Dispatches `rcaapf campaign`.
///
/// # Errors
/// Unwritable output files (exit code 2).
pub fn run(cmd: CampaignCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        CampaignCommand::Table1(args) => table1_cmd(args),
        #[cfg(feature = "sim")]
        CampaignCommand::Faults(args) => faults_cmd(args),
    }
}

fn table1_cmd(args: Table1Args) -> anyhow::Result<ExitCode> {
    if args.runs == 0 {
        anyhow::bail!("--runs must be at least 1");
    }
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; compute times are only meaningful with --release");
    }
    let cfg = Table1Config {
        runs: args.runs,
        seed: args.seed,
        planners: match args.planner {
            CampaignPlanner::Paper => PlannerChoice::Paper,
            CampaignPlanner::Robust => PlannerChoice::Robust,
            CampaignPlanner::Both => PlannerChoice::Both,
        },
        params: Table1Params::default(),
    };
    let mut cfg = cfg;
    if let Some(r) = args.radius_min_m {
        cfg.params.radius_min_m = r;
    }
    if let Some(r) = args.radius_max_m {
        cfg.params.radius_max_m = r;
    }
    if let Some(m) = args.margin_m {
        cfg.params.inflation.margin_m = m;
    }
    let p = &cfg.params;
    if !(p.radius_min_m.is_finite()
        && p.radius_min_m >= 0.0
        && p.radius_max_m.is_finite()
        && p.radius_max_m >= p.radius_min_m)
    {
        anyhow::bail!(
            "--radius-min-m / --radius-max-m: need 0 <= min <= max, got {} and {}",
            p.radius_min_m,
            p.radius_max_m
        );
    }
    if !(p.inflation.margin_m.is_finite() && p.inflation.margin_m >= 0.0) {
        anyhow::bail!(
            "--margin-m: must be a finite number >= 0, got {}",
            p.inflation.margin_m
        );
    }
    let cfg = cfg;
    if let Some(dir) = &args.write_worlds {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
        for n in table1::DENSITIES {
            for r in 0..args.runs {
                let g = table1::generate(&cfg.params, cfg.seed, n, r)?;
                let path = dir.join(format!("table1_n{n}_r{r}.json"));
                let text = serde_json::to_string_pretty(&WorldFile::from_generated(&g))?;
                std::fs::write(&path, text + "\n")
                    .with_context(|| format!("{}: cannot write", path.display()))?;
            }
        }
    }
    let total = (args.runs * table1::DENSITIES.len()) as u64;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} worlds, {elapsed} elapsed, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t0 = std::time::Instant::now();
    let results = table1::run(&cfg, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();
    let rows = table1::rows(&results);
    let p = &cfg.params;
    println!(
        "Table 1 campaign: seed {}, {} worlds per count, area {}x{} m, obstacle radius {}-{} m, \
         vehicle radius {} m + margin {} m, start ({}, {}), goal ({}, {}); {} threads, {:.1} s",
        cfg.seed,
        cfg.runs,
        p.area.north_max_m - p.area.north_min_m,
        p.area.east_max_m - p.area.east_min_m,
        p.radius_min_m,
        p.radius_max_m,
        p.inflation.vehicle_radius_m,
        p.inflation.margin_m,
        p.start_ne_m.x,
        p.start_ne_m.y,
        p.goal_ne_m.x,
        p.goal_ne_m.y,
        rayon::current_num_threads(),
        wall_s
    );
    for (name, title) in [
        ("paper", "Paper planner (RCA-APF, eqs. (21)-(28))"),
        ("robust", "Robust planner"),
    ] {
        if rows.iter().any(|r| r.planner == name) {
            println!("\n{title}\n");
            print!("{}", table1::markdown(&rows, name));
        }
    }
    let worst = rows
        .iter()
        .map(|r| r.min_clearance_m)
        .fold(f64::INFINITY, f64::min);
    println!("\nSmallest clearance of any returned path, checked segment by segment: {worst:.4} m");
    if let Some(csv) = &args.csv {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(csv)
                .with_context(|| format!("{}: cannot create", csv.display()))?,
        );
        writeln!(
            f,
            "n_obstacles,run,solvable,shortest_m,planner,outcome,length_m,length_ratio,compute_ms,min_clearance_m"
        )?;
        for w in &results {
            for r in &w.runs {
                let shortest = w.shortest_m.map(|s| format!("{s:.4}")).unwrap_or_default();
                let ratio = match (w.shortest_m, r.outcome) {
                    (Some(s), crate::plan::Outcome::Reached) => format!("{:.5}", r.length_m / s),
                    _ => String::new(),
                };
                writeln!(
                    f,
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
                )?;
            }
        }
        f.flush()
            .with_context(|| format!("{}: cannot write", csv.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `rcaapf campaign faults`.
#[cfg(feature = "sim")]
#[derive(clap::Args, Debug)]
pub struct FaultsArgs {
    /// Draws per fault kind (each a full mission; doubled by --no-recovery-too). The default
    /// takes about 5 s in release on 2 cores (9 s with --no-recovery-too).
    #[arg(long, default_value_t = 40)]
    pub runs: usize,
    /// Campaign seed: draw `run` of kind `k` takes its fault (onset, magnitude) from ChaCha8
    /// seeded with it on stream `k << 32 | run`, and its simulation's seed from stream
    /// `1 << 63 | run`, shared by the kinds of that run (their missions share a beginning).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write one CSV row per run to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Also fly every draw without recovery (detect and report only).
    #[arg(long)]
    pub no_recovery_too: bool,
    /// Fault kinds, comma-separated (default: all seven).
    #[arg(long, value_delimiter = ',')]
    pub kinds: Vec<String>,
    /// Scenario files to fly (their faults are replaced by the drawn one; run r flies scenario
    /// r mod count). Default: the built-in default scenario (mission_plans/default.toml).
    #[arg(long = "scenario")]
    pub scenarios: Vec<PathBuf>,
    /// Success: landed within this distance of the mission's goal with no collision (m).
    #[arg(long, default_value_t = 10.0)]
    pub goal_radius: f64,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Companion settings (TOML; the keys of `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
}

#[cfg(feature = "sim")]
fn faults_cmd(args: FaultsArgs) -> anyhow::Result<ExitCode> {
    use crate::campaign::faults::{self as fc, FaultCampaignConfig, FaultKind, FaultRanges};
    anyhow::ensure!(args.runs > 0, "--runs must be at least 1");
    anyhow::ensure!(
        args.goal_radius.is_finite() && args.goal_radius > 0.0,
        "--goal-radius must be a finite number > 0, got {}",
        args.goal_radius
    );
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; runs per second are only meaningful with --release");
    }
    let kinds = if args.kinds.is_empty() {
        fc::KINDS.to_vec()
    } else {
        let mut v = Vec::new();
        for name in &args.kinds {
            let k = FaultKind::parse(name.trim()).with_context(|| {
                format!(
                    "--kinds: unknown fault kind {name:?} (one of {})",
                    fc::KINDS.map(FaultKind::name).join(", ")
                )
            })?;
            if !v.contains(&k) {
                v.push(k);
            }
        }
        v.sort();
        v
    };
    let scenarios = if args.scenarios.is_empty() {
        vec![crate::cli::sim::load_config(None)?]
    } else {
        args.scenarios
            .iter()
            .map(|p| crate::cli::sim::load_config(Some(p)))
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    let cfg = FaultCampaignConfig {
        runs: args.runs,
        seed: args.seed,
        kinds,
        no_recovery_too: args.no_recovery_too,
        scenarios,
        ranges: FaultRanges::default(),
        goal_radius_m: args.goal_radius,
        companion: match &args.companion_config {
            Some(p) => crate::companion::config::load(p)?,
            None => crate::companion::CompanionConfig::default(),
        },
    };
    let total = fc::jobs(&cfg).len() as u64;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} missions, {per_sec}, {elapsed} elapsed, ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t0 = std::time::Instant::now();
    let results = fc::run(&cfg, &|| bar.inc(1)).map_err(|e| anyhow::anyhow!(e))?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();
    let rows = fc::rows(&results);
    let r = &cfg.ranges;
    println!(
        "Fault campaign: seed {}, {} draws per kind, recovery on{}; scenarios {}; onset {}-{} s, \
         offset {}-{} m, drift {}-{} m/s, delay {}-{} s, noise {}-{} m, intermittent off {}-{} s \
         on {}-{} s; success = landed within {} m of the goal, no collision",
        cfg.seed,
        cfg.runs,
        if cfg.no_recovery_too { " and off" } else { "" },
        cfg.scenarios
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        r.onset_s.0,
        r.onset_s.1,
        r.offset_m.0,
        r.offset_m.1,
        r.drift_m_s.0,
        r.drift_m_s.1,
        r.delay_s.0,
        r.delay_s.1,
        r.noise_m.0,
        r.noise_m.1,
        r.intermittent_off_s.0,
        r.intermittent_off_s.1,
        r.intermittent_on_s.0,
        r.intermittent_on_s.1,
        cfg.goal_radius_m
    );
    println!(
        "{} missions in {:.1} s on {} threads: {:.1} missions/s\n",
        results.len(),
        wall_s,
        rayon::current_num_threads(),
        results.len() as f64 / wall_s.max(1e-9)
    );
    print!("{}", fc::markdown(&rows));
    for recovery in [true, false] {
        let runs: Vec<_> = results
            .iter()
            .filter(|x| x.spec.recovery == recovery)
            .collect();
        let home = runs.iter().filter(|x| x.report.reached_goal).count();
        let hits = runs.iter().filter(|x| x.collision()).count();
        // Clustered by run: a run's kinds share their seed and their beginning.
        let mut by_run: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
        for x in &runs {
            let c = by_run.entry(x.spec.run).or_default();
            c.0 += usize::from(x.report.reached_goal);
            c.1 += 1;
        }
        let clusters: Vec<(usize, usize)> = by_run.into_values().collect();
        if let Some((lo, hi, deff)) = fc::clustered_wilson_interval(&clusters, 1.96) {
            println!(
                "\nAll kinds, recovery {}: {home}/{} home ({:.2} %, 95 % Wilson interval {:.2}-{:.2} %; runs as clusters, design effect {:.2}), {hits} collisions",
                if recovery { "on" } else { "off" },
                runs.len(),
                100.0 * home as f64 / runs.len() as f64,
                100.0 * lo,
                100.0 * hi,
                deff
            );
        }
    }
    // One count per draw: the run without recovery saw the same fault up to the alarm.
    let big: Vec<f64> = results
        .iter()
        .filter(|x| x.spec.recovery)
        .filter(|x| x.spec.kind == FaultKind::Offset && x.spec.magnitude >= 20.0 && x.detected())
        .filter_map(|x| x.report.detection_delay_s)
        .collect();
    let n_big = results
        .iter()
        .filter(|x| x.spec.recovery)
        .filter(|x| x.spec.kind == FaultKind::Offset && x.spec.magnitude >= 20.0)
        .count();
    if n_big > 0 {
        println!(
            "\nOffsets of 20 m or more: {}/{} detected, median delay {} s (target <= 0.5 s)",
            big.len(),
            n_big,
            fc::median(&big)
                .map(|d| format!("{d:.2}"))
                .unwrap_or_else(|| "-".into())
        );
    }
    println!(
        "Detection delay: first alarm minus onset, over the runs whose alarm came at or after \
         the onset; nav RMSE: the companion's horizontal estimate against the truth from \
         detection on. Fly one run of the built-in scenario again: rcaapf fly --scenario \
         mission_plans/no_fault.toml --seed SIM_SEED --fault FAULT (CSV columns)."
    );
    if let Some(csv) = &args.csv {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(csv)
                .with_context(|| format!("{}: cannot create", csv.display()))?,
        );
        writeln!(f, "{}", fc::CSV_HEADER)?;
        for x in &results {
            let name = &cfg.scenarios[x.spec.scenario].0;
            writeln!(f, "{}", fc::csv_row(x, name))?;
        }
        f.flush()
            .with_context(|| format!("{}: cannot write", csv.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
