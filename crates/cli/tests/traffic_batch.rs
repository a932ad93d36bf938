//! Batches in traffic with real SUMO: `riskfield population` on
//! `sumo-scenarios/night-course-traffic` (SUMO's own cars and trucks, the slow leader, SSM on)
//! gives the same summary for any --jobs and after a kill and a resume.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{ok, read};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic")
}

/// `drivers` human path drivers, two per run, departing 12 s and 15 s into the run (behind
/// the leader, among the flows), 15 s each.
fn population(out: &Path, drivers: usize, jobs: u32) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_riskfield"));
    c.args(["population", "--scenario"]).arg(scenario());
    c.args([
        "--drivers",
        &drivers.to_string(),
        "--seed",
        "5",
        "--depart",
        "12",
        "--max-time",
        "15",
        "--egos-per-run",
        "2",
        "--spacing",
        "3",
        "--ssm",
    ]);
    c.args(["--jobs", &jobs.to_string(), "--out"]).arg(out);
    c
}

#[test]
fn jobs_1_and_2_give_identical_summaries_in_traffic() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(population(&a, 4, 1).output().unwrap());
    ok(population(&b, 4, 2).output().unwrap());
    let (ja, jb) = (read(a.join("summary.json")), read(b.join("summary.json")));
    assert!(
        ja == jb,
        "summary.json differs between --jobs 1 and --jobs 2"
    );
    assert_eq!(read(a.join("summary.csv")), read(b.join("summary.csv")));
    // The drivers really met the traffic: leaders ahead, and SSM measures for everyone.
    let s: serde_json::Value = serde_json::from_str(&ja).unwrap();
    let drivers = s["drivers"].as_array().unwrap();
    assert_eq!(drivers.len(), 4);
    assert!(
        drivers
            .iter()
            .all(|r| r["error"].is_null() && !r["metrics"]["ssm"].is_null()),
        "{s}"
    );
    assert!(
        drivers
            .iter()
            .any(|r| r["metrics"]["following_steps"].as_u64().unwrap() > 20),
        "nobody followed anyone: {s}"
    );
    assert_eq!(s["aggregate"]["with_ssm"], 4);
}

#[test]
fn kill_and_resume_in_traffic_gives_the_same_summary() {
    let d = tempfile::tempdir().unwrap();
    let (killed, reference) = (d.path().join("killed"), d.path().join("reference"));
    let n = 8;
    let mut child = population(&killed, n, 1)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let count = || {
        std::fs::read_dir(killed.join("drivers"))
            .map(|r| {
                r.filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .path()
                        .extension()
                        .is_some_and(|x| x == "json")
                })
                .count()
            })
            .unwrap_or(0)
    };
    while count() < 1 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no results after 120 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SIGKILL the batch process only; its running worker may still finish its own run.
    child.kill().unwrap();
    let _ = child.wait();
    std::thread::sleep(Duration::from_millis(1500));
    let done = count();
    assert!(
        done < n,
        "the batch finished before it was killed ({done} results)"
    );
    assert!(!killed.join("summary.json").exists());
    let errors: Vec<String> = std::fs::read_dir(killed.join("drivers"))
        .unwrap()
        .map(|e| read(e.unwrap().path()))
        .filter(|t| !t.contains("\"error\": null"))
        .collect();
    assert!(
        errors.is_empty(),
        "a killed batch must not record errors: {errors:?}"
    );
    ok(population(&killed, n, 1).output().unwrap());
    ok(population(&reference, n, 2).output().unwrap());
    assert!(
        read(killed.join("summary.json")) == read(reference.join("summary.json")),
        "the resumed summary differs from an uninterrupted one"
    );
    assert_eq!(
        read(killed.join("summary.csv")),
        read(reference.join("summary.csv"))
    );
}

/// Every FCD record of one vehicle: (time, the record's line as SUMO wrote it).
fn fcd_of(fcd: &Path, id: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut t = String::new();
    for line in read(fcd.to_owned()).lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("<timestep time=\"") {
            t = rest.split('"').next().unwrap().to_owned();
        } else if line.starts_with(&format!("<vehicle id=\"{id}\" ")) {
            out.push((t.clone(), line.to_owned()));
        }
    }
    out
}

#[test]
fn a_driver_re_driven_alone_meets_the_same_traffic() {
    // Two path egos share a run (departing 12 s and 15 s); the second is then re-driven alone
    // the way the batch does it (`solo_job`): same scenario, SUMO seed and its own departure.
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("drivers.csv");
    std::fs::write(
        &csv,
        "id,A,B,C,D,E,F\nfirst,0.544,50,0.05,1.416,40.782,5\nsecond,0.544,50,0.05,1.416,40.782,5\n",
    )
    .unwrap();
    let out = d.path().join("out");
    let mut c = Command::new(env!("CARGO_BIN_EXE_riskfield"));
    c.args(["sumo", "run", "--scenario"])
        .arg(scenario())
        .arg("--drivers")
        .arg(&csv);
    c.args([
        "--egos-per-run",
        "2",
        "--depart",
        "12",
        "--spacing",
        "3",
        "--max-time",
        "30",
        "--seed",
        "4",
        // At 20 m/s (the night course's limit is 25): slower than the cars ahead that the
        // test checks; and keeping their lane: an ego changing lanes beside the slow leader
        // makes SUMO's sublane model move that leader over, and the test checks vehicles the
        // egos never touch.
        "--target-speed",
        "20",
        "--lane-choice",
        "off",
        "--fcd-all",
        "--out",
    ])
    .arg(&out);
    ok(c.output().unwrap());
    let job: riskfield_cosim::batch::Job =
        serde_json::from_str(&read(out.join("runs/run-00000/job.json"))).unwrap();
    let solo = riskfield_cosim::batch::solo_job(&job, 1);
    let dir = out.join("runs").join(&solo.run);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("job.json"),
        serde_json::to_vec_pretty(&solo).unwrap(),
    )
    .unwrap();
    ok(Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["sumo", "worker"])
        .arg(&out)
        .arg(dir.join("job.json"))
        .output()
        .unwrap());
    let (shared, alone) = (out.join("runs/run-00000/fcd.xml"), dir.join("fcd.xml"));
    // The second ego departs at the same time, place and speed.
    let (a, b) = (fcd_of(&shared, "second"), fcd_of(&alone, "second"));
    assert!(!a.is_empty() && !b.is_empty(), "no FCD of the second ego");
    assert_eq!(a[0], b[0], "the solo ego departs differently");
    assert_eq!(a[0].0, "15.00");
    assert!(
        fcd_of(&alone, "first").is_empty(),
        "the first ego is not in the solo run"
    );
    // SUMO's vehicles ahead of both egos that they never reach (the first car of the left
    // lane, faster; the slow leader, which the path egos follow at a distance) drive exactly
    // as in the shared run.
    for id in ["left.0", "leader"] {
        let (a, b) = (fcd_of(&shared, id), fcd_of(&alone, id));
        let n = a.len().min(b.len());
        assert!(n > 300, "{id}: {n} records");
        let first = a[..n].iter().zip(&b[..n]).find(|(x, y)| x != y);
        assert!(first.is_none(), "{id} differs in the solo run: {first:?}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&read(out.join("drivers/second.json"))).unwrap();
    assert_eq!(r["run"], "solo-second");
}
