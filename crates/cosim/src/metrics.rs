//! Per-vehicle metrics, gathered step by step from the car-centre pose.
//!
//! The same tracker serves risk-field egos (their exact model state) and SUMO's built-in
//! drivers (their reported front bumper converted to the centre), so both are measured alike.
//!
//! - SUMO collisions: one per collider/victim pair and run: SUMO reports a contact on every
//!   step it lasts, with the sublane model once as (ego, tire) and once as (tire, ego), and
//!   under `--collision.action warn` again after gaps while the two drive through each other;
//!   once a pair's collision is recorded, it counts no more.
//! - Geometric collisions: episodes of the footprint overlapping an obstacle disc, per obstacle.
//! - Lane departures: episodes of a footprint corner lying outside the lane the car is on
//!   (`|lateral| > lane_width / 2`), with their total time and the largest excursion beyond the
//!   lane boundary. With the road's lanes given ([`MetricsTracker::with_lanes`]), the lane the
//!   car is on is the one whose centre line is nearest to the car's centre, and an episode that
//!   ends in another lane than it began in is a *lane change* (counted apart, its time and
//!   excursion not counted as a departure); without them, the lane is the course's.
//! - Lane changes' manner (with the road's lanes given): a *sway* is a run of consecutive
//!   steps in which the centre moves across the road (its offset from the course's centre
//!   line changes between two observations) faster than [`SWAY_SPEED`] in one direction; a
//!   sway during which the centre crosses into another lane (the nearest centre line
//!   changes) is that lane change's motion. Per car: the median and the shortest duration of
//!   such sways, their largest lateral speed and their largest heading against the road's.
//!   SUMO's own lane changer without the sublane model moves a car across in one step (a
//!   0.1 s change at the lane width per step).
//! - Road departures: episodes of a footprint corner lying off the paved road (beyond
//!   `road_left` to the left of the lane centre or `road_right` to its right); and, as SUMO
//!   sees it, episodes of SUMO's lane id being `""` (which happens only once the front bumper's
//!   centre is about 1 m off the paved edge).
//! - Collisions by kind (SUMO's contacts, per episode): with an obstacle (a vehicle halted
//!   by a stop, such as the night course's tires), a SUMO-driven vehicle or another ego, each
//!   split by the geometry at first contact into rear-end (one's front into the other's
//!   rear), front (front to front) and side (any other). A vehicle that is hit counts too.
//! - Time gaps to the leader: each step, the gap from the car's front to the rear of the
//!   nearest vehicle ahead in its lane (along the centre line, overlapping it laterally),
//!   divided by the car's speed (above 1 m/s, gaps below 150 m); median and 5th percentile.
//! - Minimum clearance per obstacle, footprint edge to obstacle edge, and the same for the
//!   centre (the paper's point car); RMS lateral offset of the centre from the lane centre;
//!   mean `|v - v_tgt|`.
//! - Who caused a collision with a SUMO-driven vehicle or an obstacle (ego-ego contacts are
//!   counted apart): SUMO's collision records name a *collider* and a *victim*, and on a lane
//!   the collider is always the one whose front is further back (SUMO checks each follower
//!   against the vehicles ahead of it), so they say who is behind, not who moved. At first
//!   contact the tracker takes the lateral speeds of both (speed times the sine of the heading
//!   against the road's, towards the other): a contact is *suffered* when the other closed in
//!   laterally (faster than 0.2 m/s and faster than the car) or, with nobody moving across,
//!   when SUMO names the other the collider (the car was hit from behind); it is *caused*
//!   when the car hit an obstacle, was SUMO's collider, moved across towards the other
//!   (faster than 0.2 m/s), had a corner outside its lane, or had ended a lane change less
//!   than 3 s before (a cut-in in front of a follower).
//! - Overtakes: SUMO-driven vehicles (not egos, not vehicles halted by a stop) on the paved
//!   road, heading the car's way, within 60 m of it, that were seen wholly ahead of the car
//!   (rear beyond its front, along the course), then wholly behind it (front behind its
//!   rear), with the car faster than the vehicle and beside it (no lateral overlap: not
//!   driving through it) at the step their centres' stations crossed; each vehicle counts
//!   once.
//! - Hardest braking forced on a follower: each step, of the nearest SUMO-driven vehicle
//!   behind the car within 60 m that overlaps the car's lateral extent, and of the nearest
//!   whose centre lies in the car's target lane (while that is not the lane it is on), the
//!   deceleration SUMO gave it in the last step (its speed
//!   change between two consecutive reads over the step length, which is SUMO's
//!   `getAcceleration` of it); the largest, or 0 if it never braked; `None` with no follower.
//! - With SUMO's SSM device on, the vehicle's smallest TTC, conflicts with a TTC below 1.5 s
//!   and largest DRAC, read from the run's `ssm.xml` after SUMO closed ([`crate::ssm`]).

use crate::geometry::Footprint;
use crate::road::RoadProfile;
use crate::ssm::SsmMeasures;
use riskfield_model::{Body, Course, Reaction, Scene};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

/// The measured outcome for one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriverMetrics {
    /// Reached the end of the course.
    pub finished: bool,
    /// Time from departure to the end of the course (s, a whole number of steps), if finished.
    pub time_to_finish: Option<f64>,
    /// Time spent in the network (s).
    pub driven_time: f64,
    /// Furthest station reached along the course (m).
    pub distance: f64,
    /// SUMO collisions with non-ego vehicles (obstacles), one per pair and contact episode.
    pub sumo_collisions: u32,
    /// SUMO contacts with other egos of the same run (ghost overlaps; not counted above).
    pub sumo_ego_contacts: u32,
    /// Geometric footprint-vs-obstacle-disc contact episodes, all obstacles.
    pub geometric_collisions: u32,
    /// Geometric contact episodes per obstacle (course order).
    pub obstacle_hits: Vec<u32>,
    /// Lane departure episodes.
    pub lane_departures: u32,
    /// Lane changes: episodes of corners outside the lane that ended in another lane.
    #[serde(default)]
    pub lane_changes: u32,
    /// Median duration of the lane changes' sways (s; see the module docs); `None` without
    /// a lane change.
    #[serde(default)]
    pub median_lane_change_time: Option<f64>,
    /// Shortest lane change's sway (s).
    #[serde(default)]
    pub min_lane_change_time: Option<f64>,
    /// Largest lateral speed during a lane change (m/s).
    #[serde(default)]
    pub max_lane_change_lateral_speed: Option<f64>,
    /// Largest heading against the road's during a lane change (rad).
    #[serde(default)]
    pub max_lane_change_heading: Option<f64>,
    /// Total time with a corner outside the lane (s).
    pub lane_departure_time: f64,
    /// Largest distance of a corner beyond the lane boundary (m; 0 if never out).
    pub max_lane_excursion: f64,
    /// Road departure episodes (a footprint corner off the paved road).
    pub road_departures: u32,
    /// Total time with a corner off the road (s).
    pub road_departure_time: f64,
    /// Episodes of SUMO's lane id being `""` (SUMO's own "off the road").
    pub sumo_offroad: u32,
    /// Total time with SUMO's lane id `""` (s).
    pub sumo_offroad_time: f64,
    /// Minimum footprint-edge to obstacle-edge clearance per obstacle (m; negative = overlap).
    pub min_clearance: Vec<f64>,
    /// Minimum centre to obstacle-edge distance per obstacle (m; the paper's point car).
    pub min_centre_clearance: Vec<f64>,
    /// RMS distance of the centre from the lane centre line (m).
    pub rms_lateral_offset: f64,
    /// Mean `|v - v_des|` (m/s), `v_des` the driver's desired speed at each observation
    /// ([`MetricsTracker::set_target_speed`]; the course's target speed unless set).
    pub mean_speed_error: f64,
    /// Largest distance between the position SUMO reported and the model state (m; egos).
    pub max_position_error: f64,
    /// Largest difference between the heading SUMO reported and the model state (rad; egos).
    pub max_heading_error: f64,
    /// Collisions by what was hit and how (see the module docs).
    #[serde(default)]
    pub collisions: CollisionCounts,
    /// Standard deviation of the lateral position (m) on straight stretches (curvature below
    /// 1/2000 m) while the car keeps its lane (no lane change under way or within the last
    /// 3 s); a weave with a corner outside the lane that ends back in it counts, an excursion
    /// that ends in another lane (a lane change) does not; `None` with fewer than 10 s of such
    /// driving.
    #[serde(default)]
    pub sdlp: Option<f64>,
    /// Seconds at a standstill (below 0.5 m/s) without a stopped vehicle or obstacle within
    /// 20 m ahead in the car's lane.
    #[serde(default)]
    pub standstill_time: f64,
    /// SUMO-driven vehicles passed (see the module docs), each counted once.
    #[serde(default)]
    pub overtakes: u32,
    /// Hardest braking SUMO gave the vehicle directly behind the car (m/s², positive; 0 if it
    /// never braked); `None` when no vehicle was ever directly behind it.
    #[serde(default)]
    pub max_follower_decel: Option<f64>,
    /// Collisions with SUMO-driven vehicles and obstacles that the car caused (module docs).
    #[serde(default)]
    pub collisions_caused: u32,
    /// Collisions with SUMO-driven vehicles that the car suffered: hit from behind while
    /// keeping its lane, or hit by a vehicle moving across into it.
    #[serde(default)]
    pub collisions_suffered: u32,
    /// Times the emergency-braking reflex took over the car's braking
    /// ([`riskfield_model::reflex`]): each run of consecutive steps counts once.
    #[serde(default)]
    pub emergency_brakes: u32,
    /// Times the reflex pulled the car out round a body at rest it was held behind
    /// ([`riskfield_model::Reaction::PullOut`]): each run of consecutive steps counts once.
    #[serde(default)]
    pub pull_outs: u32,
    /// Median time gap to the leader (s), if the car ever followed one.
    #[serde(default)]
    pub median_time_gap: Option<f64>,
    /// 5th percentile of the time gap (s).
    #[serde(default)]
    pub p05_time_gap: Option<f64>,
    /// Steps with a leader within 150 m.
    #[serde(default)]
    pub following_steps: u64,
    /// SUMO's surrogate safety measures of the vehicle (its SSM device's conflicts), when the
    /// run had the device on ([`crate::SumoSetup::ssm`]); `None` without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ssm: Option<SsmMeasures>,
    /// Steps observed.
    pub steps: u64,
}

