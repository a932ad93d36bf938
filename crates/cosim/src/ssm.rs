//! SUMO's SSM device output (`--device.ssm.file`), read with quick-xml as a stream.
//!
//! ```xml
//! <SSMLog>
//!     <conflict begin="14.40" end="39.90" ego="follow" foe="lead">
//!         <minTTC time="17.00" position="412.43,-1.60" type="2" value="1.27"/>
//!         <maxDRAC time="14.60" position="410.09,-1.60" type="2" value="6.24"/>
//!         <PET time="NA" position="NA" type="NA" value="NA"/>
//!     </conflict>
//! </SSMLog>
//! ```
//! (SUMO 1.15; newer versions add a `speed` attribute.) A value is `NA` when the measure was
//! not defined during the conflict. When both vehicles carry a device, each logs the same
//! conflict with ego and foe swapped; a conflict of the same pair with the same begin and end
//! counts once.
//!
//! Under the sublane model SUMO 1.15's device was seen to log conflicts with a minimum TTC of
//! 0 (type 111) between vehicles that never touched (12 in a run of `night-course-traffic`
//! without any ego, none with sublanes off; issue 23). A TTC of 0 means contact, so
//! [`read_ssm_checked`] leaves out every such conflict of a pair that SUMO's collision output
//! does not hold, and counts it in [`SsmMeasures::artefacts`].

use crate::xml::{attr, line_at};
use crate::CosimError;
use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::io::BufRead;
use std::path::Path;

/// A conflict counts in [`SsmMeasures::ttc_below_1_5s`] when its minimum TTC is below this (s).
pub const TTC_CRITICAL: f64 = 1.5;

