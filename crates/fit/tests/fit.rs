//! Integration tests of riskfield-fit: parameter recovery from logs simulated with the
//! model's sampler, coverage of the profile intervals, optimality checks, degenerate data,
//! preview-time selection, control derivation, segmentation and bad input.
//!
//! The statistical tests fit thousands of samples many times; they run in release builds
//! (`cargo test -p riskfield-fit --release`) and are ignored in debug builds, where they
//! would take many minutes.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use riskfield_fit::driving::{
    build_dataset, derive_controls, samples_from_rows, segment_by_obstacles, Sample,
};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial, TrialOptions};
use riskfield_fit::{fit, Cost, Dataset, FitOptions, NegLogLik, Reason};
use riskfield_model::{
    simulate, Axis, ControlGrid, Course, CourseFile, LogRow, Model, ObstacleTerm, Policy,
    RiskParams, Sampler, State,
};

/// A 3 km gently curving course with four tires on the centre line.
fn course_with(offset: f64) -> Arc<Course> {
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<[f64; 2]> = (0..=600)
        .map(|i| i as f64 * 5.0)
        .map(|x| [x, f(x)])
        .collect();
    let obst: Vec<[f64; 2]> = [400.0, 900.0, 1400.0, 1900.0]
        .iter()
        .map(|&x| [x, f(x) + offset])
        .collect();
    Arc::new(Course::new(CourseFile::new(pts, obst)).unwrap())
}

fn model(course: &Arc<Course>, grid: ControlGrid, p: [f64; 5], preview: f64) -> Model {
    Model::new(
        course.clone(),
        grid,
        RiskParams::from_array(p).unwrap(),
        preview,
        ObstacleTerm::Paper,
    )
    .unwrap()
}

fn trial(m: &Model, steps: usize, seed: u64) -> Vec<LogRow> {
    simulate(m, State::new(0.0, 0.0, 20.0, 0.1), 0.1, steps - 1, seed)
}

