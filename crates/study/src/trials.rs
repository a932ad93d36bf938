//! Whole-course trials: driving logs, how they are recorded, and which ones collided.
//!
//! ## The model engine
//! A driver with weights A..E drives the course by the paper's Algorithm 1: every
//! `decision_dt` seconds (0.1 s by default, the co-simulation's step) it draws a control from
//! `P(u | x)` and holds it. The state between decisions follows the unicycle exactly, so the
//! log is the true continuous trajectory sampled at `rate` Hz (60 Hz, the paper's simulator
//! rate), not an interpolation. A trial ends when the car reaches the end of the centre line
//! (within 5 m) or after `max_time` seconds.
//!
//! ## Measurement noise
//! Each logged `x` and `y` gets independent Gaussian noise of standard deviation `pos_sd`
//! (m) and each `psi` of `heading_sd` (rad), drawn from a seeded ChaCha8 stream; `t` and `v`
//! are logged exactly. The logs carry no `u1, u2` columns, like the paper's data (position,
//! velocity, heading at 60 Hz): the fit derives the controls from the states.
//!
//! ## Collisions
//! The evaluation drops trials "where the driver collided with an obstacle". The model's
//! driver is a point (the paper's `obstacleDistance` is measured from the reference point),
//! and with the paper's kernel width `d_o = 0.3 m` the preview state passes a tire within one
//! or two decisions, so the model's drivers move aside by only tenths of a metre: a 1.8 m
//! wide car body would touch every tire. A trial therefore *collides* as the paper's point
//! car does: when its reference point comes within `d_o / 2` of an obstacle centre, the path
//! between logged rows taken as straight segments ([`first_collision`] with a zero-size car). Whether
//! the car's rectangle (`car_length` x `car_width`) touched a tire is recorded beside it
//! (`car_contact`).

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use riskfield_model::features::rect_point_distance;
use riskfield_model::{
    propagate, ControlGrid, Course, LogRow, Model, ObstacleTerm, RiskParams, Sampler, State,
    Workspace,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

use crate::{mix_seed, Result, StudyError};

/// Gaussian measurement noise on logged positions and headings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// Standard deviation of x and y (m).
    pub pos_sd: f64,
    /// Standard deviation of psi (rad).
    pub heading_sd: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            pos_sd: 0.02,
            heading_sd: 0.002,
        }
    }
}

impl std::str::FromStr for Noise {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| format!("noise {s:?}: expected POS_SD,HEADING_SD (two numbers)"))?;
        if v.len() != 2 || v.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(format!(
                "noise {s:?}: expected two finite, non-negative numbers POS_SD,HEADING_SD"
            ));
        }
        // Noise a log can hold (1e308 once wrote positions of inf).
        if v[0] > 100.0 || v[1] > std::f64::consts::PI {
            return Err(format!(
                "noise {s:?}: POS_SD at most 100 m and HEADING_SD at most pi rad"
            ));
        }
        Ok(Noise {
            pos_sd: v[0],
            heading_sd: v[1],
        })
    }
}

/// How model-engine trials are made.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialOptions {
    /// Seconds between the driver's decisions.
    pub decision_dt: f64,
    /// Logging rate (Hz).
    pub rate: f64,
    /// Measurement noise.
    pub noise: Noise,
    /// Preview time of the drivers (s).
    pub preview: f64,
    /// Obstacle term of the drivers.
    pub obstacle_term: ObstacleTerm,
    /// Give up after this long (s).
    pub max_time: f64,
    /// Car length for the `car_contact` check (m).
    pub car_length: f64,
    /// Car width for the `car_contact` check (m).
    pub car_width: f64,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions {
            decision_dt: 0.1,
            rate: 60.0,
            noise: Noise::default(),
            preview: 1.2,
            obstacle_term: ObstacleTerm::Paper,
            max_time: 600.0,
            car_length: 4.5,
            car_width: 1.8,
        }
    }
}

/// One driver of a study: an id, weights and how many trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Driver {
    /// Driver id, e.g. `d0`.
    pub id: String,
    /// Weights A..E.
    pub params: [f64; 5],
}

/// One trial of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialEntry {
    /// Trial id (the log's file stem), e.g. `d0-t1`.
    pub id: String,
    /// Driver id.
    pub driver: String,
    /// Trial number of the driver (1-based).
    pub trial: usize,
    /// Who drove: `riskfield` (weights known) or a SUMO model such as `sl2015`.
    pub model: String,
    /// Weights A..E of the driver, when known.
    pub params: Option<[f64; 5]>,
    /// Seed of the trial's random stream.
    pub seed: u64,
    /// The log file, relative to the manifest's folder.
    pub file: String,
    /// Whether the car touched an obstacle.
    pub collision: bool,
    /// Which obstacle (course file index) it touched first.
    pub collided_obstacle: Option<usize>,
    /// Whether the car's rectangle touched an obstacle (recorded, not used to filter).
    pub car_contact: bool,
    /// Logged duration (s).
    pub duration: f64,
    /// Whether the car reached the end of the course.
    pub finished: bool,
}

