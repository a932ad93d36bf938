//! Recorded human vehicles as the model's data: a course per lane, a driving log, road users.
//!
//! A CommonRoad vehicle ([`crate::commonroad::Obstacle`] with `dynamic`) becomes the same triple
//! every other fit consumes: log rows (its states: centre, math heading unwrapped across
//! states, speed, `t = step * dt`), the course it drives, and every other obstacle of the
//! scenario as a road user ([`road_users`]).
//!
//! ## The lane at each state
//! Each state is given the lanelet it occupies ([`occupied_lanelets`]): among the lanelets
//! whose polygon holds the vehicle's centre and whose centre line runs within 90 degrees of
//! its heading, the lanelet of the previous state if it is one of them, else one reached
//! from it through successors (up to 3), else the one whose direction is closest to the
//! heading. A centre outside every such polygon (a vehicle on the edge of the mapped road)
//! takes the nearest such centre line.
//!
//! Where the data name each state's lane (NGSIM's `Lane_ID`,
//! [`crate::commonroad::Obstacle::lane_hint`]) that lane is taken instead.
//!
//! ## Lane changes: one reference lane per segment
//! A lane change is real behaviour, so the track is **segmented at lane changes**
//! ([`HumanVehicle::segments`]): consecutive states stay in one segment while their lanelets
//! follow each other through successor/predecessor links; a step onto a lanelet that is not
//! so linked (an adjacent lane) starts a new segment. Each segment has its own course: the
//! centre lines of the lanelets it visits, chained through successors (a skipped lanelet is
//! filled in), extended back through predecessors by up to [`BACK_M`] and forward through
//! successors by up to [`AHEAD_M`] so that previews and predictions stay on a centre line.
//! The controls are derived from the whole track (a lane change's own steps are samples);
//! each sample is scored against the course of the segment its state lies in. So the
//! lateral term pulls a lane-changing driver toward the lane it is in, and the change itself
//! is a sequence of unlikely samples, as it is for a driver the model describes.
//!
//! ## Target speed
//! CommonRoad gives speed limits on some maps (Lankershim: 13.4 m/s) and none on others
//! (US-101). [`TargetSpeed::Rule`] takes the speed limit of the lanelet where the segment
//! starts, else the vehicle's speed in its **first** recorded state (known when a prediction
//! starts; the free-flow wish of a driver in dense traffic is not observable). A fixed value
//! can be given instead.

use riskfield_model::course::CourseFile;
use riskfield_model::{Body, LogRow, State, Track, Traffic};

use crate::commonroad::{polyline_length, Lanelet, Obstacle, Scenario};
use crate::error::{Result, ScenarioError};

/// How far a segment's course reaches back before its first lanelet (m).
pub const BACK_M: f64 = 60.0;
/// How far a segment's course reaches ahead past its last lanelet (m).
pub const AHEAD_M: f64 = 200.0;

/// The rule for a course's target speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetSpeed {
    /// The speed limit where given, else the vehicle's first speed (module docs).
    Rule,
    /// This speed (m/s).
    Fixed(f64),
}

/// One lane segment of a vehicle's track.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneSegment {
    /// Rows (states) `first..end` of the track lie in it.
    pub rows: std::ops::Range<usize>,
    /// The lanelets its states occupy, in order, without repeats.
    pub lanelets: Vec<i64>,
    /// The lanelets of its course, in driving order.
    pub course_lanelets: Vec<i64>,
    /// Its course.
    pub course: CourseFile,
    /// Where the target speed came from: `"speed limit"`, `"first speed"` or `"fixed"`.
    pub target_speed_source: &'static str,
}

/// A recorded vehicle as model data.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanVehicle {
    /// Its id.
    pub id: String,
    /// Its rectangle (m).
    pub length: f64,
    /// Its rectangle (m).
    pub width: f64,
    /// Its states as log rows (no controls).
    pub rows: Vec<LogRow>,
    /// The lanelet each state occupies.
    pub lanes: Vec<i64>,
    /// Its lane segments (one more than its lane changes).
    pub segments: Vec<LaneSegment>,
}

