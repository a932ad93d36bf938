//! Smoothing recorded states before controls are derived from them.
//!
//! Real recordings (NGSIM, CommonRoad scenes derived from it, other trajectory data) give
//! positions with errors of decimetres. Differentiating them twice multiplies the error by
//! `1 / dt^2`: at 10 Hz a position noise of 0.1 m becomes an acceleration noise of about
//! 24 m/s^2, which is why raw NGSIM accelerations look like nobody's driving (median
//! |acceleration| 2.75 m/s^2 on US101-3, most of it noise). The NGSIM reconstruction
//! literature (Thiemann, Treiber and Kesting 2008; Montanino and Punzo 2013, 2015; Punzo,
//! Borzacchiello and Ciuffo 2011) therefore smooths **positions** first and takes speeds and
//! accelerations from the smoothed track.
//!
//! ## Method: a local cubic (Savitzky-Golay) fit to the positions
//! For each state `i` at time `t_i`, the positions `x_j, y_j` of the `2h + 1` states nearest
//! in index (`h` before and `h` after; near the ends the window is shifted so that it keeps
//! its size, and a track shorter than it uses all its states) are fitted by least squares
//! with a polynomial of degree `min(3, points - 1)` in `t_j - t_i`. The polynomial's value at
//! `t_i` is the smoothed position and its derivative the velocity vector `(x', y')`. Then
//!
//! ```text
//! v_i   = |(x', y')|                 psi_i = atan2(y', x')   (unwrapped along the track)
//! ```
//!
//! and, where the speed is below [`MIN_HEADING_SPEED`] (a stopped car, whose direction the
//! noise decides), the heading of the nearest state that moves. The recorded speed and heading
//! are not used: in NGSIM they are themselves derived from positions.
//!
//! **Controls** ([`smooth_with_controls`]) come from the same polynomial, at the middle of the
//! step from row `i` to `i + 1` (the sampler holds a control over a step, so its mean rate):
//! with velocity `d = (x', y')` and acceleration `dd = (x'', y'')` there,
//!
//! ```text
//! u1 = (d . dd) / |d|         u2 = (d x dd) / |d|^2
//! ```
//!
//! (the rates of change of speed and heading; below [`MIN_HEADING_SPEED`], `u1` is the change
//! of the smoothed speed over the step and `u2 = 0`). Forward differences of the smoothed
//! speeds would be noisier: each row's polynomial is a separate fit, and the difference of two
//! neighbours' derivatives keeps the noise of the points that enter and leave the window
//! (on the test track below, 0.53 m/s^2 against 0.14 m/s^2).
//!
//! `h` is given in seconds (`half_window`, rounded to steps of the track's median time
//! step); the default for real data is [`DEFAULT_HALF_WINDOW`] = 1 s, a window of 2 s,
//! about the window of the acceleration smoothing in Thiemann et al. A cubic follows a change
//! of acceleration within the window; what it cannot follow are jerks much faster than 2 s.
//! Measured on a synthetic track (acceleration within +-2.3 m/s^2, weaving, 10 Hz, 60 s) with
//! white position noise of 0.1 m: RMS error of `u1` 0.14 m/s^2 (0.41 at 0.3 m noise), of `u2`
//! 0.02 rad/s, where the raw states' differences are off by 24 m/s^2
//! (`cargo test --release -p riskfield-fit --test smooth -- --nocapture`).

use riskfield_model::{LogRow, State};

/// Default half window (s) of the smoothing for real data.
pub const DEFAULT_HALF_WINDOW: f64 = 1.0;

/// Below this speed (m/s) the heading is taken from the nearest moving state.
pub const MIN_HEADING_SPEED: f64 = 0.5;

