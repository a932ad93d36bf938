//! Issue 12: inputs at numeric extremes and unbounded counts end with one line and exit 2
//! (or just work), never a panic, a hang or an allocation abort; and the README's command
//! forms with negative values run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const PARAMS: &str = "0.544,16.349,0,1.416,40.782";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs the binary, killing it after `limit` (a hang fails the test instead of stalling it).
fn run_for(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().ok();
            panic!("{args:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn run(args: &[&str]) -> Output {
    run_for(args, Duration::from_secs(120))
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Exit status 2 and exactly one line on stderr, which is returned.
fn one_line_error(args: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("memory allocation"),
        "{err}"
    );
    err
}

/// A straight 1 km course with three tires, and a 300-row log driven on it.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let course = dir.join("course.json");
    let pts: Vec<[f64; 2]> = (0..=100).map(|i| [i as f64 * 10.0, 0.0]).collect();
    let json = serde_json::json!({"centerline": pts, "obstacles": [[150.0, 0.0], [400.0, 0.0], [700.0, 0.0]]});
    std::fs::write(&course, json.to_string()).unwrap();
    let log = dir.join("log.csv");
    ok(&[
        "simulate",
        "--course",
        s(&course),
        "--params",
        PARAMS,
        "--steps",
        "300",
        "--out",
        s(&log),
    ]);
    (course, log)
}

