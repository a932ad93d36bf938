//! `riskfield fit`: maximum-likelihood risk-field weights from a driving log or SUMO FCD.
//!
//! Reads the data (a driving-log CSV with `--course`, or `--fcd F --vehicle ID --scenario
//! DIR`), derives `u1, u2` when the data lack them, optionally splits the trial by obstacle
//! encounter, chooses the preview time (and, if asked, the obstacle kernel width), and
//! writes the fit object of `riskfield_fit::report` to `--out` or stdout.
//!
//! `--risk path` fits the `path` model (weights A..F) among road users: those of `--others`
//! (a log's CSV `t,id,x,y,psi,v,length,width`), or with `--fcd` every other vehicle of the
//! FCD file (`riskfield_fit::fcd::road_users_from_fcd`). Its time gap is fixed
//! (`--time-gap`, default 1 s) or chosen like the preview time (`--time-gap-grid`,
//! `--time-gap-search`).

use super::common::{default_u1_grid, parse_seconds, RiskArg};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use rayon::prelude::*;
use riskfield_cosim::batch::Job;
use riskfield_fit::driving::{samples_from_rows, segment_by_obstacles, RoadUsers, Sample, Samples};
use riskfield_fit::profile1d::Search;
use riskfield_fit::report::trial_json;
use riskfield_fit::source::{self, DataSource, LoadError, Loaded, Missing, RunCar, RunCars};
use riskfield_fit::trial::{fit_trial_among, TrialOptions};
use riskfield_fit::{Bootstrap, FitOptions, IterState};
use riskfield_model::{ControlGrid, Course, ObstacleTerm, PathRisk, RiskField};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How to split a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SegmentsArg {
    /// One fit per obstacle encounter, split at the station midpoints between obstacles.
    Obstacles,
}