impl HumanVehicle {
    /// Number of lane changes.
    pub fn lane_changes(&self) -> usize {
        self.segments.len() - 1
    }

    /// The segment holding row `i`.
    pub fn segment_of(&self, i: usize) -> usize {
        self.segments
            .iter()
            .position(|s| s.rows.contains(&i))
            .unwrap_or(self.segments.len() - 1)
    }
}

fn unit(a: [f64; 2], b: [f64; 2]) -> Option<(f64, f64)> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l = dx.hypot(dy);
    (l > 0.0).then(|| (dx / l, dy / l))
}

/// Distance from `(x, y)` to the polyline `p` and the polyline's unit direction there.
fn nearest_on(p: &[[f64; 2]], x: f64, y: f64) -> (f64, (f64, f64)) {
    let mut best = (f64::INFINITY, (1.0, 0.0));
    for w in p.windows(2) {
        let Some(d) = unit(w[0], w[1]) else { continue };
        let l = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let s = ((x - w[0][0]) * d.0 + (y - w[0][1]) * d.1).clamp(0.0, l);
        let (px, py) = (w[0][0] + s * d.0, w[0][1] + s * d.1);
        let dist = (x - px).hypot(y - py);
        if dist < best.0 {
            best = (dist, d);
        }
    }
    best
}

fn reaches(scn: &Scenario, from: i64, to: i64, hops: usize) -> Option<Vec<i64>> {
    // Breadth-first through successors; the path excludes `from`, includes `to`.
    let mut frontier = vec![(from, Vec::new())];
    for _ in 0..hops {
        let mut next = Vec::new();
        for (id, path) in frontier {
            let Some(l) = scn.lanelet(id) else { continue };
            for &s in &l.successors {
                let mut p: Vec<i64> = path.clone();
                p.push(s);
                if s == to {
                    return Some(p);
                }
                next.push((s, p));
            }
        }
        frontier = next;
    }
    None
}

/// The lanelet each state of `states` occupies (see the module docs).
pub fn occupied_lanelets(scn: &Scenario, states: &[(f64, f64, f64)]) -> Vec<i64> {
    let mut out: Vec<i64> = Vec::with_capacity(states.len());
    for &(x, y, psi) in states {
        let (hx, hy) = (psi.cos(), psi.sin());
        // (lanelet, inside, distance to centre line, cos of the heading difference)
        let cands: Vec<(&Lanelet, bool, f64, f64)> = scn
            .lanelets
            .iter()
            .map(|l| {
                let (d, dir) = nearest_on(&l.center, x, y);
                (l, l.contains(x, y), d, dir.0 * hx + dir.1 * hy)
            })
            .filter(|c| c.3 > 0.0)
            .collect();
        let inside: Vec<&(&Lanelet, bool, f64, f64)> = cands.iter().filter(|c| c.1).collect();
        let prev = out.last().copied();
        let pick = if inside.is_empty() {
            cands
                .iter()
                .min_by(|a, b| a.2.total_cmp(&b.2))
                .map(|c| c.0.id)
        } else if let Some(p) = prev.filter(|p| inside.iter().any(|c| c.0.id == *p)) {
            Some(p)
        } else if let Some(c) =
            prev.and_then(|p| inside.iter().find(|c| reaches(scn, p, c.0.id, 3).is_some()))
        {
            Some(c.0.id)
        } else {
            inside
                .iter()
                .max_by(|a, b| a.3.total_cmp(&b.3).then(b.2.total_cmp(&a.2)))
                .map(|c| c.0.id)
        };
        // No lanelet runs the vehicle's way at all: keep the previous one (or the nearest).
        let id = pick.or(prev).unwrap_or_else(|| {
            scn.lanelets
                .iter()
                .min_by(|a, b| {
                    nearest_on(&a.center, x, y)
                        .0
                        .total_cmp(&nearest_on(&b.center, x, y).0)
                })
                .map_or(0, |l| l.id)
        });
        out.push(id);
    }
    out
}

