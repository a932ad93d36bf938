//! CommonRoad scenarios (XML, versions 2018b and 2020a): lanelets and recorded vehicles.
//!
//! A CommonRoad file (<https://commonroad.in.tum.de>, the format of TU Munich's
//! `commonroad-io`) is a `<commonRoad timeStepSize="0.1" commonRoadVersion="...">` root
//! holding
//!
//! - `<lanelet id>` elements: a `<leftBound>` and a `<rightBound>` polyline of
//!   `<point><x/><y/></point>` (m), `<predecessor ref>` / `<successor ref>` links,
//!   `<adjacentLeft ref drivingDir>` / `<adjacentRight ...>`, and a speed limit: 2018b writes
//!   `<speedLimit>` (m/s) in the lanelet, 2020a a `<trafficSignRef ref>` to a `<trafficSign>`
//!   whose `<trafficSignElement>` has a speed-limit `<trafficSignID>` (`274` in Germany,
//!   `R2-1` in the USA, or `MAX_SPEED`) and the limit as its first `<additionalValue>` (m/s,
//!   as commonroad-io stores it);
//! - obstacles: 2018b writes `<obstacle id>` with `<role>dynamic|static</role>`, 2020a
//!   `<dynamicObstacle id>` / `<staticObstacle id>`; each has a `<type>`, a `<shape>`
//!   (`<rectangle><length/><width/>` or `<circle><radius/>`), an `<initialState>` and, when
//!   dynamic, a `<trajectory>` of `<state>`s. A state has `<position><point>` (the
//!   **centre** of the shape), `<orientation><exact>` (math heading, rad), `<velocity><exact>`
//!   (m/s) and `<time><exact>` (an integer step of `timeStepSize`).
//!
//! Everything else (planning problems, location, tags, line markings, intersections, traffic
//! lights) is read past. [`read`] streams the file with quick-xml; every fault (malformed
//! XML, a missing or non-numeric value, a bound with fewer than two points, a state without a
//! position, a repeated time step, a negative speed) is a [`ScenarioError::At`] naming the
//! file, the line and the column of the element at fault.
//!
//! ## Centre lines
//! A lanelet's centre line is the midpoint of its bounds: point by point when both bounds
//! have the same number of points (what commonroad-io computes), else both bounds resampled
//! at the same arc-length fractions (as many as the longer bound has points, and at least one
//! per metre up to [`MAX_RESAMPLE`]) and paired. Its width is the mean distance between
//! paired bound points.
//!
//! ## Uncertainty sets
//! Some scenes (`DEU_A9-3_1_T-1`, recorded by BMW) give states as sets instead of exact values:
//! the position as a `<rectangle>` or `<circle>` with a `<center>`, orientation, velocity
//! and time as `<intervalStart>`/`<intervalEnd>`. The reader takes each set's **centre**:
//! the rectangle's or circle's centre, the interval's midpoint (a time interval must be one
//! step, start = end). A position given only as a polygon is refused.
//!
//! ## Limits (hostile input)
//! The reader streams the file: it never holds it whole, and refuses a NUL byte or a text or
//! tag longer than [`MAX_TOKEN`] bytes. `timeStepSize` must lie in [`MIN_DT`]..[`MAX_DT`] s,
//! every coordinate within [`MAX_COORDINATE`] m of the origin, speeds and speed limits at
//! most [`MAX_SPEED`] m/s; every predecessor, successor and adjacent reference must name a
//! lanelet of the file; all centre lines together hold at most [`MAX_CENTER_POINTS`] points.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

use crate::error::{Result, ScenarioError};
use crate::guard::Guarded;

/// The longest text or tag the reader takes (bytes).
pub const MAX_TOKEN: u64 = 4 << 20;
/// The shortest `timeStepSize` taken (s): finer steps make predictions of a few seconds
/// millions of steps long.
pub const MIN_DT: f64 = 0.01;
/// The longest `timeStepSize` taken (s).
pub const MAX_DT: f64 = 10.0;
/// The farthest a coordinate may lie from the origin (m), as for a course file.
pub const MAX_COORDINATE: f64 = riskfield_model::course::MAX_COORDINATE;
/// The highest speed or speed limit taken (m/s).
pub const MAX_SPEED: f64 = 1000.0;
/// At most this many points per bound when unequal bounds are resampled (module docs).
pub const MAX_RESAMPLE: usize = 10_000;
/// At most this many centre-line points over all lanelets of a file.
pub const MAX_CENTER_POINTS: usize = 5_000_000;

/// `s` cut to at most 40 characters for a message.
fn clip(s: &str) -> String {
    let t = s.trim();
    match t.char_indices().nth(40) {
        Some((i, _)) => format!("{}...", &t[..i]),
        None => t.to_string(),
    }
}

/// One lanelet.
#[derive(Debug, Clone, PartialEq)]
pub struct Lanelet {
    /// Its id.
    pub id: i64,
    /// Left bound (m), in driving direction.
    pub left: Vec<[f64; 2]>,
    /// Right bound (m).
    pub right: Vec<[f64; 2]>,
    /// Centre line (see the module docs).
    pub center: Vec<[f64; 2]>,
    /// Mean width (m).
    pub width: f64,
    /// Lanelets that lead into this one.
    pub predecessors: Vec<i64>,
    /// Lanelets this one leads into.
    pub successors: Vec<i64>,
    /// Adjacent lanelet on the left and whether it runs the same way.
    pub adjacent_left: Option<(i64, bool)>,
    /// Adjacent lanelet on the right and whether it runs the same way.
    pub adjacent_right: Option<(i64, bool)>,
    /// Speed limit (m/s), when the file gives one.
    pub speed_limit: Option<f64>,
    /// 2020a: the traffic signs it refers to.
    sign_refs: Vec<i64>,
}

