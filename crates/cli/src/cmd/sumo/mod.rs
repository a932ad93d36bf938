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
//!
//! This module holds what the subcommands share (the batch options, the scenario's
//! preparation, planning and running a batch); each subcommand is a file of its own.

mod bench;
mod compare;
mod replay;
mod run;
mod worker;

use super::common::{ObstacleTermArg, RiskArg};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use indicatif::{ProgressBar, ProgressStyle};
use riskfield_bridge::{Backend, LibsumoSim};
use riskfield_cosim::batch::{self, BatchEvent, DriverResult, Driving, Job, WorkerCommand};
use riskfield_cosim::catalog::{where_defined, Catalog};
use riskfield_cosim::population::{read_param_rows, ParamRow, Population};
use riskfield_cosim::setup::{config_value, mix_seed, CollisionAction, Lateral};
use riskfield_cosim::{
    BuiltinModel, CarSize, Depart, DriverModel, DriverSpec, EgoSetup, Finish, ObstacleChoice,
    PerceptionMode, PerceptionSetup, RoadExtent, RunTiming, SumoSetup,
};
use riskfield_model::{LaneChoice, Reflex, RiskKind, Weights};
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
    Run(run::RunArgs),
    /// Risk-field drivers next to SUMO's Krauss, IDM and SL2015 on the same course.
    Compare(compare::CompareArgs),
    /// Benchmark: ego-steps per second for several ego counts, cost per ego-step.
    Bench(bench::BenchArgs),
    /// Replay a finished run's FCD in sumo-gui (`OUT/runs/<run>`; a run of `--fcd-all`
    /// shows SUMO's vehicles and the obstacles too, otherwise the egos alone among the
    /// scenario's drawings).
    Replay(replay::ReplayArgs),
    /// Run one job of a batch in this process (used by the batch runner).
    #[command(hide = true)]
    Worker(worker::WorkerArgs),
}

/// `on` or `off`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    /// On.
    On,
    /// Off.
    Off,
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
    /// Lane choice of `path` egos on a road of several lanes: `on` (overtake, pass blocked
    /// lanes, keep right; see the guide's model chapter) or `off` (every ego keeps its
    /// departure lane, as the paper's model does). `paper` egos never change lanes.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub lane_choice: Switch,
    /// Emergency braking of `path` egos: `on` brakes harder than the control grid allows
    /// (up to 9 m/s²) when the drawn control could no longer stop the car short of a vehicle
    /// in its path, and counts each time in `emergency_brakes` (see the guide's model
    /// chapter, "Emergency braking"); `off` drives the risk field's controls alone. `paper`
    /// egos never brake beyond the grid.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub emergency_braking: Switch,
    /// Egos of one run do not perceive each other (only SUMO's own vehicles), so that they can
    /// drive through each other; their contacts are still counted. By default every ego
    /// perceives the other egos of its run as it perceives SUMO's vehicles (see the guide's
    /// population chapter, "Shared runs").
    #[arg(long)]
    pub blind_egos: bool,
    /// Seed: drivers' samplers and SUMO's own randomness derive from it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel worker processes (one SUMO each).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: u64,
    /// Drivers per SUMO run, departing --spacing s apart; they perceive each other (unless
    /// --blind-egos) and their contacts count as collisions. Default: 1 for `sumo run` / `sumo compare`, 25 for `population`
    /// (amortises the ~0.3 s start of a SUMO process). Driver k departs in slot k % 25 into
    /// the traffic of SUMO seed mix(seed, k / 25), whatever the packing if it divides 25 (1, 5,
    /// 25); other packings make run r a world of its own, seed mix(seed, r), its drivers in
    /// slots 0, 1, ... (the guide's population chapter, "Shared runs").
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10000))]
    pub egos_per_run: Option<u64>,
    /// Seconds between departure slots: slot s departs at --depart + s x --spacing (a driver's
    /// slot: see --egos-per-run; 20 s = 400 m at 20 m/s).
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
    /// Departure time of slot 0, the first driver's (s); the others follow --spacing s apart.
    #[arg(long, default_value_t = 0.0, value_parser = time_of_day)]
    pub depart: f64,
    /// Departure lane index (0 = rightmost); the course follows this lane.
    #[arg(long, default_value_t = 0)]
    pub depart_lane: u32,
    /// Departure position of the front bumper along the first lane (m).
    #[arg(long, default_value_t = 5.0, value_parser = non_negative)]
    pub depart_pos: f64,
    /// Desired speed of every ego (m/s; also the departure speed). Default: `path` egos aim
    /// at SUMO's convention, the speed limit of the lane they are on times their speed factor
    /// (a `human` driver's own, else the one SUMO drew from the ego vType's speedFactor and
    /// speedDev), capped by the vType's maxSpeed; `paper` egos at the course's target (20),
    /// and every ego departs at 20.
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
            Ok(r) if (0.05..=10.0).contains(&r) => Ok(LateralArg::Resolution(r)),
            _ => Err(format!(
                "{}: give auto, none or a resolution from 0.05 to 10 m",
                super::common::cap(s)
            )),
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
        _ => {
            return Err(format!(
                "{}: give auto, warn, teleport, stop, remove or none",
                super::common::cap(s)
            ))
        }
    })
}

