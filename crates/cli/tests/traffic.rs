//! Egos among SUMO's own traffic, with real SUMO: `sumo-scenarios/night-course-traffic` (a
//! Krauss car at 10 m/s ahead in the right lane, cars and trucks on both lanes).

use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic")
}

/// The one data row of a one-driver `summary.csv`, by column name.
fn summary_row(out: &Path) -> std::collections::HashMap<String, String> {
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    head.iter()
        .zip(row)
        .map(|(h, v)| (h.to_string(), v.to_string()))
        .collect()
}

#[test]
fn a_path_ego_behind_a_slower_leader_keeps_a_time_gap_and_never_touches_it() {
    // The ego departs 12 s after the 10 m/s leader, 115 m behind it, at 20 m/s.
    for seed in ["1", "2", "3"] {
        let d = tempfile::tempdir().unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
            .args(["sumo", "run", "--scenario"])
            .arg(scenario())
            // Car following: the ego keeps its lane (with lane choice it overtakes the leader).
            .args([
                "--params",
                "0.544,50,0.05,1.416,40.782,5",
                "--lane-choice",
                "off",
                "--depart",
                "12",
                "--max-time",
                "150",
                "--no-fcd",
                "--seed",
                seed,
                "--out",
            ])
            .arg(d.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let r = summary_row(d.path());
        for k in [
            "sumo_collisions",
            "collisions_vehicle",
            "collisions_ego",
            "collisions_obstacle",
        ] {
            assert_eq!(r[k], "0", "seed {seed}: {k} = {}", r[k]);
        }
        assert_eq!(r["obstacle_term"], "path");
        let following: u64 = r["following_steps"].parse().unwrap();
        assert!(
            following > 1000,
            "seed {seed}: followed for {following} steps only"
        );
        let (med, p05): (f64, f64) = (
            r["median_time_gap"].parse().unwrap(),
            r["p05_time_gap"].parse().unwrap(),
        );
        assert!(
            (1.0..3.0).contains(&med),
            "seed {seed}: median time gap {med}"
        );
        assert!(p05 >= 0.5, "seed {seed}: 5th percentile time gap {p05}");
    }
}

#[test]
fn a_paper_ego_drives_into_the_same_leader() {
    // The paper's model has no term for road users: the same departure ends in a rear-end
    // collision with the leader, which SUMO detects and the summary classifies.
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--risk", "paper", "--scenario"])
        .arg(scenario())
        .args([
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--depart",
            "12",
            "--max-time",
            "40",
            "--no-fcd",
            "--seed",
            "1",
            "--out",
        ])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = summary_row(d.path());
    let rear: u32 = r["collisions_vehicle_rear_end"].parse().unwrap();
    assert!(rear >= 1, "no rear-end collision recorded: {r:?}");
    assert_eq!(r["collisions_obstacle"], "0");
    // SUMO names the ego the collider: a collision it caused.
    let caused: u32 = r["collisions_caused"].parse().unwrap();
    assert!(caused >= 1, "{r:?}");
    let suffered: u32 = r["collisions_suffered"].parse().unwrap();
    assert_eq!(
        caused + suffered,
        r["sumo_collisions"].parse::<u32>().unwrap(),
        "{r:?}"
    );
}

#[test]
fn a_wrong_number_of_weights_is_one_clear_error() {
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .args(["--params", "0.544,16.349,0,1.416,40.782", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("expected 6 comma-separated numbers A,B,C,D,E,F, got 5"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn sample_writes_a_reproducible_population_that_sumo_run_reads() {
    let d = tempfile::tempdir().unwrap();
    let draw = |name: &str, dist: &str| {
        let out = d.path().join(name);
        let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
            .args([
                "sample",
                "--distribution",
                dist,
                "--drivers",
                "4",
                "--seed",
                "9",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out).unwrap()
    };
    let (a, b) = (draw("a.csv", "human"), draw("b.csv", "human"));
    assert_eq!(a, b, "same seed, same drivers");
    assert!(a.starts_with("id,A,B,C,D,E,F,seed\n"), "{a}");
    assert_eq!(a.lines().count(), 5);
    // C of the human population is at least its floor.
    assert!(a
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(3).unwrap().parse::<f64>().unwrap() >= 0.02));
    assert!(draw("p.csv", "paper").starts_with("id,A,B,C,D,E,seed\n"));
    // A path run reads the human file.
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .arg("--drivers")
        .arg(d.path().join("a.csv"))
        .args([
            "--max-time",
            "5",
            "--no-fcd",
            "--egos-per-run",
            "4",
            "--out",
        ])
        .arg(d.path().join("run"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = std::fs::read_to_string(d.path().join("run/summary.csv")).unwrap();
    assert_eq!(s.lines().count(), 5, "{s}");
}

#[test]
fn ego_share_takes_over_a_seeded_share_of_a_flow() {
    // The left lane's flow (vType `car`, 600/h) inserts left.0 .. left.9 in its first 60 s;
    // about half of them become path egos, the same ones for the same seed.
    let d = tempfile::tempdir().unwrap();
    let run = |name: &str, share: &str, seed: &str| {
        let out = d.path().join(name);
        let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
            .args(["sumo", "run", "--scenario"])
            .arg(scenario())
            .args([
                "--vtype",
                "car",
                "--ego-share",
                share,
                "--share-until",
                "60",
                "--depart-lane",
                "1",
                "--params",
                "0.544,50,0.05,1.416,40.782,5",
            ])
            .args(["--max-time", "20", "--no-fcd", "--seed", seed, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out.join("summary.csv")).unwrap()
    };
    let ids = |csv: &str| {
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().to_owned())
            .collect::<Vec<_>>()
    };
    let (a, b, c) = (
        run("a", "0.5", "7"),
        run("b", "0.5", "7"),
        run("c", "0.5", "8"),
    );
    assert_eq!(a, b, "same seed, same egos, same summary");
    let picked = ids(&a);
    assert!((1..10).contains(&picked.len()), "{picked:?}");
    assert!(
        picked.iter().all(|id| id
            .strip_prefix("left.")
            .and_then(|n| n.parse::<u32>().ok())
            .is_some_and(|n| n < 10)),
        "{picked:?}"
    );
    assert_ne!(ids(&c), picked, "another seed, other vehicles");
    // Each was driven by the model from its departure on: SUMO reported it exactly where the
    // model put it every step (a vehicle SUMO drove itself would drift from the model).
    let head: Vec<&str> = a.lines().next().unwrap().split(',').collect();
    for line in a.lines().skip(1) {
        let r: std::collections::HashMap<&str, &str> =
            head.iter().copied().zip(line.split(',')).collect();
        assert_eq!(r["status"], "ok", "{r:?}");
        let err: f64 = r["max_position_error"].parse().unwrap();
        assert!(
            err <= 1e-6,
            "{}: SUMO's position differs from the model's by {err} m",
            r["id"]
        );
        assert!(r["driven_time"].parse::<f64>().unwrap() >= 19.9, "{r:?}");
    }
    // Share 1: every vehicle of the flow in that window.
    assert_eq!(ids(&run("all", "1", "7")).len(), 10);
}

#[test]
fn a_warm_start_inserts_the_ego_at_its_own_time_among_the_saved_traffic() {
    let d = tempfile::tempdir().unwrap();
    let state = d.path().join("state.xml");
    let cfg = scenario().join("night-course-traffic.sumocfg");
    let o = Command::new("sumo")
        .arg("-c")
        .arg(&cfg)
        .args([
            "--save-state.times",
            "100",
            "--end",
            "100.1",
            "--no-step-log",
            "--collision-output",
            "/dev/null",
            "--statistic-output",
            "/dev/null",
            "--tripinfo-output",
            "/dev/null",
            "--save-state.files",
        ])
        .arg(&state)
        .output()
        .expect("sumo runs (scripts/setup.sh installs it)");
    assert!(
        o.status.success() && state.exists(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let out = d.path().join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .arg("--load-state")
        .arg(&state)
        .args([
            "--params",
            "0.544,35,0.05,1.416,40.782,5",
            "--depart",
            "5",
            "--max-time",
            "20",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The ego's first FCD record is at the state's time plus --depart, and SUMO's traffic of
    // the state is there (the leader it saved is 900 m on, the flows' cars are around).
    let fcd = std::fs::read_to_string(out.join("runs/run-00000/fcd.xml")).unwrap();
    let first = fcd.find("id=\"d00000\"").expect("the ego drove");
    let step = fcd[..first].rfind("<timestep time=\"").unwrap();
    let t: f64 = fcd[step + 16..].split('"').next().unwrap().parse().unwrap();
    assert!((t - 105.0).abs() < 1e-6, "first ego record at {t}");
    let r = summary_row(&out);
    assert_eq!(r["status"], "ok");
    // A file that is not a state is one line, exit 2, before any run.
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .arg("--load-state")
        .arg(&cfg)
        .args(["--params", "0.544,35,0.05,1.416,40.782,5", "--out"])
        .arg(d.path().join("bad"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--load-state") && err.contains("not a SUMO state file"),
        "{err}"
    );
    assert!(!d.path().join("bad/runs").exists());
}

/// SUMO's FCD output without its header (which names the run's own files and the date).
fn fcd_records(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip_while(|l| !l.trim_start().starts_with("<timestep"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn bulk_and_context_perception_drive_the_egos_identically() {
    // Four path egos that see each other and the traffic: what each perceives decides how it
    // drives, so both perception modes must give the same summary and the same FCD of every
    // vehicle, SUMO's own included.
    let d = tempfile::tempdir().unwrap();
    let drivers = d.path().join("drivers.csv");
    std::fs::write(&drivers, "id,A,B,C,D,E,F\na,0.544,50,0.05,1.416,40.782,5\nb,0.544,40,0.05,1.416,40.782,3\nc,0.6,60,0.05,1.2,40.782,5\nd,0.5,50,0.05,1.416,30,4\n").unwrap();
    let run = |mode: &str| {
        let out = d.path().join(mode);
        let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
            .args(["sumo", "run", "--scenario"])
            .arg(scenario())
            .arg("--drivers")
            .arg(&drivers)
            .args([
                "--egos-per-run",
                "4",
                "--spacing",
                "4",
                "--depart",
                "12",
                "--max-time",
                "120",
                "--fcd-all",
                "--seed",
                "3",
                "--perception",
                mode,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{mode}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        out
    };
    let (bulk, context) = (run("bulk"), run("context"));
    let summary = std::fs::read_to_string(bulk.join("summary.csv")).unwrap();
    assert_eq!(
        summary,
        std::fs::read_to_string(context.join("summary.csv")).unwrap(),
        "summaries differ"
    );
    let (fa, fb) = (
        fcd_records(&bulk.join("runs/run-00000/fcd.xml")),
        fcd_records(&context.join("runs/run-00000/fcd.xml")),
    );
    assert!(
        fa.len() > 10_000 && fa.iter().any(|l| l.contains("id=\"leader\"")),
        "{} FCD lines",
        fa.len()
    );
    assert!(fa == fb, "FCD records differ");
    // The egos did perceive road users: they followed a vehicle ahead.
    let head: Vec<&str> = summary.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "following_steps").unwrap();
    let following: u64 = summary
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse::<u64>().unwrap())
        .sum();
    assert!(following > 500, "{following} following steps");
}

#[test]
fn an_unknown_perception_mode_is_one_clear_error() {
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .args([
            "--params",
            "0.544,50,0.05,1.416,40.782,5",
            "--perception",
            "radar",
            "--out",
        ])
        .arg(d.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("unknown perception mode \"radar\" (expected bulk or context)")
            && !err.contains("panicked"),
        "{err}"
    );
}
