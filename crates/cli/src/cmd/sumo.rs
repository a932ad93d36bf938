//! `riskfield sumo`: risk-field egos driving in SUMO, and SUMO's own drivers beside them.
//!
//! - `sumo run --scenario DIR (--params A,B,C,D,E | --drivers FILE) --out DIR`: one row per
//!   driver in `DIR/summary.json` and `DIR/summary.csv`, SUMO's outputs per run in
//!   `DIR/runs/<run>/`.
//! - `sumo compare --scenario DIR --models riskfield,krauss,idm,sl2015 --out DIR`: the
//!   side-by-side table (`compare.md`, `compare.csv`) and a bar chart (`compare.png`).
//! - `sumo bench --scenario DIR --egos 1,10,100`: ego-steps per second and the cost per
//!   ego-step split into decision, bridge overhead and SUMO's own work, next to SL2015
//!   vehicles (`bench.md`, `bench.json` in the output folder).
//! - `sumo worker OUT JOB` (hidden): one SUMO run in this process; the batch runner
//!   launches it.

use clap::builder::TypedValueParser as _;
use super::common::{ObstacleTermArg, RiskArg};
use riskfield_model::Weights;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use riskfield_bridge::{Backend, LibsumoSim};
use riskfield_cosim::batch::{self, BatchEvent, DriverResult, Driving, Job, WorkerCommand};
use riskfield_cosim::catalog::{where_defined, Catalog};
use riskfield_cosim::population::{read_param_rows, ParamRow, Population};
use riskfield_cosim::setup::{config_value, mix_seed, CollisionAction, Lateral};
use riskfield_cosim::{BuiltinModel, DriverSpec, EgoSetup, ObstacleChoice, PerceptionMode, RunTiming, SumoSetup};
use riskfield_scenario::export::DEFAULT_TARGET_SPEED;
use riskfield_scenario::{ExportRequest, Network, RouteSet, SumoConfig};
use std::path::{Path, PathBuf};

/// Options of `riskfield sumo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Drive risk-field egos through a SUMO scenario and measure them.
    Run(RunArgs),
    /// Risk-field drivers next to SUMO's Krauss, IDM and SL2015 on the same course.
    Compare(CompareArgs),
    /// Benchmark: ego-steps per second for several ego counts, cost per ego-step.
    Bench(BenchArgs),
    /// Replay a finished run's FCD in sumo-gui (`OUT/runs/<run>`; a run of `--fcd-all`
    /// shows SUMO's vehicles and the obstacles too, otherwise the egos alone among the
    /// scenario's drawings).
    Replay(ReplayArgs),
    /// Run one job of a batch in this process (used by the batch runner).
    #[command(hide = true)]
    Worker(WorkerArgs),
}

/// Scenario and batch options shared by `sumo run`, `sumo compare` and `population`.
#[derive(Debug, Clone, clap::Args)]
pub struct BatchArgs {
    /// Scenario folder (or its .sumocfg); egos use its route and vType `ego` unless --route /
    /// --vtype say otherwise (they must exist).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Preview time delta_p (s).
    #[arg(long, default_value_t = 1.2, value_parser = super::common::parse_seconds)]
    pub preview: f64,
    /// Obstacle distance term of the risk field (`--risk paper` only).
    #[arg(long, value_enum, default_value_t = ObstacleTermArg::Paper)]
    pub obstacle_term: ObstacleTermArg,
    /// Risk model of the egos: `path` (risks along the previewed path, obstacles and road
    /// users from the live simulation; weights A..F) or `paper` (weights A..E).
    #[arg(long, value_enum, default_value_t = RiskArg::Path)]
    pub risk: RiskArg,
    /// Time gap tau of the `path` model's road-user term (s).
    #[arg(long, default_value_t = 1.0, value_parser = super::common::parse_seconds)]
    pub time_gap: f64,
    /// Egos of one run perceive each other. By default in `population` and `sumo compare`
    /// each perceives only SUMO's own vehicles, so that every driver is measured alone with
    /// the scenario's traffic; `sumo run` always lets everything see everything (unless
    /// `--independent`).
    #[arg(long)]
    pub interact: bool,
    /// Seed: drivers' samplers and SUMO's own randomness derive from it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel worker processes (one SUMO each).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: u64,
    /// Drivers per SUMO run, departing --spacing s apart (ego-ego contacts are counted apart;
    /// a driver that met another ego and whose SUMO and geometric collision counts disagree is
    /// driven again alone). Default: 1 for `sumo run` / `sumo compare`, 25 for `population`
    /// (amortises the ~0.3 s start of a SUMO process).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10000))]
    pub egos_per_run: Option<u64>,
    /// Seconds between departures of the drivers of one run (20 s = 400 m at 20 m/s).
    #[arg(long, default_value_t = 20.0, value_parser = super::common::parse_seconds)]
    pub spacing: f64,
    /// Give up on a driver after this long on the course (s).
    #[arg(long, default_value_t = 600.0, value_parser = super::common::parse_seconds)]
    pub max_time: f64,
    /// Keep SUMO's FCD output of the drivers per run (`runs/<run>/fcd.xml`, ~1 MB per
    /// driver); `sumo run` keeps it unless `--no-fcd`.
    #[arg(long)]
    pub fcd: bool,
    /// Equip every vehicle with SUMO's SSM device (TTC, DRAC, PET): `runs/<run>/ssm.xml`, and
    /// each driver's `min_ttc`, `ttc_below_1_5s`, `max_drac` in the summary. Always on for
    /// `sumo compare`.
    #[arg(long)]
    pub ssm: bool,
    /// Warm start: load SUMO's saved state (plain XML, e.g. from `sumo --save-state.times T
    /// --save-state.files state.xml`); the run begins at its time with the traffic it holds,
    /// and --depart counts from there.
    #[arg(long, value_name = "FILE")]
    pub load_state: Option<PathBuf>,
    /// With FCD output on, record every vehicle of the run (SUMO's traffic and obstacles too),
    /// not only the drivers.
    #[arg(long)]
    pub fcd_all: bool,
    /// Car length (m); default: the ego vType's (SUMO's 5 m if it gives none). A value that
    /// differs from the vType's by more than 1 mm is an error.
    #[arg(long, value_parser = car_size)]
    pub car_length: Option<f64>,
    /// Car width (m); default: the ego vType's (SUMO's 1.8 m if it gives none). A value that
    /// differs from the vType's by more than 1 mm is an error.
    #[arg(long, value_parser = car_size)]
    pub car_width: Option<f64>,
    /// Ego route id(s), repeatable or comma-separated; the drivers of a run take them in turn.
    /// The course (and so the metrics) follows the first. Default: `ego`.
    #[arg(long = "route", value_name = "ID", value_delimiter = ',')]
    pub routes: Vec<String>,
    /// vType id of the egos.
    #[arg(long, default_value = "ego")]
    pub vtype: String,
    /// Departure time of a run's first driver (s); the others follow --spacing s apart.
    #[arg(long, default_value_t = 0.0, value_parser = time_of_day)]
    pub depart: f64,
    /// Departure lane index (0 = rightmost); the course follows this lane.
    #[arg(long, default_value_t = 0)]
    pub depart_lane: u32,
    /// Departure position of the front bumper along the first lane (m).
    #[arg(long, default_value_t = 5.0, value_parser = non_negative)]
    pub depart_pos: f64,
    /// Target speed of the course (m/s; also the departure speed). Default: the course's (20).
    #[arg(long, value_parser = positive)]
    pub target_speed: Option<f64>,
    /// How each step's traffic reaches the egos: `bulk` (SUMO's subscriptions of every
    /// vehicle, one read, neighbours found by a grid in Rust) or `context` (SUMO's context
    /// subscriptions around each ego); both give every ego the same road users.
    #[arg(long, default_value = "bulk", value_name = "bulk|context")]
    pub perception: PerceptionMode,
    /// SUMO's sublane model: `auto` (the scenario config's own setting when it has one; else
    /// 0.3 m when the scenario has obstacles, which egos may pass inside a lane; else off),
    /// `none` (off, even if the config switches it on), or a resolution in metres. Under the
    /// sublane model every vType drives SUMO's SL2015 lane changer (and one naming LC2013 is
    /// an error), and SUMO's step costs more (see the performance chapter).
    #[arg(long, default_value = "auto", value_name = "auto|none|X", value_parser = parse_lateral)]
    pub lateral_resolution: LateralArg,
    /// What SUMO does after a collision: `auto` (the scenario config's `collision.action`, or
    /// `warn` when it names none: SUMO's default `teleport` loses the collisions of vehicles
    /// moved by `moveToXY`), or one of SUMO's own: warn, teleport, stop, remove, none.
    #[arg(long, default_value = "auto", value_name = "auto|warn|teleport|stop|remove|none", value_parser = parse_collision_action)]
    pub collision_action: CollisionArg,
    /// Hide SUMO's warnings (`--no-warnings`); by default they go to each run's `worker.log`.
    #[arg(long)]
    pub no_sumo_warnings: bool,
    /// Output folder; rerunning with the same folder resumes.
    #[arg(long)]
    pub out: PathBuf,
}