/// A vehicle's surrogate safety measures over all its conflicts (as ego or as foe).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SsmMeasures {
    /// Conflicts the vehicle was in.
    pub conflicts: u32,
    /// Smallest time to collision over its conflicts (s); `None` if never defined.
    pub min_ttc: Option<f64>,
    /// Conflicts whose minimum TTC is below [`TTC_CRITICAL`].
    pub ttc_below_1_5s: u32,
    /// Largest deceleration rate to avoid a crash (m/s²); `None` if never defined.
    pub max_drac: Option<f64>,
    /// Conflicts left out: a minimum TTC of 0 between vehicles SUMO never recorded in a
    /// collision (the sublane SSM artefact; see the module docs).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub artefacts: u32,
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// Collider-victim pairs (in either order) of SUMO's collision output (`--collision-output`).
pub fn read_collision_pairs(path: &Path) -> Result<HashSet<(String, String)>, CosimError> {
    let file = std::fs::File::open(path).map_err(|e| CosimError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let mut reader = Reader::from_reader(std::io::BufReader::new(file));
    let mut buf = Vec::new();
    let mut pairs = HashSet::new();
    loop {
        let pos = reader.buffer_position();
        let event = reader.read_event_into(&mut buf).map_err(|e| {
            let line = std::fs::read(path).map_or(1, |b| line_at(&b, pos as usize));
            CosimError::Parse {
                path: path.to_owned(),
                line,
                message: format!("malformed XML: {e}"),
            }
        })?;
        match event {
            Event::Eof => break,
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == b"collision" => {
                let get = |k: &str| attr(&e, k, pos).ok().flatten().unwrap_or_default();
                let (a, b) = (get("collider"), get("victim"));
                pairs.insert(if a <= b { (a, b) } else { (b, a) });
            }
            _ => {}
        }
        buf.clear();
    }
    Ok(pairs)
}

/// [`read_ssm`] without the sublane artefact: conflicts with a minimum TTC of 0 of a pair that
/// SUMO's collision output (`collisions`, if the run wrote one) does not hold are left out.
pub fn read_ssm_checked(
    path: &Path,
    collisions: Option<&Path>,
) -> Result<HashMap<String, SsmMeasures>, CosimError> {
    let contacts = match collisions {
        Some(c) if c.exists() => read_collision_pairs(c)?,
        _ => HashSet::new(),
    };
    let file = std::fs::File::open(path).map_err(|e| CosimError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    parse_ssm_with(std::io::BufReader::new(file), Some(&contacts)).map_err(|(pos, message)| {
        let line = std::fs::read(path).map_or(1, |b| line_at(&b, pos as usize));
        CosimError::Parse {
            path: path.to_owned(),
            line,
            message,
        }
    })
}

/// Reads an SSM output file: measures per vehicle id.
pub fn read_ssm(path: &Path) -> Result<HashMap<String, SsmMeasures>, CosimError> {
    let file = std::fs::File::open(path).map_err(|e| CosimError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    parse_ssm(std::io::BufReader::new(file)).map_err(|(pos, message)| {
        // Only on error: the line of the byte offset.
        let line = std::fs::read(path).map_or(1, |b| line_at(&b, pos as usize));
        CosimError::Parse {
            path: path.to_owned(),
            line,
            message,
        }
    })
}

/// One conflict while it is read.
#[derive(Default)]
struct Conflict {
    ego: String,
    foe: String,
    begin: String,
    end: String,
    min_ttc: Option<f64>,
    max_drac: Option<f64>,
}

/// Parses SSM output; errors carry the byte offset where they were found.
pub fn parse_ssm(input: impl BufRead) -> Result<HashMap<String, SsmMeasures>, (u64, String)> {
    parse_ssm_with(input, None)
}

/// [`parse_ssm`]; with `contacts` (the pairs SUMO recorded in a collision), a conflict with a
/// minimum TTC of 0 of any other pair is left out (counted in [`SsmMeasures::artefacts`]).
pub fn parse_ssm_with(
    input: impl BufRead,
    contacts: Option<&HashSet<(String, String)>>,
) -> Result<HashMap<String, SsmMeasures>, (u64, String)> {
    let mut reader = Reader::from_reader(input);
    let mut buf = Vec::new();
    let mut out: HashMap<String, SsmMeasures> = HashMap::new();
    let mut seen: HashSet<(String, String, String, String)> = HashSet::new();
    let mut current: Option<Conflict> = None;
    let mut seen_root = false;
    loop {
        let pos = reader.buffer_position();
        let event = reader
            .read_event_into(&mut buf)
            .map_err(|e| (pos, format!("malformed XML: {e}")))?;
        match event {
            Event::Eof => break,
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == b"SSMLog" => seen_root = true,
            Event::Start(e) if e.name().as_ref() == b"conflict" => {
                let mut c = Conflict::default();
                for (key, slot) in [
                    ("ego", &mut c.ego),
                    ("foe", &mut c.foe),
                    ("begin", &mut c.begin),
                    ("end", &mut c.end),
                ] {
                    *slot = attr(&e, key, pos)?
                        .ok_or_else(|| (pos, format!("<conflict> without {key}")))?;
                }
                current = Some(c);
            }
            Event::Start(e) | Event::Empty(e) if current.is_some() => {
                let c = current.as_mut().expect("inside a conflict");
                match e.name().as_ref() {
                    b"minTTC" => c.min_ttc = measure(&e, pos)?,
                    b"maxDRAC" => c.max_drac = measure(&e, pos)?,
                    _ => {}
                }
            }
            Event::End(e) if e.name().as_ref() == b"conflict" => {
                let c = current
                    .take()
                    .ok_or_else(|| (pos, "</conflict> without <conflict>".to_string()))?;
                let pair = if c.ego <= c.foe {
                    (c.ego.clone(), c.foe.clone())
                } else {
                    (c.foe.clone(), c.ego.clone())
                };
                if !seen.insert((
                    pair.0.clone(),
                    pair.1.clone(),
                    c.begin.clone(),
                    c.end.clone(),
                )) {
                    continue;
                }
                if let Some(contacts) = contacts {
                    if c.min_ttc.is_some_and(|t| t <= 0.0) && !contacts.contains(&pair) {
                        for id in [&c.ego, &c.foe] {
                            out.entry(id.clone()).or_default().artefacts += 1;
                        }
                        buf.clear();
                        continue;
                    }
                }
                for id in [&c.ego, &c.foe] {
                    let m = out.entry(id.clone()).or_default();
                    m.conflicts += 1;
                    if let Some(t) = c.min_ttc {
                        m.min_ttc = Some(m.min_ttc.map_or(t, |x| x.min(t)));
                        if t < TTC_CRITICAL {
                            m.ttc_below_1_5s += 1;
                        }
                    }
                    if let Some(d) = c.max_drac {
                        m.max_drac = Some(m.max_drac.map_or(d, |x| x.max(d)));
                    }
                }
            }
            _ => {}
        }
        buf.clear();
    }
    if !seen_root {
        return Err((
            0,
            "no <SSMLog> element (is this a SUMO SSM output file?)".into(),
        ));
    }
    if current.is_some() {
        return Err((
            reader.buffer_position(),
            "the file ends inside a <conflict>".into(),
        ));
    }
    Ok(out)
}

/// The `value` of a measure element: a number, or `None` for `NA` (or no value).
fn measure(e: &BytesStart, pos: u64) -> Result<Option<f64>, (u64, String)> {
    match attr(e, "value", pos)? {
        None => Ok(None),
        Some(v) if v.trim() == "NA" => Ok(None),
        Some(v) => v.trim().parse::<f64>().map(Some).map_err(|_| {
            (
                pos,
                format!(
                    "<{} value=\"{v}\">: not a number or NA",
                    String::from_utf8_lossy(e.name().as_ref())
                ),
            )
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SumoSetup;

    #[test]
    fn reads_sumo_output_of_a_fast_car_behind_a_slow_one() {
        let dir = tempfile::tempdir().unwrap();
        // The follower (25 m/s, braking at up to 9 m/s²) closes on a car crawling at 1 m/s
        // 400 m ahead and brakes late: TTC goes well below 1.5 s.
        let routes = r#"<vType id="slow" maxSpeed="1" length="4" width="1.7"/>
<vType id="fast" maxSpeed="25" sigma="0" decel="9" emergencyDecel="9" tau="0.5"/>
<route id="r" edges="ab"/>
<vehicle id="lead" type="slow" route="r" depart="0" departPos="400" departSpeed="0"/>
<vehicle id="follow" type="fast" route="r" depart="0" departPos="0" departSpeed="25"/>"#;
        let cfg = crate::testing::straight_road(dir.path(), routes, "");
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        let mut s = SumoSetup::new(&cfg);
        s.out_dir = Some(run.clone());
        s.ssm = true;
        crate::testing::wait_ok(crate::testing::run_sumo(&s.args().unwrap()));
        let path = s.ssm_path().unwrap();
        let text = crate::testing::well_formed(&path);
        // Both devices logged the conflict; it counts once.
        assert_eq!(text.matches("<conflict ").count(), 2, "{text}");
        let m = read_ssm(&path).unwrap();
        assert_eq!(m.len(), 2, "{m:?}");
        let f = &m["follow"];
        assert_eq!(f.conflicts, 1, "{f:?}");
        assert!(f.min_ttc.unwrap() < TTC_CRITICAL, "{f:?}\n{text}");
        assert_eq!(f.ttc_below_1_5s, 1, "{f:?}");
        assert!(f.max_drac.unwrap() > 3.0, "{f:?}\n{text}");
        assert_eq!(&m["lead"], f, "the leader is the foe of the same conflict");
    }

    /// A TTC of 0 is kept for a pair SUMO recorded in a collision and left out (counted as an
    /// artefact of both vehicles) for a pair it never did.
    #[test]
    fn ttc_0_of_a_pair_that_collided_stays() {
        let text = r#"<SSMLog>
    <conflict begin="1.00" end="5.00" ego="a" foe="b"><minTTC time="2.00" position="1,2" type="111" value="0.00"/></conflict>
    <conflict begin="1.00" end="5.00" ego="c" foe="d"><minTTC time="2.00" position="1,2" type="111" value="0.00"/></conflict>
</SSMLog>"#;
        let contacts: HashSet<(String, String)> = [("a".to_string(), "b".to_string())].into();
        let m = parse_ssm_with(text.as_bytes(), Some(&contacts)).unwrap();
        assert_eq!((m["a"].min_ttc, m["a"].artefacts), (Some(0.0), 0));
        assert_eq!(
            (m["c"].min_ttc, m["c"].conflicts, m["c"].artefacts),
            (None, 0, 1)
        );
    }

    #[test]
    fn na_values_duplicates_and_several_conflicts() {
        let text = r#"<SSMLog>
    <conflict begin="1.00" end="5.00" ego="a" foe="b">
        <minTTC time="2.00" position="1,2" type="2" value="1.20"/>
        <maxDRAC time="NA" position="NA" type="NA" value="NA"/>
        <PET time="NA" position="NA" type="NA" value="NA"/>
    </conflict>
    <conflict begin="1.00" end="5.00" ego="b" foe="a">
        <minTTC time="2.00" position="1,2" type="3" value="1.20"/>
        <maxDRAC time="NA" position="NA" type="NA" value="NA"/>
    </conflict>
    <conflict begin="9.00" end="12.00" ego="a" foe="c">
        <minTTC time="NA" position="NA" type="NA" value="NA"/>
        <maxDRAC time="10.00" position="1,2" type="2" value="4.50"/>
    </conflict>
</SSMLog>"#;
        let m = parse_ssm(text.as_bytes()).unwrap();
        assert_eq!(
            m["a"],
            SsmMeasures {
                conflicts: 2,
                min_ttc: Some(1.2),
                ttc_below_1_5s: 1,
                max_drac: Some(4.5),
                artefacts: 0
            }
        );
        assert_eq!(
            m["b"],
            SsmMeasures {
                conflicts: 1,
                min_ttc: Some(1.2),
                ttc_below_1_5s: 1,
                max_drac: None,
                artefacts: 0
            }
        );
        assert_eq!(
            m["c"],
            SsmMeasures {
                conflicts: 1,
                min_ttc: None,
                ttc_below_1_5s: 0,
                max_drac: Some(4.5),
                artefacts: 0
            }
        );
        assert!(parse_ssm("<SSMLog>\n</SSMLog>".as_bytes())
            .unwrap()
            .is_empty());
    }

    #[test]
    fn a_malformed_file_names_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ssm.xml");
        std::fs::write(&path, "<SSMLog>\n  <conflict begin=\"1\" end=\"2\" ego=\"a\" foe=\"b\">\n    <minTTC value=\"fast\"/>\n  </conflict>\n</SSMLog>\n").unwrap();
        let e = read_ssm(&path).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:3:", path.display())) && e.contains("\"fast\""),
            "{e}"
        );
        std::fs::write(
            &path,
            "<SSMLog>\n  <conflict begin=\"1\" end=\"2\" ego=\"a\" foe=\"b\">\n  </conf>\n",
        )
        .unwrap();
        let e = read_ssm(&path).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:3:", path.display())) && e.contains("malformed"),
            "{e}"
        );
        std::fs::write(&path, "<statistics/>").unwrap();
        assert!(read_ssm(&path).unwrap_err().to_string().contains("SSMLog"));
        assert!(matches!(
            read_ssm(&dir.path().join("none.xml")),
            Err(CosimError::Io { .. })
        ));
    }
}
