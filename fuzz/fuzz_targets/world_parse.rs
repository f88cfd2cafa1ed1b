//! The world file of `rcaapf plan` (`parse_world`, `validate`) on any text, and both planners
//! on the worlds that validate: an error or a plan, never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use rcaapf::cli::plan::parse_world;
use rcaapf::plan::Planner;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let file = Path::new("fuzz.json");
    let Ok(w) = parse_world(file, text) else {
        return;
    };
    let Ok(w) = w.validate(file) else { return };
    let _ = w.robust.plan(&w.world, w.start, w.goal);
    let _ = w.apf.plan(&w.world, w.start, w.goal);
});
