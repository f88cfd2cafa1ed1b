//! `rcaapf companion`: the tokio + UDP driver around the sans-IO [`Companion`] core, as
//! `src/cli/serve.rs` is around the vehicle. One socket, one peer (the autopilot).
//!
//! - `--connect udpin:HOST:PORT` (default `udpin:0.0.0.0:14030`, the onboard link of
//!   `rcaapf sim`'s defaults): bind there and reply to the source address of the latest
//!   datagram that carried a valid frame from the vehicle (system 1, component 1). Garbage
//!   or other senders never redirect the replies.
//! - `--connect udpout:HOST:PORT`: bind an ephemeral port and send to HOST:PORT. Until the
//!   vehicle answers, the driver repeats the companion's first frame (its heartbeat) every quarter
//!   of a wall second, so a vehicle started after the companion still learns where it is.
//!
//! Time: the companion's logic runs on the vehicle's timestamps only. The wall clock here
//! bounds socket waits and paces that announcement, nothing else. Events go to stdout as JSON
//! lines (flushed per line) and, with `--events FILE`, to that file (flushed per batch), so a
//! SIGTERM or SIGINT (the default disposition: the process ends) loses nothing written.

use std::io::Write as _;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use rcaapf_mav::codec;
use tokio::net::UdpSocket;

use crate::companion::{Companion, CompanionConfig, Event};

/// The default link: PX4's onboard pair, companion side.
pub const DEFAULT_CONNECT: &str = "udpin:0.0.0.0:14030";

/// Arguments of `rcaapf companion`.
#[derive(clap::Args, Debug, Clone)]
pub struct CompanionArgs {
    /// The autopilot's onboard link: `udpin:HOST:PORT` (bind; reply to the vehicle's source
    /// address) or `udpout:HOST:PORT` (send to the vehicle there from an ephemeral port).
    #[arg(long, default_value = DEFAULT_CONNECT)]
    pub connect: String,
    /// Detect and report the fault, but do not act on it.
    #[arg(long)]
    pub no_recovery: bool,
    /// Also append the events (JSON lines) to this file.
    #[arg(long)]
    pub events: Option<PathBuf>,
    /// Settings (TOML, every key optional; see docs/companion.md).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Where the companion's link goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connect {
    /// Bind this address; the peer is whoever the vehicle's frames come from.
    In(SocketAddr),
    /// Send to this address from an ephemeral local port.
    Out(SocketAddr),
}

impl Connect {
    /// The address to bind.
    pub fn bind_addr(&self) -> SocketAddr {
        match *self {
            Connect::In(a) => a,
            Connect::Out(r) if r.is_ipv6() => SocketAddr::from(([0u16; 8], 0)),
            Connect::Out(_) => SocketAddr::from(([0, 0, 0, 0], 0)),
        }
    }
}

