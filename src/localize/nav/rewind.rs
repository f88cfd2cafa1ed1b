//! The rewind history: checkpoints of the filter and the inputs since the oldest one, replayed
//! without GPS from before a fault's onset.

use std::collections::VecDeque;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::{GpsFix, ImuInput, NavFilter};

/// One input to the filter, as kept in the rewind history.
#[derive(Debug, Clone, PartialEq)]
pub enum NavInput {
    /// An IMU sample (prediction).
    Imu(ImuInput),
    /// A GPS fix.
    Gps(GpsFix),
    /// A baro altitude, m up.
    Baro { t_s: f64, alt_m: f64 },
    /// RSS readings `(gbs id, dBm)`.
    Rss { t_s: f64, readings: Vec<(u8, f64)> },
    /// The error of an IMU interval bridged over samples lost on the link, after its
    /// prediction ([`NavFilter::add_bridge_error`]).
    BridgeError {
        bridge: ImuInput,
        error: BridgeError,
    },
}

/// The error of the means an interval bridged over lost IMU samples was given
/// ([`ImuInput::bridge_error`]), per body axis, 1 sigma.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeError {
    /// Angular rate, rad/s.
    pub gyro_b_rad_s: Vector3<f64>,
    /// Specific force, m/s^2.
    pub accel_b_m_s2: Vector3<f64>,
}

impl BridgeError {
    /// The covariance of the per-body-axis sigmas `sigma_b` in NED, rotated by `r_nb` (exactly
    /// symmetric, as the filter's covariance must stay).
    pub fn ned_cov(sigma_b: &Vector3<f64>, r_nb: &Matrix3<f64>) -> Matrix3<f64> {
        let m = r_nb * Matrix3::from_diagonal(&sigma_b.component_mul(sigma_b)) * r_nb.transpose();
        (m + m.transpose()) * 0.5
    }

    /// The horizontal error of the specific force in NED at the attitude `q_nb` (the larger of
    /// north and east), m/s^2.
    pub fn accel_sigma_h_m_s2(&self, q_nb: &UnitQuaternion<f64>) -> f64 {
        let c = Self::ned_cov(&self.accel_b_m_s2, q_nb.to_rotation_matrix().matrix());
        c[(0, 0)].max(c[(1, 1)]).max(0.0).sqrt()
    }
}

impl NavInput {
    /// The input's time, s.
    pub fn t_s(&self) -> f64 {
        match self {
            NavInput::Imu(i) | NavInput::BridgeError { bridge: i, .. } => i.t_s,
            NavInput::Gps(g) => g.t_s,
            NavInput::Baro { t_s, .. } | NavInput::Rss { t_s, .. } => *t_s,
        }
    }
}

/// A [`NavFilter`] with a short history to rewind to: checkpoints of the state every
/// `checkpoint_interval_s` and the inputs since the oldest one, covering `history_s`.
///
/// Methods are `&mut` because the history is a ring buffer.
#[derive(Debug, Clone)]
pub struct Rewindable {
    /// The live filter.
    pub filter: NavFilter,
    /// Whether GPS fixes are fused (cleared by [`Rewindable::rewind_without_gps`]).
    pub gps_trusted: bool,
    checkpoints: VecDeque<NavFilter>,
    /// The inputs since the oldest checkpoint, each with the time it was logged at: its own,
    /// or the filter's when it came later (an RSS epoch held for the GPS fix beside it), so
    /// that a rewind replays every input applied after its checkpoint.
    inputs: VecDeque<(f64, NavInput)>,
    history_s: f64,
    checkpoint_interval_s: f64,
    /// Whether `inputs` has been given the room its history needs, at the input rate of the
    /// first second ([`Rewindable::push`]): grown by doubling, a deque of thousands of inputs
    /// is copied a dozen times.
    inputs_reserved: bool,
}

