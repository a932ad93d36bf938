//! Batch behaviour of `riskfield sumo run` / `riskfield population` with real SUMO on the
//! night course: same summaries for any --jobs, kill-and-resume, SUMO errors recorded per
//! driver. Drivers are cut short with --max-time to keep the tests quick.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{drivers_failed, exe, ok, read};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course")
}

fn population(out: &Path, drivers: usize, jobs: u32) -> Command {
    population_for(out, drivers, jobs, 8)
}

fn population_for(out: &Path, drivers: usize, jobs: u32, max_time: u32) -> Command {
    let mut c = exe();
    c.args(["population", "--scenario"]).arg(scenario());
    c.args([
        "--drivers",
        &drivers.to_string(),
        "--seed",
        "11",
        "--max-time",
        &max_time.to_string(),
        "--egos-per-run",
        "2",
        "--spacing",
        "3",
    ]);
    c.args(["--jobs", &jobs.to_string(), "--out"]).arg(out);
    c
}

/// The same batch with runs long enough (up to 600 s of simulated time: seconds of work)
/// that a test can signal a worker while it drives.
fn long_population(out: &Path, drivers: usize, jobs: u32) -> Command {
    population_for(out, drivers, jobs, 600)
}

#[test]
fn jobs_1_and_2_give_identical_summaries() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(population(&a, 4, 1).output().unwrap());
    ok(population(&b, 4, 2).output().unwrap());
    assert_eq!(read(a.join("summary.json")), read(b.join("summary.json")));
    assert_eq!(read(a.join("summary.csv")), read(b.join("summary.csv")));
    assert_eq!(read(a.join("summary.csv")).lines().count(), 5);
}

#[test]
fn kill_and_resume_loses_nothing() {
    let d = tempfile::tempdir().unwrap();
    let (killed, reference) = (d.path().join("killed"), d.path().join("reference"));
    let n = 8;
    let mut child = population(&killed, n, 1)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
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
    // SIGKILL the batch process (only it: its running worker is orphaned and may still finish
    // its own run, writing whole results only).
    child.kill().unwrap();
    let _ = child.wait();
    std::thread::sleep(Duration::from_millis(1500));
    let done = count();
    let errors: Vec<String> = std::fs::read_dir(killed.join("drivers"))
        .unwrap()
        .map(|e| read(e.unwrap().path()))
        .filter(|t| !t.contains("\"error\": null"))
        .collect();
    assert!(
        errors.is_empty(),
        "a killed batch must not record errors: {errors:?}"
    );
    assert!(
        done < n,
        "the batch finished before it was killed ({done} results)"
    );
    assert!(!killed.join("summary.json").exists());
    // Rerun: skips finished drivers, runs the rest.
    let o = ok(population(&killed, n, 1).output().unwrap());
    let _ = o;
    ok(population(&reference, n, 2).output().unwrap());
    assert_eq!(
        read(killed.join("summary.json")),
        read(reference.join("summary.json"))
    );
    // No temporary files left behind.
    for e in std::fs::read_dir(killed.join("drivers")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            name.ends_with(".json") && !name.starts_with('.'),
            "stray file {name}"
        );
    }
}

/// Pid of a running `sumo worker` child of `parent`, if any.
fn worker_of(parent: u32) -> Option<u32> {
    std::fs::read_dir("/proc")
        .ok()?
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .find(|pid| {
            // `/proc/PID/stat`: "pid (comm) state ppid ..."; comm may hold spaces, so split after ')'.
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let ppid = stat
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().nth(1)?.parse::<u32>().ok());
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            ppid == Some(parent) && String::from_utf8_lossy(&cmd).contains("worker")
        })
}

