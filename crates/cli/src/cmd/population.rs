//! `riskfield population`: sample N drivers and run them all headless in SUMO.
//!
//! `--distribution paper` reproduces the 5 / 50 / 95 % quantiles of the paper's Table 1 per
//! weight (independent weights; point masses at 0 where a quantile is 0; see
//! `riskfield_cosim::population`). `--distribution FILE` draws rows of fitted parameters
//! (CSV `A,B,C,D,E` or a fit JSON) with replacement. The drivers a folder runs are written to
//! `OUT/drivers.csv`; the batch resumes when rerun with the same `--out`.
//!
//! Past one machine (`riskfield_cosim::shard`):
//! - `population ... --shard K/N` runs only shard K of N of the plan (consecutive SUMO runs);
//! - `population plan ... --out DIR` writes the plan (`DIR/plan.json` and its course files)
//!   without running it, and `population run --plan DIR --shard K/N --out OUT` runs a shard
//!   of it, so that every worker reads one plan instead of deriving it again;
//! - `population merge OUT_1 ... OUT_N --out OUT` checks that the folders are the shards of
//!   one plan, each once and finished, and writes the summary an unsharded run writes.

use super::sumo::{
    drivers_from, execute, plan_in_worlds, prepare, report_summary, sample_population, BatchArgs,
    WORLD,
};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use riskfield_cosim::batch::{self, Driving, Job};
use riskfield_cosim::shard::{self, Shard, ShardManifest};
use riskfield_cosim::ObstacleChoice;
use std::path::{Path, PathBuf};

/// Options of `riskfield population`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Sub>,
    // Optional for the subcommands. (clap tells an optional flattened group by its own
    // arguments only, so `Spec`, which flattens `BatchArgs`, is spelled out here.)
    #[command(flatten)]
    batch: Option<BatchArgs>,
    /// Number of drivers.
    #[arg(long, required = true, value_parser = clap::value_parser!(u64).range(1..=10_000_000).map(|n| n as usize))]
    drivers: Option<usize>,
    /// `human` (path drivers A..F; the default under --risk path), `paper` (Table 1
    /// quantiles, A..E; the default under --risk paper) or a CSV / fit JSON of parameters.
    #[arg(long)]
    distribution: Option<String>,
    /// Run only shard K of N of the plan (K from 1): the K-th of N consecutive blocks of its
    /// SUMO runs. `population merge` puts the N shard folders together.
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Write the plan (drivers, SUMO runs, course files) into --out without running it.
    Plan(Box<Spec>),
    /// Run a plan written by `population plan`, or one shard of it.
    Run(PlanRunArgs),
    /// Merge the shard folders of one plan into the summary an unsharded run writes.
    Merge(MergeArgs),
}

