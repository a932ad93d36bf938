//! A bound-constrained Newton solver for smooth convex objectives.
//!
//! [`ProjectedNewton`] minimises a [`SecondOrder`] objective over a box `l <= x <= u`
//! (`u` may be infinite; `l == u` fixes a variable, which is how profile likelihoods hold
//! one weight still). Each iteration:
//!
//! 1. computes the KKT residual of every variable: `|g|` when strictly inside its bounds,
//!    `max(0, -g)` at its lower bound, `max(0, g)` at its upper bound, zero when fixed; and
//!    stops when each is at most its tolerance, or when the variables at a bound pass that
//!    test and the Newton decrement of the free ones is below the rounding level of the
//!    objective (`ftol * (1 + |f|)`): then the gradient is at its noise floor and no step
//!    could be verified to improve the objective;
//! 2. splits the variables into an active set (at a bound with the gradient pushing
//!    outward: held exactly at the bound) and a free set;
//! 3. takes the Newton step on the free set (Cholesky of the free block of the Hessian,
//!    damped only if that block is singular), projects onto the box, and backtracks
//!    until the Armijo condition holds; if no Newton step decreases the objective it
//!    falls back to a diagonally scaled projected-gradient step. The first trial point of
//!    a line search is evaluated with gradient and Hessian (it is usually accepted and
//!    they are needed there); the backtracking points with the value only ([`Cost`]), and
//!    the accepted one then with its derivatives. When a full step is accepted but the
//!    objective still falls along the direction at more than a quarter of its starting rate
//!    (far from quadratic: the exponential tail of a weight growing without bound, where
//!    each Newton step adds only a constant), the step is doubled while the value keeps
//!    falling, so such a weight reaches its tail in a few iterations instead of one
//!    constant step per iteration.
//!
//! Variables end exactly on their bounds (the projection puts them there), so a weight
//! whose optimum is zero is reported as zero, not as 1e-9. Progress goes to an
//! [`Observer`]; the solver never prints.

use nalgebra::{DMatrix, DVector};

#[cfg(doc)]
use crate::problem::Cost;
use crate::problem::SecondOrder;

/// Lower and upper bounds of each variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl Bounds {
    /// `x >= 0` for `dim` variables.
    pub fn nonnegative(dim: usize) -> Self {
        Bounds {
            lower: vec![0.0; dim],
            upper: vec![f64::INFINITY; dim],
        }
    }

    /// Explicit bounds; `lower[i] <= upper[i]` for every `i`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Option<Self> {
        (lower.len() == upper.len() && lower.iter().zip(&upper).all(|(l, u)| l <= u))
            .then_some(Bounds { lower, upper })
    }

    /// Fixes variable `i` at `value`.
    pub fn fix(&mut self, i: usize, value: f64) {
        self.lower[i] = value;
        self.upper[i] = value;
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.lower.len()
    }

    /// Lower bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper bounds.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    fn project(&self, x: &mut [f64]) {
        for ((v, l), u) in x.iter_mut().zip(&self.lower).zip(&self.upper) {
            *v = v.clamp(*l, *u);
        }
    }

    fn is_fixed(&self, i: usize) -> bool {
        self.lower[i] == self.upper[i]
    }
}

/// KKT residual of each variable at `x` with gradient `g` (see the module docs).
pub fn kkt_residuals(bounds: &Bounds, x: &[f64], g: &[f64]) -> Vec<f64> {
    (0..x.len())
        .map(|i| {
            if bounds.is_fixed(i) {
                0.0
            } else if x[i] <= bounds.lower[i] {
                (-g[i]).max(0.0)
            } else if x[i] >= bounds.upper[i] {
                g[i].max(0.0)
            } else {
                g[i].abs()
            }
        })
        .collect()
}

/// What the solver reports after each iteration.
#[derive(Debug, Clone, Copy)]
pub struct IterState<'a> {
    /// Iteration number, from 0.
    pub iter: usize,
    /// Current point.
    pub x: &'a [f64],
    /// Objective value.
    pub f: f64,
    /// Largest KKT residual (gradient units).
    pub kkt_residual: f64,
    /// Step length accepted by the line search in the previous iteration (1 = full
    /// Newton step; 0 before the first step).
    pub step: f64,
    /// Objective evaluations so far.
    pub evaluations: usize,
}

