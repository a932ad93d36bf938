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
//!   one drifting towards the lane does. Road users behind the car (station of the centre
//!   below the car's) are not counted: a driver answers for the road ahead.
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
pub const PATH_FEATURE_NAMES: [&str; 6] = ["dc^2", "obstacle_path", "speed_error^2", "u1^2", "u2^2", "road_user_gap"];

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
}

impl Default for PathRisk {
    fn default() -> Self {
        Self { length: 4.5, width: 1.8, instants: 6, time_gap: 1.0, standstill: 2.0, decel: 1.0, lateral: 0.3 }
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
        Ok(Self { time_gap: tau, ..*self })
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
}

/// Buffers of the `path` terms, reused across decisions.
#[derive(Debug, Clone, Default)]
pub(crate) struct PathScratch {
    obstacles: Vec<Near>,
    users: Vec<LaneUser>,
    /// Per body and control of a column: the smallest exponent (obstacles) or squared
    /// normalised gap (road users) over the instants.
    zmin: Vec<f64>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    vs: Vec<f64>,
    sins: Vec<f64>,
    coss: Vec<f64>,
    /// Per pose, in the lane's frame: station, offset, half extents, speed along the lane,
    /// the speed part of `s*` and the closing-speed factor.
    lane: LanePoses,
    /// The grid's accelerations, one per row of a column.
    u1s: Vec<f64>,
}

#[derive(Debug, Clone, Default)]
struct LanePoses {
    se: Vec<f64>,
    ne: Vec<f64>,
    es: Vec<f64>,
    en: Vec<f64>,
    vcp: Vec<f64>,
    base: Vec<f64>,
    vb: Vec<f64>,
}

/// The lane's frame at the car: station, offset, tangent and curvature of the centre line.
#[derive(Debug, Clone, Copy)]
struct LaneFrame {
    s: f64,
    n: f64,
    sin: f64,
    cos: f64,
    kappa: f64,
}

/// Half-length of the centred difference that estimates the centre line's curvature (m).
const CURVATURE_SPAN: f64 = 2.0;

impl LaneFrame {
    fn at(course: &Course, state: &State) -> Self {
        let near = course.nearest(state.x, state.y);
        let (_, th) = course.point_at(near.station);
        let lo = (near.station - CURVATURE_SPAN).max(0.0);
        let hi = (near.station + CURVATURE_SPAN).min(course.length());
        let kappa = if hi > lo { crate::scene::wrap(course.point_at(hi).1 - course.point_at(lo).1) / (hi - lo) } else { 0.0 };
        let (sin, cos) = libm::sincos(th);
        Self { s: near.station, n: near.lateral, sin, cos, kappa }
    }
}

impl LaneUser {
    fn of(course: &Course, b: &Body) -> Self {
        let near = course.nearest(b.x, b.y);
        let (_, th) = course.point_at(near.station);
        let (sp, cp) = libm::sincos(b.psi - th);
        let (hl, hw) = (0.5 * b.length, 0.5 * b.width);
        Self { s: near.station, n: near.lateral, vs: b.v * cp, vn: b.v * sp, es: hl * cp.abs() + hw * sp.abs(), en: hl * sp.abs() + hw * cp.abs() }
    }
}

fn near_of(b: &Body) -> Near {
    let (s, c) = libm::sincos(b.psi);
    Near { x: b.x, y: b.y, vx: b.v * c, vy: b.v * s, psi_sin: s, psi_cos: c, v: b.v, half_l: 0.5 * b.length, half_w: 0.5 * b.width }
}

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

