//! `riskfield`: the command line of the risk-field driver model.
//!
//! Each subcommand lives in its own module under `cmd/`. Errors end the command with one line
//! on stderr and exit status 2 for bad input (1 for anything else); nothing panics on input.

mod cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Human-like drivers from artificial risk fields, for SUMO co-simulation and study.
#[derive(Debug, Parser)]
#[command(name = "riskfield", version, about, long_about = None)]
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
    /// The night-course SUMO scenario and course files from SUMO networks.
    Course(cmd::course::Args),
    /// Risk-field egos in SUMO (run, compare, bench) through libsumo.
    Sumo(cmd::sumo::Args),
    /// Sample a driver population and run it headless in SUMO.
    Population(cmd::population::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Loglik(a) => cmd::loglik::run(a),
        Command::Course(a) => cmd::course::run(a),
        Command::Sumo(a) => cmd::sumo::run(a),
        Command::Population(a) => cmd::population::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the outermost context and its causes, joined.
            let msg: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", msg.join(": "));
            ExitCode::from(2)
        }
    }
}
