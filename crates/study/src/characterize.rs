//! The paper's section "Characterizing Driver Behavior": trajectories around the first
//! obstacle at the median weights and at the 5th and 95th percentile of each of A, B, D, E
//! (the others at their median), and numbers that test each of the paper's claims.
//!
//! Every condition draws `n` (20) trajectories with Algorithm 1 (step `dt`, preview 1.2 s)
//! from the same start: on the centre line `lead` metres before the first obstacle (in
//! driving order), along the centre line, at the target speed, for `duration` seconds. The
//! numbers per condition:
//!
//! - **mean |lateral offset|** (claim for A: high A keeps closer to the centre line): the
//!   mean over every sampled point of the distance to the centre line;
//! - **clearance** (claim for B: high B leaves a larger margin at the obstacle): per
//!   trajectory the smallest distance from the car's reference point to the tire's edge
//!   (`|p - o| - 0.15 m`, the paper's point car and 0.3 m tire), with the path between steps followed at a
//!   tenth of a step, averaged over trajectories; the same for the car's 4.5 x 1.8 m
//!   rectangle is reported beside it;
//! - **acceleration variance** (claim for D: high D gives more consistent acceleration): the
//!   variance of every drawn `u1`;
//! - **turn-rate profile** (claim for E): the mean `|u2|` at each step over the trajectories,
//!   and the variance of every drawn `u2` (high E should steer less).

use std::path::Path;
use std::sync::Arc;

use riskfield_model::features::rect_point_distance;
use riskfield_model::{propagate, ControlGrid, Course, Model, ObstacleTerm, RiskParams, State};
use serde::Serialize;

use crate::protocol::sample_fan;
use crate::{mix_seed, Result, StudyError};

/// The 5th, 50th and 95th percentile of each weight A..E.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// 5th percentile.
    pub low: [f64; 5],
    /// Median.
    pub median: [f64; 5],
    /// 95th percentile.
    pub high: [f64; 5],
}

impl Quantiles {
    /// The paper's Table 1.
    pub fn paper() -> Quantiles {
        let t = riskfield_cosim::population::PAPER_TABLE1;
        let col = |k: usize| [t[0][k], t[1][k], t[2][k], t[3][k], t[4][k]];
        Quantiles {
            low: col(0),
            median: col(1),
            high: col(2),
        }
    }

    /// Reads a params table: the CSV that `riskfield params-table` and `riskfield study`
    /// write (`quantile,A,B,C,D,E` with rows `0.05`, `0.5`, `0.95`; other rows ignored).
    pub fn read(path: &Path) -> Result<Quantiles> {
        let text = std::fs::read_to_string(path).map_err(|e| StudyError::io(path, e))?;
        let bad = |line: usize, m: String| StudyError::Parse {
            path: path.to_owned(),
            line,
            message: m,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, head) = lines
            .next()
            .ok_or_else(|| bad(1, "empty file; expected a header quantile,A,B,C,D,E".into()))?;
        let cols: Vec<&str> = head.split(',').map(str::trim).collect();
        let pos = |n: &str| cols.iter().position(|c| *c == n);
        let qcol = pos("quantile").ok_or_else(|| {
            bad(
                1,
                format!("the header needs a column \"quantile\" and A..E; found {head:?}"),
            )
        })?;
        let mut wcols = [0usize; 5];
        for (k, n) in riskfield_model::PARAM_NAMES.iter().enumerate() {
            wcols[k] = pos(n)
                .ok_or_else(|| bad(1, format!("the header has no column {n:?}; found {head:?}")))?;
        }
        let mut found: [Option<[f64; 5]>; 3] = [None; 3];
        for (i, line) in lines {
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            let Ok(q) = cells.get(qcol).unwrap_or(&"").parse::<f64>() else {
                continue;
            };
            let slot = [0.05, 0.5, 0.95].iter().position(|l| (l - q).abs() < 1e-9);
            let Some(slot) = slot else { continue };
            let mut w = [0.0; 5];
            for k in 0..5 {
                let c = cells.get(wcols[k]).copied().unwrap_or("");
                w[k] = c.parse::<f64>().ok().filter(|v| v.is_finite() && *v >= 0.0).ok_or_else(|| {
                    bad(i + 1, format!("{} at quantile {q} is {c:?}, not a non-negative number (no fit identified it?)", riskfield_model::PARAM_NAMES[k]))
                })?;
            }
            found[slot] = Some(w);
        }
        let get =
            |k: usize, q: &str| found[k].ok_or_else(|| bad(0, format!("no row for quantile {q}")));
        Ok(Quantiles {
            low: get(0, "0.05")?,
            median: get(1, "0.5")?,
            high: get(2, "0.95")?,
        })
    }
}

