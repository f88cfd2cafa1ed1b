//! `rcaapf campaign nees`: the consistency of each estimator ([`crate::campaign::nees`]) as a
//! Markdown table on stdout, with `--json FILE` (one row per estimator, one JSON object per
//! line).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::campaign::nees::{self, NeesConfig};

/// Arguments of `rcaapf campaign nees`.
#[derive(clap::Args, Debug)]
pub struct NeesArgs {
    /// Flights per scenario, each on its own simulation seed: this many fault-free, and as
    /// many with a GPS dropout at `--dropout-onset`.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub runs: u32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenarios (repeatable; their own faults removed). Default: the four shipped fault-free
    /// ones (mission_plans/no_fault, windy_no_fault, fig12_no_fault, mistuned_drag_no_fault).
    #[arg(long = "scenario", value_name = "FILE")]
    pub scenarios: Vec<PathBuf>,
    /// Onset of the GPS dropout of the GPS-free flights, s, in [10, 1000].
    #[arg(long, default_value_t = 40.0, value_parser = onset)]
    pub dropout_onset: f64,
    /// Companion settings (TOML, as `rcaapf companion --config`).
    #[arg(long)]
    pub companion_config: Option<PathBuf>,
    /// Write the rows here, one JSON object per line.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the figure (the GPS-free filter's RMS error and claimed sigma against the time
    /// since the GPS loss, per scenario) here, SVG.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Write every sample here (estimator, scenario, run, time index, NEES, error, sigma), one
    /// JSON object per line.
    #[arg(long, value_name = "FILE")]
    pub samples: Option<PathBuf>,
}

fn onset(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if v.is_finite() && (10.0..=1000.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{v}: must be in [10, 1000] s (the dropout must strike in flight)"
        ))
    }
}

/// Flies the campaign and prints its table.
pub fn run(args: NeesArgs) -> anyhow::Result<ExitCode> {
    let companion = match &args.companion_config {
        Some(p) => crate::companion::config::load(p)?,
        None => crate::companion::CompanionConfig::default(),
    };
    let files: Vec<PathBuf> = if args.scenarios.is_empty() {
        crate::cli::campaign_detection::FAULT_FREE
            .iter()
            .map(PathBuf::from)
            .collect()
    } else {
        args.scenarios.clone()
    };
    let scenarios = files
        .iter()
        .map(|f| crate::scenario::load(Some(f)).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let cfg = NeesConfig {
        runs: args.runs as usize,
        seed: args.seed,
        scenarios,
        dropout_onset_s: args.dropout_onset,
        interval_s: 1.0,
        companion,
    };
    let samples = nees::run(&cfg)?;
    let rows = nees::rows(&samples);
    println!(
        "Estimator consistency: seed {}, {} fault-free flights and {} with a GPS dropout at {} s \
         per scenario ({}), sampled each second in flight\n",
        cfg.seed,
        cfg.runs,
        cfg.runs,
        cfg.dropout_onset_s,
        cfg.scenarios
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    print!("{}", nees::markdown(&rows));
    let by_time = nees::gps_free_by_time(&samples);
    if !by_time.is_empty() {
        println!("\nrecovery_gps_free by the time since the GPS loss:\n");
        print!("{}", nees::markdown_by_time(&by_time));
    }
    if cfg.scenarios.len() > 1 {
        for (i, (name, _)) in cfg.scenarios.iter().enumerate() {
            println!("\n{name}:\n");
            print!("{}", nees::markdown(&nees::rows_of(&samples, Some(i))));
        }
    }
    if let Some(path) = &args.svg {
        let names: Vec<String> = cfg.scenarios.iter().map(|(n, _)| n.clone()).collect();
        let svg = crate::report::plot::line_chart_svg(&nees::gps_free_chart(&samples, &names))?;
        std::fs::write(path, svg).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    if let Some(path) = &args.json {
        crate::cli::json_lines::write(path, &rows)?;
    }
    if let Some(path) = &args.samples {
        crate::cli::json_lines::write(path, &samples)?;
    }
    Ok(ExitCode::SUCCESS)
}
