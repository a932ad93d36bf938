//! The course: the centre line of the lane to keep, the obstacles, and the queries the risk
//! field needs (the paper's `ptLineDistance` and `obstacleDistance`).
//!
//! The distance to the centre line is the global minimum over all segments. A uniform-grid
//! spatial index makes the query cost independent of the course length; it returns exactly
//! what brute force over all segments returns (same arithmetic per segment, ties broken
//! towards the lower segment index), which a property test checks.

use crate::error::{check_non_negative, check_positive, ModelError, Result};
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::OnceLock;

/// The course file (JSON). Only `centerline` is required.
///
/// ```json
/// {"centerline": [[0, 0], [100, 0]], "obstacles": [[50, 0]],
///  "obstacle_diameter": 0.3, "target_speed": 20.0, "lane_width": 3.0}
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CourseFile {
    /// Centre line of the lane to keep, as `[x, y]` points in driving order (m).
    pub centerline: Vec<[f64; 2]>,
    /// Obstacle centres (m).
    #[serde(default)]
    pub obstacles: Vec<[f64; 2]>,
    /// Diameter `d_o` of every obstacle (m); also the width of the obstacle kernel.
    #[serde(default = "default_obstacle_diameter")]
    pub obstacle_diameter: f64,
    /// Target speed `v_tgt` (m/s).
    #[serde(default = "default_target_speed")]
    pub target_speed: f64,
    /// Lane width (m).
    #[serde(default = "default_lane_width")]
    pub lane_width: f64,
}

fn default_obstacle_diameter() -> f64 {
    0.3
}
fn default_target_speed() -> f64 {
    20.0
}
fn default_lane_width() -> f64 {
    3.0
}

impl CourseFile {
    /// A course file with the given centre line and obstacles and the paper's defaults.
    pub fn new(centerline: Vec<[f64; 2]>, obstacles: Vec<[f64; 2]>) -> Self {
        Self {
            centerline,
            obstacles,
            obstacle_diameter: default_obstacle_diameter(),
            target_speed: default_target_speed(),
            lane_width: default_lane_width(),
        }
    }
}

/// The point of the centre line nearest to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// Euclidean distance from the query point to the centre line (m).
    pub distance: f64,
    /// Arc length along the centre line of the nearest point (m).
    pub station: f64,
    /// Index of the nearest segment (the lowest one on ties).
    pub segment: usize,
    /// Signed lateral offset: positive when the point lies left of the segment's direction.
    pub lateral: f64,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    ax: f64,
    ay: f64,
    dx: f64,
    dy: f64,
    inv_len2: f64,
    station0: f64,
    len: f64,
}

impl Segment {
    /// Squared distance from (px, py) and the projection parameter in [0, 1].
    #[inline(always)]
    fn dist2(&self, px: f64, py: f64) -> (f64, f64) {
        let wx = px - self.ax;
        let wy = py - self.ay;
        let t = ((wx * self.dx + wy * self.dy) * self.inv_len2).clamp(0.0, 1.0);
        let ex = wx - t * self.dx;
        let ey = wy - t * self.dy;
        (ex * ex + ey * ey, t)
    }
}

/// A validated course with its spatial index.
#[derive(Debug, Clone)]
pub struct Course {
    file: CourseFile,
    segments: Vec<Segment>,
    length: f64,
    /// Fine grid (cells of about two segment lengths, candidate lists within [`NEAR_BAND`]).
    index: GridIndex,
    /// Coarse grid ([`COARSE`] times larger, candidate lists within `COARSE * NEAR_BAND`), for
    /// points farther off the course, such as long previews; built when first needed.
    coarse: OnceLock<GridIndex>,
    /// Obstacle indices sorted by station, and their stations.
    obstacle_order: Vec<usize>,
    obstacle_stations_sorted: Vec<f64>,
}

