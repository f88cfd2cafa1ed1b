//! `rcaapf campaign table1`: the paper's Table 1 over generated worlds, on all cores, with a
//! progress bar; Markdown tables on stdout, optional per-world CSV and world files.
//! `rcaapf campaign faults`: full missions under drawn GPS faults ([`crate::campaign::faults`]).
//! Both fly whole or as shards, resume their `--csv` output ([`crate::campaign::shard`]);
//! `rcaapf campaign merge` joins shards ([`crate::campaign::merge`]).

use std::collections::HashSet;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::campaign::merge;
#[cfg(feature = "sim")]
use crate::campaign::records::FaultOutcome;
use crate::campaign::records::WorldRecord;
use crate::campaign::shard::{self, Stored};
use crate::campaign::summary;
use crate::campaign::table1::{self, PlannerChoice, Table1Config, Table1Params};
#[cfg(feature = "sim")]
use crate::cli::campaign_run::{fault_config, fly_faults, FaultDrawArgs};
use crate::cli::campaign_run::{new_manifest, open_store, progress_bar, shard_of};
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
    /// The fault campaign at every point of a grid of companion settings (`--set KEY=V1,V2,...`,
    /// repeatable: the cartesian product), each point on the same draws: success with its
    /// Wilson interval, collisions, detection, delay and false alarms per point, as a table,
    /// `--csv DIR/sweep.csv` and `DIR/sweep.svg`.
    #[cfg(feature = "sim")]
    Sweep(crate::cli::campaign_sweep::SweepArgs),
    /// The detection delay (median, 95th percentile) against the fault's size per kind
    /// (offset, drift, ramp, freeze, delay), with the CUSUM bound ln(ARL0)/KL and the fix's
    /// error at the alarm; and the false alarms per hour of fault-free flight.
    #[cfg(feature = "sim")]
    Detection(crate::cli::campaign_detection::DetectionArgs),
    /// Whether each estimator's claimed covariance is true: the normalised estimation error
    /// squared (NEES) of the GPS-aided filter, the recovery filter with and without GPS, and
    /// the RSS snapshot fix, against the truth over fault-free flights and GPS dropouts, with
    /// the share of times inside the 95 % chi-square band.
    #[cfg(feature = "sim")]
    Nees(crate::cli::campaign_nees::NeesArgs),
    /// Joins the outputs of a campaign's shards (`--shard K/N`) into the whole campaign's CSV
    /// rows, in order, and prints its summary. Every shard 0..N-1 must be there once, finished,
    /// of the same campaign, binary version, seed and settings; otherwise nothing is written.
    Merge(MergeArgs),
}

/// Shards, and where a shard comes from without `--shard`.
const SHARD_HELP: &str = "Fly shard K of N (0-based, 0 <= K < N): the draws whose index i has \
i mod N = K (faults: the run; table1: the world's row in the table, density by density). \
Needs --csv DIR: the shard writes CAMPAIGN-shard-K-of-N.csv, .manifest.json and .rows.jsonl \
there; `rcaapf campaign merge DIR` joins them. Without --shard, K is SLURM_ARRAY_TASK_ID (an \
array --array=0-(N-1)) and N is RCAAPF_SHARD_COUNT if set, else SLURM_ARRAY_TASK_COUNT; else K \
is JOB_COMPLETION_INDEX (a Kubernetes indexed Job) and N is RCAAPF_SHARD_COUNT. --shard 0/1 \
flies the whole campaign whatever the environment.";

