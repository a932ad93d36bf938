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
//! [`HALTED_USER_WIDTH`] wide (a tire is steered round, not braked for), and ahead of it. For
//! each, the deceleration that stops the closing speed within the gap less a margin,
//! `b = (v - v_b)^2 / (2 (g - m))` (the body at its constant speed along the lane), and the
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
    /// The gap it stops short of (m).
    pub margin: f64,
}

impl Default for Reflex {
    fn default() -> Self {
        Self {
            decel: 9.0,
            margin: 1.0,
        }
    }
}

impl Reflex {
    /// Checks the values (positive and finite).
    pub fn validate(&self) -> Result<()> {
        check_positive("emergency deceleration", self.decel)?;
        check_positive("emergency margin", self.margin)?;
        Ok(())
    }

    /// The deceleration (m/s^2, positive) the reflex applies to a car of `length x width` at
    /// `state` among `scene`, on the lane whose centre line is `course`, when the braking it
    /// needs exceeds `comfort` (the grid's strongest braking, positive); `None` otherwise.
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
        if v <= 0.0 {
            return None;
        }
        let (es, en) = extents(length, width, rel_sin, rel_cos);
        let mut need: f64 = 0.0;
        for b in scene.users().iter().chain(scene.obstacles()) {
            if b.width < HALTED_USER_WIDTH {
                continue;
            }
            let (s, n, vb, bs, bn) = along(course, b);
            if (n - me.lateral).abs() >= bn + en {
                continue;
            }
            let gap = s - bs - (me.station + es);
            let closing = v - vb;
            if gap < 0.0 || closing <= 0.0 {
                continue;
            }
            need = need.max(closing * closing / (2.0 * (gap - self.margin).max(0.05)));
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
        // 13 m/s, 20.5 m short: 13^2 / (2 * 19.5) = 4.33 m/s^2.
        let b = r
            .braking(&c, &State::new(75.0, 0.0, 13.0, 0.0), car, &parked, 3.0)
            .unwrap();
        assert!((b - 169.0 / 39.0).abs() < 1e-9, "{b}");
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
