//! How a SUMO run is set up: the command line, the ego settings, the drivers.
//!
//! The scenario's `.sumocfg` is loaded as is, and only what the egos and the metrics need is
//! set on the command line (which wins over the file in SUMO): the step length, the ballistic
//! position update, `--collision.mingap-factor 0` (physical contact only) and
//! `--collision.check-junctions true`. The sublane model ([`Lateral`]) and the collision
//! action ([`CollisionAction`]) follow the scenario unless the setup says otherwise; SUMO's
//! warnings are shown unless [`SumoSetup::quiet`].
//!
//! Outputs the scenario's config names (`tripinfo-output`, `device.ssm.file`, ...) are relative
//! to that file, so parallel runs of one scenario would all write the same file: every such
//! output is sent into the run's own folder instead (see [`is_output_option`]).

use crate::perception::PerceptionMode;
use crate::CosimError;
use quick_xml::events::Event;
use quick_xml::Reader;
use riskfield_model::{LaneChoice, ObstacleTerm, PathRisk, Reflex, RiskKind};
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
    /// The sublane model: the scenario's own setting, off, or a resolution.
    pub lateral_resolution: Lateral,
    /// What SUMO does after a collision.
    #[serde(default)]
    pub collision_action: CollisionAction,
    /// Hide SUMO's warnings (`--no-warnings`); shown by default, in each run's `worker.log`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub quiet: bool,
    /// SUMO's random seed (built-in drivers' imperfection).
    pub seed: u64,
    /// Where SUMO writes collision, statistic and FCD output; `None` for no files.
    pub out_dir: Option<PathBuf>,
    /// Write FCD output (large).
    pub fcd: bool,
    /// Vehicles the FCD output records (all when empty).
    #[serde(default)]
    pub fcd_vehicles: Vec<String>,
    /// A batch run records every vehicle in its FCD output, not only its drivers (leaves
    /// `fcd_vehicles` empty).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fcd_all: bool,
    /// Equip every vehicle with SUMO's SSM device (TTC, DRAC, PET) writing `ssm.xml` into
    /// `out_dir` (no device without a folder); read it with [`crate::ssm::read_ssm`].
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub ssm: bool,
    /// A warm start: SUMO's saved state (plain XML) to load; the run begins at its time and
    /// the egos' departures count from there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_state: Option<PathBuf>,
    /// SUMO's `--scale`: the scenario's own demand (flows and vehicles of its route files)
    /// multiplied by this factor; vehicles added over TraCI (the egos) are not scaled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Run `sumo-gui` (over TraCI, so that a user can watch) instead of `sumo` in this
    /// process: the window starts the simulation at once and closes at its end.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub gui: bool,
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
            lateral_resolution: Lateral::Resolution(0.3),
            collision_action: CollisionAction::Warn,
            quiet: false,
            seed: 42,
            out_dir: None,
            fcd: false,
            fcd_vehicles: Vec::new(),
            fcd_all: false,
            ssm: false,
            load_state: None,
            scale: None,
            gui: false,
        }
    }

    /// Path of SUMO's statistic output, if written.
    pub fn statistic_path(&self) -> Option<PathBuf> {
        self.out_dir.as_ref().map(|d| d.join("statistic.xml"))
    }

    /// Path of SUMO's collision output, if written.
    pub fn collision_path(&self) -> Option<PathBuf> {
        self.out_dir.as_ref().map(|d| d.join("collision.xml"))
    }

    /// Path of SUMO's SSM output, if written.
    pub fn ssm_path(&self) -> Option<PathBuf> {
        self.out_dir
            .as_ref()
            .filter(|_| self.ssm)
            .map(|d| d.join("ssm.xml"))
    }

    /// The full command line.
    pub fn args(&self) -> Result<Vec<String>, CosimError> {
        let s = |p: &Path| p.to_string_lossy().into_owned();
        let binary = if self.gui {
            "sumo-gui".to_owned()
        } else {
            self.binary.clone()
        };
        let mut a = vec![binary, "-c".into(), s(&self.config)];
        // An empty value pushes the key alone (for `--key=value` forms).
        let mut push = |k: &str, v: String| {
            a.push(k.into());
            if !v.is_empty() {
                a.push(v);
            }
        };
        push("--step-length", self.step_length.to_string());
        if let Some(state) = &self.load_state {
            push("--load-state", s(state));
            push("--begin", state_time(state)?.to_string());
        }
        // Every run integrates positions the same way. SUMO switches the whole simulation to
        // the ballistic update as soon as a vType gets an action step longer than the step
        // (the bridge does so for the egos' vType), which moved SUMO's own vehicles
        // differently in runs with and without egos (0.006 m after 0.3 s on the night course);
        // with it on from the start, the background traffic is the same whoever drives.
        push("--step-method.ballistic", "true".into());
        match self.lateral_resolution {
            Lateral::Scenario => {}
            Lateral::Resolution(r) => push("--lateral-resolution", r.to_string()),
            // Off even if the scenario's config switches it on ("=" form: the value is negative).
            Lateral::Off => push("--lateral-resolution=-1", String::new()),
        }
        if let Some(action) = self.collision_action.sumo_value() {
            push("--collision.action", action.into());
        }
        push("--collision.mingap-factor", "0".into());
        push("--collision.check-junctions", "true".into());
        push("--seed", self.seed.to_string());
        if let Some(f) = self.scale {
            push("--scale", f.to_string());
        }
        if self.gui {
            // Start at once, close the window at the end: the run needs no clicks.
            push("--start", "true".into());
            push("--quit-on-end", "true".into());
        }
        push("--no-step-log", "true".into());
        if self.quiet {
            push("--no-warnings", "true".into());
        }
        push("--duration-log.disable", "true".into());
        if !self.extra_additional.is_empty() {
            let mut files = config_files(&self.config, "additional-files")?;
            files.extend(self.extra_additional.iter().cloned());
            push(
                "--additional-files",
                files.iter().map(|p| s(p)).collect::<Vec<_>>().join(","),
            );
        }
        // An empty file name is an error in SUMO; outputs we do not want go to /dev/null.
        let entries = config_entries(&self.config)?;
        let has = |key: &str| entries.iter().any(|(k, _)| k == key);
        let null = "/dev/null".to_string();
        match &self.out_dir {
            Some(d) => {
                push("--collision-output", s(&d.join("collision.xml")));
                push("--statistic-output", s(&d.join("statistic.xml")));
            }
            None => {
                for k in ["collision-output", "statistic-output"] {
                    if has(k) {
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
                if has("fcd-output") {
                    push("--fcd-output", null.clone());
                    push("--device.fcd.period", "1000000".into());
                }
            }
        }
        // Every other output the scenario's config names is relative to that file, so
        // parallel runs of one scenario would all write (and break) the same file: each run
        // writes its own copy into its folder instead.
        if let Some(f) = self.ssm_path() {
            push("--device.ssm.probability", "1".into());
            push("--device.ssm.measures", SSM_MEASURES.into());
            push("--device.ssm.thresholds", SSM_THRESHOLDS.into());
            push("--device.ssm.file", s(&f));
        }
        for (key, files) in redirected_outputs(&entries, self.out_dir.as_deref()) {
            if !(key == "device.ssm.file" && self.ssm_path().is_some()) {
                push(&format!("--{key}"), files);
            }
        }
        // A prefix from the config would be put in front of every path above.
        if has("output-prefix") {
            push("--output-prefix=", String::new());
        }
        Ok(a)
    }
}

/// The sublane model of a run (`--lateral-resolution`). Job files written before it existed
/// hold a number (the resolution) or `null` (off); they still read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", from = "LateralRepr")]
pub enum Lateral {
    /// Whatever the scenario's config says (nothing is passed): its lane changers run as it
    /// configured them.
    Scenario,
    /// Off, even if the config switches it on: every lane changer is the vType's own.
    Off,
    /// On at this resolution (m): every vType's lane changer becomes SL2015, and a vType
    /// naming `laneChangeModel="LC2013"` is an error in SUMO.
    Resolution(f64),
}

/// [`Lateral`] as stored now, or as a plain resolution / `null` before.
#[derive(Deserialize)]
#[serde(untagged)]
enum LateralRepr {
    Old(Option<f64>),
    New(LateralTagged),
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum LateralTagged {
    Scenario,
    Off,
    Resolution(f64),
}

impl From<LateralRepr> for Lateral {
    fn from(r: LateralRepr) -> Self {
        match r {
            LateralRepr::Old(Some(x)) => Lateral::Resolution(x),
            LateralRepr::Old(None) => Lateral::Off,
            LateralRepr::New(LateralTagged::Scenario) => Lateral::Scenario,
            LateralRepr::New(LateralTagged::Off) => Lateral::Off,
            LateralRepr::New(LateralTagged::Resolution(x)) => Lateral::Resolution(x),
        }
    }
}

impl Lateral {
    /// The resolution in force, given the scenario config's own value (`None` when it sets none).
    pub fn in_force(self, config: Option<f64>) -> Option<f64> {
        match self {
            Lateral::Scenario => config.filter(|r| *r > 0.0),
            Lateral::Off => None,
            Lateral::Resolution(r) => Some(r),
        }
    }
}

/// What SUMO does once two vehicles collide (`--collision.action`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionAction {
    /// The scenario config's own action (SUMO's default `teleport` if it names none).
    Scenario,
    /// Record and drive on (the vehicles pass through each other).
    #[default]
    Warn,
    /// Record and teleport the collider ahead (SUMO's default). Collisions of vehicles moved by
    /// `moveToXY` in the last 10 s are then not detected at all.
    Teleport,
    /// Record and stop both vehicles for `--collision.stoptime`.
    Stop,
    /// Record and remove both vehicles.
    Remove,
    /// Not even record.
    None,
}

impl CollisionAction {
    /// The value of `--collision.action`, or `None` to leave the scenario's.
    pub fn sumo_value(self) -> Option<&'static str> {
        match self {
            CollisionAction::Scenario => None,
            CollisionAction::Warn => Some("warn"),
            CollisionAction::Teleport => Some("teleport"),
            CollisionAction::Stop => Some("stop"),
            CollisionAction::Remove => Some("remove"),
            CollisionAction::None => Some("none"),
        }
    }
}

