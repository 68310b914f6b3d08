//! The target curve: the patient's contour in the bending plane, a polyline of points in mm.
//!
//! Read from a CSV with the header `x_mm,y_mm` (one point per line, in order along the
//! contour) or taken from the built-in examples ([`Curve::builtin`]). A curve is checked
//! before any work: at least two points, every coordinate finite, no point repeating the one
//! before it, and no two segments crossing; each error names the CSV line.

use std::path::Path;

use crate::PlateError;

/// The built-in curves: a circular arc, a mandible-like contour and a curve that turns both
/// ways.
pub const BUILTIN: [&str; 3] = ["arc", "mandible", "s-curve"];

/// Most points a curve may have (the crossing check is quadratic in them).
pub const MAX_POINTS: usize = 20_000;

/// A planar polyline with its arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    name: String,
    points: Vec<[f64; 2]>,
    /// CSV line of each point (1 is the header), or the point's index + 1 for a built-in.
    lines: Vec<usize>,
    /// Arc length at each point.
    arc: Vec<f64>,
}

/// The point of a curve nearest to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// The nearest point \[mm\].
    pub point: [f64; 2],
    /// Its arc length along the curve \[mm\].
    pub s: f64,
    /// Signed distance \[mm\]: positive when the query lies to the left of the curve's
    /// direction.
    pub distance: f64,
    /// Gradient of the signed distance with respect to the query point: the unit vector
    /// from the nearest point toward the query, times the sign (the segment's left normal
    /// when the query lies on it).
    pub gradient: [f64; 2],
}

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let w = a - tau * (a / tau).round();
    if w <= -std::f64::consts::PI {
        w + tau
    } else {
        w
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

/// Whether the closed segments `p1 p2` and `q1 q2` share a point.
fn segments_cross(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let d1 = cross(sub(p2, p1), sub(q1, p1));
    let d2 = cross(sub(p2, p1), sub(q2, p1));
    let d3 = cross(sub(q2, q1), sub(p1, q1));
    let d4 = cross(sub(q2, q1), sub(p2, q1));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2], d: f64| {
        d == 0.0
            && p[0] >= a[0].min(b[0])
            && p[0] <= a[0].max(b[0])
            && p[1] >= a[1].min(b[1])
            && p[1] <= a[1].max(b[1])
    };
    on(p1, p2, q1, d1) || on(p1, p2, q2, d2) || on(q1, q2, p1, d3) || on(q1, q2, p2, d4)
}

impl Curve {
    /// A checked curve from its points and the CSV line of each (`lines.len() ==
    /// points.len()`).
    pub fn new(
        name: impl Into<String>,
        points: Vec<[f64; 2]>,
        lines: Vec<usize>,
    ) -> Result<Self, PlateError> {
        let name = name.into();
        let bad = |line: usize, what: String| PlateError::Input(format!("{name}:{line}: {what}"));
        if points.len() != lines.len() {
            return Err(PlateError::Input(format!(
                "{name}: {} points but {} line numbers",
                points.len(),
                lines.len()
            )));
        }
        if points.len() < 2 {
            return Err(PlateError::Input(format!(
                "{name}: a curve needs at least 2 points, it has {}",
                points.len()
            )));
        }
        if points.len() > MAX_POINTS {
            return Err(PlateError::Input(format!(
                "{name}: at most {MAX_POINTS} points, it has {}",
                points.len()
            )));
        }
        for (p, &l) in points.iter().zip(&lines) {
            for (v, axis) in p.iter().zip(["x_mm", "y_mm"]) {
                if !v.is_finite() {
                    return Err(bad(l, format!("{axis} = {v} is not a finite number")));
                }
            }
        }
        let mut arc = vec![0.0; points.len()];
        for i in 1..points.len() {
            let d = norm(sub(points[i], points[i - 1]));
            if d == 0.0 {
                return Err(bad(
                    lines[i],
                    format!("repeats the point of line {}", lines[i - 1]),
                ));
            }
            arc[i] = arc[i - 1] + d;
        }
        // No two non-neighbouring segments may touch; neighbours may only share their joint
        // (a segment doubling back onto the one before it overlaps it).
        let n = points.len() - 1;
        let bbox = |i: usize| {
            let (a, b) = (points[i], points[i + 1]);
            [
                a[0].min(b[0]),
                a[1].min(b[1]),
                a[0].max(b[0]),
                a[1].max(b[1]),
            ]
        };
        let boxes: Vec<[f64; 4]> = (0..n).map(bbox).collect();
        for i in 0..n {
            let bi = boxes[i];
            for j in i + 1..n {
                let bj = boxes[j];
                if bj[0] > bi[2] || bj[2] < bi[0] || bj[1] > bi[3] || bj[3] < bi[1] {
                    continue;
                }
                let (p1, p2, q1, q2) = (points[i], points[i + 1], points[j], points[j + 1]);
                let touches = if j == i + 1 {
                    // Collinear and pointing back: the second segment runs over the first.
                    let (a, b) = (sub(p2, p1), sub(q2, q1));
                    cross(a, b) == 0.0 && dot(a, b) < 0.0
                } else {
                    segments_cross(p1, p2, q1, q2)
                };
                if touches {
                    return Err(bad(
                        lines[j],
                        format!(
                            "the curve crosses itself: the segment from line {} to line {} meets the one from line {} to line {}",
                            lines[j], lines[j + 1], lines[i], lines[i + 1]
                        ),
                    ));
                }
            }
        }
        Ok(Self {
            name,
            points,
            lines,
            arc,
        })
    }