/// Solves the small symmetric system `a x = b` (Gaussian elimination with partial pivoting);
/// `None` if singular.
// Gaussian elimination reads row `c` while writing row `r` of the same array: index loops.
#[allow(clippy::needless_range_loop)]
fn solve<const N: usize>(
    mut a: [[f64; N]; N],
    mut b: [[f64; 2]; N],
    n: usize,
) -> Option<[[f64; 2]; N]> {
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            for k in c..n {
                a[r][k] -= f * a[c][k];
            }
            for k in 0..2 {
                b[r][k] -= f * b[c][k];
            }
        }
    }
    let mut x = [[0.0; 2]; N];
    for c in (0..n).rev() {
        for k in 0..2 {
            let mut s = b[c][k];
            for j in c + 1..n {
                s -= a[c][j] * x[j][k];
            }
            x[c][k] = s / a[c][c];
        }
    }
    Some(x)
}

/// The local polynomial of each row (see the module docs): coefficients `c[k] = [cx, cy]` of
/// `(t - t_i)^k` (time in seconds), degree `min(deg, points - 1)`, `deg <= 3`.
#[allow(clippy::needless_range_loop)]
pub fn local_poly(t: &[f64], xy: &[[f64; 2]], h: usize, deg: usize) -> Vec<[[f64; 2]; 4]> {
    let n = t.len();
    let size = (2 * h + 1).min(n);
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(h).min(n - size);
            let hi = lo + size;
            let m = (size - 1).min(deg.min(3)) + 1;
            // Time scaled for conditioning.
            let scale = ((t[hi - 1] - t[lo]).abs() * 0.5).max(1e-9);
            let mut a = [[0.0f64; 4]; 4];
            let mut b = [[0.0f64; 2]; 4];
            for j in lo..hi {
                let tau = (t[j] - t[i]) / scale;
                let mut pw = [1.0f64; 7];
                for k in 1..7 {
                    pw[k] = pw[k - 1] * tau;
                }
                for r in 0..m {
                    for c in 0..m {
                        a[r][c] += pw[r + c];
                    }
                    b[r][0] += pw[r] * xy[j][0];
                    b[r][1] += pw[r] * xy[j][1];
                }
            }
            let mut c = match solve(a, b, m) {
                Some(c) => c,
                None => [xy[i], [0.0; 2], [0.0; 2], [0.0; 2]],
            };
            let mut f = 1.0;
            for ck in c.iter_mut().skip(1) {
                f /= scale;
                *ck = [ck[0] * f, ck[1] * f];
            }
            c
        })
        .collect()
}

/// Value, first and second derivative of a local polynomial at `tau` (s from its row).
fn eval(c: &[[f64; 2]; 4], tau: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let p = |k: usize| c[0][k] + tau * (c[1][k] + tau * (c[2][k] + tau * c[3][k]));
    let d = |k: usize| c[1][k] + tau * (2.0 * c[2][k] + 3.0 * tau * c[3][k]);
    let dd = |k: usize| 2.0 * c[2][k] + 6.0 * tau * c[3][k];
    ([p(0), p(1)], [d(0), d(1)], [dd(0), dd(1)])
}

/// Smoothed position and velocity vector at each row (a local cubic, see the module docs).
pub fn local_cubic(t: &[f64], xy: &[[f64; 2]], h: usize) -> Vec<([f64; 2], [f64; 2])> {
    local_poly(t, xy, h, 3)
        .iter()
        .map(|c| {
            let (p, v, _) = eval(c, 0.0);
            (p, v)
        })
        .collect()
}

/// The smoothing's half window in steps for `half_window` s on times `t`.
fn half_steps(t: &[f64], half_window: f64) -> usize {
    let mut dts: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    dts.sort_by(f64::total_cmp);
    let dt = dts.get(dts.len() / 2).copied().unwrap_or(0.1);
    ((half_window / dt).round() as usize).max(1)
}

/// The rows with states smoothed (module docs): half window `half_window` s (`<= 0`: the rows
/// unchanged). Controls recorded in the rows are dropped.
pub fn smooth_states(rows: &[LogRow], half_window: f64) -> Vec<LogRow> {
    smoothed(rows, half_window, false)
}

/// [`smooth_states`] with each row's control taken from its local polynomial (module docs):
/// the last row, which has no step after it, is left out, so row `i` of the result is sample
/// `i` as with derived controls.
pub fn smooth_with_controls(rows: &[LogRow], half_window: f64) -> Vec<LogRow> {
    smoothed(rows, half_window, true)
}

