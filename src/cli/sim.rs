//! `rcaapf sim` (headless until the MAVLink vehicle lands) and `rcaapf bench sim`.
//!
//! This is the edge: it reads the scenario and plan files, parses `--fault`, paces to the wall
//! clock when `--speed` asks for it, and writes the truth CSV. Everything it calls is pure.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use rcaapf_sim::faults::{FaultParseError, GpsFault};
use rcaapf_sim::headless::{run_headless, Summary, TruthLog};
use rcaapf_sim::runner::{ConfigError, SimConfig, Simulation};

#[derive(clap::Args, Debug, Clone, Default)]
pub struct SimArgs {
    /// Scenario file (TOML, see docs/formats.md). Default: the built-in scenario.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Fly the scenario's mission without MAVLink and print a summary.
    #[arg(long)]
    pub headless: bool,
    /// Pace the simulation at N times real time, or `max` for as fast as possible (default:
    /// max headless, 1 when serving MAVLink).
    #[arg(long, value_parser = parse_speed)]
    pub speed: Option<f64>,
    /// Write the truth log (truth, GPS as reported, estimate, IMU, baro, RSS) as CSV.
    #[arg(long)]
    pub truth_csv: Option<PathBuf>,
    /// Rows per second in the truth CSV.
    #[arg(long, default_value_t = 10.0, value_parser = super::flags::positive_up_to(1000.0))]
    pub log_hz: f64,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Add a GPS fault: KIND[:P1,P2,...]@ONSET_S, e.g. offset:20,0@60, delay:10@60, freeze@45.
    #[arg(long = "fault", value_name = "KIND:PARAMS@T")]
    pub faults: Vec<String>,
    /// MAVLink GCS link (udpout:HOST:PORT from local 18570, udpin:HOST:PORT, or none).
    #[arg(long, default_value = "udpout:127.0.0.1:14550")]
    pub gcs: String,
    /// MAVLink API/offboard link (MAVSDK; from local 14580).
    #[arg(long, default_value = "udpout:127.0.0.1:14540")]
    pub api: String,
    /// MAVLink onboard link for the companion (from local 14280).
    #[arg(long, default_value = "udpout:127.0.0.1:14030")]
    pub onboard: String,
    /// Record every MAVLink frame sent and received as a .tlog.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// End a served run after this much simulated time (s); default: never.
    #[arg(long, value_parser = super::flags::positive_up_to(1e7))]
    pub max_duration: Option<f64>,
    /// MAVLink 2 signing on every link with the key in FILE (64 hex characters, or a
    /// passphrase: the key is its SHA-256, as MAVProxy's `signing setup PASSPHRASE`).
    /// Everything sent is signed; unsigned (but RADIO_STATUS), wrongly signed and replayed
    /// frames are dropped.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Unix time (s) of simulated time 0 on the signing clock (default: 1709251200,
    /// 2024-03-01, the epoch of SYSTEM_TIME). Ground stations that sign on their own wall
    /// clock (MAVProxy) refuse timestamps a minute behind theirs: give them
    /// `--signing-epoch $(date +%s)`.
    #[arg(long, value_name = "UNIX_S", requires = "signing_key")]
    pub signing_epoch: Option<u64>,
}

