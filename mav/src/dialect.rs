//! The project dialect (`mav/mavlink/rcaapf.xml`), generated at build time by mavlink-bindgen:
//! `RCAAPF_RSS` (52600, one GBS reading) and `RCAAPF_GBS` (52601, a GBS's site and model).
#![allow(
    clippy::all,
    unused_imports,
    unexpected_cfgs,
    non_camel_case_types,
    missing_docs
)]

include!(concat!(env!("OUT_DIR"), "/rcaapf_wrapped.rs"));
pub use generated::*;