/// Parses `udpin:HOST:PORT` or `udpout:HOST:PORT` (`udp:` is `udpout:`; a `//` after the
/// colon is accepted, as in `udpin://0.0.0.0:14030`).
///
/// # Errors
/// A message quoting the value and saying what is wrong.
pub fn parse_connect(url: &str) -> anyhow::Result<Connect> {
    let (scheme, addr) = url.split_once(':').with_context(|| {
        format!("--connect {url:?}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    })?;
    let addr = addr.trim_start_matches("//");
    let resolve = || -> anyhow::Result<SocketAddr> {
        addr.to_socket_addrs()
            .with_context(|| format!("--connect {url:?}: cannot resolve {addr:?} (HOST:PORT)"))?
            .next()
            .with_context(|| format!("--connect {url:?}: no address for {addr:?}"))
    };
    match scheme {
        "udpin" => Ok(Connect::In(resolve()?)),
        "udpout" | "udp" => {
            let a = resolve()?;
            anyhow::ensure!(
                a.port() != 0,
                "--connect {url:?}: udpout needs the vehicle's port, got 0"
            );
            Ok(Connect::Out(a))
        }
        other => anyhow::bail!("--connect {url:?}: unknown scheme {other:?} (udpin or udpout)"),
    }
}

/// At most this many datagrams are read per loop turn before the companion polls.
const RECV_BURST: usize = 256;
/// Longest socket wait (wall): the loop turns at least this often.
const IDLE_WAIT: Duration = Duration::from_millis(200);
/// Announcement period in udpout mode until the vehicle answers (wall).
const ANNOUNCE_EVERY: Duration = Duration::from_millis(250);

/// Whether `bytes` holds at least one valid frame from the vehicle (system 1, component 1).
fn from_vehicle(bytes: &[u8]) -> bool {
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    codec::decode_datagram(bytes, &mut frames, &mut errors);
    frames
        .iter()
        .any(|f| (f.header.system_id, f.header.component_id) == (1, 1) && f.message.is_ok())
}

/// `rcaapf companion`: runs until killed.
///
/// # Errors
/// A bad `--connect`, a port that cannot be bound, an events file that cannot be written
/// (exit code 2 in `main`).
pub fn run(args: CompanionArgs) -> anyhow::Result<ExitCode> {
    let connect = parse_connect(&args.connect)?;
    let events_file = match &args.events {
        Some(p) => Some((
            std::io::BufWriter::new(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .with_context(|| format!("--events {}: cannot open", p.display()))?,
            ),
            p.clone(),
        )),
        None => None,
    };
    let mut cfg = match &args.config {
        Some(p) => crate::companion::config::load(p)?,
        None => CompanionConfig::default(),
    };
    if args.no_recovery {
        cfg.recovery = false;
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    match rt.block_on(drive(connect, &args.connect, cfg, events_file)) {
        Ok(never) => match never {},
        Err(e) => Err(e),
    }
}

/// The driver loop; returns only on an error.
async fn drive(
    connect: Connect,
    url: &str,
    cfg: CompanionConfig,
    mut events_file: Option<(std::io::BufWriter<std::fs::File>, PathBuf)>,
) -> anyhow::Result<std::convert::Infallible> {
    let socket = UdpSocket::bind(connect.bind_addr())
        .await
        .with_context(|| format!("--connect {url}: cannot bind {}", connect.bind_addr()))?;
    let local = socket.local_addr().context("local address")?;
    tracing::info!(
        "rcaapf companion: {} on {local}{}, recovery {}",
        match connect {
            Connect::In(_) => "listening",
            Connect::Out(_) => "connecting",
        },
        match connect {
            Connect::Out(r) => format!(" -> {r}"),
            Connect::In(_) => String::new(),
        },
        if cfg.recovery { "on" } else { "off" }
    );
    let mut comp = Companion::new(cfg);
    // The remote for udpout; learnt from the vehicle's frames for udpin.
    let mut peer: Option<SocketAddr> = match connect {
        Connect::Out(r) => Some(r),
        Connect::In(_) => None,
    };
    let mut vehicle_heard = false;
    let mut announce: Option<Vec<u8>> = None;
    let mut last_announce: Option<Instant> = None;
    let mut buf = vec![0u8; 65536];
    let stdout = std::io::stdout();
    loop {
        // 1. Wait (wall clock: its only use besides the announcement) for a datagram, then
        //    read what else is queued, up to a burst.
        let mut got = 0usize;
        // Err (timeout) or Ok(Err(_)) (ICMP port unreachable while the vehicle is not up,
        // and the like): nothing to read this turn.
        if let Ok(Ok((n, from))) = tokio::time::timeout(IDLE_WAIT, socket.recv_from(&mut buf)).await
        {
            got += 1;
            on_datagram(&mut comp, &buf[..n], from, &mut peer, &mut vehicle_heard);
        }
        while got > 0 && got < RECV_BURST {
            match socket.try_recv_from(&mut buf) {
                Ok((n, from)) => {
                    got += 1;
                    on_datagram(&mut comp, &buf[..n], from, &mut peer, &mut vehicle_heard);
                }
                Err(_) => break,
            }
        }
        // 2. The core's clock-driven work (its clock: the vehicle's timestamps).
        comp.poll();
        // 3. Output to the vehicle (dropped while no peer is known).
        while let Some(bytes) = comp.poll_transmit() {
            if announce.is_none() {
                announce = Some(bytes.clone());
            }
            if let Some(p) = peer {
                let _ = socket.try_send_to(&bytes, p);
            }
        }
        if !vehicle_heard {
            if let (Some(p), Some(a)) = (peer, announce.as_ref()) {
                if last_announce.is_none_or(|t| t.elapsed() >= ANNOUNCE_EVERY) {
                    last_announce = Some(Instant::now());
                    let _ = socket.try_send_to(a, p);
                }
            }
        }
        // 4. Events.
        let events = comp.drain_events();
        if events.is_empty() {
            continue;
        }
        let mut lines = String::new();
        for ev in &events {
            if let Ok(s) = serde_json::to_string(ev) {
                lines.push_str(&s);
                lines.push('\n');
            }
        }
        {
            // A closed stdout (the reader went away) does not stop the companion.
            let mut o = stdout.lock();
            let _ = o.write_all(lines.as_bytes());
            let _ = o.flush();
        }
        if let Some((f, p)) = events_file.as_mut() {
            f.write_all(lines.as_bytes())
                .and_then(|()| f.flush())
                .with_context(|| format!("--events {}: write failed", p.display()))?;
        }
        if events
            .iter()
            .any(|e| matches!(e.event, Event::Connected { .. }))
        {
            tracing::info!(
                "rcaapf companion: vehicle at {}",
                peer.map(|p| p.to_string()).unwrap_or_default()
            );
        }
    }
}

/// One datagram in: learn the peer from valid vehicle frames, hand the bytes to the core (which
/// skips garbage itself).
fn on_datagram(
    comp: &mut Companion,
    bytes: &[u8],
    from: SocketAddr,
    peer: &mut Option<SocketAddr>,
    vehicle_heard: &mut bool,
) {
    if from_vehicle(bytes) {
        *vehicle_heard = true;
        *peer = Some(from);
    }
    comp.handle_datagram(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connect_urls() {
        assert_eq!(
            parse_connect(DEFAULT_CONNECT).unwrap(),
            Connect::In("0.0.0.0:14030".parse().unwrap())
        );
        assert_eq!(
            parse_connect("udpin://127.0.0.1:5").unwrap(),
            Connect::In("127.0.0.1:5".parse().unwrap())
        );
        let out = parse_connect("udpout:127.0.0.1:14280").unwrap();
        assert_eq!(out, Connect::Out("127.0.0.1:14280".parse().unwrap()));
        assert_eq!(out.bind_addr(), "0.0.0.0:0".parse().unwrap());
        for bad in [
            "",
            "udpin",
            "tcp:1.2.3.4:5",
            "udpout:nohost",
            "udpout:127.0.0.1:0",
            "none",
        ] {
            assert!(parse_connect(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn garbage_is_not_from_the_vehicle() {
        assert!(!from_vehicle(&[]));
        assert!(!from_vehicle(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3]));
        assert!(!from_vehicle(&[0x55; 300]));
    }
}
