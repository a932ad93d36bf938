//! Batches: many drivers, one SUMO simulation per worker process, resumable.
//!
//! libsumo holds one simulation per process and is not thread-safe, so a batch is a list of
//! [`Job`]s (one SUMO run each, holding one or more drivers), and every job runs in a fresh
//! process: the binary re-launches itself with a worker argument and the job file
//! ([`run_batch`]); the worker calls [`run_job`].
//!
//! Layout of the output folder:
//! - `plan.json`: the jobs; a rerun with the same folder must ask for the same plan.
//! - `drivers/<id>.json`: one [`DriverResult`] per driver, written atomically (temporary file,
//!   then rename), so a killed batch leaves either a whole result or none.
//! - `runs/<run>/`: `job.json`, SUMO's `collision.xml`, `statistic.xml`, `fcd.xml`, the
//!   worker's `worker.log` and `timing.json`.
//!
//! A rerun skips every job whose drivers all have results. A job whose worker fails (SUMO
//! error, crash) gets an error result for each of its drivers and the batch goes on. A
//! worker killed from outside (SIGKILL as the OOM killer sends it, SIGTERM, SIGINT, SIGHUP)
//! marks its error results [`DriverResult::retry`], and a rerun runs such jobs again. A
//! worker that crashed by itself (SIGABRT from one of SUMO's internal assertions, SIGSEGV,
//! ...) or reported an error (SUMO refusing a vehicle, a bad scenario) did something that
//! reproduces: its error is kept, and if the run was shared by several egos each of them is
//! driven again alone (see [`needs_solo`]), so that one ego's crash loses no other's. Results
//! hold no wall-clock figures and each driver's random stream depends only on its seed, so
//! the summary is the same for any number of parallel workers.

use crate::metrics::DriverMetrics;
use crate::road::RoadProfile;
use crate::run::{run_builtin, run_riskfield, BuiltinModel, RunSpec, RunTiming};
use crate::setup::{DriverSpec, EgoSetup, SumoSetup};
use crate::sim::TrafficSim;
use crate::statistic::SumoStatistics;
use crate::{io_err, CosimError};
use riskfield_model::Course;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};

/// What drives the vehicles of a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum Driving {
    /// Risk-field drivers.
    Riskfield,
    /// A SUMO built-in model; driver ids name the vehicles, parameters are ignored.
    Builtin {
        /// The model.
        model: BuiltinModel,
        /// SUMO's `tau` of the vType (s; the car-following model's desired time headway);
        /// `None`: SUMO's default (1 s).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        tau: Option<f64>,
        /// No lane changes (a pure car follower: strategic, cooperative, speed-gain and
        /// keep-right changes off).
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        keep_lane: bool,
    },
}

impl Driving {
    /// SUMO's built-in `model` with its default vType settings.
    pub fn builtin(model: BuiltinModel) -> Self {
        Self::Builtin {
            model,
            tau: None,
            keep_lane: false,
        }
    }
}

/// One SUMO run of a batch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Run id (folder name under `runs/`).
    pub run: String,
    /// Who drives.
    pub driving: Driving,
    /// The drivers (for built-in models only the ids and count matter).
    pub drivers: Vec<DriverSpec>,
    /// SUMO's command line; `out_dir` is set per run by the batch.
    pub sumo: SumoSetup,
    /// Ego settings.
    pub ego: EgoSetup,
    /// The course JSON (model crate format) the drivers and metrics use.
    pub course: PathBuf,
    /// Course JSONs of every lane of the route (right to left), against which lane departures
    /// and lane changes are measured; empty: the course's lane only.
    // Left out when empty, so that plans written before the field existed still resume.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lanes: Vec<PathBuf>,
    /// The paved road per station beside the course's centre line ([`RoadProfile`] JSON),
    /// against which road departures are judged; `None`: the ego's constant extent.
    // Left out when absent, so that older plans still resume (and write the same bytes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub road: Option<PathBuf>,
}

/// The type and size of a vehicle a job drove ([`Job::vehicle`]).
#[derive(Debug, Clone, PartialEq)]
pub struct JobVehicle {
    /// Its SUMO vType id.
    pub vtype: String,
    /// Length (m): the one the job used between SUMO's front bumper and the model's centre.
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

impl Job {
    /// The vehicle `id` of this job, if the job drove it: a risk-field driver (its id) or a
    /// built-in model's car (`rf_<model>.<i>`), both of the ego's size. SUMO's FCD does not
    /// always carry a vehicle's `type` (the scenario's `fcd-output.attributes` may leave it
    /// out), so a fit of the run's `fcd.xml` takes the size from here.
    pub fn vehicle(&self, id: &str) -> Option<JobVehicle> {
        let vtype = match &self.driving {
            Driving::Riskfield => self
                .drivers
                .iter()
                .any(|d| d.id == id)
                .then(|| self.ego.depart.vtype.clone()),
            Driving::Builtin { model, .. } => {
                let ty = model.vtype_id();
                let i = id
                    .strip_prefix(ty.as_str())
                    .and_then(|r| r.strip_prefix('.'))
                    .and_then(|n| n.parse::<usize>().ok());
                i.filter(|&i| i < self.drivers.len() && id == format!("{ty}.{i}"))
                    .map(|_| ty)
            }
        }?;
        Some(JobVehicle {
            vtype,
            length: self.ego.body.length,
            width: self.ego.body.width,
        })
    }

    /// Reads a `job.json` as a batch wrote it; a file that is not one is a [`CosimError::Parse`]
    /// naming its line.
    pub fn read(path: &Path) -> Result<Job, CosimError> {
        let text = crate::read_text_file(path, riskfield_model::guard::MAX_TEXT)?;
        serde_json::from_str(&text).map_err(|e| CosimError::Parse {
            path: path.to_owned(),
            line: e.line(),
            message: format!("not a riskfield job file: {e}"),
        })
    }
}

/// Result of one driver, as written to `drivers/<id>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriverResult {
    /// Driver id.
    pub id: String,
    /// `riskfield` or a built-in model's name.
    pub model: String,
    /// Obstacle term (`paper` / `footprint`; risk-field drivers only).
    pub obstacle_term: Option<String>,
    /// Weights A..E (risk-field drivers only).
    pub params: Option<Vec<f64>>,
    /// Driver seed.
    pub seed: u64,
    /// Run id.
    pub run: String,
    /// The metrics, unless the run failed.
    pub metrics: Option<DriverMetrics>,
    /// SUMO's statistic output of the run (shared by its drivers).
    pub run_statistics: Option<SumoStatistics>,
    /// The error, if the run failed.
    pub error: Option<String>,
    /// Whether the failure was the worker process being killed from outside (SIGKILL, as the
    /// OOM killer sends it, SIGTERM, SIGINT, SIGHUP) rather than a crash or an error of the
    /// run itself: a rerun retries it.
    /// Left out when false, so results without failures read as before.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub retry: bool,
}

impl DriverResult {
    /// Whether a rerun drives this driver again: its worker was killed from outside (see
    /// [`DriverResult::retry`]). Results written before the flag existed are recognised by
    /// the message the batch wrote for a worker ended by such a signal.
    pub fn retryable(&self) -> bool {
        self.retry
            || self
                .error
                .as_deref()
                .and_then(signal_of_message)
                .is_some_and(external_signal)
    }

    /// Whether the worker of this driver's run crashed by itself (ended by a signal that no
    /// one sent it from outside, such as SIGABRT from an assertion).
    pub fn crashed(&self) -> bool {
        !self.retry
            && self
                .error
                .as_deref()
                .and_then(signal_of_message)
                .is_some_and(|s| !external_signal(s))
    }
}

