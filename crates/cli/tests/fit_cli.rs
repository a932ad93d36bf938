//! `riskfield fit` and `riskfield params-table` end to end, and their one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn riskfield(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(args)
        .output()
        .expect("runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A 2 km gently curving course with three tires on the centre line.
fn write_course(dir: &Path) -> PathBuf {
    let f = |x: f64| 30.0 * (x / 300.0).sin();
    let pts: Vec<String> = (0..=400)
        .map(|i| i as f64 * 5.0)
        .map(|x| format!("[{x}, {}]", f(x)))
        .collect();
    let obs: Vec<String> = [400.0, 900.0, 1400.0]
        .iter()
        .map(|&x| format!("[{x}, {}]", f(x)))
        .collect();
    let p = dir.join("course.json");
    std::fs::write(
        &p,
        format!(
            "{{\"centerline\": [{}], \"obstacles\": [{}]}}",
            pts.join(", "),
            obs.join(", ")
        ),
    )
    .unwrap();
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
        "simulate",
        "--course",
        s(&course),
        "--params",
        "0.544,16.349,0,1.416,40.782",
        "--preview",
        "1.2",
        "--dt",
        "0.1",
        "--steps",
        "799",
        "--seed",
        "5",
        "--out",
        s(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("fit.json");
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview-grid",
        "1.0,1.2",
        "--segments",
        "obstacles",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for key in [
        "A",
        "B",
        "C",
        "D",
        "E",
        "preview",
        "loglik",
        "samples",
        "kkt_residual",
        "std_err",
        "profile_ci",
        "unidentified",
    ] {
        assert!(v.get(key).is_some(), "fit.json lacks {key}: {v}");
    }
    assert_eq!(v["samples"], 800);
    assert!(v["A"].as_f64().unwrap() > 0.0);
    let segs = v["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 3);
    let n: u64 = segs.iter().map(|s| s["samples"].as_u64().unwrap()).sum();
    assert_eq!(n, 800);
    // stdout when --out is omitted, same object.
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview",
        "1.2",
        "--no-intervals",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(w["preview"], 1.2);

    // A bootstrap-calibrated fit: deterministic for its seed, never narrower than chi-square.
    let boot = |seed: &str| {
        let o = riskfield(&[
            "fit",
            "--course",
            s(&course),
            "--log",
            s(&log),
            "--preview",
            "1.2",
            "--bootstrap",
            "8",
            "--bootstrap-seed",
            seed,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let (b1, b2) = (boot("3"), boot("3"));
    assert_eq!(b1["bootstrap"], b2["bootstrap"]);
    assert_eq!(b1["profile_ci"], b2["profile_ci"]);
    assert!(
        b1["bootstrap"]["A"]["critical"].as_f64().unwrap() >= 3.84,
        "{}",
        b1["bootstrap"]
    );
    assert_eq!(b1["bootstrap"]["A"]["replicates"], 8);

    let md = dir.path().join("t.md");
    let csv = dir.path().join("t.csv");
    let o = riskfield(&[
        "params-table",
        s(&out),
        "--markdown",
        s(&md),
        "--csv",
        s(&csv),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(md).unwrap();
    assert!(
        md.contains("| Quantile | A | B | C | D | E |")
            && md.contains("| 50% |")
            && md.contains("/3 |"),
        "{md}"
    );
    let csv = std::fs::read_to_string(csv).unwrap();
    assert!(csv.starts_with("quantile,A,B,C,D,E\n0.05,"), "{csv}");
}

/// `--preview-search` reports the preview's own interval and the weights' joint intervals,
/// which hold the fixed-preview estimate, and says which intervals include the preview's
/// uncertainty.
#[test]
fn preview_search_reports_the_preview_uncertainty() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_course(dir.path());
    let log = dir.path().join("log.csv");
    let o = riskfield(&[
        "simulate",
        "--course",
        s(&course),
        "--params",
        "0.544,16.349,0,1.416,40.782",
        "--preview",
        "1.2",
        "--dt",
        "0.1",
        "--steps",
        "599",
        "--seed",
        "5",
        "--out",
        s(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview-search",
        "0.8:1.8",
        "--search-tol",
        "0.05",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let u = &v["preview_uncertainty"];
    let (lo, hi, p) = (
        u["interval"][0].as_f64().unwrap(),
        u["interval"][1].as_f64().unwrap(),
        v["preview"].as_f64().unwrap(),
    );
    assert!(lo <= p && p <= hi && lo >= 0.8 && hi <= 1.8, "{u}");
    assert!(!u["previews"].as_array().unwrap().is_empty(), "{u}");
    for w in ["A", "D", "E"] {
        let (j, est) = (&u["profile_ci"][w], v[w].as_f64().unwrap());
        assert!(
            j["lower"].as_f64().unwrap() <= est && j["upper"].as_f64().is_none_or(|x| est <= x),
            "{w}: {j} vs {est}"
        );
    }
    assert!(
        v["interval_notes"]["preview_uncertainty.profile_ci"]
            .as_str()
            .unwrap()
            .contains("includes the preview"),
        "{v}"
    );
    assert_eq!(u["mode"], "search", "{u}");
    // A grid reports the joint intervals over its values (the preview's interval is the hull
    // of the grid values inside), and they hold the fixed-preview intervals of the chosen
    // preview; a fixed preview reports none.
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview-grid",
        "1.0,1.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let u = &w["preview_uncertainty"];
    assert_eq!(u["mode"], "grid", "{u}");
    assert!(u["step"].is_null(), "{u}");
    let p = w["preview"].as_f64().unwrap();
    let (lo, hi) = (
        u["interval"][0].as_f64().unwrap(),
        u["interval"][1].as_f64().unwrap(),
    );
    assert!(
        [1.0, 1.2].contains(&lo) && [1.0, 1.2].contains(&hi) && lo <= p && p <= hi,
        "{u}"
    );
    for name in ["A", "D", "E"] {
        let (j, f) = (&u["profile_ci"][name], &w["profile_ci"][name]);
        let (flo, fhi) = (f["lower"].as_f64().unwrap(), f["upper"].as_f64().unwrap());
        // Up to the root finding's tolerance (the two fits start from different points).
        let eps = 1e-3 * (fhi - flo);
        assert!(
            j["lower"].as_f64().unwrap() <= flo + eps && j["upper"].as_f64().unwrap() >= fhi - eps,
            "{name}: joint {j} holds the fixed-preview {f}"
        );
    }
    assert!(w.get("interval_notes").is_some());
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview",
        "1.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(w.get("preview_uncertainty").is_none() && w.get("interval_notes").is_none());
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
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&short),
                "--preview",
                "1.2",
            ],
            "only 2 data rows",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&flat),
                "--preview",
                "1.2",
            ],
            "flat.csv:3",
        ),
        (
            vec!["fit", "--log", s(&short), "--preview", "1.2"],
            "--course",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&short),
                "--preview-search",
                "3:1",
            ],
            "preview time",
        ),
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

/// A straight 2 km course along +x without obstacles.
fn write_straight_course(dir: &Path) -> PathBuf {
    let pts: Vec<String> = (0..=400)
        .map(|i| format!("[{}, 0]", i as f64 * 5.0))
        .collect();
    let p = dir.join("course.json");
    std::fs::write(
        &p,
        format!(
            "{{\"centerline\": [{}], \"obstacles\": []}}",
            pts.join(", ")
        ),
    )
    .unwrap();
    p
}

/// A 10 m/s leader starting 70 m down the straight course, as an `--others` CSV.
fn write_leader(dir: &Path, secs: f64) -> PathBuf {
    let mut csv = String::from("t,id,x,y,psi,v,length,width\n");
    let mut t = 0.0;
    while t <= secs + 1e-9 {
        csv.push_str(&format!("{t},lead,{},0,0,10,4.5,1.8\n", 70.0 + 10.0 * t));
        t += 0.5;
    }
    let p = dir.join("others.csv");
    std::fs::write(&p, csv).unwrap();
    p
}

const PATH_PARAMS: &str = "0.544,50,0.05,1.416,40.782,5";

/// A path driver behind the leader: `riskfield simulate --risk path --others`.
fn simulate_follower(dir: &Path, course: &Path, others: &Path, steps: usize) -> PathBuf {
    let log = dir.join("follow.csv");
    let o = riskfield(&[
        "simulate",
        "--course",
        s(course),
        "--risk",
        "path",
        "--others",
        s(others),
        "--params",
        PATH_PARAMS,
        "--preview",
        "1.2",
        "--steps",
        &steps.to_string(),
        "--seed",
        "3",
        "--out",
        s(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    log
}

#[test]
fn fit_path_among_others_reports_f_and_the_time_gap() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_straight_course(dir.path());
    let others = write_leader(dir.path(), 70.0);
    let log = simulate_follower(dir.path(), &course, &others, 599);
    let out = dir.path().join("fit.json");
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--risk",
        "path",
        "--others",
        s(&others),
        "--preview",
        "1.2",
        "--time-gap-grid",
        "0.5,1.0,2.0",
        "--no-intervals",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["risk"], "path");
    for key in [
        "A",
        "B",
        "C",
        "D",
        "E",
        "F",
        "time_gap",
        "time_gap_profile",
        "preview_profile",
    ] {
        assert!(v.get(key).is_some(), "fit.json lacks {key}: {v}");
    }
    let f = v["F"].as_f64().expect("F is identified among road users");
    assert!(f > 0.0, "F = {f}");
    assert!(v["std_err"].get("F").is_some());
    assert_eq!(v["time_gap_profile"]["mode"], "grid");
    assert_eq!(v["time_gap_profile"]["points"].as_array().unwrap().len(), 3);
    assert_eq!(v["time_gap"], v["time_gap_profile"]["best"]);
    assert_eq!(v["source"]["road_users"], serde_json::json!(["lead"]));

    // The same log without its road users: F's feature is 0 everywhere, F not identified.
    let o = riskfield(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--risk",
        "path",
        "--preview",
        "1.2",
        "--no-intervals",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(w["F"].is_null(), "{}", w["F"]);
    assert_eq!(w["time_gap"], 1.0);
    assert_eq!(w["time_gap_profile"]["mode"], "fixed");
    assert!(
        w["unidentified"]
            .as_array()
            .unwrap()
            .iter()
            .any(|u| u["weight"] == "F" && u["reason"] == "constant"),
        "{}",
        w["unidentified"]
    );

    // params-table carries F.
    let o = riskfield(&["params-table", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(
        md.contains("| Quantile | A | B | C | D | E | F |") && md.contains("| identified |"),
        "{md}"
    );
}

#[test]
fn path_options_with_the_paper_model_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_straight_course(dir.path());
    let others = write_leader(dir.path(), 10.0);
    let log = dir.path().join("log.csv");
    std::fs::write(
        &log,
        "t,x,y,v,psi\n0,0,0,20,0\n0.1,2,0,20,0\n0.2,4,0,20,0\n",
    )
    .unwrap();
    let fcd = dir.path().join("fcd.xml");
    std::fs::write(&fcd, "<fcd-export><timestep time=\"0\"><vehicle id=\"ego\" x=\"0\" y=\"0\" angle=\"90\" speed=\"1\"/></timestep></fcd-export>").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&log),
                "--others",
                s(&others),
            ],
            "road users are seen by --risk path only",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&log),
                "--time-gap",
                "1.5",
            ],
            "need --risk path",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&log),
                "--time-gap-grid",
                "1,2",
            ],
            "need --risk path",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--fcd",
                s(&fcd),
                "--vehicle",
                "ego",
                "--vehicle-length",
                "4",
                "--risk",
                "path",
                "--others",
                s(&others),
            ],
            "the FCD file's other vehicles",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&log),
                "--risk",
                "path",
                "--time-gap-search",
                "2:1",
            ],
            "time gap",
        ),
        (
            vec![
                "fit",
                "--course",
                s(&course),
                "--log",
                s(&log),
                "--risk",
                "path",
                "--time-gap",
                "1",
                "--time-gap-grid",
                "1,2",
            ],
            "cannot be used with",
        ),
    ];
    for (args, want) in cases {
        let o = riskfield(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
    }
}

