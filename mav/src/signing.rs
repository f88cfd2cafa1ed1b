//! MAVLink 2 message signing (the MAVLink developer guide, "Message Signing"), sans-IO.
//!
//! A signed frame has `MAVLINK_IFLAG_SIGNED` set in its incompatibility flags (covered by its
//! CRC) and 13 bytes after the CRC: the link id (1 byte), a 48-bit timestamp (little endian,
//! 10 µs units since 2015-01-01T00:00:00Z) and the first 6 bytes of
//! `SHA-256(key ‖ frame from the magic byte to the CRC ‖ link id ‖ timestamp)`.
//!
//! - [`SigningKey`]: the 32-byte secret, read from a key file ([`SigningKey::parse`]: 64 hex
//!   characters, or a passphrase whose SHA-256 is the key, as MAVProxy's `signing setup`
//!   derives it).
//! - [`Signing`]: one side's signing state. [`Signing::sign`] signs an unsigned MAVLink 2
//!   frame with the next timestamp of the local clock; [`Signing::verify`] accepts a received
//!   frame when its signature matches and its timestamp is newer than the last one accepted
//!   from the same (link id, system, component) and at most [`AHEAD_MAX`] ahead of the local
//!   signing clock. Unsigned frames are refused except the [`ALLOWED_UNSIGNED`] messages.
//!
//! The local clock is an argument ([`Signing::set_clock`]): the simulation's clock in this
//! project; nothing here reads the wall clock.

use std::collections::HashMap;

use sha2::{Digest, Sha256};

use crate::codec::{self, IFLAG_SIGNED};

/// Length of the signature block after the CRC: link id, timestamp, signature.
pub const SIGNATURE_LEN: usize = 13;
/// 2015-01-01T00:00:00Z, the origin of signing timestamps, in Unix seconds.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A frame whose timestamp is more than this far ahead of the local signing clock is
/// refused: 60 s in 10 µs units.
pub const AHEAD_MAX: u64 = 6_000_000;
/// The largest 48-bit timestamp.
const TIMESTAMP_MAX: u64 = (1 << 48) - 1;

/// Messages accepted unsigned while signing is on: RADIO_STATUS (109), as PX4 accepts it (a
/// radio modem's report, which it cannot sign). None of them commands anything.
pub const ALLOWED_UNSIGNED: &[u32] = &[109];

/// The signing timestamp (10 µs units since 2015-01-01) of a Unix time in µs (0 before 2015).
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    (unix_us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10).min(TIMESTAMP_MAX)
}

/// The 32-byte secret key shared by both ends of a link.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

/// Why a key file's text is not a key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("empty: expected 64 hex characters (the 32-byte key) or a passphrase")]
    Empty,
    #[error(
        "the passphrase has a character outside printable ASCII (MAVProxy's `signing setup` \
         takes ASCII): at character {index}"
    )]
    NotAscii { index: usize },
}

impl SigningKey {
    /// The key of a key file's text, its first line with surrounding white space trimmed: 64
    /// hex characters are the key itself; anything else is a passphrase, the key being the
    /// SHA-256 of its ASCII bytes (MAVProxy's `signing setup PASSPHRASE` and `signing key`).
    ///
    /// # Errors
    /// [`KeyError`]: an empty first line, or a passphrase that is not printable ASCII.
    pub fn parse(text: &str) -> Result<Self, KeyError> {
        let line = text.lines().next().unwrap_or("").trim();
        if line.is_empty() {
            return Err(KeyError::Empty);
        }
        if line.len() == 64 && line.bytes().all(|b| b.is_ascii_hexdigit()) {
            let mut key = [0u8; 32];
            for (k, pair) in key.iter_mut().zip(line.as_bytes().chunks_exact(2)) {
                *k = (hex_digit(pair[0]) << 4) | hex_digit(pair[1]);
            }
            return Ok(Self(key));
        }
        if let Some(index) = line.chars().position(|c| !(' '..='~').contains(&c)) {
            return Err(KeyError::NotAscii { index });
        }
        Ok(Self::from_passphrase(line))
    }