/// A run of consecutive `true` observations.
#[derive(Debug, Clone, Default)]
struct Episodes {
    active: bool,
    count: u32,
    steps: u64,
}

impl Episodes {
    fn update(&mut self, on: bool) {
        if on {
            if !self.active {
                self.count += 1;
            }
            self.steps += 1;
        }
        self.active = on;
    }
}

/// Lateral speed (m/s) above which the centre's motion across the road counts as a sway
/// (the lane changes' measure): well below the 0.5-1 m/s of people's lane changes, and above
/// the drift of a car holding its lane.
pub const SWAY_SPEED: f64 = 0.2;

/// A run of steps of motion across the road in one direction (see the module docs).
#[derive(Debug, Clone, Copy)]
struct Sway {
    steps: u64,
    left: bool,
    peak_speed: f64,
    peak_heading: f64,
    /// The centre crossed into another lane during it.
    crossed: bool,
}

impl Sway {
    /// `(duration, peak lateral speed, peak heading)` of a lane change's sway.
    fn change(&self, dt: f64) -> Option<(f64, f64, f64)> {
        self.crossed
            .then_some((self.steps as f64 * dt, self.peak_speed, self.peak_heading))
    }
}

/// How two vehicles met at first contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Impact {
    /// One's front into the other's rear.
    RearEnd,
    /// Front to front.
    Front,
    /// Any other contact (a side involved).
    Side,
}

/// Counts by impact.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImpactCounts {
    /// Rear-end contacts.
    pub rear_end: u32,
    /// Front-to-front contacts.
    pub front: u32,
    /// Side contacts.
    pub side: u32,
}

impl ImpactCounts {
    /// All contacts.
    pub fn total(&self) -> u32 {
        self.rear_end + self.front + self.side
    }

    fn add(&mut self, i: Impact) {
        match i {
            Impact::RearEnd => self.rear_end += 1,
            Impact::Front => self.front += 1,
            Impact::Side => self.side += 1,
        }
    }
}

/// Collisions by what was hit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CollisionCounts {
    /// With obstacles (vehicles halted by a stop).
    pub obstacle: ImpactCounts,
    /// With SUMO-driven vehicles.
    pub vehicle: ImpactCounts,
    /// With other egos.
    pub ego: ImpactCounts,
}

/// What the other party of a contact is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Other {
    /// A vehicle halted by a stop.
    Obstacle,
    /// A SUMO-driven vehicle.
    Vehicle,
    /// Another ego.
    Ego,
}

/// Where `other` lies as seen from `me`: 0 front, 1 rear, 2 side (by the bearing of its
/// centre against my own half extents).
fn sector(me: &Body, other: &Body) -> u8 {
    let (s, c) = me.psi.sin_cos();
    let (dx, dy) = (other.x - me.x, other.y - me.y);
    let (a, cr) = (dx * c + dy * s, -dx * s + dy * c);
    let (na, nc) = (a / (0.5 * me.length), cr.abs() / (0.5 * me.width));
    if na.abs() >= nc {
        if a >= 0.0 {
            0
        } else {
            1
        }
    } else {
        2
    }
}

/// The impact of a contact from both bodies at first contact.
pub fn classify_impact(a: &Body, b: &Body) -> Impact {
    match (sector(a, b), sector(b, a)) {
        (0, 1) | (1, 0) => Impact::RearEnd,
        (0, 0) => Impact::Front,
        _ => Impact::Side,
    }
}

/// A SUMO vehicle near a watched one, as the co-simulation reads it for the overtaking and
/// follower measures: its stable handle, its body (model frame) and the speed change SUMO gave
/// it since the previous read (m/s; NaN when it was not in the previous read).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Stable handle of the vehicle.
    pub handle: usize,
    /// Its body (centre, heading, speed, size).
    pub body: Body,
    /// Speed change since the previous read (m/s), NaN when not read then.
    pub dv: f64,
}

/// A SUMO contact as the loop sees it at first contact, for [`MetricsTracker::contact_at`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactInfo {
    /// What was hit.
    pub kind: Other,
    /// The impact, from the geometry (None when unknown).
    pub impact: Option<Impact>,
    /// SUMO named this car the collider.
    pub collider: bool,
    /// This car's and the other's bodies at the step of the record, when both are known.
    pub bodies: Option<(Body, Body)>,
}

/// Lateral speed above which a vehicle counts as moving across (m/s).
const LATERAL_MOVE: f64 = 0.2;
/// How far around the car the overtaking and follower measures look (m, centre to centre).
pub const TRAFFIC_RADIUS: f64 = 60.0;

/// Where a vehicle stands relative to the car for the overtaking count.
#[derive(Debug, Clone, Copy, Default)]
struct Passing {
    /// Seen wholly ahead since it was last wholly behind.
    was_ahead: bool,
    /// Sign of the station difference (other - car) at the last observation.
    ahead_of_centre: bool,
    /// The car was faster at the last crossing of the centres, and beside it.
    faster_at_cross: bool,
    /// Already counted.
    counted: bool,
}

