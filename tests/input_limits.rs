//! Size limits and numeric ranges of the inputs: worlds of `rcaapf plan` (obstacles, polygon
//! vertices, file size), plan geofences, scenario and settings file sizes, and the numeric flags
//! of sim, fly, campaign and bench detect. Each refusal names the file or flag, the field and
//! the limit or range. `every_numeric_flag_outside_its_range_is_refused_naming_it` writes how
//! many bad values it tried to target/reliability/bad_flags.json (docs/reliability.md).

mod common;

use std::path::Path;

use common::{rcaapf, scratch_dir};
use rcaapf::cli::plan::{load_world, parse_world};
use rcaapf::plan::world::MAX_OBSTACLE_POINTS;
use rcaapf_sim::qgc_plan::Plan;

/// A world file of `circles` tiny circles on a grid and polygons of `vertices` vertices each
/// (regular, radius 0.4 m) on the same grid, in a 1 km square, start and goal in its corners.
fn world_json(circles: usize, polygons: &[usize]) -> String {
    let cell = |k: usize| (10.0 + (k % 90) as f64 * 10.0, 10.0 + (k / 90) as f64 * 5.0);
    let cs: Vec<String> = (0..circles)
        .map(|k| {
            let (n, e) = cell(k);
            format!(r#"{{"north_m":{n},"east_m":{e},"radius_m":0.1}}"#)
        })
        .collect();
    let ps: Vec<String> = polygons
        .iter()
        .enumerate()
        .map(|(j, &m)| {
            let (n, e) = cell(circles + j);
            let vs: Vec<String> = (0..m)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / m as f64;
                    format!("[{},{}]", n + 0.4 * a.cos(), e + 0.4 * a.sin())
                })
                .collect();
            format!(r#"{{"vertices":[{}]}}"#, vs.join(","))
        })
        .collect();
    format!(
        r#"{{"area":{{"north_min_m":0,"north_max_m":1000,"east_min_m":0,"east_max_m":1000}},
        "start":{{"north_m":1,"east_m":1}},"goal":{{"north_m":999,"east_m":999}},
        "obstacles":[{}],"polygons":[{}],"vehicle_radius_m":0.5}}"#,
        cs.join(","),
        ps.join(",")
    )
}

/// Records in target/reliability/ that the size limit `name` was tried (docs/reliability.md sums
/// them).
fn record_limit(name: &str, test: &str) {
    common::write_reliability(
        &format!("size_limit_{name}"),
        &serde_json::json!({
            "figure": "size_limits", "value": 1, "limit": name,
            "test": format!("tests/input_limits.rs::{test}"),
        }),
    );
}

fn validate(text: &str) -> Result<(), String> {
    let file = Path::new("w.json");
    parse_world(file, text)
        .and_then(|w| w.validate(file))
        .map(|_| ())
        .map_err(|e| format!("{e:#}"))
}

#[test]
fn a_world_of_more_than_1000_circles_is_refused_naming_the_field_and_the_limit() {
    assert_eq!(MAX_OBSTACLE_POINTS, 1_000);
    validate(&world_json(MAX_OBSTACLE_POINTS, &[])).expect("1,000 circles are read");
    let e = validate(&world_json(MAX_OBSTACLE_POINTS + 1, &[])).unwrap_err();
    for part in [
        "w.json",
        "field `obstacles`",
        "1001 circles and 0 polygon vertices",
        "1000",
    ] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    record_limit(
        "world_circles",
        "a_world_of_more_than_1000_circles_is_refused_naming_the_field_and_the_limit",
    );
}

#[test]
fn a_world_of_more_than_1000_circles_and_vertices_is_refused_naming_the_polygon() {
    validate(&world_json(0, &[500, 500])).expect("1,000 vertices are read");
    validate(&world_json(400, &[300, 300])).expect("1,000 circles and vertices are read");
    let e = validate(&world_json(0, &[500, 498, 2])).unwrap_err();
    assert!(e.contains("needs at least 3 vertices"), "{e}");
    let e = validate(&world_json(1, &[500, 500, 3])).unwrap_err();
    for part in [
        "w.json",
        "field `polygons[1].vertices`",
        "1 circles and 1000 polygon vertices",
        "at most 1000",
    ] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    record_limit(
        "world_vertices",
        "a_world_of_more_than_1000_circles_and_vertices_is_refused_naming_the_polygon",
    );
}

