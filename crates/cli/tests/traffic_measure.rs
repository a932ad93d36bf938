//! What the metrics say about egos in SUMO traffic, with real SUMO: SUMO's SSM measures per
//! driver, SUMO's own cars reacting to an ego, and collisions classified by what was hit.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const PAPER: &str = "0.544,16.349,0,1.416,40.782";
const PATH: &str = "0.544,50,0.05,1.416,40.782,5";

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios")
}

fn riskfield(args: &[&str], scenario: &Path, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(args)
        .arg("--scenario")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn num(r: &HashMap<String, String>, k: &str) -> f64 {
    r[k].parse()
        .unwrap_or_else(|_| panic!("{k} = {:?}: {r:?}", r[k]))
}

#[test]
fn ssm_measures_are_in_the_summary_of_egos_and_of_builtin_drivers() {
    let d = tempfile::tempdir().unwrap();
    let traffic = scenarios().join("night-course-traffic");
    // The paper's ego has no term for road users and rear-ends the 10 m/s leader.
    let paper = d.path().join("paper");
    riskfield(
        &[
            "sumo",
            "run",
            "--ssm",
            "--no-fcd",
            "--risk",
            "paper",
            "--params",
            PAPER,
            "--depart",
            "12",
            "--max-time",
            "40",
            "--seed",
            "1",
        ],
        &traffic,
        &paper,
    );
    let p = &common::summary_rows(&paper)[0];
    assert!(num(p, "collisions_vehicle_rear_end") >= 1.0, "{p:?}");
    let paper_ttc = num(p, "min_ttc");
    assert!(paper_ttc < 0.5, "rear-ending ego: min_ttc {paper_ttc}");
    assert!(
        num(p, "ttc_below_1_5s") >= 1.0 && num(p, "max_drac") > 3.0,
        "{p:?}"
    );
    // A path ego behind the same leader keeps its distance.
    let path = d.path().join("path");
    riskfield(
        &[
            "sumo",
            "run",
            "--ssm",
            "--no-fcd",
            "--params",
            PATH,
            "--depart",
            "12",
            "--max-time",
            "60",
            "--seed",
            "1",
        ],
        &traffic,
        &path,
    );
    let q = &common::summary_rows(&path)[0];
    assert_eq!(q["sumo_collisions"], "0", "{q:?}");
    assert!(num(q, "following_steps") > 200.0, "{q:?}");
    assert!(
        q["min_ttc"].is_empty() || num(q, "min_ttc") > paper_ttc + 1.0,
        "path ego: min_ttc {} against {paper_ttc}",
        q["min_ttc"]
    );
    assert!(!q["ttc_below_1_5s"].is_empty(), "{q:?}");
    // Without --ssm the columns are there and empty.
    let plain = d.path().join("plain");
    riskfield(
        &[
            "sumo",
            "run",
            "--no-fcd",
            "--params",
            PATH,
            "--max-time",
            "3",
        ],
        &traffic,
        &plain,
    );
    let r = &common::summary_rows(&plain)[0];
    for k in ["min_ttc", "ttc_below_1_5s", "max_drac"] {
        assert_eq!(r[k], "", "{k} without --ssm: {r:?}");
    }
    // `sumo compare` switches the device on: a Krauss car gets the measures too, and the
    // comparison table carries them.
    let cmp = d.path().join("cmp");
    riskfield(
        &[
            "sumo",
            "compare",
            "--models",
            "krauss",
            "--drivers",
            "1",
            "--depart",
            "12",
            "--max-time",
            "30",
        ],
        &traffic,
        &cmp,
    );
    let k = &common::summary_rows(&cmp.join("krauss"))[0];
    assert_eq!(k["model"], "krauss");
    assert!(!k["ttc_below_1_5s"].is_empty(), "{k:?}");
    assert!(
        std::fs::read_to_string(cmp.join("krauss/runs/run-00000/ssm.xml"))
            .unwrap()
            .contains("<SSMLog")
    );
    let csv = std::fs::read_to_string(cmp.join("compare.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains("with_ttc_below_1_5s,min_ttc,median_min_ttc,max_drac"),
        "{csv}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cmp.join("krauss/summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["aggregate"]["with_ssm"], 1,
        "{}",
        summary["aggregate"]
    );
}

/// A one-lane straight road of `length` m (netconvert at test time) with `routes` (the
/// `<routes>` content) and a config; returns the scenario folder.
fn one_lane_road(dir: &Path, length: f64, routes: &str) -> PathBuf {
    let scen = dir.join("one-lane");
    std::fs::create_dir_all(&scen).unwrap();
    std::fs::write(scen.join("road.nod.xml"), format!("<nodes>\n    <node id=\"a\" x=\"0\" y=\"0\"/>\n    <node id=\"b\" x=\"{length}\" y=\"0\"/>\n</nodes>\n")).unwrap();
    std::fs::write(scen.join("road.edg.xml"), "<edges>\n    <edge id=\"ab\" from=\"a\" to=\"b\" numLanes=\"1\" width=\"3.2\" speed=\"30\"/>\n</edges>\n").unwrap();
    let o = Command::new("netconvert")
        .current_dir(&scen)
        .args([
            "--node-files",
            "road.nod.xml",
            "--edge-files",
            "road.edg.xml",
            "--offset.disable-normalization",
            "true",
            "--no-turnarounds",
            "true",
            "-o",
            "road.net.xml",
        ])
        .output()
        .expect("netconvert (apt-get install sumo)");
    assert!(
        o.status.success(),
        "netconvert: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::write(
        scen.join("road.rou.xml"),
        format!("<routes>\n{routes}\n</routes>\n"),
    )
    .unwrap();
    std::fs::write(
        scen.join("road.sumocfg"),
        r#"<configuration>
    <input>
        <net-file value="road.net.xml"/>
        <route-files value="road.rou.xml"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="600"/>
        <step-length value="0.1"/>
    </time>
</configuration>
"#,
    )
    .unwrap();
    scen
}

/// An FCD time step: the time and each vehicle's (x, speed).
type FcdStep = (f64, HashMap<String, (f64, f64)>);

/// Per FCD time step, each vehicle's (x, speed).
fn fcd_tracks(fcd: &str) -> Vec<FcdStep> {
    let mut out: Vec<FcdStep> = Vec::new();
    for line in fcd.lines() {
        let attr = |k: &str| {
            line.split(&format!(" {k}=\""))
                .nth(1)
                .and_then(|r| r.split('"').next())
        };
        let l = line.trim_start();
        if l.starts_with("<timestep") {
            out.push((attr("time").unwrap().parse().unwrap(), HashMap::new()));
        } else if l.starts_with("<vehicle") {
            let (x, v) = (
                attr("x").unwrap().parse().unwrap(),
                attr("speed").unwrap().parse().unwrap(),
            );
            out.last_mut()
                .unwrap()
                .1
                .insert(attr("id").unwrap().to_owned(), (x, v));
        }
    }
    out
}

#[test]
fn a_krauss_car_behind_a_braking_ego_brakes_too() {
    // One lane, so nobody can overtake: a 10 m/s leader 150 m ahead, the ego (20 m/s) behind
    // it, and a 20 m/s Krauss car departing 1.5 s after the ego, 30 m behind it. The ego has to
    // slow to the leader's speed; the Krauss car sees the ego and slows down with it.
    let d = tempfile::tempdir().unwrap();
    let scen = one_lane_road(
        d.path(),
        1500.0,
        r#"    <vType id="ego" length="4.50" width="1.80" minGap="2.50" speedFactor="1" speedDev="0"/>
    <vType id="slow" length="4.50" width="1.80" minGap="2.50" maxSpeed="10" speedFactor="1" speedDev="0" sigma="0"/>
    <vType id="follower" length="4.50" width="1.80" minGap="2.50" maxSpeed="20" speedFactor="1" speedDev="0" sigma="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <route id="ego" edges="ab"/>
    <vehicle id="leader" type="slow" route="ego" depart="0" departPos="150" departSpeed="10"/>
    <vehicle id="follower" type="follower" route="ego" depart="1.5" departPos="5" departSpeed="20"/>"#,
    );
    let out = d.path().join("out");
    riskfield(
        &[
            "sumo",
            "run",
            "--fcd-all",
            "--params",
            PATH,
            "--max-time",
            "45",
            "--seed",
            "3",
        ],
        &scen,
        &out,
    );
    let r = &common::summary_rows(&out)[0];
    assert_eq!(
        (
            r["sumo_collisions"].as_str(),
            r["collisions_ego"].as_str(),
            r["run_collision_records"].as_str()
        ),
        ("0", "0", "0"),
        "{r:?}"
    );
    let collisions = std::fs::read_to_string(out.join("runs/run-00000/collision.xml")).unwrap();
    assert!(!collisions.contains("<collision "), "{collisions}");
    // SUMO's own record of every vehicle.
    let tracks = fcd_tracks(&std::fs::read_to_string(out.join("runs/run-00000/fcd.xml")).unwrap());
    // (time, ego's (x, speed), follower's (x, speed)) while both are on the road.
    type Pair = (f64, (f64, f64), (f64, f64));
    let both: Vec<Pair> = tracks
        .iter()
        .filter_map(|(t, m)| Some((*t, *m.get("d00000")?, *m.get("follower")?)))
        .collect();
    assert!(
        both.len() > 300,
        "the ego and the follower shared the road for {} steps only",
        both.len()
    );
    for (t, e, f) in &both {
        assert!(
            f.0 < e.0 - 4.5,
            "t = {t}: the follower (x {}) is not behind the ego (x {})",
            f.0,
            e.0
        );
    }
    let (t_min, _, f_min) = both
        .iter()
        .min_by(|a, b| a.2 .1.total_cmp(&b.2 .1))
        .unwrap();
    let ego_then = both.iter().find(|(t, ..)| t == t_min).unwrap().1;
    assert!(
        f_min.1 < 13.0,
        "the follower never slowed below 13 m/s (min {} at t = {t_min})",
        f_min.1
    );
    assert!(
        both.iter().any(|(_, _, f)| f.1 > 19.0),
        "the follower never drove at its desired 20 m/s"
    );
    // The ego braked first: it was itself slow when the follower was slowest.
    assert!(
        ego_then.1 < 14.0,
        "ego at {} m/s when the follower was slowest",
        ego_then.1
    );
    eprintln!(
        "follower slowest {:.2} m/s at t = {t_min} (ego {:.2} m/s, {:.1} m ahead)",
        f_min.1,
        ego_then.1,
        ego_then.0 - f_min.0
    );
}

#[test]
fn a_paper_ego_without_an_obstacle_term_hits_a_tire_and_it_counts_as_an_obstacle() {
    // B = 0: nothing in the risk field about the tires; the ego drives over the first one.
    let d = tempfile::tempdir().unwrap();
    riskfield(
        &[
            "sumo",
            "run",
            "--no-fcd",
            "--risk",
            "paper",
            "--params",
            "0.544,0,0,1.416,40.782",
            "--max-time",
            "40",
            "--seed",
            "1",
        ],
        &scenarios().join("night-course"),
        d.path(),
    );
    let r = &common::summary_rows(d.path())[0];
    assert!(
        num(r, "collisions_obstacle") >= 1.0 && num(r, "geometric_collisions") >= 1.0,
        "{r:?}"
    );
    // Its front into a tire standing in its lane.
    assert!(num(r, "collisions_obstacle_rear_end") >= 1.0, "{r:?}");
    assert_eq!(
        num(r, "collisions_obstacle"),
        num(r, "collisions_obstacle_rear_end")
            + num(r, "collisions_obstacle_front")
            + num(r, "collisions_obstacle_side")
    );
    assert_eq!(
        (
            r["collisions_vehicle"].as_str(),
            r["collisions_ego"].as_str()
        ),
        ("0", "0"),
        "{r:?}"
    );
    assert_eq!(
        num(r, "sumo_collisions"),
        num(r, "collisions_obstacle"),
        "{r:?}"
    );
}

#[test]
fn a_paper_ego_rear_ending_the_leader_is_a_vehicle_rear_end_only() {
    let d = tempfile::tempdir().unwrap();
    riskfield(
        &[
            "sumo",
            "run",
            "--no-fcd",
            "--risk",
            "paper",
            "--params",
            PAPER,
            "--depart",
            "12",
            "--max-time",
            "40",
            "--seed",
            "1",
        ],
        &scenarios().join("night-course-traffic"),
        d.path(),
    );
    let r = &common::summary_rows(d.path())[0];
    assert!(num(r, "collisions_vehicle_rear_end") >= 1.0, "{r:?}");
    assert_eq!(
        num(r, "collisions_vehicle"),
        num(r, "collisions_vehicle_rear_end"),
        "{r:?}"
    );
    assert_eq!(
        (
            r["collisions_obstacle"].as_str(),
            r["collisions_ego"].as_str(),
            r["sumo_ego_contacts"].as_str()
        ),
        ("0", "0", "0"),
        "{r:?}"
    );
}

#[test]
fn egos_that_do_not_see_each_other_rear_end_and_it_counts_as_an_ego_contact() {
    // Two path egos 3 s apart behind the 10 m/s leader. With --independent each sees only
    // SUMO's traffic: the second keeps its gap to the leader, not to the first ego between
    // them. By default `sumo run` lets them see each other, and then nobody touches.
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("drivers.csv");
    std::fs::write(
        &csv,
        format!("id,A,B,C,D,E,F\nfirst,{PATH}\nsecond,{PATH}\n"),
    )
    .unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "sumo",
            "run",
            "--no-fcd",
            "--drivers",
            csv.to_str().unwrap(),
            "--egos-per-run",
            "2",
            "--depart",
            "12",
            "--spacing",
            "3",
            "--max-time",
            "45",
            "--seed",
            "1",
            // At the 20 m/s this scene was set up for (the night course's limit is 25 m/s).
            "--target-speed",
            "20",
        ];
        args.extend_from_slice(extra);
        riskfield(&args, &scenarios().join("night-course-traffic"), out);
        common::summary_rows(out)
    };
    let rows = run(&d.path().join("alone"), &["--independent"]);
    let (first, second) = (&rows[0], &rows[1]);
    for r in [first, second] {
        assert!(num(r, "collisions_ego") >= 1.0, "{r:?}");
        assert_eq!(
            num(r, "collisions_ego"),
            num(r, "sumo_ego_contacts"),
            "{r:?}"
        );
        assert_eq!(r["collisions_obstacle"], "0", "{r:?}");
    }
    assert!(num(second, "collisions_ego_rear_end") >= 1.0, "{second:?}");
    assert_eq!(
        first["collisions_vehicle"], "0",
        "the first ego keeps its distance to the leader: {first:?}"
    );
    for r in run(&d.path().join("together"), &[]) {
        assert_eq!(
            (r["sumo_collisions"].as_str(), r["collisions_ego"].as_str()),
            ("0", "0"),
            "egos that see each other: {r:?}"
        );
        assert!(num(&r, "following_steps") > 100.0, "{r:?}");
    }
}

