//! The signed links of [`Flight`] ([`super::fly_signed`]): the ground station's and the
//! companion's ends (the vehicle's is its endpoint's), on the simulation's signing clock.

use rcaapf_mav::signing::{timestamp_from_unix_us, SigningKey};
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{Outgoing, SIM_EPOCH_UNIX_US};

use super::{Flight, ScriptedGcs, GCS_LINK, ONBOARD_LINK};
use crate::companion::link::SignedLink;
use crate::companion::Companion;

/// The ground station's and the companion's ends of the signed links of a [`Flight`] (the
/// vehicle's is its endpoint's), on the simulation's signing clock.
#[derive(Clone)]
pub(super) struct FlySigning {
    pub(super) gcs: SignedLink,
    pub(super) comp: SignedLink,
    scratch: Vec<u8>,
}

impl FlySigning {
    /// Hands a frame of the vehicle to the ground station and the companion, each taking
    /// what verifies.
    pub(super) fn deliver(
        &mut self,
        sim: &Simulation,
        o: &Outgoing,
        gcs: &mut ScriptedGcs,
        comp: &mut Companion,
    ) {
        let now = timestamp_from_unix_us(SIM_EPOCH_UNIX_US + sim.time().0);
        self.gcs.set_clock(now);
        self.comp.set_clock(now);
        if o.goes_to(GCS_LINK) && self.gcs.admit(&o.bytes, &mut self.scratch) > 0 {
            gcs.handle_datagram(&self.scratch);
        }
        if o.goes_to(ONBOARD_LINK) && self.comp.admit(&o.bytes, &mut self.scratch) > 0 {
            comp.handle_datagram(&self.scratch);
        }
    }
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
    pub fn link_stats(&self) -> rcaapf_sim::vehicle::endpoint::LinkStats {
        self.ep.stats
    }
}
