//! Lane choice: the tactical half of driving, beside the risk field's operational half.
//!
//! A `path` driver on a road of several lanes has a **target lane**; its risk field's
//! centre-line term (weight A) measures the distance to that lane's centre line, so a lane
//! change is a change of target that the risk field then steers to (the paper's model is
//! untouched: it only gets another centre line). The target is chosen the paper's way, by a
//! softmax: every [`LaneChoice::interval`] seconds, once the car's centre is inside its target
//! lane, the driver scores the options *keep*, *left* and *right* (those that exist and are
//! safe) by an energy linear in five weights and picks one with probability proportional to
//! `exp(-energy)`. The features of option `L` ([`LANE_FEATURE_NAMES`]):
//!
//! 1. `speed_loss`: `(v_des - v_L) / v_des`, where `v_L` is the mean speed lane `L` allows
//!    over the horizon `H` ([`LaneChoice::horizon`], longer than the preview): behind a
//!    leader at gap `g` with speed `v_l` along the lane (0 for a tire or a stopped car), the
//!    car can cover `g' - s0 - tau v_l + v_l H` in `H`, so `v_L = clamp(v_l + (g' - s0 - tau
//!    v_l) / H, 0, v_des)`, with `g' = g - (v - v_l)+ w / r` the gap left once a lane change
//!    (`w / r` s: lane width over [`LaneChoice::lateral_rate`]) would be done; `v_des`
//!    without a leader within reach;
//! 2. `lead_gap`: `R(g / s*)`, the `path` model's road-user risk ([`crate::path::gap_risk`])
//!    of the gap to the leader in `L`, with IDM's desired gap `s* = s0 + v tau + v (v - v_l)+
//!    / (2 b)` at the car's speed `v`;
//! 3. `follow_gap`: the same risk of the gap behind, from the follower's side: `R(g_f / s*_f)`
//!    with `s*_f = s0 + v_f tau + v_f (v_f - v)+ / (2 b)`: a lane change that cuts in front of
//!    a car costs in proportion to how close and how fast it comes;
//! 4. `lane_index`: `L` counted from the rightmost lane (0): the keep-right bias;
//! 5. `change`: 1 for a change, 0 for keeping the lane: the effort and risk of a manoeuvre.
//!
//! **Safety** (MOBIL's criterion, Kesting, Treiber and Helbing 2007): a change is not an
//! option at all when the new follower would have to brake harder than `b_safe` behind the
//! car (IDM's interaction term `a (s*_f / g_f)^2`), when the car itself would have to brake
//! harder than that behind its new leader, or when a body overlaps the car along the lane in
//! the new lane. Options that are not offered drop out of the choice set, as controls outside
//! the grid do: the choice stays a softmax over fixed features, linear in the weights, and
//! its fit a convex problem (the paper's Theorem 1), with observed lane choices in place of
//! observed controls.
//!
//! **A change takes seconds.** A change of target does not move the centre line at once:
//! during a change ([`LaneChange`]) the centre-line term measures the distance to a
//! reference line between the car and the target lane's centre, `r T` further across than
//! the car (`r` = [`LaneChoice::lateral_rate`], 0.7 m/s; `T` the preview), which asks for a
//! lateral speed of `r`: about 4.5 s across a 3.2 m lane, as people change lanes in 4-7 s
//! (see the guide). The `path` field reads that offset from the scene
//! ([`Scene::set_lane_offset`]), the paper's never. Until the car's centre is inside the
//! target lane, the change is checked again every step by the same safety criterion
//! ([`Road::change_is_safe`]); once it fails, the car turns back
//! to the lane it came from, the same way.
//!
//! Geometry: the lanes are centre lines along the route (rightmost first, [`Road`]); a body
//! is in lane `L` when its footprint overlaps the lane's strip (`|lateral| < w/2 + half
//! width`), so a car straddling two lanes is in both, and stations are taken along each lane.

use crate::course::Course;
use crate::dynamics::State;
use crate::error::{check_positive, ModelError, Result};
use crate::path::gap_risk;
use crate::scene::{Body, Scene};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The shortest reach (m) within which [`Road::blocker`] looks for a body blocking the lane:
/// a car waiting behind a tire keeps it in view.
pub const BLOCKER_REACH: f64 = 50.0;

/// Number of lane-choice features.
pub const LANE_FEATURES: usize = 5;