impl Course {
    /// Validates a course file and builds the index.
    pub fn new(file: CourseFile) -> Result<Self> {
        if file.centerline.len() < 2 {
            return Err(ModelError::Course(format!(
                "the centerline needs at least 2 points, it has {}",
                file.centerline.len()
            )));
        }
        for (i, p) in file
            .centerline
            .iter()
            .chain(file.obstacles.iter())
            .enumerate()
        {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(ModelError::Course(format!(
                    "point {i} ({}, {}) is not finite",
                    p[0], p[1]
                )));
            }
            if p[0].abs() > MAX_COORDINATE || p[1].abs() > MAX_COORDINATE {
                return Err(ModelError::Course(format!(
                    "point {i} ({:e}, {:e}) is more than {MAX_COORDINATE:e} m from the origin: give coordinates in metres in a local frame",
                    p[0], p[1]
                )));
            }
        }
        check_positive("obstacle_diameter", file.obstacle_diameter)?;
        check_non_negative("target_speed", file.target_speed)?;
        check_positive("lane_width", file.lane_width)?;
        let mut segments = Vec::with_capacity(file.centerline.len() - 1);
        let mut station = 0.0;
        for w in file.centerline.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let len2 = dx * dx + dy * dy;
            let len = len2.sqrt();
            segments.push(Segment {
                ax: w[0][0],
                ay: w[0][1],
                dx,
                dy,
                inv_len2: if len2 > 0.0 { 1.0 / len2 } else { 0.0 },
                station0: station,
                len,
            });
            station += len;
        }
        if station <= 0.0 {
            return Err(ModelError::Course("the centerline has zero length".into()));
        }
        let index = GridIndex::build(
            &segments,
            GridIndex::bounded_cell(&segments, GridIndex::fine_cell(&segments), NEAR_BAND),
            NEAR_BAND,
        );
        let mut course = Self {
            file,
            segments,
            length: station,
            index,
            coarse: OnceLock::new(),
            obstacle_order: Vec::new(),
            obstacle_stations_sorted: Vec::new(),
        };
        let mut order: Vec<(f64, usize)> = course
            .file
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| (course.nearest(o[0], o[1]).station, i))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        course.obstacle_stations_sorted = order.iter().map(|o| o.0).collect();
        course.obstacle_order = order.iter().map(|o| o.1).collect();
        Ok(course)
    }

    /// Reads and validates a course JSON file. Errors name the file and the line.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = crate::guard::read_text(path, crate::guard::MAX_TEXT).map_err(|e| e.at(path))?;
        Self::from_json(&text, path)
    }

    /// Parses and validates the text of a course JSON file (named `path` in errors), as
    /// [`Course::load`] does with the file's contents.
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        // A UTF-8 byte-order mark (some editors write one) is not JSON; skip it as the CSV
        // readers do.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let file: CourseFile = serde_json::from_str(text).map_err(|e| {
            let msg = e.to_string();
            // serde_json appends " at line L column C"; we report those as position.
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
            ModelError::parse(path, e.line() as u64, Some(e.column() as u64), msg)
        })?;
        Course::new(file).map_err(|e| {
            let key = match &e {
                ModelError::InvalidParameter { name, .. } => name.clone(),
                _ => "centerline".to_string(),
            };
            ModelError::parse(path, line_of_key(text, &key), None, e.to_string())
        })
    }

    /// Writes the course file as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let json = serde_json::to_string_pretty(&self.file).expect("course file serialises");
        std::fs::write(path, json + "\n").map_err(|e| ModelError::io(path, e))
    }

    /// The same course with another obstacle diameter `d_o` (the kernel width), without
    /// rebuilding the spatial index.
    pub fn with_obstacle_diameter(&self, d_o: f64) -> Result<Self> {
        check_positive("obstacle_diameter", d_o)?;
        let mut c = self.clone();
        c.file.obstacle_diameter = d_o;
        Ok(c)
    }

    /// The same course with its centre line continued straight for `length` m beyond its last
    /// point, along its last segment of non-zero length: a run-out, so that a point past the
    /// end measures its distance to the road's continuation rather than to the end point (a
    /// driver whose preview reaches past the end of its route would otherwise brake and turn
    /// towards that point). The run-out is one more segment, after all others: every point
    /// whose nearest point on this course is at least as near as the run-out (ties go to the
    /// lower segment) keeps its distance, station, segment and lateral offset bit for bit.
    /// `length()` grows by `length`.
    pub fn with_run_out(&self, length: f64) -> Result<Self> {
        check_positive("run-out length", length)?;
        let seg = self
            .segments
            .iter()
            .rev()
            .find(|s| s.len > 0.0)
            .expect("a course has a segment of non-zero length");
        let last = *self.file.centerline.last().expect("a course has points");
        let (ux, uy) = (seg.dx / seg.len, seg.dy / seg.len);
        let mut file = self.file.clone();
        file.centerline
            .push([last[0] + length * ux, last[1] + length * uy]);
        Course::new(file)
    }

    /// The course file this course was built from.
    pub fn to_file(&self) -> CourseFile {
        self.file.clone()
    }

    /// Centre-line points.
    pub fn centerline(&self) -> &[[f64; 2]] {
        &self.file.centerline
    }

    /// Obstacle centres, in file order.
    pub fn obstacles(&self) -> &[[f64; 2]] {
        &self.file.obstacles
    }

    /// Stations of the obstacles, in file order.
    pub fn obstacle_stations(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.obstacle_order.len()];
        for (k, &i) in self.obstacle_order.iter().enumerate() {
            s[i] = self.obstacle_stations_sorted[k];
        }
        s
    }

    /// Obstacle diameter `d_o` (m).
    pub fn obstacle_diameter(&self) -> f64 {
        self.file.obstacle_diameter
    }

    /// Target speed (m/s).
    pub fn target_speed(&self) -> f64 {
        self.file.target_speed
    }

    /// Lane width (m).
    pub fn lane_width(&self) -> f64 {
        self.file.lane_width
    }

    /// Centre-line length (m).
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Number of centre-line segments.
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// The first obstacle (file index) whose station is strictly greater than `station`.
    pub fn next_obstacle_after(&self, station: f64) -> Option<usize> {
        let k = self
            .obstacle_stations_sorted
            .partition_point(|&s| s <= station);
        self.obstacle_order.get(k).copied()
    }

    /// Point on the centre line at `station` (clamped to the course) and the heading there.
    pub fn point_at(&self, station: f64) -> ([f64; 2], f64) {
        let s = station.clamp(0.0, self.length);
        let k = self
            .segments
            .partition_point(|seg| seg.station0 + seg.len < s)
            .min(self.segments.len() - 1);
        let seg = &self.segments[k];
        let t = if seg.len > 0.0 {
            ((s - seg.station0) / seg.len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (
            [seg.ax + t * seg.dx, seg.ay + t * seg.dy],
            seg.dy.atan2(seg.dx),
        )
    }

    /// Unit direction `(cos, sin)` of segment `k` (as [`Nearest::segment`] names it), the
    /// heading [`Course::point_at`] gives inside it, without an `atan2`.
    pub fn segment_direction(&self, k: usize) -> (f64, f64) {
        let seg = &self.segments[k.min(self.segments.len() - 1)];
        if seg.len > 0.0 {
            (seg.dx / seg.len, seg.dy / seg.len)
        } else {
            (1.0, 0.0)
        }
    }

    fn make_nearest(&self, d2: f64, t: f64, k: usize, px: f64, py: f64) -> Nearest {
        let seg = &self.segments[k];
        let cross = seg.dx * (py - seg.ay) - seg.dy * (px - seg.ax);
        let d = d2.sqrt();
        Nearest {
            distance: d,
            station: seg.station0 + t * seg.len,
            segment: k,
            lateral: if cross < 0.0 { -d } else { d },
        }
    }

    fn coarse(&self) -> &GridIndex {
        self.coarse.get_or_init(|| {
            let cell = GridIndex::bounded_cell(
                &self.segments,
                COARSE * self.index.cell,
                COARSE * NEAR_BAND,
            );
            GridIndex::build(&self.segments, cell, COARSE * NEAR_BAND)
        })
    }

    /// (squared distance, t, segment) of the nearest segment: the fine grid's candidates, else
    /// the coarse grid's, else a ring search.
    #[inline]
    fn nearest_raw(&self, x: f64, y: f64) -> (f64, f64, usize) {
        let best = self
            .index
            .near_nearest(&self.segments, x, y)
            .or_else(|| self.coarse().near_nearest(&self.segments, x, y))
            .unwrap_or_else(|| self.index.ring_nearest(&self.segments, x, y));
        // A point so far away that every distance overflows (to infinity, or NaN: then no
        // segment was picked at all). Brute force answers segment 0 at t = 0 at an infinite
        // distance; so do we.
        if best.2 == usize::MAX || best.0.is_nan() || best.0 == f64::INFINITY {
            (f64::INFINITY, 0.0, 0)
        } else {
            best
        }
    }

    /// Nearest centre-line point by brute force over every segment (reference implementation).
    pub fn nearest_brute_force(&self, x: f64, y: f64) -> Nearest {
        let mut best = (f64::INFINITY, 0.0, 0usize);
        for (k, seg) in self.segments.iter().enumerate() {
            let (d2, t) = seg.dist2(x, y);
            if d2 < best.0 {
                best = (d2, t, k);
            }
        }
        self.make_nearest(best.0, best.1, best.2, x, y)
    }

    /// Nearest centre-line point, through the spatial index.
    pub fn nearest(&self, x: f64, y: f64) -> Nearest {
        let (d2, t, k) = self.nearest_raw(x, y);
        self.make_nearest(d2, t, k, x, y)
    }

    /// Distance from (x, y) to the centre line (the paper's `ptLineDistance`).
    pub fn distance_to_centerline(&self, x: f64, y: f64) -> f64 {
        self.nearest(x, y).distance
    }

    /// Station (arc length of the nearest centre-line point) of (x, y).
    pub fn station(&self, x: f64, y: f64) -> f64 {
        self.nearest(x, y).station
    }

    /// Squared distances to the centre line of many points, written into `out`; each equals
    /// the square of [`Course::nearest`]'s distance, bit for bit. Runs of up to [`CHUNK`]
    /// consecutive points share their candidate segments, so pass nearby points together and
    /// in order (such as the preview positions of one turn rate).
    #[inline(always)]
    pub fn distance2_batch(&self, xs: &[f64], ys: &[f64], out: &mut [f64]) {
        assert!(
            xs.len() == ys.len() && xs.len() == out.len(),
            "one output per point"
        );
        for ((x, y), o) in xs
            .chunks(CHUNK)
            .zip(ys.chunks(CHUNK))
            .zip(out.chunks_mut(CHUNK))
        {
            if !self.distance2_chunk(&self.index, x, y, o)
                && !self.distance2_chunk(self.coarse(), x, y, o)
            {
                for ((&x, &y), o) in x.iter().zip(y).zip(o.iter_mut()) {
                    *o = self.nearest_raw(x, y).0;
                }
            }
        }
    }

    /// [`Course::distance2_batch`] for one run of points whose bounding box lies in at most
    /// [`MAX_CELLS`] cells of `index` with candidate lists; false (and `out` not meaningful)
    /// when it does not.
    ///
    /// The run's candidates (the union of its cells' lists, each of which holds the nearest
    /// segment of every point of its cell) are pruned against the centre `q` of the bounding
    /// box, which lies within `r` (half its diagonal) of every point. Distance to a segment is
    /// 1-Lipschitz, so a segment whose distance from `q` exceeds the least such distance by
    /// more than `2 r` is farther than that least segment from every point of the run and
    /// cannot be anyone's nearest. The minimum over the kept segments is therefore the minimum
    /// over all segments, computed with the same arithmetic per segment.
    #[inline(always)]
    fn distance2_chunk(&self, index: &GridIndex, xs: &[f64], ys: &[f64], out: &mut [f64]) -> bool {
        let Some([x0, x1, y0, y1]) = bounding_box(xs, ys) else {
            return false;
        };
        let (lo, hi) = (index.cell_key(x0, y0), index.cell_key(x1, y1));
        let mut lists: [&[u32]; MAX_CELLS] = [&[]; MAX_CELLS];
        let mut n_lists = 0;
        for i in lo.0..=hi.0 {
            for j in lo.1..=hi.1 {
                if n_lists == MAX_CELLS {
                    return false;
                }
                match index.near_candidates((i, j)) {
                    Some(l) => lists[n_lists] = l,
                    None => return false,
                }
                n_lists += 1;
            }
        }
        let lists = &lists[..n_lists];
        let (qx, qy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let r = 0.5 * ((x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0)).sqrt();
        // Candidates, each once (one of an earlier list was taken there), with their squared
        // distances from q.
        let mut cand = [0u32; MAX_CANDIDATES];
        let mut cand_d2 = [0.0f64; MAX_CANDIDATES];
        let mut n_cand = 0;
        let mut dmin2 = f64::INFINITY;
        for (c, list) in lists.iter().enumerate() {
            for &k in list.iter() {
                if c > 0 && lists[..c].iter().any(|l| l.contains(&k)) {
                    continue;
                }
                if n_cand == MAX_CANDIDATES {
                    return false;
                }
                let d2 = self.segments[k as usize].dist2(qx, qy).0;
                dmin2 = if d2 < dmin2 { d2 } else { dmin2 };
                (cand[n_cand], cand_d2[n_cand]) = (k, d2);
                n_cand += 1;
            }
        }
        // Rounding margins make the bound safe: computed distances are within a few ulps.
        let bound = (dmin2.sqrt() + 2.0 * r) * (1.0 + 1e-12) + 1e-12;
        let bound2 = bound * bound;
        // The kept candidates, compacted without branches (which of them are kept is not
        // predictable).
        let mut kept = [0u32; MAX_CANDIDATES];
        let mut n_kept = 0;
        for (&k, &d2q) in cand[..n_cand].iter().zip(&cand_d2[..n_cand]) {
            kept[n_kept] = k;
            n_kept += (d2q <= bound2) as usize;
        }
        out.fill(f64::INFINITY);
        for &k in &kept[..n_kept] {
            let seg = &self.segments[k as usize];
            for ((&x, &y), o) in xs.iter().zip(ys).zip(out.iter_mut()) {
                let d2 = seg.dist2(x, y).0;
                // The minimum value does not depend on tie-breaking.
                *o = if d2 < *o { d2 } else { *o };
            }
        }
        true
    }
}

/// `[x_min, x_max, y_min, y_max]` of the points, or None when it is not finite. A NaN point is
/// left out (plain comparisons, which vectorise, never pick NaN); its distance then comes out
/// infinite, as by brute force.
#[inline(always)]
fn bounding_box(xs: &[f64], ys: &[f64]) -> Option<[f64; 4]> {
    // Four lanes of partial extremes, so that no one chain of comparisons is long.
    let mut lo = [[xs[0], ys[0]]; 4];
    let mut hi = lo;
    for (cx, cy) in xs.chunks(4).zip(ys.chunks(4)) {
        for l in 0..cx.len() {
            let (x, y) = (cx[l], cy[l]);
            lo[l] = [
                if x < lo[l][0] { x } else { lo[l][0] },
                if y < lo[l][1] { y } else { lo[l][1] },
            ];
            hi[l] = [
                if x > hi[l][0] { x } else { hi[l][0] },
                if y > hi[l][1] { y } else { hi[l][1] },
            ];
        }
    }
    let mut b = [lo[0][0], hi[0][0], lo[0][1], hi[0][1]];
    for l in 1..4 {
        b[0] = if lo[l][0] < b[0] { lo[l][0] } else { b[0] };
        b[1] = if hi[l][0] > b[1] { hi[l][0] } else { b[1] };
        b[2] = if lo[l][1] < b[2] { lo[l][1] } else { b[2] };
        b[3] = if hi[l][1] > b[3] { hi[l][1] } else { b[3] };
    }
    (b[0] + b[1] + b[2] + b[3]).is_finite().then_some(b)
}

/// Most points per run of [`Course::distance2_batch`] that share one pruned candidate list:
/// four columns of the default grid, about 1.5 x 3 m at a 1.2 s preview. Longer runs share
/// more of the fixed cost (cells, candidates) but keep more candidates; on the night course
/// with 2 m chords this is where the two balanced (24 and 42 were slower, 96 no faster).
pub const CHUNK: usize = 84;

/// Most index cells under one run's bounding box; a run over more tries the coarse grid, then
/// goes point by point.
const MAX_CELLS: usize = 9;

/// Most candidate segments of one run; a run with more tries the coarse grid, then goes point
/// by point.
const MAX_CANDIDATES: usize = 64;

/// The nearest of some segments: (squared distance, t, index); lowest index on ties.
#[inline]
fn best_of(
    segs: &[Segment],
    cands: impl Iterator<Item = u32>,
    x: f64,
    y: f64,
) -> (f64, f64, usize) {
    let mut best = (f64::INFINITY, 0.0, usize::MAX);
    for k in cands {
        let (d2, t) = segs[k as usize].dist2(x, y);
        let k = k as usize;
        if d2 < best.0 || (d2 == best.0 && k < best.2) {
            best = (d2, t, k);
        }
    }
    best
}

/// Distance from a segment to an axis-aligned box (zero when they meet).
fn segment_box_distance(s: &Segment, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
    // Liang-Barsky: does the segment meet the box?
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let mut meets = true;
    for (p, q) in [
        (-s.dx, s.ax - x0),
        (s.dx, x1 - s.ax),
        (-s.dy, s.ay - y0),
        (s.dy, y1 - s.ay),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                meets = false;
                break;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                meets = false;
                break;
            }
        }
    }
    if meets {
        return 0.0;
    }
    let point_box = |px: f64, py: f64| {
        let dx = (x0 - px).max(0.0).max(px - x1);
        let dy = (y0 - py).max(0.0).max(py - y1);
        dx.hypot(dy)
    };
    let mut d = point_box(s.ax, s.ay).min(point_box(s.ax + s.dx, s.ay + s.dy));
    for (cx, cy) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
        d = d.min(s.dist2(cx, cy).0.sqrt());
    }
    d
}

