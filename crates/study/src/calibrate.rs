//! Calibrating the `human` population's B and F (issue: drivers like people).
//!
//! Both checks run in the model engine (the model's own sampler, `path` risk, the `path`
//! control grid), with drivers drawn from the `human` distribution in which only the median
//! (and, at a fixed ratio, the 95 % quantile) of the calibrated weight changes:
//!
//! - **B, tire contacts**: whole-course trials on the course (a course file exported from the
//!   night course: 4 tires), 0.1 s steps from the first centre-line point at the target speed;
//!   a trial *touches* when the car's 4.5 x 1.8 m rectangle comes within the tire's half size
//!   of a tire's centre. Target: the paper's humans, 2 collided trials of 19 (10.5 %).
//! - **F, following** (F = phi max(D, 0.5), the candidates are medians of phi): the same course without its tires, a leader at `lead_speed` (10 m/s)
//!   starting 100 m ahead along the centre line; the driver starts at the target speed. Time
//!   gaps (the station gap between the leader's rear and the car's front, over the car's
//!   speed) are pooled over the drivers after `settle` seconds. Targets: median 1-2 s
//!   (aiming at 1.5 s), 5th percentile at least 0.5 s, no contact.
//!
//! For each candidate median the check reports its figures; the chosen B is the candidate
//! whose touch share is nearest 2/19, the chosen F the candidate that meets both time-gap
//! targets with no contact and whose median is nearest 1.5 s.

use crate::{Result, StudyError};
use rayon::prelude::*;
use riskfield_cosim::population::{human_distribution_with, Population, HUMAN_B, HUMAN_F};
use riskfield_model::features::rect_point_distance;
use riskfield_model::{
    default_start, simulate, simulate_among, Body, ControlGrid, Course, CourseFile, Model,
    PathRisk, RiskField, Track, Traffic, Weights,
};
use serde::Serialize;
use std::sync::Arc;

/// Options of [`calibrate`].
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// Candidate medians of B.
    pub b_medians: Vec<f64>,
    /// Candidate medians of F.
    pub f_medians: Vec<f64>,
    /// Drivers per candidate.
    pub drivers: usize,
    /// Seconds of a following run.
    pub follow_secs: f64,
    /// Seconds before time gaps count.
    pub settle: f64,
    /// Leader speed (m/s).
    pub lead_speed: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            b_medians: vec![10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 150.0, 250.0],
            f_medians: vec![0.6, 2.0, 5.0, 8.0, 10.0, 12.0, 15.0, 20.0],
            drivers: 80,
            follow_secs: 150.0,
            settle: 60.0,
            lead_speed: 10.0,
            seed: 2026,
        }
    }
}

/// The figures of one candidate B.
#[derive(Debug, Clone, Serialize)]
pub struct TireRow {
    /// Median of B.
    pub b_median: f64,
    /// Trials touching a tire.
    pub touched: usize,
    /// Trials.
    pub trials: usize,
    /// Tire passes touched (of 4 per trial).
    pub passes_touched: usize,
}

/// The figures of one candidate F (its median `phi`, F per unit of D).
#[derive(Debug, Clone, Serialize)]
pub struct FollowRow {
    /// Median of `phi` (F = phi max(D, 0.5)).
    pub f_median: f64,
    /// Median time gap (s).
    pub median_gap: f64,
    /// 5th percentile of the time gap (s).
    pub p05_gap: f64,
    /// 95th percentile of the time gap (s).
    pub p95_gap: f64,
    /// Runs with a contact.
    pub contacts: usize,
    /// Runs.
    pub runs: usize,
}

/// The calibration's result.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// Per candidate B.
    pub tires: Vec<TireRow>,
    /// Per candidate F.
    pub following: Vec<FollowRow>,
    /// The chosen median of B.
    pub b_median: f64,
    /// The chosen median of F (None when no candidate meets the targets).
    pub f_median: Option<f64>,
    /// The ratio q95 / q50 kept for B and for F.
    pub spreads: (f64, f64),
}

fn model_of(course: &Arc<Course>, w: &[f64]) -> Result<Model> {
    let field = RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        1.2,
        PathRisk::default(),
    )?;
    Ok(Model::from_field(field, Weights::new(w.to_vec())?)?)
}

fn drivers(b: (f64, f64), f: (f64, f64), n: usize, seed: u64) -> Vec<Vec<f64>> {
    Population::Human(human_distribution_with(b, f)).sample(n, seed)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (h - lo as f64)
}

