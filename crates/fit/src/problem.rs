//! Objective traits and the negative log-likelihood of the risk-field choice model.
//!
//! Following argmin, cost, gradient and Hessian are each a one-method trait; the solver is
//! written against them and knows nothing of driving. [`SecondOrder::evaluate`] computes
//! all three at once, which [`NegLogLik`] overrides with a single fused pass over the data.
//!
//! For weights `w >= 0` and centered features `G_ij = F_ij - F_i,obs` (see
//! [`Dataset`]), the paper's log-likelihood (Eq. `concave`) gives
//!
//! ```text
//! NLL(w)   = sum_i log sum_j exp(-G_ij . w)
//! grad     = sum_i -E_p[G_i]
//! Hessian  = sum_i Cov_p(G_i)
//! ```
//!
//! where `p` is the model's choice distribution over the controls of sample `i`. The
//! Hessian is a sum of covariance matrices, hence positive semi-definite: the NLL is convex
//! (the paper's Theorem 1).

use riskfield_model::fastmath::exp_neg;
use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::dataset::Dataset;

/// A function to minimise.
pub trait Cost {
    /// Number of variables.
    fn dim(&self) -> usize;
    /// The value at `x`.
    fn cost(&self, x: &[f64]) -> f64;
}

/// The gradient of a [`Cost`].
pub trait Gradient {
    /// Writes the gradient at `x` into `g`.
    fn gradient(&self, x: &[f64], g: &mut [f64]);
}

/// The Hessian of a [`Cost`].
pub trait Hessian {
    /// Writes the Hessian at `x` into `h` (`dim x dim`).
    fn hessian(&self, x: &[f64], h: &mut DMatrix<f64>);
}

/// A twice-differentiable objective; `evaluate` returns value, gradient and Hessian at once.
pub trait SecondOrder: Cost + Gradient + Hessian {
    /// Value at `x`, gradient into `g`, Hessian into `h`. The default calls the three
    /// traits; implementors override it when one pass can compute everything.
    fn evaluate(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
        self.gradient(x, g);
        self.hessian(x, h);
        self.cost(x)
    }
}

/// The negative log-likelihood of a [`Dataset`] as a function of the weights.
#[derive(Debug, Clone, Copy)]
pub struct NegLogLik<'a> {
    data: &'a Dataset,
    parallel: bool,
}

/// Samples per work item; fixed so that sums are added in the same order whatever the
/// number of threads (results are bit-for-bit reproducible).
const CHUNK: usize = 32;

impl<'a> NegLogLik<'a> {
    /// The NLL of `data`, evaluated in parallel over samples with rayon.
    pub fn new(data: &'a Dataset) -> Self {
        NegLogLik { data, parallel: true }
    }

    /// Same, evaluated on the calling thread only.
    pub fn sequential(data: &'a Dataset) -> Self {
        NegLogLik { data, parallel: false }
    }

    /// The data.
    pub fn data(&self) -> &'a Dataset {
        self.data
    }

    /// Value, and when `want_derivs`, gradient and Hessian (upper triangle filled, then
    /// mirrored), summed over all samples.
    fn accumulate(&self, w: &[f64], want_derivs: bool) -> Partial {
        let k = self.data.dim();
        assert_eq!(w.len(), k, "weight vector length must equal the number of features");
        let m = self.data.len();
        let n_chunks = m.div_ceil(CHUNK);
        let run = |c: usize| {
            let lo = c * CHUNK;
            let hi = (lo + CHUNK).min(m);
            eval_range(self.data, lo, hi, w, want_derivs)
        };
        let parts: Vec<Partial> = if self.parallel && n_chunks > 1 {
            (0..n_chunks).into_par_iter().map(run).collect()
        } else {
            (0..n_chunks).map(run).collect()
        };
        let mut total = Partial::zero(k);
        for p in &parts {
            total.add(p);
        }
        total
    }
}

impl Cost for NegLogLik<'_> {
    fn dim(&self) -> usize {
        self.data.dim()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        self.accumulate(x, false).f
    }
}

impl Gradient for NegLogLik<'_> {
    fn gradient(&self, x: &[f64], g: &mut [f64]) {
        g.copy_from_slice(&self.accumulate(x, true).g);
    }
}