fn smoothed(rows: &[LogRow], half_window: f64, controls: bool) -> Vec<LogRow> {
    if half_window.is_nan() || half_window <= 0.0 || rows.len() < 3 {
        return rows.to_vec();
    }
    let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
    let h = half_steps(&t, half_window);
    let xy: Vec<[f64; 2]> = rows.iter().map(|r| [r.state.x, r.state.y]).collect();
    let polys = local_poly(&t, &xy, h, 3);
    let fit: Vec<([f64; 2], [f64; 2])> = polys
        .iter()
        .map(|c| {
            let (p, v, _) = eval(c, 0.0);
            (p, v)
        })
        .collect();
    let speeds: Vec<f64> = fit.iter().map(|(_, v)| v[0].hypot(v[1])).collect();
    // Headings where the car moves; elsewhere the nearest moving state's (the recorded one
    // when none moves).
    let moving: Vec<usize> = (0..rows.len())
        .filter(|&i| speeds[i] >= MIN_HEADING_SPEED)
        .collect();
    let mut out = Vec::with_capacity(rows.len());
    let mut prev: Option<f64> = None;
    for (i, r) in rows.iter().enumerate() {
        let raw = match moving.binary_search(&i) {
            Ok(_) => fit[i].1[1].atan2(fit[i].1[0]),
            Err(k) => {
                let near = [k.checked_sub(1).map(|k| moving[k]), moving.get(k).copied()];
                match near.iter().flatten().min_by_key(|&&j| j.abs_diff(i)) {
                    Some(&j) => fit[j].1[1].atan2(fit[j].1[0]),
                    None => r.state.psi,
                }
            }
        };
        let psi = match prev {
            // Start on the recorded heading's turn (the log may be unwrapped past pi).
            None => r.state.psi + crate::driving::wrap_angle(raw - r.state.psi),
            Some(p) => p + crate::driving::wrap_angle(raw - p),
        };
        prev = Some(psi);
        let control = if controls && i + 1 < rows.len() {
            // The step's mean rates: the polynomial's at the middle of the step.
            let (_, d, dd) = eval(&polys[i], 0.5 * (t[i + 1] - t[i]));
            let sp = d[0].hypot(d[1]);
            let (u1, u2) = if sp >= MIN_HEADING_SPEED {
                (
                    (d[0] * dd[0] + d[1] * dd[1]) / sp,
                    (d[0] * dd[1] - d[1] * dd[0]) / (sp * sp),
                )
            } else {
                // Too slow for a direction: the speed's change only, no turn.
                ((speeds[i + 1] - speeds[i]) / (t[i + 1] - t[i]), 0.0)
            };
            Some(riskfield_model::Control::new(u1, u2))
        } else {
            None
        };
        if controls && i + 1 == rows.len() {
            break;
        }
        out.push(LogRow {
            t: r.t,
            state: State::new(fit[i].0[0], fit[i].0[1], speeds[i], psi),
            control,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_track_is_kept_exactly() {
        // x = 5 + 20 t + 0.5 t^2 - 0.05 t^3, y = 2 t: a cubic is fitted exactly.
        let t: Vec<f64> = (0..40).map(|k| k as f64 * 0.1).collect();
        let rows: Vec<LogRow> = t
            .iter()
            .map(|&t| LogRow {
                t,
                state: State::new(
                    5.0 + 20.0 * t + 0.5 * t * t - 0.05 * t * t * t,
                    2.0 * t,
                    0.0,
                    0.0,
                ),
                control: None,
            })
            .collect();
        let s = smooth_states(&rows, 1.0);
        for (r, q) in rows.iter().zip(&s) {
            let t = r.t;
            let (vx, vy) = (20.0 + t - 0.15 * t * t, 2.0);
            assert!((q.state.x - r.state.x).abs() < 1e-9 && (q.state.y - r.state.y).abs() < 1e-9);
            assert!(
                (q.state.v - vx.hypot(vy)).abs() < 1e-8,
                "{t}: {} vs {}",
                q.state.v,
                vx.hypot(vy)
            );
            assert!((q.state.psi - vy.atan2(vx)).abs() < 1e-9);
        }
    }
}
