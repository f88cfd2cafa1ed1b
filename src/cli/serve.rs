//! `rcaapf sim` without `--headless`: the tokio + UDP driver around the sans-IO vehicle
//! endpoint, with PX4 SITL's links. The wall clock here paces the simulation at `--speed`
//! times real time and ages the peers of a link (one silent for [`PEER_SILENCE`] may give its
//! place); every timestamp sent is simulation time.

use std::collections::VecDeque;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use rcaapf_mav::signing::SigningKey;
use rcaapf_sim::runner::{Outcome, Simulation};
use rcaapf_sim::vehicle::endpoint::{EndpointConfig, Outgoing, VehicleEndpoint};
use tokio::net::UdpSocket;

/// PX4 SITL's ports: (name, local port, remote port).
pub const GCS_LINK: (&str, u16, u16) = ("gcs", 18570, 14550);
pub const API_LINK: (&str, u16, u16) = ("api", 14580, 14540);
/// The onboard link for the companion (PX4's onboard link uses the same pair).
pub const ONBOARD_LINK: (&str, u16, u16) = ("onboard", 14280, 14030);

/// A link: where to bind and, for `udpout`, where to send first.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSpec {
    pub name: String,
    pub bind: SocketAddr,
    pub remote: Option<SocketAddr>,
}

/// Parses `udpout:HOST:PORT` (send first to HOST:PORT from `default_local`, bound as
/// [`super::udp::local_for`] says),
/// `udpin:HOST:PORT` (bind there; reply to whoever sends) or `none`.
///
/// # Errors
/// A message naming the link and what is wrong.
pub fn parse_link(name: &str, url: &str, default_local: u16) -> anyhow::Result<Option<LinkSpec>> {
    if url == "none" {
        return Ok(None);
    }
    let (kind, addr) = url.split_once(':').with_context(|| {
        format!("--{name} {url:?}: expected udpout:HOST:PORT, udpin:HOST:PORT or none")
    })?;
    let resolve = |a: &str| -> anyhow::Result<SocketAddr> {
        a.to_socket_addrs()
            .with_context(|| format!("--{name} {url:?}: cannot resolve {a:?}"))?
            .next()
            .with_context(|| format!("--{name} {url:?}: no address for {a:?}"))
    };
    match kind.trim_end_matches("://") {
        "udpout" | "udp" => {
            let remote = resolve(addr.trim_start_matches("//"))?;
            Ok(Some(LinkSpec {
                name: name.into(),
                bind: SocketAddr::new(super::udp::local_for(remote.ip()), default_local),
                remote: Some(remote),
            }))
        }
        "udpin" => Ok(Some(LinkSpec {
            name: name.into(),
            bind: resolve(addr.trim_start_matches("//"))?,
            remote: None,
        })),
        other => {
            anyhow::bail!("--{name} {url:?}: unknown scheme {other:?} (udpout, udpin or none)")
        }
    }
}

struct Link {
    spec: LinkSpec,
    socket: UdpSocket,
    peers: Peers,
    /// The frames waiting for the `udpout` remote.
    remote_queue: OutQueue,
}

/// At most this many peers per link.
pub const PEERS_MAX: usize = 16;
/// The peer number of a sender with no place among the peers.
pub const NO_PEER: u32 = u32::MAX;
/// A peer silent this long (wall time) may give its place to a new sender.
pub const PEER_SILENCE: Duration = Duration::from_secs(5);
/// At most this many frames wait for one peer (as many as the endpoint's own outbox holds);
/// the oldest is dropped beyond it.
pub const PEER_QUEUE_MAX: usize = rcaapf_sim::vehicle::endpoint::OUTBOX_MAX;

/// The frames waiting to be sent to one address: bounded, so that a peer whose frames pile
/// up (a flood of its own requests) loses its oldest, nobody else's.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct OutQueue {
    frames: VecDeque<Vec<u8>>,
    /// Frames dropped because the queue was full.
    pub dropped: u64,
}

impl OutQueue {
    pub fn push(&mut self, bytes: &[u8]) {
        if self.frames.len() >= PEER_QUEUE_MAX {
            self.frames.pop_front();
            self.dropped += 1;
        }
        self.frames.push_back(bytes.to_vec());
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Sends the frames to `to` while the socket takes them; what it cannot take now (would
    /// block) waits for the next turn.
    fn flush(&mut self, socket: &UdpSocket, to: SocketAddr) {
        while let Some(f) = self.frames.front() {
            match socket.try_send_to(f, to) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                // Sent, or refused for good (ICMP unreachable and the like): done with it.
                _ => {
                    self.frames.pop_front();
                }
            }
        }
    }
}

/// A peer of a link: its address, the number the endpoint knows it by, when it was last
/// heard with a valid frame, and its own outbound queue.
#[derive(Debug, Clone, PartialEq)]
pub struct Peer {
    pub addr: SocketAddr,
    pub id: u32,
    last_heard: Instant,
    pub queue: OutQueue,
}

/// The peers of a link, the addresses the vehicle sends to besides a `udpout` remote: the
/// senders of datagrams that held at least one valid frame (CRC good; signed when signing
/// is on), at most [`PEERS_MAX`]. A sender of garbage alone never becomes one, and a new
/// sender takes the place of a peer only once that peer has been silent for
/// [`PEER_SILENCE`]: senders that keep talking cannot push out a ground station that does.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Peers {
    peers: Vec<Peer>,
    next_id: u32,
    /// Senders of valid frames refused for want of a place.
    pub refused: u64,
}

