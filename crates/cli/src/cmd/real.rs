//! Real human drivers from CommonRoad scenarios: `course export --commonroad`, `fit
//! --commonroad (--vehicle ID | --all)` and `evaluate --commonroad`. The reading lives in
//! `riskfield_scenario::commonroad` / `::real`, the fitting and prediction in
//! `riskfield_study::real`; this module turns options into calls and results into files.

use anyhow::{bail, Result};
use clap::builder::TypedValueParser as _;
use rayon::prelude::*;
use riskfield_fit::profile1d::Search;
use riskfield_fit::report::trial_json;
use riskfield_fit::trial::{TrialFit, TrialOptions};
use riskfield_model::{ControlGrid, RiskKind};
use riskfield_scenario::commonroad::{self, Scenario};
use riskfield_scenario::real::{vehicle, TargetSpeed};
use riskfield_study::real::{
    all_vehicles, evaluate, fan_figure, fit_scenes, fit_vehicles, score_scenes, traffic_of,
    typical, vehicle_data, EvalOptions, Evaluation, FitOn, SceneData, Setup, VehicleData,
};
use riskfield_study::write_file;
use serde_json::{json, Map, Value};
use std::path::Path;

/// Reads a CommonRoad file.
pub fn read(path: &Path) -> Result<Scenario> {
    Ok(commonroad::read(path)?)
}

/// The NGSIM options shared by `course export`, `fit` and `evaluate`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NgsimArgs {
    /// NGSIM trajectories (feet): the published CSV with its header, or the original
    /// header-less white-space .txt files; straight lanes from Lane_ID, read into the same
    /// scenario as a CommonRoad file.
    #[arg(long, value_name = "FILE", conflicts_with = "commonroad")]
    pub ngsim: Option<std::path::PathBuf>,
    /// With --ngsim: the site's lane width (m) [default: 3.6576, 12 ft].
    #[arg(long, value_name = "M", requires = "ngsim")]
    pub lane_width: Option<f64>,
    /// With --ngsim: the heading's smoothing window (frames).
    #[arg(long, default_value_t = 5, value_name = "FRAMES", requires = "ngsim", value_parser = clap::value_parser!(u64).range(1..=1000).map(|n| n as usize))]
    pub heading_smooth: usize,
}

impl NgsimArgs {
    /// Reads the NGSIM file, if one is given.
    pub fn read(&self) -> Result<Option<Scenario>> {
        let Some(file) = &self.ngsim else {
            return Ok(None);
        };
        Ok(Some(read_ngsim(
            file,
            self.lane_width,
            self.heading_smooth,
        )?))
    }
}

/// Reads an NGSIM file (CSV with header or header-less text) as a scenario.
pub fn read_ngsim(file: &Path, lane_width: Option<f64>, smooth: usize) -> Result<Scenario> {
    let mut o = riskfield_scenario::ngsim::NgsimOptions {
        smooth,
        ..Default::default()
    };
    if let Some(w) = lane_width {
        o.lane_width = w;
    }
    Ok(riskfield_scenario::ngsim::read(file, o)?)
}

/// The target-speed rule of `--target-speed` (given: fixed; absent: the rule).
pub fn target(v: Option<f64>) -> Result<TargetSpeed> {
    match v {
        None => Ok(TargetSpeed::Rule),
        Some(v) if v.is_finite() && v >= 0.0 => Ok(TargetSpeed::Fixed(v)),
        Some(v) => bail!("--target-speed {v}: must be a non-negative number of m/s"),
    }
}

/// `course export --commonroad FILE --vehicle ID [--segment K]`: the course of lane segment
/// `K` of the vehicle (0: the lane it starts in).
pub fn export_course(
    file: &Path,
    id: &str,
    segment: usize,
    target_speed: Option<f64>,
    out: &Path,
) -> Result<()> {
    let scn = read(file)?;
    export_course_of(&scn, file, id, segment, target_speed, out)
}

