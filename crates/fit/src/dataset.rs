//! Samples of (feature matrix, observed control) pairs, the data of the likelihood.
//!
//! A sample is what the driver saw at one instant: for each of its `n` candidate controls a
//! row of `K` non-negative features (risk at the preview state and control cost), and the
//! index of the control the driver applied. The choice model of the paper (Eq.
//! `operator-choice-distribution`) depends on the features only through their differences
//! across the controls of one sample, so a [`Dataset`] stores each row minus the observed
//! row: `G_ij = F_ij - F_i,obs`. The observed row is then zero, which makes each sample's
//! negative log-likelihood a plain log-sum-exp that is never negative.
//!
//! Samples may have different numbers of controls (the limit problem of
//! [`Dataset::restrict_to_ties`] drops controls), so samples are addressed through offsets.
//! Each sample's block is stored column by column (all controls' values of feature 0, then
//! of feature 1, ...), each column padded with zeros to a whole number of [`LANES`]-value
//! chunks, so the likelihood's inner loops run over contiguous chunks, without remainders,
//! that the compiler maps onto SIMD registers.
//!
//! ## Compact columns
//! Most columns of a driving data set are far from arbitrary: the control costs `u1^2`,
//! `u2^2` are the same in every sample, the speed term depends on `u1` only (one value per
//! run of controls sharing `u1`), and the obstacle kernel is zero for most controls.
//! [`Dataset::fill_uniform`] stores each column of each sample in the smallest of four
//! exact encodings of its *raw* values `F_ij` (checked bit for bit, never approximated):
//! - **shared**: the column equals, bit for bit, the same feature's column of the data
//!   set's first sample: only `F_i,obs` is stored (8 bytes);
//! - **runs**: constant over runs of [`Dataset::set_control_runs`] controls: one value per
//!   run (`21 x 8` bytes for the speed term of a 21 x 21 grid);
//! - **sparse**: at most half of the values differ from `+0.0`: (index, value) pairs;
//! - **dense**: the centered, padded column as above.
//!
//! The likelihood decodes a sample into a per-thread buffer as `G_ij = F_ij - F_i,obs`,
//! the same subtraction of the same operands as the dense encoding does once, so every
//! number is bit-for-bit what the dense layout gives. On the paper's 441-control grid a
//! sample takes about 3.8 KB (the distance term is dense) instead of 17.8 KB; see the
//! guide (docs/src/fitting.md, "Memory") for the measured bound.

use rayon::prelude::*;
use wide::f64x4;

use crate::error::FitError;
use crate::store::{memory_budget, Store};

/// A failure to write the features' temporary file, as an error naming the folder.
fn store_error(e: std::io::Error) -> FitError {
    FitError::File {
        path: std::env::temp_dir(),
        what: format!("cannot store the fit's features in a temporary file here: {e}"),
    }
}

/// Values per chunk of a stored column: each column of a sample is padded with zeros to a
/// multiple of this.
pub const LANES: usize = 4;

/// `LANES` consecutive values of one column.
pub type Chunk = [f64; LANES];

/// Chunks per column of a sample with `n` controls.
fn chunks_for(n: usize) -> usize {
    n.div_ceil(LANES)
}

/// Centered feature matrices of `M` samples and the observed control of each.
#[derive(Debug, Clone)]
pub struct Dataset {
    names: Vec<String>,
    /// What each feature is, for messages (defaults to the names).
    descriptions: Vec<String>,
    /// Centered features; sample `i` occupies chunks `starts[i]..starts[i + 1]`,
    /// column-major within the sample (`K` columns of `ceil(n_i / LANES)` chunks, the
    /// values after the `n_i`-th zero).
    values: Store,
    /// Bytes of dense chunks kept in memory before they move to a file (see [`crate::store`]).
    budget: usize,
    /// `starts[i]..starts[i + 1]` are the chunks of sample `i` (a running count).
    starts: Vec<usize>,
    /// `offsets[i]..offsets[i + 1]` are the controls of sample `i` (a running count).
    offsets: Vec<usize>,
    /// Observed control of each sample, an index into that sample's controls.
    observed: Vec<usize>,
    /// Per-sample weights of the log-likelihood (all 1 unless set by
    /// [`Dataset::weighted_subset`]).
    weights: Option<Vec<f64>>,
    /// Encoding of each column of each sample (`K` per sample, see the module docs);
    /// `Dense` columns live in `values`, the others in `packed`.
    kinds: Vec<Kind>,
    /// Payload of the compact columns; sample `i`'s is `pstarts[i]..pstarts[i + 1]`.
    packed: Vec<f64>,
    /// Running count of `packed` per sample.
    pstarts: Vec<usize>,
    /// Per feature, the raw column that `Shared` columns equal (the first sample's).
    shared: Vec<Option<Vec<f64>>>,
    /// Controls per run of a `Runs` column (0: no such columns).
    runs: usize,
}

