//! SUMO floating-car-data (`--fcd-output`) as a driving log of one vehicle.
//!
//! An FCD file is `<fcd-export>` holding `<timestep time="...">` elements, each holding one
//! `<vehicle id x y angle speed type .../>` per vehicle. SUMO's `x, y` is the centre of the
//! **front bumper** and `angle` is navigational (degrees, 0 = north, clockwise). The model's
//! state is the **car centre** with a mathematical heading (radians, counter-clockwise from
//! +x), so each record becomes
//!
//! ```text
//! psi = radians(90 - angle)            (unwrapped across records, so it is continuous)
//! x   = x_front - L/2 cos(psi)
//! y   = y_front - L/2 sin(psi)
//! v   = speed
//! ```
//!
//! with `L` the vehicle's length: given explicitly, or the `length` of its `vType` found in
//! the scenario's route and additional files ([`vtype_lengths`]). FCD has no controls, so
//! `u1, u2` are then derived from the states ([`crate::driving::derive_controls`]).
//!
//! ## Road users
//! For a `path` fit every **other** vehicle of the file is a road user
//! ([`road_users_from_fcd`]): each of its records is converted exactly as above (front bumper
//! to centre with its own length, navigational angle to math heading), with the length and
//! width of its `vType` from the scenario's files ([`vtype_sizes`]); a vehicle whose type no
//! file defines (or with no scenario at all) gets SUMO's default passenger size,
//! [`SUMO_DEFAULT_LENGTH`] x [`SUMO_DEFAULT_WIDTH`] = 5.0 m x 1.8 m. Between records a road
//! user is interpolated ([`riskfield_model::Traffic`]); it exists from its first record to
//! its last. A vehicle whose speed is 0 in **every** record never moved: it is SUMO's
//! stand-in for a course obstacle (the night course's tires are such vehicles, halted by
//! stops), which the course file already holds, so it is left out (and counted).

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;
use riskfield_model::guard::{Guarded, Tracker};
use riskfield_model::{Body, LogRow, State, Track, Traffic};

use crate::error::FitError;

/// SUMO's length of its default passenger type `DEFAULT_VEHTYPE` (m).
pub const SUMO_DEFAULT_LENGTH: f64 = 5.0;

/// SUMO's width of its default passenger type `DEFAULT_VEHTYPE` (m).
pub const SUMO_DEFAULT_WIDTH: f64 = 1.8;

/// One FCD record of a vehicle, as SUMO wrote it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcdRecord {
    /// Simulation time (s).
    pub t: f64,
    /// Front-bumper x (m).
    pub x: f64,
    /// Front-bumper y (m).
    pub y: f64,
    /// Navigational angle (degrees, 0 = north, clockwise).
    pub angle: f64,
    /// Speed (m/s).
    pub speed: f64,
}

/// The records of one vehicle and its type.
#[derive(Debug, Clone, PartialEq)]
pub struct FcdTrack {
    /// Vehicle id.
    pub vehicle: String,
    /// Its `type` attribute, if written.
    pub vtype: Option<String>,
    /// Records in time order.
    pub records: Vec<FcdRecord>,
}

/// The attribute `name` of `e`. Every attribute is read, so an attribute given twice is an
/// error here as in the network reader (quick-xml's checks), not the first one silently.
fn attr(e: &BytesStart<'_>, name: &str) -> Result<Option<String>, String> {
    let mut found = None;
    for a in e.attributes() {
        let a = a.map_err(|e| e.to_string())?;
        if a.key.as_ref() == name.as_bytes() {
            if found.is_some() {
                return Err(format!("attribute {name} given twice"));
            }
            found = Some(a.unescape_value().map_err(|e| e.to_string())?.into_owned());
        }
    }
    Ok(found)
}

/// The record of a `<vehicle>` element at time `t`.
fn fcd_record(e: &BytesStart<'_>, t: f64) -> Result<FcdRecord, String> {
    let speed = num_attr(e, "speed", "vehicle")?;
    // As in driving logs: a speed is never negative (the model's unicycle cannot reverse).
    if speed < 0.0 {
        return Err(format!("<vehicle> speed=\"{speed}\" is negative"));
    }
    Ok(FcdRecord {
        t,
        x: num_attr(e, "x", "vehicle")?,
        y: num_attr(e, "y", "vehicle")?,
        angle: num_attr(e, "angle", "vehicle")?,
        speed,
    })
}

