//! The geometry of the paper's night course: straights and circular curves, the edges
//! they are cut into, and where the four tires stand.
//!
//! The design line is the road's centre (between the two lanes); SUMO builds the lanes
//! 1.5 m either side of it (`spreadType="center"`). Every joint between segments is
//! tangent-continuous, so netconvert needs no junction corners and the lanes run on
//! without a gap.

use crate::geometry::Point;

/// A piece of the design line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segment {
    /// A straight of this length, metres.
    Straight {
        /// Length, metres.
        length: f64,
    },
    /// A circular curve.
    Curve {
        /// Radius of the design line, metres.
        radius: f64,
        /// Turn in degrees, positive to the left (counter-clockwise).
        degrees: f64,
    },
}

impl Segment {
    /// Length along the design line.
    pub fn length(&self) -> f64 {
        match *self {
            Segment::Straight { length } => length,
            Segment::Curve { radius, degrees } => radius * degrees.abs().to_radians(),
        }
    }
}

/// A tire placed on the right lane's centre a given distance after a curve ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireSpec {
    /// Index into [`CourseDesign::segments`] of the curve it follows.
    pub after_segment: usize,
    /// Distance from the curve's end to the tire's centre, metres.
    pub gap: f64,
}

/// The whole course: segments, road cross-section and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct CourseDesign {
    /// Segments in driving order, starting at `start` heading `start_heading`.
    pub segments: Vec<Segment>,
    /// Where the design line starts.
    pub start: Point,
    /// Initial heading, radians counter-clockwise from +x.
    pub start_heading: f64,
    /// Number of lanes in the direction of travel.
    pub lanes: usize,
    /// Lane width, metres.
    pub lane_width: f64,
    /// Speed limit, m/s (above the 20 m/s target, so that SUMO never clamps an ego).
    pub speed_limit: f64,
    /// Longest edge SUMO gets, metres (the sublane collision check is per edge).
    pub max_edge_length: f64,
    /// Longest curved edge, metres. `moveToXY` scores every lane near an ego over the
    /// lane's whole shape, so its cost follows the shape points of the edge the ego is on;
    /// short curved edges keep that small (straights have two points whatever their length).
    pub max_curve_edge_length: f64,
    /// Largest distance between a curve and the chords of its shape, metres: the sagitta
    /// `R (1 - cos(theta / 2))` of a chord turning `theta` on the design radius `R`.
    /// netconvert offsets the shape by half a lane for each lane's centre line; that offset
    /// polyline departs from its own circle by the same sagitta to first order.
    pub max_chord_error: f64,
    /// The tires.
    pub tires: Vec<TireSpec>,
    /// Tire diameter (the vType's length and width), metres.
    pub tire_diameter: f64,
}

/// A segment placed in the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedSegment {
    /// The segment.
    pub segment: Segment,
    /// Station of its start along the design line.
    pub start_station: f64,
    /// Start point.
    pub start: Point,
    /// Heading at the start.
    pub start_heading: f64,
}

impl PlacedSegment {
    /// The point and heading `s` metres into the segment.
    pub fn pose_at(&self, s: f64) -> (Point, f64) {
        let [x0, y0] = self.start;
        let h0 = self.start_heading;
        match self.segment {
            Segment::Straight { .. } => ([x0 + s * h0.cos(), y0 + s * h0.sin()], h0),
            Segment::Curve { radius, degrees } => {
                let sign = degrees.signum();
                // Centre of the circle, to the left for a left turn.
                let cx = x0 - sign * radius * h0.sin();
                let cy = y0 + sign * radius * h0.cos();
                let h = h0 + sign * s / radius;
                (
                    [cx + sign * radius * h.sin(), cy - sign * radius * h.cos()],
                    h,
                )
            }
        }
    }

    /// Station of its end along the design line.
    pub fn end_station(&self) -> f64 {
        self.start_station + self.segment.length()
    }
}

