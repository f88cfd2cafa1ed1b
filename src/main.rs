//! `rcaapf`: one binary, one subcommand per job. See README.md.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "rcaapf", version, about = "RCA-APF: path planning for UAVs under GPS permanent faults")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the quadcopter SITL (headless with --headless).
    Sim(rcaapf::cli::sim::SimArgs),
    /// Offline RSS localization of the epochs in a JSON file (JSON on stdout).
    Localize(rcaapf::cli::localize::LocalizeArgs),
    /// Benchmarks; each prints its figures beside a baseline measured in the same run.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Headless real-time factor of the SITL on the default scenario.
    Sim(rcaapf::cli::sim::BenchSimArgs),
    /// RMSE / CRLB of the RSS estimators over shadowing, GBS count and geometry.
    Localize(rcaapf::cli::localize::BenchLocalizeArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        // With no subcommand: fly the built-in default scenario headless (until `fly` exists).
        None => rcaapf::cli::sim::run(rcaapf::cli::sim::SimArgs::default_headless()),
        Some(Command::Sim(args)) => rcaapf::cli::sim::run(args),
        Some(Command::Localize(args)) => rcaapf::cli::localize::run(args),
        Some(Command::Bench { which }) => match which {
            BenchCommand::Sim(args) => rcaapf::cli::sim::bench(args),
            BenchCommand::Localize(args) => rcaapf::cli::localize::bench(args),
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
