//! The unicycle of the paper's Eq. (unicycle-model), propagated in closed form.
//!
//! `x' = v cos psi, y' = v sin psi, v' = u1, psi' = u2` with the control held constant for a
//! time `T`. Speed never goes below zero: when `v + u1 T` would be negative the vehicle stops at
//! `t_s = -v / u1` and stays put (position and heading frozen: a stopped car does not turn on
//! the spot) for the rest of `T`.
//!
//! In the heading frame at the start, with `theta = u2 * tau` and `tau` the moving time,
//! ```text
//! along = v tau sinc(theta)            + u1 tau^2 (sinc(theta) - sinc(theta/2)^2 / 2)
//! cross = v tau sin(theta/2) sinc(theta/2) + u1 tau^2 (sin(theta) - theta cos(theta)) / theta^2
//! ```
//! Every term is evaluated without cancellation (the last one by its Taylor series for small
//! `|theta|`), so straight driving (`u2 = 0`) is the exact limit, not a special case that
//! loses accuracy near it.

use serde::{Deserialize, Serialize};

/// Vehicle state: position of the reference point (m), speed (m/s) and heading (rad,
/// counter-clockwise from +x). The model's reference point is the car's centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// x position (m).
    pub x: f64,
    /// y position (m).
    pub y: f64,
    /// Speed (m/s), never negative.
    pub v: f64,
    /// Heading (rad), counter-clockwise from +x; not wrapped.
    pub psi: f64,
}

impl State {
    /// A state from its four components.
    pub const fn new(x: f64, y: f64, v: f64, psi: f64) -> Self {
        Self { x, y, v, psi }
    }
}

/// Control: acceleration `u1` (m/s^2) and turn rate `u2` (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// Acceleration (m/s^2).
    pub u1: f64,
    /// Turn rate (rad/s).
    pub u2: f64,
}

impl Control {
    /// A control from its two components.
    pub const fn new(u1: f64, u2: f64) -> Self {
        Self { u1, u2 }
    }
}

/// `(sin t - t cos t) / t^2`, accurate for every `t`, given `sin t` and `cos t`.
#[inline]
fn cross_accel(t: f64, sin_t: f64, cos_t: f64) -> f64 {
    if t.abs() < 0.05 {
        let t2 = t * t;
        t * (1.0 / 3.0 - t2 * (1.0 / 30.0 - t2 * (1.0 / 840.0 - t2 / 45360.0)))
    } else {
        (sin_t - t * cos_t) / (t * t)
    }
}

/// Displacement coefficients, in the start heading frame, of a turn at rate `u2` for a moving
/// time `tau`: `along = v * a0 + u1 * a1`, `cross = v * c0 + u1 * c1`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TurnCoeffs {
    pub a0: f64,
    pub c0: f64,
    pub a1: f64,
    pub c1: f64,
}

impl TurnCoeffs {
    #[inline]
    pub(crate) fn new(u2: f64, tau: f64) -> Self {
        let th = u2 * tau;
        let h = 0.5 * th;
        // One sin/cos pair of the half angle gives everything.
        let (sin_h, cos_h) = libm::sincos(h);
        let sin_th = 2.0 * sin_h * cos_h;
        let cos_th = 1.0 - 2.0 * sin_h * sin_h;
        let (s, sh) = if th == 0.0 {
            (1.0, 1.0)
        } else {
            (sin_th / th, sin_h / h)
        };
        Self {
            a0: tau * s,
            c0: tau * sin_h * sh,
            a1: tau * tau * (s - 0.5 * sh * sh),
            c1: tau * tau * cross_accel(th, sin_th, cos_th),
        }
    }
}

/// Moving time within `t`: the whole of `t`, or the time at which the speed reaches zero.
#[inline]
pub(crate) fn moving_time(v: f64, u1: f64, t: f64) -> f64 {
    if u1 < 0.0 && v + u1 * t < 0.0 {
        (-v / u1).min(t)
    } else {
        t
    }
}

