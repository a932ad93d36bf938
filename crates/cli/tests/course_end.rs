//! The end of the course, with real SUMO: egos that reach the end of their route on the night
//! course finish there, are measured only up to there, and drive the last metres as they drove
//! the rest (before, a preview point past the centre line's last point measured its distance to
//! that point, the ego braked and, once SUMO lost it past the lane's end, drove on around the
//! end point for seconds, and its summary's lateral metrics were those of the swerve).

mod common;

use common::{exe, ok, read};
use riskfield_model::Course;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course")
}

/// One FCD record: time, car centre (from the front bumper), speed.
#[derive(Debug, Clone, Copy)]
struct Rec {
    t: f64,
    x: f64,
    y: f64,
    v: f64,
}

/// Every vehicle's FCD records, in time order (the 4.5 m ego's front bumper converted to its centre).
fn fcd(path: &Path) -> HashMap<String, Vec<Rec>> {
    let mut out: HashMap<String, Vec<Rec>> = HashMap::new();
    let mut t = 0.0;
    for line in read(path.to_owned()).lines() {
        let attr = |k: &str| {
            line.split(&format!(" {k}=\""))
                .nth(1)
                .and_then(|r| r.split('"').next())
        };
        let num = |k: &str| attr(k).unwrap().parse::<f64>().unwrap();
        let l = line.trim_start();
        if l.starts_with("<timestep") {
            t = num("time");
        } else if l.starts_with("<vehicle") {
            let psi = (90.0 - num("angle")).to_radians();
            let (x, y) = (num("x") - 2.25 * psi.cos(), num("y") - 2.25 * psi.sin());
            out.entry(attr("id").unwrap().to_owned())
                .or_default()
                .push(Rec {
                    t,
                    x,
                    y,
                    v: num("speed"),
                });
        }
    }
    out
}

/// Runs `n` identical drivers of `params` (seed 0, one SUMO run each) and checks every one of
/// them at the end of the course.
fn check_course_end(risk: &str, params: &str, n: usize) {
    let d = tempfile::tempdir().unwrap();
    let drivers = d.path().join("drivers.csv");
    let head = if params.split(',').count() == 6 {
        "id,A,B,C,D,E,F"
    } else {
        "id,A,B,C,D,E"
    };
    let rows: String = (0..n).map(|i| format!("d{i},{params}\n")).collect();
    std::fs::write(&drivers, format!("{head}\n{rows}")).unwrap();
    let out = d.path().join("out");
    ok(exe()
        .args(["sumo", "run", "--risk", risk, "--scenario"])
        .arg(scenario())
        .arg("--drivers")
        .arg(&drivers)
        // Each ego keeps the right lane: this is about the end of the route, not about going
        // round the last tire through the left lane (the lane choice tests do that).
        // At the course's 20 m/s (not the network's 25 m/s limit): the end of the route at
        // the speed this test was written for.
        .args(["--target-speed", "20"])
        .args([
            "--lane-choice",
            "off",
            "--jobs",
            "2",
            "--seed",
            "0",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap());
    let course = Course::load(out.join("course.json")).unwrap();
    let end = course.length();
    let rows = common::summary_rows(&out);
    assert_eq!(rows.len(), n);
    let mut report = Vec::new();
    let mut all_fine = true;
    for r in &rows {
        let id = &r["id"];
        let num = |k: &str| {
            r[k].parse::<f64>()
                .unwrap_or_else(|e| panic!("{id}: {k} = {:?}: {e}", r[k]))
        };
        let recs = &fcd(&out.join("runs").join(&r["run"]).join("fcd.xml"))[id.as_str()];
        let last = *recs.last().unwrap();
        let near_last = course.nearest(last.x, last.y);
        // The last 20 s, and the largest speed drop within 1.5 s there.
        let tail: Vec<&Rec> = recs.iter().filter(|q| q.t >= last.t - 20.0).collect();
        // Off the centre line there: not counting the swerve round the last tire (up to 60 m
        // past it), which the tire tests judge.
        let last_tire = course
            .obstacles()
            .iter()
            .map(|o| course.nearest(o[0], o[1]).station)
            .fold(f64::NEG_INFINITY, f64::max);
        let worst_offset = tail
            .iter()
            .map(|q| course.nearest(q.x, q.y))
            .filter(|n| n.station > last_tire + 60.0)
            .map(|n| n.distance)
            .fold(0.0, f64::max);
        let past_end = tail
            .iter()
            .filter(|q| course.nearest(q.x, q.y).station >= end)
            .count();
        let drop = tail
            .iter()
            .map(|a| {
                tail.iter()
                    .filter(|b| b.t > a.t && b.t <= a.t + 1.5 + 1e-9)
                    .map(|b| a.v - b.v)
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        report.push(format!(
            "{id}: finished {} after {} s, rms {:.3} m, excursion {:.3} m, road departures {}, SUMO off the road {}, emergency stops {}; FCD: last record at t = {} with its front {:.2} m before the end, \
             {:.2} m off the centre line; last 20 s: {:.2} m off at most (beyond the last tire), {past_end} records past the end, largest speed drop in 1.5 s {:.2} m/s",
            r["finished"],
            r["time_to_finish"],
            num("rms_lateral_offset"),
            num("max_lane_excursion"),
            r["road_departures"],
            r["sumo_offroad"],
            r["run_emergency_stops"],
            last.t,
            end - near_last.station - 2.25,
            near_last.distance,
            worst_offset,
            drop
        ));
        let fine = r["finished"] == "true"
            && num("time_to_finish") < 300.0
            && num("rms_lateral_offset") < 1.0
            && num("max_lane_excursion") < 2.5
            // Handed back to SUMO before its front bumper reaches the finish line 1 m before
            // the end, and arrived by SUMO at the end: its last record within a step (at most
            // 2.5 m) of the line or past it, never past the lane's end (where SUMO would lose
            // the car and count an emergency stop).
            && (-0.05..3.5).contains(&(end - near_last.station - 2.25))
            && r["sumo_offroad"] == "0"
            && r["run_emergency_stops"] == "0"
            && near_last.distance < 1.5
            && worst_offset < 1.5
            && past_end == 0
            // No hard braking for the end (the `path` grid brakes to -3 m/s^2, the paper's to -1).
            && drop < 1.0;
        all_fine &= fine;
        if !fine {
            report.last_mut().unwrap().push_str("  <- wrong");
        }
    }
    assert!(
        all_fine,
        "{risk} {params} at the end of the course:\n{}",
        report.join("\n")
    );
    println!("{risk} {params}:\n{}", report.join("\n"));
}

#[test]
fn path_egos_finish_at_the_end_of_the_course_on_its_centre_line() {
    check_course_end("path", "0.544,50,0.05,1.416,40.782,5", 8);
}

#[test]
fn paper_egos_finish_at_the_end_of_the_course_on_its_centre_line() {
    check_course_end("paper", "0.544,16.349,0,1.416,40.782", 8);
}
