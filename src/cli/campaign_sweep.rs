//! `rcaapf campaign sweep`: the fault campaign at every point of a grid of companion settings
//! ([`crate::campaign::sweep`]), each point on the same draws. With `--csv DIR` each point is a
//! fault campaign's output of its own under `DIR/point-<i>/` (resumable, shardable and
//! mergeable as one: [`crate::campaign::shard`]), its settings in `DIR/point-<i>/companion.toml`;
//! the grid is in `DIR/sweep.json`, the table in `DIR/sweep.csv`, the figure in `DIR/sweep.svg`.
//! `--merge DIR` (or `rcaapf campaign merge DIR`) joins the shards of every point.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rayon::prelude::*;

use crate::campaign::faults as fc;
use crate::campaign::records::FaultOutcome;
use crate::campaign::shard;
use crate::campaign::sweep::{self, SweepRow};
use crate::campaign::{merge as cm, summary};
use crate::cli::campaign_run::{fault_config, fly_faults, progress_bar, shard_of, FaultDrawArgs};

const SHARD_HELP: &str = "Fly shard K of N (0-based, 0 <= K < N) of every point: the jobs are \
all (point, draw) pairs, and the shard takes those whose draw (the run) has run mod N = K. \
Needs --csv DIR: point i's shard writes DIR/point-i/faults-shard-K-of-N.csv, .manifest.json and \
.rows.jsonl; `rcaapf campaign sweep --merge DIR` joins them. Without --shard, K and N come from \
SLURM_ARRAY_TASK_ID / RCAAPF_SHARD_COUNT / SLURM_ARRAY_TASK_COUNT or JOB_COMPLETION_INDEX / \
RCAAPF_SHARD_COUNT, as for `campaign faults`.";

/// Arguments of `rcaapf campaign sweep`.
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// A swept companion setting: a dotted key of the companion's settings file (as in its
    /// TOML: `inflation_sigma`, `recovery_nav.rss_gate_sd`, ...; docs/companion.md) and its
    /// values, TOML values separated by commas. Repeatable: the points are the cartesian
    /// product. Each value is checked by the settings file's own parser.
    #[arg(long = "set", value_name = "KEY=V1,V2,...")]
    pub set: Vec<String>,
    #[command(flatten)]
    pub draws: FaultDrawArgs,
    /// Base companion settings (TOML; the keys of `rcaapf companion --config`); the points'
    /// values are written over it. Default: the companion's defaults.
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
    /// Write the sweep into this directory: sweep.json (the grid), point-<i>/ (each point's
    /// fault campaign output and companion.toml; a run that finds them resumes each point),
    /// sweep.csv (one row per point) and sweep.svg.
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
    #[arg(long, value_name = "K/N", help = SHARD_HELP)]
    pub shard: Option<String>,
    /// Also write the figure (success and false alarms per point) to this file.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Join the shards of the sweep in DIR (every point's), write DIR/sweep.csv,
    /// DIR/sweep.svg and each DIR/point-<i>/faults.csv, and print the table.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["set", "csv", "shard", "companion_config"])]
    pub merge: Option<PathBuf>,
}

/// The grid's file in a sweep's directory.
const GRID_FILE: &str = "sweep.json";

/// Whether `dir` holds a sweep (its `sweep.json`).
pub fn is_sweep(dir: &Path) -> bool {
    dir.join(GRID_FILE).is_file()
}

fn point_dir(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("point-{i}"))
}

/// What `sweep.json` holds: enough to join the shards and label the table.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct GridFile {
    version: String,
    keys: Vec<String>,
    /// Each point's values (as given), in point order.
    points: Vec<Vec<String>>,
    /// The fault campaign's settings line (the same at every point).
    settings_line: String,
    /// Each point's companion settings file.
    settings: Vec<String>,
}

/// Writes `text` to `path` through a file of this process beside it (shards of one sweep
/// write the same files at once).
fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))
}