fn samples(m: &Model, rows: &[LogRow]) -> Vec<Sample> {
    samples_from_rows(rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples
}

const MEDIAN: [f64; 5] = [0.544, 16.349, 0.0, 1.416, 40.782];

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn recovers_parameters_at_five_points() {
    let course = course_with(0.0);
    let points: [[f64; 5]; 5] = [
        MEDIAN,
        [0.3, 40.0, 0.01, 3.0, 20.0],
        [0.9, 0.0, 0.02, 0.5, 80.0],   // B = 0
        [0.5, 100.0, 0.0, 10.0, 15.0], // C = 0
        [0.25, 5.0, 0.005, 1.0, 60.0],
    ];
    for (n, truth) in points.iter().enumerate() {
        let m = model(&course, ControlGrid::paper_default(), *truth, 1.2);
        let s = samples(&m, &trial(&m, 1200, 100 + n as u64));
        let data = build_dataset(m.field(), &s, true).unwrap();
        let est = fit(&data, &FitOptions::default(), &mut ()).unwrap();
        let ll_true = -NegLogLik::new(&data).cost(truth);
        assert!(
            est.loglik >= ll_true - 1e-9,
            "point {n}: fitted loglik {} below truth {ll_true}",
            est.loglik
        );
        for (c, w) in est.weights.iter().enumerate() {
            let t = truth[c];
            let iv = w.interval.expect("intervals were asked for");
            if w.name == "B" {
                let contains = iv.lower <= t && iv.upper.is_none_or(|u| t <= u);
                assert!(
                    contains || w.unidentified.is_some(),
                    "point {n}: B interval {iv:?} misses {t}"
                );
                if t == 0.0 {
                    // Either flagged, or found at the bound with an interval reaching 0.
                    assert!(
                        w.unidentified.is_some() || (w.value == Some(0.0) || iv.lower == 0.0),
                        "{w:?}"
                    );
                }
                continue;
            }
            assert!(
                w.unidentified.is_none(),
                "point {n}: {} flagged: {:?}",
                w.name,
                w.unidentified
            );
            let v = w.value.unwrap();
            match w.std_err {
                Some(se) => assert!(
                    (v - t).abs() <= 3.0 * se,
                    "point {n}: {} = {v} +- {se}, truth {t}",
                    w.name
                ),
                None => {
                    assert!(
                        w.at_bound,
                        "point {n}: {} has no standard error but is not at the bound",
                        w.name
                    );
                    assert!(
                        iv.lower == 0.0 && iv.upper.unwrap() >= t,
                        "point {n}: {} interval {iv:?}",
                        w.name
                    );
                }
            }
            if t == 0.0 {
                assert!(
                    iv.lower == 0.0,
                    "point {n}: {} = 0 not inside [{}, ..]",
                    w.name,
                    iv.lower
                );
            }
        }
    }
}

/// States of one trial held fixed, controls redrawn from the true policy: the likelihood is
/// conditional on the states, so this is exactly the model's sampling distribution of the
/// fit at those states.
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn profile_intervals_cover_the_truth() {
    let course = course_with(0.0);
    let truth = [0.544, 16.349, 0.01, 1.416, 40.782];
    let m = model(&course, ControlGrid::paper_default(), truth, 1.2);
    let rows = trial(&m, 600, 7);
    let states: Vec<State> = rows.iter().map(|r| r.state).collect();
    let mut sampler = Sampler::new(99);
    let policies: Vec<Policy> = states.iter().map(|s| m.policy(s)).collect();
    let mut covered = [0usize; 5];
    let mut at_bound_c = 0;
    let reps = 100;
    for _ in 0..reps {
        let s: Vec<Sample> = states
            .iter()
            .zip(&policies)
            .enumerate()
            .map(|(i, (st, p))| Sample {
                t: i as f64 * 0.1,
                state: *st,
                control: sampler.sample(p),
            })
            .collect();
        let data = build_dataset(m.field(), &s, true).unwrap();
        let est = fit(&data, &FitOptions::default(), &mut ()).unwrap();
        for (c, w) in est.weights.iter().enumerate() {
            let iv = w.interval.unwrap();
            if iv.lower <= truth[c] && iv.upper.is_none_or(|u| truth[c] <= u) {
                covered[c] += 1;
            }
        }
        at_bound_c += est.weights[2].at_bound as usize;
    }
    eprintln!(
        "coverage over {reps}: A {} B {} C {} D {} E {}; C at bound {at_bound_c}",
        covered[0], covered[1], covered[2], covered[3], covered[4]
    );
    for c in [0, 2, 3, 4] {
        assert!(
            covered[c] >= 90,
            "weight {c}: {} of {reps} intervals cover the truth",
            covered[c]
        );
    }
}

/// Exhaustive search over a fine grid of two weights on a tiny problem.
#[test]
fn matches_brute_force_on_a_tiny_problem() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let truth = [0.8, 2.5];
    let mut d = Dataset::new(["a", "b"]);
    for _ in 0..60 {
        let f: Vec<f64> = (0..8 * 2).map(|_| rng.gen_range(0.0..2.0)).collect();
        let e: Vec<f64> = f
            .chunks(2)
            .map(|r| r[0] * truth[0] + r[1] * truth[1])
            .collect();
        let p = Policy::from_energies(&e);
        let u: f64 = rng.gen();
        let mut acc = 0.0;
        let obs = p.probs().iter().position(|&q| {
            acc += q;
            acc > u
        });
        d.push(&f, obs.unwrap_or(7)).unwrap();
    }
    let est = fit(&d, &FitOptions::default(), &mut ()).unwrap();
    let nll = NegLogLik::new(&d);
    let mut best = (f64::INFINITY, 0.0, 0.0);
    let n = 200;
    for i in 0..=n {
        for j in 0..=n {
            let w = [i as f64 * 4.0 / n as f64, j as f64 * 8.0 / n as f64];
            let f = nll.cost(&w);
            if f < best.0 {
                best = (f, w[0], w[1]);
            }
        }
    }
    let x = est.values_used();
    assert!(
        -est.loglik <= best.0 + 1e-12,
        "fit {} vs brute force {}",
        -est.loglik,
        best.0
    );
    assert!(
        best.0 - -est.loglik < 1e-3,
        "brute force should be close: {}",
        best.0 + est.loglik
    );
    assert!(
        (x[0] - best.1).abs() <= 0.04 && (x[1] - best.2).abs() <= 0.08,
        "{x:?} vs {best:?}"
    );

    // A weight at its bound: flip the sign of the truth's effect of feature b by making the
    // observed control the one with the largest b more often; the fit must put b at 0
    // exactly, and brute force along b >= 0 agrees.
    let mut d2 = Dataset::new(["a", "b"]);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..80 {
        let f: Vec<f64> = (0..6 * 2).map(|_| rng.gen_range(0.0..2.0)).collect();
        let obs = (0..6)
            .max_by(|&p, &q| f[2 * p + 1].total_cmp(&f[2 * q + 1]))
            .unwrap();
        let obs = if rng.gen_bool(0.5) {
            obs
        } else {
            rng.gen_range(0..6)
        };
        d2.push(&f, obs).unwrap();
    }
    let est = fit(&d2, &FitOptions::default(), &mut ()).unwrap();
    assert_eq!(est.weights[1].value, Some(0.0));
    assert!(est.weights[1].at_bound);
    let nll = NegLogLik::new(&d2);
    let fa = |a: f64| nll.cost(&[a, 0.0]);
    let a = est.values_used()[0];
    let mut bf = f64::INFINITY;
    for i in 0..=2000 {
        for j in 0..=20 {
            bf = bf.min(nll.cost(&[i as f64 * 2e-3, j as f64 * 0.01]));
        }
    }
    assert!(fa(a) <= bf + 1e-12);
}

