//! The fuzz corpus of the model's readers (`tests/fuzz-corpus/{course,log,others}/`, see
//! docs/src/fuzzing-and-limits.md), replayed through the readers the command line calls:
//! every input is read or refused with an error naming its file, and none panics or hangs.

use riskfield_model::{read_log, Course, Traffic};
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
fn course_corpus() {
    let ok = corpus("course")
        .iter()
        .filter(|p| names_file(Course::load(p).map(|c| c.nearest(0.0, 0.0)), p))
        .count();
    assert!(ok >= 1, "no course of the corpus reads");
}

#[test]
fn log_corpus() {
    let ok = corpus("log")
        .iter()
        .filter(|p| names_file(read_log(p), p))
        .count();
    assert!(ok >= 1, "no log of the corpus reads");
}

#[test]
fn others_corpus() {
    let mut scene = riskfield_model::Scene::new();
    let ok = corpus("others")
        .iter()
        .filter(|p| {
            names_file(
                Traffic::load(p).map(|t| t.scene_at(0.0, None, &mut scene)),
                p,
            )
        })
        .count();
    assert!(ok >= 1, "no road-user file of the corpus reads");
}