/// Receives the solver's progress. `()` ignores it; any `FnMut(&IterState)` works.
pub trait Observer {
    /// Called once per iteration, before the stopping test.
    fn observe(&mut self, state: &IterState<'_>);
}

impl Observer for () {
    fn observe(&mut self, _: &IterState<'_>) {}
}

impl<F: FnMut(&IterState<'_>)> Observer for F {
    fn observe(&mut self, state: &IterState<'_>) {
        self(state)
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Every KKT residual is within its tolerance.
    Converged,
    /// No step decreases the objective any more (rounding level) before the tolerance
    /// was met; the point is as good as this arithmetic allows.
    Stalled,
    /// The iteration limit was reached.
    MaxIterations,
}

/// The solver's answer.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The minimiser found.
    pub x: Vec<f64>,
    /// Objective value there.
    pub f: f64,
    /// Gradient there.
    pub gradient: Vec<f64>,
    /// Hessian there.
    pub hessian: DMatrix<f64>,
    /// KKT residual of each variable.
    pub kkt: Vec<f64>,
    /// Largest KKT residual.
    pub kkt_residual: f64,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Objective evaluations: with gradient and Hessian, plus the value-only evaluations of
    /// the line search's backtracking.
    pub evaluations: usize,
    /// Why it stopped.
    pub status: Status,
}

/// Projected Newton with an active set, for `l <= x <= u`.
#[derive(Debug, Clone)]
pub struct ProjectedNewton {
    /// Tolerance on each variable's KKT residual (one value per variable, or one value
    /// for all).
    pub gtol: Vec<f64>,
    /// Stop when the Newton decrement (the decrease a full Newton step would bring) is
    /// at most `ftol * (1 + |f|)`: the objective cannot be improved verifiably any more.
    pub ftol: f64,
    /// Iteration limit.
    pub max_iter: usize,
    /// Armijo sufficient-decrease constant.
    pub armijo: f64,
    /// Step halvings before giving up on a direction.
    pub max_backtracks: usize,
}

impl Default for ProjectedNewton {
    fn default() -> Self {
        ProjectedNewton {
            gtol: vec![1e-8],
            ftol: 1e-12,
            max_iter: 200,
            armijo: 1e-4,
            max_backtracks: 30,
        }
    }
}

impl ProjectedNewton {
    /// A solver with per-variable KKT tolerances.
    pub fn with_tolerances(gtol: Vec<f64>) -> Self {
        ProjectedNewton {
            gtol,
            ..Default::default()
        }
    }

    fn tol(&self, i: usize) -> f64 {
        if self.gtol.len() == 1 {
            self.gtol[0]
        } else {
            self.gtol[i]
        }
    }

