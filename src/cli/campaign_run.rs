//! What the campaign commands share: the shard of a flag or the environment, the output store
//! and manifest of `--csv`, the progress bar, and the fault campaign's draws and flight
//! (`campaign faults` and `campaign sweep`).

use std::collections::HashSet;
use std::path::PathBuf;

#[cfg(feature = "sim")]
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

#[cfg(feature = "sim")]
use crate::campaign::records::FaultOutcome;
use crate::campaign::shard::{self, Manifest, Outputs, Shard, Store, Stored};
#[cfg(feature = "sim")]
use crate::campaign::summary;

/// The shard of `--shard` or of the environment; with one, `--csv` is needed.
pub(crate) fn shard_of(flag: Option<&str>, has_csv: bool) -> anyhow::Result<Option<Shard>> {
    let shard = shard::resolve(flag, &|v| std::env::var(v).ok())?;
    if let Some(s) = shard {
        anyhow::ensure!(
            has_csv,
            "--shard {s} (or {} / {}): needs --csv DIR, the directory its files go to",
            shard::SLURM_INDEX,
            shard::K8S_INDEX
        );
    }
    Ok(shard)
}

/// The manifest of a run starting now.
pub(crate) fn new_manifest(
    campaign: &str,
    seed: u64,
    shard: Option<Shard>,
    settings: serde_json::Value,
    jobs_total: usize,
    jobs: usize,
    csv: &Option<PathBuf>,
) -> Manifest {
    let csv_file = csv
        .as_ref()
        .map(|p| Outputs::new(p, campaign, shard).csv)
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    Manifest {
        campaign: campaign.to_string(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        seed,
        shard,
        settings,
        jobs_total,
        jobs,
        complete: false,
        wall_s: 0.0,
        csv_file,
    }
}

/// The output store of `--csv`, with the jobs it already holds (none without `--csv`).
#[allow(clippy::type_complexity)]
pub(crate) fn open_store<T: serde::Serialize + serde::de::DeserializeOwned>(
    csv: &Option<PathBuf>,
    campaign: &str,
    shard: Option<Shard>,
    header: &str,
    manifest: Manifest,
    owned: &[usize],
) -> anyhow::Result<(Option<Store>, Vec<Stored<T>>)> {
    let Some(path) = csv else {
        return Ok((None, Vec::new()));
    };
    let owned: HashSet<usize> = owned.iter().copied().collect();
    let (store, kept) = Store::open(
        Outputs::new(path, campaign, shard),
        header,
        manifest,
        &owned,
    )?;
    Ok((Some(store), kept))
}

pub(crate) fn progress_bar(quiet: bool, total: usize, template: &str) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// A short digest of `v`'s `Debug` form (FNV-1a, 64 bits): settings too long for a manifest.
#[cfg(feature = "sim")]
pub(crate) fn digest(v: &dyn std::fmt::Debug) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in format!("{v:?}").bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}
/// What defines a fault campaign's draws and missions (`campaign faults` and `campaign sweep`).
#[cfg(feature = "sim")]
#[derive(clap::Args, Debug)]
pub struct FaultDrawArgs {
    /// Draws per fault kind (each a full mission; doubled by --no-recovery-too). The default
    /// takes about 5 s in release on 2 cores (9 s with --no-recovery-too).
    #[arg(long, default_value_t = 40)]
    pub runs: usize,
    /// Campaign seed: draw `run` of kind `k` takes its fault (onset, magnitude) from ChaCha8
    /// seeded with it on stream `k << 32 | run`, and its simulation's seed from stream
    /// `1 << 63 | run`, shared by the kinds of that run (their missions share a beginning).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also fly every draw without recovery (detect and report only).
    #[arg(long)]
    pub no_recovery_too: bool,
    /// Fault kinds, comma-separated (default: all ten).
    #[arg(long, value_delimiter = ',')]
    pub kinds: Vec<String>,
    /// Scenario files to fly (their faults are replaced by the drawn one; run r flies scenario
    /// r mod count). Default: the built-in default scenario (mission_plans/default.toml).
    #[arg(long = "scenario")]
    pub scenarios: Vec<PathBuf>,
    /// Success: landed within this distance of the mission's goal with no collision (m).
    #[arg(long, default_value_t = 10.0, value_parser = super::flags::positive_up_to(1e6))]
    pub goal_radius: f64,
    #[command(flatten)]
    pub link: crate::cli::fly::LinkArgs,
}

