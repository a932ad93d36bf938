//! Criterion benchmarks of the fitting pipeline (issue 5): a 1,200-sample log on the
//! paper's 441-control grid, from reading the CSV to the estimate with standard errors,
//! at one preview time and over the paper's four preview times; each on one and on two
//! rayon threads. Also one likelihood evaluation and a fit with profile intervals.
//!
//! `cargo bench -p riskfield-fit --bench fit`

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use riskfield_fit::driving::{build_dataset, samples_from_rows};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial, TrialOptions};
use riskfield_fit::{fit, FitOptions, NegLogLik, SecondOrder};
use riskfield_model::{
    read_log, simulate, write_log, ControlGrid, Course, CourseFile, Model, ObstacleTerm,
    RiskParams, State,
};

fn setup() -> (tempfile::TempDir, std::path::PathBuf, Model) {
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<[f64; 2]> = (0..=600)
        .map(|i| i as f64 * 5.0)
        .map(|x| [x, f(x)])
        .collect();
    let obst: Vec<[f64; 2]> = [400.0, 900.0, 1400.0, 1900.0]
        .iter()
        .map(|&x| [x, f(x)])
        .collect();
    let course = Arc::new(Course::new(CourseFile::new(pts, obst)).unwrap());
    let model = Model::new(
        course,
        ControlGrid::paper_default(),
        RiskParams::paper_median(),
        1.2,
        ObstacleTerm::Paper,
    )
    .unwrap();
    let rows = simulate(&model, State::new(0.0, 0.0, 20.0, 0.1), 0.1, 1199, 1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.csv");
    write_log(&path, &rows).unwrap();
    (dir, path, model)
}

fn pools() -> Vec<(usize, rayon::ThreadPool)> {
    [1usize, 2]
        .iter()
        .map(|&n| {
            (
                n,
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .unwrap(),
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let (_dir, path, model) = setup();
    let field = model.field().clone();
    let quick = FitOptions {
        intervals: false,
        ..Default::default()
    };

    let mut g = c.benchmark_group("fit_1200x441");
    g.sample_size(20);
    for (n, pool) in pools() {
        g.bench_function(
            BenchmarkId::new("one_preview", format!("{n}_threads")),
            |b| {
                b.iter(|| {
                    pool.install(|| {
                        let rows = read_log(&path).unwrap();
                        let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
                        let data = build_dataset(&field, &s.samples, n > 1).unwrap();
                        fit(
                            &data,
                            &FitOptions {
                                parallel: n > 1,
                                ..quick.clone()
                            },
                            &mut (),
                        )
                        .unwrap()
                    })
                })
            },
        );
        g.bench_function(
            BenchmarkId::new("preview_grid_4", format!("{n}_threads")),
            |b| {
                b.iter(|| {
                    pool.install(|| {
                        let rows = read_log(&path).unwrap();
                        let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
                        let opts = TrialOptions {
                            preview: Search::paper_previews(),
                            width: None,
                            fit: FitOptions {
                                parallel: n > 1,
                                ..quick.clone()
                            },
                        };
                        fit_trial(&field, &s.samples, &opts, &mut ()).unwrap()
                    })
                })
            },
        );
    }
    g.finish();

    // Parts: features alone, one likelihood evaluation, and the fit with intervals.
    let rows = read_log(&path).unwrap();
    let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
    let mut g = c.benchmark_group("parts_1200x441");
    g.sample_size(10);
    for (n, pool) in pools() {
        g.bench_function(BenchmarkId::new("features", format!("{n}_threads")), |b| {
            b.iter(|| pool.install(|| build_dataset(&field, &s.samples, n > 1).unwrap()))
        });
        let data = build_dataset(&field, &s.samples, true).unwrap();
        let w = RiskParams::paper_median().as_array();
        g.bench_function(
            BenchmarkId::new("nll_grad_hess", format!("{n}_threads")),
            |b| {
                let nll = if n > 1 {
                    NegLogLik::new(&data)
                } else {
                    NegLogLik::sequential(&data)
                };
                let mut gr = vec![0.0; 5];
                let mut h = nalgebra::DMatrix::zeros(5, 5);
                b.iter(|| pool.install(|| nll.evaluate(&w, &mut gr, &mut h)))
            },
        );
        g.bench_function(
            BenchmarkId::new("fit_with_intervals", format!("{n}_threads")),
            |b| {
                b.iter(|| {
                    pool.install(|| {
                        fit(
                            &data,
                            &FitOptions {
                                parallel: n > 1,
                                ..Default::default()
                            },
                            &mut (),
                        )
                        .unwrap()
                    })
                })
            },
        );
    }
    g.finish();
}

/// A `path` driver behind a 10 m/s leader (1,200 samples, road users from its track), fitted
/// at one preview and one time gap on one thread: the features among the road users and the
/// fit, from the samples to the estimate with standard errors.
fn bench_path(c: &mut Criterion) {
    use riskfield_fit::driving::{build_dataset_among, RoadUsers};
    use riskfield_model::{simulate_among, Body, PathRisk, RiskField, Track, Traffic, Weights};
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<[f64; 2]> = (0..=600)
        .map(|i| i as f64 * 5.0)
        .map(|x| [x, f(x)])
        .collect();
    let course = Arc::new(Course::new(CourseFile::new(pts, Vec::new())).unwrap());
    let t: Vec<f64> = (0..=500).map(|i| i as f64 * 0.25).collect();
    let bodies = t
        .iter()
        .map(|&t| {
            let ([x, y], psi) = course.point_at(80.0 + 10.0 * t);
            Body::new(x, y, psi, 10.0, 4.5, 1.8)
        })
        .collect();
    let traffic = Traffic::from_tracks(vec![Track {
        id: "lead".into(),
        t,
        bodies,
    }])
    .unwrap();
    let field = RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        1.2,
        PathRisk::default(),
    )
    .unwrap();
    let model = Model::from_field(
        field.clone(),
        Weights::new(vec![0.544, 50.0, 0.05, 1.416, 40.782, 5.0]).unwrap(),
    )
    .unwrap();
    let ([x, y], psi) = course.point_at(0.0);
    let rows = simulate_among(
        &model,
        State::new(x, y, 20.0, psi),
        0.1,
        1199,
        1,
        Some(&traffic),
    );
    let s = samples_from_rows(&rows, field.grid(), 1, "sim").unwrap();
    let users = Some(RoadUsers {
        traffic: &traffic,
        skip: None,
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut g = c.benchmark_group("path_fit_1200x441_road_users");
    g.sample_size(10);
    g.bench_function("features_1_thread", |b| {
        b.iter(|| pool.install(|| build_dataset_among(&field, &s.samples, users, false).unwrap()))
    });
    g.bench_function("one_preview_1_thread", |b| {
        b.iter(|| {
            pool.install(|| {
                let data = build_dataset_among(&field, &s.samples, users, false).unwrap();
                fit(
                    &data,
                    &FitOptions {
                        parallel: false,
                        intervals: false,
                        ..Default::default()
                    },
                    &mut (),
                )
                .unwrap()
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench, bench_path);
criterion_main!(benches);