#[test]
fn loglik_is_never_below_the_truth() {
    let course = course_with(0.0);
    let grid = ControlGrid::new(
        Axis::new(-1.0, 1.0, 9).unwrap(),
        Axis::new(-0.5, 0.5, 9).unwrap(),
    );
    for seed in 0..4 {
        let truth = [0.3 + 0.1 * seed as f64, 10.0, 0.01 * seed as f64, 1.0, 30.0];
        let m = model(&course, grid.clone(), truth, 1.0);
        let s = samples(&m, &trial(&m, 150, seed));
        let data = build_dataset(m.field(), &s, true).unwrap();
        let est = fit(
            &data,
            &FitOptions {
                intervals: false,
                ..Default::default()
            },
            &mut (),
        )
        .unwrap();
        let ll_true = -NegLogLik::new(&data).cost(&truth);
        assert!(
            est.loglik >= ll_true - 1e-9,
            "seed {seed}: {} < {ll_true}",
            est.loglik
        );
        assert!(est.kkt_residual.is_finite());
    }
}

#[test]
fn constant_feature_is_named() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut d = Dataset::new(["A", "B", "C"]);
    d.set_descriptions(vec![
        "dc^2".into(),
        "obstacle_kernel".into(),
        "speed_error^2".into(),
    ]);
    for _ in 0..50 {
        let f: Vec<f64> = (0..10)
            .flat_map(|_| [rng.gen_range(0.0..2.0), 0.7, rng.gen_range(0.0..1.0)])
            .collect();
        d.push(&f, rng.gen_range(0..10)).unwrap();
    }
    let est = fit(&d, &FitOptions::default(), &mut ()).unwrap();
    let b = &est.weights[1];
    assert_eq!(b.value, None);
    let u = b.unidentified.as_ref().unwrap();
    assert_eq!(u.reason, Reason::Constant);
    assert!(
        u.message.starts_with("B is not identified by these data")
            && u.message.contains("obstacle_kernel"),
        "{}",
        u.message
    );
    assert!(est.weights[0].value.is_some() && est.weights[2].value.is_some());
}

