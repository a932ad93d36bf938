//! The SUMO checks on the committed night course (sumo-scenarios/night-course):
//! a very cautious footprint-aware ego passes every tire with no SUMO collision; an ego pinned
//! to the lane centre hits the first tire and both counters record it. Each test runs in its
//! own process (libsumo: one simulation per process).

mod common;

use riskfield_bridge::LibsumoSim;
use riskfield_cosim::{run_riskfield, DriverSpec, EgoSetup, ObstacleChoice, RunOutput, SumoSetup};
use riskfield_model::{ControlGrid, Course};
use riskfield_scenario::{ExportRequest, SumoConfig};
use std::path::PathBuf;
use std::sync::Arc;

fn scenario() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sumo-scenarios/night-course")
}

fn drive(params: [f64; 5], term: ObstacleChoice, max_time: f64) -> RunOutput {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SumoConfig::read(scenario()).unwrap().path;
    let course = Arc::new(Course::new(ExportRequest::from_scenario(&scenario(), 0).unwrap().export().unwrap()).unwrap());
    let mut sumo = SumoSetup::new(cfg);
    sumo.out_dir = Some(dir.path().to_owned());
    let ego = EgoSetup { obstacle_term: term, max_time, ..EgoSetup::default() };
    let d = [DriverSpec { id: "ego".into(), params, seed: 9 }];
    let mut sim = LibsumoSim::new().unwrap();
    let out = run_riskfield(&mut sim, &sumo, &ego, course, &ControlGrid::paper_default(), &d, None).unwrap();
    // SUMO's collision output must agree: no records for a clean run, some for a hit.
    let text = std::fs::read_to_string(dir.path().join("collision.xml")).unwrap();
    assert_eq!(text.contains("<collision "), out.metrics[0].sumo_collisions > 0, "{text}");
    out
}

#[test]
fn very_large_b_with_the_footprint_term_passes_every_tire() {
    common::isolated("very_large_b_with_the_footprint_term_passes_every_tire", || {
        let out = drive([0.544, 1e100, 0.0, 1.416, 40.782], ObstacleChoice::Footprint, 400.0);
        let m = &out.metrics[0];
        assert!(m.finished, "{m:?}");
        assert_eq!(m.sumo_collisions, 0, "{m:?}");
        assert_eq!(m.geometric_collisions, 0, "{m:?}");
        assert!(m.min_clearance.iter().all(|&c| c > 0.0), "{m:?}");
        assert_eq!(m.min_clearance.len(), 4);
        assert!(m.max_position_error <= 1e-6 && m.max_heading_error <= 1e-9, "{m:?}");
        assert_eq!(out.statistics.unwrap().collisions, 0);
    });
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
