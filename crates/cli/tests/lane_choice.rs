//! Lane choice of `path` egos against the real SUMO, on a two-lane straight built with
//! netconvert: overtaking a slow car and returning right (and the same driver keeping its
//! lane with `--lane-choice off`); waiting behind a tire or a parked car beside a dense flow
//! of faster cars without cutting in front of one or running into it (no contact, no
//! emergency stop of SUMO's drivers), then pulling out round it in the first gap, and without
//! leaving the road.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// A 2 km, two-lane straight (3.2 m lanes, 33.3 m/s) with route `ego` and vType `ego`, the
/// extra `routes` XML, and a sumocfg ending at `end`.
fn two_lane_road(dir: &Path, routes: &str, end: f64) -> PathBuf {
    common::straight_road(dir, 2000.0, 2, 33.3);
    std::fs::write(
        dir.join("r.rou.xml"),
        format!(
            r#"<routes>
    <vType id="ego" length="4.5" width="1.8" maxSpeed="40"/>
    <vType id="slow" length="4.5" width="1.8" maxSpeed="10" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <vType id="fast" length="4.5" width="1.8" maxSpeed="25" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <vType id="tire" length="0.3" width="0.3" minGap="0"/>
    <route id="ego" edges="ab"/>
{routes}
</routes>
"#
        ),
    )
    .unwrap();
    let cfg = dir.join("s.sumocfg");
    std::fs::write(&cfg, format!("<configuration>\n<input><net-file value=\"n.net.xml\"/><route-files value=\"r.rou.xml\"/></input>\n<time><end value=\"{end}\"/></time>\n</configuration>\n")).unwrap();
    cfg
}

/// The `human` population's median driver under `path` (A..F; C at the population's floor).
const MEDIAN: &str = "0.544,35,0.2,1.416,40.782,0.85";

/// Runs one ego through the scenario in `dir` and returns its summary row (header -> value)
/// and the run folder.
fn run(dir: &Path, extra: &[&str]) -> (std::collections::HashMap<String, String>, PathBuf) {
    let out = dir.join(format!(
        "out{}",
        extra.join("").replace(['-', ' ', '/'], "")
    ));
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(dir.join("s.sumocfg"))
        .args([
            "--params",
            MEDIAN,
            "--seed",
            "3",
            "--depart-pos",
            "20",
            "--fcd-all",
        ])
        // At 20 m/s unless a test says otherwise: the speed these manoeuvres were set up for
        // (the road's limit is 33.3 m/s; tests/desired_speed.rs tests the desired speed).
        .args(if extra.contains(&"--target-speed") {
            &[][..]
        } else {
            &["--target-speed", "20"][..]
        })
        .args(extra)
        .arg("--out")
        .arg(&out)
        .env("SUMO_HOME", common::sumo_home())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "riskfield sumo run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let row = common::summary_rows(&out).into_iter().next().unwrap();
    (row, out.join("runs/run-00000"))
}

/// Every `<collision .../>` SUMO recorded in a run.
fn collisions(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("collision.xml"))
        .unwrap()
        .lines()
        .filter(|l| l.trim_start().starts_with("<collision "))
        .map(str::to_owned)
        .collect()
}

/// `(time, x, lane, speed)` of vehicle `id` from the run's FCD output.
fn track(run: &Path, id: &str) -> Vec<(f64, f64, String, f64)> {
    let text = std::fs::read_to_string(run.join("fcd.xml")).unwrap();
    let attr = |l: &str, k: &str| {
        l.split(&format!(" {k}=\""))
            .nth(1)
            .and_then(|r| r.split('"').next())
            .map(str::to_owned)
    };
    let mut t = 0.0;
    let mut out = Vec::new();
    for l in text.lines() {
        if let Some(v) = attr(l, "time").filter(|_| l.contains("<timestep")) {
            t = v.parse().unwrap();
        } else if l.contains("<vehicle ") && attr(l, "id").as_deref() == Some(id) {
            out.push((
                t,
                attr(l, "x").unwrap().parse().unwrap(),
                attr(l, "lane").unwrap_or_default(),
                attr(l, "speed").unwrap().parse().unwrap(),
            ));
        }
    }
    out
}

