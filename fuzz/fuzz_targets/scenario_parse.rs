//! The scenario parser and validation (`Scenario::parse`, `to_config` with the built-in
//! plan, `Simulation::new`) on any text: an error or a run configuration, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf_sim::runner::Simulation;
use rcaapf_sim::scenario::Scenario;

const PLAN: &str = include_str!("../../mission_plans/default.plan");

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(s) = Scenario::parse(text) else { return };
    let Ok(cfg) = s.to_config(|_| Ok::<_, String>(PLAN.to_string())) else {
        return;
    };
    let _ = Simulation::new(cfg);
});
