//! The features of the paper's additive risk and cost (Eqs. vehicle-model-risk,
//! vehicle-control-cost and risk-model-form) for every control of the grid.
//!
//! For a state `x` and each control `u_j`, the preview state `x'_j = nextState(x, u_j, delta_p)`
//! gives the five paper features
//! `dc(x'_j)^2, exp(-do(x'_j)^2 / d_o^2), (v'_j - v_tgt)^2, u1_j^2, u2_j^2`;
//! `risk + cost` is their dot product with the weights `A..E`. Further non-negative features
//! can be appended with [`ExtraFeature`] (the paper's framework allows any `f_j`, `g_i`).

use crate::course::Course;
use crate::dynamics::{moving_time, propagate, Control, State, TurnCoeffs};
use crate::error::{check_positive, Result};
use crate::fastmath::{exp_neg, fixed_order_min};
use crate::grid::ControlGrid;
use crate::path::{
    fill_path_columns, PathRisk, PathScratch, PathTable, PATH_FEATURES, PATH_FEATURE_NAMES,
};
use crate::scene::{Body, Scene};
use multiversion::multiversion;
use std::sync::Arc;

/// Number of paper features.
pub const PAPER_FEATURES: usize = 5;

/// Names of the paper features, in column order.
pub const FEATURE_NAMES: [&str; 5] = ["dc^2", "obstacle_kernel", "speed_error^2", "u1^2", "u2^2"];

/// How the distance `do` to the next obstacle is measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ObstacleTerm {
    /// The paper's form: distance from the car's reference point (a point) to the obstacle
    /// centre.
    #[default]
    Paper,
    /// Footprint-aware: distance from the car's rectangle (centred on the reference point,
    /// oriented along the heading) to the obstacle's edge, zero when they overlap.
    Footprint {
        /// Car length (m).
        length: f64,
        /// Car width (m).
        width: f64,
    },
}

/// What an extra feature sees: the course, the current state, the control and its preview
/// state.
pub struct FeatureInput<'a> {
    /// The course.
    pub course: &'a Course,
    /// The current state.
    pub state: &'a State,
    /// The candidate control.
    pub control: Control,
    /// The preview state reached under the control.
    pub preview: &'a State,
}

/// A user-defined additive, non-negative feature (a risk term of the preview state or a cost
/// term of the control).
pub trait ExtraFeature: Send + Sync + std::fmt::Debug {
    /// Column name.
    fn name(&self) -> &str;
    /// The feature value; must be finite and non-negative.
    fn eval(&self, input: &FeatureInput<'_>) -> f64;
}

/// Features of every control for one state: `n_controls` rows of `n_features` columns,
/// row-major. The first [`PAPER_FEATURES`] columns are the paper's.
#[derive(Debug, Clone, Default)]
pub struct FeatureMatrix {
    n_features: usize,
    data: Vec<f64>,
}

impl FeatureMatrix {
    /// An empty matrix to be filled by [`RiskField::features`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of rows (controls).
    pub fn n_controls(&self) -> usize {
        self.data.len().checked_div(self.n_features).unwrap_or(0)
    }

    /// Number of columns (features).
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The feature row of control `j`.
    pub fn row(&self, j: usize) -> &[f64] {
        &self.data[j * self.n_features..(j + 1) * self.n_features]
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// `risk + cost` of every control: the rows' dot products with `weights`.
    pub fn energies(&self, weights: &[f64], out: &mut Vec<f64>) {
        assert_eq!(weights.len(), self.n_features, "one weight per feature");
        out.resize(self.n_controls(), 0.0);
        if let ([w0, w1, w2, w3, w4], PAPER_FEATURES) = (weights, self.n_features) {
            // The paper's five features, summed in the same order as the general case.
            for (o, r) in out.iter_mut().zip(self.data.chunks_exact(PAPER_FEATURES)) {
                *o = r[0] * w0 + r[1] * w1 + r[2] * w2 + r[3] * w3 + r[4] * w4;
            }
            return;
        }
        if let ([w0, w1, w2, w3, w4, w5], PATH_FEATURES) = (weights, self.n_features) {
            // The `path` model's six, in the same order.
            for (o, r) in out.iter_mut().zip(self.data.chunks_exact(PATH_FEATURES)) {
                *o = r[0] * w0 + r[1] * w1 + r[2] * w2 + r[3] * w3 + r[4] * w4 + r[5] * w5;
            }
            return;
        }
        for (o, r) in out.iter_mut().zip(self.data.chunks_exact(self.n_features)) {
            *o = r.iter().zip(weights).map(|(f, w)| f * w).sum::<f64>();
        }
    }
}

/// Everything the features depend on except the weights: the course, the control grid, the
/// preview time and the risk model (the paper's, with its obstacle term, or `path`).
#[derive(Debug, Clone)]
pub struct RiskField {
    course: Arc<Course>,
    grid: ControlGrid,
    preview: f64,
    obstacle_term: ObstacleTerm,
    extras: Vec<Arc<dyn ExtraFeature>>,
    /// Turn geometry of each turn rate of the grid over the whole preview time.
    turns: Arc<[TurnCoeffs]>,
    /// The `path` model's terms, when this field is one (see [`crate::path`]).
    path: Option<PathModel>,
}

/// The parts of a `path` risk field that the paper's lacks.
#[derive(Debug, Clone)]
struct PathModel {
    risk: PathRisk,
    table: Arc<PathTable>,
    /// The course's obstacles as `d_o` squares along the centre line.
    obstacles: Arc<[Body]>,
    /// The paved road per station (`[station, left, right]`, m, stations increasing) where
    /// it is known to vary along the course ([`RiskField::with_edge_profile`]).
    edges: Option<Arc<[[f64; 3]]>>,
}

impl PathModel {
    fn new(course: &Course, grid: &ControlGrid, preview: f64, risk: PathRisk) -> Self {
        let d_o = course.obstacle_diameter();
        let obstacles = course
            .obstacles()
            .iter()
            .map(|o| {
                let (_, psi) = course.point_at(course.station(o[0], o[1]));
                Body::new(o[0], o[1], psi, 0.0, d_o, d_o)
            })
            .collect();
        Self {
            risk,
            table: Arc::new(PathTable::new(grid, preview, risk.instants)),
            obstacles,
            edges: None,
        }
    }
}

/// Which risk model a field uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RiskKind {
    /// The paper's: risks at the preview state only, the next obstacle's kernel (weights A..E).
    #[default]
    Paper,
    /// Risks along the previewed path, obstacles with their sizes, road users (A..F).
    Path,
}

impl RiskKind {
    /// `paper` or `path`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Path => "path",
        }
    }

    /// The weight names of the model, in feature order.
    pub fn weight_names(self) -> &'static [&'static str] {
        match self {
            Self::Paper => &["A", "B", "C", "D", "E"],
            Self::Path => &["A", "B", "C", "D", "E", "F"],
        }
    }
}

