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

use rayon::prelude::*;
use wide::f64x4;

use crate::error::FitError;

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
    values: Vec<Chunk>,
    /// `starts[i]..starts[i + 1]` are the chunks of sample `i` (a running count).
    starts: Vec<usize>,
    /// `offsets[i]..offsets[i + 1]` are the controls of sample `i` (a running count).
    offsets: Vec<usize>,
    /// Observed control of each sample, an index into that sample's controls.
    observed: Vec<usize>,
    /// Per-sample weights of the log-likelihood (all 1 unless set by
    /// [`Dataset::weighted_subset`]).
    weights: Option<Vec<f64>>,
}

/// One sample of a [`Dataset`]: `n` controls, `K` centered features stored by column.
#[derive(Debug, Clone, Copy)]
pub struct SampleView<'a> {
    chunks: &'a [Chunk],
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
    pub fn col(&self, c: usize) -> &'a [f64] {
        let stride = self.stride();
        &self.chunks.as_flattened()[c * stride..c * stride + self.n]
    }

    /// Column `c` as whole chunks (the values after the `n`-th are zero).
    pub fn col_chunks(&self, c: usize) -> &'a [Chunk] {
        let q = chunks_for(self.n);
        &self.chunks[c * q..(c + 1) * q]
    }

    /// Centered value of feature `c` for control `j`.
    pub fn get(&self, j: usize, c: usize) -> f64 {
        self.col(c)[j]
    }

    /// The whole column-major block: `K` columns of [`SampleView::stride`] values each,
    /// zero after the `n`-th.
    pub fn block(&self) -> &'a [f64] {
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
    let acc = ch.fold(f64x4::ZERO, |a, c| a + f64x4::new([c[0], c[1], c[2], c[3]]) * f64x4::ZERO);
    if acc.reduce_add() + tail == 0.0 {
        return None;
    }
    let k = names.len();
    src.iter().position(|v| !v.is_finite()).map(|pos| FitError::NonFinite {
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
    let cols: [&mut [f64]; K] = std::array::from_fn(|_| cols.next().map_or(&mut [][..], |c| &mut c[..n]));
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
            values: Vec::new(),
            starts: vec![0],
            offsets: vec![0],
            observed: Vec::new(),
            weights: None,
        }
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
        self.values.reserve(samples * chunks_for(controls) * self.names.len());
        self.starts.reserve(samples);
        self.offsets.reserve(samples);
        self.observed.reserve(samples);
    }

    fn check(&self, controls: usize, observed: usize, sample: usize) -> Result<(), FitError> {
        if self.names.is_empty() {
            return Err(FitError::Shape { what: "a data set needs at least one feature".into() });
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
        let start = self.values.len();
        self.values.resize(start + k * chunks_for(n), [0.0; LANES]);
        transpose_center(features, n, k, observed, self.values[start..].as_flattened_mut());
        self.record(n, observed);
        Ok(())
    }

    /// Records the bookkeeping of a sample of `n` controls whose chunks were just appended.
    fn record(&mut self, n: usize, observed: usize) {
        self.starts.push(self.starts[self.starts.len() - 1] + self.dim() * chunks_for(n));
        self.offsets.push(self.offsets[self.offsets.len() - 1] + n);
        self.observed.push(observed);
    }

    /// Appends a sample whose padded columns are already centered (the observed control's
    /// values are zero): used when copying from another data set.
    fn push_chunks(&mut self, chunks: &[Chunk], n: usize, observed: usize) {
        self.values.extend_from_slice(chunks);
        self.record(n, observed);
    }

    fn empty_like(&self) -> Dataset {
        let mut out = Dataset::new(self.names.iter().cloned());
        out.descriptions = self.descriptions.clone();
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
        let chunks = chunks_for(controls) * k;
        let start = self.values.len();
        if start == 0 {
            // A fresh zeroed allocation: the OS maps zero pages lazily, so the pages are
            // first touched by the parallel workers below instead of a serial memset.
            self.values = vec![[0.0; LANES]; observed.len() * chunks];
        } else {
            self.values.resize(start + observed.len() * chunks, [0.0; LANES]);
        }
        let names = &self.names;
        let work = |user: &mut S, (i, dst): (usize, &mut [Chunk])| -> Result<(), FitError> {
            let src = fill(i, user);
            if src.len() != block {
                return Err(FitError::Shape {
                    what: format!(
                        "sample {}: feature matrix of {} values instead of {controls} controls x {k} features",
                        first + i,
                        src.len()
                    ),
                });
            }
            if let Some(e) = non_finite(names, first + i, src) {
                return Err(e);
            }
            transpose_center(src, controls, k, observed[i], dst.as_flattened_mut());
            Ok(())
        };
        let results: Vec<Result<(), FitError>> = {
            let tail = &mut self.values[start..];
            if parallel {
                tail.par_chunks_mut(chunks.max(1)).enumerate().map_init(init, work).collect()
            } else {
                let mut st = init();
                tail.chunks_mut(chunks.max(1)).enumerate().map(|x| work(&mut st, x)).collect()
            }
        };
        if let Some(e) = results.into_iter().find_map(|r| r.err()) {
            self.values.truncate(start);
            return Err(e);
        }
        for &o in observed {
            self.record(controls, o);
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
        let (a, b) = (self.starts[i], self.starts[i + 1]);
        SampleView { chunks: &self.values[a..b], n: self.offsets[i + 1] - self.offsets[i], observed: self.observed[i] }
    }

    /// Facts per feature: spread across controls and asymptotic slope (see [`FeatureStats`]).
    pub fn feature_stats(&self) -> Vec<FeatureStats> {
        self.feature_stats_and_spreads().0
    }

    /// [`Dataset::feature_stats`] and [`Dataset::spreads`] in one pass over the data.
    pub fn feature_stats_and_spreads(&self) -> (Vec<FeatureStats>, Vec<f64>) {
        let k = self.dim();
        let mut stats = vec![FeatureStats { max_spread: 0.0, total_spread: 0.0, asymptotic_slope: 0.0 }; k];
        let mut spreads = Vec::with_capacity(self.len() * k);
        for i in 0..self.len() {
            let s = self.sample(i);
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
        (0..self.len()).map(|i| self.weight(i) * (self.sample(i).controls() as f64).ln()).sum()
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
        for i in 0..self.len() {
            let s = self.sample(i);
            keep.clear();
            keep.extend((0..s.controls()).filter(|&j| which.iter().all(|&c| s.get(j, c) == 0.0)));
            if keep.len() > 1 {
                let obs = keep.iter().position(|&j| j == s.observed).expect("the observed control ties itself");
                out.push_controls_of(&s, &keep, obs, &mut block);
            }
        }
        out
    }

    /// [`Dataset::weighted_subset`] keeping of each sample only every `every`-th control
    /// (from a different first control in each sample of the subset) and the observed one:
    /// the conditional likelihood of a uniform sample of the alternatives, whose maximiser
    /// estimates the full one's. `every = 1` keeps every control.
    pub(crate) fn weighted_thinned_subset(&self, indices: &[usize], weights: &[f64], every: usize) -> Dataset {
        let every = every.max(1);
        let mut out = self.empty_like();
        out.weights = Some(indices.iter().zip(weights).map(|(&i, &w)| w * self.weight(i)).collect());
        let mut keep = Vec::new();
        let mut block = Vec::new();
        for (i, &src) in indices.iter().enumerate() {
            let s = self.sample(src);
            if every == 1 {
                out.push_chunks(s.chunks, s.controls(), s.observed);
                continue;
            }
            keep.clear();
            keep.extend((0..s.controls()).filter(|&j| j % every == i % every || j == s.observed));
            let obs = keep.iter().position(|&j| j == s.observed).unwrap_or(0);
            out.push_controls_of(&s, &keep, obs, &mut block);
        }
        out
    }

    /// Appends the controls `keep` of sample `s` (in that order; `observed` indexes `keep`),
    /// gathering each feature column into `block`, a reusable buffer.
    fn push_controls_of(&mut self, s: &SampleView<'_>, keep: &[usize], observed: usize, block: &mut Vec<[f64; LANES]>) {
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
        out.weights = Some(indices.iter().zip(weights).map(|(&i, &w)| w * self.weight(i)).collect());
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
            return Err(FitError::Shape { what: format!("{} observed controls for {} samples", observed.len(), self.len()) });
        }
        let mut out = self.empty_like();
        out.weights = self.weights.clone();
        let k = self.dim();
        let mut block: Vec<Chunk> = Vec::new();
        for (i, &o) in observed.iter().enumerate() {
            let s = self.sample(i);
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
            let s = self.sample(i);
            out.push_chunks(s.chunks, s.controls(), s.observed);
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
        assert!(matches!(d.push(&[1.0, 2.0], 2), Err(FitError::Shape { .. })));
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
        assert_eq!((s.col(0), s.col(1), s.observed), (&[0.0, 0.0][..], &[0.0, 2.0][..], 0));
    }
}
