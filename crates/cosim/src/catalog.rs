//! The route and vType ids a scenario defines, read before any run so that a missing one is
//! one clear sentence instead of a SUMO error in every run.
//!
//! [`Catalog::read`] reads the `route-files` and `additional-files` of a `.sumocfg` with
//! quick-xml (streaming): `<route id>` and `<routeDistribution id>` are routes, `<vType id>`
//! and `<vTypeDistribution id>` are vTypes (with their `length`, `width` and `vClass`).
//! [`vtype_size`] is a vType's length and width, with SUMO's passenger defaults (5 m x 1.8 m)
//! where the vType gives none.

use crate::setup::config_files;
use crate::xml::attr;
use crate::CosimError;
use quick_xml::events::Event;
use quick_xml::Reader;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// SUMO's default vehicle length for vClass `passenger` (and vTypes without a vClass), m.
pub const PASSENGER_LENGTH: f64 = 5.0;
/// SUMO's default vehicle width for vClass `passenger`, m.
pub const PASSENGER_WIDTH: f64 = 1.8;
/// The largest length or width of a vType riskfield runs (m): more than any road train, far
/// below sizes that break SUMO's and the metrics' arithmetic (a 1e6 m tire once gave a run of
/// 0 steps reported `ok`; a 1e6 m ego an RMS lateral offset of 499,995 m).
pub const MAX_VEHICLE_SIZE: f64 = 100.0;
/// The vType SUMO always defines.
const DEFAULT_VTYPE: &str = "DEFAULT_VEHTYPE";

/// A vType as a scenario file defines it.
#[derive(Debug, Clone, PartialEq)]
pub struct VTypeDef {
    /// vType id.
    pub id: String,
    /// `length` attribute (m), if given.
    pub length: Option<f64>,
    /// `width` attribute (m), if given.
    pub width: Option<f64>,
    /// `vClass` attribute, if given.
    pub vclass: Option<String>,
    /// Member vTypes when this is a `<vTypeDistribution>`.
    pub members: Vec<String>,
    /// The file that defines it (`None` for SUMO's built-in default).
    pub file: Option<PathBuf>,
}

/// The routes and vTypes of a scenario.
#[derive(Debug, Clone)]
pub struct Catalog {
    /// The scenario's `.sumocfg`.
    pub config: PathBuf,
    /// Route (and route distribution) ids, in file order.
    pub routes: Vec<String>,
    /// vTypes (and vType distributions), in file order.
    pub vtypes: Vec<VTypeDef>,
}

impl Catalog {
    /// Reads the routes and vTypes of a config's additional and route files (in the order SUMO
    /// loads them).
    pub fn read(config: &Path) -> Result<Self, CosimError> {
        let mut c = Self {
            config: config.to_owned(),
            routes: Vec::new(),
            vtypes: Vec::new(),
        };
        for f in config_files(config, "additional-files")?
            .into_iter()
            .chain(config_files(config, "route-files")?)
        {
            let file = std::fs::File::open(&f).map_err(|e| CosimError::Io {
                path: f.clone(),
                message: e.to_string(),
            })?;
            // Streamed through the guard: a NUL byte or an endless tag ends the read at once;
            // a fault's line comes from the guard's count, not from re-reading the file.
            let guarded = riskfield_model::guard::Guarded::new(
                std::io::BufReader::new(file),
                b">",
                16 << 20,
                "text or tag",
            );
            let track = guarded.tracker();
            c.read_file(guarded, &f).map_err(|(pos, message)| {
                let t = track.borrow();
                match t.fault() {
                    Some((line, _, m)) => CosimError::Parse {
                        path: f.clone(),
                        line: *line,
                        message: m.clone(),
                    },
                    None => CosimError::Parse {
                        path: f.clone(),
                        line: t.line_col(pos).0,
                        message,
                    },
                }
            })?;
        }
        if !c.vtypes.iter().any(|v| v.id == DEFAULT_VTYPE) {
            c.vtypes.push(VTypeDef {
                id: DEFAULT_VTYPE.into(),
                length: None,
                width: None,
                vclass: None,
                members: Vec::new(),
                file: None,
            });
        }
        Ok(c)
    }