/// Gathers [`DriverMetrics`] for one vehicle.
#[derive(Debug, Clone)]
pub struct MetricsTracker {
    length: f64,
    width: f64,
    dt: f64,
    half_lane: f64,
    road_left: f64,
    road_right: f64,
    /// The paved road per station, where the lane count changes along the route.
    road_profile: Option<Arc<RoadProfile>>,
    target_speed: f64,
    radius: f64,
    obstacles: Vec<[f64; 2]>,
    course_length: f64,
    depart_time: Option<f64>,
    finish_time: Option<f64>,
    steps: u64,
    distance: f64,
    sum_lat2: f64,
    sum_dv: f64,
    /// The road's lanes (centre lines along the route), right to left; empty: the course only.
    lanes: Vec<Arc<Course>>,
    /// Index into `lanes` of the lane the centre is on.
    current_lane: Option<usize>,
    /// The lane the centre is on at the next observation, found by the caller
    /// ([`MetricsTracker::set_lane`]).
    lane_hint: Option<usize>,
    /// The corners-outside episode going on: lane it began in, steps, largest excursion.
    out_of_lane: Option<(usize, u64, f64)>,
    lane_departures: u32,
    lane_departure_steps: u64,
    lane_changes: u32,
    max_excursion: f64,
    /// The last observation was on the road (SUMO's lane id and the centre within the road).
    on_road_now: bool,
    road: Episodes,
    sumo_offroad: Episodes,
    geo: Vec<Episodes>,
    min_clearance: Vec<f64>,
    min_centre_clearance: Vec<f64>,
    /// Other vehicle id -> (last step in contact, other is an ego).
    contacts: HashMap<String, u64>,
    sumo_collisions: u32,
    sumo_ego_contacts: u32,
    collisions: CollisionCounts,
    time_gaps: Vec<f64>,
    max_position_error: f64,
    max_heading_error: f64,
    /// Lateral positions on straights while keeping the lane: count, sum, sum of squares.
    sdlp: (u64, f64, f64),
    /// The same of the out-of-lane episode going on: they count once it ends in the lane it
    /// began in (a weave), not if it ends in another (a lane change).
    sdlp_pending: (u64, f64, f64),
    /// Whether the driver keeps its lane this step (see [`MetricsTracker::set_keeping`]).
    keeping: bool,
    /// Step of the last lane change (corners back inside another lane).
    last_change_step: Option<u64>,
    /// The road's heading at the car's last station (rad), once traffic was observed.
    road_heading: Option<f64>,
    standstill_steps: u64,
    emergency_brakes: u32,
    pull_outs: u32,
    /// What the reflex did in the previous step.
    reaction: Option<Reaction>,
    /// Per vehicle handle: where it stood relative to the car (overtakes).
    passing: HashMap<usize, Passing>,
    overtakes: u32,
    /// Hardest follower braking seen (m/s²), once any follower was seen.
    follower_decel: Option<f64>,
    /// The car's target lane (index into `lanes`), when its driver has one.
    target_lane: Option<usize>,
    collisions_caused: u32,
    collisions_suffered: u32,
    /// The centre's offset from the course's centre line at the last observation.
    prev_lateral: Option<f64>,
    /// The sway going on.
    sway: Option<Sway>,
    /// The lane changes' sways ended so far: (duration, peak lateral speed, peak heading).
    lane_change_sways: Vec<(f64, f64, f64)>,
}

/// Two sums (count, sum, sum of squares) as one.
fn merge(a: (u64, f64, f64), b: (u64, f64, f64)) -> (u64, f64, f64) {
    (a.0 + b.0, a.1 + b.1, a.2 + b.2)
}

/// Curvature below which a stretch counts as straight for the SDLP (1/m).
const STRAIGHT_CURVATURE: f64 = 1.0 / 2000.0;
/// Steps after a lane change that the SDLP leaves out (3 s at 0.1 s).
const SETTLE_STEPS: u64 = 30;

impl MetricsTracker {
    /// A tracker for a `length x width` car on `course`, observed every `dt` seconds; the
    /// paved road reaches `road.0` m left and `road.1` m right of the lane centre line.
    pub fn new(course: &Course, length: f64, width: f64, dt: f64, road: (f64, f64)) -> Self {
        let n = course.obstacles().len();
        Self {
            length,
            width,
            dt,
            half_lane: 0.5 * course.lane_width(),
            road_left: road.0,
            road_right: road.1,
            road_profile: None,
            target_speed: course.target_speed(),
            radius: 0.5 * course.obstacle_diameter(),
            obstacles: course.obstacles().to_vec(),
            course_length: course.length(),
            depart_time: None,
            finish_time: None,
            steps: 0,
            distance: 0.0,
            sum_lat2: 0.0,
            sum_dv: 0.0,
            lanes: Vec::new(),
            current_lane: None,
            lane_hint: None,
            out_of_lane: None,
            lane_departures: 0,
            lane_departure_steps: 0,
            lane_changes: 0,
            max_excursion: 0.0,
            on_road_now: false,
            road: Episodes::default(),
            sumo_offroad: Episodes::default(),
            geo: vec![Episodes::default(); n],
            min_clearance: vec![f64::INFINITY; n],
            min_centre_clearance: vec![f64::INFINITY; n],
            contacts: HashMap::new(),
            sumo_collisions: 0,
            sumo_ego_contacts: 0,
            collisions: CollisionCounts::default(),
            time_gaps: Vec::new(),
            max_position_error: 0.0,
            max_heading_error: 0.0,
            sdlp: (0, 0.0, 0.0),
            sdlp_pending: (0, 0.0, 0.0),
            keeping: true,
            last_change_step: None,
            road_heading: None,
            standstill_steps: 0,
            emergency_brakes: 0,
            pull_outs: 0,
            reaction: None,
            passing: HashMap::new(),
            overtakes: 0,
            follower_decel: None,
            target_lane: None,
            collisions_caused: 0,
            collisions_suffered: 0,
            prev_lateral: None,
            sway: None,
            lane_change_sways: Vec::new(),
        }
    }

    /// Tells the tracker the driver's desired speed from this observation on (m/s; by
    /// default the course's target speed): the speed error is measured against it.
    pub fn set_target_speed(&mut self, v: f64) {
        self.target_speed = v;
    }

    /// Tells the tracker the lane (index into the road's lanes of
    /// [`MetricsTracker::with_lanes`]) that the driver is heading for, for the follower
    /// measure; `None`: the lane it is on.
    pub fn set_target_lane(&mut self, lane: Option<usize>) {
        self.target_lane = lane;
    }

    /// Tells the tracker what the emergency-braking reflex did to the car this step, if
    /// anything; a step that starts a run of braking steps counts one intervention, and one
    /// that starts a run of pulling-out steps one pull-out.
    pub fn set_reaction(&mut self, reaction: Option<Reaction>) {
        let kind = |r: Option<Reaction>| r.map(|r| std::mem::discriminant(&r));
        if reaction.is_some() && kind(reaction) != kind(self.reaction) {
            match reaction {
                Some(Reaction::Brake(_)) => self.emergency_brakes += 1,
                Some(Reaction::PullOut { .. }) => self.pull_outs += 1,
                None => {}
            }
        }
        self.reaction = reaction;
    }

    /// Tells the tracker whether the driver means to keep its lane from this step on (a
    /// risk-field ego whose target lane is the one it is in); `false` leaves the steps out of
    /// the SDLP. Built-in drivers are taken as keeping it whenever no corner is outside it.
    pub fn set_keeping(&mut self, keeping: bool) {
        self.keeping = keeping;
    }

    /// Tells the tracker which of its lanes the centre is on at the next observation (the
    /// nearest centre line, as the caller found it: [`riskfield_model::Road::locate`]), so
    /// that it does not look the lanes up again.
    pub fn set_lane(&mut self, lane: usize) {
        self.lane_hint = Some(lane);
    }

    /// Measures lane departures against the road's `lanes` (each lane's centre line along the
    /// route, as courses) instead of the course alone: see the module docs.
    pub fn with_lanes(mut self, lanes: Vec<Arc<Course>>) -> Self {
        self.lanes = lanes;
        self
    }

    /// Judges road departures against the paved road per station of `profile` (relative to
    /// the course's centre line) instead of the constant extent given to
    /// [`MetricsTracker::new`]; `None` keeps that one.
    pub fn with_road_profile(mut self, profile: Option<Arc<RoadProfile>>) -> Self {
        self.road_profile = profile;
        self
    }

