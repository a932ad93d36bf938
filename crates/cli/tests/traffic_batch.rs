//! Batches in traffic with real SUMO: `riskfield population` on
//! `sumo-scenarios/night-course-traffic` (SUMO's own cars and trucks, the slow leader, SSM on)
//! gives the same summary for any --jobs and after a kill and a resume.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic")
}

/// `drivers` human path drivers, two per run, departing 12 s and 15 s into the run (behind
/// the leader, among the flows), 15 s each.
fn population(out: &Path, drivers: usize, jobs: u32) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_riskfield"));
    c.args(["population", "--scenario"]).arg(scenario());
    c.args(["--drivers", &drivers.to_string(), "--seed", "5", "--depart", "12", "--max-time", "15", "--egos-per-run", "2", "--spacing", "3", "--ssm"]);
    c.args(["--jobs", &jobs.to_string(), "--out"]).arg(out);
    c
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "failed ({}): {}\n{}", o.status, String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    o
}

fn read(p: PathBuf) -> String {
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn jobs_1_and_2_give_identical_summaries_in_traffic() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(population(&a, 4, 1).output().unwrap());
    ok(population(&b, 4, 2).output().unwrap());
    let (ja, jb) = (read(a.join("summary.json")), read(b.join("summary.json")));
    assert!(ja == jb, "summary.json differs between --jobs 1 and --jobs 2");
    assert_eq!(read(a.join("summary.csv")), read(b.join("summary.csv")));
    // The drivers really met the traffic: leaders ahead, and SSM measures for everyone.
    let s: serde_json::Value = serde_json::from_str(&ja).unwrap();
    let drivers = s["drivers"].as_array().unwrap();
    assert_eq!(drivers.len(), 4);
    assert!(drivers.iter().all(|r| r["error"].is_null() && !r["metrics"]["ssm"].is_null()), "{s}");
    assert!(drivers.iter().any(|r| r["metrics"]["following_steps"].as_u64().unwrap() > 20), "nobody followed anyone: {s}");
    assert_eq!(s["aggregate"]["with_ssm"], 4);
}

#[test]
fn kill_and_resume_in_traffic_gives_the_same_summary() {
    let d = tempfile::tempdir().unwrap();
    let (killed, reference) = (d.path().join("killed"), d.path().join("reference"));
    let n = 8;
    let mut child = population(&killed, n, 1).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    let count = || std::fs::read_dir(killed.join("drivers")).map(|r| r.filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json")).count()).unwrap_or(0);
    while count() < 1 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no results after 120 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SIGKILL the batch process only; its running worker may still finish its own run.
    child.kill().unwrap();
    let _ = child.wait();
    std::thread::sleep(Duration::from_millis(1500));
    let done = count();
    assert!(done < n, "the batch finished before it was killed ({done} results)");
    assert!(!killed.join("summary.json").exists());
    let errors: Vec<String> = std::fs::read_dir(killed.join("drivers")).unwrap().map(|e| read(e.unwrap().path())).filter(|t| !t.contains("\"error\": null")).collect();
    assert!(errors.is_empty(), "a killed batch must not record errors: {errors:?}");
    ok(population(&killed, n, 1).output().unwrap());
    ok(population(&reference, n, 2).output().unwrap());
    assert!(read(killed.join("summary.json")) == read(reference.join("summary.json")), "the resumed summary differs from an uninterrupted one");
    assert_eq!(read(killed.join("summary.csv")), read(reference.join("summary.csv")));
}