/// The signal number of the batch's message for a worker ended by a signal
/// (`worker failed (signal: 6 (SIGABRT)): ...`).
fn signal_of_message(msg: &str) -> Option<i32> {
    let rest = msg.strip_prefix("worker failed (signal: ")?;
    rest[..rest.find(|c: char| !c.is_ascii_digit())?]
        .parse()
        .ok()
}

/// Signals that come from outside the worker (a kill, the OOM killer, a hang-up or an
/// interrupt): what they ended need not happen again.
fn external_signal(sig: i32) -> bool {
    matches!(sig, 1 | 2 | 9 | 15)
}

fn driver_path(out: &Path, id: &str) -> PathBuf {
    out.join("drivers").join(format!("{id}.json"))
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CosimError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        path.file_name()
            .map(|f| f.to_string_lossy())
            .unwrap_or_default(),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

/// A driver result file's text (named `path` in errors).
pub fn parse_result(text: &str, path: &Path) -> Result<DriverResult, CosimError> {
    serde_json::from_str(text).map_err(|e| CosimError::Parse {
        path: path.to_owned(),
        line: e.line(),
        message: format!("not a driver result: {e}"),
    })
}

/// Driver `id`'s result file, if it holds a result of that driver (a file copied over from
/// another driver is no result of this one).
fn read_result(out: &Path, id: &str) -> Option<DriverResult> {
    // Bounded: a file of NUL bytes or of gigabytes is no result (the driver is driven again).
    let text = crate::read_text_file(&driver_path(out, id), crate::MAX_RESULT).ok()?;
    serde_json::from_str::<DriverResult>(&text)
        .ok()
        .filter(|r| r.id == id)
}

/// Driver `d`'s result of this plan's `job`: its own id, seed and weights, from the job's run
/// or its solo rerun. Anything else (another driver's or another plan's file) is no result,
/// and the driver is driven again.
fn planned_result(out: &Path, job: &Job, d: &DriverSpec) -> Option<DriverResult> {
    read_result(out, &d.id).filter(|r| is_result_of(r, job, d))
}

/// Whether `r` is what driving `d` in `job` writes: its own id, seed and weights, from the
/// job's run or its solo rerun (another driver's or another plan's file is no result).
pub fn is_result_of(r: &DriverResult, job: &Job, d: &DriverSpec) -> bool {
    let base = base_result(job, d);
    r.id == d.id
        && r.seed == d.seed
        && r.params == base.params
        && r.model == base.model
        && (r.run == job.run || r.run == format!("solo-{}", d.id))
}

/// Checks the ids of a plan read from a file: driver ids and run ids name files and folders
/// (`drivers/<id>.json`, `runs/<run>/`), so they follow the rule of `--drivers` ids
/// ([`crate::population::check_driver_id`]); a `"../../evil"` edited into a `plan.json`
/// would otherwise write outside the output folder. Every driver appears once.
pub fn check_plan(plan: &[Job], source: &Path) -> Result<(), CosimError> {
    let bad = |m: String| CosimError::Invalid(format!("{}: {m}", source.display()));
    let mut seen = std::collections::HashSet::new();
    for j in plan {
        crate::population::check_driver_id(&j.run)
            .map_err(|m| bad(format!("run {}", m.trim_start_matches("driver "))))?;
        for d in &j.drivers {
            crate::population::check_driver_id(&d.id).map_err(bad)?;
            if !seen.insert(d.id.as_str()) {
                return Err(bad(format!("driver id {:?} appears twice", d.id)));
            }
        }
    }
    Ok(())
}

fn base_result(job: &Job, d: &DriverSpec) -> DriverResult {
    let (model, term, params) = match &job.driving {
        Driving::Riskfield => {
            let term = match job.ego.model.risk {
                riskfield_model::RiskKind::Paper => job.ego.model.obstacle_term.name(),
                riskfield_model::RiskKind::Path => "path",
            };
            (
                "riskfield".to_string(),
                Some(term.to_string()),
                Some(d.params.clone()),
            )
        }
        Driving::Builtin { model, .. } => (model.name().to_string(), None, None),
    };
    DriverResult {
        id: d.id.clone(),
        model,
        obstacle_term: term,
        params,
        seed: d.seed,
        run: job.run.clone(),
        metrics: None,
        run_statistics: None,
        error: None,
        retry: false,
    }
}

/// Runs one job in this process (the worker side) and writes each driver's result into
/// `out/drivers/`. The job's SUMO outputs go to `out/runs/<run>/`.
pub fn run_job(sim: &mut dyn TrafficSim, out: &Path, job: &Job) -> Result<RunTiming, CosimError> {
    let load = |p: &Path| {
        Course::load(p)
            .map(Arc::new)
            .map_err(|e| CosimError::Invalid(format!("course {}: {e}", p.display())))
    };
    let course = load(&job.course)?;
    let lanes = job
        .lanes
        .iter()
        .map(|p| load(p))
        .collect::<Result<Vec<_>, _>>()?;
    let road = job
        .road
        .as_deref()
        .map(|p| RoadProfile::load(p).map(Arc::new))
        .transpose()?;
    let run_dir = out.join("runs").join(&job.run);
    std::fs::create_dir_all(&run_dir).map_err(|e| io_err(&run_dir, e))?;
    let mut sumo = job.sumo.clone();
    sumo.out_dir = Some(run_dir.clone());
    // FCD of the watched vehicles only (not of the tires), unless every vehicle is asked for.
    sumo.fcd_vehicles = match &job.driving {
        _ if sumo.fcd_all => Vec::new(),
        Driving::Riskfield => job.drivers.iter().map(|d| d.id.clone()).collect(),
        Driving::Builtin { model, .. } => (0..job.drivers.len())
            .map(|i| format!("{}.{i}", model.vtype_id()))
            .collect(),
    };
    let output = match &job.driving {
        Driving::Riskfield => {
            let spec = RunSpec::new(&sumo, &job.ego, course)
                .with_lanes(lanes)
                .with_road(road);
            run_riskfield(sim, &spec, &job.drivers, None)?
        }
        Driving::Builtin {
            model,
            tau,
            keep_lane,
        } => {
            let add = run_dir.join("builtin.add.xml");
            let xml = model.vtype_xml_with(
                job.ego.body.length,
                job.ego.body.width,
                job.ego.model.target_speed,
                *tau,
                *keep_lane,
            );
            write_atomic(&add, xml.as_bytes())?;
            sumo.extra_additional.push(add);
            // The sublane model is the run's, as for the egos: the same scenario, seed and
            // background traffic whoever drives.
            let spec = RunSpec::new(&sumo, &job.ego, course)
                .with_lanes(lanes)
                .with_road(road);
            run_builtin(sim, &spec, &model.vtype_id(), job.drivers.len())?
        }
    };
    for (d, m) in job.drivers.iter().zip(output.metrics) {
        let mut r = base_result(job, d);
        r.metrics = Some(m);
        r.run_statistics = output.statistics.clone();
        write_atomic(
            &driver_path(out, &d.id),
            &serde_json::to_vec_pretty(&r).expect("results serialise"),
        )?;
    }
    write_atomic(
        &run_dir.join("timing.json"),
        &serde_json::to_vec_pretty(&output.timing).expect("timing serialises"),
    )?;
    Ok(output.timing)
}

/// Progress of a batch, reported to the caller's observer.
#[derive(Debug, Clone, PartialEq)]
pub enum BatchEvent {
    /// Jobs whose drivers were all finished by an earlier invocation.
    Skipped {
        /// Number of such jobs.
        jobs: usize,
        /// Their drivers.
        drivers: usize,
    },
    /// A job finished (successfully or not).
    Finished {
        /// Run id.
        run: String,
        /// Drivers in it.
        drivers: usize,
        /// The error, if the worker failed.
        error: Option<String>,
    },
}

/// How to launch workers.
#[derive(Debug, Clone)]
pub struct WorkerCommand {
    /// The executable (normally `std::env::current_exe()`).
    pub exe: PathBuf,
    /// Arguments before the output folder and job file, e.g. `["sumo", "worker"]`.
    pub args: Vec<String>,
    /// Extra environment variables for the workers (e.g. `RAYON_NUM_THREADS`).
    pub env: Vec<(String, String)>,
}

/// The plan as `plan.json` stores it: the course files inside the output folder named
/// relative to it, so that a moved folder still resumes.
pub fn relative_plan(out: &Path, plan: &[Job]) -> Vec<Job> {
    let rel = |p: &PathBuf| {
        p.strip_prefix(out)
            .map(Path::to_path_buf)
            .unwrap_or_else(|_| p.clone())
    };
    plan.iter()
        .map(|j| Job {
            course: rel(&j.course),
            lanes: j.lanes.iter().map(rel).collect(),
            road: j.road.as_ref().map(rel),
            ..j.clone()
        })
        .collect()
}

/// Runs every unfinished job of the plan in worker processes, `jobs` at a time, and returns
/// all driver results in plan order.
pub fn run_batch(
    out: &Path,
    plan: &[Job],
    worker: &WorkerCommand,
    jobs: usize,
    mut observe: impl FnMut(&BatchEvent),
) -> Result<Vec<DriverResult>, CosimError> {
    let plan_path = out.join("plan.json");
    check_plan(plan, &plan_path)?;
    std::fs::create_dir_all(out.join("drivers")).map_err(|e| io_err(out, e))?;
    let stored = relative_plan(out, plan);
    let plan_json = serde_json::to_vec_pretty(&stored).expect("plan serialises");
    // The stored plan is read through the guard and only as far as it could be this one
    // (or this one with absolute paths): a longer one, or one with a NUL byte, differs.
    let cap = 4 * plan_json.len() as u64 + (1 << 20);
    let old = match riskfield_model::guard::read_text(&plan_path, cap) {
        Ok(t) => Ok(t.into_bytes()),
        Err(riskfield_model::guard::TextError::At { .. }) => Ok(Vec::new()),
        Err(riskfield_model::guard::TextError::Io(e)) => Err(e),
    };
    match old {
        Ok(old) if old == plan_json => {}
        Ok(old) => {
            // Plans written before paths were stored relative to the output folder hold
            // absolute ones: the same batch if they name the same files of this folder.
            let same = serde_json::from_slice::<Vec<Job>>(&old)
                .is_ok_and(|o| relative_plan(out, &o) == stored);
            if !same {
                return Err(CosimError::Invalid(format!(
                    "{} holds results of a different batch (plan.json differs); use another --out folder",
                    out.display()
                )));
            }
            write_atomic(&plan_path, &plan_json)?;
        }
        Err(_) => write_atomic(&plan_path, &plan_json)?,
    }
    // Jobs with a driver without a result, or whose worker crashed last time.
    let pending: Vec<Job> = plan
        .iter()
        .filter(|j| {
            j.drivers
                .iter()
                .any(|d| planned_result(out, j, d).is_none_or(|r| r.retryable()))
        })
        .cloned()
        .collect();
    let skipped = plan.len() - pending.len();
    if skipped > 0 {
        let drivers = plan
            .iter()
            .filter(|j| !pending.iter().any(|p| p.run == j.run))
            .map(|j| j.drivers.len())
            .sum();
        observe(&BatchEvent::Skipped {
            jobs: skipped,
            drivers,
        });
    }
    run_pool(out, &pending, worker, jobs, &mut observe)?;
    // Drivers of a shared run whose worker crashed by itself are driven again alone, so that
    // one ego's crash loses no other's.
    let solo: Vec<Job> = plan
        .iter()
        .flat_map(|j| {
            (0..j.drivers.len())
                .filter(|&k| read_result(out, &j.drivers[k].id).is_some_and(|r| needs_solo(&r)))
                .map(move |k| solo_job(j, k))
        })
        .collect();
    run_pool(out, &solo, worker, jobs, &mut |ev| {
        if let BatchEvent::Finished { error: Some(_), .. } = ev {
            observe(ev)
        }
    })?;
    collect_results(out, plan)
}

/// Driver `k` of `job` alone in the same scenario: the same SUMO setup (config, seed, step
/// method, outputs) and its own departure (route, time, lane) as in the shared run, so it
/// meets the same background traffic, without the other egos.
pub fn solo_job(job: &Job, k: usize) -> Job {
    let d = &job.drivers[k];
    let mut ego = job.ego.clone();
    ego.depart.first_slot += k;
    Job {
        run: format!("solo-{}", d.id),
        drivers: vec![d.clone()],
        ego,
        ..job.clone()
    }
}

/// Whether a driver's result came from a shared run whose worker crashed by itself
/// ([`DriverResult::crashed`]: one ego's placement can trip an assertion in SUMO), so that the
/// run's other egos are driven again alone. A contact between two egos is no reason: the egos
/// of a run perceive each other as they perceive SUMO's vehicles, and such a contact is one of
/// the run's collisions like any other (counted in `sumo_ego_contacts`).
pub fn needs_solo(r: &DriverResult) -> bool {
    !r.run.starts_with("solo-") && r.crashed()
}

fn run_pool(
    out: &Path,
    pending: &[Job],
    worker: &WorkerCommand,
    jobs: usize,
    observe: &mut dyn FnMut(&BatchEvent),
) -> Result<(), CosimError> {
    if pending.is_empty() {
        return Ok(());
    }
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<Result<BatchEvent, CosimError>>();
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(pending.len().max(1)) {
            let tx = tx.clone();
            let (pending, next) = (&pending, &next);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(job) = pending.get(i) else { break };
                let _ = tx.send(run_one(out, job, worker));
            });
        }
        drop(tx);
        let mut first_err = None;
        for ev in rx {
            match ev {
                Ok(ev) => observe(&ev),
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    })
}