    /// Minimises `problem` over `bounds` from `x0` (projected onto the bounds first).
    pub fn minimize<P: SecondOrder + ?Sized, O: Observer + ?Sized>(
        &self,
        problem: &P,
        bounds: &Bounds,
        x0: &[f64],
        observer: &mut O,
    ) -> Solution {
        let k = problem.dim();
        assert_eq!(bounds.dim(), k, "bounds must have one entry per variable");
        assert_eq!(x0.len(), k, "start must have one entry per variable");
        let mut x = x0.to_vec();
        bounds.project(&mut x);
        let mut g = vec![0.0; k];
        let mut h = DMatrix::zeros(k, k);
        let mut f = problem.evaluate(&x, &mut g, &mut h);
        let mut evaluations = 1;
        let mut step = 0.0;
        let mut xt = vec![0.0; k];
        let mut gt = vec![0.0; k];
        let mut ht = DMatrix::zeros(k, k);
        let mut status = Status::MaxIterations;
        let mut iterations = 0;
        let mut flat = 0;
        for iter in 0..=self.max_iter {
            iterations = iter;
            let kkt = kkt_residuals(bounds, &x, &g);
            let worst = kkt.iter().cloned().fold(0.0, f64::max);
            observer.observe(&IterState {
                iter,
                x: &x,
                f,
                kkt_residual: worst,
                step,
                evaluations,
            });
            if (0..k).all(|i| kkt[i] <= self.tol(i)) {
                status = Status::Converged;
                break;
            }
            if iter == self.max_iter {
                break;
            }
            // Free set: not fixed, and not at a bound with the gradient pushing outward.
            let free: Vec<usize> = (0..k)
                .filter(|&i| {
                    let pushed_out = (x[i] <= bounds.lower[i] && g[i] > 0.0)
                        || (x[i] >= bounds.upper[i] && g[i] < 0.0);
                    !bounds.is_fixed(i) && !pushed_out
                })
                .collect();
            let mut accepted = false;
            let mut f_next = f;
            let newton = newton_direction(&h, &g, &free, k);
            if let Some(d) = &newton {
                // Newton decrement: the decrease a full step would bring (twice over). When it
                // is below the rounding level of `f`, no step can be verified any more and
                // the gradient sits at its noise floor: stop here.
                let decrement: f64 = -(0..k).map(|i| g[i] * d[i]).sum::<f64>();
                let at_bounds_ok = (0..k).all(|i| free.contains(&i) || kkt[i] <= self.tol(i));
                let noise = self.ftol * (1.0 + f.abs());
                if at_bounds_ok && decrement.abs() * 0.5 <= noise {
                    // Take the full step unverified (it cannot be verified), unless it
                    // visibly makes things worse; it brings the gradient down quadratically.
                    for i in 0..k {
                        xt[i] = x[i] + d[i];
                    }
                    bounds.project(&mut xt);
                    let ft = problem.evaluate(&xt, &mut gt, &mut ht);
                    evaluations += 1;
                    if ft <= f + noise {
                        let kt = kkt_residuals(bounds, &xt, &gt);
                        let kb = kkt_residuals(bounds, &x, &g);
                        let worst = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
                        if worst(&kt) <= worst(&kb) {
                            std::mem::swap(&mut x, &mut xt);
                            std::mem::swap(&mut g, &mut gt);
                            std::mem::swap(&mut h, &mut ht);
                            f = ft;
                        }
                    }
                    status = Status::Converged;
                    iterations = iter + 1;
                    break;
                }
            }
            // The Newton direction first; failing that, the scaled projected gradient over all
            // non-fixed variables, a descent direction whenever the point is not a KKT point.
            let scaled_gradient = || -> Vec<f64> {
                (0..k)
                    .map(|i| {
                        if bounds.is_fixed(i) || kkt[i] == 0.0 {
                            0.0
                        } else {
                            let hd = h[(i, i)];
                            -g[i] / if hd > 0.0 { hd } else { 1.0 }
                        }
                    })
                    .collect()
            };
            for d in newton
                .into_iter()
                .chain(std::iter::once_with(scaled_gradient))
            {
                if let Some((alpha, ft)) = self.line_search(
                    problem,
                    bounds,
                    &x,
                    f,
                    &g,
                    &d,
                    &mut xt,
                    &mut gt,
                    &mut ht,
                    &mut evaluations,
                ) {
                    step = alpha;
                    f_next = ft;
                    accepted = true;
                    break;
                }
            }
            if !accepted {
                status = Status::Stalled;
                break;
            }
            if f_next >= f {
                flat += 1;
                if flat >= 3 {
                    status = Status::Stalled;
                    break;
                }
            } else {
                flat = 0;
            }
            std::mem::swap(&mut x, &mut xt);
            std::mem::swap(&mut g, &mut gt);
            std::mem::swap(&mut h, &mut ht);
            f = f_next;
        }
        let kkt = kkt_residuals(bounds, &x, &g);
        let kkt_residual = kkt.iter().cloned().fold(0.0, f64::max);
        Solution {
            x,
            f,
            gradient: g,
            hessian: h,
            kkt,
            kkt_residual,
            iterations,
            evaluations,
            status,
        }
    }