/// Arguments of `rcaapf campaign merge`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// Shard outputs: directories (every *.manifest.json in them), manifests, or CSVs with their
    /// manifest beside them.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Write the joined CSV rows to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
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
    /// Write one CSV row per world and planner to this file (a directory with --shard). Beside
    /// it go FILE.manifest.json and FILE.rows.jsonl (every finished world, exact); a run that
    /// finds them, of the same campaign, flies only the worlds missing.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    #[arg(long, value_name = "K/N", help = SHARD_HELP)]
    pub shard: Option<String>,
    /// Write every generated world as a `rcaapf plan --world` file into this directory
    /// (`table1_n{obstacles}_r{run}.json`).
    #[arg(long)]
    pub write_worlds: Option<PathBuf>,
    /// Smallest obstacle radius of the generator (m); default 1.0.
    #[arg(long, value_parser = super::flags::number_in(0.0, 1e6))]
    pub radius_min_m: Option<f64>,
    /// Largest obstacle radius of the generator (m); default 2.0.
    #[arg(long, value_parser = super::flags::number_in(0.0, 1e6))]
    pub radius_max_m: Option<f64>,
    /// Margin for position uncertainty added to the 0.5 m vehicle radius (m); default 0.5.
    #[arg(long, value_parser = super::flags::number_in(0.0, 1e6))]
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
        #[cfg(feature = "sim")]
        CampaignCommand::Sweep(args) => crate::cli::campaign_sweep::run(args),
        #[cfg(feature = "sim")]
        CampaignCommand::Detection(args) => crate::cli::campaign_detection::run(args),
        #[cfg(feature = "sim")]
        CampaignCommand::Nees(args) => crate::cli::campaign_nees::run(args),
        CampaignCommand::Merge(args) => merge_cmd(args),
    }
}

fn merge_cmd(args: MergeArgs) -> anyhow::Result<ExitCode> {
    #[cfg(feature = "sim")]
    if let [dir] = args.inputs.as_slice() {
        if crate::cli::campaign_sweep::is_sweep(dir) {
            anyhow::ensure!(
                args.csv.is_none(),
                "{}: a sweep's outputs go to its directory (sweep.csv, point-*/faults.csv); --csv is for a campaign's",
                dir.display()
            );
            return crate::cli::campaign_sweep::merge_to(dir, None);
        }
    }
    let paths = merge::manifests(&args.inputs)?;
    let first = shard::read_manifest(&paths[0])?;
    let line = first
        .settings
        .get("settings_line")
        .and_then(|v| v.as_str())
        .unwrap_or_default()
        .to_string();
    let threads = rayon::current_num_threads();
    let (csv, text) = match first.campaign.as_str() {
        #[cfg(feature = "sim")]
        "faults" => {
            use crate::campaign::faults as fc;
            let (m, all) = merge::merge::<FaultOutcome>(&paths, fc::CSV_HEADER, &|it| it.data.run)?;
            let csv = shard::csv_text(fc::CSV_HEADER, &all);
            let outcomes: Vec<FaultOutcome> = all.into_iter().map(|it| it.data).collect();
            (
                csv,
                summary::faults_text(&line, &outcomes, outcomes.len(), m.wall_s, threads),
            )
        }
        "table1" => {
            let (m, all) = merge::merge::<WorldRecord>(&paths, table1::CSV_HEADER, &|it| it.job)?;
            let results = world_results(&all)?;
            let csv = shard::csv_text(table1::CSV_HEADER, &all);
            (
                csv,
                summary::table1_text(&line, &results, m.wall_s, threads),
            )
        }
        other => anyhow::bail!(
            "{}: campaign {other:?} cannot be merged by this build",
            paths[0].display()
        ),
    };
    if let Some(out) = &args.csv {
        std::fs::write(out, csv).with_context(|| format!("{}: cannot write", out.display()))?;
    }
    print!("{text}");
    Ok(ExitCode::SUCCESS)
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
    let shard = shard_of(args.shard.as_deref(), args.csv.is_some())?;
    let all_jobs = table1::jobs(&cfg);
    let owned: Vec<usize> = (0..all_jobs.len())
        .filter(|&i| shard.is_none_or(|s| s.owns(i)))
        .collect();
    if let Some(dir) = &args.write_worlds {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
        for &i in &owned {
            let (n, r) = all_jobs[i];
            let g = table1::generate(&cfg.params, cfg.seed, n, r)?;
            let path = dir.join(format!("table1_n{n}_r{r}.json"));
            let text = serde_json::to_string_pretty(&WorldFile::from_generated(&g))?;
            std::fs::write(&path, text + "\n")
                .with_context(|| format!("{}: cannot write", path.display()))?;
        }
    }
    let settings_line = summary::table1_settings_line(&cfg);
    let settings = serde_json::json!({
        "runs": cfg.runs,
        "planners": format!("{:?}", cfg.planners),
        "params": format!("{:?}", cfg.params),
        "settings_line": settings_line,
    });
    let manifest = new_manifest(
        "table1",
        cfg.seed,
        shard,
        settings,
        all_jobs.len(),
        owned.len(),
        &args.csv,
    );
    let (store, mut all) = open_store::<WorldRecord>(
        &args.csv,
        "table1",
        shard,
        table1::CSV_HEADER,
        manifest,
        &owned,
    )?;
    let done: HashSet<usize> = all.iter().map(|it| it.job).collect();
    let wanted: Vec<usize> = owned.into_iter().filter(|i| !done.contains(i)).collect();
    let bar = progress_bar(
        args.quiet,
        wanted.len(),
        "{bar:40} {pos}/{len} worlds, {elapsed} elapsed, ETA {eta}",
    );
    let stored = |i: usize, w: &table1::WorldResult| Stored {
        job: i,
        lines: table1::csv_lines(w),
        data: WorldRecord::from(w),
    };
    let t0 = std::time::Instant::now();
    let flown = table1::run_jobs(&cfg, &wanted, &|i, w| {
        bar.inc(1);
        if let Some(s) = &store {
            s.append(&stored(i, w));
        }
    })?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();
    all.extend(flown.iter().map(|(i, w)| stored(*i, w)));
    all.sort_by_key(|it| it.job);
    if let Some(s) = store {
        s.finish(&all, wall_s)?;
    }
    let results = world_results(&all)?;
    print!(
        "{}",
        summary::table1_text(
            &settings_line,
            &results,
            wall_s,
            rayon::current_num_threads()
        )
    );
    Ok(ExitCode::SUCCESS)
}

