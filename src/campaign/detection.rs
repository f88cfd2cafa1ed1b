//! The detection sweep (`rcaapf campaign detection`): the detection delay (median and 95th
//! percentile) against the fault's size for each kind (offset in m, drag in m/s, ramp in
//! m/s^2, freeze, delay in s), the CUSUM bound `ln(ARL0) / KL` beside it and the position error
//! of the fix at the moment of detection; and the false-alarm rate per hour of fault-free
//! flight on the fault-free scenarios.
//!
//! Draw `run` flies every (kind, size) of the grid on one simulation seed and one onset
//! (uniform in [`DetectionSweepConfig::onset_s`], the direction uniform on the circle), forked
//! from one fault-free trunk ([`crate::fly::fly_forked_variants`]): the sizes of a kind are compared on the
//! same noise. Same seed, same table.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rcaapf_sim::faults::{ramp_offsets, GpsFault};
use rcaapf_sim::runner::SimConfig;

use crate::campaign::faults::sim_seed;
use crate::companion::CompanionConfig;
use crate::fly::{
    fly_forked_variants_with_link, fly_with_link, FlyError, FlyReport, LinkImpairment,
};
use crate::report::plot::{colors, LineChart, Series, Stroke};

/// The kinds the sweep varies, each over its own sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepKind {
    Offset,
    Drift,
    Ramp,
    Freeze,
    Delay,
}

/// Every kind, in table order.
pub const SWEEP_KINDS: [SweepKind; 5] = [
    SweepKind::Offset,
    SweepKind::Drift,
    SweepKind::Ramp,
    SweepKind::Freeze,
    SweepKind::Delay,
];

impl SweepKind {
    pub fn name(self) -> &'static str {
        match self {
            SweepKind::Offset => "offset",
            SweepKind::Drift => "drift",
            SweepKind::Ramp => "ramp",
            SweepKind::Freeze => "freeze",
            SweepKind::Delay => "delay",
        }
    }

    /// The size's unit.
    pub fn unit(self) -> &'static str {
        match self {
            SweepKind::Offset => "m",
            SweepKind::Drift => "m/s",
            SweepKind::Ramp => "m/s^2",
            SweepKind::Freeze => "-",
            SweepKind::Delay => "s",
        }
    }

    /// The sizes flown by default.
    pub fn default_sizes(self) -> Vec<f64> {
        match self {
            SweepKind::Offset => vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0],
            SweepKind::Drift => vec![0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0],
            SweepKind::Ramp => vec![0.005, 0.01, 0.02, 0.05, 0.1, 0.2],
            SweepKind::Freeze => vec![0.0],
            SweepKind::Delay => vec![1.0, 2.0, 5.0, 10.0],
        }
    }

    /// The fault of this kind and `size` at `onset_s`, horizontal along `dir_rad` (from north).
    /// A ramp stops at [`RAMP_MAX_SPEED_M_S`].
    pub fn fault(self, size: f64, onset_s: f64, dir_rad: f64) -> GpsFault {
        let (c, s) = (dir_rad.cos(), dir_rad.sin());
        match self {
            SweepKind::Offset => GpsFault::Offset {
                onset_s,
                north_m: size * c,
                east_m: size * s,
                down_m: 0.0,
            },
            SweepKind::Drift => GpsFault::Drift {
                onset_s,
                north_m_s: size * c,
                east_m_s: size * s,
                down_m_s: 0.0,
            },
            SweepKind::Ramp => GpsFault::Ramp {
                onset_s,
                north_m_s2: size * c,
                east_m_s2: size * s,
                down_m_s2: 0.0,
                max_speed_m_s: RAMP_MAX_SPEED_M_S,
            },
            SweepKind::Freeze => GpsFault::Freeze { onset_s },
            SweepKind::Delay => GpsFault::Delay {
                onset_s,
                delay_s: size,
            },
        }
    }
}

