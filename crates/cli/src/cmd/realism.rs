//! `riskfield realism`: closed-loop log replay of recorded CommonRoad scenes, every model against
//! the recording (WOSAC-style likelihoods, displacement, rates; `docs/src/realism.md`).
//!
//! Each scene is imported as a SUMO scenario (`scenario import`) into `OUT/scenes/<stem>/`;
//! each (scene, model) pair is one task, run by a worker process (`realism-worker`, launched
//! through `riskfield_cosim::batch::run_tasks`, `--jobs` at a time; libsumo is one simulation
//! per process) that writes its rollouts to `OUT/work/<stem>.<model>.rollouts.json`. The
//! scores are computed here from the rollouts (`riskfield_study::realism`).

use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser;
use clap::Parser;
use rayon::prelude::*;
use riskfield_bridge::LibsumoSim;
use riskfield_cosim::batch::{run_tasks, WorkerCommand};
use riskfield_cosim::replay::{replay_vtypes_xml, sumo_rollouts, Rollout};
use riskfield_cosim::TrafficSim;
use riskfield_model::RiskKind;
use riskfield_scenario::commonroad::{self, Scenario};
use riskfield_scenario::import::NetPlan;
use riskfield_study::realism::{self as rl, EpisodeData, FittedWeights, RealismModel, ScoreRow};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::common::write_file;

/// Options of `riskfield realism`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A CommonRoad scene to score (repeat the option for several).
    #[arg(long, value_name = "FILE", required_unless_present_any = ["ngsim", "score_on"])]
    pub commonroad: Vec<PathBuf>,
    /// An NGSIM file to score (the published CSV or the header-less .txt; repeatable), read as
    /// `evaluate --ngsim` reads it.
    #[arg(long, value_name = "FILE")]
    pub ngsim: Vec<PathBuf>,
    /// With --ngsim: the site's lane width (m) [default: 3.6576, 12 ft].
    #[arg(long, value_name = "M")]
    pub lane_width: Option<f64>,
    /// With --ngsim: the heading's smoothing window (frames).
    #[arg(long, default_value_t = 5, value_name = "FRAMES", value_parser = clap::value_parser!(u64).range(1..=1000).map(|n| n as usize))]
    pub heading_smooth: usize,
    /// With --fit-on: the road users the fit's samples see, `leader` or `all` (as
    /// `fit --fit-users`; the rollouts always see every vehicle).
    #[arg(long, default_value = "leader", value_name = "WHO", value_parser = ["leader", "all"], requires = "fit_on")]
    pub fit_users: String,
    /// With --fit-on: the speed term's horizon (s) or `off`, as `fit --speed-horizon`
    /// (the rollouts take it from the fit file).
    #[arg(long, value_name = "S|off", requires = "fit_on", value_parser = super::fit::check_horizon)]
    pub speed_horizon: Option<String>,
    /// riskfield-path's speed weight C in place of the fit's (the per-step likelihood of the
    /// recorded jams leaves C near 0; docs/src/realism.md chooses it by closed-loop realism
    /// on the training scenes).
    #[arg(long, value_name = "C", value_parser = parse_weight)]
    pub speed_weight: Option<f64>,
    /// Fit riskfield-path's weights on this scene first (CommonRoad `.xml`, else NGSIM;
    /// repeatable): `fit --fit-on FILE... --risk path`, written to OUT/fit.json, in place of
    /// --weights.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "weights",
        requires = "score_on"
    )]
    pub fit_on: Vec<PathBuf>,
    /// A scene held out of the --fit-on fit, to score (CommonRoad `.xml`, else NGSIM;
    /// repeatable; scored with the --commonroad and --ngsim scenes).
    #[arg(long, value_name = "FILE", requires = "fit_on")]
    pub score_on: Vec<PathBuf>,
    /// Models, comma-separated: riskfield-path, riskfield-paper, krauss, idm, sl2015,
    /// const-velocity.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "riskfield-path,riskfield-paper,krauss,idm,sl2015,const-velocity",
        value_name = "LIST"
    )]
    pub models: Vec<RealismModel>,
    /// Weights of riskfield-path: the fit.json of `fit --commonroad FILE --all --risk path`
    /// (its pooled fit).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Rollouts per vehicle and model.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub rollouts: u64,
    /// Horizon (s): each vehicle is driven from its first recorded state for this long, or to
    /// the end of its track.
    #[arg(long, default_value_t = 8.0, value_parser = super::common::parse_seconds, value_name = "S")]
    pub horizon: f64,
    /// Parallel worker processes (one scene and model each).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: u64,
    /// Seed of the rollouts (risk-field samplers and SUMO's --seed derive from it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// One worker's task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Task {
    /// The scene file (CommonRoad, or NGSIM with `ngsim`).
    pub scene: PathBuf,
    /// How to read an NGSIM scene: lane width (m) and heading smoothing (frames).
    #[serde(default)]
    pub ngsim: Option<(Option<f64>, usize)>,
    /// Its imported SUMO network.
    pub net: PathBuf,
    /// The model.
    pub model: RealismModel,
    /// Rollouts per vehicle.
    pub rollouts: usize,
    /// Horizon (s).
    pub horizon: f64,
    /// Seed of this task.
    pub seed: u64,
    /// riskfield-path's weights.
    pub weights: Option<FittedWeights>,
    /// Where the rollouts go.
    pub out: PathBuf,
}