/// Options of `riskfield fit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Course file (JSON). With --fcd it defaults to the scenario's course file.
    #[arg(long, value_name = "FILE")]
    course: Option<PathBuf>,
    /// Driving log (CSV with t,x,y,v,psi and optionally u1,u2).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fcd", "commonroad", "ngsim", "fit_on"], required_unless_present_any = ["fcd", "commonroad", "ngsim", "fit_on"])]
    log: Option<PathBuf>,
    /// NGSIM trajectories (the published CSV columns, feet): fit vehicle --vehicle ID (or
    /// --all), straight lanes from Lane_ID.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fcd", "course", "others", "segments", "scenario", "commonroad"])]
    ngsim: Option<PathBuf>,
    /// With --ngsim: the site's lane width (m) [default: 3.6576, 12 ft].
    #[arg(long, value_name = "M")]
    lane_width: Option<f64>,
    /// With --ngsim: the heading's smoothing window (frames).
    #[arg(long, default_value_t = 5, value_name = "FRAMES", value_parser = clap::value_parser!(u64).range(1..=1000).map(|n| n as usize))]
    heading_smooth: usize,
    /// A CommonRoad scenario (XML 2018b or 2020a): fit its recorded vehicle --vehicle ID, or
    /// with --all every vehicle pooled plus each vehicle's own fit. Repeated (with --all):
    /// one pooled fit across the scenes, each scene with its own lanelets and road users.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fcd", "course", "others", "segments", "scenario", "fit_on"])]
    commonroad: Vec<PathBuf>,
    /// A scene to fit on (CommonRoad `.xml`, else NGSIM; repeatable): one pooled fit across
    /// them (as --commonroad repeated with --all), scored on the --score-on scenes.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fcd", "course", "others", "segments", "scenario", "ngsim", "vehicle"])]
    fit_on: Vec<PathBuf>,
    /// A scene held out of the fit (repeatable, needs --fit-on): the pooled fit's
    /// log-likelihood of its controls, against the scene's own pooled fit and the uniform
    /// policy, under "held_out".
    #[arg(long, value_name = "FILE", requires = "fit_on")]
    score_on: Vec<PathBuf>,
    /// With --commonroad: one pooled fit of all vehicles (the population's weights) and each
    /// vehicle's own, under "vehicles".
    #[arg(long, conflicts_with = "vehicle")]
    all: bool,
    /// With --commonroad: the target speed (m/s) [default: the lanelet's speed limit, else
    /// the vehicle's first speed].
    #[arg(long, value_name = "M/S")]
    target_speed: Option<f64>,
    /// With --risk path and --commonroad, --ngsim or --fit-on: the speed term's target is
    /// the speed the leader lets the car reach over this many seconds,
    /// `clamp(v_l + (g - s0 - tau v_l) / H, 0, v_des)`, in place of the target speed; `off`
    /// keeps the target speed (docs/src/model.md) [default: off].
    #[arg(long, value_name = "S|off", value_parser = parse_horizon)]
    speed_horizon: Option<Horizon>,
    /// With --commonroad --all: fewest states for a vehicle's own fit (shorter ones are
    /// reported and skipped; they stay in the pooled fit from 3 states).
    #[arg(long, default_value_t = 10, value_name = "N", value_parser = clap::value_parser!(u64).range(3..=1_000_000).map(|n| n as usize))]
    min_states: usize,
    /// SUMO FCD output (--fcd-output) to fit instead of a log.
    #[arg(long, value_name = "FILE", requires = "vehicle")]
    fcd: Option<PathBuf>,
    /// Vehicle id to take from the FCD file.
    #[arg(long, value_name = "ID")]
    vehicle: Option<String>,
    /// Scenario folder: its .rou.xml/.add.xml give the vehicle's length, its course file the
    /// course. An FCD file of `riskfield sumo run` takes the sizes of the cars its run drove
    /// from the run's job.json beside it.
    #[arg(long, value_name = "DIR")]
    scenario: Option<PathBuf>,
    /// Vehicle length (m), overriding the scenario's vType (FCD positions are front bumpers).
    #[arg(long, value_name = "M")]
    vehicle_length: Option<f64>,
    /// Fixed preview time delta_p (s).
    #[arg(long, value_name = "S", conflicts_with_all = ["preview_grid", "preview_search"])]
    preview: Option<f64>,
    /// Preview times to try; the most likely is chosen [default: 0.6,0.8,1.0,1.2].
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        conflicts_with = "preview_search"
    )]
    preview_grid: Option<Vec<f64>>,
    /// Continuous preview search over LO:HI (s), e.g. 0.2:3.0.
    #[arg(long, value_name = "LO:HI")]
    preview_search: Option<String>,
    /// Tolerance of the continuous searches (s for previews, m for widths).
    #[arg(long, default_value_t = 0.01, value_name = "TOL", value_parser = super::common::parse_positive)]
    search_tol: f64,
    /// Obstacle kernel width d_o (m) [default: the course's obstacle_diameter].
    #[arg(long, value_name = "M", conflicts_with_all = ["width_grid", "width_search"])]
    obstacle_width: Option<f64>,
    /// Kernel widths to try (m); the most likely is chosen.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        conflicts_with = "width_search"
    )]
    width_grid: Option<Vec<f64>>,
    /// Continuous kernel-width search over LO:HI (m).
    #[arg(long, value_name = "LO:HI")]
    width_search: Option<String>,
    /// Split the trial and fit each part.
    #[arg(long, value_enum)]
    segments: Option<SegmentsArg>,
    /// With --commonroad or --ngsim: half window (s) of the state smoother (positions smoothed
    /// by a local cubic, speed, heading and controls taken from it); 0 = off.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    state_smooth: f64,
    /// With --commonroad or --ngsim under --risk path: the road users each sample sees in the
    /// fit, `leader` (only its leader: the nearest vehicle ahead whose centre is in the
    /// sample's lane, so F is identified on car following) or `all` (every vehicle of the
    /// scene; the vehicles alongside then hold F near 0, see the real-drivers chapter).
    /// [default: leader].
    #[arg(long, value_name = "WHO", value_parser = ["leader", "all"])]
    pub fit_users: Option<String>,
    /// Smoothing window (rows) for deriving u1,u2 from the states.
    #[arg(long, default_value_t = 1, value_name = "ROWS", value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    smooth: usize,
    /// Risk model: `paper` (weights A..E) or `path` (risks along the previewed path, road
    /// users; weights A..F).
    #[arg(long, value_enum, default_value_t = RiskArg::Paper)]
    risk: RiskArg,
    /// Road users around a --log: CSV `t,id,x,y,psi,v,length,width` (centre, math heading,
    /// m/s, m); --risk path only. With --fcd the road users are the file's other vehicles.
    #[arg(long, value_name = "FILE")]
    others: Option<PathBuf>,
    /// Fixed time gap tau of the path model's road-user term (s) [default: 1.0].
    #[arg(long, value_name = "S", value_parser = parse_seconds, conflicts_with_all = ["time_gap_grid", "time_gap_search"])]
    time_gap: Option<f64>,
    /// Time gaps to try (s); the most likely is chosen (--risk path).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        conflicts_with = "time_gap_search"
    )]
    time_gap_grid: Option<Vec<f64>>,
    /// Continuous time-gap search over LO:HI (s), e.g. 0.3:3 (--risk path).
    #[arg(long, value_name = "LO:HI")]
    time_gap_search: Option<String>,
    /// Control grid acceleration axis MIN:MAX:COUNT (m/s^2) [default: -1:1:21 under paper,
    /// -3:1:21 under path; -4:3:29 with --commonroad or --ngsim].
    #[arg(long, value_name = "MIN:MAX:N", allow_hyphen_values = true)]
    u1_grid: Option<String>,
    /// Control grid turn-rate axis MIN:MAX:COUNT (rad/s).
    #[arg(
        long,
        default_value = "-0.5:0.5:21",
        value_name = "MIN:MAX:N",
        allow_hyphen_values = true
    )]
    u2_grid: String,
    /// Footprint obstacle term with this car length and width (m), instead of the paper's
    /// point distance. Under --risk path: the car's size [default: 4.5,1.8, or with --fcd
    /// the vehicle's length and its vType's width].
    #[arg(long, value_name = "L,W", value_delimiter = ',', num_args = 1..=2)]
    footprint: Option<Vec<f64>>,
    /// Skip the profile-likelihood intervals (faster).
    #[arg(long)]
    no_intervals: bool,
    /// Confidence level of the intervals.
    #[arg(long, default_value_t = 0.95)]
    level: f64,
    /// Weight x largest feature spread beyond which a weight counts as not bounded above.
    #[arg(long, default_value_t = 1000.0)]
    unbounded_scale: f64,
    /// Calibrate the profile intervals by a conditional parametric bootstrap with this many
    /// replicates (each sample's control re-drawn from the fitted policy at its observed
    /// state, refitted; the likelihood-ratio quantile replaces chi-square's). 0 = off.
    #[arg(long, default_value_t = 0, value_name = "N", value_parser = clap::value_parser!(u64).range(0..=100_000).map(|n| n as usize))]
    bootstrap: usize,
    /// Seed of the bootstrap's draws.
    #[arg(long, default_value_t = 0)]
    bootstrap_seed: u64,
    /// Worker threads, 1 to 256 (default: all cores).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256).map(|n| n as usize))]
    threads: Option<usize>,
    /// Print the Newton iterations of each final fit to stderr.
    #[arg(long)]
    verbose: bool,
    /// Output file (default: stdout).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