/// The speed the sweep's ramps stop at, m/s.
pub const RAMP_MAX_SPEED_M_S: f64 = 2.0;

/// How far the spoofed fix is from the true position `after_s` after the onset, m (the
/// autopilot, following it, is that far off): the offset, the drag's `v t`, the ramp's
/// [`ramp_offsets`]; None where it depends on the flight (freeze, delay).
pub fn fix_error_m(kind: SweepKind, size: f64, after_s: f64) -> Option<f64> {
    match kind {
        SweepKind::Offset => Some(size),
        SweepKind::Drift => Some(size * after_s),
        SweepKind::Ramp => {
            let a = nalgebra::Vector3::new(size, 0.0, 0.0);
            Some(ramp_offsets(a, RAMP_MAX_SPEED_M_S, after_s).0.norm())
        }
        SweepKind::Freeze | SweepKind::Delay => None,
    }
}

/// The CUSUM bound on the delay of any test with in-control run length `arl0_fixes` (Lorden
/// 1971: delay >= ln(ARL0) / KL samples), s, for a shift seen by the filter's innovation:
/// an offset in the position innovation (per-axis sigma `pos_sigma_m`, KL = d^2 / 2 sigma^2 per
/// fix), a drag in the velocity innovation (`vel_sigma_m_s`), a ramp as a velocity shift growing
/// as `a t` (the sum of its KL over the fixes reaches ln(ARL0) at t = (6 sigma^2 T ln(ARL0) /
/// a^2)^(1/3), T the fix period). None for freeze and delay.
pub fn cusum_bound_s(
    kind: SweepKind,
    size: f64,
    arl0_fixes: f64,
    period_s: f64,
    pos_sigma_m: f64,
    vel_sigma_m_s: f64,
) -> Option<f64> {
    let ln_arl = arl0_fixes.ln();
    match kind {
        SweepKind::Offset => {
            let kl = size * size / (2.0 * pos_sigma_m * pos_sigma_m);
            Some(ln_arl / kl * period_s)
        }
        SweepKind::Drift => {
            let kl = size * size / (2.0 * vel_sigma_m_s * vel_sigma_m_s);
            Some(ln_arl / kl * period_s)
        }
        SweepKind::Ramp => {
            Some((6.0 * vel_sigma_m_s * vel_sigma_m_s * period_s * ln_arl / (size * size)).cbrt())
        }
        SweepKind::Freeze | SweepKind::Delay => None,
    }
}

/// A sweep.
#[derive(Debug, Clone)]
pub struct DetectionSweepConfig {
    /// Draws per (kind, size).
    pub runs: usize,
    pub seed: u64,
    /// The grid: each kind with its sizes.
    pub grid: Vec<(SweepKind, Vec<f64>)>,
    /// The scenario the faults are flown in (its own faults removed).
    pub scenario: SimConfig,
    /// Onsets are drawn uniformly in this range, s.
    pub onset_s: (f64, f64),
    /// The fault-free scenarios of the false-alarm rate (name, configuration) and the flights
    /// per scenario.
    pub fault_free: Vec<(String, SimConfig)>,
    pub fault_free_runs: usize,
    pub companion: CompanionConfig,
    /// What the in-process links do to the datagrams (default lossless).
    pub link: LinkImpairment,
}

/// One flown draw of one (kind, size).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepRun {
    pub kind: SweepKind,
    pub size: f64,
    pub run: usize,
    pub onset_s: f64,
    /// First alarm minus onset, s; None: no alarm at or after the onset.
    pub delay_s: Option<f64>,
    /// An alarm before the onset.
    pub early_alarm: bool,
    /// [`fix_error_m`] at the detection.
    pub error_at_detection_m: Option<f64>,
    pub reached_goal: bool,
}

