//! `riskfield`: the command line of the risk-field driver model.
//!
//! Each subcommand lives in its own module under `cmd/`. Errors end the command with one line
//! on stderr and exit status 2 for bad input (1 for anything else); nothing panics on input.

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
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
                e.exit();
            }
            // One line for the user, like every other error of this command.
            let text = e.render().to_string();
            let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("invalid arguments");
            eprintln!("{first} (see --help)");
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the outermost message and whatever its causes add to it.
            let mut line = e.to_string();
            for cause in e.chain().skip(1) {
                let c = cause.to_string();
                if !line.contains(&c) {
                    line = format!("{line}: {c}");
                }
            }
            eprintln!("error: {}", line.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
