//! Real human drivers: risk fields fitted to the recorded vehicles of CommonRoad scenarios
//! (NGSIM-derived), and their predictions tested against a baseline.
//!
//! A recorded vehicle ([`riskfield_scenario::real::HumanVehicle`]) becomes the data every
//! other fit consumes: its states as log rows, the controls derived from consecutive states
//! ([`riskfield_fit::driving::samples_from_rows`]), and one group of samples per lane segment,
//! each scored under the course of its own lane ([`riskfield_fit::driving::Group`]); every
//! other obstacle of the scenario is a road user for the `path` model. A vehicle's own fit
//! pools its lane segments; a population's fit pools every segment of every vehicle
//! ([`fit_vehicles`], one call of [`riskfield_fit::trial::fit_trial_pooled`]).
//!
//! ## Prediction ([`evaluate`])
//! The vehicles are split into a fitting set and a predicted set (`half`: alternate vehicles
//! in file order, the 1st, 3rd, ... fitted and the 2nd, 4th, ... predicted;
//! `all-but-one`: each vehicle predicted by a fit on all the others). From a predicted
//! vehicle's **first** state, `n_samples` trajectories are drawn (Algorithm 1, step = the
//! scenario's `dt`) with the pooled weights, on the course of the lane it starts in, among
//! the other vehicles replayed as recorded (they do not react). At horizon `h` the predicted
//! point is the median `x` and median `y` of the samples; its error is the distance to the
//! vehicle's **recorded position at `t0 + h`**. The baseline keeps the first state's speed
//! and the turn rate of the first recorded step (`(psi_1 - psi_0) / dt`: a look 0.1 s ahead
//! that only the baseline gets). A horizon beyond the end of a vehicle's track gives no row.

use std::sync::Arc;

use rayon::prelude::*;
use riskfield_fit::driving::{samples_from_rows, Group, RoadUsers, Sample};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial_pooled, TrialFit, TrialOptions};
use riskfield_fit::FitOptions;
use riskfield_model::{
    propagate, Control, ControlGrid, Course, Model, ObstacleTerm, PathRisk, RiskField, RiskKind,
    Sampler, Scene, State, Traffic, Weights, Workspace,
};
use riskfield_scenario::commonroad::Scenario;
use riskfield_scenario::real::{road_users, vehicle, HumanVehicle, TargetSpeed};

use crate::{mix_seed, Result, StudyError};

/// Weights that run to infinity are replaced by this value when sampling.
pub const WEIGHT_CAP: f64 = 1000.0;

/// The model settings of real-driver fits.
#[derive(Debug, Clone)]
pub struct Setup {
    /// `paper` or `path`.
    pub kind: RiskKind,
    /// Control grid.
    pub grid: ControlGrid,
    /// Target-speed rule.
    pub target: TargetSpeed,
    /// The `path` model's road-user time gap (s), the start of a search.
    pub time_gap: f64,
    /// Smoothing window (rows) for the derived controls (used only without state smoothing).
    pub window: usize,
    /// Half window (s) of the state smoother ([`riskfield_fit::smooth`]): positions smoothed by
    /// a local cubic, speed, heading and controls taken from it; 0 = off (controls from
    /// forward differences of the recorded states).
    pub state_smooth: f64,
    /// Which road users the `path` model's fit sees ([`FitUsers`]).
    pub users: FitUsers,
    /// The `path` speed term's horizon ([`PathRisk::speed_horizon`]): `Some(H)` pulls
    /// towards the speed the leader lets the car reach, `None` towards the course's target.
    pub speed_horizon: Option<f64>,
}

/// Which road users a real-data `path` fit sees (rollouts and predictions always see every
/// one).
///
/// Recorded drivers pass the vehicles in the next lane without reacting, while the road-user
/// term, extrapolating the recorded heading over the preview, often puts the observed control
/// in contact with one alongside: on USA_US101-4 and DEU_A9-3, every sample where the observed
/// control's road-user risk exceeds the grid's least by more than 100 (82 of 1,477) comes from
/// a vehicle 2.7 to 4.2 m to the side, none from the leader. Those few samples drive the
/// pooled F to about 1e-4. [`FitUsers::Leader`] identifies F on car following: each sample
/// sees only its leader.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FitUsers {
    /// Each sample sees only its leader: the nearest road user ahead (its centre's station
    /// above the car's) whose centre lies within half a lane width of the sample's course
    /// centre line.
    #[default]
    Leader,
    /// Every road user of the scene.
    All,
}

impl std::str::FromStr for FitUsers {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "leader" => Ok(FitUsers::Leader),
            "all" => Ok(FitUsers::All),
            _ => Err(format!("unknown road users {s:?} (expected leader or all)")),
        }
    }
}

/// The acceleration axis of real-data fits (m/s^2): -4 to +3 in steps of 0.25.
pub const REAL_U1_GRID: &str = "-4:3:29";