/// `(time, y)` of vehicle `id`'s front bumper from the run's FCD output (the road runs
/// along x: y is its lateral position).
fn lateral(run: &Path, id: &str) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(run.join("fcd.xml")).unwrap();
    let attr = |l: &str, k: &str| {
        l.split(&format!(" {k}=\""))
            .nth(1)
            .and_then(|r| r.split('"').next())
            .map(|v| v.parse::<f64>().unwrap())
    };
    let mut t = 0.0;
    let mut out = Vec::new();
    for l in text.lines() {
        if l.contains("<timestep") {
            t = attr(l, "time").unwrap();
        } else if l.contains("<vehicle ") && l.contains(&format!(" id=\"{id}\"")) {
            out.push((t, attr(l, "y").unwrap()));
        }
    }
    out
}

#[test]
fn an_ego_overtakes_a_slow_car_and_returns_to_the_right_lane() {
    let d = tempfile::tempdir().unwrap();
    two_lane_road(
        d.path(),
        r#"    <vehicle id="slow" type="slow" route="ego" depart="0" departLane="0" departPos="150" departSpeed="10"/>"#,
        200.0,
    );
    let (row, run_dir) = run(d.path(), &["--max-time", "200"]);
    assert_eq!(row["finished"], "true", "{row:?}");
    assert!(
        collisions(&run_dir).is_empty(),
        "{:?}",
        collisions(&run_dir)
    );
    let me = track(&run_dir, "d00000");
    let slow = track(&run_dir, "slow");
    let ahead_at = |t: f64| {
        let x = |tr: &[(f64, f64, String, f64)]| {
            tr.iter().find(|p| (p.0 - t).abs() < 1e-6).map(|p| p.1)
        };
        Some(x(&me)? > x(&slow)?)
    };
    // It passed the slow car: behind it at first, ahead of it later.
    let first = me.first().unwrap().0;
    assert_eq!(ahead_at(first), Some(false));
    let passed = me
        .iter()
        .find(|p| ahead_at(p.0) == Some(true))
        .map(|p| p.0)
        .expect("the ego gets past the slow car");
    // In the left lane while passing, back in the right lane afterwards.
    let lane_at = |t: f64| {
        me.iter()
            .find(|p| (p.0 - t).abs() < 1e-6)
            .map(|p| p.2.clone())
            .unwrap()
    };
    assert_eq!(lane_at(passed), "ab_1", "passing on the left");
    assert_eq!(
        me.last().unwrap().2,
        "ab_0",
        "back in the right lane at the end: {:?}",
        me.last()
    );
    // It did not crawl behind it for long: well above the slow car's 10 m/s on average.
    let mean_v = me.iter().map(|p| p.3).sum::<f64>() / me.len() as f64;
    assert!(mean_v > 14.0, "mean speed {mean_v}");
    assert!(row["lane_changes"].parse::<u32>().unwrap() >= 2, "{row:?}");
    assert_eq!(row["road_departures"], "0", "{row:?}");
    // Each change takes seconds, near people's lateral speeds (0.5-1 m/s): the centre's sway
    // as the metrics measure it, and the front bumper's lateral track in SUMO's FCD (which
    // also swings with the heading). A change that was a jump of the target swung across at
    // 2.0 m/s (front bumper 2.2) in 3.0-3.1 s here; it now takes 3.6-3.9 s at 1.46 m/s at
    // most (2.7-3.4 s at 1.96-2.13 m/s against 3.6-4.9 s at 1.19-1.46 over seeds 3-6; the
    // model guide's "How a change proceeds").
    let num = |k: &str| row[k].parse::<f64>().unwrap();
    assert!(num("max_lane_change_lateral_speed") <= 1.5, "{row:?}");
    assert!(num("min_lane_change_time") >= 3.3, "{row:?}");
    let y = lateral(&run_dir, "d00000");
    let fastest = y
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).abs() / (w[1].0 - w[0].0))
        .fold(0.0, f64::max);
    assert!(fastest <= 1.8, "front bumper across at {fastest} m/s");
    // One slower vehicle passed, no collision on either side.
    assert_eq!(row["overtakes"], "1", "{row:?}");
    assert_eq!(
        (
            row["collisions_caused"].as_str(),
            row["collisions_suffered"].as_str()
        ),
        ("0", "0"),
        "{row:?}"
    );

    // Without lane choice the same driver queues behind it.
    let (off, off_dir) = run(d.path(), &["--max-time", "200", "--lane-choice", "off"]);
    let me = track(&off_dir, "d00000");
    assert!(me.iter().all(|p| p.2 == "ab_0"), "kept its lane");
    assert_eq!(off["lane_changes"], "0", "{off:?}");
    assert_eq!(off["overtakes"], "0", "{off:?}");
}