/// Runs the long batch of `n` drivers into `out`, sending `signal` (as `kill` takes it) to
/// its first worker while that drives.
fn signal_the_first_worker(out: &Path, n: usize, signal: &str) -> std::process::Output {
    let child = long_population(out, n, 1)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let worker = loop {
        if let Some(w) = worker_of(child.id()) {
            break w;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no worker after 120 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(50));
    assert!(Command::new("kill")
        .args([signal, &worker.to_string()])
        .status()
        .unwrap()
        .success());
    child.wait_with_output().unwrap()
}

#[test]
fn a_worker_killed_by_a_signal_is_retried_on_rerun() {
    let d = tempfile::tempdir().unwrap();
    let (crashed, reference) = (d.path().join("crashed"), d.path().join("reference"));
    let n = 4;
    // SIGKILL the first worker (as the OOM killer would) while its run is under way; the
    // batch records its drivers as failed and goes on with the other run.
    // The summary is written and the exit status says drivers failed.
    drivers_failed(signal_the_first_worker(&crashed, n, "-KILL"));
    let summary: serde_json::Value =
        serde_json::from_str(&read(crashed.join("summary.json"))).unwrap();
    assert_eq!(summary["aggregate"]["errors"], 2, "{summary}");
    let failed: Vec<&serde_json::Value> = summary["drivers"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| !r["error"].is_null())
        .collect();
    assert!(
        failed
            .iter()
            .all(|r| r["error"].as_str().unwrap().contains("signal: 9") && r["run"] == "run-00000"),
        "{failed:?}"
    );
    // A rerun drives them again and ends as an uninterrupted batch does.
    ok(long_population(&crashed, n, 1).output().unwrap());
    ok(long_population(&reference, n, 2).output().unwrap());
    assert_eq!(
        read(crashed.join("summary.json")),
        read(reference.join("summary.json"))
    );
    assert_eq!(
        read(crashed.join("summary.csv")),
        read(reference.join("summary.csv"))
    );
}

#[test]
fn a_worker_that_aborts_loses_no_other_ego() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("aborted");
    let n = 4;
    // SIGABRT the first worker, as one of SUMO's internal assertions would: the abort
    // reproduces, so it is not retried, but each ego of the shared run is driven again alone.
    ok(signal_the_first_worker(&out, n, "-ABRT"));
    let summary: serde_json::Value = serde_json::from_str(&read(out.join("summary.json"))).unwrap();
    assert_eq!(summary["aggregate"]["errors"], 0, "{summary}");
    let drivers = summary["drivers"].as_array().unwrap();
    let solo = drivers
        .iter()
        .filter(|r| r["run"].as_str().unwrap().starts_with("solo-"))
        .count();
    assert!(
        solo >= 2,
        "the aborted run's two egos were driven alone: {summary}"
    );
    // Nothing is left to retry.
    let before = read(out.join("summary.json"));
    ok(long_population(&out, n, 1).output().unwrap());
    assert_eq!(read(out.join("summary.json")), before);
}

#[test]
fn a_reported_sumo_error_is_kept_on_rerun() {
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("drivers.csv");
    std::fs::write(
        &csv,
        "id,A,B,C,D,E\nfirst,0.544,16.349,0,1.416,40.782\ntire0,0.544,16.349,0,1.416,40.782\n",
    )
    .unwrap();
    let out = d.path().join("out");
    let run = || {
        drivers_failed(
            exe()
                .args([
                    "sumo",
                    "run",
                    "--risk",
                    "paper",
                    "--max-time",
                    "5",
                    "--scenario",
                ])
                .arg(scenario())
                .arg("--drivers")
                .arg(&csv)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap(),
        )
    };
    run();
    let first = read(out.join("drivers/tire0.json"));
    assert!(
        first.contains("tire0") && !first.contains("retry"),
        "{first}"
    );
    let r: serde_json::Value = serde_json::from_str(&first).unwrap();
    // A run that is driven again rewrites its job file.
    let job = out
        .join("runs")
        .join(r["run"].as_str().unwrap())
        .join("job.json");
    let stamp = std::fs::metadata(&job).unwrap().modified().unwrap();
    std::thread::sleep(Duration::from_millis(20));
    run();
    // Nothing is re-driven: the error reproduces, so it stays as it was.
    assert_eq!(std::fs::metadata(&job).unwrap().modified().unwrap(), stamp);
    assert_eq!(read(out.join("drivers/tire0.json")), first);
}