/// One fault-free flight.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FaultFreeRun {
    pub scenario: String,
    pub run: usize,
    pub flown_s: f64,
    pub false_alarm: bool,
    /// The false alarm's test ([`crate::detect::AlarmKind::name`]) and time, s.
    pub alarm_kind: Option<&'static str>,
    pub alarm_t_s: Option<f64>,
    /// The flight's simulation seed (`rcaapf fly --scenario FILE --seed SIM_SEED` flies it
    /// again).
    pub sim_seed: u64,
}

fn run_rng(seed: u64, run: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2 << 60 | run as u64);
    rng
}

fn sweep_run(kind: SweepKind, size: f64, run: usize, onset_s: f64, r: &FlyReport) -> SweepRun {
    let delay_s = r.detection_delay_s.filter(|d| *d >= 0.0);
    SweepRun {
        kind,
        size,
        run,
        onset_s,
        delay_s,
        early_alarm: r.detection_delay_s.is_some_and(|d| d < 0.0),
        error_at_detection_m: delay_s.and_then(|d| fix_error_m(kind, size, d)),
        reached_goal: r.reached_goal,
    }
}

/// Flies the sweep: every draw's variants forked from one trunk, draws in parallel; then the
/// fault-free flights. Results in (run, kind, size) and (scenario, run) order.
///
/// # Errors
/// A flight that cannot fly (the simulator refuses the scenario or a fault).
pub fn run(cfg: &DetectionSweepConfig) -> Result<(Vec<SweepRun>, Vec<FaultFreeRun>), FlyError> {
    let per_run: Vec<Vec<SweepRun>> = (0..cfg.runs)
        .into_par_iter()
        .map(|run| {
            let mut rng = run_rng(cfg.seed, run);
            let (lo, hi) = cfg.onset_s;
            let onset_s = ((lo + (hi - lo) * rng.random::<f64>()) * 100.0).round() / 100.0;
            let dir = rng.random::<f64>() * std::f64::consts::TAU;
            let points: Vec<(SweepKind, f64)> = cfg
                .grid
                .iter()
                .flat_map(|(k, sizes)| sizes.iter().map(move |s| (*k, *s)))
                .collect();
            let variants: Vec<(GpsFault, bool)> = points
                .iter()
                .map(|(k, s)| (k.fault(*s, onset_s, dir), true))
                .collect();
            let mut sim = cfg.scenario.clone();
            sim.seed = sim_seed(cfg.seed, run);
            sim.faults = Vec::new();
            let reports = fly_forked_variants_with_link(
                sim,
                cfg.companion.clone(),
                10.0,
                &variants,
                &cfg.link,
            )?;
            Ok(points
                .iter()
                .zip(reports)
                .map(|((k, s), (r, _))| sweep_run(*k, *s, run, onset_s, &r))
                .collect())
        })
        .collect::<Result<_, FlyError>>()?;
    let free_jobs: Vec<(usize, usize)> = (0..cfg.fault_free.len())
        .flat_map(|i| (0..cfg.fault_free_runs).map(move |r| (i, r)))
        .collect();
    let free: Vec<FaultFreeRun> = free_jobs
        .into_par_iter()
        .map(|(i, run)| {
            let (name, base) = &cfg.fault_free[i];
            let mut sim = base.clone();
            sim.seed = sim_seed(cfg.seed, run);
            sim.faults = Vec::new();
            let (r, _) = fly_with_link(sim, cfg.companion.clone(), 10.0, 0.0, false, &cfg.link)?;
            Ok(FaultFreeRun {
                scenario: name.clone(),
                run,
                flown_s: r.summary.flight_time_s,
                false_alarm: r.detection_time_s.is_some(),
                alarm_kind: r.detected_kind.map(|k| k.name()),
                alarm_t_s: r.detection_time_s,
                sim_seed: sim_seed(cfg.seed, run),
            })
        })
        .collect::<Result<_, FlyError>>()?;
    Ok((per_run.into_iter().flatten().collect(), free))
}

/// The `q` quantile (0..1) of `v`, nearest rank; None when empty.
fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    Some(s[i])
}

