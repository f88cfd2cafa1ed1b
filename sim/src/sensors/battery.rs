//! The flight battery: a 4S 5000 mAh LiPo drained by a current that grows with thrust.

use crate::memo::Last;

/// Capacity (mAh).
const CAPACITY_MAH: f64 = 5000.0;

/// Charge drawn so far and the current it is drawn at.
#[derive(Debug, Clone, Default)]
pub struct Battery {
    used_mah: f64,
    /// The current's `x^1.5` for the last thrust ratio (bits of x; [`Self::thrust_pow_1_5`]).
    thrust_pow: Last<u64, f64>,
}

impl Battery {
    /// Current (A): 0.4 disarmed, 1 + 14 (thrust / hover thrust)^1.5 armed. `thrust_ratio` is
    /// thrust / hover thrust (negative counts as 0); `thrust_ratio()` is only asked when armed.
    pub fn current_a(&self, armed: bool, thrust_ratio: impl FnOnce() -> f64) -> f64 {
        if armed {
            1.0 + 14.0 * self.thrust_pow_1_5(thrust_ratio().max(0.0))
        } else {
            0.4
        }
    }

    /// Draws `current_a` for `dt_s`.
    pub fn drain(&mut self, current_a: f64, dt_s: f64) {
        self.used_mah += current_a * dt_s / 3.6;
    }

    /// Charge drawn since start (mAh).
    pub fn used_mah(&self) -> f64 {
        self.used_mah
    }

    /// Voltage (V): 16.8 V full, ~14.0 V empty, roughly linear in between.
    pub fn voltage_v(&self) -> f64 {
        16.8 - 2.8 * (self.used_mah / CAPACITY_MAH).clamp(0.0, 1.0)
    }

    /// Charge left (%).
    pub fn remaining_pct(&self) -> i8 {
        (100.0 * (1.0 - self.used_mah / CAPACITY_MAH)).clamp(0.0, 100.0) as i8
    }

    /// `x.powf(1.5)`, remembered for the last `x`: it runs every physics step, and the thrust
    /// setpoint changes only when the controller runs.
    fn thrust_pow_1_5(&self, x: f64) -> f64 {
        self.thrust_pow.get_or(x.to_bits(), || x.powf(1.5))
    }
}
