//! `riskfield scenario import --commonroad FILE --out DIR`: a recorded CommonRoad scene as a
//! SUMO scenario folder (network by netconvert from plain XML written by
//! `riskfield_scenario::import`, routes of the recorded vehicles, a replay file, a sumocfg).

use anyhow::{bail, Context, Result};
use riskfield_scenario::commonroad::{self, Scenario};
use riskfield_scenario::import::{write_scenario, ImportSummary};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Options of `riskfield scenario`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// A recorded CommonRoad scene as a SUMO scenario folder: one SUMO lane per lanelet
    /// (netconvert), the recorded vehicles as routes, their states as a replay file.
    Import(ImportArgs),
}

/// Options of `scenario import`.
#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// The CommonRoad scenario (XML 2018b or 2020a).
    #[arg(long, value_name = "FILE")]
    pub commonroad: PathBuf,
    /// Output folder (created); files are named after the scenario file.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Speed (m/s) of lanes whose lanelets give no speed limit (default: 65 mph, US-101's
    /// posted limit).
    #[arg(long, default_value_t = DEFAULT_SPEED, value_name = "M/S")]
    pub speed_limit: f64,
}

/// 65 mph in m/s.
pub const DEFAULT_SPEED: f64 = 29.0576;

/// Imports `file` into `out`: writes the files and runs netconvert. Returns the scenario and
/// what was written.
pub fn import(file: &Path, out: &Path, speed: f64) -> Result<(Scenario, ImportSummary)> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed-limit {speed}: must be a positive number of m/s");
    }
    import_scene(commonroad::read(file)?, file, out, speed)
}

/// Imports the scene `scn` read from `file` (CommonRoad or NGSIM) into `out`, as [`import`].
pub fn import_scene(
    scn: Scenario,
    file: &Path,
    out: &Path,
    speed: f64,
) -> Result<(Scenario, ImportSummary)> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed-limit {speed}: must be a positive number of m/s");
    }
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let summary = write_scenario(&scn, out, &stem, speed)?;
    let cfg = &summary.files.netconvert_config;
    let res = Command::new("netconvert")
        .arg("-c")
        .arg(cfg.file_name().expect("a file"))
        .current_dir(out)
        .env("SUMO_HOME", std::env::var_os("SUMO_HOME").unwrap_or_else(|| "/usr/share/sumo".into()))
        .output()
        .with_context(|| "netconvert (SUMO) is not installed: apt-get install -y --no-install-recommends sumo sumo-tools".to_string())?;
    if !res.status.success() {
        let err = String::from_utf8_lossy(&res.stderr);
        bail!(
            "{}: netconvert failed on {}: {}",
            file.display(),
            cfg.display(),
            err.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("no message")
        );
    }
    Ok((scn, summary))
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    match a.command {
        Sub::Import(i) => {
            let (scn, s) = import(&i.commonroad, &i.out, i.speed_limit)?;
            let lanes: usize = s.plan.edges.iter().map(|e| e.lanelets.len()).sum();
            for (id, why) in &s.skipped {
                eprintln!("vehicle {id}: left out: {why}");
            }
            println!(
                "{} ({}): {} lanelets as {} edges ({lanes} lanes), {} connections; {} recorded vehicles; SUMO scenario in {} (sumo -c {})",
                scn.benchmark_id,
                i.commonroad.display(),
                scn.lanelets.len(),
                s.plan.edges.len(),
                s.plan.connections.len(),
                s.vehicles,
                i.out.display(),
                s.files.sumocfg.display()
            );
            Ok(())
        }
    }
}
