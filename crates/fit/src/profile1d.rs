//! Maximising a profile likelihood over one scalar: the preview time `delta_p`, or the
//! obstacle kernel width `d_o`.
//!
//! The likelihood is concave in the weights at a fixed value of the scalar, but not in the
//! scalar itself, so the scalar is searched from the outside: each trial value gets its own
//! convex fit and the profile keeps the best log-likelihood. [`Search::Continuous`] first
//! evaluates a coarse grid over the range (so that a multi-modal profile is not searched
//! blindly), then refines the bracket of the best grid point, and those of up to two more
//! local maxima of the grid within [`REFINE_MARGIN`] of it, by golden-section search to the
//! tolerance (and past it while the bracket's values still differ by more than
//! [`LOGLIK_TOL`], at most 8 steps). A best value within the tolerance of either end of the
//! range is flagged ([`Profile::on_edge`]): the maximum may lie outside what was searched.

use serde::Serialize;

use crate::error::FitError;

/// How to choose the scalar.
#[derive(Debug, Clone, PartialEq)]
pub enum Search {
    /// One given value.
    Fixed(f64),
    /// The best of a list of values (the paper: 0.6, 0.8, 1.0, 1.2 s).
    Grid(Vec<f64>),
    /// The best in `[lo, hi]` to within `tol`, starting from a coarse grid of spacing
    /// `coarse`.
    Continuous {
        /// Lower end of the range.
        lo: f64,
        /// Upper end of the range.
        hi: f64,
        /// Tolerance on the location of the maximum.
        tol: f64,
        /// Spacing of the initial grid.
        coarse: f64,
    },
}

impl Search {
    /// The paper's preview grid.
    pub fn paper_previews() -> Search {
        Search::Grid(vec![0.6, 0.8, 1.0, 1.2])
    }

    /// A continuous search over `[lo, hi]` with tolerance `tol` and a coarse grid of about
    /// 15 points.
    pub fn continuous(lo: f64, hi: f64, tol: f64) -> Search {
        let tol = tol.max(resolvable(lo, hi));
        Search::Continuous {
            lo,
            hi,
            tol,
            coarse: ((hi - lo) / 14.0).max(tol),
        }
    }

