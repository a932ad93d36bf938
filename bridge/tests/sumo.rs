//! The co-simulation loop against real SUMO (libsumo through the bridge), on a tiny scenario
//! built with netconvert in a temp folder. Each test runs in its own process
//! ([`common::isolated`]): libsumo allows one simulation per process.

mod common;

use riskfield_bridge::LibsumoSim;
use riskfield_cosim::convert::{angle_to_heading, front_to_centre, heading_difference};
use riskfield_cosim::{
    run_builtin, run_riskfield, BuiltinModel, DriverSpec, EgoSetup, ObstacleChoice, Placement,
    Reported, RunOutput, RunSpec, SumoSetup, TrafficSim, VehicleSpec,
};
use riskfield_model::{ControlGrid, Course, State};
use std::path::Path;
use std::sync::Arc;

fn driver(params: [f64; 5], seed: u64) -> DriverSpec {
    DriverSpec {
        id: format!("ego{seed}"),
        params: params.to_vec(),
        seed,
        speed_factor: None,
    }
}

fn ego(term: ObstacleChoice) -> EgoSetup {
    let mut e = EgoSetup::default();
    (e.model.obstacle_term, e.finish.max_time) = (term, 40.0);
    e
}

fn setup(t: &common::Tiny) -> SumoSetup {
    let mut s = SumoSetup::new(&t.cfg);
    s.out_dir = Some(t.dir.path().to_owned());
    s
}

const MEDIAN: [f64; 5] = [0.544, 16.349, 0.0, 1.416, 40.782];

fn run(t: &common::Tiny, course: &Path, e: &EgoSetup, drivers: &[DriverSpec]) -> RunOutput {
    let course = Arc::new(Course::load(course).unwrap());
    let mut sim = LibsumoSim::new().unwrap();
    run_riskfield(
        &mut sim,
        &RunSpec::new(&setup(t), e, course).with_grid(ControlGrid::paper_default()),
        drivers,
        None,
    )
    .unwrap()
}

#[test]
fn reported_pose_equals_model_state_every_step() {
    common::isolated("reported_pose_equals_model_state_every_step", || {
        let t = common::tiny(&[150.0]);
        let course = Arc::new(Course::load(&t.course).unwrap());
        let mut sim = LibsumoSim::new().unwrap();
        let mut checked = 0usize;
        let mut hook = |_t: f64, states: &[Option<State>], rep: &[Option<Reported>]| {
            for (s, r) in states.iter().zip(rep) {
                if let (Some(s), Some(r)) = (s, r) {
                    let psi = angle_to_heading(r.angle);
                    let (cx, cy) = front_to_centre(r.x, r.y, psi, 4.5);
                    assert!(
                        (cx - s.x).hypot(cy - s.y) <= 1e-6,
                        "position {cx},{cy} vs {s:?}"
                    );
                    assert!(
                        heading_difference(psi, s.psi) <= 1e-9,
                        "heading {psi} vs {}",
                        s.psi
                    );
                    // setSpeed with speed mode 0: SUMO reports the model's speed.
                    assert!(
                        (r.speed - s.v).abs() <= 1e-9,
                        "speed {} vs {}",
                        r.speed,
                        s.v
                    );
                    checked += 1;
                }
            }
        };
        let drivers = [driver(MEDIAN, 1), driver(MEDIAN, 2)];
        let e = ego(ObstacleChoice::Paper);
        let out = run_riskfield(
            &mut sim,
            &RunSpec::new(&setup(&t), &e, course).with_grid(ControlGrid::paper_default()),
            &drivers,
            Some(&mut hook),
        )
        .unwrap();
        assert!(checked > 400, "only {checked} ego-steps checked");
        for m in &out.metrics {
            assert!(m.steps > 200 && m.finished, "{m:?}");
            assert!(
                m.max_position_error <= 1e-6 && m.max_heading_error <= 1e-9,
                "{m:?}"
            );
        }
    });
}

