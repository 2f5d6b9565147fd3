//! Rectangles and overlap on the CPU in f64: convex hulls, minimum-area rectangles, axis-aligned
//! and rotated IoU, and greedy / optimal (Hungarian) association of two box lists.
//!
//! # Conventions
//!
//! * Coordinates are continuous (no "+1 pixel" widths); x right, y whichever way the caller
//!   uses. "Counter-clockwise" below means positive signed area (x right, y up).
//! * [`convex_hull`] returns the hull's vertices counter-clockwise, starting at the smallest
//!   point in (x, y) order, without repeated or collinear points (as `cv2.convexHull` does; its
//!   order differs and is canonicalised by the tests).
//! * [`RotatedRect`] is `center`, `size = (width, height)`, `angle` in **radians**: the width
//!   runs along `(cos angle, sin angle)`, the height along `(-sin angle, cos angle)`, exactly as
//!   OpenCV's `RotatedRect` (whose angle is in degrees). The **canonical form**
//!   ([`RotatedRect::canonical`]) has `angle ∈ [0, π/2)`: a rectangle and the same one turned by
//!   a quarter turn with width and height swapped are the same set, and any angle folds into
//!   that range. OpenCV's `minAreaRect` reports the same set with angles in [-90°, 0) (5.x; 4.5.1
//!   to 4.x: (0°, 90°]); [`RotatedRect::from_opencv`] folds any of them, e.g. -90° becomes 0
//!   with width and height swapped. [`min_area_rect`] returns the canonical form.
//! * IoU follows Eq. 10 of CNN-LVI (seed 002): `area(A ∩ B) / area(A ∪ B)`. When the union has
//!   zero area (two degenerate boxes) the IoU is defined as 0.
//! * Association keeps a pair only when its IoU is strictly above the threshold
//!   (`iou > threshold`), so a threshold of 0 means "any overlap".
//!
//! Nothing here panics on NaN, infinite or empty input: every entry point validates and returns
//! a [`RectError`].

use glam::DVec2;

mod assoc;
pub use assoc::{associate_greedy, associate_hungarian, greedy_match, hungarian_match, IouMatrix, Match, Overlap};

/// What was wrong with a rectangle function's input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RectError {
    /// A coordinate, size, angle or IoU was NaN or infinite.
    #[error("{what}[{index}]: expected finite values, found {found}")]
    NonFinite {
        what: &'static str,
        index: usize,
        found: String,
    },
    /// An input list was empty where at least one element is needed.
    #[error("{what}: expected {expected}, found none")]
    Empty { what: &'static str, expected: &'static str },
    /// A value out of its range or a shape that does not fit.
    #[error("{what}: expected {expected}, found {found}")]
    Invalid {
        what: String,
        expected: &'static str,
        found: String,
    },
}

fn check_points(what: &'static str, points: &[DVec2]) -> Result<(), RectError> {
    for (index, p) in points.iter().enumerate() {
        if !p.is_finite() {
            return Err(RectError::NonFinite {
                what,
                index,
                found: format!("{p:?}"),
            });
        }
    }
    Ok(())
}

/// Twice the signed area of the triangle (o, a, b): > 0 when o → a → b turns left.
#[inline]
fn cross(o: DVec2, a: DVec2, b: DVec2) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Convex hull by Andrew's monotone chain: counter-clockwise, starting at the smallest point in
/// (x, y) order, collinear and duplicate points dropped. One distinct point gives one vertex, all
/// points on a line give the segment's two ends.
pub fn convex_hull(points: &[DVec2]) -> Result<Vec<DVec2>, RectError> {
    if points.is_empty() {
        return Err(RectError::Empty {
            what: "convex_hull points",
            expected: "at least 1 point",
        });
    }
    check_points("convex_hull points", points)?;
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return Ok(pts);
    }
    let mut hull: Vec<DVec2> = Vec::with_capacity(2 * pts.len());
    for &p in &pts {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop(); // the first point again
    Ok(hull)
}

/// Signed area of a simple polygon (shoelace): positive when counter-clockwise.
pub fn polygon_signed_area(poly: &[DVec2]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        s += a.x * b.y - a.y * b.x;
    }
    0.5 * s
}

