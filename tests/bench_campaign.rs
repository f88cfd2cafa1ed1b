//! `rcaapf bench campaign`: the forked groups and the missions flown from the start give the
//! same reports, and the groups fly fewer simulated seconds (deterministic; the times it prints
//! are not asserted).

mod common;

use common::rcaapf;

#[test]
fn bench_campaign_agrees_with_the_baseline_and_flies_less() {
    let (code, text, err) = rcaapf(&["bench", "campaign", "--runs", "1", "--seed", "5"]);
    assert_eq!(code, 0, "{text}\n{err}");
    assert!(text.contains("same reports bit for bit: true"), "{text}");
    for label in [
        "from the start (baseline)",
        "forked groups",
        "forked / baseline",
    ] {
        assert!(text.contains(label), "missing {label:?} in:\n{text}");
    }
    // Seven missions share one beginning: the groups fly well under what seven flights do.
    let ratio: f64 = text
        .lines()
        .find_map(|l| l.split("simulated seconds ").nth(1)?.trim().parse().ok())
        .expect("simulated seconds ratio");
    assert!(ratio > 0.2 && ratio < 0.9, "{ratio} in:\n{text}");
}

#[test]
fn bench_campaign_refuses_zero_runs() {
    let (code, _, err) = rcaapf(&["bench", "campaign", "--runs", "0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--runs"), "{err}");
}