/// The value the scenario's config gives option `key` (`lateral-resolution`,
/// `collision.action`, ...), if any.
pub fn config_value(config: &Path, key: &str) -> Result<Option<String>, CosimError> {
    Ok(config_entries(config)?
        .into_iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v))
}

/// The SSM device's measures (`--device.ssm.measures`).
pub const SSM_MEASURES: &str = "TTC DRAC PET";
/// Their thresholds, in the same order (`--device.ssm.thresholds`, SUMO's defaults): a
/// conflict is logged while TTC < 3 s, DRAC > 3 m/s² or PET < 2 s.
pub const SSM_THRESHOLDS: &str = "3.0 3.0 2.0";

/// Output options this setup writes itself (or sends to `/dev/null`).
const OWN_OUTPUTS: [&str; 3] = ["collision-output", "statistic-output", "fcd-output"];

/// File names this setup writes into a run's folder, which a redirected output must not take.
const OWN_FILES: [&str; 6] = [
    "collision.xml",
    "statistic.xml",
    "fcd.xml",
    "ssm.xml",
    "builtin.add.xml",
    "timing.json",
];

/// Whether a config option names a file SUMO writes (e.g. `tripinfo-output`, `netstate-dump`,
/// `device.ssm.file`, `log`). Options of the form `X-output.Y` are settings of an output
/// (`fcd-output.attributes`) or inputs (`fcd-output.filter-edges.input-file`), not outputs.
pub fn is_output_option(key: &str) -> bool {
    // `tripinfo`, `vehroutes`, `summary`, `ndump`, `netstate` are SUMO's synonyms.
    const NAMED: [&str; 10] = [
        "netstate-dump",
        "ndump",
        "netstate",
        "tripinfo",
        "vehroutes",
        "summary",
        "log",
        "log-file",
        "message-log",
        "error-log",
    ];
    key.ends_with("-output")
        || key.ends_with(".output")
        || NAMED.contains(&key)
        || (key.starts_with("device.") && key.ends_with(".file"))
        || key == "save-state.files"
}

