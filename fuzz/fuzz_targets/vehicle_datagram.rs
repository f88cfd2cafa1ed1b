//! The vehicle endpoint's datagram handler (`VehicleEndpoint::handle_datagram`) on any list
//! of datagrams (raw or framed, see the fuzz crate's `records`), on any of its three links,
//! with the simulation stepped between them: never a panic, the outbox bounded.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::vehicle::endpoint::{VehicleEndpoint, OUTBOX_MAX};

thread_local! {
    /// The built-in scenario's simulation and a three-link endpoint, built once and copied for
    /// each input.
    static BASE: (Simulation, VehicleEndpoint) = {
        let (_, cfg) = rcaapf::scenario::load(None).expect("built-in scenario");
        let sim = Simulation::new(cfg).expect("built-in simulation");
        let ep = VehicleEndpoint::new(3, &sim);
        (sim, ep)
    };
}

fuzz_target!(|data: &[u8]| {
    let (mut sim, mut ep) = BASE.with(|b| b.clone());
    for (i, r) in rcaapf_fuzz::records(data).iter().enumerate() {
        ep.handle_datagram(&mut sim, i % 3, &r.datagram);
        for _ in 0..u32::from(r.steps) * 25 {
            if sim.step().is_some() {
                break;
            }
            ep.poll(&mut sim);
        }
        assert!(ep.pending() <= OUTBOX_MAX);
        while let Some(out) = ep.poll_transmit() {
            ep.recycle(out.bytes);
        }
    }
});
