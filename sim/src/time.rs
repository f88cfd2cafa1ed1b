//! The one clock: simulated time in microseconds since boot.

/// Simulated time since boot (µs). Every MAVLink timestamp carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SimTime(pub u64);

impl SimTime {
    pub const ZERO: SimTime = SimTime(0);
    pub fn from_secs_f64(s: f64) -> Self {
        SimTime((s.max(0.0) * 1e6).round() as u64)
    }
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }
    pub fn as_micros(self) -> u64 {
        self.0
    }
    pub fn as_millis_u32(self) -> u32 {
        (self.0 / 1000) as u32
    }
    pub fn plus_micros(self, us: u64) -> Self {
        SimTime(self.0 + us)
    }
}

/// A periodic task on the sim clock: `due(now)` is true once per period, with no drift.
#[derive(Debug, Clone, Copy)]
pub struct Periodic {
    period_us: u64,
    next_us: u64,
}

impl Periodic {
    /// `rate_hz` <= 0 disables the task.
    pub fn new(rate_hz: f64) -> Self {
        if rate_hz > 0.0 && rate_hz.is_finite() {
            let period_us = (1e6 / rate_hz).round().max(1.0) as u64;
            Self {
                period_us,
                next_us: 0,
            }
        } else {
            Self {
                period_us: u64::MAX,
                next_us: u64::MAX,
            }
        }
    }
    pub fn period_s(&self) -> f64 {
        self.period_us as f64 * 1e-6
    }
    pub fn due(&mut self, now: SimTime) -> bool {
        if now.0 >= self.next_us {
            self.next_us = self.next_us.saturating_add(self.period_us);
            if self.next_us <= now.0 {
                // Skipped periods (rate above the tick rate): resynchronise.
                self.next_us = now.0.saturating_add(self.period_us);
            }
            true
        } else {
            false
        }
    }
}