/// [`export_course`] of a scenario already read (CommonRoad or NGSIM).
pub fn export_course_of(
    scn: &Scenario,
    file: &Path,
    id: &str,
    segment: usize,
    target_speed: Option<f64>,
    out: &Path,
) -> Result<()> {
    let v = vehicle(scn, id, target(target_speed)?)?;
    let Some(seg) = v.segments.get(segment) else {
        bail!(
            "{}: vehicle {id} has {} lane segment(s) (0..{}); --segment {segment} does not exist",
            file.display(),
            v.segments.len(),
            v.segments.len() - 1
        );
    };
    super::common::write_course(out, &seg.course)?;
    eprintln!(
        "vehicle {id}: {} states, {} lane change(s); segment {segment}: states {}..{}, lanelets {:?}, course {:.1} m over lanelets {:?}, target speed {:.2} m/s ({})",
        v.rows.len(),
        v.lane_changes(),
        seg.rows.start,
        seg.rows.end,
        seg.lanelets,
        riskfield_scenario::real::course_length(&seg.course),
        seg.course_lanelets,
        seg.course.target_speed,
        seg.target_speed_source
    );
    Ok(())
}

/// What `fit --commonroad` / `fit --ngsim` needs from the fit command's options.
pub struct FitRequest<'a> {
    /// The file.
    pub file: &'a Path,
    /// Its scenario (read by the caller: CommonRoad or NGSIM).
    pub scenario: &'a Scenario,
    /// One vehicle, or all (`None`).
    pub vehicle: Option<&'a str>,
    /// Model settings.
    pub setup: Setup,
    /// Preview choice.
    pub preview: Search,
    /// Time-gap choice (path).
    pub time_gap: Option<Search>,
    /// Trial options.
    pub opts: TrialOptions,
    /// Fewest states for a vehicle's own fit under `--all`.
    pub min_states: usize,
}

fn vehicle_source(v: &VehicleData) -> Value {
    json!({
        "vehicle": v.vehicle.id,
        "states": v.vehicle.rows.len(),
        "length": v.vehicle.length,
        "width": v.vehicle.width,
        "lane_changes": v.vehicle.lane_changes(),
        "clipped_controls": v.clipped,
        "lane_segments": v.vehicle.segments.iter().map(|s| json!({
            "states": [s.rows.start, s.rows.end],
            "lanelets": s.lanelets,
            "course_lanelets": s.course_lanelets,
            "target_speed": s.course.target_speed,
            "target_speed_source": s.target_speed_source,
        })).collect::<Vec<_>>(),
    })
}

fn fit_object(t: &TrialFit, r: &FitRequest<'_>) -> Map<String, Value> {
    fit_object_of(t, &r.preview, r.setup.kind)
}

fn fit_object_of(t: &TrialFit, preview: &Search, kind: RiskKind) -> Map<String, Value> {
    let mut m = trial_json(t, preview, None);
    m.insert("risk".into(), json!(kind.name()));
    m
}