/// Names of the lane-choice features, in weight order.
pub const LANE_FEATURE_NAMES: [&str; LANE_FEATURES] = [
    "speed_loss",
    "lead_gap",
    "follow_gap",
    "lane_index",
    "change",
];

/// Gaps below this fraction of the desired gap count as this in the gap features (the
/// features' cap, `1 / 0.25^2 = 16`): near contact every option is unsafe anyway.
const Q_FLOOR: f64 = 0.25;

/// The lane-choice model: weights and the shape of its features.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneChoice {
    /// Weights of [`LANE_FEATURE_NAMES`], in that order.
    pub weights: [f64; LANE_FEATURES],
    /// Horizon `H` of a lane's allowed speed (s).
    pub horizon: f64,
    /// Safe deceleration `b_safe` (m/s^2).
    pub b_safe: f64,
    /// Seconds between two decisions.
    pub interval: f64,
    /// Desired time gap `tau` (s).
    pub time_gap: f64,
    /// Standstill distance `s0` (m).
    pub standstill: f64,
    /// Comfortable deceleration `b` (m/s^2).
    pub decel: f64,
    /// IDM's maximum acceleration `a` of the safety check (m/s^2).
    pub accel: f64,
    /// Rate at which the reference of the centre-line term moves across during a lane
    /// change (m/s; [`LaneChange`]).
    /// (Not written when it is the default, so that plans written before it existed read
    /// and write back the same bytes.)
    #[serde(
        default = "default_lateral_rate",
        skip_serializing_if = "is_default_lateral_rate"
    )]
    pub lateral_rate: f64,
}

/// [`LaneChoice::lateral_rate`]'s default (m/s).
pub const LATERAL_RATE: f64 = 0.7;

fn default_lateral_rate() -> f64 {
    LATERAL_RATE
}

fn is_default_lateral_rate(r: &f64) -> bool {
    *r == LATERAL_RATE
}

impl Default for LaneChoice {
    /// The `human` population's lane choice (see the guide's model chapter for the figures
    /// behind it): a car at half its desired speed behind a leader changes within about a
    /// second when the other lane is free; a free right lane is taken back within one or two
    /// decisions; with nothing to gain a driver changes lanes about once in ten minutes.
    fn default() -> Self {
        Self {
            weights: [20.0, 1.0, 2.0, 4.0, 3.0],
            horizon: 10.0,
            b_safe: 4.0,
            interval: 1.0,
            time_gap: 1.0,
            standstill: 2.0,
            decel: 2.0,
            accel: 1.5,
            lateral_rate: LATERAL_RATE,
        }
    }
}

impl LaneChoice {
    /// Checks every value: finite, weights not negative, shapes positive.
    pub fn validate(&self) -> Result<()> {
        for (name, w) in LANE_FEATURE_NAMES.iter().zip(self.weights) {
            if !w.is_finite() || w < 0.0 {
                return Err(ModelError::InvalidParameter {
                    name: format!("lane weight {name}"),
                    value: w,
                    reason: "must be finite and not negative",
                });
            }
        }
        check_positive("lane horizon", self.horizon)?;
        check_positive("b_safe", self.b_safe)?;
        check_positive("lane decision interval", self.interval)?;
        check_positive("lane time gap", self.time_gap)?;
        check_positive("lane standstill distance", self.standstill)?;
        check_positive("lane deceleration", self.decel)?;
        check_positive("lane acceleration", self.accel)?;
        check_positive("lane change lateral rate", self.lateral_rate)?;
        Ok(())
    }

    /// IDM's desired gap of a car at `v` behind one at `v_lead` (m).
    fn desired_gap(&self, v: f64, v_lead: f64) -> f64 {
        self.standstill + v * self.time_gap + v * (v - v_lead).max(0.0) / (2.0 * self.decel)
    }

    /// The deceleration IDM's interaction term asks of a car at `v` behind one at `v_lead`
    /// at gap `g` (m/s^2, positive when braking), with its own safety-check gap
    /// `s0 + max(0, v tau + v dv / (2 sqrt(a b)))`.
    fn braking(&self, v: f64, v_lead: f64, g: f64) -> f64 {
        let s = self.standstill
            + (v * self.time_gap + v * (v - v_lead) / (2.0 * (self.accel * self.decel).sqrt()))
                .max(0.0);
        let g = g.max(1e-3);
        self.accel * (s / g) * (s / g)
    }

