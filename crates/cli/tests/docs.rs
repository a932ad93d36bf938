//! Every shell example of `README.md` and of the user guide (`docs/src/*.md`) runs, as written,
//! and succeeds: a documented command that the parser refuses, or that fails, fails this test.
//!
//! The examples are the fenced blocks whose info string is `sh`. Each file's blocks run in
//! order (a later block may read what an earlier one wrote) with `bash -euo pipefail`, in a
//! fresh folder that links every top-level entry of the repository (so `sumo-scenarios/...`,
//! `data/...` resolve, and outputs such as `out/...` stay out of the checkout), with the
//! `riskfield` under test first on `PATH`. Blocks for humans only (a synopsis with
//! `[optional]` parts, output) are `text`.
//!
//! An HTML comment on the line just before a block, invisible in the rendered page, adapts
//! how it runs; several directives are separated by `;`:
//! - `<!-- doc-test: set --drivers 4 -->`: run the same command with that option's value
//!   replaced (a long run at a reduced size; the option must occur in the block);
//! - `<!-- doc-test: exit 2 -->`: the block must end with that status (an example of an error);
//! - `<!-- doc-test: skip REASON -->`: not run, with the reason printed (a display, a cluster).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// How a block is run.
#[derive(Debug, Default, Clone)]
struct Directives {
    sets: Vec<(String, String)>,
    exit: i32,
    skip: Option<String>,
}

#[derive(Debug, Clone)]
struct Block {
    file: PathBuf,
    /// 1-based line of the opening fence.
    line: usize,
    code: String,
    how: Directives,
}

fn parse_directives(text: &str, file: &Path, line: usize) -> Directives {
    let mut d = Directives::default();
    for part in text.split(';').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some(rest) = part.strip_prefix("set ") {
            let mut it = rest.split_whitespace();
            let (Some(opt), Some(value), None) = (it.next(), it.next(), it.next()) else {
                panic!(
                    "{}:{line}: `set` takes an option and one value: {part:?}",
                    file.display()
                );
            };
            assert!(
                opt.starts_with("--"),
                "{}:{line}: `set` needs a long option: {part:?}",
                file.display()
            );
            d.sets.push((opt.to_string(), value.to_string()));
        } else if let Some(rest) = part.strip_prefix("exit ") {
            d.exit = rest
                .trim()
                .parse()
                .unwrap_or_else(|_| panic!("{}:{line}: bad exit status {rest:?}", file.display()));
        } else if let Some(rest) = part.strip_prefix("skip") {
            let reason = rest.trim();
            assert!(
                !reason.is_empty(),
                "{}:{line}: `skip` needs a reason",
                file.display()
            );
            d.skip = Some(reason.to_string());
        } else {
            panic!(
                "{}:{line}: unknown doc-test directive {part:?}",
                file.display()
            );
        }
    }
    d
}

/// The `sh` blocks of one Markdown file, with their directives.
fn blocks(file: &Path) -> Vec<Block> {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let t = lines[i].trim_start();
        let Some(info) = t.strip_prefix("```") else {
            i += 1;
            continue;
        };
        let info = info.trim();
        let start = i;
        i += 1;
        let mut code = String::new();
        while i < lines.len() && lines[i].trim() != "```" {
            code.push_str(lines[i]);
            code.push('\n');
            i += 1;
        }
        assert!(
            i < lines.len(),
            "{}:{}: code block never closed",
            file.display(),
            start + 1
        );
        i += 1;
        let before = if start > 0 {
            lines[start - 1].trim()
        } else {
            ""
        };
        let directive = before
            .strip_prefix("<!-- doc-test:")
            .and_then(|r| r.strip_suffix("-->"));
        if info.split([',', ' ']).next() != Some("sh") {
            assert!(
                directive.is_none(),
                "{}:{}: a doc-test directive on a block that is not `sh`",
                file.display(),
                start + 1
            );
            continue;
        }
        let how = directive
            .map(|d| parse_directives(d, file, start))
            .unwrap_or_default();
        out.push(Block {
            file: file.to_path_buf(),
            line: start + 1,
            code,
            how,
        });
    }
    out
}

