//! Human-likeness against recorded drivers: closed-loop log replay of CommonRoad scenes and
//! WOSAC-style realism metrics (`riskfield realism`; guide chapter `docs/src/realism.md`).
//!
//! The metrics live here, not in the co-simulation crate, because they need the scene's
//! lanelets (lane centre, road surface, lane changes) from `riskfield-scenario`, which the
//! co-simulation crate does not depend on; SUMO's part of the replay is
//! [`riskfield_cosim::replay`].
//!
//! ## Episodes
//! Every recorded vehicle with at least [`MIN_STEPS`] steps is tested in turn
//! ([`EpisodeData`]): from its first recorded state, for `n = min(horizon / dt, its track)`
//! steps, among every other obstacle replayed as recorded (they do not react). The models:
//!
//! - `riskfield-path`: the `path` risk model with the weights, preview and time gap of a
//!   `fit.json` ([`FittedWeights`]), on the course of the lane it starts in, seeing the
//!   replayed vehicles as road users; controls sampled from the model's choice distribution;
//! - `riskfield-paper`: the paper's risk model with Table 1's median weights, preview 1.2 s;
//! - `krauss`, `idm`, `sl2015`: SUMO's models in SUMO ([`riskfield_cosim::replay`]);
//! - `const-velocity`: the first state's speed and heading kept (one deterministic rollout,
//!   repeated).
//!
//! The risk-field models and `const-velocity` need no SUMO: the others are replayed exactly as
//! recorded and do not react, so SUMO would only place them where the record already says.
//! All models are scored by the same geometry, computed here from the rollouts and the record.
//!
//! ## Metrics (formulas in the guide)
//! Per step `j` of an episode, features of the tested vehicle: speed, longitudinal
//! acceleration, yaw rate, lateral offset from the centre of the lanelet it is on, distance to
//! the nearest other vehicle (rectangle to rectangle), time gap and time to collision to the
//! leader in its lane (capped at 10 s); per episode: collision, off-road and lane-change
//! indicators. Each feature's log-likelihood is that of the recorded value under a histogram of
//! the rollouts' values at the same step ([`FEATURES`] gives bins and ranges; additive
//! smoothing [`PSEUDO_COUNT`]), averaged over steps; its likelihood is `exp` of that, and the
//! realism score the mean of the ten likelihoods. Displacement: ADE and FDE at 1, 2, 4, 8 s
//! (averaged over rollouts) and minADE; rates per vehicle-km of collisions, off-road episodes
//! and lane changes, for the models and for the recording itself.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use riskfield_cosim::replay::{Episode, Rollout};
use riskfield_cosim::ReplayPose;
use riskfield_model::{
    propagate, Control, Course, Model, RiskKind, Sampler, Scene, State, Weights, Workspace,
};
use riskfield_scenario::commonroad::{Lanelet, Scenario};
use riskfield_scenario::import::{nav_angle, NetPlan};
use riskfield_scenario::real::{occupied_lanelets, road_users, vehicle, TargetSpeed};
use serde::{Deserialize, Serialize};

use crate::real::{field_for, usable, Setup};
use crate::{mix_seed, Result, StudyError};

/// Fewest steps of a tested vehicle's track (1 s at 0.1 s).
pub const MIN_STEPS: usize = 10;
/// Additive smoothing of every histogram bin (counts).
pub const PSEUDO_COUNT: f64 = 0.1;
/// Horizons of ADE and FDE (s).
pub const ADE_HORIZONS: [f64; 4] = [1.0, 2.0, 4.0, 8.0];
/// Cap of time gap and time to collision (s): "no leader" and "not closing" count as it.
pub const GAP_CAP: f64 = 10.0;

/// The models of a realism benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RealismModel {
    /// The `path` risk model with fitted weights.
    RiskfieldPath,
    /// The paper's risk model with Table 1's median weights.
    RiskfieldPaper,
    /// SUMO's Krauss.
    Krauss,
    /// SUMO's IDM.
    Idm,
    /// SUMO's Krauss with the SL2015 sublane lane changer.
    Sl2015,
    /// Constant speed and heading.
    ConstVelocity,
}

impl RealismModel {
    /// All six, in the leaderboard's default order.
    pub const ALL: [RealismModel; 6] = [
        Self::RiskfieldPath,
        Self::RiskfieldPaper,
        Self::Krauss,
        Self::Idm,
        Self::Sl2015,
        Self::ConstVelocity,
    ];

    /// The name on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::RiskfieldPath => "riskfield-path",
            Self::RiskfieldPaper => "riskfield-paper",
            Self::Krauss => "krauss",
            Self::Idm => "idm",
            Self::Sl2015 => "sl2015",
            Self::ConstVelocity => "const-velocity",
        }
    }

    /// SUMO's vType of the model ([`riskfield_cosim::replay::replay_vtypes_xml`]), if SUMO
    /// drives it.
    pub fn sumo_vtype(self) -> Option<&'static str> {
        match self {
            Self::Krauss => Some("rf_krauss"),
            Self::Idm => Some("rf_idm"),
            Self::Sl2015 => Some("rf_sl2015"),
            _ => None,
        }
    }
}

impl std::str::FromStr for RealismModel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown model {s:?} (expected {})",
                    Self::ALL
                        .iter()
                        .map(|m| m.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
    }
}

/// Weights, preview and time gap of a `fit.json` (the pooled fit of `fit --commonroad --all`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedWeights {
    /// A..F as sampled: a weight the fit could not identify takes the value the fit used for
    /// it, an unbounded one [`crate::real::WEIGHT_CAP`].
    pub values: Vec<f64>,
    /// Preview (s).
    pub preview: f64,
    /// Road-user time gap (s).
    pub time_gap: f64,
    /// Obstacle diameter (m).
    pub obstacle_width: f64,
    /// The speed term's horizon (s; `speed_horizon` of the fit file, absent = none).
    pub speed_horizon: Option<f64>,
}

