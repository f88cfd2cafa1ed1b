//! A lossy in-process link for `rcaapf fly` and the campaigns: each datagram is dropped with
//! probability `loss`, else delivered after `delay_s` (plus, with probability `reorder`, a
//! further 1-20 ms so that later datagrams overtake it), and with probability `duplicate`
//! delivered a second time 1 ms after the first. Every draw comes from a seeded ChaCha8
//! stream, one per direction, so a seed reproduces a run bit for bit. Time is the
//! simulation's (µs). With every probability and the delay at 0 the flight does not use it at
//! all (its frames take the lossless hand-over of [`crate::fly::Flight`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What the in-process links do to the datagrams (both directions of the onboard link and of
/// the ground station's link).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LinkImpairment {
    /// Probability a datagram is dropped, in [0, 1).
    pub loss: f64,
    /// Probability a delivered datagram arrives twice, in [0, 1].
    pub duplicate: f64,
    /// Probability a delivered datagram is held 1-20 ms longer than the others, in [0, 1].
    pub reorder: f64,
    /// Latency added to every datagram (s), in [0, 10].
    pub delay_s: f64,
    /// Seed of the draws; `None`: the simulation's seed.
    pub seed: Option<u64>,
}

/// Why a link setting is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{flag} = {value}: must be a finite number in [{min}, {max}{close}")]
pub struct LinkError {
    pub flag: &'static str,
    pub value: f64,
    pub min: f64,
    pub max: f64,
    close: &'static str,
}

impl LinkImpairment {
    /// Whether it changes nothing (the lossless hand-over is used).
    pub fn is_none(&self) -> bool {
        self.loss == 0.0 && self.duplicate == 0.0 && self.reorder == 0.0 && self.delay_s == 0.0
    }

    /// Checks every field against its range, naming the command-line flag.
    ///
    /// # Errors
    /// [`LinkError`] for the first field out of range (or not finite).
    pub fn validate(&self) -> Result<(), LinkError> {
        let check = |flag, value: f64, max, open| {
            let ok =
                value.is_finite() && value >= 0.0 && if open { value < max } else { value <= max };
            if ok {
                Ok(())
            } else {
                Err(LinkError {
                    flag,
                    value,
                    min: 0.0,
                    max,
                    close: if open { ")" } else { "]" },
                })
            }
        };
        check("--link-loss", self.loss, 1.0, true)?;
        check("--link-dup", self.duplicate, 1.0, false)?;
        check("--link-reorder", self.reorder, 1.0, false)?;
        check("--link-delay", self.delay_s, 10.0, false)
    }

    /// The settings as one line (campaign summaries and manifests); empty when lossless.
    pub fn describe(&self) -> String {
        if self.is_none() {
            return String::new();
        }
        let mut s = format!(
            "link loss {} dup {} reorder {} delay {} s",
            self.loss, self.duplicate, self.reorder, self.delay_s
        );
        if let Some(seed) = self.seed {
            s.push_str(&format!(" seed {seed}"));
        }
        s
    }
}

/// Datagrams counted by a [`LossyLink`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    pub sent: u64,
    pub dropped: u64,
    pub duplicated: u64,
    pub reordered: u64,
}

/// One direction of a lossy link.
#[derive(Debug, Clone)]
pub struct LossyLink {
    p: LinkImpairment,
    rng: ChaCha8Rng,
    /// In flight: (delivery time µs, order of sending, bytes).
    queue: Vec<(u64, u64, Vec<u8>)>,
    order: u64,
    pub stats: LinkStats,
}

