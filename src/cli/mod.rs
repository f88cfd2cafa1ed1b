//! Command-line front ends: each subcommand reads its files here, at the edge, and hands plain
//! values to the math crates.

pub mod bench_campaign;
pub mod bench_fly;
pub mod bench_mavlink;
pub mod campaign;
pub mod companion;
pub mod detect;
pub mod fly;
pub mod localize;
pub mod plan;
pub mod serve;
pub mod sim;
