//! NGSIM vehicle trajectories (the US DOT's CSV layout) as a [`Scenario`] of straight lanes.
//!
//! NGSIM's trajectory files (US-101, I-80, Lankershim, Peachtree; public domain) have one row
//! per vehicle and frame (10 Hz) with the published columns `Vehicle_ID, Frame_ID,
//! Total_Frames, Global_Time, Local_X, Local_Y, Global_X, Global_Y, v_Length, v_Width,
//! v_Class, v_Vel, v_Acc, Lane_ID, ..., Preceding, Following, Space_Headway, Time_Headway`.
//! This reader takes a CSV with that header (names matched without regard to case; columns in
//! any order; the others are ignored) and needs `Vehicle_ID, Frame_ID, Local_X, Local_Y,
//! v_Length, v_Width, v_Vel, Lane_ID`.
//!
//! It also takes the **original header-less text files** of the NGSIM release
//! (`trajectories-0750am-0805am.txt` and the like): one row per line, the values separated by
//! white space (or commas), no header, the columns in the published order above
//! (`Vehicle_ID` first, `Lane_ID` 14th; at least 14 columns). A file whose first non-blank
//! line starts with a number is read so; otherwise the first line must be the header.
//!
//! Both are streamed (the file is never held whole); a NUL byte or a line longer than
//! [`MAX_LINE`] bytes is refused at its line.
//!
//! - **Units**: feet, feet per second; converted to metres (x 0.3048).
//! - **Frame**: `Local_Y` runs along the road (the direction of travel), `Local_X` across it
//!   from the left edge, to the right. The model's frame is `x = Local_Y`, `y = -Local_X`
//!   (travel along +x, left is +y, right-handed), so a straight road.
//! - **Reference point**: `Local_X, Local_Y` is the front centre; the model's state is the car
//!   centre, `L/2` behind it along the heading.
//! - **Heading** from the smoothed track: the front positions are smoothed by a centred
//!   moving average over `smooth` frames (truncated at the ends), and the heading is the
//!   direction of the smoothed track's central difference over the same half window; where the
//!   smoothed track moves less than 5 cm over it (a stopped car) the previous heading is kept
//!   (0, along the road, before the first move).
//! - **Time**: `t = Frame_ID * 0.1 s`; a vehicle's rows are taken in frame order, and a frame
//!   given twice for one vehicle is an error naming both lines.
//! - **Lanes**: lane `k` (`Lane_ID`, 1 = leftmost, at most [`MAX_LANE`]) is a straight lanelet between
//!   `y = -(k-1) w` and `y = -k w` (`w` the site's lane width, 12 ft = 3.66 m on US-101 and
//!   I-80) over the recorded stretch plus margins; adjacent lanes are linked. Each state's lane
//!   is its `Lane_ID` ([`crate::commonroad::Obstacle::lane_hint`]).
//!
//! The result is a [`Scenario`] whose obstacles are the vehicles, so everything built on
//! CommonRoad files (courses, fits, road users, predictions) works on it unchanged.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::commonroad::{center_line, Lanelet, Obstacle, ObstacleState, Scenario};
use crate::error::{Result, ScenarioError};
use crate::guard::Guarded;

/// The highest `Lane_ID` taken (each lane up to the highest becomes a lanelet).
pub const MAX_LANE: i64 = 1000;

/// The longest line taken (bytes).
pub const MAX_LINE: u64 = 1 << 20;

/// The farthest a position may lie from the origin (m), as for a course file.
pub const MAX_COORDINATE: f64 = riskfield_model::course::MAX_COORDINATE;

/// The highest speed taken (m/s).
pub const MAX_SPEED: f64 = 1000.0;

/// Where each needed column stands in the header-less layout (0-based).
pub const TXT_POSITIONS: [usize; 8] = [0, 1, 4, 5, 8, 9, 11, 13];

/// `s` cut to at most 40 characters for a message.
fn clip(s: &str) -> String {
    match s.char_indices().nth(40) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s.to_string(),
    }
}

/// Feet to metres.
pub const FOOT: f64 = 0.3048;

/// NGSIM's frame period (s).
pub const FRAME_DT: f64 = 0.1;

/// The columns this reader needs.
pub const COLUMNS: [&str; 8] = [
    "Vehicle_ID",
    "Frame_ID",
    "Local_X",
    "Local_Y",
    "v_Length",
    "v_Width",
    "v_Vel",
    "Lane_ID",
];

