//! Shared fixtures for the simulator's integration tests.
#![allow(dead_code)]

use nalgebra::Vector3;
use rcaapf_mav::geo::{GeoPoint, LocalFrame};
use rcaapf_mav::world::{Area, World};
use rcaapf_sim::mission::{MissionItem, RelPoint};
use rcaapf_sim::runner::{SimConfig, Simulation};

pub fn home() -> GeoPoint {
    GeoPoint::new(47.397742, 8.545594, 488.0)
}

pub fn open_world() -> World {
    World {
        obstacles: vec![],
        gbs: vec![],
        area: Area {
            north_min_m: -500.0,
            north_max_m: 500.0,
            east_min_m: -500.0,
            east_max_m: 500.0,
            alt_max_m: 300.0,
        },
    }
}

/// A waypoint at local NED (north, east) and `alt` above home.
pub fn wp(north_m: f64, east_m: f64, alt_m: f64) -> MissionItem {
    let g = LocalFrame::new(home()).to_geo(Vector3::new(north_m, east_m, 0.0));
    MissionItem::Waypoint {
        yaw_deg: None,
        pos: RelPoint {
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_rel_m: alt_m,
        },
        hold_s: 0.0,
        acceptance_m: None,
    }
}

pub fn config(mission: Vec<MissionItem>) -> SimConfig {
    SimConfig::new(home(), open_world(), mission)
}

/// Steps until `t_s` of simulated time, calling `each` after every step.
pub fn run_until(sim: &mut Simulation, t_s: f64, mut each: impl FnMut(&Simulation)) {
    while sim.time().as_secs_f64() < t_s {
        assert!(
            sim.step().is_none(),
            "run ended early: {:?} at {}",
            sim.outcome(),
            sim.time().as_secs_f64()
        );
        each(sim);
    }
}

/// Arms and takes off to `alt_m`, waiting `settle_s` after reaching it.
pub fn takeoff(sim: &mut Simulation, alt_m: f64, settle_s: f64) {
    run_until(sim, 2.0, |_| {});
    sim.autopilot_mut().arm(false).expect("arms");
    sim.autopilot_mut().takeoff(Some(alt_m)).expect("takes off");
    let t0 = sim.time().as_secs_f64();
    run_until(sim, t0 + alt_m / 1.5 + 3.0 + settle_s, |_| {});
}

/// The MAVLink enum of value `v` (its default when `v` is none of its values).
pub fn e<T: num_traits::FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

/// A MISSION_ITEM_INT waypoint `seq` at (`north`, `east`) m of [`home`] and `alt` m above it
/// (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT), addressed to the autopilot (1, 1).
pub fn wp_item(
    seq: u16,
    north: f64,
    east: f64,
    alt: f32,
) -> mavlink::dialects::common::MISSION_ITEM_INT_DATA {
    use mavlink::dialects::common as c;
    let g = LocalFrame::new(home()).to_geo(Vector3::new(north, east, 0.0));
    c::MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 1.0,
        param3: 0.0,
        param4: f32::NAN,
        x: (g.lat_deg * 1e7).round() as i32,
        y: (g.lon_deg * 1e7).round() as i32,
        z: alt,
        seq,
        command: c::MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: e(6),
        current: 0,
        autocontinue: 1,
        mission_type: c::MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}
