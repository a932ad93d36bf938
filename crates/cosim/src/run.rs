//! The co-simulation loop: risk-field egos (or SUMO's built-in drivers) on one SUMO run.
//!
//! Each step: SUMO steps; every ego's state is read in bulk (subscriptions); metrics observe
//! the exact model state (and check that SUMO put the car where the model says); every ego
//! decides in parallel (rayon: features, policy, one seeded draw, exact propagation by one
//! step); all egos are placed with `moveToXY(keepRoute=2)` + `setSpeed`.

use crate::convert::{
    angle_to_heading, centre_to_front, front_to_centre, heading_difference, heading_to_angle,
};
use crate::metrics::{
    classify_impact, ContactInfo, DriverMetrics, MetricsTracker, Neighbour, Other, TRAFFIC_RADIUS,
};
use crate::perception::{Perception, PerceptionMode, Visibility};
use crate::setup::{mix_seed, DriverSpec, EgoSetup, SumoSetup};
use crate::sim::{CollisionEvent, Placement, Reported, TrafficSim, VehicleSpec};
use crate::statistic::{read_statistics, SumoStatistics};
use crate::CosimError;
use rayon::prelude::*;
use riskfield_model::{
    propagate, Body, ControlGrid, Course, CourseFile, LaneChoice, LaneOption, LaneState, RiskField,
    RiskKind, Road, Sampler, Scene, State, Weights, Workspace,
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

struct Ego {
    weights: Weights,
    sampler: Sampler,
    state: Option<State>,
    tracker: MetricsTracker,
    done: bool,
    /// What the ego perceives this step.
    scene: Scene,
    /// Its target lane, with lane choice on a road of several lanes.
    lane: Option<LaneState>,
    /// The stream of its lane decisions (apart from its controls' stream, so that a road
    /// without lane decisions draws the same controls).
    lane_sampler: Sampler,
    /// When its target lane last changed (s).
    changed_at: Option<f64>,
}

/// Seed offset of the lane decisions' stream of a driver (mixed with its seed).
const LANE_STREAM: u64 = 0x1a4e_c401;

/// The tactical stage of a step: the road's lanes, the lane choice and one risk field per
/// lane (the field whose centre line is that lane's).
struct Tactics {
    road: Road,
    /// Whether the egos choose their lanes; if not, each keeps the lane it started on (the
    /// vehicles of the scenario's flows taken over with `--ego-share` and lane choice off).
    choosing: bool,
    choice: LaneChoice,
    fields: Vec<RiskField>,
    options: Vec<LaneOption>,
}

impl Tactics {
    /// Lane choice for `ego` on `lanes`, when it has one and the road has several lanes
    /// (only `path` egos choose lanes: the paper's field has no road users to weigh). Egos
    /// taken over from the scenario's flows without lane choice get the lanes too, each
    /// keeping the lane SUMO inserted it on (`drive`'s obstacles go into every lane's field).
    fn new(
        ego: &EgoSetup,
        drive: &Course,
        lanes: &[Arc<Course>],
        grid: &ControlGrid,
    ) -> Result<Option<Self>, CosimError> {
        let choosing = ego.lane_choice.is_some() && ego.risk == RiskKind::Path;
        let adopting = !ego.taken_over.is_empty();
        if lanes.len() < 2 || !(choosing || adopting) {
            return Ok(None);
        }
        let choice = ego.lane_choice.unwrap_or_default();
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
        let depart = &lanes[(ego.depart_lane as usize).min(lanes.len() - 1)];
        let ([x, y], _) = depart.point_at(depart.length().min(10.0));
        let fields = lanes
            .iter()
            .map(|l| {
                let offset = -l.nearest(x, y).lateral;
                lane_field(
                    ego,
                    l.clone(),
                    grid,
                    riskfield_model::PathRisk {
                        edges: ego.road_edges(offset),
                        ..ego.path_risk()
                    },
                )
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

    /// Choose lane: a decision, when one is due, among what the ego perceives.
    fn choose(&mut self, e: &mut Ego, t: f64, length: f64) {
        let (true, Some(s), Some(lane)) = (self.choosing, e.state, e.lane.as_mut()) else {
            return;
        };
        if !lane.due(&self.choice, &self.road, t, s.x, s.y) {
            return;
        }
        let v_des = self.fields[lane.target].course().target_speed();
        self.road.options(
            &self.choice,
            &s,
            length,
            lane.target,
            &e.scene,
            v_des,
            &mut self.options,
        );
        let target = Road::choose(&self.choice, &self.options, e.lane_sampler.uniform());
        if target != lane.target {
            e.changed_at = Some(t);
        }
        lane.target = target;
        lane.last = Some(t);
    }

    /// Whether an ego at `(x, y)` keeps its lane at `t`: its centre is in its target lane and
    /// the target has not changed in the last 3 s (the SDLP leaves the rest out).
    fn keeping(&self, e: &Ego, t: f64, x: f64, y: f64) -> bool {
        e.lane.is_none_or(|l| self.road.inside(l.target, x, y))
            && e.changed_at.is_none_or(|c| t - c >= 3.0)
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

fn timed<T>(acc: &mut Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let r = f();
    *acc += t.elapsed();
    r
}

/// Per-step hook for tests and tools: called after each step's observations with the time
/// and, per slot, the model state of the ego (None when absent) and what SUMO reported.
pub type StepHook<'a> = dyn FnMut(f64, &[Option<State>], &[Option<Reported>]) + 'a;

/// Runs risk-field drivers on one SUMO run; driver `i` departs at `i * ego.spacing`.
pub fn run_riskfield(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ego: &EgoSetup,
    course: Arc<Course>,
    grid: &ControlGrid,
    drivers: &[DriverSpec],
    hook: Option<&mut StepHook<'_>>,
) -> Result<RunOutput, CosimError> {
    run_riskfield_measured(sim, sumo, ego, course.clone(), course, grid, drivers, hook)
}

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
    (2.0 * course.target_speed() * ego.preview + ego.preview * ego.preview).clamp(100.0, 100_000.0)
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
    match ego.risk {
        RiskKind::Paper => RiskField::new(
            drive,
            grid.clone(),
            ego.preview,
            ego.obstacle_term.term(ego.length, ego.width),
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
            RiskField::path(bare, grid.clone(), ego.preview, risk).map_err(invalid)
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
    if ego.perception == PerceptionMode::Context {
        sim.perceive_near_watched(ego.perception_radius)?;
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
        let vis = if self.ego.see_egos {
            Visibility::Everyone
        } else {
            Visibility::Traffic
        };
        self.perception
            .scene_for(slot, s.x, s.y, self.ego.perception_radius, vis, scene);
    }

    /// Measure: the SUMO vehicles near the vehicle in `slot` at `s` (overtakes, followers).
    fn traffic_for(&self, slot: usize, s: &State, out: &mut Vec<Neighbour>) {
        let r = TRAFFIC_RADIUS.min(self.ego.perception_radius);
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
        let (len, wid) = (self.ego.length, self.ego.width);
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

/// [`run_riskfield`] with the drivers following `drive` (their risk field's centre line and
/// obstacles) while metrics are taken against `measure` (the lane they are meant to keep).
///
/// One step is, in order: SUMO's step; **perceive** (the egos' own states, SUMO's
/// collisions, the whole traffic; each ego's scene); **measure** (metrics from the exact
/// model state, finished egos removed); **decide** (each ego draws a control from its risk
/// field among what it perceives and propagates by one step); **place** (moveToXY + setSpeed).
#[allow(clippy::too_many_arguments)]
pub fn run_riskfield_measured(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ego: &EgoSetup,
    drive: Arc<Course>,
    measure: Arc<Course>,
    grid: &ControlGrid,
    drivers: &[DriverSpec],
    hook: Option<&mut StepHook<'_>>,
) -> Result<RunOutput, CosimError> {
    run_riskfield_in_lanes(sim, sumo, ego, drive, measure, &[], grid, drivers, hook)
}

/// [`run_riskfield_measured`] with lane departures measured against the lane each ego is on
/// among the road's `lanes` (each lane's centre line along the route; empty: `measure`
/// alone), so that a lane change is one and not a departure.
#[allow(clippy::too_many_arguments)]
pub fn run_riskfield_in_lanes(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ego: &EgoSetup,
    drive: Arc<Course>,
    measure: Arc<Course>,
    lanes: &[Arc<Course>],
    grid: &ControlGrid,
    drivers: &[DriverSpec],
    mut hook: Option<&mut StepHook<'_>>,
) -> Result<RunOutput, CosimError> {
    let course = measure;
    let t_total = Instant::now();
    let dt = sumo.step_length;
    // One risk field for all egos (they differ only in their weights): its grid stays in cache.
    let mut tactics = Tactics::new(ego, &drive, lanes, grid)?;
    let field = ego_field(ego, drive, grid)?;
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
                    ego.risk.name(),
                    field.n_features(),
                    ego.risk.weight_names().join(",")
                ),
            });
        }
        egos.push(Ego {
            weights,
            sampler: Sampler::new(d.seed),
            state: None,
            tracker: MetricsTracker::new(
                &course,
                ego.length,
                ego.width,
                dt,
                (ego.road_left, ego.road_right),
            )
            .with_lanes(lanes.to_vec()),
            done: false,
            scene: Scene::new(),
            lane: None,
            lane_sampler: Sampler::new(mix_seed(d.seed, LANE_STREAM)),
            changed_at: None,
        });
    }
    sim.start(&sumo.args()?)?;
    // Departures count from the run's begin (a warm start's state time, else 0).
    let begin = sim.time()?;
    let ids: Vec<String> = drivers.iter().map(|d| d.id.clone()).collect();
    let depart_speed = ego.depart_speed.unwrap_or(course.target_speed());
    // Vehicles of the scenario's flows are inserted by SUMO and taken over as they depart.
    let adopt = !ego.taken_over.is_empty();
    for (i, id) in ids.iter().enumerate().filter(|_| !adopt) {
        let (route, depart) = ego.departure(i);
        sim.add_vehicle(&VehicleSpec {
            id: id.clone(),
            route: route.to_owned(),
            vtype: ego.vtype.clone(),
            depart: begin + depart,
            depart_pos: ego.depart_pos,
            depart_speed,
            depart_lane: ego.depart_lane,
            external: true,
        })?;
    }
    watched_start(sim, ego, &ids)?;
    let mut watched = Watched::new(&ids, ego);
    let (mut t_sumo, mut t_bridge, mut t_decide, mut t_metrics) = (
        Duration::ZERO,
        Duration::ZERO,
        Duration::ZERO,
        Duration::ZERO,
    );
    let mut reported = Vec::new();
    let mut events: Vec<CollisionEvent> = Vec::new();
    let mut near = Vec::new();
    let mut placements = Vec::with_capacity(ids.len());
    let mut to_remove = Vec::new();
    let (mut to_hand_back, mut handed_back) = (Vec::new(), vec![false; ids.len()]);
    let mut timing = RunTiming::default();
    let last_depart = begin + ego.departure(ids.len().saturating_sub(1)).1;
    let course_len = course.length();
    let mut step: u64 = 0;
    loop {
        timed(&mut t_sumo, || sim.step())?;
        step += 1;
        // Perceive: the egos, SUMO's collisions and the whole traffic, in bulk.
        let t = timed(&mut t_bridge, || -> Result<f64, CosimError> {
            sim.read_states(&mut reported)?;
            sim.collisions(&mut events)?;
            watched.read_traffic(sim)?;
            Ok(sim.time()?)
        })?;
        // Measure.
        let t_obs = Instant::now();
        to_remove.clear();
        to_hand_back.clear();
        for (slot, e) in egos.iter_mut().enumerate() {
            if e.done {
                continue;
            }
            match reported.get(slot).copied().flatten() {
                None => {
                    // Gone from the network without us removing it (SUMO arrived or teleported it).
                    if e.state.is_some() {
                        e.done = true;
                    }
                }
                Some(r) => {
                    let psi_r = angle_to_heading(r.angle);
                    let (cx, cy) = front_to_centre(r.x, r.y, psi_r, ego.length);
                    let s = match e.state {
                        None => {
                            if adopt {
                                timed(&mut t_bridge, || sim.take_over(slot))?;
                            }
                            let s = State::new(cx, cy, r.speed, psi_r);
                            e.state = Some(s);
                            e.lane = tactics
                                .as_ref()
                                .map(|tc| LaneState::new(tc.road.nearest_lane(s.x, s.y)));
                            s
                        }
                        Some(s) => {
                            e.tracker.placement_error(
                                (cx - s.x).hypot(cy - s.y),
                                heading_difference(psi_r, s.psi),
                            );
                            s
                        }
                    };
                    timing.vehicle_steps += 1;
                    if let Some(tc) = &tactics {
                        let keeping = tc.keeping(e, t, s.x, s.y);
                        e.tracker.set_keeping(keeping);
                        e.tracker.set_target_lane(e.lane.map(|l| l.target));
                    }
                    let station = e
                        .tracker
                        .observe(&course, t, s.x, s.y, s.psi, s.v, r.on_road);
                    watched.scene_for(slot, &s, &mut e.scene);
                    e.tracker.observe_leader(&course, s.x, s.y, s.v, &e.scene);
                    watched.traffic_for(slot, &s, &mut near);
                    let me = Body::new(s.x, s.y, s.psi, s.v, ego.length, ego.width);
                    e.tracker.observe_traffic(&course, &me, &near);
                    let dep = e.tracker.depart_time().unwrap_or(t);
                    // The route's end: the ego is done at the last observation before its front
                    // bumper reaches the finish line (`finish_margin` before the end) at its
                    // current speed, and finished, one step later, if it is on the road. It is
                    // removed before it gets there: SUMO maps no car whose front has passed its
                    // route's last lane (lane id "", and an emergency stop in its statistics),
                    // the course has no centre line beyond its end, and a finish line crossed
                    // between two observations could otherwise be missed.
                    if station + 0.5 * ego.length + s.v * dt >= course_len - ego.finish_margin {
                        if e.tracker.on_road_now() {
                            e.tracker.finish_after_step();
                        }
                        e.done = true;
                        // SUMO drives it the last metre of its route, where it arrives.
                        to_hand_back.push(slot);
                    } else if t - dep >= ego.max_time {
                        e.done = true;
                        to_remove.push(slot);
                    }
                }
            }
        }
        if !events.is_empty() {
            let states: Vec<Option<State>> = egos.iter().map(|e| e.state).collect();
            for (slot, other, info) in watched.classify_collisions(&events, &states) {
                egos[slot].tracker.contact_at(&other, info, step);
            }
        }
        t_metrics += t_obs.elapsed();
        if let Some(h) = hook.as_deref_mut() {
            let states: Vec<Option<State>> = egos
                .iter()
                .map(|e| if e.done { None } else { e.state })
                .collect();
            h(t, &states, &reported);
        }
        timed(&mut t_bridge, || -> Result<(), CosimError> {
            for &slot in &to_remove {
                sim.remove(slot)?;
            }
            for &slot in &to_hand_back {
                sim.hand_back(slot)?;
                handed_back[slot] = true;
            }
            Ok(())
        })?;
        // The run ends once every ego is done and those handed back have arrived.
        let leaving =
            (0..egos.len()).any(|k| handed_back[k] && reported.get(k).is_some_and(Option::is_some));
        if (egos.iter().all(|e| e.done) && !leaving) || t > last_depart + ego.max_time + 10.0 {
            break;
        }
        // Choose lane.
        if let Some(tc) = tactics.as_mut() {
            timed(&mut t_decide, || {
                for e in egos.iter_mut().filter(|e| !e.done) {
                    tc.choose(e, t, ego.length);
                }
            });
        }
        // Decide: on the field of the ego's target lane.
        let controls = grid.controls();
        let tactics = &tactics;
        timed(&mut t_decide, || {
            let step = |e: &mut Ego| {
                if e.done {
                    return;
                }
                if let Some(s) = e.state {
                    let field = match (tactics, e.lane) {
                        (Some(tc), Some(l)) => &tc.fields[l.target],
                        _ => &field,
                    };
                    // One workspace per thread, not per ego: it stays in cache.
                    let j = WORKSPACE.with_borrow_mut(|ws| {
                        e.sampler
                            .sample(decide(field, &e.weights, &s, &e.scene, ws))
                    });
                    e.state = Some(propagate(&s, controls[j], dt));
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
        // Place.
        placements.clear();
        for (slot, e) in egos.iter().enumerate() {
            if let (false, Some(s)) = (e.done, e.state) {
                let (fx, fy) = centre_to_front(s.x, s.y, s.psi, ego.length);
                placements.push(Placement {
                    slot,
                    x: fx,
                    y: fy,
                    angle: heading_to_angle(s.psi),
                    speed: s.v,
                });
            }
        }
        timed(&mut t_bridge, || sim.place(&placements))?;
    }
    timing.decision_secs = t_decide.as_secs_f64();
    timing.metrics_secs = t_metrics.as_secs_f64();
    let metrics = egos.iter().map(|e| e.tracker.metrics()).collect();
    finish_run(
        sim, sumo, &ids, timing, metrics, step, t_sumo, t_bridge, t_total,
    )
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

    /// An additional file defining this driver's vType with the ego's dimensions, aiming at
    /// `max_speed` (the course's target speed).
    pub fn vtype_xml(self, length: f64, width: f64, max_speed: f64) -> String {
        self.vtype_xml_with(length, width, max_speed, None, false)
    }

    /// [`BuiltinModel::vtype_xml`] with SUMO's `tau` (desired time headway, s) when given,
    /// and, with `keep_lane`, no lane changes at all (strategic, cooperative, speed-gain and
    /// keep-right changes off): a car that only follows.
    pub fn vtype_xml_with(
        self,
        length: f64,
        width: f64,
        max_speed: f64,
        tau: Option<f64>,
        keep_lane: bool,
    ) -> String {
        let mut extra = String::new();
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
            "<additional>\n    <vType id=\"{}\" length=\"{length}\" width=\"{width}\" minGap=\"2.5\" maxSpeed=\"{max_speed}\" speedFactor=\"1\" speedDev=\"0\" {model}{extra}/>\n</additional>\n",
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

/// Runs `n` SUMO-driven vehicles of type `vtype` (departing `ego.spacing` apart) on the ego
/// route and measures them like egos, from their reported positions.
pub fn run_builtin(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ego: &EgoSetup,
    course: Arc<Course>,
    vtype: &str,
    n: usize,
) -> Result<RunOutput, CosimError> {
    run_builtin_in_lanes(sim, sumo, ego, course, &[], vtype, n)
}

/// [`run_builtin`] with lane departures measured against the lane each vehicle is on among
/// the road's `lanes` (see [`run_riskfield_in_lanes`]): an overtaking car changes lanes.
pub fn run_builtin_in_lanes(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ego: &EgoSetup,
    course: Arc<Course>,
    lanes: &[Arc<Course>],
    vtype: &str,
    n: usize,
) -> Result<RunOutput, CosimError> {
    let t_total = Instant::now();
    let dt = sumo.step_length;
    sim.start(&sumo.args()?)?;
    // Departures count from the run's begin (a warm start's state time, else 0).
    let begin = sim.time()?;
    let ids: Vec<String> = (0..n).map(|i| format!("{vtype}.{i}")).collect();
    let depart_speed = ego.depart_speed.unwrap_or(course.target_speed());
    for (i, id) in ids.iter().enumerate() {
        let (route, depart) = ego.departure(i);
        sim.add_vehicle(&VehicleSpec {
            id: id.clone(),
            route: route.to_owned(),
            vtype: vtype.to_owned(),
            depart: begin + depart,
            depart_pos: ego.depart_pos,
            depart_speed,
            depart_lane: ego.depart_lane,
            external: false,
        })?;
    }
    watched_start(sim, ego, &ids)?;
    let mut watched = Watched::new(&ids, ego);
    let mut states: Vec<Option<State>> = vec![None; n];
    let mut scene = Scene::new();
    let mut trackers: Vec<MetricsTracker> = (0..n)
        .map(|_| {
            MetricsTracker::new(
                &course,
                ego.length,
                ego.width,
                dt,
                (ego.road_left, ego.road_right),
            )
            .with_lanes(lanes.to_vec())
        })
        .collect();
    let mut seen = vec![false; n];
    let mut done = vec![false; n];
    // Finished, and left to SUMO until they arrive.
    let mut arriving = vec![false; n];
    let mut last_station = vec![0.0f64; n];
    let (mut t_sumo, mut t_bridge) = (Duration::ZERO, Duration::ZERO);
    let mut reported = Vec::new();
    let mut events = Vec::new();
    let mut near = Vec::new();
    let mut timing = RunTiming::default();
    let last_depart = begin + ego.departure(n.saturating_sub(1)).1;
    let course_len = course.length();
    let mut step = 0u64;
    loop {
        timed(&mut t_sumo, || sim.step())?;
        step += 1;
        let t = timed(&mut t_bridge, || -> Result<f64, CosimError> {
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
                        if last_station[i] + 0.5 * ego.length
                            >= course_len - ego.finish_margin - 2.0 * course.target_speed() * dt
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
                    let (cx, cy) = front_to_centre(r.x, r.y, psi, ego.length);
                    last_station[i] =
                        trackers[i].observe(&course, t, cx, cy, psi, r.speed, r.on_road);
                    let s = State::new(cx, cy, r.speed, psi);
                    states[i] = Some(s);
                    watched.scene_for(i, &s, &mut scene);
                    trackers[i].observe_leader(&course, cx, cy, r.speed, &scene);
                    watched.traffic_for(i, &s, &mut near);
                    let me = Body::new(cx, cy, psi, r.speed, ego.length, ego.width);
                    trackers[i].observe_traffic(&course, &me, &near);
                    let dep = trackers[i].depart_time().unwrap_or(t);
                    if last_station[i] + 0.5 * ego.length >= course_len - ego.finish_margin
                        && trackers[i].on_road_now()
                    {
                        // SUMO's own driver: it arrives at the route's end by itself.
                        trackers[i].finish();
                        done[i] = true;
                        arriving[i] = true;
                    } else if t - dep >= ego.max_time {
                        done[i] = true;
                        timed(&mut t_bridge, || sim.remove(i))?;
                    }
                }
            }
        }
        for (slot, other, info) in watched.classify_collisions(&events, &states) {
            trackers[slot].contact_at(&other, info, step);
        }
        let leaving = (0..n).any(|k| arriving[k] && reported.get(k).is_some_and(Option::is_some));
        if (done.iter().all(|&d| d) && !leaving) || t > last_depart + ego.max_time + 10.0 {
            break;
        }
    }
    let metrics = trackers.iter().map(|t| t.metrics()).collect();
    finish_run(
        sim, sumo, &ids, timing, metrics, step, t_sumo, t_bridge, t_total,
    )
}

/// Closes the simulation, completes the timing and reads SUMO's statistic output and, with the
/// SSM device on, each watched vehicle's (`ids`, in metrics order) surrogate safety measures:
/// the common end of both loops.
#[allow(clippy::too_many_arguments)]
fn finish_run(
    sim: &mut dyn TrafficSim,
    sumo: &SumoSetup,
    ids: &[String],
    mut timing: RunTiming,
    mut metrics: Vec<DriverMetrics>,
    steps: u64,
    mut t_sumo: Duration,
    t_bridge: Duration,
    t_total: Instant,
) -> Result<RunOutput, CosimError> {
    let inside = sim.take_inside();
    timing.sumo_in_bridge_secs = inside.read + inside.place;
    timing.sumo_in_place_secs = inside.place;
    let t_close = Instant::now();
    sim.close()?;
    t_sumo += t_close.elapsed();
    timing.steps = steps;
    timing.sumo_secs = t_sumo.as_secs_f64();
    timing.bridge_secs = t_bridge.as_secs_f64();
    timing.total_secs = t_total.elapsed().as_secs_f64();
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
    use riskfield_model::{Model, ObstacleTerm, RiskParams};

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
}
