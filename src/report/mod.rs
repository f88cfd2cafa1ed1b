//! `rcaapf report`: re-runs the campaigns and benches at a stated size and writes a results
//! page with its tables and SVG figures.

pub mod flight;
pub mod plot;
