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
    /// may drive on round it. (A car held behind a body it could pull out round is
    /// [`Reaction::PullOut`] in [`Reflex::react`]; here it is held.)
    pub fn braking(
        &self,
        course: &Course,
        state: &State,
        car: (f64, f64),
        scene: &Scene,
        comfort: f64,
    ) -> Option<f64> {
        match self.react(course, state, car, scene, comfort)? {
            Reaction::Brake(b) => Some(b),
            Reaction::PullOut { .. } => Some(self.decel),
        }
    }

    /// What the reflex does to a car of `length x width` at `state` among `scene`, on the
    /// lane whose centre line is `course` (the centre line of the lane the driver aims at),
    /// `comfort` the grid's strongest braking (positive): nothing (`None`), brake
    /// ([`Reflex::braking`]), or pull out. A car held within the margin of a body at rest
    /// (a halted car, a tire blocking its lane) that does not lie across the centre line it
    /// aims at (the driver has chosen the next lane, whose gap its lane choice accepted)
    /// pulls out round it: it rolls on at walking pace and turns towards that lane
    /// ([`Reflex::pull_out`]) until its heading points past the body, and the risk field
    /// drives on from there. A stopped car cannot turn where it stands, and the risk field
    /// alone does not turn it: from a standstill its 1.2 s preview moves the car at most
    /// 2.2 m, where the turn that would get round costs more (E u2^2) than the centre line's
    /// pull gains.
    pub fn react(
        &self,
        course: &Course,
        state: &State,
        (length, width): (f64, f64),
        scene: &Scene,
        comfort: f64,
    ) -> Option<Reaction> {
        let me = course.nearest(state.x, state.y);
        let (ct, st) = course.segment_direction(me.segment);
        let (sp, cp) = libm::sincos(state.psi);
        let (rel_sin, rel_cos) = (sp * ct - cp * st, cp * ct + sp * st);
        let v = state.v.max(0.0) * rel_cos;
        let (es, en) = extents(length, width, rel_sin, rel_cos);
        let mut need: f64 = 0.0;
        // The side to pull out to while every body at rest that holds the car leaves the
        // aimed-at centre line free (`None` inside once one does not), and whether the car
        // points past all of them.
        let mut pull: Option<Option<f64>> = None;
        let mut clear_all = true;
        let slow = state.v < PULL_OUT_SPEED;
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
            if gap < 0.0 {
                continue;
            }
            // Below the pull-out speed a body the line along the car's heading passes is not
            // in its way.
            let clear = slow && heading_clears(state, width, b);
            if rest && gap <= margin {
                // Within the margin of a body at rest: held there, even from a stop, unless
                // it points past it. A slow car pulls out (or goes on pulling out) round it
                // when the body leaves the centre line the driver aims at free (a car on that
                // line would pass beside it), the car being off that line to `-side`.
                let side = -me.lateral.signum();
                let ok = slow && n.abs() >= bn + en && (clear || gap >= PULL_OUT_MIN_GAP);
                pull = Some(match pull {
                    None if ok => Some(side),
                    Some(Some(s0)) if ok && s0 == side => Some(side),
                    _ => None,
                });
                clear_all &= clear;
                if !clear {
                    need = f64::INFINITY;
                }
                continue;
            }
            if closing <= 0.0 || clear {
                continue;
            }
            need = if gap <= margin {
                // Within the margin of a road user, closing in.
                pull = Some(None);
                f64::INFINITY
            } else {
                need.max(closing * closing / (2.0 * (gap - margin)))
            };
        }
        match pull {
            Some(Some(side)) if need.is_infinite() || need <= comfort => Some(Reaction::PullOut {
                side,
                heading: libm::atan2(rel_sin, rel_cos),
                clear: clear_all,
            }),
            _ if need > comfort => Some(Reaction::Brake(need.min(self.decel))),
            _ => None,
        }
    }

    /// The control of a pull-out to `side` (+1 left, -1 right) by a car at speed `v` whose
    /// heading is `heading` (rad) against the lane: towards [`PULL_OUT_CREEP`] m/s (at most
    /// [`PULL_OUT_ACCEL`] m/s^2 up, the grid's `comfort` down), turning on a circle of
    /// curvature [`PULL_OUT_CURVATURE`] (a car's smallest turn circle is about 5 m in
    /// radius) until the heading reaches [`PULL_OUT_HEADING`] to that side or, `clear`, the
    /// car points past the bodies it pulls out round; then straight on.
    pub fn pull_out(side: f64, heading: f64, clear: bool, v: f64, comfort: f64) -> Control {
        let v = v.max(0.0);
        let u2 = if !clear && side * heading < PULL_OUT_HEADING {
            side * PULL_OUT_CURVATURE * v
        } else {
            0.0
        };
        Control {
            u1: (PULL_OUT_CREEP - v).clamp(-comfort, PULL_OUT_ACCEL),
            u2,
        }
    }

    /// The control a car drives after drawing `u`: `u` with its acceleration lowered to the
    /// reflex's braking, or the pull-out's control ([`Reflex::react`]), with what it did;
    /// `None` when `u` stands.
    pub fn apply(
        &self,
        u: Control,
        course: &Course,
        state: &State,
        car: (f64, f64),
        scene: &Scene,
        comfort: f64,
    ) -> Option<(Control, Reaction)> {
        let r = self.react(course, state, car, scene, comfort)?;
        let c = match r {
            Reaction::Brake(b) => Control {
                u1: u.u1.min(-b),
                ..u
            },
            Reaction::PullOut {
                side,
                heading,
                clear,
            } => Self::pull_out(side, heading, clear, state.v, comfort),
        };
        Some((c, r))
    }
}