/// What `auto` resolves to, from the scenario config's own `lateral-resolution` (if it has a
/// positive one) and whether the scenario has obstacles. Returns the setting and a sentence
/// saying why.
pub fn resolve_lateral(
    arg: LateralArg,
    config: Option<f64>,
    obstacles: usize,
) -> (Lateral, String) {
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
            vec![EgoSetup::default().depart.route]
        } else {
            self.routes.clone()
        }
    }
}

fn non_negative(s: &str) -> Result<f64, String> {
    let cap = super::common::cap;
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{:?} is not a number", cap(s)))?;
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
        return Err(format!(
            "{} s is more than the {:e} s allowed",
            super::common::cap(s),
            super::common::MAX_SECONDS
        ));
    }
    Ok(v)
}

/// A size of the egos' car (m): positive, finite, at most 100 m (`nan` once passed).
fn car_size(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v > MAX_VEHICLE_SIZE {
        return Err(format!(
            "{} m is more than the {MAX_VEHICLE_SIZE} m a vehicle may measure",
            super::common::cap(s)
        ));
    }
    Ok(v)
}

/// The largest length or width of a vehicle the co-simulation accepts (m): longer than any
/// road train, far below sizes that break the metrics (a 1e6 m ego once reported an RMS
/// lateral offset of 499,995 m).
pub const MAX_VEHICLE_SIZE: f64 = 100.0;

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    match a.command {
        Sub::Run(r) => run::run_cmd(r),
        Sub::Compare(c) => compare::compare(c),
        Sub::Bench(b) => bench::bench(b),
        Sub::Worker(w) => worker::worker(w),
        Sub::Replay(r) => replay::replay(r),
    }
}