impl Lanelet {
    /// A lanelet without speed limit or signs, from its bounds, centre line, width and
    /// same-direction neighbours.
    pub fn new(
        id: i64,
        left: Vec<[f64; 2]>,
        right: Vec<[f64; 2]>,
        center: Vec<[f64; 2]>,
        width: f64,
        adjacent_left: Option<i64>,
        adjacent_right: Option<i64>,
    ) -> Self {
        Lanelet {
            id,
            left,
            right,
            center,
            width,
            predecessors: Vec::new(),
            successors: Vec::new(),
            adjacent_left: adjacent_left.map(|l| (l, true)),
            adjacent_right: adjacent_right.map(|r| (r, true)),
            speed_limit: None,
            sign_refs: Vec::new(),
        }
    }

    /// Whether point `(x, y)` lies inside the lanelet's polygon (left bound, then the right
    /// bound reversed).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let poly: Vec<[f64; 2]> = self
            .left
            .iter()
            .copied()
            .chain(self.right.iter().rev().copied())
            .collect();
        let mut inside = false;
        let n = poly.len();
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (poly[i], poly[j]);
            if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
                inside = !inside;
            }
            j = i;
        }
        inside
    }

    /// Length of the centre line (m).
    pub fn length(&self) -> f64 {
        polyline_length(&self.center)
    }
}

/// One recorded state of an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleState {
    /// Time step (integer multiple of the scenario's `dt`).
    pub step: i64,
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Math heading (rad).
    pub psi: f64,
    /// Speed (m/s, not negative).
    pub v: f64,
}

/// An obstacle: a dynamic one (a recorded vehicle) has its initial state and trajectory in
/// `states`, a static one its initial state only.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Its id.
    pub id: String,
    /// `<type>` (`car`, `truck`, `parkedVehicle`, ...).
    pub kind: String,
    /// Whether it is dynamic.
    pub dynamic: bool,
    /// Length of its rectangle (m); a circle's diameter.
    pub length: f64,
    /// Width of its rectangle (m); a circle's diameter.
    pub width: f64,
    /// States in time order (no step twice).
    pub states: Vec<ObstacleState>,
    /// The lanelet of each state when the data say it (NGSIM's `Lane_ID`); empty for
    /// CommonRoad, whose lanes are found from the geometry.
    pub lane_hint: Vec<i64>,
}

/// A CommonRoad scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The file it was read from.
    pub path: PathBuf,
    /// `commonRoadVersion`.
    pub version: String,
    /// `benchmarkID`.
    pub benchmark_id: String,
    /// `timeStepSize` (s).
    pub dt: f64,
    /// Lanelets in file order.
    pub lanelets: Vec<Lanelet>,
    /// Dynamic and static obstacles in file order.
    pub obstacles: Vec<Obstacle>,
}

impl Scenario {
    /// The lanelet with id `id`.
    pub fn lanelet(&self, id: i64) -> Option<&Lanelet> {
        self.lanelets.iter().find(|l| l.id == id)
    }

    /// The obstacle with id `id`.
    pub fn obstacle(&self, id: &str) -> Option<&Obstacle> {
        self.obstacles.iter().find(|o| o.id == id)
    }

    /// The dynamic obstacles (the recorded vehicles).
    pub fn vehicles(&self) -> impl Iterator<Item = &Obstacle> {
        self.obstacles.iter().filter(|o| o.dynamic)
    }

    /// Number of recorded vehicle states.
    pub fn vehicle_states(&self) -> usize {
        self.vehicles().map(|o| o.states.len()).sum()
    }
}