#[test]
fn a_failing_run_is_recorded_and_the_batch_goes_on() {
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("drivers.csv");
    // "tire0" is already a vehicle of the scenario: SUMO refuses to add an ego with that id.
    std::fs::write(&csv, "id,A,B,C,D,E\nfirst,0.544,16.349,0,1.416,40.782\ntire0,0.544,16.349,0,1.416,40.782\nlast,0.544,16.349,0,1.416,40.782\n").unwrap();
    let out = d.path().join("out");
    // `sumo run` writes the summary and exits 3: a driver ended in error.
    drivers_failed(
        exe()
            .args([
                "sumo",
                "run",
                "--risk",
                "paper",
                "--max-time",
                "5",
                "--scenario",
            ])
            .arg(scenario())
            .arg("--drivers")
            .arg(&csv)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap(),
    );
    let summary: serde_json::Value = serde_json::from_str(&read(out.join("summary.json"))).unwrap();
    let drivers = summary["drivers"].as_array().unwrap();
    assert_eq!(drivers.len(), 3);
    assert!(
        drivers[0]["error"].is_null() && drivers[2]["error"].is_null(),
        "{summary}"
    );
    let err = drivers[1]["error"].as_str().unwrap();
    assert!(err.contains("tire0"), "{err}");
    assert_eq!(summary["aggregate"]["errors"], 1);
}

#[test]
fn bad_driver_file_is_one_line() {
    let d = tempfile::tempdir().unwrap();
    let csv = d.path().join("drivers.csv");
    std::fs::write(&csv, "A,B,C,D,E\n1,2,3,4,5\n1,2,x,4,5\n").unwrap();
    let o = exe()
        .args(["sumo", "run", "--risk", "paper", "--scenario"])
        .arg(scenario())
        .arg("--drivers")
        .arg(&csv)
        .arg("--out")
        .arg(d.path().join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("drivers.csv:3") && err.contains("\"x\""),
        "{err}"
    );
}

#[test]
fn missing_libsumo_is_one_line_with_the_install_command() {
    let d = tempfile::tempdir().unwrap();
    let o = exe()
        .env("RISKFIELD_LIBSUMO", d.path().join("nowhere"))
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--params",
            "0.5,10,0,1,40",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(d.path().join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("libsumo") && err.contains("apt-get install"),
        "{err}"
    );
}

#[test]
fn sumo_run_keeps_collision_statistic_and_fcd_output() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    ok(exe()
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--max-time",
            "3",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    let run = out.join("runs/run-00000");
    for f in ["collision.xml", "statistic.xml", "fcd.xml"] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let fcd = read(run.join("fcd.xml"));
    assert!(
        fcd.contains("id=\"d00000\"") && !fcd.contains("id=\"tire0\""),
        "FCD holds the driver only"
    );
}