/// One SUMO edge of the course.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeSpec {
    /// Edge id.
    pub id: String,
    /// From node index.
    pub from: usize,
    /// To node index.
    pub to: usize,
    /// Shape points of the design line (first and last are the nodes).
    pub shape: Vec<Point>,
    /// Station of its start.
    pub start_station: f64,
    /// Its length along the design line.
    pub length: f64,
}

/// A tire located on the course.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedTire {
    /// Vehicle id.
    pub id: String,
    /// Edge it stands on.
    pub edge: String,
    /// SUMO lane position of its centre on the right lane.
    pub lane_pos: f64,
    /// Its centre in the plane (right-lane centre).
    pub position: Point,
    /// Design-line station of its centre.
    pub station: f64,
}

/// The course laid out: segments, nodes, edges and tires.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Segments in the plane.
    pub segments: Vec<PlacedSegment>,
    /// Node positions.
    pub nodes: Vec<Point>,
    /// Edges in driving order.
    pub edges: Vec<EdgeSpec>,
    /// Tires in driving order.
    pub tires: Vec<PlacedTire>,
}

impl CourseDesign {
    /// The night course of the paper: 4.8 km, eight curves of 120 m to 380 m
    /// radius joined by straights, two 3 m lanes, four tires each 35 m to 70 m after a
    /// curve (two after left bends, two after right bends).
    pub fn night_course() -> Self {
        use Segment::{Curve as C, Straight as S};
        let segments = vec![
            S { length: 250.0 },
            C {
                radius: 300.0,
                degrees: 60.0,
            },
            S { length: 200.0 },
            C {
                radius: 200.0,
                degrees: -100.0,
            },
            S { length: 300.0 },
            C {
                radius: 150.0,
                degrees: 90.0,
            },
            S { length: 250.0 },
            C {
                radius: 350.0,
                degrees: -50.0,
            },
            S { length: 300.0 },
            C {
                radius: 250.0,
                degrees: 80.0,
            },
            S { length: 200.0 },
            C {
                radius: 120.0,
                degrees: -90.0,
            },
            S { length: 300.0 },
            C {
                radius: 200.0,
                degrees: 70.0,
            },
            S { length: 250.0 },
            C {
                radius: 380.0,
                degrees: -40.0,
            },
            // Closes the total at 4800 m of design line (see `tests::length_is_4800`).
            S { length: 0.0 },
        ];
        let mut d = Self {
            segments,
            start: [0.0, 0.0],
            start_heading: 0.0,
            lanes: 2,
            lane_width: 3.0,
            speed_limit: 25.0,
            max_edge_length: 300.0,
            // More junctions cost SUMO's built-in drivers (their look-ahead runs over
            // consecutive lanes): 100 m keeps an SL2015 vehicle's cost within 3 %.
            max_curve_edge_length: 100.0,
            // 2 cm: under 1 % of the 3 m lane, of the order of the 1 cm to which the plain
            // XML rounds coordinates; chords of at most 4.4 m (R = 120 m) to 7.8 m (R = 380 m).
            max_chord_error: 0.02,
            tires: vec![
                TireSpec {
                    after_segment: 1,
                    gap: 45.0,
                },
                TireSpec {
                    after_segment: 5,
                    gap: 60.0,
                },
                TireSpec {
                    after_segment: 11,
                    gap: 35.0,
                },
                TireSpec {
                    after_segment: 15,
                    gap: 70.0,
                },
            ],
            tire_diameter: 0.3,
        };
        let used: f64 = d.segments.iter().map(Segment::length).sum();
        let last = d.segments.len() - 1;
        d.segments[last] = S {
            length: round2(4800.0 - used),
        };
        d
    }

    /// The longest arc of a curve of this radius whose chord stays within
    /// [`max_chord_error`](Self::max_chord_error) of it.
    pub fn longest_arc(&self, radius: f64) -> f64 {
        2.0 * radius * (1.0 - self.max_chord_error / radius).acos()
    }

    /// Total design-line length.
    pub fn length(&self) -> f64 {
        self.segments.iter().map(Segment::length).sum()
    }

