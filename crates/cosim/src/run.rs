//! The co-simulation loop: risk-field egos (or SUMO's built-in drivers) on one SUMO run.
//!
//! A run is specified by one value, [`RunSpec`] (SUMO's command line, the egos' setup, the
//! centre line they follow, the lanes they are measured on, the control grid). Each step of
//! [`run_riskfield`], after SUMO's, has five stages, each a method of the loop's state:
//! **perceive** (every ego's state read in bulk from SUMO's subscriptions, the traffic around
//! it, its place among the lanes), **measure** (metrics from the exact model state, and how
//! far SUMO put the car from it), **choose lane** (the tactical stage, `Tactics`: a `path`
//! ego on a road of several lanes picks its target lane, [`riskfield_model::lanes`]),
//! **decide** (in parallel with rayon: features, policy, one seeded draw, exact propagation
//! by one step, on the target lane's field) and **place** (`moveToXY(keepRoute=2)` +
//! `setSpeed`).

use crate::convert::{
    angle_to_heading, centre_to_front, front_to_centre, heading_difference, heading_to_angle,
};
use crate::metrics::{
    classify_impact, ContactInfo, DriverMetrics, MetricsTracker, Neighbour, Other, TRAFFIC_RADIUS,
};
use crate::perception::{Perception, PerceptionMode, Visibility};
use crate::road::RoadProfile;
use crate::setup::{mix_seed, DriverSpec, EgoSetup, SumoSetup};
use crate::sim::{CollisionEvent, Placement, Reported, TrafficSim, VehicleSpec};
use crate::statistic::{read_statistics, SumoStatistics};
use crate::CosimError;
use rayon::prelude::*;
use riskfield_model::{
    propagate, Body, Control, ControlGrid, Course, CourseFile, LaneCar, LaneChoice, LaneOption,
    LanePlace, LaneState, Reaction, Reflex, RiskField, RiskKind, Road, Sampler, Scene, State,
    Weights, Workspace,
};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where the time of a run went.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunTiming {
    /// Simulation steps.
    pub steps: u64,
    /// Vehicle-steps of the watched vehicles (an ego present in a step counts once).
    pub vehicle_steps: u64,
    /// Seconds inside SUMO's `simulationStep`.
    pub sumo_secs: f64,
    /// Seconds in the bridge: bulk reads, collisions, placements (including `sumo_in_bridge_secs`).
    pub bridge_secs: f64,
    /// Of `bridge_secs`, seconds inside libsumo calls (moveToXY map matching, subscriptions).
    pub sumo_in_bridge_secs: f64,
    /// Of `sumo_in_bridge_secs`, seconds inside the placements (SUMO's `moveToXY` and
    /// `setSpeed`); the rest is reading the subscriptions.
    #[serde(default)]
    pub sumo_in_place_secs: f64,
    /// Seconds deciding (features, policy, sampling, propagation), wall clock.
    pub decision_secs: f64,
    /// Seconds measuring (metrics of every ego, frame conversions, placement checks).
    #[serde(default)]
    pub metrics_secs: f64,
    /// Seconds from start to close (including SUMO's start-up).
    pub total_secs: f64,
}

/// The outcome of one run: metrics per driver in input order, SUMO's statistics, timing.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Metrics per driver / vehicle, in input order.
    pub metrics: Vec<DriverMetrics>,
    /// SUMO's statistic output, if it was written.
    pub statistics: Option<SumoStatistics>,
    /// Timing.
    pub timing: RunTiming,
}

/// What one run drives: SUMO's command line, the egos' setup, the centre line the drivers
/// follow, the line and lanes they are measured against, and the control grid. Build it with
/// [`RunSpec::new`] and the `with_*` methods; [`run_riskfield`] and [`run_builtin`] take it.
#[derive(Debug, Clone)]
pub struct RunSpec<'a> {
    /// SUMO's command line.
    pub sumo: &'a SumoSetup,
    /// How the egos depart and drive.
    pub ego: &'a EgoSetup,
    /// The centre line (and, under `paper`, the obstacles) of the drivers' risk field.
    pub drive: Arc<Course>,
    /// The lane the drivers are meant to keep: the metrics' course.
    pub measure: Arc<Course>,
    /// The road's lanes, each lane's centre line along the route (rightmost first; empty:
    /// `measure` alone). Lane departures are measured against the lane a car is on, so that
    /// a lane change is one and not a departure; `path` egos with lane choice choose among
    /// them.
    pub lanes: Vec<Arc<Course>>,
    /// The paved road per station beside `measure`'s centre line, where the lane count
    /// changes (road departures are judged against it); `None`: the egos' constant
    /// [`EgoSetup::road`].
    pub road: Option<Arc<RoadProfile>>,
    /// The drivers' control grid.
    pub grid: ControlGrid,
}

impl<'a> RunSpec<'a> {
    /// Egos of `ego` driving and measured on `course`, one lane, on their risk model's
    /// default grid ([`default_grid`]).
    pub fn new(sumo: &'a SumoSetup, ego: &'a EgoSetup, course: Arc<Course>) -> Self {
        Self {
            sumo,
            ego,
            drive: course.clone(),
            measure: course,
            lanes: Vec::new(),
            road: None,
            grid: default_grid(ego.model.risk),
        }
    }

    /// With the paved road per station of `road` beside the measured centre line.
    pub fn with_road(mut self, road: Option<Arc<RoadProfile>>) -> Self {
        self.road = road;
        self
    }

    /// Measured against `measure` while following the centre line given to [`RunSpec::new`].
    pub fn measured_on(mut self, measure: Arc<Course>) -> Self {
        self.measure = measure;
        self
    }

    /// On a road of these lanes.
    pub fn with_lanes(mut self, lanes: Vec<Arc<Course>>) -> Self {
        self.lanes = lanes;
        self
    }

    /// On this control grid.
    pub fn with_grid(mut self, grid: ControlGrid) -> Self {
        self.grid = grid;
        self
    }
}

/// One risk-field driver in the loop.
struct Ego {
    weights: Weights,
    sampler: Sampler,
    /// The exact model state (`None` before it departs).
    state: Option<State>,
    /// What SUMO reported of the car this step: centre, heading, whether on a lane, and
    /// whether this is its first step (`None`: absent).
    seen: Option<Sighting>,
    tracker: MetricsTracker,
    done: bool,
    /// What the ego perceives this step.
    scene: Scene,
    /// Its place among the road's lanes and its target lane (with lane choice).
    lanes: EgoLane,
    /// The driver's own speed factor (a population's column), else SUMO's for the vehicle.
    speed_factor: Option<f64>,
    /// The speed limit of the last normal lane SUMO put it on (m/s).
    limit: Option<f64>,
    /// Its desired speed this step (m/s, [`desired_speed`]).
    v_des: f64,
}

/// What the tactical stage ([`Tactics`]) keeps of one driver between steps: where its centre
/// is among the road's lanes, its target lane, the stream of its lane decisions and when its
/// target last changed. The co-simulation loop keeps one per ego; the Python package's
/// `riskfield.traci` one per attached vehicle.
#[derive(Debug, Clone)]
pub struct EgoLane {
    /// Where its centre is among the road's lanes this step.
    pub place: LanePlace,
    /// Its target lane (`None` before its first step).
    pub lane: Option<LaneState>,
    /// The stream of its lane decisions (apart from its controls' stream, so that a road
    /// without lane decisions draws the same controls).
    sampler: Sampler,
    /// When its target lane last changed (s).
    pub changed_at: Option<f64>,
}