fn parse_range(s: &str, what: &str) -> Result<(f64, f64)> {
    let p: Vec<&str> = s.split(':').collect();
    let bad = || anyhow::anyhow!("{what} {s:?} is not LO:HI");
    if p.len() != 2 {
        return Err(bad());
    }
    let lo: f64 = p[0].trim().parse().map_err(|_| bad())?;
    let hi: f64 = p[1].trim().parse().map_err(|_| bad())?;
    Ok((lo, hi))
}

fn search(
    fixed: Option<f64>,
    grid: &Option<Vec<f64>>,
    range: &Option<String>,
    tol: f64,
    what: &str,
    default: Option<Search>,
) -> Result<Option<Search>> {
    let s = if let Some(v) = fixed {
        Some(Search::Fixed(v))
    } else if let Some(g) = grid {
        Some(Search::Grid(g.clone()))
    } else if let Some(r) = range {
        let (lo, hi) = parse_range(r, what)?;
        Some(Search::continuous(lo, hi, tol))
    } else {
        default
    };
    if let Some(s) = &s {
        s.validate(what)?;
    }
    Ok(s)
}

/// The message of a [`LoadError`], in this command's option names.
fn load_error(e: LoadError) -> anyhow::Error {
    match e {
        LoadError::Fit(e) => e.into(),
        LoadError::Missing(m) => anyhow::anyhow!(match m {
            Missing::LogCourse => "--log needs --course FILE".to_string(),
            Missing::FcdCourse => "--fcd needs --scenario DIR (or --course FILE)".into(),
            Missing::FcdLength =>
                "--fcd needs --scenario DIR or --vehicle-length M to place the car centre".into(),
            Missing::BadLength(l) =>
                format!("--vehicle-length {l} must be a positive number of metres"),
            Missing::NoCourseIn(d) => format!(
                "{}: no course.json or *.course.json here; pass --course",
                d.display()
            ),
            Missing::SeveralCoursesIn(d) => format!(
                "{}: several *.course.json files; pass --course",
                d.display()
            ),
        }),
    }
}