#[test]
fn compare_writes_table_csv_and_chart() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("cmp");
    let o = ok(exe()
        .args([
            "sumo",
            "compare",
            "--models",
            "riskfield-paper,riskfield-footprint,krauss,sl2015",
            "--drivers",
            "1",
            "--max-time",
            "4",
            "--jobs",
            "2",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    let _ = o;
    let md = read(out.join("compare.md"));
    for m in ["riskfield-paper", "riskfield-footprint", "krauss", "sl2015"] {
        assert!(md.contains(&format!("| {m} |")), "{md}");
    }
    assert_eq!(read(out.join("compare.csv")).lines().count(), 5);
    let png = std::fs::read(out.join("compare.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // The footprint rows really used the footprint term.
    let s: serde_json::Value =
        serde_json::from_str(&read(out.join("riskfield-footprint/summary.json"))).unwrap();
    assert_eq!(s["drivers"][0]["obstacle_term"], "footprint");
}

#[test]
fn bench_reports_each_clause_of_the_goal() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("bench");
    let o = ok(exe()
        .args(["sumo", "bench", "--scenario"])
        .arg(scenario())
        .args(["--egos", "2", "--seconds", "2", "--repeat", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap());
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    for col in [
        "decision",
        "bridge own (Python, pyo3)",
        "SUMO in moveToXY + setSpeed",
        "SUMO step",
        "SUMO total",
        "decision + bridge own",
    ] {
        assert!(text.contains(col), "no column {col:?}:\n{text}");
    }
    assert!(
        text.lines().any(|l| l.starts_with("| 2 | riskfield |"))
            && text.lines().any(|l| l.starts_with("| 2 | sl2015 |")),
        "{text}"
    );
    assert!(
        text.contains("- 2 egos: an ego costs SUMO") && text.contains("an SL2015 vehicle"),
        "{text}"
    );
    assert!(
        text.contains("- 2 egos: decision + bridge overhead") && text.contains("goal 15 us"),
        "{text}"
    );
    assert_eq!(read(out.join("bench.md")), text);
    let runs: Vec<serde_json::Value> = serde_json::from_str(&read(out.join("bench.json"))).unwrap();
    assert_eq!(runs.len(), 4, "2 repeats x (riskfield, sl2015)");
    let rf = &runs[0];
    assert_eq!(rf["driver"], "riskfield");
    // SUMO's work inside the placements is part of the time inside libsumo, which is part of
    // the bridge's time.
    let t = &rf["timing"];
    let (place, inside, bridge) = (
        t["sumo_in_place_secs"].as_f64().unwrap(),
        t["sumo_in_bridge_secs"].as_f64().unwrap(),
        t["bridge_secs"].as_f64().unwrap(),
    );
    assert!(place > 0.0 && place <= inside && inside <= bridge, "{t}");
    assert_eq!(
        runs[1]["timing"]["sumo_in_place_secs"].as_f64().unwrap(),
        0.0,
        "SL2015 vehicles are not placed"
    );
}

#[test]
fn bench_times_both_perception_modes_side_by_side() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("bench");
    let traffic =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic");
    let args = [
        "--risk",
        "path",
        "--egos",
        "2",
        "--seconds",
        "3",
        "--repeat",
        "1",
        "--perception",
        "bulk,context",
        "--scale",
        "2",
        "--out",
    ];
    let o = ok(exe()
        .args(["sumo", "bench", "--scenario"])
        .arg(traffic)
        .args(args)
        .arg(&out)
        .output()
        .unwrap());
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    for row in [
        "| 2 | riskfield bulk |",
        "| 2 | riskfield context |",
        "| 2 | sl2015 |",
    ] {
        assert!(
            text.lines().any(|l| l.starts_with(row)),
            "no row {row:?}:\n{text}"
        );
    }
    assert!(
        text.contains("wall per vehicle-step")
            && text.contains("- 2 egos (riskfield context): decision + bridge overhead"),
        "{text}"
    );
    let runs: Vec<serde_json::Value> = serde_json::from_str(&read(out.join("bench.json"))).unwrap();
    let modes: Vec<(&str, &str)> = runs
        .iter()
        .map(|r| {
            (
                r["driver"].as_str().unwrap(),
                r["perception"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        modes,
        [
            ("riskfield", "bulk"),
            ("riskfield", "context"),
            ("sl2015", "bulk")
        ]
    );
    // SUMO's --scale reached the runs.
    let job = read(out.join("riskfield-context-2-0/runs/run-00000/job.json"));
    assert!(
        job.contains("\"scale\": 2.0") || job.contains("\"scale\":2.0"),
        "{job}"
    );
    assert!(runs
        .iter()
        .all(|r| r["timing"]["vehicle_steps"].as_u64().unwrap() > 0));
}

#[test]
fn ssm_flag_writes_the_ssm_output_into_the_run_folder() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    ok(exe()
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--ssm",
            "--no-fcd",
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--max-time",
            "3",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    let ssm = read(out.join("runs/run-00000/ssm.xml"));
    assert!(
        ssm.contains("<SSMLog") && ssm.trim_end().ends_with("</SSMLog>"),
        "{ssm}"
    );
}

/// A copy of the night course with `from` replaced by `to` in its route file.
fn edited_scenario(dir: &Path, from: &str, to: &str) -> PathBuf {
    let scen = dir.join("scenario");
    std::fs::create_dir_all(&scen).unwrap();
    for e in std::fs::read_dir(scenario()).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, scen.join(p.file_name().unwrap())).unwrap();
    }
    let rou = scen.join("night-course.rou.xml");
    let text = read(rou.clone());
    assert!(text.contains(from), "{from} not in the route file");
    std::fs::write(&rou, text.replace(from, to)).unwrap();
    scen
}

/// Runs `sumo run` on `scen` with `extra` options; expects exit 2, one line, and no run.
fn fails_before_any_run(scen: &Path, extra: &[&str], out: &Path) -> String {
    let o = exe()
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--max-time",
            "3",
        ])
        .args(extra)
        .arg("--scenario")
        .arg(scen)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        !out.join("runs").exists() && !out.join("drivers").exists(),
        "a run was started"
    );
    err
}

#[test]
fn a_missing_route_or_vtype_stops_before_any_run() {
    let d = tempfile::tempdir().unwrap();
    let scen = edited_scenario(d.path(), "<route id=\"ego\"", "<route id=\"main\"");
    let err = fails_before_any_run(&scen, &[], &d.path().join("o1"));
    assert!(
        err.contains("night-course.sumocfg: no route 'ego' (routes: main)"),
        "{err}"
    );
    let scen = edited_scenario(
        &d.path().join("b"),
        "<vType id=\"ego\"",
        "<vType id=\"car\"",
    );
    let err = fails_before_any_run(&scen, &[], &d.path().join("o2"));
    assert!(
        err.contains("no vType 'ego' (vTypes: car, tire, DEFAULT_VEHTYPE)"),
        "{err}"
    );
}

#[test]
fn a_car_size_other_than_the_vtypes_stops_before_any_run() {
    let d = tempfile::tempdir().unwrap();
    let err = fails_before_any_run(&scenario(), &["--car-length", "4.8"], &d.path().join("o"));
    assert!(
        err.contains("night-course.rou.xml")
            && err.contains("vType 'ego'")
            && err.contains("4.5 x 1.8")
            && err.contains("4.8 x 1.8"),
        "{err}"
    );
    // Within 1 mm is the same car; without the options the vType's size is taken.
    let out = d.path().join("ok");
    ok(exe()
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--no-fcd",
            "--params",
            "0.544,16.349,0,1.416,40.782",
            "--max-time",
            "2",
            "--car-length",
            "4.5004",
            "--scenario",
        ])
        .arg(scenario())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    let job: serde_json::Value =
        serde_json::from_str(&read(out.join("runs/run-00000/job.json"))).unwrap();
    assert_eq!(
        (job["ego"]["length"].as_f64(), job["ego"]["width"].as_f64()),
        (Some(4.5), Some(1.8)),
        "{job}"
    );
}

/// The first FCD time of each vehicle.
fn first_seen(fcd: &str) -> std::collections::HashMap<String, f64> {
    let mut seen = std::collections::HashMap::new();
    let mut t = 0.0;
    for line in fcd.lines() {
        let attr = |k: &str| {
            line.split(&format!(" {k}=\""))
                .nth(1)
                .and_then(|r| r.split('"').next())
        };
        if line.trim_start().starts_with("<timestep") {
            t = attr("time").unwrap().parse().unwrap();
        } else if line.trim_start().starts_with("<vehicle") {
            seen.entry(attr("id").unwrap().to_string()).or_insert(t);
        }
    }
    seen
}

#[test]
fn departures_follow_the_route_vtype_depart_and_speed_options() {
    let d = tempfile::tempdir().unwrap();
    // A second route over the same edges and a second vType of the ego's size.
    let scen = edited_scenario(d.path(), "    <route id=\"ego\"", "    <vType id=\"car\" length=\"4.50\" width=\"1.80\"/>\n    <route id=\"other\" edges=\"e00 e01 e02\"/>\n    <route id=\"ego\"");
    let csv = d.path().join("drivers.csv");
    std::fs::write(
        &csv,
        "id,A,B,C,D,E\nfirst,0.544,16.349,0,1.416,40.782\nsecond,0.544,16.349,0,1.416,40.782\n",
    )
    .unwrap();
    let out = d.path().join("o");
    ok(exe()
        .args([
            "sumo",
            "run",
            "--risk",
            "paper",
            "--egos-per-run",
            "2",
            "--route",
            "ego",
            "--route",
            "other",
            "--vtype",
            "car",
            "--depart",
            "4",
            "--spacing",
            "3",
            "--depart-pos",
            "12",
            "--target-speed",
            "15",
            "--max-time",
            "2",
            "--scenario",
        ])
        .arg(&scen)
        .arg("--drivers")
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap());
    let job: serde_json::Value =
        serde_json::from_str(&read(out.join("runs/run-00000/job.json"))).unwrap();
    let ego = &job["ego"];
    assert_eq!(ego["route"], "ego", "{ego}");
    assert_eq!(ego["routes"], serde_json::json!(["ego", "other"]), "{ego}");
    assert_eq!(
        (
            ego["vtype"].as_str(),
            ego["depart"].as_f64(),
            ego["depart_pos"].as_f64()
        ),
        (Some("car"), Some(4.0), Some(12.0)),
        "{ego}"
    );
    let course: serde_json::Value = serde_json::from_str(&read(out.join("course.json"))).unwrap();
    assert_eq!(course["target_speed"], 15.0);
    // SUMO saw the drivers depart 4 s and 7 s into the run.
    let seen = first_seen(&read(out.join("runs/run-00000/fcd.xml")));
    let (a, b) = (seen["first"], seen["second"]);
    assert!(
        (4.0..4.3).contains(&a) && (7.0..7.3).contains(&b),
        "{seen:?}"
    );
    // A lane the route does not have stops before any run.
    let err = fails_before_any_run(&scen, &["--depart-lane", "5"], &d.path().join("o2"));
    assert!(
        err.contains("--depart-lane 5") && err.contains("e00"),
        "{err}"
    );
    let err = fails_before_any_run(&scen, &["--route", "ego,nowhere"], &d.path().join("o3"));
    assert!(
        err.contains("no route 'nowhere' (routes: other, ego)"),
        "{err}"
    );
}

/// A copy of the night course whose first tire is named like a population's driver `d00001`,
/// so that SUMO refuses to add that ego and its run ends in error.
fn scenario_with_a_taken_id(dir: &Path) -> PathBuf {
    let to = dir.join("taken");
    std::fs::create_dir_all(&to).unwrap();
    for e in std::fs::read_dir(scenario()).unwrap() {
        let p = e.unwrap().path();
        let text = read(p.clone());
        let text = if p.to_string_lossy().ends_with(".rou.xml") {
            text.replace("id=\"tire0\"", "id=\"d00001\"")
        } else {
            text
        };
        std::fs::write(to.join(p.file_name().unwrap()), text).unwrap();
    }
    to
}

#[test]
fn population_exits_3_when_a_driver_ends_in_error() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario_with_a_taken_id(d.path());
    let out = d.path().join("out");
    drivers_failed(
        exe()
            .args([
                "population",
                "--drivers",
                "2",
                "--seed",
                "11",
                "--max-time",
                "3",
                "--egos-per-run",
                "1",
                "--scenario",
            ])
            .arg(&sc)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap(),
    );
    let summary: serde_json::Value = serde_json::from_str(&read(out.join("summary.json"))).unwrap();
    assert_eq!(summary["aggregate"]["errors"], 1, "{summary}");
    assert_eq!(summary["aggregate"]["drivers"], 2, "{summary}");
}

