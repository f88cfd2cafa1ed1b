//! The companion's settings parser (`companion::config::parse`) on any text: an error or a
//! configuration, never a panic; a configuration it accepts runs a companion.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf::companion::{config, Companion};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = config::parse(text) else { return };
    let mut c = Companion::new(cfg);
    c.poll();
    while c.poll_transmit().is_some() {}
});