fn run_one(out: &Path, job: &Job, worker: &WorkerCommand) -> Result<BatchEvent, CosimError> {
    let run_dir = out.join("runs").join(&job.run);
    std::fs::create_dir_all(&run_dir).map_err(|e| io_err(&run_dir, e))?;
    let job_path = run_dir.join("job.json");
    write_atomic(
        &job_path,
        &serde_json::to_vec_pretty(job).expect("job serialises"),
    )?;
    let log_path = run_dir.join("worker.log");
    let log = std::fs::File::create(&log_path).map_err(|e| io_err(&log_path, e))?;
    // A solo rerun replaces a shared run's result: it is missing until the worker writes it.
    let replacing = job.run.starts_with("solo-");
    let status = Command::new(&worker.exe)
        .args(&worker.args)
        .envs(worker.env.iter().map(|(k, v)| (k, v)))
        .arg(out)
        .arg(&job_path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        .status()
        .map_err(|e| io_err(&worker.exe, e))?;
    let missing: Vec<&DriverSpec> = job
        .drivers
        .iter()
        .filter(|d| read_result(out, &d.id).is_none_or(|r| replacing && r.run != job.run))
        .collect();
    let error = if status.success() && missing.is_empty() {
        None
    } else {
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        let last = log
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty() && !l.starts_with("sumo command line:"))
            .unwrap_or("")
            .trim()
            .to_string();
        let why = if status.success() {
            "worker wrote no result".to_string()
        } else {
            format!("worker failed ({status})")
        };
        Some(if last.is_empty() {
            why
        } else {
            format!("{why}: {last}")
        })
    };
    // Killed from outside: a rerun tries again (see the module docs).
    let killed =
        std::os::unix::process::ExitStatusExt::signal(&status).is_some_and(external_signal);
    if let Some(msg) = &error {
        for d in missing {
            // A solo rerun's failure replaces the shared run's result only if that was a
            // failure too (a shared run's good result stays).
            if replacing && read_result(out, &d.id).is_some_and(|r| r.error.is_none()) {
                continue;
            }
            let mut r = base_result(job, d);
            r.error = Some(msg.clone());
            r.retry = killed;
            write_atomic(
                &driver_path(out, &d.id),
                &serde_json::to_vec_pretty(&r).expect("results serialise"),
            )?;
        }
    }
    Ok(BatchEvent::Finished {
        run: job.run.clone(),
        drivers: job.drivers.len(),
        error,
    })
}