/// The stored worlds as results again.
fn world_results(all: &[Stored<WorldRecord>]) -> anyhow::Result<Vec<table1::WorldResult>> {
    all.iter()
        .map(|it| {
            it.data.to_result().with_context(|| {
                format!(
                    "job {}: a planner or outcome this build does not know",
                    it.job
                )
            })
        })
        .collect()
}

/// Arguments of `rcaapf campaign faults`.
#[cfg(feature = "sim")]
#[derive(clap::Args, Debug)]
pub struct FaultsArgs {
    #[command(flatten)]
    pub draws: FaultDrawArgs,
    /// Write one CSV row per run to this file (a directory with --shard). Beside it go
    /// FILE.manifest.json and FILE.rows.jsonl (every finished mission, exact); a run that finds
    /// them, of the same campaign, flies only the missions missing.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    #[arg(long, value_name = "K/N", help = SHARD_HELP)]
    pub shard: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Companion settings (TOML; the keys of `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
}

#[cfg(feature = "sim")]
fn faults_cmd(args: FaultsArgs) -> anyhow::Result<ExitCode> {
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; runs per second are only meaningful with --release");
    }
    let companion = match &args.companion_config {
        Some(p) => crate::companion::config::load(p)?,
        None => crate::companion::CompanionConfig::default(),
    };
    let cfg = fault_config(&args.draws, companion)?;
    let shard = shard_of(args.shard.as_deref(), args.csv.is_some())?;
    let bar = progress_bar(
        args.quiet,
        0,
        "{bar:40} {pos}/{len} missions, {per_sec}, {elapsed} elapsed, ETA {eta}",
    );
    let out = fly_faults(&cfg, shard, &args.csv, &bar)?;
    bar.finish_and_clear();
    print!(
        "{}",
        summary::faults_text(
            &out.settings_line,
            &out.outcomes,
            out.flown,
            out.wall_s,
            rayon::current_num_threads()
        )
    );
    Ok(ExitCode::SUCCESS)
}
