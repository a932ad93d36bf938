//! What several of the command-line tests share: running the binary and reading its files.

#![allow(dead_code)] // each test file uses its own part

use std::path::PathBuf;
use std::process::{Command, Output};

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