    fn read_file(&mut self, input: impl BufRead, path: &Path) -> Result<(), (u64, String)> {
        let mut reader = Reader::from_reader(input);
        let mut buf = Vec::new();
        // Index of the open <vTypeDistribution>, whose nested vTypes are its members.
        let mut distribution: Option<usize> = None;
        loop {
            let pos = reader.buffer_position();
            let event = reader
                .read_event_into(&mut buf)
                .map_err(|e| (pos, format!("malformed XML: {e}")))?;
            let (e, empty) = match &event {
                Event::Eof => break,
                Event::Start(e) => (e, false),
                Event::Empty(e) => (e, true),
                Event::End(e) => {
                    if e.name().as_ref() == b"vTypeDistribution" {
                        distribution = None;
                    }
                    buf.clear();
                    continue;
                }
                _ => {
                    buf.clear();
                    continue;
                }
            };
            match e.name().as_ref() {
                b"route" | b"routeDistribution" => {
                    // Routes inside a <vehicle> usually have no id.
                    if let Some(id) = attr(e, "id", pos)? {
                        self.routes.push(id);
                    }
                }
                name @ (b"vType" | b"vTypeDistribution") => {
                    let id = attr(e, "id", pos)?.ok_or_else(|| {
                        (
                            pos,
                            format!("<{}> without id", String::from_utf8_lossy(name)),
                        )
                    })?;
                    let number = |key: &str| -> Result<Option<f64>, (u64, String)> {
                        attr(e, key, pos)?
                            .map(|v| match v.trim().parse::<f64>() {
                                Ok(x) if x.is_finite() && x > 0.0 && x <= MAX_VEHICLE_SIZE => Ok(x),
                                Ok(x) if x.is_finite() && x > MAX_VEHICLE_SIZE => {
                                    Err((pos, format!("vType {id:?}: {key}=\"{}\" is more than the {MAX_VEHICLE_SIZE} m a vehicle may measure", crate::cap(&v))))
                                }
                                _ => Err((pos, format!("vType {id:?}: {key}=\"{}\" is not a positive number", crate::cap(&v)))),
                            })
                            .transpose()
                    };
                    let members = attr(e, "vTypes", pos)?
                        .map(|v| {
                            v.split([' ', ','])
                                .filter(|s| !s.is_empty())
                                .map(String::from)
                                .collect()
                        })
                        .unwrap_or_default();
                    let def = VTypeDef {
                        id: id.clone(),
                        length: number("length")?,
                        width: number("width")?,
                        vclass: attr(e, "vClass", pos)?,
                        members,
                        file: Some(path.to_owned()),
                    };
                    if name == b"vType" {
                        if let Some(d) = distribution {
                            self.vtypes[d].members.push(id);
                        }
                    }
                    self.vtypes.push(def);
                    if name == b"vTypeDistribution" && !empty {
                        distribution = Some(self.vtypes.len() - 1);
                    }
                }
                _ => {}
            }
            buf.clear();
        }
        Ok(())
    }

    /// Fails with one sentence naming the scenario and its routes when `id` is not one.
    pub fn require_route(&self, id: &str) -> Result<(), CosimError> {
        if self.routes.iter().any(|r| r == id) {
            return Ok(());
        }
        Err(CosimError::Invalid(format!(
            "scenario {}: no route '{id}' (routes: {})",
            self.config.display(),
            list(&self.routes)
        )))
    }

    /// Fails with one sentence naming the scenario and its vTypes when `id` is not one.
    pub fn require_vtype(&self, id: &str) -> Result<&VTypeDef, CosimError> {
        self.vtypes.iter().find(|v| v.id == id).ok_or_else(|| {
            let ids: Vec<String> = self.vtypes.iter().map(|v| v.id.clone()).collect();
            CosimError::Invalid(format!(
                "scenario {}: no vType '{id}' (vTypes: {})",
                self.config.display(),
                list(&ids)
            ))
        })
    }