/// `--lateral-resolution`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LateralArg {
    /// See [`BatchArgs::lateral_resolution`].
    Auto,
    /// Off.
    None,
    /// This resolution (m).
    Resolution(f64),
}

fn parse_lateral(s: &str) -> Result<LateralArg, String> {
    match s.trim() {
        "auto" => Ok(LateralArg::Auto),
        "none" | "off" => Ok(LateralArg::None),
        v => match v.parse::<f64>() {
            Ok(r) if r.is_finite() && r >= 0.05 && r <= 10.0 => Ok(LateralArg::Resolution(r)),
            _ => Err(format!("{}: give auto, none or a resolution from 0.05 to 10 m", super::common::cap(s))),
        },
    }
}

/// `--collision-action`: `auto` or one of SUMO's actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CollisionArg {
    /// The scenario's, or warn.
    Auto,
    /// This one.
    Action(CollisionAction),
}

fn parse_collision_action(s: &str) -> Result<CollisionArg, String> {
    Ok(match s.trim() {
        "auto" => CollisionArg::Auto,
        "warn" => CollisionArg::Action(CollisionAction::Warn),
        "teleport" => CollisionArg::Action(CollisionAction::Teleport),
        "stop" => CollisionArg::Action(CollisionAction::Stop),
        "remove" => CollisionArg::Action(CollisionAction::Remove),
        "none" => CollisionArg::Action(CollisionAction::None),
        _ => return Err(format!("{}: give auto, warn, teleport, stop, remove or none", super::common::cap(s))),
    })
}

/// What `auto` resolves to, from the scenario config's own `lateral-resolution` (if it has a
/// positive one) and whether the scenario has obstacles. Returns the setting and a sentence
/// saying why.
pub fn resolve_lateral(arg: LateralArg, config: Option<f64>, obstacles: usize) -> (Lateral, String) {
    match (arg, config.filter(|r| *r > 0.0)) {
        (LateralArg::None, _) => (Lateral::Off, "off (--lateral-resolution none)".into()),
        (LateralArg::Resolution(r), _) => (Lateral::Resolution(r), format!("{r} m (--lateral-resolution {r})")),
        (LateralArg::Auto, Some(r)) => (Lateral::Scenario, format!("{r} m, the scenario config's own")),
        (LateralArg::Auto, None) if obstacles > 0 => {
            (Lateral::Resolution(0.3), format!("0.3 m: the scenario has {obstacles} obstacle(s), which egos may pass inside a lane"))
        }
        (LateralArg::Auto, None) => (Lateral::Scenario, "off: the scenario's config sets none and it has no obstacles".into()),
    }
}

impl BatchArgs {
    /// The ego routes: `--route`, or `ego`.
    pub fn route_ids(&self) -> Vec<String> {
        if self.routes.is_empty() {
            vec![EgoSetup::default().route]
        } else {
            self.routes.clone()
        }
    }
}

fn non_negative(s: &str) -> Result<f64, String> {
    let cap = super::common::cap;
    let v: f64 = s.trim().parse().map_err(|_| format!("{:?} is not a number", cap(s)))?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(format!("{} must be a finite number >= 0", cap(s)));
    }
    Ok(v)
}

fn positive(s: &str) -> Result<f64, String> {
    let v = non_negative(s)?;
    if v == 0.0 {
        return Err(format!("{} must be greater than 0", super::common::cap(s)));
    }
    Ok(v)
}

/// A time of day in the simulation (s): 0 to [`super::common::MAX_SECONDS`] (`--depart 1e9`
/// once ran SUMO's empty steps up to that time, for hours).
fn time_of_day(s: &str) -> Result<f64, String> {
    let v = non_negative(s)?;
    if v > super::common::MAX_SECONDS {
        return Err(format!("{} s is more than the {:e} s allowed", super::common::cap(s), super::common::MAX_SECONDS));
    }
    Ok(v)
}

/// A size of the egos' car (m): positive, finite, at most 100 m (`nan` once passed).
fn car_size(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v > MAX_VEHICLE_SIZE {
        return Err(format!("{} m is more than the {MAX_VEHICLE_SIZE} m a vehicle may measure", super::common::cap(s)));
    }
    Ok(v)
}

/// The largest length or width of a vehicle the co-simulation accepts (m): longer than any
/// road train, far below sizes that break the metrics (a 1e6 m ego once reported an RMS
/// lateral offset of 499,995 m).
pub const MAX_VEHICLE_SIZE: f64 = 100.0;

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    batch: BatchArgs,
    /// One driver's weights: A,B,C,D,E,F under --risk path, A,B,C,D,E under --risk paper.
    #[arg(long, value_name = "A,B,C,D,E[,F]", conflicts_with = "drivers", required_unless_present = "drivers")]
    params: Option<String>,
    /// Drivers: CSV with columns A,B,C,D,E (optional id) or a fit JSON.
    #[arg(long, value_name = "FILE")]
    drivers: Option<PathBuf>,
    /// Do not keep SUMO's FCD output (kept by default for `sumo run`).
    #[arg(long, conflicts_with = "fcd")]
    no_fcd: bool,
    /// Egos do not perceive each other (as in `population`); by default in `sumo run`
    /// everything sees everything.
    #[arg(long, conflicts_with = "interact")]
    independent: bool,
    /// Share (0..1) of the vehicles of the --vtype's flows on the ego route that become egos,
    /// picked from a stream seeded by --seed and taken over as SUMO inserts them; they take
    /// --params, or the --drivers rows in turn. All of them drive in one SUMO run.
    #[arg(long, value_name = "P", value_parser = share)]
    ego_share: Option<f64>,
    /// With --ego-share: only vehicles the flows insert before this time (s) can be picked.
    #[arg(long, value_name = "SECONDS", requires = "ego_share", value_parser = positive)]
    share_until: Option<f64>,
    /// Watch the run: `sumo-gui` (through TraCI) instead of libsumo, egos in magenta, the
    /// scenario's drawings shown. Every result is the same as without it. Needs a display
    /// (`xvfb-run -a riskfield ...` on a machine without one).
    #[arg(long)]
    gui: bool,
}

fn share(s: &str) -> Result<f64, String> {
    let v = non_negative(s)?;
    if v > 1.0 {
        return Err(format!("{s} must be between 0 and 1"));
    }
    Ok(v)
}

