//! The companion's inbound handler (`Companion::handle_datagram`, then `poll`) on any list of
//! datagrams (raw or framed, see the fuzz crate's `records`): never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf::companion::{Companion, CompanionConfig};

fuzz_target!(|data: &[u8]| {
    let mut c = Companion::new(CompanionConfig::default());
    for r in rcaapf_fuzz::records(data) {
        c.handle_datagram(&r.datagram);
        for _ in 0..=r.steps {
            c.poll();
        }
        while c.poll_transmit().is_some() {}
        c.drain_events();
        assert!(c.time_s().is_finite());
    }
});
