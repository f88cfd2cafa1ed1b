//! A loopback UDP proxy for the process-level tests: datagrams between a client (the latest
//! address that sent to [`Proxy::addr`]) and an upstream address, each way through a seeded
//! [`LossyLink`] (loss, duplication, reordering on the wall clock). Stopped and joined on
//! drop.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rcaapf::fly::{LinkImpairment, LinkStats, LossyLink};

/// A running proxy.
pub struct Proxy {
    /// Where the client sends.
    pub addr: SocketAddr,
    /// Where the upstream hears the client's datagrams from.
    pub upstream_from: SocketAddr,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<[LinkStats; 2]>>,
    thread: Option<JoinHandle<()>>,
}

impl Proxy {
    /// A proxy to `upstream` impairing both directions by `p` (seeded with `seed`).
    pub fn start(upstream: SocketAddr, p: LinkImpairment, seed: u64) -> Proxy {
        let front = UdpSocket::bind("127.0.0.1:0").expect("proxy front socket");
        let back = UdpSocket::bind("127.0.0.1:0").expect("proxy back socket");
        let addr = front.local_addr().expect("front address");
        let upstream_from = back.local_addr().expect("back address");
        for s in [&front, &back] {
            s.set_nonblocking(true).expect("nonblocking");
        }
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new([LinkStats::default(); 2]));
        let (stop2, stats2) = (stop.clone(), stats.clone());
        let thread = std::thread::spawn(move || {
            let t0 = Instant::now();
            let mut up = LossyLink::new(p, seed, 0);
            let mut down = LossyLink::new(p, seed, 1);
            let mut client: Option<SocketAddr> = None;
            let mut buf = vec![0u8; 65536];
            let mut due = Vec::new();
            while !stop2.load(Ordering::Relaxed) {
                let now_us = t0.elapsed().as_micros() as u64;
                let mut idle = true;
                while let Ok((n, from)) = front.recv_from(&mut buf) {
                    idle = false;
                    client = Some(from);
                    up.send(now_us, &buf[..n]);
                }
                while let Ok((n, from)) = back.recv_from(&mut buf) {
                    idle = false;
                    if from == upstream {
                        down.send(now_us, &buf[..n]);
                    }
                }
                up.deliver(now_us, &mut due);
                for b in due.drain(..) {
                    let _ = back.send_to(&b, upstream);
                }
                down.deliver(now_us, &mut due);
                for b in due.drain(..) {
                    if let Some(c) = client {
                        let _ = front.send_to(&b, c);
                    }
                }
                if let Ok(mut s) = stats2.lock() {
                    *s = [up.stats, down.stats];
                }
                if idle {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
        });
        Proxy {
            addr,
            upstream_from,
            stop,
            stats,
            thread: Some(thread),
        }
    }

    /// Datagrams carried so far: [client to upstream, upstream to client].
    pub fn stats(&self) -> [LinkStats; 2] {
        self.stats.lock().map(|s| *s).unwrap_or_default()
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
