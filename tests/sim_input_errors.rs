//! Absurd numbers in a scenario or on the command line are refused before anything flies:
//! `inf` and NaN in any float field of a scenario, a fault onset beyond 1e6 s, intermittent
//! periods shorter than a physics step, physics and sensor rates out of range. Each error
//! names the file or the flag, the field and the allowed range.

mod common;

use common::{plans_dir, rcaapf, scratch_dir};

/// Writes `text` as scenario `name` next to its own copy of the default plan (tests run in
/// parallel in one directory); the scenario's path.
fn write_scenario(name: &str, text: &str) -> std::path::PathBuf {
    let dir = scratch_dir("input-errors");
    let plan = format!("{name}.plan");
    std::fs::copy(plans_dir().join("default.plan"), dir.join(&plan)).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, format!("plan = \"{plan}\"\n{text}")).unwrap();
    p
}

/// The load error of scenario `name` of `text` (which must name the file).
fn load_err(name: &str, text: &str) -> String {
    let p = write_scenario(name, text);
    match rcaapf::scenario::load(Some(&p)) {
        Ok(_) => panic!("{name}: accepted:\n{text}"),
        Err(e) => {
            let e = e.to_string();
            assert!(
                e.contains(p.to_str().unwrap()),
                "{name}: file not named: {e}"
            );
            e
        }
    }
}

#[test]
fn inf_and_nan_in_the_area_are_refused_naming_file_field_and_range() {
    for v in ["inf", "-inf", "nan"] {
        let e = load_err(
            "area.toml",
            &format!(
                "[area]\nnorth_min_m = -100.0\nnorth_max_m = {v}\neast_min_m = -150.0\neast_max_m = 450.0\n"
            ),
        );
        assert!(
            e.contains("area.north_max_m") && e.contains("[-1000000, 1000000]"),
            "{v}: {e}"
        );
    }
    let e = load_err(
        "ceiling.toml",
        "[area]\nnorth_min_m = -100.0\nnorth_max_m = 500.0\neast_min_m = -150.0\neast_max_m = 450.0\nalt_max_m = inf\n",
    );
    assert!(e.contains("area.alt_max_m"), "{e}");
}

#[test]
fn inf_and_nan_in_every_float_field_of_a_scenario_are_refused() {
    // (TOML before the value, the field the error names)
    let fields: &[(&str, &str)] = &[
        ("physics_hz = ", "physics_hz"),
        ("max_duration_s = ", "max_duration_s"),
        ("initial_yaw_deg = ", "initial_yaw_deg"),
        ("[airframe]\nmass_kg = ", "mass_kg"),
        ("[airframe]\narm_m = ", "arm_m"),
        (
            "[airframe]\ninertia_kg_m2 = [0.03, 0.03, ",
            "inertia_kg_m2[2]",
        ),
        ("[airframe]\nthrust_coeff = ", "thrust_coeff"),
        ("[airframe]\ntorque_coeff = ", "torque_coeff"),
        (
            "[airframe]\nmotor_speed_min_rad_s = ",
            "motor_speed_min_rad_s",
        ),
        (
            "[airframe]\nmotor_speed_max_rad_s = ",
            "motor_speed_max_rad_s",
        ),
        ("[airframe]\nmotor_tau_s = ", "motor_tau_s"),
        ("[airframe]\ndrag_coeff = ", "drag_coeff"),
        ("[airframe]\nrotor_drag_per_s = ", "rotor_drag_per_s"),
        ("[airframe]\nrot_damping = ", "rot_damping"),
        ("[airframe]\nradius_m = ", "radius_m"),
        ("[imu]\nrate_hz = ", "imu.rate_hz"),
        ("[imu]\naccel_noise_m_s2 = ", "imu.accel_noise_m_s2"),
        ("[imu]\ngyro_noise_rad_s = ", "imu.gyro_noise_rad_s"),
        (
            "[imu]\naccel_bias_rw_m_s2_sqrt_s = ",
            "imu.accel_bias_rw_m_s2_sqrt_s",
        ),
        (
            "[imu]\ngyro_bias_rw_rad_s_sqrt_s = ",
            "imu.gyro_bias_rw_rad_s_sqrt_s",
        ),
        ("[imu]\naccel_bias_init_m_s2 = ", "imu.accel_bias_init_m_s2"),
        ("[imu]\ngyro_bias_init_rad_s = ", "imu.gyro_bias_init_rad_s"),
        ("[baro]\nrate_hz = ", "baro.rate_hz"),
        ("[baro]\nnoise_m = ", "baro.noise_m"),
        ("[baro]\ndrift_m = ", "baro.drift_m"),
        ("[baro]\ndrift_tau_s = ", "baro.drift_tau_s"),
        ("[mag]\nrate_hz = ", "mag.rate_hz"),
        ("[mag]\nheading_noise_rad = ", "mag.heading_noise_rad"),
        ("[gps]\nrate_hz = ", "gps.rate_hz"),
        ("[gps]\nlatency_s = ", "gps.latency_s"),
        ("[gps]\nsigma_h_m = ", "gps.sigma_h_m"),
        ("[gps]\nsigma_v_m = ", "gps.sigma_v_m"),
        ("[gps]\ntau_s = ", "gps.tau_s"),
        ("[gps]\nwhite_m = ", "gps.white_m"),
        ("[gps]\nvel_sigma_m_s = ", "gps.vel_sigma_m_s"),
        ("[radio]\nrate_hz = ", "radio.rate_hz"),
        ("[radio]\nlos_a = ", "radio.los_a"),
        ("[radio]\nlos_b = ", "radio.los_b"),
        ("[radio]\nsigma_los_db = ", "radio.sigma_los_db"),
        ("[radio]\nsigma_nlos_db = ", "radio.sigma_nlos_db"),
        ("[radio]\nnlos_extra_db = ", "radio.nlos_extra_db"),
        ("[radio]\ncorr_dist_m = ", "radio.corr_dist_m"),
        ("[wind]\nnorth_m_s = ", "wind.north_m_s"),
        ("[wind]\neast_m_s = ", "wind.east_m_s"),
        ("[wind]\ndown_m_s = ", "wind.down_m_s"),
        ("[wind]\ngust_sigma_m_s = ", "wind.gust_sigma_m_s"),
        ("[wind]\ngust_tau_s = ", "wind.gust_tau_s"),
        (
            "[[gbs]]\nid = 1\neast_m = 0.0\nnorth_m = ",
            "gbs[0].north_m",
        ),
        ("[[gbs]]\nid = 1\nnorth_m = 0.0\neast_m = ", "gbs[0].east_m"),
        (
            "[[gbs]]\nid = 1\nlon_deg = 8.5\nlat_deg = ",
            "gbs[0].lat_deg",
        ),
        (
            "[[gbs]]\nid = 1\nlat_deg = 47.3\nlon_deg = ",
            "gbs[0].lon_deg",
        ),
        (
            "[[gbs]]\nid = 1\nnorth_m = 0.0\neast_m = 0.0\nup_m = ",
            "gbs[0].up_m",
        ),
        (
            "[[gbs]]\nid = 1\nnorth_m = 0.0\neast_m = 0.0\np0_dbm = ",
            "gbs[0].p0_dbm",
        ),
        (
            "[[gbs]]\nid = 1\nnorth_m = 0.0\neast_m = 0.0\nalpha = ",
            "gbs[0].alpha",
        ),
        ("[[faults]]\nkind = \"dropout\"\nonset_s = ", "onset_s"),
        (
            "[[faults]]\nkind = \"noise\"\nonset_s = 10\nsigma_m = ",
            "sigma_m",
        ),
        (
            "[[faults]]\nkind = \"intermittent\"\nonset_s = 10\non_s = 1\noff_s = ",
            "off_s",
        ),
        ("[params]\nMPC_XY_CRUISE = ", "params.MPC_XY_CRUISE"),
        ("[params]\nEKF2_GPS_CTRL = ", "params.EKF2_GPS_CTRL"),
    ];
    for (prefix, field) in fields {
        for v in ["inf", "-inf", "nan"] {
            // The inertia is an array: close it.
            let close = if prefix.ends_with(", ") { "]" } else { "" };
            let e = load_err("field.toml", &format!("{prefix}{v}{close}\n"));
            assert!(e.contains(field), "{field} = {v}: {e}");
            assert!(!e.contains("panicked"), "{e}");
        }
    }
}