/// Runs `fit --commonroad`: the JSON object to write.
pub fn fit(r: &FitRequest<'_>) -> Result<Value> {
    let scn = r.scenario;
    let first_preview = match &r.preview {
        Search::Fixed(p) => *p,
        Search::Grid(g) => g[0],
        Search::Continuous { lo, .. } => *lo,
    };
    let traffic = traffic_of(scn)?;
    let see = (r.setup.kind == RiskKind::Path).then_some(&traffic);
    let road_users = if see.is_some() {
        scn.obstacles.len().saturating_sub(1)
    } else {
        0
    };
    match r.vehicle {
        Some(id) => {
            let v = match vehicle_data(scn, id, &r.setup, first_preview)? {
                Ok(v) => v,
                Err(reason) => bail!(
                    "{}: vehicle {id} cannot be fitted: {reason}",
                    r.file.display()
                ),
            };
            let t = fit_vehicles(&[&v], see, r.time_gap.as_ref(), &r.opts)?;
            let mut m = fit_object(&t, r);
            let mut src = vehicle_source(&v);
            src[if scn.version == "NGSIM" {
                "ngsim"
            } else {
                "commonroad"
            }] = json!(r.file);
            src["road_users"] = json!(road_users);
            m.insert("source".into(), src);
            m.insert("controls_derived".into(), json!(true));
            if r.setup.kind == RiskKind::Path {
                m.insert("fit_users".into(), json!(users_name(r.setup.users)));
                m.insert("speed_horizon".into(), json!(r.setup.speed_horizon));
            }
            Ok(Value::Object(m))
        }
        None => {
            let all = all_vehicles(scn, &r.setup, first_preview)?;
            let ok: Vec<&VehicleData> = all.iter().filter_map(|(_, v)| v.as_ref().ok()).collect();
            if ok.is_empty() {
                bail!(
                    "{}: no vehicle has the 3 states a fit needs",
                    r.file.display()
                );
            }
            let pooled = fit_vehicles(&ok, see, r.time_gap.as_ref(), &r.opts)?;
            // Each vehicle's own fit (in parallel over vehicles, each fit on one thread).
            let one = TrialOptions {
                fit: riskfield_fit::FitOptions {
                    parallel: false,
                    ..r.opts.fit.clone()
                },
                ..r.opts.clone()
            };
            let own: Vec<Value> = all
                .par_iter()
                .map(|(id, v)| {
                    let mut m = Map::new();
                    m.insert("vehicle".into(), json!(id));
                    match v {
                        Err(reason) => {
                            m.insert("error".into(), json!(reason));
                        }
                        Ok(v) if v.vehicle.rows.len() < r.min_states => {
                            m.insert("samples".into(), json!(v.samples()));
                            m.insert(
                                "error".into(),
                                json!(format!(
                                    "too short for its own fit: {} states, --min-states is {}",
                                    v.vehicle.rows.len(),
                                    r.min_states
                                )),
                            );
                        }
                        Ok(v) => match fit_vehicles(&[v], see, r.time_gap.as_ref(), &one) {
                            Ok(t) => {
                                m.extend(fit_object(&t, r));
                                m.insert("source".into(), vehicle_source(v));
                            }
                            Err(e) => {
                                m.insert("samples".into(), json!(v.samples()));
                                m.insert("error".into(), json!(format!("the fit failed: {e}")));
                            }
                        },
                    }
                    Value::Object(m)
                })
                .collect();
            for o in &own {
                if let Some(e) = o.get("error") {
                    eprintln!(
                        "vehicle {}: skipped: {}",
                        o["vehicle"].as_str().unwrap_or(""),
                        e.as_str().unwrap_or("")
                    );
                }
            }
            let mut m = fit_object(&pooled, r);
            m.insert(
                "source".into(),
                json!({
                    (if scn.version == "NGSIM" { "ngsim" } else { "commonroad" }): r.file,
                    "pooled_vehicles": ok.iter().map(|v| v.vehicle.id.clone()).collect::<Vec<_>>(),
                    "skipped_from_pool": all.iter().filter_map(|(id, v)| v.as_ref().err().map(|e| json!({"vehicle": id, "reason": e}))).collect::<Vec<_>>(),
                    "road_users": road_users,
                    "lane_changes": ok.iter().map(|v| v.vehicle.lane_changes()).sum::<usize>(),
                }),
            );
            m.insert("controls_derived".into(), json!(true));
            if r.setup.kind == RiskKind::Path {
                m.insert("fit_users".into(), json!(users_name(r.setup.users)));
                m.insert("speed_horizon".into(), json!(r.setup.speed_horizon));
            }
            m.insert("vehicles".into(), Value::Array(own));
            Ok(Value::Object(m))
        }
    }
}

