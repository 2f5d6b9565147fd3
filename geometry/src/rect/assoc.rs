//! Association of two box lists by IoU: greedy (descending IoU) and optimal (Hungarian),
//! keeping only pairs with `iou > threshold`. Part of [`crate::rect`], re-exported there.

use super::{iou_aabb, iou_rotated, Aabb, RectError, RotatedRect};

/// Boxes [`associate_greedy`] and [`associate_hungarian`] can pair.
pub trait Overlap {
    fn iou(&self, other: &Self) -> Result<f64, RectError>;
}

impl Overlap for Aabb {
    fn iou(&self, other: &Self) -> Result<f64, RectError> {
        iou_aabb(self, other)
    }
}

impl Overlap for RotatedRect {
    fn iou(&self, other: &Self) -> Result<f64, RectError> {
        iou_rotated(self, other)
    }
}

/// A row-major `rows × cols` IoU matrix (row i = box i of the first list). Its fields are
/// private so that shape and values stay checked.
#[derive(Debug, Clone, PartialEq)]
pub struct IouMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl IouMatrix {
    /// Checks the shape and that every value is finite and in [0, 1].
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Self, RectError> {
        if rows.checked_mul(cols) != Some(data.len()) {
            return Err(RectError::Invalid {
                what: "IouMatrix data".into(),
                expected: "rows * cols values",
                found: format!("{} values for {rows} x {cols}", data.len()),
            });
        }
        for (index, &v) in data.iter().enumerate() {
            if !v.is_finite() {
                return Err(RectError::NonFinite {
                    what: "IouMatrix",
                    index,
                    found: v.to_string(),
                });
            }
            if !(0.0..=1.0).contains(&v) {
                return Err(RectError::Invalid {
                    what: format!("IouMatrix[{index}]"),
                    expected: "an IoU in [0, 1]",
                    found: v.to_string(),
                });
            }
        }
        Ok(IouMatrix { rows, cols, data })
    }

    /// IoU of every pair of `a × b`.
    pub fn from_boxes<B: Overlap>(a: &[B], b: &[B]) -> Result<Self, RectError> {
        let mut data = Vec::with_capacity(a.len() * b.len());
        for x in a {
            for y in b {
                data.push(x.iou(y)?);
            }
        }
        Ok(IouMatrix {
            rows: a.len(),
            cols: b.len(),
            data,
        })
    }

    /// The IoU of box `i` of the first list and box `j` of the second (0 outside the shape).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i < self.rows && j < self.cols {
            self.data[i * self.cols + j]
        } else {
            0.0
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row-major values.
    pub fn data(&self) -> &[f64] {
        &self.data
    }
}

/// One associated pair: index into the first list, index into the second, their IoU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    pub a: usize,
    pub b: usize,
    pub iou: f64,
}

fn check_threshold(threshold: f64) -> Result<(), RectError> {
    if !threshold.is_finite() {
        return Err(RectError::NonFinite {
            what: "association threshold",
            index: 0,
            found: threshold.to_string(),
        });
    }
    if !(0.0..=1.0).contains(&threshold) {
        return Err(RectError::Invalid {
            what: "association threshold".into(),
            expected: "a value in [0, 1]",
            found: threshold.to_string(),
        });
    }
    Ok(())
}

/// Greedy association: pairs with `iou > threshold` taken by descending IoU (ties: smaller `a`,
/// then smaller `b` first), each box used at most once. Sorted by `a`.
pub fn greedy_match(m: &IouMatrix, threshold: f64) -> Result<Vec<Match>, RectError> {
    check_threshold(threshold)?;
    let mut cand: Vec<Match> = (0..m.rows)
        .flat_map(|a| (0..m.cols).map(move |b| (a, b)))
        .map(|(a, b)| Match { a, b, iou: m.get(a, b) })
        .filter(|x| x.iou > threshold)
        .collect();
    cand.sort_by(|x, y| y.iou.total_cmp(&x.iou).then(x.a.cmp(&y.a)).then(x.b.cmp(&y.b)));
    let mut used_a = vec![false; m.rows];
    let mut used_b = vec![false; m.cols];
    let mut out = Vec::new();
    for c in cand {
        if !used_a[c.a] && !used_b[c.b] {
            used_a[c.a] = true;
            used_b[c.b] = true;
            out.push(c);
        }
    }
    out.sort_by_key(|x| x.a);
    Ok(out)
}