/// Line (1-based) of the first occurrence of `"key"` in a JSON text, or 1.
fn line_of_key(text: &str, key: &str) -> u64 {
    let pat = format!("\"{key}\"");
    match text.find(&pat) {
        Some(pos) => 1 + text[..pos].matches('\n').count() as u64,
        None => 1,
    }
}

/// Uniform grid over the plane. Each cell lists the segments that may intersect it (for ring
/// searches anywhere), and each cell within [`NEAR_BAND`] of the course also lists the segments
/// that can be nearest to some point of the cell, so that a query there is one lookup and a
/// handful of segment distances.
#[derive(Debug, Clone)]
struct GridIndex {
    cell: f64,
    inv_cell: f64,
    cells: FxHashMap<(i32, i32), (u32, u32)>,
    items: Vec<u32>,
    near: TiledCells,
    near_items: Vec<u32>,
    /// Cell range covering every segment: beyond it a ring search has seen everything.
    lo: (i32, i32),
    hi: (i32, i32),
}

/// Cells whose centre lies within this distance (m) of the centre line get a list of nearest
/// candidates; farther queries use the ring search.
const NEAR_BAND: f64 = 16.0;

/// How much coarser (cell size and band) the second grid is than the first.
const COARSE: f64 = 8.0;

/// Largest coordinate (m) of a course point: 100,000 km, beyond any local frame (UTM
/// northings stay below 1e7 m). Squared distances stay far from overflow.
pub const MAX_COORDINATE: f64 = 1e8;