/// An oriented rectangle: see the module's conventions (angle in radians, OpenCV's axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedRect {
    pub center: DVec2,
    /// (width, height), both ≥ 0.
    pub size: DVec2,
    /// Radians; the width runs along (cos angle, sin angle).
    pub angle: f64,
}

impl RotatedRect {
    /// Checks finiteness and non-negative sizes.
    pub fn new(center: DVec2, size: DVec2, angle: f64) -> Result<Self, RectError> {
        let r = RotatedRect { center, size, angle };
        r.validate("RotatedRect", 0)?;
        Ok(r)
    }

    /// From OpenCV's `((cx, cy), (w, h), angle_degrees)`, returned in canonical form.
    pub fn from_opencv(center: DVec2, size: DVec2, angle_deg: f64) -> Result<Self, RectError> {
        Ok(Self::new(center, size, angle_deg.to_radians())?.canonical())
    }

    fn validate(&self, what: &'static str, index: usize) -> Result<(), RectError> {
        if !(self.center.is_finite() && self.size.is_finite() && self.angle.is_finite()) {
            return Err(RectError::NonFinite {
                what,
                index,
                found: format!("{self:?}"),
            });
        }
        if self.size.x < 0.0 || self.size.y < 0.0 {
            return Err(RectError::Invalid {
                what: format!("{what}[{index}] size"),
                expected: "width and height >= 0",
                found: format!("{:?}", self.size),
            });
        }
        Ok(())
    }

    /// The same rectangle with `angle ∈ [0, π/2)` (width and height swapped when a quarter
    /// turn is folded away).
    pub fn canonical(&self) -> Self {
        use std::f64::consts::FRAC_PI_2;
        let mut a = self.angle.rem_euclid(std::f64::consts::PI);
        let mut size = self.size;
        if a >= FRAC_PI_2 {
            a -= FRAC_PI_2;
            size = DVec2::new(size.y, size.x);
        }
        if !(0.0..FRAC_PI_2).contains(&a) {
            // rounding at the ends of the range
            a = 0.0;
        }
        RotatedRect {
            center: self.center,
            size,
            angle: a,
        }
    }

    /// The four corners in `cv2.boxPoints` order (counter-clockwise when width, height > 0):
    /// `c − w/2·u + h/2·v`, `c − w/2·u − h/2·v`, `c + w/2·u − h/2·v`, `c + w/2·u + h/2·v`.
    pub fn corners(&self) -> [DVec2; 4] {
        let (s, c) = self.angle.sin_cos();
        let u = DVec2::new(c, s) * (0.5 * self.size.x);
        let v = DVec2::new(-s, c) * (0.5 * self.size.y);
        let o = self.center;
        [o - u + v, o - u - v, o + u - v, o + u + v]
    }

    pub fn area(&self) -> f64 {
        self.size.x * self.size.y
    }
}

/// The minimum-area enclosing rectangle by rotating calipers over the convex hull (O(h) after
/// the hull), in canonical form. One distinct point gives a zero-size rectangle there; collinear
/// points give a zero-height rectangle along the segment.
pub fn min_area_rect(points: &[DVec2]) -> Result<RotatedRect, RectError> {
    let hull = convex_hull(points)?;
    let n = hull.len();
    if n == 1 {
        return Ok(RotatedRect {
            center: hull[0],
            size: DVec2::ZERO,
            angle: 0.0,
        });
    }
    if n == 2 {
        let d = hull[1] - hull[0];
        let r = RotatedRect {
            center: (hull[0] + hull[1]) * 0.5,
            size: DVec2::new(d.length(), 0.0),
            angle: d.y.atan2(d.x),
        };
        return Ok(r.canonical());
    }
    // For edge i (hull[i] → hull[i+1], counter-clockwise), the hull lies on its left. Three
    // calipers: the farthest point along the edge (right), along the normal (top), against
    // the edge (left); each advances monotonically as the edge turns.
    let at = |k: usize| hull[k % n];
    let (mut right, mut top, mut left) = (1usize, 1usize, 1usize);
    let mut best: Option<(f64, RotatedRect)> = None;
    for (i, &p) in hull.iter().enumerate() {
        let e = at(i + 1) - p;
        let len = e.length();
        if len == 0.0 {
            continue;
        }
        let u = e / len;
        let v = u.perp(); // (-u.y, u.x): into the hull
        if i == 0 {
            right = i + 1;
            top = i + 1;
        }
        right = right.max(i + 1);
        while (at(right + 1) - p).dot(u) >= (at(right) - p).dot(u) && right < i + n {
            right += 1;
        }
        top = top.max(right);
        while (at(top + 1) - p).dot(v) >= (at(top) - p).dot(v) && top < i + n {
            top += 1;
        }
        if i == 0 {
            left = top;
        }
        left = left.max(top);
        while (at(left + 1) - p).dot(u) <= (at(left) - p).dot(u) && left < i + n {
            left += 1;
        }
        let umax = (at(right) - p).dot(u);
        let umin = (at(left) - p).dot(u);
        let vmax = (at(top) - p).dot(v);
        let w = umax - umin;
        let area = w * vmax;
        if best.as_ref().is_none_or(|(a, _)| area < *a) {
            let center = p + u * (0.5 * (umax + umin)) + v * (0.5 * vmax);
            let r = RotatedRect {
                center,
                size: DVec2::new(w, vmax),
                angle: u.y.atan2(u.x),
            };
            best = Some((area, r));
        }
    }
    Ok(best.map(|(_, r)| r.canonical()).unwrap_or(RotatedRect {
        center: hull[0],
        size: DVec2::ZERO,
        angle: 0.0,
    }))
}