    /// MOBIL's safety criterion for a car at `v` moving in between `lead` and `follow` of a
    /// lane where a body is alongside (`blocked`) or not.
    fn safe(&self, v: f64, lead: Neighbour, follow: Neighbour, blocked: bool) -> bool {
        !blocked
            && follow.is_none_or(|(g, vf)| self.braking(vf, v, g) <= self.b_safe)
            && lead.is_none_or(|(g, vl)| self.braking(v, vl, g) <= self.b_safe)
    }

    /// The energy of an option.
    pub fn energy(&self, features: &[f64; LANE_FEATURES]) -> f64 {
        self.weights.iter().zip(features).map(|(w, f)| w * f).sum()
    }
}

/// The car a lane decision is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneCar {
    /// Its state.
    pub state: State,
    /// Its length (m).
    pub length: f64,
    /// Its target lane (index into the [`Road`]).
    pub target: usize,
    /// The speed it wishes to drive at (m/s).
    pub v_des: f64,
}

/// The nearest body ahead or behind in a lane: gap (m) and speed along the lane (m/s).
type Neighbour = Option<(f64, f64)>;

/// One option of a lane decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneOption {
    /// Lane index into the [`Road`] (0 = rightmost).
    pub lane: usize,
    /// Its features ([`LANE_FEATURE_NAMES`]).
    pub features: [f64; LANE_FEATURES],
}

/// The lanes of one direction of a road, as centre lines along the route (rightmost first).
#[derive(Debug, Clone)]
pub struct Road {
    lanes: Vec<Arc<Course>>,
}

/// Where a body is relative to one lane.
#[derive(Debug, Clone, Copy)]
struct InLane {
    station: f64,
    lateral: f64,
}

impl Road {
    /// A road of `lanes` (rightmost first; at least one).
    pub fn new(lanes: Vec<Arc<Course>>) -> Result<Self> {
        if lanes.is_empty() {
            return Err(ModelError::InvalidParameter {
                name: "lanes".into(),
                value: 0.0,
                reason: "a road needs at least one lane",
            });
        }
        Ok(Self { lanes })
    }

    /// Number of lanes.
    pub fn len(&self) -> usize {
        self.lanes.len()
    }

    /// Whether the road has no lanes (never: [`Road::new`] refuses it).
    pub fn is_empty(&self) -> bool {
        self.lanes.is_empty()
    }

    /// The centre line of lane `k`.
    pub fn lane(&self, k: usize) -> &Arc<Course> {
        &self.lanes[k]
    }

    /// The lanes.
    pub fn lanes(&self) -> &[Arc<Course>] {
        &self.lanes
    }

    fn at(&self, k: usize, x: f64, y: f64) -> InLane {
        let n = self.lanes[k].nearest(x, y);
        InLane {
            station: n.station,
            lateral: n.lateral,
        }
    }

    /// The lane whose centre line is nearest to `(x, y)`.
    pub fn nearest_lane(&self, x: f64, y: f64) -> usize {
        (0..self.lanes.len())
            .map(|k| (k, self.lanes[k].nearest(x, y).distance))
            .fold(
                (0, f64::INFINITY),
                |best, (k, d)| if d < best.1 { (k, d) } else { best },
            )
            .0
    }

    /// Whether the centre of a car at `(x, y)` lies inside the strip of lane `k`.
    pub fn inside(&self, k: usize, x: f64, y: f64) -> bool {
        self.at(k, x, y).lateral.abs() < 0.5 * self.lanes[k].lane_width()
    }

