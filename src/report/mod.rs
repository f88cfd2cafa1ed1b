//! `rcaapf report`: re-runs the campaigns and benches at a stated size and writes a results
//! page (`results.md`) with its tables and SVG figures (`figures/`), and the short table of the
//! README's results block.
//!
//! Every section calls the library functions the matching command calls (`rcaapf campaign
//! table1`, `campaign faults`, `fly`, the monitor of `bench detect`, the estimators and the
//! bound of `bench localize`, the exact search of `bench plan`), states its size, seed and the
//! command that measures the same on its own, and puts each figure beside the paper's value and
//! the physical limit.

pub mod plot;

#[cfg(feature = "sim")]
pub mod campaigns;
#[cfg(feature = "sim")]
pub mod detection;
#[cfg(feature = "sim")]
pub mod flight;
#[cfg(feature = "sim")]
pub mod flights;
#[cfg(feature = "sim")]
pub mod localize;
#[cfg(feature = "sim")]
pub mod markdown;
#[cfg(feature = "sim")]
pub mod plan;

#[cfg(feature = "sim")]
mod generate;
#[cfg(feature = "sim")]
pub use generate::{generate, ReportConfig, ReportSummary};

/// How much work the report does: `tiny` for tests (seconds), `small` for a look (under a
/// minute in release on 2 cores), `full` for the shipped page (a few minutes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Size {
    Tiny,
    Small,
    Full,
}

/// The counts each size runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeParams {
    /// Table 1: worlds per obstacle count (the paper: 100).
    pub table1_runs: usize,
    /// Fault campaign: draws per fault kind (each flown with recovery and without).
    pub fault_runs: usize,
    /// Table 2: monitored flights per fault case.
    pub detect_flights: usize,
    /// Table 2: hours of fault-free flight for the false-alarm rate.
    pub detect_hours: f64,
    /// Localization: Monte Carlo epochs per position and shadowing level.
    pub localize_trials: usize,
    /// Localization: positions along the flown track.
    pub localize_points: usize,
}

impl Size {
    pub fn name(self) -> &'static str {
        match self {
            Size::Tiny => "tiny",
            Size::Small => "small",
            Size::Full => "full",
        }
    }

    pub fn params(self) -> SizeParams {
        match self {
            Size::Tiny => SizeParams {
                table1_runs: 3,
                fault_runs: 1,
                detect_flights: 1,
                detect_hours: 0.0,
                localize_trials: 40,
                localize_points: 3,
            },
            Size::Small => SizeParams {
                table1_runs: 30,
                fault_runs: 20,
                detect_flights: 5,
                detect_hours: 1.0,
                localize_trials: 300,
                localize_points: 8,
            },
            Size::Full => SizeParams {
                table1_runs: 100,
                fault_runs: 200,
                detect_flights: 20,
                detect_hours: 10.0,
                localize_trials: 2000,
                localize_points: 12,
            },
        }
    }
}

/// Why the report could not be written.
#[cfg(feature = "sim")]
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A scenario file that cannot be read or is invalid (named, with the field).
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioFileError),
    /// A flight of the scenario that the simulator refused.
    #[error("{scenario}: the flight cannot fly: {source}")]
    Flight {
        scenario: String,
        source: crate::fly::FlyError,
    },
    /// A fault campaign on the scenario that cannot run.
    #[error("{scenario}: the fault campaign cannot run: {source}")]
    Campaign {
        scenario: String,
        source: crate::campaign::faults::FaultCampaignError,
    },
    /// A monitored flight of the scenario that the simulator refused.
    #[error("{scenario}: the monitored flight cannot fly: {source}")]
    Monitor {
        scenario: String,
        source: crate::detect::flight::FlightError,
    },
    #[error("Table 1 world generator: {0}")]
    World(#[from] crate::plan::WorldError),
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    #[error("{path}: cannot write: {source}")]
    Write {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot read the README: {source}")]
    ReadmeRead {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// The README lacks a marker line of the results block, or has them out of order.
    #[error("{path}: no results block: need the line {begin:?}, then the line {end:?}")]
    ReadmeMarkers {
        path: std::path::PathBuf,
        begin: &'static str,
        end: &'static str,
    },
}

/// A section of the page: its Markdown (heading included), its figures and its rows of the
/// README's short table.
#[derive(Debug, Clone, Default)]
pub struct Section {
    pub markdown: String,
    pub figures: Vec<Figure>,
    pub headline: Vec<Headline>,
}

/// One SVG figure: written as `figures/<file>`.
#[derive(Debug, Clone)]
pub struct Figure {
    pub file: String,
    pub svg: String,
}

/// One row of the README's table.
#[derive(Debug, Clone)]
pub struct Headline {
    pub quantity: String,
    pub ours: String,
    pub paper: String,
    pub limit: String,
    pub command: String,
}