#[test]
fn a_slow_ego_makes_its_follower_brake_and_is_hit_from_behind_by_one_that_cannot() {
    let d = tempfile::tempdir().unwrap();
    // The ego drives 8 m/s in the right lane; a 25 m/s car that does not change lanes comes
    // up behind it and brakes (Krauss, decel 4.5 m/s²).
    two_lane_road(
        d.path(),
        r#"    <vehicle id="follower" type="fast" route="ego" depart="6" departLane="0" departPos="0" departSpeed="25"/>"#,
        120.0,
    );
    let (row, run_dir) = run(
        d.path(),
        &[
            "--max-time",
            "100",
            "--target-speed",
            "8",
            "--lane-choice",
            "off",
        ],
    );
    assert!(
        collisions(&run_dir).is_empty(),
        "{:?}",
        collisions(&run_dir)
    );
    let follower = track(&run_dir, "follower");
    let slowest = follower.iter().map(|p| p.3).fold(f64::INFINITY, f64::min);
    assert!(
        slowest < 10.0,
        "the follower slowed to the ego's speed: {slowest}"
    );
    let decel: f64 = row["max_follower_decel"].parse().unwrap();
    assert!(
        decel > 1.0 && decel <= 4.5 + 1e-9,
        "max_follower_decel {decel}: {row:?}"
    );
    assert_eq!(row["overtakes"], "0", "{row:?}");

    // A car that can brake at 1 m/s² and believes the ego brakes at 0.1 m/s² at most (the
    // ego's vType says so) keeps too short a gap: when the ego brakes from 15 to 2 m/s behind
    // a crawling car, it runs into the ego from behind. SUMO names it the collider: a
    // collision the ego suffered, not one it caused. (The crawler starts 1.3 km on: SUMO
    // inserts the ego only with room to stop at 0.1 m/s².)
    let d = tempfile::tempdir().unwrap();
    two_lane_road(
        d.path(),
        r#"    <vType id="meek" length="4.5" width="1.8" maxSpeed="40" decel="0.1" emergencyDecel="0.1"/>
    <vType id="weak" length="4.5" width="1.8" maxSpeed="25" speedDev="0" decel="1" emergencyDecel="1" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <vType id="crawl" length="4.5" width="1.8" maxSpeed="2" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <vehicle id="crawler" type="crawl" route="ego" depart="0" departLane="0" departPos="1300" departSpeed="2"/>
    <vehicle id="rammer" type="weak" route="ego" depart="8" departLane="0" departPos="0" departSpeed="20"/>"#,
        130.0,
    );
    let (row, run_dir) = run(
        d.path(),
        &[
            "--max-time",
            "110",
            "--target-speed",
            "15",
            "--lane-choice",
            "off",
            "--vtype",
            "meek",
        ],
    );
    let records = collisions(&run_dir);
    let hit_from_behind = records
        .iter()
        .any(|l| l.contains("collider=\"rammer\"") && l.contains("victim=\"d00000\""));
    assert!(hit_from_behind, "{records:?}");
    assert_eq!(row["collisions_suffered"], "1", "{row:?}");
    assert_eq!(row["collisions_caused"], "0", "{row:?}");
}