fn num_attr(e: &BytesStart<'_>, name: &str, tag: &str) -> Result<f64, String> {
    let v = attr(e, name)?.ok_or_else(|| format!("<{tag}> has no {name} attribute"))?;
    let x: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("<{tag}> {name}=\"{v}\" is not a number"))?;
    if !x.is_finite() {
        return Err(format!("<{tag}> {name}=\"{v}\" is not finite"));
    }
    Ok(x)
}

/// Reads the records of `vehicle` from the FCD file at `path`.
pub fn read_fcd(path: &Path, vehicle: &str) -> Result<FcdTrack, FitError> {
    parse_fcd_from(open(path)?, path, vehicle)
}

/// The longest text or tag the FCD reader takes (bytes): a `<vehicle>` record is a few
/// hundred bytes; a file of NUL bytes or without tags ends there instead of being read whole.
pub const MAX_TOKEN: u64 = 1 << 20;

/// `path` opened for streaming, with a message naming it if it cannot be.
fn open(path: &Path) -> Result<std::io::BufReader<std::fs::File>, FitError> {
    let file = std::fs::File::open(path).map_err(|e| FitError::File {
        path: path.into(),
        what: e.to_string(),
    })?;
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(FitError::File {
            path: path.into(),
            what: "is a folder, not an FCD file".into(),
        });
    }
    Ok(std::io::BufReader::with_capacity(1 << 16, file))
}

/// A streaming reader of FCD events: the guard (NUL bytes, over-long tokens) and the line of
/// each event's start, for messages.
struct Events<'p, R: BufRead> {
    reader: Reader<Guarded<R>>,
    track: Rc<RefCell<Tracker>>,
    path: &'p Path,
}

impl<'p, R: BufRead> Events<'p, R> {
    fn new(input: R, path: &'p Path) -> Self {
        // A run resets at `>` only: text and the tag after it together stay below MAX_TOKEN
        // (resetting at `<` too would let a file of `<<<<` through).
        let g = Guarded::new(input, b">", MAX_TOKEN, "text or tag");
        let track = g.tracker();
        Events {
            reader: Reader::from_reader(g),
            track,
            path,
        }
    }

    /// The next event and the line its start is on.
    fn next<'b>(&mut self, buf: &'b mut Vec<u8>) -> Result<(usize, Event<'b>), FitError> {
        buf.clear();
        let line = self.line(self.reader.buffer_position());
        match self.reader.read_event_into(buf) {
            Ok(ev) => Ok((line, ev)),
            Err(e) => {
                let fault = self.track.borrow().fault().cloned();
                Err(match fault {
                    Some((line, col, m)) => FitError::Data {
                        path: self.path.into(),
                        line,
                        what: format!("{m} (column {col})"),
                    },
                    None => FitError::Data {
                        path: self.path.into(),
                        line: self.line(self.reader.error_position()),
                        what: format!("not well-formed XML: {e}"),
                    },
                })
            }
        }
    }

    fn line(&self, pos: u64) -> usize {
        self.track.borrow().line_col(pos).0
    }
}

/// Parses FCD `text` (named `path` in messages) for `vehicle`.
pub fn parse_fcd(text: &[u8], path: &Path, vehicle: &str) -> Result<FcdTrack, FitError> {
    parse_fcd_from(text, path, vehicle)
}

