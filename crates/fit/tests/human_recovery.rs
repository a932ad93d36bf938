//! Coverage of the preview search's intervals for the `human` median driver (`path` model,
//! A..F = 0.544, 35, 0.2, 1.416, 40.782, 0.8496; preview 1.2 s), under two conditions:
//!
//! - **leader**: behind a leader at a constant 12 m/s, 60 m ahead at the start, on the
//!   tire-free synthetic course (B's feature is constant there);
//! - **tires**: alone on the night course (its four tires; F's feature is constant).
//!
//! Each log re-draws every control from the true policy at the states of one simulated trial
//! (as `coverage.rs` and `preview_recovery.rs`) and is fitted with `--preview-search
//! 0.6:2.0 --search-tol 0.02` ([`fit_trial_among`]); counted: the preview's own interval
//! covering 1.2 s and each identified weight's joint (weight, preview) interval covering its
//! truth. Issue 22 asks for 57 of 60 under both conditions. `full_human_recovery`
//! (`HUMAN_LOGS=60 cargo test --release -p riskfield-fit --test human_recovery full --
//! --ignored --nocapture`) prints the study with per-log diagnostics; `fast_human_recovery`
//! runs a small version in the normal release suite.

mod common;

use std::sync::Arc;

use riskfield_fit::driving::{build_dataset_among, samples_from_rows, RoadUsers, Sample};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial_among, TrialOptions};
use riskfield_fit::{fit, FitOptions};
use riskfield_model::{
    simulate_among, ControlGrid, Course, Model, PathRisk, Policy, RiskField, Sampler, State,
    Traffic, Weights,
};

const PREVIEW: f64 = 1.2;
/// The `human` population's median driver (`riskfield_study::path_study::human_median`:
/// F = phi D = 0.6 x 1.416).
const HUMAN: [f64; 6] = [0.544, 35.0, 0.2, 1.416, 40.782, 0.6 * 1.416];
const NAMES: [&str; 6] = ["A", "B", "C", "D", "E", "F"];

struct Case {
    name: &'static str,
    field: RiskField,
    samples: Vec<Sample>,
    traffic: Option<Traffic>,
}

fn night_course() -> Arc<Course> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../model/benches/night-course.json"
    );
    Arc::new(Course::load(p).unwrap())
}

fn case(name: &'static str, samples: usize) -> Case {
    let (course, traffic) = match name {
        "leader" => {
            let c = common::course(false);
            let t = common::leader(&c, 60.0, 12.0, 0.0, samples as f64 * 0.1 + 1.0);
            (c, Some(t))
        }
        "tires" => (night_course(), None),
        _ => unreachable!(),
    };
    let field = RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        PREVIEW,
        PathRisk::default(),
    )
    .unwrap();
    let m = Model::from_field(field.clone(), Weights::new(HUMAN.to_vec()).unwrap()).unwrap();
    let ([x, y], psi) = course.point_at(0.0);
    let rows = simulate_among(
        &m,
        State::new(x, y, 20.0, psi),
        0.1,
        samples - 1,
        3,
        traffic.as_ref(),
    );
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    Case {
        name,
        field,
        samples: s,
        traffic,
    }
}

/// One log's outcome.
struct Outcome {
    preview: f64,
    interval: (f64, f64),
    preview_covered: bool,
    /// Per weight: `None` when not identified, else whether the joint interval covers.
    joint: Vec<Option<bool>>,
    /// The joint maximum minus the capped fit at exactly 1.2 s (>= 0 when the search found
    /// the best).
    gap_capped: f64,
    /// The final fit's log-likelihood minus the uncapped fit at exactly 1.2 s.
    gap_final: f64,
    line: String,
}

fn recover(case: &Case, logs: usize, seed: u64, tol: f64) -> Vec<Outcome> {
    let diagnose = true;
    let users = case.traffic.as_ref().map(|t| RoadUsers {
        traffic: t,
        skip: None,
    });
    let data = build_dataset_among(&case.field, &case.samples, users, true).unwrap();
    let policies: Vec<Policy> = (0..data.len())
        .map(|i| {
            let s = data.sample(i);
            let e: Vec<f64> = (0..s.controls())
                .map(|j| HUMAN.iter().enumerate().map(|(c, w)| w * s.get(j, c)).sum())
                .collect();
            Policy::from_energies(&e)
        })
        .collect();
    let mut sampler = Sampler::new(seed);
    let opts = TrialOptions {
        preview: Search::continuous(0.6, 2.0, tol),
        width: None,
        fit: FitOptions::default(),
    };
    (0..logs)
        .map(|r| {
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
            let u = t.preview_uncertainty.clone().unwrap();
            let joint: Vec<Option<bool>> = t
                .estimate
                .weights
                .iter()
                .zip(&u.weights)
                .zip(HUMAN)
                .map(|((w, iv), truth)| {
                    // An identified weight: the fit at the chosen preview bounds it and the
                    // joint interval exists.
                    match (w.unidentified.as_ref(), iv) {
                        (None, Some(iv)) => Some(
                            iv.lower <= truth && iv.upper.is_none_or(|hi| truth <= hi),
                        ),
                        _ => None,
                    }
                })
                .collect();
            let (gap_capped, gap_final) = if diagnose {
                let d = build_dataset_among(
                    &case.field.with_preview(PREVIEW).unwrap(),
                    &log,
                    users,
                    true,
                )
                .unwrap();
                let quick = FitOptions {
                    intervals: false,
                    ..FitOptions::default()
                };
                let capped = fit(
                    &d,
                    &FitOptions {
                        cap_weights: true,
                        ..quick.clone()
                    },
                    &mut (),
                )
                .unwrap()
                .loglik;
                let free = fit(&d, &quick, &mut ()).unwrap().loglik;
                (u.loglik - capped, t.estimate.loglik - free)
            } else {
                (0.0, 0.0)
            };
            let cells: Vec<String> = joint
                .iter()
                .zip(&u.weights)
                .zip(NAMES)
                .map(|((c, iv), n)| match (c, iv) {
                    (Some(c), Some(iv)) => format!(
                        "{n} [{:.3}, {}]{}",
                        iv.lower,
                        iv.upper.map_or("inf".into(), |x| format!("{x:.3}")),
                        if *c { "" } else { " MISS" }
                    ),
                    _ => format!("{n} -"),
                })
                .collect();
            let covered = u.interval.0 <= PREVIEW && PREVIEW <= u.interval.1;
            let line = format!(
                "{} log {r}: preview {:.3} in [{:.3}, {:.3}]{}; best - capped fit at 1.2 = {gap_capped:.3}, final - free fit at 1.2 = {gap_final:.3}; {}",
                case.name,
                t.preview,
                u.interval.0,
                u.interval.1,
                if covered { "" } else { " MISS" },
                cells.join(", ")
            );
            if diagnose {
                eprintln!("{line}");
            }
            Outcome {
                preview: t.preview,
                interval: u.interval,
                preview_covered: covered,
                joint,
                gap_capped,
                gap_final,
                line,
            }
        })
        .collect()
}

