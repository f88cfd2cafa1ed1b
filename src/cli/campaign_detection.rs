//! `rcaapf campaign detection`: the detection sweep ([`crate::campaign::detection`]) as a
//! Markdown table on stdout, with `--svg FILE` (one chart per kind, stacked) and `--json FILE`
//! (every flown draw, one JSON object per line).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::campaign::detection::{self as det, DetectionSweepConfig, SweepKind, SWEEP_KINDS};

/// The shipped fault-free scenarios the false-alarm rate is measured on by default: calm,
/// windy and gusty, the paper's Fig. 12 mission, a vehicle whose stated drag is 20 % off.
pub const FAULT_FREE: [&str; 4] = [
    "mission_plans/no_fault.toml",
    "mission_plans/windy_no_fault.toml",
    "mission_plans/fig12_no_fault.toml",
    "mission_plans/mistuned_drag_no_fault.toml",
];

/// Arguments of `rcaapf campaign detection`.
#[derive(clap::Args, Debug)]
pub struct DetectionArgs {
    /// Draws per (kind, size): each on its own simulation seed, onset and direction.
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Kinds, comma-separated (offset, drift, ramp, freeze, delay; default all), each over its
    /// default sizes: offset 1-50 m, drift 0.05-2 m/s, ramp 0.005-0.2 m/s^2 (up to 2 m/s),
    /// freeze, delay 1-10 s.
    #[arg(long, value_delimiter = ',')]
    pub kinds: Vec<String>,
    /// The scenario the faults are flown in (its own faults removed). Default: the built-in
    /// default scenario.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Onsets are drawn uniformly in LO,HI seconds.
    #[arg(long, default_value = "40,100", value_name = "LO,HI")]
    pub onset: String,
    /// Fault-free scenarios of the false-alarm rate (repeatable). Default: the four shipped
    /// ones (mission_plans/no_fault, windy_no_fault, fig12_no_fault, mistuned_drag_no_fault).
    #[arg(long = "fault-free", value_name = "FILE")]
    pub fault_free: Vec<PathBuf>,
    /// Fault-free flights per fault-free scenario (0: none).
    #[arg(long, default_value_t = 5)]
    pub fault_free_runs: usize,
    /// Companion settings (TOML, as `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
    /// Write the figure (delay against size per kind, the CUSUM bound beside it) here.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Write every flown draw here, one JSON object per line.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub link: crate::cli::fly::LinkArgs,
}

fn onset_range(text: &str) -> anyhow::Result<(f64, f64)> {
    let bad = || {
        anyhow::anyhow!(
            "--onset {text:?}: expected LO,HI seconds with 10 <= LO <= HI <= 1000 (the fault must \
             strike in flight)"
        )
    };
    let (a, b) = text.split_once(',').ok_or_else(bad)?;
    let lo: f64 = a.trim().parse().map_err(|_| bad())?;
    let hi: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(lo.is_finite()
        && hi.is_finite()
        && (10.0..=1000.0).contains(&lo)
        && lo <= hi
        && hi <= 1000.0)
    {
        return Err(bad());
    }
    Ok((lo, hi))
}

/// Runs the sweep and prints its table.
pub fn run(args: DetectionArgs) -> anyhow::Result<ExitCode> {
    if args.runs == 0 || args.runs > 10_000 {
        anyhow::bail!("--runs {}: must be in 1..=10000", args.runs);
    }
    if args.fault_free_runs > 10_000 {
        anyhow::bail!(
            "--fault-free-runs {}: must be in 0..=10000",
            args.fault_free_runs
        );
    }
    let kinds: Vec<SweepKind> = if args.kinds.is_empty() {
        SWEEP_KINDS.to_vec()
    } else {
        args.kinds
            .iter()
            .map(|k| {
                SWEEP_KINDS
                    .into_iter()
                    .find(|s| s.name() == k.trim())
                    .with_context(|| {
                        format!(
                            "--kinds: unknown kind {k:?} (one of {})",
                            SWEEP_KINDS.map(SweepKind::name).join(", ")
                        )
                    })
            })
            .collect::<anyhow::Result<_>>()?
    };
    let companion = match &args.companion_config {
        Some(p) => crate::companion::config::load(p)?,
        None => crate::companion::CompanionConfig::default(),
    };
    let (_, scenario) = crate::scenario::load(args.scenario.as_deref())?;
    let files: Vec<PathBuf> = if args.fault_free.is_empty() {
        FAULT_FREE.iter().map(PathBuf::from).collect()
    } else {
        args.fault_free.clone()
    };
    let fault_free = if args.fault_free_runs == 0 {
        Vec::new()
    } else {
        files
            .iter()
            .map(|f| crate::scenario::load(Some(f)).map_err(anyhow::Error::from))
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    let cfg = DetectionSweepConfig {
        runs: args.runs,
        seed: args.seed,
        grid: kinds.iter().map(|k| (*k, k.default_sizes())).collect(),
        scenario,
        onset_s: onset_range(&args.onset)?,
        fault_free,
        fault_free_runs: args.fault_free_runs,
        companion,
        link: args.link.impairment()?,
    };
    let (runs, free) = det::run(&cfg)?;
    let rows = det::rows(&cfg, &runs);
    let link = if cfg.link.is_none() {
        String::new()
    } else {
        let l = &cfg.link;
        format!(
            "; link loss {} dup {} reorder {} delay {} s",
            l.loss, l.duplicate, l.reorder, l.delay_s
        )
    };
    println!(
        "Detection sweep: seed {}, {} draws per size, onset {}-{} s, horizontal faults in a \
         direction drawn per draw, ramps up to {} m/s{link}\n",
        cfg.seed,
        cfg.runs,
        cfg.onset_s.0,
        cfg.onset_s.1,
        det::RAMP_MAX_SPEED_M_S
    );
    print!("{}", det::markdown(&rows, &free));
    if let Some(path) = &args.svg {
        let parts = det::charts(&rows)
            .iter()
            .map(crate::report::plot::line_chart_svg)
            .collect::<Result<Vec<_>, _>>()?;
        std::fs::write(path, det::stack_svgs(&parts))
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    if let Some(path) = &args.json {
        let mut f = crate::cli::json_lines::JsonLines::create(path)?;
        for r in &runs {
            f.push(r)?;
        }
        for r in &free {
            f.push(r)?;
        }
        f.finish()?;
    }
    Ok(ExitCode::SUCCESS)
}