impl SimArgs {
    pub fn default_headless() -> Self {
        Self {
            headless: true,
            log_hz: 10.0,
            gcs: "none".into(),
            api: "none".into(),
            onboard: "none".into(),
            ..Self::default()
        }
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct BenchSimArgs {
    /// Scenario to time (default: the built-in scenario).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
}

/// What `rcaapf sim` refuses or fails at, naming the flag or file, and the allowed range.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// `--speed` is neither a number > 0 nor `max` (clap adds the flag's name).
    #[error("expected a number in (0, {MAX_SPEED}] or `max`, got {value:?}")]
    Speed { value: String },
    #[error("--log-hz must be in (0, 1000], got {value}")]
    LogHz { value: f64 },
    #[error("every MAVLink link is `none` (--gcs, --api, --onboard: at least one is needed)")]
    NoLink,
    #[error("--fault: {error}")]
    Fault { error: FaultParseError },
    /// The simulator refuses the scenario `scenario` with its flags (the field, the allowed
    /// range and the value are named).
    #[error("{scenario}: {error}")]
    Config {
        scenario: String,
        error: ConfigError,
    },
    #[error("{}: cannot create: {error}", path.display())]
    Create {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: write failed: {error}", path.display())]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// A `--fault` flag for a simulation at `physics_hz` ([`GpsFault::parse_cli_at`]).
///
/// # Errors
/// [`SimError::Fault`] naming the flag, the parameter and its allowed range.
pub fn parse_fault(spec: &str, physics_hz: f64) -> Result<GpsFault, SimError> {
    GpsFault::parse_cli_at(spec, physics_hz).map_err(|error| SimError::Fault { error })
}

/// Fastest pace `--speed` takes as a number (`max` runs unpaced).
pub const MAX_SPEED: f64 = 1e6;

/// `--speed`: a number in (0, [`MAX_SPEED`]] or `max` (unpaced).
fn parse_speed(s: &str) -> Result<f64, SimError> {
    if s == "max" {
        return Ok(f64::INFINITY);
    }
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= MAX_SPEED => Ok(v),
        _ => Err(SimError::Speed {
            value: s.to_string(),
        }),
    }
}

/// The simulation of `config`, or [`SimError::Config`] naming scenario `name`.
fn simulation(name: &str, config: SimConfig) -> Result<Simulation, SimError> {
    Simulation::new(config).map_err(|error| SimError::Config {
        scenario: name.to_string(),
        error,
    })
}

/// The open links of `--gcs`, `--api` and `--onboard`.
///
/// # Errors
/// A link flag that does not parse (the message names it).
pub fn link_specs(args: &SimArgs) -> anyhow::Result<Vec<super::serve::LinkSpec>> {
    use super::serve;
    Ok([
        (&args.gcs, serve::GCS_LINK),
        (&args.api, serve::API_LINK),
        (&args.onboard, serve::ONBOARD_LINK),
    ]
    .into_iter()
    .map(|(url, (n, local, _))| serve::parse_link(n, url, local))
    .collect::<anyhow::Result<Vec<_>>>()?
    .into_iter()
    .flatten()
    .collect())
}

/// Reads a scenario file (or the embedded default) into a run configuration
/// ([`crate::scenario::load`]).
///
/// # Errors
/// A message naming the file, the field and the reason.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<(String, SimConfig)> {
    Ok(crate::scenario::load(path)?)
}

/// `rcaapf sim`.
///
/// # Errors
/// Bad input (exit code 2 in `main`).
pub fn run(args: SimArgs) -> anyhow::Result<ExitCode> {
    let (name, mut cfg) = load_config(args.scenario.as_deref())?;
    if let Some(seed) = args.seed {
        cfg.seed = seed;
    }
    for f in &args.faults {
        cfg.faults.push(parse_fault(f, cfg.physics_hz)?);
    }
    if !(args.log_hz.is_finite() && args.log_hz > 0.0 && args.log_hz <= 1000.0) {
        return Err(SimError::LogHz { value: args.log_hz }.into());
    }
    if !args.headless {
        use super::serve;
        let links = link_specs(&args)?;
        if links.is_empty() {
            return Err(SimError::NoLink.into());
        }
        cfg.max_duration_s = args.max_duration.unwrap_or(f64::INFINITY);
        let signing = super::signing_key::load_opt(args.signing_key.as_deref())?.map(|key| {
            let epoch_us = args
                .signing_epoch
                .map_or(rcaapf_sim::vehicle::endpoint::SIM_EPOCH_UNIX_US, |s| {
                    s.saturating_mul(1_000_000)
                });
            (key, epoch_us)
        });
        let sim = simulation(&name, cfg)?;
        let report = serve::serve(
            sim,
            links,
            args.speed.unwrap_or(1.0),
            args.tlog.clone(),
            signing,
        )?;
        println!(
            "{}",
            serde_json::json!({"scenario": name, "outcome": report.outcome.map(|o| o.name()), "sim_time_s": report.sim_time_s, "wall_time_s": report.wall_time_s})
        );
        return Ok(ExitCode::SUCCESS);
    }
    let mut sim = simulation(&name, cfg)?;
    let mut csv = match &args.truth_csv {
        Some(p) => {
            let f = std::fs::File::create(p).map_err(|error| SimError::Create {
                path: p.clone(),
                error,
            })?;
            Some((
                std::io::BufWriter::new(f),
                TruthLog::new(args.log_hz, &sim),
                String::new(),
                p.clone(),
            ))
        }
        None => None,
    };
    if let Some((w, log, _, p)) = csv.as_mut() {
        writeln!(w, "{}", log.header()).map_err(|error| SimError::Write {
            path: p.clone(),
            error,
        })?;
    }
    let start = Instant::now();
    let mut write_err = None;
    let speed = args.speed;
    let summary = run_headless(&mut sim, |s| {
        if let Some((w, log, buf, _)) = csv.as_mut() {
            buf.clear();
            if log.maybe_row(s, buf) && write_err.is_none() {
                if let Err(e) = w.write_all(buf.as_bytes()) {
                    write_err = Some(e);
                }
            }
        }
        if let Some(speed) = speed.filter(|v| v.is_finite()) {
            // The one wall-clock reader: the real-time pacer.
            let target = Duration::from_secs_f64(s.time().as_secs_f64() / speed);
            let elapsed = start.elapsed();
            if target > elapsed + Duration::from_millis(2) {
                std::thread::sleep(target - elapsed);
            }
        }
    });
    let wall_s = start.elapsed().as_secs_f64();
    if let Some((mut w, _, _, p)) = csv {
        if let Some(error) = write_err.or_else(|| w.flush().err()) {
            return Err(SimError::Write { path: p, error }.into());
        }
    }
    print_summary(&name, &summary, wall_s, args.json);
    Ok(ExitCode::SUCCESS)
}

fn print_summary(name: &str, s: &Summary, wall_s: f64, json: bool) {
    let rtf = s.sim_time_s / wall_s.max(1e-9);
    if json {
        let mut v = serde_json::to_value(s).unwrap_or(serde_json::Value::Null);
        if let Some(o) = v.as_object_mut() {
            o.insert("scenario".into(), name.into());
            o.insert("wall_time_s".into(), wall_s.into());
            o.insert("real_time_factor".into(), rtf.into());
        }
        println!("{v}");
        return;
    }
    println!("scenario                  {name} (seed {})", s.seed);
    match s.obstacle {
        Some(i) => println!("outcome                   {} (obstacle {i})", s.outcome),
        None => println!("outcome                   {}", s.outcome),
    }
    println!(
        "gps faults                {}",
        if s.gps_faults.is_empty() {
            "none".to_string()
        } else {
            s.gps_faults.join(", ")
        }
    );
    println!("flight time               {:.1} s", s.flight_time_s);
    println!(
        "final distance to last wp {:.2} m",
        s.final_distance_to_last_waypoint_m
    );
    println!("max tracking error        {:.2} m", s.max_tracking_error_m);
    println!("max estimate error        {:.2} m", s.max_estimate_error_m);
    println!(
        "min obstacle clearance    {:.2} m",
        s.min_obstacle_clearance_m
    );
    println!("max tilt                  {:.1} deg", s.max_tilt_deg);
    println!(
        "real-time factor          {:.0}x ({:.1} s simulated in {:.3} s)",
        rtf, s.sim_time_s, wall_s
    );
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `rcaapf bench sim`: the headless real-time factor on the default scenario, beside a
/// baseline measured in the same run (the rigid body and motors alone, no autopilot or
/// sensors, for the same simulated time at the same rate).
///
/// # Errors
/// Bad scenario.
pub fn bench(args: BenchSimArgs) -> anyhow::Result<ExitCode> {
    let (name, cfg) = load_config(args.scenario.as_deref())?;
    let reps = args.reps.max(1);
    let mut full = Vec::new();
    let mut sim_s = 0.0;
    for _ in 0..reps {
        let mut sim = simulation(&name, cfg.clone())?;
        let t0 = Instant::now();
        let summary = run_headless(&mut sim, |_| {});
        let wall = t0.elapsed().as_secs_f64();
        sim_s = summary.sim_time_s;
        full.push(summary.sim_time_s / wall);
    }
    let mut base = Vec::new();
    for _ in 0..reps {
        base.push(physics_only_rtf(&cfg, sim_s));
    }
    let (full_m, base_m) = (median(full), median(base));
    println!(
        "bench sim: scenario {name}, physics {} Hz, {:.1} s simulated, median of {reps}",
        cfg.physics_hz, sim_s
    );
    println!(
        "  full SITL (sensors + estimator + control + physics)  {:>10.0}x real time",
        full_m
    );
    println!(
        "  baseline: rigid body + motors only                   {:>10.0}x real time",
        base_m
    );
    println!(
        "  full / baseline                                      {:>10.3}",
        full_m / base_m
    );
    println!(
        "  full / target (2000x)                                {:>10.2}",
        full_m / 2000.0
    );
    Ok(ExitCode::SUCCESS)
}

fn physics_only_rtf(cfg: &SimConfig, sim_s: f64) -> f64 {
    use nalgebra::{Vector3, Vector4};
    let dynamics = rcaapf_sim::dynamics::Dynamics::new(cfg.airframe.clone());
    let mut s = rcaapf_sim::dynamics::RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -50.0), 0.0);
    let hover = (cfg.airframe.mass_kg * rcaapf_sim::dynamics::GRAVITY_M_S2
        / (4.0 * cfg.airframe.thrust_coeff))
        .sqrt();
    let cmd = Vector4::repeat(hover);
    s.motor_rad_s = cmd;
    let dt = 1.0 / cfg.physics_hz;
    let n = (sim_s * cfg.physics_hz) as usize;
    let t0 = Instant::now();
    for _ in 0..n {
        dynamics.step(&mut s, &cmd, &Vector3::zeros(), dt);
    }
    let wall = t0.elapsed().as_secs_f64();
    std::hint::black_box(&s);
    sim_s / wall
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        sim: SimArgs,
    }

    #[test]
    fn every_default_link_stays_on_the_loopback() {
        let args = Cli::parse_from(["rcaapf-sim"]).sim;
        let links = link_specs(&args).unwrap();
        assert_eq!(links.len(), 3);
        for l in &links {
            assert!(l.bind.ip().is_loopback(), "{l:?}");
            assert!(l.remote.is_none_or(|r| r.ip().is_loopback()), "{l:?}");
        }
        // A flag that names another address exposes that link only.
        let args = Cli::parse_from(["rcaapf-sim", "--gcs", "udpin:0.0.0.0:18570"]).sim;
        let links = link_specs(&args).unwrap();
        assert!(links[0].bind.ip().is_unspecified());
        assert!(links[1..].iter().all(|l| l.bind.ip().is_loopback()));
    }
}