/// Dispatches `rcaapf campaign sweep`.
///
/// # Errors
/// A bad `--set` (naming the flag, the key and the allowed range), an unreadable base file,
/// the fault campaign's errors, a directory that holds another sweep, unwritable outputs.
pub fn run(args: SweepArgs) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &args.merge {
        return merge_to(dir, args.svg.as_deref());
    }
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; missions per second are only meaningful with --release");
    }
    let base = match &args.companion_config {
        Some(p) => {
            crate::companion::config::load(p)?;
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read", p.display()))?;
            toml::from_str::<toml::Table>(&text)
                .with_context(|| format!("{}: not a TOML table", p.display()))?
        }
        None => toml::Table::new(),
    };
    let axes = args
        .set
        .iter()
        .map(|a| sweep::parse_set(a))
        .collect::<Result<Vec<_>, _>>()?;
    let points = sweep::grid(&base, &axes)?;
    let keys: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    let cfg0 = fault_config(&args.draws, crate::companion::CompanionConfig::default())?;
    let shard = shard_of(args.shard.as_deref(), args.csv.is_some())?;
    let grid = GridFile {
        version: env!("CARGO_PKG_VERSION").to_string(),
        keys: keys.clone(),
        points: points.iter().map(|p| p.values.clone()).collect(),
        settings_line: summary::faults_settings_line(&cfg0),
        settings: points.iter().map(|p| p.toml.clone()).collect(),
    };
    if let Some(dir) = &args.csv {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
        let path = dir.join(GRID_FILE);
        if path.exists() {
            let old = read_grid(&path)?;
            anyhow::ensure!(
                old == grid,
                "{}: holds another sweep (keys, values, version or campaign settings differ); \
                 remove the directory's files or choose another --csv",
                path.display()
            );
        } else {
            write_file(&path, &(serde_json::to_string_pretty(&grid)? + "\n"))?;
        }
        for p in &points {
            let d = point_dir(dir, p.index);
            std::fs::create_dir_all(&d)
                .with_context(|| format!("{}: cannot create the directory", d.display()))?;
            write_file(&d.join("companion.toml"), &p.toml)?;
        }
    }
    let bar = progress_bar(
        args.quiet,
        0,
        "{bar:40} {pos}/{len} missions, {per_sec}, {elapsed} elapsed, ETA {eta}",
    );
    let t0 = std::time::Instant::now();
    let flown = points
        .par_iter()
        .map(|p| {
            let cfg = fc::FaultCampaignConfig {
                companion: p.companion.clone(),
                ..cfg0.clone()
            };
            let csv = args.csv.as_ref().map(|dir| match shard {
                Some(_) => point_dir(dir, p.index),
                None => point_dir(dir, p.index).join("faults.csv"),
            });
            fly_faults(&cfg, shard, &csv, &bar)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();
    let missions: Vec<Vec<FaultOutcome>> = flown.iter().map(|f| f.outcomes.clone()).collect();
    let n_flown = flown.iter().map(|f| f.flown).sum();
    let rows = table_rows(&grid, &missions);
    let whole = shard.is_none_or(|s| s.count == 1);
    if let (Some(dir), true) = (&args.csv, whole) {
        write_outputs(dir, &grid, &rows)?;
    }
    if let Some(path) = &args.svg {
        write_svg(path, &grid, &rows)?;
    }
    let mut text = sweep_text(&grid, &rows, n_flown, wall_s);
    if let (Some(s), false, Some(dir)) = (shard, whole, &args.csv) {
        let _ = writeln!(
            text,
            "Shard {s} of the sweep: the table is this shard's missions; `rcaapf campaign sweep \
             --merge {}` joins the shards into sweep.csv and sweep.svg.",
            dir.display()
        );
    }
    print!("{text}");
    Ok(ExitCode::SUCCESS)
}

fn read_grid(path: &Path) -> anyhow::Result<GridFile> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a sweep's grid", path.display()))
}

fn table_rows(grid: &GridFile, missions: &[Vec<FaultOutcome>]) -> Vec<SweepRow> {
    missions
        .iter()
        .enumerate()
        .flat_map(|(i, m)| sweep::rows(i, &grid.points[i], m))
        .collect()
}