    /// Backtracking along the projected path `P(x + alpha d)`. On success the trial point,
    /// its gradient and Hessian are left in `xt`, `gt`, `ht`, and `(alpha, f(xt))` returned.
    #[allow(clippy::too_many_arguments)]
    fn line_search<P: SecondOrder + ?Sized>(
        &self,
        problem: &P,
        bounds: &Bounds,
        x: &[f64],
        f: f64,
        g: &[f64],
        d: &[f64],
        xt: &mut [f64],
        gt: &mut [f64],
        ht: &mut DMatrix<f64>,
        evaluations: &mut usize,
    ) -> Option<(f64, f64)> {
        if d.iter().all(|v| *v == 0.0) {
            return None;
        }
        let mut alpha = 1.0;
        for attempt in 0..=self.max_backtracks {
            for i in 0..x.len() {
                xt[i] = x[i] + alpha * d[i];
            }
            bounds.project(xt);
            let slope: f64 = (0..x.len()).map(|i| g[i] * (xt[i] - x[i])).sum();
            if xt.iter().zip(x).all(|(a, b)| a == b) {
                return None;
            }
            // The full step usually succeeds and its derivatives are needed next: evaluate
            // them at once. Backtracking points need the value only.
            let ft = if attempt == 0 {
                problem.evaluate(xt, gt, ht)
            } else {
                problem.cost(xt)
            };
            *evaluations += 1;
            let ok = if slope < 0.0 {
                ft <= f + self.armijo * slope
            } else {
                ft < f
            };
            if ok && ft.is_finite() {
                if attempt > 0 {
                    *evaluations += 1;
                    return Some((alpha, problem.evaluate(xt, gt, ht)));
                }
                // The full step was accepted. If a weight grows by half or more in it and the
                // objective still falls along that weight's step at more than a quarter of
                // the rate it started with, the objective is far from quadratic there: the
                // tail of a weight growing without bound (`sum_i a_i exp(-s_i w)`, where each
                // Newton step adds only a constant or a fixed factor). Extrapolate those
                // weights only (the others keep their Newton step, whose coupling is not
                // meant for long steps): double their step while the value keeps falling by
                // more than its rounding level.
                let run: Vec<f64> = (0..x.len())
                    .map(|i| {
                        if d[i] > 0.0 && d[i] >= 0.5 * x[i].abs() && xt[i] < bounds.upper[i] {
                            d[i]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let slope_at: f64 = (0..x.len()).map(|i| gt[i] * run[i]).sum();
                let slope0: f64 = (0..x.len()).map(|i| g[i] * run[i]).sum();
                if slope0 < 0.0 && slope_at < EXTRAPOLATE_SLOPE * slope0 {
                    let noise = self.ftol * (1.0 + ft.abs());
                    let (mut best_alpha, mut best_f) = (1.0, ft);
                    let mut xe = vec![0.0; x.len()];
                    let point = |a: f64, out: &mut [f64]| {
                        for i in 0..x.len() {
                            out[i] = x[i] + d[i] + (a - 1.0) * run[i];
                        }
                        bounds.project(out);
                    };
                    for _ in 0..MAX_EXTRAPOLATIONS {
                        let a = 2.0 * best_alpha;
                        point(a, &mut xe);
                        let fe = problem.cost(&xe);
                        *evaluations += 1;
                        if !(fe.is_finite() && fe < best_f - noise) {
                            break;
                        }
                        best_alpha = a;
                        best_f = fe;
                    }
                    if best_alpha > 1.0 {
                        point(best_alpha, xt);
                        *evaluations += 1;
                        return Some((best_alpha, problem.evaluate(xt, gt, ht)));
                    }
                }
                return Some((alpha, ft));
            }
            alpha *= 0.5;
        }
        None
    }
}

/// A full step after which the directional derivative keeps more than this share of its
/// starting value is extrapolated (a quadratic would keep none of it; an exponential tail
/// keeps `exp(-1)`).
const EXTRAPOLATE_SLOPE: f64 = 0.25;

/// Step doublings of one extrapolation at most (a step of up to 2^20 Newton steps).
const MAX_EXTRAPOLATIONS: usize = 20;

/// Newton direction on the free variables (zero elsewhere), or `None` when there are no
/// free variables. A singular free block is damped just enough to factor.
fn newton_direction(h: &DMatrix<f64>, g: &[f64], free: &[usize], k: usize) -> Option<Vec<f64>> {
    if free.is_empty() {
        return None;
    }
    let nf = free.len();
    let hff = DMatrix::from_fn(nf, nf, |a, b| h[(free[a], free[b])]);
    let gf = DVector::from_fn(nf, |a, _| -g[free[a]]);
    let scale = (0..nf)
        .map(|a| hff[(a, a)].abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut damping = 0.0;
    for _ in 0..40 {
        let mut m = hff.clone();
        for a in 0..nf {
            m[(a, a)] += damping;
        }
        if let Some(ch) = m.cholesky() {
            let df = ch.solve(&gf);
            if df.iter().all(|v| v.is_finite()) {
                let mut d = vec![0.0; k];
                for (a, &i) in free.iter().enumerate() {
                    d[i] = df[a];
                }
                return Some(d);
            }
        }
        damping = if damping == 0.0 {
            1e-12 * scale
        } else {
            damping * 10.0
        };
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::{Cost, Gradient, Hessian};

    /// f(x) = 1/2 (x - c)^T Q (x - c), a convex quadratic.
    struct Quad {
        q: DMatrix<f64>,
        c: Vec<f64>,
    }
    impl Cost for Quad {
        fn dim(&self) -> usize {
            self.c.len()
        }
        fn cost(&self, x: &[f64]) -> f64 {
            let d = DVector::from_iterator(x.len(), x.iter().zip(&self.c).map(|(a, b)| a - b));
            0.5 * (d.transpose() * &self.q * &d)[(0, 0)]
        }
    }
    impl Gradient for Quad {
        fn gradient(&self, x: &[f64], g: &mut [f64]) {
            let d = DVector::from_iterator(x.len(), x.iter().zip(&self.c).map(|(a, b)| a - b));
            let r = &self.q * d;
            g.copy_from_slice(r.as_slice());
        }
    }
    impl Hessian for Quad {
        fn hessian(&self, _: &[f64], h: &mut DMatrix<f64>) {
            *h = self.q.clone();
        }
    }
    impl SecondOrder for Quad {}

    #[test]
    fn bound_constrained_quadratic_has_exact_zeros() {
        // Strong coupling: the unconstrained optimum has a negative coordinate, and naive
        // projection of the Newton step would be wrong.
        let q = DMatrix::from_row_slice(3, 3, &[4.0, 1.5, 0.0, 1.5, 1.0, 0.2, 0.0, 0.2, 2.0]);
        let p = Quad {
            q,
            c: vec![1.0, -2.0, 0.5],
        };
        let mut seen = 0;
        let sol = ProjectedNewton::default().minimize(
            &p,
            &Bounds::nonnegative(3),
            &[1.0, 1.0, 1.0],
            &mut |_: &IterState<'_>| seen += 1,
        );
        assert_eq!(sol.status, Status::Converged);
        assert!(seen >= 1);
        assert_eq!(sol.x[1], 0.0, "{:?}", sol.x);
        // With x1 = 0 fixed: minimise 2 (x0-1)^2 + 1.5 (x0-1)(0+2) ... solve the 2x2 block.
        // Gradient at the answer: free ones zero, bound one non-negative.
        assert!(sol.gradient[0].abs() < 1e-8 && sol.gradient[2].abs() < 1e-8);
        assert!(sol.gradient[1] >= 0.0);
        assert!(sol.kkt_residual <= 1e-8);
    }

    #[test]
    fn fixed_variables_stay_fixed() {
        let q = DMatrix::identity(2, 2);
        let p = Quad {
            q,
            c: vec![3.0, 4.0],
        };
        let mut b = Bounds::nonnegative(2);
        b.fix(0, 1.0);
        let sol = ProjectedNewton::default().minimize(&p, &b, &[0.0, 0.0], &mut ());
        assert_eq!(sol.x, vec![1.0, 4.0]);
        assert_eq!(sol.status, Status::Converged);
    }
}