impl std::str::FromStr for RiskKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "path" => Ok(Self::Path),
            _ => Err(format!("unknown risk model {s:?} (expected paper or path)")),
        }
    }
}

static EMPTY_SCENE: std::sync::OnceLock<Scene> = std::sync::OnceLock::new();

fn empty_scene() -> &'static Scene {
    EMPTY_SCENE.get_or_init(Scene::new)
}

fn turn_table(grid: &ControlGrid, preview: f64) -> Arc<[TurnCoeffs]> {
    let u2 = grid.u2_axis();
    (0..u2.count())
        .map(|j| TurnCoeffs::new(u2.value(j), preview))
        .collect()
}

/// Scratch space reused across decisions so that a decision allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    cols: Columns,
    u1s: Vec<f64>,
    previews: Vec<State>,
    matrix: FeatureMatrix,
    column_energies: Vec<f64>,
    path: PathScratch,
}

/// The previews of every control and their features, column by column of the grid (see
/// [`RiskField::fill_columns`]).
#[derive(Debug, Clone, Default)]
struct Columns {
    x: Vec<f64>,
    y: Vec<f64>,
    v: Vec<f64>,
    psi: Vec<f64>,
    d2: Vec<f64>,
    kernel: Vec<f64>,
    gap: Vec<f64>,
}

impl Columns {
    fn resize(&mut self, n: usize) {
        for buf in [
            &mut self.x,
            &mut self.y,
            &mut self.v,
            &mut self.psi,
            &mut self.d2,
            &mut self.kernel,
            &mut self.gap,
        ] {
            buf.resize(n, 0.0);
        }
    }
}

impl RiskField {
    /// A risk field; `preview` (delta_p, s) must be positive and finite.
    pub fn new(
        course: Arc<Course>,
        grid: ControlGrid,
        preview: f64,
        obstacle_term: ObstacleTerm,
    ) -> Result<Self> {
        check_positive("preview", preview)?;
        if let ObstacleTerm::Footprint { length, width } = obstacle_term {
            check_positive("length", length)?;
            check_positive("width", width)?;
        }
        let turns = turn_table(&grid, preview);
        Ok(Self {
            course,
            grid,
            preview,
            obstacle_term,
            extras: Vec::new(),
            turns,
            path: None,
        })
    }

    /// A `path` risk field (see [`crate::path`]): six features, weights A..F.
    pub fn path(
        course: Arc<Course>,
        grid: ControlGrid,
        preview: f64,
        risk: PathRisk,
    ) -> Result<Self> {
        risk.validate()?;
        let term = ObstacleTerm::Footprint {
            length: risk.length,
            width: risk.width,
        };
        let mut f = Self::new(course, grid, preview, term)?;
        f.path = Some(PathModel::new(&f.course, &f.grid, preview, risk));
        Ok(f)
    }

    /// A field of either kind: `paper` with `obstacle_term`, or `path` with `risk`.
    pub fn of_kind(
        kind: RiskKind,
        course: Arc<Course>,
        grid: ControlGrid,
        preview: f64,
        obstacle_term: ObstacleTerm,
        risk: PathRisk,
    ) -> Result<Self> {
        match kind {
            RiskKind::Paper => Self::new(course, grid, preview, obstacle_term),
            RiskKind::Path => Self::path(course, grid, preview, risk),
        }
    }

    /// A `path` field whose road edges (when its [`PathRisk::edges`] are on) are those of
    /// `profile` at the car's station: `[station, left, right]` (m, stations increasing;
    /// linear between samples, the end samples beyond them), for a road whose width changes
    /// along the course (lanes added or dropped). The paper's field is returned unchanged.
    pub fn with_edge_profile(mut self, profile: Vec<[f64; 3]>) -> Self {
        if let Some(p) = &mut self.path {
            p.edges = (!profile.is_empty()).then(|| profile.into());
        }
        self
    }

    /// The speed term's target at `state` among `scene`: the desired speed
    /// ([`RiskField::target_speed_in`]: the scene's for a `path` field, else the course's), or
    /// for a `path` field with a [`PathRisk::speed_horizon`] the speed its leader lets it
    /// reach below that ([`crate::path::speed_target`]).
    pub fn speed_target(&self, state: &State, scene: &Scene) -> f64 {
        match &self.path {
            Some(p) if p.risk.speed_horizon.is_some() => {
                crate::path::speed_target(&p.risk, &self.course, state, scene)
            }
            _ => self.target_speed_in(scene),
        }
    }

    /// Which risk model this field is.
    pub fn kind(&self) -> RiskKind {
        if self.path.is_some() {
            RiskKind::Path
        } else {
            RiskKind::Paper
        }
    }

    /// The `path` model's shape parameters, when this is a `path` field.
    pub fn path_risk(&self) -> Option<&PathRisk> {
        self.path.as_ref().map(|p| &p.risk)
    }

