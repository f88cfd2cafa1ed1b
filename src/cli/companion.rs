//! `rcaapf companion`: the tokio + UDP driver around the sans-IO [`Companion`] core, as
//! `src/cli/serve.rs` is around the vehicle. One socket, one peer (the autopilot).
//!
//! - `--connect udpin:HOST:PORT` (default `udpin:127.0.0.1:14030`, the onboard link of
//!   `rcaapf sim`'s defaults): bind there; the source of the first datagram carrying a valid
//!   frame from the autopilot (its system and component, 1 and 1 by default) is pinned
//!   ([`PeerPin`]): frames are taken from it only and replies go to it only.
//! - `--connect udpout:HOST:PORT`: bind an ephemeral port (on the loopback when HOST is) and
//!   send to HOST:PORT, taking frames from that address only. Until the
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

use crate::companion::link::SignedLink;
use crate::companion::{Companion, CompanionConfig, Event};

/// The link id the companion signs with.
pub const COMPANION_LINK_ID: u8 = 0;

/// `bytes` with the frames `signing` refuses taken out (into `scratch`), or `bytes` as they
/// are without signing.
fn verify<'a>(
    signing: Option<&mut SignedLink>,
    bytes: &'a [u8],
    scratch: &'a mut Vec<u8>,
) -> &'a [u8] {
    match signing {
        Some(s) => {
            s.admit(bytes, scratch);
            scratch
        }
        None => bytes,
    }
}

/// The default link: PX4's onboard pair, companion side.
pub const DEFAULT_CONNECT: &str = "udpin:127.0.0.1:14030";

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
    /// MAVLink 2 signing with the key in FILE (64 hex characters, or a passphrase whose
    /// SHA-256 is the key): everything sent is signed; unsigned (but RADIO_STATUS), wrongly
    /// signed and replayed frames are dropped, and in udpin mode only a vehicle whose frames
    /// verify is pinned.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Keep the navigation checkpoint in FILE: written atomically each second of the
    /// vehicle's clock while recovering, read at start; a companion started again resumes
    /// from it if it matches the vehicle (same home and boot, at most 60 s old, a recovery
    /// under way). Off by default.
    #[arg(long, value_name = "FILE")]
    pub state_file: Option<PathBuf>,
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
            Connect::Out(r) => SocketAddr::new(super::udp::local_for(r.ip()), 0),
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
/// Silence of the vehicle (wall time) after which the companion announces itself again.
const ANNOUNCE_SILENCE: Duration = Duration::from_secs(1);

/// What a datagram holds from the autopilot `(system, component)`: a valid frame of its
/// (CRC good, fields valid), and among them a HEARTBEAT.
fn from_autopilot(bytes: &[u8], autopilot: (u8, u8)) -> (bool, bool) {
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    codec::decode_datagram(bytes, &mut frames, &mut errors);
    let ours = |f: &&codec::Frame| {
        (f.header.system_id, f.header.component_id) == autopilot && f.message.is_ok()
    };
    let valid = frames.iter().any(|f| ours(&f));
    let heartbeat = frames.iter().filter(ours).any(|f| f.header.message_id == 0);
    (valid, heartbeat)
}

/// The pinned peer is silent this long (wall) before another address may take its place.
pub const REPIN_SILENCE: Duration = Duration::from_secs(3);

/// The one address the companion takes frames from and sends to, sans-IO (the wall time is an
/// argument).
///
/// - `udpout`: the vehicle's address given; datagrams from any other address are dropped.
/// - `udpin`: unpinned until a datagram carries a valid frame from the autopilot's system and
///   component; its source is then pinned. Datagrams from any other address are dropped,
///   except that once the pinned address has sent no valid autopilot frame for
///   [`REPIN_SILENCE`], a datagram carrying a valid autopilot HEARTBEAT pins its source
///   instead (a vehicle restarted on another port).
#[derive(Debug, Clone)]
pub struct PeerPin {
    peer: Option<SocketAddr>,
    /// `udpout`: the peer never changes.
    fixed: bool,
    autopilot: (u8, u8),
    last_valid: Option<Instant>,
    dropped: u64,
    /// The pin moved to a new address since [`PeerPin::take_moved`] last said so.
    moved: bool,
}

