//! Recovery coverage: simulate logs with known weights (known preview), fit each, and count
//! how often the 95 % intervals cover the truth, per weight, under `paper` and under `path`
//! among a road user.
//!
//! The logs re-draw every sample's control from the true policy at the states of one
//! simulated trial (the model's sampling distribution conditional on the states, which is
//! what the intervals claim coverage for). `fast_*` run in the normal (release) suite with
//! few logs; `full_coverage_table` (`cargo test --release -p riskfield-fit --test coverage
//! -- --ignored --nocapture`) prints the table of docs/src/fitting.md.

mod common;

use std::sync::Arc;

use riskfield_fit::driving::{build_dataset, build_dataset_among, samples_from_rows, RoadUsers};
use riskfield_fit::{fit, Bootstrap, Dataset, FitOptions};
use riskfield_model::{
    simulate, simulate_among, ControlGrid, Course, Model, ObstacleTerm, PathRisk, Policy,
    RiskField, RiskParams, Sampler, State, Traffic, Weights,
};

fn course() -> Arc<Course> {
    common::course(true)
}

/// The data set of a 600-sample `paper` trial at `truth` (preview 1.2 s, 0.3 m kernel).
fn paper_data(truth: [f64; 5]) -> Dataset {
    let c = course();
    let m = Model::new(
        c,
        ControlGrid::paper_default(),
        RiskParams::from_array(truth).unwrap(),
        1.2,
        ObstacleTerm::Paper,
    )
    .unwrap();
    let rows = simulate(&m, State::new(0.0, 0.0, 20.0, 0.1), 0.1, 599, 7);
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    build_dataset(m.field(), &s, true).unwrap()
}

/// A leader 60 m ahead at 10 +- 4 m/s (30 s period).
fn leader(course: &Course, secs: f64) -> Traffic {
    common::leader(course, 60.0, 10.0, 4.0, secs)
}

/// The data set of a 600-sample `path` driver at `truth` behind the leader, among it.
fn path_data(truth: [f64; 6]) -> Dataset {
    let c = course();
    let field = RiskField::path(
        c.clone(),
        ControlGrid::path_default(),
        1.2,
        PathRisk::default(),
    )
    .unwrap();
    let traffic = leader(&c, 61.0);
    let m = Model::from_field(field.clone(), Weights::new(truth.to_vec()).unwrap()).unwrap();
    let ([x, y], psi) = c.point_at(0.0);
    let rows = simulate_among(&m, State::new(x, y, 20.0, psi), 0.1, 599, 3, Some(&traffic));
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    build_dataset_among(
        &field,
        &s,
        Some(RoadUsers {
            traffic: &traffic,
            skip: None,
        }),
        true,
    )
    .unwrap()
}

/// `data` with every control re-drawn from the policy of `truth` (seeded).
fn redraw(data: &Dataset, truth: &[f64], sampler: &mut Sampler) -> Dataset {
    let obs: Vec<usize> = (0..data.len())
        .map(|i| {
            let s = data.sample(i);
            let e: Vec<f64> = (0..s.controls())
                .map(|j| truth.iter().enumerate().map(|(c, w)| w * s.get(j, c)).sum())
                .collect();
            sampler.sample(&Policy::from_energies(&e))
        })
        .collect();
    data.with_observed(&obs).unwrap()
}

/// Per weight: (logs whose interval covers the truth, logs with an interval).
fn coverage(
    data: &Dataset,
    truth: &[f64],
    logs: usize,
    boot: Option<usize>,
    seed: u64,
) -> Vec<(usize, usize)> {
    let mut sampler = Sampler::new(seed);
    let mut out = vec![(0, 0); truth.len()];
    for r in 0..logs {
        let d = redraw(data, truth, &mut sampler);
        let opts = FitOptions {
            bootstrap: boot.map(|n| Bootstrap {
                replicates: n,
                seed: 1000 + r as u64,
            }),
            ..FitOptions::default()
        };
        let est = fit(&d, &opts, &mut ()).unwrap();
        for (c, w) in est.weights.iter().enumerate() {
            if let Some(iv) = w.interval {
                out[c].1 += 1;
                if iv.lower <= truth[c] && iv.upper.is_none_or(|u| truth[c] <= u) {
                    out[c].0 += 1;
                }
            }
        }
    }
    out
}

fn show(what: &str, names: &[&str], cov: &[(usize, usize)]) -> String {
    let cells: Vec<String> = names
        .iter()
        .zip(cov)
        .map(|(n, (a, b))| format!("{n} {a}/{b}"))
        .collect();
    format!("{what}: {}", cells.join(", "))
}

