//! Page's cumulative sum (E. S. Page, "Continuous inspection schemes", Biometrika 41, 1954) with
//! its change-point estimate.
//!
//! One-sided: `g_n = max(0, g_{n-1} + x_n - k)`, alarm when `g_n > h`. For unit-variance Gaussian
//! samples whose mean shifts to `mu`, `k = mu / 2` is optimal (Moustakides 1986) and the delay is
//! about `(h + 1.166) / (mu - k)` samples; `h` follows from the wanted in-control run length by
//! Siegmund's approximation ([`super::stats::cusum_threshold`]). The onset estimate is the first
//! sample after `g` last left zero: the maximum-likelihood change point for the shift `2k`.

/// One-sided Page CUSUM. `&mut` because `g` accumulates.
#[derive(Debug, Clone, PartialEq)]
pub struct Cusum {
    /// Reference value (allowance), in the units of `x`.
    pub k: f64,
    /// Threshold.
    pub h: f64,
    g: f64,
    t_start_s: Option<f64>,
}

/// A CUSUM crossing: the sum and the estimated onset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// `g` at the crossing.
    pub statistic: f64,
    /// Time of the first sample of the current excursion, s.
    pub t_onset_est_s: f64,
}

impl Cusum {
    /// A CUSUM with reference `k` and threshold `h`.
    pub fn new(k: f64, h: f64) -> Self {
        Self {
            k,
            h,
            g: 0.0,
            t_start_s: None,
        }
    }

    /// The current sum.
    pub fn statistic(&self) -> f64 {
        self.g
    }

    /// Adds one sample; returns the crossing when `g > h`. Non-finite samples are ignored.
    pub fn update(&mut self, t_s: f64, x: f64) -> Option<Crossing> {
        if !x.is_finite() {
            return None;
        }
        let g = (self.g + x - self.k).max(0.0);
        if g == 0.0 {
            self.t_start_s = None;
        } else if self.g == 0.0 || self.t_start_s.is_none() {
            self.t_start_s = Some(t_s);
        }
        self.g = g;
        (g > self.h).then(|| Crossing {
            statistic: g,
            t_onset_est_s: self.t_start_s.unwrap_or(t_s),
        })
    }

    /// Back to `g = 0`.
    pub fn reset(&mut self) {
        self.g = 0.0;
        self.t_start_s = None;
    }
}

/// Two one-sided CUSUMs per channel, for shifts of either sign in a vector of standardised
/// samples (e.g. a whitened innovation).
#[derive(Debug, Clone, PartialEq)]
pub struct VectorCusum {
    up: Vec<Cusum>,
    down: Vec<Cusum>,
}

impl VectorCusum {
    /// `channels` channels, each with reference `k` and threshold `h`.
    pub fn new(channels: usize, k: f64, h: f64) -> Self {
        Self {
            up: vec![Cusum::new(k, h); channels],
            down: vec![Cusum::new(k, h); channels],
        }
    }

    /// The largest sum over channels and signs.
    pub fn statistic(&self) -> f64 {
        self.up
            .iter()
            .chain(&self.down)
            .map(Cusum::statistic)
            .fold(0.0, f64::max)
    }

    /// Adds one vector (extra or missing channels are ignored); returns the crossing with the
    /// largest sum, if any.
    pub fn update(&mut self, t_s: f64, x: &[f64]) -> Option<Crossing> {
        let mut best: Option<Crossing> = None;
        for (i, &xi) in x.iter().enumerate().take(self.up.len()) {
            for c in [self.up[i].update(t_s, xi), self.down[i].update(t_s, -xi)]
                .into_iter()
                .flatten()
            {
                if best.is_none_or(|b| c.statistic > b.statistic) {
                    best = Some(c);
                }
            }
        }
        best
    }

    /// All sums back to zero.
    pub fn reset(&mut self) {
        self.up
            .iter_mut()
            .chain(self.down.iter_mut())
            .for_each(Cusum::reset);
    }
}