/// The `job.json` beside `fcd` (a run folder of `riskfield sumo run`), if there is one.
fn run_job(fcd: &Path) -> Result<Option<(PathBuf, Job)>> {
    let p = fcd.parent().unwrap_or(Path::new(".")).join("job.json");
    if !p.is_file() {
        return Ok(None);
    }
    let job = Job::read(&p).map_err(|e| {
        anyhow::anyhow!(
            "{e} (the job.json beside an FCD file gives the sizes of the cars its run drove)"
        )
    })?;
    Ok(Some((p, job)))
}

/// The data of the fit (`riskfield_fit::source`, shared with the Python package).
fn load_rows(a: &Args) -> Result<Loaded> {
    let job = match &a.fcd {
        Some(fcd) => run_job(fcd)?,
        None => None,
    };
    let src = if let Some(fcd) = &a.fcd {
        DataSource::Fcd {
            fcd,
            vehicle: a
                .vehicle
                .as_deref()
                .expect("clap requires --vehicle with --fcd"),
            course: a.course.as_deref(),
            scenario: a.scenario.as_deref(),
            vehicle_length: a.vehicle_length,
            run: job.as_ref().map(|(p, j)| RunCars {
                path: p.clone(),
                car: Box::new(move |id: &str| {
                    j.vehicle(id).map(|v| RunCar {
                        vtype: v.vtype,
                        length: v.length,
                        width: v.width,
                    })
                }),
            }),
        }
    } else {
        DataSource::Log {
            log: a.log.as_deref().expect("clap requires --log or --fcd"),
            course: a.course.as_deref(),
            others: a.others.as_deref(),
        }
    };
    source::load(src, a.risk == RiskArg::Path).map_err(load_error)
}

/// One-line errors for options that do not go together.
fn check_combination(a: &Args) -> Result<()> {
    if a.lane_width.is_some() && a.ngsim.is_none() && a.fit_on.is_empty() {
        bail!("--lane-width goes with --ngsim (or NGSIM files in --fit-on / --score-on)");
    }
    if let Some(f) = &a.footprint {
        // `--footprint 4.5,1.8` and `--footprint 4.5 1.8` both give two values.
        if f.len() != 2 || f.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            bail!(
                "--footprint {}: expected L,W, two positive numbers (m)",
                f.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
            );
        }
    }
    if a.risk == RiskArg::Paper {
        if let Some(p) = &a.others {
            bail!("--others {}: road users are seen by --risk path only (the paper's model has no term for them)", p.display());
        }
        if a.time_gap.is_some() || a.time_gap_grid.is_some() || a.time_gap_search.is_some() {
            bail!("--time-gap, --time-gap-grid and --time-gap-search need --risk path (the paper's model has no road-user term)");
        }
    }
    if let (Some(p), Some(_)) = (&a.others, &a.fcd) {
        bail!(
            "--others {}: with --fcd the road users are the FCD file's other vehicles",
            p.display()
        );
    }
    Ok(())
}

/// The real-data settings of the options (grid, target speed, smoothing, time gap).
fn real_setup(a: &Args, time_gap: &Option<Search>) -> Result<riskfield_study::real::Setup> {
    let kind = a.risk.kind();
    let mut setup = riskfield_study::real::Setup::new(kind);
    setup.grid = super::real::grid(kind, a.u1_grid.as_deref(), &a.u2_grid)?;
    setup.target = super::real::target(a.target_speed)?;
    setup.window = a.smooth;
    setup.state_smooth = super::real::state_smooth(a.state_smooth)?;
    if let Some(u) = &a.fit_users {
        if kind != riskfield_model::RiskKind::Path {
            bail!("--fit-users goes with --risk path (the paper model sees no road users)");
        }
        setup.users = u.parse().map_err(anyhow::Error::msg)?;
    }
    if let Some(Search::Fixed(t)) = time_gap {
        setup.time_gap = *t;
    }
    if let Some(Horizon(h)) = a.speed_horizon {
        if kind != riskfield_model::RiskKind::Path {
            bail!("--speed-horizon goes with --risk path (the paper's speed term has the target speed)");
        }
        setup.speed_horizon = h;
    }
    Ok(setup)
}

