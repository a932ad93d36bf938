//! Sharded populations with real SUMO on the night course: `population --shard K/N`,
//! `population plan` + `population run --plan`, and `population merge`, whose summary must be
//! byte-identical to the unsharded run of the same plan; merge refusals; a shard resuming on
//! its own; the Slurm scripts' commands; a worker stopping when its batch is killed.
//! Drivers are cut short with --max-time to keep the tests quick.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{exe, ok, read};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The population options of every test here: 8 drivers in 4 SUMO runs of 2.
fn spec(c: &mut Command, seed: u32, max_time: u32) -> &mut Command {
    c.arg("--scenario")
        .arg(root().join("sumo-scenarios/night-course"));
    c.args([
        "--drivers",
        "8",
        "--seed",
        &seed.to_string(),
        "--max-time",
        &max_time.to_string(),
        "--egos-per-run",
        "2",
        "--spacing",
        "3",
    ])
}

fn population(out: &Path, shard: Option<&str>) -> Output {
    let mut c = exe();
    c.arg("population");
    spec(&mut c, 11, 8)
        .args(["--jobs", "2"])
        .arg("--out")
        .arg(out);
    if let Some(s) = shard {
        c.args(["--shard", s]);
    }
    c.output().unwrap()
}

fn merge(dirs: &[&Path], out: &Path) -> Output {
    exe()
        .args(["population", "merge"])
        .args(dirs)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The one line of a refused command (exit status 2).
fn refused(o: Output) -> String {
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

fn same_summary(a: &Path, b: &Path) {
    for f in ["summary.json", "summary.csv"] {
        assert!(
            read(a.join(f)) == read(b.join(f)),
            "{} and {} differ",
            a.join(f).display(),
            b.join(f).display()
        );
    }
}

#[test]
fn sharded_runs_merge_into_the_unsharded_summary_byte_for_byte() {
    let d = tempfile::tempdir().unwrap();
    let whole = d.path().join("whole");
    ok(population(&whole, None));
    // Three shards of four runs (1, 1 and 2 runs), run one after the other.
    let shards: Vec<PathBuf> = (1..=3).map(|k| d.path().join(format!("s{k}"))).collect();
    for (k, s) in shards.iter().enumerate() {
        let o = ok(population(s, Some(&format!("{}/3", k + 1))));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains(&format!("population shard {}/3", k + 1))
        );
    }
    let runs = |s: &Path| {
        serde_json::from_str::<serde_json::Value>(&read(s.join("plan.json")))
            .unwrap()
            .as_array()
            .unwrap()
            .len()
    };
    assert_eq!(
        shards.iter().map(|s| runs(s)).collect::<Vec<_>>(),
        [1, 1, 2]
    );
    // In any order.
    let merged = d.path().join("merged");
    let o = ok(merge(&[&shards[2], &shards[0], &shards[1]], &merged));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("population merge (3 shards): 8 drivers"),
        "{o:?}"
    );
    same_summary(&merged, &whole);
    // The unsharded folder is shard 1/1 of the same plan.
    let m: serde_json::Value = serde_json::from_str(&read(whole.join("shard.json"))).unwrap();
    let s1: serde_json::Value = serde_json::from_str(&read(shards[0].join("shard.json"))).unwrap();
    assert_eq!(
        (m["shard"]["count"].as_u64(), m["plan"].as_str()),
        (Some(1), s1["plan"].as_str())
    );
    ok(merge(&[&whole], &d.path().join("merged-whole")));
    same_summary(&d.path().join("merged-whole"), &whole);

    // The plan written up front: the same plan (its plan.json is the unsharded run's), and
    // its shards, run from the one plan file, merge into the same summary too.
    let plan = d.path().join("plan");
    let mut c = exe();
    c.args(["population", "plan"]);
    ok(spec(&mut c, 11, 8)
        .arg("--out")
        .arg(&plan)
        .output()
        .unwrap());
    assert_eq!(read(plan.join("plan.json")), read(whole.join("plan.json")));
    assert_eq!(
        read(plan.join("plan.fingerprint")).trim(),
        s1["plan"].as_str().unwrap()
    );
    assert!(
        !plan.join("drivers").exists(),
        "population plan runs nothing"
    );
    let p: Vec<PathBuf> = (1..=2).map(|k| d.path().join(format!("p{k}"))).collect();
    for (k, dir) in p.iter().enumerate() {
        ok(exe()
            .args(["population", "run", "--plan"])
            .arg(&plan)
            .args(["--shard", &format!("{}/2", k + 1), "--jobs", "1", "--out"])
            .arg(dir)
            .output()
            .unwrap());
        assert!(
            dir.join("course.json").is_file(),
            "a shard folder holds its own course files"
        );
    }
    // The plan folder may go away: the shard folders are whole.
    std::fs::remove_dir_all(&plan).unwrap();
    let merged2 = d.path().join("merged2");
    ok(merge(&[&p[1], &p[0]], &merged2));
    same_summary(&merged2, &whole);
}

