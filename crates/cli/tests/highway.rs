//! A second scenario on a network this project did not draw: Debian sumo-tools' `highway`
//! (three lanes and an on-ramp), turned into `sumo-scenarios/highway/` by
//! `scripts/make-highway-scenario.sh` (which `scripts/setup.sh` runs). Path egos drive it among
//! SUMO's fast and slow cars, trucks and merging ramp traffic, with real SUMO.

use std::path::{Path, PathBuf};
use std::process::Command;

const NET: &str = "/usr/share/sumo/tools/game/highway/highway.net.xml";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The scenario folder, generated from the installed network if setup has not done it yet.
/// `None` (the test skips) only when sumo-tools' network file is absent.
fn scenario() -> Option<PathBuf> {
    if !Path::new(NET).is_file() {
        eprintln!("SKIPPED: {NET} is absent (apt-get install sumo-tools, or run scripts/setup.sh)");
        return None;
    }
    let dir = root().join("sumo-scenarios/highway");
    if !dir.join("highway.sumocfg").is_file() {
        let o = Command::new(root().join("scripts/make-highway-scenario.sh"))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "make-highway-scenario.sh: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    Some(dir)
}

#[test]
fn the_generator_builds_the_scenario_from_the_installed_network() {
    if !Path::new(NET).is_file() {
        eprintln!("SKIPPED: {NET} is absent (apt-get install sumo-tools, or run scripts/setup.sh)");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(root().join("scripts/make-highway-scenario.sh"))
        .arg(d.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(d.path().join("highway.net.xml")).unwrap(),
        std::fs::read(NET).unwrap(),
        "the network is the installed one"
    );
    let routes = std::fs::read_to_string(d.path().join("highway.rou.xml")).unwrap();
    for needle in [
        r#"<vType id="ego""#,
        r#"<route id="ego""#,
        r#"<route id="ramp""#,
        r#"<flow id="fast""#,
        r#"<flow id="slow""#,
        r#"<flow id="truck""#,
        r#"<flow id="ramp""#,
    ] {
        assert!(routes.contains(needle), "no {needle} in {routes}");
    }
    // SUMO loads it on its own (200 s, no error).
    let o = Command::new("sumo")
        .arg("-c")
        .arg(d.path().join("highway.sumocfg"))
        .args(["--end", "200", "--no-step-log"])
        .output()
        .unwrap();
    assert!(
        o.status.success() && !String::from_utf8_lossy(&o.stderr).contains("Error"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn path_egos_drive_the_highway_without_sumo_errors_and_keep_time_gaps() {
    let Some(scen) = scenario() else { return };
    let d = tempfile::tempdir().unwrap();
    let drivers = d.path().join("drivers.csv");
    std::fs::write(
        &drivers,
        "id,A,B,C,D,E,F\na,0.544,50,0.05,1.416,40.782,5\nb,0.544,50,0.05,1.416,40.782,2\n",
    )
    .unwrap();
    let out = d.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(&scen)
        .arg("--drivers")
        .arg(&drivers)
        .args([
            "--egos-per-run",
            "2",
            "--spacing",
            "10",
            "--target-speed",
            "30",
            "--depart",
            "30",
            "--max-time",
            "100",
            "--ssm",
            "--no-fcd",
            "--seed",
            "1",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let log = std::fs::read_to_string(out.join("runs/run-00000/worker.log")).unwrap();
    assert!(!log.contains("Error"), "{log}");
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<std::collections::HashMap<&str, &str>> = lines
        .map(|l| head.iter().copied().zip(l.split(',')).collect())
        .collect();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(
            (r["status"], r["finished"], r["run_teleports"]),
            ("ok", "true", "0"),
            "{r:?}"
        );
        // Behind trucks and slow cars in the right lane: time gaps are recorded.
        let following: u64 = r["following_steps"].parse().unwrap();
        assert!(following > 100, "followed for {following} steps: {r:?}");
        let (med, p05): (f64, f64) = (
            r["median_time_gap"].parse().unwrap(),
            r["p05_time_gap"].parse().unwrap(),
        );
        assert!(med > 1.0 && p05 > 0.5, "time gaps {med} / {p05}: {r:?}");
        assert_eq!(
            (r["collisions_vehicle"], r["collisions_ego"]),
            ("0", "0"),
            "{r:?}"
        );
        assert!(!r["ttc_below_1_5s"].is_empty(), "{r:?}");
    }
}

/// The faults issue 21's highway run showed (`population --drivers 4 --egos-per-run 1
/// --max-time 200 --seed 3`): each ego emergency-stopped at one or two lane ends into the
/// junctions at x 1212 and 1491 (SUMO's "performs emergency stop at the end of lane ... for
/// unknown reasons": the drive items of the ego's last action step had run out), and the
/// exported course zig-zagged through the 4-to-3-lane junction at x 1491, where the egos then
/// left the constant extent of the first edge's road (8 road departures in 8 runs). Now: no
/// emergency stop, no road departure, no collision, and the egos still change lanes. At
/// `--target-speed 30`, above the trucks' 23 and the slow cars' 25 m/s so that changing lanes
/// gains something (at 20 m/s, with the `human` phi of 10, none of the 4 changes lane). At 33
/// m/s and at the road's own limit (44.4 m/s on the first edge, the egos' desired speed by
/// SUMO's convention) 1 of these 4 drivers leaves the road for about 1 s, which is still open.
#[test]
fn path_egos_cross_the_highways_junctions_without_emergency_stops_or_road_departures() {
    let Some(scen) = scenario() else { return };
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["population", "--scenario"])
        .arg(&scen)
        .args([
            "--drivers",
            "4",
            "--egos-per-run",
            "1",
            "--max-time",
            "200",
            "--seed",
            "3",
            "--jobs",
            "2",
            "--target-speed",
            "30",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let mut changes = 0;
    for run in 0..4 {
        let dir = out.join(format!("runs/run-{run:05}"));
        let log = std::fs::read_to_string(dir.join("worker.log")).unwrap();
        assert!(!log.contains("emergency stop"), "run {run}: {log}");
        let stat = std::fs::read_to_string(dir.join("statistic.xml")).unwrap();
        assert!(
            stat.contains(r#"collisions="0" emergencyStops="0""#),
            "run {run}: {stat}"
        );
    }
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    for l in lines {
        let r: std::collections::HashMap<&str, &str> =
            head.iter().copied().zip(l.split(',')).collect();
        assert_eq!(
            (
                r["status"],
                r["finished"],
                r["road_departures"],
                r["sumo_collisions"]
            ),
            ("ok", "true", "0", "0"),
            "{r:?}"
        );
        changes += r["lane_changes"].parse::<u32>().unwrap();
    }
    assert!(changes >= 4, "{changes} lane changes in 4 drivers");
    // The paved road per station: beside the acceleration lane (x 1250-1491) it reaches a lane
    // further right than on the first edge; past the lane drop at x 1491 the left lane is gone.
    let road: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("road.json")).unwrap()).unwrap();
    let samples = road["samples"].as_array().unwrap();
    let at = |s: f64| {
        let x = samples
            .iter()
            .min_by(|a, b| {
                (a[0].as_f64().unwrap() - s)
                    .abs()
                    .total_cmp(&(b[0].as_f64().unwrap() - s).abs())
            })
            .unwrap();
        (x[1].as_f64().unwrap(), x[2].as_f64().unwrap())
    };
    let near = |a: f64, b: f64| (a - b).abs() < 0.05;
    let (l, r) = at(100.0);
    assert!(near(l, 8.0) && near(r, 1.6), "first edge: {l} / {r}");
    let (l, r) = at(1000.0);
    assert!(
        near(l, 8.0) && near(r, 4.8),
        "beside the acceleration lane: {l} / {r}"
    );
    let (l, r) = at(1500.0);
    assert!(
        near(l, 4.8) && near(r, 4.8),
        "past the lane drop: {l} / {r}"
    );
}
