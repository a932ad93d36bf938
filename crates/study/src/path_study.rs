//! The study's `path` section: what the `path` model and the `human` population change, in
//! the model engine.
//!
//! - **Tire contacts**: whole-course trials on the night course, `paper` drivers (the paper's
//!   model and Table 1 population) against `human` drivers (`path` model and population);
//!   share of trials in which the car body touches a tire (the paper's humans: 2 of 19).
//! - **B and F**: the `human` population's median driver with B (then phi = F/D) at its 5th,
//!   50th and 95th percentile: does a high B leave a larger margin to the tires (mean over
//!   trials of the smallest footprint clearance), does a high F keep a longer gap behind a
//!   10 m/s leader (median time gap).
//! - **Following**: the whole `human` population behind the leader (see
//!   [`crate::calibrate`]).

use crate::calibrate::{calibrate, tire_clearance, CalibrateOptions, FollowRow, Leader, TireRow};
use crate::Result;
use rayon::prelude::*;
use riskfield_cosim::population::{human_f, Population, HUMAN_B, HUMAN_F};
use riskfield_model::{
    ControlGrid, Course, CourseFile, Model, ObstacleTerm, PathRisk, RiskField, RiskParams, Weights,
};
use std::sync::Arc;

/// One condition of a sweep.
#[derive(Debug, Clone)]
pub struct SweepRow {
    /// Which percentile ("5 %", "50 %", "95 %").
    pub label: String,
    /// The swept weight's value.
    pub value: f64,
    /// The measure (m for B's clearance, s for F's time gap).
    pub measure: f64,
    /// Trials touching a tire (B) or runs with contact (F).
    pub bad: usize,
    /// Trials or runs.
    pub n: usize,
}

/// The section's numbers.
#[derive(Debug, Clone)]
pub struct PathStudy {
    /// `paper` drivers' tire contacts: (touched trials, trials, passes touched).
    pub paper_tires: (usize, usize, usize),
    /// `human` drivers' tire contacts.
    pub human_tires: TireRow,
    /// The whole `human` population following the leader.
    pub following: FollowRow,
    /// B at its percentiles: mean smallest clearance to the tires.
    pub b_sweep: Vec<SweepRow>,
    /// phi at its percentiles: median time gap.
    pub f_sweep: Vec<SweepRow>,
}

/// The `human` population's median weights A..F (F = phi D with the medians; see
/// [`riskfield_cosim::population::human_median`]).
pub fn human_median() -> [f64; 6] {
    riskfield_cosim::population::human_median()
}

/// 5th / 50th / 95th percentiles of a log-normal with median `m` and 95 % quantile `q95`.
fn percentiles((m, q95): (f64, f64)) -> [(String, f64); 3] {
    [
        ("5 %".into(), m * m / q95),
        ("50 %".into(), m),
        ("95 %".into(), q95),
    ]
}

fn path_model(course: &Arc<Course>, w: &[f64]) -> Result<Model> {
    let field = RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        1.2,
        PathRisk::default(),
    )?;
    Ok(Model::from_field(field, Weights::new(w.to_vec())?)?)
}

