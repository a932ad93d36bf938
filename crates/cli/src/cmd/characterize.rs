//! `riskfield characterize`: trajectories around the first obstacle at the median weights
//! and at the 5th / 95th percentile of each of A, B, D, E, with the numbers that test the
//! paper's claims, and the figures.

use super::common::parse_seconds;
use anyhow::Result;
use clap::builder::TypedValueParser as _;
use riskfield_model::Course;
use riskfield_study::characterize::{sweep, Characterization, Quantiles, SweepOptions};
use riskfield_study::{figures, write_file};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Options of `riskfield characterize`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Course file (JSON).
    #[arg(long)]
    pub course: PathBuf,
    /// Params table: CSV `quantile,A,B,C,D,E` with rows 0.05, 0.5, 0.95 (as written by
    /// `riskfield params-table` and `riskfield study`), or `paper` for the paper's Table 1.
    #[arg(long)]
    pub params_table: String,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Trajectories per condition.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(2..=100_000).map(|n| n as usize))]
    pub n: usize,
    /// Length of each trajectory (s).
    #[arg(long, default_value = "6", value_parser = parse_seconds)]
    pub duration: f64,
    /// Start this far before the first obstacle (m; negative: after it).
    #[arg(long, default_value_t = 80.0, allow_negative_numbers = true, value_parser = super::common::parse_finite)]
    pub lead: f64,
    /// Preview time (s).
    #[arg(long, default_value = "1.2", value_parser = parse_seconds)]
    pub preview: f64,
    /// Width d_o of the obstacle risk kernel exp(-do^2 / d_o^2) (m); default: the course's
    /// obstacle_diameter (the paper: 0.3). Clearances are still measured to a 0.3 m tire.
    #[arg(long)]
    pub kernel_width: Option<f64>,
    /// Decision step of the sampled drivers (s).
    #[arg(long, default_value = "0.1", value_parser = parse_seconds)]
    pub dt: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Reads the quantiles named by `--params-table`.
pub fn quantiles(spec: &str) -> Result<Quantiles> {
    Ok(if spec == "paper" {
        Quantiles::paper()
    } else {
        Quantiles::read(Path::new(spec))?
    })
}

/// Runs the sweep and writes `characterize.md`, `characterize.json`, `turn-profile.csv` and
/// the figures; returns the result and the figures (relative paths, captions).
pub fn characterize(
    a: &Args,
    course: &Arc<Course>,
) -> Result<(Characterization, Vec<(String, String)>)> {
    let q = quantiles(&a.params_table)?;
    let opts = SweepOptions {
        n: a.n,
        dt: a.dt,
        duration: a.duration,
        lead: a.lead,
        preview: a.preview,
        seed: a.seed,
        ..SweepOptions::default()
    };
    let course = match a.kernel_width {
        Some(w) => {
            let mut f = course.to_file();
            f.obstacle_diameter = w;
            Arc::new(Course::new(f)?)
        }
        None => course.clone(),
    };
    let course = &course;
    let ch = sweep(course, &q, &opts)?;
    write_file(&a.out.join("characterize.md"), ch.to_markdown())?;
    write_file(
        &a.out.join("characterize.json"),
        serde_json::to_string_pretty(&ch)? + "\n",
    )?;
    write_file(
        &a.out.join("turn-profile.csv"),
        ch.turn_profile_csv(opts.dt),
    )?;
    figures::characterization_figures(course, &ch, opts.dt, &a.out.join("fig"))?;
    let n = a.n;
    let figs = vec![
        ("fig/characterize-A.png".to_string(), format!("A: lateral offset along the course around obstacle {}, {n} trajectories each at A's 5th percentile, median and 95th percentile", ch.obstacle + 1)),
        ("fig/characterize-B.png".to_string(), "B: the same for B (obstacle at 0 m)".to_string()),
        ("fig/characterize-D.png".to_string(), "D: drawn accelerations at D's 5th percentile, median and 95th percentile".to_string()),
        ("fig/characterize-E.png".to_string(), "E: mean |turn rate| per time step at E's 5th percentile, median and 95th percentile".to_string()),
    ];
    Ok((ch, figs))
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let course = Arc::new(Course::load(&a.course)?);
    let (ch, _) = characterize(&a, &course)?;
    println!("{}", ch.to_markdown());
    println!("written to {}", a.out.join("characterize.md").display());
    Ok(())
}
