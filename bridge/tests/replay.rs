//! Log replay against real SUMO, on the imported US-101 scene: every recorded vehicle placed
//! each step with `moveToXY` is where the record says, to 1 cm; a vehicle handed to SUMO's
//! Krauss starts from its recorded pose and speed and is then driven by SUMO.

mod common;

use riskfield_bridge::LibsumoSim;
use riskfield_cosim::convert::heading_to_angle;
use riskfield_cosim::replay::{replay_vtypes_xml, sumo_rollouts, Episode};
use riskfield_cosim::{ReplayPose, TrafficSim};
use riskfield_model::State;
use riskfield_scenario::commonroad;
use riskfield_scenario::import::write_scenario;
use std::path::Path;
use std::process::Command;

fn front(o: &commonroad::Obstacle, s: &commonroad::ObstacleState) -> ReplayPose {
    ReplayPose {
        id: o.id.clone(),
        x: s.x + 0.5 * o.length * s.psi.cos(),
        y: s.y + 0.5 * o.length * s.psi.sin(),
        angle: heading_to_angle(s.psi),
        speed: s.v,
        length: o.length,
        width: o.width,
    }
}

#[test]
fn replayed_vehicles_are_where_the_record_says_and_krauss_drives_from_its_start() {
    let _guard = common::lock();
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/commonroad/USA_US101-3_3_T-1.xml");
    let scn = commonroad::read(&file).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = write_scenario(&scn, dir.path(), "scene", 29.0576).unwrap();
    let st = Command::new("netconvert")
        .arg("-c")
        .arg(&s.files.netconvert_config)
        .current_dir(dir.path())
        .env("SUMO_HOME", "/usr/share/sumo")
        .status()
        .unwrap();
    assert!(st.success());
    let add = dir.path().join("vtypes.add.xml");
    std::fs::write(&add, replay_vtypes_xml()).unwrap();
    let args: Vec<String> = [
        "sumo",
        "-n",
        s.files.net.to_str().unwrap(),
        "-a",
        add.to_str().unwrap(),
        "--step-length",
        "0.1",
        "--collision.action",
        "warn",
        "--no-step-log",
        "true",
        "--seed",
        "3",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let mut sim = LibsumoSim::new().unwrap();
    sim.start(&args).unwrap();
    let steps = scn
        .vehicles()
        .flat_map(|o| o.states.iter().map(|s| s.step))
        .max()
        .unwrap();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for step in 0..=steps {
        let frame: Vec<ReplayPose> = scn
            .vehicles()
            .filter_map(|o| {
                o.states
                    .iter()
                    .find(|s| s.step == step)
                    .map(|s| front(o, s))
            })
            .collect();
        sim.place_replayed(&frame).unwrap();
        sim.step().unwrap();
        for p in &frame {
            let r = sim
                .read_vehicle(&p.id)
                .unwrap()
                .unwrap_or_else(|| panic!("{} not in the network at step {step}", p.id));
            let d = (r.x - p.x).hypot(r.y - p.y);
            let da = ((r.angle - p.angle + 540.0) % 360.0 - 180.0).abs();
            worst = worst.max(d);
            assert!(
                d < 0.01 && da < 0.01,
                "vehicle {} at step {step}: {d} m, {da} deg from the record",
                p.id
            );
            assert!(
                (r.speed - p.speed).abs() < 1e-6,
                "vehicle {} at step {step}: speed {} against {}",
                p.id,
                r.speed,
                p.speed
            );
            checked += 1;
        }
    }
    assert!(
        checked > 300,
        "{checked} placements checked (worst {worst} m)"
    );
    sim.clear_replay().unwrap();
    // Krauss drives vehicle 363 (others replayed): it starts at the recorded front bumper
    // (moved onto its lane's centre) at the recorded speed, and then SUMO drives it.
    let o = scn.obstacle("363").unwrap();
    let first = o.states[0];
    let frames: Vec<Vec<ReplayPose>> = (0..30)
        .map(|j| {
            scn.vehicles()
                .filter(|v| v.id != o.id)
                .filter_map(|v| {
                    v.states
                        .iter()
                        .find(|s| s.step == first.step + j)
                        .map(|s| front(v, s))
                })
                .collect()
        })
        .collect();
    let lanes = riskfield_scenario::real::occupied_lanelets(
        &scn,
        &o.states
            .iter()
            .map(|s| (s.x, s.y, s.psi))
            .collect::<Vec<_>>(),
    );
    let ep = Episode {
        id: o.id.clone(),
        start: State::new(first.x, first.y, first.v, first.psi),
        length: o.length,
        width: o.width,
        route: s.plan.route(&lanes),
        frames,
    };
    let r = sumo_rollouts(&mut sim, &[ep], "rf_krauss", 2).unwrap();
    sim.close().unwrap();
    for roll in &r[0] {
        assert_eq!(roll.states.len(), 30, "driven for the whole episode");
        let s0 = roll.states[0];
        let off = (s0[0] - first.x).hypot(s0[1] - first.y);
        assert!(
            off < 0.5 * 3.7,
            "starts within half a lane of the record ({off} m)"
        );
        assert!(
            (s0[3] - first.v).abs() < 1e-6,
            "starts at the recorded speed: {} vs {}",
            s0[3],
            first.v
        );
        let moved = (roll.states[29][0] - s0[0]).hypot(roll.states[29][1] - s0[1]);
        assert!(moved > 1.0, "SUMO drives it ({moved} m in 2.9 s)");
    }
}