/// An axis-aligned box `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: DVec2,
    pub max: DVec2,
}

impl Aabb {
    /// Checks finiteness and `min <= max`.
    pub fn new(min: DVec2, max: DVec2) -> Result<Self, RectError> {
        let b = Aabb { min, max };
        b.validate("Aabb", 0)?;
        Ok(b)
    }

    /// From `(x, y, width, height)` as OpenCV's `Rect`.
    pub fn from_xywh(x: f64, y: f64, w: f64, h: f64) -> Result<Self, RectError> {
        Self::new(DVec2::new(x, y), DVec2::new(x + w, y + h))
    }

    fn validate(&self, what: &'static str, index: usize) -> Result<(), RectError> {
        if !(self.min.is_finite() && self.max.is_finite()) {
            return Err(RectError::NonFinite {
                what,
                index,
                found: format!("{self:?}"),
            });
        }
        if self.min.x > self.max.x || self.min.y > self.max.y {
            return Err(RectError::Invalid {
                what: format!("{what}[{index}]"),
                expected: "min <= max on both axes",
                found: format!("min {:?}, max {:?}", self.min, self.max),
            });
        }
        Ok(())
    }

    pub fn area(&self) -> f64 {
        (self.max.x - self.min.x) * (self.max.y - self.min.y)
    }

    pub fn to_rotated(&self) -> RotatedRect {
        RotatedRect {
            center: (self.min + self.max) * 0.5,
            size: self.max - self.min,
            angle: 0.0,
        }
    }
}