/// Sweep settings.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// Trajectories per condition.
    pub n: usize,
    /// Step (s).
    pub dt: f64,
    /// Length of each trajectory (s).
    pub duration: f64,
    /// Start this far before the first obstacle (m).
    pub lead: f64,
    /// Preview time (s).
    pub preview: f64,
    /// Obstacle term of the drivers.
    pub obstacle_term: ObstacleTerm,
    /// Car length and width for the footprint clearance (m).
    pub car: (f64, f64),
    /// Physical tire diameter for the clearances (m); the course's `obstacle_diameter` is
    /// the risk kernel's width `d_o`, which a sweep may widen.
    pub tire_diameter: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for SweepOptions {
    fn default() -> Self {
        SweepOptions {
            n: 20,
            dt: 0.1,
            duration: 6.0,
            lead: 80.0,
            preview: 1.2,
            obstacle_term: ObstacleTerm::Paper,
            car: (4.5, 1.8),
            tire_diameter: 0.3,
            seed: 0,
        }
    }
}

/// One condition of the sweep and its numbers.
#[derive(Debug, Clone, Serialize)]
pub struct Condition {
    /// `median`, `A low`, `A high`, ...
    pub name: String,
    /// Weights A..E.
    pub params: [f64; 5],
    /// Mean distance to the centre line (m).
    pub mean_abs_lateral: f64,
    /// Standard error of `mean_abs_lateral` over trajectories (each trajectory's mean).
    pub lateral_se: f64,
    /// Mean over trajectories of the smallest reference-point clearance to the obstacle edge (m).
    pub clearance: f64,
    /// Standard error of `clearance` over trajectories.
    pub clearance_se: f64,
    /// The same for the car's rectangle (m); negative values are not possible, 0 = contact.
    pub footprint_clearance: f64,
    /// Trajectories whose car rectangle touched the obstacle.
    pub contacts: usize,
    /// Variance of the drawn accelerations ((m/s^2)^2).
    pub accel_var: f64,
    /// Variance of the drawn turn rates ((rad/s)^2).
    pub turn_var: f64,
    /// Mean |u2| per step (rad/s).
    pub turn_profile: Vec<f64>,
    /// Sampled trajectories `[x, y, v]` per step.
    #[serde(skip)]
    pub trajectories: Vec<Vec<[f64; 3]>>,
    /// Drawn accelerations per trajectory.
    #[serde(skip)]
    pub accels: Vec<Vec<f64>>,
    /// Each trajectory's mean distance to the centre line (m).
    pub lateral_per_trajectory: Vec<f64>,
    /// Each trajectory's clearance (m).
    pub clearance_per_trajectory: Vec<f64>,
}

/// A claim of the paper tested on the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Claim {
    /// Weight.
    pub weight: String,
    /// What the paper says.
    pub claim: String,
    /// The number compared.
    pub measure: String,
    /// Its value at the 5th percentile.
    pub low: f64,
    /// At the median.
    pub median: f64,
    /// At the 95th percentile.
    pub high: f64,
    /// Whether the direction holds.
    pub holds: bool,
    /// For the measures that are means over trajectories: the mean of the paired
    /// differences high - low (trajectory `k` of every condition uses the same random
    /// stream) over its standard error.
    pub z: Option<f64>,
}

/// The sweep's output.
#[derive(Debug, Clone, Serialize)]
pub struct Characterization {
    /// The weights used.
    pub quantiles: Quantiles,
    /// Start state.
    pub start: [f64; 4],
    /// The obstacle (course file index).
    pub obstacle: usize,
    /// Conditions in order: median, A low, A high, B low, B high, D low, D high, E low, E high.
    pub conditions: Vec<Condition>,
    /// The claims.
    pub claims: Vec<Claim>,
}

fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, (var / n).sqrt())
}

fn variance(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n
}

/// Runs the sweep on the course's first obstacle (in driving order).
pub fn sweep(course: &Arc<Course>, q: &Quantiles, opts: &SweepOptions) -> Result<Characterization> {
    let st = course.obstacle_stations();
    let (obstacle, s_obs) = st
        .iter()
        .copied()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or_else(|| {
            StudyError::Invalid("the course has no obstacles to characterise drivers around".into())
        })?;
    let o = course.obstacles()[obstacle];
    let ([x, y], psi) = course.point_at((s_obs - opts.lead).max(0.0));
    let start = State::new(x, y, course.target_speed(), psi);
    let steps = (opts.duration / opts.dt).round() as usize;
    let r = 0.5 * opts.tire_diameter;
    let mut specs: Vec<(String, [f64; 5])> = vec![("median".into(), q.median)];
    for (k, n) in [(0usize, "A"), (1, "B"), (3, "D"), (4, "E")] {
        for (lvl, src) in [("low", &q.low), ("high", &q.high)] {
            let mut p = q.median;
            p[k] = src[k];
            specs.push((format!("{n} {lvl}"), p));
        }
    }
    let mut conditions = Vec::new();
    for (ci, (name, p)) in specs.into_iter().enumerate() {
        let model = Model::new(
            course.clone(),
            ControlGrid::paper_default(),
            RiskParams::from_array(p)?,
            opts.preview,
            opts.obstacle_term,
        )?;
        // Every condition uses the same seeds: differences come from the weights alone.
        let fan = sample_fan(
            &model,
            start,
            opts.dt,
            steps,
            opts.n,
            mix_seed(opts.seed, 7),
        );
        let _ = ci;
        let mut lat = Vec::new();
        let mut lat_per = Vec::new();
        let mut clear = Vec::new();
        let mut fclear = Vec::new();
        for (pts, us) in &fan {
            let l: Vec<f64> = pts
                .iter()
                .map(|p| course.distance_to_centerline(p[0], p[1]))
                .collect();
            lat_per.push(l.iter().sum::<f64>() / l.len().max(1) as f64);
            lat.extend(l);
            // Follow the path between steps at a tenth of a step (2 m steps at 20 m/s would
            // miss the closest approach).
            let mut s = start;
            let (mut best, mut fbest) = (f64::INFINITY, f64::INFINITY);
            for u in us {
                for j in 0..=10 {
                    let q = propagate(&s, *u, opts.dt * j as f64 / 10.0);
                    let (dx, dy) = (o[0] - q.x, o[1] - q.y);
                    best = best.min(dx.hypot(dy) - r);
                    fbest = fbest.min(
                        (rect_point_distance(dx, dy, q.psi, opts.car.0, opts.car.1) - r).max(0.0),
                    );
                }
                s = propagate(&s, *u, opts.dt);
            }
            clear.push(best.max(0.0));
            fclear.push(fbest);
        }
        let n = fan.len().max(1) as f64;
        let turn_profile = (0..steps)
            .map(|s| fan.iter().map(|(_, us)| us[s].u2.abs()).sum::<f64>() / n)
            .collect();
        conditions.push(Condition {
            name,
            params: p,
            mean_abs_lateral: lat.iter().sum::<f64>() / lat.len().max(1) as f64,
            lateral_se: mean_se(&lat_per).1,
            clearance: mean_se(&clear).0,
            clearance_se: mean_se(&clear).1,
            footprint_clearance: fclear.iter().sum::<f64>() / n,
            contacts: fclear.iter().filter(|c| **c <= 0.0).count(),
            accel_var: variance(fan.iter().flat_map(|(_, us)| us.iter().map(|u| u.u1))),
            turn_var: variance(fan.iter().flat_map(|(_, us)| us.iter().map(|u| u.u2))),
            turn_profile,
            trajectories: fan.iter().map(|(p, _)| p.clone()).collect(),
            accels: fan
                .iter()
                .map(|(_, us)| us.iter().map(|u| u.u1).collect())
                .collect(),
            lateral_per_trajectory: lat_per,
            clearance_per_trajectory: clear,
        });
    }
    let get = |n: &str| {
        conditions
            .iter()
            .find(|c| c.name == n)
            .expect("condition exists")
    };
    type Get = fn(&Condition) -> f64;
    type Per = fn(&Condition) -> &Vec<f64>;
    let claim =
        |w: &str, text: &str, measure: &str, f: Get, per: Option<Per>, higher_is_more: bool| {
            let (cl, ch) = (get(&format!("{w} low")), get(&format!("{w} high")));
            let (lo, md, hi) = (f(cl), f(get("median")), f(ch));
            let z = per.map(|g| {
                let d: Vec<f64> = g(ch).iter().zip(g(cl)).map(|(h, l)| h - l).collect();
                let (m, se) = mean_se(&d);
                m / se.max(1e-300)
            });
            Claim {
                weight: w.into(),
                claim: text.into(),
                measure: measure.into(),
                low: lo,
                median: md,
                high: hi,
                holds: if higher_is_more { hi > lo } else { hi < lo },
                z,
            }
        };
    let claims = vec![
        claim(
            "A",
            "high A keeps trajectories closer to the centre line",
            "mean abs lateral offset (m)",
            |c| c.mean_abs_lateral,
            Some(|c| &c.lateral_per_trajectory),
            false,
        ),
        claim(
            "B",
            "high B leaves a larger margin at the obstacle",
            "clearance at the obstacle (m)",
            |c| c.clearance,
            Some(|c| &c.clearance_per_trajectory),
            true,
        ),
        claim(
            "D",
            "high D gives more consistent acceleration",
            "variance of u1 ((m/s^2)^2)",
            |c| c.accel_var,
            None,
            false,
        ),
        claim(
            "E",
            "high E steers less (low E changes turn rate more sharply)",
            "variance of u2 ((rad/s)^2)",
            |c| c.turn_var,
            None,
            false,
        ),
    ];
    Ok(Characterization {
        quantiles: *q,
        start: [start.x, start.y, start.v, start.psi],
        obstacle,
        conditions,
        claims,
    })
}

