//! Grid search over the ML cost: the paper's "reliable method to find the point that minimizes the
//! objective function Q" (below eq. (11)). Derivative-free and global within its search box, so it
//! also seeds the iterative estimators.
//!
//! Multi-resolution: a coarse grid over the GBS bounding box grown by a margin, its best few local
//! minima kept, each refined by successive 11 x 11 zooms that shrink the step by 4 until it is below
//! the resolution. Cost: `(cells + 1)^2 + levels * 121 * candidates` evaluations of the cost.

use nalgebra::Vector2;

use super::nls::cost;
use super::rss::RssEpoch;

/// Grid-search settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    /// Margin added around the GBS bounding box on each side, metres; the box grows further to at
    /// least the GBS span on each side. Default 200 m.
    pub margin_m: f64,
    /// Coarse cells per axis. Default 64 (65 x 65 points).
    pub cells: usize,
    /// Final step, metres. Default 0.01 m.
    pub resolution_m: f64,
    /// Coarse local minima refined. Default 3.
    pub candidates: usize,
}

impl Default for GridParams {
    fn default() -> Self {
        Self {
            margin_m: 200.0,
            cells: 64,
            resolution_m: 0.01,
            candidates: 3,
        }
    }
}

/// The search box (min corner, max corner) for an epoch, metres.
pub fn search_box(epoch: &RssEpoch, params: &GridParams) -> (Vector2<f64>, Vector2<f64>) {
    let mut lo = Vector2::repeat(f64::INFINITY);
    let mut hi = Vector2::repeat(f64::NEG_INFINITY);
    for r in &epoch.readings {
        let p = r.gbs.pos_ne_m();
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    let span = (hi - lo).max();
    let grow = params.margin_m.max(span);
    (lo.add_scalar(-grow), hi.add_scalar(grow))
}

/// Minimises the weighted cost over the search box. Returns the minimiser and the number of cost
/// evaluations.
pub fn grid_search(
    epoch: &RssEpoch,
    weights: &[f64],
    params: &GridParams,
) -> (Vector2<f64>, usize) {
    let (lo, hi) = search_box(epoch, params);
    let cells = params.cells.max(4);
    let step = (hi - lo) / cells as f64;
    let n = cells + 1;
    let at = |i: usize, j: usize| Vector2::new(lo.x + step.x * i as f64, lo.y + step.y * j as f64);
    let mut values = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            values[i * n + j] = cost(epoch, weights, &at(i, j));
        }
    }
    let mut evaluations = n * n;
    // Local minima of the coarse grid (ties broken towards the lower index), best first.
    let mut minima: Vec<(f64, usize, usize)> = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let v = values[i * n + j];
            let mut is_min = true;
            for di in -1i64..=1 {
                for dj in -1i64..=1 {
                    let (ii, jj) = (i as i64 + di, j as i64 + dj);
                    if (di, dj) == (0, 0) || ii < 0 || jj < 0 || ii >= n as i64 || jj >= n as i64 {
                        continue;
                    }
                    if values[ii as usize * n + jj as usize] < v {
                        is_min = false;
                    }
                }
            }
            if is_min {
                minima.push((v, i, j));
            }
        }
    }
    minima.sort_by(|a, b| a.0.total_cmp(&b.0));
    minima.truncate(params.candidates.max(1));
    let mut best = (f64::INFINITY, at(0, 0));
    for &(v0, i, j) in &minima {
        let mut centre = at(i, j);
        let mut centre_cost = v0;
        let mut s = step;
        while s.max() > params.resolution_m.max(1e-9) {
            let level_centre = centre;
            for a in -5i32..=5 {
                for b in -5i32..=5 {
                    let p = level_centre + Vector2::new(s.x * a as f64 / 2.0, s.y * b as f64 / 2.0);
                    let c = cost(epoch, weights, &p);
                    if c < centre_cost {
                        centre_cost = c;
                        centre = p;
                    }
                }
            }
            evaluations += 121;
            s /= 4.0;
        }
        if centre_cost < best.0 {
            best = (centre_cost, centre);
        }
    }
    (best.1, evaluations)
}
