//! `rcaapf`: one binary, one subcommand per job. See README.md.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// mimalloc instead of the system allocator: the results do not depend on it, the time does
/// (`rcaapf bench campaign`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(
    name = "rcaapf",
    version,
    about = "RCA-APF: path planning for UAVs under GPS permanent faults"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    #[cfg(feature = "sim")]
    /// The main job: SITL, companion and a scripted ground station in one process.
    Fly(rcaapf::cli::fly::FlyArgs),
    #[cfg(feature = "sim")]
    /// Run the quadcopter SITL (headless with --headless).
    Sim(rcaapf::cli::sim::SimArgs),
    /// The companion as a process: MAVLink to the autopilot's onboard link over UDP; events as
    /// JSON lines on stdout; runs until killed.
    Companion(rcaapf::cli::companion::CompanionArgs),
    /// Offline RSS localization of the epochs in a JSON file (JSON on stdout).
    Localize(rcaapf::cli::localize::LocalizeArgs),
    #[cfg(feature = "sim")]
    /// GPS fault detection over a flight log (alarms as JSON lines on stdout).
    Detect(rcaapf::cli::detect::DetectArgs),
    /// Plan a path in a world JSON file with the paper's APF or the robust planner (JSON out).
    Plan(rcaapf::cli::plan::PlanArgs),
    #[cfg(feature = "sim")]
    /// Re-run the benches and campaigns at a size; write docs/results.md, its SVG figures
    /// and the README's results block.
    Report(rcaapf::cli::report::ReportArgs),
    /// Monte Carlo campaigns (`table1`: the paper's Table 1).
    Campaign {
        #[command(subcommand)]
        which: rcaapf::cli::campaign::CampaignCommand,
    },
    /// Benchmarks; each prints its figures beside a baseline measured in the same run.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Headless real-time factor of the SITL on the default scenario.
    #[cfg(feature = "sim")]
    Sim(rcaapf::cli::sim::BenchSimArgs),
    #[cfg(feature = "sim")]
    /// Where a full in-process mission's time goes: SITL, MAVLink path, companion (layers
    /// timed in the same run), and the frame CRC against mavlink_core's.
    Fly(rcaapf::cli::bench_fly::BenchFlyArgs),
    /// RMSE / CRLB of the RSS estimators over shadowing, GBS count and geometry.
    Localize(rcaapf::cli::localize::BenchLocalizeArgs),
    #[cfg(feature = "sim")]
    /// Detection delay per GPS fault kind and false alarms per hour on the SITL's sensor models.
    Detect(rcaapf::cli::detect::BenchDetectArgs),
    /// Compute time of the robust planner against the paper's APF and the exact search.
    Plan(rcaapf::cli::plan::BenchPlanArgs),
    #[cfg(feature = "sim")]
    /// Real-time factor while serving MAVLink unpaced; 100-item mission upload time.
    Mavlink(rcaapf::cli::bench_mavlink::BenchMavlinkArgs),
    #[cfg(feature = "sim")]
    /// The fault campaign's forked groups against the same missions flown from the start
    /// (one core each way), and that both give the same reports.
    Campaign(rcaapf::cli::bench_campaign::BenchCampaignArgs),
}

/// Diagnostics go to stderr through `tracing`, filtered by `RUST_LOG` (default `info`; e.g.
/// `RUST_LOG=warn` silences the progress lines, `RUST_LOG=rcaapf=debug` shows more). Results
/// and events stay on stdout.
fn init_diagnostics() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .init();
}

fn main() -> ExitCode {
    init_diagnostics();
    let cli = Cli::parse();
    let result = match cli.command {
        // With no subcommand: `rcaapf fly` on the built-in default scenario.
        #[cfg(feature = "sim")]
        None => rcaapf::cli::fly::run(rcaapf::cli::fly::FlyArgs::default()),
        // The companion-only build has no simulator to fly: show the commands it has.
        #[cfg(not(feature = "sim"))]
        None => {
            use clap::CommandFactory as _;
            let _ = Cli::command().print_help();
            Ok(ExitCode::from(2))
        }
        #[cfg(feature = "sim")]
        Some(Command::Fly(args)) => rcaapf::cli::fly::run(args),
        #[cfg(feature = "sim")]
        Some(Command::Sim(args)) => rcaapf::cli::sim::run(args),
        Some(Command::Companion(args)) => rcaapf::cli::companion::run(args),
        Some(Command::Localize(args)) => rcaapf::cli::localize::run(args),
        #[cfg(feature = "sim")]
        Some(Command::Detect(args)) => rcaapf::cli::detect::run(args),
        Some(Command::Plan(args)) => rcaapf::cli::plan::run(args),
        #[cfg(feature = "sim")]
        Some(Command::Report(args)) => rcaapf::cli::report::run(args),
        Some(Command::Campaign { which }) => rcaapf::cli::campaign::run(which),
        Some(Command::Bench { which }) => match which {
            #[cfg(feature = "sim")]
            BenchCommand::Sim(args) => rcaapf::cli::sim::bench(args),
            #[cfg(feature = "sim")]
            BenchCommand::Fly(args) => rcaapf::cli::bench_fly::run(args),
            BenchCommand::Localize(args) => rcaapf::cli::localize::bench(args),
            #[cfg(feature = "sim")]
            BenchCommand::Detect(args) => rcaapf::cli::detect::bench(args),
            BenchCommand::Plan(args) => rcaapf::cli::plan::bench(args),
            #[cfg(feature = "sim")]
            BenchCommand::Mavlink(args) => rcaapf::cli::bench_mavlink::run(args),
            #[cfg(feature = "sim")]
            BenchCommand::Campaign(args) => rcaapf::cli::bench_campaign::run(args),
        },
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
