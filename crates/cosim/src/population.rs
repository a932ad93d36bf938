//! Driver populations: the `paper` distribution and parameter sets fitted elsewhere.
//!
//! ## The `paper` distribution
//! Table 1 of the paper gives, for 76 fitted drivers, the 5 %, 50 % and 95 % quantiles of each
//! weight. We sample each weight independently (the paper gives no correlations) by its
//! quantile function `Q(u)`, `u` uniform, built to pass through all three quantiles exactly:
//!
//! - All three quantiles positive (A, E): a two-piece log-normal,
//!   `Q(u) = q50 * exp(z(u) * s)` with `z = Phi^-1(u)`, `s = ln(q50 / q05) / 1.645` for
//!   `u < 0.5` and `s = ln(q95 / q50) / 1.645` above; so `Q(0.05) = q05`, `Q(0.5) = q50`,
//!   `Q(0.95) = q95`.
//! - A 5 % quantile of 0 (B, D) implies a point mass at 0. With 76 fits and the usual linear
//!   interpolation between order statistics, the 5 % quantile sits at rank 0.05 * 75 = 3.75,
//!   between the 4th and 5th smallest fits; it is 0.000 only if at least 5 of the 76 fits are
//!   0, so the mass is `p0 = 5/76` (the smallest consistent with the table). Above it, a
//!   log-normal whose quantiles put the overall 50 % and 95 % quantiles where the table does:
//!   `G(x) = (F(x) - p0) / (1 - p0)`.
//! - A median of 0 (C) likewise implies at least 39 of 76 fits at 0 (rank 37.5): `p0 = 39/76`.
//!   Only one positive quantile is left (95 %), so the positive part is exponential with the
//!   rate that puts the 95 % quantile at 0.025.
//!
//! ## The `human` distribution (for `path` drivers, weights A..F)
//! A and D as the paper's Table 1 above; E as Table 1 times [`HUMAN_E_SCALE`] (a quarter: with
//! Table 1's E a driver drifts about 0.4 m out of every bend). C as Table 1 plus [`HUMAN_C_FLOOR`]: a driver
//! among other road users needs some wish for its target speed, or a car it slowed down for
//! would leave it slow for good (with C = 0, the paper's median, nothing but D holds a speed).
//! B is log-normal with the median and 95 % quantile of [`HUMAN_B`]; F is `phi * max(D, 0.5)`
//! with `phi` log-normal by [`HUMAN_F`] ([`human_f`]: what makes a driver brake is F relative
//! to its braking cost D). Both are calibrated by `riskfield calibrate` (see docs/src/population.md): B to
//! the paper's share of trials touching a tire, `phi` to human car-following time gaps.
//!
//! ## Fitted parameters from a file
//! A CSV with columns `A,B,C,D,E` and optionally `F` (header required; other columns ignored)
//! or a JSON file: a `riskfield fit` result (its `segments`, or the fit itself), or an array
//! (or an object holding one) of objects with `A`..`E` (and `F`) keys or a `params` array of
//! five or six numbers. A weight a fit left unidentified (`null`) is driven at the median
//! driver's value ([`unidentified_weight`]). Drivers are drawn from
//! the rows uniformly with replacement, seeded.

use crate::CosimError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use std::path::Path;