/// Reads a scene: a CommonRoad file (`.xml`) or an NGSIM file (anything else).
pub fn read_scene(file: &Path, lane_width: Option<f64>, smooth: usize) -> Result<Scenario> {
    if file
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xml"))
    {
        read(file)
    } else {
        read_ngsim(file, lane_width, smooth)
    }
}

/// What `fit` over several scenes needs (`--commonroad` repeated, or `--fit-on` /
/// `--score-on`).
pub struct ScenesRequest<'a> {
    /// The scenes fitted: file and scenario.
    pub fit_on: &'a [(std::path::PathBuf, Scenario)],
    /// The scenes scored (held out of the fit).
    pub score_on: &'a [(std::path::PathBuf, Scenario)],
    /// Model settings.
    pub setup: Setup,
    /// Preview choice.
    pub preview: Search,
    /// Time-gap choice (path).
    pub time_gap: Option<Search>,
    /// Trial options.
    pub opts: TrialOptions,
    /// Fewest states for a vehicle's own fit.
    pub min_states: usize,
}

type Prepared = (
    Vec<(String, std::result::Result<VehicleData, String>)>,
    riskfield_model::Traffic,
);

fn prepare(scn: &Scenario, setup: &Setup, preview: f64) -> Result<Prepared> {
    Ok((all_vehicles(scn, setup, preview)?, traffic_of(scn)?))
}

fn first_preview(p: &Search) -> f64 {
    match p {
        Search::Fixed(p) => *p,
        Search::Grid(g) => g[0],
        Search::Continuous { lo, .. } => *lo,
    }
}