/// Fails with one line (and the install command) when libsumo cannot be imported.
pub fn check_sumo() -> Result<()> {
    LibsumoSim::new()
        .map(|_| ())
        .map_err(|e| anyhow::anyhow!("{e}"))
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
    /// The paved road per station beside the course's centre line (`OUT/road.json`, a
    /// [`riskfield_cosim::RoadProfile`]): road departures are judged against it.
    pub road_profile: Option<PathBuf>,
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
        riskfield_cosim::setup::state_time(state)
            .map_err(|e| anyhow::anyhow!("--load-state: {e}"))?;
    }
    std::fs::create_dir_all(&b.out)
        .with_context(|| format!("{}: cannot create", b.out.display()))?;
    let out = std::fs::canonicalize(&b.out).with_context(|| format!("{}", b.out.display()))?;
    let scen = std::fs::canonicalize(&b.scenario)
        .with_context(|| format!("--scenario {}: not found", b.scenario.display()))?;
    let sc = SumoConfig::read(&scen)?;
    let cfg = sc.path.clone();
    let size = check_scenario(b, &cfg)?;
    // The course follows the first ego route, on the departure lane.
    let routes = b.route_ids();
    let files = sc.vehicle_files();
    let set = RouteSet::read(&files)?;
    let route_of = |id: &str| {
        set.route(id).map(|r| r.edges.clone()).with_context(|| format!("scenario {}: route '{id}' is not a plain route (a routeDistribution?); the course needs its edges", cfg.display()))
    };
    let edges = route_of(&routes[0])?;
    for r in &routes[1..] {
        if route_of(r)? != edges {
            eprintln!("warning: route '{r}' differs from '{}': the course and its metrics follow '{}' for every driver", routes[0], routes[0]);
        }
    }
    let net = Network::read(&sc.net)?;
    let Some(first_id) = edges.first() else {
        bail!(
            "scenario {}: route '{}' has no edges",
            cfg.display(),
            routes[0]
        )
    };
    // Every edge of the route is in the network, or one line names the first that is not.
    if let Some(missing) = edges.iter().find(|e| net.edge(e).is_none()) {
        bail!(
            "scenario {}: route '{}' names edge '{}', which network {} does not have",
            cfg.display(),
            routes[0],
            super::common::cap(missing),
            sc.net.display()
        );
    }
    let first = net.edge(first_id).context("checked above")?;
    let lane = b.depart_lane as usize;
    if lane >= first.lanes.len() {
        bail!(
            "--depart-lane {lane}: route '{}' starts on edge {} with {} lane(s) (indices from 0)",
            routes[0],
            first.id,
            first.lanes.len()
        );
    }
    let req = ExportRequest {
        net: sc.net.clone(),
        route: edges,
        lane,
        obstacle_files: files,
        target_speed: b.target_speed.unwrap_or(DEFAULT_TARGET_SPEED),
    };
    let file = req.export_for_drivers()?;
    // Every lane of the route (those from which it can be driven to its end).
    let mut lane_courses = Vec::new();
    for (k, f) in req.lanes_for_drivers()? {
        let path = out.join(format!("lane-{k}.json"));
        write_if_changed(
            &path,
            &(serde_json::to_string_pretty(&f).context("serialising a lane")? + "\n"),
        )?;
        lane_courses.push(path);
    }
    if lane_courses.len() < 2 {
        lane_courses.clear();
    }
    // Paved road left and right of the departure lane's centre line.
    let widths: Vec<f64> = first.lanes.iter().map(|l| l.width).collect();
    let extent = RoadExtent::across(&widths, lane);
    let road = (extent.left, extent.right);
    let course = out.join("course.json");
    write_if_changed(
        &course,
        &(serde_json::to_string_pretty(&file).context("serialising the course")? + "\n"),
    )?;
    // The paved road beside the course, station by station (lanes that begin or end, and
    // junctions, make it wider or narrower than the first edge's).
    let samples = riskfield_scenario::export::road_extents(&net, &req.route, &file.centerline);
    let profile = riskfield_cosim::RoadProfile::new(samples)
        .map_err(|e| anyhow::anyhow!("scenario {}: {e}", cfg.display()))?;
    let road_profile = out.join("road.json");
    write_if_changed(
        &road_profile,
        &(serde_json::to_string(&profile).context("serialising the road profile")? + "\n"),
    )?;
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
    Ok(Prepared {
        cfg,
        course,
        out,
        road,
        size,
        lanes: lane_courses,
        road_profile: Some(road_profile),
        lateral,
        collision,
        quiet: b.no_sumo_warnings,
        config_lateral: own,
        obstacles: file.obstacles.len(),
    })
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
        depart: Depart {
            route: routes[0].clone(),
            routes: if routes.len() > 1 { routes } else { Vec::new() },
            vtype: b.vtype.clone(),
            time: b.depart,
            lane: b.depart_lane,
            pos: b.depart_pos,
            spacing: b.spacing,
            ..Depart::default()
        },
        body: CarSize {
            length: p.size.0,
            width: p.size.1,
        },
        model: DriverModel {
            risk: b.risk.kind(),
            preview: b.preview,
            obstacle_term: term,
            time_gap: b.time_gap,
            lane_choice: (b.lane_choice == Switch::On && b.risk.kind() == RiskKind::Path)
                .then(LaneChoice::default),
            reflex: (b.emergency_braking == Switch::On && b.risk.kind() == RiskKind::Path)
                .then(Reflex::default),
            target_speed: b.target_speed,
        },
        perception: PerceptionSetup {
            mode: b.perception,
            see_egos: !b.blind_egos,
            ..PerceptionSetup::default()
        },
        road: RoadExtent {
            left: p.road.0,
            right: p.road.1,
        },
        finish: Finish {
            max_time: b.max_time,
            ..Finish::default()
        },
    }
}

