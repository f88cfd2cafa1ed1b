//! Lists longer than a MAVLink MISSION_COUNT can carry (65,535 items) are refused with an
//! error naming the file or the list and the limit, never wrapped to a short count: a
//! `.plan`, a simulation configuration, and the companion's own upload.

mod common;

use common::scratch_dir;
use rcaapf::companion::link::{Outbox, Upload, UploadError};
use rcaapf_sim::qgc_plan::{Plan, PlanError, MAX_LIST_ITEMS};

/// A `.plan` with `n` waypoints.
fn plan_json(n: usize) -> String {
    let item =
        r#"{"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.3978,8.5456,20]}"#;
    let items = vec![item; n].join(",");
    format!(
        r#"{{"fileType":"Plan","mission":{{"plannedHomePosition":[47.397742,8.545594,488],"items":[{items}]}}}}"#
    )
}

#[test]
fn a_plan_of_more_than_65535_items_is_refused_naming_the_file_and_the_limit() {
    assert_eq!(MAX_LIST_ITEMS, 65_535);
    assert_eq!(
        Plan::parse(&plan_json(MAX_LIST_ITEMS + 1)),
        Err(PlanError::TooManyItems {
            field: "mission.items",
            count: 65_536,
            max: 65_535,
        })
    );
    // Through a scenario file: the file, its plan, the field and the limit.
    let dir = scratch_dir("mission-limits");
    std::fs::write(dir.join("long.plan"), plan_json(MAX_LIST_ITEMS + 1)).unwrap();
    let scenario = dir.join("long.toml");
    std::fs::write(&scenario, "plan = \"long.plan\"\n").unwrap();
    let err = rcaapf::scenario::load(Some(&scenario))
        .unwrap_err()
        .to_string();
    for part in [
        scenario.to_str().unwrap(),
        "long.plan",
        "mission.items",
        "65536 items",
        "65535",
    ] {
        assert!(err.contains(part), "{part:?} missing from: {err}");
    }
}

#[test]
fn a_plan_of_65535_items_is_read() {
    let plan = Plan::parse(&plan_json(MAX_LIST_ITEMS)).unwrap();
    assert_eq!(plan.items.len(), MAX_LIST_ITEMS);
}

#[test]
fn a_simulation_with_more_than_65535_mission_items_is_refused() {
    let mut cfg = common::default_scenario();
    let item = cfg.mission[0].clone();
    cfg.mission = vec![item; MAX_LIST_ITEMS + 1];
    let err = rcaapf_sim::runner::Simulation::new(cfg)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("65536") && err.contains("65535"), "{err}");
}

#[test]
fn the_companion_refuses_to_upload_more_than_65535_items() {
    let item = rcaapf::companion::link::waypoint_item(16, 47.4, 8.5, 20.0, [0.0; 4]);
    let mut out = Outbox::new(1, 191);
    let refused = Upload::start(&mut out, 0, 0, vec![item.clone(); MAX_LIST_ITEMS + 1]);
    assert_eq!(
        refused.err(),
        Some(UploadError::TooManyItems {
            count: 65_536,
            max: 65_535,
        })
    );
    assert!(out.pop().is_none(), "no MISSION_COUNT sent");
    // The longest list goes out with its count as it is.
    let u = Upload::start(&mut out, 0, 0, vec![item; MAX_LIST_ITEMS]);
    assert!(u.is_ok());
    let bytes = out.pop().expect("MISSION_COUNT");
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    rcaapf_mav::codec::decode_datagram(&bytes, &mut frames, &mut errors);
    let count = frames.iter().find_map(|f| match &f.message {
        Ok(rcaapf_mav::codec::AnyMessage::Common(
            mavlink::dialects::common::MavMessage::MISSION_COUNT(c),
        )) => Some(c.count),
        _ => None,
    });
    assert_eq!(count, Some(65_535));
}