#[allow(clippy::excessive_precision)]
/// Inverse of the standard normal CDF (Acklam's approximation refined by one Halley step;
/// about 1e-15 relative error).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "probability {p} outside (0, 1)");
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let plow = 0.02425;
    let x = if p < plow {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - plow {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // Halley refinement with the exact CDF.
    let e = 0.5 * libm::erfc(-x / std::f64::consts::SQRT_2) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// The 95 % point of the standard normal (`Phi^-1(0.95)`).
fn z95() -> f64 {
    inverse_normal_cdf(0.95)
}

/// The distribution of one weight, given by its quantile function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeightDistribution {
    /// Two-piece log-normal through three positive quantiles.
    TwoPieceLogNormal {
        /// 5 % quantile.
        q05: f64,
        /// Median.
        q50: f64,
        /// 95 % quantile.
        q95: f64,
    },
    /// Mass `p0` at zero, log-normal `exp(mu + sigma z)` above.
    ZeroOrLogNormal {
        /// Point mass at 0.
        p0: f64,
        /// Log-scale location of the positive part.
        mu: f64,
        /// Log-scale spread of the positive part.
        sigma: f64,
    },
    /// Mass `p0` at zero, exponential with `rate` above.
    ZeroOrExponential {
        /// Point mass at 0.
        p0: f64,
        /// Rate of the positive part (1/unit).
        rate: f64,
    },
    /// A zero-or-exponential distribution plus a constant.
    ShiftedZeroOrExponential {
        /// Added to every draw.
        shift: f64,
        /// Point mass at 0 (of the unshifted part).
        p0: f64,
        /// Rate of the positive part (1/unit).
        rate: f64,
    },
}

impl WeightDistribution {
    /// Mass `p0` at 0, then a log-normal that puts the overall median at `q50` and the
    /// overall 95 % quantile at `q95`.
    pub fn zero_or_lognormal(p0: f64, q50: f64, q95: f64) -> Self {
        let g50 = inverse_normal_cdf((0.5 - p0) / (1.0 - p0));
        let g95 = inverse_normal_cdf((0.95 - p0) / (1.0 - p0));
        let sigma = (q95.ln() - q50.ln()) / (g95 - g50);
        let mu = q50.ln() - sigma * g50;
        Self::ZeroOrLogNormal { p0, mu, sigma }
    }

    /// Mass `p0` at 0, then an exponential that puts the overall 95 % quantile at `q95`.
    pub fn zero_or_exponential(p0: f64, q95: f64) -> Self {
        let g = (0.95 - p0) / (1.0 - p0);
        Self::ZeroOrExponential {
            p0,
            rate: -(1.0 - g).ln() / q95,
        }
    }

    /// The quantile function.
    pub fn quantile(&self, u: f64) -> f64 {
        let u = u.clamp(1e-300, 1.0 - 1e-16);
        match *self {
            Self::TwoPieceLogNormal { q05, q50, q95 } => {
                let z = inverse_normal_cdf(u);
                let s = if z < 0.0 {
                    (q50 / q05).ln()
                } else {
                    (q95 / q50).ln()
                } / z95();
                q50 * (z * s).exp()
            }
            Self::ZeroOrLogNormal { p0, mu, sigma } => {
                if u <= p0 {
                    0.0
                } else {
                    let g = ((u - p0) / (1.0 - p0)).clamp(1e-300, 1.0 - 1e-16);
                    (mu + sigma * inverse_normal_cdf(g)).exp()
                }
            }
            Self::ShiftedZeroOrExponential { shift, p0, rate } => {
                shift + Self::ZeroOrExponential { p0, rate }.quantile(u)
            }
            Self::ZeroOrExponential { p0, rate } => {
                if u <= p0 {
                    0.0
                } else {
                    let g = ((u - p0) / (1.0 - p0)).min(1.0 - 1e-16);
                    -(1.0 - g).ln() / rate
                }
            }
        }
    }
}

/// Table 1 of the paper: 5 %, 50 %, 95 % quantiles of A..E over 76 fits.
pub const PAPER_TABLE1: [[f64; 3]; 5] = [
    [0.248, 0.544, 0.939],
    [0.0, 16.349, 110.864],
    [0.0, 0.0, 0.025],
    [0.0, 1.416, 11.827],
    [14.233, 40.782, 99.543],
];

/// The `paper` distribution of A..E (see the module documentation).
pub fn paper_distribution() -> [WeightDistribution; 5] {
    let t = PAPER_TABLE1;
    let p_5pct_zero = 5.0 / 76.0;
    let p_median_zero = 39.0 / 76.0;
    [
        WeightDistribution::TwoPieceLogNormal {
            q05: t[0][0],
            q50: t[0][1],
            q95: t[0][2],
        },
        WeightDistribution::zero_or_lognormal(p_5pct_zero, t[1][1], t[1][2]),
        WeightDistribution::zero_or_exponential(p_median_zero, t[2][2]),
        WeightDistribution::zero_or_lognormal(p_5pct_zero, t[3][1], t[3][2]),
        WeightDistribution::TwoPieceLogNormal {
            q05: t[4][0],
            q50: t[4][1],
            q95: t[4][2],
        },
    ]
}

/// Median and 95 % quantile of the `human` distribution's B (see `riskfield calibrate`: with a
/// median of 50, 10.0 % of whole-course trials on the night course touch a tire, the paper's
/// humans 2 of 19; 35 gave 17.5 % once E was a quarter of Table 1's).
pub const HUMAN_B: (f64, f64) = (50.0, 200.0);

/// Median and 95 % quantile of the `human` distribution's F per unit of D (`phi`, see
/// [`human_f`] and `riskfield calibrate`: a median of 10 follows a 10 m/s leader at a median
/// time gap of 1.53 s, human-like; 0.6 tailgated at 0.42 s once C's floor was 0.2).
pub const HUMAN_F: (f64, f64) = (10.0, 30.0);

/// D below this counts as this when F is scaled by D.
pub const HUMAN_D_FLOOR: f64 = 0.5;

/// A `human` driver's F from its road-user aversion `phi` and its D: braking costs
/// `D u1^2`, so what makes a driver brake for a leader is F relative to D. (Drawn
/// independently, Table 1's D, whose tail reaches 70, gives drivers for whom no F of the
/// others' size is worth braking for.)
pub fn human_f(phi: f64, d: f64) -> f64 {
    phi * d.max(HUMAN_D_FLOOR)
}

/// Added to Table 1's C in the `human` distribution. With the earlier 0.02 a driver slowed
/// to 10 m/s took minutes to get back to a 20 m/s target (it never reached 19 m/s within
/// 150 s; `riskfield simulate` on a straight, median `human` A, D, E, F under `path`); with
/// 0.2 it reaches 19 m/s in about 25 s (a mean 0.36 m/s^2) and then holds 19.7 m/s, without
/// a change of its lane keeping (SDLP 0.23 m either way).
pub const HUMAN_C_FLOOR: f64 = 0.2;

/// Multiplies Table 1's E in the `human` distribution. `E u2^2` costs the turn rate itself, so
/// a driver following a bend of curvature `kappa` at the turn rate `v kappa` it needs pays
/// `E (v kappa)^2` and settles where the lane term's pull balances it: about
/// `n = 2 E kappa / (A delta_p^2)` outside the lane's centre (from the first-order condition
/// of `A n'^2 + E u2^2`, `n'` the preview's offset; independent of the speed). With Table 1's
/// medians (A 0.544, E 40.782, 1.2 s) that is 0.42 m on a bend of 250 m radius: measured in
/// the model engine on the night course's right lane at 25 m/s, the median `path` driver sat
/// 0.33-0.49 m outside the centre on bends and had a corner outside its 3 m lane 17-23 % of
/// the time. People do not drift out of bends (if anything they cut them). With a quarter of
/// E the drift is 0.0-0.14 m, the lateral position's deviation on the straights 0.20-0.26 m,
/// within the 0.15-0.35 m SDLP of attentive drivers (docs/src/population.md).
pub const HUMAN_E_SCALE: f64 = 0.25;

/// The `human` population's median weights A..F: Table 1's A and D, B and `phi` at their
/// medians ([`HUMAN_B`], [`HUMAN_F`]), C at [`HUMAN_C_FLOOR`], E times [`HUMAN_E_SCALE`].
pub fn human_median() -> [f64; 6] {
    let t = PAPER_TABLE1;
    let d = t[3][1];
    [
        t[0][1],
        HUMAN_B.0,
        HUMAN_C_FLOOR,
        d,
        HUMAN_E_SCALE * t[4][1],
        human_f(HUMAN_F.0, d),
    ]
}

/// The `human` distribution of A..F with the given (median, 95 %) of B and F.
pub fn human_distribution_with(b: (f64, f64), f: (f64, f64)) -> Vec<WeightDistribution> {
    let p = paper_distribution();
    vec![
        p[0],
        WeightDistribution::zero_or_lognormal(0.0, b.0, b.1),
        match p[2] {
            WeightDistribution::ZeroOrExponential { p0, rate } => {
                WeightDistribution::ShiftedZeroOrExponential {
                    shift: HUMAN_C_FLOOR,
                    p0,
                    rate,
                }
            }
            other => other,
        },
        p[3],
        match p[4] {
            WeightDistribution::TwoPieceLogNormal { q05, q50, q95 } => {
                WeightDistribution::TwoPieceLogNormal {
                    q05: HUMAN_E_SCALE * q05,
                    q50: HUMAN_E_SCALE * q50,
                    q95: HUMAN_E_SCALE * q95,
                }
            }
            other => other,
        },
        WeightDistribution::zero_or_lognormal(0.0, f.0, f.1),
    ]
}

/// Mean, standard deviation and bounds of the `human` population's speed factors
/// ([`human_speed_factors`]): SUMO's default for passenger cars is a normal speed factor of
/// mean 1 and deviation 0.1 (`speedFactor="normc(1,0.1,0.2,2)"`, see SUMO's documentation,
/// *Simulation/VehicleSpeed*: free vehicles drive `min(maxSpeed, speedFactor * speedLimit)`);
/// we cut it at two deviations, 0.8..1.2, where SUMO cuts at 0.2..2 (a driver at a fifth or
/// twice the limit is no driver of an ordinary road).
pub const HUMAN_SPEED_FACTOR: (f64, f64, f64, f64) = (1.0, 0.1, 0.8, 1.2);

/// Seed offset of the speed factors' stream (mixed with the population's seed), apart from
/// the weights' stream so that the weights drawn for a seed stay as they were.
const SPEED_FACTOR_STREAM: u64 = 0x5fac_7041;

/// The speed factors of `n` drivers of the `human` population, deterministically for a seed
/// (driver `i`'s is the `i`-th): normal by [`HUMAN_SPEED_FACTOR`], clipped to its bounds. A
/// `path` driver's desired speed is its lane's speed limit times its factor.
pub fn human_speed_factors(n: usize, seed: u64) -> Vec<f64> {
    let (mean, sd, lo, hi) = HUMAN_SPEED_FACTOR;
    let mut rng = ChaCha8Rng::seed_from_u64(crate::setup::mix_seed(seed, SPEED_FACTOR_STREAM));
    (0..n)
        .map(|_| {
            let u: f64 = (rng.gen::<u64>() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
                + 0.5 / (1u64 << 53) as f64;
            (mean + sd * inverse_normal_cdf(u)).clamp(lo, hi)
        })
        .collect()
}

/// Where a population's parameters come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Population {
    /// Independent weights, each by its distribution.
    Independent(Vec<WeightDistribution>),
    /// The `human` population: A..E independent, the sixth draw is `phi` and
    /// `F = human_f(phi, D)`.
    Human(Vec<WeightDistribution>),
    /// Rows of weights drawn uniformly with replacement.
    Rows(Vec<Vec<f64>>),
}

impl Population {
    /// The paper's Table 1 population (A..E).
    pub fn paper() -> Self {
        Self::Independent(paper_distribution().to_vec())
    }

    /// The `human` population (A..F, for `path` drivers).
    pub fn human() -> Self {
        Self::Human(human_distribution_with(HUMAN_B, HUMAN_F))
    }

    /// `paper`, `human` or a file of parameter rows.
    pub fn named(name: &str) -> Result<Self, CosimError> {
        match name {
            "paper" => Ok(Self::paper()),
            "human" => Ok(Self::human()),
            file => Self::from_file(Path::new(file)),
        }
    }

    /// Number of weights of each sampled driver.
    pub fn weights(&self) -> usize {
        match self {
            Self::Independent(d) | Self::Human(d) => d.len(),
            Self::Rows(r) => r.first().map_or(0, Vec::len),
        }
    }

    /// Draws `n` parameter sets, deterministically for a seed.
    pub fn sample(&self, n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| match self {
                Self::Independent(d) | Self::Human(d) => {
                    let mut w: Vec<f64> = d
                        .iter()
                        .map(|dist| {
                            // Open interval (0, 1).
                            let u: f64 = (rng.gen::<u64>() >> 11) as f64
                                * (1.0 / (1u64 << 53) as f64)
                                + 0.5 / (1u64 << 53) as f64;
                            dist.quantile(u)
                        })
                        .collect();
                    if let (Self::Human(_), 6) = (self, w.len()) {
                        w[5] = human_f(w[5], w[3]);
                    }
                    w
                }
                Self::Rows(rows) => rows[rng.gen_range(0..rows.len())].clone(),
            })
            .collect()
    }

    /// Reads fitted parameters from a CSV (`A,B,C,D,E` columns) or JSON file.
    pub fn from_file(path: &Path) -> Result<Self, CosimError> {
        let rows = read_param_rows(path)?;
        Ok(Self::Rows(rows.into_iter().map(|r| r.1).collect()))
    }
}

