//! The fuzz corpus of the FCD and fit-file readers (`tests/fuzz-corpus/{fcd,fit_json,routes}/`,
//! see docs/src/fuzzing-and-limits.md), replayed through the readers `fit --fcd` and
//! `params-table` call: every input is read or refused with an error naming its file, and
//! none panics or hangs.

use riskfield_fit::fcd::{
    read_fcd, read_fcd_tracks, road_users_from_fcd, track_to_rows, vtype_sizes,
};
use riskfield_fit::report::{fits_in, parse_fit_file, weight_names_in, ParamsTable};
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
fn fcd_corpus() {
    let mut ok = 0;
    for p in corpus("fcd") {
        if names_file(read_fcd_tracks(&p), &p) {
            ok += 1;
            let tracks = read_fcd_tracks(&p).unwrap();
            if let Some(first) = tracks.first() {
                names_file(road_users_from_fcd(&tracks, &first.vehicle, &[]), &p);
                if let Ok(t) = read_fcd(&p, &first.vehicle) {
                    assert_eq!(track_to_rows(&t, 4.5).len(), t.records.len());
                }
            }
        }
        names_file(read_fcd(&p, "ego"), &p);
    }
    assert!(ok >= 1, "no FCD file of the corpus reads");
}

#[test]
fn fit_json_corpus() {
    let mut ok = 0;
    for p in corpus("fit_json") {
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        if let Ok(v) = parse_fit_file(&text, &p) {
            ok += 1;
            let names = weight_names_in(&v);
            let fits = fits_in(&v, &names, true);
            let t = ParamsTable::new(&names, &fits, &[0.05, 0.5, 0.95]);
            assert!(t.to_markdown().contains('|'));
        } else {
            names_file(parse_fit_file(&text, &p), &p);
        }
    }
    assert!(ok >= 1, "no fit file of the corpus reads");
}

/// The vType sizes `fit --fcd --scenario DIR` takes from a folder's route files.
#[test]
fn vtype_corpus() {
    for p in corpus("routes") {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("in.rou.xml");
        std::fs::copy(&p, &f).unwrap();
        names_file(vtype_sizes(dir.path()), &f);
    }
}