#[test]
fn compare_exits_3_when_a_driver_ends_in_error_and_still_writes_its_table() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario_with_a_taken_id(d.path());
    let out = d.path().join("out");
    drivers_failed(
        exe()
            .args([
                "sumo",
                "compare",
                "--models",
                "riskfield-paper,krauss",
                "--drivers",
                "2",
                "--max-time",
                "3",
                "--egos-per-run",
                "1",
                "--scenario",
            ])
            .arg(&sc)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap(),
    );
    let table = read(out.join("compare.md"));
    assert!(
        table.contains("riskfield-paper") && table.contains("krauss"),
        "{table}"
    );
}

#[test]
fn no_error_exits_0() {
    let d = tempfile::tempdir().unwrap();
    ok(population(&d.path().join("ok"), 1, 1).output().unwrap());
}

/// A user's scenario of LC2013 vTypes without sublanes in its config runs as configured:
/// `--lateral-resolution auto` adds no sublane model (there are no obstacles), so SUMO does
/// not refuse LC2013; forcing one (`--lateral-resolution 0.3`) is SUMO's refusal, recorded.
#[test]
fn lc2013_scenarios_run_without_a_forced_sublane_model() {
    let d = tempfile::tempdir().unwrap();
    let traffic =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sumo-scenarios/night-course-traffic");
    let night = std::fs::canonicalize(scenario()).unwrap();
    let routes = read(traffic.join("night-course-traffic.rou.xml")).replace(
        "<vType id=\"car\" ",
        "<vType id=\"car\" laneChangeModel=\"LC2013\" ",
    );
    assert!(routes.contains("LC2013"));
    std::fs::write(d.path().join("lc.rou.xml"), routes).unwrap();
    let cfg = format!(
        "<configuration><input><net-file value=\"{}\"/><route-files value=\"lc.rou.xml\"/><additional-files value=\"{}\"/></input><time><end value=\"300\"/><step-length value=\"0.1\"/></time></configuration>",
        night.join("night-course.net.xml").display(),
        night.join("night-course.add.xml").display()
    );
    std::fs::write(d.path().join("lc.sumocfg"), cfg).unwrap();
    let run = |lat: &str, out: &str| {
        exe()
            .args([
                "sumo",
                "run",
                "--max-time",
                "20",
                "--lateral-resolution",
                lat,
                "--params",
                "0.544,35,0.02,1.416,40.782,0.85",
                "--scenario",
            ])
            .arg(d.path())
            .arg("--out")
            .arg(d.path().join(out))
            .output()
            .unwrap()
    };
    let o = ok(run("auto", "auto"));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("sublane model: off"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let job = read(d.path().join("auto/runs/run-00000/job.json"));
    assert!(
        job.contains("\"lateral_resolution\": \"scenario\""),
        "{job}"
    );
    let log = read(d.path().join("auto/runs/run-00000/worker.log"));
    assert!(
        log.starts_with("sumo command line:") && !log.contains("--lateral-resolution"),
        "{log}"
    );
    drivers_failed(run("0.3", "forced"));
    let summary = read(d.path().join("forced/summary.csv"));
    assert!(
        summary.contains("LC2013") || summary.contains("sublane"),
        "SUMO's refusal is the driver's error: {summary}"
    );
}
