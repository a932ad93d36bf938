//! The desired speed of `path` egos follows SUMO's convention against the real SUMO: the speed
//! limit of the lane the ego is on times its speed factor, capped by its vType's `maxSpeed`;
//! `--target-speed` overrides it; a limit that changes between two edges is followed.

mod common;

use std::path::{Path, PathBuf};

/// The `human` population's median driver under `path` (A..F; C at the population's floor).
const MEDIAN: &str = "0.544,35,0.2,1.416,40.782,0.85";

/// An ego vType with speed factor 1.1 (no deviation) and `maxSpeed` 31 m/s.
const EGO: &str =
    r#"<vType id="ego" length="4.5" width="1.8" maxSpeed="31" speedFactor="1.1" speedDev="0"/>"#;

/// A one-lane straight of edges `e0, e1, ...` (3.2 m lanes), edge `k` `lengths[k]` m long with
/// a `limits[k]` m/s limit, route `ego` over all of them, and a sumocfg ending at 400 s.
fn road(dir: &Path, lengths: &[f64], limits: &[f64]) -> PathBuf {
    let mut x = 0.0;
    let mut nodes = String::from(r#"<nodes><node id="n0" x="0" y="0"/>"#);
    let mut edges = String::from("<edges>");
    for (k, (l, v)) in lengths.iter().zip(limits).enumerate() {
        x += l;
        nodes.push_str(&format!(r#"<node id="n{}" x="{x}" y="0"/>"#, k + 1));
        edges.push_str(&format!(
            r#"<edge id="e{k}" from="n{k}" to="n{}" numLanes="1" speed="{v}" width="3.2"/>"#,
            k + 1
        ));
    }
    nodes.push_str("</nodes>");
    edges.push_str("</edges>");
    std::fs::write(dir.join("n.nod.xml"), nodes).unwrap();
    std::fs::write(dir.join("n.edg.xml"), edges).unwrap();
    common::netconvert(dir);
    let route: Vec<String> = (0..lengths.len()).map(|k| format!("e{k}")).collect();
    std::fs::write(
        dir.join("r.rou.xml"),
        format!(
            "<routes>\n    {EGO}\n    <route id=\"ego\" edges=\"{}\"/>\n</routes>\n",
            route.join(" ")
        ),
    )
    .unwrap();
    let cfg = dir.join("s.sumocfg");
    std::fs::write(&cfg, "<configuration>\n<input><net-file value=\"n.net.xml\"/><route-files value=\"r.rou.xml\"/></input>\n<time><end value=\"400\"/></time>\n</configuration>\n").unwrap();
    cfg
}

/// A summary row (column -> value) and the ego's `(time, x, speed)` of every step.
type Outcome = (
    std::collections::HashMap<String, String>,
    Vec<(f64, f64, f64)>,
);

/// Runs the median driver once on `cfg` with `extra` options; its summary row and, from the
/// FCD output, `(time, x, speed)` of every step.
fn run(cfg: &Path, out: &Path, extra: &[&str]) -> Outcome {
    common::ok(
        common::exe()
            .args(["sumo", "run", "--scenario"])
            .arg(cfg)
            .args([
                "--risk",
                "path",
                "--params",
                MEDIAN,
                "--seed",
                "3",
                "--max-time",
                "300",
            ])
            .args(extra)
            .arg("--out")
            .arg(out)
            .env("SUMO_HOME", common::sumo_home())
            .output()
            .unwrap(),
    );
    let row = common::summary_rows(out).into_iter().next().unwrap();
    let text = common::read(out.join("runs/run-00000/fcd.xml"));
    let attr = |l: &str, k: &str| -> Option<f64> {
        l.split(&format!(" {k}=\""))
            .nth(1)
            .and_then(|r| r.split('"').next())
            .and_then(|v| v.parse().ok())
    };
    let (mut t, mut track) = (0.0, Vec::new());
    for l in text.lines() {
        if l.contains("<timestep") {
            t = attr(l, "time").unwrap();
        } else if l.contains("<vehicle ") {
            track.push((t, attr(l, "x").unwrap(), attr(l, "speed").unwrap()));
        }
    }
    (row, track)
}

/// The median of `|v - target|` over the samples of `track` with `x` in `from..to`.
fn median_error(track: &[(f64, f64, f64)], from: f64, to: f64, target: f64) -> f64 {
    let mut e: Vec<f64> = track
        .iter()
        .filter(|s| (from..to).contains(&s.1))
        .map(|s| (s.2 - target).abs())
        .collect();
    assert!(e.len() > 50, "{} samples in {from}..{to} m", e.len());
    e.sort_by(f64::total_cmp);
    eprintln!(
        "{from}..{to} m against {target}: median error {} over {} samples",
        e[e.len() / 2],
        e.len()
    );
    e[e.len() / 2]
}

#[test]
fn a_path_ego_holds_the_limit_times_its_speed_factor_capped_by_max_speed() {
    let d = tempfile::tempdir().unwrap();
    let cfg = road(d.path(), &[4000.0], &[30.0]);
    // 30 m/s x 1.1 = 33, capped by maxSpeed 31.
    let (row, track) = run(&cfg, &d.path().join("limit"), &[]);
    let err = median_error(&track, 1000.0, 3900.0, 31.0);
    assert!(err <= 1.0, "median |v - 31| = {err} m/s");
    // The summary measures the error against the ego's own desired speed (31, not the
    // course's 20): the departure at 20 m/s costs some of it, the rest is small.
    let mean: f64 = row["mean_speed_error"].parse().unwrap();
    assert!(mean < 2.0, "mean speed error {mean} against 31 m/s");
    assert_eq!(row["finished"], "true");
    // --target-speed overrides the convention.
    let (row, track) = run(&cfg, &d.path().join("fixed"), &["--target-speed", "15"]);
    let err = median_error(&track, 300.0, 3900.0, 15.0);
    assert!(err <= 1.0, "median |v - 15| = {err} m/s");
    let mean: f64 = row["mean_speed_error"].parse().unwrap();
    assert!(mean < 1.0, "mean speed error {mean} against 15 m/s");
}

#[test]
fn a_path_ego_follows_a_lower_limit_on_the_next_edge() {
    let d = tempfile::tempdir().unwrap();
    // 2 km at 30 m/s (desired 31: the cap), then 2 km at 20 m/s (desired 22).
    let cfg = road(d.path(), &[2000.0, 2000.0], &[30.0, 20.0]);
    let (_, track) = run(&cfg, &d.path().join("out"), &[]);
    let first = median_error(&track, 1000.0, 1990.0, 31.0);
    assert!(first <= 1.0, "first edge: median |v - 31| = {first} m/s");
    let second = median_error(&track, 2400.0, 3900.0, 22.0);
    assert!(second <= 1.0, "second edge: median |v - 22| = {second} m/s");
}
