//! rcaapf: the RCA-APF companion (detect, localize, plan) and its command-line front end.
//!
//! The simulator lives in the `rcaapf-sim` crate (`sim/`); this crate holds the companion's
//! sans-IO cores and the CLI glue around them.

pub mod campaign;
pub mod cli;
pub mod companion;
pub mod detect;
pub mod fly;
pub mod localize;
pub mod plan;
pub mod work;
