//! SUMO's `--statistic-output` file, read with quick-xml.
//!
//! ```xml
//! <statistics>
//!     <vehicles loaded="2" inserted="2" running="0" waiting="0"/>
//!     <teleports total="0" jam="0" yield="0" wrongLane="0"/>
//!     <safety collisions="2" emergencyStops="0"/>
//! </statistics>
//! ```
//! Note that SUMO's `collisions` counts records, and with the sublane model one contact is
//! recorded twice (collider and victim swapped), so it is not the number of contacts.

use crate::CosimError;
use quick_xml::events::Event;
use quick_xml::Reader;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The figures we keep from SUMO's statistic output.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SumoStatistics {
    /// Vehicles loaded.
    pub loaded: u64,
    /// Vehicles inserted.
    pub inserted: u64,
    /// Collision records.
    pub collisions: u64,
    /// Emergency stops.
    pub emergency_stops: u64,
    /// Teleports, all causes.
    pub teleports: u64,
}

/// Parses a statistic-output file.
pub fn read_statistics(path: &Path) -> Result<SumoStatistics, CosimError> {
    let text = std::fs::read_to_string(path).map_err(|e| CosimError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    parse_statistics(&text).map_err(|(line, message)| CosimError::Parse {
        path: path.to_owned(),
        line,
        message,
    })
}

/// Parses statistic-output text; errors carry the 1-based line.
pub fn parse_statistics(text: &str) -> Result<SumoStatistics, (usize, String)> {
    let mut reader = Reader::from_str(text);
    let mut stats = SumoStatistics::default();
    let mut seen_root = false;
    let line_at = |pos: u64| crate::xml::line_at(text.as_bytes(), pos as usize);
    loop {
        let pos = reader.buffer_position();
        match reader.read_event() {
            Err(e) => return Err((line_at(pos), format!("malformed XML: {e}"))),
            Ok(Event::Eof) => break,
            Ok(Event::Start(e)) | Ok(Event::Empty(e)) => {
                let name = e.name();
                let field = |key: &[u8]| -> Result<u64, (usize, String)> {
                    for a in e.attributes() {
                        let a = a.map_err(|err| (line_at(pos), format!("bad attribute: {err}")))?;
                        if a.key.as_ref() == key {
                            let v = String::from_utf8_lossy(&a.value).into_owned();
                            return v.trim().parse::<u64>().map_err(|_| {
                                (
                                    line_at(pos),
                                    format!(
                                        "attribute {}=\"{v}\" is not a count",
                                        String::from_utf8_lossy(key)
                                    ),
                                )
                            });
                        }
                    }
                    Ok(0)
                };
                match name.as_ref() {
                    b"statistics" => seen_root = true,
                    b"vehicles" => {
                        stats.loaded = field(b"loaded")?;
                        stats.inserted = field(b"inserted")?;
                    }
                    b"teleports" => stats.teleports = field(b"total")?,
                    b"safety" => {
                        stats.collisions = field(b"collisions")?;
                        stats.emergency_stops = field(b"emergencyStops")?;
                    }
                    _ => {}
                }
            }
            Ok(_) => {}
        }
    }
    if !seen_root {
        return Err((
            1,
            "no <statistics> element (is this a SUMO statistic-output file?)".into(),
        ));
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sumo_1_15_output() {
        let text = r#"<?xml version="1.0" encoding="UTF-8"?>
<!-- generated on 2026-12-13 by Eclipse SUMO sumo Version 1.15.0
<configuration/>
-->
<statistics xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
    <vehicles loaded="2" inserted="2" running="2" waiting="0"/>
    <teleports total="3" jam="0" yield="0" wrongLane="0"/>
    <safety collisions="2" emergencyStops="1"/>
    <persons loaded="0" running="0" jammed="0"/>
</statistics>
"#;
        let s = parse_statistics(text).unwrap();
        assert_eq!(
            s,
            SumoStatistics {
                loaded: 2,
                inserted: 2,
                collisions: 2,
                emergency_stops: 1,
                teleports: 3
            }
        );
    }

    #[test]
    fn bad_count_names_the_line() {
        let text = "<statistics>\n<safety collisions=\"x\"/>\n</statistics>";
        let (line, msg) = parse_statistics(text).unwrap_err();
        assert_eq!(line, 2);
        assert!(msg.contains("collisions"), "{msg}");
        assert!(parse_statistics("<statistics><safety").is_err());
    }
}