    /// The options of a decision for `car` among `scene`: keeping its target lane always, a
    /// neighbouring lane when it is safe (see the module docs). `out` is cleared first; keep
    /// is its first entry.
    pub fn options(
        &self,
        choice: &LaneChoice,
        car: &LaneCar,
        scene: &Scene,
        out: &mut Vec<LaneOption>,
    ) {
        let LaneCar {
            state,
            length,
            target: current,
            v_des,
        } = *car;
        out.clear();
        let current = current.min(self.lanes.len() - 1);
        let v = state.v.max(0.0);
        let v_des = v_des.max(0.1);
        let candidates = [
            Some(current),
            current.checked_sub(1),
            Some(current + 1).filter(|&k| k < self.lanes.len()),
        ];
        for (i, lane) in candidates.into_iter().enumerate() {
            let Some(lane) = lane else { continue };
            let change = i != 0;
            let (lead, follow, blocked) = self.neighbours(lane, &state, length, scene);
            if change && !choice.safe(v, lead, follow, blocked) {
                continue;
            }
            // The leader's gap once a lane change would be done (it takes `w / r`): a driver
            // that means to pass has to start while the gap is long, not when it has closed.
            let t_change = self.lanes[lane].lane_width() / choice.lateral_rate;
            let v_allowed = match lead {
                None => v_des,
                Some((g, vl)) => {
                    let g = g - (v - vl).max(0.0) * t_change;
                    (vl + (g - choice.standstill - choice.time_gap * vl) / choice.horizon)
                        .clamp(0.0, v_des)
                }
            };
            let q = |g: f64, s: f64| (g.max(0.0) / s).max(Q_FLOOR);
            let lead_gap = lead.map_or(0.0, |(g, vl)| {
                let q = q(g, choice.desired_gap(v, vl));
                gap_risk(q * q)
            });
            let follow_gap = follow.map_or(0.0, |(g, vf)| {
                let q = q(g, choice.desired_gap(vf, v));
                gap_risk(q * q)
            });
            out.push(LaneOption {
                lane,
                features: [
                    (v_des - v_allowed) / v_des,
                    lead_gap,
                    follow_gap,
                    lane as f64,
                    if change { 1.0 } else { 0.0 },
                ],
            });
        }
    }

    /// The nearest body ahead and behind a car of `length` at `state` in lane `lane` of the
    /// scene's road users and obstacles, and whether one is alongside it there.
    fn neighbours(
        &self,
        lane: usize,
        state: &State,
        length: f64,
        scene: &Scene,
    ) -> (Neighbour, Neighbour, bool) {
        let me = self.at(lane, state.x, state.y);
        let half_w = 0.5 * self.lanes[lane].lane_width();
        // The nearest body ahead and behind in this lane (gap, speed along the lane).
        let (mut lead, mut follow): (Neighbour, Neighbour) = (None, None);
        let mut blocked = false;
        for b in scene.users().iter().chain(scene.obstacles()) {
            let at = self.at(lane, b.x, b.y);
            let (es, en) = extents(&self.lanes[lane], at.station, b);
            if at.lateral.abs() >= half_w + en {
                continue;
            }
            let ds = at.station - me.station;
            let reach = 0.5 * length + es;
            let vb = along_speed(&self.lanes[lane], at.station, b);
            if ds.abs() < reach {
                // Alongside: a change into this lane is no option; keeping it (the body
                // overlaps the car's own lane) is judged by the risk field.
                blocked = true;
            } else if ds > 0.0 {
                let g = ds - reach;
                if lead.is_none_or(|(g0, _)| g < g0) {
                    lead = Some((g, vb));
                }
            } else {
                let g = -ds - reach;
                if follow.is_none_or(|(g0, _)| g < g0) {
                    follow = Some((g, vb));
                }
            }
        }
        (lead, follow, blocked)
    }

    /// Whether moving into lane `lane` is safe for `car` among `scene` (MOBIL's criterion, as
    /// [`Road::options`] judges a change): nothing alongside there, and neither the new
    /// follower nor the car behind its new leader has to brake harder than `b_safe`. A change
    /// under way is checked by it every step until the car's centre is in the new lane.
    pub fn change_is_safe(
        &self,
        choice: &LaneChoice,
        car: &LaneCar,
        lane: usize,
        scene: &Scene,
    ) -> bool {
        let lane = lane.min(self.lanes.len() - 1);
        let (lead, follow, blocked) = self.neighbours(lane, &car.state, car.length, scene);
        choice.safe(car.state.v.max(0.0), lead, follow, blocked)
    }

