//! Fitting `path` drivers among recorded road users: recovery of A..F from a driver
//! simulated behind a constant-speed leader, and the time-gap profile.
//!
//! Statistical tests: they run in release builds (`cargo test -p riskfield-fit --release`)
//! and are ignored in debug builds.

mod common;

use std::sync::Arc;

use riskfield_fit::driving::{build_dataset_among, samples_from_rows, RoadUsers, Sample};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial_among, TrialOptions};
use riskfield_fit::{fit, FitOptions, Reason};
use riskfield_model::{
    simulate_among, ControlGrid, Course, Model, PathRisk, RiskField, State, Traffic, Weights,
};

/// The truth: A..F (B has nothing to weigh here: the course has no obstacles).
const TRUTH: [f64; 6] = [0.544, 50.0, 0.05, 1.416, 40.782, 5.0];
const PREVIEW: f64 = 1.2;
const TAU: f64 = 1.0;

/// A 3 km gently curving course without obstacles.
fn course() -> Arc<Course> {
    common::course(false)
}

use common::leader;

fn field(course: &Arc<Course>, tau: f64) -> RiskField {
    RiskField::path(
        course.clone(),
        ControlGrid::path_default(),
        PREVIEW,
        PathRisk {
            time_gap: tau,
            ..PathRisk::default()
        },
    )
    .unwrap()
}

/// A path driver starting at 20 m/s `ahead` m behind a leader at 10 m/s (+- `swing`):
/// `steps + 1` samples.
fn follow(seed: u64, ahead: f64, swing: f64, steps: usize) -> (Arc<Course>, Traffic, Vec<Sample>) {
    let c = course();
    let traffic = leader(&c, ahead, 10.0, swing, steps as f64 * 0.1 + 1.0);
    let m = Model::from_field(field(&c, TAU), Weights::new(TRUTH.to_vec()).unwrap()).unwrap();
    let ([x, y], psi) = c.point_at(0.0);
    let rows = simulate_among(
        &m,
        State::new(x, y, 20.0, psi),
        0.1,
        steps,
        seed,
        Some(&traffic),
    );
    let s = samples_from_rows(&rows, m.field().grid(), 1, "sim")
        .unwrap()
        .samples;
    (c, traffic, s)
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn recovers_the_road_user_weight_behind_a_leader() {
    let (c, traffic, s) = follow(11, 80.0, 0.0, 1199);
    assert_eq!(s.len(), 1200, "every row has its recorded control");
    let users = Some(RoadUsers {
        traffic: &traffic,
        skip: None,
    });
    let opts = TrialOptions {
        preview: Search::Fixed(PREVIEW),
        width: None,
        fit: FitOptions::default(),
    };
    let t = fit_trial_among(&field(&c, TAU), &s, users, None, &opts, &mut ()).unwrap();
    let names: Vec<&str> = t.estimate.weights.iter().map(|w| w.name.as_str()).collect();
    assert_eq!(names, ["A", "B", "C", "D", "E", "F"]);
    assert_eq!(t.time_gap.as_ref().map(|g| g.value), Some(TAU));
    for w in &t.estimate.weights {
        eprintln!(
            "{} = {:?} +- {:?} (truth {})",
            w.name,
            w.value,
            w.std_err,
            TRUTH[names.iter().position(|n| *n == w.name).unwrap()]
        );
    }
    let b = &t.estimate.weights[1];
    assert_eq!(
        b.unidentified.as_ref().map(|u| u.reason.clone()),
        Some(Reason::Constant),
        "no obstacles: B is not identified"
    );
    for k in [0, 3, 4, 5] {
        let w = &t.estimate.weights[k];
        assert!(
            w.unidentified.is_none(),
            "{} flagged: {:?}",
            w.name,
            w.unidentified
        );
        let (v, se) = (w.value.unwrap(), w.std_err.expect("interior estimate"));
        assert!(
            (v - TRUTH[k]).abs() <= 3.0 * se,
            "{} = {v} +- {se}, truth {}",
            w.name,
            TRUTH[k]
        );
        if k == 5 {
            // F is identified, and well: its estimate is many standard errors from 0.
            assert!(v > 5.0 * se, "F = {v} +- {se} is not clearly positive");
        }
    }

    // Without the road users the same samples say nothing about F (its feature is 0).
    let blind = fit(
        &build_dataset_among(&field(&c, TAU), &s, None, true).unwrap(),
        &FitOptions {
            intervals: false,
            ..FitOptions::default()
        },
        &mut (),
    )
    .unwrap();
    assert_eq!(
        blind.weights[5]
            .unidentified
            .as_ref()
            .map(|u| u.reason.clone()),
        Some(Reason::Constant)
    );
    assert!(
        blind.loglik < t.estimate.loglik - 10.0,
        "road users explain the braking: {} vs {}",
        blind.loglik,
        t.estimate.loglik
    );
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical test: run with --release")]
fn time_gap_profile_peaks_near_the_truth() {
    let (c, traffic, s) = follow(12, 60.0, 4.0, 1199);
    let users = Some(RoadUsers {
        traffic: &traffic,
        skip: None,
    });
    let quick = FitOptions {
        intervals: false,
        ..FitOptions::default()
    };
    let opts = TrialOptions {
        preview: Search::Fixed(PREVIEW),
        width: None,
        fit: quick,
    };
    let grid = Search::Grid(vec![0.4, 0.7, 1.0, 1.4, 2.0]);
    let t = fit_trial_among(&field(&c, 2.0), &s, users, Some(&grid), &opts, &mut ()).unwrap();
    let g = t.time_gap.expect("a path fit reports its time gap");
    eprintln!("time-gap profile {:?}", g.profile.points);
    assert_eq!(g.profile.points.len(), 5);
    assert!(!g.profile.on_edge);
    // The profile's peak is a neighbour of the truth on this grid, and the truth lies inside
    // the 95 % likelihood-ratio interval of tau (within 1.92 of the best); the grid's ends
    // lie outside it.
    assert!(
        [0.7, TAU, 1.4].contains(&g.value),
        "profile {:?}",
        g.profile.points
    );
    let best = g
        .profile
        .points
        .iter()
        .find(|p| p.value == g.value)
        .unwrap()
        .loglik;
    let at_truth = g
        .profile
        .points
        .iter()
        .find(|p| p.value == TAU)
        .unwrap()
        .loglik;
    assert!(
        best - at_truth < 1.92,
        "the truth is rejected: {:?}",
        g.profile.points
    );
    for end in [g.profile.points[0], g.profile.points[4]] {
        assert!(
            best - end.loglik > 1.92,
            "tau = {} is not rejected: {} vs {best}",
            end.value,
            end.loglik
        );
    }
    // The final estimate is the fit at the chosen time gap.
    assert_eq!(t.estimate.loglik, best);
    assert!(t.estimate.weights[5].value.unwrap() > 0.0);

    // A continuous search lands near the truth too.
    let cont = Search::continuous(0.3, 3.0, 0.02);
    let t = fit_trial_among(&field(&c, 2.0), &s, users, Some(&cont), &opts, &mut ()).unwrap();
    let g = t.time_gap.unwrap();
    eprintln!(
        "continuous: tau = {} after {} fits",
        g.value,
        g.profile.points.len()
    );
    assert!(
        (g.value - TAU).abs() < 0.3 && !g.profile.on_edge,
        "tau = {}",
        g.value
    );
}
