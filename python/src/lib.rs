//! # riskfield-python
//!
//! The `riskfield._riskfield` extension module of the `riskfield` Python package: every line
//! of extension-side pyo3 is here, as every line of the embedding side is in `bridge/`. It
//! wraps the model ([`Course`], the drivers' risk field, policy and sampler), the course
//! export of `riskfield-scenario`, the fit of `riskfield-fit` and the populations of
//! `riskfield-cosim`, and holds the per-step logic of drivers attached to vehicles of a user's
//! own TraCI loop ([`Fleet`]), which mirrors `riskfield_cosim::run`'s step exactly (perceive,
//! measure, decide, place) so that one seed gives the command line's numbers.
//!
//! Errors are Python's standard exceptions: `FileNotFoundError` for a missing input file,
//! `TypeError` for an argument of the wrong kind, `ValueError` (carrying the command line's
//! message, the same `Display` of the same error types) for a bad value; nothing here panics
//! on user input.
#![deny(missing_docs)]

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyTypeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::GILOnceCell;
use pyo3::types::{PyDict, PyString, PyTuple};
use riskfield_cosim::convert::{
    angle_to_heading, centre_to_front, front_to_centre, heading_to_angle,
};
use riskfield_cosim::perception::{Perception, Visibility};
use riskfield_cosim::run::{default_grid, ego_control, ego_field, EgoLane, Tactics};
use riskfield_cosim::{EgoSetup, ObstacleChoice, RoadExtent, TrafficVehicle};
use riskfield_model::{
    propagate, Body, Course, CourseFile, LaneChoice, Reflex, RiskField, RiskKind, Sampler, Scene,
    State, Weights, Workspace,
};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `ValueError` unless a course's `target_speed` is a finite number > 0.
fn check_target_speed(target_speed: f64) -> PyResult<()> {
    if target_speed.is_finite() && target_speed > 0.0 {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "target_speed = {target_speed} must be a finite number > 0"
        )))
    }
}

/// `FileNotFoundError` (errno 2, with `.filename`) when `path` does not exist; checked before
/// reading so that a missing file is told apart from a bad one (`ValueError`).
fn must_exist(path: &Path, what: &str) -> PyResult<()> {
    if path.exists() {
        Ok(())
    } else {
        Err(PyFileNotFoundError::new_err((
            2,
            format!("{what}: no such file or directory"),
            path.display().to_string(),
        )))
    }
}

/// A non-negative integer argument (a seed, a count): `ValueError` for a negative or too large
/// one (not pyo3's `OverflowError`), `TypeError` for a non-integer.
fn uint_of(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    if let Ok(v) = obj.extract::<u64>() {
        return Ok(v);
    }
    let py = obj.py();
    let int = py.get_type::<pyo3::types::PyInt>();
    let is_int = obj.is_instance(&int)? || obj.hasattr("__index__")?;
    if is_int && !obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyValueError::new_err(format!(
            "{name} = {} must be an integer between 0 and {}",
            obj.str()?,
            u64::MAX
        )));
    }
    Err(PyTypeError::new_err(format!(
        "{name}: give an integer, not {}",
        obj.get_type().name()?
    )))
}

/// The named tuples of the package (`State`, `Control`, `RoadUser`), made once at import.
static STATE_T: GILOnceCell<Py<PyAny>> = GILOnceCell::new();
static CONTROL_T: GILOnceCell<Py<PyAny>> = GILOnceCell::new();
static ROAD_USER_T: GILOnceCell<Py<PyAny>> = GILOnceCell::new();

fn named_tuple(py: Python<'_>, name: &str, fields: &[&str], doc: &str) -> PyResult<Py<PyAny>> {
    let kw = PyDict::new(py);
    kw.set_item("module", "riskfield")?;
    let t = py
        .import("collections")?
        .getattr("namedtuple")?
        .call((name, fields.to_vec()), Some(&kw))?;
    t.setattr("__doc__", doc)?;
    Ok(t.unbind())
}

fn make_state(py: Python<'_>, s: &State) -> PyResult<PyObject> {
    let t = STATE_T.get(py).expect("made at import");
    Ok(t.bind(py).call1((s.x, s.y, s.v, s.psi))?.unbind())
}

fn make_control(py: Python<'_>, u1: f64, u2: f64) -> PyResult<PyObject> {
    let t = CONTROL_T.get(py).expect("made at import");
    Ok(t.bind(py).call1((u1, u2))?.unbind())
}

/// `numpy.asarray(obj, dtype=float64)`.
fn as_f64_array<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    obj.py()
        .import("numpy")?
        .getattr("asarray")?
        .call1((obj, "float64"))
}

/// Largest duration accepted (s), as the command line's.
const MAX_SECONDS: f64 = 1e6;

fn check_seconds(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() && v > 0.0 && v <= MAX_SECONDS {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} = {v} must be a duration > 0 and at most {MAX_SECONDS} s"
        )))
    }
}

/// A course: a lane's centre line (m, SUMO's x/y frame), its obstacles (tire centres, m), the
/// target speed v_tgt (m/s), the lane width and the obstacles' diameter d_o (m): the course
/// JSON of the command line.
///
/// Make one with `Course.load(path)`, `Course.from_json(text)`, `Course.from_net(net_file,
/// edges, ...)` or `Course.from_scenario(folder)`. Courses pickle (as their JSON).
#[pyclass(name = "Course", module = "riskfield._riskfield", frozen)]
struct PyCourse {
    inner: Arc<Course>,
}

/// A route's edges: a list of ids or one comma-separated string.
fn route_of(edges: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    let route: Vec<String> = if let Ok(s) = edges.downcast::<PyString>() {
        s.to_str()?
            .split(',')
            .map(|e| e.trim().to_owned())
            .filter(|e| !e.is_empty())
            .collect()
    } else {
        edges.extract().map_err(|_| {
            PyValueError::new_err("edges: give a list of edge ids (or one comma-separated string)")
        })?
    };
    if route.is_empty() {
        return Err(PyValueError::new_err(
            "edges: the route needs at least one edge",
        ));
    }
    Ok(route)
}

/// The lanes of a route as courses ([`riskfield_scenario::ExportRequest::lanes_for_drivers`]).
fn lanes_of(req: &riskfield_scenario::ExportRequest) -> PyResult<Vec<PyCourse>> {
    req.lanes_for_drivers()
        .map_err(value_error)?
        .into_iter()
        .map(|(_, f)| {
            Course::new(f)
                .map(|c| PyCourse { inner: Arc::new(c) })
                .map_err(value_error)
        })
        .collect()
}

/// `lanes=` of a Driver: None or a list of Courses.
fn courses_of(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<Arc<Course>>> {
    let Some(o) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    let list: Vec<Bound<'_, PyCourse>> = o.extract().map_err(|_| {
        PyTypeError::new_err("lanes: give a list of riskfield.Course, rightmost lane first (Course.lanes_from_scenario / lanes_from_net)")
    })?;
    Ok(list.iter().map(|c| c.get().inner.clone()).collect())
}

