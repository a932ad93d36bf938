//! Exploration: simulate a driver, fit it back, print the result.
use std::sync::Arc;
use std::time::Instant;

use riskfield_fit::driving::{samples_from_rows, build_dataset};
use riskfield_fit::{fit, FitOptions};
use riskfield_model::{simulate, ControlGrid, Course, CourseFile, Model, ObstacleTerm, RiskParams, State};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let params: RiskParams = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(RiskParams::paper_median());
    let steps: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1200);
    let seed: u64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(1);
    let pts: Vec<[f64; 2]> = (0..=600).map(|i| { let x = i as f64 * 5.0; [x, 30.0 * (x / 300.0).sin()] }).collect();
    let obst: Vec<[f64; 2]> = [400.0, 900.0, 1400.0, 1900.0].iter().map(|&x: &f64| [x, 30.0 * (x / 300.0).sin()]).collect();
    let course = Arc::new(Course::new(CourseFile::new(pts, obst)).unwrap());
    let model = Model::new(course.clone(), ControlGrid::paper_default(), params, 1.2, ObstacleTerm::Paper).unwrap();
    let t0 = Instant::now();
    let rows = simulate(&model, State::new(0.0, 0.0, 20.0, 0.1), 0.1, steps - 1, seed);
    eprintln!("simulate {:?}", t0.elapsed());
    let s = samples_from_rows(&rows, model.field().grid(), 1, "sim").unwrap();
    let t0 = Instant::now();
    let data = build_dataset(model.field(), &s.samples, true).unwrap();
    eprintln!("features {:?}", t0.elapsed());
    {
        use riskfield_fit::{SecondOrder, Cost};
        let w = params.as_array();
        let mut g = vec![0.0; 5];
        let mut h = nalgebra::DMatrix::zeros(5, 5);
        for (name, nll) in [("seq", riskfield_fit::NegLogLik::sequential(&data)), ("par", riskfield_fit::NegLogLik::new(&data))] {
            let t0 = Instant::now();
            for _ in 0..20 { std::hint::black_box(nll.evaluate(&w, &mut g, &mut h)); }
            let full = t0.elapsed() / 20;
            let t0 = Instant::now();
            for _ in 0..20 { std::hint::black_box(nll.cost(&w)); }
            eprintln!("{name}: full eval {:?}, value only {:?}", full, t0.elapsed() / 20);
        }
        let t0 = Instant::now();
        let _ = build_dataset(model.field(), &s.samples, false).unwrap();
        eprintln!("features sequential {:?}", t0.elapsed());
    }
    let stats = data.feature_stats();
    for (n, st) in data.names().iter().zip(&stats) { eprintln!("{n}: {st:?}"); }
    let t0 = Instant::now();
    let est = fit(&data, &FitOptions { intervals: false, ..Default::default() }, &mut |s: &riskfield_fit::IterState<'_>| eprintln!("  it {} f {:.6} kkt {:.3e} step {} x {:?}", s.iter, s.f, s.kkt_residual, s.step, s.x)).unwrap();
    eprintln!("fit (no CI) {:?}", t0.elapsed());
    let t0 = Instant::now();
    let est2 = fit(&data, &FitOptions::default(), &mut ()).unwrap();
    eprintln!("fit (CI) {:?} evals {}", t0.elapsed(), est2.evaluations);
    let truth = params.as_array();
    let ll_true = -riskfield_fit::Cost::cost(&riskfield_fit::NegLogLik::new(&data), &truth);
    println!("loglik {} truth {} status {:?} iters {} kkt {:e}", est.loglik, ll_true, est.status, est.iterations, est.kkt_residual);
    for (w, t) in est2.weights.iter().zip(truth) {
        println!("{} truth {t} est {:?} used {} se {:?} ci {:?} {:?}", w.name, w.value, w.value_used, w.std_err, w.interval, w.unidentified.as_ref().map(|u| &u.message));
    }
}
