//! `rcaapf bench mavlink`: the real-time factor the SITL keeps while serving MAVLink unpaced
//! (beside the headless factor of the same flight, measured in the same run), and the time to
//! upload a 100-item mission over loopback UDP (beside one PARAM_REQUEST_READ round trip).

use std::net::UdpSocket;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use mavlink::dialects::common::{self as c, MavMessage as M};
use num_traits::FromPrimitive;
use rcaapf_mav::codec::{self, AnyMessage};
use rcaapf_sim::headless::run_headless;
use rcaapf_sim::runner::Simulation;

use super::serve::{self, LinkSpec};

#[derive(clap::Args, Debug, Clone)]
pub struct BenchMavlinkArgs {
    /// Scenario (default: the built-in one).
    #[arg(long)]
    pub scenario: Option<std::path::PathBuf>,
    /// Simulated seconds to serve unpaced.
    #[arg(long, default_value_t = 120.0)]
    pub sim_seconds: f64,
    /// Mission uploads to time (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub uploads: usize,
    /// Local port of the bench client (the vehicle's GCS link sends to it).
    #[arg(long, default_value_t = 24550)]
    pub port: u16,
}

fn e<T: FromPrimitive + Default>(v: u32) -> T {
    T::from_u32(v).unwrap_or_default()
}

struct Client {
    sock: UdpSocket,
    vehicle: Option<std::net::SocketAddr>,
    seq: u8,
    buf: Vec<u8>,
}

impl Client {
    fn bind(port: u16) -> anyhow::Result<Self> {
        let sock = UdpSocket::bind(("127.0.0.1", port))
            .with_context(|| format!("bench client: cannot bind 127.0.0.1:{port}"))?;
        sock.set_read_timeout(Some(Duration::from_millis(200)))?;
        Ok(Self {
            sock,
            vehicle: None,
            seq: 0,
            buf: vec![0; 65536],
        })
    }

    fn send(&mut self, m: M) -> anyhow::Result<()> {
        let to = self.vehicle.context("no vehicle heard yet")?;
        let bytes = codec::encode_v2(&m.into(), 245, 190, self.seq);
        self.seq = self.seq.wrapping_add(1);
        self.sock.send_to(&bytes, to)?;
        Ok(())
    }