/// The control grid of real-data fits: accelerations [`REAL_U1_GRID`], turn rates -0.5 to
/// 0.5 rad/s in 21 steps (the paper's). Smoothed, 99 % of the shipped scenes' controls lie
/// inside it.
pub fn real_grid() -> ControlGrid {
    ControlGrid::parse(REAL_U1_GRID, "-0.5:0.5:21").expect("valid grid")
}

impl Setup {
    /// The defaults of real-data fits of a model kind: the real-data grid ([`real_grid`], for
    /// both kinds; the models' own default grids are for simulated drivers), the target-speed
    /// rule, tau = 1 s, states smoothed over [`riskfield_fit::smooth::DEFAULT_HALF_WINDOW`].
    pub fn new(kind: RiskKind) -> Self {
        Setup {
            kind,
            grid: real_grid(),
            target: TargetSpeed::Rule,
            time_gap: 1.0,
            window: 1,
            state_smooth: riskfield_fit::smooth::DEFAULT_HALF_WINDOW,
            users: FitUsers::Leader,
            speed_horizon: None,
        }
    }

    /// The settings before smoothing and the real-data grid: the kind's default grid, no
    /// smoothing (what `Setup::new` gave before).
    pub fn unsmoothed(kind: RiskKind) -> Self {
        let grid = match kind {
            RiskKind::Paper => ControlGrid::paper_default(),
            RiskKind::Path => ControlGrid::path_default(),
        };
        Setup {
            kind,
            grid,
            target: TargetSpeed::Rule,
            time_gap: 1.0,
            window: 1,
            state_smooth: 0.0,
            users: FitUsers::All,
            speed_horizon: None,
        }
    }
}

/// One vehicle ready to fit.
#[derive(Debug, Clone)]
pub struct VehicleData {
    /// The vehicle.
    pub vehicle: HumanVehicle,
    /// Its samples per lane segment.
    pub by_segment: Vec<Vec<Sample>>,
    /// The field of each lane segment (at the setup's first preview).
    pub fields: Vec<RiskField>,
    /// Samples whose control lay outside the grid.
    pub clipped: usize,
    /// Under [`FitUsers::Leader`] (`path`): each sample's leader, the road users its groups
    /// see in place of the scene's.
    pub leaders: Option<Traffic>,
}

impl VehicleData {
    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.by_segment.iter().map(Vec::len).sum()
    }

    /// Its groups (segments with samples), among `traffic` when given.
    pub fn groups<'a>(&'a self, traffic: Option<&'a Traffic>) -> Vec<Group<'a>> {
        self.by_segment
            .iter()
            .zip(&self.fields)
            .filter(|(s, _)| !s.is_empty())
            .map(|(s, f)| Group {
                field: f.clone(),
                samples: s,
                users: traffic.map(|t| RoadUsers {
                    traffic: self.leaders.as_ref().unwrap_or(t),
                    skip: Some(self.vehicle.id.as_str()),
                }),
            })
            .collect()
    }
}

/// The field of a course under `setup` for a car of the given size at `preview`.
pub fn field_for(
    setup: &Setup,
    course: Arc<Course>,
    size: (f64, f64),
    preview: f64,
    time_gap: f64,
) -> Result<RiskField> {
    let risk = PathRisk {
        length: size.0,
        width: size.1,
        time_gap,
        speed_horizon: setup.speed_horizon,
        ..PathRisk::default()
    };
    Ok(RiskField::of_kind(
        setup.kind,
        course,
        setup.grid.clone(),
        preview,
        ObstacleTerm::Paper,
        risk,
    )?)
}

/// Vehicle `id` of `scn` as fitting data; `Err(reason)` when it cannot be fitted (fewer than 3
/// states: a control needs two consecutive states and a fit two samples).
pub fn vehicle_data(
    scn: &Scenario,
    id: &str,
    setup: &Setup,
    preview: f64,
) -> Result<std::result::Result<VehicleData, String>> {
    let v = vehicle(scn, id, setup.target).map_err(StudyError::Scenario)?;
    if v.rows.len() < 3 {
        return Ok(Err(format!("too short: {} state(s); a fit needs at least 3 (controls come from consecutive states)", v.rows.len())));
    }
    let name = format!("{} vehicle {id}", scn.path.display());
    let smoothed = riskfield_fit::smooth::smooth_with_controls(&v.rows, setup.state_smooth);
    let smp = samples_from_rows(&smoothed, &setup.grid, setup.window, &name)?;
    let mut by_segment = vec![Vec::new(); v.segments.len()];
    for (i, s) in smp.samples.iter().enumerate() {
        by_segment[v.segment_of(i)].push(*s);
    }
    let mut fields = Vec::with_capacity(v.segments.len());
    for seg in &v.segments {
        let course = Arc::new(Course::new(seg.course.clone())?);
        fields.push(field_for(
            setup,
            course,
            (v.length, v.width),
            preview,
            setup.time_gap,
        )?);
    }
    let leaders = if setup.kind == RiskKind::Path && setup.users == FitUsers::Leader {
        let all = road_users(scn, Some(id)).map_err(StudyError::Scenario)?;
        Some(leader_tracks(&all, &by_segment, &fields)?)
    } else {
        None
    };
    Ok(Ok(VehicleData {
        vehicle: v,
        by_segment,
        fields,
        clipped: smp.clipped,
        leaders,
    }))
}