/// How one column of one sample is stored (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Centered and padded in `values`.
    Dense,
    /// `[F_obs]`; the values are the feature's shared column.
    Shared,
    /// `[F_obs, one value per run]`.
    Runs,
    /// `[F_obs, nnz, (index, value) * nnz]`; the other values are `+0.0`.
    Sparse,
}

/// One column's encoding, built from the raw row-major block before it is stored.
#[allow(clippy::too_many_arguments)]
fn encode_column(
    src: &[f64],
    n: usize,
    k: usize,
    c: usize,
    obs: usize,
    shared: Option<&[f64]>,
    runs: usize,
    packed: &mut Vec<f64>,
) -> Kind {
    let x = |j: usize| src[j * k + c];
    let o = x(obs);
    if let Some(r) = shared {
        if r.len() == n && (0..n).all(|j| x(j).to_bits() == r[j].to_bits()) {
            packed.push(o);
            return Kind::Shared;
        }
    }
    if runs > 1 && n % runs == 0 && (0..n).all(|j| x(j).to_bits() == x(j - j % runs).to_bits()) {
        packed.push(o);
        packed.extend((0..n / runs).map(|q| x(q * runs)));
        return Kind::Runs;
    }
    let nnz = (0..n).filter(|&j| x(j).to_bits() != 0).count();
    if 2 * nnz <= n {
        packed.push(o);
        packed.push(nnz as f64);
        for j in (0..n).filter(|&j| x(j).to_bits() != 0) {
            packed.push(j as f64);
            packed.push(x(j));
        }
        return Kind::Sparse;
    }
    Kind::Dense
}

/// Decodes a compact column (payload `p`) into `dst` (`stride` values, padding zeroed) as
/// `F_j - F_obs`.
fn decode_column(
    kind: Kind,
    p: &[f64],
    n: usize,
    shared: Option<&[f64]>,
    runs: usize,
    dst: &mut [f64],
) {
    let o = p[0];
    dst[n..].iter_mut().for_each(|v| *v = 0.0);
    match kind {
        Kind::Shared => {
            let r = shared.expect("a shared column has its reference");
            for (d, &v) in dst[..n].iter_mut().zip(r) {
                *d = v - o;
            }
        }
        Kind::Runs => {
            for (q, &v) in p[1..1 + n / runs].iter().enumerate() {
                dst[q * runs..(q + 1) * runs]
                    .iter_mut()
                    .for_each(|d| *d = v - o);
            }
        }
        Kind::Sparse => {
            dst[..n].iter_mut().for_each(|d| *d = 0.0 - o);
            let nnz = p[1] as usize;
            for e in p[2..2 + 2 * nnz].chunks_exact(2) {
                dst[e[0] as usize] = e[1] - o;
            }
        }
        Kind::Dense => unreachable!("dense columns are not decoded"),
    }
}

/// Payload length of a compact column.
fn payload_len(kind: Kind, p: &[f64], n: usize, runs: usize) -> usize {
    match kind {
        Kind::Dense => 0,
        Kind::Shared => 1,
        Kind::Runs => 1 + n / runs,
        Kind::Sparse => 2 + 2 * p[1] as usize,
    }
}

/// One sample encoded off the data set (by a worker of [`Dataset::fill_uniform`]).
struct Encoded {
    kinds: Vec<Kind>,
    dense: Vec<Chunk>,
    packed: Vec<f64>,
}

/// One sample of a [`Dataset`]: `n` controls, `K` centered features stored by column.
#[derive(Debug, Clone)]
pub struct SampleView<'a> {
    chunks: std::borrow::Cow<'a, [Chunk]>,
    n: usize,
    /// Index of the observed control.
    pub observed: usize,
}

impl<'a> SampleView<'a> {
    /// Number of controls.
    pub fn controls(&self) -> usize {
        self.n
    }

    /// Values stored per column: `n` rounded up to a multiple of [`LANES`].
    pub fn stride(&self) -> usize {
        chunks_for(self.n) * LANES
    }

    /// Centered values of feature `c` for every control.
    pub fn col(&self, c: usize) -> &[f64] {
        let stride = self.stride();
        &self.chunks.as_flattened()[c * stride..c * stride + self.n]
    }

    /// Column `c` as whole chunks (the values after the `n`-th are zero).
    pub fn col_chunks(&self, c: usize) -> &[Chunk] {
        let q = chunks_for(self.n);
        &self.chunks[c * q..(c + 1) * q]
    }

    /// Centered value of feature `c` for control `j`.
    pub fn get(&self, j: usize, c: usize) -> f64 {
        self.col(c)[j]
    }

    /// The whole column-major block: `K` columns of [`SampleView::stride`] values each,
    /// zero after the `n`-th.
    pub fn block(&self) -> &[f64] {
        self.chunks.as_flattened()
    }
}

