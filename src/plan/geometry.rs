//! Exact 2-D primitives for the planners: distances between points, segments and arcs, polygon
//! predicates, circle tangents. Frame: local NED horizontal plane, `x` = north (m), `y` = east (m).
//!
//! Everything here is closed-form; nothing samples. The collision checks built on top of these
//! (segment against inflated circle, segment against inflated polygon) are therefore exact up to
//! floating-point rounding.

use nalgebra::Vector2;

/// A point or vector in the horizontal NE plane (m).
pub type V2 = Vector2<f64>;

/// z-component of the cross product `a x b`.
#[inline]
pub fn cross(a: V2, b: V2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Orientation of `c` relative to the directed line `a -> b`: > 0 when `a, b, c` turn from x
/// towards y (north towards east, i.e. clockwise seen on a map), < 0 the other way, 0 collinear.
/// Only the sign is used, consistently.
#[inline]
pub fn orient(a: V2, b: V2, c: V2) -> f64 {
    cross(b - a, c - a)
}

/// Unit vector at angle `theta` (rad) from the x (north) axis towards y (east).
#[inline]
pub fn unit(theta: f64) -> V2 {
    V2::new(theta.cos(), theta.sin())
}

/// Angle of `v` in `[-pi, pi]`, measured from x (north) towards y (east).
#[inline]
pub fn angle_of(v: V2) -> f64 {
    v.y.atan2(v.x)
}

/// `theta` wrapped into `[0, 2 pi)`.
#[inline]
pub fn wrap_2pi(theta: f64) -> f64 {
    let t = theta.rem_euclid(std::f64::consts::TAU);
    if t >= std::f64::consts::TAU {
        0.0
    } else {
        t
    }
}

/// Closest point to `p` on the segment `a b`.
#[inline]
pub fn closest_on_segment(p: V2, a: V2, b: V2) -> V2 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 <= 0.0 {
        return a;
    }
    let t = ((p - a).dot(&ab) / l2).clamp(0.0, 1.0);
    a + ab * t
}

/// Distance from `p` to the segment `a b` (m).
#[inline]
pub fn dist_point_segment(p: V2, a: V2, b: V2) -> f64 {
    (p - closest_on_segment(p, a, b)).norm()
}

/// Whether the closed segments `a b` and `c d` share a point.
pub fn segments_intersect(a: V2, b: V2, c: V2, d: V2) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: V2, q: V2, r: V2, o: f64| {
        o == 0.0
            && r.x >= p.x.min(q.x)
            && r.x <= p.x.max(q.x)
            && r.y >= p.y.min(q.y)
            && r.y <= p.y.max(q.y)
    };
    on(c, d, a, d1) || on(c, d, b, d2) || on(a, b, c, d3) || on(a, b, d, d4)
}

/// Distance between the segments `a b` and `c d` (m); zero when they intersect.
pub fn dist_segment_segment(a: V2, b: V2, c: V2, d: V2) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    dist_point_segment(a, c, d)
        .min(dist_point_segment(b, c, d))
        .min(dist_point_segment(c, a, b))
        .min(dist_point_segment(d, a, b))
}

/// The pair of closest points `(on a b, on c d)` between two non-intersecting segments, or the
/// intersection point twice when they intersect.
pub fn closest_points_segments(a: V2, b: V2, c: V2, d: V2) -> (V2, V2) {
    if segments_intersect(a, b, c, d) {
        // Intersection point of the supporting lines (or an endpoint in collinear overlap).
        let r = b - a;
        let s = d - c;
        let den = cross(r, s);
        if den.abs() > 0.0 {
            let t = (cross(c - a, s) / den).clamp(0.0, 1.0);
            let p = a + r * t;
            return (p, p);
        }
        for p in [a, b] {
            if dist_point_segment(p, c, d) == 0.0 {
                return (p, p);
            }
        }
        return (c, c);
    }
    let cands = [
        (a, closest_on_segment(a, c, d)),
        (b, closest_on_segment(b, c, d)),
        (closest_on_segment(c, a, b), c),
        (closest_on_segment(d, a, b), d),
    ];
    let mut best = cands[0];
    for cand in &cands[1..] {
        if (cand.0 - cand.1).norm_squared() < (best.0 - best.1).norm_squared() {
            best = *cand;
        }
    }
    best
}