/// The leader of every sample ([`FitUsers::Leader`]) as tracks: one per run of consecutive
/// samples with the same leader, holding its bodies at exactly those samples' times.
fn leader_tracks(
    traffic: &Traffic,
    by_segment: &[Vec<Sample>],
    fields: &[RiskField],
) -> Result<Traffic> {
    let mut tracks: Vec<riskfield_model::Track> = Vec::new();
    // (road user's index in the scene's tracks, index of its open track in `tracks`).
    let mut open: Option<(usize, usize)> = None;
    for (samples, field) in by_segment.iter().zip(fields) {
        let course = field.course();
        let half = 0.5 * course.lane_width();
        for s in samples {
            let own = course.nearest(s.state.x, s.state.y).station;
            let mut best: Option<(f64, usize)> = None;
            for (k, tr) in traffic.tracks().iter().enumerate() {
                let Some(b) = tr.at(s.t) else { continue };
                let near = course.nearest(b.x, b.y);
                let ahead = near.station - own;
                if ahead > 0.0 && near.lateral.abs() < half && best.is_none_or(|(d, _)| ahead < d) {
                    best = Some((ahead, k));
                }
            }
            let Some((_, k)) = best else {
                open = None;
                continue;
            };
            let b = traffic.tracks()[k].at(s.t).expect("present");
            match open {
                Some((who, i)) if who == k && tracks[i].t.last().is_some_and(|&t| s.t > t) => {
                    tracks[i].t.push(s.t);
                    tracks[i].bodies.push(b);
                }
                _ => {
                    tracks.push(riskfield_model::Track {
                        id: format!("{}#{}", traffic.tracks()[k].id, tracks.len()),
                        t: vec![s.t],
                        bodies: vec![b],
                    });
                    open = Some((k, tracks.len() - 1));
                }
            }
        }
        open = None;
    }
    Ok(Traffic::from_tracks(tracks)?)
}

/// Every vehicle of `scn` as fitting data, or the reason it is skipped, in file order.
pub fn all_vehicles(
    scn: &Scenario,
    setup: &Setup,
    preview: f64,
) -> Result<Vec<(String, std::result::Result<VehicleData, String>)>> {
    let ids: Vec<String> = scn.vehicles().map(|o| o.id.clone()).collect();
    ids.into_iter()
        .map(|id| Ok((id.clone(), vehicle_data(scn, &id, setup, preview)?)))
        .collect()
}

/// The scenario's road users (every obstacle; each vehicle's own track is skipped by its
/// groups).
pub fn traffic_of(scn: &Scenario) -> Result<Traffic> {
    road_users(scn, None).map_err(StudyError::Scenario)
}

/// One pooled fit of `vehicles` (all their lane segments, one set of weights), among
/// `traffic` (seen by `path` only).
pub fn fit_vehicles(
    vehicles: &[&VehicleData],
    traffic: Option<&Traffic>,
    time_gap: Option<&Search>,
    opts: &TrialOptions,
) -> Result<TrialFit> {
    let groups: Vec<Group<'_>> = vehicles.iter().flat_map(|v| v.groups(traffic)).collect();
    if groups.is_empty() {
        return Err(StudyError::Invalid("no vehicle with samples to fit".into()));
    }
    Ok(fit_trial_pooled(&groups, time_gap, opts, &mut ())?)
}

/// The vehicles of one scene and its road users (seen by `path` only), for fits and scores
/// across scenes.
#[derive(Debug, Clone, Copy)]
pub struct SceneData<'a> {
    /// The scene's vehicles.
    pub vehicles: &'a [&'a VehicleData],
    /// Its road users.
    pub traffic: Option<&'a Traffic>,
}

fn scene_groups<'a>(scenes: &[SceneData<'a>]) -> Vec<Group<'a>> {
    scenes
        .iter()
        .flat_map(|s| s.vehicles.iter().flat_map(move |v| v.groups(s.traffic)))
        .collect()
}

/// One pooled fit across scenes: every lane segment of every vehicle of every scene, each
/// among its own scene's road users, one set of weights.
pub fn fit_scenes(
    scenes: &[SceneData<'_>],
    time_gap: Option<&Search>,
    opts: &TrialOptions,
) -> Result<TrialFit> {
    let groups = scene_groups(scenes);
    if groups.is_empty() {
        return Err(StudyError::Invalid("no vehicle with samples to fit".into()));
    }
    Ok(fit_trial_pooled(&groups, time_gap, opts, &mut ())?)
}

/// The score of a fit on scenes it was not fitted on.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    /// Samples scored.
    pub samples: usize,
    /// Log-likelihood of their observed controls under the fit (at its preview and time gap;
    /// weights it could not bound capped at [`WEIGHT_CAP`]).
    pub loglik: f64,
    /// Log-likelihood under the uniform policy (every grid control alike): the floor.
    pub uniform: f64,
}

