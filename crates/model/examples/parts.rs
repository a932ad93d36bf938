//! Temporary: A/B of the parts of one decision (for callgrind).
use riskfield_model::{ControlGrid, Course, Model, ObstacleTerm, RiskParams, State, Workspace};
use std::sync::Arc;

fn main() {
    let mode = std::env::args().nth(1).unwrap_or_default();
    let course = Arc::new(Course::load(concat!(env!("CARGO_MANIFEST_DIR"), "/benches/night-course.json")).unwrap());
    let model = Model::new(course.clone(), ControlGrid::paper_default(), RiskParams::paper_median(), 1.2, ObstacleTerm::Paper).unwrap();
    let states: Vec<State> = (0..64).map(|i| {
        let s = course.length() * (i as f64 + 0.5) / 64.0;
        let ([x, y], psi) = course.point_at(s);
        State::new(x + 0.3, y - 0.2, 19.5, psi + 0.01)
    }).collect();
    let mut ws = Workspace::default();
    // The real fans: preview points of each state.
    let mut fans = Vec::new();
    for s0 in &states {
        model.decide(s0, &mut ws);
        let _ = &ws;
        let rf = model.field();
        let grid = rf.grid();
        for j in 0..21 {
            let (mut xs, mut ys) = (vec![], vec![]);
            for i in 0..21 {
                let p = riskfield_model::dynamics::propagate(s0, grid.controls()[i * 21 + j], 1.2);
                xs.push(p.x); ys.push(p.y);
            }
            fans.push((xs, ys));
        }
    }
    let n = 500;
    let mut acc = 0.0;
    let mut d2 = vec![0.0; 21];
    let t = std::time::Instant::now();
    for _ in 0..n {
        match mode.as_str() {
            "new" => for (xs, ys) in &fans { course.distance2_batch(xs, ys, &mut d2); acc += d2[3]; },

            _ => for s in &states { acc += model.decide(s, &mut ws).probs()[220]; },
        }
    }
    println!("{mode}: {:.2} us per 441 points/decision ({acc})", t.elapsed().as_secs_f64() / (n * 64) as f64 * 1e6);
}
