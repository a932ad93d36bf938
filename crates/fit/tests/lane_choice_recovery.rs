//! The lane-choice weights are fitted by the same convex maximum likelihood as the risk
//! field's: each decision is a sample whose "controls" are the offered lanes (keep, left,
//! right, as [`Road::options`] offers them) and whose observed choice is the lane taken.
//! Lane decisions drawn with known weights in random multi-lane scenes are fitted back, and
//! every weight's 95 % profile interval covers its true value.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use riskfield_fit::{fit, Dataset, FitOptions};
use riskfield_model::{
    Body, Course, CourseFile, LaneChoice, Road, Scene, State, LANE_FEATURES, LANE_FEATURE_NAMES,
};
use std::sync::Arc;

fn road() -> Road {
    Road::new(
        (0..3)
            .map(|k| {
                Arc::new(
                    Course::new(CourseFile::new(
                        vec![[0.0, 3.2 * k as f64], [2000.0, 3.2 * k as f64]],
                        vec![],
                    ))
                    .unwrap(),
                )
            })
            .collect(),
    )
    .unwrap()
}

/// `n` lane decisions of a driver with `choice`, each in a fresh random scene: the dataset
/// (samples with at least two options) and how many changes were chosen.
fn decisions(choice: &LaneChoice, n: usize, seed: u64) -> (Dataset, usize) {
    let r = road();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::new(LANE_FEATURE_NAMES);
    let (mut options, mut changes) = (Vec::new(), 0);
    while data.len() < n {
        let lane = rng.gen_range(0..3);
        let v = rng.gen_range(5.0..30.0);
        let me = State::new(1000.0, 3.2 * lane as f64 + rng.gen_range(-0.4..0.4), v, 0.0);
        let mut scene = Scene::new();
        for _ in 0..rng.gen_range(0..7) {
            let (k, ds) = (rng.gen_range(0..3), rng.gen_range(-150.0..150.0));
            let body = if rng.gen_bool(0.1) {
                Body::new(1000.0 + ds, 3.2 * k as f64, 0.0, 0.0, 0.3, 0.3)
            } else {
                Body::new(
                    1000.0 + ds,
                    3.2 * k as f64,
                    0.0,
                    rng.gen_range(0.0..33.0),
                    4.5,
                    1.8,
                )
            };
            scene.push_user(body).unwrap();
        }
        let v_des = rng.gen_range(15.0..33.0);
        let car = riskfield_model::LaneCar {
            state: me,
            length: 4.5,
            target: lane,
            v_des,
        };
        r.options(choice, &car, &scene, &mut options);
        if options.len() < 2 {
            continue;
        }
        let chosen = Road::choose(choice, &options, rng.gen::<f64>());
        let observed = options.iter().position(|o| o.lane == chosen).unwrap();
        changes += usize::from(observed != 0);
        let rows: Vec<f64> = options.iter().flat_map(|o| o.features).collect();
        data.push(&rows, observed).unwrap();
    }
    (data, changes)
}

#[test]
fn known_lane_choice_weights_are_recovered_within_their_intervals() {
    let truth = LaneChoice::default();
    let (data, changes) = decisions(&truth, 4000, 21);
    assert!(
        changes > 200 && changes < 3800,
        "the scenes make both keeping and changing likely: {changes} changes"
    );
    let est = fit(&data, &FitOptions::default(), &mut ()).unwrap();
    assert_eq!(est.weights.len(), LANE_FEATURES);
    for (w, t) in est.weights.iter().zip(truth.weights) {
        let value = w
            .value
            .unwrap_or_else(|| panic!("{} not identified: {:?}", w.name, w.unidentified));
        let iv = w
            .interval
            .as_ref()
            .unwrap_or_else(|| panic!("{} has no interval", w.name));
        let hi = iv.upper.unwrap_or(f64::INFINITY);
        assert!(
            iv.lower <= t && t <= hi,
            "{}: true {t} outside [{}, {hi}] (estimate {value})",
            w.name,
            iv.lower
        );
        // And the data pin it: the interval is narrower than the weight itself.
        assert!(
            hi - iv.lower < t.max(1.0),
            "{}: [{}, {hi}] is wide",
            w.name,
            iv.lower
        );
    }
}
