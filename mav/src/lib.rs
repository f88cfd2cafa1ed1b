//! rcaapf-mav: what the vehicle (`rcaapf-sim`) and the onboard companion (`rcaapf`) share, so
//! that neither depends on the other.
//!
//! - [`dialect`]: the project's MAVLink dialect (`mavlink/rcaapf.xml`, the GBS radio messages);
//! - [`codec`]: MAVLink 2 framing over the common and project dialects;
//! - [`signing`]: MAVLink 2 message signing (keys, signatures, the replay window);
//! - [`geo`]: WGS84 <-> NED (exact, via ECEF) and MAVLink unit scalings;
//! - [`world`]: obstacles (circles, polygons), ground base stations with their path-loss model
//!   (the paper's eq. (4)), the flight area, and the segment geometry both sides plan and judge
//!   with.

#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

pub mod codec;
pub mod dialect;
pub mod geo;
pub mod signing;
pub mod world;