    /// The paved road (left, right) of the course's centre line at `station`.
    fn road_at(&self, station: f64) -> (f64, f64) {
        match &self.road_profile {
            Some(p) => p.at(station),
            None => (self.road_left, self.road_right),
        }
    }

    /// Whether the last observation was on the road: SUMO mapped the car onto a lane and its
    /// centre lies within the paved road.
    pub fn on_road_now(&self) -> bool {
        self.on_road_now
    }

    /// Observes the car centre `(x, y)`, heading `psi`, speed `v` at time `t`; `on_road` is
    /// SUMO's view (lane id not `""`). Returns the centre's station along the course.
    #[allow(clippy::too_many_arguments)]
    pub fn observe(
        &mut self,
        course: &Course,
        t: f64,
        x: f64,
        y: f64,
        psi: f64,
        v: f64,
        on_road: bool,
    ) -> f64 {
        if self.depart_time.is_none() {
            self.depart_time = Some(t);
        }
        self.steps += 1;
        let near = course.nearest(x, y);
        self.distance = self.distance.max(near.station);
        self.sum_dv += (v - self.target_speed).abs();
        let fp = Footprint {
            x,
            y,
            psi,
            length: self.length,
            width: self.width,
        };
        let mut off_road = false;
        for c in fp.corners() {
            let n = course.nearest(c[0], c[1]);
            // Beyond either end of the centre line the road is not defined.
            if n.station > 0.0 && n.station < self.course_length {
                let (left, right) = self.road_at(n.station);
                off_road |= n.lateral > left || n.lateral < -right;
            }
        }
        let (left, right) = self.road_at(near.station);
        self.on_road_now = on_road && near.lateral <= left && near.lateral >= -right;
        // The lane the centre is on, and how far a corner lies beyond it.
        let (lane_index, lane) = match self.lanes.len() {
            0 => (0, course),
            n => {
                let k = match self.lane_hint.take().filter(|&k| k < n) {
                    Some(k) => k,
                    None => (0..n)
                        .min_by(|&a, &b| {
                            self.lanes[a]
                                .distance_to_centerline(x, y)
                                .total_cmp(&self.lanes[b].distance_to_centerline(x, y))
                        })
                        .expect("lanes"),
                };
                (k, &*self.lanes[k])
            }
        };
        let (half_lane, lane_length) = if self.lanes.is_empty() {
            (self.half_lane, self.course_length)
        } else {
            (0.5 * lane.lane_width(), lane.length())
        };
        let mut excursion = f64::NEG_INFINITY;
        for c in fp.corners() {
            let n = lane.nearest(c[0], c[1]);
            // Beyond either end of the centre line the lane is not defined.
            if n.station > 0.0 && n.station < lane_length {
                excursion = excursion.max(n.distance - half_lane);
            }
        }
        // RMS offset and SDLP against the lane the car is on.
        let in_lane = lane.nearest(x, y);
        self.sum_lat2 += in_lane.distance * in_lane.distance;
        let settled = self
            .last_change_step
            .is_none_or(|s| self.steps > s + SETTLE_STEPS);
        let mut sample = None;
        if self.keeping && settled && in_lane.station > 0.0 && in_lane.station < lane_length {
            let (lo, hi) = (
                (in_lane.station - 20.0).max(0.0),
                (in_lane.station + 20.0).min(lane_length),
            );
            let kappa =
                crate::convert::heading_difference(lane.point_at(hi).1, lane.point_at(lo).1)
                    / (hi - lo).max(1.0);
            if kappa < STRAIGHT_CURVATURE {
                sample = Some(in_lane.lateral);
            }
        }
        let add = |acc: &mut (u64, f64, f64), n: f64| *acc = (acc.0 + 1, acc.1 + n, acc.2 + n * n);
        self.observe_sway(course, &near, psi, lane_index);
        let began_in = self.current_lane.unwrap_or(lane_index);
        if excursion > 0.0 {
            let e = self.out_of_lane.get_or_insert((began_in, 0, 0.0));
            e.1 += 1;
            e.2 = e.2.max(excursion);
            if let Some(n) = sample {
                add(&mut self.sdlp_pending, n);
            }
        } else if let Some(e) = self.out_of_lane.take() {
            if e.0 != lane_index {
                self.last_change_step = Some(self.steps);
            }
            self.close_out_of_lane(e, lane_index);
        } else if lane_index != began_in {
            // Into another lane without a corner ever outside (a jump): a lane change too.
            self.lane_changes += 1;
            self.last_change_step = Some(self.steps);
        }
        if let (Some(n), true) = (sample, excursion <= 0.0) {
            add(&mut self.sdlp, n);
        }
        self.current_lane = Some(lane_index);
        self.road.update(off_road);
        self.sumo_offroad.update(!on_road);
        for (k, o) in self.obstacles.iter().enumerate() {
            let cl = fp.clearance_to_disc(o[0], o[1], self.radius);
            self.geo[k].update(cl <= 0.0);
            self.min_clearance[k] = self.min_clearance[k].min(cl);
            let cc = (x - o[0]).hypot(y - o[1]) - self.radius;
            self.min_centre_clearance[k] = self.min_centre_clearance[k].min(cc);
        }
        near.station
    }

    /// The lane changes' sways: the centre's motion across the course (`near`, its nearest
    /// point) since the last observation, heading `psi`, now in lane `lane_index`.
    fn observe_sway(
        &mut self,
        course: &Course,
        near: &riskfield_model::Nearest,
        psi: f64,
        lane_index: usize,
    ) {
        let crossed = self.current_lane.is_some_and(|k| k != lane_index);
        let v_lat = self.prev_lateral.map(|p| (near.lateral - p) / self.dt);
        self.prev_lateral = Some(near.lateral);
        match v_lat.filter(|v| v.abs() >= SWAY_SPEED) {
            Some(v) => {
                let left = v > 0.0;
                if self.sway.is_some_and(|w| w.left != left) {
                    self.close_sway();
                }
                let (c, s) = course.segment_direction(near.segment);
                let heading = crate::convert::heading_difference(psi, s.atan2(c));
                let w = self.sway.get_or_insert(Sway {
                    steps: 0,
                    left,
                    peak_speed: 0.0,
                    peak_heading: 0.0,
                    crossed: false,
                });
                w.steps += 1;
                w.peak_speed = w.peak_speed.max(v.abs());
                w.peak_heading = w.peak_heading.max(heading);
                w.crossed |= crossed;
            }
            None => {
                if let (true, Some(w)) = (crossed, self.sway.as_mut()) {
                    w.crossed = true;
                }
                self.close_sway();
            }
        }
    }

    fn close_sway(&mut self) {
        if let Some(c) = self.sway.take().and_then(|w| w.change(self.dt)) {
            self.lane_change_sways.push(c);
        }
    }

    /// Ends an out-of-lane episode `(began in, steps, largest excursion)` in lane `now`.
    fn close_out_of_lane(&mut self, e: (usize, u64, f64), now: usize) {
        let pending = std::mem::take(&mut self.sdlp_pending);
        if e.0 == now {
            self.sdlp = merge(self.sdlp, pending);
        }
        let (lane_changes, departures, steps, max) = Self::tally(e, now);
        self.lane_changes += lane_changes;
        self.lane_departures += departures;
        self.lane_departure_steps += steps;
        self.max_excursion = self.max_excursion.max(max);
    }

    /// What an out-of-lane episode ending in lane `now` adds: (lane changes, departures,
    /// departure steps, excursion).
    fn tally(e: (usize, u64, f64), now: usize) -> (u32, u32, u64, f64) {
        if e.0 != now {
            (1, 0, 0, 0.0)
        } else {
            (0, 1, e.1, e.2)
        }
    }