/// The fault campaign of `args` with the companion settings `companion`.
///
/// # Errors
/// No runs, a bad goal radius, an unknown kind, an unreadable scenario.
#[cfg(feature = "sim")]
pub(crate) fn fault_config(
    args: &FaultDrawArgs,
    companion: crate::companion::CompanionConfig,
) -> anyhow::Result<crate::campaign::faults::FaultCampaignConfig> {
    use crate::campaign::faults::{self as fc, FaultCampaignConfig, FaultKind, FaultRanges};
    anyhow::ensure!(args.runs > 0, "--runs must be at least 1");
    anyhow::ensure!(
        args.goal_radius.is_finite() && args.goal_radius > 0.0,
        "--goal-radius must be a finite number > 0, got {}",
        args.goal_radius
    );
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
    Ok(FaultCampaignConfig {
        runs: args.runs,
        seed: args.seed,
        kinds,
        no_recovery_too: args.no_recovery_too,
        scenarios,
        ranges: FaultRanges::default(),
        goal_radius_m: args.goal_radius,
        companion,
        link: args.link.impairment()?,
    })
}

/// The manifest settings of the fault campaign `cfg` (what its draws and missions depend on).
#[cfg(feature = "sim")]
pub(crate) fn faults_settings(
    cfg: &crate::campaign::faults::FaultCampaignConfig,
    settings_line: &str,
) -> serde_json::Value {
    let mut v = serde_json::json!({
        "runs": cfg.runs,
        "kinds": cfg.kinds.iter().map(|k| k.name()).collect::<Vec<_>>(),
        "no_recovery_too": cfg.no_recovery_too,
        "scenarios": cfg.scenarios.iter().map(|(n, c)| format!("{n} {}", digest(c))).collect::<Vec<_>>(),
        "ranges": format!("{:?}", cfg.ranges),
        "goal_radius_m": format!("{:?}", cfg.goal_radius_m),
        "companion": digest(&cfg.companion),
        "settings_line": settings_line,
    });
    if !cfg.link.is_none() {
        v["link"] = serde_json::json!(cfg.link.describe());
    }
    v
}
/// What [`fly_faults`] returns.
#[cfg(feature = "sim")]
pub(crate) struct FaultsFlown {
    pub settings_line: String,
    /// Every mission of the output (the kept and the flown), in job order.
    pub outcomes: Vec<FaultOutcome>,
    /// Missions flown by this call, and its wall-clock seconds.
    pub flown: usize,
    pub wall_s: f64,
}

/// Flies the fault campaign `cfg` (shard `shard`), resuming and writing its `--csv` output
/// `csv` (a directory with a shard); `bar` grows by the missions to fly and counts them.
///
/// # Errors
/// An output of another campaign, unwritable files, a scenario the simulator refuses.
#[cfg(feature = "sim")]
pub(crate) fn fly_faults(
    cfg: &crate::campaign::faults::FaultCampaignConfig,
    shard: Option<Shard>,
    csv: &Option<PathBuf>,
    bar: &ProgressBar,
) -> anyhow::Result<FaultsFlown> {
    use crate::campaign::faults as fc;
    let specs = fc::jobs(cfg);
    let owned: Vec<usize> = (0..specs.len())
        .filter(|&i| shard.is_none_or(|s| s.owns(specs[i].run)))
        .collect();
    let settings_line = summary::faults_settings_line(cfg);
    let settings = faults_settings(cfg, &settings_line);
    let manifest = new_manifest(
        "faults",
        cfg.seed,
        shard,
        settings,
        specs.len(),
        owned.len(),
        csv,
    );
    let (store, mut all) =
        open_store::<FaultOutcome>(csv, "faults", shard, fc::CSV_HEADER, manifest, &owned)?;
    let done: HashSet<usize> = all.iter().map(|it| it.job).collect();
    let wanted: Vec<usize> = owned.into_iter().filter(|i| !done.contains(i)).collect();
    let n_flown = wanted.len();
    bar.inc_length(wanted.len() as u64);
    let stored = |i: usize, r: &fc::RunResult| Stored {
        job: i,
        lines: vec![fc::csv_row(r, &cfg.scenarios[r.spec.scenario].0)],
        data: FaultOutcome::from(r),
    };
    let t0 = std::time::Instant::now();
    let flown = fc::run_jobs(cfg, &specs, &wanted, &|group| {
        for (i, r) in group {
            bar.inc(1);
            if let Some(s) = &store {
                s.append(&stored(*i, r));
            }
        }
    })
    .map_err(|e| anyhow::anyhow!(e))?;
    let wall_s = t0.elapsed().as_secs_f64();
    all.extend(flown.iter().map(|(i, r)| stored(*i, r)));
    all.sort_by_key(|it| it.job);
    if let Some(s) = store {
        s.finish(&all, wall_s)?;
    }
    Ok(FaultsFlown {
        settings_line,
        outcomes: all.into_iter().map(|it| it.data).collect(),
        flown: n_flown,
        wall_s,
    })
}
