//! `riskfield simulate`: Algorithm 1 from a start state into a driving log.

use super::common::{parse_seconds, ModelArgs};
use anyhow::{bail, Context, Result};
use riskfield_model::{default_start, simulate_among, write_log, Model, State};
use std::path::PathBuf;

/// Options of `riskfield simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// Weights A,B,C,D,E (non-negative; A..F under --risk path), e.g. the paper's medians
    /// 0.544,16.349,0,1.416,40.782.
    #[arg(long, value_name = "A,B,C,D,E[,F]")]
    params: String,
    /// Preview time delta_p (s).
    #[arg(long, default_value = "1.2", value_parser = parse_seconds)]
    preview: f64,
    /// Time step delta (s).
    #[arg(long, default_value = "0.1", value_parser = parse_seconds)]
    dt: f64,
    /// Number of steps (at most 10,000,000: every row is kept in memory).
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=MAX_STEPS))]
    steps: u64,
    /// Seed of the random stream (ChaCha8).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start state x,y,v,psi (default: first centre-line point, along the first segment, at
    /// the target speed).
    #[arg(long, value_name = "X,Y,V,PSI", allow_hyphen_values = true)]
    start: Option<String>,
    /// Output driving log (CSV with t,x,y,v,psi,u1,u2).
    #[arg(long)]
    out: PathBuf,
}

/// Most steps of one simulation: 10 million rows take about 640 MB (and some hours).
const MAX_STEPS: u64 = 10_000_000;

fn parse_start(s: &str) -> Result<State> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| {
            format!(
                "--start {:?}: expected four numbers x,y,v,psi",
                super::common::cap(s)
            )
        })?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
        bail!(
            "--start {:?}: expected four finite numbers x,y,v,psi",
            super::common::cap(s)
        );
    }
    // Positions as a log can hold them (1e308 once came back as inf); speeds a car can drive.
    if v[0].abs() > super::common::MAX_COORDINATE
        || v[1].abs() > super::common::MAX_COORDINATE
        || v[2] > 1000.0
        || v[3].abs() > 1000.0
    {
        bail!("--start {:?}: x and y at most {:e} m from the origin, speed at most 1000 m/s, |psi| at most 1000 rad", super::common::cap(s), super::common::MAX_COORDINATE);
    }
    if v[2] < 0.0 {
        bail!(
            "--start {:?}: speed must not be negative",
            super::common::cap(s)
        );
    }
    Ok(State::new(v[0], v[1], v[2], v[3]))
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let weights = a.model.weights(&a.params)?;
    let field = a.model.field(a.preview)?;
    let others = a.model.others()?;
    let start = match &a.start {
        Some(s) => parse_start(s)?,
        None => default_start(field.course()),
    };
    let model = Model::from_field(field, weights)?;
    let rows = simulate_among(
        &model,
        start,
        a.dt,
        a.steps as usize,
        a.seed,
        others.as_ref(),
    );
    super::common::create_parent(&a.out)?;
    write_log(&a.out, &rows)?;
    let last = rows.last().expect("at least the start row");
    eprintln!(
        "wrote {} rows ({:.1} s) to {}; final station {:.1} m of {:.1} m",
        rows.len(),
        last.t,
        a.out.display(),
        model.field().course().station(last.state.x, last.state.y),
        model.field().course().length()
    );
    Ok(())
}
