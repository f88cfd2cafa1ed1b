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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        // With no subcommand: fly the built-in default scenario headless (until `fly` exists).
        None => rcaapf::cli::sim::run(rcaapf::cli::sim::SimArgs::default_headless()),
        Some(Command::Sim(args)) => rcaapf::cli::sim::run(args),
        Some(Command::Bench { which }) => match which {
            BenchCommand::Sim(args) => rcaapf::cli::sim::bench(args),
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