    /// Records that SUMO reported a contact with vehicle `other` at step `step` (either as
    /// collider or victim). Both orders and consecutive steps fold into one collision.
    pub fn sumo_contact(&mut self, other: &str, other_is_ego: bool, step: u64) {
        let kind = if other_is_ego {
            Other::Ego
        } else {
            Other::Vehicle
        };
        self.contact(other, kind, None, step);
    }

    /// Records a SUMO contact with `other` of kind `kind`; `impact` classifies it from the
    /// geometry at first contact (counted as a side contact when unknown). Both orders and
    /// consecutive steps fold into one collision. Who caused it is judged from SUMO's order
    /// alone (see [`MetricsTracker::contact_at`] for the full judgement).
    pub fn contact(&mut self, other: &str, kind: Other, impact: Option<Impact>, step: u64) {
        self.contact_at(
            other,
            ContactInfo {
                kind,
                impact,
                collider: false,
                bodies: None,
            },
            step,
        );
    }

    /// [`MetricsTracker::contact`] with SUMO's collider/victim order and both bodies, from
    /// which a new collision with a SUMO-driven vehicle or an obstacle is counted as caused or
    /// suffered (see the module docs).
    pub fn contact_at(&mut self, other: &str, c: ContactInfo, step: u64) {
        // Once SUMO has recorded a collision of this pair it counts no more: under
        // `--collision.action warn` the two drive on through each other, and SUMO may report
        // the same crash again after a gap of a few steps.
        let new_episode = !self.contacts.contains_key(other);
        self.contacts.insert(other.to_owned(), step);
        if new_episode {
            if c.kind == Other::Ego {
                self.sumo_ego_contacts += 1;
            } else {
                self.sumo_collisions += 1;
                if self.caused(&c) {
                    self.collisions_caused += 1;
                } else {
                    self.collisions_suffered += 1;
                }
            }
            let impact = c.impact.unwrap_or(Impact::Side);
            match c.kind {
                Other::Obstacle => self.collisions.obstacle.add(impact),
                Other::Vehicle => self.collisions.vehicle.add(impact),
                Other::Ego => self.collisions.ego.add(impact),
            }
        }
    }

    /// Whether this car caused contact `c` (see the module docs).
    fn caused(&self, c: &ContactInfo) -> bool {
        if c.kind == Other::Obstacle {
            return true;
        }
        // Lateral speeds towards each other, against the road's heading at the car.
        let (mine, theirs) = c.bodies.map_or((0.0, 0.0), |(me, other)| {
            let h = self.road_heading.unwrap_or(me.psi);
            let (s, co) = h.sin_cos();
            // Positive when the other lies to the car's left.
            let side = (-(other.x - me.x) * s + (other.y - me.y) * co).signum();
            let lat = |b: &Body| b.v * (b.psi - h).sin();
            (side * lat(&me), -side * lat(&other))
        });
        if theirs > LATERAL_MOVE && theirs > mine {
            return false;
        }
        let recent_change = self
            .last_change_step
            .is_some_and(|s| self.steps <= s + SETTLE_STEPS);
        mine > LATERAL_MOVE || self.out_of_lane.is_some() || recent_change || c.collider
    }

    /// Observes the SUMO vehicles near the car (`others`: SUMO-driven and halted vehicles, not
    /// egos) for the overtaking count and the follower's braking; `me` is the car's body. Call
    /// it once per step after [`MetricsTracker::observe`].
    pub fn observe_traffic(&mut self, course: &Course, me: &Body, others: &[Neighbour]) {
        let near = course.nearest(me.x, me.y);
        let (c, s) = course.segment_direction(near.segment);
        let h = s.atan2(c);
        self.road_heading = Some(h);
        // The target lane, when it is not the one the car is on.
        let target = self
            .target_lane
            .filter(|&k| Some(k) != self.current_lane)
            .and_then(|k| self.lanes.get(k));
        // The nearest vehicle behind in the car's lateral band, and in its target lane:
        // (gap, speed change).
        let mut followers: [Option<(f64, f64)>; 2] = [None, None];
        for o in others {
            let b = &o.body;
            if (b.x - me.x).powi(2) + (b.y - me.y).powi(2) > TRAFFIC_RADIUS * TRAFFIC_RADIUS {
                continue;
            }
            // The car's way, on the paved road.
            if (b.psi - h).cos() <= 0.0 {
                continue;
            }
            let n = course.nearest(b.x, b.y);
            let (left, right) = self.road_at(n.station);
            if n.lateral > left || n.lateral < -right {
                continue;
            }
            let ds = n.station - near.station;
            let half = 0.5 * (self.length + b.length);
            let p = self.passing.entry(o.handle).or_default();
            let ahead = ds > 0.0;
            if p.ahead_of_centre && !ahead {
                // Passed beside it, not through it (under `--collision.action warn` a car
                // that runs into another drives on through it).
                let beside = (n.lateral - near.lateral).abs() >= 0.5 * (self.width + b.width);
                p.faster_at_cross = me.v > b.v && beside;
            }
            p.ahead_of_centre = ahead;
            if ds > half {
                p.was_ahead = true;
            } else if ds < -half {
                if p.was_ahead && p.faster_at_cross && !p.counted {
                    p.counted = true;
                    self.overtakes += 1;
                }
                p.was_ahead = false;
            }
            let gap = -ds - half;
            if ds >= 0.0 || gap <= -0.5 * self.length {
                continue;
            }
            let band = (n.lateral - near.lateral).abs() < 0.5 * (self.width + b.width);
            let in_target =
                target.is_some_and(|l| l.distance_to_centerline(b.x, b.y) < 0.5 * l.lane_width());
            for (k, on) in [band, in_target].into_iter().enumerate() {
                if on && followers[k].is_none_or(|f| gap < f.0) {
                    followers[k] = Some((gap, o.dv));
                }
            }
        }
        for (_, dv) in followers.into_iter().flatten() {
            let decel = if dv.is_finite() {
                (-dv / self.dt).max(0.0)
            } else {
                0.0
            };
            self.follower_decel = Some(self.follower_decel.unwrap_or(0.0).max(decel));
        }
    }

    /// Records the time gap to the leader among `scene` (the road users and obstacles near
    /// the car centred at `(x, y)` with speed `v`).
    /// Also counts the step as a standstill when the car is below 0.5 m/s without a stopped
    /// body within 20 m ahead in its lane.
    pub fn observe_leader(&mut self, course: &Course, x: f64, y: f64, v: f64, scene: &Scene) {
        if !(0.5..1.0).contains(&v) {
            let me = course.nearest(x, y);
            let (mut best, mut best_v) = (f64::INFINITY, 0.0);
            for b in scene.users().iter().chain(scene.obstacles()) {
                let n = course.nearest(b.x, b.y);
                if (n.lateral - me.lateral).abs() >= 0.5 * (self.width + b.width) {
                    continue;
                }
                let gap = n.station - me.station - 0.5 * (self.length + b.length);
                if n.station > me.station && gap < best {
                    (best, best_v) = (gap, b.v);
                }
            }
            if v >= 1.0 && best < 150.0 {
                self.time_gaps.push(best.max(0.0) / v);
            }
            if v < 0.5 && !(best < 20.0 && best_v < 0.5) {
                self.standstill_steps += 1;
            }
        }
    }

    /// Records the difference between what SUMO reported and the model state.
    pub fn placement_error(&mut self, position: f64, heading: f64) {
        self.max_position_error = self.max_position_error.max(position);
        self.max_heading_error = self.max_heading_error.max(heading);
    }

    /// Marks the course as finished at the last observation. The time to finish counts
    /// steps (`(observations - 1) * dt`), so it does not depend on the departure time.
    pub fn finish(&mut self) {
        if self.finish_time.is_none() {
            self.finish_time = Some(self.steps.saturating_sub(1) as f64 * self.dt);
        }
    }

    /// Marks the course as finished one step after the last observation (the vehicle left
    /// the network during the step).
    pub fn finish_after_step(&mut self) {
        if self.finish_time.is_none() {
            self.finish_time = Some(self.steps as f64 * self.dt);
        }
    }