fn paths_of(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<PathBuf>> {
    let Some(o) = obj else { return Ok(Vec::new()) };
    if o.is_none() {
        return Ok(Vec::new());
    }
    if let Ok(p) = o.extract::<PathBuf>() {
        return Ok(vec![p]);
    }
    o.extract::<Vec<PathBuf>>().map_err(|_| {
        PyValueError::new_err(
            "obstacles: give a file name or a list of file names (SUMO route or additional files)",
        )
    })
}

#[pymethods]
impl PyCourse {
    /// Reads a course JSON file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        must_exist(&path, "course")?;
        Course::load(&path)
            .map(|c| Self { inner: Arc::new(c) })
            .map_err(value_error)
    }

    /// A course from a JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let file: CourseFile = serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(text))
            .map_err(|e| {
                PyValueError::new_err(format!("course JSON:{}:{}: {e}", e.line(), e.column()))
            })?;
        Course::new(file)
            .map(|c| Self { inner: Arc::new(c) })
            .map_err(value_error)
    }

    /// The centre line of lane `lane` along `edges` of a SUMO network, with the stopped
    /// vehicles of the `obstacles` files on the route: what `riskfield course export --net`
    /// writes.
    #[staticmethod]
    #[pyo3(signature = (net_file, edges, lane = 0, obstacles = None, target_speed = 20.0))]
    fn from_net(
        net_file: PathBuf,
        edges: &Bound<'_, PyAny>,
        lane: usize,
        obstacles: Option<&Bound<'_, PyAny>>,
        target_speed: f64,
    ) -> PyResult<Self> {
        let route = route_of(edges)?;
        must_exist(&net_file, "net_file")?;
        for o in paths_of(obstacles)? {
            must_exist(&o, "obstacles")?;
        }
        check_target_speed(target_speed)?;
        let req = riskfield_scenario::ExportRequest {
            net: net_file,
            route,
            lane,
            obstacle_files: paths_of(obstacles)?,
            target_speed,
        };
        let file = req.export().map_err(value_error)?;
        Course::new(file)
            .map(|c| Self { inner: Arc::new(c) })
            .map_err(value_error)
    }

    /// The course of a scenario folder (or `.sumocfg`): its route `ego` on lane `lane`, with
    /// the scenario's stopped vehicles (`riskfield course export --scenario`).
    #[staticmethod]
    #[pyo3(signature = (path, lane = 0))]
    fn from_scenario(path: PathBuf, lane: usize) -> PyResult<Self> {
        must_exist(&path, "scenario")?;
        let req =
            riskfield_scenario::ExportRequest::from_scenario(&path, lane).map_err(value_error)?;
        let file = req.export().map_err(value_error)?;
        Course::new(file)
            .map(|c| Self { inner: Arc::new(c) })
            .map_err(value_error)
    }

    /// The courses of every lane of the route `edges` of a SUMO network that leads to the
    /// route's end, rightmost first (without obstacles): what `riskfield sumo run` writes as
    /// `lane-K.json` and chooses lanes among. Give them to `Driver(..., lanes=...)`.
    #[staticmethod]
    #[pyo3(signature = (net_file, edges, target_speed = 20.0))]
    fn lanes_from_net(
        net_file: PathBuf,
        edges: &Bound<'_, PyAny>,
        target_speed: f64,
    ) -> PyResult<Vec<Self>> {
        let route = route_of(edges)?;
        must_exist(&net_file, "net_file")?;
        check_target_speed(target_speed)?;
        let req = riskfield_scenario::ExportRequest {
            net: net_file,
            route,
            lane: 0,
            obstacle_files: Vec::new(),
            target_speed,
        };
        lanes_of(&req)
    }

    /// `Course.lanes_from_net` for a scenario folder (or `.sumocfg`) and its route `ego`:
    /// the lanes `riskfield sumo run --scenario` chooses among.
    #[staticmethod]
    fn lanes_from_scenario(path: PathBuf) -> PyResult<Vec<Self>> {
        must_exist(&path, "scenario")?;
        let req =
            riskfield_scenario::ExportRequest::from_scenario(&path, 0).map_err(value_error)?;
        lanes_of(&req)
    }

    /// The course JSON, as `riskfield course export` writes it.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&self.inner.to_file())
            .map(|s| s + "\n")
            .map_err(value_error)
    }

    /// Writes the course JSON to `path`.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(value_error)
    }

    /// Centre-line points, shape (n, 2).
    #[getter]
    fn centerline<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points(py, self.inner.centerline())
    }

    /// Obstacle centres, shape (m, 2).
    #[getter]
    fn obstacles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points(py, self.inner.obstacles())
    }

    /// Length of the centre line (m).
    #[getter]
    fn length(&self) -> f64 {
        self.inner.length()
    }

    /// Target speed v_tgt (m/s).
    #[getter]
    fn target_speed(&self) -> f64 {
        self.inner.target_speed()
    }

    /// Lane width (m).
    #[getter]
    fn lane_width(&self) -> f64 {
        self.inner.lane_width()
    }

    /// Obstacle diameter d_o (m).
    #[getter]
    fn obstacle_diameter(&self) -> f64 {
        self.inner.obstacle_diameter()
    }

    /// Station (arc length along the centre line, m) of the centre-line point nearest to
    /// (x, y) (m). x and y may be NumPy arrays (broadcast together): an array of stations.
    fn station(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
    ) -> PyResult<PyObject> {
        let c = self.inner.clone();
        map_points(py, x, y, move |x, y| c.station(x, y))
    }

    /// Distance (m) from (x, y) (m) to the centre line. x and y may be NumPy arrays
    /// (broadcast together): an array of distances.
    fn distance(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
    ) -> PyResult<PyObject> {
        let c = self.inner.clone();
        map_points(py, x, y, move |x, y| c.distance_to_centerline(x, y))
    }

    /// Pickles as the course JSON.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((
            py.get_type::<PyCourse>().getattr("from_json")?,
            (self.to_json()?,),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Course({} points, {:.1} m, {} obstacles)",
            self.inner.centerline().len(),
            self.inner.length(),
            self.inner.obstacles().len()
        )
    }
}

fn finite_point(x: f64, y: f64) -> PyResult<()> {
    if x.is_finite() && y.is_finite() {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "point ({x}, {y}) is not finite"
        )))
    }
}

/// `f(x, y)` for two numbers (a float), or for NumPy-broadcast arrays (an array of their
/// shape).
fn map_points(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    y: &Bound<'_, PyAny>,
    f: impl Fn(f64, f64) -> f64,
) -> PyResult<PyObject> {
    if let (Ok(a), Ok(b)) = (x.extract::<f64>(), y.extract::<f64>()) {
        finite_point(a, b)?;
        return Ok(f(a, b).into_pyobject(py)?.into_any().unbind());
    }
    let np = py.import("numpy")?;
    fn conv<'py>(o: &Bound<'py, PyAny>, n: &str) -> PyResult<Bound<'py, PyAny>> {
        as_f64_array(o)
            .map_err(|_| PyTypeError::new_err(format!("{n}: give a number or an array of numbers")))
    }
    let (ax, ay) = (conv(x, "x")?, conv(y, "y")?);
    let pair = np
        .getattr("broadcast_arrays")?
        .call1((ax, ay))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "x and y do not broadcast together: {}",
                e.value(py)
            ))
        })?;
    let shape = pair.get_item(0)?.getattr("shape")?;
    let xs: Vec<f64> = np
        .getattr("ravel")?
        .call1((pair.get_item(0)?,))?
        .extract()?;
    let ys: Vec<f64> = np
        .getattr("ravel")?
        .call1((pair.get_item(1)?,))?
        .extract()?;
    let mut out = Vec::with_capacity(xs.len());
    for (i, (&a, &b)) in xs.iter().zip(&ys).enumerate() {
        finite_point(a, b)
            .map_err(|e| PyValueError::new_err(format!("element {i}: {}", e.value(py))))?;
        out.push(f(a, b));
    }
    Ok(PyArray1::from_vec(py, out)
        .call_method1("reshape", (shape,))?
        .unbind())
}

fn points<'py>(py: Python<'py>, p: &[[f64; 2]]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = p.iter().flat_map(|q| q.iter().copied()).collect();
    Array2::from_shape_vec((p.len(), 2), flat)
        .expect("n x 2")
        .into_pyarray(py)
}

/// The weights of a driver: a sequence, or a mapping with keys `A`..`E` (`F`), such as a fit.
fn weights_of(obj: &Bound<'_, PyAny>, kind: RiskKind) -> PyResult<Weights> {
    let names = kind.weight_names();
    let w: Vec<f64> = if let Ok(d) = obj.downcast::<PyDict>() {
        let mut w = Vec::with_capacity(names.len());
        for n in names {
            let item = d.get_item(n)?.ok_or_else(|| {
                PyValueError::new_err(format!(
                    "weights: no {n} (the {} risk model takes {})",
                    kind.name(),
                    names.join(",")
                ))
            })?;
            if item.is_none() {
                return Err(PyValueError::new_err(format!(
                    "weights: {n} is null (a fit that did not identify it); give a number"
                )));
            }
            w.push(
                item.extract::<f64>()
                    .map_err(|_| PyValueError::new_err(format!("weights: {n} is not a number")))?,
            );
        }
        w
    } else {
        obj.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "weights: give {} numbers ({}) or a dict of them",
                names.len(),
                names.join(",")
            ))
        })?
    };
    if w.len() != names.len() {
        return Err(PyValueError::new_err(format!(
            "{} weights for the {} risk model, which takes {} ({})",
            w.len(),
            kind.name(),
            names.len(),
            names.join(",")
        )));
    }
    // Through the command line's parser, for its messages ("invalid parameter B = -2: ...");
    // Rust prints every f64 so that it parses back to the same bits.
    let text = w.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
    let parsed = Weights::parse(&text, names).map_err(value_error)?;
    debug_assert!(parsed
        .as_slice()
        .iter()
        .zip(&w)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    Ok(parsed)
}