impl EgoLane {
    /// The lane state of a driver whose controls are drawn with `seed` (its lane decisions
    /// draw from a stream of their own, mixed from the same seed).
    pub fn new(seed: u64) -> Self {
        Self {
            place: LanePlace::default(),
            lane: None,
            sampler: Sampler::new(mix_seed(seed, LANE_STREAM)),
            changed_at: None,
        }
    }
}

/// The desired speed of an ego of `ego` that SUMO reports as `r` (its last normal lane's
/// limit `limit`, its driver's speed factor `factor`), given the course's target speed: a
/// fixed target speed when the setup has one (`--target-speed`); under `paper` the course's
/// (the paper's model); under `path` SUMO's convention, the lane's speed limit times the
/// speed factor (the driver's, else the one SUMO drew for the vehicle, else 1), capped by
/// the vType's `maxSpeed`, or the course's target where SUMO gives no limit.
fn desired_speed(
    ego: &EgoSetup,
    course_target: f64,
    r: &Reported,
    limit: Option<f64>,
    factor: Option<f64>,
) -> f64 {
    if ego.model.target_speed.is_none() && ego.model.risk != RiskKind::Path {
        return course_target;
    }
    sumo_desired_speed(ego.model.target_speed, course_target, r, limit, factor)
}

/// SUMO's convention for a vehicle that SUMO reports as `r`: `fixed` when given, else its
/// lane's speed limit (`r`'s, else the last normal lane's `limit`) times the speed factor
/// (`factor`, else SUMO's for the vehicle, else 1), capped by its vType's `maxSpeed`; the
/// course's target where SUMO gives no limit. Built-in drivers are measured against it too.
fn sumo_desired_speed(
    fixed: Option<f64>,
    course_target: f64,
    r: &Reported,
    limit: Option<f64>,
    factor: Option<f64>,
) -> f64 {
    if let Some(v) = fixed {
        return v;
    }
    let Some(limit) = r.lane_speed_limit.or(limit) else {
        return course_target;
    };
    let v = limit * factor.or(r.speed_factor).unwrap_or(1.0);
    r.max_speed.map_or(v, |m| v.min(m))
}

/// The desired speed a lane decision weighs: the one set in the driver's `scene` this step
/// ([`Scene::set_desired_speed`]), else the target speed of its target lane's `field`.
fn desired_or(scene: &Scene, field: &RiskField) -> f64 {
    scene
        .desired_speed()
        .unwrap_or_else(|| field.course().target_speed())
}

/// An ego as SUMO reported it this step.
#[derive(Debug, Clone, Copy)]
struct Sighting {
    /// Centre and heading from SUMO's front-bumper position and angle.
    x: f64,
    y: f64,
    psi: f64,
    /// SUMO mapped the car onto a lane.
    on_road: bool,
    /// The first step the ego is in the network (its state was just taken from SUMO's).
    first: bool,
}

/// Seed offset of the lane decisions' stream of a driver (mixed with its seed).
const LANE_STREAM: u64 = 0x1a4e_c401;

/// The tactical stage of a step: the road's lanes, the lane choice and one risk field per
/// lane (the field whose centre line is that lane's). The loop's `Drive` holds one for all
/// its egos; the Python package one per driver ([`Tactics::for_road`]).
pub struct Tactics {
    road: Road,
    /// Whether the egos choose their lanes; if not, each keeps the lane it started on (the
    /// vehicles of the scenario's flows taken over with `--ego-share` and lane choice off).
    choosing: bool,
    choice: LaneChoice,
    fields: Vec<RiskField>,
    options: Vec<LaneOption>,
}

impl Tactics {
    /// Lane choice for the egos of `spec`, when they have one and the road has several lanes
    /// (only `path` egos choose lanes: the paper's field has no road users to weigh). Egos
    /// taken over from the scenario's flows without lane choice get the lanes too, each
    /// keeping the lane SUMO inserted it on (the drive course's obstacles go into every
    /// lane's field).
    fn new(spec: &RunSpec<'_>) -> Result<Option<Self>, CosimError> {
        Self::for_road(spec.ego, &spec.drive, &spec.lanes, &spec.grid)
    }

