//! `rcaapf::fly::fly_forked`: flights that share their fault-free beginning (flown once, the
//! whole in-process loop copied at each onset) are, bit for bit, the flights `fly` flies from
//! the start with the same fault. The fault campaign counts its missions on this.

mod common;

use common::default_scenario;
use rcaapf::companion::CompanionConfig;
use rcaapf::fly::{fly, fly_forked, fly_forked_variants, FlyError, FlyReport};
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

/// Everything the report says, to the last bit of every float.
fn bits(r: &FlyReport) -> String {
    serde_json::to_string(r).expect("serializes")
}

fn from_the_start(base: &SimConfig, companion: &CompanionConfig, f: &GpsFault) -> FlyReport {
    let mut cfg = base.clone();
    cfg.faults.push(f.clone());
    fly(cfg, companion.clone(), 10.0, 0.0, false)
        .expect("flies")
        .0
}

/// Every kind, onsets unsorted, two at the same instant, one at the start and one after the
/// flight has ended.
fn faults() -> Vec<GpsFault> {
    vec![
        GpsFault::Delay {
            onset_s: 71.3,
            delay_s: 4.0,
        },
        GpsFault::Offset {
            onset_s: 45.0,
            north_m: 3.0,
            east_m: 28.0,
            down_m: 0.0,
        },
        GpsFault::Freeze { onset_s: 45.0 },
        GpsFault::Drift {
            onset_s: 52.25,
            north_m_s: -0.3,
            east_m_s: 0.6,
            down_m_s: 0.0,
        },
        GpsFault::Noise {
            onset_s: 33.0,
            sigma_m: 12.0,
        },
        GpsFault::Dropout { onset_s: 0.0 },
        GpsFault::Intermittent {
            onset_s: 90.0,
            off_s: 2.0,
            on_s: 3.0,
        },
        GpsFault::DriftToward {
            onset_s: 64.0,
            target_north_m: 200.0,
            target_east_m: 40.0,
            speed_m_s: 1.0,
        },
        GpsFault::Offset {
            onset_s: 900.0,
            north_m: 30.0,
            east_m: 0.0,
            down_m: 0.0,
        },
    ]
}

#[test]
fn forked_flights_are_the_flights_flown_from_the_start() {
    let mut base = default_scenario();
    base.faults.clear();
    base.seed = 7;
    let companion = CompanionConfig::default();
    let faults = faults();
    let forked = fly_forked(base.clone(), companion.clone(), 10.0, &faults).expect("flies");
    assert_eq!(forked.len(), faults.len());
    let mut outcomes = std::collections::BTreeSet::new();
    for (f, (r, _)) in faults.iter().zip(&forked) {
        let alone = from_the_start(&base, &companion, f);
        assert_eq!(bits(r), bits(&alone), "{f}");
        assert_eq!(r.fault_onset_s, Some(f.onset_s()));
        outcomes.insert((r.reached_goal, r.detected_kind));
    }
    // The flights differ (the copies are not one flight reported nine times): several
    // detectors fired, and the fault after the landing was never seen.
    assert!(outcomes.len() >= 4, "{outcomes:?}");
    assert_eq!(forked[8].0.detection_time_s, None);
    assert!(forked[8].0.reached_goal);
}

#[test]
fn forks_keep_the_configuration_s_own_faults_and_the_companion_s_settings() {
    // A fault of the scenario acts in every flight, before and after the forks' onsets.
    let mut base = default_scenario();
    base.faults = vec![GpsFault::Noise {
        onset_s: 80.0,
        sigma_m: 2.0,
    }];
    base.seed = 3;
    let companion = CompanionConfig {
        recovery: false,
        ..CompanionConfig::default()
    };
    let faults = [
        GpsFault::Offset {
            onset_s: 100.0,
            north_m: 0.0,
            east_m: -25.0,
            down_m: 0.0,
        },
        GpsFault::Freeze { onset_s: 50.0 },
    ];
    let forked = fly_forked(base.clone(), companion.clone(), 10.0, &faults).expect("flies");
    for (f, (r, _)) in faults.iter().zip(&forked) {
        assert_eq!(bits(r), bits(&from_the_start(&base, &companion, f)), "{f}");
        assert!(!r.recovery);
        assert_eq!(r.summary.gps_faults.len(), 2);
    }
    assert_eq!(forked[0].0.fault_onset_s, Some(80.0));
}