impl FittedWeights {
    /// Reads the weights of fit file text `text` (named `path` in errors).
    pub fn parse(text: &str, path: &std::path::Path) -> Result<FittedWeights> {
        let v = riskfield_fit::report::parse_fit_file(text, path)
            .map_err(|e| StudyError::Invalid(e.to_string()))?;
        let bad = |what: String| StudyError::Invalid(format!("{}: {what}", path.display()));
        let mut values = Vec::new();
        for name in ["A", "B", "C", "D", "E", "F"] {
            let used = v
                .get("unidentified")
                .and_then(|u| u.as_array())
                .and_then(|u| {
                    u.iter()
                        .find(|o| o.get("weight").and_then(|w| w.as_str()) == Some(name))
                })
                .and_then(|o| o.get("value_used"))
                .and_then(|x| x.as_f64());
            let val = match v.get(name) {
                Some(x) if x.is_number() => x.as_f64(),
                Some(x) if x.is_null() => Some(used.unwrap_or(0.0)),
                None if name == "F" => None,
                _ => {
                    return Err(bad(format!(
                    "weight {name} is missing (not a fit of `fit --commonroad --all --risk path`?)"
                )))
                }
            };
            if let Some(x) = val {
                values.push(x);
            }
        }
        if values.len() != 6 {
            return Err(bad(
                "no weight F: the weights must come from a `--risk path` fit".into(),
            ));
        }
        let num = |k: &str, d: f64| v.get(k).and_then(|x| x.as_f64()).unwrap_or(d);
        Ok(FittedWeights {
            values: usable(&values),
            preview: num("preview", 1.2),
            time_gap: num("time_gap", 1.0),
            obstacle_width: num("obstacle_width", 0.3),
            speed_horizon: v.get("speed_horizon").and_then(|x| x.as_f64()),
        })
    }
}

/// Another vehicle at one step: centre, heading, speed, size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Other {
    /// Index into [`EpisodeData::other_ids`].
    pub who: usize,
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Math heading (rad).
    pub psi: f64,
    /// Speed (m/s).
    pub v: f64,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

/// One tested vehicle (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeData {
    /// Its id.
    pub id: String,
    /// Step (s).
    pub dt: f64,
    /// Its recorded first time (s).
    pub t0: f64,
    /// Its recorded states `[x, y, psi, v]` at steps `0..=n` (centre, heading unwrapped).
    pub recorded: Vec<[f64; 4]>,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
    /// The ids of the other obstacles.
    pub other_ids: Vec<String>,
    /// The other obstacles present at each step.
    pub others: Vec<Vec<Other>>,
    /// The lanelets it visits (for its SUMO route).
    pub lanelets: Vec<i64>,
}

/// The episodes of `scn` with at most `horizon` s each (see the module docs).
pub fn episodes(scn: &Scenario, horizon: f64) -> Vec<EpisodeData> {
    let max_steps = (horizon / scn.dt).round() as usize;
    let mut out = Vec::new();
    for o in scn.vehicles() {
        if o.states.len() <= MIN_STEPS {
            continue;
        }
        let s0 = o.states[0].step;
        // Steps must follow each other (a gap ends the episode).
        let mut n = 0;
        while n < max_steps && n + 1 < o.states.len() && o.states[n + 1].step == s0 + n as i64 + 1 {
            n += 1;
        }
        if n < MIN_STEPS {
            continue;
        }
        let rows = riskfield_scenario::real::rows_of(o, scn.dt);
        let recorded: Vec<[f64; 4]> = rows[..=n]
            .iter()
            .map(|r| [r.state.x, r.state.y, r.state.psi, r.state.v])
            .collect();
        let mut other_ids = Vec::new();
        let mut others = vec![Vec::new(); n + 1];
        for p in scn.obstacles.iter().filter(|p| p.id != o.id) {
            let who = other_ids.len();
            other_ids.push(p.id.clone());
            for (j, slot) in others.iter_mut().enumerate() {
                let st = if p.dynamic {
                    p.states.iter().find(|s| s.step == s0 + j as i64)
                } else {
                    p.states.first()
                };
                if let Some(s) = st {
                    slot.push(Other {
                        who,
                        x: s.x,
                        y: s.y,
                        psi: s.psi,
                        v: s.v,
                        length: p.length,
                        width: p.width,
                    });
                }
            }
        }
        let lanelets = occupied_lanelets(
            scn,
            &recorded
                .iter()
                .map(|r| (r[0], r[1], r[2]))
                .collect::<Vec<_>>(),
        );
        out.push(EpisodeData {
            id: o.id.clone(),
            dt: scn.dt,
            t0: s0 as f64 * scn.dt,
            recorded,
            length: o.length,
            width: o.width,
            other_ids,
            others,
            lanelets,
        });
    }
    out
}

impl EpisodeData {
    /// Number of steps after the first.
    pub fn steps(&self) -> usize {
        self.recorded.len() - 1
    }

    /// The episode as SUMO's log replay drives it, on a route through `plan`.
    pub fn sumo_episode(&self, plan: &NetPlan) -> Episode {
        let r = self.recorded[0];
        let frames = self
            .others
            .iter()
            .map(|f| {
                f.iter()
                    .map(|o| ReplayPose {
                        id: self.other_ids[o.who].clone(),
                        x: o.x + 0.5 * o.length * o.psi.cos(),
                        y: o.y + 0.5 * o.length * o.psi.sin(),
                        angle: nav_angle(o.psi),
                        speed: o.v,
                        length: o.length,
                        width: o.width,
                    })
                    .collect()
            })
            .collect();
        Episode {
            id: self.id.clone(),
            start: State::new(r[0], r[1], r[3], r[2]),
            length: self.length,
            width: self.width,
            route: plan.route(&self.lanelets),
            frames,
        }
    }
}