/// Per-feature facts about a data set that decide whether its weight can be estimated.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    /// Largest spread `max_j G_ijk - min_j G_ijk` of the feature over the controls of one
    /// sample, over all samples. Zero means the feature never varies across controls.
    pub max_spread: f64,
    /// Sum over samples of the spread; bounds the magnitude of the gradient component.
    pub total_spread: f64,
    /// Sum over samples of `F_i,obs,k - min_j F_ijk`: the asymptotic slope of the
    /// negative log-likelihood as the weight grows. Zero means the observed control always
    /// has the smallest value of this feature, so the likelihood rises for ever with it.
    pub asymptotic_slope: f64,
}

fn non_finite(names: &[String], sample: usize, src: &[f64]) -> Option<FitError> {
    // `0 x` is zero for a finite `x` and NaN otherwise: one SIMD pass decides whether the
    // slower search for the first bad value is needed.
    let ch = src.chunks_exact(LANES);
    let tail = ch.remainder().iter().fold(0.0, |a, &v| a + v * 0.0);
    let acc = ch.fold(f64x4::ZERO, |a, c| {
        a + f64x4::new([c[0], c[1], c[2], c[3]]) * f64x4::ZERO
    });
    if acc.reduce_add() + tail == 0.0 {
        return None;
    }
    let k = names.len();
    src.iter()
        .position(|v| !v.is_finite())
        .map(|pos| FitError::NonFinite {
            sample,
            control: pos / k,
            feature: names[pos % k].clone(),
            value: src[pos],
        })
}

/// Transposes a row-major `n x k` block into column-major `dst` (columns of `stride`
/// values, whose padding is left as it is), centering on row `obs`.
fn transpose_center(src: &[f64], n: usize, k: usize, obs: usize, dst: &mut [f64]) {
    match k {
        5 => transpose_center_fixed::<5>(src, n, obs, dst),
        _ => {
            let stride = chunks_for(n) * LANES;
            for c in 0..k {
                let o = src[obs * k + c];
                let col = &mut dst[c * stride..c * stride + n];
                for (j, v) in col.iter_mut().enumerate() {
                    *v = src[j * k + c] - o;
                }
            }
        }
    }
}

/// [`transpose_center`] for a compile-time number of features: one pass over the rows.
fn transpose_center_fixed<const K: usize>(src: &[f64], n: usize, obs: usize, dst: &mut [f64]) {
    let stride = chunks_for(n) * LANES;
    let o: [f64; K] = std::array::from_fn(|c| src[obs * K + c]);
    let mut cols = dst.chunks_exact_mut(stride);
    let cols: [&mut [f64]; K] =
        std::array::from_fn(|_| cols.next().map_or(&mut [][..], |c| &mut c[..n]));
    for (row, j) in src.chunks_exact(K).zip(0..n) {
        for c in 0..K {
            cols[c][j] = row[c] - o[c];
        }
    }
}

impl Dataset {
    /// An empty data set whose samples have one feature per name.
    pub fn new<S: Into<String>>(feature_names: impl IntoIterator<Item = S>) -> Self {
        let names: Vec<String> = feature_names.into_iter().map(Into::into).collect();
        Dataset {
            descriptions: names.clone(),
            names,
            values: Store::default(),
            budget: memory_budget(),
            starts: vec![0],
            offsets: vec![0],
            observed: Vec::new(),
            weights: None,
            kinds: Vec::new(),
            packed: Vec::new(),
            pstarts: vec![0],
            shared: Vec::new(),
            runs: 0,
        }
    }

    /// Declares that consecutive runs of `runs` controls share a value of some features
    /// (the controls of one `u1` on a grid ordered `u1`-major), so that
    /// [`Dataset::fill_uniform`] can store such columns one value per run.
    pub fn set_control_runs(&mut self, runs: usize) {
        self.runs = runs;
    }

    /// Sets what each feature is (e.g. `obstacle_kernel` for weight `B`), used in
    /// messages. Ignored unless there is one description per feature.
    pub fn set_descriptions(&mut self, descriptions: Vec<String>) {
        if descriptions.len() == self.names.len() {
            self.descriptions = descriptions;
        }
    }

    /// What each feature is (see [`Dataset::set_descriptions`]).
    pub fn descriptions(&self) -> &[String] {
        &self.descriptions
    }

    /// Reserves room for `samples` samples of `controls` controls each.
    pub fn reserve(&mut self, samples: usize, controls: usize) {
        self.values.reserve(
            samples * chunks_for(controls) * self.names.len(),
            self.budget,
        );
        self.starts.reserve(samples);
        self.offsets.reserve(samples);
        self.observed.reserve(samples);
    }