    /// Length and width (m) of vType `id`: its attributes, or SUMO's passenger defaults. A
    /// distribution has the size of its members, which must agree.
    pub fn vtype_size(&self, id: &str) -> Result<(f64, f64), CosimError> {
        let v = self.require_vtype(id)?;
        if v.members.is_empty() {
            return own_size(v);
        }
        let mut sizes = Vec::new();
        for m in &v.members {
            let member = self.require_vtype(m)?;
            sizes.push((
                m.as_str(),
                if member.members.is_empty() {
                    own_size(member)?
                } else {
                    self.vtype_size(m)?
                },
            ));
        }
        let (first, size) = sizes[0];
        if let Some((other, s)) = sizes
            .iter()
            .find(|(_, s)| (s.0 - size.0).abs() > 1e-3 || (s.1 - size.1).abs() > 1e-3)
        {
            return Err(CosimError::Invalid(format!(
                "{}: vTypeDistribution '{id}' mixes sizes ('{first}' {:.2} x {:.2} m, '{other}' {:.2} x {:.2} m); egos need one size",
                where_defined(v),
                size.0,
                size.1,
                s.0,
                s.1
            )));
        }
        Ok(size)
    }
}

/// Length and width (m) of vType `vtype` of the scenario `config` (see [`Catalog::vtype_size`]).
pub fn vtype_size(config: &Path, vtype: &str) -> Result<(f64, f64), CosimError> {
    Catalog::read(config)?.vtype_size(vtype)
}

/// The file of a vType, for messages.
pub fn where_defined(v: &VTypeDef) -> String {
    v.file.as_ref().map_or_else(
        || "SUMO's built-in vTypes".to_string(),
        |f| f.display().to_string(),
    )
}

fn own_size(v: &VTypeDef) -> Result<(f64, f64), CosimError> {
    match (v.length, v.width, v.vclass.as_deref()) {
        (Some(l), Some(w), _) => Ok((l, w)),
        (l, w, None | Some("passenger")) => {
            Ok((l.unwrap_or(PASSENGER_LENGTH), w.unwrap_or(PASSENGER_WIDTH)))
        }
        // Other classes have their own defaults; rather than guess them, ask for the size.
        (_, _, Some(class)) => Err(CosimError::Invalid(format!(
            "{}: vType '{}' (vClass {class}) gives no length or width; set both in the vType",
            where_defined(v),
            v.id
        ))),
    }
}