/// The smallest footprint clearance (car body to tire edge, 0 on contact) to the course's
/// tires in one whole-course trial from the course's start, and how many tires it touched.
pub(crate) fn tire_clearance(course: &Course, m: &Model, seed: u64) -> (f64, usize) {
    let dt = 0.1;
    let steps = ((course.length() / course.target_speed()) * 1.3 / dt) as usize;
    let rows = simulate(m, default_start(course), dt, steps, seed);
    let r = 0.5 * course.obstacle_diameter();
    let mut min = f64::INFINITY;
    let mut touched = 0;
    for o in course.obstacles() {
        let c = rows
            .iter()
            .map(|q| {
                rect_point_distance(o[0] - q.state.x, o[1] - q.state.y, q.state.psi, 4.5, 1.8) - r
            })
            .fold(f64::INFINITY, f64::min);
        min = min.min(c);
        touched += usize::from(c <= 0.0);
    }
    (min.max(0.0), touched)
}

/// A 4.5 m leader along a course's centre line at constant speed.
pub(crate) struct Leader {
    traffic: Traffic,
    s0: f64,
    speed: f64,
    secs: f64,
}

impl Leader {
    /// Starting at station `s0`, for `secs` seconds (one track row per 0.5 s).
    pub(crate) fn along(course: &Course, s0: f64, speed: f64, secs: f64) -> Result<Self> {
        let (mut t, mut bodies) = (Vec::new(), Vec::new());
        let mut k = 0.0;
        while k <= secs + 1.0 {
            let ([x, y], psi) = course.point_at(s0 + speed * k);
            t.push(k);
            bodies.push(Body::new(x, y, psi, speed, 4.5, 1.8));
            k += 0.5;
        }
        Ok(Self {
            traffic: Traffic::from_tracks(vec![Track {
                id: "leader".into(),
                t,
                bodies,
            }])?,
            s0,
            speed,
            secs,
        })
    }

    /// One run of `m` from the course's start behind the leader: time gaps after `settle` s
    /// (leader's rear to the car's front along the centre line, over the car's speed, above
    /// 1 m/s and below 150 m) and whether it ever touched the leader.
    pub(crate) fn follow(
        &self,
        m: &Model,
        course: &Course,
        settle: f64,
        seed: u64,
    ) -> (Vec<f64>, bool) {
        let rows = simulate_among(
            m,
            default_start(course),
            0.1,
            (self.secs / 0.1) as usize,
            seed,
            Some(&self.traffic),
        );
        let (mut gaps, mut contact) = (Vec::new(), false);
        for r in &rows {
            let me = course.nearest(r.state.x, r.state.y);
            let gap = self.s0 + self.speed * r.t - me.station - 4.5;
            contact |= gap <= 0.0 && me.lateral.abs() < 1.8;
            if r.t >= settle && r.state.v > 1.0 && gap < 150.0 {
                gaps.push(gap.max(0.0) / r.state.v);
            }
        }
        (gaps, contact)
    }
}