/// The recorded track as a rollout.
pub fn recorded_rollout(ep: &EpisodeData) -> Rollout {
    Rollout {
        states: ep.recorded.clone(),
    }
}

/// Constant speed and heading from the first state.
pub fn const_velocity(ep: &EpisodeData) -> Rollout {
    let r = ep.recorded[0];
    let s0 = State::new(r[0], r[1], r[3], r[2]);
    Rollout {
        states: (0..=ep.steps())
            .map(|j| {
                // Straight on at the first speed (`propagate` over a zero step is not the start).
                let s = if j == 0 {
                    s0
                } else {
                    propagate(&s0, Control::new(0.0, 0.0), j as f64 * ep.dt)
                };
                [s.x, s.y, s.psi, s0.v]
            })
            .collect(),
    }
}

/// `n` rollouts of a risk-field model on episode `ep` of `scn` (see the module docs):
/// `kind` `path` with `w`, or `paper` with Table 1's medians and preview 1.2 s.
pub fn riskfield_rollouts(
    scn: &Scenario,
    ep: &EpisodeData,
    kind: RiskKind,
    w: Option<&FittedWeights>,
    n: usize,
    seed: u64,
) -> Result<Vec<Rollout>> {
    let hv = vehicle(scn, &ep.id, TargetSpeed::Rule).map_err(StudyError::Scenario)?;
    let mut setup = Setup::new(kind);
    if kind == RiskKind::Path {
        setup.speed_horizon = w.and_then(|w| w.speed_horizon);
    }
    let course = std::sync::Arc::new(Course::new(hv.segments[0].course.clone())?);
    let (weights, preview, tau, width) = match (kind, w) {
        (RiskKind::Path, Some(w)) => (w.values.clone(), w.preview, w.time_gap, w.obstacle_width),
        (RiskKind::Path, None) => {
            return Err(StudyError::Invalid(
                "riskfield-path needs fitted weights (--weights fit.json)".into(),
            ))
        }
        (RiskKind::Paper, _) => (vec![0.544, 16.349, 0.0, 1.416, 40.782], 1.2, 1.0, 0.3),
    };
    let field = field_for(&setup, course, (hv.length, hv.width), preview, tau)?
        .with_obstacle_diameter(width)?;
    let model = Model::from_field(field, Weights::new(weights)?)?;
    let traffic = road_users(scn, Some(&ep.id)).map_err(StudyError::Scenario)?;
    let r = ep.recorded[0];
    let start = State::new(r[0], r[1], r[3], r[2]);
    let see = kind == RiskKind::Path;
    let out = (0..n)
        .into_par_iter()
        .map(|k| {
            let mut sampler = Sampler::new(mix_seed(seed, k as u64));
            let mut ws = Workspace::default();
            let mut scene = Scene::new();
            let controls = model.field().grid().controls();
            let mut s = start;
            let mut states = Vec::with_capacity(ep.steps() + 1);
            states.push([s.x, s.y, s.psi, s.v]);
            for j in 0..ep.steps() {
                if see {
                    traffic.scene_at(ep.t0 + j as f64 * ep.dt, None, &mut scene);
                }
                let u = controls[sampler.sample(model.decide_in(&s, &scene, &mut ws))];
                s = propagate(&s, u, ep.dt);
                states.push([s.x, s.y, s.psi, s.v]);
            }
            Rollout { states }
        })
        .collect();
    Ok(out)
}

// ----- geometry -----

fn corners(x: f64, y: f64, psi: f64, l: f64, w: f64) -> [[f64; 2]; 4] {
    let (c, s) = (psi.cos(), psi.sin());
    let (hl, hw) = (0.5 * l, 0.5 * w);
    [
        [x + hl * c - hw * s, y + hl * s + hw * c],
        [x - hl * c - hw * s, y - hl * s + hw * c],
        [x - hl * c + hw * s, y - hl * s - hw * c],
        [x + hl * c + hw * s, y + hl * s - hw * c],
    ]
}

fn overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let (p, q) = (poly[i], poly[(i + 1) % 4]);
            let (nx, ny) = (q[1] - p[1], p[0] - q[0]);
            let proj = |r: &[[f64; 2]; 4]| {
                r.iter()
                    .map(|c| c[0] * nx + c[1] * ny)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |m, v| {
                        (m.0.min(v), m.1.max(v))
                    })
            };
            let (a0, a1) = proj(a);
            let (b0, b1) = proj(b);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
    }
    true
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Distance between two rectangles (0 when they overlap).
pub fn rect_distance(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    if overlap(a, b) {
        return 0.0;
    }
    let mut d = f64::INFINITY;
    for (p, q) in [(a, b), (b, a)] {
        for c in p {
            for i in 0..4 {
                d = d.min(point_segment(*c, q[i], q[(i + 1) % 4]));
            }
        }
    }
    d
}

/// Signed lateral offset (left positive) of `(x, y)` from the centre line of the lanelet it is
/// on (among those running within 90 degrees of `psi`; the nearest such centre line when it is
/// on none), and whether it is on any lanelet at all.
fn lane_offset(lanelets: &[Lanelet], x: f64, y: f64, psi: f64) -> (f64, bool) {
    let (hx, hy) = (psi.cos(), psi.sin());
    let mut best_in = f64::INFINITY;
    let mut best_any = f64::INFINITY;
    let mut on_road = false;
    for l in lanelets {
        let inside = l.contains(x, y);
        on_road |= inside;
        let mut near = (f64::INFINITY, 0.0, 0.0);
        for w in l.center.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let len = dx.hypot(dy);
            if len <= 0.0 {
                continue;
            }
            let d = point_segment([x, y], w[0], w[1]);
            if d < near.0 {
                let side = (dx * (y - w[0][1]) - dy * (x - w[0][0])).signum();
                near = (d, side * d, (dx * hx + dy * hy) / len);
            }
        }
        if near.2 <= 0.0 {
            continue;
        }
        if inside && near.1.abs() < best_in.abs() {
            best_in = near.1;
        }
        if near.1.abs() < best_any.abs() {
            best_any = near.1;
        }
    }
    (
        if best_in.is_finite() {
            best_in
        } else {
            best_any
        },
        on_road,
    )
}