    /// [`Tactics`] for egos of `ego` that follow `drive` on a road of `lanes` (each lane's
    /// centre line along the route, rightmost first) with control grid `grid`: `None` when
    /// they choose no lanes (lane choice off, the `paper` model, or fewer than two lanes) and
    /// are not taken over from the scenario's flows.
    pub fn for_road(
        ego: &EgoSetup,
        drive: &Course,
        lanes: &[Arc<Course>],
        grid: &ControlGrid,
    ) -> Result<Option<Self>, CosimError> {
        let choosing = ego.model.lane_choice.is_some() && ego.model.risk == RiskKind::Path;
        if lanes.len() < 2 || (!choosing && ego.depart.taken_over.is_empty()) {
            return Ok(None);
        }
        let choice = ego.model.lane_choice.unwrap_or_default();
        let obstacles = drive.to_file().obstacles;
        let lanes: Vec<Arc<Course>> = if obstacles.is_empty() {
            lanes.to_vec()
        } else {
            lanes
                .iter()
                .map(|l| {
                    Course::new(CourseFile {
                        obstacles: obstacles.clone(),
                        ..l.to_file()
                    })
                    .map(Arc::new)
                    .map_err(|e| CosimError::Invalid(format!("lane field: {e}")))
                })
                .collect::<Result<_, _>>()?
        };
        let lanes = &lanes[..];
        choice
            .validate()
            .map_err(|e| CosimError::Invalid(format!("lane choice: {e}")))?;
        let road = Road::new(lanes.to_vec())
            .map_err(|e| CosimError::Invalid(format!("lane choice: {e}")))?;
        // Each lane's field knows the road's edges from its own centre line: the departure
        // lane's centre (where the road's extents are given) lies `-n` m left of lane k's, `n`
        // its offset from lane k.
        let depart = &lanes[(ego.depart.lane as usize).min(lanes.len() - 1)];
        let ([x, y], _) = depart.point_at(depart.length().min(10.0));
        let fields = lanes
            .iter()
            .map(|l| {
                let offset = -l.nearest(x, y).lateral;
                let field = lane_field(
                    ego,
                    l.clone(),
                    grid,
                    riskfield_model::PathRisk {
                        edges: ego.road_edges(offset),
                        ..ego.path_risk()
                    },
                )?;
                Ok::<_, CosimError>(field)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(Self {
            road,
            choosing,
            choice,
            fields,
            options: Vec::new(),
        }))
    }

    /// Perceive: where an ego at `s` is among the lanes; on its `first` step, its target is
    /// the lane it is on.
    pub fn locate(&self, s: &State, first: bool, e: &mut EgoLane) {
        self.road.locate(s.x, s.y, &mut e.place);
        if first {
            e.lane = Some(LaneState::new(e.place.lane()));
        }
    }

    /// Choose lane: for an ego of `length` at `state` among what it perceives, `scene`, at
    /// time `t`: a change under way turns back when it stopped being safe before the car's
    /// centre got into the new lane ([`Road::change_is_safe`]); a decision when one is due;
    /// and the centre-line term's reference for the decision ([`Scene::set_lane_offset`]:
    /// during a change, the lateral rate times the preview further across than the car,
    /// [`riskfield_model::LaneChange::reference`]).
    pub fn choose(
        &mut self,
        e: &mut EgoLane,
        state: Option<State>,
        scene: &mut Scene,
        t: f64,
        length: f64,
    ) {
        let (true, Some(s), Some(lane)) = (self.choosing, state, e.lane.as_mut()) else {
            return;
        };
        let car = |target: usize| LaneCar {
            state: s,
            length,
            target,
            v_des: desired_or(scene, &self.fields[target]),
        };
        let offset = |road: &Road, k: usize| road.lane(k).nearest(s.x, s.y).lateral;
        if let Some(c) = lane.change {
            if !c.back
                && !e.place.inside(lane.target)
                && !self
                    .road
                    .change_is_safe(&self.choice, &car(lane.target), lane.target, scene)
            {
                lane.change_to(c.from, t, offset(&self.road, c.from), true);
                e.changed_at = Some(t);
            }
        }
        if lane.due(&self.choice, t, &e.place) {
            self.road
                .options(&self.choice, &car(lane.target), scene, &mut self.options);
            let target = Road::choose(&self.choice, &self.options, e.sampler.uniform());
            if target != lane.target {
                e.changed_at = Some(t);
                lane.change_to(target, t, offset(&self.road, target), false);
            }
            lane.last = Some(t);
        }
        if lane.change.is_some() {
            let field = &self.fields[lane.target];
            let n = lane.reference(
                &self.choice,
                offset(&self.road, lane.target),
                field.preview(),
            );
            // Finite: the car's offset from a lane, moved towards its centre.
            let _ = scene.set_lane_offset(n);
        }
    }

    /// Marks what blocks the way of an ego of `length x width` at `state` in its `scene`
    /// ([`Road::blocker`]): a tire it cannot steer round inside its lane while no change is
    /// safe or while it pulls out slowly round it, which its field and reflex then brake for.
    /// Every step, after the lane decision.
    pub fn mark_blocker(
        &mut self,
        e: &EgoLane,
        state: Option<State>,
        scene: &mut Scene,
        (length, width): (f64, f64),
    ) {
        let (true, Some(s), Some(lane)) = (self.choosing, state, e.lane) else {
            return;
        };
        let car = LaneCar {
            state: s,
            length,
            target: lane.target,
            v_des: desired_or(scene, &self.fields[lane.target]),
        };
        if let Some(b) = self.road.blocker(
            &self.choice,
            &car,
            (e.place.lane(), width),
            scene,
            &mut self.options,
        ) {
            // The body was checked when the scene or the course took it.
            let _ = scene.push_blocker(b);
        }
    }

    /// Whether an ego keeps its lane at `t`: its centre is in its target lane, no change is
    /// under way and the target has not changed in the last 3 s (the SDLP leaves the rest
    /// out).
    fn keeping(e: &EgoLane, t: f64) -> bool {
        e.lane
            .is_none_or(|l| e.place.inside(l.target) && l.change.is_none())
            && e.changed_at.is_none_or(|c| t - c >= 3.0)
    }

    /// The field of the lane `e` aims at.
    pub fn field_of(&self, e: &EgoLane) -> Option<&RiskField> {
        e.lane.map(|l| &self.fields[l.target])
    }
}
/// Fewest egos for which the decisions are spread over rayon's threads: a decision takes
/// about 5 us, and handing a step's work to sleeping pool threads and waiting for them costs
/// tens of microseconds (`riskfield sumo bench`: 10 egos in parallel cost 17.6 us per
/// ego-step, against 5.9 us for one ego).
const PARALLEL_MIN_EGOS: usize = 32;

/// Fewest rayon threads for which the decisions run in parallel at all. With two, the pool's
/// threads, spinning after each step's decisions, take the cores that SUMO's step and the
/// bridge then need: on this project's 2-core machine 100 egos cost 9.4-9.5 us of decision
/// per ego-step in parallel against 4.5-5.0 us on the calling thread (`riskfield sumo bench
/// --egos 100`, side by side), and the bridge's own overhead doubled.
const PARALLEL_MIN_THREADS: usize = 3;

thread_local! {
    static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
}

/// `Model::decide` with a shared risk field: features, energies, policy.
fn decide<'w>(
    field: &RiskField,
    weights: &Weights,
    s: &State,
    scene: &Scene,
    ws: &'w mut Workspace,
) -> &'w riskfield_model::Policy {
    field.energies_in(
        s,
        scene,
        weights.as_slice(),
        &mut ws.scratch,
        &mut ws.energies,
    );
    ws.policy.set_from_energies(&ws.energies);
    &ws.policy
}

/// Decide, for one ego at `s` among `scene`: the control it drives, one draw of `sampler`
/// from the policy of `field` with `weights`, and, with the emergency-braking `reflex`, that
/// control braked harder when the reflex asks for more than the grid's strongest braking,
/// or a pull-out's control for a car held behind a body it can pass (the second value: what
/// the reflex did, if anything). The co-simulation loop's decision, exposed for the Python
/// package's attached drivers.
#[allow(clippy::too_many_arguments)]
pub fn ego_control(
    field: &RiskField,
    weights: &Weights,
    s: &State,
    scene: &Scene,
    sampler: &mut Sampler,
    reflex: Option<&Reflex>,
    car: (f64, f64),
    ws: &mut Workspace,
) -> (Control, Option<Reaction>) {
    let j = sampler.sample(decide(field, weights, s, scene, ws));
    let u = field.grid().controls()[j];
    let Some(r) = reflex else {
        return (u, None);
    };
    // The grid's strongest braking: the reflex takes over only beyond it.
    let comfort = -field.grid().u1_axis().min();
    match r.apply(u, field.course(), s, car, scene, comfort) {
        Some((c, what)) => (c, Some(what)),
        None => (u, None),
    }
}

fn timed<T>(acc: &mut Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let r = f();
    *acc += t.elapsed();
    r
}

/// Per-step hook for tests and tools: called after each step's observations with the time
/// and, per slot, the model state of the ego (None when absent) and what SUMO reported.
pub type StepHook<'a> = dyn FnMut(f64, &[Option<State>], &[Option<Reported>]) + 'a;

/// The control grid of a risk model: the paper's, or the `path` model's with braking to
/// -3 m/s^2 and acceleration to +3 ([`ControlGrid::path_default`]).
pub fn default_grid(kind: RiskKind) -> ControlGrid {
    match kind {
        RiskKind::Paper => ControlGrid::paper_default(),
        RiskKind::Path => ControlGrid::path_default(),
    }
}

/// How far the egos' risk field continues the centre line straight beyond the end of the
/// route (m): the preview at twice the target speed, and at least 100 m. An ego is done once
/// its front bumper reaches the end, so its previews reach at most about one preview's travel
/// past it (about 24 m at 20 m/s and 1.2 s).
pub fn run_out_length(ego: &EgoSetup, course: &Course) -> f64 {
    let preview = ego.model.preview;
    (2.0 * course.target_speed() * preview + preview * preview).clamp(100.0, 100_000.0)
}

/// The egos' shared risk field, on `drive` with a straight run-out beyond its end
/// ([`run_out_length`], [`Course::with_run_out`]): near the end of the route a preview point
/// past the centre line's last point would otherwise measure its distance to that point, and
/// the ego would brake and turn towards it in its last second. Before the end the field is the
/// same bit for bit. Under `path` the obstacles come from the live simulation (each with its
/// own size), so the course's exported ones are dropped.
pub fn ego_field(
    ego: &EgoSetup,
    drive: Arc<Course>,
    grid: &ControlGrid,
) -> Result<RiskField, CosimError> {
    lane_field(ego, drive, grid, ego.path_risk())
}

