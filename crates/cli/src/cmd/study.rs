//! `riskfield study`: the paper's whole study in one command: trials, Table 1, Table 2 with
//! the baseline, the characterisation, SUMO's SL2015 drivers through the same protocol, the
//! SUMO comparison, and `report.md` with every table and figure.

use super::common::ObstacleTermArg;
use super::sumo::{drivers_from, execute, plan, prepare, sample_population, BatchArgs};
use super::{characterize, evaluate, trials};
use anyhow::{Context, Result};
use clap::builder::TypedValueParser as _;
use riskfield_cosim::batch::{self, Driving};
use riskfield_cosim::{BuiltinModel, ObstacleChoice};
use riskfield_model::Course;
use riskfield_study::protocol::TrialInput;
use riskfield_study::report::Report;
use riskfield_study::segments::{fit_segments, preview_shares, table1};
use riskfield_study::trials::Manifest;
use riskfield_study::{figures, write_file};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Options of `riskfield study`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Scenario folder (or .sumocfg).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Output folder (report.md, tables, figures, trials).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Drivers drawn from the paper's distribution.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    pub drivers: usize,
    /// Trials per driver.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|n| n as usize))]
    pub trials_per_driver: usize,
    /// Who drives the risk-field trials.
    #[arg(long, value_enum, default_value_t = trials::Engine::Model)]
    pub engine: trials::Engine,
    /// Trajectories sampled per evaluated trial.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    pub samples: usize,
    /// SUMO SL2015 vehicles recorded as trials of a different driver (0 = none).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(0..=100_000).map(|n| n as usize))]
    pub sl2015_trials: usize,
    /// Drivers per model in the SUMO comparison (0 = no comparison).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(0..=100_000).map(|n| n as usize))]
    pub compare_drivers: usize,
    /// Trials per condition of the `path` section (model engine; 0 = no section).
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(0..=100_000).map(|n| n as usize))]
    pub path_trials: usize,
    /// The traffic scenario of the traffic section (default: `night-course-traffic` beside
    /// the --scenario folder; the section is left out when there is none).
    #[arg(long)]
    pub traffic_scenario: Option<PathBuf>,
    /// Drivers per model in the traffic section (0 = no section).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(0..=100_000).map(|n| n as usize))]
    pub traffic_drivers: usize,
    /// Runs of each `path` driver fitted to SUMO's IDM (IDM tau 1.0 and 1.5 s behind the
    /// traffic scenario's leader; 0 = no IDM subsection).
    #[arg(long, default_value_t = 2)]
    pub idm_replicates: u64,
    /// Folder of CommonRoad scenarios (*.xml) for the "real drivers" section [default:
    /// `data/commonroad` of the repository holding --scenario; the section is left out when
    /// there is none].
    #[arg(long, value_name = "DIR")]
    pub real_drivers: Option<PathBuf>,
    /// Leave the "real drivers" section out (and the realism section with it).
    #[arg(long, conflicts_with = "real_drivers")]
    pub no_real_drivers: bool,
    /// Rollouts per vehicle and model of the "realism" section (`riskfield realism` on the
    /// real-drivers folder's scenes, held out of the fit; 0 = no section).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub realism_rollouts: u64,
}

/// The realism section's split of the real-drivers folder: riskfield-path fitted on these
/// scenes (when the folder holds all four shipped ones), the others scored.
pub const REALISM_FIT_ON: [&str; 2] = ["USA_US101-4_1_T-1.xml", "DEU_A9-3_1_T-1.xml"];
/// The shipped scenes the realism section scores.
pub const REALISM_SCORE_ON: [&str; 2] = ["USA_US101-3_3_T-1.xml", "USA_Lanker-1_1_T-1.xml"];

/// The split of `files` (sorted) for the realism section: the shipped split when all four
/// shipped scenes are there, else the first half fitted and the rest scored; `None` with
/// fewer than two files.
pub fn realism_split(files: &[PathBuf]) -> Option<(Vec<PathBuf>, Vec<PathBuf>)> {
    let named = |names: &[&str]| -> Option<Vec<PathBuf>> {
        names
            .iter()
            .map(|n| {
                files
                    .iter()
                    .find(|f| f.file_name().is_some_and(|x| x == *n))
                    .cloned()
            })
            .collect()
    };
    if let (Some(f), Some(s)) = (named(&REALISM_FIT_ON), named(&REALISM_SCORE_ON)) {
        return Some((f, s));
    }
    if files.len() < 2 {
        return None;
    }
    let half = files.len() / 2;
    Some((files[..half].to_vec(), files[half..].to_vec()))
}