#[test]
fn forks_with_and_without_recovery_share_the_beginning() {
    // The companion's `recovery` matters only from its first alarm on: copies taken before any
    // alarm are set to their own; the reports are fly's with that setting.
    let mut base = default_scenario();
    base.faults.clear();
    base.seed = 11;
    let companion = CompanionConfig::default();
    let offset = GpsFault::Offset {
        onset_s: 58.0,
        north_m: 0.0,
        east_m: 30.0,
        down_m: 0.0,
    };
    let freeze = GpsFault::Freeze { onset_s: 47.5 };
    let variants = vec![
        (offset.clone(), true),
        (offset.clone(), false),
        (freeze.clone(), false),
        (freeze.clone(), true),
    ];
    let check = |base: &SimConfig, variants: &[(GpsFault, bool)]| {
        let forked =
            fly_forked_variants(base.clone(), companion.clone(), 10.0, variants).expect("flies");
        for ((f, rec), (r, _)) in variants.iter().zip(&forked) {
            let comp = CompanionConfig {
                recovery: *rec,
                ..companion.clone()
            };
            assert_eq!(bits(r), bits(&from_the_start(base, &comp, f)), "{f} {rec}");
            assert_eq!(r.recovery, *rec);
        }
        forked
    };
    let forked = check(&base, &variants);
    // Recovery decides the outcome here: the same offset is flown home with it, not without.
    assert!(forked[0].0.reached_goal && !forked[1].0.reached_goal);
    // A beginning with an alarm (the scenario's own dropout at 20 s, taken over): the copies
    // whose setting differs from the beginning's fly from the start, with the same result.
    let mut alarmed = base.clone();
    alarmed.faults = vec![GpsFault::Dropout { onset_s: 20.0 }];
    let forked = check(&alarmed, &variants);
    assert!(forked.iter().all(|(r, _)| r.detection_time_s.is_some()));
    // Copies taken inside a dropout's grace (the scenario's dropout at 40 s, the grace 4 s)
    // and after an intermittent receiver's first gap has ended (2 s off from 40 s, 4 s on):
    // the companion has seen an alarm it has not acted on, and with recovery off it would
    // have acted on it at once.
    let offset_at = |onset_s: f64| GpsFault::Offset {
        onset_s,
        north_m: 0.0,
        east_m: 30.0,
        down_m: 0.0,
    };
    let in_grace: Vec<_> = [41.0, 42.0, 43.0]
        .iter()
        .flat_map(|&t| [(offset_at(t), true), (offset_at(t), false)])
        .collect();
    let mut dropout = base.clone();
    dropout.faults = vec![GpsFault::Dropout { onset_s: 40.0 }];
    check(&dropout, &in_grace);
    let after_gap: Vec<_> = [42.6, 43.5, 45.0]
        .iter()
        .flat_map(|&t| [(offset_at(t), true), (offset_at(t), false)])
        .collect();
    let mut intermittent = base.clone();
    intermittent.faults = vec![GpsFault::Intermittent {
        onset_s: 40.0,
        off_s: 2.0,
        on_s: 4.0,
    }];
    check(&intermittent, &after_gap);
}

#[test]
fn an_invalid_fault_is_refused_by_name_before_anything_flies() {
    let e = fly_forked(
        default_scenario(),
        CompanionConfig::default(),
        10.0,
        &[GpsFault::Delay {
            onset_s: 10.0,
            delay_s: -1.0,
        }],
    )
    .expect_err("a negative delay");
    assert!(matches!(e, FlyError::Variant { index: 0, .. }), "{e:?}");
    assert!(e.to_string().contains("delay"), "{e}");
}