impl Hessian for NegLogLik<'_> {
    fn hessian(&self, x: &[f64], h: &mut DMatrix<f64>) {
        let p = self.accumulate(x, true);
        p.hessian_into(h);
    }
}

impl SecondOrder for NegLogLik<'_> {
    fn evaluate(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
        let p = self.accumulate(x, true);
        g.copy_from_slice(&p.g);
        p.hessian_into(h);
        p.f
    }
}

/// Partial sums over some samples.
#[derive(Debug, Clone)]
struct Partial {
    f: f64,
    g: Vec<f64>,
    /// Row-major `K x K`, upper triangle only.
    h: Vec<f64>,
}

impl Partial {
    fn zero(k: usize) -> Self {
        Partial { f: 0.0, g: vec![0.0; k], h: vec![0.0; k * k] }
    }
    fn add(&mut self, o: &Partial) {
        self.f += o.f;
        self.g.iter_mut().zip(&o.g).for_each(|(a, b)| *a += b);
        self.h.iter_mut().zip(&o.h).for_each(|(a, b)| *a += b);
    }
    fn hessian_into(&self, h: &mut DMatrix<f64>) {
        let k = self.g.len();
        if h.nrows() != k || h.ncols() != k {
            *h = DMatrix::zeros(k, k);
        }
        for a in 0..k {
            for b in a..k {
                let v = self.h[a * k + b];
                h[(a, b)] = v;
                h[(b, a)] = v;
            }
        }
    }
}

fn eval_range(data: &Dataset, lo: usize, hi: usize, w: &[f64], derivs: bool) -> Partial {
    match w.len() {
        1 => eval_fixed::<1>(data, lo, hi, w, derivs),
        2 => eval_fixed::<2>(data, lo, hi, w, derivs),
        3 => eval_fixed::<3>(data, lo, hi, w, derivs),
        4 => eval_fixed::<4>(data, lo, hi, w, derivs),
        5 => eval_fixed::<5>(data, lo, hi, w, derivs),
        6 => eval_fixed::<6>(data, lo, hi, w, derivs),
        7 => eval_fixed::<7>(data, lo, hi, w, derivs),
        8 => eval_fixed::<8>(data, lo, hi, w, derivs),
        _ => eval_dynamic(data, lo, hi, w, derivs),
    }
}