/// Length of a polyline (m).
pub fn polyline_length(p: &[[f64; 2]]) -> f64 {
    p.windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

/// `n + 1` points at equal arc-length fractions `0, 1/n, ..., 1` of `p`.
fn resample(p: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let total = polyline_length(p);
    let mut out = Vec::with_capacity(n + 1);
    let (mut seg, mut acc) = (0usize, 0.0);
    for k in 0..=n {
        let target = total * k as f64 / n as f64;
        loop {
            let l = (p[seg + 1][0] - p[seg][0]).hypot(p[seg + 1][1] - p[seg][1]);
            if acc + l >= target || seg + 2 == p.len() {
                let f = if l > 0.0 {
                    ((target - acc) / l).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                out.push([
                    p[seg][0] + f * (p[seg + 1][0] - p[seg][0]),
                    p[seg][1] + f * (p[seg + 1][1] - p[seg][1]),
                ]);
                break;
            }
            acc += l;
            seg += 1;
        }
    }
    out
}

/// How many points the centre line of bounds `left`, `right` has before repeats are
/// dropped (see the module docs).
pub fn center_points(left: &[[f64; 2]], right: &[[f64; 2]]) -> usize {
    if left.len() == right.len() {
        left.len()
    } else {
        let longest = polyline_length(left).max(polyline_length(right));
        let per_metre = if longest.is_finite() {
            (longest.ceil() as usize).min(MAX_RESAMPLE)
        } else {
            MAX_RESAMPLE
        };
        (left.len().max(right.len()) - 1).max(per_metre).max(1) + 1
    }
}

/// The centre line and mean width of bounds `left`, `right` (see the module docs).
pub fn center_line(left: &[[f64; 2]], right: &[[f64; 2]]) -> (Vec<[f64; 2]>, f64) {
    let (l, r) = if left.len() == right.len() {
        (left.to_vec(), right.to_vec())
    } else {
        let n = center_points(left, right) - 1;
        (resample(left, n), resample(right, n))
    };
    let mut center: Vec<[f64; 2]> = Vec::with_capacity(l.len());
    let mut width = 0.0;
    for (a, b) in l.iter().zip(&r) {
        let m = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
        width += (a[0] - b[0]).hypot(a[1] - b[1]);
        // Repeated points make zero-length segments: drop them.
        if center.last() != Some(&m) {
            center.push(m);
        }
    }
    (center, width / l.len() as f64)
}

/// 1-based line and column of byte `pos` of `text`.
pub fn line_column(text: &[u8], pos: usize) -> (usize, usize) {
    let end = pos.min(text.len());
    let line = text[..end].iter().filter(|&&b| b == b'\n').count() + 1;
    let start = text[..end]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    (line, end - start + 1)
}

/// Reads the CommonRoad file at `path`, streaming (see [`parse_reader`]).
pub fn read(path: &Path) -> Result<Scenario> {
    let file = std::fs::File::open(path).map_err(|e| ScenarioError::io(path, e))?;
    if file.metadata().map(|m| m.is_dir()).unwrap_or(false) {
        return Err(ScenarioError::File {
            path: path.into(),
            message: "is a folder, not a CommonRoad file".into(),
        });
    }
    parse_reader(BufReader::with_capacity(1 << 16, file), path)
}

/// A line and column (1-based).
type Loc = (usize, usize);

#[derive(Default)]
struct LaneletBuilder {
    id: i64,
    pos: Loc,
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
    predecessors: Vec<i64>,
    successors: Vec<i64>,
    adjacent_left: Option<(i64, bool)>,
    adjacent_right: Option<(i64, bool)>,
    speed_limit: Option<f64>,
    sign_refs: Vec<i64>,
}

#[derive(Default)]
struct ObstacleBuilder {
    id: String,
    pos: Loc,
    kind: String,
    role: Option<String>,
    length: Option<f64>,
    width: Option<f64>,
    states: Vec<(ObstacleState, Loc)>,
}

#[derive(Default)]
struct StateBuilder {
    pos: Loc,
    x: Option<f64>,
    y: Option<f64>,
    psi: Option<f64>,
    v: Option<f64>,
    step: Option<f64>,
    /// `<intervalStart>`, `<intervalEnd>` of the orientation, velocity and time.
    psi_set: (Option<f64>, Option<f64>),
    v_set: (Option<f64>, Option<f64>),
    step_set: (Option<f64>, Option<f64>),
}

#[derive(Default)]
struct SignBuilder {
    id: i64,
    /// (element id, first additional value) of each element.
    elements: Vec<(String, Option<String>)>,
}

/// Parses CommonRoad `text` (named `path` in messages).
pub fn parse(text: &[u8], path: &Path) -> Result<Scenario> {
    parse_reader(text, path)
}

/// Parses CommonRoad XML from `input` (named `path` in messages) as it streams: the file is
/// never held whole; a NUL byte or a text or tag longer than [`MAX_TOKEN`] bytes ends the
/// read with a fault at its line (see `crate::guard`).
pub fn parse_reader<R: BufRead>(input: R, path: &Path) -> Result<Scenario> {
    // A run resets at `>` only (text and the tag after it stay below MAX_TOKEN together):
    // resetting at `<` as well let a file of `<<<<...` through whole.
    let guarded = Guarded::new(input, b">", MAX_TOKEN, "text or tag");
    let track = guarded.tracker();
    let loc = |off: u64| track.borrow().line_col(off);
    let at = |(line, column): Loc, message: String| ScenarioError::At {
        path: path.into(),
        line,
        column,
        message,
    };
    let mut reader = Reader::from_reader(guarded);
    let mut buf = Vec::new();
    // Open elements: local name and place of the `<`.
    let mut stack: Vec<(String, Loc)> = Vec::new();
    let mut txt = String::new();
    let (mut version, mut bench, mut dt) = (String::new(), String::new(), None::<f64>);
    let mut saw_root = false;
    let mut lanelets: Vec<LaneletBuilder> = Vec::new();
    let mut obstacles: Vec<ObstacleBuilder> = Vec::new();
    let mut signs: Vec<SignBuilder> = Vec::new();
    let mut lanelet: Option<LaneletBuilder> = None;
    let mut obstacle: Option<ObstacleBuilder> = None;
    let mut state: Option<StateBuilder> = None;
    let mut sign: Option<SignBuilder> = None;
    let mut point: (Option<f64>, Option<f64>) = (None, None);
    let mut radius: Option<f64> = None;
    loop {
        let pos = loc(reader.buffer_position());
        let ev = match reader.read_event_into(&mut buf) {
            Ok(ev) => ev,
            Err(e) => {
                let fault = track.borrow().fault().cloned();
                return Err(match fault {
                    Some((l, c, m)) => at((l, c), m),
                    None => at(loc(reader.error_position()), format!("malformed XML: {e}")),
                });
            }
        };
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let empty = matches!(ev, Event::Empty(_));
                let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
                let depth = stack.len();
                let parent = stack.last().map(|s| s.0.as_str()).unwrap_or("");
                let attr = |k: &str| get_attr(e, k).map_err(|m| at(pos, m));
                let int_attr = |k: &str| -> Result<i64> {
                    let v = attr(k)?
                        .ok_or_else(|| at(pos, format!("<{name}> has no {k} attribute")))?;
                    v.trim()
                        .parse()
                        .map_err(|_| at(pos, format!("<{name}> {k}=\"{v}\" is not an integer id")))
                };
                if depth == 0 {
                    if name != "commonRoad" {
                        return Err(at(pos, format!("not a CommonRoad file: the root element is <{name}>, not <commonRoad>")));
                    }
                    saw_root = true;
                    version = attr("commonRoadVersion")?.unwrap_or_default();
                    bench = attr("benchmarkID")?.unwrap_or_default();
                    let d = attr("timeStepSize")?.ok_or_else(|| {
                        at(pos, "<commonRoad> has no timeStepSize attribute".into())
                    })?;
                    match d.trim().parse::<f64>() {
                        Ok(v) if (MIN_DT..=MAX_DT).contains(&v) => dt = Some(v),
                        _ => return Err(at(pos, format!("<commonRoad> timeStepSize=\"{}\" is not a time step from {MIN_DT} to {MAX_DT} s", clip(&d)))),
                    }
                } else if depth == 1 {
                    match name.as_str() {
                        "lanelet" => {
                            lanelet = Some(LaneletBuilder {
                                id: int_attr("id")?,
                                pos,
                                ..Default::default()
                            })
                        }
                        "obstacle" | "dynamicObstacle" | "staticObstacle" => {
                            let id = attr("id")?
                                .ok_or_else(|| at(pos, format!("<{name}> has no id attribute")))?;
                            let role = match name.as_str() {
                                "dynamicObstacle" => Some("dynamic".to_string()),
                                "staticObstacle" => Some("static".to_string()),
                                _ => None,
                            };
                            obstacle = Some(ObstacleBuilder {
                                id,
                                pos,
                                role,
                                ..Default::default()
                            });
                        }
                        "trafficSign" => {
                            sign = Some(SignBuilder {
                                id: int_attr("id")?,
                                ..Default::default()
                            })
                        }
                        _ => {}
                    }
                } else if let Some(l) = lanelet.as_mut() {
                    let dir = || -> Result<bool> {
                        Ok(attr("drivingDir")?.is_none_or(|d| d != "opposite"))
                    };
                    match (name.as_str(), depth) {
                        ("predecessor", 2) => l.predecessors.push(int_attr("ref")?),
                        ("successor", 2) => l.successors.push(int_attr("ref")?),
                        ("adjacentLeft", 2) => l.adjacent_left = Some((int_attr("ref")?, dir()?)),
                        ("adjacentRight", 2) => l.adjacent_right = Some((int_attr("ref")?, dir()?)),
                        ("trafficSignRef", 2) => l.sign_refs.push(int_attr("ref")?),
                        ("point", _) => point = (None, None),
                        _ => {}
                    }
                } else if obstacle.is_some() {
                    match name.as_str() {
                        "initialState" if depth == 2 => {
                            state = Some(StateBuilder {
                                pos,
                                ..Default::default()
                            })
                        }
                        "state" if depth == 3 && parent == "trajectory" => {
                            state = Some(StateBuilder {
                                pos,
                                ..Default::default()
                            })
                        }
                        "point" | "center" => point = (None, None),
                        "circle" => radius = None,
                        "polygon" if parent == "shape" => {
                            return Err(at(pos, "an obstacle <shape> with a <polygon> is not supported (rectangles and circles are)".into()));
                        }
                        _ => {}
                    }
                } else if sign.is_some() && name == "trafficSignElement" {
                    sign.as_mut()
                        .expect("checked")
                        .elements
                        .push((String::new(), None));
                }
                if !empty {
                    stack.push((name, pos));
                    txt.clear();
                } else {
                    // An empty element: treat as opened and closed at once (its text is "").
                    txt.clear();
                    stack.push((name, pos));
                    close(
                        &mut stack,
                        &txt,
                        &mut Ctx {
                            at: &at,
                            lanelet: &mut lanelet,
                            obstacle: &mut obstacle,
                            state: &mut state,
                            sign: &mut sign,
                            point: &mut point,
                            radius: &mut radius,
                            lanelets: &mut lanelets,
                            obstacles: &mut obstacles,
                            signs: &mut signs,
                        },
                    )?;
                }
            }
            Event::Text(ref t) => {
                let s = t
                    .unescape()
                    .map_err(|e| at(pos, format!("malformed XML text: {e}")))?;
                txt.push_str(&s);
            }
            Event::CData(ref t) => txt.push_str(&String::from_utf8_lossy(t)),
            Event::End(_) => {
                close(
                    &mut stack,
                    &txt,
                    &mut Ctx {
                        at: &at,
                        lanelet: &mut lanelet,
                        obstacle: &mut obstacle,
                        state: &mut state,
                        sign: &mut sign,
                        point: &mut point,
                        radius: &mut radius,
                        lanelets: &mut lanelets,
                        obstacles: &mut obstacles,
                        signs: &mut signs,
                    },
                )?;
                txt.clear();
            }
            Event::Eof => {
                if let Some((name, p)) = stack.last() {
                    return Err(at(
                        loc(track.borrow().consumed()),
                        format!(
                            "file ends inside <{name}> opened at line {} (truncated?)",
                            p.0
                        ),
                    ));
                }
                break;
            }
            _ => {}
        }
        buf.clear();
    }
    if !saw_root {
        return Err(ScenarioError::File {
            path: path.into(),
            message: "not a CommonRoad file: no <commonRoad> element".into(),
        });
    }
    // 2020a speed limits through traffic signs.
    let limit_of = |id: i64| -> Option<f64> {
        let s = signs.iter().find(|s| s.id == id)?;
        s.elements.iter().find_map(|(eid, v)| {
            let eid = eid.trim();
            let is_limit = eid == "274"
                || eid.eq_ignore_ascii_case("R2-1")
                || eid.eq_ignore_ascii_case("MAX_SPEED")
                || eid.ends_with("_274");
            if is_limit {
                v.as_deref()
                    .and_then(|v| v.trim().parse::<f64>().ok())
                    .filter(|v| v.is_finite() && *v > 0.0)
            } else {
                None
            }
        })
    };
    let ids: std::collections::HashSet<i64> = lanelets.iter().map(|l| l.id).collect();
    for l in &lanelets {
        let refs = l
            .predecessors
            .iter()
            .map(|r| ("predecessor", *r))
            .chain(l.successors.iter().map(|r| ("successor", *r)));
        let adj = l
            .adjacent_left
            .map(|a| ("adjacentLeft", a.0))
            .into_iter()
            .chain(l.adjacent_right.map(|a| ("adjacentRight", a.0)));
        if let Some((what, r)) = refs.chain(adj).find(|(_, r)| !ids.contains(r)) {
            return Err(at(
                l.pos,
                format!(
                    "lanelet {}: <{what} ref=\"{r}\"> names no lanelet of the file",
                    l.id
                ),
            ));
        }
    }
    let mut out = Vec::with_capacity(lanelets.len());
    let mut points = 0usize;
    for l in lanelets {
        if out.iter().any(|o: &Lanelet| o.id == l.id) {
            return Err(at(l.pos, format!("lanelet id {} is used twice", l.id)));
        }
        points += center_points(&l.left, &l.right);
        if points > MAX_CENTER_POINTS {
            return Err(at(l.pos, format!("lanelet {}: the lanelets' centre lines up to here need more than {MAX_CENTER_POINTS} points (bounds of unequal point counts are resampled at 1 m)", l.id)));
        }
        let (center, width) = center_line(&l.left, &l.right);
        if center.len() < 2 {
            return Err(at(
                l.pos,
                format!(
                    "lanelet {}: its bounds give a centre line of fewer than 2 distinct points",
                    l.id
                ),
            ));
        }
        let speed_limit = l
            .speed_limit
            .or_else(|| l.sign_refs.iter().find_map(|&r| limit_of(r)));
        if let Some(v) = speed_limit.filter(|v| *v > MAX_SPEED) {
            return Err(at(l.pos, format!("lanelet {}: its speed limit {v:e} m/s (a traffic sign's value) is more than {MAX_SPEED} m/s", l.id)));
        }
        out.push(Lanelet {
            id: l.id,
            left: l.left,
            right: l.right,
            center,
            width,
            predecessors: l.predecessors,
            successors: l.successors,
            adjacent_left: l.adjacent_left,
            adjacent_right: l.adjacent_right,
            speed_limit,
            sign_refs: l.sign_refs,
        });
    }
    let mut obs = Vec::with_capacity(obstacles.len());
    for o in obstacles {
        if obs.iter().any(|p: &Obstacle| p.id == o.id) {
            return Err(at(o.pos, format!("obstacle id {:?} is used twice", o.id)));
        }
        let dynamic = match o.role.as_deref() {
            Some("dynamic") => true,
            Some("static") => false,
            Some(r) => {
                return Err(at(
                    o.pos,
                    format!(
                        "obstacle {:?}: <role>{r}</role> is neither dynamic nor static",
                        o.id
                    ),
                ))
            }
            None => return Err(at(o.pos, format!("obstacle {:?} has no <role>", o.id))),
        };
        let (Some(length), Some(width)) = (o.length, o.width) else {
            return Err(at(
                o.pos,
                format!(
                    "obstacle {:?} has no <shape> with a <rectangle> or <circle>",
                    o.id
                ),
            ));
        };
        let mut states = o.states;
        if states.is_empty() {
            return Err(at(
                o.pos,
                format!("obstacle {:?} has no <initialState>", o.id),
            ));
        }
        states.sort_by_key(|s| s.0.step);
        for w in states.windows(2) {
            if w[0].0.step == w[1].0.step {
                return Err(at(
                    w[1].1,
                    format!(
                        "obstacle {:?}: time step {} is given twice",
                        o.id, w[1].0.step
                    ),
                ));
            }
        }
        obs.push(Obstacle {
            id: o.id,
            kind: o.kind,
            dynamic,
            length,
            width,
            states: states.into_iter().map(|s| s.0).collect(),
            lane_hint: Vec::new(),
        });
    }
    Ok(Scenario {
        path: path.into(),
        version,
        benchmark_id: bench,
        dt: dt.expect("root checked"),
        lanelets: out,
        obstacles: obs,
    })
}

