//! `riskfield trials / evaluate / characterize / study` end to end: bad and short user logs,
//! SUMO's SL2015 drivers through the protocol (real SUMO), and a small study run twice with
//! the same seed.

mod common;

use std::path::{Path, PathBuf};

use common::{exe, ok, read};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course")
}

fn course(dir: &Path) -> PathBuf {
    let c = dir.join("course.json");
    ok(exe()
        .args(["course", "export", "--scenario"])
        .arg(scenario())
        .arg("--out")
        .arg(&c)
        .output()
        .unwrap());
    c
}

#[test]
fn a_log_in_the_users_own_format_is_a_one_line_error() {
    let d = tempfile::tempdir().unwrap();
    let c = course(d.path());
    let logs = d.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::write(
        logs.join("mine.csv"),
        "time,lat,lon,speed\n0,40.1,-86.9,20\n0.1,40.1,-86.9,20\n",
    )
    .unwrap();
    let o = exe()
        .args(["evaluate", "--course"])
        .arg(&c)
        .arg("--logs")
        .arg(&logs)
        .arg("--out")
        .arg(d.path().join("e"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].contains("mine.csv:1") && lines[0].contains("missing column \"t\""),
        "{err}"
    );
}

#[test]
fn valid_but_short_logs_are_reported_and_skipped() {
    let d = tempfile::tempdir().unwrap();
    let c = course(d.path());
    let logs = d.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    ok(exe()
        .args(["simulate", "--course"])
        .arg(&c)
        .args([
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--steps",
            "300",
            "--out",
        ])
        .arg(logs.join("short.csv"))
        .output()
        .unwrap());
    let o = ok(exe()
        .args(["evaluate", "--course"])
        .arg(&c)
        .arg("--logs")
        .arg(&logs)
        .arg("--out")
        .arg(d.path().join("e"))
        .output()
        .unwrap());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("skipped short: too short"), "{err}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 trials evaluated, 1 skipped"));
    assert!(read(d.path().join("e/trials.csv")).contains("short,skipped"));
}

#[test]
fn sl2015_drivers_from_sumo_run_through_the_protocol() {
    let d = tempfile::tempdir().unwrap();
    let t = d.path().join("trials");
    ok(exe()
        .args(["trials", "--scenario"])
        .arg(scenario())
        .args([
            "--engine",
            "sumo",
            "--sumo-model",
            "sl2015",
            "--drivers",
            "2",
            "--trials-per-driver",
            "1",
            "--seed",
            "4",
            "--out",
        ])
        .arg(&t)
        .output()
        .unwrap());
    let manifest = read(t.join("trials.json"));
    assert!(manifest.contains("\"model\": \"sl2015\""), "{manifest}");
    let e = d.path().join("eval");
    let o = ok(exe()
        .args(["evaluate", "--course"])
        .arg(t.join("course.json"))
        .arg("--logs")
        .arg(&t)
        .args(["--samples", "30", "--out"])
        .arg(&e)
        .output()
        .unwrap());
    let table = read(e.join("table2.md"));
    assert!(
        table.contains("| median |") && table.contains("baseline 1s"),
        "{table}"
    );
    let rows = read(e.join("trials.csv"));
    assert_eq!(
        rows.lines().filter(|l| l.contains(",evaluated,")).count(),
        2,
        "{rows}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "fig/fan-sl2015-0.png",
        "fig/fan-sl2015-0.svg",
        "fig/speed-sl2015-0.png",
        "fig/risk-field.png",
    ] {
        assert!(e.join(f).exists(), "{f}");
    }
}

#[test]
fn a_small_study_gives_the_same_numbers_twice() {
    let d = tempfile::tempdir().unwrap();
    let run = |out: &Path| {
        ok(exe()
            .args(["study", "--scenario"])
            .arg(scenario())
            .args([
                "--drivers",
                "2",
                "--trials-per-driver",
                "2",
                "--samples",
                "30",
                "--sl2015-trials",
                "2",
                "--compare-drivers",
                "2",
                "--path-trials",
                "4",
                "--traffic-drivers",
                "2",
                "--idm-replicates",
                "1",
                "--realism-rollouts",
                "2",
                "--seed",
                "5",
                "--out",
            ])
            .arg(out)
            .output()
            .unwrap())
    };
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    run(&a);
    run(&b);
    for f in [
        "table1.md",
        "evaluate/table2.md",
        "evaluate/trials.csv",
        "evaluate-sl2015/table2.md",
        "characterize/characterize.md",
        "characterize-paper/characterize.md",
        "sumo-compare/compare.md",
        "traffic/traffic.md",
        "idm/idm.md",
        "real-drivers.md",
        "realism/summary.csv",
        "realism/scores.csv",
    ] {
        assert_eq!(
            read(a.join(f)),
            read(b.join(f)),
            "{f} differs between two runs with the same seed"
        );
    }
    let report = read(a.join("report.md"));
    for s in [
        "**seed**: 5",
        "**SUMO**: ",
        "**project**: riskfield",
        "## Table 1",
        "## Table 2",
        "SL2015",
        "## Characterisation",
        "## SUMO comparison",
        "fig/course.png",
        "## Beyond the paper: the `path` model",
        "High B leaves a larger margin",
        "## Traffic: `human` egos",
        "### IDM as a second data source",
        "## Real drivers: NGSIM vehicles in CommonRoad scenarios",
        "Where the model does worse than the baseline",
        "## Realism: every model against the recorded drivers",
        "realism/fig/rollouts-riskfield-path.png",
        "| riskfield-path |",
    ] {
        assert!(report.contains(s), "report lacks {s:?}");
    }
    let fans = std::fs::read_dir(a.join("fig"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("real-fan-"))
        .count();
    assert_eq!(fans, 2, "the real drivers' fan figure, PNG and SVG");
    for f in [
        "fig/course.png",
        "fig/course.svg",
        "fig/parameters.png",
        "evaluate/fig/risk-field.svg",
        "characterize/fig/characterize-A.png",
        "sumo-compare/compare.png",
        "sumo-compare/compare.svg",
    ] {
        assert!(a.join(f).exists(), "{f}");
    }
}