    /// Reads a CSV with the header `x_mm,y_mm`.
    pub fn load(path: &Path) -> Result<Self, PlateError> {
        let name = path.display().to_string();
        let io = |e: String| PlateError::Io(path.to_path_buf(), e);
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_path(path)
            .map_err(|e| io(format!("cannot read the curve: {e}")))?;
        let header = rd
            .headers()
            .map_err(|e| io(format!("line 1: {e}")))?
            .clone();
        if header.len() != 2 || &header[0] != "x_mm" || &header[1] != "y_mm" {
            return Err(PlateError::Input(format!(
                "{name}:1: the header must be `x_mm,y_mm`, found `{}`",
                header.iter().collect::<Vec<_>>().join(",")
            )));
        }
        let mut points = Vec::new();
        let mut lines = Vec::new();
        for rec in rd.records() {
            let rec = rec.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                PlateError::Input(format!("{name}:{line}: {e}"))
            })?;
            let line = rec.position().map_or(0, |p| p.line()) as usize;
            if rec.len() != 2 {
                return Err(PlateError::Input(format!(
                    "{name}:{line}: expected 2 fields (x_mm,y_mm), found {}",
                    rec.len()
                )));
            }
            let mut p = [0.0; 2];
            for (k, axis) in ["x_mm", "y_mm"].iter().enumerate() {
                p[k] = rec[k].parse::<f64>().map_err(|_| {
                    PlateError::Input(format!(
                        "{name}:{line}: {axis} '{}' is not a number",
                        &rec[k]
                    ))
                })?;
            }
            points.push(p);
            lines.push(line);
        }
        Self::new(name, points, lines)
    }

    /// A built-in curve by name ([`BUILTIN`]), sampled every 0.25 mm or finer:
    ///
    /// * `arc`: a circular arc of radius 30 mm over 180 deg, turning left;
    /// * `mandible`: half of an ellipse with semi-axes 45 mm (across) and 35 mm (deep), the
    ///   body of a mandible from one angle around the chin to the other, turning left;
    /// * `s-curve`: `y = 4 sin(2 pi x / 60)` for x in 0..90 mm, turning both ways.
    pub fn builtin(name: &str) -> Option<Self> {
        let sample = |n: usize, f: &dyn Fn(f64) -> [f64; 2]| -> Vec<[f64; 2]> {
            (0..=n).map(|i| f(i as f64 / n as f64)).collect()
        };
        let pts = match name {
            "arc" => {
                let (r, span) = (30.0, 180f64.to_radians());
                sample(800, &|t| {
                    let a = t * span;
                    [r * a.sin(), r * (1.0 - a.cos())]
                })
            }
            "mandible" => {
                let (a, b) = (45.0, 35.0);
                sample(1200, &|t| {
                    let phi = std::f64::consts::PI * (t - 0.5);
                    [a * phi.sin(), -b * phi.cos()]
                })
            }
            "s-curve" => sample(1000, &|t| {
                let x = 90.0 * t;
                [x, 4.0 * (2.0 * std::f64::consts::PI * x / 60.0).sin()]
            }),
            _ => return None,
        };
        let lines = (1..=pts.len()).collect();
        Self::new(name, pts, lines).ok()
    }

    /// A built-in curve by name, or else the CSV at that path.
    pub fn resolve(spec: &str) -> Result<Self, PlateError> {
        match Self::builtin(spec) {
            Some(c) => Ok(c),
            None => Self::load(Path::new(spec)),
        }
    }

    /// Its name (the built-in's, or the file's path).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its points \[mm\].
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Its length \[mm\].
    pub fn length(&self) -> f64 {
        self.arc[self.arc.len() - 1]
    }

    /// The point at arc length `s` (clamped to the curve).
    pub fn at(&self, s: f64) -> [f64; 2] {
        let s = s.clamp(0.0, self.length());
        let k = self
            .arc
            .partition_point(|&a| a <= s)
            .clamp(1, self.arc.len() - 1)
            - 1;
        let t = (s - self.arc[k]) / (self.arc[k + 1] - self.arc[k]);
        let (a, b) = (self.points[k], self.points[k + 1]);
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    }

    /// The curve's tangent direction at its first point \[rad\], from the x axis. When the
    /// first two segments together are shorter than `span` \[mm\], the points are taken for
    /// samples of a smooth curve and the first segment's direction `a_0` is corrected by the
    /// turn to the second: `a_0 - (a_1 - a_0) l_0 / (l_0 + l_1)` (the tangent of the circle
    /// through the first three points, to second order; a chord is off its arc's tangent by
    /// half the arc's turn). Otherwise, or with two points, the polyline is taken as drawn:
    /// the first segment's direction.
    pub fn start_heading(&self, span: f64) -> f64 {
        let dir = |k: usize| {
            let d = sub(self.points[k + 1], self.points[k]);
            (d[1].atan2(d[0]), norm(d))
        };
        let (a0, l0) = dir(0);
        if self.points.len() < 3 {
            return a0;
        }
        let (a1, l1) = dir(1);
        if l0 + l1 > span {
            return a0;
        }
        let turn = wrap(a1 - a0);
        a0 - turn * l0 / (l0 + l1)
    }

    /// The CSV line of the point nearest to arc length `s`.
    pub fn line_at(&self, s: f64) -> usize {
        let k = self.arc.partition_point(|&a| a < s).min(self.arc.len() - 1);
        let k = if k > 0 && (s - self.arc[k - 1]).abs() < (self.arc[k] - s).abs() {
            k - 1
        } else {
            k
        };
        self.lines[k]
    }

    /// The point of the curve nearest to `p` (over every segment; the first of equally near
    /// ones).
    pub fn nearest(&self, p: [f64; 2]) -> Nearest {
        let mut best = (f64::INFINITY, 0usize, 0.0);
        for k in 0..self.points.len() - 1 {
            let (a, b) = (self.points[k], self.points[k + 1]);
            let ab = sub(b, a);
            let t = (dot(sub(p, a), ab) / dot(ab, ab)).clamp(0.0, 1.0);
            let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
            let d = norm(sub(p, q));
            if d < best.0 {
                best = (d, k, t);
            }
        }
        let (d, k, t) = best;
        let (a, b) = (self.points[k], self.points[k + 1]);
        let ab = sub(b, a);
        let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
        let len = norm(ab);
        let left = [-ab[1] / len, ab[0] / len];
        let sign = if cross(ab, sub(p, a)) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let gradient = if d > 1e-12 * len {
            let v = sub(p, q);
            [sign * v[0] / d, sign * v[1] / d]
        } else {
            left
        };
        Nearest {
            point: q,
            s: self.arc[k] + t * len,
            distance: sign * d,
            gradient,
        }
    }

    /// The first point past arc length `s_min` where the curve leaves the circle of radius
    /// `r` about `centre` (a crossing from inside to outside), with its arc length; `None`
    /// when the curve ends first.
    pub fn exit_from_circle(
        &self,
        centre: [f64; 2],
        r: f64,
        s_min: f64,
    ) -> Option<(f64, [f64; 2])> {
        let eps = 1e-12 * (1.0 + self.length());
        let first = self.arc.partition_point(|&a| a <= s_min).saturating_sub(1);
        for k in first..self.points.len() - 1 {
            let (a, b) = (self.points[k], self.points[k + 1]);
            let ab = sub(b, a);
            let ac = sub(a, centre);
            // |a + t ab - centre|^2 = r^2.
            let qa = dot(ab, ab);
            let qb = 2.0 * dot(ab, ac);
            let qc = dot(ac, ac) - r * r;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                continue;
            }
            // The larger root is where the line leaves the circle.
            let t = (-qb + disc.sqrt()) / (2.0 * qa);
            if !(0.0..=1.0).contains(&t) {
                continue;
            }
            let s = self.arc[k] + t * norm(ab);
            if s > s_min + eps {
                return Some((s, [a[0] + t * ab[0], a[1] + t * ab[1]]));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(pts: &[[f64; 2]]) -> Result<Curve, PlateError> {
        Curve::new("t", pts.to_vec(), (2..pts.len() + 2).collect())
    }

    #[test]
    fn bad_curves_name_their_line() {
        let e = curve(&[[0.0, 0.0]]).unwrap_err().to_string();
        assert!(e.contains("at least 2 points"), "{e}");
        let e = curve(&[[0.0, 0.0], [1.0, f64::NAN]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("t:3") && e.contains("y_mm"), "{e}");
        let e = curve(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("t:4") && e.contains("repeats"), "{e}");
        // A figure eight: the segment from line 5 to 6 crosses the first one.
        let e = curve(&[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("t:5") && e.contains("crosses itself"), "{e}");
        // Doubling back along the previous segment.
        let e = curve(&[[0.0, 0.0], [2.0, 0.0], [1.0, 0.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("crosses itself"), "{e}");
        assert!(curve(&[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0]]).is_ok());
    }

    #[test]
    fn builtins_are_valid_and_named() {
        for n in BUILTIN {
            let c = Curve::builtin(n).expect(n);
            assert_eq!(c.name(), n);
            assert!(c.length() > 80.0, "{n}: {}", c.length());
        }
        assert!(Curve::builtin("nope").is_none());
    }

    #[test]
    fn nearest_point_and_signed_distance() {
        let c = curve(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]).unwrap();
        let n = c.nearest([4.0, 3.0]);
        assert_eq!(n.point, [4.0, 0.0]);
        assert_eq!(n.distance, 3.0);
        assert_eq!(n.s, 4.0);
        let n = c.nearest([12.0, 5.0]);
        assert_eq!(n.distance, -2.0);
        assert_eq!(n.s, 15.0);
        assert_eq!(n.gradient, [-1.0, 0.0]);
        assert_eq!(c.at(15.0), [10.0, 5.0]);
    }

    #[test]
    fn start_heading_is_the_tangent_of_a_sampled_circle() {
        // Chords of 0.1 rad on a circle tangent to the x axis at the origin: the first
        // chord points 0.05 rad up, the tangent is 0.
        let pts: Vec<[f64; 2]> = (0..5)
            .map(|i| {
                let a = 0.1 * i as f64;
                [10.0 * a.sin(), 10.0 * (1.0 - a.cos())]
            })
            .collect();
        let c = curve(&pts).unwrap();
        // 1 - cos(0.1) loses 8 bits to cancellation: the points carry ~2e-14 relative error.
        assert!(
            c.start_heading(2.5).abs() < 1e-14,
            "{}",
            c.start_heading(2.5)
        );
        // Segments longer than the span: the polyline as drawn.
        assert!((c.start_heading(1.5) - 0.05).abs() < 1e-15);
        let two = curve(&pts[..2]).unwrap();
        assert!((two.start_heading(2.5) - 0.05).abs() < 1e-15);
    }

    #[test]
    fn circle_exit_on_a_straight_line() {
        let c = curve(&[[0.0, 0.0], [5.0, 0.0], [20.0, 0.0]]).unwrap();
        // A circle of radius 4 about (4, 0): the line enters at 0 and leaves at 8.
        let (s, p) = c.exit_from_circle([4.0, 0.0], 4.0, 0.0).unwrap();
        assert!((s - 8.0).abs() < 1e-12 && (p[0] - 8.0).abs() < 1e-12);
        assert!(c.exit_from_circle([18.0, 0.0], 4.0, 0.0).is_none());
    }
}