const PAPER: [f64; 5] = [0.544, 16.349, 0.01, 1.416, 40.782];
const PAPER_B0: [f64; 5] = [0.544, 0.0, 0.01, 1.416, 40.782];
const PATH: [f64; 6] = [0.544, 50.0, 0.05, 1.416, 40.782, 5.0];

#[test]
#[ignore = "prints the coverage table of docs/src/fitting.md; several minutes: --ignored --nocapture"]
fn full_coverage_table() {
    let logs: usize = std::env::var("COVERAGE_LOGS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let reps: usize = std::env::var("COVERAGE_REPLICATES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let p5 = ["A", "B", "C", "D", "E"];
    let p6 = ["A", "B", "C", "D", "E", "F"];
    for (name, data, truth, names) in [
        ("paper median", paper_data(PAPER), PAPER.to_vec(), &p5[..]),
        (
            "paper B = 0",
            paper_data(PAPER_B0),
            PAPER_B0.to_vec(),
            &p5[..],
        ),
        (
            "path among a leader",
            path_data(PATH),
            PATH.to_vec(),
            &p6[..],
        ),
    ] {
        let t = std::time::Instant::now();
        let chi = coverage(&data, &truth, logs, None, 5);
        eprintln!(
            "{} ({:.1} s)",
            show(&format!("{name}, chi-square, {logs} logs"), names, &chi),
            t.elapsed().as_secs_f64()
        );
        let t = std::time::Instant::now();
        let bs = coverage(&data, &truth, logs, Some(reps), 5);
        eprintln!(
            "{} ({:.1} s)",
            show(
                &format!("{name}, bootstrap {reps}, {logs} logs"),
                names,
                &bs
            ),
            t.elapsed().as_secs_f64()
        );
    }
}

/// Fast version: 12 logs per model with chi-square intervals; each weight must be covered
/// in at least 10 (the 95 % interval's binomial 1 % quantile is 10 of 12).
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn fast_coverage_paper_and_path() {
    for (name, data, truth) in [
        ("paper", paper_data(PAPER), PAPER.to_vec()),
        ("path", path_data(PATH), PATH.to_vec()),
    ] {
        let cov = coverage(&data, &truth, 12, None, 17);
        eprintln!("{name}: {cov:?}");
        for (c, (a, b)) in cov.iter().enumerate() {
            assert_eq!(*b, 12, "{name}: weight {c} has an interval in every log");
            assert!(*a >= 10, "{name}: weight {c} covered in {a} of {b} logs");
        }
    }
}

/// The bootstrap is deterministic for a seed, only widens the chi-square intervals, and
/// reports sensible percentile intervals.
#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn bootstrap_is_deterministic_and_only_widens() {
    let data = paper_data(PAPER);
    let d = redraw(&data, &PAPER, &mut Sampler::new(3));
    let chi = fit(&d, &FitOptions::default(), &mut ()).unwrap();
    let opts = FitOptions {
        bootstrap: Some(Bootstrap {
            replicates: 12,
            seed: 4,
        }),
        ..FitOptions::default()
    };
    let a = fit(&d, &opts, &mut ()).unwrap();
    let b = fit(&d, &opts, &mut ()).unwrap();
    for ((wa, wb), wc) in a.weights.iter().zip(&b.weights).zip(&chi.weights) {
        assert_eq!(wa.bootstrap, wb.bootstrap, "{}", wa.name);
        assert_eq!(wa.interval, wb.interval, "{}", wa.name);
        let info = wa.bootstrap.expect("every weight here is calibrated");
        assert!(info.critical >= 3.84 && info.replicates == 12, "{info:?}");
        let (ia, ic) = (wa.interval.unwrap(), wc.interval.unwrap());
        assert!(ia.lower <= ic.lower + 1e-9, "{}: {ia:?} vs {ic:?}", wa.name);
        assert!(
            ia.upper
                .is_none_or(|u| ic.upper.is_some_and(|v| u >= v - 1e-9)),
            "{}: {ia:?} vs {ic:?}",
            wa.name
        );
        assert!(info.percentile.0 <= info.percentile.1, "{info:?}");
        assert_eq!(wa.value, wc.value, "the estimate does not change");
    }
    let other = fit(
        &d,
        &FitOptions {
            bootstrap: Some(Bootstrap {
                replicates: 12,
                seed: 5,
            }),
            ..FitOptions::default()
        },
        &mut (),
    )
    .unwrap();
    assert_ne!(
        other.weights[0].bootstrap, a.weights[0].bootstrap,
        "another seed, other draws"
    );
}
