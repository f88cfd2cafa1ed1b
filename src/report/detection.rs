//! The report's Table 2: how long the GPS monitor takes to flag a fault, against the paper's
//! 10.45 s and 16.32 s, with the monitor of `rcaapf bench detect`
//! ([`crate::cli::detect::monitor_flight`]: the scripted headless flight of a scenario and the
//! companion's [`crate::detect::monitor::GpsMonitor`] on its sensor streams), and the CUSUM limit
//! `ln(ARL) / KL` (Lorden 1971) beside it.

use rayon::prelude::*;
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

use crate::detect::flight::{monitor_flight, FlightReport};
use crate::detect::monitor::MonitorParams;
use crate::detect::stats::cusum_delay_limit_samples;

use super::markdown::{opt, table};
use super::{Headline, ReportError, Section};

/// The onset of every case (s).
pub const ONSET_S: f64 = 60.0;

/// The paper's Table 2: detection delay on two machines (s).
pub const PAPER_DELAYS_S: [(&str, f64); 2] = [
    ("Apple M1 Max, 10-core CPU", 10.45),
    ("Intel Core i9, 2.4 GHz 8-core", 16.32),
];

/// The faults of the table: the paper's attack (a 25 m offset) first.
pub fn cases() -> Vec<(&'static str, GpsFault)> {
    let offset = |north_m: f64, east_m: f64| GpsFault::Offset {
        onset_s: ONSET_S,
        north_m,
        east_m,
        down_m: 0.0,
    };
    vec![
        ("offset 25 m (the paper's attack)", offset(0.0, 25.0)),
        ("offset 5 m", offset(5.0, 0.0)),
        (
            "drift 0.5 m/s",
            GpsFault::Drift {
                onset_s: ONSET_S,
                north_m_s: 0.0,
                east_m_s: 0.5,
                down_m_s: 0.0,
            },
        ),
        ("freeze", GpsFault::Freeze { onset_s: ONSET_S }),
        (
            "delay 5 s",
            GpsFault::Delay {
                onset_s: ONSET_S,
                delay_s: 5.0,
            },
        ),
        ("dropout", GpsFault::Dropout { onset_s: ONSET_S }),
        (
            "noise 5 m",
            GpsFault::Noise {
                onset_s: ONSET_S,
                sigma_m: 5.0,
            },
        ),
    ]
}

/// The CUSUM delay limit of a step of `shift_m` in GPS noise of `sigma_m` at `rate_hz`, with
/// one false alarm per hour: `ln(ARL) / KL` samples, at least one (the first faulty fix, which
/// arrives at the onset: a delay of 0 s), so `(max(ln(ARL) / KL, 1) - 1) / rate` (s).
pub fn cusum_limit_s(shift_m: f64, sigma_m: f64, rate_hz: f64) -> f64 {
    let arl = 3600.0 * rate_hz;
    (cusum_delay_limit_samples(shift_m, sigma_m, arl).max(1.0) - 1.0) / rate_hz
}

fn monitor(
    name: &str,
    cfg: SimConfig,
    stop_at_first: bool,
    max_s: f64,
) -> Result<FlightReport, ReportError> {
    monitor_flight(cfg, MonitorParams::default(), stop_at_first, max_s).map_err(|source| {
        ReportError::Monitor {
            scenario: name.to_string(),
            source,
        }
    })
}