#[test]
fn lane_centre_pinned_ego_hits_the_tire_and_both_counters_see_it() {
    common::isolated(
        "lane_centre_pinned_ego_hits_the_tire_and_both_counters_see_it",
        || {
            let t = common::tiny(&[150.0]);
            let out = run(
                &t,
                &t.course,
                &ego(ObstacleChoice::Footprint),
                &[driver([200.0, 0.0, 1.0, 1.0, 40.0], 3)],
            );
            let m = &out.metrics[0];
            assert_eq!(m.sumo_collisions, 1, "{m:?}");
            assert_eq!(m.geometric_collisions, 1, "{m:?}");
            assert!(m.min_clearance[0] < 0.0);
            // It drives on through the tire (SUMO warns) and finishes at the course's end, on the
            // road: it is removed before its front passes the end of its lane, where SUMO would give
            // it no lane (before, that made it "off the road" at the end and not finished).
            assert!(
                m.distance > 500.0 && m.sumo_offroad == 0 && m.finished,
                "{m:?}"
            );
            assert!(
                m.rms_lateral_offset < 0.5 && m.max_lane_excursion < 1.0,
                "{m:?}"
            );
            // SUMO's statistic counts records, not contacts; it must see at least this one.
            let stats = out.statistics.unwrap();
            assert!(stats.collisions >= 1, "{stats:?}");
        },
    );
}

#[test]
fn big_b_footprint_ego_passes_with_no_collision() {
    common::isolated("big_b_footprint_ego_passes_with_no_collision", || {
        let t = common::tiny(&[150.0]);
        let b: f64 = std::env::var("RF_TEST_B")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(1e100);
        let out = run(
            &t,
            &t.course,
            &ego(ObstacleChoice::Footprint),
            &[driver([0.544, b, 0.0, 1.416, 40.782], 4)],
        );
        let m = &out.metrics[0];
        assert_eq!(m.sumo_collisions, 0, "{m:?}");
        assert_eq!(m.geometric_collisions, 0, "{m:?}");
        assert!(m.min_clearance[0] > 0.0, "{m:?}");
        assert!(
            m.lane_departures >= 1,
            "passing a tire in a 3 m lane leaves the lane: {m:?}"
        );
        assert_eq!(out.statistics.unwrap().collisions, 0);
    });
}

#[test]
fn ego_steered_off_the_road_is_a_road_departure() {
    common::isolated("ego_steered_off_the_road_is_a_road_departure", || {
        let t = common::tiny(&[]);
        // A "centre line" that leaves the paved road (y in [-6, 0]) towards y = -30.
        let off = t.dir.path().join("off.json");
        common::write_course(
            &off,
            vec![[0.0, -4.5], [60.0, -4.5], [160.0, -30.0], [300.0, -30.0]],
            vec![],
        );
        let mut e = ego(ObstacleChoice::Paper);
        e.finish.max_time = 14.0;
        // Driven along `off`, measured against the real lane.
        let (drive, lane) = (
            Arc::new(Course::load(&off).unwrap()),
            Arc::new(Course::load(&t.course).unwrap()),
        );
        let mut sim = LibsumoSim::new().unwrap();
        let d = [driver([200.0, 0.0, 1.0, 1.0, 40.0], 5)];
        let out = run_riskfield(
            &mut sim,
            &RunSpec::new(&setup(&t), &e, drive)
                .measured_on(lane)
                .with_grid(ControlGrid::paper_default()),
            &d,
            None,
        )
        .unwrap();
        let m = &out.metrics[0];
        assert_eq!(m.road_departures, 1, "{m:?}");
        assert!(m.road_departure_time > 5.0, "{m:?}");
        // SUMO agrees, later: its lane id becomes "" only well beyond the edge.
        assert_eq!(m.sumo_offroad, 1, "{m:?}");
        assert!(
            m.sumo_offroad_time > 4.0 && m.sumo_offroad_time < m.road_departure_time,
            "{m:?}"
        );
        assert!(
            m.max_position_error <= 1e-6,
            "placement stays exact off the road: {m:?}"
        );
    });
}