/// The outputs named in a config's `entries` that are not [`OWN_OUTPUTS`], each with its
/// new value: `out_dir/<basename>` (comma-separated for file lists), or `/dev/null` without a
/// folder. A basename already taken in the folder gets the option name in front
/// (`tripinfo-output.statistic.xml`).
fn redirected_outputs(
    entries: &[(String, String)],
    out_dir: Option<&Path>,
) -> Vec<(String, String)> {
    let mut taken: Vec<String> = OWN_FILES.iter().map(|f| f.to_string()).collect();
    let mut out: Vec<(String, String)> = Vec::new();
    for (key, value) in entries {
        if !is_output_option(key)
            || OWN_OUTPUTS.contains(&key.as_str())
            || out.iter().any(|(k, _)| k == key)
        {
            continue;
        }
        let files: Vec<&str> = value
            .split(',')
            .map(str::trim)
            .filter(|f| !f.is_empty())
            .collect();
        if files.is_empty() {
            continue;
        }
        let value = match out_dir {
            None => vec!["/dev/null".to_string(); files.len()].join(","),
            Some(d) => files
                .iter()
                .map(|f| {
                    let base = Path::new(f)
                        .file_name()
                        .map_or_else(|| key.clone(), |b| b.to_string_lossy().into_owned());
                    let name = if taken.contains(&base) {
                        format!("{key}.{base}")
                    } else {
                        base
                    };
                    taken.push(name.clone());
                    d.join(name).to_string_lossy().into_owned()
                })
                .collect::<Vec<_>>()
                .join(","),
        };
        out.push((key.clone(), value));
    }
    out
}

/// Every option of a `.sumocfg` as (name, value), in file order: elements with a `value`
/// (or SUMO's short `v`) attribute, at any depth.
pub fn config_entries(config: &Path) -> Result<Vec<(String, String)>, CosimError> {
    // Through the guard: a NUL byte or a file past MAX_TEXT bytes ends the read at once.
    let text = riskfield_model::guard::read_text(config, riskfield_model::guard::MAX_TEXT)
        .map_err(|e| match e {
            riskfield_model::guard::TextError::Io(e) => CosimError::Io {
                path: config.to_owned(),
                message: e.to_string(),
            },
            riskfield_model::guard::TextError::At { line, message, .. } => CosimError::Parse {
                path: config.to_owned(),
                line,
                message,
            },
        })?;
    let mut reader = Reader::from_str(&text);
    let mut out = Vec::new();
    let line_at = |pos: usize| crate::xml::line_at(text.as_bytes(), pos);
    loop {
        let pos = reader.buffer_position() as usize;
        match reader.read_event() {
            Err(e) => {
                return Err(CosimError::Parse {
                    path: config.to_owned(),
                    line: line_at(pos),
                    message: format!("malformed XML: {e}"),
                })
            }
            Ok(Event::Eof) => break,
            Ok(Event::Start(e)) | Ok(Event::Empty(e)) => {
                for a in e.attributes() {
                    let a = a.map_err(|err| CosimError::Parse {
                        path: config.to_owned(),
                        line: line_at(pos),
                        message: format!("bad attribute: {err}"),
                    })?;
                    if matches!(a.key.as_ref(), b"value" | b"v") {
                        let name = String::from_utf8_lossy(e.name().as_ref()).into_owned();
                        let value = a.unescape_value().map_or_else(
                            |_| String::from_utf8_lossy(&a.value).into_owned(),
                            |v| v.into_owned(),
                        );
                        out.push((name, value));
                    }
                }
            }
            Ok(_) => {}
        }
    }
    Ok(out)
}

