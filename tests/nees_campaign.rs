//! The estimator-consistency campaign (`rcaapf campaign nees`): what each estimator claims
//! against its error over flights of the shipped fault-free scenario.

mod common;

use rcaapf::campaign::nees::{self, NeesConfig, NeesFilter};
use rcaapf::companion::CompanionConfig;

fn campaign(companion: CompanionConfig) -> Vec<nees::NeesRow> {
    nees::rows(&samples(companion))
}

fn samples(companion: CompanionConfig) -> Vec<nees::NeesSample> {
    let cfg = NeesConfig {
        runs: 3,
        seed: 1,
        scenarios: vec![("no_fault".into(), common::scenario("no_fault"))],
        dropout_onset_s: 40.0,
        interval_s: 1.0,
        companion,
    };
    nees::run(&cfg).expect("flies")
}

fn row(rows: &[nees::NeesRow], f: NeesFilter) -> &nees::NeesRow {
    rows.iter()
        .find(|r| r.filter == f)
        .unwrap_or_else(|| panic!("no {} row", f.name()))
}

#[test]
fn the_gps_aided_filters_claim_what_they_err_and_every_estimator_is_measured() {
    // Given three fault-free flights and three with a GPS dropout at 40 s, when every filter
    // is compared with the truth each second in flight, then the GPS-aided filters' mean
    // horizontal NEES per degree of freedom lies near 1 (consistent), the recovery filter
    // without GPS claims about its error, and the RSS snapshot has samples of its own.
    let all = samples(CompanionConfig::default());
    let rows = nees::rows(&all);
    // The figure draws the GPS-free filter's error and claimed sigma, one pair of lines.
    let chart = nees::gps_free_chart(&all, &["no_fault".to_string()]);
    assert_eq!(
        chart.series.len(),
        2,
        "{:?}",
        chart.series.iter().map(|s| &s.label).collect::<Vec<_>>()
    );
    assert!(chart
        .series
        .iter()
        .all(|s| s.points.len() > 30 && s.points.iter().all(|p| p.1 > 0.0)));
    for f in [NeesFilter::GpsAided, NeesFilter::RecoveryAided] {
        let r = row(&rows, f);
        assert_eq!(r.runs, 3, "{r:?}");
        assert!(r.samples > 300, "{r:?}");
        assert!(
            (0.6..1.6).contains(&r.pos_h_nees_per_dof),
            "{}: horizontal NEES/dof {:.2}",
            f.name(),
            r.pos_h_nees_per_dof
        );
        assert!((0.5..2.0).contains(&r.rms_err_m), "{r:?}");
    }
    let free = row(&rows, NeesFilter::RecoveryGpsFree);
    assert_eq!(free.runs, 3, "{free:?}");
    assert!(free.samples > 100, "{free:?}");
    // Without GPS in calm air the wind walks at the calm 0.01 m/s/sqrt(s) and the accelerometer
    // bias at 0.001: the claim is within 3 times the error, NEES/dof above 0.3 (with both
    // walks at 0.02 and 0.003 it is 3.7 times, NEES/dof 0.23).
    assert!(
        (0.3..2.0).contains(&free.pos_h_nees_per_dof),
        "recovery without GPS: horizontal NEES/dof {:.2}",
        free.pos_h_nees_per_dof
    );
    assert!(free.rms_sigma_m < 3.0 * free.rms_err_m, "{free:?}");
    // The snapshot fix, with eq. (1)'s LOS/NLOS mixture moment-matched per reading, claims a
    // covariance within a few times its error (taking every link as LOS it understates it
    // about 28 times in NEES).
    let snap = row(&rows, NeesFilter::RssSnapshot);
    assert!(snap.samples > 1000, "{snap:?}");
    assert!(
        (0.5..4.0).contains(&snap.pos_h_nees_per_dof),
        "rss snapshot: horizontal NEES/dof {:.2}",
        snap.pos_h_nees_per_dof
    );
}

#[test]
fn a_gps_filter_told_the_fix_is_better_than_it_is_is_found_over_confident() {
    // Given the monitor's filter told the receiver's slow error is a tenth of what it is,
    // then its NEES lands far above the band.
    let mut c = CompanionConfig::default();
    c.nav.gps_gm_sigma_h_m *= 0.1;
    c.nav.gps_white_m *= 0.1;
    let rows = campaign(c);
    let r = row(&rows, NeesFilter::GpsAided);
    assert!(r.pos_h_nees_per_dof > 5.0, "{r:?}");
    assert!(r.above_band > 0.5, "{r:?}");
}