/// Runs `exe args... out task` for every task file (one worker process each, `jobs` at a
/// time, the same launch as [`run_batch`]'s), each worker's stderr in `<task>.log` beside its
/// file; `observe` hears of each finished task (its index and the error, if any). Returns
/// each task's error (`None`: the worker exited successfully), in task order. Other commands
/// whose work is not a [`Job`] (the log replay of `riskfield realism`) use it.
pub fn run_tasks(
    out: &Path,
    tasks: &[PathBuf],
    worker: &WorkerCommand,
    jobs: usize,
    mut observe: impl FnMut(usize, Option<&str>),
) -> Result<Vec<Option<String>>, CosimError> {
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, Result<Option<String>, CosimError>)>();
    let mut results: Vec<Option<String>> = vec![None; tasks.len()];
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(tasks.len().max(1)) {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(task) = tasks.get(i) else { break };
                let log_path = task.with_extension("log");
                let run = || -> Result<Option<String>, CosimError> {
                    let log = std::fs::File::create(&log_path).map_err(|e| io_err(&log_path, e))?;
                    let status = Command::new(&worker.exe)
                        .args(&worker.args)
                        .envs(worker.env.iter().map(|(k, v)| (k, v)))
                        .arg(out)
                        .arg(task)
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .stderr(log)
                        .status()
                        .map_err(|e| io_err(&worker.exe, e))?;
                    if status.success() {
                        return Ok(None);
                    }
                    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
                    let last = log
                        .lines()
                        .rev()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("")
                        .trim()
                        .to_string();
                    Ok(Some(format!(
                        "worker failed ({status}){}{last}",
                        if last.is_empty() { "" } else { ": " }
                    )))
                };
                let _ = tx.send((i, run()));
            });
        }
        drop(tx);
        let mut first_err = None;
        for (i, r) in rx {
            match r {
                Ok(e) => {
                    observe(i, e.as_deref());
                    results[i] = e;
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    })?;
    Ok(results)
}

/// Reads every driver's result in plan order.
pub fn collect_results(out: &Path, plan: &[Job]) -> Result<Vec<DriverResult>, CosimError> {
    let mut v = Vec::new();
    for j in plan {
        for d in &j.drivers {
            v.push(planned_result(out, j, d).ok_or_else(|| {
                CosimError::Invalid(format!(
                    "no result for driver {} in {}",
                    d.id,
                    out.display()
                ))
            })?);
        }
    }
    Ok(v)
}

/// Column names of `summary.csv`, after which come `min_clearance_<k>` per obstacle.
/// `min_ttc`, `ttc_below_1_5s` and `max_drac` (SUMO's SSM device) are empty for a run without
/// the device (`--ssm`); with it, a driver in no conflict has `ttc_below_1_5s` 0 and the other
/// two empty.
pub const SUMMARY_COLUMNS: [&str; 67] = [
    "id",
    "model",
    "obstacle_term",
    "A",
    "B",
    "C",
    "D",
    "E",
    "F",
    "seed",
    "run",
    "status",
    "error",
    "finished",
    "time_to_finish",
    "driven_time",
    "distance",
    "sumo_collisions",
    "geometric_collisions",
    "sumo_ego_contacts",
    "collisions_obstacle",
    "collisions_vehicle",
    "collisions_ego",
    "collisions_obstacle_rear_end",
    "collisions_obstacle_front",
    "collisions_obstacle_side",
    "collisions_vehicle_rear_end",
    "collisions_vehicle_front",
    "collisions_vehicle_side",
    "collisions_ego_rear_end",
    "collisions_ego_front",
    "collisions_ego_side",
    "median_time_gap",
    "p05_time_gap",
    "following_steps",
    "min_ttc",
    "ttc_below_1_5s",
    "max_drac",
    "lane_departures",
    "lane_changes",
    "median_lane_change_time",
    "min_lane_change_time",
    "max_lane_change_lateral_speed",
    "max_lane_change_heading",
    "lane_departure_time",
    "max_lane_excursion",
    "road_departures",
    "road_departure_time",
    "sumo_offroad",
    "sumo_offroad_time",
    "min_clearance",
    "min_centre_clearance",
    "rms_lateral_offset",
    "mean_speed_error",
    "sdlp",
    "standstill_time",
    "overtakes",
    "max_follower_decel",
    "collisions_caused",
    "collisions_suffered",
    "emergency_brakes",
    "pull_outs",
    "max_position_error",
    "max_heading_error",
    "run_collision_records",
    "run_emergency_stops",
    "run_teleports",
];