/// Options of [`read`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NgsimOptions {
    /// Lane width of the site (m).
    pub lane_width: f64,
    /// Smoothing window of the heading (frames, >= 1).
    pub smooth: usize,
}

impl Default for NgsimOptions {
    fn default() -> Self {
        NgsimOptions {
            lane_width: 12.0 * FOOT,
            smooth: 5,
        }
    }
}

struct Row {
    frame: i64,
    x: f64,
    y: f64,
    v: f64,
    lane: i64,
    line: u64,
}

/// Reads the NGSIM file (CSV with header, or the header-less text) at `path`, streaming.
pub fn read(path: &Path, opts: NgsimOptions) -> Result<Scenario> {
    let file = std::fs::File::open(path).map_err(|e| ScenarioError::io(path, e))?;
    if file.metadata().map(|m| m.is_dir()).unwrap_or(false) {
        return Err(ScenarioError::File {
            path: path.into(),
            message: "is a folder, not an NGSIM file".into(),
        });
    }
    parse_reader(BufReader::with_capacity(1 << 16, file), path, opts)
}

/// Parses NGSIM `text` (named `path` in messages).
pub fn parse(text: &[u8], path: &Path, opts: NgsimOptions) -> Result<Scenario> {
    parse_reader(text, path, opts)
}

/// One row's values, in [`COLUMNS`] order, as text.
type Cells<'a> = [&'a str; 8];

/// Parses NGSIM data streamed from `input` (named `path` in messages): the CSV with header or
/// the header-less text (module docs).
pub fn parse_reader<R: BufRead>(input: R, path: &Path, opts: NgsimOptions) -> Result<Scenario> {
    let at = |line: u64, column: usize, message: String| ScenarioError::At {
        path: path.into(),
        line: line as usize,
        column,
        message,
    };
    if !(opts.lane_width.is_finite() && opts.lane_width > 0.0 && opts.lane_width < 100.0) {
        return Err(ScenarioError::File {
            path: path.into(),
            message: format!(
                "lane width {} m must be a positive number below 100",
                opts.lane_width
            ),
        });
    }
    let mut input = Guarded::new(input, b"\n", MAX_LINE, "line");
    let track = input.tracker();
    let guard_err = |e: std::io::Error| {
        let fault = track.borrow().fault().cloned();
        match fault {
            Some((l, c, m)) => at(l as u64, c, m),
            None => ScenarioError::io(path, e),
        }
    };
    // Header-less text when the first non-blank byte starts a number.
    let headerless = loop {
        let buf = input.fill_buf().map_err(guard_err)?;
        if buf.is_empty() {
            break false;
        }
        match buf.iter().position(|b| !b.is_ascii_whitespace()) {
            Some(i) => {
                break buf[i].is_ascii_digit() || buf[i] == b'-' || buf[i] == b'+' || buf[i] == b'.'
            }
            None => {
                let n = buf.len();
                input.consume(n);
            }
        }
    };
    let mut b = Builder {
        vehicles: Vec::new(),
        index: HashMap::new(),
    };
    let cols = if headerless {
        let mut line_no = track.borrow().line_col(track.borrow().consumed()).0 as u64;
        let mut line = String::new();
        loop {
            line.clear();
            let n = input.read_line(&mut line).map_err(|e| {
                if e.kind() == std::io::ErrorKind::InvalidData && track.borrow().fault().is_none() {
                    at(line_no, 1, "not UTF-8 text".into())
                } else {
                    guard_err(e)
                }
            })?;
            if n == 0 {
                break;
            }
            let t = line.trim();
            if !t.is_empty() {
                let fields: Vec<&str> = t
                    .split(|c: char| c.is_whitespace() || c == ',')
                    .filter(|f| !f.is_empty())
                    .collect();
                if fields.len() < 14 {
                    return Err(at(line_no, 1, format!("{} value(s); the header-less NGSIM layout has at least 14 (Vehicle_ID ... Lane_ID)", fields.len())));
                }
                let cells: Cells<'_> = std::array::from_fn(|k| fields[TXT_POSITIONS[k]]);
                b.push(&cells, &TXT_POSITIONS, line_no, &at)?;
            }
            line_no += 1;
        }
        TXT_POSITIONS
    } else {
        parse_csv(&mut input, &mut b, &at, &guard_err)?
    };
    finish(b, &cols, path, opts, &at)
}