/// Scores `fit` on `scenes`: the log-likelihood of their samples' observed controls.
pub fn score_scenes(scenes: &[SceneData<'_>], fit: &TrialFit) -> Result<Score> {
    let tau = fit.time_gap.as_ref().map(|t| t.value);
    let groups: Vec<Group<'_>> = scene_groups(scenes)
        .into_iter()
        .map(|g| {
            let f = g.field.with_preview(fit.preview)?;
            let f = match tau {
                Some(t) => f.with_time_gap(t)?,
                None => f,
            };
            Ok(Group { field: f, ..g })
        })
        .collect::<std::result::Result<_, riskfield_model::ModelError>>()?;
    if groups.is_empty() {
        return Err(StudyError::Invalid(
            "no vehicle with samples to score".into(),
        ));
    }
    let data = riskfield_fit::driving::build_dataset_groups(&groups, true)?;
    let w = usable(&fit.estimate.values_used());
    let loglik = riskfield_fit::problem::observed_log_probs(&data, &w)
        .iter()
        .sum();
    Ok(Score {
        samples: data.len(),
        loglik,
        uniform: -data.uniform_nll(),
    })
}

/// Weights to sample with: those a fit could not bound capped at [`WEIGHT_CAP`].
pub fn usable(values: &[f64]) -> Vec<f64> {
    values
        .iter()
        .map(|v| {
            if v.is_finite() {
                v.min(WEIGHT_CAP)
            } else {
                WEIGHT_CAP
            }
        })
        .collect()
}

/// How the vehicles are split for [`evaluate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitOn {
    /// Alternate vehicles: 1st, 3rd, ... fitted; 2nd, 4th, ... predicted.
    Half,
    /// Each vehicle predicted by a fit on all the others.
    AllButOne,
}

/// Options of [`evaluate`].
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Model settings.
    pub setup: Setup,
    /// Preview choice of the pooled fits.
    pub preview: Search,
    /// Time-gap choice (`path`).
    pub time_gap: Option<Search>,
    /// Horizons (s).
    pub horizons: Vec<f64>,
    /// Trajectories per prediction.
    pub n_samples: usize,
    /// Seed of the trajectories.
    pub seed: u64,
    /// The split.
    pub fit_on: FitOn,
}

/// One predicted vehicle.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// Vehicle id.
    pub vehicle: String,
    /// Per horizon: model error and baseline error (m), `None` beyond its track.
    pub errors: Vec<Option<(f64, f64)>>,
    /// Sampled trajectories (x, y) over the longest horizon.
    pub samples: Vec<Vec<[f64; 2]>>,
    /// Their median.
    pub median: Vec<[f64; 2]>,
    /// The baseline's path.
    pub baseline: Vec<[f64; 2]>,
    /// The recorded track over the longest horizon.
    pub truth: Vec<[f64; 2]>,
    /// The course of the lane it starts in.
    pub course: Vec<[f64; 2]>,
    /// Its recorded lane changes.
    pub lane_changes: usize,
}

/// The result of [`evaluate`].
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The pooled fits made (one for `half`, one per predicted vehicle for `all-but-one`),
    /// with the ids they were fitted on.
    pub fits: Vec<(Vec<String>, TrialFit)>,
    /// The predictions.
    pub predictions: Vec<Prediction>,
    /// Vehicles left out, with the reason.
    pub skipped: Vec<(String, String)>,
    /// The horizons.
    pub horizons: Vec<f64>,
}

impl Evaluation {
    /// `errors.csv`: `vehicle,horizon,model_error,baseline_error`.
    pub fn errors_csv(&self) -> String {
        let mut s = String::from("vehicle,horizon,model_error,baseline_error\n");
        for p in &self.predictions {
            for (h, e) in self.horizons.iter().zip(&p.errors) {
                if let Some((m, b)) = e {
                    s.push_str(&format!("{},{h},{m:.4},{b:.4}\n", p.vehicle));
                }
            }
        }
        s
    }

    /// Per horizon: (horizon, vehicles, median model error, median baseline error, vehicles
    /// where the model is closer).
    pub fn summary(&self) -> Vec<(f64, usize, f64, f64, usize)> {
        self.horizons
            .iter()
            .enumerate()
            .map(|(k, &h)| {
                let (mut m, mut b) = (Vec::new(), Vec::new());
                let mut better = 0;
                for p in &self.predictions {
                    if let Some((x, y)) = p.errors[k] {
                        m.push(x);
                        b.push(y);
                        better += usize::from(x < y);
                    }
                }
                (h, m.len(), median(&mut m), median(&mut b), better)
            })
            .collect()
    }

