//! Plane polylines: length, interpolation, projection and lateral offset.

/// A point in the plane, metres.
pub type Point = [f64; 2];

/// A polyline with cumulative stations (arc length from the first point).
///
/// Consecutive duplicate points are dropped on construction, so every segment has a
/// positive length and a well-defined direction.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<Point>,
    stations: Vec<f64>,
}

/// Where a point lies relative to a polyline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Station (arc length from the start) of the nearest point on the polyline.
    pub station: f64,
    /// Euclidean distance to that nearest point.
    pub distance: f64,
    /// Signed lateral offset: positive to the left of the direction of travel.
    pub offset: f64,
    /// Index of the segment holding the nearest point.
    pub segment: usize,
}

/// Points closer than this are treated as one point when building a polyline.
const DUPLICATE_EPS: f64 = 1e-9;

impl Polyline {
    /// Builds a polyline, dropping consecutive duplicate points.
    pub fn new(points: impl IntoIterator<Item = Point>) -> Self {
        let mut out: Vec<Point> = Vec::new();
        for p in points {
            if let Some(last) = out.last() {
                if dist(*last, p) <= DUPLICATE_EPS {
                    continue;
                }
            }
            out.push(p);
        }
        let mut stations = Vec::with_capacity(out.len());
        let mut s = 0.0;
        for (i, p) in out.iter().enumerate() {
            if i > 0 {
                s += dist(out[i - 1], *p);
            }
            stations.push(s);
        }
        Self {
            points: out,
            stations,
        }
    }

    /// The points.
    pub fn points(&self) -> &[Point] {
        &self.points
    }

    /// Cumulative station of every point.
    pub fn stations(&self) -> &[f64] {
        &self.stations
    }

    /// Total length; zero for fewer than two points.
    pub fn length(&self) -> f64 {
        self.stations.last().copied().unwrap_or(0.0)
    }

    /// Appends points, dropping any point that duplicates the current last point.
    pub fn extend(&mut self, points: impl IntoIterator<Item = Point>) {
        for p in points {
            if let Some(last) = self.points.last() {
                let d = dist(*last, p);
                if d <= DUPLICATE_EPS {
                    continue;
                }
                let s = self.length() + d;
                self.points.push(p);
                self.stations.push(s);
            } else {
                self.points.push(p);
                self.stations.push(0.0);
            }
        }
    }

    /// Index of the segment holding station `s` (clamped to the polyline).
    fn segment_at(&self, s: f64) -> usize {
        let n = self.points.len();
        if n < 2 {
            return 0;
        }
        // First index whose station exceeds s, minus one.
        let i = self.stations.partition_point(|&st| st <= s);
        i.saturating_sub(1).min(n - 2)
    }

    /// The point at station `s`, clamped to the ends.
    pub fn point_at(&self, s: f64) -> Point {
        match self.points.len() {
            0 => [f64::NAN, f64::NAN],
            1 => self.points[0],
            _ => {
                let i = self.segment_at(s);
                let (a, b) = (self.points[i], self.points[i + 1]);
                let len = self.stations[i + 1] - self.stations[i];
                let t = ((s - self.stations[i]) / len).clamp(0.0, 1.0);
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            }
        }
    }

    /// Heading (radians, counter-clockwise from +x) of the segment at station `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        if self.points.len() < 2 {
            return f64::NAN;
        }
        let i = self.segment_at(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// The nearest point on the polyline to `p` (brute force over segments).
    pub fn project(&self, p: Point) -> Option<Projection> {
        match self.points.len() {
            0 => None,
            1 => Some(Projection {
                station: 0.0,
                distance: dist(self.points[0], p),
                offset: 0.0,
                segment: 0,
            }),
            n => {
                let mut best: Option<Projection> = None;
                for i in 0..n - 1 {
                    let (a, b) = (self.points[i], self.points[i + 1]);
                    let d = [b[0] - a[0], b[1] - a[1]];
                    let len2 = d[0] * d[0] + d[1] * d[1];
                    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0);
                    let q = [a[0] + t * d[0], a[1] + t * d[1]];
                    let distance = dist(p, q);
                    if best.is_none_or(|b| distance < b.distance) {
                        let len = len2.sqrt();
                        let cross = (d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / len;
                        best = Some(Projection {
                            station: self.stations[i] + t * len,
                            distance,
                            offset: cross,
                            segment: i,
                        });
                    }
                }
                best
            }
        }
    }

    /// The polyline shifted sideways by `d` metres (positive to the left).
    ///
    /// Each vertex moves along the bisector of its two segment normals, scaled so that
    /// both adjacent segments end up exactly `d` away (a mitre join), which is also how
    /// SUMO offsets lane shapes from an edge shape.
    pub fn offset(&self, d: f64) -> Polyline {
        let n = self.points.len();
        if n < 2 {
            return self.clone();
        }
        let normal = |i: usize| {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let len = dist(a, b);
            [-(b[1] - a[1]) / len, (b[0] - a[0]) / len]
        };
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let m = if i == 0 {
                normal(0)
            } else if i == n - 1 {
                normal(n - 2)
            } else {
                let (n1, n2) = (normal(i - 1), normal(i));
                let s = [n1[0] + n2[0], n1[1] + n2[1]];
                let dot = 1.0 + n1[0] * n2[0] + n1[1] * n2[1];
                // dot is 1 + cos(turn); a hairpin (dot ~ 0) has no finite mitre.
                if dot < 1e-6 {
                    n1
                } else {
                    [s[0] / dot, s[1] / dot]
                }
            };
            out.push([self.points[i][0] + d * m[0], self.points[i][1] + d * m[1]]);
        }
        Polyline::new(out)
    }
}

/// Euclidean distance.
pub fn dist(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_path() -> Polyline {
        Polyline::new([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    }

    #[test]
    fn duplicates_are_dropped_and_length_adds_up() {
        let p = square_path();
        assert_eq!(p.points().len(), 3);
        assert!((p.length() - 20.0).abs() < 1e-12);
    }

    #[test]
    fn point_at_interpolates_and_clamps() {
        let p = square_path();
        assert_eq!(p.point_at(5.0), [5.0, 0.0]);
        assert_eq!(p.point_at(15.0), [10.0, 5.0]);
        assert_eq!(p.point_at(-1.0), [0.0, 0.0]);
        assert_eq!(p.point_at(99.0), [10.0, 10.0]);
    }

    #[test]
    fn projection_reports_signed_offset() {
        let p = square_path();
        let left = p.project([4.0, 1.0]).unwrap();
        assert!((left.station - 4.0).abs() < 1e-12);
        assert!((left.offset - 1.0).abs() < 1e-12);
        let right = p.project([11.0, 3.0]).unwrap();
        assert!((right.station - 13.0).abs() < 1e-12);
        assert!((right.offset + 1.0).abs() < 1e-12);
    }

    #[test]
    fn offset_keeps_distance_on_both_segments() {
        let p = square_path();
        let o = p.offset(-2.0);
        // Right of an east-then-north path: (0,-2) (12,-2) (12,10).
        let expect = [[0.0, -2.0], [12.0, -2.0], [12.0, 10.0]];
        for (a, b) in o.points().iter().zip(expect) {
            assert!(dist(*a, b) < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn extend_skips_the_joint_point() {
        let mut p = Polyline::new([[0.0, 0.0], [1.0, 0.0]]);
        p.extend([[1.0, 0.0], [2.0, 0.0]]);
        assert_eq!(p.points().len(), 3);
        assert!((p.length() - 2.0).abs() < 1e-12);
    }
}
