//! What the fit's statistical tests share: a synthetic course and a recorded leader.

#![allow(dead_code)] // each test file uses its own part

use std::sync::Arc;

use riskfield_model::{Body, Course, CourseFile, Track, Traffic};

/// A 3 km gently curving course (`y = 30 sin(x / 300)`), with tires at x = 400, 900, 1400 and
/// 1900 m if `tires`.
pub fn course(tires: bool) -> Arc<Course> {
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<[f64; 2]> = (0..=600)
        .map(|i| i as f64 * 5.0)
        .map(|x| [x, f(x)])
        .collect();
    let obst: Vec<[f64; 2]> = if tires {
        [400.0, 900.0, 1400.0, 1900.0]
            .iter()
            .map(|&x| [x, f(x)])
            .collect()
    } else {
        Vec::new()
    };
    Arc::new(Course::new(CourseFile::new(pts, obst)).unwrap())
}

/// A leader on the centre line starting `ahead` m down the course at `v` m/s, its speed
/// swinging by `swing` m/s with a 30 s period, recorded every 0.25 s for `secs` s.
pub fn leader(course: &Course, ahead: f64, v: f64, swing: f64, secs: f64) -> Traffic {
    let n = (secs / 0.25).ceil() as usize;
    let t: Vec<f64> = (0..=n).map(|i| i as f64 * 0.25).collect();
    let w = 2.0 * std::f64::consts::PI / 30.0;
    let bodies = t
        .iter()
        .map(|&t| {
            // Station ahead + v t + swing (1 - cos w t) / w: speed v + swing sin w t.
            let ([x, y], psi) = course.point_at(ahead + v * t + swing * (1.0 - (w * t).cos()) / w);
            Body::new(x, y, psi, v + swing * (w * t).sin(), 4.5, 1.8)
        })
        .collect();
    Traffic::from_tracks(vec![Track {
        id: "lead".into(),
        t,
        bodies,
    }])
    .unwrap()
}
