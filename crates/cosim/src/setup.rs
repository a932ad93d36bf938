//! How a SUMO run is set up: the command line, the ego settings, the drivers.
//!
//! The scenario's `.sumocfg` is loaded as is, and every option the metrics depend on is set
//! again on the command line (which wins over the file in SUMO): the step length, the sublane
//! model, `--collision.action warn` (the default `teleport` silently loses collisions of
//! vehicles moved by `moveToXY`), `--collision.mingap-factor 0` (physical contact only) and
//! `--collision.check-junctions true`.

use crate::CosimError;
use quick_xml::events::Event;
use quick_xml::Reader;
use riskfield_model::{ObstacleTerm, PathRisk, RiskKind};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The SUMO command line of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SumoSetup {
    /// SUMO binary name (first element of the command line; libsumo ignores the path).
    pub binary: String,
    /// The scenario's `.sumocfg`.
    pub config: PathBuf,
    /// Extra additional files (loaded after the scenario's own).
    pub extra_additional: Vec<PathBuf>,
    /// Step length (s).
    pub step_length: f64,
    /// Sublane resolution (m); `None` switches the sublane model off.
    pub lateral_resolution: Option<f64>,
    /// SUMO's random seed (built-in drivers' imperfection).
    pub seed: u64,
    /// Where SUMO writes collision, statistic and FCD output; `None` for no files.
    pub out_dir: Option<PathBuf>,
    /// Write FCD output (large).
    pub fcd: bool,
    /// Vehicles the FCD output records (all when empty).
    #[serde(default)]
    pub fcd_vehicles: Vec<String>,
}

impl SumoSetup {
    /// The setup for a scenario config with the project's defaults (0.1 s steps, 0.3 m
    /// sublanes).
    pub fn new(config: impl Into<PathBuf>) -> Self {
        Self {
            binary: "sumo".into(),
            config: config.into(),
            extra_additional: Vec::new(),
            step_length: 0.1,
            lateral_resolution: Some(0.3),
            seed: 42,
            out_dir: None,
            fcd: false,
            fcd_vehicles: Vec::new(),
        }
    }

    /// Path of SUMO's statistic output, if written.
    pub fn statistic_path(&self) -> Option<PathBuf> {
        self.out_dir.as_ref().map(|d| d.join("statistic.xml"))
    }

    /// The full command line.
    pub fn args(&self) -> Result<Vec<String>, CosimError> {
        let s = |p: &Path| p.to_string_lossy().into_owned();
        let mut a = vec![self.binary.clone(), "-c".into(), s(&self.config)];
        // An empty value pushes the key alone (for `--key=value` forms).
        let mut push = |k: &str, v: String| {
            a.push(k.into());
            if !v.is_empty() {
                a.push(v);
            }
        };
        push("--step-length", self.step_length.to_string());
        match self.lateral_resolution {
            Some(r) => push("--lateral-resolution", r.to_string()),
            // Off even if the scenario's config switches it on ("=" form: the value is negative).
            None => push("--lateral-resolution=-1", String::new()),
        }
        push("--collision.action", "warn".into());
        push("--collision.mingap-factor", "0".into());
        push("--collision.check-junctions", "true".into());
        push("--seed", self.seed.to_string());
        push("--no-step-log", "true".into());
        push("--no-warnings", "true".into());
        push("--duration-log.disable", "true".into());
        if !self.extra_additional.is_empty() {
            let mut files = config_files(&self.config, "additional-files")?;
            files.extend(self.extra_additional.iter().cloned());
            push("--additional-files", files.iter().map(|p| s(p)).collect::<Vec<_>>().join(","));
        }
        // An empty file name is an error in SUMO; outputs we do not want go to /dev/null.
        let has = |key: &str| config_files(&self.config, key).map(|v| !v.is_empty());
        let null = "/dev/null".to_string();
        match &self.out_dir {
            Some(d) => {
                push("--collision-output", s(&d.join("collision.xml")));
                push("--statistic-output", s(&d.join("statistic.xml")));
            }
            None => {
                for k in ["collision-output", "statistic-output"] {
                    if has(k)? {
                        push(&format!("--{k}"), null.clone());
                    }
                }
            }
        }
        match (&self.out_dir, self.fcd) {
            (Some(d), true) => {
                push("--fcd-output", s(&d.join("fcd.xml")));
                if !self.fcd_vehicles.is_empty() {
                    push("--device.fcd.explicit", self.fcd_vehicles.join(","));
                }
            }
            _ => {
                if has("fcd-output")? {
                    push("--fcd-output", null.clone());
                    push("--device.fcd.period", "1000000".into());
                }
            }
        }
        Ok(a)
    }
}