    /// The summary as a Markdown table.
    pub fn summary_markdown(&self) -> String {
        let mut s = String::from("| horizon (s) | vehicles | median model error (m) | median baseline error (m) | model closer |\n|--:|--:|--:|--:|--:|\n");
        for (h, n, m, b, better) in self.summary() {
            let f = |v: f64| {
                if v.is_finite() {
                    format!("{v:.2}")
                } else {
                    "-".into()
                }
            };
            s.push_str(&format!(
                "| {h} | {n} | {} | {} | {better} of {n} |\n",
                f(m),
                f(b)
            ));
        }
        s
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Predicts vehicle `v` from its first state with `fit`'s weights (see the module docs).
/// `opts` gives the model settings, the horizons and the number of trajectories; `seed` is
/// this prediction's own seed (mixed from `opts.seed` by the caller) and `dt` the scene's step.
pub fn predict(
    v: &VehicleData,
    traffic: &Traffic,
    opts: &EvalOptions,
    fit: &TrialFit,
    seed: u64,
    dt: f64,
) -> Result<Prediction> {
    let (setup, horizons, n) = (&opts.setup, &opts.horizons[..], opts.n_samples);
    let hv = &v.vehicle;
    let tau = fit.time_gap.as_ref().map_or(setup.time_gap, |t| t.value);
    let course = v.fields[0].course().clone();
    let field = field_for(
        setup,
        course.clone(),
        (hv.length, hv.width),
        fit.preview,
        tau,
    )?;
    let field = field.with_obstacle_diameter(fit.width)?;
    let model = Model::from_field(field, Weights::new(usable(&fit.estimate.values_used()))?)?;
    let start = hv.rows[0].state;
    let t0 = hv.rows[0].t;
    let h_max = horizons.iter().copied().fold(0.0, f64::max);
    let steps = (h_max / dt).round() as usize;
    let see = setup.kind == RiskKind::Path;
    let fans: Vec<Vec<State>> = (0..n)
        .into_par_iter()
        .map(|k| {
            let mut sampler = Sampler::new(mix_seed(seed, k as u64));
            let mut ws = Workspace::default();
            let mut scene = Scene::new();
            let controls = model.field().grid().controls();
            let mut s = start;
            let mut out = Vec::with_capacity(steps + 1);
            out.push(s);
            for i in 0..steps {
                if see {
                    traffic.scene_at(t0 + i as f64 * dt, Some(hv.id.as_str()), &mut scene);
                }
                let u = controls[sampler.sample(model.decide_in(&s, &scene, &mut ws))];
                s = propagate(&s, u, dt);
                out.push(s);
            }
            out
        })
        .collect();
    let med: Vec<[f64; 2]> = (0..=steps)
        .map(|i| {
            let mut xs: Vec<f64> = fans.iter().map(|f| f[i].x).collect();
            let mut ys: Vec<f64> = fans.iter().map(|f| f[i].y).collect();
            [median(&mut xs), median(&mut ys)]
        })
        .collect();
    let rate = if hv.rows.len() > 1 {
        (hv.rows[1].state.psi - hv.rows[0].state.psi) / (hv.rows[1].t - hv.rows[0].t)
    } else {
        0.0
    };
    let base = |h: f64| propagate(&start, Control::new(0.0, rate), h);
    let truth_at = |h: f64| {
        hv.rows
            .iter()
            .find(|r| (r.t - (t0 + h)).abs() < 1e-6 * dt.max(1.0))
            .map(|r| [r.state.x, r.state.y])
    };
    let errors = horizons
        .iter()
        .map(|&h| {
            truth_at(h).map(|p| {
                let m = med[((h / dt).round() as usize).min(steps)];
                let b = base(h);
                (
                    (m[0] - p[0]).hypot(m[1] - p[1]),
                    (b.x - p[0]).hypot(b.y - p[1]),
                )
            })
        })
        .collect();
    Ok(Prediction {
        vehicle: hv.id.clone(),
        errors,
        samples: fans
            .iter()
            .map(|f| f.iter().map(|s| [s.x, s.y]).collect())
            .collect(),
        median: med,
        baseline: (0..=steps)
            .map(|i| {
                let b = base(i as f64 * dt);
                [b.x, b.y]
            })
            .collect(),
        truth: hv
            .rows
            .iter()
            .filter(|r| r.t <= t0 + h_max + 1e-9)
            .map(|r| [r.state.x, r.state.y])
            .collect(),
        course: course.centerline().to_vec(),
        lane_changes: hv.lane_changes(),
    })
}

/// Fits on some vehicles of `scn` and predicts the others (see the module docs).
pub fn evaluate(scn: &Scenario, opts: &EvalOptions) -> Result<Evaluation> {
    if opts.n_samples == 0 {
        return Err(StudyError::Invalid(
            "the evaluation needs at least 1 sampled trajectory per vehicle".into(),
        ));
    }
    if opts.horizons.is_empty()
        || opts
            .horizons
            .iter()
            .any(|h| !(h.is_finite() && *h > 0.0 && *h <= 1e4))
    {
        return Err(StudyError::Invalid(format!(
            "horizons {:?}: each must be a positive number of seconds (at most 10,000)",
            opts.horizons
        )));
    }
    let first_preview = match &opts.preview {
        Search::Fixed(p) => *p,
        Search::Grid(g) => g[0],
        Search::Continuous { lo, .. } => *lo,
    };
    let traffic = traffic_of(scn)?;
    let see = (opts.setup.kind == RiskKind::Path).then_some(&traffic);
    let all = all_vehicles(scn, &opts.setup, first_preview)?;
    let mut skipped = Vec::new();
    let mut usable_v: Vec<&VehicleData> = Vec::new();
    for (id, r) in &all {
        match r {
            Ok(v) => usable_v.push(v),
            Err(reason) => skipped.push((id.clone(), reason.clone())),
        }
    }
    if usable_v.len() < 2 {
        return Err(StudyError::Invalid(format!("{}: {} vehicle(s) long enough to fit; fitting some and predicting others needs at least 2", scn.path.display(), usable_v.len())));
    }
    let topts = TrialOptions {
        preview: opts.preview.clone(),
        width: None,
        fit: FitOptions {
            intervals: false,
            ..FitOptions::default()
        },
    };
    let mut fits = Vec::new();
    let mut predictions = Vec::new();
    let ids = |vs: &[&VehicleData]| vs.iter().map(|v| v.vehicle.id.clone()).collect::<Vec<_>>();
    match opts.fit_on {
        FitOn::Half => {
            let train: Vec<&VehicleData> = usable_v.iter().step_by(2).copied().collect();
            let test: Vec<&VehicleData> = usable_v.iter().skip(1).step_by(2).copied().collect();
            let fit = fit_vehicles(&train, see, opts.time_gap.as_ref(), &topts)?;
            for (k, v) in test.iter().enumerate() {
                predictions.push(predict(
                    v,
                    &traffic,
                    opts,
                    &fit,
                    mix_seed(opts.seed, k as u64),
                    scn.dt,
                )?);
            }
            fits.push((ids(&train), fit));
        }
        FitOn::AllButOne => {
            for (k, v) in usable_v.iter().enumerate() {
                let train: Vec<&VehicleData> = usable_v
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != k)
                    .map(|(_, v)| *v)
                    .collect();
                let fit = fit_vehicles(&train, see, opts.time_gap.as_ref(), &topts)?;
                predictions.push(predict(
                    v,
                    &traffic,
                    opts,
                    &fit,
                    mix_seed(opts.seed, k as u64),
                    scn.dt,
                )?);
                fits.push((ids(&train), fit));
            }
        }
    }
    Ok(Evaluation {
        fits,
        predictions,
        skipped,
        horizons: opts.horizons.clone(),
    })
}

/// The lanelets' bounds, for drawing.
pub fn lanelet_edges(scn: &Scenario) -> Vec<Vec<[f64; 2]>> {
    scn.lanelets
        .iter()
        .flat_map(|l| [l.left.clone(), l.right.clone()])
        .collect()
}

/// Draws prediction `k` of `ev` on the lanelets of `scn` (PNG and SVG beside `stem`).
pub fn fan_figure(scn: &Scenario, ev: &Evaluation, k: usize, stem: &std::path::Path) -> Result<()> {
    let p = &ev.predictions[k];
    let h = ev.horizons.iter().copied().fold(0.0, f64::max);
    let plot = riskfield_plot::FanPlot {
        title: format!(
            "{} vehicle {}: {} samples from its first state, {h} s",
            scn.benchmark_id,
            p.vehicle,
            p.samples.len()
        ),
        centerline: p.course.clone(),
        lane_edges: lanelet_edges(scn),
        obstacles: Vec::new(),
        obstacle_diameter: 0.3,
        samples: p.samples.clone(),
        median: p.median.clone(),
        truth: p.truth.clone(),
        baseline: p.baseline.clone(),
        equal_axes: true,
    };
    if let Some(d) = stem.parent() {
        std::fs::create_dir_all(d).map_err(|e| StudyError::io(d, e))?;
    }
    for ext in ["png", "svg"] {
        riskfield_plot::fan_plot(&plot, &stem.with_extension(ext), (1100, 800))
            .map_err(|e| StudyError::Invalid(e.to_string()))?;
    }
    Ok(())
}

/// The prediction to draw: the one whose model error at the longest horizon is the median
/// of those with one (a typical vehicle, not the best), else the first.
pub fn typical(ev: &Evaluation) -> usize {
    let k = ev.horizons.len() - 1;
    let mut with: Vec<(f64, usize)> = ev
        .predictions
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.errors[k].map(|e| (e.0, i)))
        .collect();
    with.sort_by(|a, b| a.0.total_cmp(&b.0));
    with.get(with.len() / 2).map_or(0, |x| x.1)
}

