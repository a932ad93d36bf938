//! `riskfield calibrate`: the `human` population's B and F, measured in the model engine
//! against the paper's tire contacts (2 of 19 trials) and human car-following time gaps
//! (median 1-2 s, 5th percentile at least 0.5 s, no contact). See
//! `riskfield_study::calibrate` for the method.

use super::trials::export_course;
use anyhow::{Context, Result};
use riskfield_cosim::population::{HUMAN_B, HUMAN_F};
use riskfield_study::calibrate::{calibrate, CalibrateOptions};
use std::path::PathBuf;

/// Options of `riskfield calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario whose course (with its tires) the checks drive.
    #[arg(long, default_value = "sumo-scenarios/night-course")]
    scenario: PathBuf,
    /// Drivers per candidate value.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u64).range(2..=100_000))]
    drivers: u64,
    /// Candidate medians of B.
    #[arg(long, value_delimiter = ',', default_value = "10,20,35,50,75,100,150,250", value_parser = weight)]
    b: Vec<f64>,
    /// Candidate medians of phi (F = phi max(D, 0.5)).
    #[arg(long, value_delimiter = ',', default_value = "0.6,2,5,8,10,12,15,20", value_parser = weight)]
    f: Vec<f64>,
    /// Seed.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Output folder (calibration.md, calibration.json, course.json).
    #[arg(long, default_value = "out/calibrate")]
    out: PathBuf,
}

/// A candidate median: finite, positive, at most 1e6 (`--b 1e308` once ended in
/// "weight 1 = NaN").
fn weight(s: &str) -> Result<f64, String> {
    let v = super::common::parse_positive(s)?;
    if v > 1e6 {
        return Err(format!(
            "{} is more than the 1e6 a weight may be",
            super::common::cap(s)
        ));
    }
    Ok(v)
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    for (name, v) in [("--b", &a.b), ("--f", &a.f)] {
        if v.is_empty() || v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            anyhow::bail!("{name}: give positive, finite candidate medians");
        }
    }
    let (_, course) = export_course(&a.scenario, &a.out)?;
    let opts = CalibrateOptions {
        b_medians: a.b.clone(),
        f_medians: a.f.clone(),
        drivers: a.drivers as usize,
        seed: a.seed,
        ..CalibrateOptions::default()
    };
    let c = calibrate(&course, &opts)?;
    let md = c.to_markdown();
    std::fs::write(a.out.join("calibration.md"), &md)
        .with_context(|| format!("{}: cannot write", a.out.display()))?;
    std::fs::write(
        a.out.join("calibration.json"),
        serde_json::to_string_pretty(&c)? + "\n",
    )
    .with_context(|| format!("{}: cannot write", a.out.display()))?;
    print!("{md}");
    let Some(f) = c.f_median else {
        anyhow::bail!(
            "no candidate F meets the time-gap targets; see {}",
            a.out.join("calibration.md").display()
        );
    };
    let same = c.b_median == HUMAN_B.0 && f == HUMAN_F.0;
    println!(
        "\nthe built-in human population uses B median {} and phi median {}: {}",
        HUMAN_B.0,
        HUMAN_F.0,
        if same {
            "the same as this calibration"
        } else {
            "this calibration differs"
        }
    );
    Ok(())
}