fn min_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Aggregate figures over the drivers of a summary (errors excluded from means).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Drivers in the batch.
    pub drivers: usize,
    /// Drivers whose run failed.
    pub errors: usize,
    /// Drivers that finished the course.
    pub finished: usize,
    /// Drivers with at least one SUMO collision of any kind: with an obstacle, a SUMO
    /// vehicle or another ego of their run.
    pub with_sumo_collision: usize,
    /// Of `with_sumo_collision`, drivers with at least one contact with another ego.
    #[serde(default)]
    pub with_ego_contact: usize,
    /// Drivers with at least one geometric collision.
    pub with_geometric_collision: usize,
    /// Drivers with at least one road departure (footprint).
    pub with_road_departure: usize,
    /// Drivers SUMO saw off the road (lane id `""`) at least once.
    pub with_sumo_offroad: usize,
    /// Sum of SUMO collisions.
    pub sumo_collisions: u64,
    /// Sum of geometric collisions.
    pub geometric_collisions: u64,
    /// Sum of lane departures.
    pub lane_departures: u64,
    /// Sum of lane changes.
    #[serde(default)]
    pub lane_changes: u64,
    /// Mean lane departure time (s); `None` over nobody (every driver in error).
    pub mean_lane_departure_time: Option<f64>,
    /// Mean largest lane excursion (m).
    pub mean_max_lane_excursion: Option<f64>,
    /// Sum of road departures.
    pub road_departures: u64,
    /// Mean over drivers that had obstacles of their minimum clearance to any (m); `None`
    /// when no driver had an obstacle.
    pub mean_min_clearance: Option<f64>,
    /// Mean RMS lateral offset (m).
    pub mean_rms_lateral_offset: Option<f64>,
    /// Mean of mean |v - v_tgt| (m/s).
    pub mean_speed_error: Option<f64>,
    /// Mean time to finish of finishers (s); `None` when nobody finished.
    pub mean_time_to_finish: Option<f64>,
    /// Sum of SUMO emergency stops over runs.
    pub emergency_stops: u64,
    /// Sum of SUMO teleports over runs.
    pub teleports: u64,
    /// Drivers with SUMO's SSM measures (runs with `--ssm`).
    #[serde(default)]
    pub with_ssm: usize,
    /// Drivers with at least one conflict whose minimum TTC is below 1.5 s.
    #[serde(default)]
    pub with_ttc_below_1_5s: usize,
    /// Sum of conflicts with a minimum TTC below 1.5 s.
    #[serde(default)]
    pub ttc_below_1_5s: u64,
    /// Smallest TTC of any driver (s); `None` when none was defined.
    #[serde(default)]
    pub min_ttc: Option<f64>,
    /// Median over drivers with a defined TTC of their smallest TTC (s).
    #[serde(default)]
    pub median_min_ttc: Option<f64>,
    /// Largest DRAC of any driver (m/s²); `None` when none was defined.
    #[serde(default)]
    pub max_drac: Option<f64>,
    /// SUMO contacts by what was hit and how, summed over drivers.
    #[serde(default)]
    pub collisions: crate::metrics::CollisionCounts,
    /// Median over drivers that followed a leader of their median time gap (s).
    #[serde(default)]
    pub median_time_gap: Option<f64>,
    /// Smallest 5th-percentile time gap of any driver (s).
    #[serde(default)]
    pub min_p05_time_gap: Option<f64>,
    /// Mean time in the network (s).
    #[serde(default)]
    pub mean_driven_time: Option<f64>,
    /// Sum of overtakes (SUMO vehicles passed).
    #[serde(default)]
    pub overtakes: u64,
    /// Drivers that overtook at least once.
    #[serde(default)]
    pub with_overtake: usize,
    /// Sum of collisions the drivers caused (with SUMO's vehicles and obstacles).
    #[serde(default)]
    pub collisions_caused: u64,
    /// Sum of collisions the drivers suffered (hit by SUMO's vehicles).
    #[serde(default)]
    pub collisions_suffered: u64,
    /// Sum of the emergency-braking reflex's interventions.
    #[serde(default)]
    pub emergency_brakes: u64,
    /// Sum of the pull-outs round a body at rest ([`riskfield_model::Reaction::PullOut`]).
    #[serde(default)]
    pub pull_outs: u64,
    /// Hardest braking forced on a follower by any driver (m/s²); `None` when no driver ever
    /// had a follower.
    #[serde(default)]
    pub max_follower_decel: Option<f64>,
    /// Median over drivers that had a follower of their hardest forced braking (m/s²).
    #[serde(default)]
    pub median_max_follower_decel: Option<f64>,
    /// Median over drivers with an SDLP of their SDLP (m).
    #[serde(default)]
    pub median_sdlp: Option<f64>,
    /// Median over drivers that changed lanes of their median lane change's duration (s).
    #[serde(default)]
    pub median_lane_change_time: Option<f64>,
    /// Largest lateral speed of any driver's lane change (m/s).
    #[serde(default)]
    pub max_lane_change_lateral_speed: Option<f64>,
    /// Mean standstill time (s).
    #[serde(default)]
    pub mean_standstill_time: Option<f64>,
    /// Lane changes per vehicle-km; `None` over no distance.
    #[serde(default)]
    pub lane_changes_per_km: Option<f64>,
    /// Vehicle-km driven by the drivers without error: the exposure of the rates below.
    #[serde(default)]
    pub vehicle_km: f64,
    /// Each kind of event (collisions by what was hit, lane and road departures, SSM
    /// conflicts under 1.5 s TTC) as a share of drivers and a rate per vehicle-km, each with
    /// its 95 % interval (Wilson, exact Poisson).
    #[serde(default)]
    pub events: Vec<crate::intervals::EventRate>,
}

/// Aggregates results (means over drivers without error).
pub fn aggregate(results: &[DriverResult]) -> Aggregate {
    let ok: Vec<&DriverMetrics> = results.iter().filter_map(|r| r.metrics.as_ref()).collect();
    // A mean over nobody is `None`, not 0.
    let mean_of = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let mean =
        |f: &dyn Fn(&DriverMetrics) -> f64| mean_of(&ok.iter().map(|m| f(m)).collect::<Vec<f64>>());
    let clearances: Vec<f64> = ok
        .iter()
        .filter(|m| !m.min_clearance.is_empty())
        .map(|m| min_of(&m.min_clearance))
        .collect();
    let fin: Vec<f64> = ok.iter().filter_map(|m| m.time_to_finish).collect();
    let ssm: Vec<&crate::ssm::SsmMeasures> = ok.iter().filter_map(|m| m.ssm.as_ref()).collect();
    let mut ttcs: Vec<f64> = ssm.iter().filter_map(|s| s.min_ttc).collect();
    ttcs.sort_by(f64::total_cmp);
    let mut gaps: Vec<f64> = ok.iter().filter_map(|m| m.median_time_gap).collect();
    gaps.sort_by(f64::total_cmp);
    let mut collisions = crate::metrics::CollisionCounts::default();
    for m in &ok {
        let c = &m.collisions;
        for (sum, x) in [
            (&mut collisions.obstacle, &c.obstacle),
            (&mut collisions.vehicle, &c.vehicle),
            (&mut collisions.ego, &c.ego),
        ] {
            sum.rear_end += x.rear_end;
            sum.front += x.front;
            sum.side += x.side;
        }
    }
    let vehicle_km = ok.iter().map(|m| m.distance).sum::<f64>() / 1000.0;
    let mut decels: Vec<f64> = ok.iter().filter_map(|m| m.max_follower_decel).collect();
    decels.sort_by(f64::total_cmp);
    let mut sdlps: Vec<f64> = ok.iter().filter_map(|m| m.sdlp).collect();
    sdlps.sort_by(f64::total_cmp);
    let mut lc_times: Vec<f64> = ok
        .iter()
        .filter_map(|m| m.median_lane_change_time)
        .collect();
    lc_times.sort_by(f64::total_cmp);
    let lane_changes: u64 = ok.iter().map(|m| m.lane_changes as u64).sum();
    let mut runs = std::collections::BTreeMap::new();
    for r in results {
        if let Some(s) = &r.run_statistics {
            runs.insert(r.run.clone(), s.clone());
        }
    }
    Aggregate {
        drivers: results.len(),
        errors: results.len() - ok.len(),
        finished: ok.iter().filter(|m| m.finished).count(),
        with_sumo_collision: ok
            .iter()
            .filter(|m| m.sumo_collisions > 0 || m.sumo_ego_contacts > 0)
            .count(),
        with_ego_contact: ok.iter().filter(|m| m.sumo_ego_contacts > 0).count(),
        with_geometric_collision: ok.iter().filter(|m| m.geometric_collisions > 0).count(),
        with_road_departure: ok.iter().filter(|m| m.road_departures > 0).count(),
        with_sumo_offroad: ok.iter().filter(|m| m.sumo_offroad > 0).count(),
        sumo_collisions: ok.iter().map(|m| m.sumo_collisions as u64).sum(),
        geometric_collisions: ok.iter().map(|m| m.geometric_collisions as u64).sum(),
        lane_departures: ok.iter().map(|m| m.lane_departures as u64).sum(),
        lane_changes,
        mean_lane_departure_time: mean(&|m| m.lane_departure_time),
        mean_max_lane_excursion: mean(&|m| m.max_lane_excursion),
        road_departures: ok.iter().map(|m| m.road_departures as u64).sum(),
        mean_min_clearance: mean_of(&clearances),
        mean_rms_lateral_offset: mean(&|m| m.rms_lateral_offset),
        mean_speed_error: mean(&|m| m.mean_speed_error),
        mean_time_to_finish: mean_of(&fin),
        emergency_stops: runs.values().map(|s| s.emergency_stops).sum(),
        teleports: runs.values().map(|s| s.teleports).sum(),
        with_ssm: ssm.len(),
        with_ttc_below_1_5s: ssm.iter().filter(|s| s.ttc_below_1_5s > 0).count(),
        ttc_below_1_5s: ssm.iter().map(|s| s.ttc_below_1_5s as u64).sum(),
        min_ttc: ttcs.first().copied(),
        median_min_ttc: median_sorted(&ttcs),
        max_drac: ssm.iter().filter_map(|s| s.max_drac).reduce(f64::max),
        collisions,
        median_time_gap: median_sorted(&gaps),
        min_p05_time_gap: ok.iter().filter_map(|m| m.p05_time_gap).reduce(f64::min),
        mean_driven_time: mean(&|m| m.driven_time),
        overtakes: ok.iter().map(|m| m.overtakes as u64).sum(),
        with_overtake: ok.iter().filter(|m| m.overtakes > 0).count(),
        collisions_caused: ok.iter().map(|m| m.collisions_caused as u64).sum(),
        collisions_suffered: ok.iter().map(|m| m.collisions_suffered as u64).sum(),
        emergency_brakes: ok.iter().map(|m| m.emergency_brakes as u64).sum(),
        pull_outs: ok.iter().map(|m| m.pull_outs as u64).sum(),
        max_follower_decel: decels.last().copied(),
        median_max_follower_decel: median_sorted(&decels),
        median_sdlp: median_sorted(&sdlps),
        median_lane_change_time: median_sorted(&lc_times),
        max_lane_change_lateral_speed: ok
            .iter()
            .filter_map(|m| m.max_lane_change_lateral_speed)
            .reduce(f64::max),
        mean_standstill_time: mean(&|m| m.standstill_time),
        lane_changes_per_km: (vehicle_km > 0.0).then(|| lane_changes as f64 / vehicle_km),
        vehicle_km,
        events: event_rates(&ok, vehicle_km),
    }
}

