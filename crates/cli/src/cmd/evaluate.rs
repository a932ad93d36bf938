//! `riskfield evaluate`: the paper's evaluation protocol on a folder of driving logs, with
//! the per-trial results, Table 2 (model and constant-speed / constant-turn-rate baseline),
//! the velocity errors, and the figures.

use super::common::{parse_seconds, ObstacleTermArg, RiskArg};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use riskfield_model::{read_log, Course, ObstacleTerm, RiskParams};
use riskfield_study::protocol::{self, Outcome, ProtocolOptions, TrialInput, TrialResult};
use riskfield_study::table::{trials_csv, Table2};
use riskfield_study::trials::{first_collision, Manifest};
use riskfield_study::{figures, write_file};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Options of `riskfield evaluate`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Course file (JSON).
    #[arg(long, required_unless_present_any = ["commonroad", "ngsim"], conflicts_with_all = ["commonroad", "ngsim"])]
    pub course: Option<PathBuf>,
    /// Folder of driving logs (CSV: `t,x,y,v,psi[,u1,u2]`); a trials.json there gives the
    /// collisions, otherwise they are computed from the logs.
    #[arg(long, required_unless_present_any = ["commonroad", "ngsim"], conflicts_with_all = ["commonroad", "ngsim"])]
    pub logs: Option<PathBuf>,
    /// A CommonRoad scenario (XML 2018b or 2020a) instead: fit on some of its recorded
    /// vehicles, predict the others from their first state among the rest replayed as
    /// recorded; writes errors.csv, summary.md, fits.json and a fan figure.
    #[arg(long, value_name = "FILE")]
    pub commonroad: Option<PathBuf>,
    /// NGSIM trajectories instead of a CommonRoad file (the same evaluation).
    #[command(flatten)]
    pub ngsim: super::real::NgsimArgs,
    /// With --commonroad: prediction horizons (s).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,4",
        value_name = "LIST"
    )]
    pub horizons: Vec<f64>,
    /// With --commonroad: which vehicles are fitted (`half`: alternate vehicles, the others
    /// predicted; `all-but-one`: each vehicle predicted by a fit on all the others).
    #[arg(long, value_enum, default_value_t = FitOnArg::Half)]
    pub fit_on: FitOnArg,
    /// With --commonroad: the risk model.
    #[arg(long, value_enum, default_value_t = RiskArg::Paper)]
    pub risk: RiskArg,
    /// With --commonroad: target speed (m/s) [default: the speed limit, else the vehicle's
    /// first speed].
    #[arg(long, value_name = "M/S")]
    pub target_speed: Option<f64>,
    /// With --commonroad or --ngsim: half window (s) of the state smoother; 0 = off.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub state_smooth: f64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the sampled trajectories.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Trajectories sampled per trial.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    pub samples: usize,
    /// Fitting and sampling step (s); logs are thinned to it.
    #[arg(long, default_value = "0.1", value_parser = parse_seconds)]
    pub fit_dt: f64,
    /// Smoothing window (rows) when controls are derived from the states.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    pub window: usize,
    /// Obstacle term of the fitted drivers.
    #[arg(long, value_enum, default_value_t = ObstacleTermArg::Paper)]
    pub obstacle_term: ObstacleTermArg,
    /// Also evaluate trials with a collision (Table 2 still leaves them out; a second table
    /// over all trials is written beside it).
    #[arg(long)]
    pub keep_collisions: bool,
    /// Figures for this many trials (fans and speeds).
    #[arg(long, default_value_t = 3)]
    pub figures: usize,
    /// Draw the fans with x and y on their own scales (the paper's figure), not equal ones.
    #[arg(long)]
    pub free_axes: bool,
}

/// How `evaluate --commonroad` splits the vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FitOnArg {
    /// Alternate vehicles fitted, the others predicted.
    Half,
    /// Each vehicle predicted by a fit on all the others.
    AllButOne,
}

/// What an evaluation produced.
pub struct Evaluation {
    /// Outcomes, in trial order (collided trials evaluated when asked).
    pub outcomes: Vec<Outcome>,
    /// The paper's table: trials without a collision.
    pub table: Table2,
    /// The same over all trials, when collided trials were evaluated.
    pub table_all: Option<Table2>,
    /// Figures written (relative to the output folder), with captions.
    pub figures: Vec<(String, String)>,
}