    fn check(&self, controls: usize, observed: usize, sample: usize) -> Result<(), FitError> {
        if self.names.is_empty() {
            return Err(FitError::Shape {
                what: "a data set needs at least one feature".into(),
            });
        }
        if observed >= controls {
            return Err(FitError::Shape {
                what: format!("sample {sample}: observed control {observed} is outside its {controls} controls"),
            });
        }
        Ok(())
    }

    /// Appends a sample from its raw feature matrix (`n` rows of `K` values, row-major) and
    /// the observed control index. Features must be finite.
    pub fn push(&mut self, features: &[f64], observed: usize) -> Result<(), FitError> {
        let k = self.names.len().max(1);
        if features.len() % k != 0 {
            return Err(FitError::Shape {
                what: format!(
                    "sample {}: feature matrix of {} values is not a whole number of rows of {k}",
                    self.len(),
                    features.len()
                ),
            });
        }
        let n = features.len() / k;
        let sample = self.len();
        self.check(n, observed, sample)?;
        if let Some(e) = non_finite(&self.names, sample, features) {
            return Err(e);
        }
        let mut block = vec![[0.0; LANES]; k * chunks_for(n)];
        transpose_center(features, n, k, observed, block.as_flattened_mut());
        self.values
            .extend(&block, self.budget)
            .map_err(store_error)?;
        self.record(n, observed);
        Ok(())
    }

    /// Records the bookkeeping of a sample of `n` controls whose chunks were just appended
    /// (every column dense).
    fn record(&mut self, n: usize, observed: usize) {
        self.starts
            .push(self.starts[self.starts.len() - 1] + self.dim() * chunks_for(n));
        self.offsets.push(self.offsets[self.offsets.len() - 1] + n);
        self.observed.push(observed);
        self.kinds
            .extend(std::iter::repeat_n(Kind::Dense, self.dim()));
        self.pstarts.push(self.packed.len());
    }

    /// Appends a sample whose padded columns are already centered (the observed control's
    /// values are zero): used when copying from another data set.
    fn push_chunks(&mut self, chunks: &[Chunk], n: usize, observed: usize) {
        self.values
            .extend(chunks, self.budget)
            .unwrap_or_else(|e| panic!("{}", store_error(e)));
        self.record(n, observed);
    }

    /// Appends sample `i` of `src` in its stored encoding (`self` was made by
    /// `src.empty_like()`, so the shared columns and runs agree).
    fn push_stored_of(&mut self, src: &Dataset, i: usize) {
        let k = self.dim();
        let range = src.starts[i]..src.starts[i + 1];
        let stored = match src.values.borrow(range.clone()) {
            Some(c) => std::borrow::Cow::Borrowed(c),
            None => {
                let mut c = vec![[0.0; LANES]; range.len()];
                src.values.read(range, &mut c);
                std::borrow::Cow::Owned(c)
            }
        };
        self.values
            .extend(&stored, self.budget)
            .unwrap_or_else(|e| panic!("{}", store_error(e)));
        self.packed
            .extend_from_slice(&src.packed[src.pstarts[i]..src.pstarts[i + 1]]);
        self.kinds.extend_from_slice(&src.kinds[i * k..(i + 1) * k]);
        let n = src.controls(i);
        self.starts.push(self.values.len());
        self.offsets.push(self.offsets[self.offsets.len() - 1] + n);
        self.observed.push(src.observed[i]);
        self.pstarts.push(self.packed.len());
    }

    /// Appends an encoded sample of `n` controls.
    fn push_encoded(&mut self, e: Encoded, n: usize, observed: usize) -> Result<(), FitError> {
        self.values
            .extend(&e.dense, self.budget)
            .map_err(store_error)?;
        self.packed.extend_from_slice(&e.packed);
        self.kinds.extend_from_slice(&e.kinds);
        self.starts.push(self.values.len());
        self.offsets.push(self.offsets[self.offsets.len() - 1] + n);
        self.observed.push(observed);
        self.pstarts.push(self.packed.len());
        Ok(())
    }

    /// Encodes a raw row-major block (validated) of `n` controls.
    fn encode(&self, src: &[f64], n: usize, obs: usize) -> Encoded {
        let k = self.dim();
        let q = chunks_for(n);
        let mut e = Encoded {
            kinds: Vec::with_capacity(k),
            dense: Vec::new(),
            packed: Vec::new(),
        };
        for c in 0..k {
            let kind = encode_column(
                src,
                n,
                k,
                c,
                obs,
                self.shared.get(c).and_then(|r| r.as_deref()),
                self.runs,
                &mut e.packed,
            );
            if kind == Kind::Dense {
                let o = src[obs * k + c];
                let start = e.dense.len();
                e.dense.resize(start + q, [0.0; LANES]);
                for (j, v) in e.dense[start..].as_flattened_mut()[..n]
                    .iter_mut()
                    .enumerate()
                {
                    *v = src[j * k + c] - o;
                }
            }
            e.kinds.push(kind);
        }
        e
    }

