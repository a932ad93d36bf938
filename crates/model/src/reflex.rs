//! The emergency-braking reflex of a `path` driver: a layer after the stochastic decision,
//! apart from the paper's model.
//!
//! The risk field scores the controls of a grid whose braking ends at a comfortable
//! `-3 m/s^2` ([`ControlGrid::path_default`](crate::ControlGrid::path_default)). A driver whose
//! road-user weight F is small against its speed weight C (the `human` population's median,
//! F = 0.85 with C = 0.2, calibrated to car-following time gaps) brakes late for a car at rest
//! in its lane: from 20 m/s it slows to about 13 m/s and, 30 m short, needs more than the
//! grid's braking to stop. People then brake hard: emergency decelerations of 6-9 m/s^2 are
//! ordinary on dry roads, and SUMO gives its own drivers `emergencyDecel` (9 m/s^2 for
//! passenger cars) for the same reason.
//!
//! The reflex looks at the road users and halted bodies of the scene that overlap the car's
//! own footprint across the lane (the car would run into them by keeping its line), at least
//! [`HALTED_USER_WIDTH`] wide (a tire is steered round, not braked for, unless the scene marks
//! it as blocking the lane: [`Scene::push_blocker`]), and ahead of it. For
//! each, the deceleration that stops the closing speed within the gap less a margin,
//! `b = (v - v_b)^2 / (2 (g - m))` (`m` 1 m behind a road user, 5 m short of a body at rest
//! that the car will have to steer round: room to pull out) (the body at its constant speed along the lane), and the
//! largest of them is the required braking. Where it exceeds the grid's strongest braking,
//! the drawn control's acceleration is replaced by `-min(b, decel)`; the turn rate is kept, so
//! a car that steers round the body still does. Anything the grid can do itself is left to
//! the model: the reflex changes no decision that the risk field can still make safe, and
//! none at all for a driver that keeps its distance.
//!
//! It is deterministic and outside the likelihood: a fit sees the drawn controls only. The
//! co-simulation applies it to `path` egos and counts its interventions (the summary's
//! `emergency_brakes`); the paper's drivers never get it.

use crate::course::Course;
use crate::dynamics::{Control, State};
use crate::error::{check_positive, Result};
use crate::path::HALTED_USER_WIDTH;
use crate::scene::{Body, Scene};
use serde::{Deserialize, Serialize};

/// The reflex's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reflex {
    /// The strongest deceleration it applies (m/s^2; SUMO's `emergencyDecel` of a passenger
    /// car, 9).
    pub decel: f64,
    /// The gap it stops short of a road user (m).
    pub margin: f64,
    /// The gap it stops short of a body at rest that the car will have to steer round (a
    /// car halted by a stop, a tire blocking the lane; m): room to pull out. From a stop the
    /// car's smallest turn circle at walking pace needs 3-5 m to move a car's width sideways,
    /// and a car stopped 1 m short of a parked car never got round it.
    #[serde(default = "default_halted_margin")]
    pub halted_margin: f64,
}

fn default_halted_margin() -> f64 {
    5.0
}

impl Default for Reflex {
    fn default() -> Self {
        Self {
            decel: 9.0,
            margin: 1.0,
            halted_margin: default_halted_margin(),
        }
    }
}

impl Reflex {
    /// Checks the values (positive and finite).
    pub fn validate(&self) -> Result<()> {
        check_positive("emergency deceleration", self.decel)?;
        check_positive("emergency margin", self.margin)?;
        check_positive("emergency margin to a body at rest", self.halted_margin)?;
        Ok(())
    }