/// Parses FCD from `input` (named `path` in messages) for `vehicle` as it streams: memory
/// holds the vehicle's records, never the file.
pub fn parse_fcd_from<R: BufRead>(
    input: R,
    path: &Path,
    vehicle: &str,
) -> Result<FcdTrack, FitError> {
    let mut events = Events::new(input, path);
    let mut buf = Vec::new();
    let mut time: Option<f64> = None;
    let mut records = Vec::new();
    let mut vtype = None;
    let mut seen = BTreeSet::new();
    let mut saw_root = false;
    let data_err = |pos: usize, what: String| FitError::Data {
        path: path.into(),
        line: pos,
        what,
    };
    loop {
        let (pos, ev) = events.next(&mut buf)?;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let tag = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
                match tag.as_str() {
                    "fcd-export" => saw_root = true,
                    "timestep" => {
                        time = Some(num_attr(e, "time", "timestep").map_err(|m| data_err(pos, m))?);
                    }
                    "vehicle" => {
                        let id = attr(e, "id")
                            .map_err(|m| data_err(pos, m))?
                            .unwrap_or_default();
                        if id == vehicle {
                            let t = time.ok_or_else(|| {
                                data_err(pos, "<vehicle> outside a <timestep>".into())
                            })?;
                            let rec = fcd_record(e, t).map_err(|m| data_err(pos, m))?;
                            if let Some(last) = records.last() {
                                let last: &FcdRecord = last;
                                if rec.t <= last.t {
                                    return Err(data_err(pos, format!(
                                        "time {} of vehicle {vehicle:?} does not increase (previous record at {})",
                                        rec.t, last.t
                                    )));
                                }
                            }
                            if vtype.is_none() {
                                vtype = attr(e, "type").map_err(|m| data_err(pos, m))?;
                            }
                            records.push(rec);
                        } else if seen.len() < 10 {
                            seen.insert(id);
                        }
                    }
                    _ => {}
                }
            }
            Event::End(ref e) if e.local_name().as_ref() == b"timestep" => time = None,
            Event::Eof => break,
            _ => {}
        }
    }
    if !saw_root {
        return Err(FitError::File {
            path: path.into(),
            what: "not an FCD file: no <fcd-export> element".into(),
        });
    }
    if records.is_empty() {
        let others: Vec<String> = seen.into_iter().collect();
        let hint = if others.is_empty() {
            "the file has no vehicles".to_string()
        } else {
            format!("vehicles seen include {}", others.join(", "))
        };
        return Err(FitError::File {
            path: path.into(),
            what: format!("vehicle {vehicle:?} does not appear ({hint})"),
        });
    }
    Ok(FcdTrack {
        vehicle: vehicle.into(),
        vtype,
        records,
    })
}

/// Reads the records of every vehicle of the FCD file at `path`, in order of first
/// appearance.
pub fn read_fcd_tracks(path: &Path) -> Result<Vec<FcdTrack>, FitError> {
    parse_fcd_tracks_from(open(path)?, path)
}

/// Parses FCD `text` (named `path` in messages) for every vehicle; the same checks as
/// [`parse_fcd`] for each.
pub fn parse_fcd_tracks(text: &[u8], path: &Path) -> Result<Vec<FcdTrack>, FitError> {
    parse_fcd_tracks_from(text, path)
}

/// [`parse_fcd_tracks`] from `input` as it streams (memory holds the records, never the
/// file).
pub fn parse_fcd_tracks_from<R: BufRead>(input: R, path: &Path) -> Result<Vec<FcdTrack>, FitError> {
    let mut events = Events::new(input, path);
    let mut buf = Vec::new();
    let mut time: Option<f64> = None;
    let mut tracks: Vec<FcdTrack> = Vec::new();
    let mut index: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    let mut saw_root = false;
    let data_err = |pos: usize, what: String| FitError::Data {
        path: path.into(),
        line: pos,
        what,
    };
    loop {
        let (pos, ev) = events.next(&mut buf)?;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let tag = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
                match tag.as_str() {
                    "fcd-export" => saw_root = true,
                    "timestep" => {
                        time = Some(num_attr(e, "time", "timestep").map_err(|m| data_err(pos, m))?)
                    }
                    "vehicle" => {
                        let id = attr(e, "id")
                            .map_err(|m| data_err(pos, m))?
                            .unwrap_or_default();
                        let t = time.ok_or_else(|| {
                            data_err(pos, "<vehicle> outside a <timestep>".into())
                        })?;
                        let rec = fcd_record(e, t).map_err(|m| data_err(pos, m))?;
                        let vtype = attr(e, "type").map_err(|m| data_err(pos, m))?;
                        let slot = *index.entry(id.clone()).or_insert_with(|| {
                            tracks.push(FcdTrack {
                                vehicle: id.clone(),
                                vtype,
                                records: Vec::new(),
                            });
                            tracks.len() - 1
                        });
                        let tr = &mut tracks[slot];
                        if let Some(last) = tr.records.last() {
                            if rec.t <= last.t {
                                return Err(data_err(pos, format!("time {} of vehicle {id:?} does not increase (previous record at {})", rec.t, last.t)));
                            }
                        }
                        tr.records.push(rec);
                    }
                    _ => {}
                }
            }
            Event::End(ref e) if e.local_name().as_ref() == b"timestep" => time = None,
            Event::Eof => break,
            _ => {}
        }
    }
    if !saw_root {
        return Err(FitError::File {
            path: path.into(),
            what: "not an FCD file: no <fcd-export> element".into(),
        });
    }
    Ok(tracks)
}