#[derive(Debug, clap::Args)]
struct CompareArgs {
    #[command(flatten)]
    batch: BatchArgs,
    /// Models: riskfield (with --risk and --obstacle-term), riskfield-paper,
    /// riskfield-footprint, riskfield-path, krauss, idm, sl2015.
    #[arg(long, value_delimiter = ',', default_value = "riskfield-paper,riskfield-path,krauss,idm,sl2015")]
    models: Vec<String>,
    /// Drivers per model.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000).map(|n| n as usize))]
    drivers: usize,
    /// Risk-field parameters: by default `paper` (Table 1) for the paper's model and `human`
    /// for `path`; or a CSV / fit JSON file for both.
    #[arg(long)]
    distribution: Option<String>,
}

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// Scenario folder.
    #[arg(long)]
    scenario: PathBuf,
    /// Ego counts to time, one SUMO run each.
    #[arg(long, value_delimiter = ',', default_value = "1,10,100", value_parser = clap::value_parser!(u64).range(1..=10_000).map(|n| n as usize))]
    egos: Vec<usize>,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 60.0, value_parser = super::common::parse_seconds)]
    seconds: f64,
    /// Seconds between departures.
    #[arg(long, default_value_t = 0.5, value_parser = super::common::parse_seconds)]
    spacing: f64,
    /// Runs per configuration (riskfield and sl2015 alternate); medians and ranges are
    /// reported (the machine is shared).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=1_000).map(|n| n as usize))]
    repeat: usize,
    /// Risk model of the timed egos: `paper` (the paper's median weights) or `path` (the
    /// `human` population's median driver, perceiving SUMO's traffic and each other).
    #[arg(long, value_enum, default_value_t = RiskArg::Paper)]
    risk: RiskArg,
    /// Perception modes to time side by side (`bulk`, `context`, or both: `bulk,context`);
    /// their risk-field runs alternate with the SL2015 runs (which use the first mode).
    #[arg(long, value_delimiter = ',', default_value = "bulk", value_name = "MODE,...")]
    perception: Vec<PerceptionMode>,
    /// SUMO's `--scale`: the scenario's own traffic multiplied by this factor (the egos are
    /// not scaled).
    #[arg(long, value_parser = positive)]
    scale: Option<f64>,
    /// Sublane settings to time side by side (`auto`, `none`, a resolution in m; e.g.
    /// `none,0.3`): each configuration runs under each, so SUMO's own step cost with and
    /// without sublanes is measured in one bench.
    #[arg(long, value_delimiter = ',', default_value = "auto", value_name = "auto|none|X,...", value_parser = parse_lateral)]
    lateral_resolution: Vec<LateralArg>,
    /// Output folder.
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
}

/// A sublane setting as a bench label.
fn lateral_label(l: LateralArg) -> String {
    match l {
        LateralArg::Auto => "auto".into(),
        LateralArg::None => "no sublane".into(),
        LateralArg::Resolution(r) => format!("sublane {r} m"),
    }
}

#[derive(Debug, clap::Args)]
struct ReplayArgs {
    /// The run's folder: `OUT/runs/<run>` of `riskfield sumo run` (with its `fcd.xml`).
    #[arg(long)]
    run: PathBuf,
    /// sumo-gui's delay between steps (ms; 100 is real time at 0.1 s steps).
    #[arg(long, default_value_t = 100.0, value_parser = non_negative)]
    delay: f64,
    /// Stop the replay after the record of this time (s).
    #[arg(long, value_parser = non_negative)]
    until: Option<f64>,
    /// At the end, write a screenshot of the view (PNG) to this file.
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// With --screenshot: centre the view on this vehicle and zoom in (default: the first ego).
    #[arg(long, value_name = "ID")]
    track: Option<String>,
}

#[derive(Debug, clap::Args)]
struct WorkerArgs {
    /// Batch output folder.
    out: PathBuf,
    /// Job file.
    job: PathBuf,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    match a.command {
        Sub::Run(r) => run_cmd(r),
        Sub::Compare(c) => compare(c),
        Sub::Bench(b) => bench(b),
        Sub::Worker(w) => worker(w),
        Sub::Replay(r) => replay(r),
    }
}

/// Fails with one line (and the install command) when libsumo cannot be imported.
pub fn check_sumo() -> Result<()> {
    LibsumoSim::new().map(|_| ()).map_err(|e| anyhow::anyhow!("{e}"))
}

/// A scenario resolved for a batch: its config and the exported course in the out folder.
pub struct Prepared {
    /// The `.sumocfg` (absolute).
    pub cfg: PathBuf,
    /// The course JSON (absolute, in the output folder).
    pub course: PathBuf,
    /// The output folder (absolute).
    pub out: PathBuf,
    /// Paved road left / right of the ego lane's centre (m), from the first route edge.
    pub road: (f64, f64),
    /// Car length and width (m): the ego vType's.
    pub size: (f64, f64),
    /// Course JSONs of every lane the route can be driven in (right to left, in the output
    /// folder) when it has more than one: lane departures and lane changes are measured
    /// against them.
    pub lanes: Vec<PathBuf>,
    /// The sublane model of every run (see [`resolve_lateral`]).
    pub lateral: Lateral,
    /// SUMO's collision action of every run.
    pub collision: CollisionAction,
    /// Hide SUMO's warnings.
    pub quiet: bool,
    /// The scenario config's own `lateral-resolution`, if it has one.
    pub config_lateral: Option<f64>,
    /// Obstacles (stopped vehicles) of the scenario.
    pub obstacles: usize,
}

/// Resolves the scenario and writes `OUT/course.json` (the ego route's right lane).
pub fn prepare(b: &BatchArgs) -> Result<Prepared> {
    if let Some(state) = &b.load_state {
        // A bad state file is one line before any run, not an error per driver.
        riskfield_cosim::setup::state_time(state).map_err(|e| anyhow::anyhow!("--load-state: {e}"))?;
    }
    std::fs::create_dir_all(&b.out).with_context(|| format!("{}: cannot create", b.out.display()))?;
    let out = std::fs::canonicalize(&b.out).with_context(|| format!("{}", b.out.display()))?;
    let scen = std::fs::canonicalize(&b.scenario).with_context(|| format!("--scenario {}: not found", b.scenario.display()))?;
    let sc = SumoConfig::read(&scen)?;
    let cfg = sc.path.clone();
    let size = check_scenario(b, &cfg)?;
    // The course follows the first ego route, on the departure lane.
    let routes = b.route_ids();
    let files = sc.vehicle_files();
    let set = RouteSet::read(&files)?;
    let route_of = |id: &str| set.route(id).map(|r| r.edges.clone()).with_context(|| format!("scenario {}: route '{id}' is not a plain route (a routeDistribution?); the course needs its edges", cfg.display()));
    let edges = route_of(&routes[0])?;
    for r in &routes[1..] {
        if route_of(r)? != edges {
            eprintln!("warning: route '{r}' differs from '{}': the course and its metrics follow '{}' for every driver", routes[0], routes[0]);
        }
    }
    let net = Network::read(&sc.net)?;
    let Some(first_id) = edges.first() else { bail!("scenario {}: route '{}' has no edges", cfg.display(), routes[0]) };
    // Every edge of the route is in the network, or one line names the first that is not.
    if let Some(missing) = edges.iter().find(|e| net.edge(e).is_none()) {
        bail!("scenario {}: route '{}' names edge '{}', which network {} does not have", cfg.display(), routes[0], super::common::cap(missing), sc.net.display());
    }
    let first = net.edge(first_id).context("checked above")?;
    let lane = b.depart_lane as usize;
    if lane >= first.lanes.len() {
        bail!("--depart-lane {lane}: route '{}' starts on edge {} with {} lane(s) (indices from 0)", routes[0], first.id, first.lanes.len());
    }
    let req = ExportRequest { net: sc.net.clone(), route: edges, lane, obstacle_files: files, target_speed: b.target_speed.unwrap_or(DEFAULT_TARGET_SPEED) };
    let file = req.export()?;
    // Every lane of the route (those from which it can be driven to its end).
    let mut lane_courses = Vec::new();
    for k in 0..first.lanes.len() {
        let Ok(f) = ExportRequest { lane: k, obstacle_files: Vec::new(), ..req.clone() }.export() else { continue };
        let path = out.join(format!("lane-{k}.json"));
        write_if_changed(&path, &(serde_json::to_string_pretty(&f).context("serialising a lane")? + "\n"))?;
        lane_courses.push(path);
    }
    if lane_courses.len() < 2 {
        lane_courses.clear();
    }
    // Paved road left and right of the departure lane's centre line.
    let lanes = &first.lanes;
    let half = 0.5 * lanes[lane].width;
    let right: f64 = lanes.iter().filter(|l| l.index < lane).map(|l| l.width).sum::<f64>() + half;
    let road = (lanes.iter().map(|l| l.width).sum::<f64>() - right, right);
    let course = out.join("course.json");
    write_if_changed(&course, &(serde_json::to_string_pretty(&file).context("serialising the course")? + "\n"))?;
    // The scenario's own settings stand; what riskfield adds is said here and in job.json.
    let own = config_value(&cfg, "lateral-resolution")?.and_then(|v| v.trim().parse::<f64>().ok());
    let (lateral, why) = resolve_lateral(b.lateral_resolution, own, file.obstacles.len());
    let collision = match b.collision_action {
        CollisionArg::Action(a) => a,
        CollisionArg::Auto => match config_value(&cfg, "collision.action")? {
            Some(_) => CollisionAction::Scenario,
            None => CollisionAction::Warn,
        },
    };
    // Said once the runs start (a refused command stays one line).
    super::common::set_setup_note(format!(
        "sublane model: {why}; collision action: {}",
        match collision {
            CollisionAction::Scenario => "the scenario config's".to_string(),
            a => format!("{} (added)", a.sumo_value().unwrap_or("")),
        }
    ));
    Ok(Prepared { cfg, course, out, road, size, lanes: lane_courses, lateral, collision, quiet: b.no_sumo_warnings, config_lateral: own, obstacles: file.obstacles.len() })
}