/// [`ego_field`] on any centre line, with the `path` model's shape `risk` (its road edges
/// relative to that line).
fn lane_field(
    ego: &EgoSetup,
    drive: Arc<Course>,
    grid: &ControlGrid,
    risk: riskfield_model::PathRisk,
) -> Result<RiskField, CosimError> {
    let invalid = |e: riskfield_model::ModelError| CosimError::Invalid(format!("risk field: {e}"));
    let drive = Arc::new(
        drive
            .with_run_out(run_out_length(ego, &drive))
            .map_err(invalid)?,
    );
    let (model, body) = (&ego.model, &ego.body);
    match model.risk {
        RiskKind::Paper => RiskField::new(
            drive,
            grid.clone(),
            model.preview,
            model.obstacle_term.term(body.length, body.width),
        )
        .map_err(invalid),
        RiskKind::Path => {
            let bare = Arc::new(
                Course::new(CourseFile {
                    obstacles: Vec::new(),
                    ..drive.to_file()
                })
                .map_err(invalid)?,
            );
            RiskField::path(bare, grid.clone(), model.preview, risk).map_err(invalid)
        }
    }
}

/// Declares the watched vehicles, and with [`PerceptionMode::Context`] first asks the
/// simulation to find the traffic near them itself.
fn watched_start(
    sim: &mut dyn TrafficSim,
    ego: &EgoSetup,
    ids: &[String],
) -> Result<(), CosimError> {
    if ego.perception.mode == PerceptionMode::Context {
        sim.perceive_near_watched(ego.perception.radius)?;
    }
    sim.watch(ids)?;
    Ok(())
}

/// The vehicles a loop drives or measures, and where each of them is: the perceive and
/// measure halves of a step, shared by the risk-field loop and the built-in one.
struct Watched<'a> {
    slot_of: HashMap<String, usize>,
    perception: Perception,
    ego: &'a EgoSetup,
}

impl<'a> Watched<'a> {
    fn new(ids: &[String], ego: &'a EgoSetup) -> Self {
        let slot_of = ids
            .iter()
            .enumerate()
            .map(|(i, s)| (s.clone(), i))
            .collect();
        let perception = Perception::new(ids.len());
        Self {
            slot_of,
            perception,
            ego,
        }
    }

    /// Perceive, part 1: the whole traffic of this step, read once.
    fn read_traffic(&mut self, sim: &mut dyn TrafficSim) -> Result<(), CosimError> {
        let slot_of = &self.slot_of;
        self.perception
            .update(sim, &|id| slot_of.get(id).copied())?;
        Ok(())
    }

    /// Perceive, part 2: what the vehicle in `slot` at `s` sees.
    fn scene_for(&self, slot: usize, s: &State, scene: &mut Scene) {
        let vis = if self.ego.perception.see_egos {
            Visibility::Everyone
        } else {
            Visibility::Traffic
        };
        self.perception
            .scene_for(slot, s.x, s.y, self.ego.perception.radius, vis, scene);
    }

    /// Measure: the SUMO vehicles near the vehicle in `slot` at `s` (overtakes, followers).
    fn traffic_for(&self, slot: usize, s: &State, out: &mut Vec<Neighbour>) {
        let r = TRAFFIC_RADIUS.min(self.ego.perception.radius);
        self.perception.traffic_near(slot, s.x, s.y, r, out);
    }

    /// Measure: SUMO's collisions of this step, by kind and impact, for every watched party:
    /// `(slot, other id, what SUMO and the geometry say of it)`.
    fn classify_collisions(
        &self,
        events: &[CollisionEvent],
        states: &[Option<State>],
    ) -> Vec<(usize, String, ContactInfo)> {
        let mut out = Vec::new();
        let (len, wid) = (self.ego.body.length, self.ego.body.width);
        for ev in events {
            let c = self.slot_of.get(ev.collider.as_str()).copied();
            let v = self.slot_of.get(ev.victim.as_str()).copied();
            let body = |slot: Option<usize>, id: &str| match slot
                .and_then(|k| states.get(k).copied().flatten())
            {
                Some(s) => Some(Body::new(s.x, s.y, s.psi, s.v, len, wid)),
                None => self.perception.body_of(id),
            };
            let (bc, bv) = (body(c, &ev.collider), body(v, &ev.victim));
            let impact = match (bc, bv) {
                (Some(a), Some(b)) => Some(classify_impact(&a, &b)),
                _ => None,
            };
            let kind_of = |slot: Option<usize>, id: &str| {
                if slot.is_some() {
                    Other::Ego
                } else if self.perception.is_stopped(id) {
                    Other::Obstacle
                } else {
                    Other::Vehicle
                }
            };
            if let Some(k) = c {
                let info = ContactInfo {
                    kind: kind_of(v, &ev.victim),
                    impact,
                    collider: true,
                    bodies: bc.zip(bv),
                };
                out.push((k, ev.victim.clone(), info));
            }
            if let Some(k) = v {
                let info = ContactInfo {
                    kind: kind_of(c, &ev.collider),
                    impact,
                    collider: false,
                    bodies: bv.zip(bc),
                };
                out.push((k, ev.collider.clone(), info));
            }
        }
        out
    }
}

/// Where a loop's time goes, by stage.
struct Clock {
    start: Instant,
    sumo: Duration,
    bridge: Duration,
    decide: Duration,
    metrics: Duration,
}

impl Clock {
    fn start() -> Self {
        Self {
            start: Instant::now(),
            sumo: Duration::ZERO,
            bridge: Duration::ZERO,
            decide: Duration::ZERO,
            metrics: Duration::ZERO,
        }
    }
}

/// The risk-field loop between two steps: the egos, their shared field and tactics, and the
/// watched vehicles. One step after SUMO's is [`Drive::perceive`], [`Drive::measure`],
/// [`Drive::choose_lanes`], [`Drive::decide`] and [`Drive::place`], in that order.
struct Drive<'s> {
    spec: &'s RunSpec<'s>,
    /// One risk field for all egos without lane choice (they differ only in their weights):
    /// its grid stays in cache.
    field: RiskField,
    tactics: Option<Tactics>,
    egos: Vec<Ego>,
    ids: Vec<String>,
    watched: Watched<'s>,
    /// The egos are vehicles of the scenario's flows, taken over as they depart.
    adopt: bool,
    clock: Clock,
    timing: RunTiming,
    reported: Vec<Option<Reported>>,
    events: Vec<CollisionEvent>,
    placements: Vec<Placement>,
    to_remove: Vec<usize>,
    /// Egos at the route's end this step, handed back to SUMO to arrive.
    to_hand_back: Vec<usize>,
    /// Egos handed back to SUMO (they drive their last metre and arrive).
    handed_back: Vec<bool>,
    /// The SUMO vehicles near an ego (overtakes, followers), a buffer.
    near: Vec<Neighbour>,
}