fn linked(scn: &Scenario, a: i64, b: i64) -> bool {
    a == b || reaches(scn, a, b, 3).is_some() || reaches(scn, b, a, 3).is_some()
}

/// The centre line of `ids` chained (joint points not repeated).
fn chain(scn: &Scenario, ids: &[i64]) -> (Vec<[f64; 2]>, f64) {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    let mut width = 0.0;
    let mut n = 0usize;
    // Ids come from the scenario's own links (the reader checks that each names a lanelet);
    // one that does not (a scenario built by hand) is passed over.
    for l in ids.iter().filter_map(|id| scn.lanelet(*id)) {
        n += 1;
        width += l.width;
        for p in &l.center {
            if pts
                .last()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-6)
            {
                pts.push(*p);
            }
        }
    }
    (pts, width / n.max(1) as f64)
}

/// The course lanelets of a segment visiting `visited` (see the module docs).
fn course_lanelets(scn: &Scenario, visited: &[i64]) -> Vec<i64> {
    let mut ids = vec![visited[0]];
    for w in visited.windows(2) {
        match reaches(scn, w[0], w[1], 3) {
            Some(p) => ids.extend(p),
            // Reached backwards (a vehicle placed on a predecessor again): keep the order seen.
            None => {
                if !ids.contains(&w[1]) {
                    ids.push(w[1]);
                }
            }
        }
    }
    let len = |id: i64| scn.lanelet(id).map_or(0.0, Lanelet::length);
    let mut back = 0.0;
    while back < BACK_M {
        let Some(p) = scn
            .lanelet(ids[0])
            .and_then(|l| l.predecessors.first().copied())
        else {
            break;
        };
        if ids.contains(&p) {
            break;
        }
        back += len(p);
        ids.insert(0, p);
    }
    let mut ahead = 0.0;
    while ahead < AHEAD_M {
        let last = *ids.last().expect("not empty");
        let Some(s) = scn
            .lanelet(last)
            .and_then(|l| l.successors.first().copied())
        else {
            break;
        };
        if ids.contains(&s) {
            break;
        }
        ahead += len(s);
        ids.push(s);
    }
    ids
}

/// The vehicle `id` of `scn` as model data (see the module docs).
pub fn vehicle(scn: &Scenario, id: &str, target: TargetSpeed) -> Result<HumanVehicle> {
    let ob = scn.obstacle(id).filter(|o| o.dynamic).ok_or_else(|| {
        let ids: Vec<&str> = scn.vehicles().map(|o| o.id.as_str()).take(12).collect();
        ScenarioError::File {
            path: scn.path.clone(),
            message: format!(
                "no dynamic obstacle (vehicle) with id {id:?}; vehicles include {}",
                ids.join(", ")
            ),
        }
    })?;
    if scn.lanelets.is_empty() {
        return Err(ScenarioError::File {
            path: scn.path.clone(),
            message: "the scenario has no lanelets: no course to drive".into(),
        });
    }
    let rows = rows_of(ob, scn.dt);
    let lanes = if ob.lane_hint.len() == rows.len()
        && ob.lane_hint.iter().all(|l| scn.lanelet(*l).is_some())
    {
        ob.lane_hint.clone()
    } else {
        occupied_lanelets(
            scn,
            &rows
                .iter()
                .map(|r| (r.state.x, r.state.y, r.state.psi))
                .collect::<Vec<_>>(),
        )
    };
    let mut bounds = vec![0usize];
    for i in 1..lanes.len() {
        if !linked(scn, lanes[i - 1], lanes[i]) {
            bounds.push(i);
        }
    }
    bounds.push(lanes.len());
    let first_speed = rows[0].state.v;
    let mut segments = Vec::new();
    for w in bounds.windows(2) {
        let mut visited: Vec<i64> = Vec::new();
        for &l in &lanes[w[0]..w[1]] {
            if visited.last() != Some(&l) {
                visited.push(l);
            }
        }
        let ids = course_lanelets(scn, &visited);
        let (centerline, lane_width) = chain(scn, &ids);
        let limit = scn.lanelet(visited[0]).and_then(|l| l.speed_limit);
        let (target_speed, source) = match (target, limit) {
            (TargetSpeed::Fixed(v), _) => (v, "fixed"),
            (TargetSpeed::Rule, Some(v)) => (v, "speed limit"),
            (TargetSpeed::Rule, None) => (first_speed, "first speed"),
        };
        let mut course = CourseFile::new(centerline, Vec::new());
        course.target_speed = target_speed;
        course.lane_width = lane_width;
        if let Err(e) = riskfield_model::Course::new(course.clone()) {
            return Err(ScenarioError::File {
                path: scn.path.clone(),
                message: format!(
                    "vehicle {id}, lane segment {} (states {}..{}, lanelets {ids:?}): {e}",
                    segments.len(),
                    w[0],
                    w[1]
                ),
            });
        }
        segments.push(LaneSegment {
            rows: w[0]..w[1],
            lanelets: visited,
            course_lanelets: ids,
            course,
            target_speed_source: source,
        });
    }
    Ok(HumanVehicle {
        id: id.to_string(),
        length: ob.length,
        width: ob.width,
        rows,
        lanes,
        segments,
    })
}