/// Writes `text` to `path` unless the file holds it already.
fn write_if_changed(path: &Path, text: &str) -> Result<()> {
    if std::fs::read_to_string(path).ok().as_deref() != Some(text) {
        batch::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}

/// Fails (before any run) when the egos' route or vType is not in the scenario, or when
/// `--car-length` / `--car-width` disagree with the vType; returns the car's length and width.
fn check_scenario(b: &BatchArgs, cfg: &Path) -> Result<(f64, f64)> {
    let catalog = Catalog::read(cfg)?;
    for r in b.route_ids() {
        catalog.require_route(&r)?;
    }
    let vtype = catalog.require_vtype(&b.vtype)?;
    let (length, width) = catalog.vtype_size(&b.vtype)?;
    let (l, w) = (b.car_length.unwrap_or(length), b.car_width.unwrap_or(width));
    if (l - length).abs() > 1e-3 || (w - width).abs() > 1e-3 {
        bail!(
            "{}: vType '{}' is {length} x {width} m (length x width) but --car-length/--car-width give {l} x {w} m; drop them to take the vType's size",
            where_defined(vtype),
            vtype.id
        );
    }
    Ok((length, width))
}

fn ego_setup(b: &BatchArgs, p: &Prepared, term: ObstacleChoice) -> EgoSetup {
    let routes = b.route_ids();
    EgoSetup {
        route: routes[0].clone(),
        routes: if routes.len() > 1 { routes } else { Vec::new() },
        vtype: b.vtype.clone(),
        depart: b.depart,
        depart_lane: b.depart_lane,
        depart_pos: b.depart_pos,
        road_left: p.road.0,
        road_right: p.road.1,
        length: p.size.0,
        width: p.size.1,
        spacing: b.spacing,
        preview: b.preview,
        obstacle_term: term,
        max_time: b.max_time,
        risk: b.risk.kind(),
        time_gap: b.time_gap,
        see_egos: b.interact,
        perception: b.perception,
        ..EgoSetup::default()
    }
}

fn term_of(t: ObstacleTermArg) -> ObstacleChoice {
    match t {
        ObstacleTermArg::Paper => ObstacleChoice::Paper,
        ObstacleTermArg::Footprint => ObstacleChoice::Footprint,
    }
}

/// Builds the jobs of a batch: drivers split into runs of `egos_per_run`; run `i` gets SUMO
/// seed `mix(seed, i)`. Independent of `--jobs`.
pub fn plan(b: &BatchArgs, p: &Prepared, driving: Driving, term: ObstacleChoice, drivers: &[DriverSpec]) -> Vec<Job> {
    let ego = ego_setup(b, p, term);
    let mut runs = 0u64;
    batch::plan_jobs(drivers, b.egos_per_run.unwrap_or(1) as usize, |run, ds| {
        let mut sumo = SumoSetup::new(&p.cfg);
        sumo.lateral_resolution = p.lateral;
        sumo.collision_action = p.collision;
        sumo.quiet = p.quiet;
        sumo.seed = mix_seed(b.seed, runs) % 1_000_000_007;
        sumo.fcd = b.fcd;
        sumo.fcd_all = b.fcd_all;
        sumo.ssm = b.ssm;
        sumo.load_state = b.load_state.as_ref().map(|f| std::fs::canonicalize(f).unwrap_or_else(|_| f.clone()));
        runs += 1;
        Job { run, driving: driving.clone(), drivers: ds, sumo, ego: ego.clone(), course: p.course.clone(), lanes: p.lanes.clone() }
    })
}

/// Risk-field drivers `d00000, d00001, ...` with seeds derived from `seed`.
pub fn drivers_from(params: &[ParamRow], seed: u64) -> Vec<DriverSpec> {
    params
        .iter()
        .enumerate()
        .map(|(i, (id, p))| DriverSpec { id: id.clone().unwrap_or_else(|| format!("d{i:05}")), params: p.clone(), seed: mix_seed(seed, i as u64) })
        .collect()
}

/// Runs a planned batch with a progress bar and writes the summary.
pub fn execute(out: &Path, jobs: &[Job], parallel: u64, label: &str) -> Result<Vec<DriverResult>> {
    check_sumo()?;
    if let Some(note) = super::common::take_setup_note() {
        eprintln!("{note}");
    }
    let total: u64 = jobs.iter().map(|j| j.drivers.len() as u64).sum();
    let bar = ProgressBar::new(total);
    bar.set_style(ProgressStyle::with_template("{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} drivers ({eta} left) {msg}").expect("template"));
    bar.set_prefix(label.to_owned());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) as u64;
    // Threads per worker: RAYON_NUM_THREADS when the caller sets it (a launcher that runs
    // several batches on one node, e.g. a Ray task per CPU), else the cores shared out.
    let per_worker = std::env::var("RAYON_NUM_THREADS").ok().and_then(|v| v.trim().parse::<u64>().ok()).filter(|&n| n > 0).unwrap_or((cores / parallel).max(1));
    let worker = WorkerCommand {
        exe: std::env::current_exe().context("finding the riskfield executable")?,
        args: vec!["sumo".into(), "worker".into()],
        env: vec![("RAYON_NUM_THREADS".into(), per_worker.to_string())],
    };
    let mut errors = 0usize;
    let results = batch::run_batch(out, jobs, &worker, parallel as usize, |ev| match ev {
        BatchEvent::Skipped { drivers, .. } => {
            bar.inc(*drivers as u64);
            bar.set_message(format!("{drivers} already done"));
        }
        BatchEvent::Finished { drivers, error, run } => {
            bar.inc(*drivers as u64);
            if let Some(e) = error {
                errors += 1;
                bar.println(format!("{run}: {e}"));
            }
        }
    })?;
    bar.finish_and_clear();
    let summary = batch::write_summary(out, &results)?;
    report_summary(label, out, &summary);
    super::common::note_failed_drivers(summary.aggregate.errors);
    if errors > 0 {
        eprintln!("warning: {errors} runs failed; their drivers carry the error in the summary");
    }
    Ok(results)
}

/// The one line a batch ends with.
pub fn report_summary(label: &str, out: &Path, summary: &batch::Summary) {
    let a = &summary.aggregate;
    println!(
        "{label}: {} drivers, {} errors, {} finished, {} with a SUMO collision ({} geometric), {} lane departures, {} road departures; summary in {}",
        a.drivers,
        a.errors,
        a.finished,
        a.with_sumo_collision,
        a.with_geometric_collision,
        a.lane_departures,
        a.road_departures,
        out.join("summary.csv").display()
    );
}