/// One parameter row: an optional driver id and the weights A..E (and F).
pub type ParamRow = (Option<String>, Vec<f64>);

/// Longest driver id. An id names files (`drivers/ID.json`, a run folder `solo-ID`, their
/// temporary siblings), and most file systems allow 255 bytes per name.
pub const MAX_DRIVER_ID: usize = 128;

/// The value a weight left `null` by a fit (not identified by its data) is driven at: the
/// median driver's. For a model of A..E (`paper`) the paper's Table 1 medians (A 0.544,
/// B 16.349, C 0, D 1.416, E 40.782); for A..F (`path`) the `human` population's median driver
/// (A 0.544, B 50, C 0.2, D 1.416, E 40.782 x [`HUMAN_E_SCALE`], F = 10 max(D, 0.5) with
/// the row's own D when it has one).
pub fn unidentified_weight(k: usize, n_weights: usize, d: f64) -> f64 {
    let paper = [0.544, 16.349, 0.0, 1.416, 40.782];
    if n_weights == 5 {
        return paper[k];
    }
    match k {
        1 => HUMAN_B.0,
        2 => HUMAN_C_FLOOR,
        4 => HUMAN_E_SCALE * paper[4],
        5 => human_f(HUMAN_F.0, if d.is_finite() { d } else { paper[3] }),
        _ => paper[k],
    }
}