impl<'s> Drive<'s> {
    /// The drivers' egos, their field and tactics; every driver's weights are checked
    /// against the risk model before SUMO starts.
    fn new(spec: &'s RunSpec<'s>, drivers: &[DriverSpec]) -> Result<Self, CosimError> {
        let clock = Clock::start();
        let ego = spec.ego;
        // The field keeps the road's extents at departure (`EgoSetup::road`); the paved road
        // per station ([`RunSpec::road`]) judges road departures. With the per-station edges
        // in the field, egos on sumo-tools' highway drifted 0.6 m towards the acceleration
        // lane beside them (SDLP 0.26-0.36 against 0.10-0.16 m), and the Python package's
        // `attach`, which knows no profile, no longer drove as `riskfield sumo run` does.
        let field = ego_field(ego, spec.drive.clone(), &spec.grid)?;
        let tactics = Tactics::new(spec)?;
        if let Some(r) = &ego.model.reflex {
            r.validate()
                .map_err(|e| CosimError::Invalid(format!("emergency braking: {e}")))?;
        }
        let mut egos = Vec::with_capacity(drivers.len());
        for d in drivers {
            let weights = Weights::new(d.params.clone()).map_err(|e| CosimError::Driver {
                id: d.id.clone(),
                message: e.to_string(),
            })?;
            if weights.as_slice().len() != field.n_features() {
                return Err(CosimError::Driver {
                    id: d.id.clone(),
                    message: format!(
                        "{} weights for the {} risk model, which takes {} ({})",
                        d.params.len(),
                        ego.model.risk.name(),
                        field.n_features(),
                        ego.model.risk.weight_names().join(",")
                    ),
                });
            }
            egos.push(Ego {
                weights,
                sampler: Sampler::new(d.seed),
                state: None,
                seen: None,
                tracker: tracker(spec),
                done: false,
                scene: Scene::new(),
                lanes: EgoLane::new(d.seed),
                speed_factor: d.speed_factor,
                limit: None,
                v_des: spec.measure.target_speed(),
            });
        }
        let ids: Vec<String> = drivers.iter().map(|d| d.id.clone()).collect();
        let watched = Watched::new(&ids, ego);
        Ok(Self {
            spec,
            field,
            tactics,
            egos,
            watched,
            adopt: !ego.depart.taken_over.is_empty(),
            clock,
            timing: RunTiming::default(),
            reported: Vec::new(),
            events: Vec::new(),
            placements: Vec::with_capacity(ids.len()),
            to_remove: Vec::new(),
            to_hand_back: Vec::new(),
            handed_back: vec![false; ids.len()],
            near: Vec::new(),
            ids,
        })
    }

    /// Adds the egos to the simulation (unless SUMO inserts them from its flows), departing
    /// from the run's `begin`, and declares them watched.
    fn depart(&mut self, sim: &mut dyn TrafficSim, begin: f64) -> Result<(), CosimError> {
        let ego = self.spec.ego;
        let depart_speed = ego.depart.speed.unwrap_or(self.spec.measure.target_speed());
        for (i, id) in self.ids.iter().enumerate().filter(|_| !self.adopt) {
            let (route, depart) = ego.departure(i);
            sim.add_vehicle(&VehicleSpec {
                id: id.clone(),
                route: route.to_owned(),
                vtype: ego.depart.vtype.clone(),
                depart: begin + depart,
                depart_pos: ego.depart.pos,
                depart_speed,
                depart_lane: ego.depart.lane,
                external: true,
            })?;
        }
        watched_start(sim, ego, &self.ids)
    }

    /// Perceive: the egos as SUMO reports them, SUMO's collisions and the whole traffic, in
    /// bulk; an ego seen for the first time takes SUMO's state as its own; each ego's place
    /// among the lanes and its scene. Returns the simulation time.
    fn perceive(&mut self, sim: &mut dyn TrafficSim) -> Result<f64, CosimError> {
        let (reported, events, watched) = (&mut self.reported, &mut self.events, &mut self.watched);
        let t = timed(&mut self.clock.bridge, || -> Result<f64, CosimError> {
            sim.read_states(reported)?;
            sim.collisions(events)?;
            watched.read_traffic(sim)?;
            Ok(sim.time()?)
        })?;
        let t_obs = Instant::now();
        let (ego, length) = (self.spec.ego, self.spec.ego.body.length);
        let course_target = self.spec.measure.target_speed();
        for (slot, e) in self.egos.iter_mut().enumerate() {
            e.seen = None;
            if e.done {
                continue;
            }
            let Some(r) = self.reported.get(slot).copied().flatten() else {
                // Gone from the network without us removing it (SUMO arrived or teleported it).
                if e.state.is_some() {
                    e.done = true;
                }
                continue;
            };
            let psi = angle_to_heading(r.angle);
            let (x, y) = front_to_centre(r.x, r.y, psi, length);
            let first = e.state.is_none();
            if first {
                if self.adopt {
                    timed(&mut self.clock.bridge, || sim.take_over(slot))?;
                }
                e.state = Some(State::new(x, y, r.speed, psi));
            }
            e.seen = Some(Sighting {
                x,
                y,
                psi,
                on_road: r.on_road,
                first,
            });
            let s = e.state.expect("the state was just set");
            if let Some(tc) = &self.tactics {
                tc.locate(&s, first, &mut e.lanes);
            }
            self.watched.scene_for(slot, &s, &mut e.scene);
            // Desired speed: the limit of the lane SUMO put the car on (the last normal lane
            // while it is on a junction or off the road), read from SUMO's per-lane value.
            e.limit = r.lane_speed_limit.or(e.limit);
            e.v_des = desired_speed(ego, course_target, &r, e.limit, e.speed_factor);
            if ego.model.risk == RiskKind::Path {
                e.scene
                    .set_desired_speed(Some(e.v_des))
                    .map_err(|err| CosimError::Invalid(format!("ego {slot}: {err}")))?;
            }
        }
        self.clock.metrics += t_obs.elapsed();
        Ok(t)
    }

    /// Measure: metrics from the exact model state (and how far SUMO put the car from it),
    /// SUMO's collisions; egos at the route's end or out of time are done and listed for
    /// removal.
    fn measure(&mut self, t: f64, step: u64) {
        let t_obs = Instant::now();
        let (ego, course) = (self.spec.ego, &*self.spec.measure);
        let dt = self.spec.sumo.step_length;
        let course_len = course.length();
        self.to_remove.clear();
        self.to_hand_back.clear();
        for (slot, e) in self.egos.iter_mut().enumerate() {
            let (false, Some(seen), Some(s)) = (e.done, e.seen, e.state) else {
                continue;
            };
            if !seen.first {
                e.tracker.placement_error(
                    (seen.x - s.x).hypot(seen.y - s.y),
                    heading_difference(seen.psi, s.psi),
                );
            }
            self.timing.vehicle_steps += 1;
            if self.tactics.is_some() {
                e.tracker.set_keeping(Tactics::keeping(&e.lanes, t));
                e.tracker.set_lane(e.lanes.place.lane());
                e.tracker.set_target_lane(e.lanes.lane.map(|l| l.target));
            }
            e.tracker.set_target_speed(e.v_des);
            let station = e
                .tracker
                .observe(course, t, s.x, s.y, s.psi, s.v, seen.on_road);
            e.tracker.observe_leader(course, s.x, s.y, s.v, &e.scene);
            self.watched.traffic_for(slot, &s, &mut self.near);
            let me = Body::new(s.x, s.y, s.psi, s.v, ego.body.length, ego.body.width);
            e.tracker.observe_traffic(course, &me, &self.near);
            let dep = e.tracker.depart_time().unwrap_or(t);
            // The route's end: the ego is done at the last observation before its front
            // bumper reaches the finish line (`finish.margin` before the end) at its current
            // speed, and finished, one step later, if it is on the road. It is removed before
            // it gets there: SUMO maps no car whose front has passed its route's last lane
            // (lane id "", and an emergency stop in its statistics), the course has no centre
            // line beyond its end, and a finish line crossed between two observations could
            // otherwise be missed.
            if station + 0.5 * ego.body.length + s.v * dt >= course_len - ego.finish.margin {
                if e.tracker.on_road_now() {
                    e.tracker.finish_after_step();
                }
                e.done = true;
                // SUMO drives it the last metre of its route, where it arrives.
                self.to_hand_back.push(slot);
            } else if t - dep >= ego.finish.max_time {
                e.done = true;
                self.to_remove.push(slot);
            }
        }
        if !self.events.is_empty() {
            let states: Vec<Option<State>> = self.egos.iter().map(|e| e.state).collect();
            for (slot, other, info) in self.watched.classify_collisions(&self.events, &states) {
                self.egos[slot].tracker.contact_at(&other, info, step);
            }
        }
        self.clock.metrics += t_obs.elapsed();
    }