/// The simulation time of a SUMO state file (the `time` of its `<snapshot>`). Only plain XML
/// states are read (not `.sbx` or gzip).
pub fn state_time(path: &Path) -> Result<f64, CosimError> {
    let text = std::fs::read_to_string(path).map_err(|e| CosimError::Io { path: path.to_owned(), message: format!("{e} (a warm start needs a plain XML state file, saved with --save-state.files NAME.xml)") })?;
    let mut reader = Reader::from_str(&text);
    loop {
        let pos = reader.buffer_position() as usize;
        let line = || crate::xml::line_at(text.as_bytes(), pos);
        match reader.read_event() {
            Err(e) => {
                return Err(CosimError::Parse {
                    path: path.to_owned(),
                    line: line(),
                    message: format!("malformed XML: {e}"),
                })
            }
            Ok(Event::Eof) => {
                return Err(CosimError::Parse {
                    path: path.to_owned(),
                    line: 1,
                    message: "no <snapshot> element: not a SUMO state file".into(),
                })
            }
            Ok(Event::Start(e)) | Ok(Event::Empty(e)) if e.name().as_ref() == b"snapshot" => {
                for a in e.attributes().flatten() {
                    if a.key.as_ref() == b"time" {
                        let v = String::from_utf8_lossy(&a.value).into_owned();
                        return v
                            .parse::<f64>()
                            .ok()
                            .filter(|t| t.is_finite() && *t >= 0.0)
                            .ok_or_else(|| CosimError::Parse {
                                path: path.to_owned(),
                                line: line(),
                                message: format!("snapshot time {v:?} is not a time"),
                            });
                    }
                }
                return Err(CosimError::Parse {
                    path: path.to_owned(),
                    line: line(),
                    message: "<snapshot> has no time".into(),
                });
            }
            Ok(_) => {}
        }
    }
}

/// Files listed under `key` (e.g. `additional-files`) in a `.sumocfg`, resolved against its
/// folder.
pub fn config_files(config: &Path, key: &str) -> Result<Vec<PathBuf>, CosimError> {
    let dir = config.parent().unwrap_or(Path::new("."));
    Ok(config_entries(config)?
        .into_iter()
        .filter(|(k, _)| k == key)
        .flat_map(|(_, v)| {
            v.split([',', ' '])
                .filter(|f| !f.is_empty())
                .map(|f| dir.join(f))
                .collect::<Vec<_>>()
        })
        .collect())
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
            _ => Err(format!(
                "unknown obstacle term {s:?} (expected paper or footprint)"
            )),
        }
    }
}

/// How egos (risk-field drivers or SUMO's built-in ones) enter the scenario and drive: where
/// and when they depart ([`Depart`]), their size ([`CarSize`]), their driver model
/// ([`DriverModel`]), what they perceive ([`PerceptionSetup`]), the paved road ([`RoadExtent`])
/// and when their run ends ([`Finish`]).
///
/// Stored (in `job.json` and `plan.json`) as one flat object, field for field as before the
/// grouping (a private flat `EgoFile`), so that old plans resume and a rerun writes the same bytes.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "EgoFile", into = "EgoFile")]
pub struct EgoSetup {
    /// Where, when and as what the egos depart.
    pub depart: Depart,
    /// The car's size (it must match the vType).
    pub body: CarSize,
    /// The driver model.
    pub model: DriverModel,
    /// What an ego perceives.
    pub perception: PerceptionSetup,
    /// The paved road around the departure lane.
    pub road: RoadExtent,
    /// When an ego's drive ends.
    pub finish: Finish,
}

/// Where, when and as what the egos of a run depart.
#[derive(Debug, Clone, PartialEq)]
pub struct Depart {
    /// Route id of the ego route (the course's route; the only one when `routes` is empty).
    pub route: String,
    /// Routes the egos cycle through (ego `i` takes `routes[i % len]`); empty: `route` only.
    pub routes: Vec<String>,
    /// Departure time of the first ego (s); ego `i` departs `i * spacing` later.
    pub time: f64,
    /// vType id of ego cars.
    pub vtype: String,
    /// Departure position of the front bumper (m along the first lane).
    pub pos: f64,
    /// Departure speed (m/s); `None` is the course's target speed.
    pub speed: Option<f64>,
    /// Departure lane index (0 = rightmost).
    pub lane: u32,
    /// Seconds between the departures of the egos of one run.
    pub spacing: f64,
    /// Ego `i` of the run departs as ego `i + first_slot` would (route and time): a driver
    /// re-driven alone keeps the departure it had among the others, and so meets the same
    /// traffic.
    pub first_slot: usize,
    /// Non-empty: the egos are vehicles of the scenario's own flows, taken over as they
    /// depart ([`crate::share`]); ego `i` departs at `taken_over[i]` (s), SUMO inserts it.
    pub taken_over: Vec<f64>,
}

impl Default for Depart {
    fn default() -> Self {
        Self {
            route: "ego".into(),
            routes: Vec::new(),
            time: 0.0,
            vtype: "ego".into(),
            pos: 5.0,
            speed: None,
            lane: 0,
            spacing: 3.0,
            first_slot: 0,
            taken_over: Vec::new(),
        }
    }
}

impl Depart {
    /// The routes the egos take, in the order they cycle through them.
    pub fn route_ids(&self) -> Vec<&str> {
        if self.routes.is_empty() {
            vec![self.route.as_str()]
        } else {
            self.routes.iter().map(String::as_str).collect()
        }
    }

