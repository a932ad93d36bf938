//! Each driver's traffic world follows from its index, not from the command or the packing
//! (the guide's population chapter, "Shared runs"), against the real SUMO on a straight built
//! with netconvert:
//! - the same driver of `population --egos-per-run 1` and of `sumo compare --models
//!   riskfield-path --egos-per-run 1` (same `--seed`) has the same summary row;
//! - `sumo run` with several drivers gives each the same row alone (`--egos-per-run 1`) as
//!   packed with the others (`--egos-per-run 5`), where the egos cannot meet.
//!
//! The egos keep the right lane of a two-lane 1.5 km straight; SUMO's cars pass them in the
//! left lane, drawn with SUMO's random speed factors (so the seed and the departure time both
//! show in the egos' rows), and never react to them. The egos depart 20 s (400 m) apart,
//! beyond the 200 m they perceive each other at, and drive at about the same speed.

mod common;

use std::collections::HashMap;
use std::path::Path;

/// The straight, its routes and its sumocfg in `dir`; returns the sumocfg.
fn scenario(dir: &Path) -> std::path::PathBuf {
    common::straight_road(dir, 1500.0, 2, 33.3);
    // speedDev 0 for the egos: SUMO then draws no speed factor for them, so adding egos
    // takes no random number from the cars' stream.
    std::fs::write(
        dir.join("r.rou.xml"),
        r#"<routes>
    <vType id="ego" length="4.5" width="1.8" maxSpeed="40" speedDev="0"/>
    <vType id="car" length="4.5" width="1.8" maxSpeed="30" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="0"/>
    <route id="ego" edges="ab"/>
    <flow id="left" type="car" route="ego" begin="0" end="150" period="5" departLane="1" departSpeed="max"/>
</routes>
"#,
    )
    .unwrap();
    let cfg = dir.join("s.sumocfg");
    std::fs::write(
        &cfg,
        "<configuration>\n<input><net-file value=\"n.net.xml\"/><route-files value=\"r.rou.xml\"/></input>\n<time><end value=\"300\"/></time>\n</configuration>\n",
    )
    .unwrap();
    cfg
}

fn riskfield(args: &[&str], cfg: &Path, out: &Path) {
    common::ok(
        common::exe()
            .args(args)
            .arg("--scenario")
            .arg(cfg)
            .arg("--out")
            .arg(out)
            .env("SUMO_HOME", common::sumo_home())
            .output()
            .unwrap(),
    );
}

/// Driver id -> its summary row without the columns that name where it ran.
fn rows(out: &Path, drop: &[&str]) -> HashMap<String, Vec<(String, String)>> {
    common::summary_rows(out)
        .into_iter()
        .map(|r| {
            let mut cols: Vec<(String, String)> = r
                .iter()
                .filter(|(k, _)| !drop.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            cols.sort();
            (r["id"].clone(), cols)
        })
        .collect()
}

/// The SUMO seed and first departure slot of a run (its `job.json`).
fn world(run: &Path) -> (u64, u64) {
    let j: serde_json::Value = serde_json::from_str(&common::read(run.join("job.json"))).unwrap();
    (
        j["sumo"]["seed"].as_u64().unwrap(),
        j["ego"]["first_slot"].as_u64().unwrap_or(0),
    )
}

#[test]
fn population_and_compare_put_a_driver_in_the_same_world() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = scenario(tmp.path());
    let common_args = [
        "--drivers",
        "3",
        "--egos-per-run",
        "1",
        "--seed",
        "3",
        "--max-time",
        "100",
    ];
    let pop = tmp.path().join("pop");
    // What `sumo compare` sets for riskfield-path: the SSM device, the footprint term.
    let mut a = vec!["population", "--ssm", "--obstacle-term", "footprint"];
    a.extend(common_args);
    riskfield(&a, &cfg, &pop);
    let cmp = tmp.path().join("cmp");
    let mut a = vec!["sumo", "compare", "--models", "riskfield-path"];
    a.extend(common_args);
    riskfield(&a, &cfg, &cmp);
    let cmp_model = cmp.join("riskfield-path");
    for k in 0..3 {
        let run = format!("runs/run-{k:05}");
        let w = world(&pop.join(&run));
        assert_eq!(w, world(&cmp_model.join(&run)), "driver {k}: seed, slot");
        assert_eq!(w.1, k, "driver {k} departs in slot {k}");
    }
    let (p, c) = (rows(&pop, &["model"]), rows(&cmp_model, &["model"]));
    assert_eq!(p.len(), 3);
    for (id, row) in &p {
        assert!(
            row.iter().any(|(k, v)| k == "finished" && v == "true"),
            "{id}: {row:?}"
        );
        assert_eq!(
            Some(row),
            c.get(id),
            "{id}: population against sumo compare"
        );
    }
}

#[test]
fn sumo_run_gives_a_driver_the_same_row_alone_and_packed() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = scenario(tmp.path());
    let drivers = tmp.path().join("drivers.csv");
    common::ok(
        common::exe()
            .args(["sample", "--distribution", "human", "--drivers", "3"])
            .args(["--seed", "3", "--out"])
            .arg(&drivers)
            .output()
            .unwrap(),
    );
    let d = drivers.to_str().unwrap();
    let run = |per_run: &str| {
        let out = tmp.path().join(format!("per-run-{per_run}"));
        riskfield(
            &[
                "sumo",
                "run",
                "--drivers",
                d,
                "--no-fcd",
                "--egos-per-run",
                per_run,
                "--seed",
                "3",
                "--max-time",
                "100",
            ],
            &cfg,
            &out,
        );
        out
    };
    let (alone, packed) = (run("1"), run("5"));
    let packed_seed = world(&packed.join("runs/run-00000")).0;
    assert_eq!(
        world(&alone.join("runs/run-00002")),
        (packed_seed, 2),
        "driver 2 alone: the packed run's seed, its slot"
    );
    let (a, p) = (rows(&alone, &["run"]), rows(&packed, &["run"]));
    assert_eq!(a.len(), 3);
    for (id, row) in &a {
        assert!(
            row.iter().any(|(k, v)| k == "finished" && v == "true"),
            "{id}: {row:?}"
        );
        assert_eq!(Some(row), p.get(id), "{id}: alone against packed");
    }
}