#[test]
fn merge_refuses_shards_that_do_not_make_one_finished_plan() {
    let d = tempfile::tempdir().unwrap();
    let s: Vec<PathBuf> = (1..=2).map(|k| d.path().join(format!("s{k}"))).collect();
    for (k, dir) in s.iter().enumerate() {
        ok(population(dir, Some(&format!("{}/2", k + 1))));
    }
    let out = d.path().join("m");
    let e = refused(merge(&[&s[0]], &out));
    assert!(e.contains("shard(s) 2/2 missing"), "{e}");
    let e = refused(merge(&[&s[0], &s[1], &s[1]], &out));
    assert!(
        e.contains("shard 2/2 is given twice") && e.contains(&s[1].display().to_string()),
        "{e}"
    );
    // Another seed is another plan.
    let other = d.path().join("other");
    let mut c = exe();
    c.arg("population");
    ok(spec(&mut c, 12, 8)
        .args(["--shard", "2/2", "--out"])
        .arg(&other)
        .output()
        .unwrap());
    let e = refused(merge(&[&s[0], &other], &out));
    assert!(
        e.contains("come from different plans") && e.contains(&other.display().to_string()),
        "{e}"
    );
    // Not a shard folder.
    let e = refused(merge(&[&s[0], d.path()], &out));
    assert!(e.contains("no shard.json"), "{e}");
    // An unfinished shard: a driver without a result, or one whose worker was killed.
    let id = "d00005";
    let result = s[1].join("drivers").join(format!("{id}.json"));
    let text = read(result.clone());
    std::fs::remove_file(&result).unwrap();
    let e = refused(merge(&[&s[0], &s[1]], &out));
    assert!(
        e.contains(&format!(
            "shard 2/2 is not finished: driver {id} has no result"
        )) && e.contains(&s[1].display().to_string()),
        "{e}"
    );
    let mut killed: serde_json::Value = serde_json::from_str(&text).unwrap();
    killed["metrics"] = serde_json::Value::Null;
    killed["error"] = "worker failed (signal: 9 (SIGKILL))".into();
    killed["retry"] = true.into();
    std::fs::write(&result, serde_json::to_vec_pretty(&killed).unwrap()).unwrap();
    let e = refused(merge(&[&s[0], &s[1]], &out));
    assert!(
        e.contains(&format!("driver {id} was stopped by a kill")),
        "{e}"
    );
    // A changed plan.json (a run taken out) is caught by the fingerprint.
    std::fs::write(&result, &text).unwrap();
    let plan = s[1].join("plan.json");
    let mut jobs: serde_json::Value = serde_json::from_str(&read(plan.clone())).unwrap();
    jobs[0]["sumo"]["seed"] = 1.into();
    std::fs::write(&plan, serde_json::to_vec_pretty(&jobs).unwrap()).unwrap();
    let e = refused(merge(&[&s[0], &s[1]], &out));
    assert!(e.contains("a plan.json was changed"), "{e}");
    assert!(
        !out.join("summary.json").exists(),
        "nothing is written from refused shards"
    );
    // Bad shard arguments and a folder of another shard.
    for bad in ["0/2", "3/2", "2", "x/2"] {
        let e = refused(population(&d.path().join("bad"), Some(bad)));
        assert!(e.contains("--shard"), "{bad}: {e}");
    }
    let e = refused(population(&d.path().join("bad"), Some("5/5")));
    assert!(
        e.contains("the plan has 4 SUMO run(s), fewer than 5 shards"),
        "{e}"
    );
    let e = refused(population(&s[0], Some("2/2")));
    assert!(
        e.contains("holds shard 1/2") && e.contains("use another --out"),
        "{e}"
    );
}

#[test]
fn a_shard_resumes_on_its_own() {
    let d = tempfile::tempdir().unwrap();
    let (whole, shard) = (d.path().join("whole"), d.path().join("s2"));
    ok(population(&whole, None));
    ok(population(&shard, Some("2/2")));
    let s1 = d.path().join("s1");
    ok(population(&s1, Some("1/2")));
    // Lose one run's results (as a kill would, before the rename): the rerun drives that run
    // only and the merge is whole again.
    let job = |run: &str| shard.join("runs").join(run).join("job.json");
    let stamp = std::fs::metadata(job("run-00003"))
        .unwrap()
        .modified()
        .unwrap();
    for id in ["d00004", "d00005"] {
        std::fs::remove_file(shard.join("drivers").join(format!("{id}.json"))).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    let o = ok(population(&shard, Some("2/2")));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("4 drivers"),
        "{o:?}"
    );
    assert_eq!(
        std::fs::metadata(job("run-00003"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp,
        "the finished run is not driven again"
    );
    assert!(shard.join("drivers/d00004.json").is_file());
    ok(merge(&[&s1, &shard], &d.path().join("m")));
    same_summary(&d.path().join("m"), &whole);
}

#[test]
fn the_slurm_scripts_run_the_shards_and_the_merge() {
    // Slurm is not here; its array tasks and the merge job are these scripts run with the
    // variables Slurm sets (SLURM_ARRAY_TASK_ID, SLURM_CPUS_PER_TASK).
    let d = tempfile::tempdir().unwrap();
    let whole = d.path().join("whole");
    ok(population(&whole, None));
    let results = d.path().join("results");
    let mut c = exe();
    c.args(["population", "plan"]);
    ok(spec(&mut c, 11, 8)
        .arg("--out")
        .arg(results.join("plan"))
        .output()
        .unwrap());
    let bin = Path::new(env!("CARGO_BIN_EXE_riskfield"))
        .parent()
        .unwrap()
        .to_path_buf();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let script = |name: &str, task: Option<u32>| {
        let mut c = Command::new("bash");
        c.arg(root().join("scripts/slurm").join(name))
            .env("PATH", &path)
            .env("RESULTS", &results)
            .env("SHARDS", "2")
            .env("SLURM_CPUS_PER_TASK", "2");
        if let Some(k) = task {
            c.env("SLURM_ARRAY_TASK_ID", k.to_string());
        }
        c.output().unwrap()
    };
    // The merge job refuses to run before the shards are there.
    let o = script("merge.sbatch", None);
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    for k in [2, 1] {
        ok(script("population.sbatch", Some(k)));
    }
    ok(script("merge.sbatch", None));
    same_summary(&results.join("merged"), &whole);
}

/// Pid of a running child of `parent` whose command line holds `word`.
fn child_of(parent: u32, word: &str) -> Option<u32> {
    std::fs::read_dir("/proc")
        .ok()?
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .find(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let ppid = stat
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().nth(1)?.parse::<u32>().ok());
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            ppid == Some(parent) && String::from_utf8_lossy(&cmd).contains(word)
        })
}