    /// Route and departure time (s) of ego `i` of a run: the routes in turn, departures
    /// `spacing` apart from `time`.
    pub fn of(&self, i: usize) -> (&str, f64) {
        let routes = self.route_ids();
        let i = i + self.first_slot;
        if let Some(&t) = self.taken_over.get(i) {
            return (routes[0], t);
        }
        (
            routes[i % routes.len()],
            self.time + i as f64 * self.spacing,
        )
    }
}

/// A car's size (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarSize {
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

impl Default for CarSize {
    fn default() -> Self {
        Self {
            length: 4.5,
            width: 1.8,
        }
    }
}

/// The egos' driver model: the risk field's kind and shape, and their lane choice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverModel {
    /// The risk model.
    pub risk: RiskKind,
    /// Preview time `delta_p` (s).
    pub preview: f64,
    /// Obstacle term of the risk field.
    pub obstacle_term: ObstacleChoice,
    /// Time gap `tau` of the `path` model's road-user term (s).
    pub time_gap: f64,
    /// Lane choice of `path` egos on a road of several lanes ([`riskfield_model::lanes`]):
    /// `None` keeps every ego on its departure lane (the paper's single centre line).
    pub lane_choice: Option<LaneChoice>,
    /// The emergency-braking reflex of `path` egos ([`riskfield_model::reflex`]): `None`, the
    /// risk field's controls alone.
    pub reflex: Option<Reflex>,
    /// A desired speed (m/s) every ego aims at (`--target-speed`). `None`: a `path` ego aims
    /// at SUMO's convention, the speed limit of the lane it is on times its speed factor,
    /// capped by its vType's `maxSpeed`; a `paper` ego at the course's target speed (the
    /// paper's model, bit for bit).
    pub target_speed: Option<f64>,
}

impl Default for DriverModel {
    fn default() -> Self {
        Self {
            risk: RiskKind::Paper,
            preview: 1.2,
            obstacle_term: ObstacleChoice::Paper,
            time_gap: default_time_gap(),
            lane_choice: None,
            reflex: None,
            target_speed: None,
        }
    }
}

/// What an ego perceives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionSetup {
    /// Where each step's traffic comes from: SUMO's subscriptions of every vehicle, or its
    /// context subscriptions around the watched vehicles.
    pub mode: PerceptionMode,
    /// How far an ego perceives other vehicles (m).
    pub radius: f64,
    /// Whether egos perceive each other (SUMO's own vehicles they always perceive).
    pub see_egos: bool,
}

impl Default for PerceptionSetup {
    fn default() -> Self {
        Self {
            mode: PerceptionMode::default(),
            radius: default_perception_radius(),
            see_egos: false,
        }
    }
}

/// The paved road's extent around the departure lane's centre line (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadExtent {
    /// Left of the lane centre line (m; two 3 m lanes: 4.5).
    pub left: f64,
    /// Right of the lane centre line (m; half the lane: 1.5).
    pub right: f64,
}

impl RoadExtent {
    /// The paved road beside the centre of lane `lane` of a road whose lanes are `widths`
    /// wide (m, rightmost first): the lanes right of it and half its own on the right, the
    /// rest on the left.
    pub fn across(widths: &[f64], lane: usize) -> Self {
        let right =
            widths.iter().take(lane).sum::<f64>() + 0.5 * widths.get(lane).copied().unwrap_or(0.0);
        Self {
            left: widths.iter().sum::<f64>() - right,
            right,
        }
    }
}

impl Default for RoadExtent {
    fn default() -> Self {
        Self {
            left: 4.5,
            right: 1.5,
        }
    }
}

/// When an ego's drive ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finish {
    /// Give up on an ego after this long in the network (s).
    pub max_time: f64,
    /// The course counts as finished when the front bumper is this close to its end (m).
    pub margin: f64,
}

impl Default for Finish {
    fn default() -> Self {
        Self {
            max_time: 600.0,
            margin: 1.0,
        }
    }
}

/// [`EgoSetup`] as stored: one flat object whose fields keep their names and order from before
/// the grouping (a batch folder's `plan.json` is compared byte for byte on resume).
#[derive(Serialize, Deserialize)]
struct EgoFile {
    route: String,
    // Left out when default, so that plans written before the field existed still resume.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    routes: Vec<String>,
    #[serde(default, skip_serializing_if = "is_zero")]
    depart: f64,
    vtype: String,
    length: f64,
    width: f64,
    depart_pos: f64,
    depart_speed: Option<f64>,
    depart_lane: u32,
    spacing: f64,
    preview: f64,
    obstacle_term: ObstacleChoice,
    max_time: f64,
    finish_margin: f64,
    road_left: f64,
    road_right: f64,
    #[serde(default)]
    risk: RiskKind,
    #[serde(default = "default_time_gap")]
    time_gap: f64,
    #[serde(default)]
    see_egos: bool,
    #[serde(default = "default_perception_radius")]
    perception_radius: f64,
    #[serde(default, skip_serializing_if = "PerceptionMode::is_default")]
    perception: PerceptionMode,
    #[serde(default, skip_serializing_if = "is_zero_usize")]
    first_slot: usize,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    taken_over: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    lane_choice: Option<LaneChoice>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reflex: Option<Reflex>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    target_speed: Option<f64>,
}