/// Options of the hidden `realism-worker`.
#[derive(Debug, clap::Args)]
pub struct WorkerArgs {
    /// The output folder of the benchmark.
    pub out: PathBuf,
    /// The task file.
    pub task: PathBuf,
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}

/// The rollouts of one task, per vehicle in episode order.
pub fn rollouts_of(task: &Task, scn: &Scenario, eps: &[EpisodeData]) -> Result<Vec<Vec<Rollout>>> {
    Ok(match task.model {
        RealismModel::ConstVelocity => eps
            .iter()
            .map(|e| vec![rl::const_velocity(e); task.rollouts])
            .collect(),
        RealismModel::RiskfieldPath | RealismModel::RiskfieldPaper => {
            let kind = if task.model == RealismModel::RiskfieldPath {
                RiskKind::Path
            } else {
                RiskKind::Paper
            };
            eps.iter()
                .enumerate()
                .map(|(k, e)| {
                    rl::riskfield_rollouts(
                        scn,
                        e,
                        kind,
                        task.weights.as_ref(),
                        task.rollouts,
                        riskfield_study::mix_seed(task.seed, k as u64),
                    )
                    .map_err(anyhow::Error::from)
                })
                .collect::<Result<Vec<_>>>()?
        }
        RealismModel::Krauss | RealismModel::Idm | RealismModel::Sl2015 => {
            let plan = NetPlan::of(scn, super::scenario::DEFAULT_SPEED)?;
            let episodes: Vec<_> = eps.iter().map(|e| e.sumo_episode(&plan)).collect();
            let add = task.out.with_extension("add.xml");
            write_file(&add, replay_vtypes_xml())?;
            let mut args: Vec<String> = ["sumo", "-n"].map(String::from).to_vec();
            args.push(task.net.display().to_string());
            args.extend(["-a".to_string(), add.display().to_string()]);
            for (k, v) in [
                ("--step-length", format!("{}", scn.dt)),
                ("--begin", "0".into()),
                ("--seed", format!("{}", task.seed % 2_147_483_647)),
                ("--collision.action", "warn".into()),
                ("--collision.mingap-factor", "0".into()),
                ("--time-to-teleport", "-1".into()),
                ("--no-step-log", "true".into()),
                ("--no-warnings", "true".into()),
            ] {
                args.push(k.into());
                args.push(v);
            }
            if task.model == RealismModel::Sl2015 {
                args.extend(["--lateral-resolution".to_string(), "0.8".to_string()]);
            }
            let mut sim = LibsumoSim::new()?;
            sim.start(&args)?;
            let r = sumo_rollouts(
                &mut sim,
                &episodes,
                task.model.sumo_vtype().expect("a SUMO model"),
                task.rollouts,
            )?;
            sim.close()?;
            r
        }
    })
}

