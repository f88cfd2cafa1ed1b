//! The fault campaign: Monte Carlo over GPS fault kinds, onsets and magnitudes on the shipped
//! scenarios, each run a full in-process mission ([`crate::fly::fly`]: SITL + MAVLink vehicle +
//! companion + scripted ground station, lockstep), with and without recovery.
//!
//! Determinism: run `run` of kind `k` draws its fault from ChaCha8 seeded with the campaign
//! seed on stream `k << 32 | run` (`k` is the kind's fixed index in [`KINDS`], so choosing
//! fewer kinds does not change the others' draws); its simulation seed (the sensor noise, the
//! gusts) comes from stream `1 << 63 | run`, shared by the kinds' draws of that run (common
//! random numbers: the kinds are compared on the same noise; within a kind the draws are
//! independent). The runs with and without recovery of one draw fly the same fault on the same
//! seed. Results come back in job order whatever the thread that ran them; only the wall times
//! vary.
//!
//! Run `run`'s missions (one per kind, with recovery, and again without) share their
//! fault-free beginning: [`crate::fly::fly_forked_variants`] flies it once and copies the whole
//! in-process loop at each onset; every mission is still, bit for bit, the one
//! `rcaapf fly --seed SIM_SEED --fault SPEC` flies from the start.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rcaapf_sim::faults::GpsFault;
use rcaapf_sim::runner::SimConfig;

use crate::campaign::records::FaultOutcome;
pub use crate::campaign::summary::rows_of;
use crate::companion::CompanionConfig;
use crate::detect::AlarmKind;
use crate::fly::{fly_forked_variants_with_link, phase_name, FlyError, FlyReport};

/// The fault kinds of the campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    Offset,
    Drift,
    Freeze,
    Delay,
    Dropout,
    Noise,
    Intermittent,
    /// A velocity ramp ([`GpsFault::Ramp`]), horizontal.
    Ramp,
    /// A vertical offset ([`GpsFault::Offset`] down only), up or down.
    VerticalOffset,
    /// A vertical drag ([`GpsFault::Drift`] down only), up or down.
    VerticalDrift,
}

/// Every kind, in table order; a kind's position here is its random stream.
pub const KINDS: [FaultKind; 10] = [
    FaultKind::Offset,
    FaultKind::Drift,
    FaultKind::Freeze,
    FaultKind::Delay,
    FaultKind::Dropout,
    FaultKind::Noise,
    FaultKind::Intermittent,
    FaultKind::Ramp,
    FaultKind::VerticalOffset,
    FaultKind::VerticalDrift,
];

impl FaultKind {
    /// The name, as in scenario files and `--fault`.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Offset => "offset",
            FaultKind::Drift => "drift",
            FaultKind::Freeze => "freeze",
            FaultKind::Delay => "delay",
            FaultKind::Dropout => "dropout",
            FaultKind::Noise => "noise",
            FaultKind::Intermittent => "intermittent",
            FaultKind::Ramp => "ramp",
            FaultKind::VerticalOffset => "vertical_offset",
            FaultKind::VerticalDrift => "vertical_drift",
        }
    }

    /// The kind called `name`.
    pub fn parse(name: &str) -> Option<FaultKind> {
        KINDS.into_iter().find(|k| k.name() == name)
    }

    fn index(self) -> u64 {
        KINDS.iter().position(|k| *k == self).unwrap_or(0) as u64
    }

    /// What the magnitude column means for this kind.
    pub fn magnitude_unit(self) -> &'static str {
        match self {
            FaultKind::Offset => "m",
            FaultKind::Drift => "m/s",
            FaultKind::Delay => "s delay",
            FaultKind::Noise => "m sigma",
            FaultKind::Intermittent => "s off",
            FaultKind::Ramp => "m/s^2",
            FaultKind::VerticalOffset => "m",
            FaultKind::VerticalDrift => "m/s",
            FaultKind::Freeze | FaultKind::Dropout => "-",
        }
    }
}

