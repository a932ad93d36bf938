//! `sumo compare` in traffic is fair, with real SUMO: the five models on
//! `sumo-scenarios/night-course-traffic` see the same scenario, SUMO seed, sublane model and
//! position update, so SUMO's own vehicles that the egos cannot reach drive exactly the same.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const MODELS: [&str; 5] = [
    "riskfield-paper",
    "riskfield-path",
    "krauss",
    "idm",
    "sl2015",
];

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic")
}

/// Every FCD record of each vehicle: (time, the record's line as SUMO wrote it).
fn fcd_records(fcd: &Path) -> HashMap<String, Vec<(f64, String)>> {
    let text = std::fs::read_to_string(fcd).unwrap_or_else(|e| panic!("{}: {e}", fcd.display()));
    let attr = |line: &str, k: &str| {
        line.split(&format!(" {k}=\""))
            .nth(1)
            .and_then(|r| r.split('"').next())
            .map(str::to_owned)
    };
    let mut out: HashMap<String, Vec<(f64, String)>> = HashMap::new();
    let mut t = f64::NAN;
    for line in text.lines().map(str::trim) {
        if line.starts_with("<timestep") {
            t = attr(line, "time").unwrap().parse().unwrap();
        } else if line.starts_with("<vehicle") {
            out.entry(attr(line, "id").unwrap())
                .or_default()
                .push((t, line.to_owned()));
        }
    }
    out
}

#[test]
fn the_five_models_see_the_same_background_traffic() {
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args([
            "sumo",
            "compare",
            "--models",
            &MODELS.join(","),
            "--drivers",
            "1",
            "--depart",
            "12",
            "--max-time",
            "40",
            "--seed",
            "3",
            // Every ego at 20 m/s (the night course's limit is 25): slower than the cars
            // ahead that the comparison checks.
            "--target-speed",
            "20",
            "--fcd",
            "--fcd-all",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(d.path())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let run = |m: &str| d.path().join(m).join("runs/run-00000");
    // The same SUMO command line for every model: seed, sublanes, step method.
    let sumo_of = |m: &str| -> serde_json::Value {
        serde_json::from_str::<serde_json::Value>(
            &std::fs::read_to_string(run(m).join("job.json")).unwrap(),
        )
        .unwrap()["sumo"]
            .clone()
    };
    for m in MODELS {
        assert_eq!(sumo_of(m), sumo_of(MODELS[0]), "{m}: SUMO setup differs");
        // `auto`: the scenario config's own sublane model (0.3 m) stands, nothing is added.
        assert_eq!(
            sumo_of(m)["lateral_resolution"],
            "scenario",
            "{m}: not the scenario's sublane model"
        );
    }
    for m in ["krauss", "idm"] {
        let add = std::fs::read_to_string(run(m).join("builtin.add.xml")).unwrap();
        assert!(
            !add.contains("LC2013"),
            "{m}: LC2013 is refused under sublanes: {add}"
        );
    }
    let tracks: Vec<_> = MODELS
        .iter()
        .map(|m| fcd_records(&run(m).join("fcd.xml")))
        .collect();
    // Runs end when their driver does; compare up to the earliest end.
    let end = tracks
        .iter()
        .map(|t| t.values().flatten().map(|r| r.0).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min);
    assert!(end > 50.0, "runs ended at {end} s");
    // The first two cars of the left lane's flow depart before the egos (t = 0 and 6 s, the
    // egos at 12 s) and drive faster than them (25 m/s against 20): nothing an ego does reaches
    // them. Their every record (x, y, angle, speed, lane, pos) is the same under all five models.
    for id in ["left.0", "left.1"] {
        let of = |k: usize| {
            tracks[k]
                .get(id)
                .unwrap_or_else(|| panic!("{}: no {id} in the FCD", MODELS[k]))
                .iter()
                .filter(|r| r.0 <= end)
                .cloned()
                .collect::<Vec<_>>()
        };
        let reference = of(0);
        assert!(reference.len() > 400, "{id}: {} records", reference.len());
        for (k, m) in MODELS.iter().enumerate().skip(1) {
            let other = of(k);
            let first = reference.iter().zip(&other).find(|(a, b)| a != b);
            assert!(
                first.is_none() && other.len() == reference.len(),
                "{id} under {m} differs from {}: {first:?}",
                MODELS[0]
            );
        }
    }
    // The table and the plot carry every model, collisions by kind, SSM, time gaps,
    // departures and travel times.
    let csv = std::fs::read_to_string(d.path().join("compare.csv")).unwrap();
    let head = csv.lines().next().unwrap();
    for col in [
        "collisions_vehicle_rear_end",
        "collisions_ego",
        "median_time_gap",
        "min_p05_time_gap",
        "ttc_below_1_5s",
        "min_ttc",
        "lane_departures",
        "road_departures",
        "mean_time_to_finish",
        "mean_driven_time",
        "sumo_lane_change_model",
        "collisions_caused",
        "collisions_suffered",
        "lane_changes_per_km",
        "overtakes",
        "median_sdlp",
        "mean_standstill_time",
        "max_follower_decel",
    ] {
        assert!(head.split(',').any(|c| c == col), "no {col} in {head}");
    }
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(
        rows.iter()
            .map(|r| r.split(',').next().unwrap())
            .collect::<Vec<_>>(),
        MODELS
    );
    let md = std::fs::read_to_string(d.path().join("compare.md")).unwrap();
    assert!(
        md.contains("| krauss |") && md.contains("| SL2015 |"),
        "{md}"
    );
    assert!(
        std::fs::metadata(d.path().join("compare.png"))
            .unwrap()
            .len()
            > 10_000
    );
}
