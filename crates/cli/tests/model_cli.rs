//! The model subcommands end to end: `simulate`, `loglik`, and one-line errors on bad input.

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

/// A 1 km course with a gentle S-bend and two tires.
fn write_course(dir: &Path) -> PathBuf {
    let pts: Vec<String> = (0..=200)
        .map(|i| {
            let x = i as f64 * 5.0;
            format!("[{x}, {}]", 20.0 * (x / 200.0).sin())
        })
        .collect();
    let p = dir.join("course.json");
    std::fs::write(
        &p,
        format!(
            "{{\"centerline\": [{}], \"obstacles\": [[300.0, {}], [700.0, {}]]}}",
            pts.join(", "),
            20.0 * 1.5f64.sin(),
            20.0 * 3.5f64.sin()
        ),
    )
    .unwrap();
    p
}

const MEDIANS: &str = "0.544,16.349,0,1.416,40.782";

#[test]
fn simulate_then_loglik() {
    let dir = tempfile::tempdir().unwrap();
    let course = write_course(dir.path());
    let log = dir.path().join("log.csv");
    let c = course.to_str().unwrap();
    let l = log.to_str().unwrap();
    let o = riskfield(&[
        "simulate", "--course", c, "--params", MEDIANS, "--steps", "300", "--seed", "5", "--out", l,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.starts_with("t,x,y,v,psi,u1,u2\n"));
    assert_eq!(text.lines().count(), 302);

    // Same seed, same bytes; another seed, another log.
    let log2 = dir.path().join("log2.csv");
    let l2 = log2.to_str().unwrap();
    assert!(riskfield(&[
        "simulate", "--course", c, "--params", MEDIANS, "--steps", "300", "--seed", "5", "--out",
        l2
    ])
    .status
    .success());
    assert_eq!(text, std::fs::read_to_string(&log2).unwrap());
    assert!(riskfield(&[
        "simulate", "--course", c, "--params", MEDIANS, "--steps", "300", "--seed", "6", "--out",
        l2
    ])
    .status
    .success());
    assert_ne!(text, std::fs::read_to_string(&log2).unwrap());

    let o = riskfield(&[
        "loglik",
        "--course",
        c,
        "--log",
        l,
        "--params",
        MEDIANS,
        "--preview",
        "1.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["samples"], 301);
    let ll_true = v["loglik"].as_f64().unwrap();
    // Every sample's log-probability is below log(1) and above log of a 1e-300 chance.
    assert!(ll_true < 0.0 && ll_true > -301.0 * 690.0, "{ll_true}");
    // The generating weights explain the data better than clearly wrong ones.
    let o = riskfield(&[
        "loglik",
        "--course",
        c,
        "--log",
        l,
        "--params",
        "0.05,16.349,0,0.1,4",
        "--preview",
        "1.2",
    ]);
    let wrong: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(wrong["loglik"].as_f64().unwrap() < ll_true);
}

fn one_line_error(args: &[&str], expect: &[&str]) {
    let o = riskfield(args);
    assert!(!o.status.success(), "{args:?} succeeded");
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().count(), 1, "not one line: {e}");
    assert!(!e.contains("panicked"), "{e}");
    for x in expect {
        assert!(e.contains(x), "{e:?} lacks {x:?}");
    }
}

#[test]
fn bad_input_gives_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let course = write_course(d);
    let c = course.to_str().unwrap();
    let out = d.join("o.csv");
    let o = out.to_str().unwrap();

    let bad_json = d.join("bad.json");
    std::fs::write(&bad_json, "{\"centerline\": [[0, 0],\n [1, 0],,]}").unwrap();
    one_line_error(
        &[
            "simulate",
            "--course",
            bad_json.to_str().unwrap(),
            "--params",
            MEDIANS,
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["bad.json:2:"],
    );

    let short = d.join("short.json");
    std::fs::write(
        &short,
        "{\n  \"obstacles\": [],\n  \"centerline\": [[0, 0]]\n}",
    )
    .unwrap();
    one_line_error(
        &[
            "simulate",
            "--course",
            short.to_str().unwrap(),
            "--params",
            MEDIANS,
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["short.json:3", "at least 2 points"],
    );

    let typo = d.join("typo.json");
    std::fs::write(
        &typo,
        "{\"centerline\": [[0, 0], [1, 0]], \"obstacle\": []}",
    )
    .unwrap();
    one_line_error(
        &[
            "simulate",
            "--course",
            typo.to_str().unwrap(),
            "--params",
            MEDIANS,
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["typo.json:1:", "unknown field `obstacle`"],
    );

    let neg = d.join("neg.json");
    std::fs::write(
        &neg,
        "{\"centerline\": [[0, 0], [1, 0]],\n\"lane_width\": -3}",
    )
    .unwrap();
    one_line_error(
        &[
            "simulate",
            "--course",
            neg.to_str().unwrap(),
            "--params",
            MEDIANS,
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["neg.json:2", "lane_width"],
    );

    one_line_error(
        &[
            "simulate",
            "--course",
            c,
            "--params",
            "1,-2,0,1,1",
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["B", "negative"],
    );
    one_line_error(
        &[
            "simulate",
            "--course",
            c,
            "--params",
            "1,NaN,0,1,1",
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["B"],
    );
    one_line_error(
        &[
            "simulate", "--course", c, "--params", "1,2,3", "--steps", "1", "--out", o,
        ],
        &["5 comma-separated"],
    );
    one_line_error(
        &[
            "simulate",
            "--course",
            "/nonexistent/c.json",
            "--params",
            MEDIANS,
            "--steps",
            "1",
            "--out",
            o,
        ],
        &["/nonexistent/c.json"],
    );

    let logs = [
        (
            "missing.csv",
            "t,x,y,psi\n0,0,0,0\n",
            vec!["missing.csv:1", "missing column \"v\""],
        ),
        (
            "text.csv",
            "t,x,y,v,psi,u1,u2\n0,0,0,20,0,0,0\n0.1,2,zz,20,0,0,0\n",
            vec!["text.csv:3:3", "not a number"],
        ),
        (
            "nan.csv",
            "t,x,y,v,psi,u1,u2\n0,0,0,NaN,0,0,0\n",
            vec!["nan.csv:2:4", "not finite"],
        ),
        (
            "time.csv",
            "t,x,y,v,psi,u1,u2\n0,0,0,20,0,0,0\n0,2,0,20,0,0,0\n",
            vec!["time.csv:3:1", "does not increase"],
        ),
    ];
    for (name, text, expect) in logs {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        one_line_error(
            &[
                "loglik",
                "--course",
                c,
                "--log",
                p.to_str().unwrap(),
                "--params",
                MEDIANS,
                "--preview",
                "1.2",
            ],
            &expect,
        );
    }
    one_line_error(
        &[
            "loglik",
            "--course",
            c,
            "--log",
            d.join("nolog.csv").to_str().unwrap(),
            "--params",
            MEDIANS,
            "--preview=-1",
        ],
        &["preview"],
    );
}