/// Fails with one line when `sumo-gui` cannot open a window.
fn check_gui() -> Result<()> {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        bail!("--gui: no display (DISPLAY is not set); on a machine without one run it under a virtual X server: xvfb-run -a riskfield sumo run --gui ...");
    }
    which("sumo-gui").map(|_| ()).context("--gui: sumo-gui is not on PATH (apt-get install -y --no-install-recommends sumo)")
}

fn which(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| std::env::split_paths(&paths).map(|d| d.join(name)).find(|p| p.is_file()))
}

fn run_cmd(a: RunArgs) -> Result<()> {
    if a.gui {
        check_gui()?;
    }
    let p = prepare(&a.batch)?;
    let names = a.batch.risk.kind().weight_names();
    let rows = match (&a.params, &a.drivers) {
        (Some(params), _) => {
            let w = Weights::parse(params, names).map_err(|e| anyhow::anyhow!("--params: {e} (--risk {} takes {})", a.batch.risk.kind().name(), names.join(",")))?;
            vec![(Some("d00000".to_string()), w.as_slice().to_vec())]
        }
        (None, Some(file)) => read_param_rows(file)?,
        (None, None) => bail!("give --params {} or --drivers FILE", names.join(",")),
    };
    check_weight_count(&rows, a.batch.risk, a.drivers.as_deref())?;
    let term = term_of(a.batch.obstacle_term);
    let mut b = a.batch.clone();
    b.fcd = !a.no_fcd;
    b.interact = !a.independent;
    if let Some(p_share) = a.ego_share {
        // Vehicles of the scenario's flows become the egos.
        let route = &b.route_ids()[0];
        let all = riskfield_cosim::share::flow_vehicles(&p.cfg, &b.vtype, route, a.share_until.unwrap_or(f64::INFINITY))?;
        if all.is_empty() {
            bail!("--ego-share: no flow of vType '{}' on route '{route}' in {} (give the flows' vType with --vtype)", b.vtype, p.cfg.display());
        }
        let picked = riskfield_cosim::share::pick(&all, p_share, b.seed);
        if picked.is_empty() {
            bail!("--ego-share {p_share}: none of the {} vehicles of vType '{}' was picked with --seed {}", all.len(), b.vtype, b.seed);
        }
        eprintln!("--ego-share {p_share}: {} of {} '{}' vehicles become egos", picked.len(), all.len(), b.vtype);
        let drivers: Vec<DriverSpec> =
            picked.iter().enumerate().map(|(k, v)| DriverSpec { id: v.id.clone(), params: rows[k % rows.len()].1.clone(), seed: mix_seed(b.seed, k as u64) }).collect();
        check_ids(&drivers)?;
        b.egos_per_run = Some(drivers.len() as u64);
        let mut jobs = plan(&b, &p, Driving::Riskfield, term, &drivers);
        for j in &mut jobs {
            j.ego.taken_over = picked.iter().map(|v| v.depart).collect();
            j.sumo.gui = a.gui;
        }
        execute(&p.out, &jobs, a.batch.jobs, "sumo run")?;
        return Ok(());
    }
    let drivers = drivers_from(&rows, a.batch.seed);
    check_ids(&drivers)?;
    let mut jobs = plan(&b, &p, Driving::Riskfield, term, &drivers);
    for j in &mut jobs {
        j.sumo.gui = a.gui;
    }
    execute(&p.out, &jobs, a.batch.jobs, "sumo run")?;
    Ok(())
}

/// Every row has as many weights as the risk model takes, or one line says which does not.
pub fn check_weight_count(rows: &[ParamRow], risk: RiskArg, file: Option<&Path>) -> Result<()> {
    let names = risk.kind().weight_names();
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.1.len() != names.len()) {
        let from = file.map(|f| format!("{}: ", f.display())).unwrap_or_default();
        bail!(
            "{from}driver {} has {} weights, but --risk {} takes {} ({}){}",
            r.0.clone().unwrap_or_else(|| i.to_string()),
            r.1.len(),
            risk.kind().name(),
            names.len(),
            names.join(","),
            if names.len() == 6 { "; use --risk paper for A..E drivers, or --distribution human" } else { "; use --risk path for A..F drivers" }
        );
    }
    Ok(())
}

fn check_ids(drivers: &[DriverSpec]) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for d in drivers {
        if let Err(m) = riskfield_cosim::population::check_driver_id(&d.id) {
            bail!("{m}");
        }
        if !seen.insert(&d.id) {
            bail!("driver id {:?} appears twice", d.id);
        }
    }
    Ok(())
}

/// Parameter rows of `N` drivers from `paper` or a file, seeded.
pub fn sample_population(distribution: &str, n: usize, seed: u64) -> Result<Vec<ParamRow>> {
    let pop = Population::named(distribution)?;
    Ok(pop.sample(n, seed).into_iter().map(|p| (None, p)).collect())
}

fn compare(mut a: CompareArgs) -> Result<()> {
    // Every model is measured with SUMO's SSM device too.
    a.batch.ssm = true;
    let p = prepare(&a.batch)?;
    let mut table = Vec::new();
    for name in &a.models {
        // Risk-field models carry their risk model and population; built-in drivers take
        // only ids from the rows.
        let (driving, term, risk) = match name.as_str() {
            "riskfield" => (Driving::Riskfield, term_of(a.batch.obstacle_term), a.batch.risk),
            "riskfield-paper" => (Driving::Riskfield, ObstacleChoice::Paper, RiskArg::Paper),
            "riskfield-footprint" => (Driving::Riskfield, ObstacleChoice::Footprint, RiskArg::Paper),
            "riskfield-path" => (Driving::Riskfield, ObstacleChoice::Footprint, RiskArg::Path),
            other => {
                let model: BuiltinModel = other.parse().map_err(|e: String| anyhow::anyhow!("--models: {e} (or riskfield, riskfield-paper, riskfield-footprint, riskfield-path)"))?;
                (Driving::builtin(model), ObstacleChoice::Paper, a.batch.risk)
            }
        };
        let dist = match (&a.distribution, risk) {
            (Some(d), _) if d != "paper" && d != "human" => d.clone(),
            (_, RiskArg::Paper) => "paper".into(),
            (_, RiskArg::Path) => "human".into(),
        };
        let rows = sample_population(&dist, a.drivers, a.batch.seed)?;
        if matches!(driving, Driving::Riskfield) {
            check_weight_count(&rows, risk, Some(Path::new(&dist)))?;
        }
        let batch = BatchArgs { risk, ..a.batch.clone() };
        let mut drivers = drivers_from(&rows, a.batch.seed);
        if let Driving::Builtin { model, .. } = &driving {
            for d in &mut drivers {
                d.id = format!("{}-{}", model.name(), d.id);
            }
        }
        let out = p.out.join(name);
        std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
        let jobs = plan(&batch, &p, driving, term, &drivers);
        let results = execute(&out, &jobs, a.batch.jobs, name)?;
        table.push((name.clone(), batch::aggregate(&results)));
    }
    write_compare(&p.out, &table, p.lateral.in_force(p.config_lateral).is_some())?;
    println!("comparison in {}", p.out.join("compare.md").display());
    Ok(())
}

const COMPARE_COLUMNS: [&str; 33] = [
    "model",
    "drivers",
    "errors",
    "finished",
    "mean_time_to_finish",
    "mean_driven_time",
    "with_sumo_collision",
    "sumo_collisions",
    "collisions_obstacle",
    "collisions_vehicle",
    "collisions_vehicle_rear_end",
    "collisions_vehicle_front",
    "collisions_vehicle_side",
    "collisions_ego",
    "geometric_collisions",
    "lane_departures",
    "lane_changes",
    "mean_lane_departure_time",
    "mean_max_lane_excursion",
    "road_departures",
    "mean_min_clearance",
    "mean_rms_lateral_offset",
    "mean_speed_error",
    "median_time_gap",
    "min_p05_time_gap",
    "ttc_below_1_5s",
    "with_ttc_below_1_5s",
    "min_ttc",
    "median_min_ttc",
    "max_drac",
    "emergency_stops",
    "teleports",
    "sumo_lane_change_model",
];