/// A state `(x, y, v, psi)`, checked.
fn state_of(v: &[f64]) -> PyResult<State> {
    if v.len() != 4 {
        return Err(PyValueError::new_err(format!(
            "a state is (x, y, v, psi): 4 numbers, got {}",
            v.len()
        )));
    }
    let s = State::new(v[0], v[1], v[2], v[3]);
    if !v.iter().all(|x| x.is_finite()) || s.v < 0.0 {
        return Err(PyValueError::new_err(format!(
            "state (x, y, v, psi) = ({}, {}, {}, {}) must be finite with v >= 0",
            v[0], v[1], v[2], v[3]
        )));
    }
    Ok(s)
}

/// One state, or a batch of them (an (N, 4) array).
enum States {
    One(State),
    Many(Vec<State>),
}

fn states_of(obj: &Bound<'_, PyAny>) -> PyResult<States> {
    // Fast paths: a float64 (N, 4) array, a sequence of 4 numbers (a tuple, a State).
    if let Ok(a) = obj.extract::<PyReadonlyArray2<f64>>() {
        return batch_of(obj, a);
    }
    if !obj.hasattr("ndim")? {
        if let Ok(v) = obj.extract::<Vec<f64>>() {
            return Ok(States::One(state_of(&v)?));
        }
    }
    // Anything else NumPy turns into numbers: float32 or integer arrays, lists of rows.
    let wrong = || {
        PyTypeError::new_err("a state is (x, y, v, psi): a sequence of 4 numbers, or an (N, 4) array (or list of rows) for a batch")
    };
    let a = as_f64_array(obj).map_err(|_| wrong())?;
    match a.getattr("ndim")?.extract::<usize>()? {
        1 => Ok(States::One(state_of(&a.extract::<Vec<f64>>()?)?)),
        2 => batch_of(obj, a.extract::<PyReadonlyArray2<f64>>()?),
        n => Err(PyValueError::new_err(format!(
            "a state is (x, y, v, psi) and a batch an (N, 4) array; got {n} dimensions"
        ))),
    }
}

fn batch_of(obj: &Bound<'_, PyAny>, a: PyReadonlyArray2<'_, f64>) -> PyResult<States> {
    let shape = a.shape();
    if shape[1] != 4 {
        return Err(PyValueError::new_err(format!(
            "a batch of states is an (N, 4) array of (x, y, v, psi), got shape ({}, {})",
            shape[0], shape[1]
        )));
    }
    let view = a.as_array();
    let mut out = Vec::with_capacity(shape[0]);
    for (i, row) in view.rows().into_iter().enumerate() {
        let r: Vec<f64> = row.iter().copied().collect();
        out.push(
            state_of(&r)
                .map_err(|e| PyValueError::new_err(format!("row {i}: {}", e.value(obj.py()))))?,
        );
    }
    Ok(States::Many(out))
}

/// Rows `(x, y, psi, v, length, width)` (centre, math heading) as bodies: a list of rows
/// (`RoadUser`s, tuples), or an (N, 6) array of any numeric dtype.
fn bodies_of(obj: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<Vec<Body>> {
    const LAYOUT: &str =
        "(x, y, psi, v, length, width): centre (m), math heading (rad), speed (m/s), size (m)";
    let Some(o) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    let rows: Vec<Vec<f64>> = match o.extract::<Vec<Vec<f64>>>() {
        Ok(r) => r,
        Err(_) => {
            let a = as_f64_array(o)
                .map_err(|_| PyTypeError::new_err(format!("{what}: give rows of {LAYOUT}")))?;
            match a.getattr("ndim")?.extract::<usize>()? {
                1 if a.len()? == 0 => Vec::new(),
                2 => a
                    .extract()
                    .map_err(|_| PyTypeError::new_err(format!("{what}: give rows of {LAYOUT}")))?,
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "{what}: give rows (an (N, 6) array or a list) of {LAYOUT}"
                    )))
                }
            }
        }
    };
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            if r.len() != 6 {
                return Err(PyValueError::new_err(format!("{what} row {i}: {LAYOUT} is 6 numbers, got {}", r.len())));
            }
            let shown = format!("({}, {}, {}, {}, {}, {})", r[0], r[1], r[2], r[3], r[4], r[5]);
            if !r.iter().all(|v| v.is_finite()) {
                return Err(PyValueError::new_err(format!("{what} row {i} {shown}: every number must be finite")));
            }
            if r[3] < 0.0 {
                return Err(PyValueError::new_err(format!(
                    "{what} row {i} {shown}: speed v = {} is negative (a row is {LAYOUT}; a state's order (x, y, v, psi) differs)",
                    r[3]
                )));
            }
            if !(r[4] > 0.0 && r[5] > 0.0) {
                return Err(PyValueError::new_err(format!("{what} row {i} {shown}: length and width must be > 0 m")));
            }
            Ok(Body::new(r[0], r[1], r[2], r[3], r[4], r[5]))
        })
        .collect()
}

/// A risk-field driver: a stochastic controller with its own seeded random stream.
///
/// `Driver(course, weights, risk="paper", preview=1.2, seed=0, *, obstacle_term="paper",
/// length=4.5, width=1.8, time_gap=1.0, lanes=None, lane_choice=True,
/// emergency_braking=True)`
///
/// Every control u = (u1, u2) of a grid (u1: acceleration, m/s^2; u2: turn rate, rad/s) is
/// scored by the risk of the state it reaches after holding it for `preview` seconds plus its
/// cost, and one is drawn with probability proportional to exp(-(risk + cost)):
///
/// - A (1/m^2): lane keeping, times dc^2 (dc: distance to the centre line, m);
/// - B (no unit): obstacles, times exp(-do^2 / d_o^2) (`paper`: do the distance to the next
///   obstacle ahead; `path`: the car's rectangle to each obstacle along the previewed path);
/// - C (s^2/m^2): speed keeping, times (v' - v_tgt)^2 (m/s);
/// - D (s^4/m^2): acceleration cost, times u1^2;
/// - E (s^2/rad^2): turning cost, times u2^2;
/// - F (no unit, `path` only): road users, times an IDM-like gap term (keeps a time gap of
///   `time_gap` s to the car ahead).
///
/// `weights`: five numbers A..E (`risk="paper"`), six A..F (`risk="path"`), or a dict with
/// those keys (a loaded fit.json works). `seed`: the driver's own random stream (ChaCha8).
///
/// Attached to a SUMO vehicle (`riskfield.traci.attach`), a `path` driver drives as
/// `riskfield sumo run --risk path` does by default: with `lanes` (the road's lanes,
/// rightmost first: `Course.lanes_from_scenario` / `Course.lanes_from_net`; two or more) it
/// chooses its lane (overtakes, keeps right; `lane_choice=False`: it keeps the lane it
/// departs on), and it brakes harder than its grid's 3 m/s^2 when it must
/// (`emergency_braking=False`: never). `paper` drivers do neither. `lanes` also give a `path`
/// driver the road's width beside its lane (else two 3 m lanes, the course the right one).
///
/// Layouts: a state is `State(x, y, v, psi)`: the car's centre (m), speed (m/s), math heading
/// (rad, counter-clockwise from +x); a road user or obstacle row is `RoadUser(x, y, psi, v,
/// length, width)` (centre, math heading, m/s, m: note psi before v). SUMO's positions are
/// front bumpers and its angles compass degrees: `riskfield.from_sumo` / `riskfield.to_sumo`
/// convert. Drivers pickle (with the position of their random stream).
#[pyclass(name = "Driver", module = "riskfield._riskfield")]
struct PyDriver {
    course: Arc<Course>,
    kind: RiskKind,
    weights: Weights,
    /// The field of the standalone calls (the course's own obstacles count).
    field: RiskField,
    /// The field the co-simulation gives an ego (under `path` the obstacles come from the live
    /// simulation's stopped vehicles instead of the course).
    live: RiskField,
    ego: EgoSetup,
    /// The road's lanes (rightmost first; empty: the course's lane alone).
    lanes: Vec<Arc<Course>>,
    /// Lane choice and emergency braking asked for (they act for `path` only).
    lane_choice: bool,
    emergency_braking: bool,
    /// The tactical stage of an attached `path` driver with lane choice on a road of several
    /// lanes (`riskfield_cosim::run::Tactics`, as the command line's).
    tactics: Option<Tactics>,
    sampler: Sampler,
    seed: u64,
    /// Draws taken from the stream since `seed` (one `next_u64` each): what pickling keeps.
    draws: u64,
    ws: Workspace,
    scene: Scene,
    attached: bool,
}

