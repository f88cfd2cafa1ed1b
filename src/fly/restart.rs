//! The companion's checkpoint in process: written each second of simulated time while the
//! companion recovers, as `rcaapf companion --state-file` writes its file (the same JSON), and
//! read by the companion [`Flight::start_companion`] starts.

use super::Flight;
use crate::companion::{Checkpoint, Companion};

/// The checkpoint's period (sim µs), `rcaapf companion --state-file`'s.
pub const CHECKPOINT_PERIOD_US: u64 = 1_000_000;

/// The last checkpoint written (JSON bytes) and when the next is due (sim µs).
#[derive(Clone, Debug, Default)]
pub(super) struct CheckpointStore {
    bytes: Option<Vec<u8>>,
    next_us: u64,
}

impl CheckpointStore {
    /// Writes the companion's checkpoint when due (nothing outside a recovery: the last one
    /// written stays).
    pub(super) fn maybe_write(&mut self, comp: &Companion, now_us: u64) {
        if now_us < self.next_us {
            return;
        }
        self.next_us = now_us - now_us % CHECKPOINT_PERIOD_US + CHECKPOINT_PERIOD_US;
        if let Some(cp) = comp.checkpoint() {
            self.bytes = serde_json::to_vec(&cp).ok();
        }
    }

    /// The last checkpoint written, read back.
    pub(super) fn read(&self) -> Option<Checkpoint> {
        serde_json::from_slice(self.bytes.as_deref()?).ok()
    }
}

impl Flight {
    /// The flight with the companion's checkpoint kept ([`CHECKPOINT_PERIOD_US`]): a companion
    /// started by [`Flight::start_companion`] resumes from the last one written before the
    /// kill. Off by default (a flight whose companion is never killed has no use for it).
    #[must_use]
    pub fn with_checkpoints(mut self) -> Self {
        self.checkpoints = Some(Box::default());
        self
    }
}