/// What makes a population's plan.
#[derive(Debug, clap::Args)]
struct Spec {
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

#[derive(Debug, clap::Args)]
struct PlanRunArgs {
    /// The plan: a folder written by `population plan`, or its plan.json.
    #[arg(long, value_name = "DIR|FILE")]
    plan: PathBuf,
    /// Run only shard K of N of the plan (K from 1). Default: all of it.
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
    /// Parallel worker processes (one SUMO each).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    jobs: u64,
    /// Output folder of this shard; rerunning with the same folder resumes.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct MergeArgs {
    /// The shard folders, in any order.
    #[arg(required = true, value_name = "SHARD_DIR")]
    shards: Vec<PathBuf>,
    /// Where the merged summary.json and summary.csv go.
    #[arg(long)]
    out: PathBuf,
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
    match (a.command, a.batch, a.drivers) {
        (Some(Sub::Plan(s)), ..) => write_plan(*s),
        (Some(Sub::Run(r)), ..) => run_plan(r),
        (Some(Sub::Merge(m)), ..) => merge(m),
        (None, Some(batch), Some(drivers)) => run_population(
            Spec {
                batch,
                drivers,
                distribution: a.distribution,
            },
            a.shard.unwrap_or(Shard::WHOLE),
        ),
        _ => bail!("give --scenario, --drivers and --out, or one of plan, run, merge (see --help)"),
    }
}

/// Samples the drivers and plans the SUMO runs; the course files go into `--out`.
fn make_plan(s: &Spec) -> Result<(PathBuf, Vec<Job>)> {
    let p = prepare(&s.batch)?;
    let dist = s
        .distribution
        .as_deref()
        .unwrap_or(default_distribution(s.batch.risk));
    let rows = sample_population(dist, s.drivers, s.batch.seed)?;
    super::sumo::check_weight_count(
        &rows,
        s.batch.risk,
        s.distribution.as_deref().map(Path::new),
    )?;
    let mut drivers = drivers_from(&rows, s.batch.seed);
    super::sumo::with_speed_factors(&mut drivers, dist, s.batch.seed);
    let term = match s.batch.obstacle_term {
        super::common::ObstacleTermArg::Paper => ObstacleChoice::Paper,
        super::common::ObstacleTermArg::Footprint => ObstacleChoice::Footprint,
    };
    let mut b = s.batch.clone();
    b.egos_per_run = Some(b.egos_per_run.unwrap_or(WORLD as u64).max(1));
    Ok((
        p.out.clone(),
        plan_in_worlds(&b, &p, Driving::Riskfield, term, &drivers),
    ))
}

/// `OUT/drivers.csv`: the drivers of these jobs (id, weights, seed).
fn write_drivers_csv(out: &Path, jobs: &[Job]) -> Result<()> {
    let names = jobs
        .first()
        .map_or(&[][..], |j| j.ego.model.risk.weight_names());
    let mut csv = format!("id,{},seed\n", names.join(","));
    for d in jobs.iter().flat_map(|j| &j.drivers) {
        let w: Vec<String> = d.params.iter().map(|x| format!("{x:?}")).collect();
        csv += &format!("{},{},{}\n", d.id, w.join(","), d.seed);
    }
    let path = out.join("drivers.csv");
    std::fs::write(&path, csv).with_context(|| format!("{}: cannot write", path.display()))
}

/// Runs `shard` of `plan` (course files in `base`) in `out` and writes its manifest.
fn run_shard(out: &Path, full: &[Job], base: &Path, shard: Shard, jobs: u64) -> Result<()> {
    let mine = shard.select(full)?;
    let manifest = ShardManifest::new(shard, full, base)?;
    // A folder holds one shard of one plan: refuse before anything is written.
    if out.join(shard::SHARD_FILE).exists() {
        let old = ShardManifest::read(out)?;
        if old != manifest {
            bail!(
                "{} holds shard {} of plan {}, not shard {shard} of plan {}; use another --out folder",
                out.display(),
                old.shard,
                old.plan,
                manifest.plan
            );
        }
    }
    write_drivers_csv(out, mine)?;
    let label = if shard == Shard::WHOLE {
        "population".to_string()
    } else {
        format!("population shard {shard}")
    };
    manifest.write(out)?;
    execute(out, mine, jobs, &label)?;
    Ok(())
}

fn run_population(s: Spec, shard: Shard) -> Result<()> {
    // A shard the plan cannot have is refused before anything is written into --out (the
    // runs follow from the counts alone).
    let per_run = s.batch.egos_per_run.unwrap_or(WORLD as u64).max(1) as usize;
    let runs = s.drivers.div_ceil(per_run);
    if runs < shard.count {
        bail!("--shard {shard}: the plan has {runs} SUMO run(s), fewer than {} shards; use at most {runs} shards (or fewer --egos-per-run)", shard.count);
    }
    let (out, jobs) = make_plan(&s)?;
    run_shard(&out, &jobs, &out, shard, s.batch.jobs)
}

fn write_plan(s: Spec) -> Result<()> {
    let (out, jobs) = make_plan(&s)?;
    let path = out.join("plan.json");
    let bytes = serde_json::to_vec_pretty(&batch::relative_plan(&out, &jobs))
        .context("serialising the plan")?;
    batch::write_atomic(&path, &bytes)?;
    write_drivers_csv(&out, &jobs)?;
    let drivers: usize = jobs.iter().map(|j| j.drivers.len()).sum();
    // What every shard's shard.json will name (for launchers: which shard folders are done).
    let fingerprint = shard::plan_fingerprint(&jobs, &out)?;
    batch::write_atomic(
        &out.join("plan.fingerprint"),
        format!("{fingerprint}\n").as_bytes(),
    )?;
    println!(
        "population plan: {drivers} drivers in {} SUMO runs (fingerprint {fingerprint}) in {}; run shard K of N with: riskfield population run --plan {} --shard K/N --out DIR",
        jobs.len(),
        path.display(),
        out.display()
    );
    Ok(())
}

fn run_plan(r: PlanRunArgs) -> Result<()> {
    let file = if r.plan.is_dir() {
        r.plan.join("plan.json")
    } else {
        r.plan.clone()
    };
    let file = std::fs::canonicalize(&file)
        .with_context(|| format!("--plan {}: not found", file.display()))?;
    let base = file
        .parent()
        .context("the plan file has no folder")?
        .to_path_buf();
    let full = shard::read_plan(&file)?;
    if full.is_empty() {
        bail!("{}: the plan holds no SUMO run", file.display());
    }
    std::fs::create_dir_all(&r.out)
        .with_context(|| format!("{}: cannot create", r.out.display()))?;
    let out = std::fs::canonicalize(&r.out).with_context(|| r.out.display().to_string())?;
    // The shard folder gets its own copies of the plan's course files, under the same names,
    // so that it is whole by itself (it can be moved, merged, resumed).
    let local = |p: &PathBuf| {
        p.strip_prefix(&base)
            .map(|rel| out.join(rel))
            .unwrap_or_else(|_| p.clone())
    };
    let mut copied = Vec::new();
    for p in full
        .iter()
        .flat_map(|j| std::iter::once(&j.course).chain(&j.lanes).chain(&j.road))
    {
        let to = local(p);
        if to != *p && !copied.contains(&to) {
            let bytes = std::fs::read(p)
                .with_context(|| format!("{}: cannot read the plan's course file", p.display()))?;
            if std::fs::read(&to).ok().as_deref() != Some(&bytes[..]) {
                batch::write_atomic(&to, &bytes)?;
            }
            copied.push(to);
        }
    }
    let full: Vec<Job> = full
        .iter()
        .map(|j| Job {
            course: local(&j.course),
            lanes: j.lanes.iter().map(local).collect(),
            road: j.road.as_ref().map(local),
            ..j.clone()
        })
        .collect();
    run_shard(&out, &full, &out, r.shard.unwrap_or(Shard::WHOLE), r.jobs)
}

fn merge(m: MergeArgs) -> Result<()> {
    let merged = shard::merge(&m.shards)?;
    std::fs::create_dir_all(&m.out)
        .with_context(|| format!("{}: cannot create", m.out.display()))?;
    let summary = batch::write_summary(&m.out, &merged.results)?;
    report_summary(
        &format!("population merge ({} shards)", merged.manifest.shard.count),
        &m.out,
        &summary,
    );
    super::common::note_failed_drivers(summary.aggregate.errors);
    Ok(())
}