impl PyDriver {
    fn set_scene(
        &mut self,
        others: Option<&Bound<'_, PyAny>>,
        obstacles: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        self.scene.clear();
        let users = bodies_of(others, "others")?;
        let obst = bodies_of(obstacles, "obstacles")?;
        if self.kind == RiskKind::Paper && !(users.is_empty() && obst.is_empty()) {
            return Err(PyValueError::new_err("others/obstacles are seen by the path risk model only; this driver's risk is paper (its obstacles are the course's)"));
        }
        for (i, b) in users.into_iter().enumerate() {
            self.scene
                .push_user(b)
                .map_err(|e| PyValueError::new_err(format!("others row {i}: {e}")))?;
        }
        for (i, b) in obst.into_iter().enumerate() {
            self.scene
                .push_obstacle(b)
                .map_err(|e| PyValueError::new_err(format!("obstacles row {i}: {e}")))?;
        }
        Ok(())
    }

    /// Energies and policy at `s` among the scene (the co-simulation's decision).
    fn policy_at(&mut self, s: &State, live: bool) {
        let field = if live { &self.live } else { &self.field };
        field.energies_in(
            s,
            &self.scene,
            self.weights.as_slice(),
            &mut self.ws.scratch,
            &mut self.ws.energies,
        );
        self.ws.policy.set_from_energies(&self.ws.energies);
    }

    /// One draw at `s`: the control's index.
    fn draw(&mut self, s: &State, live: bool) -> usize {
        self.policy_at(s, live);
        self.draws += 1;
        self.sampler.sample(&self.ws.policy)
    }
}

#[pymethods]
impl PyDriver {
    #[new]
    #[pyo3(signature = (course, weights, risk = "paper", preview = 1.2, seed = None, *, obstacle_term = "paper", length = 4.5, width = 1.8, time_gap = 1.0, lanes = None, lane_choice = true, emergency_braking = true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        course: &PyCourse,
        weights: &Bound<'_, PyAny>,
        risk: &str,
        preview: f64,
        seed: Option<&Bound<'_, PyAny>>,
        obstacle_term: &str,
        length: f64,
        width: f64,
        time_gap: f64,
        lanes: Option<&Bound<'_, PyAny>>,
        lane_choice: bool,
        emergency_braking: bool,
    ) -> PyResult<Self> {
        let seed = match seed.filter(|s| !s.is_none()) {
            Some(s) => uint_of(s, "seed")?,
            None => 0,
        };
        let kind: RiskKind = risk.parse().map_err(PyValueError::new_err)?;
        let term: ObstacleChoice = obstacle_term.parse().map_err(PyValueError::new_err)?;
        if kind == RiskKind::Path && term != ObstacleChoice::Paper {
            return Err(PyValueError::new_err("obstacle_term applies to the paper risk model only (path measures footprints always)"));
        }
        let weights = weights_of(weights, kind)?;
        check_seconds("preview", preview)?;
        check_seconds("time_gap", time_gap)?;
        for (n, v) in [("length", length), ("width", width)] {
            if !(v.is_finite() && v > 0.0 && v <= 1e3) {
                return Err(PyValueError::new_err(format!(
                    "{n} = {v} must be a size > 0 m"
                )));
            }
        }
        let course = course.inner.clone();
        let lanes = courses_of(lanes)?;
        let path = kind == RiskKind::Path;
        // The road as the command line knows it from the network: the lanes' widths beside
        // the lane the course follows (the one nearest its start).
        let mut ego = EgoSetup::default();
        if !lanes.is_empty() {
            let ([x, y], _) = course.point_at(course.length().min(10.0));
            let (k, off) = lanes
                .iter()
                .map(|l| l.nearest(x, y).lateral.abs())
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("lanes is not empty");
            if off > 0.5 * lanes[k].lane_width() {
                return Err(PyValueError::new_err(format!(
                    "lanes: the course is on none of the {} lanes (the nearest, lane {k}, is {off:.2} m from its start)",
                    lanes.len()
                )));
            }
            let widths: Vec<f64> = lanes.iter().map(|l| l.lane_width()).collect();
            ego.road = RoadExtent::across(&widths, k);
            ego.depart.lane = k as u32;
        }
        ego.model = riskfield_cosim::DriverModel {
            risk: kind,
            preview,
            obstacle_term: term,
            time_gap,
            lane_choice: (lane_choice && path).then(LaneChoice::default),
            reflex: (emergency_braking && path).then(Reflex::default),
            target_speed: None,
        };
        ego.body = riskfield_cosim::CarSize { length, width };
        let grid = default_grid(kind);
        let field = RiskField::of_kind(
            kind,
            course.clone(),
            grid.clone(),
            preview,
            term.term(length, width),
            ego.path_risk(),
        )
        .map_err(value_error)?;
        let live = ego_field(&ego, course.clone(), &grid).map_err(value_error)?;
        let tactics = Tactics::for_road(&ego, &course, &lanes, &grid).map_err(value_error)?;
        Ok(Self {
            course,
            kind,
            weights,
            field,
            live,
            ego,
            lanes,
            lane_choice,
            emergency_braking,
            tactics,
            sampler: Sampler::new(seed),
            seed,
            draws: 0,
            ws: Workspace::default(),
            scene: Scene::new(),
            attached: false,
        })
    }

    /// Draws a control `(u1, u2)` at `state` (one draw of this driver's stream); for an
    /// (N, 4) array of states, an (N, 2) array, drawn row by row.
    #[pyo3(signature = (state, others = None, obstacles = None))]
    fn decide(
        &mut self,
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        others: Option<&Bound<'_, PyAny>>,
        obstacles: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyObject> {
        let states = states_of(state)?;
        self.set_scene(others, obstacles)?;
        let controls = self.field.grid().controls().to_vec();
        match states {
            States::One(s) => {
                let u = controls[self.draw(&s, false)];
                make_control(py, u.u1, u.u2)
            }
            States::Many(v) => {
                let mut out = Vec::with_capacity(2 * v.len());
                for s in &v {
                    let u = controls[self.draw(s, false)];
                    out.extend([u.u1, u.u2]);
                }
                Ok(Array2::from_shape_vec((v.len(), 2), out)
                    .expect("n x 2")
                    .into_pyarray(py)
                    .into_any()
                    .unbind())
            }
        }
    }

    /// Draws a control at `state` and holds it for `dt` seconds: the next state (for an
    /// (N, 4) array of states, an (N, 4) array).
    #[pyo3(signature = (state, dt = 0.1, others = None, obstacles = None))]
    fn step(
        &mut self,
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        dt: f64,
        others: Option<&Bound<'_, PyAny>>,
        obstacles: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyObject> {
        check_seconds("dt", dt)?;
        let states = states_of(state)?;
        self.set_scene(others, obstacles)?;
        let controls = self.field.grid().controls().to_vec();
        match states {
            States::One(s) => {
                let n = propagate(&s, controls[self.draw(&s, false)], dt);
                make_state(py, &n)
            }
            States::Many(v) => {
                let mut out = Vec::with_capacity(4 * v.len());
                for s in &v {
                    let n = propagate(s, controls[self.draw(s, false)], dt);
                    out.extend([n.x, n.y, n.v, n.psi]);
                }
                Ok(Array2::from_shape_vec((v.len(), 4), out)
                    .expect("n x 4")
                    .into_pyarray(py)
                    .into_any()
                    .unbind())
            }
        }
    }

    /// The probabilities of the grid's controls at `state` (see `controls`), without drawing:
    /// shape (n,), or (N, n) for an (N, 4) array of states.
    #[pyo3(signature = (state, others = None, obstacles = None))]
    fn policy(
        &mut self,
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        others: Option<&Bound<'_, PyAny>>,
        obstacles: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyObject> {
        let states = states_of(state)?;
        self.set_scene(others, obstacles)?;
        match states {
            States::One(s) => {
                self.policy_at(&s, false);
                Ok(PyArray1::from_slice(py, self.ws.policy.probs())
                    .into_any()
                    .unbind())
            }
            States::Many(v) => {
                let n = self.field.grid().len();
                let out = PyArray2::<f64>::zeros(py, (v.len(), n), false);
                {
                    let mut rw = out.readwrite();
                    let mut a = rw.as_array_mut();
                    for (i, s) in v.iter().enumerate() {
                        self.policy_at(s, false);
                        for (dst, src) in a.row_mut(i).iter_mut().zip(self.ws.policy.probs()) {
                            *dst = *src;
                        }
                    }
                }
                Ok(out.into_any().unbind())
            }
        }
    }

    /// The control grid `(u1, u2)` in the order of `policy`'s columns, shape (n, 2).
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = self.field.grid().controls();
        let flat: Vec<f64> = c.iter().flat_map(|u| [u.u1, u.u2]).collect();
        Array2::from_shape_vec((c.len(), 2), flat)
            .expect("n x 2")
            .into_pyarray(py)
    }

    /// Restarts the random stream (from `seed`, or the driver's own).
    #[pyo3(signature = (seed = None))]
    fn reset(&mut self, seed: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        if let Some(s) = seed.filter(|s| !s.is_none()) {
            self.seed = uint_of(s, "seed")?;
        }
        self.sampler = Sampler::new(self.seed);
        self.draws = 0;
        Ok(())
    }

    /// Pickles as its arguments plus the position of its random stream (an unpickled driver
    /// draws what this one would draw next; it is not attached to any vehicle).
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let f = py
            .import("riskfield._riskfield")?
            .getattr("_restore_driver")?;
        let args = (
            PyCourse {
                inner: self.course.clone(),
            },
            self.weights.as_slice().to_vec(),
            self.kind.name(),
            self.ego.model.preview,
            self.seed,
            self.ego.model.obstacle_term.name(),
            self.ego.body.length,
            self.ego.body.width,
            self.ego.model.time_gap,
            self.draws,
            (
                self.lanes
                    .iter()
                    .map(|l| PyCourse { inner: l.clone() })
                    .collect::<Vec<_>>(),
                self.lane_choice,
                self.emergency_braking,
            ),
        );
        Ok((f, args.into_pyobject(py)?))
    }

    /// How far the driver perceives road users and obstacles in a simulation (m, centre to
    /// centre; `riskfield.traci`).
    #[getter]
    fn perception_radius(&self) -> f64 {
        self.ego.perception.radius
    }

    /// The weights, in the risk model's order.
    #[getter]
    fn weights(&self) -> Vec<f64> {
        self.weights.as_slice().to_vec()
    }

    /// `paper` or `path`.
    #[getter]
    fn risk(&self) -> &'static str {
        self.kind.name()
    }

    /// The seed of the random stream.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// Preview time (s).
    #[getter]
    fn preview(&self) -> f64 {
        self.ego.model.preview
    }

    /// Car length (m).
    #[getter]
    fn length(&self) -> f64 {
        self.ego.body.length
    }

    /// Car width (m).
    #[getter]
    fn width(&self) -> f64 {
        self.ego.body.width
    }

    /// The road's lanes given (`lanes=`), rightmost first.
    #[getter]
    fn lanes(&self) -> Vec<PyCourse> {
        self.lanes
            .iter()
            .map(|l| PyCourse { inner: l.clone() })
            .collect()
    }

    /// Whether the driver chooses its lane when attached: a `path` driver with
    /// `lane_choice=True` on a road of two lanes or more (`lanes=`).
    #[getter]
    fn lane_choice(&self) -> bool {
        self.tactics.is_some()
    }

    /// Whether the driver brakes beyond its grid's strongest braking when it must (the
    /// emergency-braking reflex of `riskfield sumo run --emergency-braking on`): a `path`
    /// driver with `emergency_braking=True`. Acts when attached.
    #[getter]
    fn emergency_braking(&self) -> bool {
        self.ego.model.reflex.is_some()
    }

    /// The driver's course.
    #[getter]
    fn course(&self) -> PyCourse {
        PyCourse {
            inner: self.course.clone(),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Driver(risk={:?}, weights={:?}, preview={}, seed={})",
            self.kind.name(),
            self.weights.as_slice(),
            self.ego.model.preview,
            self.seed
        )
    }
}