    /// Whether an ego handed back to SUMO is still in the network (on its way to arrive).
    fn leaving(&self) -> bool {
        (0..self.egos.len())
            .any(|k| self.handed_back[k] && self.reported.get(k).is_some_and(Option::is_some))
    }

    /// The model state of every ego still driving (`None` for the others), for a hook.
    fn states(&self) -> Vec<Option<State>> {
        self.egos
            .iter()
            .map(|e| if e.done { None } else { e.state })
            .collect()
    }

    /// Removes the egos [`Drive::measure`] found done.
    fn remove_done(&mut self, sim: &mut dyn TrafficSim) -> Result<(), CosimError> {
        let (to_remove, to_hand_back) = (&self.to_remove, &self.to_hand_back);
        let handed_back = &mut self.handed_back;
        timed(&mut self.clock.bridge, || -> Result<(), CosimError> {
            for &slot in to_remove {
                sim.remove(slot)?;
            }
            for &slot in to_hand_back {
                sim.hand_back(slot)?;
                handed_back[slot] = true;
            }
            Ok(())
        })
    }

    /// Choose lane: each ego due for a lane decision takes one, and learns what blocks its
    /// target lane.
    fn choose_lanes(&mut self, t: f64) {
        let Some(tc) = self.tactics.as_mut() else {
            return;
        };
        let (egos, body) = (&mut self.egos, self.spec.ego.body);
        timed(&mut self.clock.decide, || {
            for e in egos.iter_mut().filter(|e| !e.done) {
                tc.choose(&mut e.lanes, e.state, &mut e.scene, t, body.length);
                tc.mark_blocker(&e.lanes, e.state, &mut e.scene, (body.length, body.width));
            }
        });
    }

    /// Decide: each ego draws a control from the field of its target lane among what it
    /// perceives, and propagates its state by one step.
    fn decide(&mut self) {
        let Self {
            spec,
            field,
            tactics,
            egos,
            clock,
            ..
        } = self;
        let dt = spec.sumo.step_length;
        let tactics = tactics.as_ref();
        let (reflex, car) = (
            spec.ego.model.reflex,
            (spec.ego.body.length, spec.ego.body.width),
        );
        timed(&mut clock.decide, || {
            let step = |e: &mut Ego| {
                if e.done {
                    return;
                }
                if let Some(s) = e.state {
                    let field = tactics
                        .and_then(|tc| tc.field_of(&e.lanes))
                        .unwrap_or(field);
                    // One workspace per thread, not per ego: it stays in cache.
                    let (u, reaction) = WORKSPACE.with_borrow_mut(|ws| {
                        ego_control(
                            field,
                            &e.weights,
                            &s,
                            &e.scene,
                            &mut e.sampler,
                            reflex.as_ref(),
                            car,
                            ws,
                        )
                    });
                    if reflex.is_some() {
                        e.tracker.set_reaction(reaction);
                    }
                    e.state = Some(propagate(&s, u, dt));
                }
            };
            // Each ego has its own sampler, so the order does not change any result.
            if egos.len() >= PARALLEL_MIN_EGOS
                && rayon::current_num_threads() >= PARALLEL_MIN_THREADS
            {
                egos.par_iter_mut().for_each(step);
            } else {
                egos.iter_mut().for_each(step);
            }
        });
    }

    /// Place: every ego still driving where its model state says (`moveToXY` + `setSpeed`).
    fn place(&mut self, sim: &mut dyn TrafficSim) -> Result<(), CosimError> {
        let length = self.spec.ego.body.length;
        self.placements.clear();
        for (slot, e) in self.egos.iter().enumerate() {
            if let (false, Some(s)) = (e.done, e.state) {
                let (fx, fy) = centre_to_front(s.x, s.y, s.psi, length);
                self.placements.push(Placement {
                    slot,
                    x: fx,
                    y: fy,
                    angle: heading_to_angle(s.psi),
                    speed: s.v,
                });
            }
        }
        let placements = &self.placements;
        timed(&mut self.clock.bridge, || sim.place(placements))?;
        Ok(())
    }
}

/// A metrics tracker for one driver of `spec`.
fn tracker(spec: &RunSpec<'_>) -> MetricsTracker {
    let ego = spec.ego;
    MetricsTracker::new(
        &spec.measure,
        ego.body.length,
        ego.body.width,
        spec.sumo.step_length,
        (ego.road.left, ego.road.right),
    )
    .with_lanes(spec.lanes.clone())
    .with_road_profile(spec.road.clone())
}

/// Runs risk-field drivers on one SUMO run as `spec` says; driver `i` departs as
/// [`EgoSetup::departure`] says (by default `i * spacing` after the first).
///
/// One step is, in order: SUMO's step; **perceive** (the egos' own states, SUMO's
/// collisions, the whole traffic; each ego's place among the lanes and its scene);
/// **measure** (metrics from the exact model state, finished egos removed); **choose lane**
/// (a `path` ego with lane choice decides its target lane, [`riskfield_model::lanes`]);
/// **decide** (each ego draws a control from its target lane's risk field among what it
/// perceives and propagates by one step); **place** (moveToXY + setSpeed).
pub fn run_riskfield(
    sim: &mut dyn TrafficSim,
    spec: &RunSpec<'_>,
    drivers: &[DriverSpec],
    mut hook: Option<&mut StepHook<'_>>,
) -> Result<RunOutput, CosimError> {
    let mut drive = Drive::new(spec, drivers)?;
    sim.start(&spec.sumo.args()?)?;
    // Departures count from the run's begin (a warm start's state time, else 0).
    let begin = sim.time()?;
    drive.depart(sim, begin)?;
    let last_depart = begin + spec.ego.departure(drivers.len().saturating_sub(1)).1;
    let mut step: u64 = 0;
    loop {
        timed(&mut drive.clock.sumo, || sim.step())?;
        step += 1;
        let t = drive.perceive(sim)?;
        drive.measure(t, step);
        if let Some(h) = hook.as_deref_mut() {
            h(t, &drive.states(), &drive.reported);
        }
        drive.remove_done(sim)?;
        // The run ends once every ego is done and those handed back have arrived.
        if (drive.egos.iter().all(|e| e.done) && !drive.leaving())
            || t > last_depart + spec.ego.finish.max_time + 10.0
        {
            break;
        }
        drive.choose_lanes(t);
        drive.decide();
        drive.place(sim)?;
    }
    let Drive {
        mut timing,
        clock,
        egos,
        ids,
        ..
    } = drive;
    timing.decision_secs = clock.decide.as_secs_f64();
    timing.metrics_secs = clock.metrics.as_secs_f64();
    let metrics = egos.iter().map(|e| e.tracker.metrics()).collect();
    finish_run(sim, spec.sumo, &ids, timing, metrics, step, clock)
}

