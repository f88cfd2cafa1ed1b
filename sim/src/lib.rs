//! rcaapf-sim: the quadcopter SITL core. The map it flies in (obstacles, GBS sites, area), the
//! MAVLink dialect and codec and the WGS84/NED conversions come from `rcaapf-mav`, which the
//! companion shares.
//!
//! Layers, each without I/O: [`dynamics`] (rigid body + motors, RK4), [`control`] (PX4-style
//! cascade), [`sensors`] (IMU, baro, magnetometer, GPS, radio RSS, battery), [`faults`] (GPS permanent
//! faults), [`autopilot`] (estimator, navigator,
//! controller wiring), [`runner`] (deterministic lockstep). Files are parsed from strings
//! ([`qgc_plan`], [`scenario`]); the binary reads them.

// Index loops mirror the equations' indices (several arrays at once, rows and columns of a
// covariance); `!(x > y)` comparisons are meant: a NaN fails them.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

pub mod autopilot;
pub mod control;
pub mod dynamics;
pub mod faults;
pub mod headless;
mod memo;
pub mod mission;
pub mod params;
pub mod qgc_plan;
pub mod runner;
pub mod scenario;
pub mod sensors;
pub mod time;
pub mod vehicle;
