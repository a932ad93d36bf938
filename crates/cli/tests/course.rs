//! `riskfield course ...` end to end: both export forms, plotting, and one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use riskfield_model::course::CourseFile;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn night() -> PathBuf {
    repo().join("sumo-scenarios/night-course")
}

fn riskfield(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn ok(args: &[&str]) {
    let out = riskfield(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Exit status 2 and exactly one line on stderr, which is returned.
fn one_line_error(args: &[&str]) -> String {
    let out = riskfield(args);
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn load(p: &Path) -> CourseFile {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn both_export_forms_agree_on_the_night_course() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    ok(&[
        "course",
        "export",
        "--scenario",
        s(&night()),
        "--out",
        s(&a),
    ]);
    let edges: Vec<String> = (0..37).map(|i| format!("e{i:02}")).collect();
    let (net, rou) = (
        night().join("night-course.net.xml"),
        night().join("night-course.rou.xml"),
    );
    ok(&[
        "course",
        "export",
        "--net",
        s(&net),
        "--route",
        &edges.join(","),
        "--lane",
        "0",
        "--obstacles",
        s(&rou),
        "--out",
        s(&b),
    ]);
    let (fa, fb) = (load(&a), load(&b));
    assert_eq!(fa, fb);
    assert_eq!(fa.obstacles.len(), 4);
    assert_eq!(fa.target_speed, 20.0);
    let course = riskfield_model::course::Course::new(fa).unwrap();
    assert!((course.length() - 4800.0).abs() < 48.0);
}

#[test]
fn exports_a_debian_game_network_and_plots_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid6.json");
    ok(&[
        "course",
        "export",
        "--net",
        "/usr/share/sumo/tools/game/grid6/grid6.net.xml",
        "--route",
        "left0to0/0,0/0to1/0,1/0tobottom1,gneE29,bottom_out",
        "--target-speed",
        "13.9",
        "--out",
        s(&out),
    ]);
    let f = load(&out);
    assert!(f.obstacles.is_empty());
    assert_eq!(f.target_speed, 13.9);
    let png = dir.path().join("grid6.svg");
    ok(&["course", "plot", "--course", s(&out), "--out", s(&png)]);
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
}

#[test]
fn bad_inputs_end_with_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let net = std::fs::read_to_string(night().join("night-course.net.xml")).unwrap();
    let cut: String = net.lines().take(40).collect::<Vec<_>>().join("\n");
    let truncated = dir.path().join("t.net.xml");
    std::fs::write(&truncated, cut + "\n    <lane id=\"e0").unwrap();
    let out = dir.path().join("x.json");
    let e = one_line_error(&[
        "course",
        "export",
        "--net",
        s(&truncated),
        "--route",
        "e00",
        "--out",
        s(&out),
    ]);
    assert!(e.contains(&format!("{}:41:", truncated.display())), "{e}");

    let e = one_line_error(&[
        "course",
        "export",
        "--net",
        s(&night().join("night-course.net.xml")),
        "--route",
        "e00,e05",
        "--out",
        s(&out),
    ]);
    assert!(e.contains("edge e00 does not connect to edge e05"), "{e}");

    let e = one_line_error(&[
        "course",
        "export",
        "--scenario",
        s(dir.path()),
        "--out",
        s(&out),
    ]);
    assert!(e.contains("no .sumocfg file"), "{e}");
    assert!(!out.exists());
}
