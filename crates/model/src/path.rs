//! The `path` risk model: obstacles and road users seen along the whole previewed path, with
//! the car's real size.
//!
//! The paper scores a control by the risk of the single state it reaches after the preview
//! time `delta_p`, and its obstacle term looks only at the next tire, centre to centre. Under
//! `path`, the centre-line, speed and control terms (weights A, C, D, E) stay exactly the
//! paper's, and two terms replace or join the obstacle term. Both look at `K` instants
//! `t_k = k delta_p / K`, `k = 1..K` (default `K = 6`) of the constant-control trajectory
//! from now to the preview time, where the ego has pose `(x_k, y_k, psi_k)` and speed `v_k`:
//!
//! - **Obstacles (weight B)**: `sum_o max_k exp(-d_ok^2 / d_o^2)`, with `d_ok` the distance
//!   from the car's rectangle (`length x width`, centred on the reference point, along
//!   `psi_k`) to obstacle `o`'s rectangle (its own length and width), and `d_o` the course's
//!   kernel width (`obstacle_diameter`). Every obstacle counts, not only the next one; a
//!   course obstacle is a `d_o x d_o` square along the centre line (as SUMO's tire vehicles
//!   stand along their lane).
//! - **Road users (weight F)**: `sum_r (1/K') sum_k' R(q_rk')` over the road users `r` of the
//!   scene and every second instant `k'` (`t = 0.4, 0.8, 1.2 s` of the default 1.2 s preview,
//!   `K' = 3`; [`USER_STRIDE`]), measured in the **lane's frame**: station `s` along the course's centre line and
//!   signed offset `n` from it. Each road user is predicted **along its lane**: its station
//!   and offset change at the constant rates its speed and its heading relative to the centre
//!   line give at the decision. The car's candidate poses are put in the same frame by a
//!   second-order expansion around its current station (`s = s0 + ds`,
//!   `n = n0 + dn - kappa ds^2 / 2` with `ds, dn` the displacement along and across the
//!   centre line's tangent there and `kappa` its curvature), so that a leader round a bend
//!   stays ahead of the car and a candidate heading does not swing a distant car out of view.
//!   Footprints are projected onto the lane's axes. The road user's rectangle lies `g_a`
//!   ahead of the car's (longitudinal gap, 0 when they overlap along the lane) and `g_c`
//!   beside it: the smaller of its lateral gap to the car and to the strip the car covers when
//!   it drives on the centre line. A road user in the car's lane thus stays a risk however
//!   far the car swerves: the driver follows it (steering out of the lane is not a way to
//!   lower this risk; the model has no lane changes). The normalised gap is
//!   `q^2 = (g_a / s*)^2 + (g_c / w_lat)^2` and the risk
//!   `R(q) = 1 / max(q, q_min)^2 - 1 / q_max^2` for `q < q_max`, else 0 (`q_min = 0.01`,
//!   `q_max = 4`): IDM's interaction term `(s*/s)^2`, which keeps growing as the gap closes
//!   (a Gaussian kernel saturates near contact, where every control then looks alike), made
//!   bounded and local. The risk is averaged over the instants (the exposure along the
//!   previewed path), not maximised as for obstacles: the first instants are almost the same
//!   for every control, and a maximum would hide what braking gains later in the preview.
//!   `s*` is the desired gap
//!   `s* = s0 + v_k tau + v_k max(v_k,s - v_r,s, 0) / (2 b)` (`v_{.,s}`: speeds along the
//!   lane): a standstill distance `s0`, a time gap `tau` (the term's shape parameter, chosen
//!   from the data like the preview time) and IDM's closing-speed term with a comfortable
//!   deceleration `b`. Because `s*` grows with the car's speed, the term keeps a *time* gap,
//!   not a fixed distance; the closing-speed term makes it brake for a slower or stopped
//!   vehicle in time with the grid's gentle accelerations. With `w_lat = 0.3 m` a car centred
//!   in the neighbouring 3 m lane (1.2 m beside a 1.8 m car) is at `q >= 4` and adds nothing;
//!   one drifting towards the lane does.
//!
//!   **Looking behind.** A road user behind the car (its centre's station below the car
//!   pose's) counts only when it is *outside the car's own lane* at the decision (no lateral
//!   overlap of its footprint with the car's width): a car following in the same lane answers
//!   for its own gap, but one in the next lane is cut off by a swerve or a lane change into
//!   it. Its gap runs from its front to the car's rear, `g_c` to the car itself, and its
//!   desired gap is the braking the car would force on it, `s*_f = s0 + v_f max(v_f - v_car,
//!   0) / (2 b)` (no time-gap term: a slower car behind, or one far enough behind to brake
//!   gently, adds nothing). So a previewed path that enters the lane of a faster car close
//!   behind costs F times that risk, and the swerve round a tire waits for the gap.
//!
//! **Road edges.** Where the field knows the paved road's extent beside its centre line
//! ([`PathRisk::edges`]: the co-simulation does, from the SUMO network), each of the two
//! edges is one more obstacle of B's term: `max_k exp(-e_k^2 / d_e^2)` with `e_k` the gap
//! from the car's footprint to the edge at instant `k` (`1 + e_k^2 / d_e^2` once a corner is
//! past it) and `d_e` = [`EDGE_KERNEL`] (0.1 m: the edge acts only within about 0.2 m of a
//! corner), taken in the lane's frame at the instants of the first [`EDGE_HORIZON`] (0.4 s) of
//! the preview only: seen at the preview's end, the grid's coarse turn rates made the smallest
//! turn towards an edge cost all of B, and drivers sat 0.6 m off their lane's centre. A swerve round a tire then stays on the
//! road, and a car drifting towards the kerb is pushed back as by an obstacle there.
//!
//! Both terms are features: fixed numbers for every control once the shape parameters are
//! set, so the negative log-likelihood stays convex in the weights (Theorem 1).
//!
//! **Truncation.** The obstacle kernel is taken as exactly 0 where its exponent exceeds
//! [`Z_CUTOFF`] (`exp(-30) < 1e-13`), the road-user risk is 0 beyond `q_max`: a decision skips
//! the obstacles and road users that no control can come near.
//!
//! Rectangle distances use the other body's bounding box in the car's frame: exact for bodies
//! aligned with the car (or squares), a slight underestimate of the gap for bodies turned
//! against it.

use crate::course::Course;
use crate::dynamics::{moving_time, propagate, Control, State, TurnCoeffs};
use crate::error::{check_positive, Result};
use crate::grid::ControlGrid;
use crate::scene::{Body, Scene};

/// Above this exponent the `path` obstacle kernel is exactly 0.
pub const Z_CUTOFF: f64 = 30.0;

/// Normalised gap beyond which a road user adds no risk.
pub const Q_MAX: f64 = 4.0;

/// Normalised gaps below this count as this (the risk's cap, `1 / Q_MIN^2`).
pub const Q_MIN: f64 = 0.01;

/// The road-user risk of a squared normalised gap `q^2` (see the module docs).
#[inline(always)]
pub fn gap_risk(q2: f64) -> f64 {
    if q2 >= Q_MAX * Q_MAX {
        0.0
    } else {
        1.0 / q2.max(Q_MIN * Q_MIN) - 1.0 / (Q_MAX * Q_MAX)
    }
}

/// Names of the `path` model's six feature columns.
pub const PATH_FEATURE_NAMES: [&str; 6] = [
    "dc^2",
    "obstacle_path",
    "speed_error^2",
    "u1^2",
    "u2^2",
    "road_user_gap",
];

/// Number of `path` features.
pub const PATH_FEATURES: usize = 6;

/// The shape of the `path` model's obstacle and road-user terms (no weights).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathRisk {
    /// Car length (m).
    pub length: f64,
    /// Car width (m).
    pub width: f64,
    /// Instants `K` of the previewed path at which risks are taken.
    pub instants: usize,
    /// Time gap `tau` of the road-user term (s).
    pub time_gap: f64,
    /// Standstill distance `s0` (m).
    pub standstill: f64,
    /// Comfortable deceleration `b` of the closing-speed term (m/s^2).
    pub decel: f64,
    /// Lateral scale `w_lat` (m).
    pub lateral: f64,
    /// The paved road's extent left and right of the course's centre line (m), when the
    /// field knows it: its two edges then count as obstacles of B's term (see the module
    /// docs). `None` (the default, and every fit) leaves them out.
    pub edges: Option<(f64, f64)>,
    /// The speed term's target among road users ([`speed_target`]): `Some(H)` pulls the
    /// car towards the speed its leader lets it reach over `H` seconds (s), `None` (the
    /// default) towards the course's target speed, as the paper does.
    pub speed_horizon: Option<f64>,
}

impl Default for PathRisk {
    fn default() -> Self {
        Self {
            length: 4.5,
            width: 1.8,
            instants: 6,
            time_gap: 1.0,
            standstill: 2.0,
            decel: 1.0,
            lateral: 0.3,
            edges: None,
            speed_horizon: None,
        }
    }
}

impl PathRisk {
    /// Checks every value (positive and finite, at least one instant).
    pub fn validate(&self) -> Result<()> {
        check_positive("car length", self.length)?;
        check_positive("car width", self.width)?;
        check_positive("time gap", self.time_gap)?;
        check_positive("standstill distance", self.standstill)?;
        check_positive("deceleration", self.decel)?;
        check_positive("lateral scale", self.lateral)?;
        if let Some((l, r)) = self.edges {
            check_positive("road extent left", l)?;
            check_positive("road extent right", r)?;
        }
        if let Some(h) = self.speed_horizon {
            check_positive("speed horizon", h)?;
        }
        if self.instants == 0 || self.instants > 100 {
            return Err(crate::error::ModelError::InvalidParameter {
                name: "instants".into(),
                value: self.instants as f64,
                reason: "must be between 1 and 100",
            });
        }
        Ok(())
    }

    /// A copy with another time gap.
    pub fn with_time_gap(&self, tau: f64) -> Result<Self> {
        check_positive("time gap", tau)?;
        Ok(Self {
            time_gap: tau,
            ..*self
        })
    }
}