#[test]
fn a_world_file_over_4_mib_is_refused_before_it_is_parsed() {
    let dir = scratch_dir("input-limits-world");
    let p = dir.join("huge.json");
    // Not even JSON: the size is checked before the text is read.
    std::fs::write(&p, vec![b' '; (4 << 20) + 1]).unwrap();
    let e = format!("{:#}", load_world(&p).unwrap_err());
    for part in [
        p.to_str().unwrap(),
        "4194305 bytes",
        "4194304 bytes allowed",
    ] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    let (code, _, err) = rcaapf(&["plan", "--world", p.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("4194304 bytes allowed"), "{err}");
    record_limit(
        "world_file_bytes",
        "a_world_file_over_4_mib_is_refused_before_it_is_parsed",
    );
}

/// A `.plan` whose geofence has `circles` exclusion circles and polygons of `vertices`
/// vertices each.
fn plan_json(circles: usize, polygons: &[usize]) -> String {
    let circle =
        r#"{"circle":{"center":[47.3982,8.5456],"radius":10},"inclusion":false,"version":1}"#;
    let cs = vec![circle; circles].join(",");
    let ps: Vec<String> = polygons
        .iter()
        .map(|&m| {
            let vs: Vec<String> = (0..m)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / m as f64;
                    format!("[{},{}]", 47.399 + 1e-4 * a.cos(), 8.545 + 1e-4 * a.sin())
                })
                .collect();
            format!(
                r#"{{"polygon":[{}],"inclusion":false,"version":1}}"#,
                vs.join(",")
            )
        })
        .collect();
    format!(
        r#"{{"fileType":"Plan","mission":{{"plannedHomePosition":[47.397742,8.545594,488],"items":[]}},
        "geoFence":{{"version":2,"circles":[{cs}],"polygons":[{}]}}}}"#,
        ps.join(",")
    )
}

#[test]
fn a_plan_geofence_beyond_the_planner_limits_is_refused_naming_the_field() {
    Plan::parse(&plan_json(400, &[300, 300])).expect("at the limit");
    let e = Plan::parse(&plan_json(1001, &[])).unwrap_err().to_string();
    for part in ["field `geoFence.circles`", "1001 circles", "at most 1000"] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    let e = Plan::parse(&plan_json(5, &[500, 495, 3]))
        .unwrap_err()
        .to_string();
    for part in [
        "field `geoFence.polygons[2].polygon`",
        "5 circles and 998 polygon vertices",
        "at most 1000",
    ] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    record_limit(
        "plan_geofence",
        "a_plan_geofence_beyond_the_planner_limits_is_refused_naming_the_field",
    );
}

#[test]
fn scenario_and_settings_files_over_1_mib_are_refused_naming_the_file_and_the_limit() {
    let dir = scratch_dir("input-limits-files");
    let big = format!("# {}\n", "x".repeat(1 << 20));
    let scenario = dir.join("big.toml");
    std::fs::write(&scenario, &big).unwrap();
    let e = rcaapf::scenario::load(Some(&scenario))
        .unwrap_err()
        .to_string();
    for part in [
        scenario.to_str().unwrap(),
        "1048579 bytes",
        "1048576 bytes allowed",
    ] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    let settings = dir.join("big_settings.toml");
    std::fs::write(&settings, &big).unwrap();
    let e = rcaapf::companion::config::load(&settings)
        .unwrap_err()
        .to_string();
    for part in [settings.to_str().unwrap(), "1048576 bytes allowed"] {
        assert!(e.contains(part), "{part:?} missing from: {e}");
    }
    record_limit(
        "scenario_and_settings_file_bytes",
        "scenario_and_settings_files_over_1_mib_are_refused_naming_the_file_and_the_limit",
    );
}

#[test]
fn every_numeric_flag_outside_its_range_is_refused_naming_it() {
    let cases: &[(&[&str], &str, &str)] = &[
        (&["fly"], "--log-hz", "[0, 1000]"),
        (&["fly"], "--goal-radius", "(0, 1000000]"),
        (&["sim", "--headless"], "--log-hz", "(0, 1000]"),
        (&["sim", "--headless"], "--max-duration", "(0, 10000000]"),
        (&["sim", "--headless"], "--speed", "(0, 1000000]"),
        (&["campaign", "faults"], "--goal-radius", "(0, 1000000]"),
        (&["campaign", "table1"], "--radius-min-m", "[0, 1000000]"),
        (&["campaign", "table1"], "--radius-max-m", "[0, 1000000]"),
        (&["campaign", "table1"], "--margin-m", "[0, 1000000]"),
        (&["bench", "detect"], "--hours", "[0, 10000]"),
    ];
    let mut tried = 0;
    for (args, flag, range) in cases {
        for bad in ["nan", "inf", "-inf", "-1", "1e300"] {
            let arg = format!("{flag}={bad}");
            let mut a = args.to_vec();
            a.push(&arg);
            let (code, _, err) = rcaapf(&a);
            assert_eq!(code, 2, "{a:?}: {err}");
            for part in [*flag, *range, bad] {
                assert!(err.contains(part), "{a:?}: {part:?} missing from: {err}");
            }
            tried += 1;
        }
    }
    common::write_reliability(
        "bad_flags",
        &serde_json::json!({
            "figure": "bad_flag_values", "value": tried, "flags": cases.len(),
            "test": "tests/input_limits.rs::every_numeric_flag_outside_its_range_is_refused_naming_it",
        }),
    );
}

/// Records in target/reliability/ how many bad file values `test` tried.
fn record_bad_values(name: &str, n: usize, test: &str) {
    common::write_reliability(
        &format!("bad_values_{name}"),
        &serde_json::json!({
            "figure": "bad_file_values", "value": n,
            "test": format!("tests/input_limits.rs::{test}"),
        }),
    );
}