    /// Whether [`MetricsTracker::finish`] was called.
    pub fn is_finished(&self) -> bool {
        self.finish_time.is_some()
    }

    /// Time of the first observation, if any.
    pub fn depart_time(&self) -> Option<f64> {
        self.depart_time
    }

    /// The metrics so far.
    pub fn metrics(&self) -> DriverMetrics {
        let n = self.steps.max(1) as f64;
        let fin = |v: &Vec<f64>| {
            v.iter()
                .map(|&c| if c.is_finite() { c } else { f64::MAX })
                .collect()
        };
        // An episode still going on counts as it stands.
        let open = self.out_of_lane.map_or((0, 0, 0, 0.0), |e| {
            Self::tally(e, self.current_lane.unwrap_or(e.0))
        });
        // A lane change under way counts as it stands.
        let mut sways = self.lane_change_sways.clone();
        sways.extend(self.sway.and_then(|w| w.change(self.dt)));
        let mut times: Vec<f64> = sways.iter().map(|c| c.0).collect();
        times.sort_by(f64::total_cmp);
        let peak = |f: fn(&(f64, f64, f64)) -> f64| sways.iter().map(f).reduce(f64::max);
        DriverMetrics {
            finished: self.finish_time.is_some(),
            time_to_finish: self.finish_time,
            driven_time: self.steps as f64 * self.dt,
            distance: self.distance,
            sumo_collisions: self.sumo_collisions,
            sumo_ego_contacts: self.sumo_ego_contacts,
            geometric_collisions: self.geo.iter().map(|e| e.count).sum(),
            obstacle_hits: self.geo.iter().map(|e| e.count).collect(),
            lane_departures: self.lane_departures + open.1,
            lane_changes: self.lane_changes + open.0,
            median_lane_change_time: quantile_of(&times, 0.5),
            min_lane_change_time: times.first().copied(),
            max_lane_change_lateral_speed: peak(|c| c.1),
            max_lane_change_heading: peak(|c| c.2),
            lane_departure_time: (self.lane_departure_steps + open.2) as f64 * self.dt,
            max_lane_excursion: self.max_excursion.max(open.3).max(0.0),
            road_departures: self.road.count,
            road_departure_time: self.road.steps as f64 * self.dt,
            sumo_offroad: self.sumo_offroad.count,
            sumo_offroad_time: self.sumo_offroad.steps as f64 * self.dt,
            min_clearance: fin(&self.min_clearance),
            min_centre_clearance: fin(&self.min_centre_clearance),
            rms_lateral_offset: (self.sum_lat2 / n).sqrt(),
            mean_speed_error: self.sum_dv / n,
            max_position_error: self.max_position_error,
            max_heading_error: self.max_heading_error,
            collisions: self.collisions,
            sdlp: {
                // An excursion still going on counts as a weave if it is in its own lane.
                let weave = self
                    .out_of_lane
                    .is_some_and(|e| Some(e.0) == self.current_lane);
                let sdlp = if weave {
                    merge(self.sdlp, self.sdlp_pending)
                } else {
                    self.sdlp
                };
                (sdlp.0 >= 100).then(|| {
                    let (k, m) = (sdlp.0 as f64, sdlp.1 / sdlp.0 as f64);
                    (sdlp.2 / k - m * m).max(0.0).sqrt()
                })
            },
            standstill_time: self.standstill_steps as f64 * self.dt,
            overtakes: self.overtakes,
            max_follower_decel: self.follower_decel,
            collisions_caused: self.collisions_caused,
            collisions_suffered: self.collisions_suffered,
            emergency_brakes: self.emergency_brakes,
            pull_outs: self.pull_outs,
            median_time_gap: quantile_of(&self.time_gaps, 0.5),
            p05_time_gap: quantile_of(&self.time_gaps, 0.05),
            following_steps: self.time_gaps.len() as u64,
            ssm: None,
            steps: self.steps,
        }
    }
}

