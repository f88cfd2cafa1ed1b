//! `rcaapf bench fly`: where the time of a full in-process mission (`rcaapf fly --log-hz 0`,
//! what `rcaapf campaign faults` flies per draw) goes, by layers measured in the same run:
//!
//! 1. the SITL alone, headless (scripted pilot, no MAVLink): the baseline;
//! 2. the SITL behind its MAVLink endpoint, the mission flown by the scripted ground station,
//!    and an onboard client that asks for the companion's streams and decodes every frame it
//!    gets, but runs no companion;
//! 3. the full mission: the same with the companion (`fly::fly`).
//!
//! The flights of the three layers differ (the headless pilot, no recovery, the recovery), so
//! the split is per simulated second: layer costs in wall µs per simulated second, the
//! differences between layers attributed to what the layer adds. It also times the frame CRC
//! of the vehicle's own traffic with the codec's sliced tables and with `mavlink_core`'s
//! byte-wise one (the baseline), on the same frames in the same run.

use std::process::ExitCode;
use std::time::Instant;

use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;
use rcaapf_mav::codec;
use rcaapf_sim::headless::run_headless;
use rcaapf_sim::runner::{Outcome, SimConfig, Simulation};
use rcaapf_sim::vehicle::endpoint::VehicleEndpoint;

use crate::companion::link::Outbox;
use crate::companion::CompanionConfig;
use crate::fly::{fly, ScriptedGcs, GCS_LINK, ONBOARD_LINK};

#[derive(clap::Args, Debug, Clone)]
pub struct BenchFlyArgs {
    /// Scenario (default: the built-in one, a 25 m offset at 60 s).
    #[arg(long)]
    pub scenario: Option<std::path::PathBuf>,
    /// Repetitions of each layer (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

/// The onboard side of layer 2: the companion's stream requests, then every frame decoded
/// and dropped.
struct OnboardDrain {
    out: Outbox,
    asked: bool,
    frames: Vec<codec::Frame>,
    errors: Vec<codec::DecodeError>,
    decoded: u64,
}

impl OnboardDrain {
    fn new() -> Self {
        Self {
            out: Outbox::new(1, 191),
            asked: false,
            frames: Vec::new(),
            errors: Vec::new(),
            decoded: 0,
        }
    }
    /// The requests of the companion's sync (HIGHRES_IMU and ATTITUDE_QUATERNION at its IMU
    /// rate, GPS_RAW_INT and LOCAL_POSITION_NED at 10 Hz).
    fn ask(&mut self, imu_rate_hz: f64) {
        let iv = (1e6 / imu_rate_hz).round() as f32;
        for (id, interval_us) in [
            (105.0, iv),
            (31.0, iv),
            (24.0, 100_000.0),
            (32.0, 100_000.0),
        ] {
            self.out.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
                param1: id,
                param2: interval_us,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: e(511),
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            }));
        }
        self.asked = true;
    }
    fn handle_datagram(&mut self, bytes: &[u8]) {
        self.frames.clear();
        self.errors.clear();
        codec::decode_datagram(bytes, &mut self.frames, &mut self.errors);
        self.decoded += self.frames.len() as u64;
    }
}