/// `trials.json`: how the trials were made, and the trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// `model` or `sumo`.
    pub engine: String,
    /// Seed the whole set derives from.
    pub seed: u64,
    /// Logging rate (Hz).
    pub rate: f64,
    /// Measurement noise.
    pub noise: Noise,
    /// Seconds between decisions (model engine) or SUMO steps.
    pub decision_dt: f64,
    /// Preview time of risk-field drivers (s).
    pub preview: f64,
    /// Obstacle term of risk-field drivers.
    pub obstacle_term: String,
    /// Car length and width of the `car_contact` check (m).
    pub car: [f64; 2],
    /// Where the drivers' weights came from (`paper` or a file).
    pub distribution: String,
    /// The trials.
    pub trials: Vec<TrialEntry>,
}

impl Manifest {
    /// Reads `DIR/trials.json`, if there is one.
    pub fn read(dir: &Path) -> Result<Option<Manifest>> {
        let path = dir.join("trials.json");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(StudyError::io(&path, e)),
        };
        serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(&text))
            .map(Some)
            .map_err(|e| StudyError::Parse {
                path,
                line: e.line(),
                message: format!("not a trial manifest: {e}"),
            })
    }

    /// Writes `DIR/trials.json`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("manifest serialises") + "\n";
        crate::write_file(&dir.join("trials.json"), text)
    }
}

/// Name of an obstacle term for manifests.
pub fn term_name(t: ObstacleTerm) -> String {
    match t {
        ObstacleTerm::Paper => "paper".into(),
        ObstacleTerm::Footprint { length, width } => format!("footprint {length}x{width}"),
    }
}

/// Drives the whole course from its start (Algorithm 1). Returns one row per decision, with
/// the control drawn there, and whether the end was reached.
pub fn drive_course(model: &Model, dt: f64, max_time: f64, seed: u64) -> (Vec<LogRow>, bool) {
    let course = model.field().course().clone();
    let start = riskfield_model::default_start(&course);
    let end = course.length() - 5.0;
    let controls = model.field().grid().controls();
    let mut sampler = Sampler::new(seed);
    let mut ws = Workspace::default();
    let mut rows = Vec::new();
    let mut state = start;
    let steps = (max_time / dt).ceil() as usize;
    for s in 0..=steps {
        let u = controls[sampler.sample(model.decide(&state, &mut ws))];
        rows.push(LogRow {
            t: s as f64 * dt,
            state,
            control: Some(u),
        });
        if course.station(state.x, state.y) >= end {
            return (rows, true);
        }
        state = propagate(&state, u, dt);
    }
    (rows, false)
}

/// The continuous trajectory of decision rows (each holding its control for `dt`) sampled at
/// `rate` Hz, without controls.
pub fn sample_decisions(decisions: &[LogRow], dt: f64, rate: f64) -> Vec<LogRow> {
    let Some(last) = decisions.last() else {
        return Vec::new();
    };
    let t_end = last.t;
    let n = (t_end * rate + 1e-9).floor() as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 / rate;
            let i = ((t / dt + 1e-9).floor() as usize).min(decisions.len() - 1);
            let d = &decisions[i];
            let h = t - d.t;
            let state = match d.control {
                Some(u) if h > 0.0 => propagate(&d.state, u, h),
                _ => d.state,
            };
            LogRow {
                t,
                state,
                control: None,
            }
        })
        .collect()
}

/// Linear interpolation of a log (headings unwrapped) at `rate` Hz from its first to its last
/// time; for logs from other sources such as SUMO's FCD at its step length.
pub fn resample(rows: &[LogRow], rate: f64) -> Vec<LogRow> {
    if rows.len() < 2 {
        return rows
            .iter()
            .map(|r| LogRow {
                control: None,
                ..*r
            })
            .collect();
    }
    let (t0, t1) = (rows[0].t, rows[rows.len() - 1].t);
    let n = ((t1 - t0) * rate + 1e-9).floor() as usize;
    let mut j = 0;
    (0..=n)
        .map(|k| {
            let t = t0 + k as f64 / rate;
            while j + 2 < rows.len() && rows[j + 1].t <= t {
                j += 1;
            }
            let (a, b) = (&rows[j], &rows[j + 1]);
            let w = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
            let l = |p: f64, q: f64| p + w * (q - p);
            let dpsi = riskfield_fit::driving::wrap_angle(b.state.psi - a.state.psi);
            LogRow {
                t,
                state: State::new(
                    l(a.state.x, b.state.x),
                    l(a.state.y, b.state.y),
                    l(a.state.v, b.state.v),
                    a.state.psi + w * dpsi,
                ),
                control: None,
            }
        })
        .collect()
}

