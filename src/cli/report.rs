//! `rcaapf report`: re-runs the benches and campaigns at a stated size and writes
//! `docs/results.md`, its figures and the README's results block ([`crate::report::generate`]).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::report::{generate, ReportConfig, Size};

/// Arguments of `rcaapf report`.
#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// How much to run: tiny (seconds, for tests), small (a few minutes), full (the shipped
    /// page: Table 1 with 100 worlds per count as the paper, 200 fault draws per kind).
    #[arg(long, value_enum, default_value = "full")]
    pub size: Size,
    /// results.md and figures/ go here.
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// The README whose block between the results markers is rewritten.
    #[arg(long, default_value = "README.md")]
    pub readme: PathBuf,
    /// Leave the README alone.
    #[arg(long)]
    pub no_readme: bool,
    /// Seed of every campaign and flight.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where the scenario files are.
    #[arg(long, default_value = "mission_plans")]
    pub plans: PathBuf,
}

/// # Errors
/// Whatever [`generate`] reports (exit code 2).
pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    if cfg!(debug_assertions) {
        tracing::warn!("debug build; the page states times, measure them with --release");
    }
    let summary = generate(&ReportConfig {
        size: args.size,
        seed: args.seed,
        out_dir: args.out,
        readme: (!args.no_readme).then_some(args.readme),
        plans_dir: args.plans,
    })?;
    for (name, s) in &summary.section_s {
        println!("{name:<36} {s:>8.1} s");
    }
    println!("{:<36} {:>8.1} s", "total", summary.wall_s);
    for f in &summary.files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
