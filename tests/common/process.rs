//! `rcaapf` as a child process: killed (and reaped) when its guard drops, whether the test
//! passes or not, with its stdout lines on a channel and its stderr kept for failure messages;
//! and loopback UDP ports picked by the OS.

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::process::{Child, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};

/// A running `rcaapf`, killed and reaped on drop.
pub struct Proc {
    pub name: &'static str,
    child: Child,
    /// Its stdout, line by line, as it prints them.
    pub lines: Receiver<String>,
    stderr: Arc<Mutex<String>>,
}

impl Proc {
    /// Starts `rcaapf ARGS...` (stdin closed); `name` labels it in failure messages.
    pub fn spawn(name: &'static str, args: &[&str]) -> Proc {
        let mut child = super::bin()
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawns rcaapf");
        let (tx, lines) = mpsc::channel();
        let out = child.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let (mut err, sink) = (child.stderr.take().expect("stderr"), stderr.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Ok(mut s) = sink.lock() {
                    s.push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            }
        });
        Proc {
            name,
            child,
            lines,
            stderr,
        }
    }

    /// Whether it has not exited yet.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Its process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// What it has written to stderr so far.
    pub fn stderr(&self) -> String {
        self.stderr.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A UDP port free right now on 127.0.0.1 (bound to port 0, read, released).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("an ephemeral port")
        .port()
}

/// A ground station's HEARTBEAT from system `sys`, component 190 (a valid frame makes its
/// sender a peer of a `udpin` link; garbage does not).
pub fn gcs_heartbeat(sys: u8, seq: u8) -> Vec<u8> {
    use mavlink::dialects::common as c;
    rcaapf_mav::codec::encode_v2(
        &rcaapf_mav::codec::AnyMessage::from(c::MavMessage::HEARTBEAT(c::HEARTBEAT_DATA {
            mavtype: c::MavType::MAV_TYPE_GCS,
            ..Default::default()
        })),
        sys,
        190,
        seq,
    )
}

/// The event log a companion process prints (one JSON object per line), parsed as it comes.
#[derive(Default)]
pub struct EventLog {
    pub all: Vec<serde_json::Value>,
}

impl EventLog {
    /// Reads what `p` has printed, without waiting; a line that is not JSON fails the test.
    pub fn drain(&mut self, p: &Proc) {
        while let Ok(line) = p.lines.try_recv() {
            let v: serde_json::Value = serde_json::from_str(&line)
                .unwrap_or_else(|e| panic!("{}: not a JSON line ({e}): {line:?}", p.name));
            self.all.push(v);
        }
    }
    /// The events' names, in order.
    pub fn names(&self) -> Vec<String> {
        self.all
            .iter()
            .map(|v| v["event"].as_str().unwrap_or("?").to_string())
            .collect()
    }
    /// The first event called `name`.
    pub fn get(&self, name: &str) -> Option<&serde_json::Value> {
        self.all.iter().find(|v| v["event"] == name)
    }
    /// Whether every one of `names` has come.
    pub fn has_all(&self, names: &[&str]) -> bool {
        names.iter().all(|n| self.get(n).is_some())
    }
}