    /// Waits up to `timeout` for a message `pick` accepts.
    fn wait<T>(&mut self, timeout: Duration, pick: impl Fn(&M) -> Option<T>) -> Option<T> {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            let Ok((n, from)) = self.sock.recv_from(&mut self.buf) else {
                continue;
            };
            self.vehicle.get_or_insert(from);
            let (mut frames, mut errors) = (Vec::new(), Vec::new());
            codec::decode_datagram(&self.buf[..n], &mut frames, &mut errors);
            for f in frames {
                if let Ok(AnyMessage::Common(m)) = f.message {
                    if let Some(v) = pick(&m) {
                        return Some(v);
                    }
                }
            }
        }
        None
    }

    fn upload(&mut self, home: rcaapf_mav::geo::GeoPoint, n: u16) -> anyhow::Result<f64> {
        let frame = rcaapf_mav::geo::LocalFrame::new(home);
        let t0 = Instant::now();
        self.send(M::MISSION_COUNT(c::MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            mission_type: e(0),
            opaque_id: 0,
        }))?;
        loop {
            let got = self.wait(Duration::from_secs(5), |m| match m {
                M::MISSION_REQUEST_INT(r) => Some(Ok(r.seq)),
                M::MISSION_ACK(a) => Some(Err(a.mavtype as u32)),
                _ => None,
            });
            match got {
                Some(Ok(seq)) => {
                    let g = frame.to_geo(nalgebra::Vector3::new(
                        5.0 * seq as f64,
                        10.0 * (seq % 2) as f64,
                        0.0,
                    ));
                    self.send(M::MISSION_ITEM_INT(c::MISSION_ITEM_INT_DATA {
                        param4: f32::NAN,
                        x: rcaapf_mav::geo::units::deg_to_e7(g.lat_deg),
                        y: rcaapf_mav::geo::units::deg_to_e7(g.lon_deg),
                        z: 20.0,
                        seq,
                        command: e(16),
                        target_system: 1,
                        target_component: 1,
                        frame: e(3),
                        autocontinue: 1,
                        ..Default::default()
                    }))?;
                }
                Some(Err(0)) => return Ok(t0.elapsed().as_secs_f64()),
                Some(Err(code)) => anyhow::bail!("upload rejected with MAV_MISSION_RESULT {code}"),
                None => anyhow::bail!("upload timed out"),
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// # Errors
/// Socket errors, a port in use, a scenario that does not load.
pub fn run(args: BenchMavlinkArgs) -> anyhow::Result<ExitCode> {
    let (name, mut cfg) = super::sim::load_config(args.scenario.as_deref())?;
    let home = cfg.home;
    // 1. Headless baseline: the same flight for the same simulated time.
    cfg.max_duration_s = args.sim_seconds;
    let mut sim = Simulation::new(cfg.clone()).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let t0 = Instant::now();
    let s = run_headless(&mut sim, |_| {});
    let headless_rtf = s.sim_time_s / t0.elapsed().as_secs_f64();

    // 2. Served unpaced, with a client draining the telemetry and starting the mission.
    let mut client = Client::bind(args.port)?;
    let link = LinkSpec {
        name: "gcs".into(),
        bind: "127.0.0.1:0".parse()?,
        remote: Some(format!("127.0.0.1:{}", args.port).parse()?),
    };
    let sim = Simulation::new(cfg.clone()).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let server =
        std::thread::spawn(move || serve::serve(sim, vec![link], f64::INFINITY, None, None));
    client
        .wait(Duration::from_secs(5), |m| {
            matches!(m, M::HEARTBEAT(_)).then_some(())
        })
        .context("no heartbeat from the served vehicle")?;
    client.send(M::COMMAND_LONG(c::COMMAND_LONG_DATA {
        command: e(300),
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }))?;
    let mut frames = 0u64;
    let served = loop {
        if client
            .wait(Duration::from_millis(50), |_| Some(()))
            .is_some()
        {
            frames += 1;
        }
        if server.is_finished() {
            break server
                .join()
                .map_err(|_| anyhow::anyhow!("server thread panicked"))??;
        }
    };
    let served_rtf = served.sim_time_s / served.wall_time_s;

    // 3. Mission upload of 100 items at real time, against one parameter round trip.
    drop(client);
    let mut client = Client::bind(args.port)?;
    let link = LinkSpec {
        name: "gcs".into(),
        bind: "127.0.0.1:0".parse()?,
        remote: Some(format!("127.0.0.1:{}", args.port).parse()?),
    };
    let mut cfg1 = cfg.clone();
    cfg1.max_duration_s = 3600.0;
    let sim = Simulation::new(cfg1).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let server = std::thread::spawn(move || serve::serve(sim, vec![link], 1.0, None, None));
    client
        .wait(Duration::from_secs(5), |m| {
            matches!(m, M::HEARTBEAT(_)).then_some(())
        })
        .context("no heartbeat")?;
    let mut rtts = Vec::new();
    for _ in 0..20 {
        let t = Instant::now();
        client.send(M::PARAM_REQUEST_READ(c::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "MPC_XY_P".into(),
        }))?;
        client
            .wait(Duration::from_secs(2), |m| {
                matches!(m, M::PARAM_VALUE(_)).then_some(())
            })
            .context("no PARAM_VALUE")?;
        rtts.push(t.elapsed().as_secs_f64());
    }
    let mut uploads = Vec::new();
    for _ in 0..args.uploads.max(1) {
        uploads.push(client.upload(home, 100)?);
    }
    drop(server); // the server thread ends with the process
    let (rtt, up) = (median(rtts), median(uploads));
    println!("bench mavlink: scenario {name}");
    println!(
        "  headless real-time factor (baseline)            {:>10.0}x",
        headless_rtf
    );
    println!(
        "  served unpaced over UDP, {frames} datagrams read   {:>10.0}x  ({:.0}% of headless)",
        served_rtf,
        100.0 * served_rtf / headless_rtf
    );
    println!(
        "  100-item mission upload over loopback (median)  {:>10.1} ms",
        up * 1e3
    );
    println!("  one PARAM_REQUEST_READ round trip (median)      {:>10.2} ms  (upload = {:.0} round trips)", rtt * 1e3, up / rtt);
    Ok(ExitCode::SUCCESS)
}