/// Whether `pid` is still running (a zombie waiting for its reaper is not).
fn running(pid: u32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    stat.rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .is_some_and(|s| s != "Z" && s != "X")
}

#[test]
fn a_worker_stops_when_its_batch_process_is_killed() {
    // Else a rerun of the batch (or a retried Ray task) could drive the same run beside it,
    // in the same run folder.
    let d = tempfile::tempdir().unwrap();
    let mut c = exe();
    c.arg("population");
    let mut child = spec(&mut c, 11, 600)
        .args(["--jobs", "1", "--out"])
        .arg(d.path().join("o"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let worker = loop {
        if let Some(w) = child_of(child.id(), "worker") {
            break w;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no worker after 120 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(300));
    assert!(running(worker), "the worker drives");
    child.kill().unwrap();
    let _ = child.wait();
    let t1 = Instant::now();
    while running(worker) {
        assert!(
            t1.elapsed() < Duration::from_secs(10),
            "worker {worker} still runs 10 s after its batch was killed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!d.path().join("o/summary.json").exists());
}

#[test]
fn plan_ids_cannot_leave_the_output_folder() {
    let d = tempfile::tempdir().unwrap();
    let plan = d.path().join("plan");
    let mut c = exe();
    c.args(["population", "plan"]);
    ok(spec(&mut c, 11, 8)
        .arg("--out")
        .arg(&plan)
        .output()
        .unwrap());
    let text = read(plan.join("plan.json"));
    for (from, to) in [
        ("\"d00000\"", "\"../../evil2\""),
        ("\"run-00000\"", "\"../../evil3\""),
    ] {
        std::fs::write(plan.join("plan.json"), text.replacen(from, to, 1)).unwrap();
        let out = d.path().join("a").join("b").join("out");
        let err = refused(
            exe()
                .args(["population", "run", "--plan"])
                .arg(&plan)
                .args(["--out"])
                .arg(&out)
                .output()
                .unwrap(),
        );
        assert!(
            err.contains("plan.json") && err.contains("../../evil"),
            "{err}"
        );
        assert!(
            !d.path().join("a/evil2.json").exists()
                && !d.path().join("a/evil3").exists()
                && !d.path().join("a/b/out/drivers").exists(),
            "nothing written"
        );
    }
}

#[test]
fn another_drivers_result_copied_over_is_not_merged() {
    let d = tempfile::tempdir().unwrap();
    let (s1, s2) = (d.path().join("s1"), d.path().join("s2"));
    ok(population(&s1, Some("1/2")));
    ok(population(&s2, Some("2/2")));
    // d00002 is in shard 1 (runs of 2 drivers, 2 runs per shard); d00000 too.
    std::fs::copy(
        s1.join("drivers/d00000.json"),
        s1.join("drivers/d00002.json"),
    )
    .unwrap();
    let err = refused(merge(&[&s1, &s2], &d.path().join("m")));
    assert!(
        err.contains("d00002.json")
            && err.contains("not the result of driver d00002")
            && err.contains("\"d00000\""),
        "{err}"
    );
    // Run again, the shard drives d00002's run again, and the merge goes through.
    ok(population(&s1, Some("1/2")));
    ok(merge(&[&s1, &s2], &d.path().join("m")));
    let summary = read(d.path().join("m/summary.csv"));
    assert_eq!(
        summary.lines().filter(|l| l.starts_with("d00002,")).count(),
        1,
        "{summary}"
    );
    assert_eq!(
        summary.lines().filter(|l| l.starts_with("d00000,")).count(),
        1,
        "{summary}"
    );
}