fn get_attr(e: &BytesStart<'_>, name: &str) -> std::result::Result<Option<String>, String> {
    match e.try_get_attribute(name) {
        Ok(Some(a)) => a
            .unescape_value()
            .map(|v| Some(v.into_owned()))
            .map_err(|e| format!("malformed attribute {name}: {e}")),
        Ok(None) => Ok(None),
        Err(e) => Err(format!("malformed attribute: {e}")),
    }
}

struct Ctx<'a, F: Fn(Loc, String) -> ScenarioError> {
    at: &'a F,
    lanelet: &'a mut Option<LaneletBuilder>,
    obstacle: &'a mut Option<ObstacleBuilder>,
    state: &'a mut Option<StateBuilder>,
    sign: &'a mut Option<SignBuilder>,
    point: &'a mut (Option<f64>, Option<f64>),
    radius: &'a mut Option<f64>,
    lanelets: &'a mut Vec<LaneletBuilder>,
    obstacles: &'a mut Vec<ObstacleBuilder>,
    signs: &'a mut Vec<SignBuilder>,
}

/// Handles the closing of the innermost open element, whose text is `txt`.
fn close<F: Fn(Loc, String) -> ScenarioError>(
    stack: &mut Vec<(String, Loc)>,
    txt: &str,
    c: &mut Ctx<'_, F>,
) -> Result<()> {
    let (name, pos) = stack.pop().expect("an element is open");
    let depth = stack.len();
    let parent = stack.last().map(|s| s.0.as_str()).unwrap_or("");
    let grand = if depth >= 2 {
        stack[depth - 2].0.as_str()
    } else {
        ""
    };
    let num = |what: &str| -> Result<f64> {
        let t = txt.trim();
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err((c.at)(
                pos,
                format!("<{what}> {:?} is not a finite number", clip(t)),
            )),
        }
    };
    let coord = |what: &str| -> Result<f64> {
        let v = num(what)?;
        if v.abs() > MAX_COORDINATE {
            return Err((c.at)(
                pos,
                format!("<{what}> {v:e} is more than {MAX_COORDINATE:e} m from the origin"),
            ));
        }
        Ok(v)
    };
    if depth == 1 {
        match name.as_str() {
            "lanelet" => {
                if let Some(l) = c.lanelet.take() {
                    for (b, side) in [(&l.left, "leftBound"), (&l.right, "rightBound")] {
                        if b.len() < 2 {
                            return Err((c.at)(
                                l.pos,
                                format!(
                                    "lanelet {}: <{side}> has {} point(s); at least 2 are needed",
                                    l.id,
                                    b.len()
                                ),
                            ));
                        }
                    }
                    c.lanelets.push(l);
                }
            }
            "obstacle" | "dynamicObstacle" | "staticObstacle" => {
                if let Some(o) = c.obstacle.take() {
                    c.obstacles.push(o);
                }
            }
            "trafficSign" => {
                if let Some(s) = c.sign.take() {
                    c.signs.push(s);
                }
            }
            _ => {}
        }
        return Ok(());
    }
    if let Some(l) = c.lanelet.as_mut() {
        match name.as_str() {
            "x" if parent == "point" => c.point.0 = Some(coord("x")?),
            "y" if parent == "point" => c.point.1 = Some(coord("y")?),
            "point" if depth == 3 && (parent == "leftBound" || parent == "rightBound") => {
                let (Some(x), Some(y)) = *c.point else {
                    return Err((c.at)(
                        pos,
                        format!(
                            "lanelet {}: a <point> of its <{parent}> lacks <x> or <y>",
                            l.id
                        ),
                    ));
                };
                if parent == "leftBound" {
                    l.left.push([x, y])
                } else {
                    l.right.push([x, y])
                }
            }
            "speedLimit" if depth == 2 => {
                let v = num("speedLimit")?;
                if v <= 0.0 || v > MAX_SPEED {
                    return Err((c.at)(pos, format!("lanelet {}: <speedLimit> {v} is not a speed above 0 and at most {MAX_SPEED} m/s", l.id)));
                }
                l.speed_limit = Some(v);
            }
            _ => {}
        }
        return Ok(());
    }
    if let Some(s) = c.sign.as_mut() {
        if let Some(last) = s.elements.last_mut() {
            match name.as_str() {
                "trafficSignID" => last.0 = txt.trim().to_string(),
                "additionalValue" if last.1.is_none() => last.1 = Some(txt.trim().to_string()),
                _ => {}
            }
        }
        return Ok(());
    }
    let Some(o) = c.obstacle.as_mut() else {
        return Ok(());
    };
    match name.as_str() {
        "role" if depth == 2 => o.role = Some(txt.trim().to_string()),
        "type" if depth == 2 => o.kind = txt.trim().to_string(),
        "length" | "width" if parent == "rectangle" && grand == "shape" => {
            let v = num(&name)?;
            if v <= 0.0 {
                return Err((c.at)(
                    pos,
                    format!("obstacle {:?}: rectangle {name} {v} is not positive", o.id),
                ));
            }
            if name == "length" {
                o.length = Some(v)
            } else {
                o.width = Some(v)
            }
        }
        "radius" if parent == "circle" && grand == "shape" => {
            let v = num("radius")?;
            if v <= 0.0 {
                return Err((c.at)(
                    pos,
                    format!("obstacle {:?}: circle radius {v} is not positive", o.id),
                ));
            }
            *c.radius = Some(v);
        }
        "circle" if parent == "shape" => {
            if let Some(r) = *c.radius {
                o.length.get_or_insert(2.0 * r);
                o.width.get_or_insert(2.0 * r);
            }
        }
        "x" if parent == "point" || parent == "center" => c.point.0 = Some(coord("x")?),
        "y" if parent == "point" || parent == "center" => c.point.1 = Some(coord("y")?),
        // An exact position, or the centre of a position set (a rectangle or a circle).
        "point" if parent == "position" => {
            if let Some(s) = c.state.as_mut() {
                s.x = c.point.0;
                s.y = c.point.1;
            }
        }
        "center" if (parent == "rectangle" || parent == "circle") && grand == "position" => {
            if let Some(s) = c.state.as_mut() {
                s.x = c.point.0;
                s.y = c.point.1;
            }
        }
        "exact" => {
            if let Some(s) = c.state.as_mut() {
                match parent {
                    "orientation" => s.psi = Some(num("exact")?),
                    "velocity" => s.v = Some(num("exact")?),
                    "time" => s.step = Some(num("exact")?),
                    _ => {}
                }
            }
        }
        "intervalStart" | "intervalEnd" => {
            if let Some(s) = c.state.as_mut() {
                let v = num(&name)?;
                let set = match parent {
                    "orientation" => &mut s.psi_set,
                    "velocity" => &mut s.v_set,
                    "time" => &mut s.step_set,
                    _ => return Ok(()),
                };
                if name == "intervalStart" {
                    set.0 = Some(v)
                } else {
                    set.1 = Some(v)
                }
            }
        }
        "initialState" | "state" => {
            if let Some(mut s) = c.state.take() {
                let id = o.id.clone();
                // An uncertainty set stands for its centre: the interval's midpoint.
                for (exact, set, what) in [
                    (&mut s.psi, s.psi_set, "orientation"),
                    (&mut s.v, s.v_set, "velocity"),
                    (&mut s.step, s.step_set, "time"),
                ] {
                    if exact.is_none() {
                        match set {
                            (Some(a), Some(b)) if a <= b => *exact = Some(if what == "time" && a != b { f64::NAN } else { 0.5 * (a + b) }),
                            (None, None) => {}
                            _ => return Err((c.at)(s.pos, format!("obstacle {id:?}: the <{what}> interval needs an <intervalStart> no greater than its <intervalEnd>"))),
                        }
                    }
                }
                let need = |v: Option<f64>, what: &str| {
                    v.ok_or_else(|| {
                        (c.at)(
                            s.pos,
                            format!("obstacle {id:?}: a <{name}> has no exact {what} (nor a set)"),
                        )
                    })
                };
                let (x, y) = (
                    need(s.x, "<position><point>")?,
                    need(s.y, "<position><point>")?,
                );
                let psi = need(s.psi, "<orientation>")?;
                let step = need(s.step, "<time>")?;
                if !(step.fract() == 0.0 && step.abs() <= 1e12) {
                    return Err((c.at)(
                        s.pos,
                        format!("obstacle {id:?}: time {step} is not an integer time step"),
                    ));
                }
                // A static obstacle may leave out its speed: it stands still.
                let v = match s.v {
                    Some(v) => v,
                    None if o.role.as_deref() == Some("static") => 0.0,
                    None => {
                        return Err((c.at)(
                            s.pos,
                            format!("obstacle {id:?}: a <{name}> has no exact <velocity>"),
                        ))
                    }
                };
                if v < 0.0 {
                    return Err((c.at)(
                        s.pos,
                        format!("obstacle {id:?}: velocity {v} is negative"),
                    ));
                }
                if v > MAX_SPEED {
                    return Err((c.at)(
                        s.pos,
                        format!("obstacle {id:?}: velocity {v:e} is more than {MAX_SPEED} m/s"),
                    ));
                }
                o.states.push((
                    ObstacleState {
                        step: step as i64,
                        x,
                        y,
                        psi,
                        v,
                    },
                    s.pos,
                ));
            }
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"<?xml version="1.0"?>
<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" benchmarkID="T-1">
  <lanelet id="1">
    <leftBound><point><x>0</x><y>2</y></point><point><x>10</x><y>2</y></point></leftBound>
    <rightBound><point><x>0</x><y>-2</y></point><point><x>5</x><y>-2</y></point><point><x>10</x><y>-2</y></point></rightBound>
    <successor ref="2"/>
    <trafficSignRef ref="9"/>
  </lanelet>
  <lanelet id="2">
    <leftBound><point><x>10</x><y>2</y></point><point><x>20</x><y>2</y></point></leftBound>
    <rightBound><point><x>10</x><y>-2</y></point><point><x>20</x><y>-2</y></point></rightBound>
    <predecessor ref="1"/>
  </lanelet>
  <trafficSign id="9"><trafficSignElement><trafficSignID>R2-1</trafficSignID><additionalValue>13.4</additionalValue></trafficSignElement></trafficSign>
  <dynamicObstacle id="7">
    <type>car</type>
    <shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>
    <initialState><position><point><x>1</x><y>0</y></point></position><orientation><exact>0.0</exact></orientation><time><exact>0</exact></time><velocity><exact>10</exact></velocity></initialState>
    <trajectory>
      <state><position><point><x>2</x><y>0</y></point></position><orientation><exact>0.01</exact></orientation><time><exact>1</exact></time><velocity><exact>10.5</exact></velocity></state>
    </trajectory>
  </dynamicObstacle>
  <staticObstacle id="8">
    <type>parkedVehicle</type>
    <shape><circle><radius>1</radius></circle></shape>
    <initialState><position><point><x>15</x><y>1</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time></initialState>
  </staticObstacle>
  <planningProblem id="100"><goalState><position><lanelet ref="2"/></position></goalState></planningProblem>
</commonRoad>
"#;

    #[test]
    fn reads_lanelets_obstacles_and_signs() {
        let s = parse(MINI.as_bytes(), Path::new("m.xml")).unwrap();
        assert_eq!(
            (
                s.version.as_str(),
                s.dt,
                s.lanelets.len(),
                s.obstacles.len()
            ),
            ("2020a", 0.1, 2, 2)
        );
        let l = &s.lanelets[0];
        // Bounds of 2 and 3 points: resampled at 1 m, the centre is y = 0 from x = 0 to 10.
        assert_eq!(l.center.len(), 11);
        assert!(l.center.iter().all(|p| p[1].abs() < 1e-12));
        assert!((l.width - 4.0).abs() < 1e-12 && (l.length() - 10.0).abs() < 1e-12);
        assert_eq!(
            (l.successors.as_slice(), l.speed_limit),
            ([2].as_slice(), Some(13.4))
        );
        assert_eq!(s.lanelets[1].speed_limit, None);
        assert!(l.contains(5.0, 1.0) && !l.contains(5.0, 3.0) && !l.contains(11.0, 0.0));
        let v = s.obstacle("7").unwrap();
        assert!(v.dynamic && v.states.len() == 2 && v.states[1].step == 1 && v.states[1].v == 10.5);
        let st = s.obstacle("8").unwrap();
        assert!(!st.dynamic && st.length == 2.0 && st.states[0].v == 0.0);
    }

    #[test]
    fn faults_name_line_and_column() {
        let e = |t: String| {
            parse(t.as_bytes(), Path::new("m.xml"))
                .unwrap_err()
                .to_string()
        };
        let m = e(MINI.replace("<x>2</x>", "<x>two</x>"));
        assert!(
            m.starts_with("m.xml:20:31:") && m.contains("\"two\" is not a finite number"),
            "{m}"
        );
        let m = e(MINI.replace("<time><exact>1</exact>", "<time><exact>0</exact>"));
        assert!(
            m.starts_with("m.xml:20:7:") && m.contains("time step 0 is given twice"),
            "{m}"
        );
        let m = e(MINI.replace("<velocity><exact>10.5", "<velocity><exact>-1"));
        assert!(m.contains("velocity -1 is negative"), "{m}");
        let m = e(MINI[..MINI.len() / 2].to_string());
        assert!(
            m.starts_with("m.xml:17:43:") && m.contains("malformed XML"),
            "cut inside a tag: {m}"
        );
        let cut = MINI.find("<trajectory>").unwrap();
        let m = e(MINI[..cut].to_string());
        assert!(
            m.contains("file ends inside <dynamicObstacle> opened at line 15 (truncated?)"),
            "{m}"
        );
        let m = e(MINI.replace(
            "</leftBound>\n    <rightBound><point><x>0</x>",
            "</leftBound>\n    <rightBound><point><x>0</x></point></rightBound><foo>",
        ));
        assert!(m.starts_with("m.xml:"), "{m}");
        let m = e(MINI.replace(
            "<point><x>10</x><y>2</y></point></leftBound>\n    <rightBound><point><x>0</x>",
            "</leftBound>\n    <rightBound><point><x>0</x>",
        ));
        assert!(m.contains("<leftBound> has 1 point(s)"), "{m}");
        let m = e("<routes/>".into());
        assert!(m.contains("not a CommonRoad file"), "{m}");
        let m = e(MINI.replace("timeStepSize=\"0.1\"", "timeStepSize=\"0\""));
        assert!(
            m.starts_with("m.xml:2:1:") && m.contains("timeStepSize"),
            "{m}"
        );
    }

    #[test]
    fn hostile_input_is_refused_with_its_place() {
        let e = |t: String| {
            parse(t.as_bytes(), Path::new("m.xml"))
                .unwrap_err()
                .to_string()
        };
        // A link to a lanelet that does not exist (issue 23: a panic in the course builder).
        for bad in ["999", "-1"] {
            let m = e(MINI.replace(
                r#"<successor ref="2"/>"#,
                &format!(r#"<successor ref="{bad}"/>"#),
            ));
            assert!(
                m.starts_with("m.xml:3:3:")
                    && m.contains(&format!("<successor ref=\"{bad}\"> names no lanelet")),
                "{m}"
            );
        }
        let m = e(MINI.replace(r#"<predecessor ref="1"/>"#, r#"<predecessor ref="5"/>"#));
        assert!(
            m.contains("<predecessor ref=\"5\"> names no lanelet"),
            "{m}"
        );
        // Time steps that make a few seconds millions of steps (a hang), or absurdly long.
        for dt in ["1e-6", "1e308", "inf"] {
            let m = e(MINI.replace(r#"timeStepSize="0.1""#, &format!(r#"timeStepSize="{dt}""#)));
            assert!(
                m.starts_with("m.xml:2:1:") && m.contains("is not a time step from 0.01 to 10 s"),
                "{m}"
            );
        }
        // A coordinate no course can hold.
        let m = e(MINI.replace("<x>20</x><y>2</y>", "<x>1e308</x><y>2</y>"));
        assert!(
            m.contains("<x> 1e308 is more than 1e8 m from the origin"),
            "{m}"
        );
        // A 10-million-digit number is not echoed whole.
        let m = e(MINI.replace("<x>2</x>", &format!("<x>{}</x>", "9".repeat(100_000) + "x")));
        assert!(m.len() < 300, "{} bytes", m.len());
        let m = e(MINI.replace("<velocity><exact>10.5", "<velocity><exact>1e300"));
        assert!(m.contains("is more than 1000 m/s"), "{m}");
    }

    #[test]
    fn unequal_bounds_far_apart_are_resampled_within_a_budget() {
        // Bounds of 2 and 3 points 1e8 m long: at 1 m that would be 1e8 points (GBs).
        let t = MINI
            .replace(
                "<x>10</x><y>2</y></point></leftBound>",
                "<x>5e7</x><y>2</y></point></leftBound>",
            )
            .replace(
                "<x>0</x><y>2</y></point><point><x>5e7",
                "<x>-5e7</x><y>2</y></point><point><x>5e7",
            );
        let t = t.replace(
            "<x>5</x><y>-2</y></point><point><x>10</x><y>-2</y></point></rightBound>",
            "<x>5</x><y>-2</y></point><point><x>5e7</x><y>-2</y></point></rightBound>",
        );
        let s = parse(t.as_bytes(), Path::new("m.xml")).unwrap();
        let l = &s.lanelets[0];
        assert!(
            l.center.len() <= MAX_RESAMPLE + 1 && l.center.len() > 1000,
            "{}",
            l.center.len()
        );
        // Many such lanelets: refused once the file's budget is spent.
        let one =
            &t[t.find("  <lanelet id=\"1\">").unwrap()..t.find("  <lanelet id=\"2\">").unwrap()];
        let many: String = (0..600)
            .map(|k| {
                one.replace(
                    "<lanelet id=\"1\">",
                    &format!("<lanelet id=\"{}\">", 100 + k),
                )
                .replace("<successor ref=\"2\"/>", "")
            })
            .collect();
        let big = t.replace(
            "  <lanelet id=\"2\">",
            &format!("{many}  <lanelet id=\"2\">"),
        );
        let m = parse(big.as_bytes(), Path::new("m.xml"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("need more than 5000000 points"), "{m}");
    }

    #[test]
    fn streams_and_stops_at_nul_bytes_and_endless_tokens() {
        use std::io::Read;
        // 3 GB of NUL bytes (what /dev/zero gives): refused at once, not read whole.
        let zeros = std::io::BufReader::new(std::io::repeat(0).take(3 << 30));
        let m = parse_reader(zeros, Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            m.starts_with("/dev/zero:1:1:") && m.contains("NUL byte"),
            "{m}"
        );
        let mut t = MINI.as_bytes().to_vec();
        t.insert(MINI.find("<dynamicObstacle").unwrap(), 0);
        let m = parse(&t, Path::new("m.xml")).unwrap_err().to_string();
        assert!(
            m.starts_with("m.xml:15:3:") && m.contains("NUL byte"),
            "{m}"
        );
        // 3 GB of one letter: refused after MAX_TOKEN bytes.
        let letters = std::io::BufReader::new(std::io::repeat(b'a').take(3 << 30));
        let m = parse_reader(letters, Path::new("a.xml"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("a text or tag longer than 4194304 bytes"), "{m}");
        // 3 GB of `<` (each starts a tag that never ends): refused after MAX_TOKEN bytes too.
        let lts = std::io::BufReader::new(std::io::repeat(b'<').take(3 << 30));
        let m = parse_reader(lts, Path::new("lt.xml"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("a text or tag longer than 4194304 bytes"), "{m}");
    }

    #[test]
    fn position_and_speed_sets_are_read_at_their_centres() {
        let t = MINI.replace(
            "<state><position><point><x>2</x><y>0</y></point></position><orientation><exact>0.01</exact></orientation>",
            "<state><position><rectangle><length>0.5</length><width>0.3</width><orientation>-1.96</orientation><center><x>2</x><y>0.5</y></center></rectangle></position><orientation><intervalStart>0.0</intervalStart><intervalEnd>0.02</intervalEnd></orientation>",
        ).replace("<velocity><exact>10.5</exact></velocity></state>", "<velocity><intervalStart>10</intervalStart><intervalEnd>11</intervalEnd></velocity></state>");
        let s = parse(t.as_bytes(), Path::new("m.xml")).unwrap();
        let st = s.obstacle("7").unwrap().states[1];
        assert_eq!((st.x, st.y, st.v), (2.0, 0.5, 10.5));
        assert!((st.psi - 0.01).abs() < 1e-15);
        // The obstacle's own rectangle is not confused with the position set's.
        assert_eq!(s.obstacle("7").unwrap().length, 4.5);
        let m = parse(
            t.replace(
                "<intervalStart>10</intervalStart>",
                "<intervalStart>12</intervalStart>",
            )
            .as_bytes(),
            Path::new("m.xml"),
        )
        .unwrap_err()
        .to_string();
        assert!(m.contains("the <velocity> interval needs"), "{m}");
    }
}
