//! `riskfield params-table FITS...`: the 5 %, 50 % and 95 % quantiles of each weight over
//! many fits, laid out like the paper's Table 1.
//!
//! Each file is a `riskfield fit` output; a segmented fit contributes one fit per segment
//! (as the paper's table counts one fit per obstacle encounter), and a `fit --commonroad
//! --all` file one fit per vehicle fitted on its own, unless `--whole` is given (then the
//! pooled fit).
//! A weight that a fit does not identify (`null`) is left out of that weight's quantiles;
//! the last row counts, per weight, the fits that identified it. The table has a column `F`
//! (the `path` model's road-user weight) when any of the files holds a `path` fit; a
//! `paper` fit then counts as not identifying `F`.

use anyhow::{bail, Context, Result};
use riskfield_fit::report::{fits_in, parse_fit_file, weight_names_in, ParamsTable};
use std::path::PathBuf;

/// Options of `riskfield params-table`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// fit.json files.
    #[arg(required = true, value_name = "FITS")]
    fits: Vec<PathBuf>,
    /// Use each file's whole-trial fit even when it has segments.
    #[arg(long)]
    whole: bool,
    /// Quantile levels.
    #[arg(long, value_delimiter = ',', default_value = "0.05,0.5,0.95")]
    levels: Vec<f64>,
    /// Write the Markdown table here (default: stdout).
    #[arg(long, value_name = "FILE")]
    markdown: Option<PathBuf>,
    /// Also write the table as CSV here.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
}

const NAMES: [&str; 5] = ["A", "B", "C", "D", "E"];
const PATH_NAMES: [&str; 6] = ["A", "B", "C", "D", "E", "F"];

/// Runs `riskfield params-table`.
pub fn run(a: Args) -> Result<()> {
    if let Some(q) = a.levels.iter().find(|q| !(0.0..=1.0).contains(*q)) {
        bail!("quantile level {q} is not in [0, 1]");
    }
    let mut values = Vec::new();
    for p in &a.fits {
        let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
        values.push(parse_fit_file(&text, p)?);
    }
    let names: &[&str] = if values
        .iter()
        .any(|v| weight_names_in(v).len() == PATH_NAMES.len())
    {
        &PATH_NAMES
    } else {
        &NAMES
    };
    let all: Vec<_> = values
        .iter()
        .flat_map(|v| fits_in(v, names, !a.whole))
        .collect();
    let table = ParamsTable::new(names, &all, &a.levels);
    let md = format!(
        "Distribution of fitted parameters over {} fit{} ({} file{}).\n\n{}",
        table.fits,
        if table.fits == 1 { "" } else { "s" },
        a.fits.len(),
        if a.fits.len() == 1 { "" } else { "s" },
        table.to_markdown()
    );
    match &a.markdown {
        Some(p) => super::common::write_file(p, &md)?,
        None => print!("{md}"),
    }
    if let Some(p) = &a.csv {
        super::common::write_file(p, table.to_csv())?;
    }
    Ok(())
}