fn sumo_version() -> String {
    std::process::Command::new("sumo")
        .arg("--version")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| {
            s.lines()
                .find(|l| !l.trim().is_empty())
                .map(|l| l.trim().to_string())
        })
        .unwrap_or_else(|| "not found".into())
}

fn project_version() -> String {
    let rev = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string());
    match rev {
        Some(r) => format!("riskfield {} (git {r})", env!("CARGO_PKG_VERSION")),
        None => format!("riskfield {}", env!("CARGO_PKG_VERSION")),
    }
}

fn trials_table(m: &Manifest) -> String {
    let mut s = String::from("| trial | model | A | B | C | D | E | duration (s) | finished | reference point on a tire | car body touched a tire |\n|:--|:--|--:|--:|--:|--:|--:|--:|:--|:--|:--|\n");
    for t in &m.trials {
        let p = t
            .params
            .map(|p| p.map(|v| format!("{v:.3}")))
            .unwrap_or_else(|| {
                [
                    "-".to_string(),
                    "-".into(),
                    "-".into(),
                    "-".into(),
                    "-".into(),
                ]
            });
        let hit = t
            .collided_obstacle
            .map(|k| format!("yes (obstacle {})", k + 1))
            .unwrap_or_else(|| "no".into());
        s.push_str(&format!(
            "| {} | {} | {} | {:.1} | {} | {hit} | {} |\n",
            t.id,
            t.model,
            p.join(" | "),
            t.duration,
            if t.finished { "yes" } else { "no" },
            if t.car_contact { "yes" } else { "no" }
        ));
    }
    s
}

fn figs(report: &mut Report, prefix: &str, list: &[(String, String)]) {
    for (p, c) in list {
        report.figure(&format!("{prefix}{p}"), c);
    }
}

/// IDM time headways of the study's IDM subsection (s): SUMO's default and a longer one.
const IDM_TAUS: [f64; 2] = [1.0, 1.5];

const PAPER_TABLE2: &str = "| deviation (m) | 1s | 2s | 5s | 10s | 20s |\n|:--|--:|--:|--:|--:|--:|\n| min | 0.002 | 0.051 | 0.002 | 0.180 | 0.104 |\n| median | 0.064 | 0.234 | 0.493 | 1.114 | 0.764 |\n| max | 0.245 | 0.944 | 1.655 | 2.373 | 1.482 |\n\nVelocity (mean absolute): 0.1 m/s at 1 s, 1.3 m/s at 10 s, 2.5 m/s at 20 s.";