    /// The body at rest that blocks the car's way, if any: the nearest one ahead in lane `lane`
    /// (the lane the car is in) within the lane choice's reach (`v H`, at least
    /// [`BLOCKER_REACH`]) among the scene's obstacles and the lane's own, narrower than
    /// [`HALTED_USER_WIDTH`](crate::path::HALTED_USER_WIDTH) (the `path` field brakes for
    /// wider ones anyway), that leaves less than the car's `width` of room beside it inside
    /// the lane; it blocks while the car keeps that lane as its target and no change of lane
    /// is safe ([`Road::options`], into `out`, holds keep only), and while the car is slower
    /// than [`PULL_OUT_SPEED`](crate::reflex::PULL_OUT_SPEED) (it waited behind the body and
    /// now pulls out round it). Given to the risk field as a road user at rest
    /// ([`Scene::push_blocker`]), it makes the driver slow down and wait behind a tire it
    /// could only pass by steering into a lane without a gap, where the tire's own term
    /// (bounded by B) would let it run into the tire rather than into the car beside, and
    /// makes it steer out as it creeps on rather than drive at the tire. At speed with a
    /// safe change, the tire is the B term's alone and the driver goes round it.
    pub fn blocker(
        &self,
        choice: &LaneChoice,
        car: &LaneCar,
        (lane_in, width): (usize, f64),
        scene: &Scene,
        out: &mut Vec<LaneOption>,
    ) -> Option<Body> {
        let target = lane_in.min(self.lanes.len() - 1);
        let lane = &self.lanes[target];
        let (s, half_w) = (car.state, 0.5 * lane.lane_width());
        let reach = (s.v.max(0.0) * choice.horizon).max(BLOCKER_REACH);
        // Only bodies within reach as the crow flies are placed on the lane.
        let near = |b: &Body| {
            b.width < crate::path::HALTED_USER_WIDTH
                && (b.x - s.x).hypot(b.y - s.y) <= reach + 0.5 * (car.length + b.length)
        };
        let d_o = lane.obstacle_diameter();
        let lane_bodies = lane
            .obstacles()
            .iter()
            .filter(|o| (o[0] - s.x).hypot(o[1] - s.y) <= reach + 0.5 * (car.length + d_o))
            .map(|o| {
                let th = lane.point_at(lane.nearest(o[0], o[1]).station).1;
                Body::new(o[0], o[1], th, 0.0, d_o, d_o)
            });
        let me = self.at(target, s.x, s.y);
        let mut best: Option<(f64, Body)> = None;
        for b in scene
            .obstacles()
            .iter()
            .copied()
            .chain(lane_bodies)
            .filter(near)
        {
            let at = self.at(target, b.x, b.y);
            let (es, en) = extents(lane, at.station, &b);
            let gap = at.station - me.station - 0.5 * car.length - es;
            if gap < 0.0 || gap > reach || at.lateral.abs() >= half_w + en {
                continue;
            }
            // Room inside the lane to the body's left and to its right.
            let room = (half_w - at.lateral - en).max(half_w + at.lateral - en);
            if room < width && best.is_none_or(|(g, _)| gap < g) {
                best = Some((gap, b));
            }
        }
        let (_, body) = best?;
        if s.v < crate::reflex::PULL_OUT_SPEED {
            return Some(body);
        }
        if car.target != target {
            return None;
        }
        self.options(choice, car, scene, out);
        (out.len() == 1).then_some(body)
    }

    /// Chooses among `options` with probability proportional to `exp(-energy)`, `u` a uniform
    /// number in [0, 1) (inverse CDF in the options' order). Returns the chosen lane.
    pub fn choose(choice: &LaneChoice, options: &[LaneOption], u: f64) -> usize {
        // No buffer: the energies are recomputed (five products each) rather than stored.
        let energy = |o: &LaneOption| choice.energy(&o.features);
        let lo = options.iter().map(energy).fold(f64::INFINITY, f64::min);
        let weight = |o: &LaneOption| libm::exp(lo - energy(o));
        let target = u * options.iter().map(weight).sum::<f64>();
        let mut acc = 0.0;
        for o in options {
            acc += weight(o);
            if acc > target {
                return o.lane;
            }
        }
        options.last().map_or(0, |o| o.lane)
    }

    /// Finds where a car's centre `(x, y)` is among the lanes, into `out`: one look-up per
    /// lane, shared by the lane decision ([`LaneState::due`]), the lane keeping and the
    /// metrics of a step.
    pub fn locate(&self, x: f64, y: f64, out: &mut LanePlace) {
        out.inside.clear();
        let mut best = (0, f64::INFINITY);
        for (k, lane) in self.lanes.iter().enumerate() {
            let n = lane.nearest(x, y);
            if n.distance < best.1 {
                best = (k, n.distance);
            }
            out.inside.push(n.lateral.abs() < 0.5 * lane.lane_width());
        }
        out.nearest = best.0;
    }
}

/// Where a car's centre is among the lanes of a [`Road`] ([`Road::locate`]): the lane it is
/// on (the nearest centre line, as [`Road::nearest_lane`]) and which lanes' strips hold it
/// (as [`Road::inside`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LanePlace {
    nearest: usize,
    inside: Vec<bool>,
}