#[test]
fn numeric_extremes_of_simulate_end_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let (course, _) = setup(dir.path());
    let out = dir.path().join("o.csv");
    let (c, o) = (s(&course).to_string(), s(&out).to_string());
    let sim = |extra: &[&'static str]| -> Vec<String> {
        let mut a: Vec<String> = ["simulate", "--course", &c, "--params", PARAMS, "--out", &o]
            .map(String::from)
            .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let sim = |extra: &[&'static str]| -> Vec<&'static str> {
        sim(extra)
            .into_iter()
            .map(|x| &*Box::leak(x.into_boxed_str()))
            .collect()
    };
    // Panicked with an index out of bounds in course.rs.
    let e = one_line_error(&sim(&["--dt", "1e308", "--steps", "5"]));
    assert!(
        e.contains("--dt") && e.contains("1e308 s is more than the 1e6 s allowed"),
        "{e}"
    );
    let e = one_line_error(&sim(&["--preview", "1e308", "--steps", "5"]));
    assert!(e.contains("--preview"), "{e}");
    // Aborted with "memory allocation failed".
    let e = one_line_error(&sim(&["--steps", "1000000000000"]));
    assert!(e.contains("--steps") && e.contains("0..=10000000"), "{e}");
    let e = one_line_error(&sim(&[
        "--steps",
        "5",
        "--u1-grid",
        "-1:1:1000",
        "--u2-grid",
        "-1:1:1000",
    ]));
    assert_eq!(
        e.trim_end(),
        "error: invalid control grid: 1000 x 1000 = 1000000 controls: at most 10201 are allowed"
    );
    let e = one_line_error(&sim(&["--steps", "5", "--u1-grid", "-1:1:99999999999"]));
    assert!(e.contains("at most 1001"), "{e}");
}

#[test]
fn huge_course_coordinates_neither_hang_nor_grow() {
    let dir = tempfile::tempdir().unwrap();
    let (_, log) = setup(dir.path());
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::copy(&log, logs.join("a.csv")).unwrap();
    let out = dir.path().join("o.csv");
    // Hung in GridIndex::build at 8 MB.
    let huge = dir.path().join("huge.json");
    std::fs::write(&huge, r#"{"centerline": [[0,0],[1e308,0],[1e308,1e308]]}"#).unwrap();
    let e = one_line_error(&[
        "simulate",
        "--course",
        s(&huge),
        "--params",
        PARAMS,
        "--steps",
        "5",
        "--out",
        s(&out),
    ]);
    assert!(
        e.starts_with(&format!(
            "error: {}:1: invalid course: point 1 (1e308, 0e0) is more than 1e8 m from the origin",
            huge.display()
        )),
        "{e}"
    );
    let e = one_line_error(&[
        "evaluate",
        "--course",
        s(&huge),
        "--logs",
        s(&logs),
        "--out",
        s(&dir.path().join("ev")),
    ]);
    assert!(e.contains("more than 1e8 m from the origin"), "{e}");
    // One 1e9 m segment grew past 4 GB in 30 s; a long diagonal one inside the limit takes
    // a bounded index and works.
    let long = dir.path().join("long.json");
    std::fs::write(&long, r#"{"centerline": [[0,0],[1e9,0]]}"#).unwrap();
    one_line_error(&[
        "simulate",
        "--course",
        s(&long),
        "--params",
        PARAMS,
        "--steps",
        "5",
        "--out",
        s(&out),
    ]);
    std::fs::write(
        &long,
        r#"{"centerline": [[0,0],[10,0],[7e7,7e7],[-9e7,9e7]]}"#,
    )
    .unwrap();
    let o = run_for(
        &[
            "simulate",
            "--course",
            s(&long),
            "--params",
            PARAMS,
            "--steps",
            "20",
            "--out",
            s(&out),
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The same through `course export --net`.
    let net =
        std::fs::read_to_string(repo().join("sumo-scenarios/night-course/night-course.net.xml"))
            .unwrap();
    let shape = "shape=\"0.00,-1.50 249.85,-1.50\"";
    assert!(net.contains(shape));
    let big = dir.path().join("big.net.xml");
    std::fs::write(
        &big,
        net.replacen(shape, "shape=\"0.00,-1.50 1e9,-1.50\"", 1),
    )
    .unwrap();
    let e = one_line_error(&[
        "course",
        "export",
        "--net",
        s(&big),
        "--route",
        "e00",
        "--out",
        s(&dir.path().join("x.json")),
    ]);
    assert!(
        e.contains(s(&big)) && e.contains("more than 1e8 m from the origin"),
        "{e}"
    );
    std::fs::write(&big, net.replacen(shape, "shape=\"0.00,-1.50 5e7,5e7\"", 1)).unwrap();
    ok(&[
        "course",
        "export",
        "--net",
        s(&big),
        "--route",
        "e00",
        "--out",
        s(&dir.path().join("x.json")),
    ]);
}

#[test]
fn a_one_point_lane_shape_is_refused_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let net =
        std::fs::read_to_string(repo().join("sumo-scenarios/night-course/night-course.net.xml"))
            .unwrap();
    let (k, _) = net
        .lines()
        .enumerate()
        .find(|(_, l)| l.contains("shape=\"0.00,-1.50 249.85,-1.50\""))
        .unwrap();
    let one = dir.path().join("one.net.xml");
    std::fs::write(
        &one,
        net.replacen(
            "shape=\"0.00,-1.50 249.85,-1.50\"",
            "shape=\"0.00,-1.50\"",
            1,
        ),
    )
    .unwrap();
    let out = dir.path().join("x.json");
    let e = one_line_error(&[
        "course",
        "export",
        "--net",
        s(&one),
        "--route",
        "e00",
        "--out",
        s(&out),
    ]);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: {}:{}: lane e00_0 has a shape of 1 point; a lane shape needs at least 2",
            one.display(),
            k + 1
        )
    );
    assert!(!out.exists());
}

#[test]
fn evaluate_and_fit_counts_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let (course, log) = setup(dir.path());
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::copy(&log, logs.join("a.csv")).unwrap();
    // Panicked in protocol.rs (the median of no sampled trajectories).
    let e = one_line_error(&[
        "evaluate",
        "--course",
        s(&course),
        "--logs",
        s(&logs),
        "--out",
        s(&dir.path().join("ev")),
        "--samples",
        "0",
        "--keep-collisions",
    ]);
    assert!(e.contains("--samples") && e.contains("1..=100000"), "{e}");
    // Ran for minutes.
    let e = one_line_error(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--threads",
        "10000",
    ]);
    assert!(e.contains("--threads") && e.contains("1..=256"), "{e}");
    // Never ended: the golden-section search stops at what floating point resolves.
    let fit = dir.path().join("fit.json");
    let o = run_for(
        &[
            "fit",
            "--course",
            s(&course),
            "--log",
            s(&log),
            "--preview-search",
            "0.2:3.0",
            "--search-tol",
            "1e-16",
            "--no-intervals",
            "--out",
            s(&fit),
        ],
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fit).unwrap()).unwrap();
    assert!(
        v["preview"]
            .as_f64()
            .is_some_and(|p| (0.2..=3.0).contains(&p)),
        "{v}"
    );
}