/// Whether instant `k` (0-based, of `n`) is one at which road users are evaluated: every
/// [`USER_STRIDE`]-th, ending with the preview time.
#[inline(always)]
fn is_user_instant(k: usize, n: usize) -> bool {
    (n - 1 - k) % USER_STRIDE == 0
}

/// Number of instants at which road users are evaluated.
fn user_instants(n: usize) -> usize {
    (0..n).filter(|&k| is_user_instant(k, n)).count()
}

/// Width (m) from which a halted body (an obstacle of the scene or the course: a vehicle
/// halted by a stop) is also a road user at rest in F's term, besides an obstacle of B's.
/// B's kernel, 0.3 m wide, lets a car drive at full speed until it is a few decimetres from
/// an obstacle, which is how the paper's drivers pass a tire they can steer round within
/// their lane; a halted car or truck blocks the lane, and F's gap term makes the driver brake
/// for it in time (IDM's closing-speed term against a leader at rest) unless the previewed
/// path goes round it: its lateral gap is taken to the car itself, not to the strip the car
/// covers on the centre line as for a moving road user. Narrower bodies (tires, debris)
/// stay B's alone, so the paper's course and every tire scenario keep their numbers, unless
/// the scene marks one as blocking the driver's lane ([`Scene::push_blocker`]: the tactical
/// layer's judgement that the car cannot get round it now), which makes it such a road user
/// at rest too.
pub const HALTED_USER_WIDTH: f64 = 1.0;

/// Road users are evaluated at every second instant (3 of the 6): their gaps change smoothly
/// over the preview, unlike the contact with a 0.3 m tire, and this halves their cost.
pub const USER_STRIDE: usize = 2;

/// Turn geometry of every (turn rate, instant) pair: entry `j * K + k - 1`.
#[derive(Debug, Clone)]
pub(crate) struct PathTable {
    pub(crate) turns: Vec<TurnCoeffs>,
    /// `(sin, cos)` of `u2 * t_k`.
    pub(crate) rot: Vec<(f64, f64)>,
    pub(crate) times: Vec<f64>,
}

impl PathTable {
    pub(crate) fn new(grid: &ControlGrid, preview: f64, k: usize) -> Self {
        let u2 = grid.u2_axis();
        let times: Vec<f64> = (1..=k).map(|i| preview * i as f64 / k as f64).collect();
        let mut turns = Vec::with_capacity(u2.count() * k);
        let mut rot = Vec::with_capacity(u2.count() * k);
        for j in 0..u2.count() {
            for &t in &times {
                turns.push(TurnCoeffs::new(u2.value(j), t));
                rot.push(libm::sincos(u2.value(j) * t));
            }
        }
        Self { turns, rot, times }
    }
}

/// A road user in the lane's frame, predicted along its lane.
#[derive(Debug, Clone, Copy, Default)]
struct LaneUser {
    /// Station and offset at the decision.
    s: f64,
    n: f64,
    /// Their rates (m/s).
    vs: f64,
    vn: f64,
    /// Half extents along and across the lane.
    es: f64,
    en: f64,
    /// A halted body ([`HALTED_USER_WIDTH`]): its lateral gap is to the car itself, not to
    /// the strip the car covers on the centre line, so that a path round it is free.
    halted: bool,
}

/// One body as a decision sees it: predicted linearly over the preview.
#[derive(Debug, Clone, Copy, Default)]
#[allow(dead_code)]
struct Near {
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    psi_sin: f64,
    psi_cos: f64,
    v: f64,
    half_l: f64,
    half_w: f64,
    /// The cutoff distance `sqrt(Z_CUTOFF) d_o` plus the half diagonal of the body's bounding
    /// box in any frame, `(length + width) / 2` (m).
    reach: f64,
}

/// Buffers of the `path` terms, reused across decisions.
#[derive(Debug, Clone, Default)]
pub(crate) struct PathScratch {
    obstacles: Vec<Near>,
    users: Vec<LaneUser>,
    /// Road users behind the car, outside its own lane (see the module docs).
    followers: Vec<LaneUser>,
    /// Per row of a column: the smallest exponent of the left and the right road edge.
    zedge: Vec<f64>,
    /// Per obstacle and control of a column: the smallest exponent over the instants.
    zmin: Vec<f64>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    sins: Vec<f64>,
    coss: Vec<f64>,
    /// The candidate poses in the lane's frame, at the road users' instants.
    lane: LanePoses,
    /// The grid's accelerations, one per row of a column; and padded, in `f32`.
    u1s: Vec<f64>,
    u1s32: Vec<f32>,
    /// The road users' risk per control (padded columns), summed over users and instants.
    acc: Vec<f32>,
    /// Per column: whether a road user can reach it (0 or 1).
    reach: Vec<u32>,
}

/// The lane's frame at the car: station, offset, tangent and curvature of the centre line.
#[derive(Debug, Clone, Copy)]
struct LaneFrame {
    s: f64,
    n: f64,
    sin: f64,
    cos: f64,
    kappa: f64,
    /// Cosine and sine of the car's heading against the tangent.
    rel_cos: f64,
    rel_sin: f64,
}

/// Half-length of the centred difference that estimates the centre line's curvature (m).
const CURVATURE_SPAN: f64 = 2.0;

impl LaneFrame {
    fn at(course: &Course, state: &State) -> Self {
        let near = course.nearest(state.x, state.y);
        let (_, th) = course.point_at(near.station);
        let lo = (near.station - CURVATURE_SPAN).max(0.0);
        let hi = (near.station + CURVATURE_SPAN).min(course.length());
        let kappa = if hi > lo {
            crate::scene::wrap(course.point_at(hi).1 - course.point_at(lo).1) / (hi - lo)
        } else {
            0.0
        };
        let (sin, cos) = libm::sincos(th);
        let (sp, cp) = libm::sincos(state.psi);
        Self {
            s: near.station,
            n: near.lateral,
            sin,
            cos,
            kappa,
            rel_cos: cp * cos + sp * sin,
            rel_sin: sp * cos - cp * sin,
        }
    }
}

impl LaneUser {
    fn of(course: &Course, b: &Body) -> Self {
        let near = course.nearest(b.x, b.y);
        // sin and cos of psi - theta, theta the heading of the nearest segment.
        let (ct, st) = course.segment_direction(near.segment);
        let (sb, cb) = libm::sincos(b.psi);
        let (sp, cp) = (sb * ct - cb * st, cb * ct + sb * st);
        let (hl, hw) = (0.5 * b.length, 0.5 * b.width);
        Self {
            s: near.station,
            n: near.lateral,
            vs: b.v * cp,
            vn: b.v * sp,
            es: hl * cp.abs() + hw * sp.abs(),
            en: hl * sp.abs() + hw * cp.abs(),
            halted: false,
        }
    }
}

fn near_of(b: &Body, cutoff: f64) -> Near {
    let (s, c) = libm::sincos(b.psi);
    Near {
        x: b.x,
        y: b.y,
        vx: b.v * c,
        vy: b.v * s,
        psi_sin: s,
        psi_cos: c,
        v: b.v,
        half_l: 0.5 * b.length,
        half_w: 0.5 * b.width,
        reach: cutoff + 0.5 * (b.length + b.width),
    }
}

/// The centre-line term (A's feature) during a lane change: each preview's squared distance
/// `d2` to the course's centre line (at `xs`, `ys`) becomes its squared distance to the line
/// [`Scene::lane_offset`] m left of it, `(n - offset)^2`, with `n` the preview's signed
/// offset: `|n| = sqrt(d2)` exactly, its side from the lane's frame at the car (tangent and
/// curvature at the car's nearest point, `-dx sin + dy cos - kappa s^2 / 2`) where that
/// puts the preview more than [`SIDE_BAND`] from the centre line, else from the course
/// itself ([`Course::nearest`]): the frame's parabola drifts from a bend's centre line by
/// decimetres over a preview's 25 m, and a wrong side near the line would cost
/// `4 |n| |offset|`.
pub(crate) fn shift_centre_line(
    course: &Course,
    state: &State,
    scene: &Scene,
    xs: &[f64],
    ys: &[f64],
    d2: &mut [f64],
) {
    let offset = scene.lane_offset();
    let fr = LaneFrame::at(course, state);
    // The car's nearest point on the centre line: the car lies `n` along the left normal.
    let (px, py) = (state.x + fr.n * fr.sin, state.y - fr.n * fr.cos);
    for ((&x, &y), d2) in xs.iter().zip(ys).zip(d2.iter_mut()) {
        let (dx, dy) = (x - px, y - py);
        let s = dx * fr.cos + dy * fr.sin;
        let side = -dx * fr.sin + dy * fr.cos - 0.5 * fr.kappa * s * s;
        let n = if side.abs() > SIDE_BAND {
            d2.sqrt().copysign(side)
        } else {
            course.nearest(x, y).lateral
        };
        let e = n - offset;
        *d2 = e * e;
    }
}

/// Distance (m) from the centre line within which [`shift_centre_line`] takes a preview's
/// side from the course rather than from the lane's frame at the car.
const SIDE_BAND: f64 = 1.0;