fn builtin_passes(model: BuiltinModel) {
    let t = common::tiny(&[150.0]);
    let course = Arc::new(Course::load(&t.course).unwrap());
    let add = t.dir.path().join("builtin.add.xml");
    std::fs::write(&add, model.vtype_xml(4.5, 1.8, Some(20.0))).unwrap();
    let mut s = setup(&t);
    s.extra_additional.push(add);
    let mut sim = LibsumoSim::new().unwrap();
    let out = run_builtin(
        &mut sim,
        &RunSpec::new(&s, &ego(ObstacleChoice::Paper), course),
        &model.vtype_id(),
        2,
    )
    .unwrap();
    for m in &out.metrics {
        assert!(m.finished, "{}: {m:?}", model.name());
        assert_eq!(m.sumo_collisions, 0, "{}: {m:?}", model.name());
        assert_eq!(m.geometric_collisions, 0, "{}: {m:?}", model.name());
        assert!(m.min_clearance[0] > 0.0, "{}: {m:?}", model.name());
    }
}

#[test]
fn krauss_passes_the_tire() {
    common::isolated("krauss_passes_the_tire", || {
        builtin_passes(BuiltinModel::Krauss)
    });
}

#[test]
fn idm_passes_the_tire() {
    common::isolated("idm_passes_the_tire", || builtin_passes(BuiltinModel::Idm));
}

#[test]
fn sl2015_passes_the_tire() {
    common::isolated("sl2015_passes_the_tire", || {
        builtin_passes(BuiltinModel::Sl2015)
    });
}

/// Drives a moveToXY-placed car straight past the tire, its centre `offset` m to the left of
/// the tire's; returns the number of getCollisions records.
fn straight_through(action: &str, lateral: Option<&str>) -> usize {
    straight_past(action, lateral, 0.0)
}