struct Builder {
    vehicles: Vec<(String, f64, f64, Vec<Row>)>,
    index: HashMap<String, usize>,
}

impl Builder {
    /// Adds the row at `line` whose needed cells are `cell` (standing in columns `cols`).
    fn push<F: Fn(u64, usize, String) -> ScenarioError>(
        &mut self,
        cell: &Cells<'_>,
        cols: &[usize; 8],
        line: u64,
        at: &F,
    ) -> Result<()> {
        let num = |k: usize| -> Result<f64> {
            let c = cell[k];
            match c.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(at(
                    line,
                    cols[k] + 1,
                    format!("{} = {:?} is not a finite number", COLUMNS[k], clip(c)),
                )),
            }
        };
        let int = |k: usize| -> Result<i64> {
            let c = cell[k];
            c.parse::<i64>().map_err(|_| {
                at(
                    line,
                    cols[k] + 1,
                    format!("{} = {:?} is not an integer", COLUMNS[k], clip(c)),
                )
            })
        };
        let id = cell[0];
        if id.is_empty() {
            return Err(at(line, cols[0] + 1, "Vehicle_ID is empty".into()));
        }
        let frame = int(1)?;
        if frame.abs() > 1_000_000_000_000 {
            return Err(at(
                line,
                cols[1] + 1,
                format!("Frame_ID = {frame} is beyond 1e12"),
            ));
        }
        let (lx, ly) = (num(2)?, num(3)?);
        for (k, v) in [(2, lx), (3, ly)] {
            if v.abs() * FOOT > MAX_COORDINATE {
                return Err(at(
                    line,
                    cols[k] + 1,
                    format!(
                        "{} = {v:e} ft is more than {MAX_COORDINATE:e} m from the origin",
                        COLUMNS[k]
                    ),
                ));
            }
        }
        let (len, wid) = (num(4)?, num(5)?);
        for (k, v) in [(4, len), (5, wid)] {
            if !(v > 0.0 && v * FOOT <= 1000.0) {
                return Err(at(
                    line,
                    cols[k] + 1,
                    format!("{} = {v} must be positive and at most 1000 m", COLUMNS[k]),
                ));
            }
        }
        let v = num(6)?;
        if v < 0.0 {
            return Err(at(line, cols[6] + 1, format!("v_Vel = {v} is negative")));
        }
        if v * FOOT > MAX_SPEED {
            return Err(at(
                line,
                cols[6] + 1,
                format!("v_Vel = {v:e} ft/s is more than {MAX_SPEED} m/s"),
            ));
        }
        let lane = int(7)?;
        if lane < 1 {
            return Err(at(
                line,
                cols[7] + 1,
                format!("Lane_ID = {lane}: lanes are numbered from 1 (the leftmost)"),
            ));
        }
        if lane > MAX_LANE {
            return Err(at(
                line,
                cols[7] + 1,
                format!("Lane_ID = {lane}: more than {MAX_LANE} lanes"),
            ));
        }
        let vehicles = &mut self.vehicles;
        let slot = *self.index.entry(id.to_string()).or_insert_with(|| {
            vehicles.push((id.to_string(), len * FOOT, wid * FOOT, Vec::new()));
            vehicles.len() - 1
        });
        self.vehicles[slot].3.push(Row {
            frame,
            x: ly * FOOT,
            y: -lx * FOOT,
            v: v * FOOT,
            lane,
            line,
        });
        Ok(())
    }
}

/// Reads the CSV with header into `b`; returns where the needed columns stand.
fn parse_csv<
    R: std::io::Read,
    F: Fn(u64, usize, String) -> ScenarioError,
    G: Fn(std::io::Error) -> ScenarioError,