struct FleetEgo {
    /// The vehicle's id and its POI's (`riskfield:ID`), as Python strings made once.
    vid: Py<PyString>,
    poi: Py<PyString>,
    driver: Py<PyDriver>,
    state: Option<State>,
    done: bool,
    /// Its place among the lanes and its target lane (with lane choice).
    lanes: EgoLane,
}

/// Drivers attached to vehicles of a user's TraCI loop (internal to `riskfield.traci`): one
/// step of `riskfield_cosim::run`'s loop (perceive, measure, decide, place) over what
/// `riskfield.traci` read.
#[pyclass(name = "_Fleet", module = "riskfield._riskfield")]
struct Fleet {
    ids: Vec<String>,
    egos: Vec<FleetEgo>,
    slot_of: HashMap<String, usize>,
    perception: Perception,
    dt: f64,
    traffic: Vec<TrafficVehicle>,
    /// This step's placements: slot and new state (a buffer).
    placed: Vec<(usize, State)>,
}

#[pymethods]
impl Fleet {
    #[new]
    fn new(dt: f64) -> PyResult<Self> {
        check_seconds("the simulation's step length", dt)?;
        Ok(Self {
            ids: Vec::new(),
            egos: Vec::new(),
            slot_of: HashMap::new(),
            perception: Perception::new(0),
            dt,
            traffic: Vec::new(),
            placed: Vec::new(),
        })
    }

    /// Attaches `driver` to vehicle `vehicle_id`; returns its slot.
    fn add(&mut self, vehicle_id: String, driver: Bound<'_, PyDriver>) -> PyResult<usize> {
        if self.slot_of.contains_key(&vehicle_id) {
            return Err(PyValueError::new_err(format!(
                "vehicle {vehicle_id:?} is attached already"
            )));
        }
        let seed = {
            let mut d = driver
                .try_borrow_mut()
                .map_err(|_| PyValueError::new_err("this driver is in use"))?;
            if d.attached {
                return Err(PyValueError::new_err("this driver is attached to a vehicle already; give every vehicle a Driver of its own (each has its own random stream)"));
            }
            d.attached = true;
            d.seed
        };
        let slot = self.ids.len();
        self.perception.set_ego(slot, &vehicle_id);
        self.slot_of.insert(vehicle_id.clone(), slot);
        let py = driver.py();
        let (vid, poi) = (
            PyString::new(py, &vehicle_id).unbind(),
            PyString::new(py, &format!("riskfield:{vehicle_id}")).unbind(),
        );
        self.ids.push(vehicle_id);
        self.egos.push(FleetEgo {
            vid,
            poi,
            driver: driver.unbind(),
            state: None,
            done: false,
            lanes: EgoLane::new(seed),
        });
        Ok(slot)
    }

    /// Ends the drive of `vehicle_id` here (detached, removed, finished): its slot is done, its
    /// driver free to be attached again, and the id may be attached again (a new slot).
    fn detach(&mut self, py: Python<'_>, vehicle_id: &str) -> PyResult<()> {
        let slot = self.slot_of.remove(vehicle_id).ok_or_else(|| {
            PyValueError::new_err(format!("vehicle {vehicle_id:?} is not attached"))
        })?;
        let e = &mut self.egos[slot];
        e.done = true;
        if let Ok(mut d) = e.driver.bind(py).try_borrow_mut() {
            d.attached = false;
        }
        Ok(())
    }

    /// Whether slot `slot` has its model state (read from SUMO once, at departure).
    fn has_state(&self, slot: usize) -> bool {
        self.egos.get(slot).is_some_and(|e| e.state.is_some())
    }

    /// Whether any attached driver (not done) perceives road users (the `path` model).
    #[getter]
    fn needs_traffic(&self, py: Python<'_>) -> bool {
        self.egos
            .iter()
            .any(|e| !e.done && e.driver.borrow(py).kind == RiskKind::Path)
    }