#[test]
fn loglik_never_prints_null() {
    let dir = tempfile::tempdir().unwrap();
    let (course, log) = setup(dir.path());
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<String> = lines[5].split(',').map(str::to_string).collect();
    cells[1] = "1e308".into();
    lines[5] = cells.join(",");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    let e = one_line_error(&[
        "loglik",
        "--course",
        s(&course),
        "--log",
        s(&bad),
        "--params",
        PARAMS,
        "--preview",
        "1.2",
    ]);
    assert!(
        e.starts_with(&format!(
            "error: {}:6: log P(u | x) = NaN at t = 0.4 (x = 1e308,",
            bad.display()
        )),
        "{e}"
    );
    assert!(e.contains("too large for the model's arithmetic"), "{e}");
    let e = one_line_error(&[
        "loglik",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--params",
        "1e308,16.349,0,1.416,40.782",
        "--preview",
        "1.2",
    ]);
    assert!(
        e.starts_with(&format!("error: {}:", log.display())) && e.contains("log P(u | x) = "),
        "{e}"
    );
    let out = ok(&[
        "loglik",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--params",
        PARAMS,
        "--preview",
        "1.2",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["loglik"].as_f64().is_some_and(f64::is_finite), "{v}");
}

#[test]
fn smaller_inconsistencies() {
    let dir = tempfile::tempdir().unwrap();
    let (course, log) = setup(dir.path());
    // A course JSON with a byte-order mark reads like one without.
    let bom = dir.path().join("bom.json");
    std::fs::write(
        &bom,
        format!("\u{feff}{}", std::fs::read_to_string(&course).unwrap()),
    )
    .unwrap();
    ok(&[
        "simulate",
        "--course",
        s(&bom),
        "--params",
        PARAMS,
        "--steps",
        "5",
        "--out",
        s(&dir.path().join("o.csv")),
    ]);
    // A duplicated column is an error, not the first of the two.
    let dup = dir.path().join("dup.csv");
    let text = std::fs::read_to_string(&log).unwrap().replacen(
        "t,x,y,v,psi,u1,u2",
        "t,x,y,v,psi,u1,u2,v",
        1,
    );
    let text: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                format!("{l}\n")
            } else {
                format!("{l},0\n")
            }
        })
        .collect();
    std::fs::write(&dup, text).unwrap();
    let e = one_line_error(&[
        "loglik",
        "--course",
        s(&course),
        "--log",
        s(&dup),
        "--params",
        PARAMS,
        "--preview",
        "1.2",
    ]);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: {}:1:8: column \"v\" appears twice (fields 4 and 8)",
            dup.display()
        )
    );
    // params-table refuses a negative weight, naming the line.
    let neg = dir.path().join("neg.json");
    std::fs::write(
        &neg,
        "{\n  \"A\": 0.5,\n  \"B\": -5, \"C\": 0, \"D\": 1, \"E\": 2\n}\n",
    )
    .unwrap();
    let e = one_line_error(&["params-table", s(&neg)]);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: {}:3: weight B = -5: a weight must be a finite number >= 0 (or null)",
            neg.display()
        )
    );
    // A 300-character driver id is refused before any run (it killed the summary after
    // every run had finished).
    let drivers = dir.path().join("drivers.csv");
    std::fs::write(
        &drivers,
        format!("id,A,B,C,D,E\n{},1,1,0,1,1\n", "x".repeat(300)),
    )
    .unwrap();
    let runs = dir.path().join("runs");
    let e = one_line_error(&[
        "sumo",
        "run",
        "--scenario",
        s(&repo().join("sumo-scenarios/night-course")),
        "--drivers",
        s(&drivers),
        "--out",
        s(&runs),
    ]);
    assert!(
        e.contains(&format!("{}:2: driver id", drivers.display()))
            && e.contains("300 characters, at most 128"),
        "{e}"
    );
    assert!(!runs.join("plan.json").exists());
}

#[test]
fn readme_forms_with_negative_values_run() {
    let dir = tempfile::tempdir().unwrap();
    let (course, log) = setup(dir.path());
    let out = dir.path().join("o.csv");
    // `--start x,y,v,psi` and the grid axes, with their negative values.
    ok(&[
        "simulate",
        "--course",
        s(&course),
        "--params",
        PARAMS,
        "--preview",
        "1.2",
        "--dt",
        "0.1",
        "--steps",
        "20",
        "--seed",
        "3",
        "--start",
        "-5,0,20,0",
        "--obstacle-term",
        "footprint",
        "--u1-grid",
        "-1:1:21",
        "--u2-grid",
        "-0.5:0.5:21",
        "--out",
        s(&out),
    ]);
    let first = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .nth(1)
        .unwrap()
        .to_string();
    assert!(first.starts_with("0,-5,0,20,0,"), "{first}");
    ok(&[
        "loglik",
        "--course",
        s(&course),
        "--log",
        s(&out),
        "--params",
        PARAMS,
        "--preview",
        "1.2",
        "--u1-grid",
        "-1:1:21",
    ]);
    // `--footprint L,W` as the README writes it, and as two words.
    for fp in [
        &["--footprint", "4.5,1.8"][..],
        &["--footprint", "4.5", "1.8"][..],
    ] {
        let mut a = vec![
            "fit",
            "--course",
            s(&course),
            "--log",
            s(&log),
            "--preview",
            "1.2",
            "--no-intervals",
            "--u1-grid",
            "-1:1:21",
        ];
        a.extend_from_slice(fp);
        ok(&a);
    }
    let e = one_line_error(&[
        "fit",
        "--course",
        s(&course),
        "--log",
        s(&log),
        "--preview",
        "1.2",
        "--footprint",
        "4.5",
    ]);
    assert!(e.contains("--footprint 4.5: expected L,W"), "{e}");
}

