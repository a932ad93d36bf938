//! Options and helpers shared by several subcommands.

use anyhow::bail;
use anyhow::Context;
use anyhow::Result;
use riskfield_model::{
    ControlGrid, Course, ObstacleTerm, PathRisk, RiskField, RiskKind, Traffic, Weights,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Exit status of a command whose batch ran to its end, summary written, but with at least
/// one driver whose run ended in error (exit 2 stays for bad input, 1 for anything else).
pub const EXIT_DRIVER_ERRORS: u8 = 3;

static FAILED_DRIVERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

static SETUP_NOTE: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// What a batch chose for SUMO (sublane model, collision action), said when its runs start.
pub fn set_setup_note(note: String) {
    if let Ok(mut n) = SETUP_NOTE.lock() {
        *n = Some(note);
    }
}

/// The note of [`set_setup_note`], once.
pub fn take_setup_note() -> Option<String> {
    SETUP_NOTE.lock().ok().and_then(|mut n| n.take())
}

/// Records drivers of a finished batch that ended in error; the command then exits with
/// [`EXIT_DRIVER_ERRORS`] after writing everything it writes.
pub fn note_failed_drivers(n: usize) {
    FAILED_DRIVERS.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
}

/// Drivers recorded by [`note_failed_drivers`] so far.
pub fn failed_drivers() -> usize {
    FAILED_DRIVERS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Creates the folders an output file goes into (`--out out/fit.json` in a fresh folder).
pub fn create_parent(path: &Path) -> Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display())),
        _ => Ok(()),
    }
}

/// Writes an output file, creating its folders first; errors name the file.
pub fn write_file(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    create_parent(path)?;
    std::fs::write(path, contents).with_context(|| format!("{}: cannot write", path.display()))
}

/// A user's value as echoed in a message, at most 40 characters.
pub use riskfield_cosim::cap;

/// Largest coordinate (m) a start position may have: a course of 10,000 km. Beyond it the
/// model's arithmetic overflows (a start at 1e308 wrote `inf` into a log its own reader
/// refuses).
pub const MAX_COORDINATE: f64 = 1e7;

/// Largest magnitude of a control grid's bounds: 100 m/s^2 or 100 rad/s, ten times what any
/// car does (`--u1-grid -1e308:1e308:21` once wrote `u1=-inf` into the log).
pub const MAX_CONTROL: f64 = 100.0;

/// Parses a finite number greater than 0 for clap (tolerances, widths).
pub fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "{:?} is not a finite number greater than 0",
            cap(s)
        )),
    }
}

/// Parses a time in the simulation (s) for clap: finite, from 0 to [`MAX_SECONDS`].
pub fn parse_time(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=MAX_SECONDS).contains(&v) => Ok(v),
        _ => Err(format!(
            "{} must be a number of seconds from 0 to {MAX_SECONDS:e}",
            cap(s)
        )),
    }
}

/// Highest target speed a course may have (m/s): 3,600 km/h.
pub const MAX_TARGET_SPEED: f64 = 1000.0;

/// Writes a course file, after checking that riskfield's own course reader takes it back:
/// finite coordinates within its bounds, a target speed of at most [`MAX_TARGET_SPEED`]
/// (`--target-speed 1e308`, or a 1e308 coordinate of a source file, were once written).
pub fn write_course(out: &Path, file: &riskfield_model::CourseFile) -> Result<()> {
    if !(file.target_speed.is_finite() && (0.0..=MAX_TARGET_SPEED).contains(&file.target_speed)) {
        bail!(
            "{}: not written: target speed {:e} m/s is not from 0 to {MAX_TARGET_SPEED} m/s",
            out.display(),
            file.target_speed
        );
    }
    Course::new(file.clone())
        .map_err(|e| anyhow::anyhow!("{}: not written: {e}", out.display()))?;
    let text = serde_json::to_string_pretty(file).context("serialising the course")?;
    write_file(out, text + "\n")
}

/// Longest duration (s) any option takes: 1,000,000 s (11.6 days). Beyond it positions
/// and times leave the range where the model's arithmetic means anything (a step of 1e308 s
/// overflows every distance).
pub const MAX_SECONDS: f64 = 1e6;

/// Parses a finite, positive number of seconds, at most [`MAX_SECONDS`], for clap.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{:?} is not a number", cap(s)))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!(
            "{} must be a positive, finite number of seconds",
            cap(s)
        ));
    }
    if v > MAX_SECONDS {
        return Err(format!(
            "{} s is more than the {MAX_SECONDS:e} s allowed",
            cap(s)
        ));
    }
    Ok(v)
}

/// Parses a finite number (of either sign) for clap.
pub fn parse_finite(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{:?} is not a finite number", cap(s))),
    }
}

/// The obstacle-term choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObstacleTermArg {
    /// The paper's point-to-obstacle distance.
    Paper,
    /// Distance from the car's footprint to the obstacle's edge.
    Footprint,
}