/// `fit --commonroad A --commonroad B ... --all` and `fit --fit-on ... --score-on ...`.
fn run_scenes(
    a: &Args,
    preview: Search,
    width: Option<Search>,
    time_gap: Option<Search>,
) -> Result<()> {
    if width.is_some() {
        bail!("--obstacle-width, --width-grid and --width-search: a CommonRoad fit has no tire obstacles (other vehicles and static obstacles are road users)");
    }
    if a.fit_on.is_empty() && !a.all {
        bail!(
            "--commonroad given {} times: a fit across scenes is a pooled fit; add --all",
            a.commonroad.len()
        );
    }
    if a.footprint.is_some() || a.vehicle_length.is_some() {
        bail!("--footprint and --vehicle-length: with --commonroad each vehicle's size is its recorded rectangle");
    }
    let files = if a.fit_on.is_empty() {
        &a.commonroad
    } else {
        &a.fit_on
    };
    let read = |f: &PathBuf| -> Result<(PathBuf, riskfield_scenario::commonroad::Scenario)> {
        Ok((
            f.clone(),
            super::real::read_scene(f, a.lane_width, a.heading_smooth)?,
        ))
    };
    let fit_on: Vec<_> = files.iter().map(read).collect::<Result<_>>()?;
    let score_on: Vec<_> = a.score_on.iter().map(read).collect::<Result<_>>()?;
    let setup = real_setup(a, &time_gap)?;
    let opts = TrialOptions {
        preview: preview.clone(),
        width: None,
        fit: fit_options(a),
    };
    let req = super::real::ScenesRequest {
        fit_on: &fit_on,
        score_on: &score_on,
        setup,
        preview,
        time_gap,
        opts,
        min_states: a.min_states,
    };
    let v = super::real::fit_scenes_json(&req)?;
    for o in v["vehicles"].as_array().into_iter().flatten() {
        if let Some(e) = o.get("error") {
            eprintln!(
                "{} vehicle {}: skipped: {}",
                o["scene"].as_str().unwrap_or(""),
                o["vehicle"].as_str().unwrap_or(""),
                e.as_str().unwrap_or("")
            );
        }
    }
    if let Some(h) = v.get("held_out") {
        eprintln!(
            "held out: {} samples, log-likelihood per sample {:.3} (their own fit {:.3}, uniform {:.3})",
            h["samples"], h["loglik_per_sample"].as_f64().unwrap_or(f64::NAN), h["own_fit_loglik_per_sample"].as_f64().unwrap_or(f64::NAN), h["uniform_loglik_per_sample"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let text = serde_json::to_string_pretty(&v)?;
    match &a.out {
        Some(p) => super::common::write_file(p, text + "\n")?,
        None => println!("{text}"),
    }
    Ok(())
}

/// `fit --commonroad` and `fit --ngsim`: see `super::real`.
fn run_commonroad(
    a: &Args,
    file: &Path,
    scenario: &riskfield_scenario::commonroad::Scenario,
    preview: Search,
    width: Option<Search>,
    time_gap: Option<Search>,
) -> Result<()> {
    if width.is_some() {
        bail!("--obstacle-width, --width-grid and --width-search: a CommonRoad fit has no tire obstacles (other vehicles and static obstacles are road users)");
    }
    if a.vehicle.is_none() && !a.all {
        bail!("--commonroad and --ngsim need --vehicle ID or --all");
    }
    if a.footprint.is_some() || a.vehicle_length.is_some() {
        bail!("--footprint and --vehicle-length: with --commonroad each vehicle's size is its recorded rectangle");
    }
    let setup = real_setup(a, &time_gap)?;
    let opts = TrialOptions {
        preview: preview.clone(),
        width: None,
        fit: fit_options(a),
    };
    let req = super::real::FitRequest {
        file,
        scenario,
        vehicle: a.vehicle.as_deref(),
        setup,
        preview,
        time_gap,
        opts,
        min_states: a.min_states,
    };
    let v = super::real::fit(&req)?;
    let text = serde_json::to_string_pretty(&v)?;
    match &a.out {
        Some(p) => super::common::write_file(p, text + "\n")?,
        None => println!("{text}"),
    }
    Ok(())
}

fn stations(s: (f64, f64)) -> Value {
    let f = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    json!([f(s.0), f(s.1)])
}

/// Runs `riskfield fit`.
/// The solver's options from the command line (intervals, level, cap, bootstrap).
fn fit_options(a: &Args) -> FitOptions {
    FitOptions {
        intervals: !a.no_intervals,
        level: a.level,
        unbounded_scale: a.unbounded_scale,
        bootstrap: (a.bootstrap > 0).then_some(Bootstrap {
            replicates: a.bootstrap,
            seed: a.bootstrap_seed,
        }),
        ..FitOptions::default()
    }
}

pub fn run(a: Args) -> Result<()> {
    if let Some(n) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .ok();
    }
    let preview = search(
        a.preview,
        &a.preview_grid,
        &a.preview_search,
        a.search_tol,
        "preview time",
        Some(Search::paper_previews()),
    )?
    .expect("a default is given");
    let width = search(
        a.obstacle_width,
        &a.width_grid,
        &a.width_search,
        a.search_tol,
        "obstacle kernel width",
        None,
    )?;
    check_combination(&a)?;
    let time_gap = match a.risk {
        RiskArg::Paper => None,
        RiskArg::Path => search(
            a.time_gap,
            &a.time_gap_grid,
            &a.time_gap_search,
            a.search_tol,
            "time gap",
            Some(Search::Fixed(1.0)),
        )?,
    };
    if !a.fit_on.is_empty() || a.commonroad.len() > 1 {
        return run_scenes(&a, preview, width, time_gap);
    }
    if let Some(file) = a.commonroad.first() {
        let scn = super::real::read(file)?;
        return run_commonroad(&a, file, &scn, preview, width, time_gap);
    }
    if let Some(file) = &a.ngsim {
        let mut o = riskfield_scenario::ngsim::NgsimOptions {
            smooth: a.heading_smooth,
            ..Default::default()
        };
        if let Some(w) = a.lane_width {
            o.lane_width = w;
        }
        let scn = riskfield_scenario::ngsim::read(file, o)?;
        return run_commonroad(&a, file, &scn, preview, width, time_gap);
    }
    if a.all || a.target_speed.is_some() || a.fit_users.is_some() || a.speed_horizon.is_some() {
        bail!("--all, --target-speed, --fit-users and --speed-horizon go with --commonroad or --ngsim");
    }
    let Loaded {
        rows,
        source,
        course: course_path,
        name: source_name,
        car,
        traffic,
        skip,
    } = load_rows(&a)?;
    let mut course_file = Course::load(&course_path)?.to_file();
    if let Some(Search::Fixed(w)) = &width {
        course_file.obstacle_diameter = *w;
    }
    let course = Arc::new(Course::new(course_file)?);
    let u1 = a
        .u1_grid
        .clone()
        .unwrap_or_else(|| default_u1_grid(a.risk.kind()).to_string());
    let grid = ControlGrid::parse(&u1, &a.u2_grid)?;
    let term = match a.footprint.as_deref() {
        Some([l, w]) => ObstacleTerm::Footprint {
            length: *l,
            width: *w,
        },
        _ => ObstacleTerm::Paper,
    };
    let first_preview = match &preview {
        Search::Fixed(p) => *p,
        Search::Grid(g) => g[0],
        Search::Continuous { lo, .. } => *lo,
    };
    let field = match a.risk {
        RiskArg::Paper => RiskField::new(course.clone(), grid.clone(), first_preview, term)?,
        RiskArg::Path => {
            let (length, width) = match (a.footprint.as_deref(), car) {
                (Some([l, w]), _) => (*l, *w),
                (_, Some(c)) => c,
                _ => (PathRisk::default().length, PathRisk::default().width),
            };
            let tau = match &time_gap {
                Some(Search::Fixed(t)) => *t,
                _ => PathRisk::default().time_gap,
            };
            RiskField::path(
                course.clone(),
                grid.clone(),
                first_preview,
                PathRisk {
                    length,
                    width,
                    time_gap: tau,
                    ..PathRisk::default()
                },
            )?
        }
    };
    let users = traffic.as_ref().map(|t| RoadUsers {
        traffic: t,
        skip: skip.as_deref(),
    });
    let smp: Samples = samples_from_rows(&rows, &grid, a.smooth, &source_name)?;
    let width_search = match &width {
        Some(Search::Fixed(_)) | None => None,
        Some(s) => Some(s.clone()),
    };
    let opts = TrialOptions {
        preview: preview.clone(),
        width: width_search.clone(),
        fit: fit_options(&a),
    };
    let verbose = a.verbose;
    let fit_one = |label: &str, s: &[Sample]| -> Result<Map<String, Value>> {
        let mut obs = |st: &IterState<'_>| {
            if verbose {
                eprintln!(
                    "{label}: iteration {} -loglik {:.6} kkt {:.3e} step {} weights {:?}",
                    st.iter, st.f, st.kkt_residual, st.step, st.x
                );
            }
        };
        let t = fit_trial_among(&field, s, users, time_gap.as_ref(), &opts, &mut obs)
            .with_context(|| label.to_string())?;
        Ok(trial_json(&t, &preview, width_search.as_ref()))
    };
    let mut out = fit_one(&source_name, &smp.samples)?;
    out.insert("risk".into(), json!(a.risk.kind().name()));
    out.insert("source".into(), source);
    out.insert("course".into(), json!(course_path));
    out.insert("controls_derived".into(), json!(smp.derived));
    out.insert("smoothing_window".into(), json!(smp.window));
    out.insert("clipped_controls".into(), json!(smp.clipped));
    if a.segments == Some(SegmentsArg::Obstacles) {
        let segs = segment_by_obstacles(&course, &smp.samples);
        let results: Vec<Value> = segs
            .par_iter()
            .enumerate()
            .map(|(k, seg)| {
                let sub: Vec<Sample> = seg.samples.iter().map(|&i| smp.samples[i]).collect();
                let mut m = Map::new();
                m.insert("segment".into(), json!(k));
                m.insert(
                    "obstacle".into(),
                    if seg.obstacle == usize::MAX {
                        Value::Null
                    } else {
                        json!(seg.obstacle)
                    },
                );
                m.insert("stations".into(), stations(seg.stations));
                if sub.len() < 2 {
                    m.insert("samples".into(), json!(sub.len()));
                    m.insert(
                        "error".into(),
                        json!(format!(
                            "segment {k} has {} samples; at least 2 are needed",
                            sub.len()
                        )),
                    );
                } else {
                    match fit_one(&format!("segment {k}"), &sub) {
                        Ok(f) => m.extend(f),
                        Err(e) => {
                            m.insert("samples".into(), json!(sub.len()));
                            m.insert("error".into(), json!(format!("{e:#}")));
                        }
                    }
                }
                Value::Object(m)
            })
            .collect();
        out.insert("segments".into(), Value::Array(results));
    }
    let text = serde_json::to_string_pretty(&Value::Object(out))?;
    match &a.out {
        Some(p) => super::common::write_file(p, text + "\n")?,
        None => println!("{text}"),
    }
    Ok(())
}

/// `--speed-horizon`: seconds, or `off`.
#[derive(Debug, Clone, Copy)]
struct Horizon(Option<f64>);

/// `--speed-horizon` checked as [`parse_horizon`] does, kept as written (for `realism`, which
/// passes it on to its fit).
pub(crate) fn check_horizon(s: &str) -> std::result::Result<String, String> {
    parse_horizon(s).map(|_| s.to_string())
}

fn parse_horizon(s: &str) -> std::result::Result<Horizon, String> {
    if s == "off" {
        return Ok(Horizon(None));
    }
    match s.parse::<f64>() {
        Ok(h) if h.is_finite() && h > 0.0 && h <= 1e6 => Ok(Horizon(Some(h))),
        _ => Err(format!(
            "{s:?}: expected a horizon in seconds (above 0, at most 1e6) or off"
        )),
    }
}