fn term_of(t: ObstacleTermArg) -> ObstacleChoice {
    match t {
        ObstacleTermArg::Paper => ObstacleChoice::Paper,
        ObstacleTermArg::Footprint => ObstacleChoice::Footprint,
    }
}

/// Builds the jobs of a batch: drivers split into runs of `egos_per_run`; run `i` gets SUMO
/// seed `mix(seed, i)` and its drivers depart from `--depart` on (see [`plan_in_worlds`] for
/// the placement `population`, `sumo run` and `sumo compare` use). Independent of `--jobs`.
pub fn plan(
    b: &BatchArgs,
    p: &Prepared,
    driving: Driving,
    term: ObstacleChoice,
    drivers: &[DriverSpec],
) -> Vec<Job> {
    let ego = ego_setup(b, p, term);
    let mut runs = 0u64;
    batch::plan_jobs(drivers, b.egos_per_run.unwrap_or(1) as usize, |run, ds| {
        let mut sumo = SumoSetup::new(&p.cfg);
        sumo.lateral_resolution = p.lateral;
        sumo.collision_action = p.collision;
        sumo.quiet = p.quiet;
        sumo.seed = run_seed(b.seed, runs);
        sumo.fcd = b.fcd;
        sumo.fcd_all = b.fcd_all;
        sumo.ssm = b.ssm;
        sumo.load_state = b
            .load_state
            .as_ref()
            .map(|f| std::fs::canonicalize(f).unwrap_or_else(|_| f.clone()));
        runs += 1;
        Job {
            run,
            driving: driving.clone(),
            drivers: ds,
            sumo,
            ego: ego.clone(),
            course: p.course.clone(),
            lanes: p.lanes.clone(),
            road: p.road_profile.clone(),
        }
    })
}

/// The SUMO seed of run (or world) `k` of a batch seeded `seed` (reduced below
/// 1,000,000,007, as the batch has always reduced them).
fn run_seed(seed: u64, k: u64) -> u64 {
    mix_seed(seed, k) % 1_000_000_007
}

/// Drivers of one traffic world: driver `k` (its index in the batch) meets the traffic of SUMO
/// seed `mix(seed, k / WORLD)` and departs in slot `k % WORLD` (`--depart` + slot ×
/// `--spacing`), whatever `--egos-per-run` packs into one SUMO process, as long as it divides
/// `WORLD` (1, 5 or 25); other packings make each run a world of its own (run `r`: seed
/// `mix(seed, r)`, its drivers in slots 0, 1, ...). The guide's population chapter ("Shared
/// runs") states the rule; `population`, `sumo run` and `sumo compare` follow it.
pub const WORLD: usize = 25;

/// Gives each run the SUMO seed and first departure slot of its drivers' world ([`WORLD`]);
/// `per_run` is the packing the jobs were planned with.
pub fn place_in_worlds(jobs: &mut [Job], per_run: usize, seed: u64) {
    let per_run = per_run.max(1);
    let world = if WORLD % per_run == 0 { WORLD } else { per_run };
    for (r, j) in jobs.iter_mut().enumerate() {
        let first = r * per_run;
        j.sumo.seed = run_seed(seed, (first / world) as u64);
        j.ego.depart.first_slot = first % world;
    }
}