    /// The deceleration (m/s^2, positive) the reflex applies to a car of `length x width` at
    /// `state` among `scene`, on the lane whose centre line is `course`, when the braking it
    /// needs exceeds `comfort` (the grid's strongest braking, positive); `None` otherwise.
    /// Within the margin it stops the car whatever the speed. Below [`PULL_OUT_SPEED`] a body
    /// is in the car's way only if the straight line along its heading meets it: a car that
    /// waited behind a body turns as it creeps forward, and once it points past the body it
    /// may drive on round it.
    pub fn braking(
        &self,
        course: &Course,
        state: &State,
        (length, width): (f64, f64),
        scene: &Scene,
        comfort: f64,
    ) -> Option<f64> {
        let me = course.nearest(state.x, state.y);
        let (ct, st) = course.segment_direction(me.segment);
        let (sp, cp) = libm::sincos(state.psi);
        let (rel_sin, rel_cos) = (sp * ct - cp * st, cp * ct + sp * st);
        let v = state.v.max(0.0) * rel_cos;
        let (es, en) = extents(length, width, rel_sin, rel_cos);
        let mut need: f64 = 0.0;
        let wide = |b: &&Body| b.width >= HALTED_USER_WIDTH;
        let users = scene
            .users()
            .iter()
            .filter(wide)
            .map(|b| (b, self.margin, false));
        let at_rest = scene
            .obstacles()
            .iter()
            .filter(wide)
            .chain(scene.blockers())
            .map(|b| (b, self.halted_margin, true));
        for (b, margin, rest) in users.chain(at_rest) {
            let (s, n, vb, bs, bn) = along(course, b);
            if (n - me.lateral).abs() >= bn + en {
                continue;
            }
            let gap = s - bs - (me.station + es);
            let closing = v - vb;
            // A car within the margin of a body at rest is held there, even from a stop (and a
            // stopped car keeps its heading: from there it does not turn out); otherwise only
            // closing in counts.
            let hold = rest && gap <= margin;
            if gap < 0.0 || (closing <= 0.0 && !hold) {
                continue;
            }
            if state.v < PULL_OUT_SPEED && heading_clears(state, width, b) {
                continue;
            }
            need = if gap <= margin {
                f64::INFINITY
            } else {
                need.max(closing * closing / (2.0 * (gap - margin)))
            };
        }
        (need > comfort).then(|| need.min(self.decel))
    }

    /// The control a car drives after drawing `u`: `u` with its acceleration lowered to the
    /// reflex's braking when [`Reflex::braking`] asks for one (`Some`), else `None` (`u`
    /// stands).
    pub fn apply(
        &self,
        u: Control,
        course: &Course,
        state: &State,
        car: (f64, f64),
        scene: &Scene,
        comfort: f64,
    ) -> Option<Control> {
        let b = self.braking(course, state, car, scene, comfort)?;
        Some(Control {
            u1: u.u1.min(-b),
            ..u
        })
    }
}

/// Speed (m/s) below which a body the car does not point at is not in its way
/// ([`Reflex::braking`]).
pub const PULL_OUT_SPEED: f64 = 3.0;

/// Whether the straight line along the heading of a car at `state` (its strip `width` wide)
/// passes body `b` (its extent across that line): the car points past it.
fn heading_clears(state: &State, width: f64, b: &Body) -> bool {
    let (sp, cp) = libm::sincos(state.psi);
    let (dx, dy) = (b.x - state.x, b.y - state.y);
    let c = -dx * sp + dy * cp;
    let (sb, cb) = libm::sincos(b.psi - state.psi);
    let across = 0.5 * b.length * sb.abs() + 0.5 * b.width * cb.abs();
    c.abs() >= 0.5 * width + across
}

/// Half extents along and across the lane of a `length x width` rectangle turned by
/// `(sin, cos)` against it.
fn extents(length: f64, width: f64, sin: f64, cos: f64) -> (f64, f64) {
    let (hl, hw) = (0.5 * length, 0.5 * width);
    (
        hl * cos.abs() + hw * sin.abs(),
        hl * sin.abs() + hw * cos.abs(),
    )
}

