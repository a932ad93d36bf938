//! Egos sharing one SUMO run, against the real SUMO, on a straight built with netconvert:
//! - `--ego-share` keeps each picked vehicle on the lane and route of its own flow (three
//!   flows on three lanes);
//! - the egos of a shared `population` run perceive each other and do not run into each
//!   other (`--blind-egos` shows that they would);
//! - an ego that finishes its route arrives in SUMO's tripinfo (not `vaporized`).

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A 1.5 km straight of `lanes` 3.2 m lanes (33.3 m/s) with route `ego`, vType `ego`, vType
/// `car` (20 m/s, no lane changes of its own), vType `slow` (10 m/s, keeps its lane), the
/// extra `routes` XML, and a sumocfg with tripinfo output ending at `end`.
fn road(dir: &Path, lanes: u32, routes: &str, end: f64) -> PathBuf {
    common::straight_road(dir, 1500.0, lanes, 33.3);
    std::fs::write(
        dir.join("r.rou.xml"),
        format!(
            r#"<routes>
    <vType id="ego" length="4.5" width="1.8" maxSpeed="40"/>
    <vType id="car" length="4.5" width="1.8" maxSpeed="20" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="0"/>
    <vType id="slow" length="4.5" width="1.8" maxSpeed="10" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <route id="ego" edges="ab"/>
{routes}
</routes>
"#
        ),
    )
    .unwrap();
    let cfg = dir.join("s.sumocfg");
    std::fs::write(&cfg, format!("<configuration>\n<input><net-file value=\"n.net.xml\"/><route-files value=\"r.rou.xml\"/></input>\n<time><end value=\"{end}\"/></time>\n<output><tripinfo-output value=\"tripinfo.xml\"/></output>\n</configuration>\n")).unwrap();
    cfg
}

/// The `human` population's median driver under `path` (A..F).
const MEDIAN: &str = "0.544,35,0.2,1.416,40.782,0.85";

fn riskfield(args: &[&str], cfg: &Path, out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(args)
        .arg("--scenario")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .env("SUMO_HOME", common::sumo_home())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "riskfield {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn attr(l: &str, k: &str) -> Option<String> {
    l.split(&format!(" {k}=\""))
        .nth(1)
        .and_then(|r| r.split('"').next())
        .map(str::to_owned)
}

/// Vehicle id -> its lanes over time, from the run's FCD output.
fn lanes_of(run: &Path) -> HashMap<String, Vec<String>> {
    let text = std::fs::read_to_string(run.join("fcd.xml")).unwrap();
    let mut out: HashMap<String, Vec<String>> = HashMap::new();
    for l in text.lines().filter(|l| l.contains("<vehicle ")) {
        out.entry(attr(l, "id").unwrap())
            .or_default()
            .push(attr(l, "lane").unwrap_or_default());
    }
    out
}

/// Vehicle id -> its `<tripinfo>` line, from the run's tripinfo output.
fn tripinfo(run: &Path) -> HashMap<String, String> {
    std::fs::read_to_string(run.join("tripinfo.xml"))
        .unwrap()
        .lines()
        .filter(|l| l.trim_start().starts_with("<tripinfo "))
        .map(|l| (attr(l, "id").unwrap(), l.to_owned()))
        .collect()
}

/// Every finished ego is an arrival of SUMO's at the route's end; none was vaporised.
fn assert_arrived(run: &Path, finished: &[String]) {
    let trips = tripinfo(run);
    assert!(!finished.is_empty());
    for id in finished {
        let t = trips
            .get(id)
            .unwrap_or_else(|| panic!("{id} has no tripinfo: {trips:?}"));
        // SUMO 1.15 writes `vaporized=""` for an arrival, `vaporized="traci"` for a removal.
        assert_eq!(attr(t, "vaporized").unwrap_or_default(), "", "{t}");
        let pos: f64 = attr(t, "arrivalPos").unwrap().parse().unwrap();
        assert!(
            attr(t, "arrival").unwrap().parse::<f64>().unwrap() > 0.0 && pos > 1490.0,
            "arrived at the route's end: {t}"
        );
    }
}