impl Rewindable {
    /// Wraps a filter. `history_s` (default use 30 s, above the paper's 10.45-16.32 s detection
    /// delay) bounds how far back [`Rewindable::rewind_without_gps`] can go.
    pub fn new(filter: NavFilter, history_s: f64, checkpoint_interval_s: f64) -> Self {
        let history_s = history_s.max(0.0);
        let checkpoint_interval_s = checkpoint_interval_s.max(1e-3);
        // The checkpoints a full history holds (plus the one before it and the newest).
        let kept = (history_s / checkpoint_interval_s).ceil().min(4096.0) as usize + 3;
        let mut checkpoints = VecDeque::with_capacity(kept);
        checkpoints.push_back(filter.clone());
        Self {
            filter,
            gps_trusted: true,
            checkpoints,
            inputs: VecDeque::new(),
            history_s,
            checkpoint_interval_s,
            inputs_reserved: false,
        }
    }

    /// Applies one input to `filter` as [`Rewindable::push`] does (a GPS fix only with `gps`),
    /// without recording it.
    pub fn apply_to(filter: &mut NavFilter, input: &NavInput, gps: bool) {
        match input {
            NavInput::Imu(i) => filter.predict(i),
            NavInput::Gps(g) => {
                if gps {
                    filter.fuse_gps(g);
                }
            }
            NavInput::Baro { alt_m, .. } => {
                filter.fuse_baro(*alt_m);
            }
            NavInput::Rss { readings, .. } => {
                filter.fuse_rss(readings);
            }
            NavInput::BridgeError { bridge, error } => filter.add_bridge_error(bridge, error),
        }
    }

    /// Applies one input (GPS only while trusted), records it, and checkpoints when due.
    pub fn push(&mut self, input: NavInput) {
        let logged_s = input.t_s().max(self.filter.t_s());
        Self::apply_to(&mut self.filter, &input, self.gps_trusted);
        self.inputs.push_back((logged_s, input));
        let t = self.filter.t_s();
        if self
            .checkpoints
            .back()
            .is_none_or(|c| t - c.t_s() >= self.checkpoint_interval_s)
        {
            self.checkpoints.push_back(self.filter.clone());
        }
        while self.checkpoints.len() > 1 && t - self.checkpoints[1].t_s() > self.history_s {
            self.checkpoints.pop_front();
        }
        let oldest = self.checkpoints.front().map(|c| c.t_s()).unwrap_or(t);
        while self.inputs.front().is_some_and(|(t_i, _)| *t_i <= oldest) {
            self.inputs.pop_front();
        }
        // After the first second: room for the whole history at that second's input rate
        // (with a quarter spare), so that the deque is not copied at each doubling.
        let elapsed_s = t - oldest;
        if !self.inputs_reserved && elapsed_s >= 1.0 {
            self.inputs_reserved = true;
            let span_s = self.history_s + 2.0 * self.checkpoint_interval_s;
            let want = 1.25 * self.inputs.len() as f64 * span_s / elapsed_s;
            if want.is_finite() {
                let want = (want as usize).min(1 << 16);
                self.inputs.reserve(want.saturating_sub(self.inputs.len()));
            }
        }
    }

    /// Restarts from the last checkpoint at or before `t_onset_s` (the last trusted state), replays
    /// every recorded input since then except GPS, and stops fusing GPS. Returns the time of the
    /// state it restarted from (earlier than asked when the history does not reach back that far).
    pub fn rewind_without_gps(&mut self, t_onset_s: f64) -> f64 {
        self.gps_trusted = false;
        while self.checkpoints.len() > 1
            && self.checkpoints.back().is_some_and(|c| c.t_s() > t_onset_s)
        {
            self.checkpoints.pop_back();
        }
        let Some(start) = self.checkpoints.back().cloned() else {
            return self.filter.t_s();
        };
        let t0 = start.t_s();
        let mut f = start;
        for (_, input) in self.inputs.iter().filter(|(t_i, _)| *t_i > t0) {
            Self::apply_to(&mut f, input, false);
        }
        self.filter = f;
        // From here on the history is GPS-free; restart it from the replayed state.
        self.checkpoints.clear();
        self.checkpoints.push_back(self.filter.clone());
        self.inputs.clear();
        t0
    }
}