/// Round 3 of hostile input (issue 23): values that once hung, aborted or were written back
/// as `inf` end with one line and exit 2, the bad value echoed at most in part.
#[test]
fn round_3_extremes_end_with_one_line() {
    let nc = repo().join("sumo-scenarios/night-course");
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    let png = d.path().join("map.png");
    let p6 = "0.55,37,0.02,1.4,38,0.87";
    let bench = repo().join("crates/model/benches/night-course.json");
    for (args, want) in [
        (
            vec![
                "sumo",
                "run",
                "--depart",
                "1e9",
                "--params",
                p6,
                "--scenario",
                s(&nc),
                "--out",
                s(&out),
            ],
            "more than the 1e6 s",
        ),
        (
            vec![
                "sumo",
                "run",
                "--car-length",
                "nan",
                "--params",
                p6,
                "--scenario",
                s(&nc),
                "--out",
                s(&out),
            ],
            "--car-length",
        ),
        (
            vec![
                "sumo",
                "run",
                "--car-width",
                "1e308",
                "--params",
                p6,
                "--scenario",
                s(&nc),
                "--out",
                s(&out),
            ],
            "100 m",
        ),
        (
            vec![
                "course",
                "plot",
                "--scenario",
                s(&nc),
                "--closeup",
                "1e308",
                "--out",
                s(&png),
            ],
            "--closeup",
        ),
        (
            vec![
                "course",
                "plot",
                "--scenario",
                s(&nc),
                "--size",
                "100000",
                "100000",
                "--out",
                s(&png),
            ],
            "--size",
        ),
        (
            vec![
                "course",
                "plot",
                "--scenario",
                s(&nc),
                "--size",
                "0",
                "0",
                "--out",
                s(&png),
            ],
            "--size",
        ),
        (
            vec!["trials", "--decision-dt", "1e-9", "--out", s(&out)],
            "0.001 to 10 s",
        ),
        (
            vec!["trials", "--noise", "1e308,1e308", "--out", s(&out)],
            "at most 100 m",
        ),
        (
            vec!["idm", "--depart", "1e308", "--out", s(&out)],
            "--depart",
        ),
        (vec!["characterize", "--n", "1", "--out", s(&out)], "--n"),
        (vec!["calibrate", "--b", "1e308", "--out", s(&out)], "1e6"),
        (
            vec![
                "fit",
                "--search-tol",
                "nan",
                "--course",
                "c.json",
                "--log",
                "l.csv",
            ],
            "--search-tol",
        ),
        (
            vec![
                "simulate",
                "--course",
                s(&bench),
                "--params",
                PARAMS,
                "--u1-grid",
                "-1e308:1e308:21",
                "--steps",
                "10",
                "--out",
                s(&out),
            ],
            "--u1-grid",
        ),
        (
            vec![
                "simulate",
                "--course",
                s(&bench),
                "--params",
                PARAMS,
                "--start",
                "1e308,0,20,0",
                "--steps",
                "10",
                "--out",
                s(&out),
            ],
            "--start",
        ),
        (
            vec![
                "course",
                "export",
                "--scenario",
                s(&nc),
                "--target-speed",
                "1e308",
                "--out",
                s(&out),
            ],
            "target speed",
        ),
    ] {
        let e = one_line_error(&args);
        assert!(e.contains(want), "{args:?}: {e}");
    }
    assert!(!png.exists(), "no image left behind");
    assert!(!out.exists(), "nothing written");
    // A 100,000-digit value comes back cut to its first characters.
    let long = "9".repeat(100_000);
    let e = one_line_error(&[
        "sumo",
        "run",
        "--depart",
        &long,
        "--params",
        p6,
        "--scenario",
        s(&nc),
        "--out",
        s(&out),
    ]);
    assert!(
        e.len() < 400 && e.contains("100000 characters"),
        "{} bytes",
        e.len()
    );
}