#[test]
fn an_overtaking_krauss_car_changes_lanes_and_does_not_depart_from_them() {
    // Behind the 10 m/s leader, Krauss (SL2015 lane changes under sublanes) overtakes in the left lane and comes back.
    let d = tempfile::tempdir().unwrap();
    riskfield(
        &[
            "sumo",
            "compare",
            "--models",
            "krauss",
            "--drivers",
            "1",
            "--depart",
            "12",
            "--max-time",
            "60",
        ],
        &scenarios().join("night-course-traffic"),
        d.path(),
    );
    let r = &common::summary_rows(&d.path().join("krauss"))[0];
    assert!(num(r, "lane_changes") >= 2.0, "{r:?}");
    assert_eq!(
        (
            r["lane_departures"].as_str(),
            r["lane_departure_time"].as_str(),
            r["max_lane_excursion"].as_str()
        ),
        ("0", "0.0", "0.0"),
        "{r:?}"
    );
    assert_eq!(r["road_departures"], "0", "{r:?}");
    let md = std::fs::read_to_string(d.path().join("compare.md")).unwrap();
    assert!(md.contains("| lane_changes |"), "{md}");
}

#[test]
fn a_path_ego_finishes_at_the_end_of_a_one_lane_road() {
    let d = tempfile::tempdir().unwrap();
    let scen = one_lane_road(
        d.path(),
        300.0,
        r#"    <vType id="ego" length="4.50" width="1.80" minGap="2.50" speedFactor="1" speedDev="0"/>
    <route id="ego" edges="ab"/>"#,
    );
    let out = d.path().join("out");
    riskfield(
        &[
            "sumo",
            "run",
            "--no-fcd",
            "--params",
            PATH,
            "--max-time",
            "60",
            "--seed",
            "2",
        ],
        &scen,
        &out,
    );
    let r = &common::summary_rows(&out)[0];
    assert_eq!(
        (
            r["finished"].as_str(),
            r["lane_departures"].as_str(),
            r["lane_changes"].as_str()
        ),
        ("true", "0", "0"),
        "{r:?}"
    );
    let t = num(r, "time_to_finish");
    assert!(
        (12.0..20.0).contains(&t),
        "290 m at about 20 m/s took {t} s"
    );
}