    // The obstacles some control can come near: d >= centre distance - reach - diagonals.
    ps.obstacles.clear();
    for b in course_obstacles.iter().chain(scene.obstacles()) {
        let lb = (b.x - state.x).hypot(b.y - state.y) - reach - half_diag - 0.5 * b.length.hypot(b.width);
        if lb <= zc * d_o {
            ps.obstacles.push(near_of(b));
        }
    }
    // Road users, in the lane's frame. The car's: station, offset, tangent, curvature.
    ps.users.clear();
    let frame = if scene.users().is_empty() { None } else { Some(LaneFrame::at(course, state)) };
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
        }
    }
    let (n_o, n_u) = (ps.obstacles.len(), ps.users.len());
    if n_o + n_u == 0 {
        return;
    }

    let controls = grid.controls();
    let (sp, cp) = libm::sincos(state.psi);
    let inv_do2 = 1.0 / (d_o * d_o);
    let (hl, hw) = (0.5 * risk.length, 0.5 * risk.width);
    let inv_lat = 1.0 / risk.lateral;
    let inv_2b = 0.5 / risk.decel;
    let PathScratch { obstacles, users, zmin, xs, ys, vs, sins, coss, lane, u1s } = ps;
    zmin.resize((n_o + n_u) * n1, 0.0);
    for buf in [&mut *xs, &mut *ys, &mut *vs, &mut *sins, &mut *coss, &mut lane.se, &mut lane.ne, &mut lane.es, &mut lane.en, &mut lane.vcp, &mut lane.base, &mut lane.vb] {
        buf.resize(n1, 0.0);
    }
    let inv_k = 1.0 / user_instants(k_n) as f64;
    // Row i of every column has the same u1 (the grid is a product of its axes).
    u1s.clear();
    u1s.extend((0..n1).map(|i| controls[i * n2].u1));
    let u1s = &u1s[..n1];
    let u1_min = u1s.iter().copied().fold(f64::INFINITY, f64::min);
    let stops_before = |t: f64| moving_time(v0, u1_min, t) < t;
    for j in 0..n2 {
        zmin[..n_o * n1].fill(f64::INFINITY);
        zmin[n_o * n1..].fill(0.0);
        for k in 0..k_n {
            // Without obstacles near, only the road users' instants need the poses.
            if n_o == 0 && !is_user_instant(k, k_n) {
                continue;
            }
            let t = table.times[k];
            let c = table.turns[j * k_n + k];
            let (sr, cr) = table.rot[j * k_n + k];
            // Heading of the column at t_k: psi + u2 t_k, by rotating (cos psi, sin psi).
            let (s_k, c_k) = (sp * cr + cp * sr, cp * cr - sp * sr);
            let (a0, c0) = (v0 * c.a0, v0 * c.c0);
            {
                let (xs, ys, vs, sins, coss, u1s) = (&mut xs[..n1], &mut ys[..n1], &mut vs[..n1], &mut sins[..n1], &mut coss[..n1], &u1s[..n1]);
                // The branch-free formula for every control (vectorised), then the few that
                // stop within t_k by propagation.
                for i in 0..n1 {
                    let u1 = u1s[i];
                    let along = a0 + u1 * c.a1;
                    let cross = c0 + u1 * c.c1;
                    xs[i] = state.x + along * cp - cross * sp;
                    ys[i] = state.y + along * sp + cross * cp;
                    vs[i] = v0 + u1 * t;
                }
                sins.fill(s_k);
                coss.fill(c_k);
                if stops_before(t) {
                    for i in 0..n1 {
                        let u: Control = controls[i * n2 + j];
                        if moving_time(v0, u.u1, t) < t {
                            let p = propagate(state, u, t);
                            let (s, co) = libm::sincos(p.psi);
                            (xs[i], ys[i], vs[i], sins[i], coss[i]) = (p.x, p.y, p.v, s, co);
                        }
                    }
                }
            }
            {
                let (xs, ys, sins, coss) = (&xs[..n1], &ys[..n1], &sins[..n1], &coss[..n1]);
                for (o, ob) in obstacles.iter().enumerate() {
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
            if let (Some(fr), true) = (&frame, n_u > 0 && is_user_instant(k, k_n)) {
                // The poses in the lane's frame, once for every road user.
                let LanePoses { se, ne, es, en, vcp, base, vb } = lane;
                let (se, ne, es, en, vcp, base, vb) =
                    (&mut se[..n1], &mut ne[..n1], &mut es[..n1], &mut en[..n1], &mut vcp[..n1], &mut base[..n1], &mut vb[..n1]);
                let (xs, ys, vs, sins, coss) = (&xs[..n1], &ys[..n1], &vs[..n1], &sins[..n1], &coss[..n1]);
                for i in 0..n1 {
                    let (dx, dy) = (xs[i] - state.x, ys[i] - state.y);
                    let ds = dx * fr.cos + dy * fr.sin;
                    let dn = -dx * fr.sin + dy * fr.cos;
                    se[i] = fr.s + ds;
                    ne[i] = fr.n + dn - 0.5 * fr.kappa * ds * ds;
                    // Relative heading phi = (psi - theta0) - kappa ds, by a small-angle rotation.
                    let (sp0, cp0) = (sins[i] * fr.cos - coss[i] * fr.sin, coss[i] * fr.cos + sins[i] * fr.sin);
                    let b = fr.kappa * ds;
                    let cb = 1.0 - 0.5 * b * b;
                    let (sphi, cphi) = (sp0 * cb - cp0 * b, cp0 * cb + sp0 * b);
                    es[i] = hl * cphi.abs() + hw * sphi.abs();
                    en[i] = hl * sphi.abs() + hw * cphi.abs();
                    let v = vs[i];
                    vcp[i] = v * cphi;
                    base[i] = risk.standstill + v * risk.time_gap;
                    vb[i] = v * inv_2b;
                }
                let (qmin2, qmax2) = (Q_MIN * Q_MIN, Q_MAX * Q_MAX);
                let (se, ne, es, en, vcp, base, vb) = (&se[..n1], &ne[..n1], &es[..n1], &en[..n1], &vcp[..n1], &base[..n1], &vb[..n1]);
                for (r, us) in users.iter().enumerate() {
                    let z = &mut zmin[(n_o + r) * n1..(n_o + r + 1) * n1];
                    let z = &mut z[..n1];
                    let (su, nu) = (us.s + us.vs * t, us.n + us.vn * t);
                    // Its gap to the strip the car covers on the centre line.
                    let strip = (nu.abs() - us.en - hw).max(0.0);
                    // Branch-free, one division: R = s*^2 / max(ga^2 + (qc s*)^2, q_min^2 s*^2)
                    // - 1/q_max^2, zero beyond q_max or behind the car.
                    for i in 0..n1 {
                        let ga = (su - se[i] - es[i] - us.es).max(0.0);
                        let gc = ((nu - ne[i]).abs() - en[i] - us.en).max(0.0).min(strip);
                        let s_star = base[i] + vb[i] * (vcp[i] - us.vs).max(0.0);
                        let sst = s_star * s_star;
                        let qc = gc * inv_lat * s_star;
                        let den = (ga * ga + qc * qc).max(qmin2 * sst);
                        let risk_i = sst / den - 1.0 / qmax2;
                        z[i] += if (su >= se[i]) & (den < qmax2 * sst) { risk_i } else { 0.0 };
                    }
                }
            }
        }
        let (kcol, gcol) = (&mut kernel[j * n1..(j + 1) * n1], &mut gap[j * n1..(j + 1) * n1]);
        for body in 0..n_o {
            for (o, &z) in kcol.iter_mut().zip(&zmin[body * n1..(body + 1) * n1]) {
                if z <= Z_CUTOFF {
                    *o += crate::fastmath::exp_neg(z);
                }
            }
        }
        for body in n_o..n_o + n_u {
            for (o, &r) in gcol.iter_mut().zip(&zmin[body * n1..(body + 1) * n1]) {
                *o += r * inv_k;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernels by direct evaluation at each instant, with `propagate`.
    #[allow(clippy::too_many_arguments)]
    fn brute(risk: &PathRisk, grid: &ControlGrid, course: &Course, preview: f64, d_o: f64, obst: &[Body], state: &State, scene: &Scene) -> (Vec<f64>, Vec<f64>) {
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
                    let ha = 0.5 * b.length * dpsi.cos().abs() + 0.5 * b.width * dpsi.sin().abs() + 0.5 * risk.length;
                    let hc = 0.5 * b.length * dpsi.sin().abs() + 0.5 * b.width * dpsi.cos().abs() + 0.5 * risk.width;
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
            let (lo, hi) = ((ne.station - 2.0).max(0.0), (ne.station + 2.0).min(course.length()));
            let kappa = crate::scene::wrap(course.point_at(hi).1 - course.point_at(lo).1) / (hi - lo);
            for b in scene.users() {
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
                    if su < se {
                        continue;
                    }
                    // phi = (psi - th0) - kappa ds, the correction by the small-angle rotation.
                    let bb = kappa * ds;
                    let (sp0, cp0) = (p.psi - th0).sin_cos();
                    let cb = 1.0 - 0.5 * bb * bb;
                    let (sphi, cphi) = (sp0 * cb - cp0 * bb, cp0 * cb + sp0 * bb);
                    let es = 0.5 * risk.length * cphi.abs() + 0.5 * risk.width * sphi.abs();
                    let en = 0.5 * risk.length * sphi.abs() + 0.5 * risk.width * cphi.abs();
                    let ga = (su - se - es - es_u).max(0.0);
                    let strip = (nu_t.abs() - en_u - 0.5 * risk.width).max(0.0);
                    let gc = ((nu_t - n_e).abs() - en - en_u).max(0.0).min(strip);
                    let closing = (p.v * cphi - vs_u).max(0.0);
                    let s_star = risk.standstill + p.v * risk.time_gap + p.v * closing / (2.0 * risk.decel);
                    let q2 = (ga / s_star).powi(2) + (gc / risk.lateral).powi(2);
                    zm += if q2 >= 16.0 { 0.0 } else { 1.0 / q2.max(1e-4) - 1.0 / 16.0 };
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
        let obst = [Body::new(tx, ty, tth, 0.0, 0.3, 0.3), Body::new(400.0, 0.0, 0.0, 0.0, 0.3, 0.3)];
        let mut scene = Scene::new();
        let (x, y, th) = on_arc(45.0, 0.2);
        scene.push_user(Body::new(x, y, th + 0.02, 10.0, 4.5, 1.8)).unwrap();
        let (x, y, th) = on_arc(20.0, 3.1);
        scene.push_user(Body::new(x, y, th, 25.0, 12.0, 2.5)).unwrap();
        scene.push_user(Body::new(-20.0, 0.0, 0.0, 25.0, 4.5, 1.8)).unwrap();
        let (x, y, th) = on_arc(38.0, -2.0);
        scene.push_obstacle(Body::new(x, y, th + 0.3, 0.0, 12.0, 2.5)).unwrap();
        let n1 = grid.u1_axis().count();
        let n2 = grid.u2_axis().count();
        let (x1, y1, th1) = on_arc(25.0, 0.5);
        let (x2, y2, th2) = on_arc(28.0, 0.0);
        for state in [State::new(-10.0, 0.0, 20.0, 0.0), State::new(x1, y1, 1.0, th1 + 0.1), State::new(x2, y2, 0.0, th2), State::new(5.0, 0.3, 15.0, 0.05)] {
            let (mut k, mut g) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
            let mut ps = PathScratch::default();
            fill_path_columns(&risk, &table, &grid, &course, &obst, 0.3, &state, &scene, &mut ps, &mut k, &mut g);
            let (bk, bg) = brute(&risk, &grid, &course, preview, 0.3, &obst, &state, &scene);
            let mut any = (false, false);
            for j in 0..n2 {
                for i in 0..n1 {
                    let (c, idx) = (j * n1 + i, i * n2 + j);
                    assert!((k[c] - bk[idx]).abs() <= 1e-9 * (1.0 + bk[idx]), "kernel {state:?} {idx}: {} vs {}", k[c], bk[idx]);
                    assert!((g[c] - bg[idx]).abs() <= 1e-9 * (1.0 + bg[idx]), "gap {state:?} {idx}: {} vs {}", g[c], bg[idx]);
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

    /// F's feature of the straight-on control, one leader `gap` m ahead along the bend.
    fn leader_risk(v: f64, v_lead: f64, gap: f64) -> f64 {
        let grid = ControlGrid::paper_default();
        let risk = PathRisk::default();
        let course = arc_course();
        let table = PathTable::new(&grid, 1.2, risk.instants);
        let mut ps = PathScratch::default();
        let mut scene = Scene::new();
        let (x, y, th) = on_arc(gap + 4.5, 0.0);
        scene.push_user(Body::new(x, y, th, v_lead, 4.5, 1.8)).unwrap();
        let (mut k, mut g) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
        fill_path_columns(&risk, &table, &grid, &course, &[], 0.3, &State::new(0.0, 0.0, v, 0.0), &scene, &mut ps, &mut k, &mut g);
        g[grid.len() / 2]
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
        assert!(stopped > closing && closing > same, "{stopped} {closing} {same}");
    }
}