>(
    input: R,
    b: &mut Builder,
    at: &F,
    guard_err: &G,
) -> Result<[usize; 8]> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let csv_err = |e: csv::Error| {
        let line = e.position().map_or(0, |p| p.line());
        let msg = e.to_string();
        match e.into_kind() {
            csv::ErrorKind::Io(io) => guard_err(io),
            _ => at(line, 1, format!("malformed CSV: {msg}")),
        }
    };
    let headers: Vec<String> = rdr
        .headers()
        .map_err(csv_err)?
        .iter()
        .map(str::to_string)
        .collect();
    let mut cols = [0usize; 8];
    for (k, name) in COLUMNS.iter().enumerate() {
        let found: Vec<usize> = headers
            .iter()
            .enumerate()
            .filter(|(_, h)| h.eq_ignore_ascii_case(name))
            .map(|(i, _)| i)
            .collect();
        match found.as_slice() {
            [i] => cols[k] = *i,
            [] => {
                return Err(at(
                    1,
                    1,
                    format!(
                        "missing column {name:?} (NGSIM's layout; need {})",
                        COLUMNS.join(", ")
                    ),
                ))
            }
            [_, j, ..] => return Err(at(1, j + 1, format!("column {name:?} is given twice"))),
        }
    }
    let mut record = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_err(e)),
        }
        let line = record.position().map_or(0, |p| p.line());
        let cells: Cells<'_> = std::array::from_fn(|k| record.get(cols[k]).unwrap_or(""));
        b.push(&cells, &cols, line, at)?;
    }
    Ok(cols)
}

/// The scenario of the rows in `b`.
fn finish<F: Fn(u64, usize, String) -> ScenarioError>(
    b: Builder,
    cols: &[usize; 8],
    path: &Path,
    opts: NgsimOptions,
    at: &F,
) -> Result<Scenario> {
    let vehicles = b.vehicles;
    if vehicles.is_empty() {
        return Err(ScenarioError::File {
            path: path.into(),
            message: "no trajectory rows".into(),
        });
    }
    let (mut x_lo, mut x_hi, mut lanes) = (f64::INFINITY, f64::NEG_INFINITY, 1i64);
    let mut obstacles = Vec::with_capacity(vehicles.len());
    for (id, length, width, mut rows) in vehicles {
        rows.sort_by_key(|r| (r.frame, r.line));
        for w in rows.windows(2) {
            if w[0].frame == w[1].frame {
                return Err(at(
                    w[1].line,
                    cols[1] + 1,
                    format!(
                        "vehicle {id}: frame {} is given twice (also on line {})",
                        w[1].frame, w[0].line
                    ),
                ));
            }
        }
        let psi = headings(&rows, opts.smooth.max(1));
        let mut states = Vec::with_capacity(rows.len());
        let mut hint = Vec::with_capacity(rows.len());
        for (r, &p) in rows.iter().zip(&psi) {
            let (s, c) = p.sin_cos();
            states.push(ObstacleState {
                step: r.frame,
                x: r.x - 0.5 * length * c,
                y: r.y - 0.5 * length * s,
                psi: p,
                v: r.v,
            });
            hint.push(r.lane);
            x_lo = x_lo.min(r.x);
            x_hi = x_hi.max(r.x);
            lanes = lanes.max(r.lane);
        }
        obstacles.push(Obstacle {
            id,
            kind: "car".into(),
            dynamic: true,
            length,
            width,
            states,
            lane_hint: hint,
        });
    }
    let w = opts.lane_width;
    let (x0, x1) = (x_lo - 100.0, x_hi + 300.0);
    let lanelets = (1..=lanes)
        .map(|k| {
            let (top, bottom) = (-(k - 1) as f64 * w, -k as f64 * w);
            let left = vec![[x0, top], [x1, top]];
            let right = vec![[x0, bottom], [x1, bottom]];
            let (center, width) = center_line(&left, &right);
            Lanelet::new(
                k,
                left,
                right,
                center,
                width,
                (k > 1).then_some(k - 1),
                (k < lanes).then_some(k + 1),
            )
        })
        .collect();
    Ok(Scenario {
        path: path.into(),
        version: "NGSIM".into(),
        benchmark_id: path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned()),
        dt: FRAME_DT,
        lanelets,
        obstacles,
    })
}