/// Files listed under `key` (e.g. `additional-files`) in a `.sumocfg`, resolved against its
/// folder.
pub fn config_files(config: &Path, key: &str) -> Result<Vec<PathBuf>, CosimError> {
    let text = std::fs::read_to_string(config).map_err(|e| CosimError::Io { path: config.to_owned(), message: e.to_string() })?;
    let dir = config.parent().unwrap_or(Path::new("."));
    let mut reader = Reader::from_str(&text);
    let mut out = Vec::new();
    loop {
        let pos = reader.buffer_position() as usize;
        match reader.read_event() {
            Err(e) => {
                let line = text.as_bytes()[..pos.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1;
                return Err(CosimError::Parse { path: config.to_owned(), line, message: format!("malformed XML: {e}") });
            }
            Ok(Event::Eof) => break,
            Ok(Event::Start(e)) | Ok(Event::Empty(e)) if e.name().as_ref() == key.as_bytes() => {
                for a in e.attributes().flatten() {
                    if a.key.as_ref() == b"value" {
                        let v = String::from_utf8_lossy(&a.value).into_owned();
                        out.extend(v.split([',', ' ']).filter(|f| !f.is_empty()).map(|f| dir.join(f)));
                    }
                }
            }
            Ok(_) => {}
        }
    }
    Ok(out)
}

/// Which obstacle term the egos' risk field uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleChoice {
    /// The paper's point-car distance.
    #[default]
    Paper,
    /// Footprint-aware: the car's rectangle to the obstacle's edge.
    Footprint,
}

impl ObstacleChoice {
    /// The model's term for a `length x width` car.
    pub fn term(self, length: f64, width: f64) -> ObstacleTerm {
        match self {
            Self::Paper => ObstacleTerm::Paper,
            Self::Footprint => ObstacleTerm::Footprint { length, width },
        }
    }

    /// `paper` or `footprint`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Footprint => "footprint",
        }
    }
}

impl std::str::FromStr for ObstacleChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "footprint" => Ok(Self::Footprint),
            _ => Err(format!("unknown obstacle term {s:?} (expected paper or footprint)")),
        }
    }
}

/// How egos (risk-field drivers or SUMO's built-in ones) enter the scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoSetup {
    /// Route id of the ego route.
    pub route: String,
    /// vType id of ego cars.
    pub vtype: String,
    /// Car length (m); must match the vType.
    pub length: f64,
    /// Car width (m); must match the vType.
    pub width: f64,
    /// Departure position of the front bumper (m along the first lane).
    pub depart_pos: f64,
    /// Departure speed (m/s); `None` is the course's target speed.
    pub depart_speed: Option<f64>,
    /// Departure lane index (0 = rightmost).
    pub depart_lane: u32,
    /// Seconds between the departures of the egos of one run.
    pub spacing: f64,
    /// Preview time `delta_p` (s).
    pub preview: f64,
    /// Obstacle term of the risk field.
    pub obstacle_term: ObstacleChoice,
    /// Give up on an ego after this long in the network (s).
    pub max_time: f64,
    /// The course counts as finished when the front bumper is this close to its end (m).
    pub finish_margin: f64,
    /// Paved road extent left of the lane centre line (m; two 3 m lanes: 4.5).
    pub road_left: f64,
    /// Paved road extent right of the lane centre line (m; half the lane: 1.5).
    pub road_right: f64,
    /// The egos' risk model.
    #[serde(default)]
    pub risk: RiskKind,
    /// Time gap `tau` of the `path` model's road-user term (s).
    #[serde(default = "default_time_gap")]
    pub time_gap: f64,
    /// Whether egos perceive each other (SUMO's own vehicles they always perceive).
    #[serde(default)]
    pub see_egos: bool,
    /// How far an ego perceives other vehicles (m).
    #[serde(default = "default_perception_radius")]
    pub perception_radius: f64,
}

