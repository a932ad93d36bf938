//! What a `path` driver perceives besides the course: other road users (moving risks) and
//! obstacles with their own sizes, at the instant of a decision ([`Scene`]); and recorded
//! road users over time ([`Traffic`], the `--others` CSV), from which the scene of any
//! instant is interpolated.
//!
//! Every position here is in the model's frame: the **centre** of the vehicle's rectangle,
//! a math heading (rad, counter-clockwise from +x), speed in m/s, size in m.

use crate::error::{ModelError, Result};
use std::path::Path;

/// A vehicle-sized rectangle at one instant: a road user or an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Heading (rad, counter-clockwise from +x).
    pub psi: f64,
    /// Speed along the heading (m/s, not negative).
    pub v: f64,
    /// Length along the heading (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

impl Body {
    /// A body; sizes must be positive and every value finite (checked by [`Scene::push_user`]
    /// and the readers, not here).
    pub const fn new(x: f64, y: f64, psi: f64, v: f64, length: f64, width: f64) -> Self {
        Self {
            x,
            y,
            psi,
            v,
            length,
            width,
        }
    }

    fn check(&self) -> std::result::Result<(), String> {
        for (name, v) in [
            ("x", self.x),
            ("y", self.y),
            ("psi", self.psi),
            ("v", self.v),
            ("length", self.length),
            ("width", self.width),
        ] {
            if !v.is_finite() {
                return Err(format!("{name} = {v} is not finite"));
            }
        }
        if self.v < 0.0 {
            return Err(format!("v = {} is negative", self.v));
        }
        if self.length <= 0.0 || self.width <= 0.0 {
            return Err(format!(
                "size {} x {} must be positive",
                self.length, self.width
            ));
        }
        Ok(())
    }
}

/// `b`'s checks ([`Body::check`]) as the scene's error.
fn checked(b: &Body) -> Result<()> {
    b.check().map_err(|m| ModelError::ParameterList {
        input: format!("{b:?}"),
        reason: m,
    })
}

/// The surroundings of one decision: moving road users (the `path` model's `F` term) and
/// static obstacles (its `B` term, besides the course's own obstacles).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    users: Vec<Body>,
    obstacles: Vec<Body>,
    blockers: Vec<Body>,
    /// The driver's desired speed at this decision (m/s), when it is its own rather than the
    /// course's target: only a `path` field's speed term reads it.
    desired_speed: Option<f64>,
    /// Where the `path` field's centre-line term aims during a lane change (m left of the
    /// course's centre line; see [`Scene::set_lane_offset`]).
    lane_offset: f64,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Self {
        Self::default()
    }

    /// Removes every road user and obstacle (keeps the allocation and the desired speed).
    pub fn clear(&mut self) {
        self.users.clear();
        self.obstacles.clear();
        self.blockers.clear();
        self.lane_offset = 0.0;
    }

    /// Adds a road user; rejects non-finite values, a negative speed or a non-positive size.
    pub fn push_user(&mut self, b: Body) -> Result<()> {
        checked(&b)?;
        self.users.push(b);
        Ok(())
    }

    /// Adds a static obstacle (its speed is ignored); same checks as [`Scene::push_user`].
    pub fn push_obstacle(&mut self, b: Body) -> Result<()> {
        checked(&b)?;
        self.obstacles.push(Body { v: 0.0, ..b });
        Ok(())
    }

    /// Marks a body at rest (an obstacle of the scene or of the course, given again here) as
    /// blocking the driver's lane: the `path` model then also counts it as a road user at rest
    /// of F's term, as it does every halted body at least
    /// [`HALTED_USER_WIDTH`](crate::path::HALTED_USER_WIDTH) wide, and the emergency-braking
    /// reflex brakes for it. A driver's tactical layer does this for a tire it cannot steer round
    /// while no change of lane is safe ([`Road::blocker`](crate::lanes::Road::blocker)). Same
    /// checks as [`Scene::push_user`].
    pub fn push_blocker(&mut self, b: Body) -> Result<()> {
        checked(&b)?;
        self.blockers.push(Body { v: 0.0, ..b });
        Ok(())
    }

    /// Shifts the reference of the `path` field's centre-line term (weight A) `offset` m to
    /// the left of the course's centre line (negative: to the right), for this decision: the
    /// tactical layer's lane change under way ([`LaneChange`](crate::lanes::LaneChange)),
    /// whose reference closes in on the new lane's centre over seconds rather than jumping to
    /// it. The paper's field ignores it. Rejects a value that is not finite.
    pub fn set_lane_offset(&mut self, offset: f64) -> Result<()> {
        if !offset.is_finite() {
            return Err(ModelError::ParameterList {
                input: format!("lane offset {offset}"),
                reason: "must be finite".into(),
            });
        }
        self.lane_offset = offset;
        Ok(())
    }

    /// The reference offset of the centre-line term ([`Scene::set_lane_offset`]; 0 unless
    /// a lane change is under way).
    pub fn lane_offset(&self) -> f64 {
        self.lane_offset
    }

    /// The bodies marked as blocking the lane ([`Scene::push_blocker`]).
    pub fn blockers(&self) -> &[Body] {
        &self.blockers
    }

    /// The road users.
    pub fn users(&self) -> &[Body] {
        &self.users
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Body] {
        &self.obstacles
    }

    /// Sets the driver's own desired speed `v_des` (m/s; `None`: the course's target speed).
    /// A `path` field's speed term `C (v - v_des)^2` and the lane choice then use it; the
    /// paper's field ignores it (its target is the course's, bit for bit). A value that is not
    /// finite or is negative is rejected.
    pub fn set_desired_speed(&mut self, v_des: Option<f64>) -> Result<()> {
        if let Some(v) = v_des.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(ModelError::ParameterList {
                input: format!("desired speed {v}"),
                reason: "a desired speed must be finite and not negative".into(),
            });
        }
        self.desired_speed = v_des;
        Ok(())
    }

    /// The driver's own desired speed, if set ([`Scene::set_desired_speed`]).
    pub fn desired_speed(&self) -> Option<f64> {
        self.desired_speed
    }

    /// Whether there is nothing in the scene.
    pub fn is_empty(&self) -> bool {
        self.users.is_empty() && self.obstacles.is_empty()
    }
}

