//! The data of one fit, from a driving log (with its course and, under `path`, the road
//! users of `--others`) or from SUMO FCD of one vehicle (with the scenario's course, sizes
//! and, under `path`, every other vehicle of the file as a road user): what `riskfield fit`
//! and the Python package's `riskfield.fit` read, in one place.
//!
//! The caller resolves what only it knows: the run's `job.json` beside an FCD file (the
//! co-simulation's type, one layer up, read into [`RunCars`]), and the words of its own
//! options in messages ([`LoadError::Missing`] says what was missing, the caller names its
//! option).

use std::path::{Path, PathBuf};

use riskfield_model::{read_log, LogRow, Traffic};
use serde_json::{json, Value};

use crate::error::FitError;
use crate::fcd::{
    read_fcd, read_fcd_tracks, road_users_from_fcd, track_to_rows, vehicle_length, vtype_sizes,
    SUMO_DEFAULT_WIDTH,
};

/// A car that a run drove: its vType and size as the run used them.
#[derive(Debug, Clone, PartialEq)]
pub struct RunCar {
    /// SUMO vType id.
    pub vtype: String,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

/// A lookup of a run's car by vehicle id.
pub type CarLookup<'a> = Box<dyn Fn(&str) -> Option<RunCar> + 'a>;

/// The cars of the run that wrote an FCD file (its `job.json`): the file and a lookup by
/// vehicle id.
pub struct RunCars<'a> {
    /// The job file (reported in `"source"`).
    pub path: PathBuf,
    /// The car of a vehicle id, if the run drove it.
    pub car: CarLookup<'a>,
}

/// Where the data come from.
pub enum DataSource<'a> {
    /// A driving log on a course, with road users from a CSV (`path` only).
    Log {
        /// The log (CSV `t,x,y,v,psi[,u1,u2]`).
        log: &'a Path,
        /// The course file.
        course: Option<&'a Path>,
        /// Road users (CSV `t,id,x,y,psi,v,length,width`).
        others: Option<&'a Path>,
    },
    /// SUMO FCD of one vehicle.
    Fcd {
        /// The FCD file.
        fcd: &'a Path,
        /// The vehicle to fit.
        vehicle: &'a str,
        /// The course file (default: the scenario's).
        course: Option<&'a Path>,
        /// The scenario folder (vType sizes, course).
        scenario: Option<&'a Path>,
        /// The car's length, overriding the job's and the vType's.
        vehicle_length: Option<f64>,
        /// The run's cars, from its job.json, if there is one.
        run: Option<RunCars<'a>>,
    },
}

/// What a source lacked; the caller names its own option.
#[derive(Debug, Clone, PartialEq)]
pub enum Missing {
    /// A log without a course.
    LogCourse,
    /// FCD without a scenario or a course.
    FcdCourse,
    /// FCD without a scenario, a job or a length to place the car centre.
    FcdLength,
    /// A given length that is not a positive number.
    BadLength(f64),
    /// A scenario folder without `course.json` or a single `*.course.json`.
    NoCourseIn(PathBuf),
    /// A scenario folder with several `*.course.json`.
    SeveralCoursesIn(PathBuf),
}

/// Why the data could not be loaded.
#[derive(Debug)]
pub enum LoadError {
    /// Something the caller's options must give.
    Missing(Missing),
    /// A file was bad.
    Fit(FitError),
}

impl From<FitError> for LoadError {
    fn from(e: FitError) -> Self {
        LoadError::Fit(e)
    }
}

/// The data of a fit.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The fitted vehicle's rows (car centre, math heading).
    pub rows: Vec<LogRow>,
    /// The `"source"` object of fit.json.
    pub source: Value,
    /// The course file.
    pub course: PathBuf,
    /// The name used in messages (the file).
    pub name: String,
    /// The car's length and width when the data give them (FCD under `path`).
    pub car: Option<(f64, f64)>,
    /// The road users (`path`).
    pub traffic: Option<Traffic>,
    /// The fitted vehicle's own track among them.
    pub skip: Option<String>,
}

/// The course file of a scenario folder: `course.json` or the only `*.course.json`.
pub fn scenario_course(dir: &Path) -> Result<PathBuf, LoadError> {
    let plain = dir.join("course.json");
    if plain.is_file() {
        return Ok(plain);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| FitError::File {
            path: dir.into(),
            what: e.to_string(),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(".course.json"))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(LoadError::Missing(Missing::NoCourseIn(dir.into()))),
        _ => Err(LoadError::Missing(Missing::SeveralCoursesIn(dir.into()))),
    }
}

