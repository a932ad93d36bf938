//! The SUMO checks on the committed night course (sumo-scenarios/night-course):
//! a very cautious footprint-aware ego passes every tire with no SUMO collision; an ego pinned
//! to the lane centre hits the first tire and both counters record it. Each test runs in its
//! own process (libsumo: one simulation per process).

mod common;

use riskfield_bridge::LibsumoSim;
use riskfield_cosim::statistic::read_statistics;
use riskfield_cosim::{
    run_riskfield, DriverSpec, EgoSetup, ObstacleChoice, RunOutput, RunSpec, SumoSetup,
};
use riskfield_model::{ControlGrid, Course};
use riskfield_scenario::{ExportRequest, SumoConfig};
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn scenario() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sumo-scenarios/night-course")
}

fn drive(params: [f64; 5], term: ObstacleChoice, max_time: f64) -> RunOutput {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SumoConfig::read(scenario()).unwrap().path;
    let course = Arc::new(
        Course::new(
            ExportRequest::from_scenario(&scenario(), 0)
                .unwrap()
                .export()
                .unwrap(),
        )
        .unwrap(),
    );
    let mut sumo = SumoSetup::new(cfg);
    sumo.out_dir = Some(dir.path().to_owned());
    let mut ego = EgoSetup::default();
    (ego.model.obstacle_term, ego.finish.max_time) = (term, max_time);
    let d = [DriverSpec {
        id: "ego".into(),
        params: params.to_vec(),
        seed: 9,
        speed_factor: None,
    }];
    let mut sim = LibsumoSim::new().unwrap();
    let out = run_riskfield(
        &mut sim,
        &RunSpec::new(&sumo, &ego, course).with_grid(ControlGrid::paper_default()),
        &d,
        None,
    )
    .unwrap();
    // SUMO's collision output must agree: no records for a clean run, some for a hit.
    let text = std::fs::read_to_string(dir.path().join("collision.xml")).unwrap();
    assert_eq!(
        text.contains("<collision "),
        out.metrics[0].sumo_collisions > 0,
        "{text}"
    );
    out
}

#[test]
fn very_large_b_with_the_footprint_term_passes_every_tire() {
    common::isolated(
        "very_large_b_with_the_footprint_term_passes_every_tire",
        || {
            let out = drive(
                [0.544, 1e100, 0.0, 1.416, 40.782],
                ObstacleChoice::Footprint,
                400.0,
            );
            let m = &out.metrics[0];
            assert!(m.finished, "{m:?}");
            assert_eq!(m.sumo_collisions, 0, "{m:?}");
            assert_eq!(m.geometric_collisions, 0, "{m:?}");
            assert!(m.min_clearance.iter().all(|&c| c > 0.0), "{m:?}");
            assert_eq!(m.min_clearance.len(), 4);
            assert!(
                m.max_position_error <= 1e-6 && m.max_heading_error <= 1e-9,
                "{m:?}"
            );
            assert_eq!(out.statistics.unwrap().collisions, 0);
        },
    );
}

#[test]
fn lane_centre_pinned_ego_hits_the_first_tire() {
    common::isolated("lane_centre_pinned_ego_hits_the_first_tire", || {
        // Huge A, B = 0: the car stays on the lane centre until it meets the first tire
        // (cut short after it, ~800 m in).
        let out = drive([200.0, 0.0, 1.0, 1.0, 40.0], ObstacleChoice::Paper, 45.0);
        let m = &out.metrics[0];
        assert_eq!(m.obstacle_hits[0], 1, "{m:?}");
        assert!(m.sumo_collisions >= 1, "{m:?}");
        assert_eq!(m.sumo_collisions, m.geometric_collisions, "{m:?}");
        assert!(m.min_clearance[0] < 0.0, "{m:?}");
    });
}

/// Two egos (one pinned to the lane centre, which hits the first tire, and a median driver)
/// for 45 s over the night course's first junctions, with SUMO's FCD (lane, pos, posLat, x, y,
/// angle, speed), collision and statistic output in `out`.
fn dump_run(out: &Path) {
    let cfg = SumoConfig::read(scenario()).unwrap().path;
    let course = Arc::new(
        Course::new(
            ExportRequest::from_scenario(&scenario(), 0)
                .unwrap()
                .export()
                .unwrap(),
        )
        .unwrap(),
    );
    let mut sumo = SumoSetup::new(cfg);
    sumo.out_dir = Some(out.to_owned());
    sumo.fcd = true;
    let mut ego = EgoSetup::default();
    ego.finish.max_time = 45.0;
    let d = [
        DriverSpec {
            id: "pinned".into(),
            params: vec![200.0, 0.0, 1.0, 1.0, 40.0],
            seed: 9,
            speed_factor: None,
        },
        DriverSpec {
            id: "median".into(),
            params: vec![0.544, 16.349, 0.0, 1.416, 40.782],
            seed: 10,
            speed_factor: None,
        },
    ];
    let mut sim = LibsumoSim::new().unwrap();
    let out_m = run_riskfield(
        &mut sim,
        &RunSpec::new(&sumo, &ego, course).with_grid(ControlGrid::paper_default()),
        &d,
        None,
    )
    .unwrap();
    std::fs::write(out.join("metrics.txt"), format!("{:?}", out_m.metrics)).unwrap();
}

/// The egos' 1 s action step (see the bridge's helper) changes nothing SUMO reports on the
/// night course either: the same FCD records, collision records, statistics (emergency stops
/// included) and metrics as with SUMO's default of one action per step. (A much longer action
/// step, e.g. 1000 s, fails here: SUMO then emergency-stops the egos at junctions.)
#[test]
fn ego_action_step_changes_nothing_on_the_night_course() {
    if let Some(to) = std::env::var_os("RF_DUMP_TO") {
        std::fs::create_dir_all(&to).unwrap();
        dump_run(Path::new(&to));
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("default"), d.path().join("ours"));
    common::child(
        "ego_action_step_changes_nothing_on_the_night_course",
        &[
            ("RF_DUMP_TO", a.to_str().unwrap()),
            ("RISKFIELD_EGO_ACTION_STEP", "0"),
        ],
    );
    common::child(
        "ego_action_step_changes_nothing_on_the_night_course",
        &[("RF_DUMP_TO", b.to_str().unwrap())],
    );
    for file in ["fcd.xml", "collision.xml", "statistic.xml"] {
        let (ra, rb) = (
            common::records(&a.join(file)),
            common::records(&b.join(file)),
        );
        assert!(ra.len() > 2, "{file}: {ra:?}");
        assert_eq!(ra, rb, "{file} differs");
    }
    assert!(
        common::records(&b.join("collision.xml"))
            .iter()
            .any(|r| r.starts_with("<collision ")),
        "the pinned ego must hit the tire"
    );
    let fcd = common::records(&b.join("fcd.xml"));
    for lane in ["e01_0", "e02_0", "e03_0"] {
        assert!(
            fcd.iter().any(|r| r.contains(&format!("lane=\"{lane}\""))),
            "the egos must get onto {lane}"
        );
    }
    assert!(
        fcd.iter().any(|r| r.contains("posLat=")),
        "the FCD records must carry the lateral position"
    );
    assert_eq!(
        std::fs::read_to_string(a.join("metrics.txt")).unwrap(),
        std::fs::read_to_string(b.join("metrics.txt")).unwrap()
    );
    let (sa, sb) = (
        read_statistics(&a.join("statistic.xml")).unwrap(),
        read_statistics(&b.join("statistic.xml")).unwrap(),
    );
    assert_eq!(sa, sb);
}
