//! `riskfield fit` and `riskfield params-table` end to end, and their one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn riskfield(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_riskfield")).args(args).output().expect("runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A 2 km gently curving course with three tires on the centre line.
fn write_course(dir: &Path) -> PathBuf {
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<String> = (0..=400).map(|i| i as f64 * 5.0).map(|x| format!("[{x}, {}]", f(x))).collect();
    let obs: Vec<String> = [400.0, 900.0, 1400.0].iter().map(|&x| format!("[{x}, {}]", f(x))).collect();
    let p = dir.join("course.json");
    std::fs::write(&p, format!("{{\"centerline\": [{}], \"obstacles\": [{}]}}", pts.join(", "), obs.join(", "))).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn fit_segments_and_table() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_course(dir.path());
    let log = dir.path().join("log.csv");
    let o = riskfield(&[
        "simulate", "--course", s(&course), "--params", "0.544,16.349,0,1.416,40.782", "--preview", "1.2", "--dt", "0.1",
        "--steps", "799", "--seed", "5", "--out", s(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("fit.json");
    let o = riskfield(&[
        "fit", "--course", s(&course), "--log", s(&log), "--preview-grid", "1.0,1.2", "--segments", "obstacles",
        "--out", s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for key in ["A", "B", "C", "D", "E", "preview", "loglik", "samples", "kkt_residual", "std_err", "profile_ci", "unidentified"] {
        assert!(v.get(key).is_some(), "fit.json lacks {key}: {v}");
    }
    assert_eq!(v["samples"], 800);
    assert!(v["A"].as_f64().unwrap() > 0.0);
    let segs = v["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 3);
    let n: u64 = segs.iter().map(|s| s["samples"].as_u64().unwrap()).sum();
    assert_eq!(n, 800);
    // stdout when --out is omitted, same object.
    let o = riskfield(&["fit", "--course", s(&course), "--log", s(&log), "--preview", "1.2", "--no-intervals"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(w["preview"], 1.2);

    let md = dir.path().join("t.md");
    let csv = dir.path().join("t.csv");
    let o = riskfield(&["params-table", s(&out), "--markdown", s(&md), "--csv", s(&csv)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(md).unwrap();
    assert!(md.contains("| Quantile | A | B | C | D | E |") && md.contains("| 50% |") && md.contains("/3 |"), "{md}");
    let csv = std::fs::read_to_string(csv).unwrap();
    assert!(csv.starts_with("quantile,A,B,C,D,E\n0.05,"), "{csv}");
}

#[test]
fn bad_input_gives_one_line_and_status_2() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_course(dir.path());
    let short = dir.path().join("short.csv");
    std::fs::write(&short, "t,x,y,v,psi\n0,0,0,20,0\n0.1,2,0,20,0\n").unwrap();
    let flat = dir.path().join("flat.csv");
    std::fs::write(&flat, "t,x,y,v,psi\n0,0,0,20,0\n0,2,0,20,0\n0,4,0,20,0\n").unwrap();
    let notjson = dir.path().join("x.json");
    std::fs::write(&notjson, "{\"A\": 1,").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["fit", "--course", s(&course), "--log", s(&short), "--preview", "1.2"], "only 2 data rows"),
        (vec!["fit", "--course", s(&course), "--log", s(&flat), "--preview", "1.2"], "flat.csv:3"),
        (vec!["fit", "--log", s(&short), "--preview", "1.2"], "--course"),
        (vec!["fit", "--course", s(&course), "--log", s(&short), "--preview-search", "3:1"], "preview time"),
        (vec!["params-table", s(&notjson)], "x.json:1"),
    ];
    for (args, want) in cases {
        let o = riskfield(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
    }
}
