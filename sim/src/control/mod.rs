//! PX4-style cascade controller, one plain struct per loop:
//! position P -> velocity PID -> thrust vector and attitude setpoint ([`position`]) ->
//! reduced-attitude P ([`attitude`]) -> inertia-scaled body-rate PID ([`rate`]) -> mixer
//! ([`mixer`]). None of them reads a clock: the caller passes `dt_s`.

pub mod attitude;
pub mod mixer;
pub mod position;
pub mod rate;

pub use attitude::AttitudeControl;
pub use mixer::{Mixer, MixerOutput};
pub use position::{AttitudeSetpoint, PositionControl, PositionSetpoint, VehicleKinematics};
pub use rate::RateControl;