/// SUMO's emergency stops in a run (its statistic output): a driver of SUMO's that had to
/// brake harder than its `decel` allows.
fn emergency_stops(run: &Path) -> u32 {
    let stat = std::fs::read_to_string(run.join("statistic.xml")).unwrap();
    stat.split("emergencyStops=\"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

#[test]
fn an_ego_waits_behind_a_tire_beside_a_dense_flow_and_pulls_out_round_it_in_the_first_gap() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // A tire in the right lane 300 m on; a dense flow of 25 m/s cars in the left lane (one
    // every 2 s, far too close to merge between) for the first 60 s, then one every 12 s. The
    // tire leaves no room beside it inside the 3.2 m lane for a 1.8 m car (1.05 m each side).
    two_lane_road(
        d,
        r#"    <vehicle id="tire" type="tire" route="ego" depart="0" departLane="0" departPos="320" departSpeed="0"><stop lane="ab_0" endPos="320" duration="100000"/></vehicle>
    <flow id="dense" type="fast" route="ego" begin="0" end="60" period="2" departLane="1" departSpeed="25"/>
    <flow id="sparse" type="fast" route="ego" begin="60" end="300" period="12" departLane="1" departSpeed="25"/>"#,
        300.0,
    );
    let (row, run_dir) = run(d, &["--max-time", "280"]);
    let me = track(&run_dir, "d00000");
    assert!(
        track(&run_dir, "tire")
            .iter()
            .all(|p| (p.1 - 320.0).abs() < 0.5 && p.2 == "ab_0"),
        "the tire stands in the right lane"
    );
    assert!(
        !track(&run_dir, "tire").is_empty(),
        "the tire is in the simulation"
    );
    assert!(
        collisions(&run_dir).is_empty(),
        "no contact with the tire or a car: {:?}",
        collisions(&run_dir)
    );
    assert_eq!(row["geometric_collisions"], "0", "{row:?}");
    // It never merged into the dense flow, and it waited behind the tire for it: stopped
    // (below 0.5 m/s) with its front at least 3 m short of the tire (room to pull out)
    // while the flow passed. FCD gives the front bumper; the tire's rear is at 319.7 m.
    let first_left = me.iter().find(|p| p.2 == "ab_1").map(|p| p.0);
    assert!(
        first_left.is_some_and(|t| t > 55.0),
        "no merge into the dense flow (first in the left lane at {first_left:?} s)"
    );
    let waiting: Vec<_> = me.iter().filter(|p| p.0 > 25.0 && p.0 < 55.0).collect();
    assert!(
        !waiting.is_empty() && waiting.iter().all(|p| p.3 < 0.5 && p.1 < 319.7 - 3.0),
        "waits 3 m or more short of the tire: {:?}",
        waiting.first()
    );
    // The last dense car passes the tire at about 71 s; the first gap behind it opens at
    // once (the next car is 300 m back). The driver pulls out from its stop into that gap and
    // is past the tire within 15 s of it, then back in the right lane, and finishes.
    let past = me.iter().find(|p| p.1 > 330.0).map(|p| p.0);
    assert!(
        past.is_some_and(|t| t < 86.0),
        "past the tire by 86 s (at {past:?} s)"
    );
    assert!(
        row["pull_outs"].parse::<u32>().unwrap() >= 1,
        "it pulled out from its stop: {row:?}"
    );
    assert_eq!(row["finished"], "true", "{row:?}");
    assert!(
        me.iter().filter(|p| p.1 > 450.0).all(|p| p.2 == "ab_0"),
        "back in the right lane once past"
    );
    assert_eq!(row["road_departures"], "0", "it stays on the road: {row:?}");
    // SUMO's own drivers never had to brake hard for it, neither while it waited nor while it
    // pulled out in front of the next car (their emergency stops are counted in the statistic
    // output).
    assert_eq!(emergency_stops(&run_dir), 0);
}

#[test]
fn an_ego_pulls_out_round_a_parked_car_once_the_flow_beside_it_thins() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // A car halted by a stop in the right lane 400 m on; a dense flow in the left lane for
    // 60 s, then one car every 12 s.
    two_lane_road(
        d,
        r#"    <vType id="car" length="4.5" width="1.8"/>
    <vehicle id="parked" type="car" route="ego" depart="0" departLane="0" departPos="400" departSpeed="0"><stop lane="ab_0" endPos="400" duration="100000"/></vehicle>
    <flow id="dense" type="fast" route="ego" begin="0" end="60" period="2" departLane="1" departSpeed="25"/>
    <flow id="sparse" type="fast" route="ego" begin="60" end="300" period="12" departLane="1" departSpeed="25"/>"#,
        300.0,
    );
    let (row, run_dir) = run(d, &["--max-time", "250"]);
    assert!(
        collisions(&run_dir).is_empty(),
        "no contact (SUMO's rectangles): {:?}",
        collisions(&run_dir)
    );
    let me = track(&run_dir, "d00000");
    let first_left = me.iter().find(|p| p.2 == "ab_1").map(|p| p.0);
    assert!(
        first_left.is_some_and(|t| t > 55.0),
        "no merge into the dense flow (first in the left lane at {first_left:?} s)"
    );
    let past = me.iter().find(|p| p.1 > 410.0).map(|p| p.0);
    assert!(
        past.is_some_and(|t| t < 100.0),
        "past the parked car by 100 s (at {past:?} s)"
    );
    assert!(row["pull_outs"].parse::<u32>().unwrap() >= 1, "{row:?}");
    assert_eq!(row["finished"], "true", "{row:?}");
    assert_eq!(row["road_departures"], "0", "{row:?}");
    assert_eq!(emergency_stops(&run_dir), 0);
}

