//! rcaapf: the RCA-APF companion (detect, localize, plan) and its command-line front end.
//!
//! The simulator lives in the `rcaapf-sim` crate (`sim/`), what both sides share in `rcaapf-mav`
//! (`mav/`); this crate holds the companion's sans-IO cores and the CLI glue around them. The
//! harness that joins the SITL and the companion ([`fly`], the fault campaign, `rcaapf sim`, the
//! benches that fly) sits behind the default Cargo feature `sim`; without it the crate is the
//! onboard companion alone and does not link `rcaapf-sim`.

// Index loops mirror the equations' indices (several arrays at once, rows and columns of a
// covariance); `!(x > y)` comparisons are meant: a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

pub mod campaign;
pub mod cli;
pub mod companion;
pub mod detect;
pub mod files;
#[cfg(feature = "sim")]
pub mod fly;
pub mod localize;
pub mod plan;
pub mod report;
#[cfg(feature = "sim")]
pub mod scenario;
pub mod work;