/// The ranges faults are drawn from (uniform in each; directions uniform on the circle).
/// Every drawn number is rounded (to 0.01; ramp accelerations to 0.001, their axes to 1e-4) so
/// that the printed `--fault` form is exact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRanges {
    /// Onset (s of simulation time). Default 30..120: the default mission flies from about
    /// 5 s to 190 s, so every fault strikes in flight.
    pub onset_s: (f64, f64),
    /// Horizontal offset length (m). Default 10..50 (the paper's attack: 25 m).
    pub offset_m: (f64, f64),
    /// Drift rate (m/s). Default 0.05..2.
    pub drift_m_s: (f64, f64),
    /// Ramp acceleration (m/s^2) and the speed it stops at (m/s). Defaults 0.005..0.2 and
    /// 0.5..3.
    pub ramp_m_s2: (f64, f64),
    pub ramp_max_speed_m_s: (f64, f64),
    /// Vertical offset length (m) and vertical drag rate (m/s), up or down with equal odds.
    /// Defaults 5..30 and 0.05..1.
    pub vertical_offset_m: (f64, f64),
    pub vertical_drift_m_s: (f64, f64),
    /// The paper's delay T (s). Default 2..15.
    pub delay_s: (f64, f64),
    /// Added position noise (m, 1 sigma). Default 5..25.
    pub noise_m: (f64, f64),
    /// Intermittent: seconds without fix, then with it. Default 1..5 each.
    pub intermittent_off_s: (f64, f64),
    pub intermittent_on_s: (f64, f64),
}

impl Default for FaultRanges {
    fn default() -> Self {
        Self {
            onset_s: (30.0, 120.0),
            offset_m: (10.0, 50.0),
            drift_m_s: (0.05, 2.0),
            ramp_m_s2: (0.005, 0.2),
            ramp_max_speed_m_s: (0.5, 3.0),
            vertical_offset_m: (5.0, 30.0),
            vertical_drift_m_s: (0.05, 1.0),
            delay_s: (2.0, 15.0),
            noise_m: (5.0, 25.0),
            intermittent_off_s: (1.0, 5.0),
            intermittent_on_s: (1.0, 5.0),
        }
    }
}

/// A campaign.
#[derive(Debug, Clone)]
pub struct FaultCampaignConfig {
    /// Draws per fault kind.
    pub runs: usize,
    pub seed: u64,
    pub kinds: Vec<FaultKind>,
    /// Also fly every draw with `recovery: false`.
    pub no_recovery_too: bool,
    /// The scenarios (name, configuration; their own faults are replaced by the drawn one);
    /// run `r` flies scenario `r % len`.
    pub scenarios: Vec<(String, SimConfig)>,
    pub ranges: FaultRanges,
    /// A mission succeeds when the vehicle lands within this distance of the goal with no
    /// collision (m). Default 10.
    pub goal_radius_m: f64,
    /// The companion's settings; `recovery` is set per run.
    pub companion: CompanionConfig,
    /// What the in-process links do to the datagrams (default lossless).
    pub link: crate::fly::LinkImpairment,
}

/// One run to fly.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    pub kind: FaultKind,
    pub run: usize,
    pub recovery: bool,
    pub scenario: usize,
    pub sim_seed: u64,
    pub fault: GpsFault,
    /// The kind's size (see [`FaultKind::magnitude_unit`]); 0 for freeze and dropout.
    pub magnitude: f64,
}

impl RunSpec {
    /// The fault in `--fault` form: `rcaapf fly --seed SIM_SEED --fault SPEC` (on the same
    /// scenario) flies this run again.
    pub fn fault_spec(&self) -> String {
        fault_spec(&self.fault)
    }
}

