//! Real human drivers end to end on the shipped CommonRoad files (data/commonroad/,
//! NGSIM-derived, CommonRoad/commonroad-io's test scenarios): course export, fits of one
//! vehicle (with its lane change) and of all, evaluation against the baseline, bad input.

mod common;

use common::{exe, ok, read};
use riskfield_model::course::CourseFile;
use riskfield_model::Course;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

const US101_3: &str = "USA_US101-3_3_T-1.xml";
const US101_4: &str = "USA_US101-4_1_T-1.xml";
const LANKER: &str = "USA_Lanker-1_1_T-1.xml";

fn run(args: &[&str]) -> std::process::Output {
    exe().args(args).output().expect("binary runs")
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&read(p.to_path_buf())).unwrap()
}

/// A command that must fail with exit 2 and one line on stderr; returns the line.
fn fails(args: &[&str]) -> String {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    err
}

/// Vehicle 394 of US101-3 changes lanes once (the file's `lane_change` tag): its course is
/// two lanes, and each state lies within half a lane of its own segment's centre line.
#[test]
fn course_export_follows_the_lane_change() {
    let dir = tempfile::tempdir().unwrap();
    let f = data(US101_3);
    let f = f.to_str().unwrap();
    let mut courses = Vec::new();
    for k in ["0", "1"] {
        let out = dir.path().join(format!("c{k}.json"));
        ok(run(&[
            "course",
            "export",
            "--commonroad",
            f,
            "--vehicle",
            "394",
            "--segment",
            k,
            "--out",
            out.to_str().unwrap(),
        ]));
        let c: CourseFile = serde_json::from_str(&read(out)).unwrap();
        assert!(c.centerline.len() > 10 && c.obstacles.is_empty());
        // US-101 gives no speed limit: the target speed is the vehicle's first speed.
        assert!(
            c.target_speed > 1.0
                && c.target_speed < 40.0
                && c.lane_width > 3.0
                && c.lane_width < 4.5,
            "{c:?}"
        );
        courses.push(Course::new(c).unwrap());
    }
    let e = fails(&[
        "course",
        "export",
        "--commonroad",
        f,
        "--vehicle",
        "394",
        "--segment",
        "2",
        "--out",
        dir.path().join("x.json").to_str().unwrap(),
    ]);
    assert!(e.contains("2 lane segment(s)"), "{e}");
    // The vehicle's states from the fit's own record of its segments.
    let fit = dir.path().join("fit.json");
    ok(run(&[
        "fit",
        "--commonroad",
        f,
        "--vehicle",
        "394",
        "--risk",
        "path",
        "--preview",
        "1.2",
        "--no-intervals",
        "--out",
        fit.to_str().unwrap(),
    ]));
    let v = json(&fit);
    let segs = v["source"]["lane_segments"].as_array().unwrap();
    assert_eq!(
        (v["source"]["lane_changes"].as_u64(), segs.len()),
        (Some(1), 2)
    );
    let scn = riskfield_scenario::commonroad::read(&data(US101_3)).unwrap();
    let ob = scn.obstacle("394").unwrap();
    let split = segs[1]["states"][0].as_u64().unwrap() as usize;
    assert!(split > 0 && split < ob.states.len());
    let lane = courses[0].lane_width();
    for (i, s) in ob.states.iter().enumerate() {
        let (own, other) = if i < split {
            (&courses[0], &courses[1])
        } else {
            (&courses[1], &courses[0])
        };
        assert!(
            own.distance_to_centerline(s.x, s.y) <= 0.5 * lane + 0.2,
            "state {i} far from its own lane"
        );
        // Away from the change itself the vehicle is nearer its own lane than the other.
        if i + 5 < split || i > split + 5 {
            assert!(
                own.distance_to_centerline(s.x, s.y) < other.distance_to_centerline(s.x, s.y),
                "state {i}"
            );
        }
    }
    // The two lanes are a lane apart.
    let p = courses[0].centerline()[courses[0].centerline().len() / 2];
    let d = courses[1].distance_to_centerline(p[0], p[1]);
    assert!((d - lane).abs() < 1.0, "the lanes are {d} m apart");
}