const PAPER_TABLE1: &str = "| Quantile | A | B | C | D | E |\n|:--|--:|--:|--:|--:|--:|\n| 5% | 0.248 | 0.000 | 0.000 | 0.000 | 14.233 |\n| 50% | 0.544 | 16.349 | 0.000 | 1.416 | 40.782 |\n| 95% | 0.939 | 110.864 | 0.025 | 11.827 | 99.543 |";

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let t_all = Instant::now();
    let out = &a.out;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let mut stages: Vec<(String, f64)> = Vec::new();
    let mut report = Report::new("Risk-field driver study");

    // 1. Trials.
    let t = Instant::now();
    let targs = trials::Args {
        scenario: a.scenario.clone(),
        drivers: a.drivers,
        trials_per_driver: a.trials_per_driver,
        distribution: "paper".into(),
        rate: 60.0,
        noise: Default::default(),
        engine: a.engine,
        sumo_model: None,
        decision_dt: 0.1,
        preview: 1.2,
        obstacle_term: ObstacleTermArg::Paper,
        seed: a.seed,
        out: out.join("trials"),
    };
    let manifest = trials::make(&targs)?;
    let course_path = out.join("trials").join("course.json");
    let course = Arc::new(Course::load(&course_path)?);
    std::fs::copy(&course_path, out.join("course.json"))
        .with_context(|| format!("{}: cannot copy", course_path.display()))?;
    figures::course_map(
        &course,
        "night course: centre line, lane edges, obstacles",
        &out.join("fig/course"),
    )?;
    stages.push(("trials".into(), t.elapsed().as_secs_f64()));
    eprintln!(
        "study: {} trials in {:.1} s",
        manifest.trials.len(),
        t.elapsed().as_secs_f64()
    );

    // 2. Table 1: one fit per obstacle segment.
    let t = Instant::now();
    let inputs = evaluate::load_trials(&course, &out.join("trials"))?;
    let popts = riskfield_study::protocol::ProtocolOptions::default();
    let all_inputs: Vec<TrialInput> = inputs
        .iter()
        .map(|i| TrialInput {
            collision: false,
            ..i.clone()
        })
        .collect();
    let seg_fits = fit_segments(&course, &all_inputs, &popts)?;
    let t1 = table1(&seg_fits);
    write_file(&out.join("table1.md"), t1.to_markdown())?;
    write_file(&out.join("table1.csv"), t1.to_csv())?;
    write_file(
        &out.join("segment-fits.json"),
        serde_json::to_string_pretty(&seg_fits)? + "\n",
    )?;
    figures::parameter_distributions(&seg_fits, &out.join("fig/parameters"))?;
    let shares = preview_shares(&seg_fits, &popts.previews);
    stages.push(("Table 1 fits".into(), t.elapsed().as_secs_f64()));
    eprintln!(
        "study: {} segment fits in {:.1} s",
        seg_fits.len(),
        t.elapsed().as_secs_f64()
    );

    // 3. Table 2 with the baseline.
    let t = Instant::now();
    let eargs = |logs: PathBuf, out: PathBuf| evaluate::Args {
        course: Some(course_path.clone()),
        logs: Some(logs),
        commonroad: None,
        ngsim: Default::default(),
        state_smooth: 1.0,
        horizons: vec![1.0, 2.0, 4.0],
        fit_on: evaluate::FitOnArg::Half,
        risk: super::common::RiskArg::Paper,
        target_speed: None,
        out,
        seed: a.seed,
        samples: a.samples,
        fit_dt: 0.1,
        window: 1,
        obstacle_term: ObstacleTermArg::Paper,
        keep_collisions: true,
        figures: 3,
        free_axes: false,
    };
    let ev = evaluate::evaluate(&eargs(out.join("trials"), out.join("evaluate")), &course)?;
    stages.push((
        "Table 2 (fits + 100 samples per trial)".into(),
        t.elapsed().as_secs_f64(),
    ));
    eprintln!("study: Table 2 in {:.1} s", t.elapsed().as_secs_f64());

    // 4. Characterisation, on our Table 1 and on the paper's.
    let t = Instant::now();
    let cargs = |table: String, o: PathBuf| characterize::Args {
        course: course_path.clone(),
        params_table: table,
        out: o,
        n: 20,
        duration: 6.0,
        lead: 80.0,
        preview: 1.2,
        dt: 0.1,
        kernel_width: None,
        seed: a.seed,
    };
    let own = characterize::characterize(
        &cargs(
            out.join("table1.csv").display().to_string(),
            out.join("characterize"),
        ),
        &course,
    );
    let (paper_ch, paper_figs) = characterize::characterize(
        &cargs("paper".into(), out.join("characterize-paper")),
        &course,
    )?;
    let (wide_ch, wide_figs) = characterize::characterize(
        &characterize::Args {
            kernel_width: Some(2.0),
            ..cargs("paper".into(), out.join("characterize-wide"))
        },
        &course,
    )?;
    stages.push(("characterisation".into(), t.elapsed().as_secs_f64()));

    // 5. SUMO: SL2015 trials through the protocol, and the comparison.
    let sumo_v = sumo_version();
    let mut sl = None;
    if a.sl2015_trials > 0 {
        let t = Instant::now();
        let sargs = trials::Args {
            engine: trials::Engine::Sumo,
            sumo_model: Some("sl2015".into()),
            drivers: a.sl2015_trials,
            trials_per_driver: 1,
            out: out.join("trials-sl2015"),
            ..targs.clone()
        };
        let m = trials::make(&sargs)?;
        let e = evaluate::evaluate(
            &eargs(out.join("trials-sl2015"), out.join("evaluate-sl2015")),
            &course,
        )?;
        stages.push((
            "SL2015 trials in SUMO + Table 2".into(),
            t.elapsed().as_secs_f64(),
        ));
        sl = Some((m, e));
    }
    let mut path_section = None;
    if a.path_trials > 0 {
        let t = Instant::now();
        path_section = Some(riskfield_study::path_study::path_study(
            &course,
            a.path_trials,
            a.seed,
        )?);
        stages.push((
            "path section (model engine)".into(),
            t.elapsed().as_secs_f64(),
        ));
    }
    let mut traffic = None;
    let traffic_scenario = a.traffic_scenario.clone().or_else(|| {
        let sib = std::fs::canonicalize(&a.scenario)
            .ok()?
            .parent()?
            .join("night-course-traffic");
        sib.is_dir().then_some(sib)
    });
    if let (true, Some(ts)) = (a.traffic_drivers > 0, &traffic_scenario) {
        let t = Instant::now();
        traffic = Some((traffic_compare(&a, ts, &out.join("traffic"))?, ts.clone()));
        stages.push(("traffic section (SUMO)".into(), t.elapsed().as_secs_f64()));
    }
    let mut idm = None;
    if let (true, Some(ts)) = (a.idm_replicates > 0, &traffic_scenario) {
        let t = Instant::now();
        let iargs = super::idm::Args {
            scenario: ts.clone(),
            leader: "leader".into(),
            idm_tau: IDM_TAUS.to_vec(),
            seeds: vec![a.seed],
            replicates: a.idm_replicates,
            depart: 12.0,
            max_time: 150.0,
            time_gap_search: "0.3:8".into(),
            search_tol: 0.05,
            out: out.join("idm"),
        };
        let cs = super::idm::conditions(&iargs)?;
        let md = super::idm::to_markdown(&cs);
        write_file(&iargs.out.join("idm.md"), &md)?;
        write_file(
            &iargs.out.join("idm.json"),
            serde_json::to_string_pretty(&cs)? + "\n",
        )?;
        idm = Some((md, iargs));
        stages.push((
            "IDM as a data source (SUMO + fits)".into(),
            t.elapsed().as_secs_f64(),
        ));
    }
    let mut real = None;
    let mut realism: Option<super::realism::Written> = None;
    let real_dir = if a.no_real_drivers {
        None
    } else {
        a.real_drivers.clone().or_else(|| {
            let d = std::fs::canonicalize(&a.scenario)
                .ok()?
                .parent()?
                .parent()?
                .join("data/commonroad");
            d.is_dir().then_some(d)
        })
    };
    if let Some(dir) = &real_dir {
        let t = Instant::now();
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("--real-drivers {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("xml"))
            .collect();
        files.sort();
        if files.is_empty() {
            anyhow::bail!(
                "--real-drivers {}: no CommonRoad files (*.xml)",
                dir.display()
            );
        }
        let sec = riskfield_study::real::study_section(&files, a.seed, out)?;
        write_file(&out.join("real-drivers.md"), &sec.markdown)?;
        real = Some(sec);
        stages.push((
            "real drivers (CommonRoad)".into(),
            t.elapsed().as_secs_f64(),
        ));
        if a.realism_rollouts > 0 {
            if let Some((fit_on, score_on)) = realism_split(&files) {
                let t = Instant::now();
                let jobs = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
                let ra = super::realism::Args {
                    commonroad: Vec::new(),
                    ngsim: Vec::new(),
                    lane_width: None,
                    heading_smooth: 5,
                    fit_users: "leader".into(),
                    speed_horizon: None,
                    speed_weight: None,
                    fit_on,
                    score_on,
                    models: riskfield_study::realism::RealismModel::ALL.to_vec(),
                    weights: None,
                    rollouts: a.realism_rollouts,
                    horizon: 8.0,
                    jobs,
                    seed: a.seed,
                    out: out.join("realism"),
                };
                realism = Some(super::realism::bench(ra)?);
                stages.push((
                    "realism (closed-loop log replay)".into(),
                    t.elapsed().as_secs_f64(),
                ));
            }
        }
    }
    let mut compare = None;
    if a.compare_drivers > 0 {
        let t = Instant::now();
        compare = Some(sumo_compare(&a, &out.join("sumo-compare"))?);
        stages.push(("SUMO comparison".into(), t.elapsed().as_secs_f64()));
    }

    // 6. The report.
    let total = t_all.elapsed().as_secs_f64();
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    report
        .fact(
            "command",
            format!(
                "riskfield study --scenario {} --out {} --seed {}",
                a.scenario.display(),
                out.display(),
                a.seed
            ),
        )
        .fact("seed", a.seed)
        .fact("project", project_version())
        .fact("SUMO", &sumo_v)
        .fact(
            "runtime",
            format!(
                "{total:.1} s on {cores} cores ({})",
                stages
                    .iter()
                    .map(|(n, s)| format!("{n} {s:.1} s"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
    report.section("Course").text(&format!(
        "The night course exported from `{}`: {:.0} m of centre line, {} obstacles of diameter {} m, lane width {} m, target speed {} m/s.",
        a.scenario.display(),
        course.length(),
        course.obstacles().len(),
        course.obstacle_diameter(),
        course.lane_width(),
        course.target_speed()
    ));
    report.figure(
        "fig/course.png",
        "course map with close-ups of the obstacles",
    );
    report.section("Trials").text(&format!(
        "{} whole-course trials ({} drivers x {}) by the {} engine: drivers' weights drawn from the `paper` distribution (matching Table 1's quantiles), decisions every 0.1 s with preview 1.2 s, logged at {} Hz with Gaussian noise of {} m on x, y and {} rad on psi; no u1, u2 in the logs (the fit derives them). \
         A trial *collides* when the car's reference point passes within d_o/2 of a tire centre (the paper's point car); whether a 4.5 x 1.8 m car body would have touched a tire is shown beside it.",
        manifest.trials.len(), a.drivers, a.trials_per_driver, manifest.engine, manifest.rate, manifest.noise.pos_sd, manifest.noise.heading_sd
    ));
    report.text(&trials_table(&manifest));
    report.section("Table 1: weights fitted per obstacle segment").text(&format!(
        "{} fits (every obstacle segment of every trial, collisions included, best preview of 0.6, 0.8, 1.0, 1.2 s; a weight the data do not identify is left out of its column). Best preview: {}.",
        seg_fits.len(),
        shares.iter().map(|(p, s)| format!("{p} s in {:.1} %", 100.0 * s)).collect::<Vec<_>>().join(", ")
    ));
    report.text(&t1.to_markdown()).text(&format!(
        "The paper's Table 1 (76 fits of human drivers):\n\n{PAPER_TABLE1}"
    ));
    report.figure("fig/parameters.png", "distributions of the fitted weights");
    report.section("Table 2: prediction error on held-out obstacles").text(&format!(
        "Fit on the first two obstacle segments, 100 trajectories from the first held-out state, distance from the median point to the held-out trajectory's polyline. Baseline: constant speed and constant turn rate (mean turn rate over the last 0.5 s). \
         Trials without a collision (the paper's rule): {} evaluated, {} left out.",
        ev.table.evaluated,
        ev.table.skipped.len()
    ));
    report.text(&ev.table.to_markdown());
    report.text(&format!("Per-trial results of all {} trials (fitted weights, preview, errors): `evaluate/trials.csv`.", ev.outcomes.len()));
    if let Some(all) = &ev.table_all {
        report.text(&format!("All {} trials, collisions kept (the model's point drivers pass most tires within d_o/2, see below):", all.evaluated)).text(&all.to_markdown());
    }
    report.text(&format!("The paper (17 human trials):\n\n{PAPER_TABLE2}"));
    figs(&mut report, "evaluate/", &ev.figures);
    if let Some((m, e)) = &sl {
        report.section("Table 2 for a different driver: SUMO's SL2015").text(&format!(
            "{} SL2015 vehicles driven by SUMO ({sumo_v}) on the same course, recorded from FCD at 0.1 s, resampled to 60 Hz with the same noise, through the same protocol. Collisions (point rule): {}.",
            m.trials.len(),
            m.trials.iter().filter(|t| t.collision).count()
        ));
        report.text(&trials_table(m)).text(&e.table.to_markdown());
        if let Some(all) = &e.table_all {
            report.text("Collisions kept:").text(&all.to_markdown());
        }
        figs(
            &mut report,
            "evaluate-sl2015/",
            &e.figures[..e.figures.len().min(2)],
        );
    }
    report.section("Characterisation: 5th and 95th percentiles of A, B, D, E");
    match &own {
        Ok((ch, f)) => {
            report
                .text("On this study's Table 1:")
                .text(&ch.to_markdown());
            figs(&mut report, "characterize/", f);
        }
        Err(e) => {
            report.text(&format!("Not run on this study's Table 1: {e}"));
        }
    }
    report
        .text("On the paper's Table 1:")
        .text(&paper_ch.to_markdown());
    figs(&mut report, "characterize-paper/", &paper_figs);
    report.text("On the paper's Table 1 with a 2 m obstacle kernel (d_o in exp(-do^2 / d_o^2) widened from 0.3 m; clearances still to the 0.3 m tire). At 0.3 m the preview state passes a tire within a decision or two and B moves the clearance by millimetres, within the noise; with the wider kernel the paper's claim for B shows clearly:").text(&wide_ch.to_markdown());
    figs(&mut report, "characterize-wide/", &wide_figs[1..2]);
    if let Some((md, groups)) = &compare {
        report.section("SUMO comparison").text(&format!("{} drivers per model on the same course in SUMO ({sumo_v}); risk-field drivers drawn from the `paper` distribution.", a.compare_drivers)).text(md);
        let _ = groups;
        report.figure("sumo-compare/compare.png", "SUMO comparison");
    }
    if let Some(ps) = &path_section {
        report.section("Beyond the paper: the `path` model and the `human` population").text(&format!(
            "The `path` risk model (risks along the previewed path, obstacles with their sizes, road users; docs/src/model.md) with drivers of the `human` population (B and F calibrated by `riskfield calibrate`), beside the paper's model and population; model engine, {} trials per condition.",
            a.path_trials
        ));
        report.text(&ps.to_markdown());
    }
    if let Some((md, ia)) = &idm {
        if path_section.is_none() {
            report.section("Beyond the paper: the `path` model");
        }
        report.text(&format!(
            "### IDM as a second data source\n\nSUMO's IDM (its defaults, tau {} s, no lane changes) follows the 10 m/s leader of `{}`, departing {} s after it; its {} s are recorded in the FCD with every vehicle around it. A `path` driver is fitted to it (`riskfield fit --fcd ... --risk path --time-gap-search {}`, every other FCD vehicle a road user) and driven {} times behind the same leader (same scenario and SUMO seed). `riskfield idm` runs this on its own (`idm/`).",
            IDM_TAUS.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(" and "),
            ia.scenario.file_name().map_or(ia.scenario.display().to_string(), |n| n.to_string_lossy().into_owned()),
            ia.depart,
            ia.max_time,
            ia.time_gap_search,
            ia.replicates
        ));
        report.text(md);
    }
    if let Some((md, ts)) = &traffic {
        report.section("Traffic: `human` egos among SUMO's traffic").text(&format!(
            "{} drivers per model in `{}` (a Krauss car at 10 m/s ahead in the right lane, cars and trucks on both lanes; the egos depart 12 s after it, 10 s apart, and are cut at 300 s; egos perceive each other), SUMO {sumo_v}, SSM device on. `riskfield-path`: `human` drivers under `--risk path`; `riskfield-paper`: the paper's model and Table 1.",
            a.traffic_drivers,
            ts.file_name().map_or(ts.display().to_string(), |n| n.to_string_lossy().into_owned())
        ));
        report.text(md);
    }
    if let Some(sec) = &real {
        report
            .section("Real drivers: NGSIM vehicles in CommonRoad scenarios")
            .text(&sec.markdown);
        report.text(&format!("The paper's Table 1 (76 fits of human drivers in a simulator), for comparison:\n\n{PAPER_TABLE1}"));
        figs(&mut report, "", &sec.figures);
    }
    if let Some(w) = &realism {
        report
            .section("Realism: every model against the recorded drivers, closed loop")
            .text("Each recorded vehicle of the scored scenes is driven from its first recorded state by each model among the other vehicles replayed as recorded (guide: `docs/src/realism.md`); `riskfield-path`'s weights are fitted on the other scenes only. Files in `realism/` (`scores.csv`, `summary.csv`, `report.md`).")
            .text(&w.markdown);
        for f in w
            .figures
            .iter()
            .filter(|f| f.contains("riskfield-path") || f.contains("krauss"))
        {
            report.figure(&format!("realism/{f}"), "rollouts of the longest scored track (blue) against the recorded track (red crosses); constant velocity in orange");
        }
    }
    report
        .section("Where this departs from the paper")
        .text(DEPARTURES);
    report.write(&out.join("report.md"))?;
    println!(
        "study written to {} in {total:.1} s",
        out.join("report.md").display()
    );
    Ok(())
}

const DEPARTURES: &str = "- The paper's drivers are 6 humans in a NADS simulator (19 trials); ours are drawn from a distribution matching its Table 1 and drive by the model itself (or SUMO's SL2015), so Table 2 here measures how well the protocol recovers a driver of the model's own class, not a human.\n\
- Decisions are made every 0.1 s (the co-simulation's step); logs are recorded at 60 Hz and thinned back to 0.1 s for fitting and sampling.\n\
- With the paper's kernel width d_o = 0.3 m the preview state passes a tire within one or two decisions, so the model's drivers swerve only tenths of a metre: a car body would touch nearly every tire, and even the point car passes most within d_o/2. The paper's rule (drop collided trials) is applied as stated, and a second table keeps every trial.\n\
- Weights the data cannot identify (a weight whose optimum is at infinity) are capped at 1000 when sampling.\n\
- The baseline (constant speed, constant turn rate) is not in the paper; it shows what the model adds.\n\
- The characterisation trajectories are 6 s long from 80 m before the first obstacle; the numbers are means over 20 trajectories per condition with the same random streams for every condition.";

/// The drivers of one model of a comparison: built-in drivers' ids carry the model's name.
fn model_drivers(
    rows: &[riskfield_cosim::population::ParamRow],
    seed: u64,
    driving: &Driving,
) -> Vec<riskfield_cosim::DriverSpec> {
    let mut drivers = drivers_from(rows, seed);
    if let Driving::Builtin { model, .. } = driving {
        for d in &mut drivers {
            d.id = format!("{}-{}", model.name(), d.id);
        }
    }
    drivers
}

/// The traffic section: `riskfield-paper`, `riskfield-path` (human), Krauss, IDM and SL2015 egos
/// behind the slow leader of the traffic scenario, each model a batch in one SUMO run with the
/// same seed. Returns the markdown table.
fn traffic_compare(a: &Args, scenario: &Path, out: &Path) -> Result<String> {
    let base = trials::batch_args(&[
        ("--scenario", scenario.display().to_string()),
        ("--seed", a.seed.to_string()),
        ("--egos-per-run", a.traffic_drivers.to_string()),
        ("--depart", "12".into()),
        ("--spacing", "10".into()),
        ("--max-time", "300".into()),
        ("--out", out.display().to_string()),
    ])?;
    let base = BatchArgs { ssm: true, ..base };
    let p = prepare(&base)?;
    let mut table = Vec::new();
    for name in [
        "riskfield-paper",
        "riskfield-path",
        "krauss",
        "idm",
        "sl2015",
    ] {
        let (driving, risk, dist) = match name {
            "riskfield-paper" => (Driving::Riskfield, super::common::RiskArg::Paper, "paper"),
            "riskfield-path" => (Driving::Riskfield, super::common::RiskArg::Path, "human"),
            other => (
                Driving::builtin(
                    other
                        .parse::<BuiltinModel>()
                        .map_err(|e| anyhow::anyhow!(e))?,
                ),
                super::common::RiskArg::Path,
                "human",
            ),
        };
        let rows = sample_population(dist, a.traffic_drivers, a.seed)?;
        let mut drivers = model_drivers(&rows, a.seed, &driving);
        super::sumo::with_speed_factors(&mut drivers, dist, a.seed);
        let dir = p.out.join(name);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        // Everything sees everything: the egos of one run follow each other too.
        let b = BatchArgs {
            out: dir.clone(),
            risk,
            blind_egos: false,
            ..base.clone()
        };
        let jobs = plan(&b, &p, driving, ObstacleChoice::Paper, &drivers);
        let results = execute(&dir, &jobs, 1, name)?;
        table.push((name.to_string(), batch::aggregate(&results)));
    }
    let md = riskfield_study::traffic::traffic_tables(&table);
    write_file(&p.out.join("traffic.md"), &md)?;
    Ok(md)
}

/// A mean to `digits` decimals, or `-` over nobody.
fn dash(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".to_string(), |x| format!("{x:.digits$}"))
}

/// The SUMO comparison: risk-field drivers vs Krauss, IDM and SL2015, each a batch in one
/// SUMO run. Returns the markdown table and the model names.
fn sumo_compare(a: &Args, out: &Path) -> Result<(String, Vec<String>)> {
    let base = trials::batch_args(&[
        ("--scenario", a.scenario.display().to_string()),
        ("--seed", a.seed.to_string()),
        ("--egos-per-run", a.compare_drivers.to_string()),
        ("--spacing", "10".into()),
        ("--risk", "paper".into()),
        ("--out", out.display().to_string()),
    ])?;
    let p = prepare(&base)?;
    let rows = sample_population("paper", a.compare_drivers, a.seed)?;
    let mut md = String::from("| model | drivers | finished | with a SUMO collision | lane departures | mean lane departure time (s) | mean min clearance (m) | mean RMS lateral offset (m) | mean speed error (m/s) |\n|:--|--:|--:|--:|--:|--:|--:|--:|--:|\n");
    let names = ["riskfield-paper", "krauss", "idm", "sl2015"];
    let mut aggs = Vec::new();
    for name in names {
        let driving = match name {
            "riskfield-paper" => Driving::Riskfield,
            other => Driving::builtin(
                other
                    .parse::<BuiltinModel>()
                    .map_err(|e| anyhow::anyhow!(e))?,
            ),
        };
        let drivers = model_drivers(&rows, a.seed, &driving);
        let dir = p.out.join(name);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        let b = BatchArgs {
            out: dir.clone(),
            ..base.clone()
        };
        let jobs = plan(&b, &p, driving, ObstacleChoice::Paper, &drivers);
        let results = execute(&dir, &jobs, 1, name)?;
        let g = batch::aggregate(&results);
        md.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g.drivers,
            g.finished,
            g.with_sumo_collision,
            g.lane_departures,
            dash(g.mean_lane_departure_time, 2),
            dash(g.mean_min_clearance, 3),
            dash(g.mean_rms_lateral_offset, 3),
            dash(g.mean_speed_error, 3)
        ));
        aggs.push(g);
    }
    write_file(&p.out.join("compare.md"), &md)?;
    let groups: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let panels = vec![
        (
            "drivers with a SUMO collision (%)".to_string(),
            aggs.iter()
                .map(|g| 100.0 * g.with_sumo_collision as f64 / g.drivers.max(1) as f64)
                .collect(),
        ),
        (
            "lane departure time per driver (s)".to_string(),
            aggs.iter()
                .map(|g| g.mean_lane_departure_time.unwrap_or(0.0))
                .collect(),
        ),
        (
            "mean min clearance to tires (m)".to_string(),
            aggs.iter()
                .map(|g| g.mean_min_clearance.unwrap_or(0.0))
                .collect(),
        ),
        (
            "RMS lateral offset (m)".to_string(),
            aggs.iter()
                .map(|g| g.mean_rms_lateral_offset.unwrap_or(0.0))
                .collect(),
        ),
    ];
    figures::comparison_bars(
        "risk-field drivers and SUMO's models on the night course",
        &groups,
        &panels,
        &p.out.join("compare"),
    )?;
    Ok((md, groups))
}