/// Fills `kernel` (B's feature) and `gap` (F's), column-major like the preview columns
/// (entry `j * n1 + i` is control `i * n2 + j`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn fill_path_columns(
    risk: &PathRisk,
    table: &PathTable,
    grid: &ControlGrid,
    course: &Course,
    course_obstacles: &[Body],
    edge_profile: Option<&[[f64; 3]]>,
    d_o: f64,
    state: &State,
    scene: &Scene,
    ps: &mut PathScratch,
    kernel: &mut [f64],
    gap: &mut [f64],
) {
    kernel.fill(0.0);
    gap.fill(0.0);
    let n1 = grid.u1_axis().count();
    let n2 = grid.u2_axis().count();
    let k_n = table.times.len();
    let preview = *table.times.last().expect("at least one instant");
    let v0 = state.v.max(0.0);
    let a_max = grid.u1_axis().min().abs().max(grid.u1_axis().max().abs());
    // How far the car's centre can get within the preview, and its half diagonal.
    let reach = v0 * preview + 0.5 * a_max * preview * preview;
    let half_diag = 0.5 * risk.length.hypot(risk.width);
    let zc = Z_CUTOFF.sqrt();

    // The obstacles some control can come near: the distance the kernel takes (to the
    // body's bounding box in the car's frame) is at least the centre distance less the
    // car's reach, its half diagonal and the half diagonal of that box.
    ps.obstacles.clear();
    for b in course_obstacles.iter().chain(scene.obstacles()) {
        let near = near_of(b, zc * d_o);
        if (b.x - state.x).hypot(b.y - state.y) - reach - half_diag <= near.reach {
            ps.obstacles.push(near);
        }
    }
    // Road users, in the lane's frame. The car's: station, offset, tangent, curvature.
    ps.users.clear();
    ps.followers.clear();
    let halted = |b: &&Body| b.width >= HALTED_USER_WIDTH;
    let any_halted = || {
        !scene.blockers().is_empty()
            || course_obstacles
                .iter()
                .chain(scene.obstacles())
                .any(|b| halted(&b))
    };
    let frame = if scene.users().is_empty() && risk.edges.is_none() && !any_halted() {
        None
    } else {
        Some(LaneFrame::at(course, state))
    };
    if let Some(fr) = &frame {
        // Skipped when no candidate can come within q_max: q >= gap / max(s*, w_lat), with
        // s* at most its value at the top speed closing on a standstill.
        let v_top = v0 + grid.u1_axis().max().max(0.0) * preview;
        let s_top = risk.standstill + v_top * risk.time_gap + v_top * v_top / (2.0 * risk.decel);
        for b in scene.users() {
            let u = LaneUser::of(course, b);
            let travel = b.v * preview;
            let lat = (u.n - fr.n).abs() - reach - travel - half_diag - u.en;
            let ahead = u.s - fr.s + reach + travel + half_diag + u.es;
            let lon = (u.s - fr.s).abs() - reach - travel - half_diag - u.es;
            if ahead >= 0.0 && lat < Q_MAX * risk.lateral && lon < Q_MAX * s_top {
                ps.users.push(u);
            }
            // Looking behind: a road user whose centre is behind the car's and that is not in
            // the car's own lane (no lateral overlap now), within reach of some candidate.
            let own_lane = (u.n - fr.n).abs() - u.en - 0.5 * risk.width <= 0.0;
            let s_follow = risk.standstill + b.v * b.v / (2.0 * risk.decel);
            let behind = fr.s - u.s - reach - travel - half_diag - u.es;
            if u.s - fr.s < reach + travel + half_diag
                && !own_lane
                && lat < Q_MAX * risk.lateral
                && behind < Q_MAX * s_follow
            {
                ps.followers.push(u);
            }
        }
        // Halted bodies that block a lane: road users at rest ahead of the car (never
        // followers: one at rest behind forces no braking on anybody). So are the narrower
        // ones the scene marks as blocking the driver's lane.
        for b in course_obstacles
            .iter()
            .chain(scene.obstacles())
            .filter(halted)
            .chain(scene.blockers())
        {
            let u = LaneUser {
                vs: 0.0,
                vn: 0.0,
                halted: true,
                ..LaneUser::of(course, b)
            };
            let lat = (u.n - fr.n).abs() - reach - half_diag - u.en;
            let ahead = u.s - fr.s + reach + half_diag + u.es;
            let lon = (u.s - fr.s).abs() - reach - half_diag - u.es;
            if ahead >= 0.0 && lat < Q_MAX * risk.lateral && lon < Q_MAX * s_top {
                ps.users.push(u);
            }
        }
    }
    let (n_o, n_u) = (ps.obstacles.len(), ps.users.len() + ps.followers.len());
    if let (Some(fr), Some(edges)) = (&frame, risk.edges) {
        let edges = edge_profile.map_or(edges, |p| edges_at(p, fr.s));
        fill_edge_kernel(
            risk,
            table,
            grid,
            fr,
            edges,
            d_o,
            state,
            &mut ps.zedge,
            kernel,
        );
    }
    if n_o + n_u == 0 {
        return;
    }

    let controls = grid.controls();
    let (sp, cp) = libm::sincos(state.psi);
    let inv_do2 = 1.0 / (d_o * d_o);
    let (hl, hw) = (0.5 * risk.length, 0.5 * risk.width);
    let k_u = user_instants(k_n);
    let PathScratch {
        obstacles,
        users,
        followers,
        zedge: _,
        zmin,
        xs,
        ys,
        sins,
        coss,
        lane,
        u1s,
        u1s32,
        acc,
        reach: reach_cols,
    } = ps;
    zmin.resize(n_o * n1, 0.0);
    for buf in [&mut *xs, &mut *ys, &mut *sins, &mut *coss] {
        buf.resize(n1, 0.0);
    }
    if n_u > 0 {
        lane.resize(k_u, n1, n2);
    }
    // Row i of every column has the same u1 (the grid is a product of its axes).
    u1s.clear();
    u1s.extend((0..n1).map(|i| controls[i * n2].u1));
    let u1s = &u1s[..n1];
    // The same, padded to a multiple of the vector lanes with copies of the last row's (the
    // road users' kernel then runs without a scalar tail; padding rows need not be exact:
    // they only widen the bounds of `LanePoses`, and their results are never read).
    let n1p = n1.div_ceil(LANES) * LANES;
    u1s32.clear();
    u1s32.extend((0..n1p).map(|i| u1s[i.min(n1 - 1)] as f32));
    let u1_min = u1s.iter().copied().fold(f64::INFINITY, f64::min);
    let stops_before = |t: f64| moving_time(v0, u1_min, t) < t;
    for j in 0..n2 {
        zmin.fill(f64::INFINITY);
        let mut ku = 0;
        for k in 0..k_n {
            let user_instant = n_u > 0 && is_user_instant(k, k_n);
            // Without obstacles, only the road users' instants need the poses.
            if n_o == 0 && !user_instant {
                continue;
            }
            let t = table.times[k];
            let c = table.turns[j * k_n + k];
            let (sr, cr) = table.rot[j * k_n + k];
            // Heading of the column at t_k: psi + u2 t_k, by rotating (cos psi, sin psi).
            let (s_k, c_k) = (sp * cr + cp * sr, cp * cr - sp * sr);
            let (a0, c0) = (v0 * c.a0, v0 * c.c0);
            // Until it stops, a row's centre is affine in u1: the column's centres lie on the
            // segment between its first and last rows. An obstacle farther from it than the
            // cutoff plus both half diagonals is out of reach of every row.
            let at = |u1: f64| {
                let (along, cross) = (a0 + u1 * c.a1, c0 + u1 * c.c1);
                (
                    state.x + along * cp - cross * sp,
                    state.y + along * sp + cross * cp,
                )
            };
            let obstacles_near = n_o > 0
                && (stops_before(t) || {
                    let (p0, p1) = (at(u1s[0]), at(u1s[n1 - 1]));
                    obstacles
                        .iter()
                        .any(|ob| segment_distance(p0, p1, (ob.x, ob.y)) <= ob.reach + half_diag)
                });
            if obstacles_near {
                let (xs, ys, sins, coss, u1s) = (
                    &mut xs[..n1],
                    &mut ys[..n1],
                    &mut sins[..n1],
                    &mut coss[..n1],
                    &u1s[..n1],
                );
                // The branch-free formula for every control (vectorised), then the few that
                // stop within t_k by propagation.
                for i in 0..n1 {
                    let u1 = u1s[i];
                    let along = a0 + u1 * c.a1;
                    let cross = c0 + u1 * c.c1;
                    xs[i] = state.x + along * cp - cross * sp;
                    ys[i] = state.y + along * sp + cross * cp;
                }
                sins.fill(s_k);
                coss.fill(c_k);
                if stops_before(t) {
                    for i in 0..n1 {
                        let u: Control = controls[i * n2 + j];
                        if moving_time(v0, u.u1, t) < t {
                            let p = propagate(state, u, t);
                            let (s, co) = libm::sincos(p.psi);
                            (xs[i], ys[i], sins[i], coss[i]) = (p.x, p.y, s, co);
                        }
                    }
                }
                let (xs, ys, sins, coss) = (&xs[..n1], &ys[..n1], &sins[..n1], &coss[..n1]);
                // The box of the column's centres: an obstacle farther from it than the
                // cutoff plus both half diagonals is out of reach of every row.
                let (x_lo, x_hi) = (
                    extreme(xs, false, f64::INFINITY),
                    extreme(xs, true, f64::NEG_INFINITY),
                );
                let (y_lo, y_hi) = (
                    extreme(ys, false, f64::INFINITY),
                    extreme(ys, true, f64::NEG_INFINITY),
                );
                for (o, ob) in obstacles.iter().enumerate() {
                    let (bx, by) = (
                        (x_lo - ob.x).max(ob.x - x_hi).max(0.0),
                        (y_lo - ob.y).max(ob.y - y_hi).max(0.0),
                    );
                    if bx.hypot(by) > ob.reach + half_diag {
                        continue;
                    }
                    let z = &mut zmin[o * n1..(o + 1) * n1];
                    for i in 0..n1 {
                        let (s, co) = (sins[i], coss[i]);
                        let (dx, dy) = (ob.x - xs[i], ob.y - ys[i]);
                        let a = dx * co + dy * s;
                        let cr = -dx * s + dy * co;
                        // The obstacle's half extents along and across the car.
                        let cd = (ob.psi_cos * co + ob.psi_sin * s).abs();
                        let sd = (ob.psi_sin * co - ob.psi_cos * s).abs();
                        let ha = ob.half_l * cd + ob.half_w * sd + hl;
                        let hc = ob.half_l * sd + ob.half_w * cd + hw;
                        let ea = (a.abs() - ha).max(0.0);
                        let ec = (cr.abs() - hc).max(0.0);
                        let zi = (ea * ea + ec * ec) * inv_do2;
                        z[i] = if zi < z[i] { zi } else { z[i] };
                    }
                }
            }
            if let (Some(fr), true) = (&frame, user_instant) {
                lane.store_column(ku, j, t, fr, risk, state, &c, (s_k, c_k), &u1s32[..n1p]);
                if stops_before(t) {
                    for i in 0..n1 {
                        let u: Control = controls[i * n2 + j];
                        if moving_time(v0, u.u1, t) < t {
                            lane.store_row(ku, j, i, fr, risk, state, &propagate(state, u, t));
                        }
                    }
                }
                lane.bound_column(ku, j);
                ku += 1;
            }
        }
        let kcol = &mut kernel[j * n1..(j + 1) * n1];
        for body in 0..n_o {
            for (o, &z) in kcol.iter_mut().zip(&zmin[body * n1..(body + 1) * n1]) {
                if z <= Z_CUTOFF {
                    *o += crate::fastmath::exp_neg(z);
                }
            }
        }
    }
    if let (Some(fr), true) = (&frame, n_u > 0) {
        let n1p = lane.n1p;
        acc.clear();
        acc.resize(n2 * n1p, 0.0);
        for ku in 0..k_u {
            for us in users.iter() {
                lane.add_user(ku, us, fr, risk, acc, reach_cols);
            }
            for us in followers.iter() {
                lane.add_follower(ku, us, fr, risk, acc);
            }
        }
        let inv_k = 1.0 / k_u as f64;
        for j in 0..n2 {
            for (g, &a) in gap[j * n1..(j + 1) * n1]
                .iter_mut()
                .zip(&acc[j * n1p..j * n1p + n1])
            {
                *g = f64::from(a) * inv_k;
            }
        }
    }
}

