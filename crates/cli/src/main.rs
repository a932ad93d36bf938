//! `riskfield`: the command line of the risk-field driver model.
//!
//! User guide: `docs/src/` (an mdBook), with the command reference generated from this
//! parser in `docs/src/reference.md`.
//!
//! Each subcommand lives in its own module under `cmd/`. Errors end the command with one line
//! on stderr and exit status 2 for bad input (1 for anything else); nothing panics on input.
//! A batch whose drivers ran but some ended in error writes its summary and exits with 3.

mod cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Human-like drivers from artificial risk fields, for SUMO co-simulation and study.
#[derive(Debug, Parser)]
#[command(name = "riskfield", version, about = "Human-like SUMO drivers from artificial risk fields: simulate, fit, co-simulate and study them.", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per process: the size of the largest variant's options costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Sample a trajectory from the model (the paper's Algorithm 1) into a driving log.
    Simulate(cmd::simulate::Args),
    /// Log-likelihood of a driving log under given parameters.
    Loglik(cmd::loglik::Args),
    /// Fit risk-field weights to a driving log or SUMO FCD (maximum likelihood).
    Fit(cmd::fit::Args),
    /// Quantiles of fitted weights over many fit.json files (the paper's Table 1).
    ParamsTable(cmd::params_table::Args),
    /// The night-course SUMO scenario and course files from SUMO networks.
    Course(cmd::course::Args),
    /// Risk-field egos in SUMO (run, compare, bench) through libsumo.
    Sumo(cmd::sumo::Args),
    /// Sample a driver population and run it headless in SUMO.
    Population(cmd::population::Args),
    /// Draw a driver population into a CSV without running anything.
    Sample(cmd::sample::Args),
    /// Calibrate the human population's B and F (tire contacts, car-following time gaps).
    Calibrate(cmd::calibrate::Args),
    /// Whole-course driving logs of drivers from a parameter distribution (model or SUMO).
    Trials(cmd::trials::Args),
    /// The paper's evaluation protocol on a folder of logs: Table 2 with a baseline.
    Evaluate(cmd::evaluate::Args),
    /// Trajectories at the 5th / 95th percentile of A, B, D, E and the paper's claims.
    Characterize(cmd::characterize::Args),
    /// The whole study: trials, Table 1, Table 2, characterisation, SUMO comparison, report.md.
    Study(cmd::study::Args),
    /// SUMO's IDM as a data source: fit `path` drivers to an IDM car behind a slow leader,
    /// drive them behind the same leader, and compare time gaps and contacts.
    Idm(cmd::idm::Args),
    /// Recorded scenes as SUMO scenarios (`scenario import --commonroad FILE --out DIR`).
    Scenario(cmd::scenario::Args),
    /// Closed-loop log replay of recorded scenes: risk-field drivers, SUMO's models and
    /// constant velocity against the recording (WOSAC-style realism, ADE/FDE, rates).
    Realism(cmd::realism::Args),
    /// One task of `realism` in this process (used by `realism` itself).
    #[command(hide = true)]
    RealismWorker(cmd::realism::WorkerArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // One line for the user, like every other error of this command.
            let text = e.render().to_string();
            let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
            let mut first = lines.next().unwrap_or("invalid arguments").to_string();
            // "the following required arguments were not provided:" names them below.
            if first.ends_with(':') {
                let names: Vec<&str> = lines.take_while(|l| !l.starts_with("Usage:")).collect();
                first = format!("{first} {}", names.join(", "));
            }
            eprintln!("{} (see --help)", cap_words(&first));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Loglik(a) => cmd::loglik::run(a),
        Command::Fit(a) => cmd::fit::run(a),
        Command::ParamsTable(a) => cmd::params_table::run(a),
        Command::Course(a) => cmd::course::run(a),
        Command::Sumo(a) => cmd::sumo::run(a),
        Command::Population(a) => cmd::population::run(a),
        Command::Sample(a) => cmd::sample::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Trials(a) => cmd::trials::run(a),
        Command::Evaluate(a) => cmd::evaluate::run(a),
        Command::Characterize(a) => cmd::characterize::run(a),
        Command::Study(a) => cmd::study::run(a),
        Command::Idm(a) => cmd::idm::run(a),
        Command::Scenario(a) => cmd::scenario::run(a),
        Command::Realism(a) => cmd::realism::run(a),
        Command::RealismWorker(a) => cmd::realism::worker(a),
    };
    match result {
        Ok(()) => match cmd::common::failed_drivers() {
            0 => ExitCode::SUCCESS,
            n => {
                eprintln!("error: {n} driver{} ended in error (status=error in the summary); exit status {}", if n == 1 { "" } else { "s" }, cmd::common::EXIT_DRIVER_ERRORS);
                ExitCode::from(cmd::common::EXIT_DRIVER_ERRORS)
            }
        },
        Err(e) => {
            // One line: the outermost message and whatever its causes add to it.
            let mut line = e.to_string();
            for cause in e.chain().skip(1) {
                let c = cause.to_string();
                if !line.contains(&c) {
                    line = format!("{line}: {c}");
                }
            }
            eprintln!("error: {}", cap_words(&line.replace('\n', " ")));
            ExitCode::from(2)
        }
    }
}