/// A body's station, offset, speed along the lane and half extents along and across it.
fn along(course: &Course, b: &Body) -> (f64, f64, f64, f64, f64) {
    let near = course.nearest(b.x, b.y);
    let (ct, st) = course.segment_direction(near.segment);
    let (sb, cb) = libm::sincos(b.psi);
    let (sin, cos) = (sb * ct - cb * st, cb * ct + sb * st);
    let (es, en) = extents(b.length, b.width, sin, cos);
    (near.station, near.lateral, b.v * cos, es, en)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::CourseFile;

    fn straight() -> Course {
        Course::new(CourseFile::new(vec![[0.0, 0.0], [1000.0, 0.0]], vec![])).unwrap()
    }

    fn scene(bodies: &[Body], halted: bool) -> Scene {
        let mut s = Scene::new();
        for &b in bodies {
            if halted {
                s.push_obstacle(b).unwrap();
            } else {
                s.push_user(b).unwrap();
            }
        }
        s
    }

    #[test]
    fn brakes_only_when_the_grid_cannot_stop_in_time() {
        let (c, r) = (straight(), Reflex::default());
        let car = (4.5, 1.8);
        let parked = scene(&[Body::new(100.0, 0.0, 0.0, 0.0, 4.5, 1.8)], true);
        // 13 m/s, 95.5 m from the parked car's rear: 0.9 m/s^2 is enough, nothing to do.
        assert_eq!(
            r.braking(&c, &State::new(0.0, 0.0, 13.0, 0.0), car, &parked, 3.0),
            None
        );
        // 13 m/s, 20.5 m short, to stop 5 m short of it: 13^2 / (2 * 15.5) = 5.45 m/s^2.
        let b = r
            .braking(&c, &State::new(75.0, 0.0, 13.0, 0.0), car, &parked, 3.0)
            .unwrap();
        assert!((b - 169.0 / 31.0).abs() < 1e-9, "{b}");
        // Capped at the emergency deceleration.
        let b = r
            .braking(&c, &State::new(90.0, 0.0, 20.0, 0.0), car, &parked, 3.0)
            .unwrap();
        assert_eq!(b, 9.0);
        // Beside it (in the next lane), past it, or a tire: nothing.
        for (state, sc) in [
            (State::new(80.0, 3.2, 13.0, 0.0), &parked),
            (State::new(110.0, 0.0, 13.0, 0.0), &parked),
            (
                State::new(80.0, 0.0, 13.0, 0.0),
                &scene(&[Body::new(100.0, 0.0, 0.0, 0.0, 0.3, 0.3)], true),
            ),
        ] {
            assert_eq!(r.braking(&c, &state, car, sc, 3.0), None, "{state:?}");
        }
        // The same tire marked as blocking the lane is braked for, to stop 5 m short of it:
        // 100 - 0.15 - (80 + 2.25) = 17.6 m, 13^2 / (2 * 12.6) = 6.71 m/s^2.
        let mut blocked = Scene::new();
        blocked
            .push_blocker(Body::new(100.0, 0.0, 0.0, 0.0, 0.3, 0.3))
            .unwrap();
        let b = r
            .braking(&c, &State::new(80.0, 0.0, 13.0, 0.0), car, &blocked, 3.0)
            .unwrap();
        assert!((b - 169.0 / (2.0 * 12.6)).abs() < 1e-9, "{b}");
        // Waiting 4 m behind it (inside the margin), creeping at 0.5 m/s: held while it
        // points at the tire, free once it points past it (0.3 rad to the left: the line
        // passes 1.9 m beside the tire's centre).
        let creeping = State::new(100.0 - 0.15 - 4.0 - 2.25, 0.0, 0.5, 0.0);
        assert_eq!(r.braking(&c, &creeping, car, &blocked, 3.0), Some(9.0));
        let stopped = State { v: 0.0, ..creeping };
        assert_eq!(r.braking(&c, &stopped, car, &blocked, 3.0), Some(9.0));
        let turned = State {
            psi: 0.3,
            ..creeping
        };
        assert_eq!(r.braking(&c, &turned, car, &blocked, 3.0), None);
        // A leader at 10 m/s 10 m ahead of a 20 m/s car: 100 / 18 = 5.6 m/s^2; at 19 m/s it
        // is far enough.
        let lead = scene(&[Body::new(85.5, 0.0, 0.0, 10.0, 4.5, 1.8)], false);
        let b = r
            .braking(&c, &State::new(71.0, 0.0, 20.0, 0.0), car, &lead, 3.0)
            .unwrap();
        assert!((b - 100.0 / 18.0).abs() < 1e-9, "{b}");
        assert_eq!(
            r.braking(&c, &State::new(71.0, 0.0, 11.0, 0.0), car, &lead, 3.0),
            None
        );
    }
}
