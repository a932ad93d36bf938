//! Recovery with an unknown preview time: simulate logs with known weights and a known
//! preview (1.2 s), fit each with `--preview-search 0.6:2.0` ([`fit_trial_among`] with a
//! continuous search), and count how often the preview's own likelihood-ratio interval
//! and the weights' joint (weight, preview) intervals cover the truth, under `paper` and
//! under `path` among a road user.
//!
//! As in `coverage.rs`, the logs re-draw every sample's control from the true policy at the
//! states of one simulated trial (seeded). `fast_preview_recovery` runs in the normal
//! (release) suite; `full_preview_recovery_table` (`cargo test --release -p riskfield-fit
//! --test preview_recovery -- --ignored --nocapture`, `PREVIEW_LOGS=N`) prints the
//! table of docs/src/fitting.md.

mod common;

use std::sync::Arc;

use riskfield_fit::driving::{build_dataset_among, samples_from_rows, RoadUsers, Sample};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial_among, TrialOptions};
use riskfield_fit::FitOptions;
use riskfield_model::{
    simulate, simulate_among, ControlGrid, Course, Model, ObstacleTerm, PathRisk, Policy,
    RiskField, RiskParams, Sampler, State, Traffic, Weights,
};

const PREVIEW: f64 = 1.2;

fn course() -> Arc<Course> {
    common::course(true)
}

/// A leader 60 m ahead at 10 +- 4 m/s (30 s period).
fn leader(course: &Course, secs: f64) -> Traffic {
    common::leader(course, 60.0, 10.0, 4.0, secs)
}

/// One case: the field (at the true preview), the states of a simulated trial, the road
/// users, the truth.
struct Case {
    field: RiskField,
    samples: Vec<Sample>,
    traffic: Option<Traffic>,
    truth: Vec<f64>,
}

fn paper_case(truth: [f64; 5], samples: usize) -> Case {
    let c = course();
    let m = Model::new(
        c,
        ControlGrid::paper_default(),
        RiskParams::from_array(truth).unwrap(),
        PREVIEW,
        ObstacleTerm::Paper,
    )
    .unwrap();
    let rows = simulate(&m, State::new(0.0, 0.0, 20.0, 0.1), 0.1, samples - 1, 7);
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    Case {
        field: m.field().clone(),
        samples: s,
        traffic: None,
        truth: truth.to_vec(),
    }
}

fn path_case(truth: [f64; 6], samples: usize) -> Case {
    let c = course();
    let field = RiskField::path(
        c.clone(),
        ControlGrid::path_default(),
        PREVIEW,
        PathRisk::default(),
    )
    .unwrap();
    let traffic = leader(&c, samples as f64 * 0.1 + 1.0);
    let m = Model::from_field(field.clone(), Weights::new(truth.to_vec()).unwrap()).unwrap();
    let ([x, y], psi) = c.point_at(0.0);
    let rows = simulate_among(
        &m,
        State::new(x, y, 20.0, psi),
        0.1,
        samples - 1,
        3,
        Some(&traffic),
    );
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    Case {
        field,
        samples: s,
        traffic: Some(traffic),
        truth: truth.to_vec(),
    }
}

/// Per log: the chosen preview, whether the preview's interval covers the truth, and per
/// weight whether its joint interval (and its fixed-preview interval) covers the truth.
struct Outcome {
    preview: f64,
    preview_covered: bool,
    joint: Vec<bool>,
    fixed: Vec<bool>,
}

