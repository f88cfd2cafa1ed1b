//! `rcaapf bench campaign`: what flying a run's draws as one forked group
//! ([`crate::campaign::faults::run`], `rcaapf campaign faults`) saves against flying every
//! mission from the start ([`crate::fly::fly`], the baseline), on the same draws in the same
//! run, on one core (a one-thread pool for both). It also checks that both give the same
//! reports, bit for bit.

use std::process::ExitCode;
use std::time::Instant;

use crate::campaign::faults::{self, FaultCampaignConfig, FaultRanges, KINDS};
use crate::companion::CompanionConfig;
use crate::fly::fly;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchCampaignArgs {
    /// Runs (groups of one draw per fault kind) to fly each way.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Campaign seed of the draws (as `rcaapf campaign faults --seed`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenario (default: the built-in one; its own faults are replaced by the draws).
    #[arg(long)]
    pub scenario: Option<std::path::PathBuf>,
}

/// Runs the benchmark and prints it.
///
/// # Errors
/// A scenario that cannot be loaded or flown.
pub fn run(args: BenchCampaignArgs) -> anyhow::Result<ExitCode> {
    if args.runs == 0 {
        anyhow::bail!("--runs must be at least 1");
    }
    let scenario = crate::cli::sim::load_config(args.scenario.as_deref())?;
    let cfg = FaultCampaignConfig {
        runs: args.runs,
        seed: args.seed,
        kinds: KINDS.to_vec(),
        no_recovery_too: false,
        scenarios: vec![scenario],
        ranges: FaultRanges::default(),
        goal_radius_m: 10.0,
        companion: CompanionConfig::default(),
        link: Default::default(),
    };
    let specs = faults::jobs(&cfg);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let (alone, alone_s, sim_alone_s) = pool.install(|| -> anyhow::Result<_> {
        let t0 = Instant::now();
        let mut reports = Vec::new();
        let mut sim_s = 0.0;
        for s in &specs {
            let (_, mut sim, companion) = faults::run_settings(&cfg, s);
            sim.faults = vec![s.fault.clone()];
            let (r, _) =
                fly(sim, companion, cfg.goal_radius_m, 0.0, false).map_err(anyhow::Error::msg)?;
            sim_s += r.summary.sim_time_s;
            reports.push(r);
        }
        Ok((reports, t0.elapsed().as_secs_f64(), sim_s))
    })?;
    // The campaign itself, its groups flown one after the other on the one thread.
    let (results, forked_s) = pool.install(|| -> anyhow::Result<_> {
        let t0 = Instant::now();
        let results = faults::run(&cfg, &|| {}).map_err(anyhow::Error::msg)?;
        Ok((results, t0.elapsed().as_secs_f64()))
    })?;
    // Simulated seconds flown per run: the shared beginning to the last fork once, then each
    // copy from its fork (its onset, or the end of a flight that ended before it).
    let mut last_fork_s = vec![0.0f64; cfg.runs];
    let mut sim_forked_s = 0.0;
    for r in &results {
        let end_s = r.report.summary.sim_time_s;
        let fork_s = r.spec.fault.onset_s().min(end_s);
        last_fork_s[r.spec.run] = last_fork_s[r.spec.run].max(fork_s);
        sim_forked_s += end_s - fork_s;
    }
    sim_forked_s += last_fork_s.iter().sum::<f64>();
    let bits = |r: &crate::fly::FlyReport| serde_json::to_string(r).unwrap_or_default();
    let same = alone.len() == results.len()
        && alone
            .iter()
            .zip(&results)
            .all(|(a, f)| bits(a) == bits(&f.report));
    let n = specs.len() as f64;
    println!(
        "{} missions ({} runs x {} kinds, seed {}), one core each way:",
        specs.len(),
        cfg.runs,
        KINDS.len(),
        cfg.seed
    );
    println!(
        "  from the start (baseline)  {:>8.3} s  {:>6.1} missions/s  {:>8.1} simulated s",
        alone_s,
        n / alone_s.max(1e-9),
        sim_alone_s
    );
    println!(
        "  forked groups              {:>8.3} s  {:>6.1} missions/s  {:>8.1} simulated s",
        forked_s,
        n / forked_s.max(1e-9),
        sim_forked_s
    );
    println!(
        "  forked / baseline: time {:.3}, simulated seconds {:.3}",
        forked_s / alone_s.max(1e-9),
        sim_forked_s / sim_alone_s.max(1e-9)
    );
    println!("  same reports bit for bit: {same}");
    Ok(if same {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
