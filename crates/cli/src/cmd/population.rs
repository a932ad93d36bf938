//! `riskfield population`: sample N drivers and run them all headless in SUMO.
//!
//! `--distribution paper` reproduces the 5 / 50 / 95 % quantiles of the paper's Table 1 per
//! weight (independent weights; point masses at 0 where a quantile is 0; see
//! `riskfield_cosim::population`). `--distribution FILE` draws rows of fitted parameters
//! (CSV `A,B,C,D,E` or a fit JSON) with replacement. The sampled drivers are written to
//! `OUT/drivers.csv`; the batch resumes when rerun with the same `--out`.

use clap::builder::TypedValueParser as _;
use super::sumo::{drivers_from, execute, plan, prepare, sample_population, BatchArgs};
use anyhow::{bail, Context, Result};
use riskfield_cosim::batch::Driving;
use riskfield_cosim::ObstacleChoice;

/// Options of `riskfield population`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    batch: BatchArgs,
    /// Number of drivers.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000).map(|n| n as usize))]
    drivers: usize,
    /// `human` (path drivers A..F; the default under --risk path), `paper` (Table 1
    /// quantiles, A..E; the default under --risk paper) or a CSV / fit JSON of parameters.
    #[arg(long)]
    distribution: Option<String>,
}

/// The population a risk model uses unless told otherwise.
pub fn default_distribution(risk: super::common::RiskArg) -> &'static str {
    match risk {
        super::common::RiskArg::Path => "human",
        super::common::RiskArg::Paper => "paper",
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    if a.drivers == 0 {
        bail!("--drivers must be at least 1");
    }
    let p = prepare(&a.batch)?;
    let rows = sample_population(a.distribution.as_deref().unwrap_or(default_distribution(a.batch.risk)), a.drivers, a.batch.seed)?;
    super::sumo::check_weight_count(&rows, a.batch.risk, a.distribution.as_deref().map(std::path::Path::new))?;
    let drivers = drivers_from(&rows, a.batch.seed);
    let names = a.batch.risk.kind().weight_names();
    let mut csv = format!("id,{},seed\n", names.join(","));
    for d in &drivers {
        let w: Vec<String> = d.params.iter().map(|x| format!("{x:?}")).collect();
        csv += &format!("{},{},{}\n", d.id, w.join(","), d.seed);
    }
    let path = p.out.join("drivers.csv");
    std::fs::write(&path, csv).with_context(|| format!("{}: cannot write", path.display()))?;
    let term = match a.batch.obstacle_term {
        super::common::ObstacleTermArg::Paper => ObstacleChoice::Paper,
        super::common::ObstacleTermArg::Footprint => ObstacleChoice::Footprint,
    };
    let mut b = a.batch.clone();
    b.egos_per_run = Some(b.egos_per_run.unwrap_or(25));
    let jobs = plan(&b, &p, Driving::Riskfield, term, &drivers);
    execute(&p.out, &jobs, a.batch.jobs, "population")?;
    Ok(())
}
