//! `riskfield trials`: whole-course driving logs of drivers drawn from a parameter
//! distribution, from the model's sampler (`--engine model`) or the SUMO co-simulation's FCD
//! (`--engine sumo`, optionally SUMO's own drivers with `--sumo-model sl2015`).

use super::common::{parse_seconds, ObstacleTermArg};
use super::sumo::{execute, prepare, BatchArgs};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use riskfield_cosim::batch::{self, Driving, Job};
use riskfield_cosim::population::Population;
use riskfield_cosim::{BuiltinModel, DriverSpec, EgoSetup, ObstacleChoice, SumoSetup};
use riskfield_model::{Course, ObstacleTerm};
use riskfield_study::mix_seed;
use riskfield_study::trials::{self, Driver, Manifest, Noise, Trial, TrialEntry, TrialOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the trials come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Engine {
    /// The model crate's sampler alone (fast, no SUMO).
    Model,
    /// The SUMO co-simulation through libsumo, recorded from SUMO's FCD output.
    Sumo,
}

/// Options of `riskfield trials`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Scenario folder (or .sumocfg); its course is exported from the SUMO network.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Number of drivers.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|n| n as usize))]
    pub drivers: usize,
    /// Trials per driver.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=10_000).map(|n| n as usize))]
    pub trials_per_driver: usize,
    /// Driver weights: `paper` (a distribution matching the paper's Table 1) or a CSV / fit
    /// JSON file of A,B,C,D,E rows (drawn with replacement).
    #[arg(long, default_value = "paper")]
    pub distribution: String,
    /// Logging rate (Hz).
    #[arg(long, default_value = "60", value_parser = log_rate)]
    pub rate: f64,
    /// Measurement noise: standard deviations of x, y (m) and of psi (rad).
    #[arg(long, default_value = "0.02,0.002", value_name = "POS_SD,HEADING_SD")]
    pub noise: Noise,
    /// Who drives.
    #[arg(long, value_enum, default_value_t = Engine::Model)]
    pub engine: Engine,
    /// With `--engine sumo`: record SUMO's own drivers (krauss, idm, sl2015) instead of
    /// risk-field egos; one trial per vehicle, `--drivers x --trials-per-driver` vehicles.
    #[arg(long)]
    pub sumo_model: Option<String>,
    /// Seconds between the drivers' decisions (and SUMO's step length).
    #[arg(long, default_value = "0.1", value_parser = decision_interval)]
    pub decision_dt: f64,
    /// Preview time of the drivers (s).
    #[arg(long, default_value = "1.2", value_parser = parse_seconds)]
    pub preview: f64,
    /// Obstacle term of the drivers.
    #[arg(long, value_enum, default_value_t = ObstacleTermArg::Paper)]
    pub obstacle_term: ObstacleTermArg,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: one CSV log per trial and trials.json.
    #[arg(long)]
    pub out: PathBuf,
}

/// `--decision-dt`: 1 ms to 10 s (1e-9 s once asked for more memory than the machine has:
/// a whole-course trial is its length over this many steps).
fn decision_interval(s: &str) -> Result<f64, String> {
    let v = parse_seconds(s)?;
    if !(0.001..=10.0).contains(&v) {
        return Err(format!(
            "{} s: the decision interval must be from 0.001 to 10 s",
            super::common::cap(s)
        ));
    }
    Ok(v)
}

/// `--rate`: at most 1000 Hz (logs are sampled from the trajectory at this rate).
fn log_rate(s: &str) -> Result<f64, String> {
    let v = parse_seconds(s)?;
    if v > 1000.0 {
        return Err(format!(
            "{} Hz: the logging rate must be at most 1000 Hz",
            super::common::cap(s)
        ));
    }
    Ok(v)
}

/// Exports the scenario's course to `out/course.json` and loads it.
pub fn export_course(scenario: &Path, out: &Path) -> Result<(PathBuf, Arc<Course>)> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let file = riskfield_scenario::ExportRequest::from_scenario(scenario, 0)?.export()?;
    let path = out.join("course.json");
    let course = Course::new(file)?;
    course.save(&path)?;
    Ok((path, Arc::new(course)))
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let m = make(&a)?;
    let collided = m.trials.iter().filter(|t| t.collision).count();
    let contact = m.trials.iter().filter(|t| t.car_contact).count();
    println!(
        "wrote {} trials ({} engine, {} Hz, noise {} m / {} rad) to {}; {collided} with the reference point on a tire (left out by `evaluate`), {contact} with the car body touching one",
        m.trials.len(),
        m.engine,
        m.rate,
        m.noise.pos_sd,
        m.noise.heading_sd,
        a.out.display()
    );
    Ok(())
}