impl From<EgoFile> for EgoSetup {
    fn from(f: EgoFile) -> Self {
        Self {
            depart: Depart {
                route: f.route,
                routes: f.routes,
                time: f.depart,
                vtype: f.vtype,
                pos: f.depart_pos,
                speed: f.depart_speed,
                lane: f.depart_lane,
                spacing: f.spacing,
                first_slot: f.first_slot,
                taken_over: f.taken_over,
            },
            body: CarSize {
                length: f.length,
                width: f.width,
            },
            model: DriverModel {
                risk: f.risk,
                preview: f.preview,
                obstacle_term: f.obstacle_term,
                time_gap: f.time_gap,
                lane_choice: f.lane_choice,
                reflex: f.reflex,
                target_speed: f.target_speed,
            },
            perception: PerceptionSetup {
                mode: f.perception,
                radius: f.perception_radius,
                see_egos: f.see_egos,
            },
            road: RoadExtent {
                left: f.road_left,
                right: f.road_right,
            },
            finish: Finish {
                max_time: f.max_time,
                margin: f.finish_margin,
            },
        }
    }
}

impl From<EgoSetup> for EgoFile {
    fn from(e: EgoSetup) -> Self {
        let EgoSetup {
            depart: d,
            body,
            model,
            perception,
            road,
            finish,
        } = e;
        Self {
            route: d.route,
            routes: d.routes,
            depart: d.time,
            vtype: d.vtype,
            length: body.length,
            width: body.width,
            depart_pos: d.pos,
            depart_speed: d.speed,
            depart_lane: d.lane,
            spacing: d.spacing,
            preview: model.preview,
            obstacle_term: model.obstacle_term,
            max_time: finish.max_time,
            finish_margin: finish.margin,
            road_left: road.left,
            road_right: road.right,
            risk: model.risk,
            time_gap: model.time_gap,
            see_egos: perception.see_egos,
            perception_radius: perception.radius,
            perception: perception.mode,
            first_slot: d.first_slot,
            taken_over: d.taken_over,
            lane_choice: model.lane_choice,
            reflex: model.reflex,
            target_speed: model.target_speed,
        }
    }
}

fn is_zero_usize(x: &usize) -> bool {
    *x == 0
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
        PathRisk {
            length: self.body.length,
            width: self.body.width,
            time_gap: self.model.time_gap,
            edges: self.road_edges(0.0),
            ..PathRisk::default()
        }
    }

    /// The paved road's extent left and right of a centre line `offset` m left of the
    /// departure lane's (`None` when that line lies off the road).
    pub fn road_edges(&self, offset: f64) -> Option<(f64, f64)> {
        let (l, r) = (self.road.left - offset, self.road.right + offset);
        (l > 0.0 && r > 0.0 && l.is_finite() && r.is_finite()).then_some((l, r))
    }

    /// Number of weights a driver needs under the egos' risk model.
    pub fn weight_count(&self) -> usize {
        self.model.risk.weight_names().len()
    }

    /// The routes the egos take, in the order they cycle through them.
    pub fn route_ids(&self) -> Vec<&str> {
        self.depart.route_ids()
    }

    /// Route and departure time (s) of ego `i` of a run ([`Depart::of`]).
    pub fn departure(&self, i: usize) -> (&str, f64) {
        self.depart.of(i)
    }
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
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
    /// The driver's speed factor: its desired speed is the lane's speed limit times this,
    /// capped by the vType's `maxSpeed` (`path` drivers, unless the setup fixes a target
    /// speed). `None`: the factor SUMO drew for the vehicle from its vType's `speedFactor`
    /// and `speedDev`. Plans written before it existed read as `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_factor: Option<f64>,
}