impl LossyLink {
    /// Direction `stream` (0..) of the link seeded with `seed`.
    pub fn new(p: LinkImpairment, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6c69_6e6b_6c6f_7373);
        rng.set_stream(stream);
        Self {
            p,
            rng,
            queue: Vec::new(),
            order: 0,
            stats: LinkStats::default(),
        }
    }

    /// A datagram sent at `now_us`.
    pub fn send(&mut self, now_us: u64, bytes: &[u8]) {
        self.stats.sent += 1;
        // Each draw is made whatever the earlier ones gave, so the streams stay aligned.
        let (u_loss, u_dup, u_reorder): (f64, f64, f64) =
            (self.rng.random(), self.rng.random(), self.rng.random());
        let extra_us: u64 = self.rng.random_range(1_000..=20_000);
        if u_loss < self.p.loss {
            self.stats.dropped += 1;
            return;
        }
        let mut at = now_us + (self.p.delay_s * 1e6).round() as u64;
        if u_reorder < self.p.reorder {
            self.stats.reordered += 1;
            at += extra_us;
        }
        self.push(at, bytes.to_vec());
        if u_dup < self.p.duplicate {
            self.stats.duplicated += 1;
            self.push(at + 1_000, bytes.to_vec());
        }
    }

    fn push(&mut self, at_us: u64, bytes: Vec<u8>) {
        self.queue.push((at_us, self.order, bytes));
        self.order += 1;
    }

    /// The datagrams due at `now_us`, in delivery order (ties in sending order), into `out`.
    pub fn deliver(&mut self, now_us: u64, out: &mut Vec<Vec<u8>>) {
        if self.queue.iter().all(|(t, _, _)| *t > now_us) {
            return;
        }
        self.queue.sort_by_key(|(t, o, _)| (*t, *o));
        let n = self.queue.partition_point(|(t, _, _)| *t <= now_us);
        out.extend(self.queue.drain(..n).map(|(_, _, b)| b));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(p: LinkImpairment, n: u64) -> (Vec<u64>, LinkStats) {
        let mut l = LossyLink::new(p, 7, 0);
        let mut got = Vec::new();
        let mut out = Vec::new();
        for t in 0..n + 100 {
            if t < n {
                l.send(t * 1_000, &t.to_le_bytes());
            }
            l.deliver(t * 1_000, &mut out);
            for b in out.drain(..) {
                got.push(u64::from_le_bytes(b.try_into().expect("8 bytes")));
            }
        }
        (got, l.stats)
    }

    #[test]
    fn a_lossless_link_delivers_everything_in_order_at_once() {
        let (got, s) = run(LinkImpairment::default(), 1000);
        assert_eq!(got, (0..1000).collect::<Vec<_>>());
        assert_eq!(s.dropped + s.duplicated + s.reordered, 0);
    }

    #[test]
    fn loss_duplication_and_reordering_come_at_their_rates() {
        let p = LinkImpairment {
            loss: 0.2,
            duplicate: 0.05,
            reorder: 0.05,
            ..Default::default()
        };
        let (got, s) = run(p, 20_000);
        let rate = |k: u64| k as f64 / 20_000.0;
        assert!((rate(s.dropped) - 0.2).abs() < 0.02, "{s:?}");
        assert!((rate(s.duplicated) - 0.04).abs() < 0.01, "{s:?}");
        assert!((rate(s.reordered) - 0.04).abs() < 0.01, "{s:?}");
        assert_eq!(got.len() as u64, 20_000 - s.dropped + s.duplicated);
        let out_of_order = got.windows(2).filter(|w| w[1] < w[0]).count();
        assert!(out_of_order > 100, "{out_of_order} inversions");
        // The same seed, the same run.
        assert_eq!(run(p, 20_000).0, got);
    }

    #[test]
    fn delay_holds_every_datagram() {
        let p = LinkImpairment {
            delay_s: 0.01,
            ..Default::default()
        };
        let mut l = LossyLink::new(p, 1, 0);
        let mut out = Vec::new();
        l.send(0, b"x");
        l.deliver(9_999, &mut out);
        assert!(out.is_empty());
        l.deliver(10_000, &mut out);
        assert_eq!(out, vec![b"x".to_vec()]);
    }

    #[test]
    fn settings_out_of_range_are_refused_by_flag() {
        for (p, flag) in [
            (
                LinkImpairment {
                    loss: 1.0,
                    ..Default::default()
                },
                "--link-loss",
            ),
            (
                LinkImpairment {
                    loss: f64::NAN,
                    ..Default::default()
                },
                "--link-loss",
            ),
            (
                LinkImpairment {
                    duplicate: -0.1,
                    ..Default::default()
                },
                "--link-dup",
            ),
            (
                LinkImpairment {
                    reorder: 2.0,
                    ..Default::default()
                },
                "--link-reorder",
            ),
            (
                LinkImpairment {
                    delay_s: f64::INFINITY,
                    ..Default::default()
                },
                "--link-delay",
            ),
        ] {
            let e = p.validate().expect_err("refused");
            assert_eq!(e.flag, flag);
            assert!(e.to_string().starts_with(flag), "{e}");
        }
        assert!(LinkImpairment {
            loss: 0.2,
            ..Default::default()
        }
        .validate()
        .is_ok());
    }
}
