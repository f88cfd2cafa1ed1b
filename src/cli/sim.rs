//! `rcaapf sim` and `rcaapf bench sim` (work in progress in this commit).
use std::process::ExitCode;

#[derive(clap::Args, Debug, Default)]
pub struct SimArgs {
    /// Fly headless (no MAVLink).
    #[arg(long)]
    pub headless: bool,
}

impl SimArgs {
    pub fn default_headless() -> Self {
        Self { headless: true }
    }
}

#[derive(clap::Args, Debug)]
pub struct BenchSimArgs {}

pub fn run(_args: SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("the SITL is being built in this session")
}

pub fn bench(_args: BenchSimArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("the SITL is being built in this session")
}