/// The road's extent (left, right) at station `s` of a profile of `[station, left, right]`
/// samples: linear between samples, the end samples' beyond them.
fn edges_at(p: &[[f64; 3]], s: f64) -> (f64, f64) {
    let i = p.partition_point(|x| x[0] <= s);
    if i == 0 {
        return (p[0][1], p[0][2]);
    }
    if i == p.len() {
        return (p[i - 1][1], p[i - 1][2]);
    }
    let (a, b) = (p[i - 1], p[i]);
    let f = (s - a[0]) / (b[0] - a[0]);
    (a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))
}

/// Kernel width of the road edges (m; the course's `d_o` when that is smaller): an edge
/// acts only once a corner comes within about 0.2 m of it. With the tires' 0.3 m a car
/// centred in a 3 m lane with a 1.5 m shoulder-less right edge (the night course) was pushed
/// 0.8-0.9 m to the left for good.
pub const EDGE_KERNEL: f64 = 0.1;

/// How far into the preview the road edges are looked at (s): the instants up to this time
/// (at least the first). The edges are a limit to stay within, not a place to aim the
/// preview's end against: held over a 1.2 s preview, the grid's smallest turn rate
/// (0.05 rad/s) moves the car's end pose 0.9 m sideways at 25 m/s, so with the edges seen at
/// the preview's end the smallest turn towards an edge 1.5 m from the lane centre put a corner
/// past it and cost the whole of B, while the same turn away cost almost nothing: the policy
/// drifted away from the edge until that turn was free, and sat 0.6 m off the lane centre,
/// over the line between two lanes, for good (on a netconvert straight at 20 m/s and on the
/// night course). At 0.4 s the same turn moves the pose 0.1 m (0.13 m at 33 m/s), and a car
/// heading for the edge still sees it in time to turn away.
pub const EDGE_HORIZON: f64 = 0.4;

/// Whether instant `k` of the table is one at which the road edges count.
#[inline(always)]
fn is_edge_instant(table: &PathTable, k: usize) -> bool {
    k == 0 || table.times[k] <= EDGE_HORIZON + 1e-9
}

/// The road-edge term of a smallest signed gap `g` from the car's footprint to an edge
/// (`inv_d2 = 1 / d_e^2`): the kernel `exp(-g^2 / d_e^2)` on the road, and `1 + g^2 / d_e^2`
/// once a corner is past the edge, so that leaving the road costs more the further it goes.
/// A bounded kernel made a road departure cost at most `B` (35 for the median driver): less
/// than the speed term's price of braking to a stop for a blocked lane, so a driver with
/// both lanes blocked went round on the verge. Monotone in `g`, so the largest value over the
/// instants is the value at the smallest gap.
#[inline(always)]
fn edge_risk(g: f64, inv_d2: f64) -> f64 {
    let z = g * g * inv_d2;
    if g < 0.0 {
        1.0 + z
    } else if z <= Z_CUTOFF {
        crate::fastmath::exp_neg(z)
    } else {
        0.0
    }
}

/// Adds the road edges' kernel to `kernel` (column-major): for each control, per edge, the
/// largest `exp(-e^2 / d_o^2)` over the road users' instants, `e` the gap from the car's
/// footprint (its half extent across the lane at the pose's heading) to the edge, in the
/// lane's frame of [`LaneFrame`] (the second-order expansion the road users use).
#[allow(clippy::too_many_arguments)]
fn fill_edge_kernel(
    risk: &PathRisk,
    table: &PathTable,
    grid: &ControlGrid,
    fr: &LaneFrame,
    (left, right): (f64, f64),
    d_o: f64,
    state: &State,
    zedge: &mut Vec<f64>,
    kernel: &mut [f64],
) {
    let (n1, n2, k_n) = (
        grid.u1_axis().count(),
        grid.u2_axis().count(),
        table.times.len(),
    );
    // Far from both edges no control can reach them: the car moves at most `reach` sideways.
    let preview = *table.times.last().expect("at least one instant");
    let a_max = grid.u1_axis().min().abs().max(grid.u1_axis().max().abs());
    let reach = state.v.max(0.0) * preview
        + 0.5 * a_max * preview * preview
        + 0.5 * risk.length.hypot(risk.width);
    let d_o = d_o.min(EDGE_KERNEL);
    let cut = Z_CUTOFF.sqrt() * d_o;
    if fr.n - reach - cut > -right && fr.n + reach + cut < left {
        return;
    }
    let controls = grid.controls();
    let v0 = state.v.max(0.0);
    let (hl, hw) = (0.5 * risk.length, 0.5 * risk.width);
    let (sp, cp) = libm::sincos(state.psi);
    let inv_do2 = 1.0 / (d_o * d_o);
    zedge.clear();
    zedge.resize(2 * n1, 0.0);
    for j in 0..n2 {
        zedge.fill(f64::INFINITY);
        for k in (0..k_n).filter(|&k| is_edge_instant(table, k)) {
            let t = table.times[k];
            let c = table.turns[j * k_n + k];
            let (sr, cr) = table.rot[j * k_n + k];
            let (s_k, c_k) = (sp * cr + cp * sr, cp * cr - sp * sr);
            for i in 0..n1 {
                let u: Control = controls[i * n2 + j];
                // The pose's displacement and heading (by propagation once it has stopped).
                let (dx, dy, sk, ck) = if moving_time(v0, u.u1, t) < t {
                    let p = propagate(state, u, t);
                    let (s, co) = libm::sincos(p.psi);
                    (p.x - state.x, p.y - state.y, s, co)
                } else {
                    let (along, cross) = (v0 * c.a0 + u.u1 * c.a1, v0 * c.c0 + u.u1 * c.c1);
                    (along * cp - cross * sp, along * sp + cross * cp, s_k, c_k)
                };
                let (ds, dn) = (dx * fr.cos + dy * fr.sin, -dx * fr.sin + dy * fr.cos);
                let n = fr.n + dn - 0.5 * fr.kappa * ds * ds;
                // The heading against the lane there: psi - theta0 - kappa ds.
                let (sp0, cp0) = (sk * fr.cos - ck * fr.sin, ck * fr.cos + sk * fr.sin);
                let bk = fr.kappa * ds;
                let sphi = sp0 * (1.0 - 0.5 * bk * bk) - cp0 * bk;
                let cphi = cp0 * (1.0 - 0.5 * bk * bk) + sp0 * bk;
                let en = hl * sphi.abs() + hw * cphi.abs();
                // Signed gaps to the two edges (negative: a corner is past the edge).
                let (gl, gr) = (left - n - en, n - en + right);
                if gl < zedge[i] {
                    zedge[i] = gl;
                }
                if gr < zedge[n1 + i] {
                    zedge[n1 + i] = gr;
                }
            }
        }
        let kcol = &mut kernel[j * n1..(j + 1) * n1];
        for (i, o) in kcol.iter_mut().enumerate() {
            for g in [zedge[i], zedge[n1 + i]] {
                *o += edge_risk(g, inv_do2);
            }
        }
    }
}

/// The car's candidate poses in the lane's frame at the road users' instants, for every
/// control, in `f32` relative to the car's station (the gaps of a preview are tens of
/// metres: `f32` resolves them to micrometres), with per-column bounds that let a road user
/// skip the columns it cannot reach. Entry `(ku * n2 + j) * n1p + i` is row `i` of column `j`
/// at user instant `ku`; each column is padded to `n1p`, a multiple of the 8 lanes of a
/// vector, with rows of its last row's control (their results are never read).
///
/// The road-user kernel is the decision's hot loop (controls x instants x road users, one
/// division each); in `f32` a vector register holds twice the lanes and the division is
/// about three times cheaper per lane. The features it yields are exact to about 1e-6
/// relative, and to about 2e-4 where a gap is a few centimetres (an f32 station resolves
/// 4 micrometres at 30 m, and R = 1/q^2 doubles a gap's relative error).
#[derive(Debug, Clone, Default)]
struct LanePoses {
    /// Station minus the car's, the station of the car's front (`se + es`), offset and half
    /// extent across the lane (both in units of `w_lat`), speed along the lane, `s0 + v tau`
    /// and `v / (2 b)`.
    se: Vec<f32>,
    front: Vec<f32>,
    ne: Vec<f32>,
    en: Vec<f32>,
    vcp: Vec<f32>,
    base: Vec<f32>,
    vb: Vec<f32>,
    /// The extremes of each column's rows.
    bounds: ColumnBounds,
    /// Rows per padded column, columns, and padded columns.
    n1p: usize,
    n2: usize,
    n2p: usize,
    /// The instants (s).
    times: Vec<f64>,
}