/// Reads the trials of a folder: the manifest's, or every `*.csv` in name order.
pub fn load_trials(course: &Course, dir: &Path) -> Result<Vec<TrialInput>> {
    let manifest = Manifest::read(dir)?;
    let mut out = Vec::new();
    match manifest {
        Some(m) => {
            for t in &m.trials {
                let rows = read_log(dir.join(&t.file))?;
                out.push(TrialInput {
                    id: t.id.clone(),
                    rows,
                    collision: t.collision,
                });
            }
        }
        None => {
            let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
                .with_context(|| format!("--logs {}: cannot read the folder", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("csv"))
                .collect();
            files.sort();
            for f in files {
                let rows = read_log(&f)?;
                let id = f
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let collision = first_collision(course, &rows, 0.0, 0.0).is_some();
                out.push(TrialInput {
                    id,
                    rows,
                    collision,
                });
            }
        }
    }
    if out.is_empty() {
        bail!("--logs {}: no driving logs (*.csv) found", dir.display());
    }
    Ok(out)
}

/// Runs the protocol and writes every output into `a.out`.
pub fn evaluate(a: &Args, course: &Arc<Course>) -> Result<Evaluation> {
    let Some(logs) = &a.logs else {
        bail!("--logs DIR is needed with --course")
    };
    let inputs = load_trials(course, logs)?;
    let term = match a.obstacle_term {
        ObstacleTermArg::Paper => ObstacleTerm::Paper,
        ObstacleTermArg::Footprint => ObstacleTerm::Footprint {
            length: 4.5,
            width: 1.8,
        },
    };
    let opts = ProtocolOptions {
        fit_dt: a.fit_dt,
        window: a.window,
        n_samples: a.samples,
        obstacle_term: term,
        seed: a.seed,
        keep_fans: true,
        keep_collisions: a.keep_collisions,
        ..ProtocolOptions::default()
    };
    let outcomes = protocol::evaluate_all(course, &inputs, &opts)?;
    let paper = protocol::without_collisions(&outcomes);
    let table = Table2::new(&paper, &opts.horizons, &opts.speed_horizons);
    let table_all = a
        .keep_collisions
        .then(|| Table2::new(&outcomes, &opts.horizons, &opts.speed_horizons));
    let out = &a.out;
    write_file(
        &out.join("trials.csv"),
        trials_csv(&outcomes, &opts.horizons, &opts.speed_horizons),
    )?;
    let mut md = format!(
        "Trials without a collision: {} evaluated, {} left out.\n\n{}",
        table.evaluated,
        table.skipped.len(),
        table.to_markdown()
    );
    if let Some(t) = &table_all {
        md += &format!(
            "\nAll {} evaluated trials, collisions kept:\n\n{}",
            t.evaluated,
            t.to_markdown()
        );
    }
    write_file(&out.join("table2.md"), &md)?;
    write_file(&out.join("table2.csv"), table.to_csv())?;
    if let Some(t) = &table_all {
        write_file(&out.join("table2-all.csv"), t.to_csv())?;
    }
    let results: Vec<&TrialResult> = outcomes
        .iter()
        .filter_map(|o| {
            if let Outcome::Evaluated(r) = o {
                Some(r.as_ref())
            } else {
                None
            }
        })
        .collect();
    let json = serde_json::json!({"table2": table, "table2_all": table_all, "trials": results,
        "skipped": outcomes.iter().filter_map(|o| if let Outcome::Skipped { id, reason } = o { Some(serde_json::json!({"id": id, "reason": reason})) } else { None }).collect::<Vec<_>>()});
    write_file(
        &out.join("results.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;

    // Figures: fans and speeds of the first trials (those without a collision first).
    let mut figs = Vec::new();
    let mut order: Vec<&TrialResult> = results.iter().copied().filter(|r| !r.collision).collect();
    order.extend(results.iter().copied().filter(|r| r.collision));
    for r in order.iter().take(a.figures) {
        let (fan, speed) = (format!("fig/fan-{}", r.id), format!("fig/speed-{}", r.id));
        figures::trial_figures(
            course,
            r,
            20.0,
            !a.free_axes,
            &out.join(&fan),
            &out.join(&speed),
        )?;
        figs.push((format!("{fan}.png"), format!("{}: {} sampled trajectories (blue), their median (black), the baseline (orange) and the held-out ground truth (red crosses), 20 s from the first held-out state{}", r.id, a.samples, if a.free_axes { "" } else { "; x and y on equal scales" })));
        figs.push((
            format!("{speed}.png"),
            format!(
                "{}: speed of the samples, their median, the baseline and the ground truth",
                r.id
            ),
        ));
    }
    if let Some(r) = order.first() {
        // The risk field as the fitted driver of the first trial sees it 30 m before the
        // third obstacle.
        let st = course.obstacle_stations();
        let mut idx: Vec<usize> = (0..st.len()).collect();
        idx.sort_by(|&i, &j| st[i].total_cmp(&st[j]));
        let k = idx[2.min(idx.len() - 1)];
        let ([x, y], psi) = course.point_at(st[k] - 30.0);
        let state = riskfield_model::State::new(x, y, course.target_speed(), psi);
        figures::risk_heat_map(
            course,
            RiskParams::from_array(r.params)?,
            r.preview,
            state,
            k,
            &out.join("fig/risk-field"),
        )?;
        figs.push(("fig/risk-field.png".into(), format!("risk field of {}'s fitted weights near obstacle {} for a car 30 m before it at the target speed, preview {} s", r.id, k + 1, r.preview)));
    }
    Ok(Evaluation {
        outcomes,
        table,
        table_all,
        figures: figs,
    })
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    if let Some(file) = &a.commonroad {
        return run_commonroad(&a, file);
    }
    if let Some(file) = &a.ngsim.ngsim {
        return run_commonroad(&a, file);
    }
    let Some(course) = &a.course else {
        bail!("--course FILE is needed with --logs")
    };
    let course = Arc::new(Course::load(course)?);
    let ev = evaluate(&a, &course)?;
    for o in &ev.outcomes {
        if let Outcome::Skipped { id, reason } = o {
            eprintln!("skipped {id}: {reason}");
        }
    }
    let collided = ev
        .table
        .skipped
        .iter()
        .filter(|(_, r)| r == protocol::COLLIDED)
        .count();
    println!("{}", ev.table.to_markdown());
    match &ev.table_all {
        Some(all) => {
            println!("All trials, collisions kept:\n\n{}", all.to_markdown());
            println!("{} trials evaluated ({collided} with a collision, left out of the first table); results in {}", all.evaluated, a.out.join("table2.md").display());
        }
        None => println!(
            "{} trials evaluated, {} skipped ({collided} with a collision); results in {}",
            ev.table.evaluated,
            ev.table.skipped.len(),
            a.out.join("table2.md").display()
        ),
    }
    Ok(())
}

/// `evaluate --commonroad`: see `super::real`.
fn run_commonroad(a: &Args, file: &Path) -> Result<()> {
    let kind = a.risk.kind();
    let mut setup = riskfield_study::real::Setup::new(kind);
    setup.target = super::real::target(a.target_speed)?;
    setup.window = a.window;
    setup.state_smooth = super::real::state_smooth(a.state_smooth)?;
    let opts = riskfield_study::real::EvalOptions {
        setup,
        preview: riskfield_fit::profile1d::Search::paper_previews(),
        time_gap: None,
        horizons: a.horizons.clone(),
        n_samples: a.samples,
        seed: a.seed,
        fit_on: match a.fit_on {
            FitOnArg::Half => riskfield_study::real::FitOn::Half,
            FitOnArg::AllButOne => riskfield_study::real::FitOn::AllButOne,
        },
    };
    let req = super::real::EvalRequest {
        file,
        out: &a.out,
        opts,
    };
    let (_, md) = match a.ngsim.read()? {
        Some(scn) => super::real::run_evaluate_of(&req, &scn)?,
        None => super::real::run_evaluate(&req)?,
    };
    println!("{md}");
    println!("results in {}", a.out.display());
    Ok(())
}