impl PeerPin {
    pub fn new(connect: Connect, autopilot: (u8, u8)) -> Self {
        let (peer, fixed) = match connect {
            Connect::Out(r) => (Some(r), true),
            Connect::In(_) => (None, false),
        };
        Self {
            peer,
            fixed,
            autopilot,
            last_valid: None,
            dropped: 0,
            moved: false,
        }
    }

    /// A datagram `bytes` from `from` at wall time `now`: whether it goes to the companion.
    pub fn admit(&mut self, bytes: &[u8], from: SocketAddr, now: Instant) -> bool {
        let (valid, heartbeat) = from_autopilot(bytes, self.autopilot);
        let silent = self
            .last_valid
            .is_none_or(|t| now.saturating_duration_since(t) >= REPIN_SILENCE);
        let admit = match self.peer {
            Some(p) if p == from => true,
            None => valid,
            Some(_) => !self.fixed && heartbeat && silent,
        };
        if !admit {
            self.dropped += 1;
            return false;
        }
        if self.peer.is_some_and(|p| p != from) {
            self.moved = true;
        }
        self.peer = Some(from);
        if valid {
            self.last_valid = Some(now);
        }
        true
    }

    /// Whether the pin moved to a new address since the last call (the vehicle there is
    /// synced again: [`Companion::peer_changed`]).
    pub fn take_moved(&mut self) -> bool {
        std::mem::take(&mut self.moved)
    }

    /// Where replies go (None: nowhere yet).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Whether the autopilot has been heard at the peer.
    pub fn heard(&self) -> bool {
        self.last_valid.is_some()
    }

    /// Whether no valid frame has come for `quiet` (or none ever).
    pub fn silent(&self, now: Instant, quiet: Duration) -> bool {
        self.last_valid
            .is_none_or(|t| now.saturating_duration_since(t) >= quiet)
    }

    /// Datagrams dropped (from an address other than the peer's).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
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
    let signing = super::signing_key::load_opt(args.signing_key.as_deref())?
        .map(|key| SignedLink::new(key, COMPANION_LINK_ID));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    // A checkpoint that cannot be read is reported and not used: the companion starts as
    // without one (a recovery needs it up more than it needs the file).
    let state = args.state_file.as_ref().map(|p| State {
        resume: super::state_file::read(p).unwrap_or_else(|e| {
            tracing::warn!("rcaapf companion: {e:#}; starting without it");
            None
        }),
        path: p.clone(),
        next_us: 0,
        warned: false,
    });
    match rt.block_on(drive(
        connect,
        &args.connect,
        cfg,
        events_file,
        signing,
        state,
    )) {
        Ok(never) => match never {},
        Err(e) => Err(e),
    }
}

/// `--state-file`: the checkpoint read at start, the file, when the next write is due (vehicle
/// µs), and whether a failed write has been reported.
struct State {
    resume: Option<crate::companion::Checkpoint>,
    path: PathBuf,
    next_us: u64,
    warned: bool,
}

impl State {
    /// Writes the companion's checkpoint when due (nothing outside a recovery). A failed write
    /// is reported once and the companion goes on: its recovery matters more than the file.
    fn maybe_write(&mut self, comp: &Companion) {
        let now_us = (comp.time_s() * 1e6) as u64;
        if now_us < self.next_us {
            return;
        }
        self.next_us = now_us - now_us % super::state_file::STATE_PERIOD_US
            + super::state_file::STATE_PERIOD_US;
        if let Some(cp) = comp.checkpoint() {
            if let Err(e) = super::state_file::write(&self.path, &cp) {
                if !self.warned {
                    self.warned = true;
                    tracing::warn!("rcaapf companion: {e:#}");
                }
            }
        }
    }
}

