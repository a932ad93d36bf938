//! `import`: the shipped CommonRoad scenes as SUMO networks, built by Debian's netconvert and
//! checked against the CommonRoad files: one SUMO lane per lanelet, of the lanelet's width and
//! length, and exactly the lanelets' successor links as connections.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use riskfield_scenario::commonroad::{self, polyline_length};
use riskfield_scenario::import::write_scenario;
use riskfield_scenario::net::EdgeFunction;
use riskfield_scenario::{Network, RouteSet};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

fn check(name: &str, edges: usize) {
    let scn = commonroad::read(&data(name)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = write_scenario(&scn, dir.path(), "scene", 29.0576).unwrap();
    let out = Command::new("netconvert")
        .arg("-c")
        .arg(&s.files.netconvert_config)
        .current_dir(dir.path())
        .env("SUMO_HOME", "/usr/share/sumo")
        .output()
        .expect("netconvert (apt-get install sumo) must be installed");
    assert!(
        out.status.success(),
        "{name}: netconvert: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let net = Network::read(&s.files.net).unwrap();
    let normal: Vec<_> = net
        .edges()
        .iter()
        .filter(|e| e.function == EdgeFunction::Normal)
        .collect();
    assert_eq!(normal.len(), edges, "{name}: edges");
    let lanes: usize = normal.iter().map(|e| e.lanes.len()).sum();
    assert_eq!(
        lanes,
        scn.lanelets.len(),
        "{name}: one SUMO lane per lanelet"
    );
    for l in &scn.lanelets {
        let id = s.plan.lane_id(l.id).unwrap();
        let lane = net
            .lane(&id)
            .unwrap_or_else(|| panic!("{name}: lanelet {} has no lane {id}", l.id));
        let (want, got) = (polyline_length(&l.center), lane.shape.length());
        assert!(
            (want - got).abs() < 0.05,
            "{name}: lanelet {} is {want:.3} m long, lane {id} {got:.3} m",
            l.id
        );
        assert!(
            (lane.width - l.width).abs() < 0.006,
            "{name}: lanelet {} width {} vs lane {} (SUMO writes centimetres)",
            l.id,
            l.width,
            lane.width
        );
    }
    // Connections between normal lanes, both ways.
    let lanelet_links: BTreeSet<(String, String)> = scn
        .lanelets
        .iter()
        .flat_map(|l| {
            l.successors
                .iter()
                .filter(|t| scn.lanelet(**t).is_some())
                .map(|t| (s.plan.lane_id(l.id).unwrap(), s.plan.lane_id(*t).unwrap()))
        })
        .collect();
    let sumo_links: BTreeSet<(String, String)> = net
        .connections()
        .iter()
        .filter(|c| !c.from.starts_with(':') && !c.to.starts_with(':'))
        .map(|c| {
            (
                format!("{}_{}", c.from, c.from_lane),
                format!("{}_{}", c.to, c.to_lane),
            )
        })
        .collect();
    assert!(
        !lanelet_links.is_empty(),
        "{name}: the test compares something"
    );
    assert_eq!(
        sumo_links, lanelet_links,
        "{name}: SUMO's connections are the lanelets' successor links"
    );
    // Every recorded vehicle has a route SUMO accepts (the routes file reads back).
    let routes = RouteSet::read(&[&s.files.routes]).unwrap();
    assert!(routes.route("ego").is_some(), "{name}: route ego");
    assert_eq!(s.vehicles + s.skipped.len(), scn.vehicles().count());
    let sumo = Command::new("sumo")
        .arg("-c")
        .arg(&s.files.sumocfg)
        .args(["--end", "5", "--no-step-log", "true"])
        .env("SUMO_HOME", "/usr/share/sumo")
        .output()
        .expect("sumo must be installed");
    let err = String::from_utf8_lossy(&sumo.stderr);
    assert!(
        sumo.status.success() && !err.contains("Error"),
        "{name}: sumo on the imported scenario: {err}"
    );
}

#[test]
fn us101_3_imports_with_every_lanelet_a_lane() {
    // 12 lanelets: a 6-lane section, its 5-lane continuation and lanelet 22 (no neighbours).
    check("USA_US101-3_3_T-1.xml", 3);
}

#[test]
fn us101_4_imports_with_every_lanelet_a_lane() {
    check("USA_US101-4_1_T-1.xml", 3);
}

#[test]
fn lankershim_imports_with_every_lanelet_a_lane() {
    // An urban scene: 91 lanelets through intersections, 34 edges.
    check("USA_Lanker-1_1_T-1.xml", 34);
}
