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

use bytemuck::{cast_slice, cast_slice_mut};
use nalgebra::DMatrix;
use rayon::prelude::*;
use riskfield_model::fastmath::exp_neg;
use wide::f64x4;

use crate::dataset::{Chunk, Dataset, LANES};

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
        NegLogLik {
            data,
            parallel: true,
        }
    }

    /// Same, evaluated on the calling thread only.
    pub fn sequential(data: &'a Dataset) -> Self {
        NegLogLik {
            data,
            parallel: false,
        }
    }

    /// The data.
    pub fn data(&self) -> &'a Dataset {
        self.data
    }

    /// What `order` asks for, summed over all samples in chunks of [`CHUNK`] samples that
    /// are added in a fixed order (the same bits on any number of threads).
    fn accumulate(&self, w: &[f64], order: Order) -> Partial {
        let k = self.data.dim();
        assert_eq!(
            w.len(),
            k,
            "weight vector length must equal the number of features"
        );
        let m = self.data.len();
        let n_chunks = m.div_ceil(CHUNK);
        let run = |c: usize| {
            let lo = c * CHUNK;
            let hi = (lo + CHUNK).min(m);
            eval_range(self.data, lo, hi, w, order)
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
        self.accumulate(x, Order::Value).f
    }
}

impl Gradient for NegLogLik<'_> {
    fn gradient(&self, x: &[f64], g: &mut [f64]) {
        g.copy_from_slice(&self.accumulate(x, Order::Gradient).g);
    }
}

impl Hessian for NegLogLik<'_> {
    fn hessian(&self, x: &[f64], h: &mut DMatrix<f64>) {
        let p = self.accumulate(x, Order::Hessian);
        p.hessian_into(h);
    }
}

impl SecondOrder for NegLogLik<'_> {
    fn evaluate(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
        let p = self.accumulate(x, Order::Hessian);
        g.copy_from_slice(&p.g);
        p.hessian_into(h);
        p.f
    }
}

/// How much of the objective one pass computes. Each order computes the lower ones with
/// the same arithmetic, so the value (and the gradient) have the same bits whichever order
/// is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Order {
    /// The value.
    Value,
    /// Value and gradient.
    Gradient,
    /// Value, gradient and Hessian.
    Hessian,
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
        Partial {
            f: 0.0,
            g: vec![0.0; k],
            h: vec![0.0; k * k],
        }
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

fn eval_range(data: &Dataset, lo: usize, hi: usize, w: &[f64], order: Order) -> Partial {
    match w.len() {
        1 => eval_fixed::<1>(data, lo, hi, w, order),
        2 => eval_fixed::<2>(data, lo, hi, w, order),
        3 => eval_fixed::<3>(data, lo, hi, w, order),
        4 => eval_fixed::<4>(data, lo, hi, w, order),
        5 => eval_fixed::<5>(data, lo, hi, w, order),
        6 => eval_fixed::<6>(data, lo, hi, w, order),
        7 => eval_fixed::<7>(data, lo, hi, w, order),
        8 => eval_fixed::<8>(data, lo, hi, w, order),
        _ => eval_dynamic(data, lo, hi, w, order),
    }
}

/// Combines the lanes of a reduction pairwise, lane `l` with lane `l + 2` first (the
/// order in which the two SSE registers holding lanes `(0, 1)` and `(2, 3)` combine). Every
/// reduction of the kernel keeps [`LANES`] partial sums in a fixed order, so results do not
/// depend on the number of threads (nor on the vector width).
#[inline(always)]
fn fold(acc: f64x4) -> f64 {
    let a = acc.to_array();
    (a[0] + a[2]) + (a[1] + a[3])
}

/// A chunk of the data as a SIMD vector.
#[inline(always)]
fn load(c: &Chunk) -> f64x4 {
    f64x4::new(*c)
}

/// Energies `a_j = sum_c G_jc w_c` of every control into `out` (padding included); returns
/// the minimum over every value, padding included: the padding's energy is zero, the
/// observed control's too, so the padding never lowers the minimum.
#[inline(always)]
fn energies<const K: usize>(cols: &[&[Chunk]; K], w: &[f64; K], out: &mut [f64x4]) -> f64 {
    let nq = out.len();
    // Slices of exactly `nq` chunks: the indexing below needs no bounds checks.
    let cols: [&[Chunk]; K] = std::array::from_fn(|c| &cols[c][..nq]);
    let wv: [f64x4; K] = std::array::from_fn(|c| f64x4::splat(w[c]));
    let mut lo = f64x4::splat(f64::INFINITY);
    for (q, o) in out.iter_mut().enumerate() {
        let mut a = load(&cols[0][q]) * wv[0];
        for c in 1..K {
            a += load(&cols[c][q]) * wv[c];
        }
        lo = lo.fast_min(a);
        *o = a;
    }
    let v = lo.to_array();
    let least = |x: f64, y: f64| if y < x { y } else { x };
    least(least(v[0], v[2]), least(v[1], v[3]))
}