/// One road user's recorded track: rows sorted by time.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The road user's id.
    pub id: String,
    /// Times (s), strictly increasing.
    pub t: Vec<f64>,
    /// The body at each time.
    pub bodies: Vec<Body>,
}

/// Road users over time: the `--others` CSV (`t,id,x,y,psi,v,length,width`).
///
/// A road user exists from its first row to its last. Between two rows its centre, speed and
/// size are interpolated linearly, its heading along the shorter arc.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Traffic {
    tracks: Vec<Track>,
}

const OTHERS_COLUMNS: [&str; 8] = ["t", "id", "x", "y", "psi", "v", "length", "width"];

impl Traffic {
    /// Traffic from tracks (each sorted by strictly increasing time, of at least one row).
    pub fn from_tracks(tracks: Vec<Track>) -> Result<Self> {
        for tr in &tracks {
            if tr.t.is_empty()
                || tr.t.len() != tr.bodies.len()
                || tr
                    .t
                    .windows(2)
                    .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
            {
                return Err(ModelError::ParameterList {
                    input: tr.id.clone(),
                    reason: "a track needs rows of strictly increasing time".into(),
                });
            }
        }
        Ok(Self { tracks })
    }

    /// The tracks.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Reads an `--others` CSV. Errors name the file, the line and the column.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| ModelError::io(path, e))?;
        Self::read_from(file, path)
    }

    /// Reads an `--others` CSV from any reader; `path` names it in errors.
    pub fn read_from(reader: impl std::io::Read, path: &Path) -> Result<Self> {
        // Streamed through the guard: a NUL byte or an endless line ends the read at once.
        let (reader, track) = crate::guard::lines(reader);
        let csv_error =
            |path: &Path, e: &csv::Error| crate::log::guarded_csv_error(path, e, &track.borrow());
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let headers: Vec<String> = rdr
            .headers()
            .map_err(|e| csv_error(path, &e))?
            .iter()
            .map(str::to_string)
            .collect();
        crate::log::check_unique_columns(path, &headers, OTHERS_COLUMNS.iter())?;
        let mut cols = [0usize; 8];
        for (k, name) in OTHERS_COLUMNS.iter().enumerate() {
            cols[k] = headers.iter().position(|h| h == name).ok_or_else(|| {
                ModelError::parse(
                    path,
                    1,
                    None,
                    format!(
                        "missing column {name:?} (the header needs {}; found {})",
                        OTHERS_COLUMNS.join(","),
                        headers.join(",")
                    ),
                )
            })?;
        }
        let mut tracks: Vec<Track> = Vec::new();
        let mut index: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
        let mut record = csv::StringRecord::new();
        let mut prev_t = f64::NEG_INFINITY;
        loop {
            match rdr.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => return Err(csv_error(path, &e)),
            }
            let line = record.position().map(|p| p.line()).unwrap_or(0);
            let num = |k: usize| -> Result<f64> {
                let col = cols[k];
                let cell = record.get(col).unwrap_or("");
                let v: f64 = cell.parse().map_err(|_| {
                    ModelError::parse(
                        path,
                        line,
                        Some(col as u64 + 1),
                        format!("{} = {cell:?} is not a number", OTHERS_COLUMNS[k]),
                    )
                })?;
                if !v.is_finite() {
                    return Err(ModelError::parse(
                        path,
                        line,
                        Some(col as u64 + 1),
                        format!("{} = {cell} is not finite", OTHERS_COLUMNS[k]),
                    ));
                }
                Ok(v)
            };
            let t = num(0)?;
            if t < prev_t {
                return Err(ModelError::parse(path, line, Some(cols[0] as u64 + 1), format!("t = {t} is earlier than the previous row's {prev_t} (rows must be sorted by t)")));
            }
            prev_t = t;
            let id = record.get(cols[1]).unwrap_or("").to_string();
            if id.is_empty() {
                return Err(ModelError::parse(
                    path,
                    line,
                    Some(cols[1] as u64 + 1),
                    "id is empty",
                ));
            }
            let b = Body::new(num(2)?, num(3)?, num(4)?, num(5)?, num(6)?, num(7)?);
            if b.v < 0.0 {
                return Err(ModelError::parse(
                    path,
                    line,
                    Some(cols[5] as u64 + 1),
                    format!("v = {} is negative", b.v),
                ));
            }
            for (k, val) in [(6, b.length), (7, b.width)] {
                if val <= 0.0 {
                    return Err(ModelError::parse(
                        path,
                        line,
                        Some(cols[k] as u64 + 1),
                        format!("{} = {val} must be positive", OTHERS_COLUMNS[k]),
                    ));
                }
            }
            let slot = *index.entry(id.clone()).or_insert_with(|| {
                tracks.push(Track {
                    id,
                    t: Vec::new(),
                    bodies: Vec::new(),
                });
                tracks.len() - 1
            });
            let tr = &mut tracks[slot];
            if tr.t.last() == Some(&t) {
                return Err(ModelError::parse(
                    path,
                    line,
                    Some(cols[0] as u64 + 1),
                    format!("road user {:?} has two rows at t = {t}", tr.id),
                ));
            }
            tr.t.push(t);
            tr.bodies.push(b);
        }
        Ok(Self { tracks })
    }

    /// Fills `scene` with the road users that exist at time `t`, interpolated, leaving out
    /// those whose id is `skip` (the driver itself).
    pub fn scene_at(&self, t: f64, skip: Option<&str>, scene: &mut Scene) {
        scene.users.clear();
        for tr in &self.tracks {
            if skip == Some(tr.id.as_str()) {
                continue;
            }
            if let Some(b) = tr.at(t) {
                scene.users.push(b);
            }
        }
    }
}