/// Runs `fit` over several scenes: one pooled fit over the `fit_on` scenes (each vehicle among
/// its own scene's road users), each vehicle's own fit, and the pooled fit's score on the
/// `score_on` scenes against their own pooled fit and the uniform policy.
pub fn fit_scenes_json(r: &ScenesRequest<'_>) -> Result<Value> {
    let p0 = first_preview(&r.preview);
    let path = r.setup.kind == RiskKind::Path;
    let fitted: Vec<Prepared> = r
        .fit_on
        .iter()
        .map(|(_, s)| prepare(s, &r.setup, p0))
        .collect::<Result<_>>()?;
    let ok: Vec<Vec<&VehicleData>> = fitted
        .iter()
        .map(|(all, _)| all.iter().filter_map(|(_, v)| v.as_ref().ok()).collect())
        .collect();
    let scenes: Vec<SceneData<'_>> = ok
        .iter()
        .zip(&fitted)
        .map(|(v, (_, t))| SceneData {
            vehicles: v,
            traffic: path.then_some(t),
        })
        .collect();
    if ok.iter().all(Vec::is_empty) {
        bail!(
            "no vehicle of the {} scene(s) has the 3 states a fit needs",
            r.fit_on.len()
        );
    }
    let pooled = fit_scenes(&scenes, r.time_gap.as_ref(), &r.opts)?;
    let one = TrialOptions {
        fit: riskfield_fit::FitOptions {
            parallel: false,
            ..r.opts.fit.clone()
        },
        ..r.opts.clone()
    };
    let jobs: Vec<(usize, &String, &std::result::Result<VehicleData, String>)> = fitted
        .iter()
        .enumerate()
        .flat_map(|(k, (all, _))| all.iter().map(move |(id, v)| (k, id, v)))
        .collect();
    let own: Vec<Value> = jobs
        .par_iter()
        .map(|&(k, id, v)| {
            let mut m = Map::new();
            m.insert("scene".into(), json!(r.fit_on[k].0));
            m.insert("vehicle".into(), json!(id));
            match v {
                Err(reason) => {
                    m.insert("error".into(), json!(reason));
                }
                Ok(v) if v.vehicle.rows.len() < r.min_states => {
                    m.insert("samples".into(), json!(v.samples()));
                    m.insert(
                        "error".into(),
                        json!(format!(
                            "too short for its own fit: {} states, --min-states is {}",
                            v.vehicle.rows.len(),
                            r.min_states
                        )),
                    );
                }
                Ok(v) => match fit_vehicles(
                    &[v],
                    path.then_some(&fitted[k].1),
                    r.time_gap.as_ref(),
                    &one,
                ) {
                    Ok(t) => {
                        m.extend(fit_object_of(&t, &r.preview, r.setup.kind));
                        m.insert("source".into(), vehicle_source(v));
                    }
                    Err(e) => {
                        m.insert("samples".into(), json!(v.samples()));
                        m.insert("error".into(), json!(format!("the fit failed: {e}")));
                    }
                },
            }
            Value::Object(m)
        })
        .collect();
    let mut m = fit_object_of(&pooled, &r.preview, r.setup.kind);
    let scene_json: Vec<Value> = r
        .fit_on
        .iter()
        .zip(&fitted)
        .zip(&ok)
        .map(|(((f, s), (all, _)), ok)| {
            json!({
                (if s.version == "NGSIM" { "ngsim" } else { "commonroad" }): f,
                "pooled_vehicles": ok.iter().map(|v| v.vehicle.id.clone()).collect::<Vec<_>>(),
                "skipped_from_pool": all.iter().filter_map(|(id, v)| v.as_ref().err().map(|e| json!({"vehicle": id, "reason": e}))).collect::<Vec<_>>(),
                "road_users": if path { s.obstacles.len().saturating_sub(1) } else { 0 },
                "lane_changes": ok.iter().map(|v| v.vehicle.lane_changes()).sum::<usize>(),
            })
        })
        .collect();
    m.insert("source".into(), json!({"fit_on": r.fit_on.iter().map(|(f, _)| f).collect::<Vec<_>>(), "scenes": scene_json}));
    m.insert("controls_derived".into(), json!(true));
    m.insert("state_smooth".into(), json!(r.setup.state_smooth));
    if path {
        m.insert("fit_users".into(), json!(users_name(r.setup.users)));
        m.insert("speed_horizon".into(), json!(r.setup.speed_horizon));
    }
    if !r.score_on.is_empty() {
        let quick = TrialOptions {
            fit: riskfield_fit::FitOptions {
                intervals: false,
                ..r.opts.fit.clone()
            },
            ..r.opts.clone()
        };
        let mut rows = Vec::new();
        let (mut n, mut ll, mut uni, mut own_ll) = (0usize, 0.0, 0.0, 0.0);
        for (f, s) in r.score_on {
            let (all, traffic) = prepare(s, &r.setup, p0)?;
            let vs: Vec<&VehicleData> = all.iter().filter_map(|(_, v)| v.as_ref().ok()).collect();
            if vs.is_empty() {
                bail!("{}: no vehicle has the 3 states a score needs", f.display());
            }
            let scene = [SceneData {
                vehicles: &vs,
                traffic: path.then_some(&traffic),
            }];
            let sc = score_scenes(&scene, &pooled)?;
            let own = fit_scenes(&scene, r.time_gap.as_ref(), &quick)?;
            n += sc.samples;
            ll += sc.loglik;
            uni += sc.uniform;
            own_ll += own.estimate.loglik;
            rows.push(json!({
                "scene": f,
                "samples": sc.samples,
                "loglik": sc.loglik,
                "loglik_per_sample": sc.loglik / sc.samples as f64,
                "own_fit_loglik_per_sample": own.estimate.loglik / sc.samples as f64,
                "uniform_loglik_per_sample": sc.uniform / sc.samples as f64,
            }));
        }
        m.insert(
            "held_out".into(),
            json!({
                "scenes": rows,
                "samples": n,
                "loglik": ll,
                "loglik_per_sample": ll / n as f64,
                "own_fit_loglik_per_sample": own_ll / n as f64,
                "uniform_loglik_per_sample": uni / n as f64,
            }),
        );
    }
    m.insert("vehicles".into(), Value::Array(own));
    Ok(Value::Object(m))
}