#[test]
fn weight_that_runs_to_infinity_is_reported_not_printed() {
    // The observed control always has the smallest feature b: the likelihood keeps rising
    // with b. The other weight is estimated in the limit.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut d = Dataset::new(["a", "b"]);
    for _ in 0..100 {
        let mut f: Vec<f64> = (0..12)
            .flat_map(|_| [rng.gen_range(0.0..2.0), rng.gen_range(0.1..1.0)])
            .collect();
        let obs = rng.gen_range(0..12);
        f[2 * obs + 1] = 0.0;
        // A tie with the observed control in b survives in the limit.
        let other = (obs + 1) % 12;
        f[2 * other + 1] = 0.0;
        d.push(&f, obs).unwrap();
    }
    let est = fit(&d, &FitOptions::default(), &mut ()).unwrap();
    let b = &est.weights[1];
    assert_eq!(b.value, None);
    assert_eq!(b.value_used, f64::INFINITY);
    let u = b.unidentified.as_ref().unwrap();
    assert_eq!(u.reason, Reason::RunsToInfinity);
    assert!(u.message.contains("keeps rising"), "{}", u.message);
    // The reported log-likelihood is the supremum: above any finite b, and approached.
    let nll = NegLogLik::new(&d);
    let a = est.values_used()[0];
    for bb in [1.0, 10.0, 100.0] {
        assert!(-nll.cost(&[a, bb]) <= est.loglik + 1e-9);
    }
    assert!((-nll.cost(&[a, 200.0]) - est.loglik).abs() < 1e-6);
    assert!(est.weights[0].value.is_some());
    // The data only give a lower bound for b.
    assert!(b.interval.unwrap().unbounded_above);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn b_is_flagged_when_the_tires_are_out_of_reach() {
    // Tires 4 m beside the centre line: a lane-keeping driver never previews onto them, so
    // nothing in the data bounds B from above.
    let course = course_with(4.0);
    let m = model(
        &course,
        ControlGrid::paper_default(),
        [0.544, 0.0, 0.0, 1.416, 40.782],
        1.2,
    );
    let s = samples(&m, &trial(&m, 1200, 3));
    let data = build_dataset(m.field(), &s, true).unwrap();
    let est = fit(&data, &FitOptions::default(), &mut ()).unwrap();
    let b = &est.weights[1];
    assert_eq!(b.value, None, "{b:?}");
    let u = b.unidentified.as_ref().unwrap();
    assert!(
        u.message.starts_with("B is not identified by these data"),
        "{}",
        u.message
    );
    for w in [0, 3, 4] {
        assert!(est.weights[w].value.is_some(), "{:?}", est.weights[w]);
    }
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn preview_time_is_recovered() {
    let course = course_with(0.0);
    let m = model(&course, ControlGrid::paper_default(), MEDIAN, 1.0);
    let s = samples(&m, &trial(&m, 1200, 11));
    let field = m.field().clone();
    let quick = FitOptions {
        intervals: false,
        ..Default::default()
    };
    let grid = fit_trial(
        &field,
        &s,
        &TrialOptions {
            preview: Search::paper_previews(),
            width: None,
            fit: quick.clone(),
        },
        &mut (),
    )
    .unwrap();
    assert_eq!(grid.preview, 1.0);
    assert!(!grid.preview_profile.on_edge);
    let cont = fit_trial(
        &field,
        &s,
        &TrialOptions {
            preview: Search::continuous(0.2, 3.0, 0.01),
            width: None,
            fit: quick,
        },
        &mut (),
    )
    .unwrap();
    assert!(
        (cont.preview - 1.0).abs() < 0.1,
        "best preview {}",
        cont.preview
    );
    assert!(!cont.preview_profile.on_edge);
    assert!(cont.estimate.loglik >= grid.estimate.loglik - 1e-6);
}

#[test]
fn derived_controls_match_the_logged_ones() {
    let course = course_with(0.0);
    let m = model(&course, ControlGrid::paper_default(), MEDIAN, 1.2);
    let rows = trial(&m, 200, 4);
    let logged = samples(&m, &rows);
    let bare: Vec<LogRow> = rows
        .iter()
        .map(|r| LogRow {
            control: None,
            ..*r
        })
        .collect();
    let derived = samples_from_rows(&bare, m.field().grid(), 1, "bare").unwrap();
    assert!(derived.derived);
    assert_eq!(derived.samples.len(), rows.len() - 1);
    for (a, b) in derived.samples.iter().zip(&logged) {
        assert_eq!(a.control, b.control, "at t = {}", a.t);
    }
    assert_eq!(derived.clipped, 0);
    // A smoothing window averages neighbouring rates.
    let u = derive_controls(&bare, 3);
    let raw = derive_controls(&bare, 1);
    assert!((u[5].u1 - (raw[4].u1 + raw[5].u1 + raw[6].u1) / 3.0).abs() < 1e-12);
    // Heading wraps: psi falling by 2 pi - 0.02 is a turn of +0.02.
    let wrap = vec![
        LogRow {
            t: 0.0,
            state: State::new(0.0, 0.0, 20.0, 3.0),
            control: None,
        },
        LogRow {
            t: 0.1,
            state: State::new(2.0, 0.0, 20.0, 3.0 - 2.0 * std::f64::consts::PI + 0.02),
            control: None,
        },
    ];
    let u = derive_controls(&wrap, 1);
    assert!((u[0].u2 - 0.2).abs() < 1e-9, "{}", u[0].u2);
}

#[test]
fn segments_split_at_midpoints() {
    let course = course_with(0.0);
    let st = course.obstacle_stations();
    let mid = 0.5 * (st[0] + st[1]);
    let mk = |s: f64| {
        let ([x, y], psi) = course.point_at(s);
        Sample {
            t: 0.0,
            state: State::new(x, y, 20.0, psi),
            control: 0,
        }
    };
    let ss: Vec<Sample> = [10.0, mid - 1.0, mid + 1.0, st[3] + 100.0]
        .iter()
        .map(|&s| mk(s))
        .collect();
    let segs = segment_by_obstacles(&course, &ss);
    assert_eq!(segs.len(), 4);
    assert_eq!(segs[0].samples, vec![0, 1]);
    assert_eq!(segs[1].samples, vec![2]);
    assert!(segs[2].samples.is_empty());
    assert_eq!(segs[3].samples, vec![3]);
    assert!((segs[0].stations.1 - mid).abs() < 1e-9);
    assert!(segs[0].stations.0.is_infinite() && segs[3].stations.1.is_infinite());
}

#[test]
fn bad_logs_end_with_one_line_errors() {
    let grid = ControlGrid::paper_default();
    let row = |t: f64| LogRow {
        t,
        state: State::new(0.0, 0.0, 20.0, 0.0),
        control: None,
    };
    let e = samples_from_rows(&[row(0.0), row(0.1)], &grid, 1, "short.csv")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("short.csv: only 2 data rows; fitting needs at least 3"),
        "{e}"
    );
    assert!(!e.contains('\n'));
    let e = samples_from_rows(&[row(0.0), row(0.0), row(0.0)], &grid, 1, "flat.csv")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("flat.csv") && e.contains("time does not increase"),
        "{e}"
    );
    assert!(samples_from_rows(&[row(0.0), row(0.1), row(0.2)], &grid, 0, "w.csv").is_err());
    // Through the model's CSV reader: constant time names the file and the line.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("log.csv");
    std::fs::write(&p, "t,x,y,v,psi\n0,0,0,20,0\n0,1,0,20,0\n").unwrap();
    let e = riskfield_model::read_log(&p).unwrap_err().to_string();
    assert!(e.contains("log.csv:3") && !e.contains('\n'), "{e}");
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn kernel_width_profile_prefers_the_true_width() {
    // A driver who keeps well clear of tires through a wide kernel (d_o = 1.5 m).
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<[f64; 2]> = (0..=600)
        .map(|i| i as f64 * 5.0)
        .map(|x| [x, f(x)])
        .collect();
    let obst: Vec<[f64; 2]> = [400.0, 900.0, 1400.0, 1900.0]
        .iter()
        .map(|&x| [x, f(x)])
        .collect();
    let mut file = CourseFile::new(pts, obst);
    file.obstacle_diameter = 1.5;
    let wide = Arc::new(Course::new(file.clone()).unwrap());
    let m = model(
        &wide,
        ControlGrid::paper_default(),
        [0.544, 100.0, 0.0, 1.416, 40.782],
        1.2,
    );
    let s = samples(&m, &trial(&m, 1200, 21));
    // Fit on the paper's course (d_o = 0.3) and let the width profile find 1.5.
    file.obstacle_diameter = 0.3;
    let paper = Arc::new(Course::new(file).unwrap());
    let field = riskfield_model::RiskField::new(
        paper,
        ControlGrid::paper_default(),
        1.2,
        ObstacleTerm::Paper,
    )
    .unwrap();
    let opts = TrialOptions {
        preview: Search::Fixed(1.2),
        width: Some(Search::Grid(vec![0.3, 0.75, 1.5, 3.0])),
        fit: FitOptions {
            intervals: false,
            ..Default::default()
        },
    };
    let t = fit_trial(&field, &s, &opts, &mut ()).unwrap();
    let prof = t.width_profile.as_ref().unwrap();
    eprintln!("width profile {:?}", prof.points);
    assert_eq!(t.width, 1.5, "{:?}", prof.points);
}

#[test]
fn collinear_features_give_no_standard_errors_but_say_why() {
    // Features a and b are equal in every row: only a + b is identified.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut d = Dataset::new(["a", "b", "c"]);
    for _ in 0..80 {
        let f: Vec<f64> = (0..9)
            .flat_map(|_| {
                let x = rng.gen_range(0.0..2.0);
                [x, x, rng.gen_range(0.0..1.0)]
            })
            .collect();
        let obs = (0..9)
            .min_by(|&p, &q| (f[3 * p] + rng.gen_range(0.0..1.0)).total_cmp(&(f[3 * q] + 0.5)))
            .unwrap();
        d.push(&f, obs).unwrap();
    }
    let est = fit(&d, &FitOptions::default(), &mut ()).unwrap();
    let x = est.values_used();
    // From the symmetric start the solver splits the sum evenly, so both are free.
    assert!(x[0] > 0.0 && x[1] > 0.0, "{x:?}");
    {
        let note = est
            .std_err_note
            .as_deref()
            .expect("singular information is explained");
        assert!(note.contains("a, b") && note.contains("singular"), "{note}");
    }
    // The sum is what the data fix: the profile of a is flat up to the optimum's sum.
    let iv = est.weights[0].interval.unwrap();
    assert_eq!(iv.lower, 0.0);
    assert!(iv.upper.unwrap() >= x[0] + x[1] - 1e-6, "{iv:?} vs {x:?}");
}

/// Logs re-drawn at the states of one simulated trial (the paper's 0.3 m kernel: the
/// obstacle feature varies in few samples, so B is often barely bounded).
fn redrawn_logs(truth: [f64; 5], reps: usize, seed: u64) -> (Model, Vec<Vec<Sample>>) {
    let course = course_with(0.0);
    let m = model(&course, ControlGrid::paper_default(), truth, 1.2);
    let rows = trial(&m, 600, 7);
    let states: Vec<State> = rows.iter().map(|r| r.state).collect();
    let policies: Vec<Policy> = states.iter().map(|s| m.policy(s)).collect();
    let mut sampler = Sampler::new(seed);
    let logs = (0..reps)
        .map(|_| {
            states
                .iter()
                .zip(&policies)
                .enumerate()
                .map(|(i, (st, p))| Sample {
                    t: i as f64 * 0.1,
                    state: *st,
                    control: sampler.sample(p),
                })
                .collect()
        })
        .collect();
    (m, logs)
}

/// Regression: B's profile interval had lower ends hundreds of times the truth, above the
/// cap, with a message claiming "less than 1.92 between B = 4.8e8 and B = 1231" (log 6 of
/// these, B = 16.3), and a B = 0 driver was told "B >= 5.2e5" (log 6 at B = 0). Now: no
/// lower end above the estimate or the cap, messages whose numbers are in order, and an
/// estimate at 0 inside its interval. Also counts Newton iterations: a fit whose B runs
/// off towards infinity (maximum beyond the cap, up to 8e12 here) took 20-45 iterations
/// against 3-10 for the identified fits of the same states; the extrapolating line search
/// brings it within 1.5x.
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn interval_ends_never_exceed_the_estimate_or_the_cap() {
    let mut beyond = 0;
    let (mut it_ident, mut it_runaway) = (Vec::new(), Vec::new());
    for (b, reps) in [(16.349, 22), (0.0, 8)] {
        let (m, logs) = redrawn_logs([0.544, b, 0.01, 1.416, 40.782], reps, 99);
        for (r, s) in logs.iter().enumerate() {
            let data = build_dataset(m.field(), s, true).unwrap();
            let est = fit(&data, &FitOptions::default(), &mut ()).unwrap();
            let bw = &est.weights[1];
            if bw.value.is_some() {
                it_ident.push(est.iterations);
            } else if bw.value_used > 1e4 {
                it_runaway.push(est.iterations);
            }
            for w in &est.weights {
                let Some(iv) = w.interval else { continue };
                assert!(
                    iv.lower >= 0.0 && iv.lower <= w.value_used,
                    "B = {b} log {r}: {} lower {} above estimate {}",
                    w.name,
                    iv.lower,
                    w.value_used
                );
                if w.value_used == 0.0 {
                    assert_eq!(iv.lower, 0.0);
                }
                if let Some(u) = &w.unidentified {
                    if let Reason::UnboundedAbove { cap } = u.reason {
                        assert!(
                            iv.lower <= cap,
                            "B = {b} log {r}: {} lower {} above the cap {cap}: {}",
                            w.name,
                            iv.lower,
                            u.message
                        );
                        if w.value_used > cap {
                            beyond += 1;
                            assert!(u.message.contains("beyond the cap"), "{}", u.message);
                        } else {
                            assert!(u.message.contains("stays within"), "{}", u.message);
                        }
                    }
                }
            }
        }
    }
    assert!(
        beyond >= 2,
        "the logs that triggered the bug have their maximum beyond the cap ({beyond})"
    );
    let mean = |v: &[usize]| v.iter().sum::<usize>() as f64 / v.len() as f64;
    let max = |v: &[usize]| *v.iter().max().unwrap() as f64;
    eprintln!("Newton iterations: identified B {it_ident:?} (mean {:.1}), B beyond 1e4 {it_runaway:?} (mean {:.1})", mean(&it_ident), mean(&it_runaway));
    assert!(it_ident.len() >= 5 && it_runaway.len() >= 5);
    assert!(
        mean(&it_runaway) <= 1.5 * mean(&it_ident),
        "runaway fits take {:.1} iterations on average, identified ones {:.1}",
        mean(&it_runaway),
        mean(&it_ident)
    );
    assert!(
        max(&it_runaway) <= 1.5 * max(&it_ident),
        "runaway fits take up to {} iterations, identified ones up to {}",
        max(&it_runaway),
        max(&it_ident)
    );
}

/// The compact layout of `build_dataset` (shared, per-`u1`, sparse and dense columns) holds
/// exactly the numbers of the plain dense layout, and takes far less memory.
#[test]
fn compact_features_are_bit_for_bit_the_dense_ones() {
    use riskfield_model::{FeatureMatrix, Scratch};
    let c = course_with(0.0);
    let m = model(&c, ControlGrid::paper_default(), MEDIAN, 1.2);
    let s = samples(&m, &trial(&m, 400, 3));
    let compact = build_dataset(m.field(), &s, true).unwrap();
    let mut dense = Dataset::new(compact.names().to_vec());
    let (mut scratch, mut fm) = (Scratch::default(), FeatureMatrix::new());
    for x in &s {
        m.field().features(&x.state, &mut scratch, &mut fm);
        dense.push(fm.as_slice(), x.control).unwrap();
    }
    assert_eq!(compact.len(), dense.len());
    for i in 0..dense.len() {
        let (a, b) = (compact.sample(i), dense.sample(i));
        assert_eq!((a.controls(), a.observed), (b.controls(), b.observed));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a.block()), bits(b.block()), "sample {i}");
    }
    let w = [0.5, 20.0, 0.01, 1.4, 41.0];
    let (mut g1, mut g2) = (vec![0.0; 5], vec![0.0; 5]);
    let (mut h1, mut h2) = (
        nalgebra::DMatrix::zeros(5, 5),
        nalgebra::DMatrix::zeros(5, 5),
    );
    use riskfield_fit::SecondOrder;
    let f1 = NegLogLik::new(&compact).evaluate(&w, &mut g1, &mut h1);
    let f2 = NegLogLik::new(&dense).evaluate(&w, &mut g2, &mut h2);
    assert_eq!((f1.to_bits(), g1, h1), (f2.to_bits(), g2, h2));
    assert_eq!(compact.feature_stats(), dense.feature_stats());
    // 441 controls: the dense layout takes 5 x 444 x 8 bytes per sample; the compact one
    // keeps the distance term dense and little else.
    let (pc, pd) = (
        compact.feature_bytes() / s.len(),
        dense.feature_bytes() / s.len(),
    );
    eprintln!("feature bytes per sample: compact {pc}, dense {pd}");
    assert!(
        pd > 17_000 && pc < 4_200,
        "compact {pc} vs dense {pd} bytes per sample"
    );
    // Subsets keep the compact encoding.
    let sub = compact.subset(&[3, 1, 2]);
    assert_eq!(
        sub.feature_bytes(),
        [3, 1, 2]
            .iter()
            .map(|&i| compact.subset(&[i]).feature_bytes())
            .sum::<usize>()
    );
    assert_eq!(sub.sample(0).block(), compact.sample(3).block());
}