    /// One step at simulation time `t` (s) from `riskfield.traci`'s reads: `states`, five
    /// numbers per slot (present, x, y, angle, speed: SUMO's frame), `fresh` (ids
    /// first seen) and `traffic` (rows of [`TrafficVehicle::ROW`]); each ego still driving is
    /// placed with the connection's `move_to_xy(id, "", -1, x, y, angle, 2,
    /// match_threshold)`, `set_speed(id, v)` and its POI's `set_position(poi, cx, cy)`.
    /// Returns `(ended, gone)`: the slots that reached the course's end (SUMO drives them
    /// from now on) and those that left the network this step.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        states: Vec<f64>,
        fresh: Vec<String>,
        traffic: Vec<f64>,
        t: f64,
        move_to_xy: &Bound<'_, PyAny>,
        set_speed: &Bound<'_, PyAny>,
        set_position: &Bound<'_, PyAny>,
        match_threshold: f64,
    ) -> PyResult<(Vec<usize>, Vec<usize>)> {
        if states.len() != 5 * self.egos.len() || traffic.len() % TrafficVehicle::ROW != 0 {
            return Err(PyValueError::new_err(
                "the reads do not match the attached vehicles",
            ));
        }
        // Perceive: the traffic of this step.
        TrafficVehicle::decode_rows(&traffic, &mut self.traffic);
        let slot_of = &self.slot_of;
        self.perception
            .ingest(fresh, &self.traffic, &|id| slot_of.get(id).copied());
        // Measure: each ego's state (SUMO's pose the first time, the model's own after).
        let mut remove = Vec::new();
        let mut gone = Vec::new();
        for (slot, e) in self.egos.iter_mut().enumerate() {
            if e.done {
                continue;
            }
            let c = &states[5 * slot..5 * slot + 5];
            let mut d = e.driver.bind(py).borrow_mut();
            if c[0] == 0.0 {
                // Gone from the network without us removing it (arrived, teleported, removed).
                if e.state.is_some() {
                    e.done = true;
                    gone.push(slot);
                }
                continue;
            }
            let (length, first) = (d.ego.body.length, e.state.is_none());
            let s = match e.state {
                Some(s) => s,
                None => {
                    let psi = angle_to_heading(c[3]);
                    let (cx, cy) = front_to_centre(c[1], c[2], psi, length);
                    let s = State::new(cx, cy, c[4], psi);
                    e.state = Some(s);
                    s
                }
            };
            if let Some(tc) = &d.tactics {
                tc.locate(&s, first, &mut e.lanes);
            }
            // The course's end, as the command line judges it (`Drive::measure`): done at the
            // last step before the front bumper reaches the finish line at its speed (SUMO maps
            // no car whose front has passed its route's last lane).
            let station = d.course.station(s.x, s.y);
            if station + 0.5 * length + s.v * self.dt >= d.course.length() - d.ego.finish.margin {
                e.done = true;
                remove.push(slot);
                continue;
            }
            let radius = d.ego.perception.radius;
            let mut scene = std::mem::take(&mut d.scene);
            self.perception
                .scene_for(slot, s.x, s.y, radius, Visibility::Everyone, &mut scene);
            d.scene = scene;
        }
        // Decide, then place.
        self.placed.clear();
        for (slot, e) in self.egos.iter_mut().enumerate() {
            let (false, Some(s)) = (e.done, e.state) else {
                continue;
            };
            let mut d = e.driver.bind(py).borrow_mut();
            let d = &mut *d;
            // Choose lane, then decide on the target lane's field: the command line's stages
            // (`riskfield_cosim::run`), with its emergency-braking reflex.
            let (length, width) = (d.ego.body.length, d.ego.body.width);
            if let Some(tc) = d.tactics.as_mut() {
                tc.choose(&mut e.lanes, Some(s), &mut d.scene, t, length);
                tc.mark_blocker(&e.lanes, Some(s), &mut d.scene, (length, width));
            }
            let field = d
                .tactics
                .as_ref()
                .and_then(|tc| tc.field_of(&e.lanes))
                .unwrap_or(&d.live);
            let (u, _) = ego_control(
                field,
                &d.weights,
                &s,
                &d.scene,
                &mut d.sampler,
                d.ego.model.reflex.as_ref(),
                (length, width),
                &mut d.ws,
            );
            d.draws += 1;
            let n = propagate(&s, u, self.dt);
            e.state = Some(n);
            self.placed.push((slot, n));
        }
        // moveToXY(keepRoute=2) to the front bumper and compass angle, setSpeed, and the
        // POI to the car's centre: the calls of `riskfield.traci`'s connection (libsumo's own
        // functions when it is libsumo), made from here rather than from a Python loop.
        let (empty, keep_route) = (intern!(py, ""), 2i32);
        for &(slot, n) in &self.placed {
            let e = &self.egos[slot];
            let length = e.driver.bind(py).borrow().ego.body.length;
            let (fx, fy) = centre_to_front(n.x, n.y, n.psi, length);
            let vid = e.vid.bind(py);
            move_to_xy.call1((
                vid,
                empty,
                -1i32,
                fx,
                fy,
                heading_to_angle(n.psi),
                keep_route,
                match_threshold,
            ))?;
            set_speed.call1((vid, n.v))?;
            set_position.call1((e.poi.bind(py), n.x, n.y))?;
        }
        Ok((remove, gone))
    }

    /// The model state `State(x, y, v, psi)` of a vehicle attached now or before (its last
    /// one; None before it departs).
    fn state(&self, py: Python<'_>, vehicle_id: &str) -> PyResult<Option<PyObject>> {
        match self.egos[self.slot(vehicle_id)?].state {
            Some(s) => Ok(Some(make_state(py, &s)?)),
            None => Ok(None),
        }
    }

    /// Whether the vehicle's drive is over (reached the course's end, left the network, or
    /// detached).
    fn finished(&self, vehicle_id: &str) -> PyResult<bool> {
        Ok(self.egos[self.slot(vehicle_id)?].done)
    }

    /// The attached vehicles' ids, in slot order.
    #[getter]
    fn ids(&self) -> Vec<String> {
        self.ids.clone()
    }
}

impl Fleet {
    /// The slot of a vehicle attached now, else its latest slot.
    fn slot(&self, vehicle_id: &str) -> PyResult<usize> {
        if let Some(&s) = self.slot_of.get(vehicle_id) {
            return Ok(s);
        }
        self.ids
            .iter()
            .rposition(|i| i == vehicle_id)
            .ok_or_else(|| {
                PyKeyError::new_err(format!("vehicle {vehicle_id:?} was never attached"))
            })
    }
}

/// The seed of driver `index` of a command-line batch run with `--seed seed` (and of its
/// SUMO run `index`, modulo 1,000,000,007).
#[pyfunction]
fn mix_seed(seed: &Bound<'_, PyAny>, index: &Bound<'_, PyAny>) -> PyResult<u64> {
    Ok(riskfield_cosim::setup::mix_seed(
        uint_of(seed, "seed")?,
        uint_of(index, "index")?,
    ))
}

/// `n` weight rows drawn from a population (`paper`, `human`, or a CSV / fit JSON file),
/// seeded: what `riskfield sample` draws.
#[pyfunction]
#[pyo3(signature = (distribution, n, seed = None))]
fn sample(
    distribution: &str,
    n: &Bound<'_, PyAny>,
    seed: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<Vec<f64>>> {
    let n = uint_of(n, "n")?;
    let seed = match seed.filter(|s| !s.is_none()) {
        Some(s) => uint_of(s, "seed")?,
        None => 0,
    };
    if n == 0 || n > 10_000_000 {
        return Err(PyValueError::new_err(format!(
            "n = {n} must be between 1 and 10000000"
        )));
    }
    let pop = riskfield_cosim::population::Population::named(distribution).map_err(value_error)?;
    Ok(pop.sample(n as usize, seed))
}

/// A preview or time-gap search from Python: None (the default), a number (fixed), a list
/// (a grid), or with `range` = (lo, hi) a continuous search.
fn search_of(
    value: Option<&Bound<'_, PyAny>>,
    range: Option<(f64, f64)>,
    tol: f64,
    what: &str,
    default: Option<riskfield_fit::profile1d::Search>,
) -> PyResult<Option<riskfield_fit::profile1d::Search>> {
    use riskfield_fit::profile1d::Search;
    let value = value.filter(|v| !v.is_none());
    let s = match (value, range) {
        (Some(_), Some(_)) => {
            return Err(PyValueError::new_err(format!(
                "{what}: give a value (a number or a list) or a search range, not both"
            )))
        }
        (None, Some((lo, hi))) => Some(Search::continuous(lo, hi, tol)),
        (Some(v), None) => match v.extract::<f64>() {
            Ok(x) => Some(Search::Fixed(x)),
            Err(_) => {
                let g: Vec<f64> = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "{what}: give a number, a list of numbers or None"
                    ))
                })?;
                if g.is_empty() {
                    return Err(PyValueError::new_err(format!("{what}: the list is empty")));
                }
                Some(Search::Grid(g))
            }
        },
        (None, None) => default,
    };
    if let Some(s) = &s {
        s.validate(what).map_err(value_error)?;
    }
    Ok(s)
}