/// The event figures of [`Aggregate::events`].
fn event_rates(ok: &[&DriverMetrics], vehicle_km: f64) -> Vec<crate::intervals::EventRate> {
    let n = ok.len() as u64;
    let event = |name: &str, count: &dyn Fn(&DriverMetrics) -> u64| {
        let counts: Vec<u64> = ok.iter().map(|m| count(m)).collect();
        crate::intervals::EventRate::new(
            name,
            counts.iter().filter(|&&c| c > 0).count() as u64,
            n,
            counts.iter().sum(),
            vehicle_km,
        )
    };
    let mut v = vec![
        event("collisions_obstacle", &|m| {
            m.collisions.obstacle.total() as u64
        }),
        event("collisions_vehicle", &|m| {
            m.collisions.vehicle.total() as u64
        }),
        event("collisions_ego", &|m| m.collisions.ego.total() as u64),
        event("collisions_caused", &|m| m.collisions_caused as u64),
        event("collisions_suffered", &|m| m.collisions_suffered as u64),
        event("emergency_brakes", &|m| m.emergency_brakes as u64),
        event("lane_departures", &|m| m.lane_departures as u64),
        event("road_departures", &|m| m.road_departures as u64),
    ];
    // Conflicts only over drivers SUMO's SSM device measured.
    let ssm: Vec<&DriverMetrics> = ok.iter().copied().filter(|m| m.ssm.is_some()).collect();
    if !ssm.is_empty() {
        let km = ssm.iter().map(|m| m.distance).sum::<f64>() / 1000.0;
        let counts: Vec<u64> = ssm
            .iter()
            .map(|m| m.ssm.as_ref().map_or(0, |s| s.ttc_below_1_5s as u64))
            .collect();
        v.push(crate::intervals::EventRate::new(
            "ttc_below_1_5s",
            counts.iter().filter(|&&c| c > 0).count() as u64,
            ssm.len() as u64,
            counts.iter().sum(),
            km,
        ));
    }
    v
}

/// The median of sorted values (the mean of the middle two for an even count).
fn median_sorted(v: &[f64]) -> Option<f64> {
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// The summary file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Aggregate figures.
    pub aggregate: Aggregate,
    /// One result per driver, in plan order.
    pub drivers: Vec<DriverResult>,
}

/// Writes `summary.json` and `summary.csv` into `out`.
pub fn write_summary(out: &Path, results: &[DriverResult]) -> Result<Summary, CosimError> {
    let summary = Summary {
        aggregate: aggregate(results),
        drivers: results.to_vec(),
    };
    write_atomic(
        &out.join("summary.json"),
        &serde_json::to_vec_pretty(&summary).expect("summary serialises"),
    )?;
    let n_obs = results
        .iter()
        .filter_map(|r| r.metrics.as_ref())
        .map(|m| m.min_clearance.len())
        .max()
        .unwrap_or(0);
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = SUMMARY_COLUMNS.iter().map(|s| s.to_string()).collect();
    header.extend((1..=n_obs).map(|k| format!("min_clearance_{k}")));
    w.write_record(&header).expect("in-memory CSV");
    // Debug formatting: shortest exact round trip, exponent for very large or small values.
    let f = |x: f64| format!("{x:?}");
    for r in results {
        let mut p: Vec<String> = r.params.iter().flatten().copied().map(f).collect();
        p.resize(6, String::new());
        let mut row = vec![
            r.id.clone(),
            r.model.clone(),
            r.obstacle_term.clone().unwrap_or_default(),
        ];
        row.extend(p);
        row.push(r.seed.to_string());
        row.push(r.run.clone());
        row.push(if r.error.is_some() {
            "error".into()
        } else {
            "ok".into()
        });
        row.push(r.error.clone().unwrap_or_default());
        let stats = r.run_statistics.clone().unwrap_or_default();
        match &r.metrics {
            Some(m) => {
                row.extend([
                    m.finished.to_string(),
                    m.time_to_finish.map(f).unwrap_or_default(),
                    f(m.driven_time),
                    f(m.distance),
                    m.sumo_collisions.to_string(),
                    m.geometric_collisions.to_string(),
                    m.sumo_ego_contacts.to_string(),
                    m.collisions.obstacle.total().to_string(),
                    m.collisions.vehicle.total().to_string(),
                    m.collisions.ego.total().to_string(),
                    m.collisions.obstacle.rear_end.to_string(),
                    m.collisions.obstacle.front.to_string(),
                    m.collisions.obstacle.side.to_string(),
                    m.collisions.vehicle.rear_end.to_string(),
                    m.collisions.vehicle.front.to_string(),
                    m.collisions.vehicle.side.to_string(),
                    m.collisions.ego.rear_end.to_string(),
                    m.collisions.ego.front.to_string(),
                    m.collisions.ego.side.to_string(),
                    m.median_time_gap.map(f).unwrap_or_default(),
                    m.p05_time_gap.map(f).unwrap_or_default(),
                    m.following_steps.to_string(),
                    m.ssm
                        .as_ref()
                        .and_then(|x| x.min_ttc)
                        .map(f)
                        .unwrap_or_default(),
                    m.ssm
                        .as_ref()
                        .map(|x| x.ttc_below_1_5s.to_string())
                        .unwrap_or_default(),
                    m.ssm
                        .as_ref()
                        .and_then(|x| x.max_drac)
                        .map(f)
                        .unwrap_or_default(),
                    m.lane_departures.to_string(),
                    m.lane_changes.to_string(),
                    m.median_lane_change_time.map(f).unwrap_or_default(),
                    m.min_lane_change_time.map(f).unwrap_or_default(),
                    m.max_lane_change_lateral_speed.map(f).unwrap_or_default(),
                    m.max_lane_change_heading.map(f).unwrap_or_default(),
                    f(m.lane_departure_time),
                    f(m.max_lane_excursion),
                    m.road_departures.to_string(),
                    f(m.road_departure_time),
                    m.sumo_offroad.to_string(),
                    f(m.sumo_offroad_time),
                    // Empty without obstacles (no clearance to anything), not `inf`.
                    if m.min_clearance.is_empty() {
                        String::new()
                    } else {
                        f(min_of(&m.min_clearance))
                    },
                    if m.min_centre_clearance.is_empty() {
                        String::new()
                    } else {
                        f(min_of(&m.min_centre_clearance))
                    },
                    f(m.rms_lateral_offset),
                    f(m.mean_speed_error),
                    m.sdlp.map(f).unwrap_or_default(),
                    f(m.standstill_time),
                    m.overtakes.to_string(),
                    m.max_follower_decel.map(f).unwrap_or_default(),
                    m.collisions_caused.to_string(),
                    m.collisions_suffered.to_string(),
                    m.emergency_brakes.to_string(),
                    m.pull_outs.to_string(),
                    f(m.max_position_error),
                    f(m.max_heading_error),
                    stats.collisions.to_string(),
                    stats.emergency_stops.to_string(),
                    stats.teleports.to_string(),
                ]);
                row.extend(
                    (0..n_obs).map(|k| m.min_clearance.get(k).copied().map(f).unwrap_or_default()),
                );
            }
            None => row.extend(std::iter::repeat_n(
                String::new(),
                SUMMARY_COLUMNS.len() - 13 + n_obs,
            )),
        }
        w.write_record(&row).expect("in-memory CSV");
    }
    let bytes = w.into_inner().expect("in-memory CSV");
    write_atomic(&out.join("summary.csv"), &bytes)?;
    Ok(summary)
}