// ----- features -----

/// One feature's histogram: name, range and bins (`bins == 2`: an indicator).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Name (column suffix).
    pub name: &'static str,
    /// Lower end of the range (values below count in the first bin).
    pub lo: f64,
    /// Upper end (values above count in the last bin).
    pub hi: f64,
    /// Bins.
    pub bins: usize,
    /// One value per episode rather than per step.
    pub per_episode: bool,
}

/// The ten features (see the module docs).
pub const FEATURES: [Feature; 10] = [
    Feature {
        name: "speed",
        lo: 0.0,
        hi: 40.0,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "acceleration",
        lo: -6.0,
        hi: 6.0,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "yaw_rate",
        lo: -0.6,
        hi: 0.6,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "lateral_offset",
        lo: -2.0,
        hi: 2.0,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "nearest_distance",
        lo: 0.0,
        hi: 40.0,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "time_gap",
        lo: 0.0,
        hi: GAP_CAP,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "ttc",
        lo: 0.0,
        hi: GAP_CAP,
        bins: 20,
        per_episode: false,
    },
    Feature {
        name: "collision",
        lo: 0.0,
        hi: 1.0,
        bins: 2,
        per_episode: true,
    },
    Feature {
        name: "offroad",
        lo: 0.0,
        hi: 1.0,
        bins: 2,
        per_episode: true,
    },
    Feature {
        name: "lane_change",
        lo: 0.0,
        hi: 1.0,
        bins: 2,
        per_episode: true,
    },
];

/// The features of one trajectory: `per_step[f][j]` (NaN where undefined: step 0 of
/// acceleration and yaw rate, steps the trajectory does not reach), `per_episode` the three
/// indicators, and its counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Per-step features, `FEATURES[..7]`, each of `steps + 1` values.
    pub per_step: Vec<Vec<f64>>,
    /// Collision, off-road, lane-change indicators (0 or 1).
    pub per_episode: [f64; 3],
    /// Lane changes.
    pub lane_changes: usize,
    /// Distance driven (m).
    pub distance: f64,
    /// Whether some contact at a step `j >= 1` began as [`Contact::Caused`] (each other
    /// vehicle's contact is judged at its first overlapping step).
    pub caused: bool,
}

/// Who ran into whom, for a contact of the tested vehicle with a replayed one (the replayed
/// vehicles follow their record and do not react, so a tested vehicle slower than its record
/// is run into from behind by its recorded follower; WOSAC counts every overlap, the rates
/// split them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    /// The other vehicle's centre is behind the tested vehicle's centre (`lon < 0` in the
    /// tested vehicle's frame) and in line with it (`|lat| < (w + w_other) / 2`): the
    /// log-replayed follower ran into it.
    HitFromBehind,
    /// Every other contact: the tested vehicle ran into a vehicle ahead, or side-on into one
    /// beside it (a replayed vehicle changing lanes into it counts here too: the split is
    /// conservative against the model).
    Caused,
}

/// The kind of a contact of a tested vehicle at `(x, y)`, heading `psi`, width `w`, with
/// another vehicle centred at `(ox, oy)` of width `ow` (see [`Contact`]).
pub fn contact(x: f64, y: f64, psi: f64, w: f64, ox: f64, oy: f64, ow: f64) -> Contact {
    let (dx, dy) = (ox - x, oy - y);
    let (lon, lat) = (
        dx * psi.cos() + dy * psi.sin(),
        -dx * psi.sin() + dy * psi.cos(),
    );
    if lon < 0.0 && lat.abs() < 0.5 * (w + ow) {
        Contact::HitFromBehind
    } else {
        Contact::Caused
    }
}

fn wrap(a: f64) -> f64 {
    riskfield_cosim::convert::wrap_angle(a)
}

