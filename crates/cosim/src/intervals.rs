//! 95 % intervals for the event figures of a population: a share of drivers (Wilson score
//! interval) and a rate per vehicle-km (exact Poisson interval on the count, divided by the
//! exposure). Two models whose intervals do not overlap differ; overlapping intervals say the
//! population was too small to tell them apart.

use serde::{Deserialize, Serialize};

/// The normal quantile of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of `k` successes out of `n` (95 %); `None` when `n` is 0.
pub fn wilson(k: u64, n: u64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let (k, n) = (k.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// Exact (Garwood) 95 % interval of a Poisson mean from one observed count `k`: the lower
/// end solves P(X >= k) = 2.5 %, the upper P(X <= k) = 2.5 %.
pub fn poisson(k: u64) -> (f64, f64) {
    let lower = if k == 0 {
        0.0
    } else {
        solve(|m| 1.0 - poisson_cdf(k - 1, m), k as f64)
    };
    let upper = solve(|m| poisson_cdf(k, m), k as f64);
    (lower, upper)
}

/// The mean `m` at which `f(m)` (monotone in m) is 2.5 %, by bisection.
fn solve(f: impl Fn(f64) -> f64, k: f64) -> f64 {
    let increasing = f(k + 1.0) > f(k * 0.5);
    let (mut lo, mut hi) = (0.0_f64, 10.0 + 2.0 * k);
    while (f(hi) > 0.025) != increasing {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if (f(mid) < 0.025) == increasing {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// P(X <= k) for X ~ Poisson(m): the upper regularised incomplete gamma Q(k + 1, m).
fn poisson_cdf(k: u64, m: f64) -> f64 {
    if m <= 0.0 {
        return 1.0;
    }
    gamma_q(k as f64 + 1.0, m)
}

/// Upper regularised incomplete gamma function Q(a, x) (series below a + 1, continued
/// fraction above; Numerical Recipes' `gammq`).
fn gamma_q(a: f64, x: f64) -> f64 {
    let ln_prefix = -x + a * x.ln() - libm::lgamma(a);
    if x < a + 1.0 {
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..100_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * ln_prefix.exp()
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..100_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ln_prefix.exp() * h
    }
}

/// One kind of event over a population: how many drivers had it (a share, Wilson interval)
/// and how often it happened per vehicle-km driven (exact Poisson interval).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRate {
    /// The event (`collisions_vehicle`, `road_departures`, ...).
    pub event: String,
    /// Drivers (without error) that had it at least once.
    pub drivers_with: u64,
    /// Drivers without error: the share's denominator.
    pub drivers: u64,
    /// `drivers_with / drivers`; `None` over nobody.
    pub share: Option<f64>,
    /// 95 % Wilson interval of the share.
    pub share_interval: Option<(f64, f64)>,
    /// Events counted.
    pub count: u64,
    /// Vehicle-km driven by those drivers: the rate's exposure.
    pub vehicle_km: f64,
    /// `count / vehicle_km`; `None` when nobody drove.
    pub per_vehicle_km: Option<f64>,
    /// 95 % exact Poisson interval of the rate.
    pub per_vehicle_km_interval: Option<(f64, f64)>,
}

impl EventRate {
    /// The figures of an event with `drivers_with` of `drivers` drivers and `count` events over
    /// `vehicle_km`.
    pub fn new(event: &str, drivers_with: u64, drivers: u64, count: u64, vehicle_km: f64) -> Self {
        let share = (drivers > 0).then(|| drivers_with as f64 / drivers as f64);
        let exposed = vehicle_km > 0.0 && vehicle_km.is_finite();
        let (lo, hi) = poisson(count);
        Self {
            event: event.into(),
            drivers_with,
            drivers,
            share,
            share_interval: wilson(drivers_with, drivers),
            count,
            vehicle_km,
            per_vehicle_km: exposed.then(|| count as f64 / vehicle_km),
            per_vehicle_km_interval: exposed.then(|| (lo / vehicle_km, hi / vehicle_km)),
        }
    }

    /// `12.5 % [5.1, 27.4]` and `0.31 [0.12, 0.65] /veh-km`, or empty over nobody.
    pub fn share_text(&self) -> String {
        match (self.share, self.share_interval) {
            (Some(p), Some((lo, hi))) => {
                format!("{:.1} % [{:.1}, {:.1}]", 100.0 * p, 100.0 * lo, 100.0 * hi)
            }
            _ => String::new(),
        }
    }

    /// The rate per vehicle-km with its interval, or empty when nobody drove.
    pub fn rate_text(&self) -> String {
        match (self.per_vehicle_km, self.per_vehicle_km_interval) {
            (Some(r), Some((lo, hi))) => format!("{} [{}, {}]", sig(r), sig(lo), sig(hi)),
            _ => String::new(),
        }
    }
}

/// Three significant digits.
fn sig(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.digits$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // Newcombe (1998), table I: 81 of 263 -> 0.2553 to 0.3662; 0 of 10 -> 0 to 0.2775.
        let (lo, hi) = wilson(81, 263).unwrap();
        assert!(
            (lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 10).unwrap();
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 5e-4, "{hi}");
        assert_eq!(wilson(0, 0), None);
    }

    #[test]
    fn poisson_matches_garwood_tables() {
        // Garwood's exact 95 % limits: 0 -> [0, 3.689]; 1 -> [0.0253, 5.572]; 10 -> [4.795, 18.39].
        let (lo, hi) = poisson(0);
        assert!(lo == 0.0 && (hi - 3.689).abs() < 1e-3, "{hi}");
        let (lo, hi) = poisson(1);
        assert!(
            (lo - 0.0253).abs() < 1e-4 && (hi - 5.572).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = poisson(10);
        assert!(
            (lo - 4.795).abs() < 1e-3 && (hi - 18.39).abs() < 1e-2,
            "{lo} {hi}"
        );
        let (lo, hi) = poisson(1000);
        assert!(
            lo < 1000.0 && hi > 1000.0 && (hi - lo - 124.0).abs() < 2.0,
            "{lo} {hi}"
        );
    }

    #[test]
    fn over_nobody_is_empty() {
        let e = EventRate::new("road_departures", 0, 0, 0, 0.0);
        assert_eq!((e.share, e.per_vehicle_km), (None, None));
        assert_eq!(
            (e.share_text(), e.rate_text()),
            (String::new(), String::new())
        );
        let e = EventRate::new("road_departures", 1, 4, 3, 2.0);
        assert_eq!(e.share, Some(0.25));
        assert_eq!(e.per_vehicle_km, Some(1.5));
    }
}