/// Model options shared by every command that evaluates the model on a course.
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Course file (JSON: centerline, obstacles, obstacle_diameter, target_speed, lane_width).
    #[arg(long, value_name = "FILE")]
    pub course: PathBuf,
    /// Risk model: `paper` (the paper's, weights A..E) or `path` (risks along the previewed
    /// path, obstacles with their sizes, road users; weights A..F).
    #[arg(long, value_enum, default_value_t = RiskArg::Paper)]
    pub risk: RiskArg,
    /// Road users: CSV `t,id,x,y,psi,v,length,width` (centre, math heading, m/s, m), seen by
    /// `--risk path`.
    #[arg(long, value_name = "FILE")]
    pub others: Option<PathBuf>,
    /// Time gap tau of the `path` model's road-user term (s).
    #[arg(long, default_value_t = 1.0, value_parser = parse_seconds)]
    pub time_gap: f64,
    /// Control grid acceleration axis MIN:MAX:COUNT (m/s^2); default -1:1:21 under `paper`,
    /// -3:1:21 under `path`.
    #[arg(long, value_name = "MIN:MAX:N", allow_hyphen_values = true)]
    pub u1_grid: Option<String>,
    /// Control grid turn-rate axis MIN:MAX:COUNT (rad/s).
    #[arg(
        long,
        default_value = "-0.5:0.5:21",
        value_name = "MIN:MAX:N",
        allow_hyphen_values = true
    )]
    pub u2_grid: String,
    /// Obstacle distance term.
    #[arg(long, value_enum, default_value_t = ObstacleTermArg::Paper)]
    pub obstacle_term: ObstacleTermArg,
    /// Car length (m) for the footprint obstacle term.
    #[arg(long, default_value_t = 4.5)]
    pub car_length: f64,
    /// Car width (m) for the footprint obstacle term.
    #[arg(long, default_value_t = 1.8)]
    pub car_width: f64,
}

impl ModelArgs {
    /// Loads the course and builds the grid and obstacle term.
    pub fn load(&self) -> Result<(Arc<Course>, ControlGrid, ObstacleTerm)> {
        let course = Arc::new(Course::load(&self.course)?);
        let u1 = self
            .u1_grid
            .clone()
            .unwrap_or_else(|| default_u1_grid(self.risk.kind()).to_string());
        for (name, axis) in [("--u1-grid", &u1), ("--u2-grid", &self.u2_grid)] {
            let ends: Vec<f64> = axis
                .split(':')
                .take(2)
                .filter_map(|p| p.trim().parse::<f64>().ok())
                .collect();
            if ends.iter().any(|v| v.abs() > MAX_CONTROL) {
                bail!(
                    "{name} {}: the bounds must lie within -{MAX_CONTROL}..{MAX_CONTROL}",
                    cap(axis)
                );
            }
        }
        let grid = ControlGrid::parse(&u1, &self.u2_grid)?;
        let term = match self.obstacle_term {
            ObstacleTermArg::Paper => ObstacleTerm::Paper,
            ObstacleTermArg::Footprint => ObstacleTerm::Footprint {
                length: self.car_length,
                width: self.car_width,
            },
        };
        Ok((course, grid, term))
    }

    /// The risk field of these options at `preview`.
    pub fn field(&self, preview: f64) -> Result<RiskField> {
        let (course, grid, term) = self.load()?;
        let risk = PathRisk {
            length: self.car_length,
            width: self.car_width,
            time_gap: self.time_gap,
            ..PathRisk::default()
        };
        Ok(RiskField::of_kind(
            self.risk.kind(),
            course,
            grid,
            preview,
            term,
            risk,
        )?)
    }

    /// The road users of `--others`, if given (only `--risk path` sees them).
    pub fn others(&self) -> Result<Option<Traffic>> {
        match &self.others {
            None => Ok(None),
            Some(p) => {
                if self.risk == RiskArg::Paper {
                    bail!("--others {}: road users are seen by --risk path only (the paper's model has no term for them)", p.display());
                }
                Ok(Some(Traffic::load(p)?))
            }
        }
    }

    /// Parses `--params` for the chosen risk model (five weights under `paper`, six under `path`).
    pub fn weights(&self, s: &str) -> Result<Weights> {
        let names = self.risk.kind().weight_names();
        Weights::parse(s, names).map_err(|e| {
            anyhow::anyhow!(
                "--params: {e} (--risk {} takes {})",
                self.risk.kind().name(),
                names.join(",")
            )
        })
    }
}

/// The default acceleration axis of a risk model.
pub fn default_u1_grid(kind: RiskKind) -> &'static str {
    match kind {
        RiskKind::Paper => "-1:1:21",
        RiskKind::Path => "-3:1:21",
    }
}

/// The risk model on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RiskArg {
    /// The paper's model (weights A..E).
    Paper,
    /// Risks along the previewed path and from road users (weights A..F).
    Path,
}

impl RiskArg {
    /// The model's kind.
    pub fn kind(self) -> RiskKind {
        match self {
            Self::Paper => RiskKind::Paper,
            Self::Path => RiskKind::Path,
        }
    }
}