/// The state reached from `s` by holding `u` for `t` seconds (exact, closed form).
#[inline]
pub fn propagate(s: &State, u: Control, t: f64) -> State {
    let v0 = s.v.max(0.0);
    let tau = moving_time(v0, u.u1, t);
    if tau <= 0.0 {
        return State { v: 0.0, ..*s };
    }
    let k = TurnCoeffs::new(u.u2, tau);
    let (sp, cp) = (libm::sin(s.psi), libm::cos(s.psi));
    let along = v0 * k.a0 + u.u1 * k.a1;
    let cross = v0 * k.c0 + u.u1 * k.c1;
    let v = if tau < t { 0.0 } else { v0 + u.u1 * t };
    State {
        x: s.x + along * cp - cross * sp,
        y: s.y + along * sp + cross * cp,
        v: v.max(0.0),
        psi: s.psi + u.u2 * tau,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Classic RK4 of the same ODE with the same stopping rule, for reference.
    pub(crate) fn rk4(s: &State, u: Control, t: f64, steps: usize) -> State {
        let f = |x: [f64; 4]| -> [f64; 4] { [x[2] * x[3].cos(), x[2] * x[3].sin(), u.u1, u.u2] };
        // Integrate up to the stop time, then hold: RK4 cannot resolve the kink itself.
        let tau = moving_time(s.v, u.u1, t);
        let h = tau / steps as f64;
        let mut x = [s.x, s.y, s.v, s.psi];
        for _ in 0..steps {
            let k1 = f(x);
            let k2 = f(std::array::from_fn(|i| x[i] + 0.5 * h * k1[i]));
            let k3 = f(std::array::from_fn(|i| x[i] + 0.5 * h * k2[i]));
            let k4 = f(std::array::from_fn(|i| x[i] + h * k3[i]));
            for i in 0..4 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        State {
            x: x[0],
            y: x[1],
            v: if tau < t { 0.0 } else { x[2] },
            psi: x[3],
        }
    }

    #[test]
    fn straight_line_is_exact() {
        let s = State::new(1.0, 2.0, 10.0, 0.0);
        let n = propagate(&s, Control::new(1.0, 0.0), 2.0);
        assert!((n.x - (1.0 + 20.0 + 2.0)).abs() < 1e-12);
        assert!((n.y - 2.0).abs() < 1e-12);
        assert!((n.v - 12.0).abs() < 1e-12);
    }

    #[test]
    fn circle_has_right_radius() {
        // v = 10, u2 = 0.5: radius 20 m; a half turn takes pi / 0.5 s.
        let s = State::new(0.0, 0.0, 10.0, 0.0);
        let n = propagate(&s, Control::new(0.0, 0.5), std::f64::consts::PI / 0.5);
        assert!(n.x.abs() < 1e-9, "{n:?}");
        assert!((n.y - 40.0).abs() < 1e-9, "{n:?}");
    }

    #[test]
    fn stops_and_stays_put() {
        let s = State::new(0.0, 0.0, 1.0, 0.3);
        let n = propagate(&s, Control::new(-1.0, 0.4), 3.0);
        assert_eq!(n.v, 0.0);
        let at_stop = propagate(&s, Control::new(-1.0, 0.4), 1.0);
        assert!((n.x - at_stop.x).abs() < 1e-15 && (n.psi - at_stop.psi).abs() < 1e-15);
        // Standing still with braking does nothing at all.
        let still = State::new(5.0, 6.0, 0.0, 1.0);
        assert_eq!(propagate(&still, Control::new(-0.5, 0.5), 1.0), still);
    }

    proptest! {
        #[test]
        fn agrees_with_rk4(
            v in 0.0f64..35.0, psi in -7.0f64..7.0, u1 in -1.0f64..1.0,
            u2 in prop_oneof![Just(0.0), Just(1e-9), -1e-4f64..1e-4, -0.6f64..0.6],
            t in 0.01f64..3.0,
        ) {
            let s = State::new(12.0, -7.0, v, psi);
            let u = Control::new(u1, u2);
            let a = propagate(&s, u, t);
            let b = rk4(&s, u, t, 2000);
            prop_assert!((a.x - b.x).abs() < 1e-9, "x {} vs {}", a.x, b.x);
            prop_assert!((a.y - b.y).abs() < 1e-9, "y {} vs {}", a.y, b.y);
            prop_assert!((a.v - b.v).abs() < 1e-9);
            prop_assert!((a.psi - b.psi).abs() < 1e-9);
        }

        #[test]
        fn small_turn_is_continuous(v in 1.0f64..30.0, u1 in -1.0f64..1.0, eps in 1e-12f64..0.06) {
            // Across the series/closed-form switch the result moves smoothly.
            let s = State::new(0.0, 0.0, v, 0.2);
            let a = propagate(&s, Control::new(u1, eps), 1.0);
            let b = propagate(&s, Control::new(u1, eps * (1.0 + 1e-9)), 1.0);
            prop_assert!((a.y - b.y).abs() < 1e-8);
        }
    }
}