/// SUMO's built-in drivers, as named on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BuiltinModel {
    /// Krauss car following and SUMO's default lane changer. Every run uses the sublane model
    /// (so that the background traffic is the same whoever drives the egos), and under it SUMO
    /// 1.15 refuses LC2013 ("not compatible with sublane simulation") and takes SL2015 as the
    /// default: the lane changes are SL2015's.
    Krauss,
    /// IDM car following and SUMO's default lane changer (SL2015 under the sublane model, as
    /// for [`BuiltinModel::Krauss`]).
    Idm,
    /// Krauss car following with the SL2015 sublane lane changer.
    Sl2015,
}

impl BuiltinModel {
    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Krauss => "krauss",
            Self::Idm => "idm",
            Self::Sl2015 => "sl2015",
        }
    }

    /// The vType id written by [`BuiltinModel::vtype_xml`].
    pub fn vtype_id(self) -> String {
        format!("rf_{}", self.name())
    }

    /// An additional file defining this driver's vType with the ego's dimensions, with
    /// `max_speed` as its `maxSpeed` (a fixed target speed), else SUMO's default: it then
    /// drives at the lane's limit (speed factor 1), SUMO's convention, as `path` egos aim.
    pub fn vtype_xml(self, length: f64, width: f64, max_speed: Option<f64>) -> String {
        self.vtype_xml_with(length, width, max_speed, None, false)
    }

    /// [`BuiltinModel::vtype_xml`] with SUMO's `tau` (desired time headway, s) when given,
    /// and, with `keep_lane`, no lane changes at all (strategic, cooperative, speed-gain and
    /// keep-right changes off): a car that only follows.
    pub fn vtype_xml_with(
        self,
        length: f64,
        width: f64,
        max_speed: Option<f64>,
        tau: Option<f64>,
        keep_lane: bool,
    ) -> String {
        let mut extra = String::new();
        if let Some(v) = max_speed {
            extra.push_str(&format!(" maxSpeed=\"{v}\""));
        }
        if let Some(t) = tau {
            extra.push_str(&format!(" tau=\"{t}\""));
        }
        if keep_lane {
            extra.push_str(
                r#" lcStrategic="-1" lcCooperative="-1" lcSpeedGain="0" lcKeepRight="0""#,
            );
        }
        let model = match self {
            // No laneChangeModel: LC2013 is an error under sublanes, and SUMO's default there
            // is SL2015.
            Self::Krauss => r#"carFollowModel="Krauss""#,
            Self::Idm => r#"carFollowModel="IDM""#,
            Self::Sl2015 => {
                r#"carFollowModel="Krauss" laneChangeModel="SL2015" latAlignment="center""#
            }
        };
        format!(
            "<additional>\n    <vType id=\"{}\" length=\"{length}\" width=\"{width}\" minGap=\"2.5\" speedFactor=\"1\" speedDev=\"0\" {model}{extra}/>\n</additional>\n",
            self.vtype_id()
        )
    }
}

impl std::str::FromStr for BuiltinModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "krauss" => Ok(Self::Krauss),
            "idm" => Ok(Self::Idm),
            "sl2015" => Ok(Self::Sl2015),
            _ => Err(format!(
                "unknown built-in model {s:?} (expected krauss, idm or sl2015)"
            )),
        }
    }
}

/// Runs `n` SUMO-driven vehicles of type `vtype` (departing as the egos of `spec` would) on
/// the ego route and measures them like egos, from their reported positions, against
/// `spec.measure` and the lane each is on among `spec.lanes` (an overtaking car changes
/// lanes).
pub fn run_builtin(
    sim: &mut dyn TrafficSim,
    spec: &RunSpec<'_>,
    vtype: &str,
    n: usize,
) -> Result<RunOutput, CosimError> {
    let mut clock = Clock::start();
    let (sumo, ego, course) = (spec.sumo, spec.ego, &*spec.measure);
    let dt = sumo.step_length;
    sim.start(&sumo.args()?)?;
    // Departures count from the run's begin (a warm start's state time, else 0).
    let begin = sim.time()?;
    let ids: Vec<String> = (0..n).map(|i| format!("{vtype}.{i}")).collect();
    let depart_speed = ego.depart.speed.unwrap_or(course.target_speed());
    for (i, id) in ids.iter().enumerate() {
        let (route, depart) = ego.departure(i);
        sim.add_vehicle(&VehicleSpec {
            id: id.clone(),
            route: route.to_owned(),
            vtype: vtype.to_owned(),
            depart: begin + depart,
            depart_pos: ego.depart.pos,
            depart_speed,
            depart_lane: ego.depart.lane,
            external: false,
        })?;
    }
    watched_start(sim, ego, &ids)?;
    let mut watched = Watched::new(&ids, ego);
    let mut states: Vec<Option<State>> = vec![None; n];
    let mut scene = Scene::new();
    let mut trackers: Vec<MetricsTracker> = (0..n).map(|_| tracker(spec)).collect();
    let mut seen = vec![false; n];
    let mut done = vec![false; n];
    // Finished, and left to SUMO until they arrive.
    let mut arriving = vec![false; n];
    let mut last_station = vec![0.0f64; n];
    // The speed limit of the last normal lane each was on (m/s).
    let mut limits: Vec<Option<f64>> = vec![None; n];
    let mut reported = Vec::new();
    let mut events = Vec::new();
    let mut near = Vec::new();
    let mut timing = RunTiming::default();
    let last_depart = begin + ego.departure(n.saturating_sub(1)).1;
    let course_len = course.length();
    let (length, margin) = (ego.body.length, ego.finish.margin);
    let mut step = 0u64;
    loop {
        timed(&mut clock.sumo, || sim.step())?;
        step += 1;
        let t = timed(&mut clock.bridge, || -> Result<f64, CosimError> {
            sim.read_states(&mut reported)?;
            sim.collisions(&mut events)?;
            watched.read_traffic(sim)?;
            Ok(sim.time()?)
        })?;
        for i in 0..n {
            if done[i] {
                continue;
            }
            match reported.get(i).copied().flatten() {
                None => {
                    if seen[i] {
                        // SUMO arrived it at the route's end (or teleported it away).
                        if last_station[i] + 0.5 * length
                            >= course_len - margin - 2.0 * course.target_speed() * dt
                        {
                            trackers[i].finish_after_step();
                        }
                        done[i] = true;
                    }
                }
                Some(r) => {
                    seen[i] = true;
                    timing.vehicle_steps += 1;
                    let psi = angle_to_heading(r.angle);
                    let (cx, cy) = front_to_centre(r.x, r.y, psi, length);
                    limits[i] = r.lane_speed_limit.or(limits[i]);
                    let target = ego.model.target_speed;
                    let v_des =
                        sumo_desired_speed(target, course.target_speed(), &r, limits[i], None);
                    trackers[i].set_target_speed(v_des);
                    last_station[i] =
                        trackers[i].observe(course, t, cx, cy, psi, r.speed, r.on_road);
                    let s = State::new(cx, cy, r.speed, psi);
                    states[i] = Some(s);
                    watched.scene_for(i, &s, &mut scene);
                    trackers[i].observe_leader(course, cx, cy, r.speed, &scene);
                    watched.traffic_for(i, &s, &mut near);
                    let me = Body::new(cx, cy, psi, r.speed, length, ego.body.width);
                    trackers[i].observe_traffic(course, &me, &near);
                    let dep = trackers[i].depart_time().unwrap_or(t);
                    if last_station[i] + 0.5 * length >= course_len - margin
                        && trackers[i].on_road_now()
                    {
                        // SUMO's own driver: it arrives at the route's end by itself.
                        trackers[i].finish();
                        done[i] = true;
                        arriving[i] = true;
                    } else if t - dep >= ego.finish.max_time {
                        done[i] = true;
                        timed(&mut clock.bridge, || sim.remove(i))?;
                    }
                }
            }
        }
        for (slot, other, info) in watched.classify_collisions(&events, &states) {
            trackers[slot].contact_at(&other, info, step);
        }
        let leaving = (0..n).any(|k| arriving[k] && reported.get(k).is_some_and(Option::is_some));
        if (done.iter().all(|&d| d) && !leaving) || t > last_depart + ego.finish.max_time + 10.0 {
            break;
        }
    }
    let metrics = trackers.iter().map(|t| t.metrics()).collect();
    finish_run(sim, sumo, &ids, timing, metrics, step, clock)
}