fn write_svg(path: &Path, grid: &GridFile, rows: &[SweepRow]) -> anyhow::Result<()> {
    let svg = crate::report::plot::line_chart_svg(&sweep::chart(&grid.keys, &grid.points, rows))?;
    std::fs::write(path, svg).with_context(|| format!("{}: cannot write", path.display()))
}

/// `DIR/sweep.csv` and `DIR/sweep.svg`.
fn write_outputs(dir: &Path, grid: &GridFile, rows: &[SweepRow]) -> anyhow::Result<()> {
    let csv = dir.join("sweep.csv");
    std::fs::write(&csv, sweep::csv(&grid.keys, rows))
        .with_context(|| format!("{}: cannot write", csv.display()))?;
    write_svg(&dir.join("sweep.svg"), grid, rows)
}

/// What the sweep prints: the grid, the campaign's settings, the wall-clock line, the table
/// and the column notes.
fn sweep_text(grid: &GridFile, rows: &[SweepRow], flown: usize, wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Sweep over {} ({} points), each point: {}",
        grid.keys.join(", "),
        grid.points.len(),
        grid.settings_line
    );
    let _ = writeln!(
        s,
        "{} missions in {:.1} s on {} threads: {:.1} missions/s\n",
        flown,
        wall_s,
        rayon::current_num_threads(),
        flown as f64 / wall_s.max(1e-9)
    );
    s.push_str(&sweep::markdown(&grid.keys, rows));
    let _ = writeln!(
        s,
        "\nSuccess: landed within the goal radius with no collision (95 % Wilson interval, the \
         runs as clusters); detected: first alarm at or after the onset; delay: its median; \
         false alarms: first alarm before the onset (every draw has a fault)."
    );
    s
}

/// Joins the shards of the sweep in `dir`: writes each point's whole CSV
/// (`point-<i>/faults.csv`), `sweep.csv`, `sweep.svg` (and `svg`), prints the table.
///
/// # Errors
/// No grid file; a point whose shards are missing, unfinished or mismatched
/// ([`cm::MergeError`]); unwritable outputs. Nothing is written unless every point merges.
pub fn merge_to(dir: &Path, svg: Option<&Path>) -> anyhow::Result<ExitCode> {
    let grid = read_grid(&dir.join(GRID_FILE))?;
    let mut merged = Vec::new();
    let (mut missions, mut wall_s) = (0, 0.0);
    for i in 0..grid.points.len() {
        let paths = cm::manifests(&[point_dir(dir, i)])
            .with_context(|| format!("point {i} ({})", point_dir(dir, i).display()))?;
        let (m, all) = cm::merge::<FaultOutcome>(&paths, fc::CSV_HEADER, &|it| it.data.run)
            .with_context(|| format!("point {i} ({})", point_dir(dir, i).display()))?;
        anyhow::ensure!(
            m.settings.get("settings_line").and_then(|v| v.as_str())
                == Some(grid.settings_line.as_str()),
            "{}: a campaign of other settings than {}",
            paths[0].display(),
            dir.join(GRID_FILE).display()
        );
        missions += all.len();
        wall_s += m.wall_s;
        merged.push(all);
    }
    for (i, all) in merged.iter().enumerate() {
        let path = point_dir(dir, i).join("faults.csv");
        std::fs::write(&path, shard::csv_text(fc::CSV_HEADER, all))
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let outcomes: Vec<Vec<FaultOutcome>> = merged
        .into_iter()
        .map(|all| all.into_iter().map(|it| it.data).collect())
        .collect();
    let rows = table_rows(&grid, &outcomes);
    write_outputs(dir, &grid, &rows)?;
    if let Some(path) = svg {
        write_svg(path, &grid, &rows)?;
    }
    print!("{}", sweep_text(&grid, &rows, missions, wall_s));
    Ok(ExitCode::SUCCESS)
}