/// Layer 2: returns (simulated s, wall s, frames decoded onboard, the vehicle's frames when
/// `keep_frames`).
fn mavlink_layer(
    cfg: &SimConfig,
    imu_rate_hz: f64,
    keep_frames: bool,
) -> anyhow::Result<(f64, f64, u64, Vec<Vec<u8>>)> {
    let mut sim = Simulation::new(cfg.clone()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut ep = VehicleEndpoint::new(2, &sim);
    let mut gcs = ScriptedGcs::new(&sim);
    let mut onboard = OnboardDrain::new();
    let mut kept = Vec::new();
    let t0 = Instant::now();
    loop {
        let done = sim.step().is_some();
        ep.poll(&mut sim);
        while let Some(o) = ep.poll_transmit() {
            if o.goes_to(GCS_LINK) {
                gcs.handle_datagram(&o.bytes);
            }
            if o.goes_to(ONBOARD_LINK) {
                onboard.handle_datagram(&o.bytes);
            }
            if keep_frames {
                kept.push(o.bytes);
            } else {
                ep.recycle(o.bytes);
            }
        }
        if !onboard.asked {
            onboard.ask(imu_rate_hz);
        }
        gcs.poll();
        while let Some(b) = onboard.out.pop() {
            ep.handle_datagram(&mut sim, ONBOARD_LINK, &b);
        }
        while let Some(b) = gcs.poll_transmit() {
            ep.handle_datagram(&mut sim, GCS_LINK, &b);
        }
        if done {
            break;
        }
        if gcs.finished() {
            sim.finish(Outcome::Landed);
            break;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    Ok((sim.time().as_secs_f64(), wall, onboard.decoded, kept))
}

/// A frame from its length byte to its payload's end (what the CRC covers, before the
/// extra byte).
fn body(f: &[u8]) -> &[u8] {
    &f[1.min(f.len())..f.len().saturating_sub(2).max(1.min(f.len()))]
}

/// Wall ns per frame of both CRCs over `frames` (header to payload, as the codec checks
/// them), and whether they agreed on every frame.
fn crc_timing(frames: &[Vec<u8>], reps: usize) -> (f64, f64, bool) {
    let mut agree = true;
    for f in frames {
        agree &= codec::calculate_crc(body(f), 50) == mavlink::calculate_crc(body(f), 50);
    }
    let n = (frames.len() * reps).max(1) as f64;
    let time = |crc: &dyn Fn(&[u8], u8) -> u16| {
        let t0 = Instant::now();
        let mut acc = 0u16;
        for _ in 0..reps {
            for f in frames {
                acc ^= crc(std::hint::black_box(body(f)), 50);
            }
        }
        std::hint::black_box(acc);
        t0.elapsed().as_secs_f64() * 1e9 / n
    };
    let ours = time(&codec::calculate_crc);
    let theirs = time(&mavlink::calculate_crc);
    (ours, theirs, agree)
}

/// # Errors
/// A scenario that does not load or a configuration the simulator refuses.
pub fn run(args: BenchFlyArgs) -> anyhow::Result<ExitCode> {
    let (name, cfg) = super::sim::load_config(args.scenario.as_deref())?;
    let reps = args.reps.max(1);
    let companion = CompanionConfig::default();
    // Per layer: wall µs per simulated second, and the simulated seconds of the last rep.
    let (mut sitl, mut link, mut full) = (Vec::new(), Vec::new(), Vec::new());
    let (mut sitl_s, mut link_s, mut full_s, mut full_wall) = (0.0, 0.0, 0.0, Vec::new());
    let mut decoded = 0;
    let mut frames = Vec::new();
    // Interleaved, so that a load change on a shared machine hits every layer alike.
    for rep in 0..reps {
        let mut sim = Simulation::new(cfg.clone()).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let t0 = Instant::now();
        let s = run_headless(&mut sim, |_| {});
        let wall = t0.elapsed().as_secs_f64();
        sitl_s = s.sim_time_s;
        sitl.push(wall * 1e6 / s.sim_time_s);

        let (sim_s, wall, n, kept) = mavlink_layer(&cfg, companion.imu_rate_hz, rep == 0)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        if rep == 0 {
            frames = kept;
        }
        link_s = sim_s;
        decoded = n;
        link.push(wall * 1e6 / sim_s);

        let t0 = Instant::now();
        let (report, _) = fly(cfg.clone(), companion.clone(), 10.0, 0.0, false)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let wall = t0.elapsed().as_secs_f64();
        full_s = report.summary.sim_time_s;
        full_wall.push(wall);
        full.push(wall * 1e6 / full_s);
    }
    let (sitl_m, link_m, full_m) = (median(sitl), median(link), median(full));
    let wall_m = median(full_wall);
    let (crc_ours, crc_base, agree) = crc_timing(&frames, 20);
    let bytes: usize = frames.iter().map(Vec::len).sum();
    println!(
        "bench fly: scenario {name}, physics {} Hz, median of {reps} (layers interleaved)",
        cfg.physics_hz
    );
    println!("  layer                                              sim s   wall µs per sim s   real time");
    let row = |label: &str, s: f64, us: f64| {
        println!("  {label:<50} {s:>6.1}   {us:>17.1}   {:>8.0}x", 1e6 / us)
    };
    row("1 SITL alone, headless (baseline)", sitl_s, sitl_m);
    row(
        "2 SITL + MAVLink endpoint + GCS + onboard decode",
        link_s,
        link_m,
    );
    row("3 full mission (+ companion), rcaapf fly", full_s, full_m);
    println!(
        "  full mission: {:.1} ms wall for {full_s:.1} s simulated: {:.1} missions/s per core",
        wall_m * 1e3,
        1.0 / wall_m
    );
    println!(
        "  full / SITL alone (cost per simulated second)  {:>8.2}",
        full_m / sitl_m
    );
    println!("  split of the full mission's cost per simulated second:");
    println!(
        "    SITL (physics, sensors, autopilot)            {:>5.1} %",
        100.0 * sitl_m / full_m
    );
    println!(
        "    MAVLink encode/decode/routing + scripted GCS  {:>5.1} %",
        100.0 * (link_m - sitl_m) / full_m
    );
    println!(
        "    companion (its filters, detection, planning)  {:>5.1} %",
        100.0 * (full_m - link_m) / full_m
    );
    println!(
        "  frame CRC over the {} frames ({bytes} bytes) the vehicle sent in layer 2 ({decoded} decoded onboard):",
        frames.len()
    );
    println!("    codec::calculate_crc (slicing-by-8)           {crc_ours:>7.1} ns/frame");
    println!("    mavlink_core::calculate_crc (baseline)        {crc_base:>7.1} ns/frame");
    println!(
        "    ours / baseline                               {:>7.3} (same CRC on every frame: {agree})",
        crc_ours / crc_base
    );
    Ok(ExitCode::SUCCESS)
}