/// `sum_j a_j (b_j - shift)` with four independent accumulators (vectorisable, and a
/// fixed summation order, so results do not depend on the number of threads).
#[inline(always)]
fn dot_shifted(a: &[f64], b: &[f64], shift: f64) -> f64 {
    let mut acc = [0.0; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * (y[l] - shift);
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * (y - shift);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

#[inline(always)]
fn sum(a: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let ca = a.chunks_exact(4);
    let r = ca.remainder();
    for x in ca {
        for l in 0..4 {
            acc[l] += x[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + r.iter().sum::<f64>()
}

/// Per-thread scratch of the fused pass.
#[derive(Default)]
struct Buffers {
    scores: Vec<f64>,
    e: Vec<f64>,
    ed: Vec<f64>,
}

/// The fused pass for a compile-time number of features (the common case, `K = 5`).
///
/// Per sample: scores `s_j = -G_j . w`, their maximum `s*` at control `j*`, weights
/// `e_j = exp(s_j - s*)`, and the features shifted by control `j*` (which keeps the second
/// moments free of cancellation when the distribution is peaked); then `sum e`, the first
/// moments `sum e d_a` and the second moments `sum e d_a d_b` as dot products over the
/// sample's columns. A sample's columns fit in L1 cache.
fn eval_fixed<const K: usize>(data: &Dataset, lo: usize, hi: usize, w: &[f64], derivs: bool) -> Partial {
    let mut wk = [0.0; K];
    wk.copy_from_slice(w);
    let mut out = Partial::zero(K);
    let mut b = Buffers::default();
    for i in lo..hi {
        let s = data.sample(i);
        let n = s.controls();
        let cols: [&[f64]; K] = std::array::from_fn(|c| s.col(c));
        b.scores.clear();
        b.scores.resize(n, 0.0);
        for (c, col) in cols.iter().enumerate() {
            let wc = wk[c];
            for (sc, &v) in b.scores.iter_mut().zip(col.iter()) {
                *sc -= v * wc;
            }
        }
        let mut best = f64::NEG_INFINITY;
        let mut jbest = 0;
        for (j, &v) in b.scores.iter().enumerate() {
            if v > best {
                best = v;
                jbest = j;
            }
        }
        b.e.clear();
        b.e.extend(b.scores.iter().map(|&v| exp_neg(best - v)));
        let z = sum(&b.e);
        let omega = data.weight(i);
        out.f += omega * (best + z.ln());
        if !derivs {
            continue;
        }
        let inv = 1.0 / z;
        b.ed.clear();
        let mut shift = [0.0; K];
        for c in 0..K {
            shift[c] = cols[c][jbest];
            let sc = shift[c];
            b.ed.extend(cols[c].iter().zip(&b.e).map(|(&v, &e)| (v - sc) * e));
        }
        let mut mean = [0.0; K];
        for c in 0..K {
            mean[c] = sum(&b.ed[c * n..(c + 1) * n]) * inv;
            out.g[c] -= omega * (mean[c] + shift[c]);
        }
        for a in 0..K {
            let eda = &b.ed[a * n..(a + 1) * n];
            for c in a..K {
                let m2 = dot_shifted(eda, cols[c], shift[c]) * inv;
                out.h[a * K + c] += omega * (m2 - mean[a] * mean[c]);
            }
        }
    }
    out
}

fn eval_dynamic(data: &Dataset, lo: usize, hi: usize, w: &[f64], derivs: bool) -> Partial {
    let k = w.len();
    let mut out = Partial::zero(k);
    let mut scores = Vec::new();
    let mut m1 = vec![0.0; k];
    let mut m2 = vec![0.0; k * k];
    for i in lo..hi {
        let s = data.sample(i);
        let n = s.controls();
        scores.clear();
        scores.extend((0..n).map(|j| -(0..k).map(|c| s.get(j, c) * w[c]).sum::<f64>()));
        let (jbest, best) = scores.iter().cloned().enumerate().fold((0, f64::NEG_INFINITY), |acc, (j, v)| if v > acc.1 { (j, v) } else { acc });
        let mut z = 0.0;
        m1.iter_mut().for_each(|v| *v = 0.0);
        m2.iter_mut().for_each(|v| *v = 0.0);
        for (j, &sc) in scores.iter().enumerate() {
            let e = (sc - best).exp();
            z += e;
            if derivs {
                for a in 0..k {
                    let da = s.get(j, a) - s.get(jbest, a);
                    m1[a] += e * da;
                    for c in a..k {
                        m2[a * k + c] += e * da * (s.get(j, c) - s.get(jbest, c));
                    }
                }
            }
        }
        let omega = data.weight(i);
        out.f += omega * (best + z.ln());
        if derivs {
            for a in 0..k {
                let mean_a = m1[a] / z;
                out.g[a] -= omega * (mean_a + s.get(jbest, a));
                for c in a..k {
                    out.h[a * k + c] += omega * (m2[a * k + c] / z - mean_a * m1[c] / z);
                }
            }
        }
    }
    out
}

/// The log-probability of each sample's observed control under weights `w` (for checks and
/// per-sample diagnostics).
pub fn observed_log_probs(data: &Dataset, w: &[f64]) -> Vec<f64> {
    (0..data.len())
        .map(|i| -eval_range(data, i, i + 1, w, false).f)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) fn random_dataset(k: usize, m: usize, n: usize, seed: u64) -> Dataset {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let names: Vec<String> = (0..k).map(|c| format!("f{c}")).collect();
        let mut d = Dataset::new(names);
        let mut buf = vec![0.0; n * k];
        for _ in 0..m {
            for v in buf.iter_mut() {
                *v = rng.gen_range(0.0..3.0);
            }
            d.push(&buf, rng.gen_range(0..n)).unwrap();
        }
        d
    }

    fn naive_nll(d: &Dataset, w: &[f64]) -> f64 {
        let k = d.dim();
        (0..d.len())
            .map(|i| {
                let smp = d.sample(i);
                let s: Vec<f64> = (0..smp.controls())
                    .map(|j| -(0..k).map(|c| smp.get(j, c) * w[c]).sum::<f64>())
                    .collect();
                let lse = s.iter().map(|v| v.exp()).sum::<f64>().ln();
                lse - s[smp.observed]
            })
            .sum()
    }

    #[test]
    fn value_matches_naive_formula() {
        for k in [2, 5, 9] {
            let d = random_dataset(k, 40, 7, k as u64);
            let w: Vec<f64> = (0..k).map(|c| 0.3 + 0.1 * c as f64).collect();
            let f = NegLogLik::new(&d).cost(&w);
            assert!((f - naive_nll(&d, &w)).abs() < 1e-10 * f.abs(), "k={k}");
            let lp: f64 = observed_log_probs(&d, &w).iter().sum();
            assert!((lp + f).abs() < 1e-9 * f.abs());
        }
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        for k in [3, 5, 10] {
            let d = random_dataset(k, 60, 9, 100 + k as u64);
            let nll = NegLogLik::new(&d);
            let w: Vec<f64> = (0..k).map(|c| 0.2 + 0.15 * c as f64).collect();
            let mut g = vec![0.0; k];
            let mut h = DMatrix::zeros(k, k);
            let f0 = nll.evaluate(&w, &mut g, &mut h);
            assert!((f0 - nll.cost(&w)).abs() < 1e-12 * f0);
            let eps = 1e-5;
            for a in 0..k {
                let mut wp = w.clone();
                let mut wm = w.clone();
                wp[a] += eps;
                wm[a] -= eps;
                let fd = (nll.cost(&wp) - nll.cost(&wm)) / (2.0 * eps);
                assert!((fd - g[a]).abs() < 1e-6 * (1.0 + g[a].abs()), "grad {a}: {fd} vs {}", g[a]);
                let mut gp = vec![0.0; k];
                let mut gm = vec![0.0; k];
                nll.gradient(&wp, &mut gp);
                nll.gradient(&wm, &mut gm);
                for b in 0..k {
                    let fd = (gp[b] - gm[b]) / (2.0 * eps);
                    assert!(
                        (fd - h[(a, b)]).abs() < 1e-6 * (1.0 + h[(a, b)].abs()),
                        "hess {a},{b}: {fd} vs {}",
                        h[(a, b)]
                    );
                }
            }
        }
    }

    #[test]
    fn parallel_and_sequential_agree_bitwise() {
        let d = random_dataset(5, 500, 30, 7);
        let w = [0.5, 0.1, 2.0, 0.0, 1.0];
        let (mut g1, mut g2) = (vec![0.0; 5], vec![0.0; 5]);
        let (mut h1, mut h2) = (DMatrix::zeros(5, 5), DMatrix::zeros(5, 5));
        let f1 = NegLogLik::new(&d).evaluate(&w, &mut g1, &mut h1);
        let f2 = NegLogLik::sequential(&d).evaluate(&w, &mut g2, &mut h2);
        assert_eq!(f1.to_bits(), f2.to_bits());
        assert_eq!(g1, g2);
        assert_eq!(h1, h2);
    }

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst: f64 = 0.0;
        let mut x = 0.0;
        while x > -708.0 {
            let (a, b) = (exp_neg(-x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x -= 0.01234567;
        }
        assert!(worst < 4e-16, "relative error {worst:e}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(800.0), 0.0);
        assert_eq!(exp_neg(f64::INFINITY), 0.0);
    }

    #[test]
    fn fixed_and_dynamic_kernels_agree() {
        let d = random_dataset(5, 50, 13, 21);
        let w = [0.3, 1.2, 0.0, 2.0, 0.7];
        let a = eval_fixed::<5>(&d, 0, d.len(), &w, true);
        let b = eval_dynamic(&d, 0, d.len(), &w, true);
        assert!((a.f - b.f).abs() < 1e-10 * a.f.abs());
        for (x, y) in a.g.iter().zip(&b.g).chain(a.h.iter().zip(&b.h)) {
            assert!((x - y).abs() < 1e-9 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    #[test]
    fn extreme_weights_stay_finite() {
        let d = random_dataset(5, 50, 20, 9);
        let w = [1e12, 0.0, 3e8, 1.0, 1e-300];
        let mut g = vec![0.0; 5];
        let mut h = DMatrix::zeros(5, 5);
        let f = NegLogLik::new(&d).evaluate(&w, &mut g, &mut h);
        assert!(f.is_finite() && f >= 0.0);
        assert!(g.iter().all(|v| v.is_finite()));
        assert!(h.iter().all(|v| v.is_finite()));
    }
}