/// Checks a driver id: 1 to [`MAX_DRIVER_ID`] letters, digits, '-', '_' or '.', so that it
/// is a safe file name everywhere it is used; the error says what is wrong.
pub fn check_driver_id(id: &str) -> Result<(), String> {
    if id.is_empty()
        || !id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        || id == "."
        || id == ".."
    {
        return Err(format!(
            "driver id {:?}: use letters, digits, '-', '_' or '.'",
            crate::cap(id)
        ));
    }
    if id.len() > MAX_DRIVER_ID {
        return Err(format!(
            "driver id \"{}...\" has {} characters, at most {MAX_DRIVER_ID} are allowed",
            &id[..16],
            id.len()
        ));
    }
    Ok(())
}

const NAMES: [&str; 6] = ["A", "B", "C", "D", "E", "F"];

/// Reads parameter rows from CSV or JSON: `(optional id, [A..E(, F)])`. Every value must be a
/// finite non-negative number, and every row has F or none does; errors name the file and
/// the line (CSV) or entry (JSON).
pub fn read_param_rows(path: &Path) -> Result<Vec<ParamRow>, CosimError> {
    // Streamed through the guard: a NUL byte (`/dev/zero`) or more than MAX_TEXT bytes ends
    // the read at once; not UTF-8: the line of the first bad byte, like every other fault.
    use riskfield_model::guard::{read_text, TextError, MAX_TEXT};
    let text = read_text(path, MAX_TEXT).map_err(|e| match e {
        TextError::Io(e) => crate::io_err(path, e),
        TextError::At { line, message, .. } => CosimError::Parse {
            path: path.to_owned(),
            line,
            message,
        },
    })?;
    parse_param_rows(&text, path)
}