fn default_time_gap() -> f64 {
    PathRisk::default().time_gap
}

fn default_perception_radius() -> f64 {
    200.0
}

impl EgoSetup {
    /// The `path` model's shape for these egos.
    pub fn path_risk(&self) -> PathRisk {
        PathRisk { length: self.length, width: self.width, time_gap: self.time_gap, ..PathRisk::default() }
    }

    /// Number of weights a driver needs under the egos' risk model.
    pub fn weight_count(&self) -> usize {
        self.risk.weight_names().len()
    }
}

impl Default for EgoSetup {
    fn default() -> Self {
        Self {
            route: "ego".into(),
            vtype: "ego".into(),
            length: 4.5,
            width: 1.8,
            depart_pos: 5.0,
            depart_speed: None,
            depart_lane: 0,
            spacing: 3.0,
            preview: 1.2,
            obstacle_term: ObstacleChoice::Paper,
            max_time: 600.0,
            finish_margin: 1.0,
            road_left: 4.5,
            road_right: 1.5,
            risk: RiskKind::Paper,
            time_gap: default_time_gap(),
            see_egos: false,
            perception_radius: default_perception_radius(),
        }
    }
}

/// One risk-field driver: its weights (A..E, or A..F under `path`) and its own random stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriverSpec {
    /// Driver id (also the SUMO vehicle id).
    pub id: String,
    /// Weights A, B, C, D, E (and F under `path`).
    pub params: Vec<f64>,
    /// Seed of this driver's sampler.
    pub seed: u64,
}

/// A deterministic 64-bit mix (SplitMix64) for deriving per-driver seeds from one seed.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_line_forces_the_collision_options() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("s.sumocfg");
        std::fs::write(&cfg, "<configuration><output><fcd-output value=\"f.xml\"/></output></configuration>").unwrap();
        let s = SumoSetup::new(&cfg);
        let a = s.args().unwrap();
        assert!(a.windows(2).any(|w| w[0] == "--fcd-output" && w[1] == "/dev/null"));
        let has = |k: &str, v: &str| a.windows(2).any(|w| w[0] == k && w[1] == v);
        assert!(has("--collision.action", "warn"));
        assert!(has("--collision.mingap-factor", "0"));
        assert!(has("--lateral-resolution", "0.3"));
        assert_eq!(a[0], "sumo");
    }

    #[test]
    fn reads_additional_files_of_a_config() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("a.sumocfg");
        std::fs::write(&cfg, r#"<configuration><input><net-file value="n.net.xml"/><additional-files value="a.xml,b.xml"/></input></configuration>"#).unwrap();
        let f = config_files(&cfg, "additional-files").unwrap();
        assert_eq!(f, vec![dir.path().join("a.xml"), dir.path().join("b.xml")]);
        std::fs::write(&cfg, "<configuration><input>\n<net-file value=\"n\"/></inp").unwrap();
        assert!(matches!(config_files(&cfg, "additional-files"), Err(CosimError::Parse { .. })));
    }

    #[test]
    fn seeds_differ_per_index() {
        assert_ne!(mix_seed(1, 0), mix_seed(1, 1));
        assert_ne!(mix_seed(1, 0), mix_seed(2, 0));
        assert_eq!(mix_seed(7, 3), mix_seed(7, 3));
    }
}