impl LanePlace {
    /// The lane whose centre line is nearest.
    pub fn lane(&self) -> usize {
        self.nearest
    }

    /// Whether the centre lies inside the strip of lane `k`.
    pub fn inside(&self, k: usize) -> bool {
        self.inside.get(k).copied().unwrap_or(false)
    }
}

/// Half extents of a body along and across lane `lane` at `station`.
fn extents(lane: &Course, station: f64, b: &Body) -> (f64, f64) {
    let (_, th) = lane.point_at(station);
    let rel = b.psi - th;
    let (s, c) = libm::sincos(rel);
    let (hl, hw) = (0.5 * b.length, 0.5 * b.width);
    (hl * c.abs() + hw * s.abs(), hl * s.abs() + hw * c.abs())
}

/// A body's speed along lane `lane` at `station` (m/s, not negative).
fn along_speed(lane: &Course, station: f64, b: &Body) -> f64 {
    let (_, th) = lane.point_at(station);
    (b.v * libm::cos(b.psi - th)).max(0.0)
}

/// A lane change under way towards the target lane. The centre-line term's reference (see
/// [`LaneChange::reference`]) leads the car by `r T` towards the target lane's centre, `r`
/// the lane choice's [`lateral_rate`](LaneChoice::lateral_rate) and `T` the preview: the
/// term then asks the preview's end to be `r T` further across than the car is now, a lateral
/// speed of `r`, until the car is within `r T` of the centre, where the reference is the
/// centre itself and the change is done.
///
/// A reference on a fixed timetable (the car's offset at the decision, closing in at `r`) was
/// tried first: the car lagged behind it while it turned, the lag grew until the weak pull of
/// A was strong enough, and the car then caught up at twice the rate (1.65 m/s at 0.8 m/s on
/// the two-lane test road). Tied to the car, the reference asks for the same lateral speed
/// however far behind the car is, and the car's lateral speed is about `r` plus the policy's
/// own wander.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    /// The lane the car left.
    pub from: usize,
    /// When the change began (s).
    pub start: f64,
    /// The car's lateral offset from the target lane's centre line at `start` (m, left
    /// positive): the side the car comes from.
    pub offset: f64,
    /// A change back to the lane the car left, after the change away from it stopped being
    /// safe: it is not checked again.
    pub back: bool,
}

impl LaneChange {
    /// The reference's offset from the target lane's centre (m, left positive) for a car at
    /// offset `n` from it, with a lead of `lead` m (`r T`): `n` moved `lead` towards the
    /// centre, 0 once that reaches or passes it (or the car is past it).
    pub fn reference(&self, n: f64, lead: f64) -> f64 {
        // How far the car still has to go, on the side it came from.
        let left = n * self.offset.signum() - lead;
        if left > 0.0 {
            left.copysign(self.offset)
        } else {
            0.0
        }
    }
}

/// What a driver's tactical layer keeps between steps: its target lane, when it last
/// decided, and the lane change under way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneState {
    /// The target lane (index into the [`Road`]).
    pub target: usize,
    /// Time of the last decision (s); `None` before the first.
    pub last: Option<f64>,
    /// The lane change under way towards `target`, if any.
    pub change: Option<LaneChange>,
}

impl LaneState {
    /// A driver aiming at `lane`.
    pub fn new(lane: usize) -> Self {
        Self {
            target: lane,
            last: None,
            change: None,
        }
    }

    /// Sets the target to `lane` at time `t` for a car whose lateral offset from that lane's
    /// centre line is `offset` (m, left positive): a change from the current target begins
    /// there (nothing happens when `lane` is already the target).
    pub fn change_to(&mut self, lane: usize, t: f64, offset: f64, back: bool) {
        if lane == self.target {
            return;
        }
        self.change = Some(LaneChange {
            from: self.target,
            start: t,
            offset,
            back,
        });
        self.target = lane;
    }

    /// The centre-line term's reference offset from the target lane's centre (0 without a
    /// change under way) for a car at offset `n` from it, with preview `preview` (s)
    /// ([`LaneChange::reference`]); a change whose reference reaches the centre is done and
    /// forgotten.
    pub fn reference(&mut self, choice: &LaneChoice, n: f64, preview: f64) -> f64 {
        let Some(c) = self.change else {
            return 0.0;
        };
        let r = c.reference(n, choice.lateral_rate * preview);
        if r == 0.0 {
            self.change = None;
        }
        r
    }