/// Over each column's rows, per user instant (`ku * n2p + j`, columns padded to `n2p` with
/// columns no road user reaches): min of `se`, max of `front`, min and max of `ne`, max of
/// `en`, `vcp` and `vb`.
#[derive(Debug, Clone, Default)]
struct ColumnBounds {
    se_min: Vec<f32>,
    front_max: Vec<f32>,
    ne_min: Vec<f32>,
    ne_max: Vec<f32>,
    en_max: Vec<f32>,
    vcp_max: Vec<f32>,
    vb_max: Vec<f32>,
}

/// Vector lanes of the `f32` kernel (AVX2).
const LANES: usize = 8;

/// The largest (`max`) or smallest value of `x`, lane by lane (so that it vectorises);
/// `init` is the identity (minus or plus infinity).
#[inline(always)]
fn extreme<T: Copy + PartialOrd>(x: &[T], max: bool, init: T) -> T {
    let pick = |a: T, b: T| if (a > b) == max { a } else { b };
    let mut m = [init; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            m[l] = pick(c[l], m[l]);
        }
    }
    for &v in chunks.remainder() {
        m[0] = pick(v, m[0]);
    }
    m.iter().fold(init, |a, &b| pick(a, b))
}

/// The largest and smallest `f32` of `x`.
#[inline(always)]
fn max32s(x: &[f32]) -> f32 {
    extreme(x, true, f32::NEG_INFINITY)
}

#[inline(always)]
fn min32s(x: &[f32]) -> f32 {
    extreme(x, false, f32::INFINITY)
}

impl LanePoses {
    fn resize(&mut self, k_u: usize, n1: usize, n2: usize) {
        self.n1p = n1.div_ceil(LANES) * LANES;
        self.n2 = n2;
        for buf in [
            &mut self.se,
            &mut self.front,
            &mut self.ne,
            &mut self.en,
            &mut self.vcp,
            &mut self.base,
            &mut self.vb,
        ] {
            buf.resize(k_u * n2 * self.n1p, 0.0);
        }
        self.n2p = n2.div_ceil(LANES) * LANES;
        let b = &mut self.bounds;
        for buf in [
            &mut b.front_max,
            &mut b.ne_min,
            &mut b.ne_max,
            &mut b.en_max,
            &mut b.vcp_max,
            &mut b.vb_max,
        ] {
            buf.clear();
            buf.resize(k_u * self.n2p, 0.0);
        }
        // A padding column lies ahead of every road user: it is never reached.
        b.se_min.clear();
        b.se_min.resize(k_u * self.n2p, f32::INFINITY);
        self.times.resize(k_u, 0.0);
    }

    /// Stores column `j`'s poses at user instant `ku` (time `t`) from the column's path (the
    /// car's displacement is affine in `u1` until it stops; see [`TurnCoeffs`]), in `f32`.
    /// The rows that stop within `t` are then put right with [`LanePoses::store_row`], and
    /// the bounds taken with [`LanePoses::bound_column`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn store_column(
        &mut self,
        ku: usize,
        j: usize,
        t: f64,
        fr: &LaneFrame,
        risk: &PathRisk,
        state: &State,
        c: &TurnCoeffs,
        heading: (f64, f64),
        u1s: &[f32],
    ) {
        let n1p = self.n1p;
        let off = (ku * self.n2 + j) * n1p;
        self.times[ku] = t;
        let u1s = &u1s[..n1p];
        let k = LaneConsts::new(fr, risk, heading);
        let v0 = state.v.max(0.0);
        let (c_rel, s_rel) = (fr.rel_cos as f32, fr.rel_sin as f32);
        let (a0, a1, c0, c1) = (
            (v0 * c.a0) as f32,
            c.a1 as f32,
            (v0 * c.c0) as f32,
            c.c1 as f32,
        );
        let (v0f, tf) = (v0 as f32, t as f32);
        let out = self.column_mut(off);
        #[allow(clippy::needless_range_loop)] // seven outputs: indices vectorise best
        for i in 0..n1p {
            let u1 = u1s[i];
            let (along, cross) = (a0 + u1 * a1, c0 + u1 * c1);
            let (ds, dn) = (along * c_rel - cross * s_rel, along * s_rel + cross * c_rel);
            let p = k.pose(ds, dn, v0f + u1 * tf);
            (
                out.0[i], out.1[i], out.2[i], out.3[i], out.4[i], out.5[i], out.6[i],
            ) = p;
        }
    }

    /// Overwrites row `i` of column `j` at user instant `ku` with the propagated state `p`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn store_row(
        &mut self,
        ku: usize,
        j: usize,
        i: usize,
        fr: &LaneFrame,
        risk: &PathRisk,
        state: &State,
        p: &State,
    ) {
        let off = (ku * self.n2 + j) * self.n1p;
        let k = LaneConsts::new(fr, risk, libm::sincos(p.psi));
        let (dx, dy) = (p.x - state.x, p.y - state.y);
        let (ds, dn) = (
            (dx * fr.cos + dy * fr.sin) as f32,
            (-dx * fr.sin + dy * fr.cos) as f32,
        );
        let q = k.pose(ds, dn, p.v as f32);
        let out = self.column_mut(off);
        (
            out.0[i], out.1[i], out.2[i], out.3[i], out.4[i], out.5[i], out.6[i],
        ) = q;
    }

    /// The bounds of column `j` at user instant `ku`, from the stored values (so that they
    /// bound what the kernel sees).
    #[inline(always)]
    fn bound_column(&mut self, ku: usize, j: usize) {
        let (n1p, off) = (self.n1p, (ku * self.n2 + j) * self.n1p);
        let r = off..off + n1p;
        let (b, c) = (&mut self.bounds, ku * self.n2p + j);
        b.se_min[c] = min32s(&self.se[r.clone()]);
        b.front_max[c] = max32s(&self.front[r.clone()]);
        b.ne_min[c] = min32s(&self.ne[r.clone()]);
        b.ne_max[c] = max32s(&self.ne[r.clone()]);
        b.en_max[c] = max32s(&self.en[r.clone()]);
        b.vcp_max[c] = max32s(&self.vcp[r.clone()]);
        b.vb_max[c] = max32s(&self.vb[r]);
    }

    #[allow(clippy::type_complexity)]
    #[inline(always)]
    fn column_mut(
        &mut self,
        off: usize,
    ) -> (
        &mut [f32],
        &mut [f32],
        &mut [f32],
        &mut [f32],
        &mut [f32],
        &mut [f32],
        &mut [f32],
    ) {
        let r = off..off + self.n1p;
        (
            &mut self.se[r.clone()],
            &mut self.front[r.clone()],
            &mut self.ne[r.clone()],
            &mut self.en[r.clone()],
            &mut self.vcp[r.clone()],
            &mut self.base[r.clone()],
            &mut self.vb[r],
        )
    }

    /// Adds road user `us`'s risk at user instant `ku` to `acc` (laid out like one instant),
    /// over the span of columns whose bounds let it come within `q_max`; the columns outside
    /// add exactly 0.
    #[inline(always)]
    fn add_user(
        &self,
        ku: usize,
        us: &LaneUser,
        fr: &LaneFrame,
        risk: &PathRisk,
        acc: &mut [f32],
        reach: &mut Vec<u32>,
    ) {
        let (n1p, n2) = (self.n1p, self.n2);
        let t = self.times[ku];
        let hw = 0.5 * risk.width;
        let inv_lat = 1.0 / risk.lateral;
        let inv_2b = 0.5 / risk.decel;
        // The road user at t, its station relative to the car's.
        let (su, nu) = (us.s - fr.s + us.vs * t, us.n + us.vn * t);
        // Its gap to the strip the car covers on the centre line (none for a halted body:
        // the gap to the car itself).
        let strip = if us.halted {
            f64::INFINITY
        } else {
            (nu.abs() - us.en - hw).max(0.0)
        };
        let qmax2 = Q_MAX * Q_MAX;
        // q >= ga / s*_max and gc, for every column at once (vectorised, no division).
        let n2p = self.n2p;
        let r = ku * n2p..(ku + 1) * n2p;
        let b = &self.bounds;
        let (se_min, front_max, ne_min, ne_max) = (
            &b.se_min[r.clone()],
            &b.front_max[r.clone()],
            &b.ne_min[r.clone()],
            &b.ne_max[r.clone()],
        );
        let (en_max, vcp_max, vb_max) = (&b.en_max[r.clone()], &b.vcp_max[r.clone()], &b.vb_max[r]);
        // Lateral quantities in units of w_lat, as stored.
        let (su32, sa32, vs_u) = (su as f32, (su - us.es) as f32, us.vs as f32);
        let (nu32, en_u, strip32) = (
            (nu * inv_lat) as f32,
            (us.en * inv_lat) as f32,
            (strip * inv_lat) as f32,
        );
        // s* = s0 + v tau + v c / (2 b) = s0 + (v / (2 b)) (2 b tau + c).
        let (s0, tau2b) = (risk.standstill as f32, (risk.time_gap / inv_2b) as f32);
        let qmax2 = qmax2 as f32;
        reach.clear();
        reach.resize(n2p, 0);
        let reach = &mut reach[..n2p];
        let (se_min, front_max, ne_min, ne_max) = (
            &se_min[..n2p],
            &front_max[..n2p],
            &ne_min[..n2p],
            &ne_max[..n2p],
        );
        let (en_max, vcp_max, vb_max) = (&en_max[..n2p], &vcp_max[..n2p], &vb_max[..n2p]);
        for j in 0..n2p {
            let ga = max0(sa32 - front_max[j]);
            let dn = max0(max32(ne_min[j] - nu32, nu32 - ne_max[j]));
            let qc = min32(max0(dn - en_max[j] - en_u), strip32);
            let s_star = s0 + vb_max[j] * (tau2b + max0(vcp_max[j] - vs_u));
            reach[j] =
                u32::from((su32 >= se_min[j]) & (ga * ga < (qmax2 - qc * qc) * s_star * s_star));
        }
        let Some(lo) = reach.iter().position(|&r| r != 0) else {
            return;
        };
        let hi = reach
            .iter()
            .rposition(|&r| r != 0)
            .expect("a first implies a last");
        let base = ku * n2 * n1p;
        let span = base + lo * n1p..base + (hi + 1) * n1p;
        let n = span.len();
        let (se, front, ne, en) = (
            &self.se[span.clone()],
            &self.front[span.clone()],
            &self.ne[span.clone()],
            &self.en[span.clone()],
        );
        let (vcp, base, vb) = (
            &self.vcp[span.clone()],
            &self.base[span.clone()],
            &self.vb[span],
        );
        let acc = &mut acc[lo * n1p..lo * n1p + n];
        let (qmin2, r_off) = ((Q_MIN * Q_MIN) as f32, (1.0 / (Q_MAX * Q_MAX)) as f32);
        // Branch-free, one division: R = s*^2 / max(ga^2 + (qc s*)^2, q_min^2 s*^2)
        // - 1/q_max^2 (qc = gc / w_lat), zero beyond q_max or behind the car.
        if strip32 == 0.0 {
            // In the car's strip, g_c = min(., 0) = 0 for every pose: the same numbers
            // without the lateral terms.
            for i in 0..n {
                let ga = max0(sa32 - front[i]);
                let s_star = base[i] + vb[i] * max0(vcp[i] - vs_u);
                let sst = s_star * s_star;
                let den = max32(ga * ga, qmin2 * sst);
                let r = sst / den - r_off;
                acc[i] += if (su32 >= se[i]) & (den < qmax2 * sst) {
                    r
                } else {
                    0.0
                };
            }
            return;
        }
        for i in 0..n {
            let ga = max0(sa32 - front[i]);
            let qc = min32(max0((nu32 - ne[i]).abs() - en[i] - en_u), strip32);
            let s_star = base[i] + vb[i] * max0(vcp[i] - vs_u);
            let sst = s_star * s_star;
            let qc = qc * s_star;
            let den = max32(ga * ga + qc * qc, qmin2 * sst);
            let r = sst / den - r_off;
            acc[i] += if (su32 >= se[i]) & (den < qmax2 * sst) {
                r
            } else {
                0.0
            };
        }
    }
}