/// One row of the table: a (kind, size) over its draws.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepRow {
    pub kind: SweepKind,
    pub size: f64,
    pub runs: usize,
    pub detected: usize,
    pub early_alarms: usize,
    pub delay_median_s: Option<f64>,
    /// Over all draws, an undetected one counting as infinitely late: None when more than 5 %
    /// went undetected.
    pub delay_p95_s: Option<f64>,
    pub cusum_bound_s: Option<f64>,
    pub error_at_detection_median_m: Option<f64>,
    pub reached_goal: usize,
}

/// The table's rows, in grid order. The bound uses the monitor's CUSUM run length and the
/// filter's GPS sigmas of `companion`.
pub fn rows(cfg: &DetectionSweepConfig, runs: &[SweepRun]) -> Vec<SweepRow> {
    let nav = &cfg.companion.nav;
    let pos_sigma_m = nav.gps_gm_sigma_h_m.hypot(nav.gps_white_m);
    let m = &cfg.companion.monitor;
    cfg.grid
        .iter()
        .flat_map(|(k, sizes)| sizes.iter().map(move |s| (*k, *s)))
        .map(|(kind, size)| {
            let of: Vec<&SweepRun> = runs
                .iter()
                .filter(|r| r.kind == kind && r.size == size)
                .collect();
            let delays: Vec<f64> = of.iter().filter_map(|r| r.delay_s).collect();
            let n = of.len();
            let all: Vec<f64> = of
                .iter()
                .map(|r| r.delay_s.unwrap_or(f64::INFINITY))
                .collect();
            let p95 = quantile(&all, 0.95).filter(|v| v.is_finite());
            let errs: Vec<f64> = of.iter().filter_map(|r| r.error_at_detection_m).collect();
            SweepRow {
                kind,
                size,
                runs: n,
                detected: delays.len(),
                early_alarms: of.iter().filter(|r| r.early_alarm).count(),
                delay_median_s: quantile(&delays, 0.5),
                delay_p95_s: p95,
                cusum_bound_s: cusum_bound_s(
                    kind,
                    size,
                    m.cusum_arl0_fixes,
                    m.gps_period_s,
                    pos_sigma_m,
                    nav.gps_vel_sigma_m_s,
                ),
                error_at_detection_median_m: quantile(&errs, 0.5),
                reached_goal: of.iter().filter(|r| r.reached_goal).count(),
            }
        })
        .collect()
}

fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.decimals$}"))
}

/// The Markdown table of `rows`, then the false-alarm lines of `free`.
pub fn markdown(rows: &[SweepRow], free: &[FaultFreeRun]) -> String {
    let mut out = String::from(
        "| kind | size | unit | runs | detected | delay median s | delay p95 s | CUSUM bound s | \
         fix error at detection median m | home |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.kind.name(),
            r.size,
            r.kind.unit(),
            r.runs,
            r.detected,
            cell(r.delay_median_s, 2),
            cell(r.delay_p95_s, 2),
            cell(r.cusum_bound_s, 2),
            cell(r.error_at_detection_median_m, 1),
            r.reached_goal,
        ));
    }
    out.push_str(
        "\nDelay: first alarm minus onset over the detected draws (p95 over all draws, an \
         undetected one counting as never; '-' when more than 5 % went undetected). CUSUM \
         bound: ln(ARL0)/KL (Lorden) at the monitor's ARL0 and the filter's GPS sigmas. Fix \
         error: how far the spoofed fix (and the autopilot following it) was from the truth at \
         the alarm.\n\n",
    );
    let mut names: Vec<&str> = free.iter().map(|f| f.scenario.as_str()).collect();
    names.dedup();
    let mut total = (0usize, 0.0f64);
    out.push_str("| fault-free scenario | flights | hours | false alarms | per hour |\n|---|---:|---:|---:|---:|\n");
    for name in names {
        let of: Vec<&FaultFreeRun> = free.iter().filter(|f| f.scenario == name).collect();
        let h = of.iter().map(|f| f.flown_s).sum::<f64>() / 3600.0;
        let fa = of.iter().filter(|f| f.false_alarm).count();
        total = (total.0 + fa, total.1 + h);
        out.push_str(&format!(
            "| {name} | {} | {h:.2} | {fa} | {:.2} |\n",
            of.len(),
            fa as f64 / h.max(1e-9)
        ));
    }
    if !free.is_empty() {
        out.push_str(&format!(
            "| all | {} | {:.2} | {} | {:.2} |\n",
            free.len(),
            total.1,
            total.0,
            total.0 as f64 / total.1.max(1e-9)
        ));
    }
    out
}