    /// The SHA-256 of `passphrase`'s bytes (MAVProxy's `passphrase_to_key`).
    pub fn from_passphrase(passphrase: &str) -> Self {
        Self(Sha256::digest(passphrase.as_bytes()).into())
    }
}

fn hex_digit(b: u8) -> u8 {
    match b {
        b'0'..=b'9' => b - b'0',
        b'a'..=b'f' => b - b'a' + 10,
        _ => b - b'A' + 10,
    }
}

/// Why a received frame is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum VerifyError {
    #[error("unsigned frame of message {message_id} (not on the allow-list)")]
    Unsigned { message_id: u32 },
    #[error("signature does not match")]
    BadSignature,
    #[error(
        "timestamp {timestamp} not newer than {last}, the last accepted from link {link_id}, \
         system {system_id}, component {component_id}"
    )]
    Replayed {
        link_id: u8,
        system_id: u8,
        component_id: u8,
        timestamp: u64,
        last: u64,
    },
    #[error("timestamp {timestamp} more than 60 s ahead of the local signing clock {local}")]
    TooFarAhead { timestamp: u64, local: u64 },
}

/// What [`Signing::verify`] accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// A valid signature with a fresh timestamp.
    Signed,
    /// An unsigned frame of an [`ALLOWED_UNSIGNED`] message.
    AllowedUnsigned,
}

/// One side's signing state: its key, the link id it signs with, its clock and the last
/// timestamp accepted per (link id, system, component).
#[derive(Debug, Clone)]
pub struct Signing {
    key: SigningKey,
    link_id: u8,
    /// The local signing clock (10 µs units since 2015-01-01).
    clock: u64,
    /// The last timestamp signed with: every frame gets a newer one.
    last_sent: Option<u64>,
    streams: HashMap<(u8, u8, u8), u64>,
}

/// Most (link id, system, component) streams remembered: beyond it, the one with the oldest
/// timestamp is forgotten (only holders of the key can add streams).
const STREAMS_MAX: usize = 1024;

