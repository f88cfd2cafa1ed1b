//! Command-line front ends: each subcommand reads its files here, at the edge, and hands plain
//! values to the math crates.

#[cfg(feature = "sim")]
pub mod bench_campaign;
#[cfg(feature = "sim")]
pub mod bench_fly;
#[cfg(feature = "sim")]
pub mod bench_mavlink;
pub mod campaign;
#[cfg(feature = "sim")]
pub mod campaign_detection;
#[cfg(feature = "sim")]
pub mod campaign_nees;
pub mod campaign_run;
#[cfg(feature = "sim")]
pub mod campaign_sweep;
pub mod companion;
#[cfg(feature = "sim")]
pub mod detect;
pub mod flags;
#[cfg(feature = "sim")]
pub mod fly;
#[cfg(feature = "sim")]
pub mod json_lines;
pub mod localize;
pub mod plan;
#[cfg(feature = "sim")]
pub mod report;
#[cfg(feature = "sim")]
pub mod serve;
pub mod signing_key;
#[cfg(feature = "sim")]
pub mod sim;
pub mod state_file;
pub mod udp;