/// What [`road_users_from_fcd`] made of a file's other vehicles.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RoadUserSummary {
    /// Vehicles taken as road users.
    pub road_users: Vec<String>,
    /// Vehicles left out because they never moved (speed 0 in every record).
    pub static_vehicles: Vec<String>,
    /// Road users whose type no scenario file defines: SUMO's default size was used.
    pub default_size: Vec<String>,
}

/// The road users of an FCD file for fitting vehicle `skip`: every other vehicle that moves
/// at some point, as model-frame bodies (see the module docs). `sizes` holds
/// `(type id, length, width)` of the scenario's vTypes ([`vtype_sizes`]).
pub fn road_users_from_fcd(
    tracks: &[FcdTrack],
    skip: &str,
    sizes: &[(String, f64, f64)],
) -> Result<(Traffic, RoadUserSummary), FitError> {
    let mut out = Vec::new();
    let mut sum = RoadUserSummary::default();
    for tr in tracks {
        if tr.vehicle == skip {
            continue;
        }
        if tr.records.iter().all(|r| r.speed <= 0.0) {
            sum.static_vehicles.push(tr.vehicle.clone());
            continue;
        }
        let ty = tr.vtype.as_deref().unwrap_or("DEFAULT_VEHTYPE");
        let (length, width) = match sizes.iter().find(|(id, _, _)| id == ty) {
            Some((_, l, w)) => (*l, *w),
            None => {
                sum.default_size.push(tr.vehicle.clone());
                (SUMO_DEFAULT_LENGTH, SUMO_DEFAULT_WIDTH)
            }
        };
        let rows = track_to_rows(tr, length);
        out.push(Track {
            id: tr.vehicle.clone(),
            t: rows.iter().map(|r| r.t).collect(),
            bodies: rows
                .iter()
                .map(|r| Body::new(r.state.x, r.state.y, r.state.psi, r.state.v, length, width))
                .collect(),
        });
        sum.road_users.push(tr.vehicle.clone());
    }
    let traffic = Traffic::from_tracks(out).map_err(|e| FitError::Config {
        what: format!("road users of the FCD file: {e}"),
    })?;
    Ok((traffic, sum))
}

/// Length and width of every `<vType>` in the `.xml` route/additional files of `dir`, as
/// (id, length, width); a missing `length` or `width` is SUMO's default
/// ([`SUMO_DEFAULT_LENGTH`], [`SUMO_DEFAULT_WIDTH`]).
pub fn vtype_sizes(dir: &Path) -> Result<Vec<(String, f64, f64)>, FitError> {
    Ok(vtype_table(dir)?
        .into_iter()
        .map(|(id, l, w, _)| (id, l, w))
        .collect())
}

/// Lengths of every `<vType id=... length=...>` in the `.xml` files of `dir` (route and
/// additional files), as (id, length, file). Types without a `length` get SUMO's default
/// [`SUMO_DEFAULT_LENGTH`].
pub fn vtype_lengths(dir: &Path) -> Result<Vec<(String, f64, PathBuf)>, FitError> {
    Ok(vtype_table(dir)?
        .into_iter()
        .map(|(id, l, _, f)| (id, l, f))
        .collect())
}