impl LanePoses {
    /// Adds the risk of road user `us` *behind* the car at user instant `ku` to `acc`: for the
    /// poses whose centre is ahead of the road user's, the normalised gap from the road user's
    /// front to the car's rear, `q^2 = (g_a / s*_f)^2 + (g_c / w_lat)^2`, with the gap across
    /// the lane to the car itself (not to the strip: the road user is outside the car's lane,
    /// see the module docs) and the desired gap of the road user behind the car,
    /// `s*_f = s0 + v_f max(v_f - v_car, 0) / (2 b)`: the braking the car would force on it.
    #[inline(always)]
    fn add_follower(
        &self,
        ku: usize,
        us: &LaneUser,
        fr: &LaneFrame,
        risk: &PathRisk,
        acc: &mut [f32],
    ) {
        let (n1p, n2) = (self.n1p, self.n2);
        let t = self.times[ku];
        let inv_lat = 1.0 / risk.lateral;
        let (su, nu) = (us.s - fr.s + us.vs * t, us.n + us.vn * t);
        let (su32, fu32, vs_u) = (su as f32, (su + us.es) as f32, us.vs.max(0.0) as f32);
        let (nu32, en_u) = ((nu * inv_lat) as f32, (us.en * inv_lat) as f32);
        let (s0, inv_2b) = (risk.standstill as f32, (0.5 / risk.decel) as f32);
        let (qmin2, qmax2, r_off) = (
            (Q_MIN * Q_MIN) as f32,
            (Q_MAX * Q_MAX) as f32,
            (1.0 / (Q_MAX * Q_MAX)) as f32,
        );
        let span = ku * n2 * n1p..(ku + 1) * n2 * n1p;
        let (se, front, ne, en, vcp) = (
            &self.se[span.clone()],
            &self.front[span.clone()],
            &self.ne[span.clone()],
            &self.en[span.clone()],
            &self.vcp[span],
        );
        let acc = &mut acc[..n2 * n1p];
        for i in 0..n2 * n1p {
            // The car's rear: its centre less its half extent along the lane.
            let ga = max0(se[i] + se[i] - front[i] - fu32);
            let qc = max0((nu32 - ne[i]).abs() - en[i] - en_u);
            let s_star = s0 + vs_u * max0(vs_u - vcp[i]) * inv_2b;
            let sst = s_star * s_star;
            let qc = qc * s_star;
            let den = max32(ga * ga + qc * qc, qmin2 * sst);
            let r = sst / den - r_off;
            acc[i] += if (su32 < se[i]) & (den < qmax2 * sst) {
                r
            } else {
                0.0
            };
        }
    }
}

/// What the lane's frame needs to turn a displacement `(ds, dn)` along and across the
/// centre line's tangent, a heading and a speed into a stored pose (`f32`).
struct LaneConsts {
    kappa: f32,
    n0: f32,
    /// The heading against the tangent at the car: sine, cosine.
    sp0: f32,
    cp0: f32,
    hl: f32,
    hw: f32,
    inv_lat: f32,
    s0: f32,
    tau: f32,
    inv_2b: f32,
}

impl LaneConsts {
    #[inline(always)]
    fn new(fr: &LaneFrame, risk: &PathRisk, (s_k, c_k): (f64, f64)) -> Self {
        Self {
            kappa: fr.kappa as f32,
            n0: fr.n as f32,
            sp0: (s_k * fr.cos - c_k * fr.sin) as f32,
            cp0: (c_k * fr.cos + s_k * fr.sin) as f32,
            hl: (0.5 * risk.length) as f32,
            hw: (0.5 * risk.width) as f32,
            inv_lat: (1.0 / risk.lateral) as f32,
            s0: risk.standstill as f32,
            tau: risk.time_gap as f32,
            inv_2b: (0.5 / risk.decel) as f32,
        }
    }

    /// `(se, front, ne, en, vcp, base, vb)` of a pose (see [`LanePoses`]).
    #[inline(always)]
    fn pose(&self, ds: f32, dn: f32, v: f32) -> (f32, f32, f32, f32, f32, f32, f32) {
        let ne = self.n0 + dn - 0.5 * self.kappa * ds * ds;
        // Relative heading phi = (psi - theta0) - kappa ds, by a small-angle rotation.
        let bk = self.kappa * ds;
        let cb = 1.0 - 0.5 * bk * bk;
        let (sphi, cphi) = (self.sp0 * cb - self.cp0 * bk, self.cp0 * cb + self.sp0 * bk);
        let es = self.hl * cphi.abs() + self.hw * sphi.abs();
        let en = self.hl * sphi.abs() + self.hw * cphi.abs();
        (
            ds,
            ds + es,
            ne * self.inv_lat,
            en * self.inv_lat,
            v * cphi,
            self.s0 + v * self.tau,
            v * self.inv_2b,
        )
    }
}

