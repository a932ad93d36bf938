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
//! [`Dataset::restrict_to_ties`] drops controls), so rows are addressed through offsets.

use rayon::prelude::*;

use crate::error::FitError;

/// Centered feature matrices of `M` samples and the observed control of each.
#[derive(Debug, Clone)]
pub struct Dataset {
    names: Vec<String>,
    /// What each feature is, for messages (defaults to the names).
    descriptions: Vec<String>,
    /// Row-major centered features, `K` values per row, rows of all samples concatenated.
    rows: Vec<f64>,
    /// `offsets[i]..offsets[i + 1]` are the rows (controls) of sample `i`.
    offsets: Vec<usize>,
    /// Observed control of each sample, an index into that sample's rows.
    observed: Vec<usize>,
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

impl Dataset {
    /// An empty data set whose samples have one feature per name.
    pub fn new<S: Into<String>>(feature_names: impl IntoIterator<Item = S>) -> Self {
        let names: Vec<String> = feature_names.into_iter().map(Into::into).collect();
        Dataset {
            descriptions: names.clone(),
            names,
            rows: Vec::new(),
            offsets: vec![0],
            observed: Vec::new(),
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
        self.rows.reserve(samples * controls * self.names.len());
        self.offsets.reserve(samples);
        self.observed.reserve(samples);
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
        self.push_with(features.len() / k, observed, |dst| dst.copy_from_slice(features))
    }

    /// Appends a sample of `controls` rows whose raw features `fill` writes into the given
    /// buffer (`controls * K` values, row-major), avoiding a copy.
    pub fn push_with(
        &mut self,
        controls: usize,
        observed: usize,
        fill: impl FnOnce(&mut [f64]),
    ) -> Result<(), FitError> {
        let k = self.names.len();
        let sample = self.observed.len();
        if k == 0 {
            return Err(FitError::Shape { what: "a data set needs at least one feature".into() });
        }
        if observed >= controls {
            return Err(FitError::Shape {
                what: format!(
                    "sample {sample}: observed control {observed} is outside its {controls} controls"
                ),
            });
        }
        let start = self.rows.len();
        self.rows.resize(start + controls * k, 0.0);
        let block = &mut self.rows[start..];
        fill(block);
        if let Some(pos) = block.iter().position(|v| !v.is_finite()) {
            let (row, col) = (pos / k, pos % k);
            let value = block[pos];
            self.rows.truncate(start);
            return Err(FitError::NonFinite {
                sample,
                control: row,
                feature: self.names[col].clone(),
                value,
            });
        }
        // Center on the observed row.
        let obs: Vec<f64> = block[observed * k..(observed + 1) * k].to_vec();
        for row in block.chunks_exact_mut(k) {
            for (v, o) in row.iter_mut().zip(&obs) {
                *v -= o;
            }
        }
        self.offsets.push(self.rows.len() / k);
        self.observed.push(observed);
        Ok(())
    }

    fn empty_like(&self) -> Dataset {
        let mut out = Dataset::new(self.names.iter().cloned());
        out.descriptions = self.descriptions.clone();
        out
    }

    /// Appends samples that all have `controls` controls, computing each raw feature
    /// matrix with `fill(sample, dst, scratch)` (`controls * K` values, row-major) where
    /// `scratch` is per-thread state made by `init`. Validates and centers like
    /// [`Dataset::push`], writing in place; parallel over samples when `parallel`. On error
    /// nothing is appended and the error of the first bad sample is returned.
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
        F: Fn(usize, &mut [f64], &mut S) + Sync + Send,
    {
        let k = self.dim();
        let first = self.len();
        if k == 0 {
            return Err(FitError::Shape { what: "a data set needs at least one feature".into() });
        }
        if let Some((i, &o)) = observed.iter().enumerate().find(|(_, &o)| o >= controls) {
            return Err(FitError::Shape {
                what: format!(
                    "sample {}: observed control {o} is outside its {controls} controls",
                    first + i
                ),
            });
        }
        let block = controls * k;
        let start = self.rows.len();
        self.rows.resize(start + observed.len() * block, 0.0);
        let names = &self.names;
        let work = |st: &mut S, (i, dst): (usize, &mut [f64])| -> Result<(), FitError> {
            fill(i, dst, st);
            if let Some(pos) = dst.iter().position(|v| !v.is_finite()) {
                return Err(FitError::NonFinite {
                    sample: first + i,
                    control: pos / k,
                    feature: names[pos % k].clone(),
                    value: dst[pos],
                });
            }
            let o = observed[i];
            let mut obs = [0.0; 16];
            let mut obs_vec;
            let obs: &mut [f64] = if k <= 16 {
                &mut obs[..k]
            } else {
                obs_vec = vec![0.0; k];
                &mut obs_vec
            };
            obs.copy_from_slice(&dst[o * k..(o + 1) * k]);
            for row in dst.chunks_exact_mut(k) {
                for (v, b) in row.iter_mut().zip(obs.iter()) {
                    *v -= b;
                }
            }
            Ok(())
        };
        let region = &mut self.rows[start..];
        let results: Vec<Result<(), FitError>> = if parallel {
            region.par_chunks_mut(block).enumerate().map_init(&init, work).collect()
        } else {
            let mut st = init();
            region.chunks_mut(block).enumerate().map(|x| work(&mut st, x)).collect()
        };
        if let Some(e) = results.into_iter().find_map(|r| r.err()) {
            self.rows.truncate(start);
            return Err(e);
        }
        let mut end = start / k;
        for &o in observed {
            end += controls;
            self.offsets.push(end);
            self.observed.push(o);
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

    /// Total number of rows over all samples.
    pub fn total_rows(&self) -> usize {
        self.rows.len() / self.dim()
    }

    /// Centered rows of sample `i` (`n_i * K` values) and its observed index.
    pub fn sample(&self, i: usize) -> (&[f64], usize) {
        let k = self.dim();
        (&self.rows[self.offsets[i] * k..self.offsets[i + 1] * k], self.observed[i])
    }

    /// The samples `range` as a borrowed view, for splitting work between threads.
    pub(crate) fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    pub(crate) fn rows(&self) -> &[f64] {
        &self.rows
    }

    /// Facts per feature: spread across controls and asymptotic slope (see [`FeatureStats`]).
    pub fn feature_stats(&self) -> Vec<FeatureStats> {
        let k = self.dim();
        let mut stats = vec![
            FeatureStats { max_spread: 0.0, total_spread: 0.0, asymptotic_slope: 0.0 };
            k
        ];
        let mut lo = vec![0.0; k];
        let mut hi = vec![0.0; k];
        for i in 0..self.len() {
            let (rows, _) = self.sample(i);
            lo.iter_mut().for_each(|v| *v = f64::INFINITY);
            hi.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            for row in rows.chunks_exact(k) {
                for c in 0..k {
                    lo[c] = lo[c].min(row[c]);
                    hi[c] = hi[c].max(row[c]);
                }
            }
            for c in 0..k {
                let spread = hi[c] - lo[c];
                stats[c].max_spread = stats[c].max_spread.max(spread);
                stats[c].total_spread += spread;
                // The observed row is zero, so `-min` is `F_obs - min F`.
                stats[c].asymptotic_slope += -lo[c];
            }
        }
        stats
    }

    /// The limit of the data as the weights `which` grow without bound: in each sample only
    /// the controls whose features `which` equal the observed control's survive (all others
    /// get probability zero in the limit). Samples left with a single control carry no
    /// information and are dropped. Valid as a limit only when the observed control has the
    /// smallest value of each of these features in every sample
    /// (`asymptotic_slope == 0`).
    pub fn restrict_to_ties(&self, which: &[usize]) -> Dataset {
        let k = self.dim();
        let mut out = self.empty_like();
        let mut buf = Vec::new();
        for i in 0..self.len() {
            let (rows, obs) = self.sample(i);
            buf.clear();
            let mut new_obs = 0;
            for (j, row) in rows.chunks_exact(k).enumerate() {
                if which.iter().all(|&c| row[c] == 0.0) {
                    if j == obs {
                        new_obs = buf.len() / k;
                    }
                    buf.extend_from_slice(row);
                }
            }
            if buf.len() / k > 1 {
                // Rows are already centered on the observed row, which is all zero.
                out.push(&buf, new_obs).expect("restricting keeps shapes and finiteness");
            }
        }
        out
    }

    /// A data set holding the samples `indices` of this one, in that order.
    pub fn subset(&self, indices: &[usize]) -> Dataset {
        let k = self.dim();
        let mut out = self.empty_like();
        for &i in indices {
            let (rows, obs) = self.sample(i);
            out.push_with(rows.len() / k, obs, |dst| dst.copy_from_slice(rows))
                .expect("subset keeps shapes and finiteness");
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
        let (rows, obs) = d.sample(0);
        assert_eq!(obs, 1);
        assert_eq!(rows, &[-2.0, -3.0, 0.0, 0.0, -2.5, 2.0]);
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
    fn restrict_keeps_ties_only() {
        let mut d = Dataset::new(["a", "b"]);
        // Observed (row 0) has the smallest `a`; rows 1 ties it.
        d.push(&[0.0, 1.0, 0.0, 3.0, 1.0, 0.0], 0).unwrap();
        // Only the observed row has the smallest `a`: sample dropped.
        d.push(&[0.0, 1.0, 2.0, 3.0], 0).unwrap();
        let r = d.restrict_to_ties(&[0]);
        assert_eq!(r.len(), 1);
        assert_eq!(r.sample(0), (&[0.0, 0.0, 0.0, 2.0][..], 0));
    }
}