/// `code` with each `set` option's value replaced; an option the block lacks is an error.
fn adapted(b: &Block) -> String {
    let mut code = b.code.clone();
    for (opt, value) in &b.how.sets {
        let pat = format!("{opt} ");
        let Some(at) = code.find(&pat) else {
            panic!(
                "{}:{}: `set {opt}`: the block has no {opt} (the directive is stale)",
                b.file.display(),
                b.line
            );
        };
        let from = at + pat.len();
        let len = code[from..]
            .find(|c: char| c.is_whitespace())
            .unwrap_or(code.len() - from);
        code.replace_range(from..from + len, value);
    }
    code
}

/// A folder that looks like the checkout (each top-level entry linked), for one file's blocks.
fn sandbox(root: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(root).unwrap() {
        let e = e.unwrap();
        let name = e.file_name();
        if [".git", "target", "out"].iter().any(|n| name == *n) {
            continue;
        }
        std::os::unix::fs::symlink(e.path(), dir.path().join(&name)).unwrap();
    }
    dir
}

const LIMIT: Duration = Duration::from_secs(600);

/// Runs one file's blocks in order; returns the failures, one message each.
fn run_file(root: &Path, file: &Path) -> Vec<String> {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_riskfield"));
    let path = format!(
        "{}:{}",
        exe.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let dir = sandbox(root);
    let mut failures = Vec::new();
    let rel = file
        .strip_prefix(root)
        .unwrap_or(file)
        .display()
        .to_string();
    for b in blocks(file) {
        if let Some(why) = &b.how.skip {
            eprintln!("{rel}:{}: skipped ({why})", b.line);
            continue;
        }
        let code = adapted(&b);
        let t0 = Instant::now();
        let mut child = Command::new("bash")
            .args(["-euo", "pipefail", "-c", &code])
            .current_dir(dir.path())
            .env("PATH", &path)
            .env(
                "SUMO_HOME",
                std::env::var("SUMO_HOME").unwrap_or_else(|_| "/usr/share/sumo".into()),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("bash");
        // Drain the pipes while waiting, so a chatty command cannot block on a full pipe.
        let (mut so, mut se) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
        let out_t = std::thread::spawn(move || {
            let mut s = Vec::new();
            std::io::Read::read_to_end(&mut so, &mut s).ok();
            s
        });
        let err_t = std::thread::spawn(move || {
            let mut s = Vec::new();
            std::io::Read::read_to_end(&mut se, &mut s).ok();
            s
        });
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if t0.elapsed() > LIMIT {
                child.kill().ok();
                child.wait().ok();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let (stdout, stderr) = (out_t.join().unwrap(), err_t.join().unwrap());
        let secs = t0.elapsed().as_secs_f64();
        let tail = |v: &[u8]| {
            let s = String::from_utf8_lossy(v);
            let lines: Vec<&str> = s.lines().collect();
            lines[lines.len().saturating_sub(15)..].join("\n")
        };
        match status {
            None => failures.push(format!("{rel}:{}: still running after {} s:\n{code}", b.line, LIMIT.as_secs())),
            Some(s) if s.code() != Some(b.how.exit) => failures.push(format!(
                "{rel}:{}: exit {s} (expected {}), {secs:.1} s:\n{code}--- stdout\n{}\n--- stderr\n{}",
                b.line,
                b.how.exit,
                tail(&stdout),
                tail(&stderr)
            )),
            Some(_) => eprintln!("{rel}:{}: ok in {secs:.1} s", b.line),
        }
    }
    failures
}

/// README.md and every chapter of the guide.
fn documents(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![root.join("README.md")];
    let mut guide: Vec<PathBuf> = std::fs::read_dir(root.join("docs/src"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    guide.sort();
    files.extend(guide);
    files
}

#[test]
fn every_shell_example_of_the_docs_runs() {
    let root = repo();
    let files = documents(&root);
    // Two files at a time: the machine has two cores, and SUMO runs are single-threaded.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(f) = files.get(i) else { break };
                let f = run_file(&root, f);
                failures.lock().unwrap().extend(f);
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    assert!(
        failures.is_empty(),
        "{} documented example(s) failed:\n\n{}",
        failures.len(),
        failures.join("\n\n")
    );
}

#[test]
fn directives_parse_and_apply() {
    let f = Path::new("x.md");
    let d = parse_directives("set --drivers 4; exit 2", f, 1);
    assert_eq!(d.sets, vec![("--drivers".to_string(), "4".to_string())]);
    assert_eq!(d.exit, 2);
    let b = Block {
        file: f.into(),
        line: 1,
        code: "riskfield population --drivers 1000 --jobs 2\n".into(),
        how: d,
    };
    assert_eq!(adapted(&b), "riskfield population --drivers 4 --jobs 2\n");
    let stale = Block {
        how: parse_directives("set --seeds 3", f, 1),
        ..b
    };
    assert!(
        std::panic::catch_unwind(|| adapted(&stale)).is_err(),
        "a directive naming an absent option must fail"
    );
}

#[test]
fn the_guide_lists_every_chapter() {
    // mdBook builds only what SUMMARY.md lists: a chapter file left out would be invisible.
    let root = repo();
    let summary = std::fs::read_to_string(root.join("docs/src/SUMMARY.md")).unwrap();
    for f in documents(&root).iter().skip(1) {
        let name = f.file_name().unwrap().to_str().unwrap();
        if name == "SUMMARY.md" {
            continue;
        }
        assert!(
            summary.contains(&format!("({name})")),
            "docs/src/{name} is not listed in docs/src/SUMMARY.md"
        );
    }
}

/// mdBook's (and GitHub's) id of a heading: lower case, spaces to `-`, other punctuation
/// dropped.
fn anchor(heading: &str) -> String {
    heading
        .chars()
        .filter_map(|c| match c {
            c if c.is_alphanumeric() || c == '_' || c == '-' => Some(c.to_ascii_lowercase()),
            c if c.is_whitespace() => Some('-'),
            _ => None,
        })
        .collect()
}

/// The anchors of a Markdown file's headings (outside code blocks).
fn anchors(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for l in text.lines() {
        if l.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced && l.starts_with('#') {
            out.push(anchor(l.trim_start_matches('#').trim()));
        }
    }
    out
}

#[test]
fn every_link_between_the_documents_resolves() {
    // A moved or renamed section must not leave a link pointing nowhere (mdBook checks files,
    // not anchors).
    let root = repo();
    let mut broken = Vec::new();
    let link = |s: &str| -> Vec<String> {
        let mut v = Vec::new();
        let mut rest = s;
        while let Some(i) = rest.find("](") {
            rest = &rest[i + 2..];
            if let Some(j) = rest.find(')') {
                v.push(rest[..j].to_string());
            }
        }
        v
    };
    for f in documents(&root) {
        let text = std::fs::read_to_string(&f).unwrap();
        let dir = f.parent().unwrap();
        let mut fenced = false;
        for (n, l) in text.lines().enumerate() {
            if l.trim_start().starts_with("```") {
                fenced = !fenced;
            }
            if fenced {
                continue;
            }
            for target in link(l) {
                if target.starts_with("http") || target.contains(' ') {
                    continue;
                }
                let (file, frag) = target.split_once('#').unwrap_or((&target, ""));
                let path = if file.is_empty() {
                    f.clone()
                } else {
                    dir.join(file)
                };
                let here = format!(
                    "{}:{}: ({target})",
                    f.strip_prefix(&root).unwrap().display(),
                    n + 1
                );
                if !path.exists() {
                    broken.push(format!("{here}: no file {}", path.display()));
                } else if !frag.is_empty()
                    && path.extension().is_some_and(|x| x == "md")
                    && !anchors(&std::fs::read_to_string(&path).unwrap())
                        .iter()
                        .any(|a| a == frag)
                {
                    broken.push(format!("{here}: no heading #{frag}"));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}