impl Signing {
    /// Signing with `key` on link `link_id`, the local clock at 0 until [`Self::set_clock`]
    /// (while it is 0, no timestamp counts as too far ahead).
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Self {
            key,
            link_id,
            clock: 0,
            last_sent: None,
            streams: HashMap::new(),
        }
    }

    /// The local signing clock is now `timestamp` (10 µs units since 2015-01-01; see
    /// [`timestamp_from_unix_us`]). It never goes back: an earlier value is ignored.
    pub fn set_clock(&mut self, timestamp: u64) {
        self.clock = self.clock.max(timestamp.min(TIMESTAMP_MAX));
    }

    /// The local signing clock.
    pub fn clock(&self) -> u64 {
        self.clock
    }

    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    /// The timestamp the next signed frame gets: the local clock, or one more than the last
    /// one signed with if that is not older (strictly increasing).
    fn next_timestamp(&mut self) -> u64 {
        let t = match self.last_sent {
            Some(last) => self.clock.max(last + 1).min(TIMESTAMP_MAX),
            None => self.clock,
        };
        self.last_sent = Some(t);
        t
    }

    /// Signs `frame`, an unsigned MAVLink 2 frame (magic byte to CRC) of a known message, in
    /// place: sets the signed flag, recomputes the CRC and appends the signature block with
    /// the next timestamp. Anything else (MAVLink 1, already signed, unknown id, too short)
    /// is left as it is and `false` returned.
    pub fn sign(&mut self, frame: &mut Vec<u8>) -> bool {
        let n = frame.len();
        if n < 12 || frame[0] != 0xFD || frame[2] != 0 || n != 12 + frame[1] as usize {
            return false;
        }
        let id = u32::from(frame[7]) | (u32::from(frame[8]) << 8) | (u32::from(frame[9]) << 16);
        let Some(extra) = codec::crc_extra(id) else {
            return false;
        };
        frame[2] = IFLAG_SIGNED;
        let crc = codec::calculate_crc(&frame[1..n - 2], extra);
        frame[n - 2..].copy_from_slice(&crc.to_le_bytes());
        let timestamp = self.next_timestamp();
        let mut block = [0u8; SIGNATURE_LEN];
        block[0] = self.link_id;
        block[1..7].copy_from_slice(&timestamp.to_le_bytes()[..6]);
        let sig = signature(&self.key, frame, self.link_id, timestamp);
        block[7..].copy_from_slice(&sig);
        frame.extend_from_slice(&block);
        true
    }

    /// Checks a received frame (`raw`: magic byte to the end of the signature, as the codec
    /// framed it; [`codec::Frame::raw`]). A signed frame is accepted when its signature
    /// matches, its timestamp is newer than the last accepted one of its (link id, system,
    /// component) and not more than [`AHEAD_MAX`] ahead of the local clock; it then becomes
    /// that stream's last. An unsigned one (MAVLink 1 included) only for [`ALLOWED_UNSIGNED`]
    /// messages.
    ///
    /// # Errors
    /// [`VerifyError`], the cause of the refusal.
    pub fn verify(&mut self, raw: &[u8]) -> Result<Accepted, VerifyError> {
        let signed = raw.first() == Some(&0xFD)
            && raw.get(2).is_some_and(|f| f & IFLAG_SIGNED != 0)
            && raw.len() >= 12 + SIGNATURE_LEN;
        if !signed {
            let message_id = match raw {
                [0xFD, _, _, _, _, _, _, a, b, c, ..] => {
                    u32::from(*a) | (u32::from(*b) << 8) | (u32::from(*c) << 16)
                }
                [0xFE, _, _, _, _, id, ..] => u32::from(*id),
                _ => u32::MAX,
            };
            return if ALLOWED_UNSIGNED.contains(&message_id) {
                Ok(Accepted::AllowedUnsigned)
            } else {
                Err(VerifyError::Unsigned { message_id })
            };
        }
        let (body, block) = raw.split_at(raw.len() - SIGNATURE_LEN);
        let link_id = block[0];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&block[1..7]);
        let timestamp = u64::from_le_bytes(ts);
        if signature(&self.key, body, link_id, timestamp)[..] != block[7..] {
            return Err(VerifyError::BadSignature);
        }
        let stream = (link_id, raw[5], raw[6]);
        if let Some(&last) = self.streams.get(&stream) {
            if timestamp <= last {
                return Err(VerifyError::Replayed {
                    link_id,
                    system_id: stream.1,
                    component_id: stream.2,
                    timestamp,
                    last,
                });
            }
        }
        // A side without a clock of its own (0: never set) has no "ahead" to judge by; it
        // takes the clock of what it accepts ([`Self::set_clock`] by its owner).
        if self.clock > 0 && timestamp > self.clock.saturating_add(AHEAD_MAX) {
            return Err(VerifyError::TooFarAhead {
                timestamp,
                local: self.clock,
            });
        }
        if self.streams.len() >= STREAMS_MAX && !self.streams.contains_key(&stream) {
            if let Some(oldest) = self
                .streams
                .iter()
                .min_by_key(|(_, t)| **t)
                .map(|(k, _)| *k)
            {
                self.streams.remove(&oldest);
            }
        }
        self.streams.insert(stream, timestamp);
        Ok(Accepted::Signed)
    }
}

/// The timestamp of a signed frame (`raw`: magic byte to the end of the signature); None for
/// an unsigned one.
pub fn timestamp_of(raw: &[u8]) -> Option<u64> {
    let signed = raw.first() == Some(&0xFD)
        && raw.get(2).is_some_and(|f| f & IFLAG_SIGNED != 0)
        && raw.len() >= 12 + SIGNATURE_LEN;
    signed.then(|| {
        let n = raw.len();
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&raw[n - 12..n - 6]);
        u64::from_le_bytes(ts)
    })
}

/// The first 6 bytes of SHA-256(key ‖ `frame` ‖ link id ‖ 48-bit timestamp).
fn signature(key: &SigningKey, frame: &[u8], link_id: u8, timestamp: u64) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(frame);
    h.update([link_id]);
    h.update(&timestamp.to_le_bytes()[..6]);
    let d = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&d[..6]);
    out
}

#[cfg(test)]
#[path = "signing_tests.rs"]
mod tests;
