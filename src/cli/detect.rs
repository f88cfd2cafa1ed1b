//! `rcaapf detect --truth-csv FILE` (the GPS monitor over a flight log) and `rcaapf bench detect`
//! (detection delay per fault kind and magnitude, false alarms per hour, on the SITL's sensor
//! models).
//!
//! The logs are read by [`crate::detect::log`] and replayed by [`crate::detect::replay`]; the
//! simulated flights are [`crate::detect::flight`]'s.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;
use rayon::prelude::*;
use rcaapf_sim::faults::GpsFault;

use crate::detect::flight::{
    load_scenario, monitor_flight, nav_params_for, FlightError, FlightReport,
};
use crate::detect::log::{read_tlog, read_truth_csv, tlog_frames, LogError, TruthCsv};
use crate::detect::monitor::MonitorParams;
use crate::detect::replay::CsvReplay;
use crate::detect::stats::cusum_delay_limit_samples;
use crate::localize::Gbs;

/// Arguments of `rcaapf bench detect`.
#[derive(clap::Args, Debug)]
pub struct BenchDetectArgs {
    /// Scenario whose world, mission and sensor models the flights use (its faults are replaced).
    #[arg(long, default_value = "mission_plans/default.toml")]
    pub scenario: PathBuf,
    /// Flights per fault kind and magnitude.
    #[arg(long, default_value_t = 20)]
    pub flights: usize,
    /// Hours of fault-free flight for the false-alarm rate.
    #[arg(long, default_value_t = 10.0, value_parser = super::flags::number_in(0.0, 1e4))]
    pub hours: f64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Entry point of `rcaapf bench detect`.
///
/// # Errors
/// An unreadable scenario, or a failure to write stdout.
pub fn bench(args: BenchDetectArgs) -> anyhow::Result<ExitCode> {
    let base = load_scenario(&args.scenario)?;
    let onset = 60.0;
    let cases: Vec<(&str, GpsFault)> = vec![
        (
            "offset 20 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 0.0,
                east_m: 20.0,
                down_m: 0.0,
            },
        ),
        (
            "offset 5 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 5.0,
                east_m: 0.0,
                down_m: 0.0,
            },
        ),
        (
            "offset 2 m",
            GpsFault::Offset {
                onset_s: onset,
                north_m: 2.0,
                east_m: 0.0,
                down_m: 0.0,
            },
        ),
        ("freeze", GpsFault::Freeze { onset_s: onset }),
        (
            "drift 1 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.0,
                east_m_s: 1.0,
                down_m_s: 0.0,
            },
        ),
        (
            "drift 0.5 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.0,
                east_m_s: 0.5,
                down_m_s: 0.0,
            },
        ),
        (
            "drift 0.2 m/s",
            GpsFault::Drift {
                onset_s: onset,
                north_m_s: 0.2,
                east_m_s: 0.0,
                down_m_s: 0.0,
            },
        ),
        (
            "delay 5 s",
            GpsFault::Delay {
                onset_s: onset,
                delay_s: 5.0,
            },
        ),
        ("dropout", GpsFault::Dropout { onset_s: onset }),
        (
            "noise 5 m",
            GpsFault::Noise {
                onset_s: onset,
                sigma_m: 5.0,
            },
        ),
    ];
    let params = MonitorParams::default();
    let mut out = std::io::stdout().lock();
    writeln!(out, "# rcaapf bench detect: scenario {}, {} flights per row, fault onset {onset} s, seeds from {}", args.scenario.display(), args.flights, args.seed)?;
    writeln!(out, "| fault | detected | median delay s | p95 delay s | max delay s | first alarm kinds | median onset error s |")?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    for (name, fault) in &cases {
        let results: Vec<Result<FlightReport, FlightError>> = (0..args.flights as u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = args.seed + i;
                c.faults = vec![fault.clone()];
                monitor_flight(c, params, true, onset + 60.0)
            })
            .collect();
        let mut delays = Vec::new();
        let mut onset_err = Vec::new();
        let mut kinds: Vec<&str> = Vec::new();
        let mut early = 0;
        for r in results {
            let r = r?;
            match r.alarms.first() {
                Some(a) if a.t_detect_s >= onset => {
                    delays.push(a.t_detect_s - onset);
                    onset_err.push(a.t_onset_est_s - onset);
                    if !kinds.contains(&a.kind.name()) {
                        kinds.push(a.kind.name());
                    }
                }
                Some(_) => early += 1,
                None => {}
            }
        }
        delays.sort_by(f64::total_cmp);
        onset_err.sort_by(f64::total_cmp);
        let detected = format!(
            "{}/{}{}",
            delays.len(),
            args.flights,
            if early > 0 {
                format!(" ({early} early)")
            } else {
                String::new()
            }
        );
        writeln!(
            out,
            "| {name} | {detected} | {:.2} | {:.2} | {:.2} | {} | {:.2} |",
            percentile(&delays, 0.5),
            percentile(&delays, 0.95),
            delays.last().copied().unwrap_or(f64::NAN),
            kinds.join(", "),
            percentile(&onset_err, 0.5),
        )?;
    }
    // Fault-free hours.
    let mut total_s = 0.0;
    let mut false_alarms = Vec::new();
    let mut seed = args.seed + 10_000;
    while total_s < args.hours * 3600.0 {
        let batch: Vec<Result<FlightReport, FlightError>> = (0..8u64)
            .into_par_iter()
            .map(|i| {
                let mut c = base.clone();
                c.seed = seed + i;
                c.faults.clear();
                monitor_flight(c, params, false, f64::INFINITY)
            })
            .collect();
        seed += 8;
        for r in batch {
            let r = r?;
            total_s += r.monitored_s;
            false_alarms.extend(r.alarms.iter().map(|a| (r.end_s, *a)));
        }
    }
    let hours = total_s / 3600.0;
    writeln!(out)?;
    writeln!(
        out,
        "# fault-free: {hours:.1} h monitored over {} flights, {} false alarms ({:.3} per hour)",
        seed - args.seed - 10_000,
        false_alarms.len(),
        false_alarms.len() as f64 / hours.max(1e-9)
    )?;
    for (_, a) in false_alarms.iter().take(10) {
        writeln!(
            out,
            "#   false alarm: {} at {:.2} s, statistic {:.1} > {:.1}",
            a.kind.name(),
            a.t_detect_s,
            a.statistic,
            a.threshold
        )?;
    }
    // The CUSUM limit beside the measurements: ln(ARL)/KL fixes for the 20 m offset in the
    // innovation's sigma, and for a 1 sigma shift.
    let arl = 3600.0 * 10.0;
    writeln!(
        out,
        "# CUSUM limit ln(ARL)/KL at 10 Hz, ARL = 1 h: e/sigma = 1: {:.2} s, 2: {:.2} s, 5: {:.2} s; paper: 10.45-16.32 s",
        cusum_delay_limit_samples(1.0, 1.0, arl) / 10.0,
        cusum_delay_limit_samples(2.0, 1.0, arl) / 10.0,
        cusum_delay_limit_samples(5.0, 1.0, arl) / 10.0
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `rcaapf detect`.
#[derive(clap::Args, Debug)]
pub struct DetectArgs {
    /// Truth CSV of `rcaapf sim --headless --truth-csv` (only its sensed columns are read).
    #[arg(long, conflicts_with = "tlog", required_unless_present = "tlog")]
    pub truth_csv: Option<PathBuf>,
    /// A MAVLink .tlog (`rcaapf sim --tlog`, `rcaapf fly`'s flight.tlog, or any ground
    /// station's), replayed through the companion's monitor: the vehicle's GPS_RAW_INT,
    /// HIGHRES_IMU, ATTITUDE_QUATERNION, HOME_POSITION and RCAAPF_GBS / RCAAPF_RSS frames.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// Scenario the log was flown in (GBS sites for the RSS columns, sensor models). Without it
    /// the RSS columns are ignored and default sensor models assumed.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
}

/// `rcaapf detect --tlog`: alarms of the companion's GPS monitor over a recorded flight, as
/// JSON lines, one per alarm (the monitor latches one per kind; it rewinds on the first).
fn run_tlog(path: &Path) -> anyhow::Result<ExitCode> {
    use crate::companion::{Companion, CompanionConfig, Event};
    let bytes = read_tlog(path)?;
    let frames = tlog_frames(&bytes).map_err(|fault| LogError::Tlog {
        file: path.to_path_buf(),
        fault,
    })?;
    let mut comp = Companion::new(CompanionConfig {
        recovery: false,
        detect_only: true,
        ..CompanionConfig::default()
    });
    for f in frames {
        comp.handle_datagram(f);
        comp.poll();
        while comp.poll_transmit().is_some() {}
        for ev in comp.drain_events() {
            if let Event::FaultDetected { alarm, .. } | Event::Alarm { alarm, .. } = ev.event {
                let mut o = serde_json::Map::new();
                o.insert("kind".into(), alarm.kind.into());
                o.insert("t_detect_s".into(), alarm.detect_s.into());
                o.insert("t_onset_est_s".into(), alarm.onset_s.into());
                o.insert("statistic".into(), alarm.statistic.into());
                println!("{}", serde_json::Value::Object(o));
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Entry point of `rcaapf detect`: prints one JSON object per alarm.
///
/// # Errors
/// An unreadable or malformed CSV (missing column, unparsable number), named with its line.
pub fn run(args: DetectArgs) -> anyhow::Result<ExitCode> {
    if let Some(t) = &args.tlog {
        return run_tlog(t);
    }
    let Some(file) = args.truth_csv.as_ref() else {
        bail!("give --truth-csv FILE or --tlog FILE");
    };
    let text = read_truth_csv(file)?;
    let (config, gbs) = match &args.scenario {
        Some(p) => {
            let c = load_scenario(p)?;
            let g: Vec<Gbs> = c.world.gbs.clone();
            (Some(c), g)
        }
        None => (None, Vec::new()),
    };
    let nav_params = config.as_ref().map(nav_params_for).unwrap_or_default();
    let csv = TruthCsv::parse(file, &text, &gbs)?;
    let mut replay = CsvReplay::new(&csv, nav_params, gbs);
    let mut out = std::io::stdout().lock();
    for row in csv.rows() {
        for a in replay.row(&row)? {
            serde_json::to_writer(
                &mut out,
                &serde_json::json!({
                    "kind": a.kind.name(),
                    "t_detect_s": a.t_detect_s,
                    "t_onset_est_s": a.t_onset_est_s,
                    "statistic": a.statistic,
                    "threshold": a.threshold,
                }),
            )?;
            writeln!(out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