/// `fault` in the `KIND[:P1,P2,...]@ONSET_S` form of [`GpsFault::parse_cli`].
pub fn fault_spec(fault: &GpsFault) -> String {
    match *fault {
        GpsFault::Offset {
            onset_s,
            north_m,
            east_m,
            down_m,
        } => format!("offset:{north_m},{east_m},{down_m}@{onset_s}"),
        GpsFault::Drift {
            onset_s,
            north_m_s,
            east_m_s,
            down_m_s,
        } => format!("drift:{north_m_s},{east_m_s},{down_m_s}@{onset_s}"),
        GpsFault::Ramp {
            onset_s,
            north_m_s2,
            east_m_s2,
            down_m_s2,
            max_speed_m_s,
        } => format!("ramp:{north_m_s2},{east_m_s2},{down_m_s2},{max_speed_m_s}@{onset_s}"),
        GpsFault::DriftToward {
            onset_s,
            target_north_m,
            target_east_m,
            speed_m_s,
        } => format!("drift_toward:{target_north_m},{target_east_m},{speed_m_s}@{onset_s}"),
        GpsFault::Freeze { onset_s } => format!("freeze@{onset_s}"),
        GpsFault::Delay { onset_s, delay_s } => format!("delay:{delay_s}@{onset_s}"),
        GpsFault::Dropout { onset_s } => format!("dropout@{onset_s}"),
        GpsFault::Noise { onset_s, sigma_m } => format!("noise:{sigma_m}@{onset_s}"),
        GpsFault::Intermittent {
            onset_s,
            off_s,
            on_s,
        } => format!("intermittent:{off_s},{on_s}@{onset_s}"),
    }
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

/// Ramp accelerations keep three decimals (the smallest is 0.005 m/s^2) and their axes four.
fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn round4(x: f64) -> f64 {
    (x * 10000.0).round() / 10000.0
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    round2(lo + (hi - lo) * rng.random::<f64>())
}

/// The simulation seed of run `run`, shared by its draws of every kind.
pub fn sim_seed(seed: u64, run: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1 << 63 | run as u64);
    rng.random::<u64>() >> 1 // positive as an i64 too, for CSV readers
}

/// The fault, its magnitude and the simulation seed of draw `run` of `kind`.
pub fn draw(ranges: &FaultRanges, seed: u64, kind: FaultKind, run: usize) -> (GpsFault, f64, u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(kind.index() << 32 | run as u64);
    // The stream's first number was the draw's own simulation seed before the draws of a run
    // shared one: skipped, so the faults are the ones drawn then.
    let _ = rng.random::<u64>();
    let sim_seed = sim_seed(seed, run);
    let onset_s = uniform(&mut rng, ranges.onset_s);
    let dir = rng.random::<f64>() * std::f64::consts::TAU;
    let (c, s) = (dir.cos(), dir.sin());
    let (fault, magnitude) = match kind {
        FaultKind::Offset => {
            let m = uniform(&mut rng, ranges.offset_m);
            (
                GpsFault::Offset {
                    onset_s,
                    north_m: round2(m * c),
                    east_m: round2(m * s),
                    down_m: 0.0,
                },
                m,
            )
        }
        FaultKind::Drift => {
            let v = uniform(&mut rng, ranges.drift_m_s);
            (
                GpsFault::Drift {
                    onset_s,
                    north_m_s: round2(v * c),
                    east_m_s: round2(v * s),
                    down_m_s: 0.0,
                },
                v,
            )
        }
        FaultKind::Freeze => (GpsFault::Freeze { onset_s }, 0.0),
        FaultKind::Delay => {
            let t = uniform(&mut rng, ranges.delay_s);
            (
                GpsFault::Delay {
                    onset_s,
                    delay_s: t,
                },
                t,
            )
        }
        FaultKind::Dropout => (GpsFault::Dropout { onset_s }, 0.0),
        FaultKind::Noise => {
            let m = uniform(&mut rng, ranges.noise_m);
            (
                GpsFault::Noise {
                    onset_s,
                    sigma_m: m,
                },
                m,
            )
        }
        FaultKind::Ramp => {
            let a = round3(
                ranges.ramp_m_s2.0
                    + (ranges.ramp_m_s2.1 - ranges.ramp_m_s2.0) * rng.random::<f64>(),
            );
            let v = uniform(&mut rng, ranges.ramp_max_speed_m_s);
            (
                GpsFault::Ramp {
                    onset_s,
                    north_m_s2: round4(a * c),
                    east_m_s2: round4(a * s),
                    down_m_s2: 0.0,
                    max_speed_m_s: v,
                },
                a,
            )
        }
        FaultKind::VerticalOffset => {
            let m = uniform(&mut rng, ranges.vertical_offset_m);
            let down_m = if c < 0.0 { -m } else { m };
            (
                GpsFault::Offset {
                    onset_s,
                    north_m: 0.0,
                    east_m: 0.0,
                    down_m,
                },
                m,
            )
        }
        FaultKind::VerticalDrift => {
            let v = uniform(&mut rng, ranges.vertical_drift_m_s);
            let down_m_s = if c < 0.0 { -v } else { v };
            (
                GpsFault::Drift {
                    onset_s,
                    north_m_s: 0.0,
                    east_m_s: 0.0,
                    down_m_s,
                },
                v,
            )
        }
        FaultKind::Intermittent => {
            let off_s = uniform(&mut rng, ranges.intermittent_off_s);
            let on_s = uniform(&mut rng, ranges.intermittent_on_s);
            (
                GpsFault::Intermittent {
                    onset_s,
                    off_s,
                    on_s,
                },
                off_s,
            )
        }
    };
    (fault, magnitude, sim_seed)
}

