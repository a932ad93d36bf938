//! `riskfield realism` end to end in real SUMO: an NGSIM file as a realism scene
//! (`--score-on`), riskfield-path fitted on a held-out CommonRoad scene inside the command
//! (`--fit-on`), the collision split, a rerun that only rescores, and bad input.

mod common;

use common::{exe, read};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

/// An NGSIM CSV (published header, feet, 10 Hz): 2 follows 1 in lane 2, both slowing; 3
/// changes from lane 3 to lane 2.
fn ngsim_csv() -> String {
    let mut s = String::from("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway\n");
    for f in 0..60i64 {
        let t = f as f64 * 0.1;
        let (v1, y1) = (
            40.0 - 10.0 * (t / 6.0),
            200.0 + 40.0 * t - 10.0 * t * t / 12.0,
        );
        let (v2, y2) = (
            45.0 - 12.0 * (t / 6.0),
            120.0 + 45.0 * t - 12.0 * t * t / 12.0,
        );
        let x3 = if t < 2.0 {
            30.0
        } else if t > 4.0 {
            18.0
        } else {
            30.0 - 12.0 * (t - 2.0) / 2.0
        };
        let lane3 = if x3 > 24.0 { 3 } else { 2 };
        let g = 1_113_433_136_100i64 + f * 100;
        let fr = 1000 + f;
        s.push_str(&format!(
            "1,{fr},60,{g},18.0,{y1:.3},0,0,15.0,6.0,2,{v1:.3},0,2,0,2,0,0\n"
        ));
        s.push_str(&format!(
            "2,{fr},60,{g},18.0,{y2:.3},0,0,16.0,6.5,2,{v2:.3},0,2,1,0,0,0\n"
        ));
        s.push_str(&format!(
            "3,{fr},60,{g},{x3:.3},{:.3},0,0,14.0,6.0,2,38.000,0,{lane3},0,0,0,0\n",
            100.0 + 38.0 * t
        ));
    }
    s
}

#[test]
fn an_ngsim_scene_scored_with_weights_fitted_on_another_scene() {
    let d = tempfile::tempdir().unwrap();
    let ng = d.path().join("ngsim.csv");
    std::fs::write(&ng, ngsim_csv()).unwrap();
    let out = d.path().join("r");
    let args = |out: &Path| {
        let mut c = exe();
        c.arg("realism")
            .arg("--fit-on")
            .arg(data("USA_US101-3_3_T-1.xml"))
            .arg("--score-on")
            .arg(&ng)
            .args([
                "--models",
                "riskfield-path,krauss,const-velocity",
                "--rollouts",
                "2",
                "--horizon",
                "3",
                "--out",
            ])
            .arg(out);
        c
    };
    let o = args(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The fit of the --fit-on scene, then the NGSIM scene imported and scored.
    let fit: serde_json::Value = serde_json::from_str(&read(out.join("fit.json"))).unwrap();
    // A path fit: F estimated, or (fitted on followers, `--fit-users leader`) reported as not
    // bounded above with the value the rollouts use.
    let f_used = fit["unidentified"].as_array().and_then(|u| {
        u.iter()
            .find(|o| o["weight"] == "F")
            .and_then(|o| o["value_used"].as_f64())
    });
    assert!(
        fit["F"].is_number() || f_used.is_some(),
        "a path fit: {fit}"
    );
    assert_eq!(fit["fit_users"].as_str(), Some("leader"));
    let scores = read(out.join("scores.csv"));
    for m in ["riskfield-path", "krauss", "const-velocity", "recorded"] {
        for v in ["1", "2", "3"] {
            assert!(
                scores.contains(&format!("{m},ngsim,{v},km,")),
                "{m} vehicle {v} in scores.csv"
            );
        }
    }
    let summary = read(out.join("summary.csv"));
    for k in [
        "riskfield-path,realism,",
        "krauss,collisions_caused_per_km,",
        "krauss,collisions_hit_per_km,",
        "recorded,collisions_per_km,",
    ] {
        assert!(summary.contains(k), "summary.csv lacks {k}");
    }
    let report = read(out.join("report.md"));
    assert!(report.contains("fit --fit-on") && report.contains("none of them scored"));
    // A rerun on the same folder runs no task again and gives the same numbers.
    let again = args(&out).output().unwrap();
    assert!(again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(!err.contains("[1/"), "no task reran: {err}");
    assert_eq!(read(out.join("summary.csv")), summary);
}

#[test]
fn a_fitted_scene_cannot_be_scored() {
    let d = tempfile::tempdir().unwrap();
    let f = data("USA_US101-3_3_T-1.xml");
    let o = exe()
        .arg("realism")
        .arg("--fit-on")
        .arg(&f)
        .arg("--score-on")
        .arg(&f)
        .arg("--out")
        .arg(d.path().join("r"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("also scored"), "{err}");
}

#[test]
fn the_leader_speed_target_is_recorded_in_the_fit_and_bad_values_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = data("USA_US101-3_3_T-1.xml");
    let fit = d.path().join("fit.json");
    let o = exe()
        .args([
            "fit",
            "--risk",
            "path",
            "--speed-horizon",
            "1000",
            "--no-intervals",
        ])
        .arg("--fit-on")
        .arg(&f)
        .arg("--out")
        .arg(&fit)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(&read(fit.clone())).unwrap();
    assert_eq!(v["speed_horizon"].as_f64(), Some(1000.0), "{v}");
    assert!(v["C"].as_f64().is_some_and(|c| c >= 0.0), "{v}");
    // Under the paper's model, and with a horizon or weight out of range: exit 2.
    let paper = exe()
        .args(["fit", "--risk", "paper", "--all", "--speed-horizon", "5"])
        .arg("--commonroad")
        .arg(&f)
        .arg("--out")
        .arg(d.path().join("p.json"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&paper.stderr);
    assert_eq!(paper.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--speed-horizon goes with --risk path"),
        "{err}"
    );
    for bad in [
        ["--speed-horizon", "0"],
        ["--speed-horizon", "soon"],
        ["--speed-weight", "1e7"],
    ] {
        let o = exe()
            .arg("realism")
            .arg("--fit-on")
            .arg(data("USA_US101-4_1_T-1.xml"))
            .arg("--score-on")
            .arg(&f)
            .args(bad)
            .arg("--out")
            .arg(d.path().join("r"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {err}");
        assert!(err.contains(bad[0]), "{bad:?}: {err}");
    }
}