fn term(a: &Args) -> ObstacleTerm {
    match a.obstacle_term {
        ObstacleTermArg::Paper => ObstacleTerm::Paper,
        ObstacleTermArg::Footprint => ObstacleTerm::Footprint {
            length: 4.5,
            width: 1.8,
        },
    }
}

/// Makes the trials and writes them; returns the manifest.
pub fn make(a: &Args) -> Result<Manifest> {
    if a.drivers == 0 || a.trials_per_driver == 0 {
        bail!("--drivers and --trials-per-driver must be at least 1");
    }
    let (_, course) = export_course(&a.scenario, &a.out)?;
    let population = if a.distribution == "paper" {
        Population::paper()
    } else {
        Population::from_file(Path::new(&a.distribution))?
    };
    let drivers = trials::draw_drivers(&population, a.drivers, a.seed)?;
    let opts = TrialOptions {
        decision_dt: a.decision_dt,
        rate: a.rate,
        noise: a.noise,
        preview: a.preview,
        obstacle_term: term(a),
        ..TrialOptions::default()
    };
    let manifest = Manifest {
        engine: match a.engine {
            Engine::Model => "model".into(),
            Engine::Sumo => format!("sumo ({})", a.sumo_model.as_deref().unwrap_or("riskfield")),
        },
        seed: a.seed,
        rate: a.rate,
        noise: a.noise,
        decision_dt: a.decision_dt,
        preview: a.preview,
        obstacle_term: trials::term_name(opts.obstacle_term),
        car: [opts.car_length, opts.car_width],
        distribution: a.distribution.clone(),
        trials: Vec::new(),
    };
    let made = match a.engine {
        Engine::Model => {
            if a.sumo_model.is_some() {
                bail!("--sumo-model needs --engine sumo");
            }
            trials::generate_model_trials(&course, &drivers, a.trials_per_driver, &opts, a.seed)?
        }
        Engine::Sumo => sumo_trials(a, &course, &drivers, &opts)?,
    };
    trials::write_trials(&a.out, &made, manifest.clone())?;
    Ok(Manifest {
        trials: made.into_iter().map(|t| t.entry).collect(),
        ..manifest
    })
}

/// `sumo`'s batch options from flags, with its defaults for everything else (parsed, so that
/// options added there later keep their defaults here).
pub fn batch_args(flags: &[(&str, String)]) -> Result<BatchArgs> {
    #[derive(clap::Parser)]
    struct Wrap {
        #[command(flatten)]
        b: BatchArgs,
    }
    let mut argv = vec!["riskfield".to_string()];
    argv.extend(flags.iter().map(|(k, v)| format!("{k}={v}")));
    use clap::Parser;
    Ok(Wrap::try_parse_from(argv)
        .map_err(|e| anyhow::anyhow!("internal batch options: {e}"))?
        .b)
}