/// Adds the measurement noise to positions and headings, seeded.
pub fn add_noise(rows: &mut [LogRow], noise: Noise, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let std_normal = Normal::new(0.0, 1.0).expect("valid normal");
    for r in rows.iter_mut() {
        r.state.x += noise.pos_sd * std_normal.sample(&mut rng);
        r.state.y += noise.pos_sd * std_normal.sample(&mut rng);
        r.state.psi += noise.heading_sd * std_normal.sample(&mut rng);
    }
}

/// Resampling and noise for a log from any source (the SUMO engine's FCD).
pub fn record(rows: &[LogRow], rate: f64, noise: Noise, seed: u64) -> Vec<LogRow> {
    let mut out = resample(rows, rate);
    add_noise(&mut out, noise, seed);
    out
}

/// The first obstacle (course file index) that the car's rectangle touches, and when. A
/// zero-size car is a point moving along straight segments between the rows.
pub fn first_collision(
    course: &Course,
    rows: &[LogRow],
    length: f64,
    width: f64,
) -> Option<(usize, f64)> {
    let r = 0.5 * course.obstacle_diameter();
    let point = length <= 0.0 && width <= 0.0;
    let reach = 0.5 * length.hypot(width) + r + 5.0;
    for (i, row) in rows.iter().enumerate() {
        let s = row.state;
        for (k, o) in course.obstacles().iter().enumerate() {
            let (dx, dy) = (o[0] - s.x, o[1] - s.y);
            if dx.abs() > reach || dy.abs() > reach {
                continue;
            }
            let d = if point {
                let next = rows
                    .get(i + 1)
                    .map(|n| [n.state.x, n.state.y])
                    .unwrap_or([s.x, s.y]);
                crate::protocol::point_polyline_distance(*o, &[[s.x, s.y], next])
            } else {
                rect_point_distance(dx, dy, s.psi, length, width)
            };
            if d <= r {
                return Some((k, row.t));
            }
        }
    }
    None
}

/// A generated trial: its manifest entry and its rows.
#[derive(Debug, Clone)]
pub struct Trial {
    /// Manifest entry.
    pub entry: TrialEntry,
    /// The log as written.
    pub rows: Vec<LogRow>,
}

/// Model-engine trials: `trials_per_driver` whole-course trials of each driver, in parallel.
/// Trial `j` of driver `i` uses seed `mix(seed, 1000 i + j)` for its decisions and the next
/// index for its noise.
pub fn generate_model_trials(
    course: &Arc<Course>,
    drivers: &[Driver],
    trials_per_driver: usize,
    opts: &TrialOptions,
    seed: u64,
) -> Result<Vec<Trial>> {
    if !(opts.rate.is_finite() && opts.rate > 0.0) {
        return Err(StudyError::Invalid(format!(
            "rate {} Hz must be a positive number",
            opts.rate
        )));
    }
    let jobs: Vec<(usize, usize)> = (0..drivers.len())
        .flat_map(|i| (0..trials_per_driver).map(move |j| (i, j)))
        .collect();
    jobs.par_iter()
        .map(|&(i, j)| {
            let d = &drivers[i];
            let params = RiskParams::from_array(d.params)?;
            let model = Model::new(
                course.clone(),
                ControlGrid::paper_default(),
                params,
                opts.preview,
                opts.obstacle_term,
            )?;
            let trial_seed = mix_seed(seed, (1000 * i + j) as u64 * 2);
            let (decisions, finished) =
                drive_course(&model, opts.decision_dt, opts.max_time, trial_seed);
            let mut rows = sample_decisions(&decisions, opts.decision_dt, opts.rate);
            let hit = first_collision(course, &rows, 0.0, 0.0);
            let car_contact =
                first_collision(course, &rows, opts.car_length, opts.car_width).is_some();
            add_noise(
                &mut rows,
                opts.noise,
                mix_seed(seed, (1000 * i + j) as u64 * 2 + 1),
            );
            let id = format!("{}-t{}", d.id, j + 1);
            Ok(Trial {
                entry: TrialEntry {
                    file: format!("{id}.csv"),
                    id,
                    driver: d.id.clone(),
                    trial: j + 1,
                    model: "riskfield".into(),
                    params: Some(d.params),
                    seed: trial_seed,
                    collision: hit.is_some(),
                    collided_obstacle: hit.map(|h| h.0),
                    car_contact,
                    duration: rows.last().map(|r| r.t).unwrap_or(0.0),
                    finished,
                },
                rows,
            })
        })
        .collect()
}