/// The campaign's runs, in table order: kind, draw, recovery on then off.
pub fn jobs(cfg: &FaultCampaignConfig) -> Vec<RunSpec> {
    let mut out = Vec::new();
    let n_scen = cfg.scenarios.len().max(1);
    for &kind in &cfg.kinds {
        for run in 0..cfg.runs {
            let (fault, magnitude, sim_seed) = draw(&cfg.ranges, cfg.seed, kind, run);
            for recovery in [true, false] {
                if !recovery && !cfg.no_recovery_too {
                    continue;
                }
                out.push(RunSpec {
                    kind,
                    run,
                    recovery,
                    scenario: run % n_scen,
                    sim_seed,
                    fault: fault.clone(),
                    magnitude,
                });
            }
        }
    }
    out
}

/// One flown run.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub spec: RunSpec,
    pub report: FlyReport,
    /// Compute time attributed to this run by [`fly_forked_variants`] (s): its own flight after
    /// the copy plus an even share of its group's beginning (the CSV's `wall_ms`).
    pub wall_s: f64,
}

impl RunResult {
    pub fn collision(&self) -> bool {
        self.report.summary.outcome == "collision"
    }
    /// The companion's first alarm came at or after the onset.
    pub fn detected(&self) -> bool {
        self.report.detection_delay_s.is_some_and(|d| d >= -1e-6)
    }
    /// The companion's first alarm came before the onset (a false alarm).
    pub fn early_alarm(&self) -> bool {
        self.report.detection_delay_s.is_some_and(|d| d < -1e-6)
    }
}

/// What `spec` flies on: its scenario's name and configuration on its seed, without the
/// scenario's own faults (the drawn one is added to it), and the companion with its recovery
/// setting. `rcaapf fly --seed SIM_SEED --fault SPEC` flies the same.
pub fn run_settings<'a>(
    cfg: &'a FaultCampaignConfig,
    spec: &RunSpec,
) -> (&'a str, SimConfig, CompanionConfig) {
    let (name, base) = &cfg.scenarios[spec.scenario];
    let mut sim = base.clone();
    sim.seed = spec.sim_seed;
    sim.faults = Vec::new();
    let companion = CompanionConfig {
        recovery: spec.recovery,
        ..cfg.companion.clone()
    };
    (name, sim, companion)
}