/// `e_j = exp(-(a_j - a*))` into `e`; returns `sum_j e_j`.
#[inline(always)]
fn choice_weights(energy: &[f64x4], amin: f64, e: &mut [f64x4]) -> f64 {
    // A plain elementwise loop, which the compiler vectorises with `exp_neg` inlined.
    for (x, &a) in cast_slice_mut::<f64x4, f64>(e)
        .iter_mut()
        .zip(cast_slice::<f64x4, f64>(energy))
    {
        *x = exp_neg(a - amin);
    }
    fold(e.iter().fold(f64x4::ZERO, |acc, &x| acc + x))
}

/// `d = g - shift` into `d`.
#[inline(always)]
fn center(g: &[Chunk], shift: f64, d: &mut [f64x4]) {
    let shift = f64x4::splat(shift);
    for (x, y) in d.iter_mut().zip(g) {
        *x = load(y) - shift;
    }
}

/// One row of the weighted moments of the shifted features: with `ed = e * db[0]`,
/// returns `sum_j ed_j` and `sum_j ed_j db[b]_j` for each of the `M` columns `db`.
#[inline(always)]
fn moment_row<const M: usize>(e: &[f64x4], db: &[&[f64x4]; M]) -> (f64, [f64; M]) {
    let nq = e.len();
    let db: [&[f64x4]; M] = std::array::from_fn(|b| &db[b][..nq]);
    let mut first = f64x4::ZERO;
    let mut acc = [f64x4::ZERO; M];
    for (q, &eq) in e.iter().enumerate() {
        let ed = eq * db[0][q];
        first += ed;
        for b in 0..M {
            acc[b] += ed * db[b][q];
        }
    }
    (fold(first), acc.map(fold))
}

/// Row `a` of the moments: `sum e d_a` into `first[a]` and `sum e d_a d_b` into `second[a][b]`
/// for `b >= a`, with the row length a compile-time constant (so the sums stay in
/// registers).
#[inline(always)]
fn moments<const K: usize>(
    e: &[f64x4],
    d: &[&[f64x4]; K],
    first: &mut [f64; K],
    second: &mut [[f64; K]; K],
) {
    macro_rules! row {
        ($a:expr, $($m:literal)*) => {
            match K - $a {
                $($m => {
                    let cols: [&[f64x4]; $m] = std::array::from_fn(|b| d[$a + b]);
                    let (f, s) = moment_row::<$m>(e, &cols);
                    first[$a] = f;
                    second[$a][$a..].copy_from_slice(&s);
                })*
                _ => unreachable!("at most 8 features take this path"),
            }
        };
    }
    for a in 0..K {
        row!(a, 1 2 3 4 5 6 7 8);
    }
}

/// Per-thread scratch of the fused pass, in chunks like the data (aligned: SSE
/// instructions take them as memory operands).
#[derive(Default)]
struct Buffers {
    energy: Vec<f64x4>,
    e: Vec<f64x4>,
    /// Shifted features, column by column.
    d: Vec<f64x4>,
}

impl Buffers {
    fn fit(&mut self, nq: usize, k: usize) {
        for (v, len) in [
            (&mut self.energy, nq),
            (&mut self.e, nq),
            (&mut self.d, nq * k),
        ] {
            if v.len() < len {
                v.resize(len, f64x4::ZERO);
            }
        }
    }
}

