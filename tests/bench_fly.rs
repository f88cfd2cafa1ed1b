//! `rcaapf bench fly`: the layered timing of a full in-process mission runs, prints its
//! three layers, a split that adds up to the whole, and a CRC that agrees with mavlink_core's
//! on every frame the vehicle sent.

mod common;

use common::rcaapf;

#[test]
fn bench_fly_prints_layers_a_whole_split_and_an_agreeing_crc() {
    // Given the built-in scenario, when one repetition of each layer runs...
    let (code, text, err) = rcaapf(&["bench", "fly", "--reps", "1"]);
    assert_eq!(code, 0, "{text}\n{err}");
    // ...then it names the three layers and the baseline...
    for label in [
        "1 SITL alone",
        "2 SITL + MAVLink",
        "3 full mission",
        "full / SITL alone",
    ] {
        assert!(text.contains(label), "missing {label:?} in:\n{text}");
    }
    // ...the three shares of the split add up to 100 %...
    let shares: Vec<f64> = text
        .lines()
        .filter(|l| l.trim_end().ends_with('%'))
        .filter_map(|l| l.split_whitespace().rev().nth(1)?.parse().ok())
        .collect();
    assert_eq!(shares.len(), 3, "{text}");
    let total: f64 = shares.iter().sum();
    assert!((total - 100.0).abs() < 0.5, "shares {shares:?} in:\n{text}");
    // ...and the sliced CRC agreed with mavlink_core's on every frame.
    assert!(text.contains("same CRC on every frame: true"), "{text}");
}