/// Runs the section on `course` (the night course with its tires): `n` trials per condition.
pub fn path_study(course: &Course, n: usize, seed: u64) -> Result<PathStudy> {
    let course_arc = Arc::new(course.clone());
    // Paper drivers, the paper's model.
    let paper_drivers = Population::paper().sample(n, seed);
    let per: Vec<Result<usize>> = paper_drivers
        .par_iter()
        .enumerate()
        .map(|(i, w)| {
            let p = RiskParams::from_array([w[0], w[1], w[2], w[3], w[4]])?;
            let m = Model::new(
                course_arc.clone(),
                ControlGrid::paper_default(),
                p,
                1.2,
                ObstacleTerm::Paper,
            )?;
            Ok(tire_clearance(course, &m, seed ^ (i as u64 + 1)).1)
        })
        .collect();
    let per: Vec<usize> = per.into_iter().collect::<Result<_>>()?;
    let paper_tires = (
        per.iter().filter(|&&k| k > 0).count(),
        per.len(),
        per.iter().sum(),
    );

    // Human drivers and the following check: the calibration's two checks at the built-in
    // medians.
    let opts = CalibrateOptions {
        b_medians: vec![HUMAN_B.0],
        f_medians: vec![HUMAN_F.0],
        drivers: n,
        seed,
        ..CalibrateOptions::default()
    };
    let c = calibrate(course, &opts)?;
    let (human_tires, following) = (c.tires[0].clone(), c.following[0].clone());

    // B at its percentiles, the rest at the medians.
    let mut b_sweep = Vec::new();
    for (label, b) in percentiles(HUMAN_B) {
        let mut w = human_median();
        w[1] = b;
        let m = path_model(&course_arc, &w)?;
        let per: Vec<(f64, usize)> = (0..n)
            .into_par_iter()
            .map(|i| tire_clearance(course, &m, seed ^ (i as u64 + 1)))
            .collect();
        let mean = per.iter().map(|p| p.0).sum::<f64>() / n as f64;
        b_sweep.push(SweepRow {
            label,
            value: b,
            measure: mean,
            bad: per.iter().filter(|p| p.1 > 0).count(),
            n,
        });
    }

    // phi at its percentiles behind the leader (no tires).
    let bare = Arc::new(Course::new(CourseFile {
        obstacles: Vec::new(),
        ..course.to_file()
    })?);
    let leader = Leader::along(&bare, 100.0, 10.0, 150.0)?;
    let mut f_sweep = Vec::new();
    for (label, phi) in percentiles(HUMAN_F) {
        let mut w = human_median();
        w[5] = human_f(phi, w[3]);
        let m = path_model(&bare, &w)?;
        let per: Vec<(Vec<f64>, bool)> = (0..n)
            .into_par_iter()
            .map(|i| leader.follow(&m, &bare, 60.0, seed ^ (i as u64 + 1)))
            .collect();
        let mut all: Vec<f64> = per.iter().flat_map(|p| p.0.iter().copied()).collect();
        all.sort_by(f64::total_cmp);
        let med = if all.is_empty() {
            f64::NAN
        } else {
            all[all.len() / 2]
        };
        f_sweep.push(SweepRow {
            label,
            value: w[5],
            measure: med,
            bad: per.iter().filter(|p| p.1).count(),
            n,
        });
    }
    Ok(PathStudy {
        paper_tires,
        human_tires,
        following,
        b_sweep,
        f_sweep,
    })
}

impl PathStudy {
    /// Whether the measure grows from the 5th to the 95th percentile.
    fn grows(rows: &[SweepRow]) -> bool {
        rows.windows(2).all(|w| w[1].measure > w[0].measure)
    }

    /// The section as markdown.
    pub fn to_markdown(&self) -> String {
        let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
        let (pt, pn, pp) = self.paper_tires;
        let h = &self.human_tires;
        let mut s = format!(
            "**Tire contacts** (whole-course trials on the night course, one per driver; the car body touching a tire):\n\n\
             | drivers | trials touching a tire | tire passes touched |\n|:--|--:|--:|\n\
             | `paper` (paper's model, Table 1) | {pt} of {pn} ({:.1} %) | {pp} of {} |\n\
             | `human` (`path` model) | {} of {} ({:.1} %) | {} of {} |\n\
             | the paper's humans | 2 of 19 (10.5 %) | |\n\n",
            pct(pt, pn),
            4 * pn,
            h.touched,
            h.trials,
            pct(h.touched, h.trials),
            h.passes_touched,
            4 * h.trials
        );
        s += "**B**: the `human` median driver with B at its percentiles, mean over trials of the smallest clearance (car body to tire edge):\n\n| B | value | mean smallest clearance (m) | trials touching |\n|:--|--:|--:|--:|\n";
        for r in &self.b_sweep {
            s += &format!(
                "| {} | {:.1} | {:.3} | {} of {} |\n",
                r.label, r.value, r.measure, r.bad, r.n
            );
        }
        s += &format!(
            "\nHigh B leaves a larger margin: {}.\n\n",
            if Self::grows(&self.b_sweep) {
                "yes"
            } else {
                "no"
            }
        );
        s += "**F**: the same driver with phi = F/D at its percentiles, behind a 10 m/s leader (time gaps after 60 s):\n\n| phi | F | median time gap (s) | runs with contact |\n|:--|--:|--:|--:|\n";
        for r in &self.f_sweep {
            s += &format!(
                "| {} | {:.2} | {:.2} | {} of {} |\n",
                r.label, r.value, r.measure, r.bad, r.n
            );
        }
        s += &format!(
            "\nHigh F keeps a longer gap: {}.\n\n",
            if Self::grows(&self.f_sweep) {
                "yes"
            } else {
                "no"
            }
        );
        let f = &self.following;
        s += &format!(
            "**Following a leader** (the whole `human` population, {} runs behind a 10 m/s leader): median time gap {:.2} s, 5th percentile {:.2} s, 95th percentile {:.2} s, {} runs with contact (human steady-state gaps: medians about 1-2 s).\n",
            f.runs, f.median_gap, f.p05_gap, f.p95_gap, f.contacts
        );
        s
    }
}