fn vtype_table(dir: &Path) -> Result<Vec<(String, f64, f64, PathBuf)>, FitError> {
    let entries = std::fs::read_dir(dir).map_err(|e| FitError::File {
        path: dir.into(),
        what: e.to_string(),
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            (n.ends_with(".rou.xml") || n.ends_with(".add.xml") || n.ends_with(".vtype.xml"))
                && p.is_file()
        })
        .collect();
    files.sort();
    let mut out = Vec::new();
    for f in files {
        // Streamed through the guard, as the FCD itself: a route file of any size is read in
        // pieces, and a NUL byte or a tag longer than MAX_TOKEN ends it with its line.
        let mut events = Events::new(open(&f)?, &f);
        let mut buf = Vec::new();
        loop {
            let (line, ev) = events.next(&mut buf)?;
            match ev {
                Event::Start(ref e) | Event::Empty(ref e)
                    if e.local_name().as_ref() == b"vType" =>
                {
                    let err = |m: String| FitError::Data {
                        path: f.clone(),
                        line,
                        what: m,
                    };
                    let id = attr(e, "id").map_err(err)?.unwrap_or_default();
                    let size = |name: &str, default: f64| -> Result<f64, FitError> {
                        match attr(e, name).map_err(err)? {
                            None => Ok(default),
                            Some(v) => match v.trim().parse::<f64>() {
                                Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
                                _ => Err(err(format!(
                                    "vType {id:?} {name}=\"{v}\" is not a positive number"
                                ))),
                            },
                        }
                    };
                    let len = size("length", SUMO_DEFAULT_LENGTH)?;
                    let wid = size("width", SUMO_DEFAULT_WIDTH)?;
                    out.push((id, len, wid, f.clone()));
                }
                Event::Eof => break,
                _ => {}
            }
        }
    }
    Ok(out)
}

/// The length of vehicle type `vtype` as defined in `dir`'s route/additional files; SUMO's
/// default type counts as [`SUMO_DEFAULT_LENGTH`].
pub fn vehicle_length(dir: &Path, vtype: Option<&str>, vehicle: &str) -> Result<f64, FitError> {
    let ty = vtype.unwrap_or("DEFAULT_VEHTYPE");
    let types = vtype_lengths(dir)?;
    if let Some((_, l, _)) = types.iter().find(|(id, _, _)| id == ty) {
        return Ok(*l);
    }
    if ty == "DEFAULT_VEHTYPE" {
        return Ok(SUMO_DEFAULT_LENGTH);
    }
    Err(FitError::File {
        path: dir.into(),
        what: format!(
            "vehicle {vehicle:?} has type {ty:?}, which no .rou.xml/.add.xml file here defines; give its length with --vehicle-length"
        ),
    })
}