/// Flies the cases (`flights` each, seeds `seed..`) and `hours` of fault-free flight, and
/// writes the section. `campaign_offset_delays_s`: the fault campaign's delays of offsets of
/// 20 m or more (full missions with the companion).
///
/// # Errors
/// [`ReportError::Monitor`] when the simulator refuses the scenario.
pub fn section(
    scenario: &(String, SimConfig),
    flights: usize,
    hours: f64,
    seed: u64,
    campaign_offset_delays_s: &[f64],
    size: &str,
) -> Result<Section, ReportError> {
    let t0 = std::time::Instant::now();
    let (name, base) = scenario;
    let gps = &base.gps;
    let sigma_m = (gps.sigma_h_m.powi(2) + gps.white_m.powi(2))
        .sqrt()
        .max(0.05);
    let mut rows = Vec::new();
    let mut paper_attack = None;
    for (k, (label, fault)) in cases().into_iter().enumerate() {
        let reports = (0..flights as u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = seed + i;
                c.faults = vec![fault.clone()];
                monitor(name, c, true, ONSET_S + 60.0)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut delays = Vec::new();
        let mut early = 0;
        let mut kinds: Vec<&str> = Vec::new();
        for r in &reports {
            match r.alarms.first() {
                Some(a) if a.t_detect_s >= ONSET_S => {
                    delays.push(a.t_detect_s - ONSET_S);
                    if !kinds.contains(&a.kind.name()) {
                        kinds.push(a.kind.name());
                    }
                }
                Some(_) => early += 1,
                None => {}
            }
        }
        let median = crate::campaign::faults::median(&delays);
        let limit = match fault {
            GpsFault::Offset {
                north_m, east_m, ..
            } => Some(cusum_limit_s(north_m.hypot(east_m), sigma_m, gps.rate_hz)),
            _ => None,
        };
        if k == 0 {
            paper_attack = Some((median, limit));
        }
        rows.push(vec![
            label.to_string(),
            format!(
                "{}/{}{}",
                delays.len(),
                flights,
                if early > 0 {
                    format!(" ({early} early)")
                } else {
                    String::new()
                }
            ),
            opt(median, 2),
            opt(crate::campaign::faults::percentile(&delays, 0.95), 2),
            opt(delays.iter().copied().reduce(f64::max), 2),
            if kinds.is_empty() {
                "-".into()
            } else {
                kinds.join(", ")
            },
            opt(limit, 2),
        ]);
    }
    // Fault-free flights for the false-alarm rate.
    let (mut monitored_s, mut false_alarms, mut n_free) = (0.0, 0usize, 0u64);
    while monitored_s < hours * 3600.0 {
        let batch = (0..8u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = seed + 10_000 + n_free + i;
                c.faults.clear();
                monitor(name, c, false, f64::INFINITY)
            })
            .collect::<Result<Vec<_>, _>>()?;
        n_free += 8;
        for r in batch {
            monitored_s += r.monitored_s;
            false_alarms += r.alarms.len();
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let command = format!("rcaapf bench detect --flights {flights} --hours {hours} --seed {seed}");
    let mut md = format!(
        "## Table 2: detection delay\n\n\
         Size `{size}`: {flights} flights per fault, fault onset {ONSET_S} s, seeds {seed}.., \
         {hours} h of fault-free flight; measured in {wall_s:.1} s. Command: `{command}` (the \
         same monitor and flights; it has a few more cases).\n\n\
         The paper measures the time from the first faulty GPS sample to the alarm, ten runs per \
         machine, and finds it depends on the computer. Here the monitor runs in simulated time \
         on the scenario `{name}` (scripted flight, the companion's GPS monitor on IMU, baro, \
         GPS and RSS), so the delay is the same on any machine. The limit is the CUSUM bound \
         `ln(ARL) / KL` (Lorden 1971) for a step of the offset's size in the receiver's noise \
         ({sigma_m:.2} m at {} Hz, one false alarm per hour) in samples, the first faulty fix \
         (at the onset, 0 s) counting as the first.\n\n\
         Paper:\n\n",
        gps.rate_hz
    );
    md.push_str(&table(
        &["machine", "delay s"],
        "lr",
        &PAPER_DELAYS_S
            .iter()
            .map(|(m, d)| vec![m.to_string(), format!("{d:.2}")])
            .collect::<Vec<_>>(),
    ));
    md.push_str("\nOurs:\n\n");
    md.push_str(&table(
        &[
            "fault",
            "detected",
            "median delay s",
            "p95 delay s",
            "max delay s",
            "first alarm kinds",
            "CUSUM limit s",
        ],
        "lrrrrlr",
        &rows,
    ));
    let hours_done = monitored_s / 3600.0;
    md.push_str(&if n_free == 0 {
        format!("\nFalse alarms: not measured at size `{size}` (no fault-free hours).\n")
    } else {
        format!(
            "\nFalse alarms: {false_alarms} in {hours_done:.1} h monitored over {n_free} \
             fault-free flights ({:.3} per hour).\n",
            false_alarms as f64 / hours_done.max(1e-9)
        )
    });
    let campaign_median = crate::campaign::faults::median(campaign_offset_delays_s);
    md.push_str(&format!(
        "\nIn full missions with the companion (the fault campaign above), offsets of 20 m or \
         more: {} detected, median delay {} s.\n\n",
        campaign_offset_delays_s.len(),
        opt(campaign_median, 2)
    ));
    let (median, limit) = paper_attack.unwrap_or((None, None));
    Ok(Section {
        markdown: md,
        figures: Vec::new(),
        headline: vec![Headline {
            quantity: "detection delay of a 25 m GPS offset (median)".into(),
            ours: format!("{} s", opt(median, 2)),
            paper: "10.45 s / 16.32 s".into(),
            limit: format!("{} s (CUSUM ln(ARL)/KL)", opt(limit, 2)),
            command,
        }],
    })
}