/// Writes trials as `DIR/<id>.csv` and the manifest `DIR/trials.json`.
pub fn write_trials(dir: &Path, trials: &[Trial], mut manifest: Manifest) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| StudyError::io(dir, e))?;
    for t in trials {
        riskfield_model::write_log(dir.join(&t.entry.file), &t.rows)?;
    }
    manifest.trials = trials.iter().map(|t| t.entry.clone()).collect();
    manifest.write(dir)?;
    Ok(dir.join("trials.json"))
}

/// Drivers `d0, d1, ...` with weights drawn from a population (seeded). The trials are the
/// paper's model: a population with a sixth weight (F, `path`) is refused.
pub fn draw_drivers(
    population: &riskfield_cosim::population::Population,
    n: usize,
    seed: u64,
) -> Result<Vec<Driver>> {
    population
        .sample(n, seed)
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let params: [f64; 5] = p.as_slice().try_into().map_err(|_| {
                StudyError::Invalid(format!("trials use the paper's model (weights A..E); this population has {} weights per driver", p.len()))
            })?;
            Ok(Driver { id: format!("d{i}"), params })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use riskfield_model::CourseFile;

    fn course() -> Arc<Course> {
        let pts: Vec<[f64; 2]> = (0..=60).map(|i| [i as f64 * 10.0, 0.0]).collect();
        Arc::new(Course::new(CourseFile::new(pts, vec![[200.0, 0.0], [400.0, 0.0]])).unwrap())
    }

    #[test]
    fn sampled_log_is_the_exact_trajectory() {
        let c = course();
        let m = Model::new(
            c,
            ControlGrid::paper_default(),
            RiskParams::paper_median(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        let (dec, finished) = drive_course(&m, 0.1, 60.0, 3);
        assert!(finished);
        let rows = sample_decisions(&dec, 0.1, 60.0);
        // Every 6th row is a decision row.
        for (k, d) in dec.iter().enumerate().take(50) {
            let r = rows[6 * k];
            assert!((r.t - d.t).abs() < 1e-9);
            assert!(
                (r.state.x - d.state.x).abs() < 1e-9 && (r.state.psi - d.state.psi).abs() < 1e-12
            );
        }
        assert!((rows[1].t - 1.0 / 60.0).abs() < 1e-12);
    }

    #[test]
    fn collision_check_sees_the_footprint() {
        let c = course();
        let row = |x: f64, y: f64| LogRow {
            t: 0.0,
            state: State::new(x, y, 20.0, 0.0),
            control: None,
        };
        assert_eq!(
            first_collision(&c, &[row(198.0, 1.0)], 4.5, 1.8).map(|h| h.0),
            Some(0)
        );
        assert_eq!(first_collision(&c, &[row(198.0, 1.2)], 4.5, 1.8), None);
        assert_eq!(first_collision(&c, &[row(197.0, 0.0)], 4.5, 1.8), None);
        // A point passing 0.1 m from the centre between two rows collides; 0.2 m does not.
        assert_eq!(
            first_collision(&c, &[row(199.0, 0.1), row(201.0, 0.1)], 0.0, 0.0).map(|h| h.0),
            Some(0)
        );
        assert_eq!(
            first_collision(&c, &[row(199.0, 0.2), row(201.0, 0.2)], 0.0, 0.0),
            None
        );
    }

    #[test]
    fn noise_parses_and_is_seeded() {
        let n: Noise = "0.1,0.01".parse().unwrap();
        assert_eq!(
            n,
            Noise {
                pos_sd: 0.1,
                heading_sd: 0.01
            }
        );
        assert!("0.1".parse::<Noise>().is_err());
        assert!("-1,0".parse::<Noise>().is_err());
        let base = vec![
            LogRow {
                t: 0.0,
                state: State::new(0.0, 0.0, 1.0, 0.0),
                control: None
            };
            100
        ];
        let (mut a, mut b) = (base.clone(), base.clone());
        add_noise(&mut a, n, 5);
        add_noise(&mut b, n, 5);
        assert_eq!(a, b);
        let sd = (a.iter().map(|r| r.state.x * r.state.x).sum::<f64>() / 100.0).sqrt();
        assert!((sd - 0.1).abs() < 0.03, "{sd}");
    }

    #[test]
    fn resample_interpolates_and_unwraps() {
        let rows = vec![
            LogRow {
                t: 0.0,
                state: State::new(0.0, 0.0, 10.0, 3.1),
                control: None,
            },
            LogRow {
                t: 0.1,
                state: State::new(1.0, 0.0, 12.0, -3.1),
                control: None,
            },
        ];
        let r = resample(&rows, 60.0);
        assert_eq!(r.len(), 7);
        assert!((r[3].state.x - 0.5).abs() < 1e-9 && (r[3].state.v - 11.0).abs() < 1e-9);
        assert!(r[3].state.psi > 3.1, "{}", r[3].state.psi);
    }
}