/// Most (segment, cell) visits when building one grid, per segment and in all: the cell
/// size grows until the estimate is within this, so that memory and time stay bounded
/// whatever the geometry (a 1e8 m segment would otherwise cover 4e6 cells of 25 m). The
/// night course needs about 200 per segment.
const MAX_VISITS_PER_SEGMENT: f64 = 2000.0;
const MAX_VISITS: f64 = 4e6;
/// At most this many (segment, cell) visits over a course of many segments (see
/// `GridIndex::bounded_cell`); ordinary courses (a few thousand segments) stay far below.
const MAX_TOTAL_VISITS: f64 = 2e8;
/// The least visits per segment the total cap may ask (a segment visits at least 81 cells).
const MIN_VISITS_PER_SEGMENT: f64 = 100.0;

/// `floor(t)` as an i32 (saturating), without a libm call.
#[inline(always)]
fn floor_i32(t: f64) -> i32 {
    let t = t.clamp(-1e9, 1e9);
    let i = t as i32;
    if (i as f64) > t {
        i - 1
    } else {
        i
    }
}

type CellMap = FxHashMap<(i32, i32), (u32, u32)>;

/// Cells per side of a tile of [`TiledCells`].
const TILE: i32 = 16;

/// Item ranges of grid cells, stored by tiles of `TILE x TILE` cells: neighbouring cells sit
/// next to each other in memory and one small hash map finds a tile, so a query touches a
/// few cache lines however long the course (a hash map of cells scatters neighbours across a
/// table that, for a long course, does not fit in cache).
#[derive(Debug, Clone, Default)]
struct TiledCells {
    tiles: FxHashMap<(i32, i32), u32>,
    /// `TILE * TILE` ranges per tile; `(u32::MAX, u32::MAX)` marks a cell without one.
    ranges: Vec<(u32, u32)>,
}