#[test]
fn ego_share_keeps_each_picked_vehicle_on_its_own_lane_and_they_arrive() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // Three flows, one per lane, of cars that never change lanes.
    let cfg = road(
        d,
        3,
        r#"    <flow id="c0" type="car" route="ego" begin="0" end="40" period="8" departLane="0" departSpeed="20"/>
    <flow id="c1" type="car" route="ego" begin="2" end="40" period="8" departLane="1" departSpeed="20"/>
    <flow id="c2" type="car" route="ego" begin="4" end="40" period="8" departLane="2" departSpeed="20"/>"#,
        200.0,
    );
    for choice in ["off", "on"] {
        let out = d.join(format!("share-{choice}"));
        riskfield(
            &[
                "sumo",
                "run",
                "--params",
                MEDIAN,
                "--vtype",
                "car",
                "--ego-share",
                "0.5",
                "--seed",
                "4",
                "--lane-choice",
                choice,
                "--fcd-all",
            ],
            &cfg,
            &out,
        );
        let rows = common::summary_rows(&out);
        let flows: std::collections::BTreeSet<&str> = rows
            .iter()
            .map(|r| r["id"].split('.').next().unwrap())
            .collect();
        assert_eq!(
            flows.len(),
            3,
            "egos from every lane's flow: {:?}",
            rows.iter().map(|r| &r["id"]).collect::<Vec<_>>()
        );
        let run = out.join("runs/run-00000");
        let lanes = lanes_of(&run);
        for r in &rows {
            let id = &r["id"];
            let own = format!("ab_{}", &id[1..2]);
            let seen = &lanes[id];
            // SUMO inserted it on its flow's lane, its first target; without lane choice it
            // keeps it to the end, with lane choice it may leave it by its own choice (keep
            // right, MOBIL's safety criterion), which takes more than the first second.
            let keep = if choice == "off" { seen.len() } else { 10 };
            assert!(
                seen.iter().take(keep).all(|l| *l == own),
                "--lane-choice {choice}: {id} left {own}: {seen:?}"
            );
            assert_eq!(r["finished"], "true", "{r:?}");
        }
        assert!(
            !std::fs::read_to_string(run.join("collision.xml"))
                .unwrap()
                .contains("<collision "),
            "--lane-choice {choice}: no collision"
        );
        let finished: Vec<String> = rows.iter().map(|r| r["id"].clone()).collect();
        assert_arrived(&run, &finished);
    }
}

#[test]
fn egos_of_a_shared_run_see_each_other_and_do_not_collide() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // Two slow cars side by side ahead of six egos departing 1 s apart: they cannot get past
    // and queue behind them.
    let cfg = road(
        d,
        2,
        r#"    <vehicle id="slow0" type="slow" route="ego" depart="0" departLane="0" departPos="150" departSpeed="10"/>
    <vehicle id="slow1" type="slow" route="ego" depart="0" departLane="1" departPos="150" departSpeed="10"/>"#,
        400.0,
    );
    let args = |blind: bool| {
        let mut a = vec![
            "population",
            "--drivers",
            "6",
            "--egos-per-run",
            "6",
            "--spacing",
            "1",
            "--seed",
            "2",
            "--max-time",
            "300",
            "--depart-pos",
            "20",
        ];
        if blind {
            a.push("--blind-egos");
        }
        a
    };
    let seeing = d.join("seeing");
    let line = riskfield(&args(false), &cfg, &seeing);
    let rs = common::summary_rows(&seeing);
    assert_eq!(rs.len(), 6);
    for r in &rs {
        assert_eq!(r["sumo_ego_contacts"], "0", "{r:?}");
        assert_eq!(r["sumo_collisions"], "0", "{r:?}");
        assert_eq!(r["run"], "run-00000", "nobody driven again alone: {r:?}");
    }
    assert!(
        line.contains("0 with a SUMO collision (0 with another ego;"),
        "{line}"
    );
    let finished: Vec<String> = rs
        .iter()
        .filter(|r| r["finished"] == "true")
        .map(|r| r["id"].clone())
        .collect();
    assert!(finished.len() >= 5, "{rs:?}");
    assert_arrived(&seeing.join("runs/run-00000"), &finished);

    // Blind to each other, the same drivers drive into each other, and the headline says so.
    let blind = d.join("blind");
    let line = riskfield(&args(true), &cfg, &blind);
    let contacts: u32 = common::summary_rows(&blind)
        .iter()
        .map(|r| r["sumo_ego_contacts"].parse::<u32>().unwrap())
        .sum();
    assert!(
        contacts > 0,
        "blind egos meet: {:?}",
        common::summary_rows(&blind)
    );
    assert!(
        !line.contains(" 0 with a SUMO collision"),
        "the headline counts ego-ego contacts: {line}"
    );
}