fn ratio(inter: f64, area_a: f64, area_b: f64) -> f64 {
    let union = area_a + area_b - inter;
    if union > 0.0 {
        (inter / union).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Axis-aligned IoU (Eq. 10); 0 when the union has no area.
pub fn iou_aabb(a: &Aabb, b: &Aabb) -> Result<f64, RectError> {
    a.validate("iou_aabb a", 0)?;
    b.validate("iou_aabb b", 0)?;
    let w = (a.max.x.min(b.max.x) - a.min.x.max(b.min.x)).max(0.0);
    let h = (a.max.y.min(b.max.y) - a.min.y.max(b.min.y)).max(0.0);
    Ok(ratio(w * h, a.area(), b.area()))
}

/// Sutherland–Hodgman: `subject` clipped by the convex, counter-clockwise polygon `clip`.
/// Points on a clip edge count as inside; the result may repeat vertices (area unaffected).
pub fn clip_convex(subject: &[DVec2], clip: &[DVec2]) -> Vec<DVec2> {
    let mut out = subject.to_vec();
    let m = clip.len();
    for i in 0..m {
        if out.is_empty() {
            break;
        }
        let a = clip[i];
        let b = clip[(i + 1) % m];
        let input = std::mem::take(&mut out);
        let k = input.len();
        for j in 0..k {
            let p = input[j];
            let q = input[(j + 1) % k];
            let dp = cross(a, b, p);
            let dq = cross(a, b, q);
            if dp >= 0.0 {
                out.push(p);
                if dq < 0.0 {
                    out.push(p + (q - p) * (dp / (dp - dq)));
                }
            } else if dq >= 0.0 {
                out.push(p + (q - p) * (dp / (dp - dq)));
            }
        }
    }
    out
}

/// Area of the intersection of two convex polygons given counter-clockwise (clockwise ones are
/// reversed first).
pub fn convex_intersection_area(a: &[DVec2], b: &[DVec2]) -> f64 {
    if a.len() < 3 || b.len() < 3 {
        return 0.0;
    }
    let ccw = |p: &[DVec2]| {
        let mut v = p.to_vec();
        if polygon_signed_area(&v) < 0.0 {
            v.reverse();
        }
        v
    };
    let (a, b) = (ccw(a), ccw(b));
    polygon_signed_area(&clip_convex(&a, &b)).max(0.0)
}

/// Intersection area of two rotated rectangles (the quantity `cv2.rotatedRectangleIntersection`
/// returns the region of).
pub fn intersection_area_rotated(a: &RotatedRect, b: &RotatedRect) -> Result<f64, RectError> {
    a.validate("intersection a", 0)?;
    b.validate("intersection b", 0)?;
    if a.area() <= 0.0 || b.area() <= 0.0 {
        return Ok(0.0);
    }
    let inter = convex_intersection_area(&a.corners(), &b.corners());
    Ok(inter.min(a.area()).min(b.area()))
}

/// Rotated-rectangle IoU (Eq. 10) by convex clipping; 0 when the union has no area.
pub fn iou_rotated(a: &RotatedRect, b: &RotatedRect) -> Result<f64, RectError> {
    let inter = intersection_area_rotated(a, b)?;
    Ok(ratio(inter, a.area(), b.area()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn v(x: f64, y: f64) -> DVec2 {
        DVec2::new(x, y)
    }

    #[test]
    fn hull_square_with_interior_collinear_and_duplicates() {
        let pts = [
            v(0., 0.),
            v(1., 0.),
            v(2., 0.),
            v(2., 2.),
            v(0., 2.),
            v(1., 1.),
            v(2., 2.),
            v(0., 1.),
        ];
        let h = convex_hull(&pts).unwrap();
        assert_eq!(h, vec![v(0., 0.), v(2., 0.), v(2., 2.), v(0., 2.)]);
        assert!(polygon_signed_area(&h) > 0.0);
    }

    #[test]
    fn hull_degenerate_inputs() {
        assert_eq!(convex_hull(&[v(1., 1.), v(1., 1.)]).unwrap(), vec![v(1., 1.)]);
        assert_eq!(
            convex_hull(&[v(2., 2.), v(0., 0.), v(1., 1.)]).unwrap(),
            vec![v(0., 0.), v(2., 2.)]
        );
        assert!(matches!(convex_hull(&[]), Err(RectError::Empty { .. })));
        assert!(matches!(
            convex_hull(&[v(0., f64::NAN)]),
            Err(RectError::NonFinite { index: 0, .. })
        ));
    }

    fn brute_min_area(points: &[DVec2]) -> f64 {
        let h = convex_hull(points).unwrap();
        let n = h.len();
        let mut best = f64::INFINITY;
        for i in 0..n {
            let u = (h[(i + 1) % n] - h[i]).normalize();
            let w = u.perp();
            let (mut a0, mut a1, mut b0, mut b1) = (f64::INFINITY, -f64::INFINITY, f64::INFINITY, -f64::INFINITY);
            for p in &h {
                a0 = a0.min(p.dot(u));
                a1 = a1.max(p.dot(u));
                b0 = b0.min(p.dot(w));
                b1 = b1.max(p.dot(w));
            }
            best = best.min((a1 - a0) * (b1 - b0));
        }
        best
    }

    #[test]
    fn min_area_rect_matches_brute_force_and_contains_points() {
        let mut s = 12345u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for n in [3usize, 5, 10, 40] {
            for _ in 0..50 {
                let pts: Vec<DVec2> = (0..n).map(|_| v(rnd() * 10.0 - 5.0, rnd() * 3.0)).collect();
                let r = min_area_rect(&pts).unwrap();
                let want = brute_min_area(&pts);
                assert!(
                    (r.area() - want).abs() <= 1e-9 * want.max(1.0),
                    "{} vs {want}",
                    r.area()
                );
                assert!((0.0..FRAC_PI_2).contains(&r.angle));
                let (s_, c_) = r.angle.sin_cos();
                for p in &pts {
                    let d = *p - r.center;
                    assert!((d.dot(v(c_, s_))).abs() <= 0.5 * r.size.x + 1e-9);
                    assert!((d.dot(v(-s_, c_))).abs() <= 0.5 * r.size.y + 1e-9);
                }
            }
        }
    }

    #[test]
    fn min_area_rect_of_a_rotated_rectangle_is_itself() {
        let r0 = RotatedRect::new(v(3., -1.), v(4., 2.), 0.3).unwrap();
        let r = min_area_rect(&r0.corners()).unwrap();
        assert!((r.center - r0.center).length() < 1e-12);
        assert!((r.size - r0.size).length() < 1e-12, "{r:?}");
        assert!((r.angle - 0.3).abs() < 1e-12);
    }

    #[test]
    fn canonical_form_folds_quarter_turns() {
        let r = RotatedRect {
            center: v(0., 0.),
            size: v(4., 2.),
            angle: FRAC_PI_2 + 0.1,
        }
        .canonical();
        assert!((r.angle - 0.1).abs() < 1e-15 && r.size == v(2., 4.));
        let r = RotatedRect {
            center: v(0., 0.),
            size: v(4., 2.),
            angle: -0.1,
        }
        .canonical();
        assert!((r.angle - (FRAC_PI_2 - 0.1)).abs() < 1e-15 && r.size == v(2., 4.));
        let r = RotatedRect::from_opencv(v(1., 1.), v(3., 5.), 90.0).unwrap();
        assert_eq!((r.size, r.angle), (v(5., 3.), 0.0));
        let a = RotatedRect {
            center: v(0., 0.),
            size: v(4., 2.),
            angle: PI + 0.2,
        };
        let b = a.canonical();
        assert!((iou_rotated(&a, &b).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn aabb_iou_cases() {
        let a = Aabb::from_xywh(0., 0., 2., 2.).unwrap();
        let b = Aabb::from_xywh(1., 1., 2., 2.).unwrap();
        assert!((iou_aabb(&a, &b).unwrap() - 1.0 / 7.0).abs() < 1e-15);
        assert_eq!(iou_aabb(&a, &a).unwrap(), 1.0);
        let c = Aabb::from_xywh(2., 0., 1., 1.).unwrap(); // touching
        assert_eq!(iou_aabb(&a, &c).unwrap(), 0.0);
        let z = Aabb::from_xywh(5., 5., 0., 0.).unwrap();
        assert_eq!(iou_aabb(&z, &z).unwrap(), 0.0);
        assert!(Aabb::new(v(1., 0.), v(0., 1.)).is_err());
        let nan = Aabb {
            min: v(f64::NAN, 0.),
            max: v(1., 1.),
        };
        assert!(matches!(iou_aabb(&nan, &a), Err(RectError::NonFinite { .. })));
    }

    #[test]
    fn rotated_iou_agrees_with_aabb_and_symmetry() {
        let a = Aabb::from_xywh(0., 0., 2., 3.).unwrap();
        let b = Aabb::from_xywh(0.5, -1., 4., 2.).unwrap();
        let want = iou_aabb(&a, &b).unwrap();
        let got = iou_rotated(&a.to_rotated(), &b.to_rotated()).unwrap();
        assert!((got - want).abs() < 1e-14);
        // a square and the same square turned 45°: intersection is a regular octagon
        let s = RotatedRect::new(v(0., 0.), v(2., 2.), 0.0).unwrap();
        let t = RotatedRect::new(v(0., 0.), v(2., 2.), FRAC_PI_4).unwrap();
        let oct = 8.0 * (2f64.sqrt() - 1.0); // area of the octagon inscribed in both
        let want = oct / (8.0 - oct);
        assert!((iou_rotated(&s, &t).unwrap() - want).abs() < 1e-14);
        assert!((iou_rotated(&t, &s).unwrap() - want).abs() < 1e-14);
        assert!((iou_rotated(&t, &t).unwrap() - 1.0).abs() < 1e-14);
    }
}