#[test]
fn fit_one_vehicle_and_all_with_road_users() {
    let dir = tempfile::tempdir().unwrap();
    let f = data(US101_3);
    let f = f.to_str().unwrap();
    let one = dir.path().join("one.json");
    ok(run(&[
        "fit",
        "--commonroad",
        f,
        "--vehicle",
        "363",
        "--risk",
        "path",
        "--out",
        one.to_str().unwrap(),
    ]));
    let v = json(&one);
    assert_eq!(v["risk"], "path");
    assert_eq!(
        v["samples"].as_u64(),
        Some(31),
        "32 states give 31 derived controls"
    );
    assert_eq!(v["source"]["road_users"].as_u64(), Some(11));
    for w in ["A", "B", "C", "D", "E", "F"] {
        assert!(v.get(w).is_some(), "{w}");
    }
    let all = dir.path().join("all.json");
    ok(run(&[
        "fit",
        "--commonroad",
        f,
        "--all",
        "--risk",
        "path",
        "--no-intervals",
        "--out",
        all.to_str().unwrap(),
    ]));
    let v = json(&all);
    // 12 vehicles of 384 states: 372 samples in the pooled fit.
    assert_eq!(v["samples"].as_u64(), Some(372));
    let vs = v["vehicles"].as_array().unwrap();
    assert_eq!(vs.len(), 12);
    assert!(vs
        .iter()
        .all(|o| o.get("error").is_none() && o["samples"].as_u64() == Some(31)));
    assert_eq!(v["source"]["lane_changes"].as_u64(), Some(1));
    // The pooled fit is not any one vehicle's: its E lies inside their range.
    let es: Vec<f64> = vs.iter().filter_map(|o| o["E"].as_f64()).collect();
    let e = v["E"].as_f64().unwrap();
    assert!(
        es.iter().any(|&x| x < e) && es.iter().any(|&x| x > e),
        "{e} vs {es:?}"
    );
    // params-table reads both: the vehicles' distribution, and the pooled fit with --whole.
    let o = ok(run(&["params-table", all.to_str().unwrap()]));
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(t.contains("over 12 fits") && t.contains("| F |"), "{t}");
    let o = ok(run(&["params-table", "--whole", all.to_str().unwrap()]));
    assert!(String::from_utf8_lossy(&o.stdout).contains("over 1 fit (1 file)"));
    // Too short for its own fit: reported and skipped, the pool unchanged.
    let o = ok(run(&[
        "fit",
        "--commonroad",
        f,
        "--all",
        "--min-states",
        "40",
        "--no-intervals",
        "--out",
        all.to_str().unwrap(),
    ]));
    let v = json(&all);
    assert_eq!(v["samples"].as_u64(), Some(372));
    assert!(v["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .all(|o| o["error"].as_str().is_some_and(|e| e.contains("too short"))));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .lines()
            .filter(|l| l.contains("skipped"))
            .count()
            == 12
    );
}

#[test]
fn the_2020a_file_and_the_urban_one_fit() {
    let dir = tempfile::tempdir().unwrap();
    for (name, limit) in [(US101_4, None), (LANKER, Some([13.4112, 11.176]))] {
        let out = dir.path().join("all.json");
        ok(run(&[
            "fit",
            "--commonroad",
            data(name).to_str().unwrap(),
            "--all",
            "--risk",
            "paper",
            "--no-intervals",
            "--out",
            out.to_str().unwrap(),
        ]));
        let v = json(&out);
        assert!(v["samples"].as_u64().unwrap() > 800, "{name}");
        assert_eq!(v["risk"], "paper");
        for o in v["vehicles"].as_array().unwrap() {
            let Some(src) = o.get("source") else { continue };
            for s in src["lane_segments"].as_array().unwrap() {
                let ts = s["target_speed"].as_f64().unwrap();
                match limit {
                    Some(l) => assert!(
                        l.contains(&ts) && s["target_speed_source"] == "speed limit",
                        "{name}: {s}"
                    ),
                    None => assert_eq!(s["target_speed_source"], "first speed", "{name}"),
                }
            }
        }
    }
}

#[test]
fn evaluate_writes_errors_against_the_baseline_reproducibly() {
    let dir = tempfile::tempdir().unwrap();
    let f = data(US101_4);
    let f = f.to_str().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    for (d, seed) in [(&a, "1"), (&b, "1"), (&c, "2")] {
        ok(run(&[
            "evaluate",
            "--commonroad",
            f,
            "--risk",
            "path",
            "--samples",
            "30",
            "--seed",
            seed,
            "--out",
            d.to_str().unwrap(),
        ]));
    }
    let csv = read(a.join("errors.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("vehicle,horizon,model_error,baseline_error")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    // 22 vehicles, alternate ones predicted: 11 at 1 s, fewer at 4 s (tracks of 3-80 steps).
    let at = |h: &str| rows.iter().filter(|r| r[1] == h).count();
    assert_eq!(at("1"), 11);
    assert!(at("4") > 0 && at("4") <= at("2") && at("2") <= at("1"));
    for r in &rows {
        let (m, b): (f64, f64) = (r[2].parse().unwrap(), r[3].parse().unwrap());
        assert!(
            m.is_finite() && b.is_finite() && m >= 0.0 && b >= 0.0,
            "{r:?}"
        );
    }
    assert_eq!(csv, read(b.join("errors.csv")), "same seed, same numbers");
    assert_ne!(
        csv,
        read(c.join("errors.csv")),
        "another seed, other samples"
    );
    let md = read(a.join("summary.md"));
    assert!(
        md.contains("| 4 |") && md.contains("median baseline error"),
        "{md}"
    );
    let fig = std::fs::read_dir(a.join("fig"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".png"))
        .count();
    assert_eq!(fig, 1);
}

#[test]
fn bad_input_is_one_line_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    // --fit-users is a `path` option of real-data fits.
    let us = data(US101_3);
    let e = fails(&[
        "fit",
        "--commonroad",
        us.to_str().unwrap(),
        "--vehicle",
        "363",
        "--fit-users",
        "all",
    ]);
    assert!(e.contains("--fit-users goes with --risk path"), "{e}");
    let e = fails(&["fit", "--log", "x.csv", "--fit-users", "all"]);
    assert!(e.contains("go with --commonroad or --ngsim"), "{e}");
    let text = std::fs::read_to_string(data(US101_3)).unwrap();
    // Line 3932 holds vehicle 363's first <x>.
    let bad = text.replacen("<x>20.3796</x>", "<x>20.3.796</x>", 1);
    let line = 1 + text[..text.find("<x>20.3796</x>").unwrap()]
        .matches('\n')
        .count();
    let p = dir.path().join("bad.xml");
    std::fs::write(&p, bad).unwrap();
    let e = fails(&[
        "fit",
        "--commonroad",
        p.to_str().unwrap(),
        "--vehicle",
        "363",
    ]);
    assert!(
        e.contains(&format!(
            "bad.xml:{line}:11: <x> \"20.3.796\" is not a finite number"
        )),
        "{e}"
    );
    std::fs::write(&p, &text[..text.len() / 3]).unwrap();
    let e = fails(&[
        "course",
        "export",
        "--commonroad",
        p.to_str().unwrap(),
        "--vehicle",
        "363",
        "--out",
        dir.path().join("c.json").to_str().unwrap(),
    ]);
    assert!(
        e.contains("bad.xml:") && (e.contains("truncated") || e.contains("malformed")),
        "{e}"
    );
    let e = fails(&[
        "fit",
        "--commonroad",
        data(US101_3).to_str().unwrap(),
        "--vehicle",
        "nobody",
    ]);
    assert!(
        e.contains("no dynamic obstacle (vehicle) with id \"nobody\""),
        "{e}"
    );
    let e = fails(&["fit", "--commonroad", data(US101_3).to_str().unwrap()]);
    assert!(e.contains("--vehicle ID or --all"), "{e}");
    // A vehicle of 2 states is reported as too short, never a crash.
    let two = r#"<commonRoad timeStepSize="0.1" commonRoadVersion="2020a">
  <lanelet id="1">
    <leftBound><point><x>0</x><y>2</y></point><point><x>100</x><y>2</y></point></leftBound>
    <rightBound><point><x>0</x><y>-2</y></point><point><x>100</x><y>-2</y></point></rightBound>
  </lanelet>
  <dynamicObstacle id="7"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>
    <initialState><position><point><x>1</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time><velocity><exact>10</exact></velocity></initialState>
    <trajectory><state><position><point><x>2</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>1</exact></time><velocity><exact>10</exact></velocity></state></trajectory>
  </dynamicObstacle>
</commonRoad>
"#;
    std::fs::write(&p, two).unwrap();
    let e = fails(&["fit", "--commonroad", p.to_str().unwrap(), "--vehicle", "7"]);
    assert!(e.contains("too short: 2 state(s)"), "{e}");
    let e = fails(&["fit", "--commonroad", p.to_str().unwrap(), "--all"]);
    assert!(e.contains("no vehicle has the 3 states"), "{e}");
}

/// An NGSIM CSV written here (the data set is not reachable from the tests): the published
/// header, feet, 10 Hz. Vehicle 2 follows 1 in lane 2; vehicle 3 changes from lane 3 to 2.
fn ngsim_csv() -> String {
    let mut s = String::from("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway\n");
    for f in 0..60i64 {
        let t = f as f64 * 0.1;
        // Leader at 40 ft/s slowing to 30; follower 80 ft behind at 45 ft/s easing off.
        let v1 = 40.0 - 10.0 * (t / 6.0);
        let y1 = 200.0 + 40.0 * t - 10.0 * t * t / 12.0;
        let v2 = 45.0 - 12.0 * (t / 6.0);
        let y2 = 120.0 + 45.0 * t - 12.0 * t * t / 12.0;
        // Lane changer: Local_X from 30 ft (lane 3 centre) to 18 ft (lane 2) between 2 and 4 s.
        let x3 = if t < 2.0 {
            30.0
        } else if t > 4.0 {
            18.0
        } else {
            30.0 - 12.0 * (t - 2.0) / 2.0
        };
        let lane3 = if x3 > 24.0 { 3 } else { 2 };
        let g = 1_113_433_136_100i64 + f * 100;
        s.push_str(&format!(
            "1,{},60,{g},18.0,{y1:.3},0,0,15.0,6.0,2,{v1:.3},0,2,0,2,0,0\n",
            1000 + f
        ));
        s.push_str(&format!(
            "2,{},60,{g},18.0,{y2:.3},0,0,16.0,6.5,2,{v2:.3},0,2,1,0,0,0\n",
            1000 + f
        ));
        s.push_str(&format!(
            "3,{},60,{g},{x3:.3},{:.3},0,0,14.0,6.0,2,38.000,0,{lane3},0,0,0,0\n",
            1000 + f,
            100.0 + 38.0 * t
        ));
    }
    s
}

#[test]
fn ngsim_fits_with_lane_changes_and_road_users() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("trajectories.csv");
    std::fs::write(&p, ngsim_csv()).unwrap();
    let f = p.to_str().unwrap();
    let out = dir.path().join("fit.json");
    ok(run(&[
        "fit",
        "--ngsim",
        f,
        "--vehicle",
        "3",
        "--risk",
        "path",
        "--no-intervals",
        "--out",
        out.to_str().unwrap(),
    ]));
    let v = json(&out);
    assert_eq!(v["source"]["ngsim"].as_str(), Some(f));
    assert_eq!(
        (
            v["source"]["lane_changes"].as_u64(),
            v["samples"].as_u64(),
            v["source"]["road_users"].as_u64()
        ),
        (Some(1), Some(59), Some(2))
    );
    let segs = v["source"]["lane_segments"].as_array().unwrap();
    assert_eq!(
        (
            segs[0]["lanelets"][0].as_i64(),
            segs[1]["lanelets"][0].as_i64()
        ),
        (Some(3), Some(2))
    );
    // 38 ft/s = 11.58 m/s, the first speed (NGSIM gives no speed limit).
    assert!((segs[0]["target_speed"].as_f64().unwrap() - 38.0 * 0.3048).abs() < 1e-9);
    assert!((v["source"]["length"].as_f64().unwrap() - 14.0 * 0.3048).abs() < 1e-12);
    ok(run(&[
        "fit",
        "--ngsim",
        f,
        "--all",
        "--risk",
        "path",
        "--no-intervals",
        "--out",
        out.to_str().unwrap(),
    ]));
    let v = json(&out);
    assert_eq!(
        (
            v["samples"].as_u64(),
            v["vehicles"].as_array().unwrap().len()
        ),
        (Some(177), 3)
    );
    // The road users are seen where they are: the follower's road-user feature varies (its
    // leader is ahead of it). (The leader's varies too now that road users behind the car in
    // another lane count: these vehicles change lanes.)
    let f_reason = |k: usize| {
        v["vehicles"][k]["unidentified"]
            .as_array()
            .unwrap()
            .iter()
            .find(|u| u["weight"] == "F")
            .map(|u| u["reason"].as_str().unwrap().to_string())
    };
    assert_eq!(
        (
            v["vehicles"][0]["vehicle"].as_str(),
            v["vehicles"][1]["vehicle"].as_str()
        ),
        (Some("1"), Some("2"))
    );
    assert_ne!(f_reason(1).as_deref(), Some("constant"));
    // A frame given twice is one line with its line and column, exit 2.
    let text = ngsim_csv();
    let dup = text.replacen("1,1001,", "1,1000,", 1);
    let line = 1 + text[..text.find("1,1001,").unwrap()].matches('\n').count();
    std::fs::write(&p, dup).unwrap();
    let e = fails(&["fit", "--ngsim", f, "--vehicle", "1"]);
    assert!(
        e.contains(&format!(
            "trajectories.csv:{line}:2: vehicle 1: frame 1000 is given twice"
        )),
        "{e}"
    );
}

/// NGSIM's original header-less white-space `.txt` (the same rows without the header) reads as
/// the CSV does, and `course export --ngsim` and `evaluate --ngsim` take it as they take a
/// CommonRoad file.
#[test]
fn ngsim_text_files_export_fit_and_evaluate_like_the_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trajectories.csv");
    let txt = dir.path().join("trajectories-0750am-0805am.txt");
    let text = ngsim_csv();
    std::fs::write(&csv, &text).unwrap();
    std::fs::write(
        &txt,
        text.lines()
            .skip(1)
            .map(|l| format!("{}\r\n", l.replace(',', "    ")))
            .collect::<String>(),
    )
    .unwrap();
    let (c, t) = (csv.to_str().unwrap(), txt.to_str().unwrap());
    let out = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    for (f, o) in [(c, out("a.json")), (t, out("b.json"))] {
        ok(run(&[
            "fit",
            "--ngsim",
            f,
            "--vehicle",
            "3",
            "--risk",
            "path",
            "--no-intervals",
            "--out",
            &o,
        ]));
    }
    let (a, b) = (
        json(Path::new(&out("a.json"))),
        json(Path::new(&out("b.json"))),
    );
    assert_eq!(
        (&a["weights"], &a["log_likelihood"], &a["samples"]),
        (&b["weights"], &b["log_likelihood"], &b["samples"])
    );
    for (f, o) in [(c, out("a.course.json")), (t, out("b.course.json"))] {
        ok(run(&[
            "course",
            "export",
            "--ngsim",
            f,
            "--vehicle",
            "3",
            "--segment",
            "1",
            "--out",
            &o,
        ]));
    }
    assert_eq!(
        read(PathBuf::from(out("a.course.json"))),
        read(PathBuf::from(out("b.course.json")))
    );
    let course: CourseFile =
        serde_json::from_str(&read(PathBuf::from(out("b.course.json")))).unwrap();
    Course::new(course).unwrap();
    for (f, o) in [(c, out("ev-a")), (t, out("ev-b"))] {
        ok(run(&[
            "evaluate",
            "--ngsim",
            f,
            "--horizons",
            "1,2",
            "--samples",
            "20",
            "--out",
            &o,
        ]));
    }
    assert_eq!(
        read(Path::new(&out("ev-a")).join("errors.csv")),
        read(Path::new(&out("ev-b")).join("errors.csv"))
    );
    // Hostile rows: one line naming file, line and column, exit 2.
    std::fs::write(
        &txt,
        "1 1000 60 0 18.0 200 0 0 15 6 2 40 0 4000000000 0 0 0 0\n",
    )
    .unwrap();
    let e = fails(&[
        "course",
        "export",
        "--ngsim",
        t,
        "--vehicle",
        "1",
        "--out",
        &out("x.json"),
    ]);
    assert!(
        e.contains(
            "trajectories-0750am-0805am.txt:1:14: Lane_ID = 4000000000: more than 1000 lanes"
        ),
        "{e}"
    );
    let e = fails(&["evaluate", "--ngsim", "/dev/zero", "--out", &out("z")]);
    assert!(e.contains("/dev/zero:1:1: a NUL byte"), "{e}");
}