/// SUMO's lane changer of a model's vehicles (the egos' own lane changing is off): under the
/// sublane model every vType drives SL2015, else Krauss and IDM drive SUMO's default LC2013.
fn lane_change_model(name: &str, sublane: bool) -> &'static str {
    match name {
        "krauss" | "idm" | "sl2015" if sublane => "SL2015",
        "krauss" | "idm" => "LC2013",
        "sl2015" => "SL2015",
        _ => "off (egos)",
    }
}

fn compare_row(name: &str, a: &batch::Aggregate, sublane: bool) -> Vec<String> {
    let f = |x: f64| format!("{x:.3}");
    let c = &a.collisions;
    vec![
        name.to_owned(),
        a.drivers.to_string(),
        a.errors.to_string(),
        a.finished.to_string(),
        a.mean_time_to_finish.map(f).unwrap_or_default(),
        a.mean_driven_time.map(f).unwrap_or_default(),
        a.with_sumo_collision.to_string(),
        a.sumo_collisions.to_string(),
        c.obstacle.total().to_string(),
        c.vehicle.total().to_string(),
        c.vehicle.rear_end.to_string(),
        c.vehicle.front.to_string(),
        c.vehicle.side.to_string(),
        c.ego.total().to_string(),
        a.geometric_collisions.to_string(),
        a.lane_departures.to_string(),
        a.lane_changes.to_string(),
        a.mean_lane_departure_time.map(f).unwrap_or_default(),
        a.mean_max_lane_excursion.map(f).unwrap_or_default(),
        a.road_departures.to_string(),
        // No obstacle on the course: no clearance (empty, as every mean over nobody).
        a.mean_min_clearance.map(f).unwrap_or_default(),
        a.mean_rms_lateral_offset.map(f).unwrap_or_default(),
        a.mean_speed_error.map(f).unwrap_or_default(),
        a.median_time_gap.map(f).unwrap_or_default(),
        a.min_p05_time_gap.map(f).unwrap_or_default(),
        a.ttc_below_1_5s.to_string(),
        a.with_ttc_below_1_5s.to_string(),
        a.min_ttc.map(f).unwrap_or_default(),
        a.median_min_ttc.map(f).unwrap_or_default(),
        a.max_drac.map(f).unwrap_or_default(),
        a.emergency_stops.to_string(),
        a.teleports.to_string(),
        lane_change_model(name, sublane).to_owned(),
    ]
}

/// The events of [`batch::Aggregate::events`], in the order the aggregate lists them.
fn event_names(table: &[(String, batch::Aggregate)]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for e in table.iter().flat_map(|(_, a)| &a.events) {
        if !names.contains(&e.event) {
            names.push(e.event.clone());
        }
    }
    names
}

fn write_compare(out: &Path, table: &[(String, batch::Aggregate)], sublane: bool) -> Result<()> {
    let events = event_names(table);
    // Per event: the share of drivers and the rate per vehicle-km, each with its 95 % interval.
    let mut header: Vec<String> = COMPARE_COLUMNS.iter().map(|c| c.to_string()).collect();
    header.push("vehicle_km".into());
    for e in &events {
        for part in ["share", "share_lo", "share_hi", "per_vkm", "per_vkm_lo", "per_vkm_hi"] {
            header.push(format!("{e}_{part}"));
        }
    }
    let mut csv = header.join(",") + "\n";
    let mut md = format!("| {} |\n|{}\n", COMPARE_COLUMNS.join(" | "), "---|".repeat(COMPARE_COLUMNS.len()));
    let g = |x: f64| format!("{x:?}");
    for (name, a) in table {
        let row = compare_row(name, a, sublane);
        md += &format!("| {} |\n", row.join(" | "));
        let mut full = row;
        full.push(g(a.vehicle_km));
        for e in &events {
            let r = a.events.iter().find(|r| &r.event == e);
            let share = r.and_then(|r| r.share);
            let si = r.and_then(|r| r.share_interval);
            let rate = r.and_then(|r| r.per_vehicle_km);
            let ri = r.and_then(|r| r.per_vehicle_km_interval);
            for v in [share, si.map(|i| i.0), si.map(|i| i.1), rate, ri.map(|i| i.0), ri.map(|i| i.1)] {
                full.push(v.map(g).unwrap_or_default());
            }
        }
        csv += &(full.join(",") + "\n");
    }
    // The events side by side: two models differ where their intervals do not overlap.
    md += "\nEvents as a share of drivers and per vehicle-km, with 95 % intervals (Wilson for shares, exact Poisson for rates):\n\n";
    md += &format!("| model | vehicle-km | {} |\n|---|---|{}\n", events.iter().map(|e| format!("{e}: share | {e}: per veh-km")).collect::<Vec<_>>().join(" | "), "---|---|".repeat(events.len()));
    for (name, a) in table {
        let mut cells = vec![name.clone(), format!("{:.2}", a.vehicle_km)];
        for e in &events {
            let r = a.events.iter().find(|r| &r.event == e);
            cells.push(r.map(|r| r.share_text()).unwrap_or_default());
            cells.push(r.map(|r| r.rate_text()).unwrap_or_default());
        }
        md += &format!("| {} |\n", cells.join(" | "));
    }
    std::fs::write(out.join("compare.csv"), csv).with_context(|| format!("{}: cannot write", out.display()))?;
    std::fs::write(out.join("compare.md"), md).with_context(|| format!("{}: cannot write", out.display()))?;
    bar_chart(&out.join("compare.png"), table)
}

