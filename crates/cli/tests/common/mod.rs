//! What several of the command-line tests share: running the binary and reading its files.

#![allow(dead_code)] // each test file uses its own part

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Where SUMO is: `SUMO_HOME`, else Debian's `/usr/share/sumo`.
pub fn sumo_home() -> String {
    std::env::var("SUMO_HOME").unwrap_or_else(|_| "/usr/share/sumo".into())
}

/// The `riskfield` binary under test.
pub fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_riskfield"))
}

/// `o`, after asserting that the command succeeded (with its output in the message if not).
pub fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "failed ({}): {}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `o`, after asserting that the command ran its batch to the end but had drivers end in
/// error: exit status 3 and a last line saying how many.
pub fn drivers_failed(o: Output) -> Output {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(3),
        "want exit 3 ({}): {}\n{err}",
        o.status,
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        err.trim_end()
            .lines()
            .last()
            .is_some_and(|l| l.contains("ended in error")),
        "{err}"
    );
    o
}

/// The file's text; a missing file fails the test with its path.
pub fn read(p: PathBuf) -> String {
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The data rows of `out/summary.csv`, by column name.
pub fn summary_rows(out: &Path) -> Vec<HashMap<String, String>> {
    let text = read(out.join("summary.csv"));
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    lines
        .map(|l| {
            head.iter()
                .map(|h| h.to_string())
                .zip(l.split(',').map(str::to_owned))
                .collect()
        })
        .collect()
}

/// A straight road from node `a` at the origin to node `b` at `(length, 0)`: one edge `ab`
/// of `lanes` lanes, 3.2 m wide, with a `speed` m/s limit, built by SUMO's netconvert into
/// `dir/n.net.xml` (from `dir/n.nod.xml` and `dir/n.edg.xml`).
pub fn straight_road(dir: &Path, length: f64, lanes: u32, speed: f64) {
    std::fs::write(
        dir.join("n.nod.xml"),
        format!(r#"<nodes><node id="a" x="0" y="0"/><node id="b" x="{length}" y="0"/></nodes>"#),
    )
    .unwrap();
    std::fs::write(
        dir.join("n.edg.xml"),
        format!(
            r#"<edges><edge id="ab" from="a" to="b" numLanes="{lanes}" speed="{speed}" width="3.2"/></edges>"#
        ),
    )
    .unwrap();
    netconvert(dir);
}

/// Builds `n.net.xml` in `dir` from its `n.nod.xml` and `n.edg.xml` with SUMO's netconvert.
pub fn netconvert(dir: &Path) {
    let o = Command::new("netconvert")
        .current_dir(dir)
        .args([
            "--node-files",
            "n.nod.xml",
            "--edge-files",
            "n.edg.xml",
            "-o",
            "n.net.xml",
            "--no-turnarounds",
            "--no-warnings",
        ])
        .output()
        .expect("netconvert is installed (bash scripts/setup.sh)");
    assert!(
        o.status.success(),
        "netconvert: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}