impl TiledCells {
    const EMPTY: (u32, u32) = (u32::MAX, u32::MAX);

    fn from_map(map: &CellMap) -> Self {
        let mut t = TiledCells::default();
        let mut keys: Vec<_> = map.keys().copied().collect();
        keys.sort_unstable();
        for key in keys {
            let tile = (key.0.div_euclid(TILE), key.1.div_euclid(TILE));
            let next = t.tiles.len() as u32;
            let base = *t.tiles.entry(tile).or_insert(next) as usize * (TILE * TILE) as usize;
            if base == t.ranges.len() {
                t.ranges.resize(base + (TILE * TILE) as usize, Self::EMPTY);
            }
            t.ranges[base + Self::slot(key)] = map[&key];
        }
        t
    }

    #[inline(always)]
    fn slot(key: (i32, i32)) -> usize {
        (key.0.rem_euclid(TILE) * TILE + key.1.rem_euclid(TILE)) as usize
    }

    #[inline]
    fn get(&self, key: (i32, i32)) -> Option<(u32, u32)> {
        let tile = *self
            .tiles
            .get(&(key.0.div_euclid(TILE), key.1.div_euclid(TILE)))?;
        let r = self.ranges[tile as usize * (TILE * TILE) as usize + Self::slot(key)];
        (r != Self::EMPTY).then_some(r)
    }
}

fn group_by_key(mut pairs: Vec<((i32, i32), u32)>) -> (CellMap, Vec<u32>) {
    pairs.sort_unstable();
    pairs.dedup();
    let mut cells = FxHashMap::default();
    let mut items = Vec::with_capacity(pairs.len());
    let mut start = 0;
    while start < pairs.len() {
        let key = pairs[start].0;
        let mut end = start;
        while end < pairs.len() && pairs[end].0 == key {
            items.push(pairs[end].1);
            end += 1;
        }
        cells.insert(key, (start as u32, end as u32));
        start = end;
    }
    (cells, items)
}

impl GridIndex {
    /// The cell size (m) of the fine level for these segments: twice the median length.
    fn fine_cell(segments: &[Segment]) -> f64 {
        let mut lens: Vec<f64> = segments.iter().map(|s| s.len).collect();
        lens.sort_by(f64::total_cmp);
        (2.0 * lens[lens.len() / 2]).clamp(2.0, 25.0)
    }

    /// `cell` or, when a grid of it would be too large to build ([`MAX_VISITS`]), the
    /// smallest power-of-two multiple that is not. Any cell size gives exact answers; larger
    /// cells only hold more candidates.
    fn bounded_cell(segments: &[Segment], cell: f64, band: f64) -> f64 {
        // Per segment, up to MAX_VISITS_PER_SEGMENT, but at most MAX_TOTAL_VISITS in all (a
        // course of a million 1 cm segments would otherwise visit 2e9 cells); a segment
        // visits at least 81 cells whatever the cell size, so the cap never goes below that.
        let n = segments.len() as f64;
        let budget = MAX_VISITS.max(
            (MAX_VISITS_PER_SEGMENT * n).min(MAX_TOTAL_VISITS.max(MIN_VISITS_PER_SEGMENT * n)),
        );
        let mut cell = cell;
        let mut last = f64::INFINITY;
        loop {
            let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
            let n = ((band + 2.0 * half_diag) / cell).ceil() + 1.0;
            let visits: f64 = segments
                .iter()
                .map(|s| {
                    ((s.dx.abs() / cell).ceil() + 2.0 * n + 2.0)
                        * ((s.dy.abs() / cell).ceil() + 2.0 * n + 2.0)
                })
                .sum();
            // Coarser cells no longer help (the floor per segment): take this size.
            if visits <= budget || visits >= last {
                return cell;
            }
            last = visits;
            cell *= 2.0;
        }
    }