    /// Checks that every value is finite and positive and the range is ordered.
    pub fn validate(&self, what: &str) -> Result<(), FitError> {
        let bad = |m: String| {
            Err(FitError::Config {
                what: format!("{what}: {m}"),
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        match self {
            Search::Fixed(v) if !pos(*v) => bad(format!("{v} is not a positive number")),
            Search::Grid(vs) if vs.is_empty() => bad("the list is empty".into()),
            Search::Grid(vs) => match vs.iter().find(|v| !pos(**v)) {
                Some(v) => bad(format!("{v} is not a positive number")),
                None => Ok(()),
            },
            Search::Continuous {
                lo,
                hi,
                tol,
                coarse,
            } => {
                if !(pos(*lo) && pos(*hi) && lo < hi) {
                    bad(format!(
                        "range {lo}:{hi} is not an increasing pair of positive numbers"
                    ))
                } else if !(pos(*tol) && pos(*coarse)) {
                    bad(format!(
                        "tolerance {tol} and spacing {coarse} must be positive"
                    ))
                } else {
                    Ok(())
                }
            }
            _ => Ok(()),
        }
    }
}

/// The finest tolerance a search over `[lo, hi]` can honour: a few units in the last place
/// of its ends. A golden-section bracket narrower than that stops shrinking (its points
/// round onto each other), so a smaller tolerance would loop for ever.
pub fn resolvable(lo: f64, hi: f64) -> f64 {
    16.0 * f64::EPSILON * lo.abs().max(hi.abs())
}

/// Most golden-section steps: each shrinks the bracket by 0.618, so 200 steps take any
/// bracket below the resolution of `f64`.
const MAX_GOLDEN_STEPS: usize = 200;

/// One evaluated point of a profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point {
    /// The scalar.
    pub value: f64,
    /// The maximised log-likelihood there.
    pub loglik: f64,
}

/// The outcome of a profile search.
#[derive(Debug, Clone)]
pub struct Profile<T> {
    /// The best value.
    pub best: f64,
    /// What the evaluation returned at the best value.
    pub best_result: T,
    /// Every evaluated point, sorted by value.
    pub points: Vec<Point>,
    /// Whether the best value is at (within the tolerance of) an end of the range.
    pub on_edge: bool,
    /// The range searched.
    pub range: (f64, f64),
}

/// Log-likelihood difference between a golden-section bracket's inner points below which the
/// refinement stops once the bracket is within the tolerance.
pub const LOGLIK_TOL: f64 = 0.005;

/// Golden-section steps past the tolerance at most (each shrinks the bracket by 0.618: 8
/// take it to 1/47 of the tolerance).
const POLISH_STEPS: usize = 8;

/// Local maxima of a scan refined by a continuous search, at most this many.
pub const REFINED_PEAKS: usize = 3;

/// A local maximum of the scan lower than the best by more than this (log-likelihood units)
/// is not refined: a peak between two scan points rises above its neighbours by far less
/// on the profiles seen (the preview's: by at most about 1 between points 0.02 s apart).
pub const REFINE_MARGIN: f64 = 2.0;

/// The scan points whose brackets a continuous search refines: the best, then the other
/// local maxima (ends included) within [`REFINE_MARGIN`] of it, best first, at most
/// [`REFINED_PEAKS`].
fn refine_order(lls: &[f64]) -> Vec<usize> {
    let n = lls.len();
    let ib = (0..n).fold(0, |b, i| if lls[i] > lls[b] { i } else { b });
    let mut peaks: Vec<usize> = (0..n)
        .filter(|&i| {
            i != ib
                && lls[i] >= lls[ib] - REFINE_MARGIN
                && (i == 0 || lls[i] >= lls[i - 1])
                && (i + 1 == n || lls[i] >= lls[i + 1])
                // Not a point of a flat stretch.
                && ((i > 0 && lls[i] > lls[i - 1]) || (i + 1 < n && lls[i] > lls[i + 1]))
        })
        .collect();
    peaks.sort_by(|&a, &b| lls[b].total_cmp(&lls[a]));
    std::iter::once(ib)
        .chain(peaks)
        .take(REFINED_PEAKS)
        .collect()
}

/// Maximises `eval(value) -> (loglik, result)` over the values `search` describes.
pub fn maximize<T, F>(search: &Search, mut eval: F) -> Result<Profile<T>, FitError>
where
    F: FnMut(f64) -> Result<(f64, T), FitError>,
{
    search.validate("search")?;
    let mut points: Vec<Point> = Vec::new();
    let mut best: Option<(f64, f64, T)> = None;
    let mut run = |v: f64,
                   points: &mut Vec<Point>,
                   best: &mut Option<(f64, f64, T)>|
     -> Result<f64, FitError> {
        if let Some(p) = points.iter().find(|p| p.value == v) {
            return Ok(p.loglik);
        }
        let (ll, r) = eval(v)?;
        points.push(Point {
            value: v,
            loglik: ll,
        });
        // Ties keep the earlier (for grids: smaller) value.
        if best.as_ref().is_none_or(|b| ll > b.1) {
            *best = Some((v, ll, r));
        }
        Ok(ll)
    };
    let (range, tol) = match search {
        Search::Fixed(v) => {
            run(*v, &mut points, &mut best)?;
            ((*v, *v), 0.0)
        }
        Search::Grid(vs) => {
            for &v in vs {
                run(v, &mut points, &mut best)?;
            }
            let lo = vs.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = vs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            ((lo, hi), 0.0)
        }
        Search::Continuous {
            lo,
            hi,
            tol,
            coarse,
        } => {
            let (lo, hi, tol) = (*lo, *hi, tol.max(resolvable(*lo, *hi)));
            let n = ((hi - lo) / coarse).ceil().max(1.0) as usize;
            let grid: Vec<f64> = (0..=n)
                .map(|i| {
                    if i == n {
                        hi
                    } else {
                        lo + (hi - lo) * i as f64 / n as f64
                    }
                })
                .collect();
            let mut lls = Vec::with_capacity(grid.len());
            for &v in &grid {
                lls.push(run(v, &mut points, &mut best)?);
            }
            // Golden-section search on the bracket around each of the best few local maxima
            // of the scan (the best first): on a rough profile the highest scan point need not
            // sit next to the highest peak, and a peak between two lower scan points can beat
            // it (issue 22: in 9 of 60 logs the fit at the true preview beat the one found
            // around the best scan point by up to 0.035).
            for ib in refine_order(&lls) {
                let (mut a, mut b) = (
                    grid[ib.saturating_sub(1)],
                    grid[(ib + 1).min(grid.len() - 1)],
                );
                let phi = 0.5 * (5f64.sqrt() - 1.0);
                let mut x1 = b - phi * (b - a);
                let mut x2 = a + phi * (b - a);
                let mut f1 = run(x1, &mut points, &mut best)?;
                let mut f2 = run(x2, &mut points, &mut best)?;
                let (mut steps, mut polish) = (0, 0);
                // Past the tolerance, a few more steps while the bracket's two inner points
                // still differ by more than `LOGLIK_TOL`: on a steep profile (the preview's
                // drops by 12 to 20 units over 0.03 s near the tires) a location within 0.02 s
                // of the maximum can lie 0.03 below it.
                while steps < MAX_GOLDEN_STEPS
                    && (b - a > tol || ((f1 - f2).abs() > LOGLIK_TOL && polish < POLISH_STEPS))
                {
                    steps += 1;
                    if b - a <= tol {
                        polish += 1;
                    }
                    if f1 >= f2 {
                        b = x2;
                        x2 = x1;
                        f2 = f1;
                        x1 = b - phi * (b - a);
                        f1 = run(x1, &mut points, &mut best)?;
                    } else {
                        a = x1;
                        x1 = x2;
                        f1 = f2;
                        x2 = a + phi * (b - a);
                        f2 = run(x2, &mut points, &mut best)?;
                    }
                }
            }
            ((lo, hi), tol)
        }
    };
    let (bv, _, br) = best.expect("at least one point is evaluated");
    points.sort_by(|p, q| p.value.total_cmp(&q.value));
    let on_edge = !matches!(search, Search::Fixed(_))
        && (bv - range.0 <= tol.max(1e-12 * range.0.abs())
            || range.1 - bv <= tol.max(1e-12 * range.1.abs()));
    Ok(Profile {
        best: bv,
        best_result: br,
        points,
        on_edge,
        range,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn continuous_search_finds_interior_maximum() {
        let mut calls = 0;
        let p = maximize(&Search::continuous(0.2, 3.0, 0.01), |x| {
            calls += 1;
            Ok((-(x - 1.337f64).powi(2), ()))
        })
        .unwrap();
        assert!((p.best - 1.337).abs() < 0.01, "{}", p.best);
        assert!(!p.on_edge);
        assert!(calls < 35, "{calls} evaluations");
    }

    #[test]
    fn a_higher_peak_between_lower_scan_points_is_found() {
        // A broad peak at a scan point (1.0, log-likelihood 0) and a narrow higher one at
        // 2.08 (0.5) whose nearest scan point (2.0) is lower than 0: refining only the best
        // scan point's bracket returned 1.0.
        let f = |x: f64| (-3.0 * (x - 1.0).powi(2)).max(0.5 - 200.0 * (x - 2.08).powi(2));
        let s = Search::Continuous {
            lo: 0.2,
            hi: 3.0,
            tol: 0.005,
            coarse: 0.2,
        };
        let p = maximize(&s, |x| Ok((f(x), ()))).unwrap();
        assert!((p.best - 2.08).abs() < 0.005, "{}", p.best);
        // A flat profile refines once.
        let mut calls = 0;
        maximize(&s, |_| {
            calls += 1;
            Ok((1.0, ()))
        })
        .unwrap();
        assert!(calls < 30, "{calls} evaluations");
    }

    #[test]
    fn a_tolerance_below_floating_point_resolution_ends() {
        // `--search-tol 1e-16` over 0.2:3.0 never ended: the golden-section bracket stops
        // shrinking at a few ulps of 3.0 while its width stays above the tolerance.
        for s in [
            Search::continuous(0.2, 3.0, 1e-16),
            Search::Continuous {
                lo: 0.2,
                hi: 3.0,
                tol: 1e-300,
                coarse: 0.2,
            },
        ] {
            let mut calls = 0;
            let p = maximize(&s, |x| {
                calls += 1;
                Ok((-(x - 1.337f64).powi(2), ()))
            })
            .unwrap();
            assert!((p.best - 1.337).abs() < 1e-6, "{}", p.best);
            assert!(calls < 100, "{calls} evaluations");
        }
    }

    #[test]
    fn maximum_at_the_end_is_flagged() {
        let p = maximize(&Search::continuous(0.2, 3.0, 0.01), |x| Ok((x, ()))).unwrap();
        assert!(p.on_edge);
        assert!((p.best - 3.0).abs() < 0.01);
        let g = maximize(&Search::paper_previews(), |x| Ok((x, x * 2.0))).unwrap();
        assert_eq!(g.best, 1.2);
        assert_eq!(g.best_result, 2.4);
        assert!(g.on_edge);
        let g = maximize(&Search::paper_previews(), |x| Ok((-(x - 0.8f64).abs(), ()))).unwrap();
        assert_eq!(g.best, 0.8);
        assert!(!g.on_edge);
    }

    #[test]
    fn bad_searches_are_rejected() {
        assert!(maximize(&Search::Grid(vec![]), |x| Ok((x, ()))).is_err());
        assert!(maximize(&Search::continuous(3.0, 0.2, 0.01), |x| Ok((x, ()))).is_err());
        assert!(maximize(&Search::Fixed(-1.0), |x| Ok((x, ()))).is_err());
    }
}