/// Runs both checks on `course` (which must have obstacles for the B check).
pub fn calibrate(course: &Course, opts: &CalibrateOptions) -> Result<Calibration> {
    if course.obstacles().is_empty() {
        return Err(StudyError::Invalid(
            "the calibration course has no obstacles (export the night course)".into(),
        ));
    }
    let (rb, rf) = (HUMAN_B.1 / HUMAN_B.0, HUMAN_F.1 / HUMAN_F.0);
    let with_tires = Arc::new(course.clone());
    let bare = Arc::new(Course::new(CourseFile {
        obstacles: Vec::new(),
        ..course.to_file()
    })?);

    let mut tires = Vec::new();
    for &b in &opts.b_medians {
        let ds = drivers((b, b * rb), HUMAN_F, opts.drivers, opts.seed);
        let per: Vec<Result<usize>> = ds
            .par_iter()
            .enumerate()
            .map(|(i, w)| {
                Ok(tire_clearance(
                    course,
                    &model_of(&with_tires, w)?,
                    opts.seed ^ (i as u64 + 1),
                )
                .1)
            })
            .collect();
        let per: Vec<usize> = per.into_iter().collect::<Result<_>>()?;
        tires.push(TireRow {
            b_median: b,
            touched: per.iter().filter(|&&k| k > 0).count(),
            trials: per.len(),
            passes_touched: per.iter().sum(),
        });
    }

    let leader = Leader::along(&bare, 100.0, opts.lead_speed, opts.follow_secs)?;
    let mut following = Vec::new();
    for &f in &opts.f_medians {
        let ds = drivers(HUMAN_B, (f, f * rf), opts.drivers, opts.seed);
        let per: Vec<Result<(Vec<f64>, bool)>> = ds
            .par_iter()
            .enumerate()
            .map(|(i, w)| {
                Ok(leader.follow(
                    &model_of(&bare, w)?,
                    &bare,
                    opts.settle,
                    opts.seed ^ (i as u64 + 1),
                ))
            })
            .collect();
        let per: Vec<(Vec<f64>, bool)> = per.into_iter().collect::<Result<_>>()?;
        let mut all: Vec<f64> = per.iter().flat_map(|p| p.0.iter().copied()).collect();
        all.sort_by(f64::total_cmp);
        following.push(FollowRow {
            f_median: f,
            median_gap: quantile(&all, 0.5),
            p05_gap: quantile(&all, 0.05),
            p95_gap: quantile(&all, 0.95),
            contacts: per.iter().filter(|p| p.1).count(),
            runs: per.len(),
        });
    }
    let target = 2.0 / 19.0;
    let b_median = tires
        .iter()
        .min_by(|a, b| {
            ((a.touched as f64 / a.trials as f64) - target)
                .abs()
                .total_cmp(&((b.touched as f64 / b.trials as f64) - target).abs())
        })
        .map(|r| r.b_median)
        .unwrap_or(HUMAN_B.0);
    let f_median = following
        .iter()
        .filter(|r| r.contacts == 0 && r.p05_gap >= 0.5 && (1.0..=2.0).contains(&r.median_gap))
        .min_by(|a, b| {
            (a.median_gap - 1.5)
                .abs()
                .total_cmp(&(b.median_gap - 1.5).abs())
        })
        .map(|r| r.f_median);
    Ok(Calibration {
        tires,
        following,
        b_median,
        f_median,
        spreads: (rb, rf),
    })
}

impl Calibration {
    /// The result as a markdown report.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from(
            "| B median | trials touching a tire | tire passes touched |\n|--:|--:|--:|\n",
        );
        for r in &self.tires {
            s += &format!(
                "| {} | {} of {} ({:.1} %) | {} of {} |\n",
                r.b_median,
                r.touched,
                r.trials,
                100.0 * r.touched as f64 / r.trials as f64,
                r.passes_touched,
                4 * r.trials
            );
        }
        s += &format!(
            "\nChosen B median: {} (target: 2 of 19 trials, 10.5 %).\n\n",
            self.b_median
        );
        s += "| F/D median (phi) | median time gap (s) | 5th pct (s) | 95th pct (s) | runs with contact |\n|--:|--:|--:|--:|--:|\n";
        for r in &self.following {
            s += &format!(
                "| {} | {:.2} | {:.2} | {:.2} | {} of {} |\n",
                r.f_median, r.median_gap, r.p05_gap, r.p95_gap, r.contacts, r.runs
            );
        }
        match self.f_median {
            Some(f) => s += &format!("\nChosen phi median: {f} (targets: median 1-2 s, nearest 1.5 s; 5th percentile >= 0.5 s; no contact).\n"),
            None => s += "\nNo candidate F meets the targets (median 1-2 s; 5th percentile >= 0.5 s; no contact).\n",
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_larger_b_touches_fewer_tires_and_the_choice_follows_the_table() {
        let pts: Vec<[f64; 2]> = (0..=120).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let course = Course::new(CourseFile::new(pts, vec![[300.0, 0.0], [800.0, 0.0]])).unwrap();
        let opts = CalibrateOptions {
            b_medians: vec![2.0, 1000.0],
            f_medians: vec![0.7, 50.0],
            drivers: 6,
            follow_secs: 80.0,
            settle: 40.0,
            ..CalibrateOptions::default()
        };
        let c = calibrate(&course, &opts).unwrap();
        assert!(c.tires[0].touched > c.tires[1].touched, "{:?}", c.tires);
        assert_eq!(c.tires[1].touched, 0, "{:?}", c.tires);
        // A very large phi keeps far longer gaps than a small one.
        assert!(
            c.following[1].median_gap > c.following[0].median_gap,
            "{:?}",
            c.following
        );
        let md = c.to_markdown();
        assert!(md.contains("| 1000 | 0 of 6"), "{md}");
    }
}