/// Distance from point `q` to the segment from `a` to `b`.
#[inline(always)]
fn segment_distance(a: (f64, f64), b: (f64, f64), q: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((q.0 - a.0) * dx + (q.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (q.0 - a.0 - t * dx).hypot(q.1 - a.1 - t * dy)
}

/// `max(x, 0)` and friends without `f32::max`'s NaN rule (the kernel's inputs are finite),
/// which compile to one vector instruction.
#[inline(always)]
fn max0(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

#[inline(always)]
fn max32(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn min32(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// The target of the speed term (C) of a `path` car at `state` among the road users of
/// `scene`, with `v_des` the scene's desired speed ([`Scene::desired_speed`]) or else the
/// course's target speed.
///
/// Without [`PathRisk::speed_horizon`] it is `v_des` (the paper's term). With `H` it is the
/// speed the car's leader lets it reach, the lane-choice layer's `v_L` ([`crate::lanes`]):
/// `v_L = clamp(v_l + (g - s0 - tau v_l) / H, 0, v_des)`, the mean speed over `H` seconds
/// that closes the gap `g` (bumper to bumper, along the lane) to the desired one `s0 + tau
/// v_l` behind a leader at speed `v_l` along the lane (the PathRisk's `s0` and `tau`). The
/// leader is the nearest road user (or halted body at least [`HALTED_USER_WIDTH`] wide, at
/// speed 0) ahead whose centre lies within half a lane width of the centre line; without one
/// the target is the car's own speed, capped at `v_des` (no wish to speed up). A driver in a queue is then pulled to the queue's speed, not to a
/// free speed it cannot reach, and when its leader pulls away the target rises with it.
/// The target is one number per decision, the same for every control, so the feature
/// `(v' - v_L)^2` stays linear in C and the fit convex (Theorem 1).
pub fn speed_target(risk: &PathRisk, course: &Course, state: &State, scene: &Scene) -> f64 {
    let v_des = scene
        .desired_speed()
        .unwrap_or_else(|| course.target_speed());
    let Some(h) = risk.speed_horizon else {
        return v_des;
    };
    let halted = scene
        .obstacles()
        .iter()
        .filter(|b| b.width >= HALTED_USER_WIDTH);
    let (mut best, half) = (None::<(f64, f64)>, 0.5 * course.lane_width());
    let mut own = None;
    for (b, at_rest) in scene
        .users()
        .iter()
        .map(|b| (b, false))
        .chain(halted.map(|b| (b, true)))
    {
        let u = LaneUser::of(course, b);
        if u.n.abs() >= half {
            continue;
        }
        let s0 = *own.get_or_insert_with(|| course.nearest(state.x, state.y).station);
        if u.s <= s0 {
            continue;
        }
        let g = u.s - u.es - s0 - 0.5 * risk.length;
        let v_l = if at_rest { 0.0 } else { u.vs.max(0.0) };
        if best.is_none_or(|(d, _)| g < d) {
            best = Some((g, v_l));
        }
    }
    match best {
        // No leader seen: no pull either way below the target speed (on the recorded
        // arterial a driver without a leader in view is as often braking for a light the
        // field does not see; a pull towards the limit contradicts those data).
        None => state.v.max(0.0).min(v_des.max(0.0)),
        Some((g, v_l)) => {
            let v = v_l + (g - risk.standstill - risk.time_gap * v_l) / h;
            v.clamp(0.0, v_des.max(0.0))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// B's and F's columns (`kernel`, `gap`) of `state` among `scene` and the course
    /// obstacles `obst`, with the tires' 0.3 m kernel and no edge profile.
    fn columns(
        risk: &PathRisk,
        table: &PathTable,
        grid: &ControlGrid,
        course: &Course,
        obst: &[Body],
        state: &State,
        scene: &Scene,
    ) -> (Vec<f64>, Vec<f64>) {
        let (mut k, mut g) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
        fill_path_columns(
            risk,
            table,
            grid,
            course,
            obst,
            None,
            0.3,
            state,
            scene,
            &mut PathScratch::default(),
            &mut k,
            &mut g,
        );
        (k, g)
    }

    /// The kernels by direct evaluation at each instant, with `propagate`.
    #[allow(clippy::too_many_arguments)]
    fn brute(
        risk: &PathRisk,
        grid: &ControlGrid,
        course: &Course,
        preview: f64,
        d_o: f64,
        obst: &[Body],
        state: &State,
        scene: &Scene,
    ) -> (Vec<f64>, Vec<f64>) {
        let n = grid.len();
        let (mut kern, mut gap) = (vec![0.0; n], vec![0.0; n]);
        for (idx, &u) in grid.controls().iter().enumerate() {
            let mut bodies: Vec<Body> = obst.to_vec();
            bodies.extend(scene.obstacles().iter().copied());
            for b in &bodies {
                let mut zm = f64::INFINITY;
                for k in 1..=risk.instants {
                    let t = preview * k as f64 / risk.instants as f64;
                    let p = propagate(state, u, t);
                    let psi_b = b.psi;
                    let (dx, dy) = (b.x - p.x, b.y - p.y);
                    let (s, c) = p.psi.sin_cos();
                    let (a, cr) = (dx * c + dy * s, -dx * s + dy * c);
                    let dpsi = psi_b - p.psi;
                    let ha = 0.5 * b.length * dpsi.cos().abs()
                        + 0.5 * b.width * dpsi.sin().abs()
                        + 0.5 * risk.length;
                    let hc = 0.5 * b.length * dpsi.sin().abs()
                        + 0.5 * b.width * dpsi.cos().abs()
                        + 0.5 * risk.width;
                    let (ea, ec) = ((a.abs() - ha).max(0.0), (cr.abs() - hc).max(0.0));
                    zm = zm.min((ea * ea + ec * ec) / (d_o * d_o));
                }
                if zm <= Z_CUTOFF {
                    kern[idx] += (-zm).exp();
                }
            }
            // The lane frame, written out again.
            let ne = course.nearest_brute_force(state.x, state.y);
            let th0 = course.point_at(ne.station).1;
            let (lo, hi) = (
                (ne.station - 2.0).max(0.0),
                (ne.station + 2.0).min(course.length()),
            );
            let kappa =
                crate::scene::wrap(course.point_at(hi).1 - course.point_at(lo).1) / (hi - lo);
            let halted = bodies
                .iter()
                .filter(|b| b.width >= HALTED_USER_WIDTH)
                .map(|b| (Body { v: 0.0, ..*b }, true));
            let users: Vec<(Body, bool)> = scene
                .users()
                .iter()
                .map(|b| (*b, false))
                .chain(halted)
                .collect();
            for &(b, at_rest) in &users {
                let nu = course.nearest_brute_force(b.x, b.y);
                let thu = course.point_at(nu.station).1;
                let rel = b.psi - thu;
                let (vs_u, vn_u) = (b.v * rel.cos(), b.v * rel.sin());
                let es_u = 0.5 * b.length * rel.cos().abs() + 0.5 * b.width * rel.sin().abs();
                let en_u = 0.5 * b.length * rel.sin().abs() + 0.5 * b.width * rel.cos().abs();
                let mut zm = 0.0;
                for k in (1..=risk.instants).filter(|&k| is_user_instant(k - 1, risk.instants)) {
                    let t = preview * k as f64 / risk.instants as f64;
                    let p = propagate(state, u, t);
                    let (su, nu_t) = (nu.station + vs_u * t, nu.lateral + vn_u * t);
                    let (dx, dy) = (p.x - state.x, p.y - state.y);
                    let ds = dx * th0.cos() + dy * th0.sin();
                    let dn = -dx * th0.sin() + dy * th0.cos();
                    let (se, n_e) = (ne.station + ds, ne.lateral + dn - 0.5 * kappa * ds * ds);
                    let own_lane = (nu.lateral - ne.lateral).abs() - en_u - 0.5 * risk.width <= 0.0;
                    if su < se && (own_lane || at_rest) {
                        continue;
                    }
                    // phi = (psi - th0) - kappa ds, the correction by the small-angle rotation.
                    let bb = kappa * ds;
                    let (sp0, cp0) = (p.psi - th0).sin_cos();
                    let cb = 1.0 - 0.5 * bb * bb;
                    let (sphi, cphi) = (sp0 * cb - cp0 * bb, cp0 * cb + sp0 * bb);
                    let es = 0.5 * risk.length * cphi.abs() + 0.5 * risk.width * sphi.abs();
                    let en = 0.5 * risk.length * sphi.abs() + 0.5 * risk.width * cphi.abs();
                    let (ga, gc, s_star) = if su < se {
                        // Behind, outside the car's lane: from its front to the car's rear.
                        let ga = (se - es - su - es_u).max(0.0);
                        let gc = ((nu_t - n_e).abs() - en - en_u).max(0.0);
                        (
                            ga,
                            gc,
                            risk.standstill
                                + vs_u.max(0.0) * (vs_u.max(0.0) - p.v * cphi).max(0.0)
                                    / (2.0 * risk.decel),
                        )
                    } else {
                        let ga = (su - se - es - es_u).max(0.0);
                        let strip = if at_rest {
                            f64::INFINITY
                        } else {
                            (nu_t.abs() - en_u - 0.5 * risk.width).max(0.0)
                        };
                        let gc = ((nu_t - n_e).abs() - en - en_u).max(0.0).min(strip);
                        let closing = (p.v * cphi - vs_u).max(0.0);
                        (
                            ga,
                            gc,
                            risk.standstill
                                + p.v * risk.time_gap
                                + p.v * closing / (2.0 * risk.decel),
                        )
                    };
                    let q2 = (ga / s_star).powi(2) + (gc / risk.lateral).powi(2);
                    zm += if q2 >= 16.0 {
                        0.0
                    } else {
                        1.0 / q2.max(1e-4) - 1.0 / 16.0
                    };
                }
                gap[idx] += zm / user_instants(risk.instants) as f64;
            }
        }
        (kern, gap)
    }

    const R: f64 = 150.0;

    /// 100 m of straight, then a left bend of radius 150 m.
    fn arc_course() -> Course {
        let pts: Vec<[f64; 2]> = (-50..=300)
            .map(|i| {
                let s = i as f64 * 2.0;
                if s < 0.0 {
                    [s, 0.0]
                } else {
                    [R * (s / R).sin(), R * (1.0 - (s / R).cos())]
                }
            })
            .collect();
        Course::new(crate::course::CourseFile::new(pts, vec![])).unwrap()
    }

    /// A point at station `s` (from the start of the bend) and offset `n` (left positive).
    fn on_arc(s: f64, n: f64) -> (f64, f64, f64) {
        let th = s / R;
        ((R - n) * th.sin(), R - (R - n) * th.cos(), th)
    }

    #[test]
    fn columns_equal_direct_evaluation() {
        let grid = ControlGrid::paper_default();
        let risk = PathRisk::default();
        let preview = 1.2;
        let course = arc_course();
        let table = PathTable::new(&grid, preview, risk.instants);
        let (tx, ty, tth) = on_arc(30.0, 0.4);
        let obst = [
            Body::new(tx, ty, tth, 0.0, 0.3, 0.3),
            Body::new(400.0, 0.0, 0.0, 0.0, 0.3, 0.3),
        ];
        let mut scene = Scene::new();
        let (x, y, th) = on_arc(45.0, 0.2);
        scene
            .push_user(Body::new(x, y, th + 0.02, 10.0, 4.5, 1.8))
            .unwrap();
        let (x, y, th) = on_arc(20.0, 3.1);
        scene
            .push_user(Body::new(x, y, th, 25.0, 12.0, 2.5))
            .unwrap();
        scene
            .push_user(Body::new(-20.0, 0.0, 0.0, 25.0, 4.5, 1.8))
            .unwrap();
        let (x, y, th) = on_arc(38.0, -2.0);
        scene
            .push_obstacle(Body::new(x, y, th + 0.3, 0.0, 12.0, 2.5))
            .unwrap();
        let n1 = grid.u1_axis().count();
        let n2 = grid.u2_axis().count();
        let (x1, y1, th1) = on_arc(25.0, 0.5);
        let (x2, y2, th2) = on_arc(28.0, 0.0);
        for state in [
            State::new(-10.0, 0.0, 20.0, 0.0),
            State::new(x1, y1, 1.0, th1 + 0.1),
            State::new(x2, y2, 0.0, th2),
            State::new(5.0, 0.3, 15.0, 0.05),
        ] {
            let (k, g) = columns(&risk, &table, &grid, &course, &obst, &state, &scene);
            let (bk, bg) = brute(&risk, &grid, &course, preview, 0.3, &obst, &state, &scene);
            let mut any = (false, false);
            for j in 0..n2 {
                for i in 0..n1 {
                    let (c, idx) = (j * n1 + i, i * n2 + j);
                    assert!(
                        (k[c] - bk[idx]).abs() <= 1e-9 * (1.0 + bk[idx]),
                        "kernel {state:?} {idx}: {} vs {}",
                        k[c],
                        bk[idx]
                    );
                    // The road-user kernel runs in f32 (see `LanePoses`): ~1e-6 relative,
                    // up to ~2e-4 at centimetre gaps.
                    assert!(
                        (g[c] - bg[idx]).abs() <= 5e-4 * (1.0 + bg[idx]),
                        "gap {state:?} {idx}: {} vs {}",
                        g[c],
                        bg[idx]
                    );
                    any.0 |= k[c] > 1e-6;
                    any.1 |= g[c] > 1e-6;
                }
            }
            assert!(any.1, "the leader is seen from {state:?}");
            if state.x > 20.0 {
                assert!(any.0, "the tire is seen from {state:?}");
            }
        }
    }

    /// The road edges on the straight (the lane frame is exact there): B's edge column equals
    /// direct evaluation at the road users' instants, and past an edge it grows with the
    /// overrun, so a control leaving the road by a metre costs far more than one grazing it.
    #[test]
    fn road_edges_equal_direct_evaluation_and_leaving_the_road_costs_more_the_further() {
        let grid = ControlGrid::path_default();
        let risk = PathRisk {
            edges: Some((1.6, 1.6)),
            ..PathRisk::default()
        };
        let preview = 1.2;
        let course = arc_course();
        let table = PathTable::new(&grid, preview, risk.instants);
        let (n1, n2) = (grid.u1_axis().count(), grid.u2_axis().count());
        let inv_d2 = 1.0 / (EDGE_KERNEL * EDGE_KERNEL);
        for state in [
            State::new(-80.0, -0.5, 15.0, -0.04),
            State::new(-60.0, 0.6, 8.0, 0.1),
        ] {
            let (k, _) = columns(&risk, &table, &grid, &course, &[], &state, &Scene::new());
            let mut worst_over: f64 = 0.0;
            for (idx, &u) in grid.controls().iter().enumerate() {
                let (mut gl, mut gr) = (f64::INFINITY, f64::INFINITY);
                let times =
                    (1..=risk.instants).map(|kk| preview * kk as f64 / risk.instants as f64);
                for t in times.filter(|&t| t <= EDGE_HORIZON + 1e-9) {
                    let p = propagate(&state, u, t);
                    let en = 0.5 * risk.length * p.psi.sin().abs()
                        + 0.5 * risk.width * p.psi.cos().abs();
                    gl = gl.min(1.6 - p.y - en);
                    gr = gr.min(p.y - en + 1.6);
                }
                let want = edge_risk(gl, inv_d2) + edge_risk(gr, inv_d2);
                let c = (idx % n2) * n1 + idx / n2;
                assert!(
                    (k[c] - want).abs() <= 1e-9 * (1.0 + want),
                    "{state:?} {u:?}: {} vs {want}",
                    k[c]
                );
                worst_over = worst_over.max(-gl.min(gr));
                if gl.min(gr) < -0.5 {
                    assert!(k[c] > 25.0, "half a metre off the road: {}", k[c]);
                }
            }
            assert!(
                worst_over > 0.5,
                "some control leaves the road from {state:?}"
            );
        }
        // On the road the kernel is the bounded one, past the edge it keeps growing.
        assert!(edge_risk(0.05, inv_d2) < 1.0 && edge_risk(-0.05, inv_d2) > 1.0);
        assert!(edge_risk(-1.0, inv_d2) > 10.0 * edge_risk(-0.2, inv_d2));
    }

    /// Random scenes on the bend (a car following, passing or being passed, slow or stopping,
    /// off-centre and turned; road users ahead, beside and behind): the columns equal direct
    /// evaluation.
    #[test]
    fn random_scenes_equal_direct_evaluation() {
        use rand_chacha::rand_core::{RngCore, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut u = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let grid = ControlGrid::path_default();
        let risk = PathRisk::default();
        let course = arc_course();
        let table = PathTable::new(&grid, 1.2, risk.instants);
        let (n1, n2) = (grid.u1_axis().count(), grid.u2_axis().count());
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let (s0, n0) = (-40.0 + 250.0 * u(), -1.5 + 3.0 * u());
            let (x, y, th) = if s0 < 0.0 {
                (s0, n0, 0.0)
            } else {
                on_arc(s0, n0)
            };
            let state = State::new(x, y, 25.0 * u() * u(), th - 0.2 + 0.4 * u());
            let mut scene = Scene::new();
            for _ in 0..(1 + (u() * 6.0) as usize) {
                let (su, nu) = (
                    (s0 - 30.0 + 150.0 * u()).max(0.0),
                    [-3.2, 0.0, 3.2][(u() * 3.0) as usize] - 0.6 + 1.2 * u(),
                );
                let (bx, by, bth) = on_arc(su, nu);
                let (l, w) = if u() < 0.2 { (12.0, 2.5) } else { (4.5, 1.8) };
                let b = Body::new(bx, by, bth - 0.1 + 0.2 * u(), 25.0 * u(), l, w);
                // Some halted: a car (a road user at rest) or a tire (B's alone).
                match (u() * 8.0) as usize {
                    0 => scene.push_obstacle(b),
                    1 => scene.push_obstacle(Body::new(bx, by, bth, 0.0, 0.3, 0.3)),
                    _ => scene.push_user(b),
                }
                .unwrap();
            }
            let (_, g) = columns(&risk, &table, &grid, &course, &[], &state, &scene);
            let (_, bg) = brute(&risk, &grid, &course, 1.2, 0.3, &[], &state, &scene);
            for j in 0..n2 {
                for i in 0..n1 {
                    let (c, idx) = (j * n1 + i, i * n2 + j);
                    let err = (g[c] - bg[idx]).abs() / (1.0 + bg[idx]);
                    worst = worst.max(err);
                    assert!(
                        err <= 5e-4,
                        "gap {state:?} {idx}: {} vs {} ({scene:?})",
                        g[c],
                        bg[idx]
                    );
                }
            }
        }
        assert!(worst > 0.0, "the scenes exercise the term");
    }

    /// F's feature of the straight-on control, one leader `gap` m ahead along the bend.
    fn leader_risk(v: f64, v_lead: f64, gap: f64) -> f64 {
        let grid = ControlGrid::paper_default();
        let risk = PathRisk::default();
        let course = arc_course();
        let table = PathTable::new(&grid, 1.2, risk.instants);
        let mut scene = Scene::new();
        let (x, y, th) = on_arc(gap + 4.5, 0.0);
        scene
            .push_user(Body::new(x, y, th, v_lead, 4.5, 1.8))
            .unwrap();
        let (_, g) = columns(
            &risk,
            &table,
            &grid,
            &course,
            &[],
            &State::new(0.0, 0.0, v, 0.0),
            &scene,
        );
        g[grid.len() / 2]
    }

    /// F's feature of the straight-on control and of the sharpest left turn, with one road
    /// user at `(s, n)` of the straight before the bend at speed `v_u`; the car at station 0.
    fn behind_risk(s: f64, n: f64, v_u: f64) -> (f64, f64) {
        let grid = ControlGrid::paper_default();
        let risk = PathRisk::default();
        let course = arc_course();
        let table = PathTable::new(&grid, 1.2, risk.instants);
        let mut scene = Scene::new();
        scene
            .push_user(Body::new(s, n, 0.0, v_u, 4.5, 1.8))
            .unwrap();
        let (_, g) = columns(
            &risk,
            &table,
            &grid,
            &course,
            &[],
            &State::new(-60.0, 0.0, 20.0, 0.0),
            &scene,
        );
        let n1 = grid.u1_axis().count();
        let n2 = grid.u2_axis().count();
        // Column-major: control (i, j) at j * n1 + i; the middle u1, middle and last u2.
        (g[(n2 / 2) * n1 + n1 / 2], g[(n2 - 1) * n1 + n1 / 2])
    }

    #[test]
    fn a_faster_car_behind_in_the_next_lane_makes_a_swerve_into_it_risky() {
        // 8 m behind in the left lane at 28 m/s: turning left cuts in front of it.
        let (straight, left) = behind_risk(-60.0 - 12.5, 3.0, 28.0);
        assert!(
            left > 0.5 && left > 10.0 * straight.max(1e-3),
            "straight {straight}, left {left}"
        );
        // The same car slower than the ego, or following in the ego's own lane: nothing.
        let (s, l) = behind_risk(-60.0 - 12.5, 3.0, 15.0);
        assert!(s == 0.0 && l == 0.0, "{s} {l}");
        let (s, l) = behind_risk(-60.0 - 12.5, 0.0, 28.0);
        assert!(s == 0.0 && l == 0.0, "{s} {l}");
    }

    #[test]
    fn the_gap_risk_keeps_a_time_gap() {
        // The same 20 m gap to a leader at the car's own speed: risky at 20 m/s, hardly at 5;
        // the same time gap (1 s) is about as risky at both speeds.
        let (slow, fast) = (leader_risk(5.0, 5.0, 20.0), leader_risk(20.0, 20.0, 20.0));
        assert!(fast > 0.5 && slow < 0.1 * fast, "fast {fast} slow {slow}");
        let (a, b) = (leader_risk(10.0, 10.0, 10.0), leader_risk(20.0, 20.0, 20.0));
        assert!((a / b - 1.0).abs() < 0.3, "{a} vs {b}");
    }

    #[test]
    fn a_leader_round_the_bend_is_seen_and_closing_speed_raises_the_risk() {
        // 100 m ahead on a 150 m bend the leader is 30 m off the car's heading line.
        let same = leader_risk(20.0, 20.0, 60.0);
        let closing = leader_risk(20.0, 10.0, 100.0);
        let stopped = leader_risk(20.0, 0.0, 100.0);
        assert!(closing > 0.3, "{closing}");
        assert!(
            stopped > closing && closing > same,
            "{stopped} {closing} {same}"
        );
    }
}
