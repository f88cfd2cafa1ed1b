//! The signed links of [`Flight`] ([`super::fly_signed`]): the ground station's and the
//! companion's ends (the vehicle's is its endpoint's), on the simulation's signing clock.

use rcaapf_mav::signing::{timestamp_from_unix_us, SigningKey};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{Outgoing, SIM_EPOCH_UNIX_US};

use super::{
    Flight, FlyError, FlyLogs, FlyReport, LinkImpairment, ScriptedGcs, GCS_LINK, ONBOARD_LINK,
};
use crate::companion::link::SignedLink;
use crate::companion::Companion;
use crate::companion::CompanionConfig;
use rcaapf_sim::runner::SimConfig;

/// [`super::fly`] with every link MAVLink 2 signed with `signing` (when given): the vehicle, the
/// companion and the ground station sign what they send and take only what verifies.
///
/// # Errors
/// As [`super::fly`].
pub fn fly_signed(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    log_hz: f64,
    tlog: bool,
    signing: Option<SigningKey>,
) -> Result<(FlyReport, FlyLogs), FlyError> {
    fly_with_link_signed(
        config,
        companion,
        goal_radius_m,
        log_hz,
        tlog,
        &LinkImpairment::default(),
        signing,
    )
}

/// [`super::fly_with_link`], every link signed with `signing` when given ([`fly_signed`]).
///
/// # Errors
/// [`FlyError::Config`]: a configuration the simulator refuses.
pub fn fly_with_link_signed(
    config: SimConfig,
    companion: CompanionConfig,
    goal_radius_m: f64,
    log_hz: f64,
    tlog: bool,
    link: &LinkImpairment,
    signing: Option<SigningKey>,
) -> Result<(FlyReport, FlyLogs), FlyError> {
    let mut flight = Flight::new(config, companion, goal_radius_m, log_hz, tlog)?.with_link(link);
    if let Some(key) = signing {
        flight.set_signing(key);
    }
    while !flight.step() {}
    Ok(flight.finish())
}

/// The ground station's and the companion's ends of the signed links of a [`Flight`] (the
/// vehicle's is its endpoint's), on the simulation's signing clock.
#[derive(Clone)]
pub(super) struct FlySigning {
    pub(super) gcs: SignedLink,
    pub(super) comp: SignedLink,
    scratch: Vec<u8>,
}

impl FlySigning {
    /// Hands a frame of the vehicle to the ground station and (when `comp_up`) the
    /// companion, each taking what verifies.
    pub(super) fn deliver(
        &mut self,
        sim: &Simulation,
        o: &Outgoing,
        gcs: &mut ScriptedGcs,
        comp: &mut Companion,
        comp_up: bool,
    ) {
        if o.goes_to(GCS_LINK) {
            self.to_gcs(sim, &o.bytes, gcs);
        }
        if o.goes_to(ONBOARD_LINK) && comp_up {
            self.to_comp(sim, &o.bytes, comp);
        }
    }

    /// A datagram of the vehicle to the ground station: what verifies.
    pub(super) fn to_gcs(&mut self, sim: &Simulation, bytes: &[u8], gcs: &mut ScriptedGcs) {
        self.gcs.set_clock(clock(sim));
        if self.gcs.admit(bytes, &mut self.scratch) > 0 {
            gcs.handle_datagram(&self.scratch);
        }
    }

    /// A datagram of the vehicle to the companion: what verifies.
    pub(super) fn to_comp(&mut self, sim: &Simulation, bytes: &[u8], comp: &mut Companion) {
        self.comp.set_clock(clock(sim));
        if self.comp.admit(bytes, &mut self.scratch) > 0 {
            comp.handle_datagram(&self.scratch);
        }
    }
}

/// The signing timestamp of the simulation's clock.
fn clock(sim: &Simulation) -> u64 {
    timestamp_from_unix_us(SIM_EPOCH_UNIX_US + sim.time().0)
}

impl Flight {
    /// Signs every link with `key` (see [`fly_signed`]).
    pub fn set_signing(&mut self, key: SigningKey) {
        self.ep.set_signing(key.clone(), SIM_EPOCH_UNIX_US);
        let link = |id| {
            let mut l = SignedLink::new(key.clone(), id);
            l.set_clock(timestamp_from_unix_us(
                SIM_EPOCH_UNIX_US + self.sim.time().0,
            ));
            l
        };
        let (gcs, comp) = (link(0), link(1));
        self.signing = Some(Box::new(FlySigning {
            gcs,
            comp,
            scratch: Vec::new(),
        }));
    }

    /// The vehicle endpoint's counters (with signing on: the frames refused by cause).
    pub fn endpoint_stats(&self) -> rcaapf_sim::vehicle::endpoint::LinkStats {
        self.ep.stats
    }
}