    /// Places segments, cuts edges and locates the tires.
    pub fn layout(&self) -> Layout {
        let mut segments = Vec::with_capacity(self.segments.len());
        let (mut p, mut h, mut s) = (self.start, self.start_heading, 0.0);
        for seg in &self.segments {
            let placed = PlacedSegment {
                segment: *seg,
                start_station: s,
                start: p,
                start_heading: h,
            };
            (p, h) = placed.pose_at(seg.length());
            s += seg.length();
            segments.push(placed);
        }

        let mut nodes = vec![self.start];
        let mut edges = Vec::new();
        for placed in &segments {
            let len = placed.segment.length();
            if len <= 0.0 {
                continue;
            }
            let longest = match placed.segment {
                Segment::Straight { .. } => self.max_edge_length,
                Segment::Curve { .. } => self.max_curve_edge_length,
            };
            let pieces = (len / longest).ceil().max(1.0) as usize;
            let piece = len / pieces as f64;
            for k in 0..pieces {
                let (a, b) = (k as f64 * piece, (k + 1) as f64 * piece);
                let mut shape = vec![placed.pose_at(a).0];
                if let Segment::Curve { radius, .. } = placed.segment {
                    let n = (piece / self.longest_arc(radius)).ceil() as usize;
                    for i in 1..n {
                        shape.push(placed.pose_at(a + piece * i as f64 / n as f64).0);
                    }
                }
                shape.push(placed.pose_at(b).0);
                let from = nodes.len() - 1;
                nodes.push(*shape.last().expect("two points"));
                edges.push(EdgeSpec {
                    id: format!("e{:02}", edges.len()),
                    from,
                    to: from + 1,
                    shape,
                    start_station: placed.start_station + a,
                    length: piece,
                });
            }
        }

        let right = -(self.lanes as f64 - 1.0) * self.lane_width / 2.0;
        let tires = self
            .tires
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let station = segments[t.after_segment].end_station() + t.gap;
                let edge = edges
                    .iter()
                    .find(|e| station >= e.start_station && station < e.start_station + e.length)
                    .expect("tire station lies on the course");
                let seg = segments
                    .iter()
                    .find(|sg| station >= sg.start_station && station < sg.end_station())
                    .expect("tire station lies on a segment");
                let (c, heading) = seg.pose_at(station - seg.start_station);
                PlacedTire {
                    id: format!("tire{i}"),
                    edge: edge.id.clone(),
                    lane_pos: station - edge.start_station,
                    position: [c[0] - right * heading.sin(), c[1] + right * heading.cos()],
                    station,
                }
            })
            .collect();
        Layout {
            segments,
            nodes,
            edges,
            tires,
        }
    }
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn length_is_4800() {
        let d = CourseDesign::night_course();
        assert!((d.length() - 4800.0).abs() < 0.01, "{}", d.length());
    }

    #[test]
    fn curves_straights_and_radii_meet_the_brief() {
        let d = CourseDesign::night_course();
        let curves: Vec<_> = d
            .segments
            .iter()
            .filter_map(|s| match s {
                Segment::Curve { radius, .. } => Some(*radius),
                _ => None,
            })
            .collect();
        assert!(curves.len() >= 6);
        // Right-lane radii are 1.5 m either side of these.
        assert!(
            curves.iter().all(|r| (101.5..=398.5).contains(r)),
            "{curves:?}"
        );
        for pair in d.segments.windows(2) {
            let curve = |s: &Segment| matches!(s, Segment::Curve { .. });
            assert!(
                !(curve(&pair[0]) && curve(&pair[1])),
                "two curves meet without a straight"
            );
        }
    }

    #[test]
    fn tires_stand_on_a_straight_30_to_80_m_after_their_curve() {
        let d = CourseDesign::night_course();
        let lay = d.layout();
        for (spec, tire) in d.tires.iter().zip(&lay.tires) {
            assert!((30.0..=80.0).contains(&spec.gap));
            assert!(matches!(
                d.segments[spec.after_segment],
                Segment::Curve { .. }
            ));
            match d.segments[spec.after_segment + 1] {
                Segment::Straight { length } => assert!(length >= spec.gap + 10.0),
                _ => panic!("a tire must follow its curve on a straight"),
            }
            assert!(tire.lane_pos > 1.0);
        }
    }

    #[test]
    fn edges_are_short_and_chained() {
        let lay = CourseDesign::night_course().layout();
        for w in lay.edges.windows(2) {
            assert_eq!(w[0].to, w[1].from);
            let (a, b) = (*w[0].shape.last().unwrap(), w[1].shape[0]);
            assert!(crate::geometry::dist(a, b) < 1e-9);
        }
        assert!(lay.edges.iter().all(|e| e.length <= 300.0 + 1e-9));
        let total: f64 = lay.edges.iter().map(|e| e.length).sum();
        assert!((total - 4800.0).abs() < 0.01);
    }

    /// Centre of a curve starting at `p0` with heading `h0`.
    fn circle_centre(p0: Point, h0: f64, radius: f64, degrees: f64) -> Point {
        let sign = degrees.signum();
        [
            p0[0] - sign * radius * h0.sin(),
            p0[1] + sign * radius * h0.cos(),
        ]
    }

    /// The segment an edge was cut from.
    fn segment_of<'a>(lay: &'a Layout, e: &EdgeSpec) -> &'a PlacedSegment {
        lay.segments
            .iter()
            .find(|s| (s.start_station..s.end_station()).contains(&(e.start_station + 1e-6)))
            .expect("every edge lies on a segment")
    }

    #[test]
    fn edges_keep_their_length_limits_and_straights_have_two_points() {
        let d = CourseDesign::night_course();
        let lay = d.layout();
        for e in &lay.edges {
            match segment_of(&lay, e).segment {
                Segment::Curve { .. } => {
                    assert!(e.length <= d.max_curve_edge_length + 1e-9, "{}", e.id)
                }
                Segment::Straight { .. } => {
                    assert!(e.length <= d.max_edge_length + 1e-9, "{}", e.id);
                    assert_eq!(e.shape.len(), 2, "{}", e.id);
                }
            }
        }
    }

    #[test]
    fn curve_chords_stay_within_the_chord_error_and_no_more_points_are_used() {
        let d = CourseDesign::night_course();
        let lay = d.layout();
        let mut curved = 0;
        for e in &lay.edges {
            let seg = segment_of(&lay, e);
            let Segment::Curve { radius, degrees } = seg.segment else {
                continue;
            };
            curved += 1;
            let c = circle_centre(seg.start, seg.start_heading, radius, degrees);
            for w in e.shape.windows(2) {
                let mid = [(w[0][0] + w[1][0]) / 2.0, (w[0][1] + w[1][1]) / 2.0];
                let sagitta = radius - crate::geometry::dist(mid, c);
                assert!(
                    (0.0..=d.max_chord_error + 1e-9).contains(&sagitta),
                    "{}: a chord {sagitta} m off its curve",
                    e.id
                );
            }
            // One chord fewer would be too long for the tolerance.
            let chords = e.shape.len() - 1;
            assert!(
                e.length / (chords - 1) as f64 > d.longest_arc(radius),
                "{}",
                e.id
            );
        }
        assert!(curved > 8, "{curved} curved edges");
    }

    #[test]
    fn curve_shape_points_lie_on_the_circle() {
        let d = CourseDesign::night_course();
        let lay = d.layout();
        let seg = lay.segments[3];
        let (p0, h0) = (seg.start, seg.start_heading);
        let Segment::Curve { radius, degrees } = seg.segment else {
            panic!()
        };
        let c = circle_centre(p0, h0, radius, degrees);
        for k in 0..=10 {
            let (p, _) = seg.pose_at(seg.segment.length() * k as f64 / 10.0);
            assert!((crate::geometry::dist(p, c) - radius).abs() < 1e-9);
        }
    }
}
