//! The CommonRoad reader and the human-vehicle conversion on the shipped NGSIM-derived files
//! (data/commonroad/, CommonRoad/commonroad-io's test scenarios, BSD-3).

use riskfield_scenario::commonroad::{read, Scenario};
use riskfield_scenario::real::{road_users, vehicle, TargetSpeed};
use std::path::PathBuf;

fn file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

fn load(name: &str) -> Scenario {
    read(&file(name)).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn reads_the_four_files_as_their_readme_counts_them() {
    // data/commonroad/README.md: lanelets, vehicles, vehicle states.
    for (name, version, lanelets, vehicles, states) in [
        ("USA_US101-3_3_T-1.xml", "2018b", 12, 12, 372),
        ("USA_US101-4_1_T-1.xml", "2020a", 12, 22, 1249),
        ("USA_Lanker-1_1_T-1.xml", "2018b", 91, 24, 914),
        ("DEU_A9-3_1_T-1.xml", "2018b", 32, 9, 229),
    ] {
        let s = load(name);
        // The README counts trajectory states; the initial state is one more per vehicle.
        let traj: usize = s.vehicles().map(|v| v.states.len() - 1).sum();
        println!(
            "{name}: {} lanelets, {} vehicles, {traj} trajectory states, {} with initial",
            s.lanelets.len(),
            s.vehicles().count(),
            s.vehicle_states()
        );
        let dt = if name.starts_with("DEU") { 0.2 } else { 0.1 };
        assert_eq!((s.version.as_str(), s.dt), (version, dt), "{name}");
        assert_eq!(s.lanelets.len(), lanelets, "{name}");
        assert_eq!(s.vehicles().count(), vehicles, "{name}");
        assert_eq!(traj, states, "{name}");
        for l in &s.lanelets {
            assert!(
                l.center.len() >= 2 && l.width > 2.0 && l.width < 8.0,
                "{name} lanelet {}: width {}",
                l.id,
                l.width
            );
        }
    }
    // Lankershim gives speed limits on every lanelet (74 at 30 mph, 17 at 25 mph), US-101 none.
    let lk = load("USA_Lanker-1_1_T-1.xml");
    let count = |v: f64| {
        lk.lanelets
            .iter()
            .filter(|l| l.speed_limit.is_some_and(|s| (s - v).abs() < 1e-9))
            .count()
    };
    assert_eq!((count(13.4112), count(11.176)), (74, 17));
    assert!(load("USA_US101-4_1_T-1.xml")
        .lanelets
        .iter()
        .all(|l| l.speed_limit.is_none()));
}

#[test]
fn vehicles_become_courses_logs_and_road_users() {
    for name in [
        "USA_US101-3_3_T-1.xml",
        "USA_US101-4_1_T-1.xml",
        "USA_Lanker-1_1_T-1.xml",
        "DEU_A9-3_1_T-1.xml",
    ] {
        let s = load(name);
        let mut changes = 0;
        let mut far = 0;
        let mut total = 0;
        for ob in s.vehicles() {
            let v = vehicle(&s, &ob.id, TargetSpeed::Rule).unwrap();
            changes += v.lane_changes();
            assert_eq!(v.rows.len(), ob.states.len());
            for (i, r) in v.rows.iter().enumerate() {
                let seg = &v.segments[v.segment_of(i)];
                let c = riskfield_model::Course::new(seg.course.clone()).unwrap();
                let d = c.distance_to_centerline(r.state.x, r.state.y);
                total += 1;
                if d > 0.5 * seg.course.lane_width {
                    far += 1;
                }
            }
            let t = road_users(&s, Some(&ob.id)).unwrap();
            assert_eq!(t.tracks().len(), s.obstacles.len() - 1);
        }
        println!("{name}: {changes} lane changes, {far} of {total} states more than half a lane from their reference centre line");
        // A state lies in the lane of its segment's course (within half a lane) nearly always.
        assert!(far * 50 <= total, "{name}: {far} of {total}");
    }
}

#[test]
fn uncertainty_sets_are_read_at_their_centres() {
    // DEU_A9-3_1_T-1 gives each state as sets; the first vehicle's initial state is the
    // rectangle centre (351.664..., -5866.331...), orientation [0.0011, 0.0347] and velocity
    // [27.0104, 27.4908].
    let s = load("DEU_A9-3_1_T-1.xml");
    let v = s.obstacle("3536").unwrap();
    let st = v.states[0];
    assert!(
        (st.x - 351.6643758281).abs() < 1e-9 && (st.y + 5866.331045464546).abs() < 1e-9,
        "{st:?}"
    );
    assert!(
        (st.psi - 0.5 * (0.0011 + 0.0347)).abs() < 1e-12
            && (st.v - 0.5 * (27.0104 + 27.4908)).abs() < 1e-12,
        "{st:?}"
    );
    assert_eq!((v.length, v.width), (3.0024, 1.7945));
    // Lane changes are in this scene (its tags say so) and the reader finds them.
    let changes: usize = s
        .vehicles()
        .map(|o| {
            vehicle(&s, &o.id, TargetSpeed::Rule)
                .unwrap()
                .lane_changes()
        })
        .sum();
    println!("DEU_A9: {changes} lane changes");
    assert!(changes >= 1);
}