/// [`plan`], each driver then placed in its traffic world ([`place_in_worlds`]): the batch
/// of `population`, `sumo run` and `sumo compare`, whose per-driver results do not depend on
/// the packing's worlds.
pub fn plan_in_worlds(
    b: &BatchArgs,
    p: &Prepared,
    driving: Driving,
    term: ObstacleChoice,
    drivers: &[DriverSpec],
) -> Vec<Job> {
    let mut jobs = plan(b, p, driving, term, drivers);
    place_in_worlds(&mut jobs, b.egos_per_run.unwrap_or(1) as usize, b.seed);
    jobs
}

/// Risk-field drivers `d00000, d00001, ...` with seeds derived from `seed`.
pub fn drivers_from(params: &[ParamRow], seed: u64) -> Vec<DriverSpec> {
    params
        .iter()
        .enumerate()
        .map(|(i, (id, p))| DriverSpec {
            id: id.clone().unwrap_or_else(|| format!("d{i:05}")),
            params: p.clone(),
            seed: mix_seed(seed, i as u64),
            speed_factor: None,
        })
        .collect()
}

/// Gives the drivers of the `human` population their own speed factors
/// ([`riskfield_cosim::population::human_speed_factors`], seeded by `seed`); drivers of any
/// other population keep the one SUMO draws from the ego vType.
pub fn with_speed_factors(drivers: &mut [DriverSpec], distribution: &str, seed: u64) {
    if distribution == "human" {
        let f = riskfield_cosim::population::human_speed_factors(drivers.len(), seed);
        for (d, f) in drivers.iter_mut().zip(f) {
            d.speed_factor = Some(f);
        }
    }
}

/// Runs a planned batch with a progress bar and writes the summary.
pub fn execute(out: &Path, jobs: &[Job], parallel: u64, label: &str) -> Result<Vec<DriverResult>> {
    check_sumo()?;
    if let Some(note) = super::common::take_setup_note() {
        eprintln!("{note}");
    }
    let total: u64 = jobs.iter().map(|j| j.drivers.len() as u64).sum();
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} drivers ({eta} left) {msg}",
        )
        .expect("template"),
    );
    bar.set_prefix(label.to_owned());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1) as u64;
    // Threads per worker: RAYON_NUM_THREADS when the caller sets it (a launcher that runs
    // several batches on one node, e.g. a Ray task per CPU), else the cores shared out.
    let per_worker = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&n| n > 0)
        .unwrap_or((cores / parallel).max(1));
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
        BatchEvent::Finished {
            drivers,
            error,
            run,
        } => {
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
        "{label}: {} drivers, {} errors, {} finished, {} with a SUMO collision ({} with another ego; {} geometric), {} lane departures, {} road departures; summary in {}",
        a.drivers,
        a.errors,
        a.finished,
        a.with_sumo_collision,
        a.with_ego_contact,
        a.with_geometric_collision,
        a.lane_departures,
        a.road_departures,
        out.join("summary.csv").display()
    );
}

/// Every row has as many weights as the risk model takes, or one line says which does not.
pub fn check_weight_count(rows: &[ParamRow], risk: RiskArg, file: Option<&Path>) -> Result<()> {
    let names = risk.kind().weight_names();
    if let Some((i, r)) = rows
        .iter()
        .enumerate()
        .find(|(_, r)| r.1.len() != names.len())
    {
        let from = file
            .map(|f| format!("{}: ", f.display()))
            .unwrap_or_default();
        bail!(
            "{from}driver {} has {} weights, but --risk {} takes {} ({}){}",
            r.0.clone().unwrap_or_else(|| i.to_string()),
            r.1.len(),
            risk.kind().name(),
            names.len(),
            names.join(","),
            if names.len() == 6 {
                "; use --risk paper for A..E drivers, or --distribution human"
            } else {
                "; use --risk path for A..F drivers"
            }
        );
    }
    Ok(())
}

/// Parameter rows of `N` drivers from `paper` or a file, seeded.
pub fn sample_population(distribution: &str, n: usize, seed: u64) -> Result<Vec<ParamRow>> {
    let pop = Population::named(distribution)?;
    Ok(pop.sample(n, seed).into_iter().map(|p| (None, p)).collect())
}