/// What the reflex does ([`Reflex::react`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reaction {
    /// Brakes at this deceleration (m/s^2, positive, at most the reflex's `decel`).
    Brake(f64),
    /// Pulls out round a body at rest it is held behind, to `side` (+1 left, -1 right of the
    /// lane's direction); `heading` is the car's heading against the lane (rad).
    PullOut {
        /// +1 to the left, -1 to the right.
        side: f64,
        /// The car's heading against the lane's direction (rad, positive to the left).
        heading: f64,
        /// Whether the car already points past every body it pulls out round (it goes
        /// straight on until its footprint is beside them).
        clear: bool,
    },
}

/// Walking pace (m/s) at which a car pulls out ([`Reflex::pull_out`]).
pub const PULL_OUT_CREEP: f64 = 1.5;
/// The strongest acceleration (m/s^2) of a pull-out.
pub const PULL_OUT_ACCEL: f64 = 1.0;
/// The curvature (1/m) of a pull-out's turn: a radius of 5 m, about a car's smallest.
pub const PULL_OUT_CURVATURE: f64 = 0.2;
/// The heading (rad) against the lane up to which a pull-out turns (17 degrees).
pub const PULL_OUT_HEADING: f64 = 0.3;
/// The smallest gap (m) to the body from which a car still pulls out; closer, it stays held.
pub const PULL_OUT_MIN_GAP: f64 = 0.5;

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

    #[test]
    fn a_car_held_behind_a_body_pulls_out_towards_the_lane_it_aims_at() {
        let r = Reflex::default();
        let car = (4.5, 1.8);
        // The driver aims at the lane to the left (its centre line at y = 3.2); a tire blocks
        // its own lane (y = 0) 100 m on, and it waits 4 m short of it.
        let left = Course::new(CourseFile::new(vec![[0.0, 3.2], [1000.0, 3.2]], vec![])).unwrap();
        let mut blocked = Scene::new();
        blocked
            .push_blocker(Body::new(100.0, 0.0, 0.0, 0.0, 0.3, 0.3))
            .unwrap();
        let waiting = State::new(100.0 - 0.15 - 4.0 - 2.25, 0.0, 0.0, 0.0);
        let pull = |s: &State, sc: &Scene| r.react(&left, s, car, sc, 3.0);
        assert_eq!(
            pull(&waiting, &blocked),
            Some(Reaction::PullOut {
                side: 1.0,
                heading: 0.0,
                clear: false
            })
        );
        // From a stop it rolls on without turning on the spot; rolling, it turns on a 5 m
        // circle; once it points past the tire it goes straight on at walking pace.
        assert_eq!(
            Reflex::pull_out(1.0, 0.0, false, 0.0, 3.0),
            Control::new(1.0, 0.0)
        );
        assert_eq!(
            Reflex::pull_out(1.0, 0.1, false, 1.0, 3.0),
            Control::new(0.5, 0.2)
        );
        assert_eq!(
            Reflex::pull_out(1.0, 0.2, true, 1.5, 3.0),
            Control::new(0.0, 0.0)
        );
        assert_eq!(
            Reflex::pull_out(1.0, PULL_OUT_HEADING, false, 1.0, 3.0).u2,
            0.0
        );
        let turned = State {
            psi: 0.3,
            v: 1.0,
            ..waiting
        };
        assert!(matches!(
            pull(&turned, &blocked),
            Some(Reaction::PullOut { clear: true, .. })
        ));
        // Aiming at the right instead (centre line at y = -3.2), it pulls out to the right.
        let right =
            Course::new(CourseFile::new(vec![[0.0, -3.2], [1000.0, -3.2]], vec![])).unwrap();
        assert!(matches!(
            r.react(&right, &waiting, car, &blocked, 3.0),
            Some(Reaction::PullOut { side, .. }) if side == -1.0
        ));
        // Aiming at its own lane, whose centre line the tire stands on, it is held.
        assert_eq!(
            r.react(&straight(), &waiting, car, &blocked, 3.0),
            Some(Reaction::Brake(9.0))
        );
        // Too close to turn out (0.3 m), or at speed, it is held too.
        let close = State::new(100.0 - 0.15 - 0.3 - 2.25, 0.0, 0.0, 0.0);
        assert!(matches!(pull(&close, &blocked), Some(Reaction::Brake(_))));
        let fast = State { v: 5.0, ..waiting };
        assert!(matches!(pull(&fast, &blocked), Some(Reaction::Brake(_))));
        // A car closing in within the margin of a moving road user brakes, whatever it aims at.
        let mut both = blocked.clone();
        both.push_user(Body::new(waiting.x + 4.5 + 0.5, 0.5, 0.0, 0.0, 4.5, 1.8))
            .unwrap();
        let moving = State { v: 1.0, ..waiting };
        assert!(matches!(pull(&moving, &both), Some(Reaction::Brake(_))));
        // `apply` drives the pull-out's control in place of the drawn one.
        let (u, what) = r
            .apply(Control::new(-3.0, -0.5), &left, &turned, car, &blocked, 3.0)
            .unwrap();
        assert!(matches!(what, Reaction::PullOut { .. }));
        assert_eq!(u, Control::new(0.5, 0.0));
    }
}
