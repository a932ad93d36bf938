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
    index: GridIndex,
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
        for (i, p) in file.centerline.iter().chain(file.obstacles.iter()).enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(ModelError::Course(format!("point {i} ({}, {}) is not finite", p[0], p[1])));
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
        let index = GridIndex::build(&segments);
        let mut course = Self {
            file,
            segments,
            length: station,
            index,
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
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
        let file: CourseFile = serde_json::from_str(&text).map_err(|e| {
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
            ModelError::parse(path, line_of_key(&text, &key), None, e.to_string())
        })
    }

    /// Writes the course file as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let json = serde_json::to_string_pretty(&self.file).expect("course file serialises");
        std::fs::write(path, json + "\n").map_err(|e| ModelError::io(path, e))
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
        let k = self.obstacle_stations_sorted.partition_point(|&s| s <= station);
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
        let t = if seg.len > 0.0 { ((s - seg.station0) / seg.len).clamp(0.0, 1.0) } else { 0.0 };
        ([seg.ax + t * seg.dx, seg.ay + t * seg.dy], seg.dy.atan2(seg.dx))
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
        let (d2, t, k) = self.index.nearest(&self.segments, x, y);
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

    /// Squared distances to the centre line of many points that lie close together (such as
    /// the preview positions of one decision), written into `out`. Exactly equal to the
    /// squared distance of [`Course::nearest`] for each point.
    ///
    /// One index query for the group's centre yields a candidate set that must contain the
    /// nearest segment of every point in the group; each point is then checked against the
    /// candidates only.
    pub fn distance2_batch(&self, xs: &[f64], ys: &[f64], scratch: &mut Vec<u32>, out: &mut [f64]) {
        debug_assert!(xs.len() == ys.len() && xs.len() == out.len());
        if xs.is_empty() {
            return;
        }
        let (mut lx, mut hx, mut ly, mut hy) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (&x, &y) in xs.iter().zip(ys) {
            lx = lx.min(x);
            hx = hx.max(x);
            ly = ly.min(y);
            hy = hy.max(y);
        }
        let (cx, cy) = (0.5 * (lx + hx), 0.5 * (ly + hy));
        let h = 0.5 * ((hx - lx).hypot(hy - ly));
        let (d2c, _, _) = self.index.nearest(&self.segments, cx, cy);
        // Any point p of the group has |p - c| <= h, so its nearest segment lies within
        // d(c) + 2h of c. The margin covers rounding in the bound.
        let r = d2c.sqrt() + 2.0 * h;
        let r = r + 1e-9 * (1.0 + r);
        self.index.within(&self.segments, cx, cy, r, scratch);
        for ((&x, &y), o) in xs.iter().zip(ys).zip(out.iter_mut()) {
            let mut best = (f64::INFINITY, u32::MAX);
            for &k in scratch.iter() {
                let (d2, _) = self.segments[k as usize].dist2(x, y);
                if d2 < best.0 || (d2 == best.0 && k < best.1) {
                    best = (d2, k);
                }
            }
            *o = best.0;
        }
    }
}

/// Line (1-based) of the first occurrence of `"key"` in a JSON text, or 1.
fn line_of_key(text: &str, key: &str) -> u64 {
    let pat = format!("\"{key}\"");
    match text.find(&pat) {
        Some(pos) => 1 + text[..pos].matches('\n').count() as u64,
        None => 1,
    }
}

/// Uniform grid over the plane; each cell lists the segments that may intersect it.
#[derive(Debug, Clone)]
struct GridIndex {
    cell: f64,
    inv_cell: f64,
    cells: FxHashMap<(i32, i32), (u32, u32)>,
    items: Vec<u32>,
    /// Cell range covering every segment: beyond it a ring search has seen everything.
    lo: (i32, i32),
    hi: (i32, i32),
}

impl GridIndex {
    fn build(segments: &[Segment]) -> Self {
        let mut lens: Vec<f64> = segments.iter().map(|s| s.len).collect();
        lens.sort_by(f64::total_cmp);
        let median = lens[lens.len() / 2];
        let cell = (2.0 * median).clamp(4.0, 50.0);
        let inv_cell = 1.0 / cell;
        let key = |v: f64| (v * inv_cell).floor().clamp(-1e9, 1e9) as i32;
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        let mut pairs: Vec<((i32, i32), u32)> = Vec::new();
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for (k, s) in segments.iter().enumerate() {
            let (x0, x1) = (s.ax.min(s.ax + s.dx), s.ax.max(s.ax + s.dx));
            let (y0, y1) = (s.ay.min(s.ay + s.dy), s.ay.max(s.ay + s.dy));
            let (i0, i1, j0, j1) = (key(x0), key(x1), key(y0), key(y1));
            lo = (lo.0.min(i0), lo.1.min(j0));
            hi = (hi.0.max(i1), hi.1.max(j1));
            for i in i0..=i1 {
                for j in j0..=j1 {
                    // Conservative: a segment that meets the cell is within half a diagonal of
                    // its centre.
                    let cx = (i as f64 + 0.5) * cell;
                    let cy = (j as f64 + 0.5) * cell;
                    let (d2, _) = s.dist2(cx, cy);
                    if d2 <= half_diag * half_diag * (1.0 + 1e-9) {
                        pairs.push(((i, j), k as u32));
                    }
                }
            }
        }
        pairs.sort_unstable();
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
        Self { cell, inv_cell, cells, items, lo, hi }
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
        (v * self.inv_cell).floor().clamp(-1e9, 1e9) as i32
    }