/// Trials recorded from SUMO's FCD: one SUMO run holding every trial's vehicle, departing 10 s
/// apart (200 m at the target speed).
fn sumo_trials(
    a: &Args,
    course: &Arc<Course>,
    drivers: &[Driver],
    opts: &TrialOptions,
) -> Result<Vec<Trial>> {
    let sumo_dir = a.out.join("sumo");
    let b = batch_args(&[
        ("--scenario", a.scenario.display().to_string()),
        ("--preview", a.preview.to_string()),
        (
            "--obstacle-term",
            if a.obstacle_term == ObstacleTermArg::Paper {
                "paper"
            } else {
                "footprint"
            }
            .into(),
        ),
        ("--seed", a.seed.to_string()),
        (
            "--egos-per-run",
            (a.drivers * a.trials_per_driver).to_string(),
        ),
        ("--spacing", "10".into()),
        ("--risk", "paper".into()),
        ("--car-length", opts.car_length.to_string()),
        ("--car-width", opts.car_width.to_string()),
        ("--out", sumo_dir.display().to_string()),
    ])?;
    let p = prepare(&b)?;
    let mut specs = Vec::new();
    let mut meta = Vec::new();
    for (i, d) in drivers.iter().enumerate() {
        for j in 0..a.trials_per_driver {
            let id = match &a.sumo_model {
                Some(m) => format!("{m}-{}", i * a.trials_per_driver + j),
                None => format!("{}-t{}", d.id, j + 1),
            };
            let seed = mix_seed(a.seed, (1000 * i + j) as u64 * 2);
            specs.push(DriverSpec {
                id: id.clone(),
                params: d.params.to_vec(),
                seed,
                speed_factor: None,
            });
            meta.push((d.clone(), j + 1, seed));
        }
    }
    let (driving, model_name) = match &a.sumo_model {
        Some(m) => {
            let model: BuiltinModel = m
                .parse()
                .map_err(|e: String| anyhow::anyhow!("--sumo-model: {e}"))?;
            (Driving::builtin(model), model.name().to_string())
        }
        None => (Driving::Riskfield, "riskfield".to_string()),
    };
    let mut sumo = SumoSetup::new(&p.cfg);
    sumo.lateral_resolution = p.lateral;
    sumo.collision_action = p.collision;
    sumo.quiet = p.quiet;
    sumo.seed = a.seed % 1_000_000_007;
    sumo.fcd = true;
    sumo.step_length = a.decision_dt;
    let choice = match a.obstacle_term {
        ObstacleTermArg::Paper => ObstacleChoice::Paper,
        ObstacleTermArg::Footprint => ObstacleChoice::Footprint,
    };
    let mut ego = EgoSetup {
        body: riskfield_cosim::CarSize {
            length: opts.car_length,
            width: opts.car_width,
        },
        ..EgoSetup::default()
    };
    ego.depart.spacing = 10.0;
    (ego.model.preview, ego.model.obstacle_term) = (a.preview, choice);
    ego.finish.max_time = 600.0;
    let job = Job {
        run: "trials".into(),
        driving: driving.clone(),
        drivers: specs.clone(),
        sumo,
        ego,
        course: p.course.clone(),
        lanes: p.lanes.clone(),
        road: p.road_profile.clone(),
    };
    let results = execute(&p.out, std::slice::from_ref(&job), 1, "sumo trials")?;
    let fcd = p.out.join("runs").join("trials").join("fcd.xml");
    let mut out = Vec::new();
    for (k, ((d, trial, seed), r)) in meta.iter().zip(&results).enumerate() {
        if let Some(e) = &r.error {
            bail!("SUMO run for trial {} failed: {e}", r.id);
        }
        let vehicle = match &driving {
            Driving::Builtin { model, .. } => format!("{}.{k}", model.vtype_id()),
            Driving::Riskfield => r.id.clone(),
        };
        let track = riskfield_fit::fcd::read_fcd(&fcd, &vehicle)?;
        let rows = riskfield_fit::fcd::track_to_rows(&track, opts.car_length);
        let rows = trials::record(&rows, opts.rate, opts.noise, mix_seed(a.seed, *seed));
        if rows.len() < 2 {
            bail!(
                "{}: vehicle {vehicle} has fewer than two FCD records",
                fcd.display()
            );
        }
        let hit = trials::first_collision(course, &rows, 0.0, 0.0);
        let metrics = r.metrics.as_ref();
        let car_contact = metrics
            .map(|m| m.sumo_collisions > 0 || m.geometric_collisions > 0)
            .unwrap_or(false);
        let id = r.id.clone();
        out.push(Trial {
            entry: TrialEntry {
                file: format!("{id}.csv"),
                id,
                driver: if a.sumo_model.is_some() {
                    r.id.clone()
                } else {
                    d.id.clone()
                },
                trial: *trial,
                model: model_name.clone(),
                params: a.sumo_model.is_none().then_some(d.params),
                seed: *seed,
                collision: hit.is_some(),
                collided_obstacle: hit.map(|h| h.0),
                car_contact,
                duration: rows.last().map(|r| r.t - rows[0].t).unwrap_or(0.0),
                finished: metrics.map(|m| m.finished).unwrap_or(false),
            },
            rows,
        });
    }
    let _ = batch::aggregate(&results);
    Ok(out)
}