/// Per weight: (covered, identified).
fn counts(out: &[Outcome]) -> Vec<(usize, usize)> {
    (0..6)
        .map(|c| {
            let id: Vec<bool> = out.iter().filter_map(|o| o.joint[c]).collect();
            (id.iter().filter(|&&b| b).count(), id.len())
        })
        .collect()
}

fn summary(name: &str, out: &[Outcome]) -> String {
    let n = out.len();
    let mut ps: Vec<f64> = out.iter().map(|o| o.preview).collect();
    ps.sort_by(f64::total_cmp);
    let mut widths: Vec<f64> = out.iter().map(|o| o.interval.1 - o.interval.0).collect();
    widths.sort_by(f64::total_cmp);
    let cov: Vec<String> = counts(out)
        .iter()
        .zip(NAMES)
        .filter(|((_, id), _)| *id > 0)
        .map(|((c, id), n)| format!("{n} {c}/{id}"))
        .collect();
    let worst = |f: &dyn Fn(&Outcome) -> f64| out.iter().map(f).fold(f64::INFINITY, f64::min);
    format!(
        "{name}, {n} logs: previews {:.3}..{:.3} (median {:.3}), preview intervals {:.3}..{:.3} s wide, covering 1.2 s in {}/{n}; joint intervals cover {}; smallest best - capped fit at 1.2 s {:.3}, smallest final - free fit at 1.2 s {:.3}",
        ps[0],
        ps[n - 1],
        ps[n / 2],
        widths[0],
        widths[n - 1],
        out.iter().filter(|o| o.preview_covered).count(),
        cov.join(", "),
        worst(&|o| o.gap_capped),
        worst(&|o| o.gap_final),
    )
}

#[test]
#[ignore = "the 60-log study of issue 22; long: --ignored --nocapture, HUMAN_LOGS=N"]
fn full_human_recovery() {
    let logs: usize = std::env::var("HUMAN_LOGS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let which = std::env::var("HUMAN_CASES").unwrap_or_else(|_| "leader,tires".into());
    for name in which.split(',') {
        let name: &'static str = match name {
            "leader" => "leader",
            "tires" => "tires",
            o => panic!("HUMAN_CASES: {o}"),
        };
        let c = case(name, SAMPLES);
        let t = std::time::Instant::now();
        let out = recover(&c, logs, 21, 0.02);
        eprintln!(
            "{} ({:.1} s)",
            summary(name, &out),
            t.elapsed().as_secs_f64()
        );
    }
}

/// Samples per log (60 s at 10 Hz: the leader is caught up with and followed; on the night
/// course the first tire is passed).
const SAMPLES: usize = 600;

/// Small version in the normal release suite: 4 logs per condition, searched with a
/// tolerance of 0.05 s (29 scan points instead of 49, which halves the joint intervals'
/// fits). The preview's interval and every identified weight's joint interval must cover
/// the truth in at least 3 of 4 (for honest 95 % intervals P(2 or more misses) = 1.4 %), and
/// the search's best must not lie below the fit at the true preview by more than 0.01.
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn fast_human_recovery() {
    let logs = 4;
    for name in ["leader", "tires"] {
        let c = case(name, SAMPLES);
        let t = std::time::Instant::now();
        let out = recover(&c, logs, 5, 0.05);
        eprintln!(
            "{} ({:.1} s)",
            summary(name, &out),
            t.elapsed().as_secs_f64()
        );
        let n = out.len();
        let pc = out.iter().filter(|o| o.preview_covered).count();
        assert!(
            pc + 1 >= n,
            "{name}: the preview interval covers in {pc} of {n}"
        );
        for (c, (cov, id)) in counts(&out).into_iter().enumerate() {
            assert!(
                cov + 1 >= id,
                "{name}: {}'s joint interval covers in {cov} of {id}",
                NAMES[c]
            );
            // The condition identifies what it should: B needs the tires, F the leader.
            let expected = match (name, NAMES[c]) {
                ("leader", "B") | ("tires", "F") => 0,
                _ => n,
            };
            assert!(
                (expected == 0) == (id == 0),
                "{name}: {} identified in {id} of {n}",
                NAMES[c]
            );
        }
        for o in &out {
            assert!(o.gap_capped > -0.01, "{}", o.line);
        }
    }
}
