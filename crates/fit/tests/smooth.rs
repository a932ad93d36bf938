//! The state smoother of real recordings (`riskfield_fit::smooth`) on a synthetic track with a
//! known position noise: the controls derived from the smoothed states must recover the true
//! accelerations and turn rates; those derived from the raw states do not.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use riskfield_fit::driving::derive_controls;
use riskfield_fit::smooth::{smooth_states, smooth_with_controls};
use riskfield_model::{LogRow, State};

/// A driver that speeds up and brakes (acceleration 1.5 sin(0.3 t) - 0.8 sin(0.11 t), within
/// about +-2.3 m/s^2) and weaves (turn rate 0.04 cos(0.5 t)), recorded at 10 Hz for 60 s with
/// a white position noise of `sigma` m. Returns the noisy rows and the true mean acceleration
/// and turn rate over each step.
fn track(sigma: f64, seed: u64) -> (Vec<LogRow>, Vec<(f64, f64)>) {
    let v = |t: f64| 14.0 - 5.0 * (0.3 * t).cos() + (0.8 / 0.11) * (0.11 * t).cos();
    let psi = |t: f64| 0.08 * (0.5 * t).sin();
    let (dt, n, fine) = (0.1, 600, 200);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma).unwrap();
    let (mut x, mut y) = (0.0, 0.0);
    let mut rows = Vec::new();
    for k in 0..=n {
        let t = k as f64 * dt;
        rows.push(LogRow {
            t,
            state: State::new(
                x + noise.sample(&mut rng),
                y + noise.sample(&mut rng),
                v(t),
                psi(t),
            ),
            control: None,
        });
        // Integrate the true motion finely (midpoint rule) to the next record.
        let h = dt / fine as f64;
        for j in 0..fine {
            let tm = t + (j as f64 + 0.5) * h;
            x += h * v(tm) * psi(tm).cos();
            y += h * v(tm) * psi(tm).sin();
        }
    }
    let truth = (0..n).map(|k| {
        let (a, b) = (k as f64 * dt, (k + 1) as f64 * dt);
        ((v(b) - v(a)) / dt, (psi(b) - psi(a)) / dt)
    });
    (rows, truth.collect())
}

fn rms(d: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = d.collect();
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn smoothing_recovers_true_accelerations() {
    for (sigma, seed, tol_u1, tol_u2) in [
        (0.1, 1, 0.20, 0.02),
        (0.1, 2, 0.20, 0.02),
        (0.3, 3, 0.45, 0.05),
        (0.0, 4, 0.05, 0.005),
    ] {
        let (rows, truth) = track(sigma, seed);
        // The raw positions: speed and heading from the noisy positions' differences, as a
        // reader without smoothing would give them (h = 0: unchanged rows; recompute the states).
        let raw: Vec<LogRow> = rows
            .windows(2)
            .map(|w| {
                let (dx, dy) = (w[1].state.x - w[0].state.x, w[1].state.y - w[0].state.y);
                LogRow {
                    t: w[0].t,
                    state: State::new(w[0].state.x, w[0].state.y, dx.hypot(dy) / 0.1, dy.atan2(dx)),
                    control: None,
                }
            })
            .collect();
        let smooth = smooth_states(&rows, 1.0);
        let d = derive_controls(&smooth, 1);
        let c: Vec<_> = smooth_with_controls(&rows, 1.0)
            .iter()
            .map(|r| r.control.unwrap())
            .collect();
        let ed = rms((10..truth.len() - 10).map(|i| d[i].u1 - truth[i].0));
        println!("forward differences of smoothed speeds: {ed:.3}");
        let r = derive_controls(&raw, 1);
        // Leave out the first and last second, where the window is one-sided.
        let inner = 10..truth.len() - 10;
        let e1 = rms(inner.clone().map(|i| c[i].u1 - truth[i].0));
        let e2 = rms(inner.clone().map(|i| c[i].u2 - truth[i].1));
        let bias = inner.clone().map(|i| c[i].u1 - truth[i].0).sum::<f64>() / inner.len() as f64;
        let raw1 = rms(inner
            .clone()
            .take(raw.len() - 12)
            .map(|i| r[i].u1 - truth[i].0));
        let whole = rms((0..truth.len()).map(|i| c[i].u1 - truth[i].0));
        println!("sigma {sigma}: rms u1 error {e1:.3} m/s^2 (whole track {whole:.3}, bias {bias:.4}), u2 {e2:.4} rad/s; raw differences {raw1:.2} m/s^2");
        assert!(
            e1 < tol_u1 && e2 < tol_u2 && bias.abs() < 0.05,
            "sigma {sigma}: {e1} {e2} {bias}"
        );
        assert!(whole < 2.5 * tol_u1, "ends: {whole}");
        if sigma > 0.0 {
            assert!(
                raw1 > 20.0 * e1,
                "raw differences are not that bad? {raw1} vs {e1}"
            );
        }
        // The smoothed states stay on the track: positions within the noise.
        let moved = rms(rows
            .iter()
            .zip(&smooth)
            .map(|(a, b)| (a.state.x - b.state.x).hypot(a.state.y - b.state.y)));
        assert!(moved < 2.0 * sigma + 0.01, "{moved}");
    }
}
