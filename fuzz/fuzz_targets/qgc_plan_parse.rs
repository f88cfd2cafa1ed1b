//! The QGroundControl plan parser (`Plan::parse`, its obstacles in the local frame) on any
//! text: an error or a plan, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf_mav::geo::{GeoPoint, LocalFrame};
use rcaapf_sim::qgc_plan::Plan;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(plan) = Plan::parse(text) else { return };
    let frame = LocalFrame::new(GeoPoint::new(47.397742, 8.545594, 488.0));
    let _ = plan.obstacles(&frame);
});