/// Converts a track to model log rows (car centre, math heading; no controls).
pub fn track_to_rows(track: &FcdTrack, length: f64) -> Vec<LogRow> {
    let half = 0.5 * length;
    let mut rows = Vec::with_capacity(track.records.len());
    let mut prev_psi: Option<f64> = None;
    for r in &track.records {
        let raw = (90.0 - r.angle).to_radians();
        let psi = match prev_psi {
            None => crate::driving::wrap_angle(raw),
            Some(p) => p + crate::driving::wrap_angle(raw - p),
        };
        prev_psi = Some(psi);
        let (s, c) = psi.sin_cos();
        rows.push(LogRow {
            t: r.t,
            state: State::new(r.x - half * c, r.y - half * s, r.speed.max(0.0), psi),
            control: None,
        });
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endless_input_stops_after_a_bounded_read() {
        use riskfield_model::guard::Endless;
        use std::io::Read;
        let p = Path::new("zero.xml");
        let zeros = || std::io::BufReader::new(Endless(0));
        let e = parse_fcd_from(zeros(), p, "ego").unwrap_err().to_string();
        assert_eq!(e, "zero.xml:1: a NUL byte: not a text file (column 1)");
        let e = parse_fcd_tracks_from(zeros(), p).unwrap_err().to_string();
        assert_eq!(e, "zero.xml:1: a NUL byte: not a text file (column 1)");
        // A text without tags, or a tag without end, stops at MAX_TOKEN bytes (counted).
        for b in [b'a', b'<'] {
            let n = std::rc::Rc::new(std::cell::Cell::new(0u64));
            struct Counted(Endless, std::rc::Rc<std::cell::Cell<u64>>);
            impl Read for Counted {
                fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
                    let k = self.0.read(out)?;
                    self.1.set(self.1.get() + k as u64);
                    Ok(k)
                }
            }
            let input = std::io::BufReader::new(Counted(Endless(b), n.clone()));
            let e = parse_fcd_tracks_from(input, p).unwrap_err().to_string();
            assert!(e.contains("longer than 1048576 bytes"), "{e}");
            assert!(n.get() < 2 * MAX_TOKEN, "read {} bytes", n.get());
        }
        // After a good start, the fault names its line.
        let mut text = b"<fcd-export>\n<timestep time=\"0\">\n".to_vec();
        text.extend([0u8; 8]);
        let e = parse_fcd(&text, p, "ego").unwrap_err().to_string();
        assert_eq!(e, "zero.xml:3: a NUL byte: not a text file (column 1)");
    }

    const FCD: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fcd-export xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
    <timestep time="0.00">
        <vehicle id="tire0" x="10.0" y="0.0" angle="90.00" type="tire" speed="0.00" pos="10" lane="e_0" slope="0.00"/>
        <vehicle id="ego" x="5.00" y="0.00" angle="90.00" type="ego" speed="20.00" pos="5" lane="e_0" slope="0.00"/>
    </timestep>
    <timestep time="0.10">
        <vehicle id="ego" x="7.00" y="0.00" angle="0.00" type="ego" speed="20.10" pos="7" lane="e_0" slope="0.00"/>
    </timestep>
    <timestep time="0.20">
        <vehicle id="ego" x="9.00" y="0.00" angle="359.00" type="ego" speed="20.20" pos="7" lane="e_0" slope="0.00"/>
    </timestep>
</fcd-export>
"#;

    #[test]
    fn converts_front_bumper_and_angle() {
        let tr = parse_fcd(FCD.as_bytes(), Path::new("f.xml"), "ego").unwrap();
        assert_eq!(tr.records.len(), 3);
        assert_eq!(tr.vtype.as_deref(), Some("ego"));
        let rows = track_to_rows(&tr, 4.0);
        // Angle 90 (east) -> psi 0, centre 2 m behind the front.
        assert!((rows[0].state.psi).abs() < 1e-12);
        assert!((rows[0].state.x - 3.0).abs() < 1e-12 && rows[0].state.y.abs() < 1e-12);
        // Angle 0 (north) -> psi pi/2, centre 2 m south of the front.
        assert!((rows[1].state.psi - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((rows[1].state.y + 2.0).abs() < 1e-12);
        // 359 degrees is 1 degree past north: psi continues to pi/2 + 1 degree, not -270.
        assert!((rows[2].state.psi - (91f64).to_radians()).abs() < 1e-12);
        assert_eq!(rows[2].state.v, 20.2);
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = parse_fcd(FCD.as_bytes(), Path::new("f.xml"), "nobody")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("f.xml") && e.contains("nobody") && e.contains("ego"),
            "{e}"
        );
        let bad = FCD.replace("x=\"7.00\"", "x=\"seven\"");
        let e = parse_fcd(bad.as_bytes(), Path::new("f.xml"), "ego")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.xml:8:") && e.contains("seven"), "{e}");
        let broken = &FCD[..FCD.len() - 30];
        let e = parse_fcd(broken.as_bytes(), Path::new("f.xml"), "ego");
        // A truncated file still has records; quick-xml reports unclosed tags only when
        // asked, so accept either a clean parse of what is there or an error with a line.
        if let Err(e) = e {
            assert!(e.to_string().starts_with("f.xml:"), "{e}");
        }
        let e = parse_fcd(b"<routes/>", Path::new("r.xml"), "ego")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an FCD file"), "{e}");
        // A negative speed is refused, as in driving logs (v >= 0).
        let neg = FCD.replace("speed=\"20.10\"", "speed=\"-3\"");
        let e = parse_fcd(neg.as_bytes(), Path::new("f.xml"), "ego")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("f.xml:8:") && e.contains("speed=\"-3\" is negative"),
            "{e}"
        );
        // An attribute given twice is refused (as the network reader does), not read as the first.
        let twice = FCD.replace("x=\"7.00\"", "x=\"7.00\" x=\"70.0\"");
        let e = parse_fcd(twice.as_bytes(), Path::new("f.xml"), "ego")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.xml:8:") && e.contains("x"), "{e}");
    }

    #[test]
    fn other_vehicles_become_road_users() {
        let text = FCD.replace("<timestep time=\"0.10\">", "<timestep time=\"0.10\">\n        <vehicle id=\"car\" x=\"50.0\" y=\"0.0\" angle=\"0.00\" type=\"slow\" speed=\"10.00\"/>")
            .replace("<timestep time=\"0.20\">", "<timestep time=\"0.20\">\n        <vehicle id=\"car\" x=\"50.0\" y=\"1.0\" angle=\"0.00\" type=\"slow\" speed=\"10.00\"/>\n        <vehicle id=\"odd\" x=\"9.0\" y=\"9.0\" angle=\"180.00\" type=\"unknown\" speed=\"1.00\"/>");
        let tracks = parse_fcd_tracks(text.as_bytes(), Path::new("f.xml")).unwrap();
        let ids: Vec<&str> = tracks.iter().map(|t| t.vehicle.as_str()).collect();
        assert_eq!(ids, ["tire0", "ego", "car", "odd"]);
        let sizes = vec![("slow".to_string(), 4.0, 2.0)];
        let (traffic, sum) = road_users_from_fcd(&tracks, "ego", &sizes).unwrap();
        assert_eq!(sum.road_users, ["car", "odd"]);
        assert_eq!(
            sum.static_vehicles,
            ["tire0"],
            "a vehicle that never moves is a course obstacle"
        );
        assert_eq!(sum.default_size, ["odd"]);
        let mut scene = riskfield_model::Scene::new();
        traffic.scene_at(0.15, Some("ego"), &mut scene);
        assert_eq!(scene.users().len(), 1, "odd appears at 0.2 only");
        let b = scene.users()[0];
        // Heading north, front at y = 0.5 half way: the centre 2 m behind it.
        assert!(
            (b.psi - std::f64::consts::FRAC_PI_2).abs() < 1e-12
                && (b.y + 1.5).abs() < 1e-12
                && (b.x - 50.0).abs() < 1e-12,
            "{b:?}"
        );
        assert_eq!((b.length, b.width, b.v), (4.0, 2.0, 10.0));
        traffic.scene_at(0.2, None, &mut scene);
        let odd = scene
            .users()
            .iter()
            .find(|u| u.length == SUMO_DEFAULT_LENGTH)
            .unwrap();
        assert!(
            (odd.y - 11.5).abs() < 1e-12 && odd.width == SUMO_DEFAULT_WIDTH,
            "facing south, centre 2.5 m north of the front: {odd:?}"
        );
    }

    #[test]
    fn reads_vtype_lengths() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("a.rou.xml"),
            "<routes>\n<vType id=\"ego\" length=\"4.50\"/>\n<vType id=\"plain\"/>\n</routes>\n",
        )
        .unwrap();
        assert_eq!(vehicle_length(dir.path(), Some("ego"), "v").unwrap(), 4.5);
        assert_eq!(
            vehicle_length(dir.path(), Some("plain"), "v").unwrap(),
            SUMO_DEFAULT_LENGTH
        );
        assert_eq!(
            vehicle_length(dir.path(), None, "v").unwrap(),
            SUMO_DEFAULT_LENGTH
        );
        let e = vehicle_length(dir.path(), Some("truck"), "v")
            .unwrap_err()
            .to_string();
        assert!(e.contains("--vehicle-length"), "{e}");
        std::fs::write(
            dir.path().join("b.add.xml"),
            "<additional>\n<vType id=\"x\" length=\"-1\"/>\n</additional>",
        )
        .unwrap();
        let e = vtype_lengths(dir.path()).unwrap_err().to_string();
        assert!(e.contains("b.add.xml:2:"), "{e}");
        std::fs::write(
            dir.path().join("b.add.xml"),
            "<additional>\n<vType id=\"x\" width=\"2.5\"/>\n</additional>",
        )
        .unwrap();
        let sizes = vtype_sizes(dir.path()).unwrap();
        assert!(
            sizes.contains(&("x".to_string(), SUMO_DEFAULT_LENGTH, 2.5))
                && sizes.contains(&("ego".to_string(), 4.5, SUMO_DEFAULT_WIDTH)),
            "{sizes:?}"
        );
    }

    #[test]
    fn vtype_files_are_streamed_through_the_guard() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("c.rou.xml");
        // A NUL byte (a file of them, `/dev/zero` copied) ends the read with its line; it was
        // read whole and taken as text.
        let mut text = b"<routes>\n<vType id=\"ego\" length=\"4.5\"/>\n".to_vec();
        text.extend([0u8; 4096]);
        std::fs::write(&f, &text).unwrap();
        let e = vtype_lengths(dir.path()).unwrap_err().to_string();
        assert_eq!(
            e,
            format!("{}:3: a NUL byte: not a text file (column 1)", f.display())
        );
        // A text without tags stops at MAX_TOKEN bytes, one line naming the file.
        std::fs::write(&f, vec![b'a'; 3 << 20]).unwrap();
        let e = vtype_sizes(dir.path()).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:1:", f.display()))
                && e.contains("longer than 1048576 bytes"),
            "{e}"
        );
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}