/// Optimal association: the one-to-one matching of pairs with `iou > threshold` that maximises
/// the total IoU (Hungarian / Kuhn–Munkres with potentials, O(n³) on the padded square). Sorted
/// by `a`.
pub fn hungarian_match(m: &IouMatrix, threshold: f64) -> Result<Vec<Match>, RectError> {
    check_threshold(threshold)?;
    let n = m.rows.max(m.cols);
    if m.rows == 0 || m.cols == 0 {
        return Ok(Vec::new());
    }
    // Minimise cost = -weight, weight = iou for eligible pairs, 0 otherwise (padding too).
    let cost = |i: usize, j: usize| -> f64 {
        if i < m.rows && j < m.cols {
            let v = m.get(i, j);
            if v > threshold {
                return -v;
            }
        }
        0.0
    };
    // e-maxx formulation, 1-based with a virtual column 0.
    let inf = f64::INFINITY;
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut p = vec![0usize; n + 1]; // p[j] = row matched to column j
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0usize;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            if j1 == 0 {
                break; // cannot happen with finite costs; guards against a stuck loop
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = Vec::new();
    for (j, &i) in p.iter().enumerate().skip(1) {
        if i >= 1 && i - 1 < m.rows && j - 1 < m.cols {
            let iou = m.get(i - 1, j - 1);
            if iou > threshold {
                out.push(Match {
                    a: i - 1,
                    b: j - 1,
                    iou,
                });
            }
        }
    }
    out.sort_by_key(|x| x.a);
    Ok(out)
}

/// [`greedy_match`] on the IoU matrix of two box lists.
pub fn associate_greedy<B: Overlap>(a: &[B], b: &[B], threshold: f64) -> Result<Vec<Match>, RectError> {
    greedy_match(&IouMatrix::from_boxes(a, b)?, threshold)
}

/// [`hungarian_match`] on the IoU matrix of two box lists.
pub fn associate_hungarian<B: Overlap>(a: &[B], b: &[B], threshold: f64) -> Result<Vec<Match>, RectError> {
    hungarian_match(&IouMatrix::from_boxes(a, b)?, threshold)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_vs_hungarian() {
        // greedy takes (0,0)=0.9 then (1,1)=0.1 (below threshold 0.2): one match;
        // the optimum is (0,1)=0.8 + (1,0)=0.7.
        let m = IouMatrix::new(2, 2, vec![0.9, 0.8, 0.7, 0.1]).unwrap();
        let g = greedy_match(&m, 0.2).unwrap();
        assert_eq!(g, vec![Match { a: 0, b: 0, iou: 0.9 }]);
        let h = hungarian_match(&m, 0.2).unwrap();
        assert_eq!(h, vec![Match { a: 0, b: 1, iou: 0.8 }, Match { a: 1, b: 0, iou: 0.7 }]);
        // rectangular, threshold excludes
        let m = IouMatrix::new(1, 3, vec![0.3, 0.6, 0.5]).unwrap();
        assert_eq!(hungarian_match(&m, 0.55).unwrap(), vec![Match { a: 0, b: 1, iou: 0.6 }]);
        assert_eq!(hungarian_match(&m, 0.7).unwrap(), vec![]);
        let e = IouMatrix::new(0, 3, vec![]).unwrap();
        assert_eq!(hungarian_match(&e, 0.5).unwrap(), vec![]);
        assert_eq!(greedy_match(&e, 0.5).unwrap(), vec![]);
        assert!(greedy_match(&m, f64::NAN).is_err());
        assert!(IouMatrix::new(1, 2, vec![0.1, f64::NAN]).is_err());
        assert!(IouMatrix::new(1, 2, vec![0.1]).is_err());
    }

    fn brute(m: &IouMatrix, thr: f64, i: usize, used: &mut Vec<bool>) -> f64 {
        if i == m.rows() {
            return 0.0;
        }
        let mut best = brute(m, thr, i + 1, used); // row i unmatched
        for j in 0..m.cols() {
            if !used[j] && m.get(i, j) > thr {
                used[j] = true;
                best = best.max(m.get(i, j) + brute(m, thr, i + 1, used));
                used[j] = false;
            }
        }
        best
    }

    #[test]
    fn hungarian_is_optimal_on_random_matrices() {
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for rows in 1..=5 {
            for cols in 1..=5 {
                for _ in 0..20 {
                    let data: Vec<f64> = (0..rows * cols)
                        .map(|_| if rnd() < 0.3 { 0.0 } else { rnd() })
                        .collect();
                    let m = IouMatrix::new(rows, cols, data).unwrap();
                    let thr = 0.25;
                    let h = hungarian_match(&m, thr).unwrap();
                    let total: f64 = h.iter().map(|x| x.iou).sum();
                    let want = brute(&m, thr, 0, &mut vec![false; cols]);
                    assert!((total - want).abs() < 1e-12, "{rows}x{cols}: {total} vs {want}");
                    let g: f64 = greedy_match(&m, thr).unwrap().iter().map(|x| x.iou).sum();
                    assert!(g <= want + 1e-12);
                    let mut seen_a = vec![false; rows];
                    let mut seen_b = vec![false; cols];
                    for x in &h {
                        assert!(x.iou > thr && !seen_a[x.a] && !seen_b[x.b]);
                        seen_a[x.a] = true;
                        seen_b[x.b] = true;
                    }
                }
            }
        }
    }
}