#[test]
fn physics_and_sensor_rates_out_of_range_name_the_file() {
    let e = load_err("physics.toml", "physics_hz = 50.0\n");
    assert!(
        e.contains("physics_hz") && e.contains("[100, 20000]"),
        "{e}"
    );
    let e = load_err("physics_fast.toml", "physics_hz = 1e9\n");
    assert!(
        e.contains("physics_hz") && e.contains("[100, 20000]"),
        "{e}"
    );
    let e = load_err(
        "gps_rate.toml",
        "physics_hz = 250.0\n[gps]\nrate_hz = 1000.0\n",
    );
    assert!(e.contains("gps.rate_hz") && e.contains("(0, 250]"), "{e}");
}

#[test]
fn fault_onsets_and_periods_out_of_range_are_refused_in_a_scenario() {
    let e = load_err(
        "late.toml",
        "[[faults]]\nkind = \"dropout\"\nonset_s = 1e300\n",
    );
    assert!(
        e.contains("faults[0]") && e.contains("onset_s") && e.contains("[0, 1e6]"),
        "{e}"
    );
    let e = load_err(
        "fast.toml",
        "[[faults]]\nkind = \"intermittent\"\nonset_s = 10\noff_s = 1e-9\non_s = 1e-9\n",
    );
    assert!(
        e.contains("faults[0]") && e.contains("off_s") && e.contains("physics step"),
        "{e}"
    );
    // One physics step (250 Hz: 4 ms) is enough.
    let p = write_scenario(
        "step.toml",
        "physics_hz = 250.0\n[[faults]]\nkind = \"intermittent\"\nonset_s = 10\noff_s = 0.004\non_s = 0.004\n",
    );
    rcaapf::scenario::load(Some(&p)).unwrap();
}

#[test]
fn fault_flags_out_of_range_are_refused_naming_the_flag() {
    let cases: &[(&str, &[&str])] = &[
        (
            "dropout@1e300",
            &["--fault", "dropout@1e300", "onset_s", "[0, 1e6]"],
        ),
        ("dropout@inf", &["--fault", "onset_s"]),
        ("dropout@nan", &["--fault", "onset_s"]),
        (
            "intermittent:1e-9,1e-9@10",
            &["--fault", "off_s", "physics step", "0.004"],
        ),
        (
            "intermittent:1,1e-9@10",
            &["--fault", "on_s", "physics step"],
        ),
    ];
    for (spec, needles) in cases {
        for cmd in ["sim", "fly"] {
            let mut args = vec![cmd, "--fault", spec];
            if cmd == "sim" {
                args.insert(1, "--headless");
            }
            let (code, _, err) = rcaapf(&args);
            assert_eq!(code, 2, "{cmd} --fault {spec}: {err}");
            for n in *needles {
                assert!(
                    err.contains(n),
                    "{cmd} --fault {spec}: {n:?} not in {err:?}"
                );
            }
            assert!(!err.contains("panicked"), "{err}");
        }
    }
}
