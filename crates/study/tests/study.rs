//! The study on the night course: the protocol on the model's own trials against the
//! baseline, the characterisation's directions, short logs, and reproducibility.

use std::path::Path;
use std::sync::Arc;

use riskfield_cosim::population::Population;
use riskfield_model::Course;
use riskfield_study::characterize::{sweep, Quantiles, SweepOptions};
use riskfield_study::protocol::{
    evaluate_all, evaluate_trial, without_collisions, Outcome, ProtocolOptions, TrialInput,
};
use riskfield_study::table::{trials_csv, Table2};
use riskfield_study::trials::{draw_drivers, generate_model_trials, Trial, TrialOptions};

fn night_course() -> Arc<Course> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course");
    let file = riskfield_scenario::ExportRequest::from_scenario(&dir, 0)
        .unwrap()
        .export()
        .unwrap();
    Arc::new(Course::new(file).unwrap())
}

fn trials(course: &Arc<Course>, drivers: usize, per: usize, seed: u64) -> Vec<Trial> {
    let d = draw_drivers(&Population::paper(), drivers, seed).unwrap();
    generate_model_trials(course, &d, per, &TrialOptions::default(), seed).unwrap()
}

fn inputs(t: &[Trial]) -> Vec<TrialInput> {
    t.iter()
        .map(|t| TrialInput {
            id: t.entry.id.clone(),
            rows: t.rows.clone(),
            collision: t.entry.collision,
        })
        .collect()
}

#[test]
fn fitted_model_beats_the_baseline_at_one_second_on_model_trials() {
    let course = night_course();
    let t = trials(&course, 4, 2, 3);
    // The model's own drivers pass most tires within d_o / 2 (see the trials module), so the
    // paper's rule would leave about one trial: compare on every trial, collisions kept.
    let opts = ProtocolOptions {
        keep_collisions: true,
        seed: 3,
        ..ProtocolOptions::default()
    };
    let out = evaluate_all(&course, &inputs(&t), &opts).unwrap();
    let table = Table2::new(&out, &opts.horizons, &opts.speed_horizons);
    assert_eq!(table.evaluated, 8, "{:?}", table.skipped);
    let (m1, b1) = (table.model[0].unwrap(), table.baseline[0].unwrap());
    assert!(
        m1.median < b1.median,
        "1 s: model median {} vs baseline {}",
        m1.median,
        b1.median
    );
    assert!(
        m1.mean < b1.mean,
        "1 s: model mean {} vs baseline {}",
        m1.mean,
        b1.mean
    );
    // At 20 s constant turn rate has left the road; the model has not.
    let (m20, b20) = (table.model[4].unwrap(), table.baseline[4].unwrap());
    assert!(
        m20.max < 3.0 && m20.max < b20.median,
        "20 s: model max {} vs baseline median {}",
        m20.max,
        b20.median
    );
    // The paper's table drops exactly the collided trials.
    let paper = Table2::new(
        &without_collisions(&out),
        &opts.horizons,
        &opts.speed_horizons,
    );
    let collided = t.iter().filter(|t| t.entry.collision).count();
    assert_eq!(paper.evaluated, 8 - collided);
    assert_eq!(paper.skipped.len(), collided);
    eprintln!("{}", table.to_markdown());
}

#[test]
fn characterisation_reproduces_the_directions_of_the_claims() {
    let course = night_course();
    let opts = SweepOptions {
        n: 100,
        seed: 1,
        ..SweepOptions::default()
    };
    let ch = sweep(&course, &Quantiles::paper(), &opts).unwrap();
    let claim = |ch: &riskfield_study::characterize::Characterization, w: &str| {
        ch.claims.iter().find(|c| c.weight == w).unwrap().clone()
    };
    let a = claim(&ch, "A");
    assert!(a.holds && a.high < a.median && a.median < a.low, "{a:?}");
    assert!(a.z.unwrap() < -3.0, "A's effect should be clear: {a:?}");
    let (d, e) = (claim(&ch, "D"), claim(&ch, "E"));
    assert!(d.holds && d.high < 0.5 * d.low, "{d:?}");
    assert!(e.holds && e.high < e.low, "{e:?}");
    // B: with the paper's kernel width d_o = 0.3 m the preview state passes the tire within
    // a decision or two and B moves the clearance by millimetres, within the noise (this
    // seed even has it the wrong way round). A finding, not a tolerance: if the model
    // changes so that B acts at 0.3 m, this assertion fails and should be revisited.
    let b = claim(&ch, "B");
    assert!(
        b.z.unwrap().abs() < 3.0,
        "B now has a detectable effect at d_o = 0.3 m: {b:?}"
    );
    // With a 2 m kernel (clearance still to the 0.3 m tire) the claim holds clearly.
    let mut wide = course.to_file();
    wide.obstacle_diameter = 2.0;
    let ch2 = sweep(
        &Arc::new(Course::new(wide).unwrap()),
        &Quantiles::paper(),
        &opts,
    )
    .unwrap();
    let b2 = claim(&ch2, "B");
    assert!(
        b2.holds && b2.z.unwrap() > 5.0 && b2.high > b2.median && b2.median > b2.low,
        "{b2:?}"
    );
    let a2 = claim(&ch2, "A");
    assert!(a2.holds && a2.z.unwrap() < -3.0, "{a2:?}");
    eprintln!("{}\n{}", ch.to_markdown(), ch2.to_markdown());
}

#[test]
fn too_short_logs_are_reported_and_skipped() {
    let course = night_course();
    let t = trials(&course, 1, 1, 5);
    let opts = ProtocolOptions {
        keep_collisions: true,
        n_samples: 10,
        ..ProtocolOptions::default()
    };
    let cut = |secs: f64| TrialInput {
        id: format!("cut{secs}"),
        rows: t[0].rows.iter().filter(|r| r.t <= secs).copied().collect(),
        collision: false,
    };
    for (input, what) in [
        (cut(40.0), "first two obstacle segments"),
        (cut(100.0), "held-out"),
        (cut(0.02), ""),
    ] {
        match evaluate_trial(&course, &input, 0, &opts).unwrap() {
            Outcome::Skipped { reason, .. } => assert!(
                reason.contains(what) && !reason.is_empty(),
                "{}: {reason}",
                input.id
            ),
            Outcome::Evaluated(_) => panic!("{} should be too short", input.id),
        }
    }
}

#[test]
fn same_seed_same_numbers() {
    let course = night_course();
    let a = trials(&course, 1, 2, 9);
    let b = trials(&course, 1, 2, 9);
    assert_eq!(
        a.iter().map(|t| t.rows.clone()).collect::<Vec<_>>(),
        b.iter().map(|t| t.rows.clone()).collect::<Vec<_>>()
    );
    let opts = ProtocolOptions {
        keep_collisions: true,
        n_samples: 20,
        seed: 9,
        ..ProtocolOptions::default()
    };
    let run = || {
        trials_csv(
            &evaluate_all(&course, &inputs(&a), &opts).unwrap(),
            &opts.horizons,
            &opts.speed_horizons,
        )
    };
    assert_eq!(run(), run());
}
