//! Line-of-sight shortcutting: keeps the first point, then repeatedly jumps to the furthest later
//! point still in sight, so the result is a short list of waypoints along the same route.

use super::geometry::V2;

/// Above this many points, [`shortcut`] uses the linear greedy pass instead of the quadratic
/// furthest-visible search.
const QUADRATIC_MAX_POINTS: usize = 256;

/// Reduces `points` to waypoints, each consecutive pair joined by a segment for which `visible`
/// holds. Consecutive input points must be visible from each other (then so is every output
/// segment); where they are not, the output keeps both points and the segment between them is
/// as it was in the input.
///
/// Up to 256 points: from each kept point, the furthest visible later point (O(n^2) checks).
/// Longer inputs (APF grid paths): advance while visible and keep the last visible point
/// (O(n) checks).
pub(crate) fn shortcut(points: &[V2], mut visible: impl FnMut(V2, V2) -> bool) -> Vec<V2> {
    let n = points.len();
    if n <= 2 {
        return points.to_vec();
    }
    let mut out = vec![points[0]];
    let mut i = 0;
    while i < n - 1 {
        let next = if n <= QUADRATIC_MAX_POINTS {
            (i + 2..n)
                .rev()
                .find(|&j| visible(points[i], points[j]))
                .unwrap_or(i + 1)
        } else {
            let mut j = i + 1;
            while j + 1 < n && visible(points[i], points[j + 1]) {
                j += 1;
            }
            j
        };
        out.push(points[next]);
        i = next;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_runs_collapse_and_corners_stay() {
        // Given an L-shaped path around a blocked corner (nothing visible across x>4 && y<4).
        let mut pts = Vec::new();
        for k in 0..=10 {
            pts.push(V2::new(k as f64, 0.0));
        }
        for k in 1..=10 {
            pts.push(V2::new(10.0, k as f64));
        }
        let visible = |a: V2, b: V2| {
            // Blocked when the segment passes through the square (4, 10) x (-10, 9).
            let mid = (a + b) * 0.5;
            !(mid.x > 4.0 && mid.x < 10.0 - 1e-9 && mid.y < 9.0 && mid.y > -10.0)
                || (a.x == b.x || a.y == b.y)
        };
        let w = shortcut(&pts, visible);
        assert_eq!(w.first(), pts.first());
        assert_eq!(w.last(), pts.last());
        assert!(w.len() <= 4, "{w:?}");
        assert!(w.contains(&V2::new(10.0, 0.0)));
    }
}