#[test]
fn absurd_companion_settings_are_refused_naming_the_key_and_the_limit() {
    let keys = [
        ("", "odometry_hz"),
        ("", "inflation_sigma"),
        ("", "vehicle_radius_m"),
        ("", "imu_rate_hz"),
        ("", "replan_sigma_growth"),
        ("", "learn_gusts_min_m_s"),
        ("", "dropout_grace_s"),
        ("", "approach_alt_m"),
        ("", "clock_jump_max_s"),
        ("", "link_retry_s"),
        ("", "imu_bridge_error_per_change"),
        ("", "rejoin_max_sigma_m"),
        ("monitor.velocity_step_ins", "bridged_sample_sigma_m_s2"),
        ("monitor.gps_free_fork", "threshold"),
        ("monitor.gps_free_fork", "warmup_s"),
        ("fast_descent", "z_vel_max_dn_m_s"),
        ("gentle_flight", "cruise_m_s"),
        ("recovery_nav", "rss_corr_dist_m"),
        ("recovery_nav", "yaw_ref_sigma_deg"),
        ("recovery_nav", "drag_gust_tau_s"),
        ("recovery_nav", "bcoef_rel_sigma"),
    ];
    let mut tried = 0;
    for (table, key) in keys {
        for bad in ["1e30", "inf", "nan", "-1"] {
            let text = if table.is_empty() {
                format!("{key} = {bad}\n")
            } else {
                format!("[{table}]\n{key} = {bad}\n")
            };
            let e = rcaapf::companion::config::parse(&text)
                .expect_err(&text)
                .to_string();
            assert!(e.contains(key), "{text}: {e}");
            if bad == "1e30" {
                assert!(e.contains("at most 1000000"), "{text}: {e}");
            }
            tried += 1;
        }
    }
    record_bad_values(
        "settings",
        tried,
        "absurd_companion_settings_are_refused_naming_the_key_and_the_limit",
    );
}

#[test]
fn world_values_beyond_1000_km_are_refused_naming_the_field() {
    let base = world_json(1, &[3]);
    let cases = [
        (
            "\"north_max_m\":1000",
            "\"north_max_m\":1e300",
            "area.north_max_m",
        ),
        ("\"east_min_m\":0", "\"east_min_m\":-2e6", "area.east_min_m"),
        (
            "\"radius_m\":0.1",
            "\"radius_m\":1e7",
            "obstacles[0].radius_m",
        ),
        ("\"north_m\":10,", "\"north_m\":1e300,", "obstacles[0]"),
        ("[20.4,", "[1e7,", "polygons[0]"),
        (
            "\"vehicle_radius_m\":0.5",
            "\"vehicle_radius_m\":1e300",
            "vehicle_radius_m",
        ),
    ];
    for (from, to, field) in cases {
        assert!(base.contains(from), "{from}");
        let e = validate(&base.replacen(from, to, 1)).unwrap_err();
        assert!(e.contains(&format!("field `{field}")), "{to}: {e}");
        assert!(e.contains("1000000"), "{to}: {e}");
    }
    record_bad_values(
        "world",
        cases.len(),
        "world_values_beyond_1000_km_are_refused_naming_the_field",
    );
}

#[test]
fn absurd_localize_inputs_are_refused_naming_the_file_field_and_range() {
    let dir = scratch_dir("input-limits-localize");
    let base = std::fs::read_to_string(common::plans_dir().join("localize/four_gbs_ml.json"))
        .unwrap()
        .replace([' ', '\n'], "");
    let cases = [
        (
            "\"north_m\":200,",
            "\"north_m\":1e300,",
            "gbs[1].north_m",
            "1000000",
        ),
        (
            "\"alpha\":2.0",
            "\"alpha\":1e300",
            "gbs[0].alpha",
            "(0, 10]",
        ),
        (
            "\"p0_dbm\":-30",
            "\"p0_dbm\":1e300",
            "gbs[0].p0_dbm",
            "[-300, 300]",
        ),
        (
            "\"uav_up_m\":60",
            "\"uav_up_m\":1e300",
            "uav_up_m",
            "1000000",
        ),
        (
            "\"sigma_db\":2.0",
            "\"sigma_db\":1e300",
            "sigma_db",
            "(0, 100]",
        ),
        (
            "\"rss_dbm\":-68.78",
            "\"rss_dbm\":1e300",
            "epochs[0].rss[0].rss_dbm",
            "300",
        ),
        (
            "\"t_s\":0.0",
            "\"t_s\":1e300",
            "epochs[0].t_s",
            "1000000000",
        ),
    ];
    for (from, to, field, range) in cases {
        assert!(base.contains(from), "{from} not in {base}");
        let p = dir.join("l.json");
        std::fs::write(&p, base.replacen(from, to, 1)).unwrap();
        let (code, _, err) = rcaapf(&["localize", "--input", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{to}: {err}");
        for part in ["l.json", &format!("field `{field}`"), range] {
            assert!(err.contains(part), "{to}: {part:?} missing from: {err}");
        }
    }
    record_bad_values(
        "localize",
        cases.len(),
        "absurd_localize_inputs_are_refused_naming_the_file_field_and_range",
    );
}