/// The study's "real drivers" section.
#[derive(Debug, Clone)]
pub struct Section {
    /// Its Markdown (tables and text; the figures are listed in `figures`).
    pub markdown: String,
    /// Figures written (relative to the output folder) with captions.
    pub figures: Vec<(String, String)>,
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

/// The study's "real drivers" section on the CommonRoad `files` (fits of every vehicle under
/// both models, the pooled weights, prediction errors against the baseline at 1, 2, 4 s with
/// the half split, one fan figure); figures go under `out/fig`.
pub fn study_section(
    files: &[std::path::PathBuf],
    seed: u64,
    out: &std::path::Path,
) -> Result<Section> {
    use riskfield_fit::report::ParamsTable;
    let kinds = [RiskKind::Paper, RiskKind::Path];
    let horizons = vec![1.0, 2.0, 4.0];
    let mut weights_md = String::new();
    let mut pooled_md = String::from("| scenario | model | vehicles | samples | preview (s) | A | B | C | D | E | F |\n|:--|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n");
    let mut err_md = String::from("| scenario | model | horizon (s) | vehicles | median model error (m) | median baseline error (m) | model closer |\n|:--|:--|--:|--:|--:|--:|--:|\n");
    let mut figures = Vec::new();
    let mut worse = Vec::new();
    let mut states = 0;
    let mut changes = 0;
    let scns: Vec<Scenario> = files
        .iter()
        .map(|f| riskfield_scenario::commonroad::read(f))
        .collect::<std::result::Result<_, _>>()?;
    for kind in kinds {
        let names: &[&str] = kind.weight_names();
        let mut own: Vec<Vec<Option<f64>>> = Vec::new();
        for scn in &scns {
            let setup = Setup::new(kind);
            let traffic = traffic_of(scn)?;
            let see = (kind == RiskKind::Path).then_some(&traffic);
            let all = all_vehicles(scn, &setup, 0.6)?;
            let ok: Vec<&VehicleData> = all.iter().filter_map(|(_, v)| v.as_ref().ok()).collect();
            if kind == RiskKind::Paper {
                states += scn.vehicle_states();
                changes += ok.iter().map(|v| v.vehicle.lane_changes()).sum::<usize>();
            }
            let topts = TrialOptions {
                preview: Search::paper_previews(),
                width: None,
                fit: FitOptions {
                    intervals: false,
                    ..FitOptions::default()
                },
            };
            let pooled = fit_vehicles(&ok, see, None, &topts)?;
            let w: Vec<String> = (0..6)
                .map(|k| {
                    if k < names.len() {
                        fmt(pooled.estimate.weights[k].value)
                    } else {
                        "".into()
                    }
                })
                .collect();
            pooled_md.push_str(&format!(
                "| {} | `{}` | {} | {} | {} | {} |\n",
                scn.benchmark_id,
                kind.name(),
                ok.len(),
                pooled.estimate.samples,
                pooled.preview,
                w.join(" | ")
            ));
            let one = TrialOptions {
                fit: FitOptions {
                    parallel: false,
                    ..topts.fit.clone()
                },
                ..topts.clone()
            };
            let fits: Vec<Option<Vec<Option<f64>>>> = ok
                .par_iter()
                .filter(|v| v.vehicle.rows.len() >= 10)
                .map(|v| {
                    fit_vehicles(&[v], see, None, &one).ok().map(|t| {
                        t.estimate
                            .weights
                            .iter()
                            .map(|w| w.value.filter(|x| x.is_finite()))
                            .collect()
                    })
                })
                .collect();
            own.extend(fits.into_iter().flatten());
            let eopts = EvalOptions {
                setup,
                preview: Search::paper_previews(),
                time_gap: None,
                horizons: horizons.clone(),
                n_samples: 100,
                seed,
                fit_on: FitOn::Half,
            };
            let ev = evaluate(scn, &eopts)?;
            for (h, n, m, b, better) in ev.summary() {
                if n == 0 {
                    err_md.push_str(&format!(
                        "| {} | `{}` | {h} | 0 | - | - | (no track this long) |\n",
                        scn.benchmark_id,
                        kind.name()
                    ));
                    continue;
                }
                err_md.push_str(&format!(
                    "| {} | `{}` | {h} | {n} | {m:.2} | {b:.2} | {better} of {n} |\n",
                    scn.benchmark_id,
                    kind.name()
                ));
                if m > b {
                    worse.push(format!(
                        "{} `{}` at {h} s ({m:.2} m against {b:.2} m)",
                        scn.benchmark_id,
                        kind.name()
                    ));
                }
            }
            if kind == RiskKind::Path
                && scn.benchmark_id.starts_with("USA_US101-4")
                && !ev.predictions.is_empty()
            {
                let k = typical(&ev);
                let rel = format!("fig/real-fan-{}", ev.predictions[k].vehicle);
                fan_figure(scn, &ev, k, &out.join(&rel))?;
                figures.push((format!("{rel}.png"), format!("{} vehicle {}: 100 trajectories sampled from its first state with the `path` weights pooled over the other half of the vehicles, among the other vehicles replayed as recorded (blue), their median (black), the baseline (orange) and the recorded track (red crosses), 4 s, on the lanelets", scn.benchmark_id, ev.predictions[k].vehicle)));
            }
        }
        let t = ParamsTable::new(names, &own, &[0.05, 0.5, 0.95]);
        weights_md.push_str(&format!("`{}` model, {} vehicles fitted on their own (at least 10 states, best preview of 0.6..1.2 s):\n\n{}\n", kind.name(), t.fits, t.to_markdown()));
    }
    let mut md = format!(
        "Real human drivers: the {} recorded vehicles ({states} states at 0.1 s, initial states included) of {} CommonRoad scenarios (`data/commonroad/`: US-101 freeway and Lankershim Blvd urban scenes derived from NGSIM, and the A9 motorway scene, whose uncertainty sets are read at their centres; BSD-3). Each vehicle's course is the centre line of the lanelets it drives, chained through successors; its track is segmented at lane changes ({changes} in all), each segment scored against its own lane. Target speed: the lanelet's speed limit (Lankershim), else the vehicle's first speed (US-101). Every other vehicle is a road user of the `path` model. Controls are derived from states smoothed by a local cubic over a {half} s half window (`riskfield_fit::smooth`), on the real-data grid (accelerations `{REAL_U1_GRID}` m/s² as from:to:count, turn rates -0.5..0.5 rad/s). `riskfield fit --commonroad FILE --all` and `riskfield evaluate --commonroad FILE` run each piece on its own.\n\n",
        scns.iter().map(|s| s.vehicles().count()).sum::<usize>(),
        scns.len(),
        half = riskfield_fit::smooth::DEFAULT_HALF_WINDOW,
    );
    md.push_str("Weights of the vehicles' own fits (5th, 50th, 95th percentiles; a weight a fit does not identify is left out of its column):\n\n");
    md.push_str(&weights_md);
    md.push_str(
        "\nPooled fits (one set of weights per scenario and model; `-`: not identified):\n\n",
    );
    md.push_str(&pooled_md);
    md.push_str("\nPrediction from each vehicle's first state: weights pooled over alternate vehicles (1st, 3rd, ...), the others predicted with 100 samples among the recorded traffic. Error: distance from the median sampled point to the recorded position at the horizon; baseline: constant speed and constant turn rate (the first recorded step's).\n\n");
    md.push_str(&err_md);
    if worse.is_empty() {
        md.push_str("\nThe model's median error is below the baseline's everywhere here.\n");
    } else {
        md.push_str(&format!(
            "\n**Where the model does worse than the baseline** (median error): {}.\n",
            worse.join("; ")
        ));
    }
    Ok(Section {
        markdown: md,
        figures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use riskfield_model::{Body, CourseFile, Track};

    /// Under `FitUsers::Leader` a sample sees its leader only: not the vehicle alongside in the
    /// next lane, not the one behind, and a new leader (one cutting in) from the sample it is
    /// nearest on.
    #[test]
    fn leader_tracks_keep_the_nearest_vehicle_ahead_in_the_lane() {
        // A straight 3.5 m lane along x; the car at x = 10 t, 10 m/s.
        let mut cf = CourseFile::new(vec![[0.0, 0.0], [500.0, 0.0]], Vec::new());
        cf.lane_width = 3.5;
        let course = Arc::new(Course::new(cf).unwrap());
        let setup = Setup::new(RiskKind::Path);
        let field = field_for(&setup, course, (4.5, 1.8), 1.0, 1.0).unwrap();
        let times: Vec<f64> = (0..6).map(|k| k as f64 * 0.1).collect();
        let samples: Vec<Sample> = times
            .iter()
            .map(|&t| Sample {
                t,
                state: State::new(10.0 * t, 0.3, 10.0, 0.0),
                control: 0,
            })
            .collect();
        let track = |id: &str, x0: f64, y: f64, v: f64| Track {
            id: id.into(),
            t: times.clone(),
            bodies: times
                .iter()
                .map(|&t| Body::new(x0 + v * t, y, 0.0, v, 4.5, 1.8))
                .collect(),
        };
        // The leader 30 m ahead; alongside in the next lane; behind; a far one in the lane; a
        // car cutting in 12 m ahead from t = 0.3 (lateral 1.5 m, inside half a lane).
        let mut cut = track("cut", 12.0, 3.5, 10.0);
        for (k, b) in cut.bodies.iter_mut().enumerate() {
            if k >= 3 {
                b.y = 1.5;
            }
        }
        let traffic = Traffic::from_tracks(vec![
            track("lead", 30.0, 0.0, 9.0),
            track("side", 1.0, 3.5, 10.0),
            track("behind", -15.0, 0.0, 11.0),
            track("far", 80.0, -0.5, 10.0),
            cut,
        ])
        .unwrap();
        let got = leader_tracks(&traffic, &[samples], &[field]).unwrap();
        let ids: Vec<(&str, usize)> = got
            .tracks()
            .iter()
            .map(|t| (t.id.as_str(), t.t.len()))
            .collect();
        assert_eq!(ids, [("lead#0", 3), ("cut#1", 3)]);
        let lead = &got.tracks()[0];
        assert_eq!(lead.t, times[..3]);
        assert_eq!(lead.bodies[2], traffic.tracks()[0].bodies[2]);
        let mut scene = Scene::new();
        got.scene_at(0.4, None, &mut scene);
        assert_eq!(scene.users().len(), 1);
        assert_eq!(scene.users()[0].x, 12.0 + 4.0);
    }
}