impl Peers {
    /// The number `from` is known by at wall time `now`: its peer id, the one it gets if it
    /// becomes one, or [`NO_PEER`] when there is no place for it (what answers it alone then
    /// reaches no one).
    pub fn id_for(&self, from: SocketAddr, now: Instant) -> u32 {
        if let Some(p) = self.peers.iter().find(|p| p.addr == from) {
            return p.id;
        }
        let room = self.peers.len() < PEERS_MAX
            || self
                .peers
                .iter()
                .any(|p| now.saturating_duration_since(p.last_heard) >= PEER_SILENCE);
        if room {
            self.next_id + 1
        } else {
            NO_PEER
        }
    }

    /// A datagram from `from` at wall time `now` that held `valid_frames` valid frames.
    pub fn heard(&mut self, from: SocketAddr, valid_frames: u64, now: Instant) {
        if valid_frames == 0 {
            return;
        }
        if let Some(p) = self.peers.iter_mut().find(|p| p.addr == from) {
            p.last_heard = now;
            return;
        }
        if self.peers.len() >= PEERS_MAX {
            let (k, oldest) = self
                .peers
                .iter()
                .enumerate()
                .min_by_key(|(_, p)| p.last_heard)
                .map(|(k, p)| (k, p.last_heard))
                .expect("a full table");
            if now.saturating_duration_since(oldest) < PEER_SILENCE {
                self.refused += 1;
                return;
            }
            self.peers.remove(k);
        }
        self.next_id += 1;
        self.peers.push(Peer {
            addr: from,
            id: self.next_id,
            last_heard: now,
            queue: OutQueue::default(),
        });
    }

    pub fn iter(&self) -> impl Iterator<Item = &SocketAddr> {
        self.peers.iter().map(|p| &p.addr)
    }

    /// Queues `out` for the peers it is for (all, or the one it names).
    fn queue(&mut self, out: &Outgoing) {
        for p in &mut self.peers {
            if out.peer.is_none_or(|id| id == p.id) {
                p.queue.push(&out.bytes);
            }
        }
    }

    /// Frames dropped from full peer queues, in all.
    pub fn dropped(&self) -> u64 {
        self.peers.iter().map(|p| p.queue.dropped).sum()
    }
}
/// At most this many datagrams are read per link and loop turn (a flood cannot starve the
/// simulation; the kernel drops the rest).
const RECV_BURST: usize = 256;

/// Speeds at or above this are "as fast as possible" (no pacing, no sleeping).
pub const MAX_SPEED: f64 = 1e6;

/// What the server did, for the caller's summary.
pub struct ServeReport {
    pub outcome: Option<Outcome>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
}