impl Characterization {
    /// Markdown: the conditions' numbers, then the claims with a verdict each.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from("| condition | A | B | C | D | E | mean abs lateral offset (m) | clearance (m) | car clearance (m) | contacts | var u1 | var u2 |\n|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n");
        for c in &self.conditions {
            let p = c.params;
            s.push_str(&format!(
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} ± {:.3} | {:.3} ± {:.3} | {:.3} | {}/{} | {:.4} | {:.5} |\n",
                c.name, p[0], p[1], p[2], p[3], p[4], c.mean_abs_lateral, c.lateral_se, c.clearance, c.clearance_se, c.footprint_clearance, c.contacts, c.trajectories.len(), c.accel_var, c.turn_var
            ));
        }
        s.push_str("\n| weight | paper's claim | measure | 5th pct | median | 95th pct | paired z (high - low) | direction reproduced |\n|:--|:--|:--|--:|--:|--:|--:|:--|\n");
        for c in &self.claims {
            s.push_str(&format!(
                "| {} | {} | {} | {:.4} | {:.4} | {:.4} | {} | {} |\n",
                c.weight,
                c.claim,
                c.measure,
                c.low,
                c.median,
                c.high,
                c.z.map(|z| format!("{z:.1}")).unwrap_or_else(|| "-".into()),
                if c.holds { "yes" } else { "no" }
            ));
        }
        s
    }

    /// The turn-rate profiles as CSV: `step,t,<condition>...`.
    pub fn turn_profile_csv(&self, dt: f64) -> String {
        let mut s = format!(
            "step,t,{}\n",
            self.conditions
                .iter()
                .map(|c| c.name.replace(' ', "_"))
                .collect::<Vec<_>>()
                .join(",")
        );
        let n = self
            .conditions
            .first()
            .map(|c| c.turn_profile.len())
            .unwrap_or(0);
        for k in 0..n {
            s.push_str(&format!(
                "{k},{:.3},{}\n",
                k as f64 * dt,
                self.conditions
                    .iter()
                    .map(|c| format!("{:.5}", c.turn_profile[k]))
                    .collect::<Vec<_>>()
                    .join(",")
            ));
        }
        s
    }
}