    /// (squared distance, t, segment) of the nearest segment; lowest index on ties.
    fn nearest(&self, segs: &[Segment], px: f64, py: f64) -> (f64, f64, usize) {
        let (ci, cj) = (self.key(px), self.key(py));
        let mut best = (f64::INFINITY, 0.0, usize::MAX);
        let consider = |k: u32, best: &mut (f64, f64, usize)| {
            let (d2, t) = segs[k as usize].dist2(px, py);
            let k = k as usize;
            if d2 < best.0 || (d2 == best.0 && k < best.2) {
                *best = (d2, t, k);
            }
        };
        // Rings beyond this many cells: brute force is cheaper than the ring walk.
        const MAX_RINGS: i32 = 8;
        for r in 0..=MAX_RINGS {
            if r == 0 {
                for &k in self.cell_items(ci, cj) {
                    consider(k, &mut best);
                }
            } else {
                for i in (ci - r)..=(ci + r) {
                    for &k in self.cell_items(i, cj - r).iter().chain(self.cell_items(i, cj + r)) {
                        consider(k, &mut best);
                    }
                }
                for j in (cj - r + 1)..=(cj + r - 1) {
                    for &k in self.cell_items(ci - r, j).iter().chain(self.cell_items(ci + r, j)) {
                        consider(k, &mut best);
                    }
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
            let covers_all = ci - r <= self.lo.0 && ci + r >= self.hi.0 && cj - r <= self.lo.1 && cj + r >= self.hi.1;
            if covers_all && best.2 != usize::MAX {
                return best;
            }
        }
        let mut best = (f64::INFINITY, 0.0, usize::MAX);
        for k in 0..segs.len() as u32 {
            consider(k, &mut best);
        }
        best
    }

    /// Segment indices (sorted, unique) that may lie within `r` of (px, py): a superset of
    /// those that do.
    fn within(&self, segs: &[Segment], px: f64, py: f64, r: f64, out: &mut Vec<u32>) {
        out.clear();
        let (i0, i1) = (self.key(px - r), self.key(px + r));
        let (j0, j1) = (self.key(py - r), self.key(py + r));
        let cells = (i1 as i64 - i0 as i64 + 1) * (j1 as i64 - j0 as i64 + 1);
        if cells > 4 * segs.len() as i64 {
            out.extend(0..segs.len() as u32);
            return;
        }
        for i in i0..=i1 {
            for j in j0..=j1 {
                out.extend_from_slice(self.cell_items(i, j));
            }
        }
        out.sort_unstable();
        out.dedup();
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
        let f = CourseFile::new(vec![[0.0, 0.0], [100.0, 0.0]], vec![[70.0, 0.0], [20.0, 0.5]]);
        let c = Course::new(f).unwrap();
        assert_eq!(c.next_obstacle_after(0.0), Some(1));
        assert_eq!(c.next_obstacle_after(20.0), Some(0)); // strictly greater
        assert_eq!(c.next_obstacle_after(69.9), Some(0));
        assert_eq!(c.next_obstacle_after(70.0), None);
        assert_eq!(c.obstacle_stations(), vec![70.0, 20.0]);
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
            let mut scratch = Vec::new();
            for (u, v) in pts {
                // Points near a random centre-line vertex, or anywhere.
                let base = c.centerline()[((u + 1.0) * 0.5 * (n - 1) as f64) as usize];
                let (x, y) = (base[0] + u * spread, base[1] + v * spread);
                let a = c.nearest(x, y);
                let b = c.nearest_brute_force(x, y);
                prop_assert_eq!(a, b);
                // A small group around the point, as in one decision.
                let xs: Vec<f64> = (0..9).map(|i| x + (i as f64 - 4.0) * 0.7).collect();
                let ys: Vec<f64> = (0..9).map(|i| y + ((i * 7) % 9) as f64 * 0.3).collect();
                let mut out = vec![0.0; 9];
                c.distance2_batch(&xs, &ys, &mut scratch, &mut out);
                for i in 0..9 {
                    let bf = c.nearest_brute_force(xs[i], ys[i]);
                    prop_assert_eq!(out[i].sqrt(), bf.distance);
                }
            }
        }
    }
}