impl Track {
    /// The body at time `t`, or `None` outside the track's first and last row.
    pub fn at(&self, t: f64) -> Option<Body> {
        let n = self.t.len();
        if n == 0 || t < self.t[0] || t > self.t[n - 1] {
            return None;
        }
        let k = self.t.partition_point(|&s| s <= t);
        if k >= n {
            return Some(self.bodies[n - 1]);
        }
        let (t0, t1) = (self.t[k - 1], self.t[k]);
        let (a, b) = (self.bodies[k - 1], self.bodies[k]);
        let w = (t - t0) / (t1 - t0);
        let lerp = |p: f64, q: f64| p + (q - p) * w;
        let dpsi = crate::scene::wrap(b.psi - a.psi);
        Some(Body {
            x: lerp(a.x, b.x),
            y: lerp(a.y, b.y),
            psi: a.psi + dpsi * w,
            v: lerp(a.v, b.v),
            length: lerp(a.length, b.length),
            width: lerp(a.width, b.width),
        })
    }
}

/// An angle wrapped to `(-pi, pi]`.
pub(crate) fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str) -> Result<Traffic> {
        Traffic::read_from(s.as_bytes(), Path::new("others.csv"))
    }

    #[test]
    fn interpolates_and_exists_between_first_and_last_row() {
        let tr = read("t,id,x,y,psi,v,length,width\n0,a,0,0,0,10,4.5,1.8\n0,b,5,5,3.1,0,12,2.5\n1,a,10,0,0.2,12,4.5,1.8\n").unwrap();
        let mut s = Scene::new();
        tr.scene_at(0.0, None, &mut s);
        assert_eq!(s.users().len(), 2);
        tr.scene_at(0.5, None, &mut s);
        assert_eq!(s.users().len(), 1, "b exists only at t = 0");
        let a = s.users()[0];
        assert!(
            (a.x - 5.0).abs() < 1e-12 && (a.v - 11.0).abs() < 1e-12 && (a.psi - 0.1).abs() < 1e-12
        );
        tr.scene_at(1.5, None, &mut s);
        assert!(s.users().is_empty());
        tr.scene_at(0.0, Some("a"), &mut s);
        assert_eq!(s.users().len(), 1);
        assert_eq!(s.users()[0].length, 12.0);
    }

    #[test]
    fn endless_input_stops_after_a_bounded_read() {
        use crate::guard::Endless;
        let e = Traffic::read_from(Endless(0), Path::new("o.csv")).unwrap_err();
        assert_eq!(e.to_string(), "o.csv:1:1: a NUL byte: not a text file");
        let e = Traffic::read_from(Endless(b','), Path::new("o.csv")).unwrap_err();
        assert!(e.to_string().contains("line longer than"), "{e}");
    }

    #[test]
    fn heading_takes_the_short_arc() {
        let tr =
            read("t,id,x,y,psi,v,length,width\n0,a,0,0,3.0,1,4,2\n1,a,0,0,-3.0,1,4,2\n").unwrap();
        let b = tr.tracks()[0].at(0.5).unwrap();
        assert!(
            (wrap(b.psi) - std::f64::consts::PI).abs() < 0.01,
            "{}",
            b.psi
        );
    }

    #[test]
    fn bad_rows_name_line_and_column() {
        let cases = [
            (
                "t,id,x,y,psi,v,length\n0,a,0,0,0,1,4\n",
                "others.csv:1: missing column \"width\"",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,a,0,zz,0,1,4,2\n",
                "others.csv:2:4: y = \"zz\" is not a number",
            ),
            (
                "t,id,x,y,psi,v,length,width\n1,a,0,0,0,1,4,2\n0,a,0,0,0,1,4,2\n",
                "others.csv:3:1: t = 0 is earlier",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,a,0,0,0,-1,4,2\n",
                "others.csv:2:6: v = -1 is negative",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,a,0,0,0,1,0,2\n",
                "others.csv:2:7: length = 0 must be positive",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,a,0,0,0,1,4,2\n0,a,0,0,0,1,4,2\n",
                "others.csv:3:1: road user \"a\" has two rows",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,,0,0,0,1,4,2\n",
                "others.csv:2:2: id is empty",
            ),
            (
                "t,id,x,y,psi,v,length,width\n0,a,0,0,NaN,1,4,2\n",
                "others.csv:2:5: psi = NaN is not finite",
            ),
            (
                "t,id,x,y,psi,v,length,width,x\n0,a,0,0,0,1,4,2,5\n",
                "others.csv:1:9: column \"x\" appears twice (fields 3 and 9)",
            ),
        ];
        for (text, want) in cases {
            let e = read(text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e:?} should start with {want:?}");
        }
    }
}