    /// Whether a decision is due at time `t` for a car at `place`: its centre is inside the
    /// target lane and [`LaneChoice::interval`] has passed since the last decision.
    pub fn due(&self, choice: &LaneChoice, t: f64, place: &LanePlace) -> bool {
        self.last.is_none_or(|l| t - l >= choice.interval - 1e-9) && place.inside(self.target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::CourseFile;

    fn road(lanes: usize) -> Road {
        Road::new(
            (0..lanes)
                .map(|k| {
                    Arc::new(
                        Course::new(CourseFile::new(
                            vec![[0.0, 3.0 * k as f64], [1000.0, 3.0 * k as f64]],
                            vec![],
                        ))
                        .unwrap(),
                    )
                })
                .collect(),
        )
        .unwrap()
    }

    fn car(x: f64, lane: usize, v: f64) -> Body {
        Body::new(x, 3.0 * lane as f64, 0.0, v, 4.5, 1.8)
    }

    fn opts(road: &Road, me: State, current: usize, scene: &Scene) -> Vec<LaneOption> {
        let mut out = Vec::new();
        let car = LaneCar {
            state: me,
            length: 4.5,
            target: current,
            v_des: 20.0,
        };
        road.options(&LaneChoice::default(), &car, scene, &mut out);
        out
    }

    #[test]
    fn a_free_road_offers_keep_and_the_neighbours() {
        let r = road(3);
        let o = opts(&r, State::new(100.0, 3.0, 20.0, 0.0), 1, &Scene::new());
        assert_eq!(o.iter().map(|o| o.lane).collect::<Vec<_>>(), vec![1, 0, 2]);
        assert_eq!(o[0].features, [0.0, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(o[2].features[4], 1.0);
    }

    #[test]
    fn a_slow_leader_makes_the_free_lane_attractive() {
        let r = road(2);
        let mut s = Scene::new();
        s.push_user(car(130.0, 0, 10.0)).unwrap();
        let o = opts(&r, State::new(100.0, 0.0, 20.0, 0.0), 0, &s);
        assert_eq!(o.len(), 2);
        assert!(o[0].features[0] > 0.3, "{:?}", o[0]);
        assert_eq!(o[1].features[0], 0.0);
        let c = LaneChoice::default();
        assert!(c.energy(&o[1].features) < c.energy(&o[0].features));
    }

    #[test]
    fn a_fast_car_close_behind_in_the_other_lane_vetoes_the_change() {
        let r = road(2);
        let mut s = Scene::new();
        s.push_obstacle(Body::new(110.0, 0.0, 0.0, 0.0, 0.3, 0.3))
            .unwrap();
        // 30 m behind at 25 m/s while the car stands: far too close.
        s.push_user(car(70.0, 1, 25.0)).unwrap();
        let o = opts(&r, State::new(100.0, 0.0, 0.0, 0.0), 0, &s);
        assert_eq!(o.len(), 1);
        // 250 m (10 s) behind: a gap a driver takes from a standstill.
        let mut s = Scene::new();
        s.push_obstacle(Body::new(410.0, 0.0, 0.0, 0.0, 0.3, 0.3))
            .unwrap();
        s.push_user(car(150.0, 1, 25.0)).unwrap();
        let o = opts(&r, State::new(400.0, 0.0, 0.0, 0.0), 0, &s);
        assert_eq!(o.len(), 2);
        assert!(
            o[0].features[0] > 0.95,
            "the tire allows almost no speed: {:?}",
            o[0]
        );
    }

    #[test]
    fn a_car_alongside_blocks_the_lane() {
        let r = road(2);
        let mut s = Scene::new();
        s.push_user(car(102.0, 1, 20.0)).unwrap();
        assert_eq!(opts(&r, State::new(100.0, 0.0, 20.0, 0.0), 0, &s).len(), 1);
    }

    #[test]
    fn choose_follows_the_softmax() {
        let c = LaneChoice::default();
        let o = [
            LaneOption {
                lane: 0,
                features: [0.0; 5],
            },
            LaneOption {
                lane: 1,
                features: [0.0, 0.0, 0.0, 0.0, 1.0],
            },
        ];
        // p(keep) = 1 / (1 + e^-3) = 0.9526.
        assert_eq!(Road::choose(&c, &o, 0.95), 0);
        assert_eq!(Road::choose(&c, &o, 0.96), 1);
    }

    #[test]
    fn decisions_wait_for_the_interval_and_the_lane() {
        let r = road(2);
        let c = LaneChoice::default();
        let mut st = LaneState::new(1);
        let at = |x: f64, y: f64| {
            let mut p = LanePlace::default();
            r.locate(x, y, &mut p);
            assert_eq!(p.lane(), r.nearest_lane(x, y));
            assert_eq!(
                (p.inside(0), p.inside(1)),
                (r.inside(0, x, y), r.inside(1, x, y))
            );
            p
        };
        assert!(!st.due(&c, 0.0, &at(100.0, 0.0)), "centre still in lane 0");
        assert!(st.due(&c, 0.0, &at(100.0, 2.5)));
        st.last = Some(0.0);
        assert!(!st.due(&c, 0.5, &at(100.0, 3.0)));
        assert!(st.due(&c, 1.0, &at(100.0, 3.0)));
        assert!(
            !at(100.0, 7.0).inside(1) && at(100.0, 7.0).lane() == 1,
            "beyond the road"
        );
    }

    #[test]
    fn a_changes_reference_leads_the_car_to_the_new_lane_at_the_lateral_rate() {
        let c = LaneChoice::default();
        let mut st = LaneState::new(0);
        st.change_to(1, 10.0, -3.2, false);
        assert_eq!(st.target, 1);
        let ch = st.change.unwrap();
        assert_eq!(
            (ch.from, ch.start, ch.offset, ch.back),
            (0, 10.0, -3.2, false)
        );
        // 0.84 m (0.7 m/s over a 1.2 s preview) further across than the car, wherever it is.
        let lead = 0.7 * 1.2;
        for n in [-3.2, -2.0, -1.0] {
            assert!((ch.reference(n, lead) - (n + lead)).abs() < 1e-12, "{n}");
            assert!((st.reference(&c, n, 1.2) - (n + lead)).abs() < 1e-12, "{n}");
        }
        // A car drifted back beyond where it started still gets the same lead.
        assert!((ch.reference(-3.6, lead) + 2.76).abs() < 1e-12);
        // Within the lead of the centre, or past it: the centre, and the change is done.
        assert_eq!(ch.reference(-0.5, lead), 0.0);
        assert_eq!(ch.reference(0.3, lead), 0.0);
        assert!(st.change.is_some());
        assert_eq!(st.reference(&c, -0.8, 1.2), 0.0);
        assert!(st.change.is_none());
        assert_eq!(st.reference(&c, -3.0, 1.2), 0.0, "no change, no offset");
        // Towards the right lane, from the left of it.
        let right = LaneChange { offset: 2.0, ..ch };
        assert!((right.reference(1.5, 0.5) - 1.0).abs() < 1e-12);
        // Keeping the target starts nothing.
        st.change_to(1, 20.0, -0.3, false);
        assert!(st.change.is_none());
    }

    #[test]
    fn a_change_stops_being_safe_when_a_car_comes_alongside() {
        let r = road(2);
        let me = LaneCar {
            state: State::new(100.0, 1.0, 20.0, 0.0),
            length: 4.5,
            target: 1,
            v_des: 20.0,
        };
        let c = LaneChoice::default();
        assert!(r.change_is_safe(&c, &me, 1, &Scene::new()));
        let mut s = Scene::new();
        s.push_user(car(97.0, 1, 25.0)).unwrap();
        assert!(!r.change_is_safe(&c, &me, 1, &s), "alongside");
        let mut s = Scene::new();
        s.push_user(car(80.0, 1, 30.0)).unwrap();
        assert!(
            !r.change_is_safe(&c, &me, 1, &s),
            "closing fast from behind"
        );
        let mut s = Scene::new();
        s.push_user(car(40.0, 1, 22.0)).unwrap();
        assert!(r.change_is_safe(&c, &me, 1, &s), "far behind");
        // The same judgement as the options' of a decision.
        let o = opts(&r, State::new(100.0, 0.0, 20.0, 0.0), 0, &s);
        assert_eq!(o.len(), 2);
    }

    #[test]
    fn bad_weights_are_refused() {
        let mut c = LaneChoice::default();
        c.weights[2] = -1.0;
        assert!(c.validate().is_err());
        c.weights[2] = f64::NAN;
        assert!(c.validate().is_err());
        let c = LaneChoice {
            lateral_rate: 0.0,
            ..LaneChoice::default()
        };
        assert!(c.validate().is_err());
        assert!(LaneChoice::default().validate().is_ok());
    }
}