fn bar_chart(path: &Path, table: &[(String, batch::Aggregate)]) -> Result<()> {
    use plotters::prelude::*;
    type Panel = (&'static str, fn(&batch::Aggregate) -> f64);
    let panels: [Panel; 6] = [
        ("drivers with a SUMO collision (%)", |a| 100.0 * a.with_sumo_collision as f64 / a.drivers.max(1) as f64),
        ("collisions with vehicles per driver", |a| a.collisions.vehicle.total() as f64 / a.drivers.saturating_sub(a.errors).max(1) as f64),
        ("SSM conflicts with TTC < 1.5 s per driver", |a| a.ttc_below_1_5s as f64 / a.drivers.saturating_sub(a.errors).max(1) as f64),
        ("median time gap (s)", |a| a.median_time_gap.unwrap_or(0.0)),
        ("lane departure time per driver (s)", |a| a.mean_lane_departure_time.unwrap_or(0.0)),
        ("mean time to finish (s)", |a| a.mean_time_to_finish.unwrap_or(0.0)),
    ];
    let root = BitMapBackend::new(path, (1800, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let areas = root.split_evenly((2, 3));
    for (area, (title, get)) in areas.iter().zip(panels) {
        let vals: Vec<f64> = table.iter().map(|(_, a)| get(a)).collect();
        let lo = vals.iter().copied().fold(0.0f64, f64::min);
        let hi = vals.iter().copied().fold(0.0f64, f64::max).max(lo + 1e-9) * 1.15;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0..table.len().saturating_sub(1)).into_segmented(), lo..hi)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let names: Vec<String> = table.iter().map(|(n, _)| n.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        chart
            .draw_series(vals.iter().enumerate().map(|(i, &v)| {
                let color = Palette99::pick(i).mix(0.8);
                Rectangle::new([(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), v)], color.filled())
            }))
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
}

/// The costs of one benchmark run per vehicle-step (µs), split the way issue 4's goal is
/// stated: our decision and bridge overhead, and SUMO's own work (inside `moveToXY` /
/// `setSpeed`, inside the subscription reads, and its `simulationStep`).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StepCosts {
    /// Vehicle-steps per second of wall clock (start to close).
    pub vehicle_steps_per_sec: f64,
    /// Deciding (features, policy, draw, propagation; wall clock with rayon).
    pub decision: f64,
    /// The bridge's own overhead: Python loops and pyo3 marshalling, everything in the bridge
    /// calls that is not inside a libsumo call.
    pub bridge_own: f64,
    /// Inside libsumo's `moveToXY` + `setSpeed` (SUMO's map matching).
    pub sumo_place: f64,
    /// Inside libsumo's subscription read.
    pub sumo_read: f64,
    /// Inside SUMO's `simulationStep` (and close), per vehicle-step.
    pub sumo_step: f64,
    /// Measuring the egos (metrics, frame conversions, placement checks).
    pub metrics: f64,
}

impl StepCosts {
    /// Per vehicle-step figures of a run's timing.
    pub fn of(t: &RunTiming) -> Self {
        let vs = t.vehicle_steps.max(1) as f64;
        let us = |secs: f64| 1e6 * secs / vs;
        Self {
            vehicle_steps_per_sec: vs / t.total_secs.max(1e-12),
            decision: us(t.decision_secs),
            bridge_own: us((t.bridge_secs - t.sumo_in_bridge_secs).max(0.0)),
            sumo_place: us(t.sumo_in_place_secs),
            sumo_read: us(t.sumo_in_bridge_secs - t.sumo_in_place_secs),
            sumo_step: us(t.sumo_secs),
            metrics: us(t.metrics_secs),
        }
    }

    /// What the vehicle costs SUMO: its step share plus SUMO's work inside the bridge calls.
    pub fn sumo_total(&self) -> f64 {
        self.sumo_step + self.sumo_place + self.sumo_read
    }

    /// Our own cost: decision plus the bridge's overhead.
    pub fn ours(&self) -> f64 {
        self.decision + self.bridge_own
    }
}

/// Median and range of one figure over repeated runs.
fn spread(runs: &[StepCosts], f: impl Fn(&StepCosts) -> f64) -> (f64, f64, f64) {
    let mut v: Vec<f64> = runs.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    let median = riskfield_fit::report::quantile(&v, 0.5).unwrap_or(f64::NAN);
    (median, v[0], v[v.len() - 1])
}

fn cell(runs: &[StepCosts], f: impl Fn(&StepCosts) -> f64, digits: usize) -> String {
    let (m, lo, hi) = spread(runs, f);
    if runs.len() == 1 {
        format!("{m:.digits$}")
    } else {
        format!("{m:.digits$} ({lo:.digits$}-{hi:.digits$})")
    }
}

/// The timed runs of one ego count: each risk-field perception mode's runs (`riskfield`, or
/// `riskfield <mode>` when several modes are timed), then SL2015's.
pub type BenchRows = Vec<(String, Vec<StepCosts>)>;

/// The report of `sumo bench`: a table per vehicle-step (medians, ranges over the repeats in
/// brackets) and one line per clause of the goal. The last row of each ego count is SL2015's.
pub fn bench_report(results: &[(usize, BenchRows)]) -> String {
    let mut out = String::from(
        "Per vehicle-step, us: median (min-max) over the repeats; riskfield and sl2015 runs alternate.\n\n\
         | vehicles | driver | vehicle-steps/s | wall per vehicle-step | decision | bridge own (Python, pyo3) | SUMO in moveToXY + setSpeed | SUMO in reads | SUMO step | SUMO total | decision + bridge own | metrics |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (n, rows) in results {
        for (name, runs) in rows {
            out += &format!(
                "| {n} | {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                cell(runs, |c| c.vehicle_steps_per_sec, 0),
                cell(runs, |c| 1e6 / c.vehicle_steps_per_sec.max(1e-12), 2),
                cell(runs, |c| c.decision, 2),
                cell(runs, |c| c.bridge_own, 2),
                cell(runs, |c| c.sumo_place, 2),
                cell(runs, |c| c.sumo_read, 2),
                cell(runs, |c| c.sumo_step, 2),
                cell(runs, StepCosts::sumo_total, 2),
                cell(runs, StepCosts::ours, 2),
                cell(runs, |c| c.metrics, 2),
            );
        }
    }
    out += "\nGoal (issue 4), medians:\n";
    for (n, rows) in results {
        let med = |runs: &[StepCosts], f: fn(&StepCosts) -> f64| spread(runs, f).0;
        let Some(((_, sl), ours_rows)) = rows.split_last() else { continue };
        for (name, rf) in ours_rows {
            let who = if ours_rows.len() > 1 { format!("{n} egos ({name})") } else { format!("{n} egos") };
            let (ego, veh) = (med(rf, StepCosts::sumo_total), med(sl, StepCosts::sumo_total));
            let ours = med(rf, StepCosts::ours);
            out += &format!(
                "- {who}: an ego costs SUMO {ego:.1} us per step (step {:.1} + moveToXY/setSpeed {:.1} + reads {:.1}), an SL2015 vehicle {veh:.1} us (step {:.1} + reads {:.1}): {:.2}x, {}\n",
                med(rf, |c| c.sumo_step),
                med(rf, |c| c.sumo_place),
                med(rf, |c| c.sumo_read),
                med(sl, |c| c.sumo_step),
                med(sl, |c| c.sumo_read),
                ego / veh.max(1e-12),
                if ego <= veh { "met" } else { "not met" },
            );
            out += &format!(
                "- {who}: decision + bridge overhead {ours:.1} us per ego-step (decision {:.1} + bridge {:.1}; goal 15 us): {}\n",
                med(rf, |c| c.decision),
                med(rf, |c| c.bridge_own),
                if ours <= 15.0 { "met" } else { "not met" },
            );
        }
    }
    out
}

fn bench(a: BenchArgs) -> Result<()> {
    let modes = if a.perception.is_empty() { vec![PerceptionMode::default()] } else { a.perception.clone() };
    let b = BatchArgs {
        scenario: a.scenario.clone(),
        preview: 1.2,
        obstacle_term: ObstacleTermArg::Paper,
        risk: a.risk,
        time_gap: 1.0,
        interact: a.risk == RiskArg::Path,
        seed: 1,
        jobs: 1,
        egos_per_run: None,
        spacing: a.spacing,
        max_time: a.seconds,
        fcd: false,
        ssm: false,
        fcd_all: false,
        car_length: None,
        car_width: None,
        load_state: None,
        routes: Vec::new(),
        vtype: "ego".into(),
        depart: 0.0,
        depart_lane: 0,
        depart_pos: 5.0,
        target_speed: None,
        perception: modes[0],
        lateral_resolution: LateralArg::Auto,
        collision_action: CollisionArg::Auto,
        no_sumo_warnings: true,
        out: a.out.clone(),
    };
    let p = prepare(&b)?;
    let median = match a.risk {
        RiskArg::Paper => riskfield_model::RiskParams::paper_median().as_array().to_vec(),
        RiskArg::Path => {
            let d = 1.416;
            vec![0.544, riskfield_cosim::population::HUMAN_B.0, riskfield_cosim::population::HUMAN_C_FLOOR, d, 40.782, riskfield_cosim::population::human_f(riskfield_cosim::population::HUMAN_F.0, d)]
        }
    };
    // The timed drivers: risk-field egos under each perception mode, then SL2015 vehicles.
    let mut drivers_of: Vec<(String, &str, Driving, PerceptionMode)> = modes
        .iter()
        .map(|&m| {
            let label = if modes.len() > 1 { format!("riskfield {}", m.name()) } else { "riskfield".to_owned() };
            (label, "riskfield", Driving::Riskfield, m)
        })
        .collect();
    drivers_of.push(("sl2015".into(), "sl2015", Driving::builtin(BuiltinModel::Sl2015), modes[0]));
    // Each configuration under each sublane setting.
    let lats = if a.lateral_resolution.is_empty() { vec![LateralArg::Auto] } else { a.lateral_resolution.clone() };
    let mut slots: Vec<(String, &str, Driving, PerceptionMode, Lateral)> = Vec::new();
    for &l in &lats {
        let (lat, _) = resolve_lateral(l, p.config_lateral, p.obstacles);
        for (label, name, d, m) in &drivers_of {
            let label = if lats.len() > 1 { format!("{label}, {}", lateral_label(l)) } else { label.clone() };
            slots.push((label, *name, d.clone(), *m, lat));
        }
    }
    let drivers_of = slots;
    let mut results = Vec::new();
    let mut all = Vec::new();
    for &n in &a.egos {
        let mut per: Vec<Vec<StepCosts>> = vec![Vec::new(); drivers_of.len()];
        // Alternate the drivers run by run, so that all of them see the same machine load.
        for k in 0..a.repeat.max(1) {
            for (slot, (label, name, driving, mode, lat)) in drivers_of.iter().enumerate() {
                let rows: Vec<ParamRow> = (0..n).map(|i| (Some(format!("{name}-{n}-{i}")), median.clone())).collect();
                let drivers = drivers_from(&rows, 1);
                let bb = BatchArgs { egos_per_run: Some(n.max(1) as u64), perception: *mode, ..b.clone() };
                let mut jobs = plan(&bb, &p, driving.clone(), ObstacleChoice::Paper, &drivers);
                for j in &mut jobs {
                    j.sumo.scale = a.scale;
                    j.sumo.lateral_resolution = *lat;
                }
                let slug: String = label.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' { c } else { '-' }).collect();
                let out = p.out.join(format!("{slug}-{n}-{k}"));
                let _ = std::fs::remove_dir_all(&out);
                execute_quiet(&out, &jobs)?;
                let t: RunTiming = serde_json::from_str(&std::fs::read_to_string(out.join("runs").join(&jobs[0].run).join("timing.json"))?)?;
                let c = StepCosts::of(&t);
                all.push(serde_json::json!({ "vehicles": n, "driver": name, "perception": mode.name(), "lateral_resolution": lat, "repeat": k, "timing": t, "per_vehicle_step_us": c }));
                per[slot].push(c);
            }
        }
        results.push((n, drivers_of.iter().map(|d| d.0.clone()).zip(per).collect::<BenchRows>()));
    }
    let report = bench_report(&results);
    print!("{report}");
    std::fs::write(p.out.join("bench.md"), &report).with_context(|| format!("{}: cannot write", p.out.display()))?;
    let json = serde_json::to_string_pretty(&all).context("serialising the bench runs")? + "\n";
    std::fs::write(p.out.join("bench.json"), json).with_context(|| format!("{}: cannot write", p.out.display()))?;
    Ok(())
}

fn execute_quiet(out: &Path, jobs: &[Job]) -> Result<Vec<DriverResult>> {
    let worker = WorkerCommand {
        exe: std::env::current_exe().context("finding the riskfield executable")?,
        args: vec!["sumo".into(), "worker".into()],
        env: vec![],
    };
    let r = batch::run_batch(out, jobs, &worker, 1, |_| {})?;
    if let Some(e) = r.iter().find_map(|r| r.error.clone()) {
        bail!("benchmark run failed: {e}");
    }
    Ok(r)
}

/// Ends this worker (SIGABRT) once the batch process that started it is gone (killed from
/// outside: it can no longer record this run), so that a rerun of the batch never drives the
/// same run beside a leftover worker writing into the same run folder.
fn stop_when_orphaned() {
    let parent = std::os::unix::process::parent_id();
    std::thread::spawn(move || loop {
        std::thread::sleep(std::time::Duration::from_millis(100));
        if std::os::unix::process::parent_id() != parent {
            eprintln!("riskfield sumo worker: the batch process {parent} that started this worker is gone; stopping");
            std::process::abort();
        }
    });
}

fn worker(w: WorkerArgs) -> Result<()> {
    stop_when_orphaned();
    let text = std::fs::read_to_string(&w.job).with_context(|| format!("{}: cannot read", w.job.display()))?;
    let job: Job = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}:{}: {e}", w.job.display(), e.line()))?;
    // A run to watch goes to sumo-gui over TraCI, through the same helper as libsumo's.
    let backend = if job.sumo.gui { Backend::Traci } else { Backend::Libsumo };
    // The run's log starts with SUMO's command line: the scenario's config and what riskfield
    // added to it.
    let mut shown = job.sumo.clone();
    shown.out_dir = Some(w.out.join("runs").join(&job.run));
    if let Ok(args) = shown.args() {
        eprintln!("sumo command line: {}", args.join(" "));
    }
    let mut sim = LibsumoSim::with_backend(backend).map_err(|e| anyhow::anyhow!("{e}"))?;
    batch::run_job(&mut sim, &w.out, &job)?;
    Ok(())
}

