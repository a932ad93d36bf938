//! `riskfield sample`: draw a driver population without running anything, so that it can be
//! inspected, edited and passed to `sumo run --drivers`.

use anyhow::Result;
use riskfield_cosim::population::Population;
use riskfield_cosim::setup::mix_seed;
use std::path::PathBuf;

/// Options of `riskfield sample`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `paper` (Table 1, A..E), `human` (path drivers, A..F) or a CSV / fit JSON of parameters.
    #[arg(long, default_value = "human")]
    distribution: String,
    /// Number of drivers.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    drivers: u64,
    /// Seed of the draw (and of each driver's own sampler seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output CSV: `id,A,B,C,D,E[,F],seed`.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let pop = Population::named(&a.distribution)?;
    let rows = pop.sample(a.drivers as usize, a.seed);
    let names = ["A", "B", "C", "D", "E", "F"];
    let k = pop.weights();
    let mut csv = format!("id,{},seed\n", names[..k].join(","));
    for (i, p) in rows.iter().enumerate() {
        let w: Vec<String> = p.iter().map(|x| format!("{x:?}")).collect();
        csv += &format!("d{i:05},{},{}\n", w.join(","), mix_seed(a.seed, i as u64));
    }
    super::common::write_file(&a.out, csv)?;
    eprintln!(
        "wrote {} drivers ({}) to {}",
        rows.len(),
        names[..k].join(","),
        a.out.display()
    );
    Ok(())
}