    /// A copy of a `path` field with another road-user time gap `tau` (a paper field is
    /// returned unchanged).
    pub fn with_time_gap(&self, tau: f64) -> Result<Self> {
        match &self.path {
            None => Ok(self.clone()),
            Some(p) => {
                let risk = p.risk.with_time_gap(tau)?;
                Ok(Self {
                    path: Some(PathModel { risk, ..p.clone() }),
                    ..self.clone()
                })
            }
        }
    }

    /// Appends an extra feature column.
    pub fn with_extra(mut self, f: Arc<dyn ExtraFeature>) -> Self {
        self.extras.push(f);
        self
    }

    /// The course.
    pub fn course(&self) -> &Arc<Course> {
        &self.course
    }

    /// The control grid.
    pub fn grid(&self) -> &ControlGrid {
        &self.grid
    }

    /// The preview time delta_p (s).
    pub fn preview(&self) -> f64 {
        self.preview
    }

    /// The obstacle term.
    pub fn obstacle_term(&self) -> ObstacleTerm {
        self.obstacle_term
    }

    /// A copy with another preview time.
    pub fn with_preview(&self, preview: f64) -> Result<Self> {
        check_positive("preview", preview)?;
        let path = self.path.as_ref().map(|p| PathModel {
            edges: p.edges.clone(),
            ..PathModel::new(&self.course, &self.grid, preview, p.risk)
        });
        Ok(Self {
            preview,
            turns: turn_table(&self.grid, preview),
            path,
            ..self.clone()
        })
    }

    /// A copy whose course has another obstacle diameter `d_o`, the width of the obstacle
    /// kernel (extra features are kept).
    pub fn with_obstacle_diameter(&self, d_o: f64) -> Result<Self> {
        let course = Arc::new(self.course.with_obstacle_diameter(d_o)?);
        let path = self.path.as_ref().map(|p| PathModel {
            edges: p.edges.clone(),
            ..PathModel::new(&course, &self.grid, self.preview, p.risk)
        });
        Ok(Self {
            course,
            path,
            ..self.clone()
        })
    }

    /// Number of feature columns.
    pub fn n_features(&self) -> usize {
        self.base_features() + self.extras.len()
    }

    /// Number of the model's own feature columns (5 for `paper`, 6 for `path`).
    fn base_features(&self) -> usize {
        if self.path.is_some() {
            PATH_FEATURES
        } else {
            PAPER_FEATURES
        }
    }

    /// Names of the feature columns.
    pub fn feature_names(&self) -> Vec<String> {
        let base: &[&str] = if self.path.is_some() {
            &PATH_FEATURE_NAMES
        } else {
            &FEATURE_NAMES
        };
        base.iter()
            .map(|s| s.to_string())
            .chain(self.extras.iter().map(|e| e.name().to_string()))
            .collect()
    }

    /// The target speed of the speed term C among `scene`: the course's, or under `path` the
    /// driver's own desired speed when the scene carries one ([`Scene::set_desired_speed`]).
    /// The paper's field always takes the course's.
    pub fn target_speed_in(&self, scene: &Scene) -> f64 {
        match (&self.path, scene.desired_speed()) {
            (Some(_), Some(v)) => v,
            _ => self.course.target_speed(),
        }
    }

    /// The obstacle the kernel looks at from `state`: the first whose station is strictly
    /// greater than the station of the current position.
    pub fn next_obstacle(&self, state: &State) -> Option<[f64; 2]> {
        let st = self.course.station(state.x, state.y);
        self.course
            .next_obstacle_after(st)
            .map(|i| self.course.obstacles()[i])
    }

    /// Fills `out` with the features of every grid control at `state` (no road users).
    pub fn features(&self, state: &State, scratch: &mut Scratch, out: &mut FeatureMatrix) {
        features_dispatch(self, state, empty_scene(), scratch, out);
    }

    /// [`RiskField::features`] among the road users and obstacles of `scene` (which only a
    /// `path` field sees).
    pub fn features_in(
        &self,
        state: &State,
        scene: &Scene,
        scratch: &mut Scratch,
        out: &mut FeatureMatrix,
    ) {
        features_dispatch(self, state, scene, scratch, out);
    }

    #[inline(always)]
    fn features_impl(
        &self,
        state: &State,
        scene: &Scene,
        scratch: &mut Scratch,
        out: &mut FeatureMatrix,
    ) {
        let (n, k) = (self.grid.len(), self.n_features());
        let base = self.base_features();
        let n2 = self.grid.u2_axis().count();
        out.n_features = k;
        out.data.resize(n * k, 0.0);
        let data = &mut out.data[..n * k];
        let controls = self.grid.controls();
        let mut previews = std::mem::take(&mut scratch.previews);
        previews.clear();
        let keep_previews = !self.extras.is_empty();
        if keep_previews {
            previews.resize(n, *state);
        }
        self.fill_columns(state, scene, scratch);
        let (n1, v_tgt, cols) = (
            self.grid.u1_axis().count(),
            self.speed_target(state, scene),
            &scratch.cols,
        );
        for j in 0..n2 {
            for i in 0..n1 {
                let (idx, c) = (i * n2 + j, j * n1 + i);
                let u = controls[idx];
                let dv = cols.v[c] - v_tgt;
                let row = &mut data[idx * k..idx * k + base];
                row[0] = cols.d2[c];
                row[1] = cols.kernel[c];
                row[2] = dv * dv;
                row[3] = u.u1 * u.u1;
                row[4] = u.u2 * u.u2;
                if base == PATH_FEATURES {
                    row[5] = cols.gap[c];
                }
                if keep_previews {
                    previews[idx] = State {
                        x: cols.x[c],
                        y: cols.y[c],
                        v: cols.v[c],
                        psi: cols.psi[c],
                    };
                }
            }
        }
        if keep_previews {
            for (idx, p) in previews.iter().enumerate() {
                let input = FeatureInput {
                    course: &self.course,
                    state,
                    control: controls[idx],
                    preview: p,
                };
                for (e, f) in self.extras.iter().enumerate() {
                    out.data[idx * k + base + e] = f.eval(&input);
                }
            }
        }
        scratch.previews = previews;
    }