#[test]
fn an_ego_stops_for_a_parked_car_it_cannot_pass_instead_of_driving_into_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // A car halted by a stop in the right lane 400 m on, and a dense flow of 25 m/s cars in
    // the left lane (one every 2 s) the whole time: the ego can neither change lanes nor
    // swerve round it. The `human` median driver brakes late for a car at rest (F = 0.85
    // against C = 0.2); the emergency-braking reflex stops it short. Before it (and the
    // halted car in F's term), it hit the parked car at 20 m/s, or went round it on the verge.
    two_lane_road(
        d,
        r#"    <vType id="car" length="4.5" width="1.8"/>
    <vehicle id="parked" type="car" route="ego" depart="0" departLane="0" departPos="400" departSpeed="0"><stop lane="ab_0" endPos="400" duration="100000"/></vehicle>
    <flow id="dense" type="fast" route="ego" begin="0" end="120" period="2" departLane="1" departSpeed="25"/>"#,
        120.0,
    );
    for lc in ["on", "off"] {
        let (row, run_dir) = run(d, &["--max-time", "100", "--lane-choice", lc]);
        assert!(
            collisions(&run_dir).is_empty(),
            "lane choice {lc}: no contact: {:?}",
            collisions(&run_dir)
        );
        assert_eq!(
            row["geometric_collisions"], "0",
            "lane choice {lc}: {row:?}"
        );
        assert_eq!(row["road_departures"], "0", "lane choice {lc}: {row:?}");
        assert_eq!(row["finished"], "false", "it waits: {row:?}");
        let me = track(&run_dir, "d00000");
        let last = me.last().unwrap();
        assert!(
            last.2 == "ab_0" && last.1 > 370.0 && last.1 < 395.5 && last.3 < 0.5,
            "lane choice {lc}: it waits behind the parked car: {last:?}"
        );
        let brakes: u32 = row["emergency_brakes"].parse().unwrap();
        assert!(brakes >= 1, "lane choice {lc}: the reflex braked: {row:?}");
    }
    // Without the reflex the same driver runs into it.
    let (_, run_dir) = run(
        d,
        &[
            "--max-time",
            "100",
            "--lane-choice",
            "off",
            "--emergency-braking",
            "off",
        ],
    );
    assert!(
        collisions(&run_dir)
            .iter()
            .any(|c| c.contains("victim=\"parked\"")),
        "without emergency braking the median driver hits it"
    );
}