/// The log rows of obstacle `ob` (centre, heading unwrapped, `t = step * dt`).
pub fn rows_of(ob: &Obstacle, dt: f64) -> Vec<LogRow> {
    let mut prev: Option<f64> = None;
    ob.states
        .iter()
        .map(|s| {
            let psi = match prev {
                None => s.psi,
                Some(p) => {
                    let d = (s.psi - p).rem_euclid(2.0 * std::f64::consts::PI);
                    p + if d > std::f64::consts::PI {
                        d - 2.0 * std::f64::consts::PI
                    } else {
                        d
                    }
                }
            };
            prev = Some(psi);
            LogRow {
                t: s.step as f64 * dt,
                state: State::new(s.x, s.y, s.v, psi),
                control: None,
            }
        })
        .collect()
}

/// Every obstacle of `scn` but `skip` as road users: a dynamic one over its recorded states,
/// a static one standing still over the whole scenario.
pub fn road_users(scn: &Scenario, skip: Option<&str>) -> Result<Traffic> {
    let steps = scn
        .obstacles
        .iter()
        .flat_map(|o| o.states.iter().map(|s| s.step));
    let (lo, hi) = steps.fold((i64::MAX, i64::MIN), |a, s| (a.0.min(s), a.1.max(s)));
    let mut tracks = Vec::new();
    for o in &scn.obstacles {
        if skip == Some(o.id.as_str()) {
            continue;
        }
        let body = |s: &crate::commonroad::ObstacleState| {
            Body::new(s.x, s.y, s.psi, s.v, o.length, o.width)
        };
        let tr = if o.dynamic {
            Track {
                id: o.id.clone(),
                t: o.states.iter().map(|s| s.step as f64 * scn.dt).collect(),
                bodies: o.states.iter().map(body).collect(),
            }
        } else {
            let b = body(&o.states[0]);
            let times: Vec<f64> = if hi > lo {
                vec![lo as f64 * scn.dt, hi as f64 * scn.dt]
            } else {
                vec![lo as f64 * scn.dt]
            };
            Track {
                id: o.id.clone(),
                bodies: vec![b; times.len()],
                t: times,
            }
        };
        tracks.push(tr);
    }
    Traffic::from_tracks(tracks).map_err(|e| ScenarioError::File {
        path: scn.path.clone(),
        message: format!("road users: {e}"),
    })
}

/// Length of a course's centre line (m).
pub fn course_length(c: &CourseFile) -> f64 {
    polyline_length(&c.centerline)
}
