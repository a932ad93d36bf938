//! A tiny real SUMO scenario for tests: one straight 1 km lane, built with netconvert.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Writes `n.net.xml`, `r.rou.xml` (with `routes`) and `s.sumocfg` (with `output`, the
/// inner XML of its `<output>` section) into `dir`; returns the config.
pub(crate) fn straight_road(dir: &Path, routes: &str, output: &str) -> PathBuf {
    std::fs::write(
        dir.join("n.nod.xml"),
        r#"<nodes><node id="a" x="0" y="0"/><node id="b" x="1000" y="0"/></nodes>"#,
    )
    .unwrap();
    std::fs::write(
        dir.join("n.edg.xml"),
        r#"<edges><edge id="ab" from="a" to="b" numLanes="1" speed="40"/></edges>"#,
    )
    .unwrap();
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
    std::fs::write(
        dir.join("r.rou.xml"),
        format!("<routes>\n{routes}\n</routes>\n"),
    )
    .unwrap();
    let cfg = dir.join("s.sumocfg");
    std::fs::write(
        &cfg,
        format!(
            "<configuration>\n<input><net-file value=\"n.net.xml\"/><route-files value=\"r.rou.xml\"/></input>\n<time><end value=\"40\"/></time>\n<output>{output}</output>\n</configuration>\n"
        ),
    )
    .unwrap();
    cfg
}

/// Runs the `sumo` binary on a command line from [`crate::SumoSetup::args`].
pub(crate) fn run_sumo(args: &[String]) -> std::process::Child {
    Command::new("sumo")
        .args(&args[1..])
        .env(
            "SUMO_HOME",
            std::env::var("SUMO_HOME").unwrap_or_else(|_| "/usr/share/sumo".into()),
        )
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sumo is installed (bash scripts/setup.sh)")
}

/// Waits for a [`run_sumo`] child and fails the test on a non-zero exit.
pub(crate) fn wait_ok(child: std::process::Child) {
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "sumo failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Reads an XML file to its end with quick-xml; fails on malformed XML. Returns its text.
pub(crate) fn well_formed(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut r = quick_xml::Reader::from_str(&text);
    r.config_mut().check_end_names = true;
    let mut depth = 0i64;
    loop {
        match r.read_event() {
            Ok(quick_xml::events::Event::Eof) => break,
            Ok(quick_xml::events::Event::Start(_)) => depth += 1,
            Ok(quick_xml::events::Event::End(_)) => depth -= 1,
            Ok(_) => {}
            Err(e) => panic!("{}: malformed XML: {e}", path.display()),
        }
    }
    assert_eq!(depth, 0, "{}: unclosed elements", path.display());
    text
}