/// A SUMO FCD file of the follower and its leader, written from the model's log: centre to
/// front bumper (`+ L/2` along the heading), math heading to navigational degrees.
fn write_fcd(dir: &Path, log: &Path, with_leader: bool) -> PathBuf {
    let text = std::fs::read_to_string(log).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (ct, cx, cy, cv, cp) = (col("t"), col("x"), col("y"), col("v"), col("psi"));
    let mut xml = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fcd-export>\n");
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
        let (t, psi) = (f[ct], f[cp]);
        let angle = (90.0 - psi.to_degrees()).rem_euclid(360.0);
        let (fx, fy) = (f[cx] + 2.25 * psi.cos(), f[cy] + 2.25 * psi.sin());
        xml.push_str(&format!("    <timestep time=\"{t:.2}\">\n"));
        xml.push_str(&format!(
            "        <vehicle id=\"ego\" x=\"{fx:.6}\" y=\"{fy:.6}\" angle=\"{angle:.8}\" type=\"ego\" speed=\"{:.6}\" pos=\"0\" lane=\"e_0\" slope=\"0.00\"/>\n",
            f[cv]
        ));
        if with_leader {
            // Front bumper 2.25 m ahead of the leader's centre, heading east.
            xml.push_str(&format!(
                "        <vehicle id=\"lead\" x=\"{:.6}\" y=\"0.000000\" angle=\"90.00\" type=\"slow\" speed=\"10.00\" pos=\"0\" lane=\"e_0\" slope=\"0.00\"/>\n",
                70.0 + 10.0 * t + 2.25
            ));
        }
        // A tire-like vehicle that never moves: left out as a course obstacle.
        xml.push_str("        <vehicle id=\"tire0\" x=\"1500.15\" y=\"0.00\" angle=\"90.00\" type=\"tire\" speed=\"0.00\" pos=\"0\" lane=\"e_0\" slope=\"0.00\"/>\n");
        xml.push_str("    </timestep>\n");
    }
    xml.push_str("</fcd-export>\n");
    let p = dir.join(if with_leader {
        "fcd.xml"
    } else {
        "fcd-alone.xml"
    });
    std::fs::write(&p, xml).unwrap();
    p
}

