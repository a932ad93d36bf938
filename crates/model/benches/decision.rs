//! One decision: the features of all 441 controls and the distribution over them, on the
//! night course exported from SUMO, and on synthetic 4.8 km and 48 km courses of the same
//! make (the cost must not grow with the course length).
//!
//! Run: `cargo bench -p riskfield-model --bench decision`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use riskfield_model::{
    Body, ControlGrid, Course, CourseFile, Model, ObstacleTerm, PathRisk, RiskField, RiskParams,
    Scene, State, Weights, Workspace,
};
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
    Course::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/night-course.json"
    ))
    .unwrap()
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
            let long = Model::new(
                course.clone(),
                ControlGrid::paper_default(),
                RiskParams::paper_median(),
                3.0,
                ObstacleTerm::Paper,
            )
            .unwrap();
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

/// Ten road users around a car at station `s` of `course`: five ahead in its lane (15 to
/// 95 m, 8 to 20 m/s) and five in the lane to the left (3 m over, 40 m behind to 60 m ahead,
/// 25 m/s), a truck among them.
fn traffic_around(course: &Course, s: f64) -> Scene {
    let mut scene = Scene::new();
    let at = |ds: f64, n: f64| {
        let ([x, y], psi) = course.point_at(s + ds);
        (x - n * psi.sin(), y + n * psi.cos(), psi)
    };
    for k in 0..5 {
        let (x, y, psi) = at(15.0 + 20.0 * k as f64, 0.0);
        let (len, wid) = if k == 2 { (12.0, 2.5) } else { (4.5, 1.8) };
        scene
            .push_user(Body::new(x, y, psi, 8.0 + 3.0 * k as f64, len, wid))
            .unwrap();
    }
    for k in 0..5 {
        let (x, y, psi) = at(-40.0 + 25.0 * k as f64, 3.0);
        scene
            .push_user(Body::new(x, y, psi, 25.0, 4.5, 1.8))
            .unwrap();
    }
    scene
}

/// One decision under `path` on the night course (its 4 tires) among 10 road users, beside
/// the paper's decision at the same states; and the same near a tire.
fn bench_path(c: &mut Criterion) {
    let course = Arc::new(night_course());
    let field = RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        1.2,
        PathRisk::default(),
    )
    .unwrap();
    let model = Model::from_field(
        field,
        Weights::new(vec![0.544, 50.0, 0.05, 1.416, 40.782, 5.0]).unwrap(),
    )
    .unwrap();
    let paper = Model::new(
        course.clone(),
        ControlGrid::paper_default(),
        RiskParams::paper_median(),
        1.2,
        ObstacleTerm::Paper,
    )
    .unwrap();
    let stations = course.obstacle_stations();
    let mk = |s: f64| {
        let ([x, y], psi) = course.point_at(s);
        (
            State::new(x + 0.3, y - 0.2, 19.5, psi + 0.01),
            traffic_around(&course, s),
        )
    };
    let along: Vec<(State, Scene)> = (0..64)
        .map(|i| mk(course.length() * (i as f64 + 0.5) / 64.0))
        .collect();
    let near_tires: Vec<(State, Scene)> = stations
        .iter()
        .flat_map(|&t| (0..8).map(move |k| t - 30.0 + 3.0 * k as f64))
        .map(mk)
        .collect();
    // The same states with a lane change under way: the centre-line term aims 2 m right of
    // the lane's centre (`Scene::set_lane_offset`).
    let changing: Vec<(State, Scene)> = along
        .iter()
        .map(|(s, scene)| {
            let mut scene = scene.clone();
            scene.set_lane_offset(-2.0).unwrap();
            (*s, scene)
        })
        .collect();
    let mut ws = Workspace::default();
    for (name, set) in [
        ("10_road_users", &along),
        ("10_road_users_changing_lane", &changing),
        ("10_road_users_near_a_tire", &near_tires),
    ] {
        let mut i = 0;
        c.bench_function(&format!("decision_path_{name}"), |b| {
            b.iter(|| {
                i = (i + 1) % set.len();
                let (s, scene) = &set[i];
                black_box(model.decide_in(black_box(s), scene, &mut ws).probs()[220])
            })
        });
    }
    let mut i = 0;
    c.bench_function("decision_path_no_road_users", |b| {
        b.iter(|| {
            i = (i + 1) % along.len();
            black_box(model.decide(black_box(&along[i].0), &mut ws).probs()[220])
        })
    });
    let mut i = 0;
    c.bench_function("decision_paper_same_states", |b| {
        b.iter(|| {
            i = (i + 1) % along.len();
            black_box(paper.decide(black_box(&along[i].0), &mut ws).probs()[220])
        })
    });
}

criterion_group!(benches, bench, bench_path);
criterion_main!(benches);