    /// Whether the dense chunks are in a temporary file (see [`crate::store`]).
    pub fn in_file(&self) -> bool {
        self.values.in_file()
    }

    /// Bytes of features held in memory (compact payload, and the dense chunks unless they
    /// are in a file).
    pub fn memory_bytes(&self) -> usize {
        self.values.memory_bytes()
            + self.packed.len() * std::mem::size_of::<f64>()
            + self.kinds.len()
    }

    /// Keeps at most `bytes` of dense chunks in memory from now on, moving those held now to
    /// a temporary file if they pass it (the data are unchanged, bit for bit).
    pub fn set_memory_budget(&mut self, bytes: usize) -> Result<(), FitError> {
        self.budget = bytes;
        if self.values.memory_bytes() > bytes {
            if let Store::Mem(v) = std::mem::take(&mut self.values) {
                self.values.extend(&v, bytes).map_err(store_error)?;
            }
        }
        Ok(())
    }

    /// Bytes the stored features take (dense chunks and compact payload).
    pub fn feature_bytes(&self) -> usize {
        (self.values.len() * LANES + self.packed.len()) * std::mem::size_of::<f64>()
            + self.kinds.len()
    }

    /// Number of controls of sample `i`.
    pub fn controls(&self, i: usize) -> usize {
        self.offsets[i + 1] - self.offsets[i]
    }

    fn empty_like(&self) -> Dataset {
        let mut out = Dataset::new(self.names.iter().cloned());
        out.descriptions = self.descriptions.clone();
        out.shared = self.shared.clone();
        out.runs = self.runs;
        out.budget = self.budget;
        out
    }