fn recover(case: &Case, logs: usize, seed: u64) -> Vec<Outcome> {
    let users = case.traffic.as_ref().map(|t| RoadUsers {
        traffic: t,
        skip: None,
    });
    let data = build_dataset_among(&case.field, &case.samples, users, true).unwrap();
    let policies: Vec<Policy> = (0..data.len())
        .map(|i| {
            let s = data.sample(i);
            let e: Vec<f64> = (0..s.controls())
                .map(|j| {
                    case.truth
                        .iter()
                        .enumerate()
                        .map(|(c, w)| w * s.get(j, c))
                        .sum()
                })
                .collect();
            Policy::from_energies(&e)
        })
        .collect();
    let mut sampler = Sampler::new(seed);
    let opts = TrialOptions {
        preview: Search::continuous(0.6, 2.0, 0.02),
        width: None,
        fit: FitOptions::default(),
    };
    let covers = |iv: Option<riskfield_fit::Interval>, t: f64| {
        iv.is_some_and(|iv| iv.lower <= t && iv.upper.is_none_or(|u| t <= u))
    };
    (0..logs)
        .map(|_| {
            let log: Vec<Sample> = case
                .samples
                .iter()
                .zip(&policies)
                .map(|(s, p)| Sample {
                    control: sampler.sample(p),
                    ..*s
                })
                .collect();
            let t = fit_trial_among(&case.field, &log, users, None, &opts, &mut ()).unwrap();
            let u = t
                .preview_uncertainty
                .clone()
                .expect("a continuous search with intervals reports the preview's uncertainty");
            assert!(
                u.interval.0 <= t.preview && t.preview <= u.interval.1,
                "{:?} holds {}",
                u.interval,
                t.preview
            );
            Outcome {
                preview: t.preview,
                preview_covered: u.interval.0 <= PREVIEW && PREVIEW <= u.interval.1,
                joint: u
                    .weights
                    .iter()
                    .zip(&case.truth)
                    .map(|(iv, &w)| covers(*iv, w))
                    .collect(),
                fixed: t
                    .estimate
                    .weights
                    .iter()
                    .zip(&case.truth)
                    .map(|(w, &v)| covers(w.interval, v))
                    .collect(),
            }
        })
        .collect()
}

fn summary(name: &str, out: &[Outcome], k: usize) -> String {
    let n = out.len();
    let mut ps: Vec<f64> = out.iter().map(|o| o.preview).collect();
    ps.sort_by(f64::total_cmp);
    let med_err = {
        let mut e: Vec<f64> = ps.iter().map(|p| (p - PREVIEW).abs()).collect();
        e.sort_by(f64::total_cmp);
        e[n / 2]
    };
    let count = |f: &dyn Fn(&Outcome) -> bool| out.iter().filter(|o| f(o)).count();
    let names = ["A", "B", "C", "D", "E", "F"];
    let joint: Vec<String> = (0..k)
        .map(|c| format!("{} {}", names[c], count(&|o| o.joint[c])))
        .collect();
    let fixed: Vec<String> = (0..k)
        .map(|c| format!("{} {}", names[c], count(&|o| o.fixed[c])))
        .collect();
    format!(
        "{name}, {n} logs: preview {:.3}..{:.3} (median |error| {med_err:.3} s), preview interval covers 1.2 in {}; joint intervals cover: {}; fixed-preview intervals cover: {}",
        ps[0],
        ps[n - 1],
        count(&|o| o.preview_covered),
        joint.join(", "),
        fixed.join(", ")
    )
}

const PAPER: [f64; 5] = [0.544, 16.349, 0.01, 1.416, 40.782];
const PATH: [f64; 6] = [0.544, 50.0, 0.05, 1.416, 40.782, 5.0];

/// Fast version, in the normal release suite: 8 `paper` logs of 600 samples. The preview
/// interval and every weight's joint interval must cover the truth in at least 6 of 8 (the
/// 95 % interval's binomial 0.6 % quantile), and the median preview error must be below
/// 0.3 s.
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn fast_preview_recovery() {
    let case = paper_case(PAPER, 600);
    let t = std::time::Instant::now();
    let out = recover(&case, 8, 11);
    eprintln!(
        "{} ({:.1} s)",
        summary("paper", &out, 5),
        t.elapsed().as_secs_f64()
    );
    let n = out.len();
    assert!(out.iter().filter(|o| o.preview_covered).count() >= 6);
    for c in 0..5 {
        let a = out.iter().filter(|o| o.joint[c]).count();
        assert!(a >= 6, "weight {c}: joint interval covers in {a} of {n}");
    }
    let mut e: Vec<f64> = out.iter().map(|o| (o.preview - PREVIEW).abs()).collect();
    e.sort_by(f64::total_cmp);
    assert!(e[n / 2] < 0.3, "median preview error {} s", e[n / 2]);
}

#[test]
#[ignore = "prints the preview-recovery table of docs/src/fitting.md; several minutes: --ignored --nocapture"]
fn full_preview_recovery_table() {
    let logs: usize = std::env::var("PREVIEW_LOGS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let t = std::time::Instant::now();
    let out = recover(&paper_case(PAPER, 600), logs, 5);
    eprintln!(
        "{} ({:.1} s)",
        summary("paper", &out, 5),
        t.elapsed().as_secs_f64()
    );
    let t = std::time::Instant::now();
    let out = recover(&path_case(PATH, 600), logs, 5);
    eprintln!(
        "{} ({:.1} s)",
        summary("path among a leader", &out, 6),
        t.elapsed().as_secs_f64()
    );
}
