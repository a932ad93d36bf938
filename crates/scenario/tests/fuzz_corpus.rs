//! The fuzz corpus of the SUMO network and route readers (`tests/fuzz-corpus/{net,routes}/`,
//! see docs/src/fuzzing-and-limits.md), replayed through the readers `course export` calls:
//! every input is read or refused with an error naming its file, and none panics or hangs.

use riskfield_scenario::{Network, RouteSet};
use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fuzz-corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(
        files.len() >= 3,
        "{}: only {} inputs",
        dir.display(),
        files.len()
    );
    files
}

fn names_file<T, E: std::fmt::Display>(r: Result<T, E>, p: &Path) -> bool {
    match r {
        Ok(_) => true,
        Err(e) => {
            let m = e.to_string();
            assert!(
                m.contains(&*p.to_string_lossy()),
                "{}: the error does not name the file: {m}",
                p.display()
            );
            false
        }
    }
}

#[test]
fn net_corpus() {
    let mut ok = 0;
    for p in corpus("net") {
        if let Ok(net) = Network::read(&p) {
            ok += 1;
            let first: Vec<String> = net.edges().iter().take(2).map(|e| e.id.clone()).collect();
            for lane in 0..2 {
                names_file(net.route_centerline(&first, lane), &p);
            }
        } else {
            names_file(Network::read(&p), &p);
        }
    }
    assert!(ok >= 1, "no network of the corpus reads");
}

#[test]
fn routes_corpus() {
    let ok = corpus("routes")
        .iter()
        .filter(|p| names_file(RouteSet::read(&[p]), p))
        .count();
    assert!(ok >= 1, "no route file of the corpus reads");
}

/// Every vehicle of a scenario that reads becomes a course, a log and road users, or an
/// error naming the file; none panics.
fn drive_all(s: &riskfield_scenario::commonroad::Scenario, p: &Path) {
    use riskfield_scenario::real::{road_users, vehicle, TargetSpeed};
    for ob in s.vehicles() {
        if names_file(vehicle(s, &ob.id, TargetSpeed::Rule), p) {
            names_file(road_users(s, Some(&ob.id)), p);
        }
    }
}

#[test]
fn commonroad_corpus() {
    // tests/fuzz-corpus/commonroad/: the hostile inputs of issue 23 (a successor that names no
    // lanelet, time steps of 1e-6 and 1e308 s, unequal bounds 1e8 m long, NUL bytes, ...).
    let mut ok = 0;
    for p in corpus("commonroad") {
        match riskfield_scenario::commonroad::read(&p) {
            Ok(s) => {
                ok += 1;
                drive_all(&s, &p);
            }
            Err(e) => {
                let m = e.to_string();
                assert!(
                    m.starts_with(&*p.to_string_lossy()) && !m.contains('\n') && m.len() < 400,
                    "{}: {m}",
                    p.display()
                );
            }
        }
    }
    assert!(ok >= 2, "{ok} inputs of the corpus read");
}

#[test]
fn ngsim_corpus() {
    use riskfield_scenario::ngsim::{read, NgsimOptions};
    let mut ok = 0;
    for p in corpus("ngsim") {
        match read(&p, NgsimOptions::default()) {
            Ok(s) => {
                ok += 1;
                drive_all(&s, &p);
            }
            Err(e) => {
                let m = e.to_string();
                assert!(
                    m.starts_with(&*p.to_string_lossy()) && !m.contains('\n') && m.len() < 400,
                    "{}: {m}",
                    p.display()
                );
            }
        }
    }
    assert!(ok >= 2, "{ok} inputs of the corpus read");
}