fn replay(a: ReplayArgs) -> Result<()> {
    let job_file = a.run.join("job.json");
    let text = std::fs::read_to_string(&job_file).with_context(|| format!("{}: cannot read (give --run OUT/runs/<run> of a finished riskfield sumo run)", job_file.display()))?;
    let job: Job = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}:{}: {e}", job_file.display(), e.line()))?;
    let fcd = a.run.join("fcd.xml");
    if !fcd.is_file() {
        bail!("{}: no FCD output in this run (it was made with --no-fcd)", fcd.display());
    }
    let tracks = read_tracks(&fcd)?;
    check_gui()?;
    // Frames by time: (id, vType, x, y, angle, speed) of every vehicle recorded then.
    let mut frames: std::collections::BTreeMap<i64, Vec<(String, String, f64, f64, f64, f64)>> = Default::default();
    for tr in &tracks {
        let ty = tr.vtype.clone().unwrap_or_else(|| "DEFAULT_VEHTYPE".into());
        for r in &tr.records {
            frames.entry((r.t * 1000.0).round() as i64).or_default().push((tr.vehicle.clone(), ty.clone(), r.x, r.y, r.angle, r.speed));
        }
    }
    // The scenario without its own demand (--scale 0): its vTypes, routes and drawings, no
    // vehicles but the recorded ones.
    let mut sumo = job.sumo.clone();
    sumo.gui = true;
    sumo.out_dir = None;
    sumo.fcd = false;
    sumo.ssm = false;
    sumo.load_state = None;
    sumo.scale = Some(0.0);
    let extra = a.run.join("builtin.add.xml");
    if extra.is_file() {
        sumo.extra_additional.push(extra);
    }
    let mut args = sumo.args()?;
    args.extend(["--delay".into(), a.delay.to_string()]);
    let egos: Vec<String> = job.drivers.iter().map(|d| d.id.clone()).collect();
    let mut sim = LibsumoSim::with_backend(Backend::Traci).map_err(|e| anyhow::anyhow!("{e}"))?;
    use riskfield_cosim::TrafficSim as _;
    sim.start(&args).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut shown = 0usize;
    let mut last = None;
    for (&ms, frame) in &frames {
        let t = ms as f64 / 1000.0;
        if a.until.is_some_and(|u| t > u + 1e-9) {
            break;
        }
        sim.replay_frame(t, frame, &egos).map_err(|e| anyhow::anyhow!("{e}"))?;
        shown += 1;
        last = Some(frame);
    }
    if let Some(png) = &a.screenshot {
        let png = if png.is_absolute() { png.clone() } else { std::env::current_dir()?.join(png) };
        let track = a.track.clone().or_else(|| egos.first().cloned());
        if let (Some(id), Some(frame)) = (track, last) {
            if let Some(f) = frame.iter().find(|f| f.0 == id) {
                sim.focus(f.2, f.3, 6000.0).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        sim.screenshot(&png).map_err(|e| anyhow::anyhow!("{e}"))?;
        println!("screenshot in {}", png.display());
    }
    sim.close().map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("replayed {shown} steps of {} vehicles from {}", tracks.len(), fcd.display());
    Ok(())
}

fn read_tracks(path: &Path) -> Result<Vec<riskfield_fit::fcd::FcdTrack>> {
    Ok(riskfield_fit::fcd::read_fcd_tracks(path)?)
}