/// Issue 12: past the memory budget the dense features live in a temporary file. Every
/// number read back, and so every fit, is bit for bit the in-memory one: moved to a file
/// after the build, filled into a file from the start, with intervals and a bootstrap (whose
/// replicates and subsets are data sets of their own).
#[test]
fn features_in_a_file_are_bit_for_bit_those_in_memory() {
    use riskfield_fit::SecondOrder;
    use riskfield_model::{FeatureMatrix, Scratch};
    let c = course_with(0.0);
    let m = model(&c, ControlGrid::paper_default(), MEDIAN, 1.2);
    let s = samples(&m, &trial(&m, 300, 4));
    let mem = build_dataset(m.field(), &s, true).unwrap();
    assert!(!mem.in_file());
    let mut moved = mem.clone();
    moved.set_memory_budget(0).unwrap();
    assert!(
        moved.in_file() && moved.memory_bytes() < mem.memory_bytes() / 4,
        "{} vs {}",
        moved.memory_bytes(),
        mem.memory_bytes()
    );
    // Built straight into a file: 64 KB in memory, then the rest (the first block of
    // samples crosses the budget).
    let mut filled = Dataset::new(mem.names().to_vec());
    filled.set_control_runs(m.field().grid().u2_axis().count());
    filled.set_memory_budget(64 << 10).unwrap();
    let observed: Vec<usize> = s.iter().map(|x| x.control).collect();
    filled
        .fill_uniform(
            m.field().grid().len(),
            &observed,
            true,
            || (Scratch::default(), FeatureMatrix::new()),
            |i, (sc, fm)| {
                m.field().features(&s[i].state, sc, fm);
                fm.as_slice()
            },
        )
        .unwrap();
    assert!(filled.in_file());
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for d in [&moved, &filled] {
        assert_eq!(d.len(), mem.len());
        assert_eq!(d.feature_bytes(), mem.feature_bytes());
        for i in (0..mem.len()).rev() {
            assert_eq!(
                bits(d.sample(i).block()),
                bits(mem.sample(i).block()),
                "sample {i}"
            );
        }
        let w = [0.5, 20.0, 0.01, 1.4, 41.0];
        let (mut g1, mut g2) = (vec![0.0; 5], vec![0.0; 5]);
        let (mut h1, mut h2) = (
            nalgebra::DMatrix::zeros(5, 5),
            nalgebra::DMatrix::zeros(5, 5),
        );
        let f1 = NegLogLik::new(&mem).evaluate(&w, &mut g1, &mut h1);
        let f2 = NegLogLik::new(d).evaluate(&w, &mut g2, &mut h2);
        assert_eq!(
            (f1.to_bits(), bits(&g1), bits(h1.as_slice())),
            (f2.to_bits(), bits(&g2), bits(h2.as_slice()))
        );
        let opts = FitOptions {
            bootstrap: Some(riskfield_fit::Bootstrap {
                replicates: 3,
                seed: 9,
            }),
            ..FitOptions::default()
        };
        let (a, b) = (
            fit(&mem, &opts, &mut ()).unwrap(),
            fit(d, &opts, &mut ()).unwrap(),
        );
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(
            format!("{:?}", mem.subset(&[5, 2, 7]).sample(1).block()),
            format!("{:?}", d.subset(&[5, 2, 7]).sample(1).block())
        );
    }
}