/// Headings of the smoothed track (see the module docs).
fn headings(rows: &[Row], smooth: usize) -> Vec<f64> {
    let n = rows.len();
    let half = smooth / 2;
    let smoothed: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(half), (i + half).min(n - 1));
            let c = (hi - lo + 1) as f64;
            let (sx, sy) = rows[lo..=hi]
                .iter()
                .fold((0.0, 0.0), |a, r| (a.0 + r.x, a.1 + r.y));
            (sx / c, sy / c)
        })
        .collect();
    let h = half.max(1);
    let mut out = Vec::with_capacity(n);
    let mut prev = 0.0;
    for i in 0..n {
        let (a, b) = (smoothed[i.saturating_sub(h)], smoothed[(i + h).min(n - 1)]);
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        if dx.hypot(dy) >= 0.05 {
            prev = dy.atan2(dx);
        }
        out.push(prev);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv(rows: &[(u32, i64, f64, f64, f64, i64)]) -> String {
        let mut s = String::from("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway\n");
        for (id, f, lx, ly, v, lane) in rows {
            s.push_str(&format!(
                "{id},{f},3,0,{lx},{ly},0,0,15.0,6.0,2,{v},0,{lane},0,0,0,0\n"
            ));
        }
        s
    }

    #[test]
    fn converts_units_frame_and_reference_point() {
        // Vehicle 1 drives 3 ft per frame (30 ft/s) straight down lane 2 (Local_X 18 ft).
        let rows: Vec<_> = (0..6)
            .map(|k| (1, 100 + k, 18.0, 50.0 + 3.0 * k as f64, 30.0, 2))
            .collect();
        let s = parse(
            csv(&rows).as_bytes(),
            Path::new("n.csv"),
            NgsimOptions::default(),
        )
        .unwrap();
        assert_eq!((s.dt, s.lanelets.len(), s.obstacles.len()), (0.1, 2, 1));
        let o = &s.obstacles[0];
        assert!((o.length - 15.0 * FOOT).abs() < 1e-12 && (o.width - 6.0 * FOOT).abs() < 1e-12);
        let st = o.states[0];
        assert_eq!(st.step, 100);
        assert!(st.psi.abs() < 1e-12, "along the road: {}", st.psi);
        // Front at Local_Y 50 ft: the centre 7.5 ft behind it; y = -Local_X.
        assert!(
            (st.x - (50.0 - 7.5) * FOOT).abs() < 1e-9 && (st.y + 18.0 * FOOT).abs() < 1e-9,
            "{st:?}"
        );
        assert!((st.v - 30.0 * FOOT).abs() < 1e-12);
        // Lane 2's centre is 1.5 lane widths right of the left edge: y = -18 ft on 12 ft lanes.
        let l2 = s.lanelet(2).unwrap();
        assert!(
            (l2.center[0][1] + 18.0 * FOOT).abs() < 1e-9 && l2.adjacent_left == Some((1, true))
        );
        assert_eq!(o.lane_hint, vec![2; 6]);
    }

    #[test]
    fn heading_follows_the_smoothed_track_and_a_stop_keeps_it() {
        // Drifting right (Local_X grows) 1 ft per 3 ft ahead, then stopped.
        let mut rows: Vec<_> = (0..8)
            .map(|k| (7, k, 10.0 + k as f64, 3.0 * k as f64, 30.0, 1))
            .collect();
        rows.extend((8..12).map(|k| (7, k, 17.0, 21.0, 0.0, 1)));
        // Rows out of frame order are put in order.
        rows.swap(2, 5);
        let s = parse(
            csv(&rows).as_bytes(),
            Path::new("n.csv"),
            NgsimOptions::default(),
        )
        .unwrap();
        let o = &s.obstacles[0];
        let want = (-1.0f64).atan2(3.0);
        assert!(
            (o.states[3].psi - want).abs() < 1e-9,
            "{} vs {want}",
            o.states[3].psi
        );
        assert!(o.states.windows(2).all(|w| w[1].step == w[0].step + 1));
        // Stopped at the end: the heading of the last move stays.
        assert!(o.states[11].psi < -0.05, "{}", o.states[11].psi);
    }

    #[test]
    fn faults_name_line_and_column() {
        let e = |t: String| {
            parse(t.as_bytes(), Path::new("n.csv"), NgsimOptions::default())
                .unwrap_err()
                .to_string()
        };
        let ok = csv(&[(1, 1, 6.0, 0.0, 30.0, 1), (1, 2, 6.0, 3.0, 30.0, 1)]);
        let m = e(ok.replace("1,2,3,0,6,3,", "1,1,3,0,6,3,"));
        assert!(
            m.starts_with("n.csv:3:2:") && m.contains("frame 1 is given twice (also on line 2)"),
            "{m}"
        );
        let m = e(ok.replace("1,2,3,0,6,3,", "1,2,3,0,six,3,"));
        assert!(
            m.starts_with("n.csv:3:5:") && m.contains("Local_X = \"six\""),
            "{m}"
        );
        let m = e(ok.replace(",v_Vel,", ",speed,"));
        assert!(m.contains("missing column \"v_Vel\""), "{m}");
        let m = e(ok.replace(",30,0,1,", ",-30,0,1,"));
        assert!(m.contains("v_Vel = -30 is negative"), "{m}");
        let m = e(ok.replace(",30,0,1,0", ",30,0,0,0"));
        assert!(m.contains("Lane_ID = 0"), "{m}");
    }

    #[test]
    fn reads_the_header_less_text_files() {
        // The original release's layout: 18 white-space separated columns, no header.
        let rows: Vec<_> = (0..6)
            .map(|k| (1, 100 + k, 18.0, 50.0 + 3.0 * k as f64, 30.0, 2))
            .collect();
        let csv_text = csv(&rows);
        let txt: String = csv_text
            .lines()
            .skip(1)
            .map(|l| format!("   {}\n", l.replace(',', "   ")))
            .collect();
        let a = parse(
            csv_text.as_bytes(),
            Path::new("n.csv"),
            NgsimOptions::default(),
        )
        .unwrap();
        let b = parse(txt.as_bytes(), Path::new("n.txt"), NgsimOptions::default()).unwrap();
        assert_eq!(
            (a.obstacles.clone(), a.lanelets.clone()),
            (b.obstacles.clone(), b.lanelets.clone())
        );
        // Faults name the line and the column (field) there too.
        let m = parse(
            txt.replace("   50   ", "   fifty   ").as_bytes(),
            Path::new("n.txt"),
            NgsimOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            m.starts_with("n.txt:1:6:") && m.contains("Local_Y = \"fifty\""),
            "{m}"
        );
        let m = parse(b"1 2 3 4 5\n", Path::new("n.txt"), NgsimOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            m.starts_with("n.txt:1:1:") && m.contains("5 value(s)"),
            "{m}"
        );
    }

    #[test]
    fn hostile_input_is_refused_with_its_place() {
        let e = |t: &[u8]| {
            parse(t, Path::new("n.csv"), NgsimOptions::default())
                .unwrap_err()
                .to_string()
        };
        let ok = csv(&[(1, 1, 6.0, 0.0, 30.0, 1), (1, 2, 6.0, 3.0, 30.0, 1)]);
        // Lane_ID = 4e9 asked for 4e9 lanelets (832 GB).
        let m = e(ok.replace(",30,0,1,0", ",30,0,4000000000,0").as_bytes());
        assert!(
            m.starts_with("n.csv:2:14:") && m.contains("more than 1000 lanes"),
            "{m}"
        );
        let m = e(ok.replace("1,2,3,0,6,3,", "1,2,3,0,6,1e300,").as_bytes());
        assert!(m.contains("more than 1e8 m from the origin"), "{m}");
        let m = e(ok.replace(",30,0,1,", ",1e300,0,1,").as_bytes());
        assert!(m.contains("more than 1000 m/s"), "{m}");
        let m = e(ok
            .replace(
                "1,2,3,0,6,3,",
                &format!("1,2,3,0,{},3,", "7".repeat(100_000) + "x"),
            )
            .as_bytes());
        assert!(m.len() < 300, "{} bytes", m.len());
        // A NUL byte, and 3 GB of them (what /dev/zero gives): refused at once.
        let m = e(ok.replace("1,2,3,0,6,3,", "1,2,3,\0,6,3,").as_bytes());
        assert!(m.starts_with("n.csv:3:7:") && m.contains("NUL byte"), "{m}");
        use std::io::Read;
        let zeros = std::io::BufReader::new(std::io::repeat(0).take(3 << 30));
        let m = parse_reader(zeros, Path::new("/dev/zero"), NgsimOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            m.starts_with("/dev/zero:1:1:") && m.contains("NUL byte"),
            "{m}"
        );
        let digits = std::io::BufReader::new(std::io::repeat(b'1').take(3 << 30));
        let m = parse_reader(digits, Path::new("d.txt"), NgsimOptions::default())
            .unwrap_err()
            .to_string();
        assert!(m.contains("a line longer than 1048576 bytes"), "{m}");
    }
}