/// Closes the simulation, completes the timing and reads SUMO's statistic output and, with the
/// SSM device on, each watched vehicle's (`ids`, in metrics order) surrogate safety measures:
/// the common end of both loops.
fn finish_run(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ids: &[String],
    mut timing: RunTiming,
    mut metrics: Vec<DriverMetrics>,
    steps: u64,
    mut clock: Clock,
) -> Result<RunOutput, CosimError> {
    let inside = sim.take_inside();
    timing.sumo_in_bridge_secs = inside.read + inside.place;
    timing.sumo_in_place_secs = inside.place;
    let t_close = Instant::now();
    sim.close()?;
    clock.sumo += t_close.elapsed();
    timing.steps = steps;
    timing.sumo_secs = clock.sumo.as_secs_f64();
    timing.bridge_secs = clock.bridge.as_secs_f64();
    timing.total_secs = clock.start.elapsed().as_secs_f64();
    let statistics = match sumo.statistic_path() {
        Some(p) => Some(read_statistics(&p)?),
        None => None,
    };
    if let Some(p) = sumo.ssm_path() {
        // A vehicle in no conflict has measures too (none defined, no conflicts).
        // Without the sublane model's invented TTC-0 conflicts (crate::ssm's docs).
        let mut by_id = crate::ssm::read_ssm_checked(&p, sumo.collision_path().as_deref())?;
        for (m, id) in metrics.iter_mut().zip(ids) {
            m.ssm = Some(by_id.remove(id).unwrap_or_default());
        }
    }
    Ok(RunOutput {
        metrics,
        statistics,
        timing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use riskfield_model::{Model, ObstacleTerm, RiskParams, LATERAL_RATE};

    /// The loop's shared-field decision is exactly the model's own.
    #[test]
    fn shared_field_decision_equals_model_decide() {
        let course = Arc::new(
            Course::new(CourseFile::new(
                vec![[0.0, 0.0], [100.0, 0.0], [200.0, 30.0]],
                vec![[60.0, 0.5]],
            ))
            .unwrap(),
        );
        let grid = ControlGrid::paper_default();
        let term = ObstacleTerm::Footprint {
            length: 4.5,
            width: 1.8,
        };
        let field = RiskField::new(course.clone(), grid.clone(), 1.2, term).unwrap();
        for p in [
            [0.544, 16.349, 0.0, 1.416, 40.782],
            [2.0, 300.0, 0.1, 0.0, 14.0],
        ] {
            let params = RiskParams::from_array(p).unwrap();
            let model = Model::new(course.clone(), grid.clone(), params, 1.2, term).unwrap();
            let weights: Weights = params.into();
            for s in [
                State::new(10.0, 0.3, 19.0, 0.02),
                State::new(55.0, -1.0, 21.0, -0.1),
            ] {
                let mut a = Workspace::default();
                let mut b = Workspace::default();
                assert_eq!(
                    decide(&field, &weights, &s, &Scene::new(), &mut a).probs(),
                    model.decide(&s, &mut b).probs()
                );
            }
        }
    }

    /// A lane change under way: its reference leads the car across by the lateral rate times
    /// the preview, and it turns back once a car comes alongside in the new lane before the
    /// car's centre is in it.
    #[test]
    fn a_change_takes_seconds_and_turns_back_when_it_stops_being_safe() {
        let lane = |y: f64| {
            Arc::new(Course::new(CourseFile::new(vec![[0.0, y], [1000.0, y]], vec![])).unwrap())
        };
        let lanes = vec![lane(0.0), lane(3.2)];
        let mut ego = EgoSetup::default();
        ego.model.risk = RiskKind::Path;
        ego.model.lane_choice = Some(LaneChoice::default());
        let mut tc = Tactics::for_road(&ego, &lanes[0], &lanes, &ControlGrid::path_default())
            .unwrap()
            .expect("lane choice on two lanes");
        let preview = tc.fields[0].preview();
        let mut e = EgoLane::new(7);
        let mut s = State::new(100.0, 0.0, 20.0, 0.0);
        tc.locate(&s, true, &mut e);
        // A 10 m/s car 20 m ahead, the left lane free: the driver changes within a few
        // decisions (p = 0.88 each).
        let slow = Body::new(124.5, 0.0, 0.0, 10.0, 4.5, 1.8);
        let mut scene = Scene::new();
        let mut t = 0.0;
        while e.lane.unwrap().target == 0 {
            assert!(t < 10.0, "no change in 10 s");
            scene.clear();
            scene.push_user(slow).unwrap();
            tc.choose(&mut e, Some(s), &mut scene, t, 4.5);
            t += 0.1;
        }
        let start = t - 0.1;
        let want = -3.2 + LATERAL_RATE * preview;
        assert!(
            (scene.lane_offset() - want).abs() < 1e-9,
            "{}",
            scene.lane_offset()
        );
        let c = e.lane.unwrap().change.unwrap();
        assert_eq!((c.from, c.start, c.back), (0, start, false));
        // Half a second on, 1.2 m over: the same lead.
        s.y = 1.2;
        tc.locate(&s, false, &mut e);
        scene.clear();
        scene.push_user(slow).unwrap();
        tc.choose(&mut e, Some(s), &mut scene, start + 0.5, 4.5);
        let want = -2.0 + LATERAL_RATE * preview;
        assert!(
            (scene.lane_offset() - want).abs() < 1e-9,
            "{}",
            scene.lane_offset()
        );
        assert!(!Tactics::keeping(&e, start + 0.5));
        // A car comes alongside in the left lane: back to the right lane, from 1.2 m left of
        // its centre.
        scene.clear();
        scene.push_user(slow).unwrap();
        scene
            .push_user(Body::new(101.0, 3.2, 0.0, 22.0, 4.5, 1.8))
            .unwrap();
        tc.choose(&mut e, Some(s), &mut scene, start + 0.6, 4.5);
        let l = e.lane.unwrap();
        assert_eq!(l.target, 0);
        let c = l.change.unwrap();
        assert_eq!((c.from, c.back), (1, true));
        assert!((c.offset - 1.2).abs() < 1e-9, "{c:?}");
        assert!((scene.lane_offset() - (1.2 - LATERAL_RATE * preview)).abs() < 1e-9);
        // Done once the reference reaches the lane's centre.
        s.y = 0.5;
        tc.locate(&s, false, &mut e);
        scene.clear();
        tc.choose(&mut e, Some(s), &mut scene, start + 0.7, 4.5);
        assert!(e.lane.unwrap().change.is_none());
        assert_eq!(scene.lane_offset(), 0.0);
    }
}