/// The driver loop; returns only on an error.
async fn drive(
    connect: Connect,
    url: &str,
    cfg: CompanionConfig,
    mut events_file: Option<(std::io::BufWriter<std::fs::File>, PathBuf)>,
    mut signing: Option<SignedLink>,
    mut state: Option<State>,
) -> anyhow::Result<std::convert::Infallible> {
    let socket = UdpSocket::bind(connect.bind_addr())
        .await
        .with_context(|| format!("--connect {url}: cannot bind {}", connect.bind_addr()))?;
    let local = socket.local_addr().context("local address")?;
    tracing::info!(
        "rcaapf companion: {} on {local}{}, recovery {}{}",
        match connect {
            Connect::In(_) => "listening",
            Connect::Out(_) => "connecting",
        },
        match connect {
            Connect::Out(r) => format!(" -> {r}"),
            Connect::In(_) => String::new(),
        },
        if cfg.recovery { "on" } else { "off" },
        if signing.is_some() { ", signed" } else { "" }
    );
    let mut pin = PeerPin::new(
        connect,
        (cfg.autopilot_system_id, cfg.autopilot_component_id),
    );
    let mut comp = Companion::new(cfg);
    if let Some(cp) = state.as_mut().and_then(|s| s.resume.take()) {
        tracing::info!(
            "rcaapf companion: resuming from the checkpoint at {:.3} s if it matches the vehicle",
            cp.t_us as f64 * 1e-6
        );
        comp.resume_from(cp);
    }
    let mut announce: Option<Vec<u8>> = None;
    let mut last_announce: Option<Instant> = None;
    let mut buf = vec![0u8; 65536];
    let mut verified = Vec::new();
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
            let bytes = verify(signing.as_mut(), &buf[..n], &mut verified);
            if pin.admit(bytes, from, Instant::now()) {
                if pin.take_moved() {
                    comp.peer_changed();
                }
                comp.handle_datagram(bytes);
            }
        }
        while got > 0 && got < RECV_BURST {
            match socket.try_recv_from(&mut buf) {
                Ok((n, from)) => {
                    got += 1;
                    let bytes = verify(signing.as_mut(), &buf[..n], &mut verified);
                    if pin.admit(bytes, from, Instant::now()) {
                        if pin.take_moved() {
                            comp.peer_changed();
                        }
                        comp.handle_datagram(bytes);
                    }
                }
                Err(_) => break,
            }
        }
        // 2. The core's clock-driven work (its clock: the vehicle's timestamps), and the
        //    checkpoint on its clock.
        comp.poll();
        if let Some(s) = state.as_mut() {
            s.maybe_write(&comp);
        }
        // 3. Output to the vehicle (dropped while no peer is known).
        while let Some(mut bytes) = comp.poll_transmit() {
            if announce.is_none() {
                announce = Some(bytes.clone());
            }
            if let Some(s) = signing.as_mut() {
                s.sign(&mut bytes);
            }
            if let Some(p) = pin.peer() {
                let _ = socket.try_send_to(&bytes, p);
            }
        }
        // Announced until the vehicle is heard, and again whenever it falls silent (a vehicle
        // restarted on a `udpin` link answers only peers it has heard from; the companion's
        // own heartbeat runs on the vehicle's clock, which stops with it).
        if pin.silent(Instant::now(), ANNOUNCE_SILENCE) {
            if let (Some(p), Some(a)) = (pin.peer(), announce.as_ref()) {
                if last_announce.is_none_or(|t| t.elapsed() >= ANNOUNCE_EVERY) {
                    last_announce = Some(Instant::now());
                    match signing.as_mut() {
                        // A fresh timestamp each time: a repeated one is a replay.
                        Some(s) => {
                            let mut a = a.clone();
                            s.sign(&mut a);
                            let _ = socket.try_send_to(&a, p);
                        }
                        None => {
                            let _ = socket.try_send_to(a, p);
                        }
                    }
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
            .any(|e| matches!(e.event, Event::Connected { .. } | Event::PeerChanged { .. }))
        {
            tracing::info!(
                "rcaapf companion: vehicle at {} ({} datagrams from other addresses dropped{})",
                pin.peer().map(|p| p.to_string()).unwrap_or_default(),
                pin.dropped(),
                signing
                    .as_ref()
                    .map(|s| format!(
                        "; frames refused: unsigned {}, bad signature {}, replayed {}",
                        s.drops.unsigned, s.drops.bad_signature, s.drops.replayed
                    ))
                    .unwrap_or_default()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common as c;

    #[test]
    fn connect_urls() {
        assert_eq!(
            parse_connect(DEFAULT_CONNECT).unwrap(),
            Connect::In("127.0.0.1:14030".parse().unwrap())
        );
        assert_eq!(
            parse_connect("udpin://127.0.0.1:5").unwrap(),
            Connect::In("127.0.0.1:5".parse().unwrap())
        );
        let out = parse_connect("udpout:127.0.0.1:14280").unwrap();
        assert_eq!(out, Connect::Out("127.0.0.1:14280".parse().unwrap()));
        assert_eq!(out.bind_addr(), "127.0.0.1:0".parse().unwrap());
        let far = parse_connect("udpout:192.0.2.7:14280").unwrap();
        assert_eq!(far.bind_addr(), "0.0.0.0:0".parse().unwrap());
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
        assert_eq!(from_autopilot(&[], (1, 1)), (false, false));
        let f = [0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3];
        assert_eq!(from_autopilot(&f, (1, 1)), (false, false));
        assert_eq!(from_autopilot(&[0x55; 300], (1, 1)), (false, false));
        assert_eq!(
            from_autopilot(&frame(heartbeat(), 1, 1), (1, 1)),
            (true, true)
        );
        assert_eq!(
            from_autopilot(&frame(heartbeat(), 1, 1), (2, 1)),
            (false, false)
        );
    }

    fn heartbeat() -> c::MavMessage {
        c::MavMessage::HEARTBEAT(c::HEARTBEAT_DATA::default())
    }

    fn frame(m: c::MavMessage, sys: u8, comp: u8) -> Vec<u8> {
        codec::encode_v2(&m.into(), sys, comp, 0)
    }

    fn spoofed_time() -> c::MavMessage {
        c::MavMessage::SYSTEM_TIME(c::SYSTEM_TIME_DATA {
            time_unix_usec: 0,
            time_boot_ms: 4_000_000_000,
        })
    }

    #[test]
    fn only_the_pinned_vehicle_address_is_admitted() {
        // Given a udpin companion that heard the vehicle at V, when another socket A sends
        // valid autopilot frames (a SYSTEM_TIME, a GPS_RAW_INT, a HEARTBEAT), then they are
        // dropped while V keeps talking; after V has been silent for REPIN_SILENCE, a
        // HEARTBEAT from the autopilot's ids at A pins A (but not a SYSTEM_TIME, nor another
        // system's HEARTBEAT).
        let v: SocketAddr = "127.0.0.1:14280".parse().unwrap();
        let a: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let t0 = Instant::now();
        let mut pin = PeerPin::new(Connect::In("127.0.0.1:14030".parse().unwrap()), (1, 1));
        assert!(!pin.admit(b"hello", a, t0), "garbage pins nothing");
        assert!(
            !pin.admit(&frame(heartbeat(), 2, 1), a, t0),
            "another system pins nothing"
        );
        assert_eq!(pin.peer(), None);
        assert!(pin.admit(&frame(heartbeat(), 1, 1), v, t0));
        assert_eq!(pin.peer(), Some(v));
        assert!(!pin.take_moved(), "the first pin is no move");
        let gps = c::MavMessage::GPS_RAW_INT(c::GPS_RAW_INT_DATA {
            fix_type: c::GpsFixType::GPS_FIX_TYPE_3D_FIX,
            lat: 10,
            lon: 10,
            ..Default::default()
        });
        let soon = t0 + Duration::from_millis(500);
        for m in [spoofed_time(), gps, heartbeat()] {
            assert!(!pin.admit(&frame(m, 1, 1), a, soon));
        }
        assert!(
            pin.admit(b"garbage", v, soon),
            "the peer's datagrams all go in"
        );
        assert_eq!(pin.peer(), Some(v));
        let later = t0 + REPIN_SILENCE + Duration::from_millis(10);
        assert!(!pin.admit(&frame(spoofed_time(), 1, 1), a, later));
        assert!(!pin.admit(&frame(heartbeat(), 9, 1), a, later));
        assert!(pin.admit(&frame(heartbeat(), 1, 1), a, later));
        assert_eq!(pin.peer(), Some(a));
        // The move is told once (the companion syncs the vehicle there again).
        assert!(pin.take_moved());
        assert!(!pin.take_moved());
        assert_eq!(pin.dropped(), 7);
        // udpout: the given address only, whatever is silent.
        let mut out = PeerPin::new(Connect::Out(v), (1, 1));
        assert!(!out.admit(&frame(heartbeat(), 1, 1), a, later + REPIN_SILENCE));
        assert!(out.admit(&frame(heartbeat(), 1, 1), v, later));
        assert!(out.heard());
    }

    #[test]
    fn with_signing_only_a_vehicle_whose_frames_verify_is_pinned() {
        // Given a udpin companion with signing on, when another socket sends the autopilot's
        // HEARTBEAT unsigned and signed with another key, then nothing is pinned; the
        // vehicle's signed HEARTBEAT pins the vehicle.
        use rcaapf_mav::signing::{Signing, SigningKey};
        let key = SigningKey::from_passphrase("link key");
        let mut link = SignedLink::new(key.clone(), COMPANION_LINK_ID);
        let mut pin = PeerPin::new(Connect::In("127.0.0.1:14030".parse().unwrap()), (1, 1));
        let v: SocketAddr = "127.0.0.1:14280".parse().unwrap();
        let a: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let t0 = Instant::now();
        let mut wrong = Signing::new(SigningKey::from_passphrase("guess"), 0);
        wrong.set_clock(10);
        let mut forged = frame(heartbeat(), 1, 1);
        wrong.sign(&mut forged);
        let mut scratch = Vec::new();
        for b in [frame(heartbeat(), 1, 1), forged] {
            let bytes = verify(Some(&mut link), &b, &mut scratch);
            assert!(!pin.admit(bytes, a, t0));
        }
        assert_eq!(pin.peer(), None);
        assert_eq!((link.drops.unsigned, link.drops.bad_signature), (1, 1));
        let mut vehicle = Signing::new(key, 2);
        vehicle.set_clock(1_000);
        let mut good = frame(heartbeat(), 1, 1);
        vehicle.sign(&mut good);
        let bytes = verify(Some(&mut link), &good, &mut scratch);
        assert!(pin.admit(bytes, v, t0));
        assert_eq!(pin.peer(), Some(v));
    }

    #[test]
    fn a_spoofed_clock_or_gps_from_another_address_changes_nothing() {
        // Given a companion fed by the pin, when a SYSTEM_TIME of 4e9 ms comes from the
        // vehicle's ids at another address, then its clock does not move.
        let v: SocketAddr = "127.0.0.1:14280".parse().unwrap();
        let a: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let t0 = Instant::now();
        let mut pin = PeerPin::new(Connect::In("127.0.0.1:14030".parse().unwrap()), (1, 1));
        let mut comp = Companion::new(CompanionConfig::default());
        let time = |ms: u32| {
            frame(
                c::MavMessage::SYSTEM_TIME(c::SYSTEM_TIME_DATA {
                    time_unix_usec: 0,
                    time_boot_ms: ms,
                }),
                1,
                1,
            )
        };
        for (bytes, from) in [
            (time(10_000), v),
            (time(4_000_000_000), a),
            (time(10_100), v),
        ] {
            if pin.admit(&bytes, from, t0) {
                comp.handle_datagram(&bytes);
            }
        }
        assert!((comp.time_s() - 10.1).abs() < 1e-9, "{}", comp.time_s());
    }
}