/// The message with every word longer than 200 characters cut to its first 40 (a bad value
/// of 10 million digits once came back whole, from clap's message and from ours).
fn cap_words(line: &str) -> String {
    if line.len() <= 200 {
        return line.to_string();
    }
    line.split(' ')
        .map(|w| {
            if w.chars().count() > 200 {
                cmd::common::cap(w)
            } else {
                w.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod readme_forms {
    //! Every command form shown in the code blocks of README.md and of the guide (`docs/src`),
    //! synopses with `[optional]` parts and `(a | b)` choices included, must parse: the README's own forms
    //! were once refused (`--u1-grid -1:1:21` read as a flag, `--footprint 4.5,1.8` as one
    //! of two values).

    use super::Cli;
    use clap::Parser;

    /// The `riskfield ...` lines of the code blocks of README.md and the guide, with
    /// continuation lines joined and trailing comments dropped.
    fn readme_commands() -> Vec<String> {
        let text = super::reference::documents()
            .into_iter()
            .map(|(_, t)| t)
            .collect::<Vec<_>>()
            .join("\n");
        let lines: Vec<&str> = text.lines().collect();
        let (mut fenced, mut out, mut i) = (false, Vec::new(), 0);
        while i < lines.len() {
            let l = lines[i];
            if l.trim_start().starts_with("```") {
                fenced = !fenced;
            } else if (fenced || l.starts_with("    ")) && l.trim().starts_with("riskfield ") {
                let mut full = l.trim().to_string();
                while full.ends_with('\\') && i + 1 < lines.len() {
                    i += 1;
                    full = format!(
                        "{} {}",
                        full.trim_end_matches('\\').trim_end(),
                        lines[i].trim()
                    );
                }
                let full = full.split("  #").next().unwrap_or(&full).trim().to_string();
                out.push(full);
            }
            i += 1;
        }
        out
    }

    /// One concrete command per alternative of the first `( a | b )` or `[a | b]` group,
    /// recursively; other `[...]` options are included.
    fn expand(cmd: &str) -> Vec<String> {
        for (open, close) in [('(', ')'), ('[', ']')] {
            if let Some(a) = cmd.find(open) {
                let b = a + cmd[a..].find(close).expect("closed group");
                let inner = &cmd[a + 1..b];
                // `paper|footprint` inside a value is one option with a choice of values.
                let alternatives: Vec<&str> = if inner.contains(" | ") {
                    inner.split(" | ").collect()
                } else {
                    vec![inner]
                };
                return alternatives
                    .iter()
                    .flat_map(|alt| {
                        expand(&format!("{}{}{}", &cmd[..a], alt.trim(), &cmd[b + 1..]))
                    })
                    .collect();
            }
        }
        vec![cmd.to_string()]
    }

    /// Placeholders replaced by values of the right kind; negative ones where a value can be.
    fn concrete(cmd: &str) -> Vec<String> {
        let path = cmd.contains("--risk path");
        let params = if path {
            "0.544,50,0.05,1.416,40.782,5"
        } else {
            "0.544,16.349,0,1.416,40.782"
        };
        let mut args: Vec<String> = Vec::new();
        let words: Vec<&str> = cmd.split_whitespace().skip(1).collect();
        for (k, w) in words.iter().enumerate() {
            let prev = if k > 0 { words[k - 1] } else { "" };
            let w = match (prev, *w) {
                ("--params", "A,B,C,D,E" | "...") => params.to_string(),
                (_, "...") => continue,
                ("--seed", "S") => "0".into(),
                ("--start", _) => "-5,0,20,0".into(),
                ("--route", _) => "e00,e01".into(),
                (_, "FITS...") => "fit.json".into(),
                (_, "C" | "F" | "L" | "DIR" | "FILE" | "N.net.xml" | "FILE.rou.xml") => {
                    format!("{}.file", w.to_lowercase())
                }
                (_, "P" | "S" | "M") => "1.2".into(),
                (_, "N") => "10".into(),
                (_, "ID") => "ego".into(),
                (_, v) if v.contains('|') => v.split('|').next().unwrap().to_string(),
                (_, v) => v.to_string(),
            };
            args.push(w);
        }
        args
    }

    fn parses(args: &[String]) -> Result<(), String> {
        Cli::try_parse_from(std::iter::once("riskfield".to_string()).chain(args.iter().cloned()))
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn every_readme_command_form_parses() {
        let commands = readme_commands();
        assert!(
            commands.len() >= 20,
            "found only {} commands in README.md and docs/src",
            commands.len()
        );
        let mut failures = Vec::new();
        let mut forms = 0;
        // `riskfield population <COMMAND>`: clap's second usage line of a command that takes
        // options or a subcommand, in the generated reference; its subcommands are forms of
        // their own.
        for c in commands.iter().filter(|c| !c.contains("<COMMAND>")) {
            for e in expand(c) {
                let args = concrete(&e);
                forms += 1;
                if let Err(err) = parses(&args) {
                    failures.push(format!(
                        "{c}\n    as {}\n    {}",
                        args.join(" "),
                        err.lines().next().unwrap_or("")
                    ));
                }
            }
        }
        assert!(
            failures.is_empty(),
            "{} of {forms} documented forms refused:\n{}",
            failures.len(),
            failures.join("\n")
        );
    }

    #[test]
    fn negative_values_and_the_comma_form_parse_wherever_a_value_can_be_negative() {
        let ok = |s: &str| {
            let args: Vec<String> = s.split_whitespace().map(str::to_string).collect();
            parses(&args).unwrap_or_else(|e| panic!("{s}: {e}"));
        };
        ok("simulate --course c --params 1,1,1,1,1 --steps 5 --out o --u1-grid -1:1:21 --u2-grid -0.5:0.5:21 --start -5,0,20,0");
        ok("simulate --course c --params 1,1,1,1,1 --steps 5 --out o --start -5,-1,20,-0.1");
        ok("loglik --course c --log l --params 1,1,1,1,1 --preview 1.2 --u1-grid -3:1:21");
        ok("fit --course c --log l --u1-grid -1:1:21 --u2-grid -0.5:0.5:21 --footprint 4.5,1.8");
        ok("fit --course c --log l --footprint 4.5 1.8");
        ok("characterize --course c --params-table t --out o --lead -5");
    }
}

#[cfg(test)]
mod reference {
    //! The command reference of the guide (`docs/src/reference.md`) is generated from clap's
    //! definitions, so that it cannot drift from the parser: this test fails when the file is
    //! stale, and `RISKFIELD_BLESS=1 cargo test -p riskfield-cli --bin riskfield reference`
    //! writes it anew.

    use super::Cli;
    use clap::CommandFactory;
    use std::path::PathBuf;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// README.md and the guide's chapters, with their texts.
    pub(super) fn documents() -> Vec<(PathBuf, String)> {
        let mut files = vec![root().join("README.md")];
        let mut guide: Vec<PathBuf> = std::fs::read_dir(root().join("docs/src"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "md"))
            .collect();
        guide.sort();
        files.extend(guide);
        files
            .into_iter()
            .map(|f| {
                (
                    f.clone(),
                    std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display())),
                )
            })
            .collect()
    }

    fn walk(cmd: &mut clap::Command, path: &str, out: &mut String, toc: &mut String, depth: usize) {
        let name = if path.is_empty() {
            cmd.get_name().to_string()
        } else {
            format!("{path} {}", cmd.get_name())
        };
        let anchor = name.replace(' ', "-");
        toc.push_str(&format!("{}- [`{name}`](#{anchor})\n", "  ".repeat(depth)));
        let help = cmd.render_long_help().to_string();
        out.push_str(&format!(
            "\n## `{name}`\n\n```text\n{}\n```\n",
            help.trim_end()
        ));
        let mut subs: Vec<clap::Command> = cmd
            .get_subcommands()
            .filter(|s| !s.is_hide_set() && s.get_name() != "help")
            .cloned()
            .collect();
        for s in subs.iter_mut() {
            walk(s, &name, out, toc, depth + 1);
        }
    }

    /// The reference page: every visible command's `--help`, in the order of the parser.
    fn markdown() -> String {
        let mut cmd = Cli::command().bin_name("riskfield").term_width(100);
        cmd.build();
        let (mut body, mut toc) = (String::new(), String::new());
        walk(&mut cmd, "", &mut body, &mut toc, 0);
        format!(
            "# Command reference\n\n<!-- Generated from the parser's definitions by `RISKFIELD_BLESS=1 cargo test -p riskfield-cli --bin riskfield reference`; do not edit. -->\n\n\
             Every command's `--help`, generated from the parser itself (a test fails when this page is stale).\n\
             Errors end a command with one line on stderr and exit status 2. A command that ran SUMO batches to their end \
             but had a driver end in error (`status=error` in the summary) writes everything it writes and exits with status 3.\n\n{toc}{body}"
        )
    }

    #[test]
    fn the_command_reference_is_fresh() {
        let path = root().join("docs/src/reference.md");
        let want = markdown();
        if std::env::var_os("RISKFIELD_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
            return;
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(have == want, "docs/src/reference.md is stale: run `RISKFIELD_BLESS=1 cargo test -p riskfield-cli --bin riskfield reference`");
    }
}