    /// Appends samples that all have `controls` controls, computing each raw feature
    /// matrix with `fill(sample, scratch)`, which returns it (`controls * K` values,
    /// row-major, typically held in `scratch`) from per-thread state `scratch` made by
    /// `init`. Validates and centers like [`Dataset::push`]; parallel over samples when
    /// `parallel`. On error nothing is appended and the error of the first bad sample is
    /// returned.
    pub fn fill_uniform<S, I, F>(
        &mut self,
        controls: usize,
        observed: &[usize],
        parallel: bool,
        init: I,
        fill: F,
    ) -> Result<(), FitError>
    where
        I: Fn() -> S + Sync + Send,
        F: for<'s> Fn(usize, &'s mut S) -> &'s [f64] + Sync + Send,
    {
        let k = self.dim();
        let first = self.len();
        for (i, &o) in observed.iter().enumerate() {
            self.check(controls, o, first + i)?;
        }
        let block = controls * k;
        let names = self.names.clone();
        let names = &names;
        let check = |i: usize, src: &[f64]| -> Result<(), FitError> {
            if src.len() != block {
                return Err(FitError::Shape {
                    what: format!(
                        "sample {}: feature matrix of {} values instead of {controls} controls x {k} features",
                        first + i,
                        src.len()
                    ),
                });
            }
            non_finite(names, first + i, src).map_or(Ok(()), Err)
        };
        if observed.is_empty() {
            return Ok(());
        }
        self.kinds.reserve(observed.len() * k);
        for v in [&mut self.starts, &mut self.offsets, &mut self.pstarts] {
            v.reserve(observed.len());
        }
        self.observed.reserve(observed.len());
        // The first sample's raw columns are the references of shared columns.
        if self.shared.is_empty() {
            let mut st = init();
            let src = fill(0, &mut st);
            check(0, src)?;
            self.shared = (0..k)
                .map(|c| Some((0..controls).map(|j| src[j * k + c]).collect()))
                .collect();
        }
        // Encoded in parallel a block at a time (bounded scratch), appended in order.
        const BLOCK: usize = 4096;
        let mut done = 0;
        let (values0, packed0) = (self.values.len(), self.packed.len());
        let rollback = |d: &mut Dataset| {
            d.values.truncate(values0);
            d.packed.truncate(packed0);
            d.kinds.truncate(first * k);
            d.starts.truncate(first + 1);
            d.offsets.truncate(first + 1);
            d.observed.truncate(first);
            d.pstarts.truncate(first + 1);
        };
        while done < observed.len() {
            let hi = (done + BLOCK).min(observed.len());
            let this = &*self;
            let work = |st: &mut S, i: usize| -> Result<Encoded, FitError> {
                let src = fill(i, st);
                check(i, src)?;
                Ok(this.encode(src, controls, observed[i]))
            };
            let enc: Vec<Result<Encoded, FitError>> = if parallel {
                (done..hi).into_par_iter().map_init(&init, work).collect()
            } else {
                let mut st = init();
                (done..hi).map(|i| work(&mut st, i)).collect()
            };
            for (i, e) in (done..hi).zip(enc) {
                if let Err(e) = e.and_then(|e| self.push_encoded(e, controls, observed[i])) {
                    rollback(self);
                    return Err(e);
                }
            }
            if done == 0 && hi < observed.len() {
                // Room for the rest at the first block's size per sample (and a little), so
                // that growing the arenas does not briefly hold them twice.
                let (rest, got) = ((observed.len() - hi) as f64 * 1.05, hi as f64);
                self.values.reserve(
                    ((self.values.len() - values0) as f64 / got * rest) as usize,
                    self.budget,
                );
                self.packed
                    .reserve(((self.packed.len() - packed0) as f64 / got * rest) as usize);
            }
            done = hi;
        }
        Ok(())
    }

    /// Number of samples `M`.
    pub fn len(&self) -> usize {
        self.observed.len()
    }

    /// Whether the data set has no samples.
    pub fn is_empty(&self) -> bool {
        self.observed.is_empty()
    }

    /// Number of features (weights) `K`.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Feature names, one per weight.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Total number of controls over all samples.
    pub fn total_rows(&self) -> usize {
        self.offsets[self.offsets.len() - 1]
    }

    /// Sample `i`.
    pub fn sample(&self, i: usize) -> SampleView<'_> {
        let (n, observed) = (self.controls(i), self.observed[i]);
        if self.all_dense(i) {
            if let Some(c) = self.values.borrow(self.starts[i]..self.starts[i + 1]) {
                return SampleView {
                    chunks: std::borrow::Cow::Borrowed(c),
                    n,
                    observed,
                };
            }
        }
        let mut buf = Vec::new();
        self.decode_into(i, &mut buf);
        SampleView {
            chunks: std::borrow::Cow::Owned(buf),
            n,
            observed,
        }
    }

    fn all_dense(&self, i: usize) -> bool {
        let k = self.dim();
        self.kinds[i * k..(i + 1) * k]
            .iter()
            .all(|&c| c == Kind::Dense)
    }

    /// Sample `i`, decoded into `buf` unless every column is stored dense (then borrowed):
    /// the allocation-free form for loops over samples.
    pub fn sample_in<'s>(&'s self, i: usize, buf: &'s mut Vec<Chunk>) -> SampleView<'s> {
        let (n, observed) = (self.controls(i), self.observed[i]);
        if self.all_dense(i) {
            if let Some(c) = self.values.borrow(self.starts[i]..self.starts[i + 1]) {
                return SampleView {
                    chunks: std::borrow::Cow::Borrowed(c),
                    n,
                    observed,
                };
            }
        }
        self.decode_into(i, buf);
        SampleView {
            chunks: std::borrow::Cow::Borrowed(&buf[..]),
            n,
            observed,
        }
    }

    /// Every column of sample `i`, centered and padded, into `buf`.
    fn decode_into(&self, i: usize, buf: &mut Vec<Chunk>) {
        let n = self.controls(i);
        let (k, q) = (self.dim(), chunks_for(n));
        buf.clear();
        buf.resize(k * q, [0.0; LANES]);
        let mut dense = self.starts[i];
        let mut p = self.pstarts[i];
        for c in 0..k {
            let kind = self.kinds[i * k + c];
            let dst = &mut buf[c * q..(c + 1) * q];
            if kind == Kind::Dense {
                self.values.read(dense..dense + q, dst);
                dense += q;
            } else {
                let pay = &self.packed[p..];
                decode_column(
                    kind,
                    pay,
                    n,
                    self.shared.get(c).and_then(|r| r.as_deref()),
                    self.runs,
                    dst.as_flattened_mut(),
                );
                p += payload_len(kind, pay, n, self.runs);
            }
        }
    }

    /// Facts per feature: spread across controls and asymptotic slope (see [`FeatureStats`]).
    pub fn feature_stats(&self) -> Vec<FeatureStats> {
        self.feature_stats_and_spreads().0
    }

    /// [`Dataset::feature_stats`] and [`Dataset::spreads`] in one pass over the data.
    pub fn feature_stats_and_spreads(&self) -> (Vec<FeatureStats>, Vec<f64>) {
        let k = self.dim();
        let mut stats = vec![
            FeatureStats {
                max_spread: 0.0,
                total_spread: 0.0,
                asymptotic_slope: 0.0
            };
            k
        ];
        let mut spreads = Vec::with_capacity(self.len() * k);
        let mut buf = Vec::new();
        for i in 0..self.len() {
            let s = self.sample_in(i, &mut buf);
            for (c, st) in stats.iter_mut().enumerate() {
                // Over whole chunks: the padding is zero like the observed control's value,
                // so it changes neither extreme (and the values are finite).
                let (lo, hi) = s.col_chunks(c).iter().fold(
                    (f64x4::splat(f64::INFINITY), f64x4::splat(f64::NEG_INFINITY)),
                    |(lo, hi), x| {
                        let x = f64x4::new(*x);
                        (lo.fast_min(x), hi.fast_max(x))
                    },
                );
                let lo = lo.to_array().into_iter().fold(f64::INFINITY, f64::min);
                let hi = hi.to_array().into_iter().fold(f64::NEG_INFINITY, f64::max);
                let spread = hi - lo;
                spreads.push(spread);
                st.max_spread = st.max_spread.max(spread);
                st.total_spread += spread;
                // The observed value is zero, so `-min` is `F_obs - min F`.
                st.asymptotic_slope += -lo;
            }
        }
        (stats, spreads)
    }

    /// The negative log-likelihood at `w = 0` (every control equally likely):
    /// `sum_i weight_i ln n_i`.
    pub fn uniform_nll(&self) -> f64 {
        (0..self.len())
            .map(|i| self.weight(i) * (self.controls(i) as f64).ln())
            .sum()
    }

    /// The limit of the data as the weights `which` grow without bound: in each sample only
    /// the controls whose features `which` equal the observed control's survive (all others
    /// get probability zero in the limit). Samples left with a single control carry no
    /// information and are dropped. Valid as a limit only when the observed control has the
    /// smallest value of each of these features in every sample
    /// (`asymptotic_slope == 0`).
    pub fn restrict_to_ties(&self, which: &[usize]) -> Dataset {
        let mut out = self.empty_like();
        let mut keep = Vec::new();
        let mut block = Vec::new();
        let mut buf = Vec::new();
        for i in 0..self.len() {
            let s = self.sample_in(i, &mut buf);
            keep.clear();
            keep.extend((0..s.controls()).filter(|&j| which.iter().all(|&c| s.get(j, c) == 0.0)));
            if keep.len() > 1 {
                let obs = keep
                    .iter()
                    .position(|&j| j == s.observed)
                    .expect("the observed control ties itself");
                out.push_controls_of(&s, &keep, obs, &mut block);
            }
        }
        out
    }

    /// [`Dataset::weighted_subset`] keeping of each sample only every `every`-th control
    /// (from a different first control in each sample of the subset) and the observed one:
    /// the conditional likelihood of a uniform sample of the alternatives, whose maximiser
    /// estimates the full one's. `every = 1` keeps every control.
    pub(crate) fn weighted_thinned_subset(
        &self,
        indices: &[usize],
        weights: &[f64],
        every: usize,
    ) -> Dataset {
        let every = every.max(1);
        let mut out = self.empty_like();
        out.weights = Some(
            indices
                .iter()
                .zip(weights)
                .map(|(&i, &w)| w * self.weight(i))
                .collect(),
        );
        let mut keep = Vec::new();
        let mut block = Vec::new();
        for (i, &src) in indices.iter().enumerate() {
            if every == 1 {
                out.push_stored_of(self, src);
                continue;
            }
            let s = self.sample(src);
            keep.clear();
            keep.extend((0..s.controls()).filter(|&j| j % every == i % every || j == s.observed));
            let obs = keep.iter().position(|&j| j == s.observed).unwrap_or(0);
            out.push_controls_of(&s, &keep, obs, &mut block);
        }
        out
    }

    /// Appends the controls `keep` of sample `s` (in that order; `observed` indexes `keep`),
    /// gathering each feature column into `block`, a reusable buffer.
    fn push_controls_of(
        &mut self,
        s: &SampleView<'_>,
        keep: &[usize],
        observed: usize,
        block: &mut Vec<[f64; LANES]>,
    ) {
        let (k, q) = (self.dim(), chunks_for(keep.len()));
        block.clear();
        block.resize(k * q, [0.0; LANES]);
        for c in 0..k {
            let col = s.col(c);
            let dst = block[c * q..(c + 1) * q].as_flattened_mut();
            for (d, &j) in dst.iter_mut().zip(keep) {
                *d = col[j];
            }
        }
        self.push_chunks(block, keep.len(), observed);
    }

    /// Weight of sample `i` in the log-likelihood (1 unless weighted).
    pub fn weight(&self, i: usize) -> f64 {
        self.weights.as_ref().map_or(1.0, |w| w[i])
    }

    /// The samples `indices` with log-likelihood weights `weights` (e.g. inverse inclusion
    /// probabilities, so that the subset's likelihood estimates the whole one's).
    pub fn weighted_subset(&self, indices: &[usize], weights: &[f64]) -> Dataset {
        let mut out = self.subset(indices);
        out.weights = Some(
            indices
                .iter()
                .zip(weights)
                .map(|(&i, &w)| w * self.weight(i))
                .collect(),
        );
        out
    }

    /// Spread `max_j G_ijk - min_j G_ijk` of each feature in each sample (`M x K`,
    /// row-major).
    pub fn spreads(&self) -> Vec<f64> {
        self.feature_stats_and_spreads().1
    }

    /// The same samples (and sample weights) with the observed control of sample `i`
    /// replaced by `observed[i]`, re-centered on it: the data of a conditional parametric
    /// bootstrap, which re-draws each sample's control at its observed state.
    pub fn with_observed(&self, observed: &[usize]) -> Result<Dataset, FitError> {
        if observed.len() != self.len() {
            return Err(FitError::Shape {
                what: format!(
                    "{} observed controls for {} samples",
                    observed.len(),
                    self.len()
                ),
            });
        }
        let mut out = self.empty_like();
        out.weights = self.weights.clone();
        let k = self.dim();
        let mut block: Vec<Chunk> = Vec::new();
        let mut buf = Vec::new();
        for (i, &o) in observed.iter().enumerate() {
            let s = self.sample_in(i, &mut buf);
            let n = s.controls();
            out.check(n, o, i)?;
            let q = chunks_for(n);
            block.clear();
            block.resize(k * q, [0.0; LANES]);
            for c in 0..k {
                let col = s.col(c);
                let base = col[o];
                let dst = block[c * q..(c + 1) * q].as_flattened_mut();
                for j in 0..n {
                    dst[j] = col[j] - base;
                }
            }
            out.push_chunks(&block, n, o);
        }
        Ok(out)
    }

    /// A data set holding the samples `indices` of this one, in that order.
    pub fn subset(&self, indices: &[usize]) -> Dataset {
        let mut out = self.empty_like();
        for &i in indices {
            out.push_stored_of(self, i);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centering_makes_observed_row_zero() {
        let mut d = Dataset::new(["a", "b"]);
        d.push(&[1.0, 2.0, 3.0, 5.0, 0.5, 7.0], 1).unwrap();
        let s = d.sample(0);
        assert_eq!(s.observed, 1);
        assert_eq!(s.col(0), &[-2.0, 0.0, -2.5]);
        assert_eq!(s.col(1), &[-3.0, 0.0, 2.0]);
        assert_eq!(s.get(2, 1), 2.0);
        let s = d.feature_stats();
        assert_eq!(s[0].max_spread, 2.5);
        assert_eq!(s[0].asymptotic_slope, 2.5);
        assert_eq!(s[1].asymptotic_slope, 3.0);
    }

    #[test]
    fn rejects_bad_samples() {
        let mut d = Dataset::new(["a"]);
        assert!(matches!(
            d.push(&[1.0, 2.0], 2),
            Err(FitError::Shape { .. })
        ));
        let err = d.push(&[1.0, f64::NAN], 0).unwrap_err();
        assert!(err.to_string().contains("sample 0"), "{err}");
        assert!(d.is_empty());
        let mut d = Dataset::new(["a", "b"]);
        assert!(d.push(&[1.0, 2.0, 3.0], 0).is_err());
        assert!(d.is_empty());
        assert_eq!(d.total_rows(), 0);
    }

    #[test]
    fn thinned_controls_keep_the_observed_one_and_the_weights() {
        let mut d = Dataset::new(["a", "b"]);
        let raw: Vec<f64> = (0..22).map(|v| v as f64).collect();
        d.push(&raw, 6).unwrap(); // 11 controls, observed 6
        d.push(&raw, 0).unwrap();
        let t = d.weighted_thinned_subset(&[0, 1], &[2.0, 3.0], 4);
        assert_eq!(t.len(), 2);
        // Sample 0: controls 0, 4, 8 and the observed 6; sample 1: 1, 5, 9 and the observed 0.
        let s = t.sample(0);
        assert_eq!((s.controls(), s.observed), (4, 2));
        assert_eq!(s.col(0), &[-12.0, -4.0, 0.0, 4.0]);
        let s = t.sample(1);
        assert_eq!((s.controls(), s.observed), (4, 0));
        assert_eq!(s.col(1), &[0.0, 2.0, 10.0, 18.0]);
        assert_eq!((t.weight(0), t.weight(1)), (2.0, 3.0));
        assert_eq!(t.total_rows(), 8);
    }

    #[test]
    fn restrict_keeps_ties_only() {
        let mut d = Dataset::new(["a", "b"]);
        // Observed (row 0) has the smallest `a`; rows 1 ties it.
        d.push(&[0.0, 1.0, 0.0, 3.0, 1.0, 0.0], 0).unwrap();
        // Only the observed row has the smallest `a`: sample dropped.
        d.push(&[0.0, 1.0, 2.0, 3.0], 0).unwrap();
        let r = d.restrict_to_ties(&[0]);
        assert_eq!(r.len(), 1);
        let s = r.sample(0);
        assert_eq!(
            (s.col(0), s.col(1), s.observed),
            (&[0.0, 0.0][..], &[0.0, 2.0][..], 0)
        );
    }
}