/// What `riskfield.fit` was given to read its data from.
struct FitInput {
    course: Option<PathBuf>,
    log: Option<PathBuf>,
    fcd: Option<PathBuf>,
    vehicle: Option<String>,
    scenario: Option<PathBuf>,
    vehicle_length: Option<f64>,
    others: Option<PathBuf>,
    path: bool,
}

/// The data of a fit, read as `riskfield fit` reads them (`riskfield_fit::source`, shared
/// with the command line); messages name this function's keywords.
fn load_fit_data(a: &FitInput) -> Result<riskfield_fit::source::Loaded, String> {
    use riskfield_fit::source::{self, DataSource, LoadError, Missing, RunCar, RunCars};
    let job = match &a.fcd {
        Some(fcd) => {
            let jp = fcd.parent().unwrap_or(Path::new(".")).join("job.json");
            if jp.is_file() {
                Some((jp.clone(), riskfield_cosim::batch::Job::read(&jp).map_err(|x| format!("{x} (the job.json beside an FCD file gives the sizes of the cars its run drove)"))?))
            } else {
                None
            }
        }
        None => None,
    };
    let src = if let Some(fcd) = &a.fcd {
        DataSource::Fcd {
            fcd,
            vehicle: a.vehicle.as_deref().ok_or("fcd= needs vehicle=ID")?,
            course: a.course.as_deref(),
            scenario: a.scenario.as_deref(),
            vehicle_length: a.vehicle_length,
            run: job.as_ref().map(|(p, j)| RunCars {
                path: p.clone(),
                car: Box::new(move |id: &str| {
                    j.vehicle(id).map(|v| RunCar {
                        vtype: v.vtype,
                        length: v.length,
                        width: v.width,
                    })
                }),
            }),
        }
    } else {
        DataSource::Log {
            log: a
                .log
                .as_deref()
                .ok_or("give log= (with course=) or fcd= (with vehicle= and scenario=)")?,
            course: a.course.as_deref(),
            others: a.others.as_deref(),
        }
    };
    source::load(src, a.path).map_err(|e| match e {
        LoadError::Fit(e) => e.to_string(),
        LoadError::Missing(m) => match m {
            Missing::LogCourse => "log= needs course=FILE".into(),
            Missing::FcdCourse => "fcd= needs scenario=DIR (or course=FILE)".into(),
            Missing::FcdLength => {
                "fcd= needs scenario=DIR or vehicle_length=M to place the car centre".into()
            }
            Missing::BadLength(l) => {
                format!("vehicle_length = {l} must be a positive number of metres")
            }
            Missing::NoCourseIn(d) => format!(
                "{}: no course.json or *.course.json here; give course=",
                d.display()
            ),
            Missing::SeveralCoursesIn(d) => {
                format!("{}: several *.course.json files; give course=", d.display())
            }
        },
    })
}

/// Fits a driver's weights by maximum likelihood, as `riskfield fit` does: the same object,
/// key for key and number for number, as its fit.json.
///
/// Data: `course` + `log` (a driving log CSV; with `risk="path"` road users from `others`, a
/// CSV `t,id,x,y,psi,v,length,width`), or `fcd` + `vehicle` + `scenario` (SUMO FCD of one
/// vehicle; under `path` every other vehicle of the FCD is a road user; `vehicle_length`
/// overrides the vType's). Searches: `preview` None (the paper's grid 0.6, 0.8, 1.0, 1.2 s), a
/// number or a list; `preview_search=(lo, hi)` a continuous search; the same for `time_gap`
/// / `time_gap_search` (`path` only; default 1 s), with `search_tol`. `segments="obstacles"`
/// adds one fit per obstacle encounter; `bootstrap=N` (with `bootstrap_seed`) calibrates the
/// intervals; `smooth` is the window for derived controls; `footprint=(L, W)` the footprint
/// obstacle term (under `path`: the car's size).
#[pyfunction]
#[pyo3(signature = (course = None, log = None, preview = None, intervals = true, level = 0.95, *, fcd = None, vehicle = None, scenario = None,
    vehicle_length = None, risk = "paper", others = None, preview_search = None, time_gap = None, time_gap_search = None, search_tol = 0.01,
    segments = None, bootstrap = 0, bootstrap_seed = 0, smooth = 1, footprint = None, unbounded_scale = 1000.0))]
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    course: Option<PathBuf>,
    log: Option<PathBuf>,
    preview: Option<&Bound<'_, PyAny>>,
    intervals: bool,
    level: f64,
    fcd: Option<PathBuf>,
    vehicle: Option<String>,
    scenario: Option<PathBuf>,
    vehicle_length: Option<f64>,
    risk: &str,
    others: Option<PathBuf>,
    preview_search: Option<(f64, f64)>,
    time_gap: Option<&Bound<'_, PyAny>>,
    time_gap_search: Option<(f64, f64)>,
    search_tol: f64,
    segments: Option<&str>,
    bootstrap: usize,
    bootstrap_seed: u64,
    smooth: usize,
    footprint: Option<(f64, f64)>,
    unbounded_scale: f64,
) -> PyResult<PyObject> {
    use riskfield_fit::driving::{samples_from_rows, segment_by_obstacles, RoadUsers, Sample};
    use riskfield_fit::profile1d::Search;
    use serde_json::{json, Map, Value};
    let kind: RiskKind = risk.parse().map_err(PyValueError::new_err)?;
    let path = kind == RiskKind::Path;
    if !(level > 0.0 && level < 1.0) {
        return Err(PyValueError::new_err(format!(
            "level = {level} must be between 0 and 1"
        )));
    }
    if !(1..=100_000).contains(&smooth) {
        return Err(PyValueError::new_err(format!(
            "smooth = {smooth} must be between 1 and 100000 rows"
        )));
    }
    if bootstrap > 100_000 {
        return Err(PyValueError::new_err(format!(
            "bootstrap = {bootstrap} must be at most 100000 replicates"
        )));
    }
    let segmented = match segments {
        None => false,
        Some("obstacles") => true,
        Some(o) => {
            return Err(PyValueError::new_err(format!(
                "segments = {o:?}: the only split is \"obstacles\""
            )))
        }
    };
    if let Some((l, w)) = footprint {
        if !(l.is_finite() && l > 0.0 && w.is_finite() && w > 0.0) {
            return Err(PyValueError::new_err(format!(
                "footprint = ({l}, {w}): two positive numbers (m)"
            )));
        }
    }
    let preview = search_of(
        preview,
        preview_search,
        search_tol,
        "preview time",
        Some(Search::paper_previews()),
    )?
    .expect("a default is given");
    let time_gap_given = time_gap.is_some_and(|t| !t.is_none()) || time_gap_search.is_some();
    if !path {
        if let Some(p) = &others {
            return Err(PyValueError::new_err(format!("others = {}: road users are seen by risk=\"path\" only (the paper's model has no term for them)", p.display())));
        }
        if time_gap_given {
            return Err(PyValueError::new_err("time_gap and time_gap_search need risk=\"path\" (the paper's model has no road-user term)"));
        }
    }
    if let (Some(p), Some(_)) = (&others, &fcd) {
        return Err(PyValueError::new_err(format!(
            "others = {}: with fcd= the road users are the FCD file's other vehicles",
            p.display()
        )));
    }
    let time_gap = if path {
        search_of(
            time_gap,
            time_gap_search,
            search_tol,
            "time gap",
            Some(Search::Fixed(1.0)),
        )?
    } else {
        None
    };
    for (what, p) in [
        ("course", &course),
        ("log", &log),
        ("fcd", &fcd),
        ("scenario", &scenario),
        ("others", &others),
    ] {
        if let Some(p) = p {
            must_exist(p, what)?;
        }
    }
    let input = FitInput {
        course,
        log,
        fcd,
        vehicle,
        scenario,
        vehicle_length,
        others,
        path,
    };
    let fit_opts = riskfield_fit::FitOptions {
        intervals,
        level,
        unbounded_scale,
        bootstrap: (bootstrap > 0).then_some(riskfield_fit::Bootstrap {
            replicates: bootstrap,
            seed: bootstrap_seed,
        }),
        ..riskfield_fit::FitOptions::default()
    };
    let text = py.allow_threads(|| -> Result<String, String> {
        let riskfield_fit::source::Loaded {
            rows,
            source,
            course: course_path,
            name,
            car,
            traffic,
            skip,
        } = load_fit_data(&input)?;
        let c = Arc::new(Course::load(&course_path).map_err(|e| e.to_string())?);
        let u1 = if path { "-3:1:21" } else { "-1:1:21" };
        let grid =
            riskfield_model::ControlGrid::parse(u1, "-0.5:0.5:21").map_err(|e| e.to_string())?;
        let term = match footprint {
            Some((l, w)) => riskfield_model::ObstacleTerm::Footprint {
                length: l,
                width: w,
            },
            None => riskfield_model::ObstacleTerm::Paper,
        };
        let first = match &preview {
            Search::Fixed(p) => *p,
            Search::Grid(g) => g[0],
            Search::Continuous { lo, .. } => *lo,
        };
        let field = if path {
            let d = riskfield_model::PathRisk::default();
            let (length, width) = footprint.or(car).unwrap_or((d.length, d.width));
            let tau = match &time_gap {
                Some(Search::Fixed(t)) => *t,
                _ => d.time_gap,
            };
            RiskField::path(
                c.clone(),
                grid.clone(),
                first,
                riskfield_model::PathRisk {
                    length,
                    width,
                    time_gap: tau,
                    ..d
                },
            )
        } else {
            RiskField::new(c.clone(), grid.clone(), first, term)
        }
        .map_err(|e| e.to_string())?;
        let users = traffic.as_ref().map(|t| RoadUsers {
            traffic: t,
            skip: skip.as_deref(),
        });
        let smp = samples_from_rows(&rows, &grid, smooth, &name).map_err(|e| e.to_string())?;
        let opts = riskfield_fit::trial::TrialOptions {
            preview: preview.clone(),
            width: None,
            fit: fit_opts.clone(),
        };
        let fit_one = |label: &str, s: &[Sample]| -> Result<Map<String, Value>, String> {
            let t = riskfield_fit::trial::fit_trial_among(
                &field,
                s,
                users,
                time_gap.as_ref(),
                &opts,
                &mut (),
            )
            .map_err(|e| format!("{label}: {e}"))?;
            Ok(riskfield_fit::report::trial_json(&t, &preview, None))
        };
        let mut out = fit_one(&name, &smp.samples)?;
        out.insert("risk".into(), json!(kind.name()));
        out.insert("source".into(), source);
        out.insert("course".into(), json!(course_path));
        out.insert("controls_derived".into(), json!(smp.derived));
        out.insert("smoothing_window".into(), json!(smp.window));
        out.insert("clipped_controls".into(), json!(smp.clipped));
        if segmented {
            let f = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
            let mut results = Vec::new();
            for (k, seg) in segment_by_obstacles(&c, &smp.samples).iter().enumerate() {
                let sub: Vec<Sample> = seg.samples.iter().map(|&i| smp.samples[i]).collect();
                let mut m = Map::new();
                m.insert("segment".into(), json!(k));
                m.insert(
                    "obstacle".into(),
                    if seg.obstacle == usize::MAX {
                        Value::Null
                    } else {
                        json!(seg.obstacle)
                    },
                );
                m.insert(
                    "stations".into(),
                    json!([f(seg.stations.0), f(seg.stations.1)]),
                );
                if sub.len() < 2 {
                    m.insert("samples".into(), json!(sub.len()));
                    m.insert(
                        "error".into(),
                        json!(format!(
                            "segment {k} has {} samples; at least 2 are needed",
                            sub.len()
                        )),
                    );
                } else {
                    match fit_one(&format!("segment {k}"), &sub) {
                        Ok(r) => m.extend(r),
                        Err(e) => {
                            m.insert("samples".into(), json!(sub.len()));
                            m.insert("error".into(), json!(e));
                        }
                    }
                }
                results.push(Value::Object(m));
            }
            out.insert("segments".into(), Value::Array(results));
        }
        serde_json::to_string(&Value::Object(out)).map_err(|e| e.to_string())
    });
    let text = text.map_err(PyValueError::new_err)?;
    Ok(py
        .import("json")?
        .getattr("loads")?
        .call1((text,))?
        .unbind())
}

