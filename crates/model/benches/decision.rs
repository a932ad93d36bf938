//! One decision: the features of all 441 controls and the distribution over them, on the
//! night course exported from SUMO, and on synthetic 4.8 km and 48 km courses of the same
//! make (the cost must not grow with the course length).
//!
//! Run: `cargo bench -p riskfield-model --bench decision`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use riskfield_model::{ControlGrid, Course, CourseFile, Model, ObstacleTerm, RiskParams, State, Workspace};
use std::sync::Arc;

/// A winding course of `km` kilometres: straights and 200 m-radius curves, points every 2 m
/// in curves, obstacles every 1.2 km.
fn course(km: f64) -> Course {
    let mut pts = vec![[0.0, 0.0]];
    let (mut x, mut y, mut h) = (0.0f64, 0.0f64, 0.0f64);
    let mut len = 0.0;
    let mut k = 0;
    while len < km * 1000.0 {
        // 300 m straight as one segment, then a 90-degree curve of radius 200 m.
        x += 300.0 * h.cos();
        y += 300.0 * h.sin();
        pts.push([x, y]);
        len += 300.0;
        let turn = if k % 2 == 0 { 1.0 } else { -1.0 };
        let n = 157;
        for _ in 0..n {
            h += turn * std::f64::consts::FRAC_PI_2 / n as f64;
            x += 2.0 * h.cos();
            y += 2.0 * h.sin();
            pts.push([x, y]);
            len += 2.0;
        }
        k += 1;
    }
    let c0 = Course::new(CourseFile::new(pts.clone(), vec![])).unwrap();
    let obstacles: Vec<[f64; 2]> = (1..)
        .map(|i| i as f64 * 1200.0)
        .take_while(|s| *s < c0.length())
        .map(|s| c0.point_at(s).0)
        .collect();
    Course::new(CourseFile::new(pts, obstacles)).unwrap()
}

/// The night course as exported from the SUMO scenario (`riskfield course export`).
fn night_course() -> Course {
    Course::load(concat!(env!("CARGO_MANIFEST_DIR"), "/benches/night-course.json")).unwrap()
}

fn bench(c: &mut Criterion) {
    for (name, course) in [
        ("night_course", night_course()),
        ("synthetic_4.8km", course(4.8)),
        ("synthetic_48km", course(48.0)),
    ] {
        let course = Arc::new(course);
        let model = Model::new(
            course.clone(),
            ControlGrid::paper_default(),
            RiskParams::paper_median(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        // States along the course: in curves, on straights, near obstacles.
        let states: Vec<State> = (0..64)
            .map(|i| {
                let s = course.length() * (i as f64 + 0.5) / 64.0;
                let ([x, y], psi) = course.point_at(s);
                State::new(x + 0.3, y - 0.2, 19.5, psi + 0.01)
            })
            .collect();
        let mut ws = Workspace::default();
        let mut i = 0;
        c.bench_function(&format!("decision_441_controls_{name}"), |b| {
            b.iter(|| {
                i = (i + 1) % states.len();
                let p = model.decide(black_box(&states[i]), &mut ws);
                black_box(p.probs()[220])
            })
        });
        if name == "night_course" {
            // A 3 s preview (the end of the fit's default preview search): the previews of
            // the sharpest turns lie up to 45 m off the road, where the coarse grid answers.
            let long = Model::new(course.clone(), ControlGrid::paper_default(), RiskParams::paper_median(), 3.0, ObstacleTerm::Paper).unwrap();
            c.bench_function("decision_441_controls_night_course_preview_3s", |b| {
                b.iter(|| {
                    i = (i + 1) % states.len();
                    let p = long.decide(black_box(&states[i]), &mut ws);
                    black_box(p.probs()[220])
                })
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
