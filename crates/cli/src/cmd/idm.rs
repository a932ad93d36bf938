//! `riskfield idm`: SUMO's IDM as a second data source for `path` drivers.
//!
//! Per condition (an IDM time headway `tau` and a seed):
//! 1. **Data**: one SUMO-driven IDM car (`carFollowModel="IDM"`, SUMO's defaults but `tau`, no
//!    lane changes) departs `--depart` s after the scenario's slow `leader`, in its lane, and is
//!    recorded in the FCD with every other vehicle (`idm-<cond>/runs/run-00000/fcd.xml`). Its
//!    time gaps are measured by the co-simulation's metrics, exactly as an ego's.
//! 2. **Fit**: `riskfield fit --fcd ... --vehicle rf_idm.0 --risk path --time-gap-search` on
//!    that FCD (every other vehicle a road user), written to `fit-<cond>.json`.
//! 3. **Drive**: the fitted driver (its weights, preview and time gap; no lane changes, as
//!    the IDM car) drives `--replicates` times behind the same leader, in the same scenario with the same SUMO seed, one ego per
//!    run, sampler seeds derived from the seed.
//!
//! Writes `idm.md` (the table) and `idm.json` (every figure of it) to `--out`.

use super::sumo::{execute, plan, prepare};
use super::{fit, trials};
use anyhow::{bail, Context, Result};
use riskfield_cosim::batch::{DriverResult, Driving};
use riskfield_cosim::setup::mix_seed;
use riskfield_cosim::{BuiltinModel, DriverSpec, ObstacleChoice};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Cap on a weight the fit finds running to infinity, when the fitted driver is driven (as
/// the study caps unidentified weights for sampling).
pub const UNBOUNDED_CAP: f64 = 1000.0;

/// Options of `riskfield idm`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Traffic scenario with a slow vehicle `leader` on the ego route (e.g.
    /// sumo-scenarios/night-course-traffic).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Id of the scenario's vehicle the IDM car and the fitted drivers follow.
    #[arg(long, default_value = "leader")]
    pub leader: String,
    /// IDM desired time headways tau (s), one condition each (SUMO's default is 1).
    #[arg(long, value_delimiter = ',', default_value = "1.0,1.5", value_parser = super::common::parse_seconds)]
    pub idm_tau: Vec<f64>,
    /// Seeds, one condition each per tau: SUMO's randomness (the background traffic) and the
    /// fitted drivers' samplers derive from it.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub seeds: Vec<u64>,
    /// Runs of each fitted driver (sampler seeds) behind the leader.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub replicates: u64,
    /// Departure of the IDM car and of the fitted drivers after the leader (s).
    #[arg(long, default_value_t = 12.0, value_parser = super::common::parse_time)]
    pub depart: f64,
    /// Time each car spends on the course (s; also the length of the fitted data).
    #[arg(long, default_value_t = 150.0, value_parser = super::common::parse_seconds)]
    pub max_time: f64,
    /// Range of the fit's time-gap search (s).
    #[arg(long, default_value = "0.3:8")]
    pub time_gap_search: String,
    /// Tolerance of the fit's preview and time-gap searches (s).
    #[arg(long, default_value_t = 0.05)]
    pub search_tol: f64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Time gaps and contacts of one car, as the co-simulation's metrics give them.
#[derive(Debug, Clone, Serialize)]
pub struct Gaps {
    /// SUMO vehicle id.
    pub id: String,
    /// Median time gap to the vehicle ahead in the lane (s).
    pub median: Option<f64>,
    /// 5th percentile (s).
    pub p05: Option<f64>,
    /// Steps with a vehicle ahead within 150 m.
    pub following_steps: u64,
    /// Contacts with SUMO's vehicles (any kind).
    pub vehicle_collisions: u32,
    /// Of which rear-end.
    pub rear_end: u32,
    /// Mean speed (m/s): distance over driven time.
    pub mean_speed: f64,
}

/// What the fit found.
#[derive(Debug, Clone, Serialize)]
pub struct FitSummary {
    /// The fit's JSON file.
    pub file: PathBuf,
    /// Samples fitted.
    pub samples: u64,
    /// Solver status (`converged`, `stalled`, `max_iterations`).
    pub status: String,
    /// KKT residual.
    pub kkt_residual: Option<f64>,
    /// Preview time chosen (s).
    pub preview: f64,
    /// Time gap tau chosen (s).
    pub time_gap: f64,
    /// Weights A..F as fitted (`None`: not identified).
    pub weights: Vec<Option<f64>>,
    /// Weights A..F as driven (unidentified: the value the fit used, infinite ones capped at
    /// [`UNBOUNDED_CAP`]).
    pub driven: Vec<f64>,
    /// Why each weight is not identified (the fit's reason, e.g. `constant`,
    /// `unbounded_above`), `None` for identified weights.
    pub unidentified: Vec<Option<String>>,
}

/// One condition's result.
#[derive(Debug, Clone, Serialize)]
pub struct Condition {
    /// IDM's tau (s).
    pub idm_tau: f64,
    /// Seed.
    pub seed: u64,
    /// The IDM car.
    pub idm: Gaps,
    /// The fit.
    pub fit: FitSummary,
    /// The fitted driver's runs.
    pub fitted: Vec<Gaps>,
}

impl Condition {
    /// Median over the fitted driver's runs of each run's median gap.
    pub fn fitted_median(&self) -> Option<f64> {
        median(self.fitted.iter().filter_map(|g| g.median).collect())
    }

    /// Smallest 5th percentile over the fitted driver's runs.
    pub fn fitted_p05_min(&self) -> Option<f64> {
        self.fitted
            .iter()
            .filter_map(|g| g.p05)
            .min_by(f64::total_cmp)
    }

    /// Vehicle contacts of the fitted driver's runs.
    pub fn fitted_collisions(&self) -> u32 {
        self.fitted.iter().map(|g| g.vehicle_collisions).sum()
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    riskfield_fit::report::quantile(&v, 0.5)
}

fn gaps(r: &DriverResult) -> Result<Gaps> {
    let Some(m) = &r.metrics else {
        bail!(
            "{}: SUMO run {} failed: {}",
            r.id,
            r.run,
            r.error.as_deref().unwrap_or("no metrics")
        )
    };
    Ok(Gaps {
        id: r.id.clone(),
        median: m.median_time_gap,
        p05: m.p05_time_gap,
        following_steps: m.following_steps,
        vehicle_collisions: m.collisions.vehicle.total(),
        rear_end: m.collisions.vehicle.rear_end,
        mean_speed: if m.driven_time > 0.0 {
            m.distance / m.driven_time
        } else {
            0.0
        },
    })
}

/// Reads the weights of a `path` fit JSON: as fitted, and as driven.
fn read_fit(path: &Path) -> Result<FitSummary> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let names = ["A", "B", "C", "D", "E", "F"];
    let unid = |n: &str| {
        v["unidentified"]
            .as_array()
            .and_then(|a| a.iter().find(|u| u["weight"] == n))
            .cloned()
    };
    let mut weights = Vec::new();
    let mut driven = Vec::new();
    let mut unidentified = Vec::new();
    for n in names {
        unidentified.push(unid(n).and_then(|u| u["reason"].as_str().map(str::to_owned)));
        let w = v[n].as_f64();
        weights.push(w);
        driven.push(match (w, unid(n)) {
            (Some(x), _) => x,
            (None, Some(u)) => u["value_used"].as_f64().unwrap_or(UNBOUNDED_CAP),
            (None, None) => bail!("{}: no value for weight {n}", path.display()),
        });
    }
    Ok(FitSummary {
        file: path.to_owned(),
        samples: v["samples"].as_u64().unwrap_or(0),
        status: v["solver_status"].as_str().unwrap_or("?").to_string(),
        kkt_residual: v["kkt_residual"].as_f64(),
        preview: v["preview"]
            .as_f64()
            .context("fit JSON without a preview")?,
        time_gap: v["time_gap"]
            .as_f64()
            .context("fit JSON without a time gap (not a path fit?)")?,
        weights,
        driven,
        unidentified,
    })
}

fn run_fit(argv: &[String]) -> Result<()> {
    #[derive(clap::Parser)]
    struct Wrap {
        #[command(flatten)]
        a: fit::Args,
    }
    use clap::Parser;
    let w = Wrap::try_parse_from(
        std::iter::once("riskfield fit".to_string()).chain(argv.iter().cloned()),
    )
    .map_err(|e| anyhow::anyhow!("internal fit options: {e}"))?;
    fit::run(w.a)
}

fn tag(tau: f64, seed: u64) -> String {
    format!("tau{tau}-seed{seed}")
}

/// Runs every condition; returns the results in (tau, seed) order.
pub fn conditions(a: &Args) -> Result<Vec<Condition>> {
    if a.idm_tau.is_empty() || a.seeds.is_empty() {
        bail!("--idm-tau and --seeds need at least one value each");
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let scenario = a.scenario.display().to_string();
    let mut out = Vec::new();
    for &tau in &a.idm_tau {
        for &seed in &a.seeds {
            let name = tag(tau, seed);
            // 1. The IDM car, recorded with every vehicle around it.
            let dir = a.out.join(format!("idm-{name}"));
            // The IDM car and the fitted drivers aim at the course's target speed (the fit's
            // speed term aims at it), not at the lane's limit as SUMO's drivers would.
            let target = riskfield_scenario::export::DEFAULT_TARGET_SPEED.to_string();
            let b = trials::batch_args(&[
                ("--scenario", scenario.clone()),
                ("--seed", seed.to_string()),
                ("--depart", a.depart.to_string()),
                ("--max-time", a.max_time.to_string()),
                ("--target-speed", target.clone()),
                ("--out", dir.display().to_string()),
            ])?;
            let b = super::sumo::BatchArgs {
                fcd: true,
                fcd_all: true,
                ..b
            };
            let p = prepare(&b)?;
            let idm_driver = [DriverSpec {
                id: format!("idm-{name}"),
                params: Vec::new(),
                seed,
                speed_factor: None,
            }];
            let jobs = plan(
                &b,
                &p,
                Driving::Builtin {
                    model: BuiltinModel::Idm,
                    tau: Some(tau),
                    keep_lane: true,
                },
                ObstacleChoice::Paper,
                &idm_driver,
            );
            let sumo_seed = jobs[0].sumo.seed;
            // The data run's SUMO settings are the fitted run's (said when that one starts): a
            // scenario refused after it stays one line.
            let _ = super::common::take_setup_note();
            let results = execute(&p.out, &jobs, 1, &format!("idm {name}"))?;
            let idm = gaps(&results[0])?;
            let fcd = p.out.join("runs").join(&jobs[0].run).join("fcd.xml");
            let moved = riskfield_fit::fcd::read_fcd(&fcd, &a.leader)
                .map(|t| t.records.iter().any(|r| r.speed > 0.0))
                .unwrap_or(false);
            if !moved || idm.following_steps == 0 {
                bail!(
                    "{}: no moving vehicle '{}' ahead of the IDM car; the scenario needs a slower vehicle on the ego route in the first lane (as night-course-traffic's `leader`), named by --leader",
                    a.scenario.display(),
                    a.leader
                );
            }
            // 2. The fit.
            let fit_file = std::fs::canonicalize(&a.out)?.join(format!("fit-{name}.json"));
            let (l, w) = p.size;
            run_fit(&[
                format!("--fcd={}", fcd.display()),
                format!("--vehicle={}.0", BuiltinModel::Idm.vtype_id()),
                format!("--scenario={scenario}"),
                format!("--course={}", p.course.display()),
                format!("--vehicle-length={l}"),
                "--footprint".into(),
                l.to_string(),
                w.to_string(),
                "--risk=path".into(),
                format!("--time-gap-search={}", a.time_gap_search),
                format!("--search-tol={}", a.search_tol),
                "--no-intervals".into(),
                format!("--out={}", fit_file.display()),
            ])?;
            let fit = read_fit(&fit_file)?;
            // 3. The fitted driver behind the same leader, same SUMO seed.
            let dir = a.out.join(format!("fitted-{name}"));
            let b = trials::batch_args(&[
                ("--scenario", scenario.clone()),
                ("--seed", seed.to_string()),
                ("--depart", a.depart.to_string()),
                ("--max-time", a.max_time.to_string()),
                ("--risk", "path".into()),
                ("--preview", fit.preview.to_string()),
                ("--time-gap", fit.time_gap.to_string()),
                // Car following against car following: the IDM car kept its lane.
                ("--lane-choice", "off".into()),
                ("--target-speed", target.clone()),
                ("--out", dir.display().to_string()),
            ])?;
            let p = prepare(&b)?;
            let drivers: Vec<DriverSpec> = (0..a.replicates)
                .map(|k| DriverSpec {
                    id: format!("fitted-{name}-{k}"),
                    params: fit.driven.clone(),
                    seed: mix_seed(seed, k),
                    speed_factor: None,
                })
                .collect();
            let mut jobs = plan(&b, &p, Driving::Riskfield, ObstacleChoice::Paper, &drivers);
            for j in &mut jobs {
                j.sumo.seed = sumo_seed;
            }
            let results = execute(&p.out, &jobs, 1, &format!("fitted {name}"))?;
            let fitted = results.iter().map(gaps).collect::<Result<Vec<_>>>()?;
            out.push(Condition {
                idm_tau: tau,
                seed,
                idm,
                fit,
                fitted,
            });
        }
    }
    Ok(out)
}

fn f2(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.2}"))
}

fn weight(v: Option<f64>, driven: f64, why: Option<&str>) -> String {
    match (v, why) {
        (Some(x), _) => format!("{x:.3}"),
        (None, Some("constant")) => "- (const.)".into(),
        (None, _) if driven >= UNBOUNDED_CAP => "inf".into(),
        (None, _) => format!("{driven:.1}*"),
    }
}

/// The markdown table of the conditions.
pub fn to_markdown(cs: &[Condition]) -> String {
    let mut s = String::from(
        "| IDM tau (s) | seed | IDM median / 5th pct gap (s) | IDM contacts | fit: samples, status | preview, tau (s) | A | B | C | D | E | F | fitted median / min 5th pct gap (s) | fitted / IDM median | fitted contacts (rear-end) |\n|--:|--:|--:|--:|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n",
    );
    for c in cs {
        let w: Vec<String> = (0..6)
            .map(|k| {
                weight(
                    c.fit.weights[k],
                    c.fit.driven[k],
                    c.fit.unidentified[k].as_deref(),
                )
            })
            .collect();
        let ratio = match (c.fitted_median(), c.idm.median) {
            (Some(f), Some(i)) if i > 0.0 => format!("{:.2}", f / i),
            _ => "-".into(),
        };
        s.push_str(&format!(
            "| {} | {} | {} / {} | {} | {}, {} | {:.2}, {:.2} | {} | {} / {} | {ratio} | {} ({}) |\n",
            c.idm_tau,
            c.seed,
            f2(c.idm.median),
            f2(c.idm.p05),
            c.idm.vehicle_collisions,
            c.fit.samples,
            c.fit.status,
            c.fit.preview,
            c.fit.time_gap,
            w.join(" | "),
            f2(c.fitted_median()),
            f2(c.fitted_p05_min()),
            c.fitted_collisions(),
            c.fitted.iter().map(|g| g.rear_end).sum::<u32>(),
        ));
    }
    s.push_str(&format!(
        "\nGaps: front bumper to the rear of the nearest vehicle ahead in the lane, over speed, above 1 m/s and within 150 m, every 0.1 s (the co-simulation's metrics, the same for IDM and the egos). Fitted: {} run(s) per condition, median of the runs' medians and the smallest 5th percentile. Weights: `- (const.)` = not identified, its feature never varies (no obstacles here; driven at 0); `x*` = the fit's maximum, which it reports as not identified (beyond the cap where the data stop telling values apart; driven at x); inf = runs to infinity (driven at {UNBOUNDED_CAP}).\n",
        cs.first().map_or(0, |c| c.fitted.len())
    ));
    s
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let cs = conditions(&a)?;
    let md = to_markdown(&cs);
    riskfield_study::write_file(&a.out.join("idm.md"), &md)?;
    riskfield_study::write_file(
        &a.out.join("idm.json"),
        serde_json::to_string_pretty(&cs)? + "\n",
    )?;
    print!("{md}");
    Ok(())
}