/// The features of `traj` in episode `ep` of `scn`.
pub fn measure(scn: &Scenario, ep: &EpisodeData, traj: &Rollout) -> Measured {
    let n = ep.steps() + 1;
    let mut per_step = vec![vec![f64::NAN; n]; 7];
    let (mut collided, mut off, mut caused) = (false, false, false);
    let mut touched: Vec<usize> = Vec::new();
    let mut distance = 0.0;
    for (j, s) in traj.states.iter().enumerate().take(n) {
        let [x, y, psi, v] = *s;
        per_step[0][j] = v;
        if j > 0 {
            let p = traj.states[j - 1];
            per_step[1][j] = (v - p[3]) / ep.dt;
            per_step[2][j] = wrap(psi - p[2]) / ep.dt;
            distance += (x - p[0]).hypot(y - p[1]);
        }
        let (offset, on_road) = lane_offset(&scn.lanelets, x, y, psi);
        per_step[3][j] = offset;
        if j > 0 && !on_road {
            off = true;
        }
        let me = corners(x, y, psi, ep.length, ep.width);
        let mut nearest = f64::INFINITY;
        let (hx, hy) = (psi.cos(), psi.sin());
        let mut leader: Option<(f64, f64)> = None;
        for o in &ep.others[j] {
            if (o.x - x).hypot(o.y - y) > 60.0 {
                continue;
            }
            let them = corners(o.x, o.y, o.psi, o.length, o.width);
            let d = rect_distance(&me, &them);
            nearest = nearest.min(d);
            if j > 0 && d == 0.0 {
                collided = true;
                // Judged when the contact begins (a non-reactive follower drives on through).
                if !touched.contains(&o.who) {
                    touched.push(o.who);
                    caused |= contact(x, y, psi, ep.width, o.x, o.y, o.width) == Contact::Caused;
                }
            }
            let (dx, dy) = (o.x - x, o.y - y);
            let (lon, lat) = (dx * hx + dy * hy, -dx * hy + dy * hx);
            if lon > 0.0 && lat.abs() < 1.75 {
                let gap = (lon - 0.5 * (ep.length + o.length)).max(0.0);
                if leader.is_none_or(|l| gap < l.0) {
                    leader = Some((gap, o.v));
                }
            }
        }
        per_step[4][j] = nearest.min(FEATURES[4].hi);
        let (tg, ttc) = match leader {
            None => (GAP_CAP, GAP_CAP),
            Some((gap, vl)) => {
                let tg = if v > 0.1 {
                    (gap / v).min(GAP_CAP)
                } else {
                    GAP_CAP
                };
                let ttc = if v > vl {
                    (gap / (v - vl)).min(GAP_CAP)
                } else {
                    GAP_CAP
                };
                (tg, ttc)
            }
        };
        per_step[5][j] = tg;
        per_step[6][j] = ttc;
    }
    let states: Vec<(f64, f64, f64)> = traj
        .states
        .iter()
        .take(n)
        .map(|s| (s[0], s[1], s[2]))
        .collect();
    let lanes = occupied_lanelets(scn, &states);
    let adjacent = |a: i64, b: i64| {
        scn.lanelet(a).is_some_and(|l| {
            [l.adjacent_left, l.adjacent_right]
                .into_iter()
                .flatten()
                .any(|(id, same)| same && id == b)
        })
    };
    let lane_changes = lanes
        .windows(2)
        .filter(|w| w[0] != w[1] && adjacent(w[0], w[1]))
        .count();
    Measured {
        per_step,
        per_episode: [
            f64::from(u8::from(collided)),
            f64::from(u8::from(off)),
            f64::from(u8::from(lane_changes > 0)),
        ],
        lane_changes,
        distance,
        caused,
    }
}

fn bin(f: &Feature, v: f64) -> usize {
    let k = ((v - f.lo) / (f.hi - f.lo) * f.bins as f64).floor();
    (k.max(0.0) as usize).min(f.bins - 1)
}

/// Log-likelihood of `value` under the smoothed histogram of `samples` (NaNs left out);
/// `None` when no sample is defined.
pub fn histogram_loglik(f: &Feature, samples: &[f64], value: f64) -> Option<f64> {
    let defined: Vec<f64> = samples.iter().copied().filter(|v| v.is_finite()).collect();
    if defined.is_empty() || !value.is_finite() {
        return None;
    }
    let b = bin(f, value);
    let count = defined.iter().filter(|v| bin(f, **v) == b).count() as f64;
    Some(((count + PSEUDO_COUNT) / (defined.len() as f64 + PSEUDO_COUNT * f.bins as f64)).ln())
}

/// The scores of one vehicle under one model: `(metric, value)` pairs (see the guide).
pub fn score(scn: &Scenario, ep: &EpisodeData, rollouts: &[Rollout]) -> Vec<(String, f64)> {
    let truth = measure(scn, ep, &recorded_rollout(ep));
    let sims: Vec<Measured> = rollouts.iter().map(|r| measure(scn, ep, r)).collect();
    score_measured(ep, &truth, &sims, rollouts)
}

/// [`score`] from measured features (the metric test feeds it synthetic ones).
pub fn score_measured(
    ep: &EpisodeData,
    truth: &Measured,
    sims: &[Measured],
    rollouts: &[Rollout],
) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    let mut liks = Vec::new();
    for (fi, f) in FEATURES.iter().enumerate() {
        let mut ll = Vec::new();
        if f.per_episode {
            let k = fi - 7;
            let samples: Vec<f64> = sims.iter().map(|m| m.per_episode[k]).collect();
            ll.extend(histogram_loglik(f, &samples, truth.per_episode[k]));
        } else {
            for j in 0..truth.per_step[fi].len() {
                let samples: Vec<f64> = sims
                    .iter()
                    .map(|m| m.per_step[fi].get(j).copied().unwrap_or(f64::NAN))
                    .collect();
                ll.extend(histogram_loglik(f, &samples, truth.per_step[fi][j]));
            }
        }
        if !ll.is_empty() {
            let mean = ll.iter().sum::<f64>() / ll.len() as f64;
            out.push((format!("loglik_{}", f.name), mean));
            out.push((format!("lik_{}", f.name), mean.exp()));
            liks.push(mean.exp());
        }
    }
    if liks.len() == FEATURES.len() {
        out.push((
            "realism".into(),
            liks.iter().sum::<f64>() / liks.len() as f64,
        ));
    }
    // Displacement.
    let disp = |r: &Rollout, j: usize| {
        r.states
            .get(j)
            .map(|s| (s[0] - ep.recorded[j][0]).hypot(s[1] - ep.recorded[j][1]))
    };
    for h in ADE_HORIZONS {
        let nh = (h / ep.dt).round() as usize;
        if nh > ep.steps() || rollouts.is_empty() {
            continue;
        }
        let ade: Vec<f64> = rollouts
            .iter()
            .filter_map(|r| {
                (1..=nh)
                    .map(|j| disp(r, j))
                    .collect::<Option<Vec<f64>>>()
                    .map(|d| d.iter().sum::<f64>() / nh as f64)
            })
            .collect();
        let fde: Vec<f64> = rollouts.iter().filter_map(|r| disp(r, nh)).collect();
        if !ade.is_empty() {
            out.push((
                format!("ade_{h}s"),
                ade.iter().sum::<f64>() / ade.len() as f64,
            ));
        }
        if !fde.is_empty() {
            out.push((
                format!("fde_{h}s"),
                fde.iter().sum::<f64>() / fde.len() as f64,
            ));
        }
    }
    let whole: Vec<f64> = rollouts
        .iter()
        .filter(|r| r.states.len() > 1)
        .map(|r| {
            let m = (r.states.len() - 1).min(ep.steps());
            (1..=m).filter_map(|j| disp(r, j)).sum::<f64>() / m as f64
        })
        .collect();
    if let Some(min) = whole.iter().copied().reduce(f64::min) {
        out.push(("min_ade".into(), min));
    }
    // Rates: per rollout, then per vehicle-km in the summary.
    let k = sims.len().max(1) as f64;
    out.push((
        "km".into(),
        sims.iter().map(|m| m.distance).sum::<f64>() / k / 1000.0,
    ));
    out.push((
        "collisions".into(),
        sims.iter().map(|m| m.per_episode[0]).sum::<f64>() / k,
    ));
    let caused = sims.iter().filter(|m| m.caused).count() as f64 / k;
    out.push(("collisions_caused".into(), caused));
    out.push((
        "collisions_hit".into(),
        sims.iter().map(|m| m.per_episode[0]).sum::<f64>() / k - caused,
    ));
    out.push((
        "offroad".into(),
        sims.iter().map(|m| m.per_episode[1]).sum::<f64>() / k,
    ));
    out.push((
        "lane_changes".into(),
        sims.iter().map(|m| m.lane_changes as f64).sum::<f64>() / k,
    ));
    out
}