/// The `q` quantile (linear between order statistics, as numpy's default), None when empty.
fn quantile_of(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let h = (s.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    Some(s[lo] + (s[hi] - s[lo]) * (h - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use riskfield_model::CourseFile;

    fn straight() -> Course {
        Course::new(CourseFile::new(
            vec![[0.0, 0.0], [200.0, 0.0]],
            vec![[100.0, 0.0]],
        ))
        .unwrap()
    }

    #[test]
    fn impacts_are_classified_from_the_geometry() {
        let car = |x: f64, y: f64, psi: f64| Body::new(x, y, psi, 10.0, 4.5, 1.8);
        // Behind and in line: rear-end, whichever is asked first.
        assert_eq!(
            classify_impact(&car(0.0, 0.0, 0.0), &car(4.4, 0.1, 0.0)),
            Impact::RearEnd
        );
        assert_eq!(
            classify_impact(&car(4.4, 0.1, 0.0), &car(0.0, 0.0, 0.0)),
            Impact::RearEnd
        );
        // Head-on.
        assert_eq!(
            classify_impact(&car(0.0, 0.0, 0.0), &car(4.4, 0.0, std::f64::consts::PI)),
            Impact::Front
        );
        // Alongside, and a T-bone.
        assert_eq!(
            classify_impact(&car(0.0, 0.0, 0.0), &car(1.0, 1.7, 0.0)),
            Impact::Side
        );
        assert_eq!(
            classify_impact(
                &car(0.0, 0.0, 0.0),
                &car(3.1, 0.0, std::f64::consts::FRAC_PI_2)
            ),
            Impact::Side
        );
        // A car's front into a tire standing along the lane.
        let tire = Body::new(2.4, 0.0, 0.0, 0.0, 0.3, 0.3);
        assert_eq!(classify_impact(&car(0.0, 0.0, 0.0), &tire), Impact::RearEnd);
    }

    #[test]
    fn contacts_count_by_kind_once_per_episode() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        m.contact("tire0", Other::Obstacle, Some(Impact::RearEnd), 5);
        m.contact("tire0", Other::Obstacle, Some(Impact::RearEnd), 6);
        m.contact("car", Other::Vehicle, Some(Impact::Side), 6);
        m.contact("car", Other::Vehicle, Some(Impact::RearEnd), 9);
        m.contact("e2", Other::Ego, None, 9);
        let k = m.metrics().collisions;
        // The car's second contact (step 9) is the same pair: not counted again.
        assert_eq!(
            (
                k.obstacle.rear_end,
                k.vehicle.side,
                k.vehicle.rear_end,
                k.ego.side
            ),
            (1, 1, 0, 1)
        );
        assert_eq!(m.metrics().sumo_collisions, 2);
        assert_eq!(m.metrics().sumo_ego_contacts, 1);
    }

    #[test]
    fn time_gap_to_the_leader_in_the_lane() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        let mut scene = Scene::new();
        // 20 m ahead (front to rear) in the lane; a closer one in the next lane is not a leader.
        scene
            .push_user(Body::new(30.0 + 4.5, 0.2, 0.0, 10.0, 4.5, 1.8))
            .unwrap();
        scene
            .push_user(Body::new(20.0, 3.0, 0.0, 10.0, 4.5, 1.8))
            .unwrap();
        m.observe_leader(&c, 10.0, 0.0, 10.0, &scene);
        m.observe_leader(&c, 10.0, 0.0, 20.0, &scene);
        m.observe_leader(&c, 10.0, 0.0, 0.5, &scene);
        let r = m.metrics();
        assert_eq!(r.following_steps, 2);
        assert!(
            (r.median_time_gap.unwrap() - 1.5).abs() < 1e-9,
            "{:?}",
            r.median_time_gap
        );
    }

    #[test]
    fn straight_through_hits_once_and_stays_in_lane() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        for k in 0..90 {
            let x = 5.0 + 2.0 * k as f64;
            m.observe(&c, k as f64 * 0.1, x, 0.0, 0.0, 20.0, true);
        }
        let r = m.metrics();
        assert_eq!(r.geometric_collisions, 1);
        assert_eq!(r.obstacle_hits, vec![1]);
        assert_eq!(r.lane_departures, 0);
        assert!(r.min_clearance[0] < 0.0);
        assert!(r.rms_lateral_offset < 1e-9);
        assert_eq!(r.mean_speed_error, 0.0);
    }

    #[test]
    fn swerve_is_one_lane_departure_with_its_excursion() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        // 20 steps at 1.5 m to the left: corners at 2.4 m, 0.9 m beyond the 1.5 m boundary.
        for k in 0..60 {
            let y = if (20..40).contains(&k) { 1.5 } else { 0.0 };
            m.observe(&c, k as f64 * 0.1, 10.0 + k as f64, y, 0.0, 18.0, k < 30);
        }
        let r = m.metrics();
        assert_eq!(r.lane_departures, 1);
        assert!((r.lane_departure_time - 2.0).abs() < 1e-9);
        assert!((r.max_lane_excursion - 0.9).abs() < 1e-9);
        // 1.5 m left: corners at 2.4 m, still on the 4.5 m-left road; SUMO said off for 3 s.
        assert_eq!(r.road_departures, 0);
        assert_eq!(r.sumo_offroad, 1);
        assert!((r.sumo_offroad_time - 3.0).abs() < 1e-9);
        assert!((r.mean_speed_error - 2.0).abs() < 1e-12);
        assert_eq!(r.geometric_collisions, 0);
    }

    /// A 400 m straight lane centred at `y` (3 m wide).
    fn lane(y: f64) -> Arc<Course> {
        Arc::new(Course::new(CourseFile::new(vec![[0.0, y], [400.0, y]], vec![])).unwrap())
    }

    /// The SDLP counts a weave whose corners leave the lane and come back (it is not cut off
    /// at the lane's edge), and leaves out a lane change.
    #[test]
    fn the_sdlp_counts_weaves_out_of_the_lane_and_leaves_out_lane_changes() {
        let long =
            Course::new(CourseFile::new(vec![[0.0, 0.0], [2000.0, 0.0]], Vec::new())).unwrap();
        let left = Arc::new(
            Course::new(CourseFile::new(vec![[0.0, 3.0], [2000.0, 3.0]], Vec::new())).unwrap(),
        );
        let lanes = vec![Arc::new(long.clone()), left];
        // 0.9 m either side (a corner 0.3 m out of the 3 m lane at each peak), 15 s.
        let weave = |k: usize| 0.9 * (k as f64 * 0.1).sin();
        let mut m = MetricsTracker::new(&long, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes.clone());
        let (mut sum, mut sq) = (0.0, 0.0);
        for k in 0..150 {
            let y = weave(k);
            m.observe(
                &long,
                k as f64 * 0.1,
                10.0 + 2.0 * k as f64,
                y,
                0.0,
                20.0,
                true,
            );
            (sum, sq) = (sum + y, sq + y * y);
        }
        let r = m.metrics();
        assert!(r.lane_departures > 0);
        let sd = (sq / 150.0 - (sum / 150.0).powi(2)).sqrt();
        assert!((r.sdlp.unwrap() - sd).abs() < 1e-9, "{:?} vs {sd}", r.sdlp);
        // Steady for 15 s, then over into the left lane for good: only the steady part counts.
        let mut m = MetricsTracker::new(&long, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes);
        for k in 0..200 {
            let y = if k < 150 {
                0.1 * (k % 2) as f64
            } else {
                (0.1 * (k - 150) as f64).min(3.0)
            };
            // The driver aims at the left lane from step 150 on (as the loop tells it).
            m.set_keeping(k < 150);
            m.observe(
                &long,
                k as f64 * 0.1,
                10.0 + 2.0 * k as f64,
                y,
                0.0,
                20.0,
                true,
            );
        }
        let r = m.metrics();
        assert_eq!((r.lane_changes, r.lane_departures), (1, 0));
        assert!((r.sdlp.unwrap() - 0.05).abs() < 0.01, "{:?}", r.sdlp);
    }

    #[test]
    fn a_lane_change_is_not_a_departure_but_a_drift_and_back_is() {
        // Into the left lane (3 m over) in 3 s, 3 s there; then half a lane over and back.
        let path = |k: usize| -> f64 {
            match k {
                0..=29 => 3.0 * k as f64 / 30.0,
                30..=59 => 3.0,
                60..=69 => 3.0 + 1.2 * (k - 60) as f64 / 10.0,
                70..=79 => 4.2 - 1.2 * (k - 70) as f64 / 10.0,
                _ => 3.0,
            }
        };
        let run = |lanes: Vec<Arc<Course>>| {
            let c = straight();
            let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes);
            for k in 0..100 {
                m.observe(
                    &c,
                    k as f64 * 0.1,
                    10.0 + 2.0 * k as f64,
                    path(k),
                    0.0,
                    20.0,
                    true,
                );
            }
            m.metrics()
        };
        let r = run(vec![lane(0.0), lane(3.0)]);
        assert_eq!((r.lane_changes, r.lane_departures), (1, 1), "{r:?}");
        // Only the drift counts: corners at most 1.2 + 0.9 m from the left lane's centre.
        assert!(
            (r.max_lane_excursion - 0.6).abs() < 1e-9,
            "{}",
            r.max_lane_excursion
        );
        assert!(
            r.lane_departure_time > 0.0 && r.lane_departure_time < 2.0,
            "{}",
            r.lane_departure_time
        );
        // Against the course's lane alone, the car left its lane once and never came back.
        let old = run(Vec::new());
        assert_eq!((old.lane_changes, old.lane_departures), (0, 1), "{old:?}");
        assert!(old.lane_departure_time > 6.0, "{}", old.lane_departure_time);
    }

    #[test]
    fn a_lane_change_is_measured_by_its_sway_and_a_drift_is_not() {
        // 3 m over in 3 s (1 m/s across at 15 m/s along, heading atan(1/15)); a drift of
        // 1.2 m out and back at 1.2 m/s; then SUMO's jump back into the first lane in one step.
        let path = |k: usize| -> f64 {
            match k {
                0..=9 => 0.0,
                10..=39 => 3.0 * (k - 9) as f64 / 30.0,
                40..=59 => 3.0,
                60..=69 => 3.0 + 1.2 * (k - 59) as f64 / 10.0,
                70..=79 => 4.2 - 1.2 * (k - 69) as f64 / 10.0,
                80..=99 => 3.0,
                _ => 0.0,
            }
        };
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5))
            .with_lanes(vec![lane(0.0), lane(3.0)]);
        for k in 0..100 {
            let psi = if (10..=39).contains(&k) {
                (1.0f64 / 15.0).atan()
            } else {
                0.0
            };
            m.observe(
                &c,
                k as f64 * 0.1,
                10.0 + 1.5 * k as f64,
                path(k),
                psi,
                20.0,
                true,
            );
        }
        let r = m.metrics();
        assert_eq!(r.lane_changes, 1, "{r:?}");
        assert!(
            (r.median_lane_change_time.unwrap() - 3.0).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (r.max_lane_change_lateral_speed.unwrap() - 1.0).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (r.max_lane_change_heading.unwrap() - (1.0f64 / 15.0).atan()).abs() < 1e-12,
            "{r:?}"
        );
        for k in 100..105 {
            m.observe(
                &c,
                k as f64 * 0.1,
                10.0 + 1.5 * k as f64,
                path(k),
                0.0,
                20.0,
                true,
            );
        }
        let r = m.metrics();
        assert_eq!(r.lane_changes, 2, "{r:?}");
        assert!(
            (r.min_lane_change_time.unwrap() - 0.1).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (r.max_lane_change_lateral_speed.unwrap() - 30.0).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (r.median_lane_change_time.unwrap() - 1.55).abs() < 1e-9,
            "{r:?}"
        );
    }

    #[test]
    fn on_the_road_only_with_sumo_and_the_centre_on_the_paved_road() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        m.observe(&c, 0.0, 190.0, 0.0, 0.0, 20.0, true);
        assert!(m.on_road_now());
        m.observe(&c, 0.1, 190.0, 0.0, 0.0, 20.0, false);
        assert!(!m.on_road_now(), "SUMO says off the road");
        m.observe(&c, 0.2, 190.0, -2.0, 0.0, 20.0, true);
        assert!(
            !m.on_road_now(),
            "centre 2 m right of a lane whose road ends 1.5 m right"
        );
    }

    #[test]
    fn footprint_off_the_right_edge_is_a_road_departure() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        // Centre 0.7 m right: corners at -1.6 m, beyond the 1.5 m right edge.
        for k in 0..10 {
            let y = if k < 5 { -0.7 } else { 0.0 };
            m.observe(&c, k as f64 * 0.1, 10.0 + k as f64, y, 0.0, 20.0, true);
        }
        let r = m.metrics();
        assert_eq!((r.road_departures, r.sumo_offroad), (1, 0));
        assert!((r.road_departure_time - 0.5).abs() < 1e-9);
    }

    #[test]
    fn sumo_contact_episodes() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        // Both orders in one step, then two more steps: one collision.
        for step in [5, 5, 6, 7] {
            m.sumo_contact("tire0", false, step);
        }
        // A later contact with the same tire: the same pair, counted no more.
        m.sumo_contact("tire0", false, 20);
        m.sumo_contact("tire1", false, 20);
        m.sumo_contact("ego3", true, 21);
        let r = m.metrics();
        assert_eq!(r.sumo_collisions, 2, "tire0 once, tire1 once");
        assert_eq!(r.sumo_ego_contacts, 1);
    }

    fn car(x: f64, y: f64, psi: f64, v: f64) -> Body {
        Body::new(x, y, psi, v, 4.5, 1.8)
    }

    #[test]
    fn passing_a_slower_car_is_one_overtake_and_being_passed_is_none() {
        let c = straight();
        let lanes = vec![lane(0.0), lane(3.2)];
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes);
        // The car at 20 m/s in the left lane passes a 10 m/s car in the right lane, 30 m
        // ahead at first; then a 30 m/s car passes the car; then the slow car drops back in
        // and out of reach (it still counts once).
        for k in 0..120 {
            let t = k as f64 * 0.1;
            let (x, y) = (10.0 + 20.0 * t, 3.2);
            m.observe(&c, t, x, y, 0.0, 20.0, true);
            let mut near = vec![Neighbour {
                handle: 7,
                body: car(40.0 + 10.0 * t, 0.0, 0.0, 10.0),
                dv: 0.0,
            }];
            near.push(Neighbour {
                handle: 9,
                body: car(x - 20.0 + 30.0 * t.min(3.0), 0.0, 0.0, 30.0),
                dv: 0.0,
            });
            m.observe_traffic(&c, &car(x, y, 0.0, 20.0), &near);
        }
        let r = m.metrics();
        assert_eq!(r.overtakes, 1, "{r:?}");
        // Nobody behind in its lane or band: the slow car ends behind in the other lane.
        assert_eq!(r.max_follower_decel, None);
    }

    #[test]
    fn driving_through_a_car_is_no_overtake() {
        let c = straight();
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        for k in 0..120 {
            let t = k as f64 * 0.1;
            let x = 10.0 + 20.0 * t;
            m.observe(&c, t, x, 0.0, 0.0, 20.0, true);
            let near = [Neighbour {
                handle: 7,
                body: car(40.0 + 10.0 * t, 0.3, 0.0, 10.0),
                dv: 0.0,
            }];
            m.observe_traffic(&c, &car(x, 0.0, 0.0, 20.0), &near);
        }
        assert_eq!(m.metrics().overtakes, 0);
    }

    #[test]
    fn the_vehicle_directly_behind_gives_the_follower_braking() {
        let c = straight();
        let lanes = vec![lane(0.0), lane(3.2)];
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes);
        m.observe(&c, 0.0, 50.0, 0.0, 0.0, 10.0, true);
        // Behind in its lane braking at 2 m/s²; behind in the other lane braking at 5 m/s²
        // (not its follower while it keeps its lane); ahead braking at 6.
        let near = [
            Neighbour {
                handle: 1,
                body: car(35.0, 0.1, 0.0, 12.0),
                dv: -0.2,
            },
            Neighbour {
                handle: 2,
                body: car(40.0, 3.2, 0.0, 12.0),
                dv: -0.5,
            },
            Neighbour {
                handle: 3,
                body: car(70.0, 0.0, 0.0, 12.0),
                dv: -0.6,
            },
        ];
        m.observe_traffic(&c, &car(50.0, 0.0, 0.0, 10.0), &near);
        let d = m.metrics().max_follower_decel.unwrap();
        assert!((d - 2.0).abs() < 1e-9, "{d}");
        // Heading for the left lane, the left lane's car behind counts too.
        m.set_target_lane(Some(1));
        m.observe_traffic(&c, &car(50.0, 0.0, 0.0, 10.0), &near);
        let d = m.metrics().max_follower_decel.unwrap();
        assert!((d - 5.0).abs() < 1e-9, "{d}");
    }

    #[test]
    fn who_caused_a_collision() {
        let c = straight();
        let hit = |me: Body, other: Body, collider: bool, changed_lane: bool| {
            let lanes = vec![lane(0.0), lane(3.2)];
            let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5)).with_lanes(lanes);
            if changed_lane {
                // From the left lane into the right one, 2 s before the contact.
                for k in 0..20 {
                    let y = 3.2 * (1.0 - k as f64 / 10.0).max(0.0);
                    m.observe(&c, k as f64 * 0.1, 10.0 + k as f64, y, 0.0, 10.0, true);
                }
            } else {
                m.observe(&c, 0.0, me.x, me.y, me.psi, me.v, true);
            }
            m.observe_traffic(&c, &me, &[]);
            m.contact_at(
                "car",
                ContactInfo {
                    kind: Other::Vehicle,
                    impact: Some(classify_impact(&me, &other)),
                    collider,
                    bodies: Some((me, other)),
                },
                30,
            );
            let r = m.metrics();
            assert_eq!(r.collisions_caused + r.collisions_suffered, 1);
            r.collisions_caused == 1
        };
        // Rear-ending a car: caused; rear-ended while keeping the lane: suffered.
        assert!(hit(
            car(50.0, 0.0, 0.0, 20.0),
            car(54.4, 0.0, 0.0, 10.0),
            true,
            false
        ));
        assert!(!hit(
            car(50.0, 0.0, 0.0, 10.0),
            car(45.6, 0.0, 0.0, 20.0),
            false,
            false
        ));
        // Rear-ended 2 s after cutting in: caused.
        assert!(hit(
            car(29.0, 0.0, 0.0, 10.0),
            car(24.6, 0.0, 0.0, 20.0),
            false,
            true
        ));
        // Swerving left into a car alongside: caused, whoever SUMO names the collider; the car
        // swerving right into a car keeping its lane: suffered.
        let left = 0.2f64;
        assert!(hit(
            car(50.0, 0.0, left, 15.0),
            car(52.0, 1.7, 0.0, 15.0),
            true,
            false
        ));
        assert!(hit(
            car(50.0, 0.0, left, 15.0),
            car(48.0, 1.7, 0.0, 15.0),
            false,
            false
        ));
        assert!(!hit(
            car(50.0, 0.0, 0.0, 15.0),
            car(48.0, 1.7, -left, 15.0),
            true,
            false
        ));
        // An obstacle is always the car's doing.
        let mut m = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        m.contact("tire0", Other::Obstacle, Some(Impact::RearEnd), 3);
        m.contact("e2", Other::Ego, None, 3);
        let r = m.metrics();
        assert_eq!((r.collisions_caused, r.collisions_suffered), (1, 0));
    }
}