/// Options of `evaluate --commonroad`.
pub struct EvalRequest<'a> {
    /// The file.
    pub file: &'a Path,
    /// Output folder.
    pub out: &'a Path,
    /// Evaluation options.
    pub opts: EvalOptions,
}

/// Runs `evaluate --commonroad`; returns the evaluation and the summary text.
pub fn run_evaluate(r: &EvalRequest<'_>) -> Result<(Evaluation, String)> {
    let scn = read(r.file)?;
    run_evaluate_of(r, &scn)
}

/// [`run_evaluate`] of a scenario already read (CommonRoad or NGSIM).
pub fn run_evaluate_of(r: &EvalRequest<'_>, scn: &Scenario) -> Result<(Evaluation, String)> {
    let ev = evaluate(scn, &r.opts)?;
    write_file(&r.out.join("errors.csv"), ev.errors_csv())?;
    let fig = typical(&ev);
    if !ev.predictions.is_empty() {
        fan_figure(
            scn,
            &ev,
            fig,
            &r.out
                .join(format!("fig/fan-{}", ev.predictions[fig].vehicle)),
        )?;
    }
    let fits: Vec<Value> = ev
        .fits
        .iter()
        .map(|(ids, t)| {
            let mut m = trial_json(t, &r.opts.preview, None);
            m.insert("fitted_on".into(), json!(ids));
            Value::Object(m)
        })
        .collect();
    write_file(
        &r.out.join("fits.json"),
        serde_json::to_string_pretty(
            &json!({"risk": r.opts.setup.kind.name(), "fits": fits, "skipped": ev.skipped}),
        )? + "\n",
    )?;
    let split = match r.opts.fit_on {
        FitOn::Half => "fitted on alternate vehicles (1st, 3rd, ...), the others predicted",
        FitOn::AllButOne => "each vehicle predicted by a fit on all the others",
    };
    let mut md = format!(
        "{} ({}), `{}` model, {split}; {} predicted, {} skipped; {} samples per vehicle from its first state, seed {}.\n\nError: distance from the median sampled point to the recorded position at the horizon; baseline: constant speed and turn rate.\n\n{}",
        scn.benchmark_id,
        r.file.display(),
        r.opts.setup.kind.name(),
        ev.predictions.len(),
        ev.skipped.len(),
        r.opts.n_samples,
        r.opts.seed,
        ev.summary_markdown()
    );
    if !ev.predictions.is_empty() {
        md += &format!("\nFigure: `fig/fan-{}.png` (the vehicle with the median model error at the longest horizon).\n", ev.predictions[fig].vehicle);
    }
    write_file(&r.out.join("summary.md"), &md)?;
    Ok((ev, md))
}

/// The grid of a real-data fit from the options (`None`: the real-data acceleration axis,
/// `riskfield_study::real::REAL_U1_GRID`, under either kind).
pub fn grid(kind: RiskKind, u1: Option<&str>, u2: &str) -> Result<ControlGrid> {
    let _ = kind;
    let u1 = u1.unwrap_or(riskfield_study::real::REAL_U1_GRID);
    Ok(ControlGrid::parse(u1, u2)?)
}

/// The state smoother's half window from `--state-smooth` (s, 0 = off).
/// The name of a [`riskfield_study::real::FitUsers`] in fit.json (`leader` or `all`).
pub fn users_name(u: riskfield_study::real::FitUsers) -> &'static str {
    match u {
        riskfield_study::real::FitUsers::Leader => "leader",
        riskfield_study::real::FitUsers::All => "all",
    }
}

pub fn state_smooth(s: f64) -> Result<f64> {
    if !(s.is_finite() && (0.0..=60.0).contains(&s)) {
        bail!("--state-smooth {s}: must be a half window from 0 (off) to 60 s");
    }
    Ok(s)
}