#[test]
fn fit_path_from_fcd_takes_the_other_vehicles_as_road_users() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_straight_course(dir.path());
    let others = write_leader(dir.path(), 70.0);
    let log = simulate_follower(dir.path(), &course, &others, 599);
    std::fs::write(
        dir.path().join("s.rou.xml"),
        "<routes>\n<vType id=\"ego\" length=\"4.50\" width=\"1.80\"/>\n<vType id=\"slow\" length=\"4.50\" width=\"1.80\"/>\n<vType id=\"tire\" length=\"0.30\" width=\"0.30\"/>\n</routes>\n",
    )
    .unwrap();
    let fit = |fcd: &Path| -> serde_json::Value {
        let o = riskfield(&[
            "fit",
            "--fcd",
            s(fcd),
            "--vehicle",
            "ego",
            "--scenario",
            s(dir.path()),
            "--risk",
            "path",
            "--preview",
            "1.2",
            "--no-intervals",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let v = fit(&write_fcd(dir.path(), &log, true));
    assert_eq!(v["source"]["road_users"], serde_json::json!(["lead"]));
    assert_eq!(
        v["source"]["static_vehicles_left_out"],
        serde_json::json!(["tire0"])
    );
    assert_eq!(
        v["source"]["road_users_of_default_size"],
        serde_json::json!([])
    );
    assert_eq!(v["controls_derived"], true);
    let f = v["F"]
        .as_f64()
        .unwrap_or_else(|| panic!("F not identified: {}", v["unidentified"]));
    assert!(f > 0.0, "F = {f}");
    // From the states alone (controls derived, FCD rounding) the fit still finds F near 5.
    assert!((1.0..25.0).contains(&f), "F = {f}");

    // Without the leader in the file nothing varies F's feature.
    let w = fit(&write_fcd(dir.path(), &log, false));
    assert_eq!(w["source"]["road_users"], serde_json::json!([]));
    assert!(
        w["F"].is_null()
            && w["unidentified"]
                .as_array()
                .unwrap()
                .iter()
                .any(|u| u["weight"] == "F"),
        "{w}"
    );
}

/// Issue 12: the FCD of `riskfield sumo run` does not carry the vehicles' `type` (the night
/// course's `fcd-output.attributes` leave it out), so `fit --fcd` on it used to place the car
/// centre 2.5 m behind the front bumper of SUMO's 5 m default car instead of 2.25 m behind
/// the ego's 4.5 m one, and sized the other egos of the run as 5 m cars. The run's job.json
/// beside the FCD names both.
#[test]
fn fit_fcd_of_a_sumo_run_takes_the_ego_size_from_its_job() {
    let dir = tempfile::tempdir().unwrap();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let scenario = repo.join("sumo-scenarios/night-course");
    let drivers = dir.path().join("drivers.csv");
    std::fs::write(
        &drivers,
        "id,A,B,C,D,E\nfirst,0.544,16.349,0,1.416,40.782\nsecond,0.544,16.349,0,1.416,40.782\n",
    )
    .unwrap();
    let out = dir.path().join("run");
    let o = riskfield(&[
        "sumo",
        "run",
        "--risk",
        "paper",
        "--scenario",
        s(&scenario),
        "--drivers",
        s(&drivers),
        "--egos-per-run",
        "2",
        "--spacing",
        "3",
        "--max-time",
        "15",
        "--fcd-all",
        "--seed",
        "2",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run = out.join("runs/run-00000");
    let fcd = run.join("fcd.xml");
    let course = out.join("course.json");
    let text = std::fs::read_to_string(&fcd).unwrap();
    assert!(
        text.contains("id=\"second\"") && !text.contains(" type="),
        "the run's FCD should lack `type` for this test to mean anything"
    );
    let fit = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "fit",
            "--fcd",
            s(&fcd),
            "--vehicle",
            "second",
            "--scenario",
            s(&scenario),
            "--course",
            s(&course),
        ];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--preview", "1.2", "--no-intervals"]);
        let o = riskfield(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let v = fit(&[]);
    assert_eq!(v["source"]["vehicle_length"], 4.5, "{}", v["source"]);
    assert_eq!(v["source"]["vehicle_type"], "ego", "{}", v["source"]);
    assert_eq!(
        v["source"]["job"],
        serde_json::json!(run.join("job.json")),
        "{}",
        v["source"]
    );
    // The same as giving the length by hand, and not what a 5 m car gives.
    let by_hand = fit(&["--vehicle-length", "4.5"]);
    assert_eq!(v["loglik"], by_hand["loglik"]);
    assert_ne!(v["loglik"], fit(&["--vehicle-length", "5"])["loglik"]);
    // Under `path` the other ego of the run is a road user of the ego's size, not SUMO's default.
    let p = fit(&["--risk", "path"]);
    assert_eq!(
        p["source"]["road_users"],
        serde_json::json!(["first"]),
        "{}",
        p["source"]
    );
    assert_eq!(
        p["source"]["road_users_of_default_size"],
        serde_json::json!([]),
        "{}",
        p["source"]
    );
    assert_eq!(p["source"]["vehicle_length"], 4.5);

    // A job.json that is not one is one line naming it, exit 2.
    std::fs::write(run.join("job.json"), "{\"run\": 3}\n").unwrap();
    let o = riskfield(&[
        "fit",
        "--fcd",
        s(&fcd),
        "--vehicle",
        "second",
        "--scenario",
        s(&scenario),
        "--course",
        s(&course),
        "--preview",
        "1.2",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.lines().count() == 1
            && e.contains("job.json:1:")
            && e.contains("not a riskfield job file"),
        "{e}"
    );
}