/// Crossing-number point-in-polygon test (vertices in order, not closed). Points on the boundary
/// may go either way; callers combine this with a distance test, so that does not matter.
pub fn point_in_polygon(p: V2, v: &[V2]) -> bool {
    let mut inside = false;
    let n = v.len();
    if n < 3 {
        return false;
    }
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (v[i], v[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the polygon region (0 inside), m.
pub fn dist_point_polygon(p: V2, v: &[V2]) -> f64 {
    if point_in_polygon(p, v) {
        return 0.0;
    }
    edges(v)
        .map(|(a, b)| dist_point_segment(p, a, b))
        .fold(f64::INFINITY, f64::min)
}

/// Distance from the segment `a b` to the polygon region (0 when it touches or enters it), m.
pub fn dist_segment_polygon(a: V2, b: V2, v: &[V2]) -> f64 {
    if point_in_polygon(a, v) {
        return 0.0;
    }
    edges(v)
        .map(|(c, d)| dist_segment_segment(a, b, c, d))
        .fold(f64::INFINITY, f64::min)
}

/// The polygon's edges as `(from, to)` pairs, closing back to the first vertex.
pub fn edges(v: &[V2]) -> impl Iterator<Item = (V2, V2)> + '_ {
    let n = v.len();
    (0..n).map(move |i| (v[i], v[(i + 1) % n]))
}

/// Twice the signed area (shoelace); > 0 when the vertices turn from x towards y.
pub fn signed_area2(v: &[V2]) -> f64 {
    edges(v).map(|(a, b)| cross(a, b)).sum()
}

/// Whether the closed polygon is simple: no two non-adjacent edges share a point, adjacent edges
/// meet only at their common vertex. O(n^2), fine for geofence polygons.
pub fn polygon_is_simple(v: &[V2]) -> bool {
    let n = v.len();
    if n < 3 {
        return false;
    }
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        if a == b {
            return false;
        }
        for j in (i + 1)..n {
            let (c, d) = (v[j], v[(j + 1) % n]);
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if adjacent {
                // Adjacent edges must not fold back onto each other (collinear overlap).
                let shared = if j == i + 1 { b } else { a };
                let (p, q) = if j == i + 1 { (a, d) } else { (b, c) };
                if orient(p, shared, q) == 0.0 && (p - shared).dot(&(q - shared)) > 0.0 {
                    return false;
                }
                continue;
            }
            if segments_intersect(a, b, c, d) {
                return false;
            }
        }
    }
    true
}

/// The common tangent segment leaving circle 1 and arriving at circle 2.
///
/// Each circle is travelled with an orientation `s = +1` (the direction of increasing angle, from
/// x towards y) or `s = -1`; a radius of 0 makes the circle a point. With the signed radii
/// `rho = s r`, the tangent direction `t = (cos phi, sin phi)` and `m(t) = (t.y, -t.x)`, the
/// tangent points are `p_k = c_k + rho_k m(t)` and `p2 - p1 = L t` with `L > 0`, which gives
/// `D . m(t) = rho1 - rho2` for `D = c2 - c1`, i.e. `sin(phi - psi) = (rho1 - rho2) / |D|`, and
/// `L = D . t` selects `phi = psi + asin(.)`. Returns `None` when no such tangent exists (one
/// circle inside the other for the chosen orientations).
pub fn tangent(c1: V2, r1: f64, s1: f64, c2: V2, r2: f64, s2: f64) -> Option<(V2, V2)> {
    let d = c2 - c1;
    let len = d.norm();
    let rho1 = s1 * r1;
    let rho2 = s2 * r2;
    let k = (rho1 - rho2) / len;
    if len.is_nan() || len <= 0.0 || k.abs() > 1.0 {
        return None;
    }
    // t = d / |d| rotated by asin(k) towards y, without trigonometry.
    let u = d / len;
    let cos_a = (1.0 - k * k).max(0.0).sqrt();
    let t = u * cos_a + V2::new(-u.y, u.x) * k;
    let m = V2::new(t.y, -t.x);
    let p1 = c1 + m * rho1;
    let p2 = c2 + m * rho2;
    if (p2 - p1).dot(&t) <= 0.0 {
        return None;
    }
    Some((p1, p2))
}

/// Angles (rad, unwrapped) at which the circle `(c, r)` meets the circle `(c2, r2)`.
pub fn circle_circle_angles(c: V2, r: f64, c2: V2, r2: f64, out: &mut Vec<f64>) {
    let d = c2 - c;
    let len = d.norm();
    if len <= 0.0 || len > r + r2 || len < (r - r2).abs() {
        return;
    }
    let cos_delta = ((len * len + r * r - r2 * r2) / (2.0 * len * r)).clamp(-1.0, 1.0);
    let delta = cos_delta.acos();
    let base = angle_of(d);
    out.push(base - delta);
    out.push(base + delta);
}

/// Angles (rad, unwrapped) at which the circle `(c, r)` meets the segment `a b`.
pub fn circle_segment_angles(c: V2, r: f64, a: V2, b: V2, out: &mut Vec<f64>) {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 <= 0.0 {
        return;
    }
    let f = a - c;
    // |f + t ab|^2 = r^2  ->  l2 t^2 + 2 (f.ab) t + |f|^2 - r^2 = 0
    let bq = f.dot(&ab);
    let cq = f.norm_squared() - r * r;
    let disc = bq * bq - l2 * cq;
    if disc < 0.0 {
        return;
    }
    let sq = disc.sqrt();
    for t in [(-bq - sq) / l2, (-bq + sq) / l2] {
        if (0.0..=1.0).contains(&t) {
            out.push(angle_of(f + ab * t));
        }
    }
}

/// Angles (rad) at which the circle `(c, r)` meets the infinite line `x = value` (when `along_x`)
/// or `y = value`.
pub fn circle_axis_line_angles(c: V2, r: f64, along_x: bool, value: f64, out: &mut Vec<f64>) {
    let off = if along_x { value - c.x } else { value - c.y };
    if off.abs() > r {
        return;
    }
    let other = (r * r - off * off).max(0.0).sqrt();
    for o in [-other, other] {
        let v = if along_x {
            V2::new(off, o)
        } else {
            V2::new(o, off)
        };
        out.push(angle_of(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn tangents_touch_both_circles_at_right_angles() {
        // Given two circles and every orientation pair that admits a tangent.
        let (c1, r1, c2, r2) = (V2::new(0.0, 0.0), 2.0, V2::new(10.0, 3.0), 1.0);
        for s1 in [-1.0, 1.0] {
            for s2 in [-1.0, 1.0] {
                // When the tangent is built.
                let (p1, p2) = tangent(c1, r1, s1, c2, r2, s2).expect("separate circles");
                // Then each point is on its circle and the segment is perpendicular to both radii.
                assert!(close((p1 - c1).norm(), r1));
                assert!(close((p2 - c2).norm(), r2));
                let t = (p2 - p1).normalize();
                assert!(close((p1 - c1).dot(&t), 0.0));
                assert!(close((p2 - c2).dot(&t), 0.0));
                // And the travel direction on circle 1 matches s1: cross(radius, t) has sign s1.
                assert_eq!(cross(p1 - c1, t).signum(), s1);
                assert_eq!(cross(p2 - c2, t).signum(), s2);
            }
        }
    }

    #[test]
    fn point_to_circle_tangent_and_nested_circles() {
        let (p1, p2) = tangent(V2::new(0.0, 0.0), 0.0, 1.0, V2::new(5.0, 0.0), 3.0, 1.0).unwrap();
        assert_eq!(p1, V2::new(0.0, 0.0));
        assert!(close((p2 - V2::new(5.0, 0.0)).norm(), 3.0));
        assert!(close(p2.norm(), 4.0));
        // Inner tangent between overlapping circles does not exist.
        assert!(tangent(V2::zeros(), 2.0, 1.0, V2::new(3.0, 0.0), 2.0, -1.0).is_none());
    }

    #[test]
    fn segment_distances() {
        let (a, b) = (V2::new(0.0, 0.0), V2::new(10.0, 0.0));
        assert!(close(dist_point_segment(V2::new(5.0, 3.0), a, b), 3.0));
        assert!(close(dist_point_segment(V2::new(-3.0, 4.0), a, b), 5.0));
        assert!(close(
            dist_segment_segment(a, b, V2::new(12.0, 1.0), V2::new(12.0, 5.0)),
            (4.0f64 + 1.0).sqrt()
        ));
        assert_eq!(
            dist_segment_segment(a, b, V2::new(5.0, -1.0), V2::new(5.0, 1.0)),
            0.0
        );
        let (p, q) = closest_points_segments(a, b, V2::new(3.0, 2.0), V2::new(7.0, 5.0));
        assert!(close(p.x, 3.0) && close(p.y, 0.0) && close(q.y, 2.0));
    }

    #[test]
    fn polygon_predicates() {
        let sq = [
            V2::new(0.0, 0.0),
            V2::new(4.0, 0.0),
            V2::new(4.0, 4.0),
            V2::new(0.0, 4.0),
        ];
        assert!(polygon_is_simple(&sq));
        assert!(point_in_polygon(V2::new(2.0, 2.0), &sq));
        assert!(!point_in_polygon(V2::new(5.0, 2.0), &sq));
        assert!(close(dist_point_polygon(V2::new(7.0, 8.0), &sq), 5.0));
        assert!(close(signed_area2(&sq), 32.0));
        let bow = [
            V2::new(0.0, 0.0),
            V2::new(4.0, 4.0),
            V2::new(4.0, 0.0),
            V2::new(0.0, 4.0),
        ];
        assert!(!polygon_is_simple(&bow));
        // A segment crossing the square entirely, endpoints outside, has distance 0.
        assert_eq!(
            dist_segment_polygon(V2::new(-1.0, 2.0), V2::new(5.0, 2.0), &sq),
            0.0
        );
    }

    #[test]
    fn circle_crossings() {
        let mut out = Vec::new();
        circle_circle_angles(V2::zeros(), 1.0, V2::new(1.0, 0.0), 1.0, &mut out);
        assert_eq!(out.len(), 2);
        assert!(close(out[1], std::f64::consts::FRAC_PI_3));
        out.clear();
        circle_segment_angles(
            V2::zeros(),
            1.0,
            V2::new(-2.0, 0.5),
            V2::new(2.0, 0.5),
            &mut out,
        );
        assert_eq!(out.len(), 2);
        for a in &out {
            assert!(close(unit(*a).y, 0.5));
        }
        out.clear();
        circle_axis_line_angles(V2::zeros(), 1.0, true, 0.5, &mut out);
        for a in &out {
            assert!(close(unit(*a).x, 0.5));
        }
    }
}
