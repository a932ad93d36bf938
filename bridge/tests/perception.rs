//! The two perception modes against real SUMO: the bulk read of every vehicle (searched by
//! the grid in Rust) and SUMO's context subscriptions around the watched vehicles give every
//! watched vehicle the same road users, in the same order, at every step. Each mode runs in
//! its own child process (libsumo: one simulation per process).

mod common;

use riskfield_bridge::LibsumoSim;
use riskfield_cosim::convert::{
    angle_to_heading, centre_to_front, front_to_centre, heading_to_angle,
};
use riskfield_cosim::perception::{Perception, Visibility};
use riskfield_cosim::{Placement, SumoSetup, TrafficSim, VehicleSpec};
use riskfield_model::{Course, Scene};
use riskfield_scenario::{ExportRequest, SumoConfig};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const RADIUS: f64 = 200.0;

fn scenario() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sumo-scenarios/night-course-traffic")
}

/// Where the parked, externally placed vehicle `off` stands: 15 m left of the right lane's
/// centre, 150 m along the route (off the paved road), heading along it.
fn off_road_pose() -> (f64, f64, f64) {
    let course = Course::new(
        ExportRequest::from_scenario(&scenario(), 0)
            .unwrap()
            .export()
            .unwrap(),
    )
    .unwrap();
    let ([x, y], psi) = course.point_at(150.0);
    (x - 15.0 * psi.sin(), y + 15.0 * psi.cos(), psi)
}

/// 90 s of night-course-traffic with twice its traffic: three SUMO-driven cars and one
/// vehicle placed off the road are watched; every step, the bodies each of them perceives
/// within 200 m (all others, watched ones included) go to `out`, one line per watched
/// vehicle and step.
fn dump_scenes(context: bool, out: &Path) {
    let cfg = SumoConfig::read(scenario()).unwrap().path;
    let dir = tempfile::tempdir().unwrap();
    let mut sumo = SumoSetup::new(cfg);
    sumo.out_dir = Some(dir.path().to_owned());
    sumo.scale = Some(2.0);
    let mut sim = LibsumoSim::new().unwrap();
    sim.start(&sumo.args().unwrap()).unwrap();
    let ids: Vec<String> = ["w0", "w1", "w2", "off"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for (i, id) in ids.iter().enumerate() {
        let external = id == "off";
        let spec = VehicleSpec {
            id: id.clone(),
            route: "ego".into(),
            vtype: if external { "ego".into() } else { "car".into() },
            depart: if external { 1.0 } else { 5.0 + 15.0 * i as f64 },
            depart_pos: 5.0,
            depart_speed: if external { 0.0 } else { 20.0 },
            depart_lane: (i % 2) as u32,
            external,
        };
        sim.add_vehicle(&spec).unwrap();
    }
    if context {
        sim.perceive_near_watched(RADIUS).unwrap();
    }
    sim.watch(&ids).unwrap();
    let slot_of: HashMap<String, usize> = ids
        .iter()
        .enumerate()
        .map(|(i, s)| (s.clone(), i))
        .collect();
    let mut perception = Perception::new(ids.len());
    let (ox, oy, opsi) = off_road_pose();
    let (fx, fy) = centre_to_front(ox, oy, opsi, 4.5);
    let mut reported = Vec::new();
    let mut scene = Scene::new();
    let mut text = String::new();
    for _ in 0..900 {
        sim.step().unwrap();
        let t = sim.time().unwrap();
        sim.read_states(&mut reported).unwrap();
        perception
            .update(&mut sim, &|id| slot_of.get(id).copied())
            .unwrap();
        for (slot, r) in reported.iter().enumerate() {
            let Some(r) = r else { continue };
            let psi = angle_to_heading(r.angle);
            let (cx, cy) = front_to_centre(r.x, r.y, psi, 4.5);
            perception.scene_for(slot, cx, cy, RADIUS, Visibility::Everyone, &mut scene);
            write!(text, "{t:.1} {} users", ids[slot]).unwrap();
            for b in scene.users() {
                write!(
                    text,
                    " {:?},{:?},{:?},{:?},{:?},{:?}",
                    b.x, b.y, b.psi, b.v, b.length, b.width
                )
                .unwrap();
            }
            text += " obstacles";
            for b in scene.obstacles() {
                write!(
                    text,
                    " {:?},{:?},{:?},{:?},{:?},{:?}",
                    b.x, b.y, b.psi, b.v, b.length, b.width
                )
                .unwrap();
            }
            text += "\n";
        }
        // The off-road vehicle stays where it is (not moved, SUMO would drive it).
        if reported[3].is_some() {
            sim.place(&[Placement {
                slot: 3,
                x: fx,
                y: fy,
                angle: heading_to_angle(opsi),
                speed: 0.0,
            }])
            .unwrap();
        }
    }
    sim.close().unwrap();
    std::fs::write(out, text).unwrap();
}

#[test]
fn bulk_and_context_perception_see_the_same_road_users() {
    if let Some(to) = std::env::var_os("RF_SCENES_TO") {
        dump_scenes(
            std::env::var("RF_PERCEPTION").as_deref() == Ok("context"),
            Path::new(&to),
        );
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("bulk.txt"), d.path().join("context.txt"));
    let name = "bulk_and_context_perception_see_the_same_road_users";
    common::child(
        name,
        &[
            ("RF_SCENES_TO", a.to_str().unwrap()),
            ("RF_PERCEPTION", "bulk"),
        ],
    );
    common::child(
        name,
        &[
            ("RF_SCENES_TO", b.to_str().unwrap()),
            ("RF_PERCEPTION", "context"),
        ],
    );
    let (ta, tb) = (
        std::fs::read_to_string(&a).unwrap(),
        std::fs::read_to_string(&b).unwrap(),
    );
    let (la, lb): (Vec<&str>, Vec<&str>) = (ta.lines().collect(), tb.lines().collect());
    assert_eq!(la.len(), lb.len(), "as many scenes");
    for (x, y) in la.iter().zip(&lb) {
        assert_eq!(x, y, "the two modes perceive differently");
    }
    // The comparison means something: all four were watched for most of the run, scenes of
    // up to many road users, which change as vehicles come within and leave the radius, and
    // the off-road vehicle (on no lane, so in no context) was seen by the others.
    let count = |l: &str| l.split(" obstacles").next().unwrap().split(' ').count() - 3;
    assert!(la.len() > 2500, "{} scenes", la.len());
    let most = la.iter().map(|l| count(l)).max().unwrap();
    let fewest = la
        .iter()
        .filter(|l| !l.contains(" off "))
        .map(|l| count(l))
        .min()
        .unwrap();
    assert!(
        most >= 12 && fewest < most,
        "scenes of {fewest} to {most} road users"
    );
    let (ox, oy, _) = off_road_pose();
    let off = format!(" {ox:?},{oy:?},");
    assert!(
        la.iter()
            .any(|l| l.starts_with(|c: char| c.is_ascii_digit())
                && !l.contains(" off users")
                && l.contains(&off)),
        "the off-road vehicle at {off} is seen"
    );
    assert!(
        la.iter()
            .filter(|l| l.contains(" off users"))
            .any(|l| count(l) >= 3),
        "the off-road vehicle sees the traffic"
    );
}