/// Several scenes in one pooled fit (`--commonroad` repeated, `--fit-on`), each with its own
/// lanelets and road users, and a score on a scene held out of the fit (`--score-on`, here an
/// NGSIM file).
#[test]
fn pooled_fit_across_scenes_and_held_out_score() {
    let dir = tempfile::tempdir().unwrap();
    let ng = dir.path().join("held-out.csv");
    std::fs::write(&ng, ngsim_csv()).unwrap();
    let (a, b) = (data(US101_3), data("DEU_A9-3_1_T-1.xml"));
    let (a, b, ng) = (
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        ng.to_str().unwrap(),
    );
    let out = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let common = ["--risk", "path", "--no-intervals", "--preview", "1.0"];
    let mut args = vec!["fit", "--commonroad", a, "--commonroad", b, "--all"];
    args.extend(common);
    let o1 = out("pooled.json");
    args.extend(["--out", &o1]);
    ok(run(&args));
    let mut args = vec!["fit", "--fit-on", a, "--fit-on", b, "--score-on", ng];
    args.extend(common);
    let o2 = out("scored.json");
    args.extend(["--out", &o2]);
    ok(run(&args));
    let (p, s) = (json(Path::new(&o1)), json(Path::new(&o2)));
    // Each scene's samples as its own pooled fit has them: 372 and 228 (one A9 vehicle has too
    // few states and is skipped from the pool).
    let scenes = p["source"]["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 2);
    let per_scene: Vec<usize> = scenes
        .iter()
        .map(|x| x["pooled_vehicles"].as_array().unwrap().len())
        .collect();
    assert_eq!(per_scene, [12, 8]);
    assert_eq!(p["samples"].as_u64(), Some(372 + 228));
    assert_eq!(p["vehicles"].as_array().unwrap().len(), 21);
    for w in ["A", "C", "D", "E", "F"] {
        assert_eq!(p[w], s[w], "{w}: the same pooled fit either way");
    }
    let h = &s["held_out"];
    assert_eq!(h["samples"].as_u64(), Some(177));
    let (ll, own, uni) = (
        h["loglik_per_sample"].as_f64().unwrap(),
        h["own_fit_loglik_per_sample"].as_f64().unwrap(),
        h["uniform_loglik_per_sample"].as_f64().unwrap(),
    );
    println!("held out: {ll:.3} per sample, own fit {own:.3}, uniform {uni:.3}");
    // Its own fit (same preview) is the best any weights do on it; the uniform policy is
    // ln(1/609) per sample.
    assert!(own >= ll - 1e-9, "{own} < {ll}");
    assert!((uni + (609f64).ln()).abs() < 1e-9, "{uni}");
    let e = fails(&[
        "fit",
        "--commonroad",
        a,
        "--commonroad",
        b,
        "--vehicle",
        "394",
    ]);
    assert!(e.contains("add --all"), "{e}");
    let e = fails(&["fit", "--fit-on", a, "--score-on", "/dev/zero"]);
    assert!(e.contains("/dev/zero:1:1: a NUL byte"), "{e}");
}