    /// `risk + cost` of every grid control at `state` for one weight per feature column,
    /// written into `out`: the same numbers, bit for bit, as [`RiskField::features`] followed
    /// by [`FeatureMatrix::energies`], without storing the features (the decision's path).
    pub fn energies(
        &self,
        state: &State,
        weights: &[f64],
        scratch: &mut Scratch,
        out: &mut Vec<f64>,
    ) {
        self.energies_in(state, empty_scene(), weights, scratch, out)
    }

    /// [`RiskField::energies`] among the road users and obstacles of `scene`.
    pub fn energies_in(
        &self,
        state: &State,
        scene: &Scene,
        weights: &[f64],
        scratch: &mut Scratch,
        out: &mut Vec<f64>,
    ) {
        assert_eq!(weights.len(), self.n_features(), "one weight per feature");
        energies_dispatch(self, state, scene, weights, scratch, out);
    }

    #[inline(always)]
    fn energies_impl(
        &self,
        state: &State,
        scene: &Scene,
        weights: &[f64],
        scratch: &mut Scratch,
        out: &mut Vec<f64>,
    ) {
        if !self.extras.is_empty() {
            let mut fm = std::mem::take(&mut scratch.matrix);
            self.features_impl(state, scene, scratch, &mut fm);
            fm.energies(weights, out);
            scratch.matrix = fm;
            return;
        }
        let n2 = self.grid.u2_axis().count();
        out.resize(self.grid.len(), 0.0);
        let [w0, w1, w2, w3, w4] = [weights[0], weights[1], weights[2], weights[3], weights[4]];
        self.fill_columns(state, scene, scratch);
        if self.path.is_some() {
            let v_tgt = self.speed_target(state, scene);
            self.path_energies(weights, v_tgt, scratch, out);
            return;
        }
        let (n1, v_tgt, cols) = (
            self.grid.u1_axis().count(),
            self.course.target_speed(),
            &scratch.cols,
        );
        let controls = self.grid.controls();
        let u1s = &scratch.u1s[..n1];
        let col_e = &mut scratch.column_energies;
        col_e.resize(n1, 0.0);
        for j in 0..n2 {
            let u2 = controls[j].u2;
            let c4 = (u2 * u2) * w4;
            let range = j * n1..(j + 1) * n1;
            let (d2, kernel, v) = (
                &cols.d2[range.clone()],
                &cols.kernel[range.clone()],
                &cols.v[range],
            );
            let e = &mut col_e[..n1];
            for i in 0..n1 {
                let dv = v[i] - v_tgt;
                // The terms in the order of FeatureMatrix::energies.
                e[i] = d2[i] * w0 + kernel[i] * w1 + (dv * dv) * w2 + (u1s[i] * u1s[i]) * w3 + c4;
            }
            for (o, &e) in out[j..].iter_mut().step_by(n2).zip(e.iter()) {
                *o = e;
            }
        }
    }

    /// The energies of a `path` field from its filled columns, in the order of
    /// [`FeatureMatrix::energies`].
    #[inline(always)]
    fn path_energies(&self, weights: &[f64], v_tgt: f64, scratch: &mut Scratch, out: &mut [f64]) {
        let (n1, n2) = (self.grid.u1_axis().count(), self.grid.u2_axis().count());
        let [w0, w1, w2, w3, w4, w5] = [
            weights[0], weights[1], weights[2], weights[3], weights[4], weights[5],
        ];
        let (cols, controls) = (&scratch.cols, self.grid.controls());
        let u1s = &scratch.u1s[..n1];
        for j in 0..n2 {
            let u2 = controls[j].u2;
            let c4 = (u2 * u2) * w4;
            for i in 0..n1 {
                let c = j * n1 + i;
                let dv = cols.v[c] - v_tgt;
                out[i * n2 + j] = cols.d2[c] * w0
                    + cols.kernel[c] * w1
                    + (dv * dv) * w2
                    + (u1s[i] * u1s[i]) * w3
                    + c4
                    + cols.gap[c] * w5;
            }
        }
    }