/// One chart per kind with sizes: delay median and p95 against the size (log x), the CUSUM
/// bound dashed.
pub fn charts(rows: &[SweepRow]) -> Vec<LineChart> {
    let mut out = Vec::new();
    for kind in SWEEP_KINDS {
        let of: Vec<&SweepRow> = rows.iter().filter(|r| r.kind == kind).collect();
        if of.len() < 2 {
            continue;
        }
        let pts = |f: &dyn Fn(&SweepRow) -> Option<f64>| -> Vec<(f64, f64)> {
            of.iter()
                .filter_map(|r| f(r).map(|y| (r.size, y)))
                .collect()
        };
        let floor = of.iter().map(|r| r.size).fold(f64::INFINITY, f64::min);
        let top = of
            .iter()
            .flat_map(|r| [r.delay_median_s, r.delay_p95_s, r.cusum_bound_s])
            .flatten()
            .fold(1.0, f64::max);
        let mut chart = LineChart {
            title: format!("Detection delay against the {} size", kind.name()),
            x_label: format!("{} size ({})", kind.name(), kind.unit()),
            y_label: "delay after onset (s)".into(),
            series: vec![
                Series {
                    label: "median".into(),
                    color: colors::BLUE,
                    stroke: Stroke::SolidWithDots,
                    points: pts(&|r| r.delay_median_s),
                },
                Series {
                    label: "95th percentile".into(),
                    color: colors::ORANGE,
                    stroke: Stroke::SolidWithDots,
                    points: pts(&|r| r.delay_p95_s),
                },
                Series {
                    label: "CUSUM bound ln(ARL0)/KL".into(),
                    color: colors::BLACK,
                    stroke: Stroke::Dashed,
                    points: pts(&|r| r.cusum_bound_s),
                },
            ],
            x_log_floor: Some(floor),
            x_decimals: 3,
            y_decimals: 1,
            y_range: Some((0.0, top * 1.08)),
            ..LineChart::default()
        };
        chart.series.retain(|s| !s.points.is_empty());
        out.push(chart);
    }
    out
}