/// Why a fault campaign could not fly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultCampaignError {
    #[error("scenarios: none given (at least one is needed)")]
    NoScenario,
    /// The flights of `scenario` could not fly (the simulator refuses its configuration or a
    /// drawn fault: the field, the allowed range and the value are named).
    #[error("{scenario}: {error}")]
    Fly { scenario: String, error: FlyError },
}

/// Flies the campaign on rayon's pool; `progress` is called once per run, when its group ends
/// (so in bursts of a group's size). The runs of one draw index (one per kind, with recovery
/// and without, same scenario and seed) fly as one [`fly_forked_variants`] group; each run's
/// wall time is the compute time it gives it.
///
/// # Errors
/// [`FaultCampaignError::NoScenario`] for an empty `cfg.scenarios`; a scenario (or a drawn
/// fault) the simulator refuses, named with the scenario.
pub fn run(
    cfg: &FaultCampaignConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<RunResult>, FaultCampaignError> {
    let specs = jobs(cfg);
    let all: Vec<usize> = (0..specs.len()).collect();
    let flown = run_jobs(cfg, &specs, &all, &|done| {
        for _ in done {
            progress();
        }
    })?;
    Ok(flown.into_iter().map(|(_, r)| r).collect())
}

/// What [`run_jobs`] calls with each finished group: (job index, result) per mission.
pub type OnGroup<'a> = dyn Fn(&[(usize, RunResult)]) + Sync + 'a;

/// Flies the jobs `wanted` (indices into `specs`, the campaign's [`jobs`]) as [`run`] does,
/// grouped by draw index; `on_group` gets each group's results (job index, result) when the
/// group ends, from any thread. Returns them in job order.
///
/// # Errors
/// As [`run`].
pub fn run_jobs(
    cfg: &FaultCampaignConfig,
    specs: &[RunSpec],
    wanted: &[usize],
    on_group: &OnGroup<'_>,
) -> Result<Vec<(usize, RunResult)>, FaultCampaignError> {
    if cfg.scenarios.is_empty() {
        return Err(FaultCampaignError::NoScenario);
    }
    // Groups of job indices: same run (so same scenario and seed).
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for &i in wanted {
        groups.entry(specs[i].run).or_default().push(i);
    }
    let flown: Vec<Vec<(usize, RunResult)>> = groups
        .into_par_iter()
        .map(|(_, members)| {
            let (name, sim, companion) = run_settings(cfg, &specs[members[0]]);
            let variants: Vec<(GpsFault, bool)> = members
                .iter()
                .map(|&i| (specs[i].fault.clone(), specs[i].recovery))
                .collect();
            let reports = fly_forked_variants_with_link(
                sim,
                companion,
                cfg.goal_radius_m,
                &variants,
                &cfg.link,
            )
            .map_err(|error| FaultCampaignError::Fly {
                scenario: name.to_string(),
                error,
            })?;
            let done: Vec<(usize, RunResult)> = members
                .into_iter()
                .zip(reports)
                .map(|(i, (report, wall_s))| {
                    let spec = specs[i].clone();
                    (
                        i,
                        RunResult {
                            spec,
                            report,
                            wall_s,
                        },
                    )
                })
                .collect();
            on_group(&done);
            Ok(done)
        })
        .collect::<Result<_, FaultCampaignError>>()?;
    let mut out: Vec<(usize, RunResult)> = flown.into_iter().flatten().collect();
    out.sort_by_key(|(i, _)| *i);
    Ok(out)
}

/// One row of the table: one fault kind, with or without recovery.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub kind: FaultKind,
    pub recovery: bool,
    pub runs: usize,
    /// Landed within the goal radius, no collision (%).
    pub success_pct: f64,
    pub collision_pct: f64,
    /// First alarm at or after the onset (%).
    pub detected_pct: f64,
    /// Runs whose first alarm came before the onset.
    pub early_alarms: usize,
    /// Detection delay over the detected runs (s).
    pub delay_median_s: Option<f64>,
    pub delay_p95_s: Option<f64>,
    /// Median over the detected runs of the companion's horizontal RMSE from detection on (m).
    pub nav_rmse_median_m: Option<f64>,
    /// Runs per outcome of the judge (landed, collision, timeout, ...), most frequent first.
    pub outcomes: Vec<(String, usize)>,
    /// Runs per second of one core (runs over the sum of their attributed compute times,
    /// [`RunResult::wall_s`]).
    pub runs_per_s_per_core: f64,
}