/// Serves MAVLink until the run ends (collision, crash, out of bounds, or `max_duration_s`).
///
/// # Errors
/// Socket or tlog errors.
pub fn serve(
    mut sim: Simulation,
    links: Vec<LinkSpec>,
    speed: f64,
    tlog: Option<PathBuf>,
    signing: Option<(SigningKey, u64)>,
) -> anyhow::Result<ServeReport> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(async move {
        let mut open = Vec::new();
        for spec in links {
            let socket = UdpSocket::bind(spec.bind).await.with_context(|| format!("{} link: cannot bind {}", spec.name, spec.bind))?;
            open.push(Link { spec, socket, peers: Peers::default(), remote_queue: OutQueue::default() });
        }
        // The mission protocol's timeouts follow the ground station's clock: `speed` times
        // longer in simulated time; none when unpaced.
        let paced_speed = if speed >= MAX_SPEED { f64::INFINITY } else { speed };
        let mut ep = VehicleEndpoint::with_config(EndpointConfig { links: open.len(), speed: paced_speed }, &sim)?;
        let signed = signing.is_some();
        if let Some((key, epoch_unix_us)) = signing {
            ep.set_signing(key, epoch_unix_us);
        }
        let mut tlog_file = match &tlog {
            Some(p) => {
                ep.enable_tlog();
                Some((std::fs::File::create(p).with_context(|| format!("{}: cannot create", p.display()))?, p.clone()))
            }
            None => None,
        };
        tracing::info!(
            "rcaapf sim: serving MAVLink at {speed}x real time{} on {}",
            if signed { ", signed" } else { "" },
            open.iter().map(|l| format!("{} {}{}", l.spec.name, l.spec.bind, l.spec.remote.map(|r| format!(" -> {r}")).unwrap_or_default())).collect::<Vec<_>>().join(", ")
        );
        let start = Instant::now();
        let sim_start = sim.time().as_secs_f64();
        // `--speed` at or above this runs unpaced.
        let as_fast_as_possible = speed >= MAX_SPEED;
        let mut buf = vec![0u8; 65536];
        let mut outcome = None;
        loop {
            // 1. Input.
            for (i, link) in open.iter_mut().enumerate() {
                for _ in 0..RECV_BURST {
                    match link.socket.try_recv_from(&mut buf) {
                        Ok((n, from)) => {
                            let valid_before = ep.stats.frames_in;
                            if Some(from) == link.spec.remote {
                                ep.handle_datagram(&mut sim, i, &buf[..n]);
                            } else {
                                let now = Instant::now();
                                let id = link.peers.id_for(from, now);
                                ep.handle_datagram_from(&mut sim, i, id, &buf[..n]);
                                link.peers.heard(from, ep.stats.frames_in - valid_before, now);
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                        // ICMP port unreachable from a peer that went away, and the like.
                        Err(_) => break,
                    }
                }
            }
            // 2. Simulation, paced: sim time follows wall time times `speed`.
            let target_s = sim_start + start.elapsed().as_secs_f64() * speed;
            let mut steps = 0;
            while sim.time().as_secs_f64() < target_s && steps < 2000 {
                if let Some(o) = sim.step() {
                    outcome = Some(o);
                    if o == Outcome::Timeout {
                        break;
                    }
                    // A crash is a result, not the end of the vehicle: it lies there, disarmed,
                    // and keeps talking.
                    tracing::info!("rcaapf sim: run ended at {:.1} s: {}; still serving", sim.time().as_secs_f64(), o.name());
                    ep.status_text(sim.time(), &format!("SIM: run ended: {}", o.name()));
                    sim.continue_after_end();
                }
                ep.poll(&mut sim);
                steps += 1;
            }
            // 3. Output: into the queue of each address a frame is for, then each queue sends
            //    what it can.
            while let Some(out) = ep.poll_transmit() {
                for (i, link) in open.iter_mut().enumerate() {
                    if !out.goes_to(i) {
                        continue;
                    }
                    if link.spec.remote.is_some() && out.peer.is_none() {
                        link.remote_queue.push(&out.bytes);
                    }
                    link.peers.queue(&out);
                }
                ep.recycle(out.bytes);
            }
            for link in &mut open {
                if let Some(r) = link.spec.remote {
                    link.remote_queue.flush(&link.socket, r);
                }
                for p in &mut link.peers.peers {
                    p.queue.flush(&link.socket, p.addr);
                }
            }
            if let Some((f, p)) = tlog_file.as_mut() {
                use std::io::Write as _;
                let bytes = ep.take_tlog();
                if !bytes.is_empty() {
                    f.write_all(&bytes).with_context(|| format!("{}: write failed", p.display()))?;
                }
            }
            if outcome == Some(Outcome::Timeout) || sim.time().as_secs_f64() >= sim.config.max_duration_s {
                break;
            }
            if as_fast_as_possible {
                tokio::task::yield_now().await;
            } else {
                // Wake on the next datagram on any link, or after a millisecond to pace.
                let any_readable = std::future::poll_fn(|cx| {
                    for l in &open {
                        if l.socket.poll_recv_ready(cx).is_ready() {
                            return std::task::Poll::Ready(());
                        }
                    }
                    std::task::Poll::Pending
                });
                let _ = tokio::time::timeout(Duration::from_millis(1), any_readable).await;
            }
        }
        let s = ep.stats;
        let peer_drops: u64 = open.iter().map(|l| l.peers.dropped() + l.remote_queue.dropped).sum();
        let refused: u64 = open.iter().map(|l| l.peers.refused).sum();
        tracing::info!(
            "rcaapf sim: run ended ({}); frames in {}, out {}, dropped: garbage {}, bad crc {}, truncated {}, unknown {}, invalid {}, unknown incompat flags {}, unsigned {}, bad signature {}, replayed {}, outbox overflow {}, peer queue overflow {}, peers refused {}",
            outcome.map(|o| o.name()).unwrap_or("?"),
            s.frames_in,
            s.frames_out,
            s.garbage,
            s.bad_crc,
            s.truncated,
            s.unknown_messages,
            s.invalid_fields,
            s.unknown_incompat_flags,
            s.unsigned,
            s.bad_signature,
            s.replayed,
            s.dropped_out,
            peer_drops,
            refused
        );
        Ok(ServeReport { outcome, sim_time_s: sim.time().as_secs_f64(), wall_time_s: start.elapsed().as_secs_f64() })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_urls() {
        let l = parse_link("gcs", "udpout:127.0.0.1:14550", 18570)
            .unwrap()
            .unwrap();
        assert_eq!(l.bind, "127.0.0.1:18570".parse().unwrap());
        assert_eq!(l.remote, Some("127.0.0.1:14550".parse().unwrap()));
        let l = parse_link("gcs", "udpout:192.0.2.7:14550", 18570)
            .unwrap()
            .unwrap();
        assert_eq!(l.bind, "0.0.0.0:18570".parse().unwrap());
        let l = parse_link("gcs", "udpout:[::1]:14550", 18570)
            .unwrap()
            .unwrap();
        assert_eq!(l.bind, "[::1]:18570".parse().unwrap());
        let l = parse_link("api", "udpin:0.0.0.0:14581", 14580)
            .unwrap()
            .unwrap();
        assert_eq!((l.bind, l.remote), ("0.0.0.0:14581".parse().unwrap(), None));
        assert!(parse_link("x", "none", 1).unwrap().is_none());
        assert!(parse_link("x", "udpin:0.0.0.0:1", 1)
            .unwrap()
            .unwrap()
            .bind
            .ip()
            .is_unspecified());
        assert!(parse_link("x", "tcp:1.2.3.4:5", 1).is_err());
        assert!(parse_link("x", "udpout:nohost", 1).is_err());
    }

    #[test]
    fn only_senders_of_valid_frames_become_peers_and_live_peers_keep_their_place() {
        let a = |p: u16| SocketAddr::from(([127, 0, 0, 1], p));
        let t0 = Instant::now();
        let mut peers = Peers::default();
        peers.heard(a(1), 0, t0);
        assert_eq!(peers.iter().count(), 0, "garbage alone makes no peer");
        for p in 1..=(PEERS_MAX as u16) {
            peers.heard(a(p), 1, t0);
        }
        // A full table: a new sender is refused while every peer is live...
        let soon = t0 + Duration::from_secs(1);
        peers.heard(a(2), 1, soon);
        for p in 100..140 {
            peers.heard(a(p), 1, soon);
        }
        assert_eq!(peers.refused, 40);
        assert_eq!(
            peers.id_for(a(300), soon),
            NO_PEER,
            "no place: no peer number"
        );
        assert!(peers.iter().all(|x| x.port() <= PEERS_MAX as u16));
        // ...and takes the place of the one silent longest once it has been silent enough.
        let later = t0 + PEER_SILENCE + Duration::from_millis(1);
        peers.heard(a(200), 1, later);
        assert!(
            !peers.iter().any(|x| *x == a(1)),
            "port 1, silent, gave its place"
        );
        assert!(
            peers.iter().any(|x| *x == a(2)),
            "port 2, heard again, kept"
        );
        assert!(peers.iter().any(|x| *x == a(200)));
        assert_eq!(peers.iter().count(), PEERS_MAX);
        // Ids are stable per peer and new for a new one.
        let id2 = peers.id_for(a(2), later);
        peers.heard(a(2), 1, later);
        assert_eq!(peers.id_for(a(2), later), id2);
        assert_ne!(peers.id_for(a(200), later), id2);
    }

    #[test]
    fn a_peer_queue_is_bounded_and_a_frame_for_one_peer_goes_to_it_alone() {
        let mut q = OutQueue::default();
        for k in 0..PEER_QUEUE_MAX + 10 {
            q.push(&[k as u8]);
        }
        assert_eq!((q.len(), q.dropped), (PEER_QUEUE_MAX, 10));
        let t0 = Instant::now();
        let mut peers = Peers::default();
        peers.heard(SocketAddr::from(([127, 0, 0, 1], 1)), 1, t0);
        peers.heard(SocketAddr::from(([127, 0, 0, 1], 2)), 1, t0);
        let id1 = peers.id_for(SocketAddr::from(([127, 0, 0, 1], 1)), t0);
        let one = Outgoing {
            link: Some(0),
            skip: None,
            peer: Some(id1),
            bytes: vec![1],
        };
        let all = Outgoing {
            link: Some(0),
            skip: None,
            peer: None,
            bytes: vec![2],
        };
        peers.queue(&one);
        peers.queue(&all);
        let lens: Vec<usize> = peers.peers.iter().map(|p| p.queue.len()).collect();
        assert_eq!(lens, vec![2, 1]);
    }
}