    /// Fills `scratch.cols` with the previews of every control, their centre-line distances
    /// and obstacle kernels (and, for `path`, the road-user term), one column of the grid (all
    /// u1 at one turn rate u2) at a time: entry `j * n1 + i` is control `i * n2 + j`.
    #[inline(always)]
    fn fill_columns(&self, state: &State, scene: &Scene, scratch: &mut Scratch) {
        let n2 = self.grid.u2_axis().count();
        let n1 = self.grid.u1_axis().count();
        let Scratch {
            cols,
            u1s,
            path: path_scratch,
            ..
        } = scratch;
        cols.resize(n1 * n2);

        let v0 = state.v.max(0.0);
        let (sp, cp) = (libm::sin(state.psi), libm::cos(state.psi));
        let t = self.preview;
        let obstacle = self.next_obstacle(state);
        let d_o = self.course.obstacle_diameter();
        let inv_do2 = 1.0 / (d_o * d_o);
        let controls = self.grid.controls();

        // The grid is a product of its axes: row i of every column has the same u1.
        u1s.clear();
        u1s.extend((0..n1).map(|i| controls[i * n2].u1));
        let u1s = &u1s[..n1];
        // No control stops within the preview (the speed is monotone in u1): every preview
        // then comes from the same branch-free formula, which the compiler vectorises.
        let none_stop = u1s.iter().all(|&u1| moving_time(v0, u1, t) >= t);

        // Controls sharing a turn rate share the turn geometry and, unless they stop within
        // the preview, the preview heading: one set of trig per column of the grid.
        for j in 0..n2 {
            let range = j * n1..(j + 1) * n1;
            // Slices of one length: the loops below then index without re-reading vectors.
            let (xs, ys, vs, psis) = (
                &mut cols.x[range.clone()],
                &mut cols.y[range.clone()],
                &mut cols.v[range.clone()],
                &mut cols.psi[range],
            );
            let u2 = self.grid.u2_axis().value(j);
            let c = self.turns[j];
            let psi = state.psi + u2 * t;
            let (a0, c0) = (v0 * c.a0, v0 * c.c0);
            let moving = |i: usize, xs: &mut [f64], ys: &mut [f64], vs: &mut [f64]| {
                let u1 = u1s[i];
                let along = a0 + u1 * c.a1;
                let cross = c0 + u1 * c.c1;
                xs[i] = state.x + along * cp - cross * sp;
                ys[i] = state.y + along * sp + cross * cp;
                vs[i] = v0 + u1 * t;
            };
            if none_stop {
                for i in 0..n1 {
                    moving(i, xs, ys, vs);
                }
                psis.fill(psi);
            } else {
                for i in 0..n1 {
                    let u = controls[i * n2 + j];
                    debug_assert_eq!(u.u1, u1s[i]);
                    if moving_time(v0, u.u1, t) < t {
                        let p = propagate(state, u, t);
                        (xs[i], ys[i], vs[i], psis[i]) = (p.x, p.y, p.v, p.psi);
                    } else {
                        moving(i, xs, ys, vs);
                        psis[i] = psi;
                    }
                }
            }
        }
        // Centre-line distances of all previews in one batch: its runs span neighbouring
        // columns, which share their candidate segments.
        self.course.distance2_batch(&cols.x, &cols.y, &mut cols.d2);
        if let Some(p) = &self.path {
            if scene.lane_offset() != 0.0 {
                let (xs, ys) = (&cols.x, &cols.y);
                crate::path::shift_centre_line(&self.course, state, scene, xs, ys, &mut cols.d2);
            }
            let d_o = self.course.obstacle_diameter();
            fill_path_columns(
                &p.risk,
                &p.table,
                &self.grid,
                &self.course,
                &p.obstacles,
                p.edges.as_deref(),
                d_o,
                state,
                scene,
                path_scratch,
                &mut cols.kernel,
                &mut cols.gap,
            );
            return;
        }
        for j in 0..n2 {
            let range = j * n1..(j + 1) * n1;
            let (xs, ys, psis, z) = (
                &cols.x[range.clone()],
                &cols.y[range.clone()],
                &cols.psi[range.clone()],
                &mut cols.kernel[range],
            );
            let u2 = self.grid.u2_axis().value(j);
            let psi = state.psi + u2 * t;
            // The obstacle kernel; exp(-z) is below 1e-307 (and taken as 0) beyond z = 708,
            // which is where it is for every control of most states.
            let mut zmin = f64::INFINITY;
            if let Some(o) = obstacle {
                let column_trig = match self.obstacle_term {
                    ObstacleTerm::Paper => (0.0, 0.0),
                    ObstacleTerm::Footprint { .. } => (libm::sin(psi), libm::cos(psi)),
                };
                match (none_stop, self.obstacle_term) {
                    (true, ObstacleTerm::Paper) => {
                        for ((z, &x), &y) in z.iter_mut().zip(xs).zip(ys) {
                            let (dx, dy) = (o[0] - x, o[1] - y);
                            *z = (dx * dx + dy * dy) * inv_do2;
                        }
                    }
                    (true, _) => {
                        for i in 0..n1 {
                            z[i] = self.obstacle_distance2_trig(xs[i], ys[i], column_trig, o)
                                * inv_do2;
                        }
                    }
                    (false, _) => {
                        for i in 0..n1 {
                            let trig = if psis[i] == psi {
                                column_trig
                            } else {
                                (libm::sin(psis[i]), libm::cos(psis[i]))
                            };
                            z[i] = self.obstacle_distance2_trig(xs[i], ys[i], trig, o) * inv_do2;
                        }
                    }
                }
                zmin = fixed_order_min(z);
            }
            let any_near = zmin <= EXP_CUTOFF;
            if any_near {
                for zi in z.iter_mut() {
                    *zi = exp_neg(*zi);
                }
            } else {
                z.fill(0.0);
            }
        }
    }

    /// `do^2` of a preview position under the selected term, with the sine and cosine of the
    /// preview heading (used by the footprint term only).
    #[inline(always)]
    fn obstacle_distance2_trig(&self, x: f64, y: f64, (s, c): (f64, f64), o: [f64; 2]) -> f64 {
        let (dx, dy) = (o[0] - x, o[1] - y);
        match self.obstacle_term {
            ObstacleTerm::Paper => dx * dx + dy * dy,
            ObstacleTerm::Footprint { length, width } => {
                let d = rect_point_distance_trig(dx, dy, s, c, length, width)
                    - 0.5 * self.course.obstacle_diameter();
                let d = d.max(0.0);
                d * d
            }
        }
    }

    /// Squared obstacle distance `do^2` of a preview state under the selected term.
    #[inline]
    pub fn obstacle_distance2(&self, p: &State, o: [f64; 2]) -> f64 {
        let trig = match self.obstacle_term {
            ObstacleTerm::Paper => (0.0, 0.0),
            ObstacleTerm::Footprint { .. } => (libm::sin(p.psi), libm::cos(p.psi)),
        };
        self.obstacle_distance2_trig(p.x, p.y, trig, o)
    }
}

// The hot loops, compiled once for baseline x86-64 (SSE2) and once with AVX2, chosen at run
// time. The two give the same bits: every operation is an IEEE-754 add, multiply, divide,
// square root or comparison, lane by lane, in the same order, and neither uses fused
// multiply-add (Rust never contracts a * b + c on its own).
#[multiversion(targets("x86_64+avx2"))]
fn features_dispatch(
    field: &RiskField,
    state: &State,
    scene: &Scene,
    scratch: &mut Scratch,
    out: &mut FeatureMatrix,
) {
    field.features_impl(state, scene, scratch, out)
}