/// Wilson score interval (Wilson 1927) of a proportion `k / n` at `z` standard deviations
/// (1.96: 95 %), as (low, high) fractions; `None` for `n = 0`. Unlike `p +- z sqrt(p (1 - p) /
/// n)` it stays inside [0, 1] and is not empty at `k = n`, which is where a success rate near
/// 99 % over a few hundred missions sits.
pub fn wilson_interval(k: usize, n: usize, z: f64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    wilson_interval_p(k as f64 / n as f64, n as f64, z)
}

/// [`wilson_interval`] of a proportion `p` over an effective sample size `n` (not necessarily
/// whole, see [`clustered_wilson_interval`]).
pub fn wilson_interval_p(p: f64, n: f64, z: f64) -> Option<(f64, f64)> {
    if n.is_nan() || n <= 0.0 || !(0.0..=1.0).contains(&p) {
        return None;
    }
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// The Wilson interval of a proportion pooled over clusters of correlated trials, `(successes,
/// trials)` per cluster: the campaign's kinds of one run share their seed and their fault-free
/// beginning, so a seed-specific failure can hit several of them at once. The pooled
/// proportion's variance is the ratio estimator's, `C / (C - 1) sum_c (k_c - p n_c)^2 / N^2` over
/// `C` clusters; its ratio to the binomial `p (1 - p) / N` is the design effect `d`, and the
/// interval is Wilson's at the effective size `N / max(d, 1)` (Korn and Graubard 1998). With
/// fewer than two clusters, or `p` at 0 or 1 (no spread to measure), `d` is taken as 1.
/// Returns (low, high, design effect).
pub fn clustered_wilson_interval(clusters: &[(usize, usize)], z: f64) -> Option<(f64, f64, f64)> {
    let n: usize = clusters.iter().map(|c| c.1).sum();
    let k: usize = clusters.iter().map(|c| c.0).sum();
    if n == 0 {
        return None;
    }
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let c = clusters.len() as f64;
    let binomial = p * (1.0 - p) / nf;
    let deff = if clusters.len() >= 2 && binomial > 0.0 {
        let ss: f64 = clusters
            .iter()
            .map(|&(kc, nc)| (kc as f64 - p * nc as f64).powi(2))
            .sum();
        c / (c - 1.0) * ss / (nf * nf) / binomial
    } else {
        1.0
    };
    let (lo, hi) = wilson_interval_p(p, nf / deff.max(1.0), z)?;
    Some((lo, hi, deff))
}

/// Nearest-rank percentile `p` (0..1) of `v`; `None` when empty.
pub fn percentile(v: &[f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let k = ((p * s.len() as f64).ceil() as usize).clamp(1, s.len());
    Some(s[k - 1])
}

/// The median (mean of the middle two for an even count); `None` when empty.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    })
}

/// Aggregates `results` by kind (in [`KINDS`] order) and recovery (on first).
pub fn rows(results: &[RunResult]) -> Vec<Row> {
    let outcomes: Vec<FaultOutcome> = results.iter().map(FaultOutcome::from).collect();
    rows_of(&outcomes)
}

/// The table in Markdown.
pub fn markdown(rows: &[Row]) -> String {
    let opt = |v: Option<f64>, digits: usize| match v {
        Some(x) => format!("{x:.digits$}"),
        None => "-".into(),
    };
    let mut s = String::from(
        "| fault | recovery | runs | success | collision | detected | delay median s | delay p95 s | nav RMSE median m | outcomes | runs/s/core |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|:---|---:|\n",
    );
    for r in rows {
        let mut outcomes: Vec<String> =
            r.outcomes.iter().map(|(o, n)| format!("{o} {n}")).collect();
        if r.early_alarms > 0 {
            outcomes.push(format!("early alarm {}", r.early_alarms));
        }
        s.push_str(&format!(
            "| {} | {} | {} | {:.1}% | {:.1}% | {:.1}% | {} | {} | {} | {} | {:.1} |\n",
            r.kind.name(),
            if r.recovery { "on" } else { "off" },
            r.runs,
            r.success_pct,
            r.collision_pct,
            r.detected_pct,
            opt(r.delay_median_s, 2),
            opt(r.delay_p95_s, 2),
            opt(r.nav_rmse_median_m, 1),
            outcomes.join(", "),
            r.runs_per_s_per_core
        ));
    }
    s
}

/// The CSV header of [`csv_row`].
pub const CSV_HEADER: &str = "kind,run,recovery,scenario,sim_seed,fault,onset_s,magnitude,magnitude_unit,outcome,obstacle,reached_goal,collision,detected,detection_delay_s,detected_kind,nav_rmse_m,nav_max_m,replans,companion_phase,flight_time_s,final_distance_to_goal_m,min_obstacle_clearance_m,wall_ms";

/// One CSV line (no newline) for `r`, flown on scenario `scenario_name`. The fault (which
/// holds commas) is quoted.
pub fn csv_row(r: &RunResult, scenario_name: &str) -> String {
    let o = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_default();
    let rep = &r.report;
    format!(
        "{},{},{},{},{},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{:.3},{:.4},{:.2}",
        r.spec.kind.name(),
        r.spec.run,
        r.spec.recovery,
        scenario_name,
        r.spec.sim_seed,
        r.spec.fault_spec(),
        r.spec.fault.onset_s(),
        r.spec.magnitude,
        r.spec.kind.magnitude_unit(),
        rep.summary.outcome,
        rep.summary
            .obstacle
            .map(|o| o.to_string())
            .unwrap_or_default(),
        rep.reached_goal,
        r.collision(),
        r.detected(),
        o(rep.detection_delay_s),
        rep.detected_kind.map(AlarmKind::name).unwrap_or_default(),
        o(rep.nav_rmse_m),
        o(rep.nav_max_m),
        rep.replans,
        phase_name(rep.companion_phase),
        rep.summary.flight_time_s,
        rep.final_distance_to_goal_m,
        rep.summary.min_obstacle_clearance_m,
        r.wall_s * 1e3
    )
}

impl From<&RunResult> for FaultOutcome {
    fn from(r: &RunResult) -> Self {
        FaultOutcome {
            kind: r.spec.kind.name().to_string(),
            run: r.spec.run,
            recovery: r.spec.recovery,
            magnitude: r.spec.magnitude,
            reached_goal: r.report.reached_goal,
            collision: r.collision(),
            outcome: r.report.summary.outcome.clone(),
            detection_delay_s: r.report.detection_delay_s,
            nav_rmse_m: r.report.nav_rmse_m,
            wall_s: r.wall_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_closed_form_and_stays_in_range() {
        // 2782 of 2800 (the README's 2800-draw figure): 98.99-99.59 %.
        let (lo, hi) = wilson_interval(2782, 2800, 1.96).unwrap();
        assert!(
            (lo - 0.98986).abs() < 1e-5 && (hi - 0.99593).abs() < 1e-5,
            "{lo} {hi}"
        );
        // All successes: the upper end is 1, the lower end below it (the Wald interval would
        // collapse to a point).
        let (lo, hi) = wilson_interval(280, 280, 1.96).unwrap();
        assert_eq!(hi, 1.0);
        assert!((lo - 0.98647).abs() < 1e-5, "{lo}");
        let (lo, hi) = wilson_interval(0, 10, 1.96).unwrap();
        assert!(lo == 0.0 && (hi - 0.27754).abs() < 1e-5, "{hi}");
        assert!(wilson_interval(0, 0, 1.96).is_none());
    }

    #[test]
    fn clustered_interval_widens_with_clustered_failures_only() {
        // Independent-looking failures (one each in 30 of 800 clusters of 7): the design
        // effect is about 1 and the interval is the plain one.
        let mut spread = vec![(7, 7); 770];
        spread.extend(vec![(6, 7); 30]);
        let (lo, hi, d) = clustered_wilson_interval(&spread, 1.96).unwrap();
        let (plo, phi) = wilson_interval(5570, 5600, 1.96).unwrap();
        assert!(d < 1.0 && (lo - plo).abs() < 1e-12 && (hi - phi).abs() < 1e-12);
        // The same 30 failures in 5 clusters of 6 (one seed-specific problem each): the design
        // effect is about 6 and the interval is as wide as ~930 independent trials give.
        let mut lumped = vec![(7, 7); 795];
        lumped.extend(vec![(1, 7); 5]);
        let (lo2, hi2, d2) = clustered_wilson_interval(&lumped, 1.96).unwrap();
        assert!(d2 > 5.0 && d2 < 7.0, "{d2}");
        let (elo, ehi) = wilson_interval_p(5570.0 / 5600.0, 5600.0 / d2, 1.96).unwrap();
        assert!((lo2 - elo).abs() < 1e-12 && (hi2 - ehi).abs() < 1e-12);
        assert!(
            lo2 < lo - 0.002 && hi2 > hi,
            "{lo2}-{hi2} against {lo}-{hi}"
        );
        // All home: no spread to measure, the plain interval.
        let (lo3, hi3, d3) = clustered_wilson_interval(&[(7, 7); 40], 1.96).unwrap();
        assert_eq!((lo3, hi3), wilson_interval(280, 280, 1.96).unwrap());
        assert_eq!(d3, 1.0);
        assert!(clustered_wilson_interval(&[], 1.96).is_none());
    }

    #[test]
    fn draws_are_deterministic_in_range_and_reparse_exactly() {
        let r = FaultRanges::default();
        for kind in KINDS {
            for run in 0..20 {
                let (f, m, s) = draw(&r, 7, kind, run);
                assert_eq!((f.clone(), m, s), draw(&r, 7, kind, run));
                // The vertical kinds draw an offset or a drift straight up or down.
                let fault_kind = match kind {
                    FaultKind::VerticalOffset => "offset",
                    FaultKind::VerticalDrift => "drift",
                    k => k.name(),
                };
                assert_eq!(f.kind_name(), fault_kind);
                if let GpsFault::Offset {
                    north_m,
                    east_m,
                    down_m,
                    ..
                } = f
                {
                    assert_eq!(
                        kind == FaultKind::VerticalOffset,
                        north_m == 0.0 && east_m == 0.0
                    );
                    assert!(
                        kind != FaultKind::VerticalOffset || (5.0..=30.0).contains(&down_m.abs())
                    );
                }
                if kind == FaultKind::Ramp {
                    assert!((0.005..=0.2).contains(&m), "{m}");
                }
                assert!((30.0..=120.0).contains(&f.onset_s()));
                let back = GpsFault::parse_cli(&fault_spec(&f)).unwrap();
                assert_eq!(back, f, "{}", fault_spec(&f));
                if kind == FaultKind::Offset {
                    assert!((10.0..=50.0).contains(&m));
                }
            }
        }
        assert_ne!(
            draw(&r, 7, FaultKind::Offset, 0),
            draw(&r, 7, FaultKind::Offset, 1)
        );
        assert_ne!(
            draw(&r, 7, FaultKind::Offset, 0),
            draw(&r, 8, FaultKind::Offset, 0)
        );
    }

    #[test]
    fn statistics() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.95), Some(95.0));
        assert_eq!(percentile(&[5.0], 0.95), Some(5.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