/// [`read_param_rows`] on the text of a file (named `path` in errors; a `.json` extension or
/// text starting with `[` or `{` is JSON, anything else CSV).
pub fn parse_param_rows(text: &str, path: &Path) -> Result<Vec<ParamRow>, CosimError> {
    // A UTF-8 byte-order mark is skipped, in JSON as in CSV.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let bad = |line: usize, message: String| CosimError::Parse {
        path: path.to_owned(),
        line,
        message,
    };
    let check = |line: usize, v: Vec<f64>| -> Result<Vec<f64>, CosimError> {
        for (k, x) in v.iter().enumerate() {
            if !x.is_finite() || *x < 0.0 {
                return Err(bad(
                    line,
                    format!("weight {} = {x} must be a finite number >= 0", NAMES[k]),
                ));
            }
        }
        Ok(v)
    };
    let is_json = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        || text.trim_start().starts_with(['[', '{']);
    let mut out = Vec::new();
    if is_json {
        let v: Value =
            serde_json::from_str(text).map_err(|e| bad(e.line(), format!("invalid JSON: {e}")))?;
        riskfield_model::json::check_unique_keys(text).map_err(|(line, m)| bad(line, m))?;
        let has_weights = |o: &Value| {
            o.as_object().is_some_and(|m| {
                m.keys().any(|k| k.eq_ignore_ascii_case("a")) || m.contains_key("params")
            })
        };
        let list = match &v {
            Value::Array(a) => a.clone(),
            // A fit JSON (riskfield fit): its segments, or the fit itself.
            Value::Object(o) => match o.get("segments").and_then(Value::as_array) {
                Some(segs) if segs.iter().any(has_weights) => segs.clone(),
                _ if has_weights(&v) => vec![v.clone()],
                _ => o
                    .values()
                    .find_map(|x| {
                        x.as_array()
                            .filter(|a| !a.is_empty() && a.iter().all(has_weights))
                            .cloned()
                    })
                    .ok_or_else(|| {
                        bad(
                            1,
                            "expected parameter objects (A..E keys or a params array)".into(),
                        )
                    })?,
            },
            _ => {
                return Err(bad(
                    1,
                    "expected parameter objects (A..E keys or a params array)".into(),
                ))
            }
        };
        // A weight a fit could not identify is `null`: it is driven at the median driver's
        // value ([`unidentified_weight`]), so that every fitted driver (a CommonRoad or NGSIM
        // fit's B is always null) is in the population.
        let six = list.iter().any(|item| {
            item.as_object()
                .is_some_and(|o| o.keys().any(|k| k.eq_ignore_ascii_case("F")))
        });
        for (i, item) in list.iter().enumerate() {
            let entry = || format!("entry {i}");
            let get = |k: &str| -> Option<f64> {
                let o = item.as_object()?;
                o.iter()
                    .find(|(key, _)| key.eq_ignore_ascii_case(k))
                    .and_then(|(_, v)| v.as_f64())
            };
            let p = if let Some(a) = item.get("params").and_then(Value::as_array) {
                if a.len() != 5 && a.len() != 6 {
                    return Err(bad(
                        1,
                        format!(
                            "{}: params has {} values, expected 5 (A..E) or 6 (A..F)",
                            entry(),
                            a.len()
                        ),
                    ));
                }
                let mut p = vec![0.0; a.len()];
                for k in 0..a.len() {
                    p[k] = a[k].as_f64().ok_or_else(|| {
                        bad(1, format!("{}: params[{k}] is not a number", entry()))
                    })?;
                }
                p
            } else {
                let is_null = |k: &str| {
                    item.as_object()
                        .and_then(|o| o.iter().find(|(key, _)| key.eq_ignore_ascii_case(k)))
                        .is_some_and(|(_, v)| v.is_null())
                };
                let n = if six { 6 } else { 5 };
                let mut p = vec![0.0; n];
                for (k, name) in NAMES[..n].iter().enumerate() {
                    p[k] = match get(name) {
                        Some(x) => x,
                        None if is_null(name) => f64::NAN,
                        None => return Err(bad(1, format!("{}: no number for {name}", entry()))),
                    };
                }
                for k in 0..n {
                    if p[k].is_nan() {
                        p[k] = unidentified_weight(k, n, p[3]);
                    }
                }
                p
            };
            let id = item.get("id").and_then(|v| {
                v.as_str()
                    .map(str::to_owned)
                    .or_else(|| v.as_u64().map(|n| n.to_string()))
            });
            if let Some(id) = &id {
                check_driver_id(id).map_err(|m| bad(1, format!("{}: {m}", entry())))?;
            }
            out.push((id, check(1, p)?));
        }
    } else {
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let headers = rdr
            .headers()
            .map_err(|e| bad(1, format!("bad CSV header: {e}")))?
            .clone();
        let col = |name: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(name));
        for name in NAMES.iter().chain(&["id"]) {
            if headers
                .iter()
                .filter(|h| h.eq_ignore_ascii_case(name))
                .count()
                > 1
            {
                return Err(bad(1, format!("column {name} appears twice in the header")));
            }
        }
        let mut idx = Vec::new();
        for name in &NAMES[..5] {
            idx.push(col(name).ok_or_else(|| {
                bad(
                    1,
                    format!("no column {name} in the header (need A,B,C,D,E and optionally F)"),
                )
            })?);
        }
        if let Some(f) = col("F") {
            idx.push(f);
        }
        let id_col = col("id");
        for rec in rdr.records() {
            let rec = rec.map_err(|e| {
                bad(
                    e.position().map_or(0, |p| p.line() as usize),
                    format!("bad CSV record: {e}"),
                )
            })?;
            let line = rec.position().map_or(0, |p| p.line() as usize);
            let mut p = vec![0.0; idx.len()];
            for k in 0..idx.len() {
                let s = rec.get(idx[k]).unwrap_or("");
                p[k] = s.parse().map_err(|_| {
                    bad(
                        line,
                        format!(
                            "column {}: {s:?} is not a number",
                            headers.get(idx[k]).unwrap_or("?")
                        ),
                    )
                })?;
            }
            let id = id_col.and_then(|c| rec.get(c)).map(str::to_owned);
            if let Some(id) = &id {
                check_driver_id(id).map_err(|m| bad(line, m))?;
            }
            out.push((id, check(line, p)?));
        }
    }
    if out.is_empty() {
        return Err(bad(1, "no parameter rows".into()));
    }
    if let Some((i, r)) = out
        .iter()
        .enumerate()
        .find(|(_, r)| r.1.len() != out[0].1.len())
    {
        return Err(bad(1, format!("entry {i} ({}) has {} weights, entry 0 has {}: give F for every driver or for none", r.0.clone().unwrap_or_default(), r.1.len(), out[0].1.len())));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_speed_factors_are_normal_and_clipped() {
        let f = human_speed_factors(4000, 9);
        assert_eq!(f, human_speed_factors(4000, 9), "seeded");
        assert_ne!(f[..10], human_speed_factors(10, 10)[..]);
        assert!(f.iter().all(|x| (0.8..=1.2).contains(x)));
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        let sd = (f.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / f.len() as f64).sqrt();
        assert!((mean - 1.0).abs() < 0.006, "{mean}");
        // A normal of sd 0.1 clipped at two deviations has sd 0.096.
        assert!((sd - 0.096).abs() < 0.004, "{sd}");
        let clipped = f.iter().filter(|&&x| x == 0.8 || x == 1.2).count() as f64 / 4000.0;
        assert!((clipped - 0.0455).abs() < 0.012, "{clipped}");
    }

    #[test]
    fn inverse_normal_is_accurate() {
        assert!((inverse_normal_cdf(0.95) - 1.6448536269514722).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.5)).abs() < 1e-15);
        assert!((inverse_normal_cdf(0.001) + 3.090232306167814).abs() < 1e-10);
    }

    #[test]
    fn paper_distribution_passes_through_table_1() {
        let d = paper_distribution();
        for (k, dist) in d.iter().enumerate() {
            let [q05, q50, q95] = PAPER_TABLE1[k];
            // Just inside the quantile: the value equals the table's (0 below a point mass).
            for (u, q) in [(0.05, q05), (0.5, q50), (0.95, q95)] {
                let x = dist.quantile(u);
                assert!(
                    (x - q).abs() < 1e-9 * (1.0 + q),
                    "weight {k} at {u}: {x} vs {q}"
                );
            }
        }
    }

    #[test]
    fn sampled_quantiles_match_table_1() {
        let n = 40_000;
        let s = Population::paper().sample(n, 7);
        for k in 0..5 {
            let mut col: Vec<f64> = s.iter().map(|p| p[k]).collect();
            col.sort_by(f64::total_cmp);
            let q = |u: f64| col[((n as f64 - 1.0) * u) as usize];
            let [q05, q50, q95] = PAPER_TABLE1[k];
            for (u, want) in [(0.05, q05), (0.5, q50), (0.95, q95)] {
                // Compare through the CDF: the empirical CDF at the table's value is ~u
                // (within 1 %), except where a point mass at 0 makes the value exact.
                let got = q(u);
                if want == 0.0 {
                    assert_eq!(got, 0.0, "weight {k} at {u}");
                } else {
                    let frac = col.partition_point(|&x| x <= want) as f64 / n as f64;
                    assert!(
                        (frac - u).abs() < 0.01,
                        "weight {k} at {u}: F({want}) = {frac} (sample quantile {got})"
                    );
                }
            }
        }
        // Point masses.
        let zeros_b = s.iter().filter(|p| p[1] == 0.0).count() as f64 / n as f64;
        assert!((zeros_b - 5.0 / 76.0).abs() < 0.005, "{zeros_b}");
        assert_eq!(
            Population::paper().sample(10, 3),
            Population::paper().sample(10, 3)
        );
    }

    #[test]
    fn reads_csv_and_json_rows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.csv");
        std::fs::write(&p, "id,A,B,C,D,E\nx,1,2,3,4,5\ny,0.5,0,0,0,1\n").unwrap();
        let r = read_param_rows(&p).unwrap();
        assert_eq!(r[0], (Some("x".into()), vec![1.0, 2.0, 3.0, 4.0, 5.0]));
        std::fs::write(&p, "A,B,C,D,E\n1,2,3,4,5\n1,2,oops,4,5\n").unwrap();
        let e = read_param_rows(&p).unwrap_err().to_string();
        assert!(e.contains(":3:") && e.contains("oops"), "{e}");
        std::fs::write(&p, "A,B,C,D,E\n1,-2,3,4,5\n").unwrap();
        assert!(read_param_rows(&p)
            .unwrap_err()
            .to_string()
            .contains("weight B"));
        let j = dir.path().join("f.json");
        std::fs::write(
            &j,
            r#"{"fits": [{"params": [1,2,3,4,5]}, {"a": 1, "b": 0, "c": 0, "d": 0, "e": 9}]}"#,
        )
        .unwrap();
        let r = read_param_rows(&j).unwrap();
        assert_eq!(r[1].1, [1.0, 0.0, 0.0, 0.0, 9.0]);
        // riskfield fit output: one fit, or its segments (unidentified weights are null).
        std::fs::write(
            &j,
            r#"{"A": 0.5, "B": 16, "C": 0, "D": 1.4, "E": 40, "preview": 1.2}"#,
        )
        .unwrap();
        assert_eq!(
            read_param_rows(&j).unwrap()[0].1,
            [0.5, 16.0, 0.0, 1.4, 40.0]
        );
        std::fs::write(&j, r#"{"A": 1, "B": null, "C": 0, "D": 1, "E": 1, "segments": [{"A": 0.5, "B": null, "C": 0, "D": 1, "E": 40}, {"A": 0.6, "B": 20, "C": 0, "D": 1, "E": 41}]}"#).unwrap();
        // A null weight is driven at the median driver's value: the paper's B for A..E.
        assert_eq!(
            read_param_rows(&j).unwrap(),
            vec![
                (None, vec![0.5, 16.349, 0.0, 1.0, 40.0]),
                (None, vec![0.6, 20.0, 0.0, 1.0, 41.0])
            ]
        );
        std::fs::write(&j, r#"{"A": 1, "B": null, "C": 0, "D": 1, "E": 1}"#).unwrap();
        assert_eq!(
            read_param_rows(&j).unwrap()[0].1,
            [1.0, 16.349, 0.0, 1.0, 1.0]
        );
        // A..F (a path fit, as CommonRoad/NGSIM `--all` writes them): the human median's B, F from D.
        std::fs::write(&j, r#"{"vehicles": [{"A": 1, "B": null, "C": 0, "D": 2, "E": 1, "F": null}, {"A": 1, "B": null, "C": 0, "D": 1, "E": 1, "F": 0.3}]}"#).unwrap();
        let r = read_param_rows(&j).unwrap();
        assert_eq!(r[0].1, [1.0, 50.0, 0.0, 2.0, 1.0, 20.0]);
        assert_eq!(r[1].1, [1.0, 50.0, 0.0, 1.0, 1.0, 0.3]);
        // A weight that is missing altogether (not null) is still an error.
        std::fs::write(&j, r#"{"A": 1, "C": 0, "D": 1, "E": 1}"#).unwrap();
        assert!(read_param_rows(&j)
            .unwrap_err()
            .to_string()
            .contains("no number for B"));
    }

    #[test]
    fn driver_ids_are_safe_file_names_and_columns_unique_checked_up_front() {
        // A 300-character id used to end the batch after every run, at the summary ("File
        // name too long"); now the drivers file is refused before anything runs.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.csv");
        std::fs::write(
            &p,
            format!(
                "id,A,B,C,D,E\nok,1,2,3,4,5\n{},1,2,3,4,5\n",
                "x".repeat(300)
            ),
        )
        .unwrap();
        let e = read_param_rows(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:3: ", p.display()))
                && e.contains("300 characters, at most 128"),
            "{e}"
        );
        std::fs::write(&p, "id,A,B,C,D,E\n../up,1,2,3,4,5\n").unwrap();
        assert!(read_param_rows(&p)
            .unwrap_err()
            .to_string()
            .contains("use letters, digits"));
        let j = dir.path().join("d.json");
        std::fs::write(
            &j,
            format!(
                r#"[{{"id": "{}", "params": [1,2,3,4,5]}}]"#,
                "y".repeat(200)
            ),
        )
        .unwrap();
        assert!(read_param_rows(&j)
            .unwrap_err()
            .to_string()
            .contains("entry 0: driver id"));
        // A duplicated weight column would silently take the first.
        std::fs::write(&p, "A,B,C,D,E,B\n1,2,3,4,5,6\n").unwrap();
        assert!(read_param_rows(&p)
            .unwrap_err()
            .to_string()
            .contains("column B appears twice"));
        // A byte-order mark is skipped in JSON as in CSV.
        std::fs::write(&j, "\u{feff}[{\"params\": [1,2,3,4,5]}]").unwrap();
        assert_eq!(read_param_rows(&j).unwrap()[0].1, [1.0, 2.0, 3.0, 4.0, 5.0]);
    }
}