/// The fused pass for a compile-time number of features (the common case, `K = 5`).
///
/// Per sample, in passes over the sample's columns (which fit in L1 cache), each a loop
/// over whole chunks that the compiler maps onto SIMD registers: the energies
/// `a_j = G_j . w` and their minimum `a*`; the weights `e_j = exp(-(a_j - a*))` (zero in
/// the padding) and `z = sum e`; the value `ln z - a*`. For derivatives, the features
/// shifted by the control `j*` of least energy, `d = G - G_j*` (which keeps the second
/// moments free of cancellation when the distribution is peaked), then the moments
/// `sum e d_a` and `sum e d_a d_b` one row `a` at a time, each row's sums in registers.
fn eval_fixed<const K: usize>(
    data: &Dataset,
    lo: usize,
    hi: usize,
    w: &[f64],
    order: Order,
) -> Partial {
    let wk: [f64; K] = std::array::from_fn(|c| w[c]);
    let mut out = Partial::zero(K);
    let mut b = Buffers::default();
    let mut decoded = Vec::new();
    for i in lo..hi {
        let s = data.sample_in(i, &mut decoded);
        let n = s.controls();
        let nq = n.div_ceil(LANES);
        let cols: [&[Chunk]; K] = std::array::from_fn(|c| s.col_chunks(c));
        b.fit(nq, K);
        let energy = &mut b.energy[..nq];
        let amin = energies(&cols, &wk, energy);
        // The padding gets no weight.
        for v in cast_slice_mut::<f64x4, f64>(energy)[n..].iter_mut() {
            *v = f64::INFINITY;
        }
        let e = &mut b.e[..nq];
        let z = choice_weights(energy, amin, e);
        let omega = data.weight(i);
        out.f += omega * (z.ln() - amin);
        if order == Order::Value {
            continue;
        }
        let jbest = cast_slice::<f64x4, f64>(energy)
            .iter()
            .position(|&v| v == amin)
            .unwrap_or(0);
        let shift: [f64; K] = std::array::from_fn(|c| s.col(c)[jbest]);
        let d = &mut b.d[..nq * K];
        for (c, dc) in d.chunks_exact_mut(nq).enumerate() {
            center(cols[c], shift[c], dc);
        }
        let dcols: [&[f64x4]; K] = std::array::from_fn(|c| &d[c * nq..(c + 1) * nq]);
        let mut first = [0.0; K];
        let mut second = [[0.0; K]; K];
        if order == Order::Hessian {
            moments(e, &dcols, &mut first, &mut second);
        } else {
            // The same sums of `first` as in `moments`, so the gradient has the same bits.
            for (f, dc) in first.iter_mut().zip(&dcols) {
                *f = moment_row::<1>(e, &[dc]).0;
            }
        }
        let inv = 1.0 / z;
        let mean: [f64; K] = std::array::from_fn(|c| first[c] * inv);
        for c in 0..K {
            out.g[c] -= omega * (mean[c] + shift[c]);
        }
        for a in 0..K {
            for c in a..K {
                out.h[a * K + c] += omega * (second[a][c] * inv - mean[a] * mean[c]);
            }
        }
    }
    out
}

fn eval_dynamic(data: &Dataset, lo: usize, hi: usize, w: &[f64], order: Order) -> Partial {
    let derivs = order > Order::Value;
    let k = w.len();
    let mut out = Partial::zero(k);
    let mut scores = Vec::new();
    let mut m1 = vec![0.0; k];
    let mut m2 = vec![0.0; k * k];
    let mut decoded = Vec::new();
    for i in lo..hi {
        let s = data.sample_in(i, &mut decoded);
        let n = s.controls();
        scores.clear();
        scores.extend((0..n).map(|j| -(0..k).map(|c| s.get(j, c) * w[c]).sum::<f64>()));
        let (jbest, best) =
            scores
                .iter()
                .cloned()
                .enumerate()
                .fold(
                    (0, f64::NEG_INFINITY),
                    |acc, (j, v)| if v > acc.1 { (j, v) } else { acc },
                );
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
        .map(|i| -eval_range(data, i, i + 1, w, Order::Value).f)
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
                assert!(
                    (fd - g[a]).abs() < 1e-6 * (1.0 + g[a].abs()),
                    "grad {a}: {fd} vs {}",
                    g[a]
                );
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
    fn value_and_gradient_have_the_same_bits_in_every_order() {
        // Controls per sample not a multiple of the chunk size, and samples of different
        // sizes (the padding must carry no weight).
        for (k, n) in [(5, 13), (3, 7), (8, 4), (9, 6)] {
            let mut d = random_dataset(k, 40, n, 3 + k as u64);
            d = d
                .restrict_to_ties(&[])
                .subset(&(0..40).rev().collect::<Vec<_>>());
            let w: Vec<f64> = (0..k).map(|c| 0.1 + 0.2 * c as f64).collect();
            let nll = NegLogLik::sequential(&d);
            let mut g = vec![0.0; k];
            let mut h = DMatrix::zeros(k, k);
            let f = nll.evaluate(&w, &mut g, &mut h);
            assert_eq!(f.to_bits(), nll.cost(&w).to_bits(), "k={k}");
            let mut g1 = vec![0.0; k];
            nll.gradient(&w, &mut g1);
            assert_eq!(g, g1, "k={k}");
            assert!((f - naive_nll(&d, &w)).abs() < 1e-10 * f.abs(), "k={k}");
        }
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
        let a = eval_fixed::<5>(&d, 0, d.len(), &w, Order::Hessian);
        let b = eval_dynamic(&d, 0, d.len(), &w, Order::Hessian);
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
