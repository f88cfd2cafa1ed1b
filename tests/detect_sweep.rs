//! `rcaapf campaign detection`: the detection delay against the fault's size, its JSON lines
//! and figure, and the checks of its flags.

mod common;

use common::{plans_dir, rcaapf, scratch_dir};

#[test]
fn the_sweep_tables_every_size_and_writes_its_draws_and_figure() {
    let dir = scratch_dir("detect_sweep");
    let (json, svg) = (dir.join("draws.jsonl"), dir.join("sweep.svg"));
    let free = plans_dir().join("no_fault.toml");
    let (code, out, err) = rcaapf(&[
        "campaign",
        "detection",
        "--runs",
        "1",
        "--kinds",
        "offset,drift",
        "--fault-free",
        free.to_str().unwrap(),
        "--fault-free-runs",
        "1",
        "--json",
        json.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let rows: Vec<Vec<String>> = out
        .lines()
        .filter(|l| l.starts_with("| offset") || l.starts_with("| drift"))
        .map(|l| l.split('|').map(|c| c.trim().to_string()).collect())
        .collect();
    assert_eq!(rows.len(), 6 + 7, "{out}");
    // A 20 m offset is caught on the first faulty fix, with the fix 20 m off.
    let r20 = rows
        .iter()
        .find(|r| r[1] == "offset" && r[2] == "20")
        .expect("20 m row");
    assert_eq!(r20[5], "1", "{r20:?}");
    let delay: f64 = r20[6].parse().expect("a delay");
    assert!(delay < 0.5, "{r20:?}");
    assert_eq!(r20[9], "20.0");
    // The bound falls as the drag grows.
    let bound = |size: &str| -> f64 {
        rows.iter()
            .find(|r| r[1] == "drift" && r[2] == size)
            .unwrap()[8]
            .parse()
            .unwrap()
    };
    assert!(bound("0.05") > bound("0.5") && bound("0.5") > 0.0);
    assert!(out.contains("| no_fault | 1 |"), "{out}");
    let lines = std::fs::read_to_string(&json).expect("draws written");
    assert_eq!(lines.lines().count(), 13 + 1);
    for l in lines.lines() {
        serde_json::from_str::<serde_json::Value>(l).expect("JSON");
    }
    let figure = std::fs::read_to_string(&svg).expect("figure written");
    assert_eq!(
        figure.matches("<svg").count(),
        3,
        "two charts in one document"
    );
}

#[test]
fn bad_flags_are_refused_naming_them() {
    for (args, wanted) in [
        (vec!["--onset", "5,100"], "--onset \"5,100\""),
        (vec!["--onset", "60,inf"], "--onset \"60,inf\""),
        (vec!["--kinds", "bogus"], "--kinds: unknown kind \"bogus\""),
        (vec!["--runs", "0"], "--runs 0: must be in 1..=10000"),
        (
            vec!["--link-loss", "1.5"],
            "--link-loss = 1.5: must be a finite number in [0, 1)",
        ),
    ] {
        let mut a = vec!["campaign", "detection"];
        a.extend(args.iter());
        let (code, _, err) = rcaapf(&a);
        assert_ne!(code, 0, "{args:?}");
        assert!(err.contains(wanted), "{args:?}: {err}");
    }
}

#[test]
fn the_false_alarms_are_flown_over_the_lossy_link_asked_for_and_named() {
    let dir = scratch_dir("detect_sweep_lossy");
    let json = dir.join("draws.jsonl");
    let free = plans_dir().join("no_fault.toml");
    let (code, out, err) = rcaapf(&[
        "campaign",
        "detection",
        "--runs",
        "1",
        "--kinds",
        "freeze",
        "--fault-free",
        free.to_str().unwrap(),
        "--fault-free-runs",
        "1",
        "--link-loss",
        "0.2",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("; link loss 0.2 dup 0 reorder 0 delay 0 s"),
        "{out}"
    );
    let lines = std::fs::read_to_string(&json).expect("draws written");
    let free: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON"))
        .filter(|v: &serde_json::Value| v.get("false_alarm").is_some())
        .collect();
    assert_eq!(free.len(), 1, "{lines}");
    let f = &free[0];
    // The flight named by its seed, and its alarm (if any) by test and time.
    assert!(f["sim_seed"].as_u64().is_some(), "{f}");
    assert_eq!(
        f["alarm_kind"].is_null(),
        !f["false_alarm"].as_bool().unwrap(),
        "{f}"
    );
    assert_eq!(f["alarm_t_s"].is_null(), f["alarm_kind"].is_null(), "{f}");
}