/// The hidden worker: one task in this process.
pub fn worker(w: WorkerArgs) -> Result<()> {
    let text = std::fs::read_to_string(&w.task)
        .with_context(|| format!("{}: cannot read the task", w.task.display()))?;
    let task: Task = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a realism task", w.task.display()))?;
    let scn = match task.ngsim {
        Some((w, h)) => super::real::read_ngsim(&task.scene, w, h)?,
        None => commonroad::read(&task.scene)?,
    };
    let eps = rl::episodes(&scn, task.horizon);
    let r = rollouts_of(&task, &scn, &eps)?;
    let ids: Vec<&str> = eps.iter().map(|e| e.id.as_str()).collect();
    let json = serde_json::to_vec(
        &serde_json::json!({"model": task.model.name(), "vehicles": ids, "rollouts": r}),
    )?;
    riskfield_cosim::batch::write_atomic(&task.out, &json)?;
    Ok(())
}

#[derive(Deserialize)]
struct Stored {
    vehicles: Vec<String>,
    rollouts: Vec<Vec<Rollout>>,
}

fn truth_of(ep: &EpisodeData) -> Vec<[f64; 2]> {
    ep.recorded.iter().map(|s| [s[0], s[1]]).collect()
}

/// The `realism` command line of `a` (the words after `riskfield`).
pub fn command_line(a: &Args) -> Vec<String> {
    let mut v = vec!["realism".to_string()];
    let mut files = |opt: &str, fs: &[PathBuf]| {
        for f in fs {
            v.push(format!("--{opt}"));
            v.push(f.display().to_string());
        }
    };
    files("commonroad", &a.commonroad);
    files("ngsim", &a.ngsim);
    files("fit-on", &a.fit_on);
    files("score-on", &a.score_on);
    if let Some(w) = &a.weights {
        v.extend(["--weights".into(), w.display().to_string()]);
    }
    if let Some(w) = a.lane_width {
        v.extend(["--lane-width".into(), w.to_string()]);
    }
    if !a.ngsim.is_empty() || a.heading_smooth != 5 {
        v.extend(["--heading-smooth".into(), a.heading_smooth.to_string()]);
    }
    if let Some(h) = &a.speed_horizon {
        v.extend(["--speed-horizon".into(), h.clone()]);
    }
    if let Some(c) = a.speed_weight {
        v.extend(["--speed-weight".into(), c.to_string()]);
    }
    let models: Vec<&str> = a.models.iter().map(|m| m.name()).collect();
    v.extend([
        "--models".into(),
        models.join(","),
        "--rollouts".into(),
        a.rollouts.to_string(),
        "--horizon".into(),
        a.horizon.to_string(),
        "--jobs".into(),
        a.jobs.to_string(),
        "--seed".into(),
        a.seed.to_string(),
        "--out".into(),
        a.out.display().to_string(),
    ]);
    v.into_iter()
        .map(|a| if a.contains(' ') { format!("'{a}'") } else { a })
        .collect()
}

/// What a benchmark wrote, for the study's realism section.
#[derive(Debug, Clone)]
pub struct Written {
    /// `report.md`'s text after its title line (command, settings, leaderboard).
    pub markdown: String,
    /// The figures, relative to the output folder.
    pub figures: Vec<String>,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    bench(a).map(|_| ())
}