fn straight_past(action: &str, lateral: Option<&str>, offset: f64) -> usize {
    let t = common::tiny(&[150.0]);
    let mut sim = LibsumoSim::new().unwrap();
    let cfg = t.cfg.to_string_lossy().into_owned();
    let mut args: Vec<String> = [
        "sumo",
        "-c",
        &cfg,
        "--collision.action",
        action,
        "--collision.mingap-factor",
        "0",
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if let Some(l) = lateral {
        args.extend(["--lateral-resolution".to_string(), l.to_string()]);
    }
    sim.start(&args).unwrap();
    let spec = VehicleSpec {
        id: "x".into(),
        route: "ego".into(),
        vtype: "ego".into(),
        depart: 0.0,
        depart_pos: 10.0,
        depart_speed: 20.0,
        depart_lane: 0,
        external: true,
    };
    sim.add_vehicle(&spec).unwrap();
    sim.watch(&["x".into()]).unwrap();
    let (mut n, mut ev, mut rep) = (0, Vec::new(), Vec::new());
    for k in 0..120 {
        sim.step().unwrap();
        sim.read_states(&mut rep).unwrap();
        sim.collisions(&mut ev).unwrap();
        n += ev.len();
        sim.place(&[Placement {
            slot: 0,
            x: 10.0 + 2.0 * (k + 1) as f64,
            y: -4.5 + offset,
            angle: 90.0,
            speed: 20.0,
        }])
        .unwrap();
    }
    sim.close().unwrap();
    n
}

/// SUMO-NOTES: with the default `--collision.action teleport`, collisions of a vehicle moved
/// by moveToXY are not detected at all.
#[test]
fn notes_teleport_action_loses_moved_collisions() {
    common::isolated("notes_teleport_action_loses_moved_collisions", || {
        assert_eq!(straight_through("teleport", Some("0.3")), 0)
    });
}

/// With `warn` and the sublane model the pass is seen: (ego, tire) and (tire, ego) records
/// on the 3 steps of overlap.
#[test]
fn notes_warn_with_sublanes_sees_the_contact() {
    common::isolated("notes_warn_with_sublanes_sees_the_contact", || {
        assert_eq!(straight_through("warn", Some("0.3")), 4)
    });
}

/// SUMO-NOTES: without the sublane model the same collision is re-recorded every step until
/// the car leaves the lane.
#[test]
fn notes_without_sublanes_collisions_repeat() {
    common::isolated("notes_without_sublanes_collisions_repeat", || {
        assert!(straight_through("warn", None) > 20)
    });
}

/// One simulation per process: a second start is refused instead of crashing SUMO.
#[test]
fn second_start_is_refused() {
    common::isolated("second_start_is_refused", || {
        let t = common::tiny(&[]);
        let args: Vec<String> = [
            "sumo",
            "-c",
            &t.cfg.to_string_lossy(),
            "--no-step-log",
            "true",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut sim = LibsumoSim::new().unwrap();
        sim.start(&args).unwrap();
        sim.close().unwrap();
        let err = LibsumoSim::new().unwrap().start(&args).unwrap_err();
        assert!(
            err.to_string().contains("one simulation per process"),
            "{err}"
        );
    });
}

/// SUMO-NOTES: with the sublane model, contact is judged from lateral overlap: a 1.8 m wide
/// car whose centre passes 1.0 m beside a 0.3 m tire touches it (0.9 + 0.15 > 1.0), at 1.1 m
/// it does not.
#[test]
fn notes_sublane_contact_follows_lateral_overlap() {
    common::isolated("notes_sublane_contact_follows_lateral_overlap", || {
        assert!(straight_past("warn", Some("0.3"), 1.0) > 0)
    });
}

#[test]
fn notes_sublane_no_contact_beyond_overlap() {
    common::isolated("notes_sublane_no_contact_beyond_overlap", || {
        assert_eq!(straight_past("warn", Some("0.3"), 1.1), 0)
    });
}

/// SUMO's "off the road" (lane id `""`) for a car placed with moveToXY(keepRoute=2): the
/// front bumper's centre must lie about 1 m beyond the paved edge (y = -6 here), so a
/// footprint is well off the road before SUMO says so. The bridge's 10 m matching radius does
/// not change this.
#[test]
fn notes_lane_id_empty_only_well_beyond_the_road_edge() {
    common::isolated("notes_lane_id_empty_only_well_beyond_the_road_edge", || {
        let t = common::tiny(&[]);
        let mut sim = LibsumoSim::new().unwrap();
        let args: Vec<String> = [
            "sumo",
            "-c",
            &t.cfg.to_string_lossy(),
            "--lateral-resolution",
            "0.3",
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        sim.start(&args).unwrap();
        let spec = VehicleSpec {
            id: "x".into(),
            route: "ego".into(),
            vtype: "ego".into(),
            depart: 0.0,
            depart_pos: 10.0,
            depart_speed: 20.0,
            depart_lane: 0,
            external: true,
        };
        sim.add_vehicle(&spec).unwrap();
        sim.watch(&["x".into()]).unwrap();
        let mut rep = Vec::new();
        sim.step().unwrap();
        let mut on = Vec::new();
        for (k, y) in [-4.5, -6.0, -6.5, -7.0, -9.0, -30.0, -5.0]
            .iter()
            .enumerate()
        {
            sim.place(&[Placement {
                slot: 0,
                x: 20.0 + 2.0 * k as f64,
                y: *y,
                angle: 90.0,
                speed: 20.0,
            }])
            .unwrap();
            sim.step().unwrap();
            sim.read_states(&mut rep).unwrap();
            let r = rep[0].unwrap();
            assert!((r.y - y).abs() < 1e-9);
            on.push(r.on_road);
        }
        assert_eq!(on, vec![true, true, true, false, false, false, true]);
        sim.close().unwrap();
    });
}

/// Drives the tiny scenario for the action-step comparison into the folder `RF_DUMP_TO`
/// (`RF_DUMP_CASE`: `tire` = an ego pinned to the lane centre that hits the tire and a median
/// driver behind it; `off` = an ego steered off the road), with SUMO's collision, statistic
/// and FCD output there.
fn dump_run(out: &Path, case: &str) {
    let t = common::tiny(&[150.0]);
    let cfg = std::fs::read_to_string(&t.cfg).unwrap();
    let attrs = "<output><fcd-output.attributes value=\"x,y,angle,speed,lane,pos,posLat,type\"/></output>\n</configuration>";
    std::fs::write(&t.cfg, cfg.replace("</configuration>", attrs)).unwrap();
    let mut s = setup(&t);
    s.out_dir = Some(out.to_owned());
    s.fcd = true;
    let lane = Arc::new(Course::load(&t.course).unwrap());
    let mut sim = LibsumoSim::new().unwrap();
    let grid = ControlGrid::paper_default();
    let out = match case {
        "tire" => run_riskfield(
            &mut sim,
            &RunSpec::new(&s, &ego(ObstacleChoice::Paper), lane).with_grid(grid.clone()),
            &[driver([200.0, 0.0, 1.0, 1.0, 40.0], 3), driver(MEDIAN, 1)],
            None,
        ),
        _ => {
            let off = t.dir.path().join("off.json");
            common::write_course(
                &off,
                vec![[0.0, -4.5], [60.0, -4.5], [160.0, -30.0], [300.0, -30.0]],
                vec![],
            );
            let mut e = ego(ObstacleChoice::Paper);
            e.finish.max_time = 14.0;
            let drive = Arc::new(Course::load(&off).unwrap());
            run_riskfield(
                &mut sim,
                &RunSpec::new(&s, &e, drive)
                    .measured_on(lane)
                    .with_grid(grid.clone()),
                &[driver([200.0, 0.0, 1.0, 1.0, 40.0], 5)],
                None,
            )
        }
    }
    .unwrap();
    std::fs::write(out_path(case, "metrics.txt"), format!("{:?}", out.metrics)).unwrap();
}

fn out_path(case: &str, file: &str) -> std::path::PathBuf {
    Path::new(&std::env::var_os("RF_DUMP_TO").unwrap())
        .join(case)
        .join(file)
}

/// The bridge gives egos a 1 s action step (SUMO then skips their car-following plan and
/// sublane lane-change model on the other steps, most of their step cost). Everything SUMO
/// reports must stay as with SUMO's default of one action per step: every FCD record (lane,
/// position along it, lateral position, x, y, angle, speed), every collision record, the
/// statistics (no extra emergency stop) and our metrics, for an ego that hits a tire and for one
/// that leaves the road. (`night_course.rs` has the same check over the night course's
/// junctions, where too long an action step does show.)
#[test]
fn ego_action_step_leaves_everything_sumo_reports_unchanged() {
    if let (Some(_), Ok(case)) = (
        std::env::var_os("RF_DUMP_TO"),
        std::env::var("RF_DUMP_CASE"),
    ) {
        let dir = out_path(&case, "");
        std::fs::create_dir_all(&dir).unwrap();
        dump_run(&dir, &case);
        return;
    }
    let d = tempfile::tempdir().unwrap();
    for (setting, asl) in [("default", "0"), ("ours", "")] {
        for case in ["tire", "off"] {
            let to = d.path().join(setting);
            let mut envs = vec![("RF_DUMP_TO", to.to_str().unwrap()), ("RF_DUMP_CASE", case)];
            if !asl.is_empty() {
                envs.push(("RISKFIELD_EGO_ACTION_STEP", asl));
            }
            common::child(
                "ego_action_step_leaves_everything_sumo_reports_unchanged",
                &envs,
            );
        }
    }
    for case in ["tire", "off"] {
        let (a, b) = (
            d.path().join("default").join(case),
            d.path().join("ours").join(case),
        );
        for file in ["fcd.xml", "collision.xml", "statistic.xml"] {
            let (ra, rb) = (
                common::records(&a.join(file)),
                common::records(&b.join(file)),
            );
            assert!(ra.len() >= 2, "{case}/{file}: {ra:?}");
            assert_eq!(ra, rb, "{case}/{file} differs");
        }
        assert_eq!(
            std::fs::read_to_string(a.join("metrics.txt")).unwrap(),
            std::fs::read_to_string(b.join("metrics.txt")).unwrap(),
            "{case}"
        );
        let stats = riskfield_cosim::statistic::read_statistics(&b.join("statistic.xml")).unwrap();
        let default =
            riskfield_cosim::statistic::read_statistics(&a.join("statistic.xml")).unwrap();
        assert_eq!(stats, default, "{case}");
        let fcd = std::fs::read_to_string(b.join("fcd.xml")).unwrap();
        assert!(
            fcd.contains("posLat="),
            "the FCD records must carry the lateral position"
        );
        match case {
            "tire" => assert!(
                stats.collisions >= 1
                    && common::records(&b.join("collision.xml"))
                        .iter()
                        .any(|r| r.starts_with("<collision ")),
                "{stats:?}"
            ),
            // SUMO's lane id "" (the FCD keeps the last lane of a car off the road).
            _ => assert!(
                std::fs::read_to_string(b.join("metrics.txt"))
                    .unwrap()
                    .contains("sumo_offroad: 1,"),
                "the ego must be seen off the road"
            ),
        }
    }
}
