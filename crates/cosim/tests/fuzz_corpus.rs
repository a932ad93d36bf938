//! The fuzz corpus of the driver-parameter and SUMO-output readers
//! (`tests/fuzz-corpus/{params,statistic,ssm}/`, see docs/src/fuzzing-and-limits.md),
//! replayed through the readers the command line calls: every input is read or refused with
//! an error naming its file, and none panics or hangs.

use riskfield_cosim::population::read_param_rows;
use riskfield_cosim::ssm::read_ssm;
use riskfield_cosim::statistic::read_statistics;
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
fn params_corpus() {
    let ok = corpus("params")
        .iter()
        .filter(|p| names_file(read_param_rows(p), p))
        .count();
    assert!(ok >= 1, "no parameter file of the corpus reads");
}

#[test]
fn statistic_corpus() {
    let ok = corpus("statistic")
        .iter()
        .filter(|p| names_file(read_statistics(p), p))
        .count();
    assert!(ok >= 1, "no statistic file of the corpus reads");
}

#[test]
fn ssm_corpus() {
    let ok = corpus("ssm")
        .iter()
        .filter(|p| names_file(read_ssm(p), p))
        .count();
    assert!(ok >= 1, "no SSM file of the corpus reads");
}

#[test]
fn plan_corpus() {
    // Every plan is read or refused naming its file; ids that would leave the output folder
    // (`../x`) are refused.
    let mut ok = 0;
    for p in corpus("plan") {
        let r = riskfield_cosim::shard::read_plan(&p);
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("refused-")
        {
            assert!(r.is_err(), "{}: read, but must be refused", p.display());
        }
        if names_file(r, &p) {
            ok += 1;
        }
    }
    assert!(ok >= 1, "no plan of the corpus reads");
}

#[test]
fn result_corpus() {
    let mut ok = 0;
    for p in corpus("result") {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        if names_file(riskfield_cosim::batch::parse_result(&text, &p), &p) {
            ok += 1;
        }
    }
    assert!(ok >= 1, "no driver result of the corpus reads");
}