/// A deterministic 64-bit mix (SplitMix64) for deriving per-driver seeds from one seed.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        ^ index
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0x6A09_E667_F3BC_C909);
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
        std::fs::write(
            &cfg,
            "<configuration><output><fcd-output value=\"f.xml\"/></output></configuration>",
        )
        .unwrap();
        let s = SumoSetup::new(&cfg);
        let a = s.args().unwrap();
        assert!(a
            .windows(2)
            .any(|w| w[0] == "--fcd-output" && w[1] == "/dev/null"));
        let has = |k: &str, v: &str| a.windows(2).any(|w| w[0] == k && w[1] == v);
        assert!(has("--collision.action", "warn"));
        assert!(has("--collision.mingap-factor", "0"));
        assert!(has("--lateral-resolution", "0.3"));
        assert!(has("--step-method.ballistic", "true"));
        assert!(
            !a.iter().any(|x| x == "--no-warnings"),
            "SUMO's warnings are shown by default"
        );
        assert_eq!(a[0], "sumo");
    }

    #[test]
    fn lateral_settings_round_trip_and_old_job_files_read() {
        for l in [Lateral::Scenario, Lateral::Off, Lateral::Resolution(0.3)] {
            let text = serde_json::to_string(&l).unwrap();
            assert_eq!(serde_json::from_str::<Lateral>(&text).unwrap(), l, "{text}");
        }
        assert_eq!(
            serde_json::from_str::<Lateral>("0.3").unwrap(),
            Lateral::Resolution(0.3)
        );
        assert_eq!(
            serde_json::from_str::<Lateral>("null").unwrap(),
            Lateral::Off
        );
    }

    #[test]
    fn the_scenario_settings_stand_unless_the_setup_says_otherwise() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("s.sumocfg");
        std::fs::write(&cfg, "<configuration><processing><lateral-resolution value=\"0.8\"/><collision.action value=\"remove\"/></processing></configuration>").unwrap();
        let mut s = SumoSetup::new(&cfg);
        s.lateral_resolution = Lateral::Scenario;
        s.collision_action = CollisionAction::Scenario;
        let a = s.args().unwrap();
        assert!(
            !a.iter()
                .any(|x| x.starts_with("--lateral-resolution") || x == "--collision.action"),
            "{a:?}"
        );
        assert_eq!(
            config_value(&cfg, "lateral-resolution").unwrap().as_deref(),
            Some("0.8")
        );
        assert_eq!(Lateral::Scenario.in_force(Some(0.8)), Some(0.8));
        s.lateral_resolution = Lateral::Off;
        s.collision_action = CollisionAction::Teleport;
        s.quiet = true;
        let a = s.args().unwrap();
        assert!(
            a.iter().any(|x| x == "--lateral-resolution=-1")
                && a.windows(2)
                    .any(|w| w[0] == "--collision.action" && w[1] == "teleport"),
            "{a:?}"
        );
        assert!(a.iter().any(|x| x == "--no-warnings"));
    }

    #[test]
    fn reads_additional_files_of_a_config() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("a.sumocfg");
        std::fs::write(&cfg, r#"<configuration><input><net-file value="n.net.xml"/><additional-files value="a.xml,b.xml"/></input></configuration>"#).unwrap();
        let f = config_files(&cfg, "additional-files").unwrap();
        assert_eq!(f, vec![dir.path().join("a.xml"), dir.path().join("b.xml")]);
        std::fs::write(&cfg, "<configuration><input>\n<net-file value=\"n\"/></inp").unwrap();
        assert!(matches!(
            config_files(&cfg, "additional-files"),
            Err(CosimError::Parse { .. })
        ));
    }

    #[test]
    fn every_output_of_the_config_is_redirected() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("s.sumocfg");
        std::fs::write(
            &cfg,
            r#"<configuration><output>
<tripinfo-output value="trips.xml"/><summary value="sub/sum.xml"/><device.ssm.file value="conflicts.xml"/>
<lanechange-output value="statistic.xml"/><save-state.files value="a.xml,b.xml"/><output-prefix value="x_"/>
<fcd-output.attributes value="x,y"/><fcd-output.filter-edges.input-file value="edges.txt"/><fcd-output value="f.xml"/>
</output></configuration>"#,
        )
        .unwrap();
        let mut s = SumoSetup::new(&cfg);
        s.out_dir = Some("/runs/r1".into());
        let a = s.args().unwrap();
        let has = |k: &str, v: &str| a.windows(2).any(|w| w[0] == k && w[1] == v);
        assert!(has("--tripinfo-output", "/runs/r1/trips.xml"), "{a:?}");
        assert!(has("--summary", "/runs/r1/sum.xml"), "{a:?}");
        assert!(has("--device.ssm.file", "/runs/r1/conflicts.xml"), "{a:?}");
        // Our own statistic.xml keeps its name; the scenario's file of that name moves aside.
        assert!(
            has(
                "--lanechange-output",
                "/runs/r1/lanechange-output.statistic.xml"
            ),
            "{a:?}"
        );
        assert!(has("--statistic-output", "/runs/r1/statistic.xml"), "{a:?}");
        assert!(
            has("--save-state.files", "/runs/r1/a.xml,/runs/r1/b.xml"),
            "{a:?}"
        );
        assert!(a.contains(&"--output-prefix=".to_string()), "{a:?}");
        // Settings and inputs of an output are left alone; FCD is off without `fcd`.
        assert!(
            !a.iter()
                .any(|x| x.contains("attributes") || x.contains("input-file")),
            "{a:?}"
        );
        assert!(has("--fcd-output", "/dev/null"), "{a:?}");
        // With the SSM device on, its file is ours (once) and the thresholds follow the measures.
        s.ssm = true;
        let a = s.args().unwrap();
        let has = |k: &str, v: &str| a.windows(2).any(|w| w[0] == k && w[1] == v);
        assert!(
            has("--device.ssm.file", "/runs/r1/ssm.xml") && has("--device.ssm.probability", "1"),
            "{a:?}"
        );
        assert!(
            has("--device.ssm.measures", "TTC DRAC PET")
                && has("--device.ssm.thresholds", "3.0 3.0 2.0"),
            "{a:?}"
        );
        assert_eq!(
            a.iter().filter(|x| *x == "--device.ssm.file").count(),
            1,
            "{a:?}"
        );
        s.ssm = false;
        s.out_dir = None;
        let a = s.args().unwrap();
        let has = |k: &str, v: &str| a.windows(2).any(|w| w[0] == k && w[1] == v);
        assert!(
            has("--tripinfo-output", "/dev/null") && has("--device.ssm.file", "/dev/null"),
            "{a:?}"
        );
        assert!(has("--save-state.files", "/dev/null,/dev/null"), "{a:?}");
    }

    #[test]
    fn parallel_runs_write_their_own_tripinfo() {
        let dir = tempfile::tempdir().unwrap();
        let scen = dir.path().join("scenario");
        std::fs::create_dir(&scen).unwrap();
        let routes = r#"<route id="r" edges="ab"/>
<vehicle id="v0" route="r" depart="0"/><vehicle id="v1" route="r" depart="2"/>"#;
        let cfg =
            crate::testing::straight_road(&scen, routes, r#"<tripinfo-output value="trips.xml"/>"#);
        let runs: Vec<PathBuf> = (0..2).map(|i| dir.path().join(format!("run{i}"))).collect();
        let children: Vec<_> = runs
            .iter()
            .map(|run| {
                std::fs::create_dir(run).unwrap();
                let mut s = SumoSetup::new(&cfg);
                s.out_dir = Some(run.clone());
                crate::testing::run_sumo(&s.args().unwrap())
            })
            .collect();
        children.into_iter().for_each(crate::testing::wait_ok);
        for run in &runs {
            let text = crate::testing::well_formed(&run.join("trips.xml"));
            assert_eq!(
                text.matches("<tripinfo ").count(),
                2,
                "{}: {text}",
                run.display()
            );
        }
        assert!(
            !scen.join("trips.xml").exists(),
            "the scenario folder got a tripinfo file"
        );
    }

    #[test]
    fn egos_cycle_through_the_routes_spacing_apart() {
        let mut e = EgoSetup::default();
        (e.depart.time, e.depart.spacing) = (7.0, 2.5);
        assert_eq!(
            (e.departure(0), e.departure(3)),
            (("ego", 7.0), ("ego", 14.5))
        );
        e.depart.routes = vec!["a".into(), "b".into(), "c".into()];
        let d: Vec<(&str, f64)> = (0..5).map(|i| e.departure(i)).collect();
        assert_eq!(
            d,
            [
                ("a", 7.0),
                ("b", 9.5),
                ("c", 12.0),
                ("a", 14.5),
                ("b", 17.0)
            ]
        );
        // Settings written before the fields existed load, and defaults write as before
        // (a batch folder's plan.json is compared byte for byte on resume).
        let old = serde_json::to_value(EgoSetup::default()).unwrap();
        assert!(
            old.get("routes").is_none() && old.get("depart").is_none(),
            "{old}"
        );
        assert!(serde_json::to_value(SumoSetup::new("s.sumocfg"))
            .unwrap()
            .get("ssm")
            .is_none());
        let back: EgoSetup = serde_json::from_value(old).unwrap();
        assert_eq!(back, EgoSetup::default());
        let e2: EgoSetup = serde_json::from_value(serde_json::to_value(&e).unwrap()).unwrap();
        assert_eq!(e2, e);
        // A later slot departs as that slot of the full run would.
        let mut later = e.clone();
        later.depart.first_slot = 3;
        assert_eq!(later.departure(0), e.departure(3));
        assert_eq!(later.departure(1), e.departure(4));
    }

    /// An ego as a `plan.json` stored it before the grouping (flat, `riskfield population`
    /// on night-course-traffic) reads into the groups and writes back byte for byte.
    #[test]
    fn a_flat_ego_of_an_old_plan_reads_and_writes_back_the_same_bytes() {
        let old = r#"{
  "route": "ego",
  "routes": [
    "ego",
    "ego2"
  ],
  "depart": 12.0,
  "vtype": "ego",
  "length": 4.5,
  "width": 1.8,
  "depart_pos": 5.0,
  "depart_speed": null,
  "depart_lane": 1,
  "spacing": 20.0,
  "preview": 1.2,
  "obstacle_term": "paper",
  "max_time": 120.0,
  "finish_margin": 1.0,
  "road_left": 4.5,
  "road_right": 1.5,
  "risk": "path",
  "time_gap": 1.0,
  "see_egos": false,
  "perception_radius": 200.0,
  "first_slot": 2,
  "lane_choice": {
    "weights": [
      20.0,
      1.0,
      2.0,
      4.0,
      3.0
    ],
    "horizon": 10.0,
    "b_safe": 4.0,
    "interval": 1.0,
    "time_gap": 1.0,
    "standstill": 2.0,
    "decel": 2.0,
    "accel": 1.5
  }
}"#;
        let e: EgoSetup = serde_json::from_str(old).unwrap();
        assert_eq!(
            (
                e.depart.time,
                e.depart.lane,
                e.depart.spacing,
                e.depart.first_slot
            ),
            (12.0, 1, 20.0, 2)
        );
        assert_eq!(e.depart.routes, ["ego", "ego2"]);
        assert_eq!((e.body.length, e.body.width), (4.5, 1.8));
        assert_eq!((e.model.risk, e.model.preview), (RiskKind::Path, 1.2));
        assert_eq!(e.model.lane_choice, Some(LaneChoice::default()));
        assert_eq!((e.finish.max_time, e.finish.margin), (120.0, 1.0));
        assert_eq!((e.road.left, e.road.right), (4.5, 1.5));
        assert_eq!(e.perception.radius, 200.0);
        assert_eq!(serde_json::to_string_pretty(&e).unwrap(), old);
        // Fields written by older versions still default.
        let mut v: serde_json::Value = serde_json::from_str(old).unwrap();
        for k in [
            "risk",
            "time_gap",
            "see_egos",
            "perception_radius",
            "lane_choice",
        ] {
            v.as_object_mut().unwrap().remove(k);
        }
        let e: EgoSetup = serde_json::from_value(v).unwrap();
        assert_eq!(e.model.risk, RiskKind::Paper);
        assert_eq!(e.perception, PerceptionSetup::default());
    }

    #[test]
    fn seeds_differ_per_index() {
        assert_ne!(mix_seed(1, 0), mix_seed(1, 1));
        assert_ne!(mix_seed(1, 0), mix_seed(2, 0));
        assert_eq!(mix_seed(7, 3), mix_seed(7, 3));
    }
}