/// Rebuilds a pickled [`PyDriver`] (its `__reduce__`): the same arguments, then the stream
/// advanced by the draws it had taken.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn _restore_driver(
    py: Python<'_>,
    course: &PyCourse,
    weights: Vec<f64>,
    risk: &str,
    preview: f64,
    seed: u64,
    obstacle_term: &str,
    length: f64,
    width: f64,
    time_gap: f64,
    draws: u64,
    tactics: (Bound<'_, PyAny>, bool, bool),
) -> PyResult<PyDriver> {
    let (lanes, lane_choice, emergency_braking) = tactics;
    let w = weights.into_pyobject(py)?;
    let sd = seed.into_pyobject(py)?;
    let mut d = PyDriver::new(
        course,
        &w,
        risk,
        preview,
        Some(sd.as_any()),
        obstacle_term,
        length,
        width,
        time_gap,
        Some(&lanes),
        lane_choice,
        emergency_braking,
    )?;
    for _ in 0..draws {
        d.sampler.uniform();
    }
    d.draws = draws;
    Ok(d)
}

/// SUMO's pose of a vehicle (front bumper `x, y`, m; compass `angle`, degrees, 0 = north,
/// clockwise) as the model's: `(cx, cy, psi)`, the car's centre (m) and math heading (rad).
#[pyfunction]
fn from_sumo(x: f64, y: f64, angle: f64, length: f64) -> (f64, f64, f64) {
    let psi = angle_to_heading(angle);
    let (cx, cy) = front_to_centre(x, y, psi, length);
    (cx, cy, psi)
}

/// The model's pose (centre `cx, cy`, m; math heading `psi`, rad) as SUMO's: `(x, y,
/// angle)`, the front bumper (m) and compass angle (degrees): what `moveToXY` takes.
#[pyfunction]
fn to_sumo(cx: f64, cy: f64, psi: f64, length: f64) -> (f64, f64, f64) {
    let (x, y) = centre_to_front(cx, cy, psi, length);
    (x, y, heading_to_angle(psi))
}

/// A `RoadUser(x, y, psi, v, length, width)` row (the model's frame) from what SUMO reports
/// of a vehicle: `getPosition` (front bumper), `getAngle` (compass degrees), `getSpeed`,
/// `getLength`, `getWidth`.
#[pyfunction]
fn road_user_from_sumo(
    py: Python<'_>,
    x: f64,
    y: f64,
    angle: f64,
    speed: f64,
    length: f64,
    width: f64,
) -> PyResult<PyObject> {
    let (cx, cy, psi) = from_sumo(x, y, angle, length);
    Ok(ROAD_USER_T
        .get(py)
        .expect("made at import")
        .bind(py)
        .call1((cx, cy, psi, speed, length, width))?
        .unbind())
}

/// The extension module.
#[pymodule]
fn _riskfield(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let state = named_tuple(py, "State", &["x", "y", "v", "psi"], "A driver's state: the car's centre x, y (m), speed v (m/s), math heading psi (rad, counter-clockwise from +x).")?;
    let control = named_tuple(
        py,
        "Control",
        &["u1", "u2"],
        "A control: acceleration u1 (m/s^2) and turn rate u2 (rad/s).",
    )?;
    let user = named_tuple(
        py,
        "RoadUser",
        &["x", "y", "psi", "v", "length", "width"],
        "A road user or obstacle: centre x, y (m), math heading psi (rad), speed v (m/s), length and width (m). Note psi before v, unlike State.",
    )?;
    m.add("State", state.clone_ref(py))?;
    m.add("Control", control.clone_ref(py))?;
    m.add("RoadUser", user.clone_ref(py))?;
    let _ = STATE_T.set(py, state);
    let _ = CONTROL_T.set(py, control);
    let _ = ROAD_USER_T.set(py, user);
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyCourse>()?;
    m.add_class::<PyDriver>()?;
    m.add_class::<Fleet>()?;
    m.add_function(wrap_pyfunction!(mix_seed, m)?)?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_driver, m)?)?;
    m.add_function(wrap_pyfunction!(from_sumo, m)?)?;
    m.add_function(wrap_pyfunction!(to_sumo, m)?)?;
    m.add_function(wrap_pyfunction!(road_user_from_sumo, m)?)?;
    Ok(())
}
