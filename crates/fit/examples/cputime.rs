//! CPU-time measurements of the fitting pipeline on one thread (robust on a shared
//! machine, unlike wall-clock time): `cargo run --release -p riskfield-fit --example cputime`.
use std::sync::Arc;

use riskfield_fit::driving::{build_dataset, samples_from_rows};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial, TrialOptions};
use riskfield_fit::{fit, Cost, FitOptions, NegLogLik, SecondOrder};
use riskfield_model::{
    read_log, simulate, write_log, ControlGrid, Course, CourseFile, Model, ObstacleTerm,
    RiskParams, State,
};

/// User + system CPU time of this process in seconds (from /proc, 10 ms ticks).
fn cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap();
    let f: Vec<&str> = s.rsplit(')').next().unwrap().split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

fn per_call(n: usize, mut f: impl FnMut()) -> f64 {
    let t = cpu();
    for _ in 0..n {
        f();
    }
    (cpu() - t) / n as f64 * 1e3
}

fn main() {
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
    let field = model.field().clone();
    let quick = FitOptions {
        intervals: false,
        parallel: false,
        ..Default::default()
    };
    let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
    let data = build_dataset(&field, &s.samples, false).unwrap();
    let w = RiskParams::paper_median().as_array();
    let nll = NegLogLik::sequential(&data);
    let mut g = vec![0.0; 5];
    let mut h = nalgebra::DMatrix::zeros(5, 5);
    println!(
        "read log          {:7.2} ms",
        per_call(50, || {
            std::hint::black_box(read_log(&path).unwrap());
        })
    );
    println!(
        "features          {:7.2} ms",
        per_call(20, || {
            std::hint::black_box(build_dataset(&field, &s.samples, false).unwrap());
        })
    );
    println!(
        "nll value         {:7.2} ms",
        per_call(50, || {
            std::hint::black_box(nll.cost(&w));
        })
    );
    println!(
        "nll value+g+H     {:7.2} ms",
        per_call(50, || {
            std::hint::black_box(nll.evaluate(&w, &mut g, &mut h));
        })
    );
    let est = fit(&data, &quick, &mut ()).unwrap();
    println!(
        "fit (no intervals){:7.2} ms  ({} iterations, {} evaluations)",
        per_call(10, || {
            std::hint::black_box(fit(&data, &quick, &mut ()).unwrap());
        }),
        est.iterations,
        est.evaluations
    );
    println!(
        "log -> answer     {:7.2} ms",
        per_call(10, || {
            let rows = read_log(&path).unwrap();
            let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
            let data = build_dataset(&field, &s.samples, false).unwrap();
            std::hint::black_box(fit(&data, &quick, &mut ()).unwrap());
        })
    );
    println!(
        "preview grid (4)  {:7.2} ms",
        per_call(3, || {
            let rows = read_log(&path).unwrap();
            let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
            let o = TrialOptions {
                preview: Search::paper_previews(),
                width: None,
                fit: quick.clone(),
            };
            std::hint::black_box(fit_trial(&field, &s.samples, &o, &mut ()).unwrap());
        })
    );
    // Wall-clock on the global rayon pool (all cores) for comparison.
    let wall = |n: usize, f: &mut dyn FnMut()| {
        let c = cpu();
        let t = std::time::Instant::now();
        for _ in 0..n {
            f();
        }
        let w = t.elapsed().as_secs_f64() / n as f64 * 1e3;
        println!(
            "    (CPU time of all threads {:.2} ms per call)",
            (cpu() - c) / n as f64 * 1e3
        );
        w
    };
    println!("rayon threads: {}", rayon::current_num_threads());
    let par = FitOptions {
        intervals: false,
        ..Default::default()
    };
    println!(
        "log -> answer, all cores, wall {:7.2} ms",
        wall(10, &mut || {
            let rows = read_log(&path).unwrap();
            let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
            let data = build_dataset(&field, &s.samples, true).unwrap();
            std::hint::black_box(fit(&data, &par, &mut ()).unwrap());
        })
    );
    println!(
        "preview grid (4), all cores, wall {:7.2} ms",
        wall(3, &mut || {
            let rows = read_log(&path).unwrap();
            let s = samples_from_rows(&rows, field.grid(), 1, "log").unwrap();
            let o = TrialOptions {
                preview: Search::paper_previews(),
                width: None,
                fit: par.clone(),
            };
            std::hint::black_box(fit_trial(&field, &s.samples, &o, &mut ()).unwrap());
        })
    );
    let full = FitOptions {
        parallel: false,
        ..Default::default()
    };
    let e2 = fit(&data, &full, &mut ()).unwrap();
    println!(
        "fit with intervals{:7.2} ms  ({} evaluations)",
        per_call(2, || {
            std::hint::black_box(fit(&data, &full, &mut ()).unwrap());
        }),
        e2.evaluations
    );
}