/// At most 12 ids, then how many more.
fn list(ids: &[String]) -> String {
    if ids.is_empty() {
        return "none".into();
    }
    let shown = ids
        .iter()
        .take(12)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > 12 {
        format!("{shown}, ... {} more", ids.len() - 12)
    } else {
        shown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(dir: &Path, routes: &str, additional: &str) -> PathBuf {
        std::fs::write(
            dir.join("r.rou.xml"),
            format!("<routes>\n{routes}\n</routes>\n"),
        )
        .unwrap();
        std::fs::write(
            dir.join("a.add.xml"),
            format!("<additional>\n{additional}\n</additional>\n"),
        )
        .unwrap();
        let cfg = dir.join("s.sumocfg");
        std::fs::write(&cfg, r#"<configuration><input><net-file value="n.net.xml"/><route-files value="r.rou.xml"/><additional-files value="a.add.xml"/></input></configuration>"#).unwrap();
        cfg
    }

    #[test]
    fn finds_routes_and_vtypes_of_route_and_additional_files() {
        let d = tempfile::tempdir().unwrap();
        let cfg = scenario(
            d.path(),
            r#"<vType id="ego" length="4.50" width="1.80"/>
<route id="main" edges="a b"/>
<vehicle id="v" depart="0"><route edges="a"/></vehicle>
<routeDistribution id="mix"><route id="r1" edges="a" probability="1"/></routeDistribution>"#,
            r#"<vType id="plain"/><vType id="bus" vClass="bus"/>
<vTypeDistribution id="cars"><vType id="c1" length="4" width="1.7" probability="1"/><vType id="c2" length="4" width="1.7"/></vTypeDistribution>
<vTypeDistribution id="mixed" vTypes="ego plain"/>"#,
        );
        let c = Catalog::read(&cfg).unwrap();
        assert_eq!(c.routes, ["main", "mix", "r1"]);
        assert!(c.require_route("main").is_ok() && c.require_route("r1").is_ok());
        assert_eq!(c.vtype_size("ego").unwrap(), (4.5, 1.8));
        assert_eq!(
            c.vtype_size("plain").unwrap(),
            (5.0, 1.8),
            "SUMO's passenger defaults"
        );
        assert_eq!(c.vtype_size("DEFAULT_VEHTYPE").unwrap(), (5.0, 1.8));
        assert_eq!(c.vtype_size("cars").unwrap(), (4.0, 1.7));
        let e = c.vtype_size("mixed").unwrap_err().to_string();
        assert!(e.contains("mixes sizes") && e.contains("a.add.xml"), "{e}");
        let e = c.vtype_size("bus").unwrap_err().to_string();
        assert!(e.contains("vClass bus") && e.contains("a.add.xml"), "{e}");
        assert_eq!(vtype_size(&cfg, "ego").unwrap(), (4.5, 1.8));
    }

    #[test]
    fn a_missing_id_lists_the_scenario_and_its_ids() {
        let d = tempfile::tempdir().unwrap();
        let cfg = scenario(
            d.path(),
            r#"<vType id="ego"/><route id="a" edges="x"/><route id="b" edges="x"/><route id="c" edges="x"/>"#,
            "",
        );
        let c = Catalog::read(&cfg).unwrap();
        let e = c.require_route("foo").unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "scenario {}: no route 'foo' (routes: a, b, c)",
                cfg.display()
            )
        );
        let e = c.require_vtype("car").unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "scenario {}: no vType 'car' (vTypes: ego, DEFAULT_VEHTYPE)",
                cfg.display()
            )
        );
    }

    #[test]
    fn nul_bytes_and_endless_tags_in_a_route_file_end_the_read_early() {
        let d = tempfile::tempdir().unwrap();
        let cfg = scenario(d.path(), "<route id=\"a\" edges=\"x\"/>", "");
        let mut bytes = b"<routes>\n<route id=\"a\" edges=\"x\"/>\n".to_vec();
        bytes.extend([0u8; 4096]);
        std::fs::write(d.path().join("r.rou.xml"), &bytes).unwrap();
        let e = Catalog::read(&cfg).unwrap_err().to_string();
        assert!(e.contains("r.rou.xml:3: a NUL byte"), "{e}");
        let mut bytes = b"<routes>\n<route id=\"".to_vec();
        bytes.extend(vec![b'<'; (16 << 20) + 10]);
        std::fs::write(d.path().join("r.rou.xml"), &bytes).unwrap();
        let e = Catalog::read(&cfg).unwrap_err().to_string();
        assert!(e.contains("longer than 16777216 bytes"), "{e}");
    }

    #[test]
    fn absurd_sizes_are_refused() {
        let d = tempfile::tempdir().unwrap();
        for (v, why) in [
            ("1e6", "more than the 100 m"),
            ("1e308", "more than the 100 m"),
            ("nan", "not a positive number"),
            ("inf", "not a positive number"),
        ] {
            let cfg = scenario(d.path(), &format!("<route id=\"a\" edges=\"x\"/>\n<vType id=\"tire\" length=\"{v}\" width=\"1\"/>"), "");
            let e = Catalog::read(&cfg).unwrap_err().to_string();
            assert!(e.contains(":3:") && e.contains(why), "{v}: {e}");
        }
        let long = "9".repeat(100_000);
        let cfg = scenario(
            d.path(),
            &format!("<vType id=\"ego\" width=\"{long}\"/>"),
            "",
        );
        let e = Catalog::read(&cfg).unwrap_err().to_string();
        assert!(
            e.len() < 400 && e.contains("100000 characters"),
            "{}",
            e.len()
        );
    }

    #[test]
    fn a_bad_size_names_the_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        let cfg = scenario(
            d.path(),
            "<route id=\"a\" edges=\"x\"/>\n<vType id=\"ego\" length=\"long\"/>",
            "",
        );
        let e = Catalog::read(&cfg).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:3:", d.path().join("r.rou.xml").display()))
                && e.contains("\"long\""),
            "{e}"
        );
        std::fs::write(
            d.path().join("a.add.xml"),
            "<additional>\n<vType id=\"x\"\n",
        )
        .unwrap();
        assert!(matches!(Catalog::read(&cfg), Err(CosimError::Parse { .. })));
    }
}