/// SVG documents stacked top to bottom into one (each kept whole as a nested `<svg>`).
pub fn stack_svgs(parts: &[String]) -> String {
    let size = |s: &str| -> (f64, f64) {
        let attr = |name: &str| -> f64 {
            let key = format!("{name}=\"");
            s.find(&key)
                .and_then(|i| {
                    let rest = &s[i + key.len()..];
                    rest[..rest.find('"')?].trim_end_matches("px").parse().ok()
                })
                .unwrap_or(0.0)
        };
        (attr("width"), attr("height"))
    };
    let w = parts.iter().map(|p| size(p).0).fold(0.0, f64::max);
    let h: f64 = parts.iter().map(|p| size(p).1).sum();
    let mut out = format!(
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         xmlns=\"http://www.w3.org/2000/svg\">\n"
    );
    let mut y = 0.0;
    for p in parts {
        let body = p.find("<svg").map_or(p.as_str(), |i| &p[i..]);
        out.push_str(&body.replacen("<svg", &format!("<svg y=\"{y}\""), 1));
        out.push('\n');
        y += size(p).1;
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cusum_bound_falls_with_the_size_and_matches_lorden() {
        // ARL0 1e9 fixes at 10 Hz, sigma 1.5 m: a 3 m offset (KL 2 per fix) needs 20.7 / 2
        // fixes, 1.04 s.
        let b = cusum_bound_s(SweepKind::Offset, 3.0, 1e9, 0.1, 1.5, 0.1).unwrap();
        assert!((b - 1e9f64.ln() / 2.0 * 0.1).abs() < 1e-12, "{b}");
        let mut last = f64::INFINITY;
        for k in [SweepKind::Offset, SweepKind::Drift, SweepKind::Ramp] {
            last = f64::INFINITY;
            for s in k.default_sizes() {
                let b = cusum_bound_s(k, s, 1e9, 0.1, 1.5, 0.1).unwrap();
                assert!(b < last, "{k:?} {s}: {b} after {last}");
                last = b;
            }
        }
        assert!(last > 0.0);
        assert!(cusum_bound_s(SweepKind::Freeze, 0.0, 1e9, 0.1, 1.5, 0.1).is_none());
    }

    #[test]
    fn fix_error_follows_the_fault() {
        assert_eq!(fix_error_m(SweepKind::Offset, 7.0, 3.0), Some(7.0));
        assert_eq!(fix_error_m(SweepKind::Drift, 0.2, 5.0), Some(1.0));
        // 0.1 m/s^2 for 5 s: 1.25 m; capped at 2 m/s after 20 s: 20 m then 2 m/s.
        let r = fix_error_m(SweepKind::Ramp, 0.1, 5.0).unwrap();
        assert!((r - 1.25).abs() < 1e-12, "{r}");
        let r = fix_error_m(SweepKind::Ramp, 0.1, 30.0).unwrap();
        assert!((r - 40.0).abs() < 1e-9, "{r}");
        assert_eq!(fix_error_m(SweepKind::Freeze, 0.0, 1.0), None);
    }

    #[test]
    fn quantiles_and_rows_count_undetected_draws_as_never() {
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), Some(2.0));
        assert_eq!(quantile(&[], 0.5), None);
        let run = |delay_s: Option<f64>| SweepRun {
            kind: SweepKind::Drift,
            size: 0.1,
            run: 0,
            onset_s: 60.0,
            delay_s,
            early_alarm: false,
            error_at_detection_m: delay_s.map(|d| 0.1 * d),
            reached_goal: delay_s.is_some(),
        };
        let cfg = DetectionSweepConfig {
            runs: 3,
            seed: 1,
            grid: vec![(SweepKind::Drift, vec![0.1])],
            scenario: crate::scenario::load(None).expect("built-in scenario").1,
            onset_s: (40.0, 100.0),
            fault_free: Vec::new(),
            fault_free_runs: 0,
            companion: CompanionConfig::default(),
            link: LinkImpairment::default(),
        };
        let r = rows(&cfg, &[run(Some(1.0)), run(Some(3.0)), run(None)]);
        assert_eq!((r[0].runs, r[0].detected, r[0].reached_goal), (3, 2, 2));
        assert_eq!(r[0].delay_median_s, Some(1.0), "nearest rank");
        assert_eq!(r[0].delay_p95_s, None, "one in three undetected");
        let r = rows(&cfg, &[run(Some(1.0)), run(Some(3.0))]);
        assert_eq!(r[0].delay_p95_s, Some(3.0));
    }

    #[test]
    fn stacked_svgs_keep_every_part() {
        let a = "<svg width=\"10\" height=\"20\"><rect/></svg>".to_string();
        let b = "<?xml version=\"1.0\"?><svg width=\"30\" height=\"5\"><circle/></svg>".to_string();
        let s = stack_svgs(&[a, b]);
        assert!(s.starts_with("<svg width=\"30\" height=\"25\""), "{s}");
        assert!(
            s.contains("<svg y=\"0\" width=\"10\"") && s.contains("<svg y=\"20\" width=\"30\"")
        );
        assert!(s.contains("<rect/>") && s.contains("<circle/>") && !s.contains("<?xml"));
    }
}