/// Reads the data of a fit; `path`: a `path` fit, which takes the road users.
pub fn load(src: DataSource<'_>, path: bool) -> Result<Loaded, LoadError> {
    match src {
        DataSource::Fcd {
            fcd,
            vehicle,
            course,
            scenario,
            vehicle_length: given_length,
            run,
        } => {
            let course = match (course, scenario) {
                (Some(c), _) => c.to_path_buf(),
                (None, Some(d)) => scenario_course(d)?,
                (None, None) => return Err(LoadError::Missing(Missing::FcdCourse)),
            };
            let mut track = read_fcd(fcd, vehicle)?;
            // The FCD of `riskfield sumo run` need not carry the vehicles' `type` (the
            // scenario's `fcd-output.attributes` decides), but the run's job.json beside it
            // names the type and size of every car the run drove.
            let driven = |id: &str| run.as_ref().and_then(|r| (r.car)(id));
            let own = driven(vehicle);
            if let Some(v) = &own {
                track.vtype.get_or_insert_with(|| v.vtype.clone());
            }
            let length = match (given_length, &own, scenario) {
                (Some(l), _, _) => {
                    if !(l.is_finite() && l > 0.0) {
                        return Err(LoadError::Missing(Missing::BadLength(l)));
                    }
                    l
                }
                (None, Some(v), _) => v.length,
                (None, None, Some(d)) => vehicle_length(d, track.vtype.as_deref(), vehicle)?,
                (None, None, None) => return Err(LoadError::Missing(Missing::FcdLength)),
            };
            let rows = track_to_rows(&track, length);
            let mut source = json!({"fcd": fcd, "vehicle": vehicle, "vehicle_type": track.vtype, "vehicle_length": length});
            if let (Some(r), Some(_)) = (&run, &own) {
                source["job"] = json!(r.path);
            }
            let (mut car, mut traffic) = (None, None);
            if path {
                let mut sizes = match scenario {
                    Some(d) => vtype_sizes(d)?,
                    None => Vec::new(),
                };
                let mut tracks = read_fcd_tracks(fcd)?;
                // The job's cars first: their size is the one the run used.
                let mut from_job: Vec<(String, f64, f64)> = Vec::new();
                for t in &mut tracks {
                    if let Some(v) = driven(&t.vehicle) {
                        let ty = t.vtype.get_or_insert_with(|| v.vtype.clone()).clone();
                        if !from_job.iter().any(|(id, _, _)| *id == ty) {
                            from_job.push((ty, v.length, v.width));
                        }
                    }
                }
                from_job.append(&mut sizes);
                let sizes = from_job;
                let ty = track.vtype.as_deref().unwrap_or("DEFAULT_VEHTYPE");
                let width = own.as_ref().map(|v| v.width).unwrap_or_else(|| {
                    sizes
                        .iter()
                        .find(|(id, _, _)| id == ty)
                        .map_or(SUMO_DEFAULT_WIDTH, |s| s.2)
                });
                car = Some((length, width));
                let (tr, sum) = road_users_from_fcd(&tracks, vehicle, &sizes)?;
                source["road_users"] = json!(sum.road_users);
                source["static_vehicles_left_out"] = json!(sum.static_vehicles);
                source["road_users_of_default_size"] = json!(sum.default_size);
                traffic = Some(tr);
            }
            Ok(Loaded {
                rows,
                source,
                course,
                name: fcd.display().to_string(),
                car,
                traffic,
                skip: Some(vehicle.to_string()),
            })
        }
        DataSource::Log {
            log,
            course,
            others,
        } => {
            let Some(course) = course else {
                return Err(LoadError::Missing(Missing::LogCourse));
            };
            let rows = read_log(log).map_err(FitError::from)?;
            let mut source = json!({"log": log});
            let traffic = match others {
                Some(p) => {
                    let t = Traffic::load(p).map_err(FitError::from)?;
                    source["others"] = json!(p);
                    source["road_users"] =
                        json!(t.tracks().iter().map(|t| t.id.clone()).collect::<Vec<_>>());
                    Some(t)
                }
                None => None,
            };
            Ok(Loaded {
                rows,
                source,
                course: course.to_path_buf(),
                name: log.display().to_string(),
                car: None,
                traffic,
                skip: None,
            })
        }
    }
}