/// The recording's own rates (as `score`'s `km`, `collisions`, `offroad`, `lane_changes`).
pub fn recorded_scores(scn: &Scenario, ep: &EpisodeData) -> Vec<(String, f64)> {
    let m = measure(scn, ep, &recorded_rollout(ep));
    vec![
        ("km".into(), m.distance / 1000.0),
        ("collisions".into(), m.per_episode[0]),
        ("collisions_caused".into(), f64::from(u8::from(m.caused))),
        (
            "collisions_hit".into(),
            m.per_episode[0] - f64::from(u8::from(m.caused)),
        ),
        ("offroad".into(), m.per_episode[1]),
        ("lane_changes".into(), m.lane_changes as f64),
    ]
}

/// One row of `scores.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreRow {
    /// Model (or `recorded`).
    pub model: String,
    /// Scenario (benchmark id).
    pub scenario: String,
    /// Vehicle id.
    pub vehicle: String,
    /// Metric.
    pub metric: String,
    /// Value.
    pub value: f64,
}

/// One row of `summary.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    /// Model (or `recorded`).
    pub model: String,
    /// Metric (`*_per_km` for rates).
    pub metric: String,
    /// Mean over vehicles (rates: sum over vehicles of counts / sum of km).
    pub mean: f64,
    /// 2.5 % bootstrap quantile.
    pub ci_low: f64,
    /// 97.5 % bootstrap quantile.
    pub ci_high: f64,
    /// Vehicles.
    pub n: usize,
}

/// Bootstrap replicates of the summary.
pub const BOOTSTRAP: usize = 1000;

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos.fract());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

/// Means with bootstrap intervals over vehicles (resampled with replacement, [`BOOTSTRAP`]
/// times, seed `seed`), per model and metric; the counts `collisions`, `offroad`,
/// `lane_changes` become rates per vehicle-km (sum of counts over sum of km).
pub fn summarize(rows: &[ScoreRow], seed: u64) -> Vec<SummaryRow> {
    let mut models: Vec<String> = Vec::new();
    for r in rows {
        if !models.contains(&r.model) {
            models.push(r.model.clone());
        }
    }
    let mut out = Vec::new();
    for model in &models {
        // vehicle key -> metric -> value
        let mut by_vehicle: Vec<(String, HashMap<String, f64>)> = Vec::new();
        let mut metrics: Vec<String> = Vec::new();
        for r in rows.iter().filter(|r| &r.model == model) {
            let key = format!("{}/{}", r.scenario, r.vehicle);
            let i = match by_vehicle.iter().position(|v| v.0 == key) {
                Some(i) => i,
                None => {
                    by_vehicle.push((key, HashMap::new()));
                    by_vehicle.len() - 1
                }
            };
            by_vehicle[i].1.insert(r.metric.clone(), r.value);
            if !metrics.contains(&r.metric) {
                metrics.push(r.metric.clone());
            }
        }
        let n = by_vehicle.len();
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(
            seed,
            models.iter().position(|m| m == model).unwrap_or(0) as u64,
        ));
        let draws: Vec<Vec<usize>> = (0..BOOTSTRAP)
            .map(|_| (0..n).map(|_| rng.gen_range(0..n)).collect())
            .collect();
        for metric in &metrics {
            let rate = matches!(
                metric.as_str(),
                "collisions" | "collisions_caused" | "collisions_hit" | "offroad" | "lane_changes"
            );
            if metric == "km" {
                continue;
            }
            let stat = |idx: &mut dyn Iterator<Item = usize>| -> f64 {
                let (mut s, mut w) = (0.0, 0.0);
                for i in idx {
                    let m = &by_vehicle[i].1;
                    let Some(v) = m.get(metric) else { continue };
                    if rate {
                        s += v;
                        w += m.get("km").copied().unwrap_or(0.0);
                    } else {
                        s += v;
                        w += 1.0;
                    }
                }
                if w > 0.0 {
                    s / w
                } else {
                    f64::NAN
                }
            };
            let mean = stat(&mut (0..n));
            let mut reps: Vec<f64> = draws
                .iter()
                .map(|d| stat(&mut d.iter().copied()))
                .filter(|v| v.is_finite())
                .collect();
            reps.sort_by(f64::total_cmp);
            let count = by_vehicle
                .iter()
                .filter(|v| v.1.contains_key(metric))
                .count();
            let name = if rate {
                format!("{metric}_per_km")
            } else {
                metric.clone()
            };
            out.push(SummaryRow {
                model: model.clone(),
                metric: name,
                mean,
                ci_low: quantile(&reps, 0.025),
                ci_high: quantile(&reps, 0.975),
                n: count,
            });
        }
    }
    out
}