/// Runs the benchmark of `a` (the command without its exit), returning what it wrote.
pub fn bench(a: Args) -> Result<Written> {
    let started = std::time::Instant::now();
    let out = &a.out;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    // Held out: fit first (`fit --fit-on ... --risk path`), then score the others.
    let mut fit_line = None;
    let fitted;
    let weights_file = if a.fit_on.is_empty() {
        a.weights.as_ref()
    } else {
        let scored: Vec<&PathBuf> = a
            .commonroad
            .iter()
            .chain(&a.ngsim)
            .chain(&a.score_on)
            .collect();
        for f in &a.fit_on {
            let same = |g: &PathBuf| match (std::fs::canonicalize(f), std::fs::canonicalize(g)) {
                (Ok(x), Ok(y)) => x == y,
                _ => f == g,
            };
            if scored.iter().any(|g| same(g)) {
                bail!("--fit-on {}: the scene is also scored; held-out scenes only (score it with --weights of another fit to see it in-sample)", f.display());
            }
        }
        // A scored file that cannot be opened is said before the fit's seconds are spent.
        for g in &scored {
            std::fs::File::open(g).with_context(|| format!("{}: cannot read", g.display()))?;
        }
        fitted = out.join("fit.json");
        let mut argv: Vec<String> = vec!["fit".into()];
        for f in &a.fit_on {
            argv.extend(["--fit-on".into(), f.display().to_string()]);
        }
        argv.extend(["--risk".into(), "path".into()]);
        if let Some(w) = a.lane_width {
            argv.extend(["--lane-width".into(), w.to_string()]);
        }
        if a.heading_smooth != 5 {
            argv.extend(["--heading-smooth".into(), a.heading_smooth.to_string()]);
        }
        if a.fit_users != "leader" {
            argv.extend(["--fit-users".into(), a.fit_users.clone()]);
        }
        if let Some(h) = &a.speed_horizon {
            argv.extend(["--speed-horizon".into(), h.clone()]);
        }
        argv.extend(["--out".into(), fitted.display().to_string()]);
        fit_line = Some(format!("riskfield {}", argv.join(" ")));
        eprintln!(
            "fitting riskfield-path: {}",
            fit_line.as_deref().unwrap_or("")
        );
        #[derive(clap::Parser)]
        struct FitCli {
            #[command(flatten)]
            fit: super::fit::Args,
        }
        let cli = FitCli::try_parse_from(&argv).map_err(|e| anyhow::anyhow!("{e}"))?;
        super::fit::run(cli.fit)?;
        Some(&fitted)
    };
    let weights = match weights_file {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("--weights {}: cannot read", p.display()))?;
            let mut w = FittedWeights::parse(&text, p)?;
            if let Some(c) = a.speed_weight {
                w.values[2] = c;
            }
            Some(w)
        }
        None if a.models.contains(&RealismModel::RiskfieldPath) => bail!("--weights fit.json is needed for riskfield-path (the pooled fit of `fit --commonroad FILE --all --risk path`)"),
        None => None,
    };
    let mut models = a.models.clone();
    models.dedup();
    let mut scenes = Vec::new();
    let mut stems: Vec<String> = Vec::new();
    let is_xml = |f: &PathBuf| f.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml"));
    let inputs: Vec<(PathBuf, bool)> = a
        .commonroad
        .iter()
        .map(|f| (f.clone(), false))
        .chain(a.ngsim.iter().map(|f| (f.clone(), true)))
        .chain(a.score_on.iter().map(|f| (f.clone(), !is_xml(f))))
        .collect();
    let ngsim_read = (a.lane_width, a.heading_smooth);
    for (f, ngsim) in &inputs {
        let s = stem(f);
        if stems.contains(&s) {
            bail!("{}: a scene named {s} is given twice", f.display());
        }
        let dir = out.join("scenes").join(&s);
        let scn = if *ngsim {
            super::real::read_ngsim(f, a.lane_width, a.heading_smooth)?
        } else {
            commonroad::read(f)?
        };
        let (scn, summary) =
            super::scenario::import_scene(scn, f, &dir, super::scenario::DEFAULT_SPEED)?;
        let eps = rl::episodes(&scn, a.horizon);
        if eps.is_empty() {
            eprintln!(
                "{}: no vehicle with a track of more than {} steps; left out",
                f.display(),
                rl::MIN_STEPS
            );
            continue;
        }
        stems.push(s);
        scenes.push((f.clone(), scn, summary, eps, *ngsim));
    }
    if scenes.is_empty() {
        bail!("no scene has a vehicle to test");
    }
    let work = out.join("work");
    std::fs::create_dir_all(&work).with_context(|| format!("{}: cannot create", work.display()))?;
    let mut tasks = Vec::new();
    let mut task_files = Vec::new();
    for (k, (f, _, summary, _, ngsim)) in scenes.iter().enumerate() {
        for (m, model) in models.iter().enumerate() {
            let name = format!("{}.{}", stems[k], model.name());
            let t = Task {
                scene: std::fs::canonicalize(f).unwrap_or_else(|_| f.clone()),
                ngsim: ngsim.then_some(ngsim_read),
                net: std::fs::canonicalize(&summary.files.net)
                    .unwrap_or_else(|_| summary.files.net.clone()),
                model: *model,
                rollouts: a.rollouts as usize,
                horizon: a.horizon,
                seed: riskfield_study::mix_seed(a.seed, (k * 16 + m) as u64),
                weights: weights.clone(),
                out: work.join(format!("{name}.rollouts.json")),
            };
            let p = work.join(format!("{name}.json"));
            let text = serde_json::to_string_pretty(&t)?;
            // A task already done with the same settings (its rollouts written) is not run
            // again: a rerun on the same folder only scores.
            let done = t.out.exists() && std::fs::read_to_string(&p).is_ok_and(|old| old == text);
            if !done {
                let _ = std::fs::remove_file(&t.out);
                write_file(&p, text)?;
                task_files.push(p);
            }
            tasks.push(t);
        }
    }
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let per = (cores / a.jobs as usize).max(1);
    let worker = WorkerCommand {
        exe: std::env::current_exe().context("cannot find this executable to launch workers")?,
        args: vec!["realism-worker".into()],
        env: vec![("RAYON_NUM_THREADS".into(), per.to_string())],
    };
    let total = task_files.len();
    let mut done = 0;
    let errors = run_tasks(out, &task_files, &worker, a.jobs as usize, |i, e| {
        done += 1;
        match e {
            None => eprintln!(
                "[{done}/{total}] {}",
                task_files[i]
                    .file_stem()
                    .map(|s| s.to_string_lossy())
                    .unwrap_or_default()
            ),
            Some(e) => eprintln!("[{done}/{total}] {}: {e}", task_files[i].display()),
        }
    })?;
    let failed: Vec<String> = errors
        .iter()
        .zip(&task_files)
        .filter_map(|(e, p)| e.as_ref().map(|e| format!("{}: {e}", p.display())))
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} of {total} tasks failed; first: {}",
            failed.len(),
            failed[0]
        );
    }
    let simulated = started.elapsed().as_secs_f64();
    // Scores.
    let mut rows: Vec<ScoreRow> = Vec::new();
    let mut figure_data: Vec<(RealismModel, Vec<Rollout>)> = Vec::new();
    // The figure shows the longest track of all scenes.
    let (fig_scene, fig_vehicle) = scenes
        .iter()
        .enumerate()
        .flat_map(|(k, s)| s.3.iter().enumerate().map(move |(i, e)| (k, i, e.steps())))
        .max_by_key(|&(k, i, n)| (n, usize::MAX - k, usize::MAX - i))
        .map(|(k, i, _)| (k, i))
        .expect("every scene has episodes");
    for (k, (_, scn, _, eps, _)) in scenes.iter().enumerate() {
        for ep in eps {
            for (metric, value) in rl::recorded_scores(scn, ep) {
                rows.push(ScoreRow {
                    model: "recorded".into(),
                    scenario: scn.benchmark_id.clone(),
                    vehicle: ep.id.clone(),
                    metric,
                    value,
                });
            }
        }
        for t in tasks.iter().filter(|t| {
            t.scene == std::fs::canonicalize(&scenes[k].0).unwrap_or_else(|_| scenes[k].0.clone())
        }) {
            let text = std::fs::read(&t.out)
                .with_context(|| format!("{}: the worker wrote no rollouts", t.out.display()))?;
            let st: Stored = serde_json::from_slice(&text)
                .with_context(|| format!("{}: not rollouts", t.out.display()))?;
            if st.vehicles.len() != eps.len()
                || st.vehicles.iter().zip(eps).any(|(a, b)| a != &b.id)
            {
                bail!(
                    "{}: the rollouts are of other vehicles than the scene's episodes",
                    t.out.display()
                );
            }
            let scored: Vec<Vec<(String, f64)>> = eps
                .par_iter()
                .zip(&st.rollouts)
                .map(|(ep, r)| rl::score(scn, ep, r))
                .collect();
            for (ep, s) in eps.iter().zip(scored) {
                for (metric, value) in s {
                    rows.push(ScoreRow {
                        model: t.model.name().into(),
                        scenario: scn.benchmark_id.clone(),
                        vehicle: ep.id.clone(),
                        metric,
                        value,
                    });
                }
            }
            if k == fig_scene {
                figure_data.push((t.model, st.rollouts[fig_vehicle].clone()));
            }
        }
    }
    let summary = rl::summarize(&rows, a.seed);
    write_file(&out.join("scores.csv"), rl::scores_csv(&rows))?;
    write_file(&out.join("summary.csv"), rl::summary_csv(&summary))?;
    // Figures: every model's rollouts of the longest track.
    let (_, scn0, _, eps0, _) = &scenes[fig_scene];
    let ep = &eps0[fig_vehicle];
    let lane_centre = ep
        .lanelets
        .first()
        .and_then(|l| scn0.lanelet(*l))
        .map(|l| l.center.clone())
        .unwrap_or_else(|| truth_of(ep));
    let xy = |r: &Rollout| r.states.iter().map(|s| [s[0], s[1]]).collect::<Vec<_>>();
    let truth = truth_of(ep);
    let mut figs = Vec::new();
    for (model, rs) in &figure_data {
        let plot = riskfield_plot::FanPlot {
            title: format!(
                "{} vehicle {}: {} rollouts of {} ({:.1} s), the recorded track (crosses)",
                scn0.benchmark_id,
                ep.id,
                rs.len(),
                model.name(),
                ep.steps() as f64 * ep.dt
            ),
            centerline: lane_centre.clone(),
            lane_edges: riskfield_study::real::lanelet_edges(scn0),
            obstacles: Vec::new(),
            obstacle_diameter: 0.3,
            samples: rs.iter().map(xy).collect(),
            median: Vec::new(),
            truth: truth.clone(),
            baseline: xy(&rl::const_velocity(ep)),
            equal_axes: true,
        };
        let path = out
            .join("fig")
            .join(format!("rollouts-{}.png", model.name()));
        std::fs::create_dir_all(path.parent().expect("has a parent"))?;
        riskfield_plot::fan_plot(&plot, &path, (1100, 800))
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        figs.push(format!("fig/rollouts-{}.png", model.name()));
    }
    let vehicles: usize = scenes.iter().map(|s| s.3.len()).sum();
    let cmdline = command_line(&a);
    let mut md = format!(
        "# Realism: closed-loop log replay\n\n`riskfield {}`\n\n{} scene(s) ({}), {vehicles} tested vehicles, {} model(s), {} rollouts each, horizon {} s (or the end of each track); seed {}. Simulation {simulated:.1} s with --jobs {}.\n\nIntervals: 95 % bootstrap over vehicles ({} replicates). Rates are per vehicle-km driven; `recorded` is the recording itself.\n\n",
        cmdline.join(" "),
        scenes.len(),
        scenes.iter().map(|s| s.1.benchmark_id.clone()).collect::<Vec<_>>().join(", "),
        models.len(),
        a.rollouts,
        a.horizon,
        a.seed,
        a.jobs,
        rl::BOOTSTRAP
    );
    if let Some(l) = &fit_line {
        md += &format!("riskfield-path's weights: `{l}` (the pooled fit of the --fit-on scenes, none of them scored here).\n\n");
    }
    md += &rl::leaderboard_markdown(&summary);
    md += "\nFigures of the longest track (rollouts in blue, the recorded track as red crosses, constant velocity in orange, the centre line of the lanelet it starts on):\n\n";
    for f in &figs {
        md += &format!("- `{f}`\n");
    }
    write_file(&out.join("report.md"), &md)?;
    println!("{}", rl::leaderboard_markdown(&summary));
    println!("{vehicles} vehicles x {} models x {} rollouts in {simulated:.1} s (--jobs {}); results in {}", models.len(), a.rollouts, a.jobs, out.display());
    Ok(Written {
        markdown: md
            .split_once('\n')
            .map(|(_, rest)| rest.trim_start().to_string())
            .unwrap_or_default(),
        figures: figs,
    })
}

/// `--speed-weight`: a finite number from 0 to 1e6.
fn parse_weight(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(c) if c.is_finite() && (0.0..=1e6).contains(&c) => Ok(c),
        _ => Err(format!("{s:?}: expected a weight from 0 to 1e6")),
    }
}
