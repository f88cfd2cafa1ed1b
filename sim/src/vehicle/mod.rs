//! The vehicle's MAVLink endpoint, sans-IO: datagrams in, frames out, on the simulation clock.
pub mod endpoint;
pub mod transfer;