/// `scores.csv`.
pub fn scores_csv(rows: &[ScoreRow]) -> String {
    let mut s = String::from("model,scenario,vehicle,metric,value\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{}\n",
            r.model, r.scenario, r.vehicle, r.metric, r.value
        ));
    }
    s
}

/// `summary.csv`.
pub fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s = String::from("model,metric,mean,ci_low,ci_high,n\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.model, r.metric, r.mean, r.ci_low, r.ci_high, r.n
        ));
    }
    s
}

/// The leaderboard (models by realism score, best first) and the per-feature likelihoods as
/// Markdown.
pub fn leaderboard_markdown(rows: &[SummaryRow]) -> String {
    let get = |m: &str, k: &str| rows.iter().find(|r| r.model == m && r.metric == k);
    let cell = |m: &str, k: &str, d: usize| match get(m, k) {
        Some(r) if r.mean.is_finite() => {
            format!("{:.d$} [{:.d$}, {:.d$}]", r.mean, r.ci_low, r.ci_high)
        }
        _ => "-".into(),
    };
    let mut models: Vec<&str> = Vec::new();
    for r in rows {
        if !models.contains(&r.model.as_str()) && r.model != "recorded" {
            models.push(&r.model);
        }
    }
    models.sort_by(|a, b| {
        let v = |m: &str| get(m, "realism").map_or(f64::NEG_INFINITY, |r| r.mean);
        v(b).total_cmp(&v(a))
    });
    let mut s = String::from("| model | realism | ADE 1 s (m) | ADE 2 s | ADE 4 s | ADE 8 s | FDE 4 s | minADE | collisions / km | caused / km | hit from behind / km | off-road / km | lane changes / km |\n|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n");
    for m in models.iter().copied().chain(
        rows.iter()
            .any(|r| r.model == "recorded")
            .then_some("recorded"),
    ) {
        s.push_str(&format!(
            "| {m} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            cell(m, "realism", 3),
            cell(m, "ade_1s", 2),
            cell(m, "ade_2s", 2),
            cell(m, "ade_4s", 2),
            cell(m, "ade_8s", 2),
            cell(m, "fde_4s", 2),
            cell(m, "min_ade", 2),
            cell(m, "collisions_per_km", 2),
            cell(m, "collisions_caused_per_km", 2),
            cell(m, "collisions_hit_per_km", 2),
            cell(m, "offroad_per_km", 2),
            cell(m, "lane_changes_per_km", 2)
        ));
    }
    s.push_str(
        "\nPer-feature likelihood exp(mean log-likelihood), mean over vehicles:\n\n| model |",
    );
    for f in FEATURES {
        s.push_str(&format!(" {} |", f.name));
    }
    s.push_str("\n|---|");
    for _ in FEATURES {
        s.push_str("--:|");
    }
    s.push('\n');
    for m in &models {
        s.push_str(&format!("| {m} |"));
        for f in FEATURES {
            s.push_str(&format!(
                " {} |",
                get(m, &format!("lik_{}", f.name)).map_or("-".into(), |r| format!("{:.3}", r.mean))
            ));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(n: usize) -> EpisodeData {
        EpisodeData {
            id: "t".into(),
            dt: 0.1,
            t0: 0.0,
            recorded: (0..=n).map(|j| [j as f64, 0.0, 0.0, 10.0]).collect(),
            length: 4.0,
            width: 2.0,
            other_ids: Vec::new(),
            others: vec![Vec::new(); n + 1],
            lanelets: Vec::new(),
        }
    }

    fn measured(speed: f64, n: usize, collided: f64) -> Measured {
        let mut per_step = vec![vec![0.0; n + 1]; 7];
        per_step[0] = vec![speed; n + 1];
        Measured {
            per_step,
            per_episode: [collided, 0.0, 0.0],
            lane_changes: 0,
            distance: 1000.0,
            caused: collided > 0.0,
        }
    }

    #[test]
    fn histogram_likelihood_has_the_known_value() {
        // 16 rollouts, 12 in the recorded speed's bin (10 m/s: bin 5 of 20 over 0..40), 4 in
        // another: p = (12 + 0.1) / (16 + 0.1 * 20) = 12.1 / 18.
        let n = 20;
        let e = ep(n);
        let truth = measured(10.0, n, 0.0);
        let mut sims: Vec<Measured> = (0..12).map(|_| measured(10.5, n, 0.0)).collect();
        sims.extend((0..4).map(|_| measured(30.0, n, 1.0)));
        let rollouts: Vec<Rollout> = (0..16)
            .map(|k| Rollout {
                states: (0..=n)
                    .map(|j| [j as f64, if k < 12 { 0.0 } else { 2.0 }, 0.0, 10.0])
                    .collect(),
            })
            .collect();
        let s: HashMap<String, f64> = score_measured(&e, &truth, &sims, &rollouts)
            .into_iter()
            .collect();
        assert!(
            (s["loglik_speed"] - (12.1f64 / 18.0).ln()).abs() < 1e-12,
            "{}",
            s["loglik_speed"]
        );
        // Collision: recorded 0, 12 of 16 rollouts without: p = (12 + 0.1) / (16 + 0.2).
        assert!((s["loglik_collision"] - (12.1f64 / 16.2).ln()).abs() < 1e-12);
        // Every other per-step feature is 0 in all: p = 16.1 / 18.
        assert!((s["lik_acceleration"] - 16.1 / 18.0).abs() < 1e-12);
        let expect =
            ((12.1 / 18.0) + 6.0 * (16.1 / 18.0) + 12.1 / 16.2 + 2.0 * (16.1 / 16.2)) / 10.0;
        assert!(
            (s["realism"] - expect).abs() < 1e-12,
            "{} vs {expect}",
            s["realism"]
        );
        // Displacement: 4 of 16 rollouts 2 m off at every step: ADE = FDE = 0.5 m, minADE 0.
        assert!(
            (s["ade_1s"] - 0.5).abs() < 1e-12
                && (s["fde_2s"] - 0.5).abs() < 1e-12
                && s["min_ade"] == 0.0
        );
        assert!(!s.contains_key("ade_4s"), "a 2 s track has no 4 s ADE");
        assert!((s["collisions"] - 0.25).abs() < 1e-12 && (s["km"] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_rear_end_is_caused_and_being_run_into_from_behind_is_not() {
        let scn = Scenario {
            path: "synthetic".into(),
            version: "2020a".into(),
            benchmark_id: "synthetic".into(),
            dt: 0.1,
            lanelets: Vec::new(),
            obstacles: Vec::new(),
        };
        // The tested car (4 x 2 m) drives along x at 10 m/s from x = 0 for 2 s.
        let n = 20;
        let mut e = ep(n);
        e.recorded = (0..=n).map(|j| [j as f64, 0.0, 0.0, 10.0]).collect();
        e.other_ids = vec!["leader".into(), "follower".into()];
        // A leader standing at x = 15 (the car's front reaches its rear at step 11), and a
        // follower 8 m behind the recorded car; the tested car stops at x = 2, so the follower
        // (at 10 m/s) runs into it.
        e.others = (0..=n)
            .map(|j| {
                let o = |who, x: f64| Other {
                    who,
                    x,
                    y: 0.0,
                    psi: 0.0,
                    v: 10.0,
                    length: 4.0,
                    width: 2.0,
                };
                vec![o(0, 15.0), o(1, j as f64 - 8.0)]
            })
            .collect();
        let on: Rollout = recorded_rollout(&e);
        let rear_end = measure(&scn, &e, &on);
        assert_eq!(rear_end.per_episode[0], 1.0);
        assert!(
            rear_end.caused,
            "running into the standing leader is caused"
        );
        let stopped = Rollout {
            states: (0..=n)
                .map(|j| [(j as f64).min(2.0), 0.0, 0.0, 0.0])
                .collect(),
        };
        let mut hit = e.clone();
        hit.others.iter_mut().for_each(|f| f.truncate(0));
        for (j, f) in hit.others.iter_mut().enumerate() {
            f.push(Other {
                who: 1,
                x: j as f64 - 8.0,
                y: 0.3,
                psi: 0.0,
                v: 10.0,
                length: 4.0,
                width: 2.0,
            });
        }
        let m = measure(&scn, &hit, &stopped);
        assert_eq!(m.per_episode[0], 1.0, "the follower overlaps it");
        assert!(
            !m.caused,
            "being run into by the non-reactive follower is not caused"
        );
        // A car a little behind: in line (|lat| < (2 + 2) / 2) it ran into the tested car;
        // beside it, the tested car swerved into it; ahead, it ran into it.
        assert_eq!(
            contact(0.0, 0.0, 0.0, 2.0, -1.0, 1.9, 2.0),
            Contact::HitFromBehind
        );
        assert_eq!(contact(0.0, 0.0, 0.0, 2.0, -1.0, 2.1, 2.0), Contact::Caused);
        assert_eq!(contact(0.0, 0.0, 0.0, 2.0, 3.0, 0.0, 2.0), Contact::Caused);
        let s: HashMap<String, f64> = score(&scn, &hit, &[stopped.clone(), on.clone()])
            .into_iter()
            .collect();
        // One of the two rollouts is run into: half a collision per rollout, none caused.
        assert!((s["collisions"] - 0.5).abs() < 1e-12);
        assert!(
            s["collisions_caused"].abs() < 1e-12 && (s["collisions_hit"] - 0.5).abs() < 1e-12,
            "{s:?}"
        );
    }

    #[test]
    fn rectangles_and_bootstrap() {
        let a = corners(0.0, 0.0, 0.0, 4.0, 2.0);
        let b = corners(6.0, 0.0, 0.0, 4.0, 2.0);
        assert!((rect_distance(&a, &b) - 2.0).abs() < 1e-12);
        let c = corners(3.0, 0.5, 0.3, 4.0, 2.0);
        assert_eq!(rect_distance(&a, &c), 0.0);
        let rows: Vec<ScoreRow> = (0..10)
            .flat_map(|i| {
                [
                    ("realism", i as f64),
                    ("collisions", if i == 0 { 1.0 } else { 0.0 }),
                    ("km", 0.5),
                ]
                .map(|(m, v)| ScoreRow {
                    model: "x".into(),
                    scenario: "s".into(),
                    vehicle: i.to_string(),
                    metric: m.into(),
                    value: v,
                })
            })
            .collect();
        let s = summarize(&rows, 1);
        let r = s.iter().find(|r| r.metric == "realism").unwrap();
        assert!((r.mean - 4.5).abs() < 1e-12 && r.ci_low < 4.5 && r.ci_high > 4.5 && r.n == 10);
        let c = s.iter().find(|r| r.metric == "collisions_per_km").unwrap();
        assert!((c.mean - 0.2).abs() < 1e-12, "1 collision over 5 km");
        assert_eq!(summarize(&rows, 1), s, "same seed, same numbers");
    }
}