    /// A grid of `cell`-sized cells, with nearest-candidate lists for the cells within `band`
    /// (m) of the course.
    fn build(segments: &[Segment], cell: f64, band: f64) -> Self {
        let inv_cell = 1.0 / cell;
        let key = |v: f64| floor_i32(v * inv_cell);
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        let mut pairs: Vec<((i32, i32), u32)> = Vec::new();
        // Cells near the course, each with the bound U described below (squared for now).
        let mut bound: FxHashMap<(i32, i32), f64> = FxHashMap::default();
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        let nb = (band * inv_cell).ceil() as i32 + 1;
        for (k, s) in segments.iter().enumerate() {
            let (x0, x1) = (s.ax.min(s.ax + s.dx), s.ax.max(s.ax + s.dx));
            let (y0, y1) = (s.ay.min(s.ay + s.dy), s.ay.max(s.ay + s.dy));
            let (i0, i1, j0, j1) = (key(x0), key(x1), key(y0), key(y1));
            lo = (lo.0.min(i0), lo.1.min(j0));
            hi = (hi.0.max(i1), hi.1.max(j1));
            for i in (i0 - nb)..=(i1 + nb) {
                for j in (j0 - nb)..=(j1 + nb) {
                    let cx = (i as f64 + 0.5) * cell;
                    let cy = (j as f64 + 0.5) * cell;
                    let (d2, _) = s.dist2(cx, cy);
                    // Conservative: a segment that meets the cell is within half a diagonal
                    // of its centre.
                    if d2 <= half_diag * half_diag * (1.0 + 1e-9) {
                        pairs.push(((i, j), k as u32));
                    }
                    if d2 <= band * band {
                        bound.entry((i, j)).or_insert(f64::INFINITY);
                    }
                }
            }
        }
        let (cells, items) = group_by_key(pairs);
        let mut index = Self {
            cell,
            inv_cell,
            cells,
            items,
            near: TiledCells::default(),
            near_items: Vec::new(),
            lo,
            hi,
        };
        // Nearest candidates of the cells within the band of the course, in two sweeps over
        // (segment, nearby cell) pairs. A cell's bound U is the least, over segments, of the
        // largest corner distance: for any one segment s, dist(s, p) is convex in p, so its
        // maximum over the cell is at a corner, and U bounds d(p) for every p of the cell. A
        // segment can be nearest to some p of the cell only if it comes within U of the cell.
        // Every such segment is within the band + 2 half-diagonals of the cell centre, so the
        // neighbourhood below visits all of them.
        let reach = band + 2.0 * half_diag;
        let nr = (reach * inv_cell).ceil() as i32 + 1;
        let neighbourhood = |s: Segment| {
            let (i0, i1) = (
                key(s.ax.min(s.ax + s.dx)) - nr,
                key(s.ax.max(s.ax + s.dx)) + nr,
            );
            let (j0, j1) = (
                key(s.ay.min(s.ay + s.dy)) - nr,
                key(s.ay.max(s.ay + s.dy)) + nr,
            );
            (i0..=i1)
                .flat_map(move |i| (j0..=j1).map(move |j| (i, j)))
                .filter(move |&(i, j)| {
                    let (cx, cy) = ((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell);
                    s.dist2(cx, cy).0 <= reach * reach
                })
        };
        for s in segments {
            for (i, j) in neighbourhood(*s) {
                if let Some(u) = bound.get_mut(&(i, j)) {
                    let (x0, y0) = (i as f64 * cell, j as f64 * cell);
                    let corners = [
                        (x0, y0),
                        (x0 + cell, y0),
                        (x0, y0 + cell),
                        (x0 + cell, y0 + cell),
                    ];
                    let m = corners
                        .iter()
                        .map(|&(x, y)| s.dist2(x, y).0)
                        .fold(0.0, f64::max);
                    *u = u.min(m);
                }
            }
        }
        for u in bound.values_mut() {
            *u = u.sqrt() * (1.0 + 1e-9) + 1e-9;
        }
        let mut near_pairs = Vec::new();
        for (k, s) in segments.iter().enumerate() {
            for (i, j) in neighbourhood(*s) {
                if let Some(&u) = bound.get(&(i, j)) {
                    let (x0, y0) = (i as f64 * cell, j as f64 * cell);
                    if segment_box_distance(s, x0, y0, x0 + cell, y0 + cell) <= u {
                        near_pairs.push(((i, j), k as u32));
                    }
                }
            }
        }
        let (near, near_items) = group_by_key(near_pairs);
        index.near = TiledCells::from_map(&near);
        index.near_items = near_items;
        index
    }

    #[inline]
    fn cell_items(&self, i: i32, j: i32) -> &[u32] {
        match self.cells.get(&(i, j)) {
            Some(&(a, b)) => &self.items[a as usize..b as usize],
            None => &[],
        }
    }

    #[inline]
    fn key(&self, v: f64) -> i32 {
        floor_i32(v * self.inv_cell)
    }

    #[inline]
    fn cell_key(&self, x: f64, y: f64) -> (i32, i32) {
        (self.key(x), self.key(y))
    }

    /// Candidates for the nearest segment of any point of the cell, when the cell is near the
    /// course.
    #[inline]
    fn near_candidates(&self, key: (i32, i32)) -> Option<&[u32]> {
        self.near
            .get(key)
            .map(|(a, b)| &self.near_items[a as usize..b as usize])
    }

    /// (squared distance, t, segment) of the nearest segment from the point's candidate
    /// list, when its cell has one; lowest index on ties.
    #[inline]
    fn near_nearest(&self, segs: &[Segment], px: f64, py: f64) -> Option<(f64, f64, usize)> {
        self.near_candidates(self.cell_key(px, py))
            .map(|c| best_of(segs, c.iter().copied(), px, py))
    }

    /// (squared distance, t, segment) of the nearest segment by a ring search over the
    /// cells; lowest index on ties.
    fn ring_nearest(&self, segs: &[Segment], px: f64, py: f64) -> (f64, f64, usize) {
        let (ci, cj) = (self.key(px), self.key(py));
        let mut best = (f64::INFINITY, 0.0, usize::MAX);
        let consider = |items: &[u32], best: &mut (f64, f64, usize)| {
            let b = best_of(segs, items.iter().copied(), px, py);
            if b.0 < best.0 || (b.0 == best.0 && b.2 < best.2) {
                *best = b;
            }
        };
        // Rings beyond this many cells: brute force is cheaper than the ring walk.
        const MAX_RINGS: i32 = 12;
        for r in 0..=MAX_RINGS {
            if r == 0 {
                consider(self.cell_items(ci, cj), &mut best);
            } else {
                for i in (ci - r)..=(ci + r) {
                    consider(self.cell_items(i, cj - r), &mut best);
                    consider(self.cell_items(i, cj + r), &mut best);
                }
                for j in (cj - r + 1)..=(cj + r - 1) {
                    consider(self.cell_items(ci - r, j), &mut best);
                    consider(self.cell_items(ci + r, j), &mut best);
                }
            }
            // Everything outside the visited square is at least `margin` away.
            let x_lo = (ci - r) as f64 * self.cell;
            let x_hi = (ci + r + 1) as f64 * self.cell;
            let y_lo = (cj - r) as f64 * self.cell;
            let y_hi = (cj + r + 1) as f64 * self.cell;
            let margin = (px - x_lo).min(x_hi - px).min(py - y_lo).min(y_hi - py);
            if best.2 != usize::MAX && best.0 <= margin * margin {
                return best;
            }
            let covers_all = ci - r <= self.lo.0
                && ci + r >= self.hi.0
                && cj - r <= self.lo.1
                && cj + r >= self.hi.1;
            if covers_all && best.2 != usize::MAX {
                return best;
            }
        }
        best_of(segs, 0..segs.len() as u32, px, py)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wiggly(n: usize, step: f64) -> CourseFile {
        // A winding road with long and short segments, curves and a near self-approach.
        let mut pts = Vec::new();
        let mut h: f64 = 0.0;
        let (mut x, mut y) = (0.0, 0.0);
        for i in 0..n {
            pts.push([x, y]);
            h += 0.08 * ((i as f64) * 0.05).sin();
            let s = if i % 17 == 0 { step * 15.0 } else { step };
            x += s * h.cos();
            y += s * h.sin();
        }
        CourseFile::new(pts, vec![[30.0, 1.0]])
    }

    #[test]
    fn obstacles_in_station_order() {
        let f = CourseFile::new(
            vec![[0.0, 0.0], [100.0, 0.0]],
            vec![[70.0, 0.0], [20.0, 0.5]],
        );
        let c = Course::new(f).unwrap();
        assert_eq!(c.next_obstacle_after(0.0), Some(1));
        assert_eq!(c.next_obstacle_after(20.0), Some(0)); // strictly greater
        assert_eq!(c.next_obstacle_after(69.9), Some(0));
        assert_eq!(c.next_obstacle_after(70.0), None);
        assert_eq!(c.obstacle_stations(), vec![70.0, 20.0]);
    }

    #[test]
    fn obstacle_diameter_can_change() {
        let c = Course::new(CourseFile::new(
            vec![[0.0, 0.0], [100.0, 0.0]],
            vec![[50.0, 0.0]],
        ))
        .unwrap();
        let w = c.with_obstacle_diameter(2.0).unwrap();
        assert_eq!(w.obstacle_diameter(), 2.0);
        assert_eq!(w.nearest(10.0, 3.0), c.nearest(10.0, 3.0));
        assert_eq!(w.obstacle_stations(), c.obstacle_stations());
        assert!(c.with_obstacle_diameter(0.0).is_err());
    }

    #[test]
    fn a_run_out_continues_the_last_segment_and_changes_nothing_before_it() {
        // A winding course ending in a 2 m segment, then a zero-length one (a repeated point).
        let mut f = wiggly(300, 2.0);
        let end = *f.centerline.last().unwrap();
        f.centerline.push(end);
        let c = Course::new(f).unwrap();
        let r = c.with_run_out(50.0).unwrap();
        assert!((r.length() - c.length() - 50.0).abs() < 1e-9);
        assert_eq!(r.obstacle_stations(), c.obstacle_stations());
        let (p, h) = c.point_at(c.length());
        let (ux, uy) = (h.cos(), h.sin());
        // Along the continuation, 0.4 m to the left: 0.4 m off (the old course said the
        // distance to its end point) at stations past the end.
        for k in 1..40 {
            let s = k as f64;
            let (x, y) = (p[0] + s * ux - 0.4 * uy, p[1] + s * uy + 0.4 * ux);
            let n = r.nearest(x, y);
            assert!(
                (n.distance - 0.4).abs() < 1e-9 && n.lateral > 0.0,
                "{s}: {n:?}"
            );
            assert!((n.station - c.length() - s).abs() < 1e-9, "{s}: {n:?}");
            assert!(c.nearest(x, y).distance > s - 1e-9);
            assert_eq!(n, r.nearest_brute_force(x, y));
        }
        // Everywhere else, bit for bit the same answers, through the index and in batches.
        let mut state = 7u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut same, mut xs, mut ys) = (0, Vec::new(), Vec::new());
        for _ in 0..20_000 {
            let (x, y) = (-50.0 + 700.0 * rnd(), -300.0 + 700.0 * rnd());
            let (a, b) = (c.nearest(x, y), r.nearest(x, y));
            if b.segment < c.segment_count() {
                assert_eq!(a, b, "({x}, {y})");
                xs.push(x);
                ys.push(y);
                same += 1;
            } else {
                assert!(b.distance < a.distance, "({x}, {y}): {a:?} {b:?}");
            }
        }
        assert!(same > 15_000, "{same}");
        let (mut da, mut db) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        c.distance2_batch(&xs, &ys, &mut da);
        r.distance2_batch(&xs, &ys, &mut db);
        assert_eq!(da, db);
        assert!(c.with_run_out(0.0).is_err() && c.with_run_out(f64::NAN).is_err());
    }

    #[test]
    fn batch_gives_infinity_for_nan_points_like_brute_force() {
        let c = Course::new(wiggly(200, 2.0)).unwrap();
        for xs in [[f64::NAN, 10.0, 11.0], [10.0, f64::NAN, 11.0]] {
            let ys = [0.5, 0.7, 0.9];
            let mut out = [0.0; 3];
            c.distance2_batch(&xs, &ys, &mut out);
            for i in 0..3 {
                assert_eq!(out[i].sqrt(), c.nearest_brute_force(xs[i], ys[i]).distance);
            }
            assert!(out.iter().any(|d| d.is_infinite()));
        }
    }

    #[test]
    fn far_points_get_brute_forces_answer_without_panicking() {
        // A simulation with a step of 1e308 s put the car where every squared distance
        // overflows to NaN; the index then picked no segment and indexed past the end.
        let c = Course::new(wiggly(50, 2.0)).unwrap();
        for (x, y) in [
            (1e300, 1e300),
            (-1e308, 1e308),
            (f64::MAX, 0.0),
            (0.0, -f64::MAX),
            (f64::INFINITY, 0.0),
        ] {
            let (a, b) = (c.nearest(x, y), c.nearest_brute_force(x, y));
            assert_eq!(
                (a.segment, a.distance.to_bits(), a.station.to_bits()),
                (b.segment, b.distance.to_bits(), b.station.to_bits()),
                "({x}, {y})"
            );
            let mut out = [0.0; 2];
            c.distance2_batch(&[x, x], &[y, y], &mut out);
            assert_eq!(out[0].sqrt().to_bits(), b.distance.to_bits());
        }
    }

    #[test]
    fn index_size_is_bounded_whatever_the_geometry() {
        // A 1e8 m diagonal segment covers 1.6e13 cells of 25 m (before: hours and terabytes);
        // the cell size now grows until the grid is within its budget.
        let f = CourseFile::new(
            vec![[0.0, 0.0], [5.0, 0.0], [1e8 * 0.7, 1e8 * 0.7], [-1e8, 1e8]],
            vec![[2.0, 0.0]],
        );
        let c = Course::new(f).unwrap();
        for index in [&c.index, c.coarse()] {
            let size = index.items.len()
                + index.near_items.len()
                + index.near.ranges.len()
                + index.cells.len();
            assert!(size as f64 <= 4.0 * MAX_VISITS, "{size} entries");
        }
        for (x, y) in [(1.0, 0.5), (3e7, 3e7 + 4.0), (-5e7, 9e7), (1e9, -1e9)] {
            assert_eq!(c.nearest(x, y), c.nearest_brute_force(x, y), "({x}, {y})");
        }
        // Coordinates beyond any local frame are refused with a reason.
        let e = Course::new(CourseFile::new(
            vec![[0.0, 0.0], [1e308, 0.0], [1e308, 1e308]],
            vec![],
        ))
        .unwrap_err();
        assert!(
            e.to_string().contains("more than 1e8 m from the origin"),
            "{e}"
        );
    }

    #[test]
    fn a_course_of_many_short_segments_keeps_a_bounded_index_and_exact_answers() {
        // 150,000 segments of 2 cm: past the total cap on the index's build (before it,
        // 2,000 visits per segment: a million such segments took 2 GB and minutes to index).
        let c = Course::new(wiggly(150_001, 0.02)).unwrap();
        let budget = MAX_TOTAL_VISITS;
        let cell = GridIndex::bounded_cell(&c.segments, c.index.cell, NEAR_BAND);
        assert_eq!(cell, c.index.cell);
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        let n = ((NEAR_BAND + 2.0 * half_diag) / cell).ceil() + 1.0;
        let per = (2.0 * n + 3.0) * (2.0 * n + 3.0);
        assert!(per * 150_000.0 <= budget * 1.5, "{per} visits per segment");
        let mut r = 0x9e3779b97f4a7c15u64;
        let mut next = || {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            (r >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let base = c.centerline()[(next() * 150_000.0) as usize];
            let spread = [2.0, 20.0, 300.0][(next() * 3.0) as usize];
            let (x, y) = (
                base[0] + (next() - 0.5) * spread,
                base[1] + (next() - 0.5) * spread,
            );
            assert_eq!(c.nearest(x, y), c.nearest_brute_force(x, y));
            let xs: Vec<f64> = (0..30).map(|i| x + i as f64 * 0.4).collect();
            let ys = vec![y; 30];
            let mut out = vec![0.0; 30];
            c.distance2_batch(&xs, &ys, &mut out);
            for i in 0..30 {
                assert_eq!(out[i].sqrt(), c.nearest_brute_force(xs[i], ys[i]).distance);
            }
        }
    }

    #[test]
    fn rejects_bad_courses() {
        assert!(Course::new(CourseFile::new(vec![[0.0, 0.0]], vec![])).is_err());
        assert!(Course::new(CourseFile::new(vec![[0.0, 0.0], [0.0, 0.0]], vec![])).is_err());
        assert!(Course::new(CourseFile::new(vec![[0.0, 0.0], [f64::NAN, 0.0]], vec![])).is_err());
        let mut f = CourseFile::new(vec![[0.0, 0.0], [1.0, 0.0]], vec![]);
        f.lane_width = -1.0;
        assert!(Course::new(f).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn index_equals_brute_force(
            n in 2usize..400, step in 0.3f64..30.0,
            pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 50),
            spread in prop_oneof![Just(5.0), Just(50.0), Just(2000.0)],
        ) {
            let c = Course::new(wiggly(n, step)).unwrap();
            for (u, v) in pts {
                // Points near a random centre-line vertex, or anywhere.
                let base = c.centerline()[((u + 1.0) * 0.5 * (n - 1) as f64) as usize];
                let (x, y) = (base[0] + u * spread, base[1] + v * spread);
                let a = c.nearest(x, y);
                let b = c.nearest_brute_force(x, y);
                prop_assert_eq!(a, b);
                // A small group around the point, and a line of points as the previews of one
                // turn rate, longer than one run of the batch.
                let mut xs: Vec<f64> = (0..9).map(|i| x + (i as f64 - 4.0) * 0.7).collect();
                let mut ys: Vec<f64> = (0..9).map(|i| y + ((i * 7) % 9) as f64 * 0.3).collect();
                let step = 0.02 * spread.min(100.0);
                xs.extend((0..40).map(|i| x + i as f64 * step * v));
                ys.extend((0..40).map(|i| y + i as f64 * step * u));
                let mut out = vec![0.0; xs.len()];
                c.distance2_batch(&xs, &ys, &mut out);
                for i in 0..xs.len() {
                    let bf = c.nearest_brute_force(xs[i], ys[i]);
                    prop_assert_eq!(out[i].sqrt(), bf.distance);
                }
            }
        }
    }
}