/// Splits drivers into jobs of at most `per_run` drivers each (run ids `run-00000`, ...).
/// The split depends only on the driver order and `per_run`, never on the worker count.
pub fn plan_jobs(
    drivers: &[DriverSpec],
    per_run: usize,
    mut make: impl FnMut(String, Vec<DriverSpec>) -> Job,
) -> Vec<Job> {
    drivers
        .chunks(per_run.max(1))
        .enumerate()
        .map(|(i, c)| make(format!("run-{i:05}"), c.to_vec()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_file_of_nul_bytes_or_over_the_cap_is_no_result() {
        let d = tempfile::tempdir().unwrap();
        let r = result("d00000", "run-00000", 0, 0, 0);
        let path = driver_path(d.path(), "d00000");
        write_atomic(&path, &serde_json::to_vec(&r).unwrap()).unwrap();
        assert!(read_result(d.path(), "d00000").is_some());
        std::fs::write(&path, [0u8; 4096]).unwrap();
        assert!(read_result(d.path(), "d00000").is_none());
        // Past MAX_RESULT: refused after reading the cap, not read whole.
        let mut big = serde_json::to_vec(&r).unwrap();
        big.pop();
        big.extend(std::iter::repeat_n(b' ', crate::MAX_RESULT as usize));
        big.push(b'}');
        std::fs::write(&path, &big).unwrap();
        assert!(serde_json::from_slice::<DriverResult>(&big).is_ok());
        assert!(read_result(d.path(), "d00000").is_none());
    }
    use crate::MetricsTracker;
    use riskfield_model::CourseFile;

    fn result(id: &str, run: &str, sumo: u32, geo_hits: usize, ego_contacts: u64) -> DriverResult {
        let c = Course::new(CourseFile::new(
            vec![[0.0, 0.0], [200.0, 0.0]],
            vec![[100.0, 0.0]],
        ))
        .unwrap();
        let mut t = MetricsTracker::new(&c, 4.5, 1.8, 0.1, (4.5, 1.5));
        for k in 0..90 {
            let x = if geo_hits > 0 {
                5.0 + 2.0 * k as f64
            } else {
                5.0
            };
            t.observe(&c, k as f64 * 0.1, x, 0.0, 0.0, 20.0, true);
        }
        for s in 0..sumo {
            t.sumo_contact(&format!("tire{s}"), false, 1);
        }
        for s in 0..ego_contacts {
            t.sumo_contact(&format!("other{s}"), true, 10 * s + 5);
        }
        DriverResult {
            id: id.into(),
            model: "riskfield".into(),
            obstacle_term: Some("paper".into()),
            params: Some(vec![1.0, 2.0, 3.0, 4.0, 5.0]),
            seed: 1,
            run: run.into(),
            metrics: Some(t.metrics()),
            run_statistics: Some(SumoStatistics {
                collisions: 2,
                ..Default::default()
            }),
            error: None,
            retry: false,
        }
    }

    #[test]
    fn no_solo_rerun_for_meeting_an_ego() {
        assert!(!needs_solo(&result("a", "run-0", 1, 1, 3)));
        assert!(!needs_solo(&result("a", "run-0", 0, 1, 0)));
        assert!(
            !needs_solo(&result("a", "run-0", 0, 1, 2)),
            "an ego-ego contact is a collision of the run, not a reason to drive again"
        );
        let mut r = result("a", "run-0", 0, 1, 2);
        let a = aggregate(std::slice::from_ref(&r));
        assert_eq!(
            (a.with_sumo_collision, a.with_ego_contact),
            (1, 1),
            "the headline counts ego-ego contacts"
        );
        r.metrics = None;
        r.error = Some("worker failed (signal: 6 (SIGABRT))".into());
        assert!(needs_solo(&r), "a crash is");
    }

    #[test]
    fn a_solo_rerun_keeps_the_scenario_seed_and_departure() {
        let mut sumo = SumoSetup::new("scenario.sumocfg");
        sumo.seed = 77;
        let mut ego = EgoSetup::default();
        (ego.depart.time, ego.depart.spacing) = (12.0, 3.0);
        ego.depart.routes = vec!["a".into(), "b".into()];
        let drivers: Vec<DriverSpec> = (0..3)
            .map(|i| DriverSpec {
                id: format!("d{i}"),
                params: vec![1.0; 6],
                seed: i,
                speed_factor: None,
            })
            .collect();
        let job = Job {
            run: "run-00004".into(),
            driving: Driving::Riskfield,
            drivers: drivers.clone(),
            sumo,
            ego,
            course: "c.json".into(),
            lanes: Vec::new(),
            road: None,
        };
        for k in 0..3 {
            let solo = solo_job(&job, k);
            assert_eq!(
                (solo.run.as_str(), solo.drivers.as_slice()),
                (format!("solo-d{k}").as_str(), &drivers[k..=k])
            );
            assert_eq!(solo.sumo, job.sumo, "same config, seed and outputs");
            assert_eq!(
                solo.ego.departure(0),
                job.ego.departure(k),
                "driver {k} departs as before"
            );
            assert_eq!(
                (
                    solo.ego.depart.lane,
                    solo.ego.depart.pos,
                    solo.ego.depart.speed
                ),
                (
                    job.ego.depart.lane,
                    job.ego.depart.pos,
                    job.ego.depart.speed
                )
            );
        }
    }

    /// A finished batch in `dir`: its plan (course in the folder) and every driver's result.
    fn finished_batch(dir: &Path) -> Vec<Job> {
        let plan = vec![Job {
            run: "run-0".into(),
            driving: Driving::Riskfield,
            drivers: vec![DriverSpec {
                id: "a".into(),
                params: vec![1.0, 2.0, 3.0, 4.0, 5.0],
                seed: 1,
                speed_factor: None,
            }],
            sumo: SumoSetup::new("/scenarios/x.sumocfg"),
            ego: EgoSetup::default(),
            course: dir.join("course.json"),
            lanes: vec![dir.join("lane-0.json"), dir.join("lane-1.json")],
            road: None,
        }];
        write_atomic(
            &driver_path(dir, "a"),
            &serde_json::to_vec_pretty(&result("a", "run-0", 0, 0, 0)).unwrap(),
        )
        .unwrap();
        plan
    }

    #[test]
    fn a_moved_output_folder_resumes_and_old_absolute_plans_still_do() {
        let worker = WorkerCommand {
            exe: "/nonexistent".into(),
            args: Vec::new(),
            env: Vec::new(),
        };
        let root = tempfile::tempdir().unwrap();
        let (a, b) = (root.path().join("a"), root.path().join("b"));
        std::fs::create_dir_all(&a).unwrap();
        run_batch(&a, &finished_batch(&a), &worker, 1, |_| {}).unwrap();
        let text = std::fs::read_to_string(a.join("plan.json")).unwrap();
        assert!(
            text.contains("\"course\": \"course.json\"")
                && !text.contains(&a.display().to_string()),
            "{text}"
        );
        // Moved: the same batch asked for in the new place resumes (nothing left to run).
        std::fs::rename(&a, &b).unwrap();
        assert_eq!(
            run_batch(&b, &finished_batch(&b), &worker, 1, |_| {})
                .unwrap()
                .len(),
            1
        );
        // A plan written with absolute paths (before) is the same batch in its own folder.
        let old = serde_json::to_vec_pretty(&finished_batch(&b)).unwrap();
        std::fs::write(b.join("plan.json"), old).unwrap();
        assert_eq!(
            run_batch(&b, &finished_batch(&b), &worker, 1, |_| {})
                .unwrap()
                .len(),
            1
        );
        // Another batch is still refused.
        let mut other = finished_batch(&b);
        other[0].sumo.seed = 99;
        let e = run_batch(&b, &other, &worker, 1, |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("different batch"), "{e}");
    }

    #[test]
    fn summary_rows_match_the_header_and_errors_leave_metrics_empty() {
        let dir = tempfile::tempdir().unwrap();
        let mut failed = result("b", "run-1", 0, 0, 0);
        failed.metrics = None;
        failed.error = Some("SUMO error in start: boom".into());
        let s = write_summary(dir.path(), &[result("a", "run-0", 1, 1, 0), failed]).unwrap();
        assert_eq!(
            (
                s.aggregate.drivers,
                s.aggregate.errors,
                s.aggregate.with_sumo_collision
            ),
            (2, 1, 1)
        );
        let text = std::fs::read_to_string(dir.path().join("summary.csv")).unwrap();
        let mut rdr = csv::Reader::from_reader(text.as_bytes());
        let header = rdr.headers().unwrap().clone();
        assert_eq!(header.len(), SUMMARY_COLUMNS.len() + 1);
        let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
        assert!(rows.iter().all(|r| r.len() == header.len()));
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        assert_eq!(&rows[1][col("status")], "error");
        assert_eq!(&rows[0][col("sumo_collisions")], "1");
        assert_eq!(&rows[1][col("sumo_collisions")], "");
        let back: Summary = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("summary.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn ssm_columns_are_empty_without_the_device_and_aggregate_with_it() {
        use crate::ssm::SsmMeasures;
        let dir = tempfile::tempdir().unwrap();
        let with = |id: &str, ssm: SsmMeasures| {
            let mut r = result(id, "run-0", 0, 0, 0);
            r.metrics.as_mut().unwrap().ssm = Some(ssm);
            r
        };
        let rs = [
            result("plain", "run-0", 0, 0, 0),
            with(
                "close",
                SsmMeasures {
                    conflicts: 2,
                    min_ttc: Some(0.8),
                    ttc_below_1_5s: 1,
                    max_drac: Some(5.5),
                    artefacts: 0,
                },
            ),
            with("none", SsmMeasures::default()),
            with(
                "far",
                SsmMeasures {
                    conflicts: 1,
                    min_ttc: Some(2.4),
                    ttc_below_1_5s: 0,
                    max_drac: None,
                    artefacts: 0,
                },
            ),
        ];
        let s = write_summary(dir.path(), &rs).unwrap();
        let text = std::fs::read_to_string(dir.path().join("summary.csv")).unwrap();
        let mut rdr = csv::Reader::from_reader(text.as_bytes());
        let header = rdr.headers().unwrap().clone();
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
        let cells = |i: usize| {
            [
                &rows[i][col("min_ttc")],
                &rows[i][col("ttc_below_1_5s")],
                &rows[i][col("max_drac")],
            ]
            .map(str::to_owned)
        };
        assert_eq!(cells(0), ["", "", ""]);
        assert_eq!(cells(1), ["0.8", "1", "5.5"]);
        assert_eq!(cells(2), ["", "0", ""]);
        assert_eq!(cells(3), ["2.4", "0", ""]);
        let a = &s.aggregate;
        assert_eq!(
            (a.with_ssm, a.with_ttc_below_1_5s, a.ttc_below_1_5s),
            (3, 1, 1)
        );
        assert_eq!(
            (a.min_ttc, a.median_min_ttc, a.max_drac),
            (Some(0.8), Some(1.6), Some(5.5))
        );
        let none = aggregate(&rs[..1]);
        assert_eq!(
            (
                none.with_ssm,
                none.min_ttc,
                none.median_min_ttc,
                none.max_drac
            ),
            (0, None, None, None)
        );
    }

    #[test]
    fn crashes_are_retried_and_reported_errors_kept() {
        let mut r = result("a", "run-00000", 0, 0, 0);
        assert!(!r.retryable());
        r.metrics = None;
        r.error = Some("worker failed (exit status: 1): Error: vehicle 'tire0' exists".into());
        assert!(
            !r.retryable(),
            "an error the worker reported is deterministic"
        );
        r.retry = true;
        assert!(r.retryable());
        // Written before the flag: recognised by the message.
        r.retry = false;
        r.error = Some("worker failed (signal: 9 (SIGKILL))".into());
        assert!(r.retryable());
        let json = serde_json::to_string(&result("a", "r", 0, 0, 0)).unwrap();
        assert!(!json.contains("retry"), "{json}");
        r.error = Some("worker failed (signal: 15 (SIGTERM)): ".into());
        assert!(r.retryable() && !r.crashed());
    }

    #[test]
    fn a_crash_of_the_worker_itself_is_kept_and_isolated() {
        let mut r = result("a", "run-00000", 0, 0, 0);
        r.metrics = None;
        r.error = Some("worker failed (signal: 6 (SIGABRT)): riskfield: ./src/microsim/MSVehicle.cpp:4649: Assertion failed.".into());
        assert!(!r.retryable(), "an assertion in SUMO reproduces");
        assert!(r.crashed());
        assert!(
            needs_solo(&r),
            "its run's other egos are driven again alone"
        );
        r.run = "solo-a".into();
        assert!(!needs_solo(&r), "already alone");
        assert_eq!(
            signal_of_message("worker failed (signal: 11 (SIGSEGV))"),
            Some(11)
        );
        assert_eq!(signal_of_message("worker failed (exit status: 1): x"), None);
    }

    #[test]
    fn atomic_write_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x").join("r.json");
        write_atomic(&p, b"{}").unwrap();
        write_atomic(&p, b"[1]").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"[1]");
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
    }
}