#[multiversion(targets("x86_64+avx2"))]
fn energies_dispatch(
    field: &RiskField,
    state: &State,
    scene: &Scene,
    weights: &[f64],
    scratch: &mut Scratch,
    out: &mut Vec<f64>,
) {
    field.energies_impl(state, scene, weights, scratch, out)
}

/// Above this, `exp(-z)` is taken as 0 (see [`exp_neg`]).
const EXP_CUTOFF: f64 = 708.0;

/// Distance from a rectangle (centre at the origin, heading `psi`, `length` x `width`) to the
/// point (dx, dy); zero inside.
#[inline]
pub fn rect_point_distance(dx: f64, dy: f64, psi: f64, length: f64, width: f64) -> f64 {
    rect_point_distance_trig(dx, dy, libm::sin(psi), libm::cos(psi), length, width)
}

/// [`rect_point_distance`] with the sine `s` and cosine `c` of the heading.
#[inline(always)]
fn rect_point_distance_trig(dx: f64, dy: f64, s: f64, c: f64, length: f64, width: f64) -> f64 {
    let along = dx * c + dy * s;
    let cross = -dx * s + dy * c;
    let ea = (along.abs() - 0.5 * length).max(0.0);
    let ec = (cross.abs() - 0.5 * width).max(0.0);
    ea.hypot(ec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::CourseFile;
    use crate::dynamics::propagate;
    use proptest::prelude::*;

    pub(crate) fn s_course() -> Arc<Course> {
        let mut pts = Vec::new();
        for i in 0..=400 {
            let x = i as f64;
            pts.push([x, 10.0 * (x / 60.0).sin()]);
        }
        Arc::new(
            Course::new(CourseFile::new(
                pts,
                vec![[120.0, 10.0 * 2.0f64.sin()], [300.0, 10.0 * 5.0f64.sin()]],
            ))
            .unwrap(),
        )
    }

    #[test]
    fn features_match_direct_evaluation() {
        let course = s_course();
        for term in [
            ObstacleTerm::Paper,
            ObstacleTerm::Footprint {
                length: 4.5,
                width: 1.8,
            },
        ] {
            let rf =
                RiskField::new(course.clone(), ControlGrid::paper_default(), 1.2, term).unwrap();
            for state in [
                State::new(100.0, 8.0, 20.0, 0.1),
                State::new(5.0, 1.0, 0.4, -0.2),
                State::new(110.0, 9.0, 8.0, 0.3),
            ] {
                let mut m = FeatureMatrix::new();
                rf.features(&state, &mut Scratch::default(), &mut m);
                assert_eq!(m.n_controls(), 441);
                let obs = rf.next_obstacle(&state).unwrap();
                for (j, &u) in rf.grid().controls().iter().enumerate() {
                    let p = propagate(&state, u, 1.2);
                    let dc = course.nearest_brute_force(p.x, p.y).distance;
                    let row = m.row(j);
                    assert!(
                        (row[0] - dc * dc).abs() <= 1e-9 * (1.0 + dc * dc),
                        "{} vs {}",
                        row[0],
                        dc * dc
                    );
                    let k = (-rf.obstacle_distance2(&p, obs) / 0.09).exp();
                    assert!((row[1] - k).abs() < 1e-12);
                    assert!((row[2] - (p.v - 20.0).powi(2)).abs() < 1e-9);
                    assert_eq!(row[3], u.u1 * u.u1);
                    assert_eq!(row[4], u.u2 * u.u2);
                }
            }
        }
    }

    #[test]
    fn energies_equal_features_dot_weights_bit_for_bit() {
        let course = s_course();
        let w = [1.3, 40.0, 0.07, 2.5, 31.0];
        for term in [
            ObstacleTerm::Paper,
            ObstacleTerm::Footprint {
                length: 4.5,
                width: 1.8,
            },
        ] {
            let rf =
                RiskField::new(course.clone(), ControlGrid::paper_default(), 1.2, term).unwrap();
            // Near a tire, far from one, stopping within the preview, and standing still.
            for state in [
                State::new(100.0, 8.0, 20.0, 0.1),
                State::new(119.0, 10.0 * 2.0f64.sin(), 2.0, 0.0),
                State::new(5.0, 1.0, 0.4, -0.2),
                State::new(50.0, 7.0, 0.0, 0.3),
            ] {
                let mut scratch = Scratch::default();
                let mut m = FeatureMatrix::new();
                rf.features(&state, &mut scratch, &mut m);
                let (mut a, mut b) = (Vec::new(), Vec::new());
                m.energies(&w, &mut a);
                rf.energies(&state, &w, &mut scratch, &mut b);
                assert_eq!(a.len(), 441);
                assert!(
                    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{state:?}"
                );
            }
        }
    }

    fn busy_scene() -> Scene {
        let mut scene = Scene::new();
        scene
            .push_user(Body::new(128.0, 10.0 * 2.1f64.sin(), 0.1, 10.0, 4.5, 1.8))
            .unwrap();
        scene
            .push_user(Body::new(
                112.0,
                10.0 * 1.9f64.sin() + 3.0,
                0.2,
                25.0,
                12.0,
                2.5,
            ))
            .unwrap();
        scene
            .push_obstacle(Body::new(
                125.0,
                10.0 * 2.1f64.sin() - 1.5,
                0.3,
                0.0,
                12.0,
                2.5,
            ))
            .unwrap();
        scene
    }

    #[test]
    fn path_energies_equal_features_dot_weights_bit_for_bit() {
        let course = s_course();
        let w = [1.3, 40.0, 0.07, 2.5, 31.0, 7.0];
        let rf = RiskField::path(
            course,
            ControlGrid::paper_default(),
            1.2,
            PathRisk::default(),
        )
        .unwrap();
        assert_eq!(rf.n_features(), 6);
        let scene = busy_scene();
        for state in [
            State::new(100.0, 8.0, 20.0, 0.1),
            State::new(119.0, 10.0 * 2.0f64.sin(), 2.0, 0.0),
            State::new(5.0, 1.0, 0.4, -0.2),
        ] {
            let mut scratch = Scratch::default();
            let mut m = FeatureMatrix::new();
            rf.features_in(&state, &scene, &mut scratch, &mut m);
            let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
            m.energies(&w, &mut a);
            rf.energies_in(&state, &scene, &w, &mut scratch, &mut b);
            rf.energies_impl(&state, &scene, &w, &mut scratch, &mut c);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{state:?}"
            );
            assert!(
                a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{state:?}"
            );
        }
    }

    /// A `path` driver's own desired speed in the scene is the speed term's target, bit for
    /// bit as a course whose target speed it is; the paper's field keeps the course's.
    #[test]
    fn a_scene_desired_speed_is_the_path_speed_target() {
        let course = s_course();
        let fast = Arc::new(
            Course::new(CourseFile {
                target_speed: 27.5,
                ..course.to_file()
            })
            .unwrap(),
        );
        let w = [1.3, 40.0, 0.07, 2.5, 31.0, 7.0];
        let path = |c: &Arc<Course>| {
            RiskField::path(
                c.clone(),
                ControlGrid::path_default(),
                1.2,
                PathRisk::default(),
            )
            .unwrap()
        };
        let mut scene = busy_scene();
        scene.set_desired_speed(Some(27.5)).unwrap();
        let state = State::new(100.0, 8.0, 20.0, 0.1);
        let (mut a, mut b, mut m, mut n) = (
            Vec::new(),
            Vec::new(),
            FeatureMatrix::new(),
            FeatureMatrix::new(),
        );
        path(&course).energies_in(&state, &scene, &w, &mut Scratch::default(), &mut a);
        path(&fast).energies_in(&state, &busy_scene(), &w, &mut Scratch::default(), &mut b);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        path(&course).features_in(&state, &scene, &mut Scratch::default(), &mut m);
        path(&fast).features_in(&state, &busy_scene(), &mut Scratch::default(), &mut n);
        assert_eq!(m.row(17), n.row(17));
        assert_eq!(path(&course).target_speed_in(&scene), 27.5);
        let paper = RiskField::new(
            course,
            ControlGrid::paper_default(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        assert_eq!(paper.target_speed_in(&scene), 20.0);
        assert!(scene.set_desired_speed(Some(f64::NAN)).is_err());
        assert!(scene.set_desired_speed(Some(-1.0)).is_err());
    }

    #[test]
    fn an_edge_profile_gives_the_road_edges_at_the_cars_station() {
        let course = s_course();
        let risk = PathRisk {
            edges: Some((4.8, 1.6)),
            ..PathRisk::default()
        };
        let field = || RiskField::path(course.clone(), ControlGrid::paper_default(), 1.2, risk);
        let constant = field().unwrap();
        // A profile equal to the constant edges everywhere: the same energies, bit for bit.
        let same = field()
            .unwrap()
            .with_edge_profile(vec![[0.0, 4.8, 1.6], [1000.0, 4.8, 1.6]]);
        // A lane added on the right from station 50 on: the right edge moves 3.2 m out.
        let wider = field().unwrap().with_edge_profile(vec![
            [0.0, 4.8, 1.6],
            [50.0, 4.8, 1.6],
            [52.0, 4.8, 4.8],
        ]);
        let w = [1.3, 40.0, 0.07, 2.5, 31.0, 7.0];
        let scene = Scene::default();
        let energies = |f: &RiskField, s: &State| {
            let mut out = Vec::new();
            f.energies_in(s, &scene, &w, &mut Scratch::default(), &mut out);
            out
        };
        // The car near the right edge, before and after station 50.
        let right_of = |station: f64| {
            let ([x, y], h) = course.point_at(station);
            State::new(x + h.sin(), y - h.cos(), 15.0, h)
        };
        let (before, after) = (right_of(20.0), right_of(100.0));
        for s in [&before, &after] {
            let (a, b) = (energies(&constant, s), energies(&same, s));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        assert_eq!(energies(&constant, &before), energies(&wider, &before));
        assert_ne!(energies(&constant, &after), energies(&wider, &after));
    }

    #[test]
    fn paper_fields_ignore_the_scene() {
        let rf = RiskField::new(
            s_course(),
            ControlGrid::paper_default(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        let state = State::new(100.0, 8.0, 20.0, 0.1);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        rf.energies(
            &state,
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &mut Scratch::default(),
            &mut a,
        );
        let mut scene = busy_scene();
        scene.set_desired_speed(Some(31.0)).unwrap();
        rf.energies_in(
            &state,
            &scene,
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &mut Scratch::default(),
            &mut b,
        );
        assert_eq!(a, b);
        // Nor a lane change's reference offset (the `path` field's alone).
        let mut changing = busy_scene();
        changing.set_lane_offset(-3.2).unwrap();
        let mut c = Vec::new();
        rf.energies_in(
            &state,
            &changing,
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &mut Scratch::default(),
            &mut c,
        );
        assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn a_lane_offset_moves_the_path_fields_centre_line_reference() {
        // On the S-bend, a car 2.5 m right of the centre line and turned: every preview's A
        // feature is its squared distance to the line `offset` m left of the centre line,
        // from its exact signed offset; the other features do not change.
        let course = s_course();
        let rf = RiskField::path(
            course.clone(),
            ControlGrid::path_default(),
            1.2,
            crate::path::PathRisk::default(),
        )
        .unwrap();
        let ([x, y], th) = course.point_at(150.0);
        let state = State::new(x + 2.5 * th.sin(), y - 2.5 * th.cos(), 20.0, th + 0.05);
        let (mut plain, mut moved) = (FeatureMatrix::new(), FeatureMatrix::new());
        let mut scene = busy_scene();
        rf.features_in(&state, &scene, &mut Scratch::default(), &mut plain);
        for offset in [-2.5, -1.0, 0.7] {
            scene.set_lane_offset(offset).unwrap();
            rf.features_in(&state, &scene, &mut Scratch::default(), &mut moved);
            for (j, &u) in rf.grid().controls().iter().enumerate() {
                let p = propagate(&state, u, 1.2);
                let n = course.nearest_brute_force(p.x, p.y).lateral;
                let want = (n - offset) * (n - offset);
                let row = moved.row(j);
                assert!(
                    (row[0] - want).abs() <= 1e-9 * (1.0 + want),
                    "{row:?} {want}"
                );
                assert_eq!(row[1..], plain.row(j)[1..]);
            }
        }
        // Aiming at the line 2.5 m right, where the car is, the control the A term likes
        // best turns less to the left than the one aiming at the centre line.
        scene.set_lane_offset(-2.5).unwrap();
        rf.features_in(&state, &scene, &mut Scratch::default(), &mut moved);
        let best_turn = |m: &FeatureMatrix| {
            let j = (0..m.n_controls())
                .min_by(|&a, &b| m.row(a)[0].total_cmp(&m.row(b)[0]))
                .unwrap();
            rf.grid().controls()[j].u2
        };
        assert!(
            best_turn(&plain) > best_turn(&moved) + 0.05,
            "{} {}",
            best_turn(&plain),
            best_turn(&moved)
        );
        assert!(scene.set_lane_offset(f64::NAN).is_err());
        scene.clear();
        assert_eq!(scene.lane_offset(), 0.0);
    }

    #[test]
    fn avx2_and_baseline_builds_agree_bit_for_bit() {
        // The public methods run the AVX2 build where the CPU has it; the `_impl` bodies
        // called from here are the baseline build.
        #[cfg(target_arch = "x86_64")]
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: both paths are the baseline build");
        }
        let course = s_course();
        let w = [1.3, 40.0, 0.07, 2.5, 31.0];
        for term in [
            ObstacleTerm::Paper,
            ObstacleTerm::Footprint {
                length: 4.5,
                width: 1.8,
            },
        ] {
            let rf =
                RiskField::new(course.clone(), ControlGrid::paper_default(), 1.2, term).unwrap();
            for state in [
                State::new(100.0, 8.0, 20.0, 0.1),
                State::new(119.0, 10.0 * 2.0f64.sin(), 2.0, 0.0),
                State::new(5.0, 1.0, 0.4, -0.2),
            ] {
                let mut scratch = Scratch::default();
                let (mut a, mut b) = (FeatureMatrix::new(), FeatureMatrix::new());
                rf.features(&state, &mut scratch, &mut a);
                rf.features_impl(&state, empty_scene(), &mut scratch, &mut b);
                assert!(a
                    .as_slice()
                    .iter()
                    .zip(b.as_slice())
                    .all(|(x, y)| x.to_bits() == y.to_bits()));
                let (mut ea, mut eb) = (Vec::new(), Vec::new());
                rf.energies(&state, &w, &mut scratch, &mut ea);
                rf.energies_impl(&state, empty_scene(), &w, &mut scratch, &mut eb);
                assert!(ea.iter().zip(&eb).all(|(x, y)| x.to_bits() == y.to_bits()));
            }
        }
    }

    #[test]
    fn no_obstacle_ahead_means_zero_kernel() {
        let rf = RiskField::new(
            s_course(),
            ControlGrid::paper_default(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        let st = State::new(390.0, 10.0 * (6.5f64).sin(), 20.0, 0.0);
        assert!(rf.next_obstacle(&st).is_none());
        let mut m = FeatureMatrix::new();
        rf.features(&st, &mut Scratch::default(), &mut m);
        assert!((0..441).all(|j| m.row(j)[1] == 0.0));
    }

    #[test]
    fn footprint_hits_where_the_centre_misses() {
        // A car whose centre passes 0.5 m beside a tire: the point form sees 0.5 m, the
        // footprint form sees contact (distance 0, kernel 1).
        let d = rect_point_distance(0.0, 0.5, 0.0, 4.5, 1.8);
        assert_eq!(d, 0.0);
        assert!((rect_point_distance(3.25, 0.0, 0.0, 4.5, 1.8) - 1.0).abs() < 1e-12);
        assert!(
            (rect_point_distance(0.0, 3.25, std::f64::consts::FRAC_PI_2, 4.5, 1.8) - 1.0).abs()
                < 1e-12
        );
    }

    #[derive(Debug)]
    struct Lateral;
    impl ExtraFeature for Lateral {
        fn name(&self) -> &str {
            "abs_u2_times_v"
        }
        fn eval(&self, i: &FeatureInput<'_>) -> f64 {
            i.control.u2.abs() * i.state.v
        }
    }

    #[test]
    fn extra_features_are_appended() {
        let rf = RiskField::new(
            s_course(),
            ControlGrid::paper_default(),
            1.0,
            ObstacleTerm::Paper,
        )
        .unwrap()
        .with_extra(Arc::new(Lateral));
        let mut m = FeatureMatrix::new();
        rf.features(
            &State::new(50.0, 7.0, 10.0, 0.0),
            &mut Scratch::default(),
            &mut m,
        );
        assert_eq!(m.n_features(), 6);
        assert_eq!(rf.feature_names()[5], "abs_u2_times_v");
        assert!((m.row(0)[5] - 5.0).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn features_are_non_negative(x in 0.0f64..400.0, off in -5.0f64..5.0, v in 0.0f64..30.0, psi in -0.5f64..0.5) {
            let rf = RiskField::new(s_course(), ControlGrid::paper_default(), 1.2, ObstacleTerm::Paper).unwrap();
            let mut m = FeatureMatrix::new();
            rf.features(&State::new(x, 10.0 * (x / 60.0).sin() + off, v, psi), &mut Scratch::default(), &mut m);
            prop_assert!(m.as_slice().iter().all(|f| f.is_finite() && *f >= 0.0));
        }
    }
}
