//! The paper's Algorithm 1: sample a trajectory by drawing a control from `P(u | x)` every
//! `delta` seconds and holding it for that step.
//!
//! Randomness comes from `rand_chacha::ChaCha8Rng` seeded with a `u64` through
//! `SeedableRng::seed_from_u64`. Its output stream is specified by the ChaCha algorithm and
//! kept stable by `rand_chacha` across versions and platforms, and a uniform number is
//! formed here from it by a fixed rule (the top 53 bits of one `next_u64`), so the same seed
//! gives the same draws everywhere. The maths uses the pure-Rust `libm` crate rather than the
//! platform's C library, so the numbers drawn against are the same everywhere too.

use crate::dynamics::{propagate, Control, State};
use crate::log::LogRow;
use crate::policy::{Model, Policy, Workspace};
use crate::scene::{Scene, Traffic};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// Seeded sampler of controls from a policy.
#[derive(Debug, Clone)]
pub struct Sampler {
    rng: ChaCha8Rng,
}

impl Sampler {
    /// A sampler whose stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// A uniform number in [0, 1) from the top 53 bits of one 64-bit draw.
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Draws a control index with the policy's probabilities (inverse CDF, in grid order).
    pub fn sample(&mut self, policy: &Policy) -> usize {
        let probs = policy.probs();
        let target = self.uniform() * probs.iter().sum::<f64>();
        let mut acc = 0.0;
        let mut last_positive = 0;
        for (j, &p) in probs.iter().enumerate() {
            if p > 0.0 {
                last_positive = j;
            }
            acc += p;
            if acc > target {
                return j;
            }
        }
        last_positive
    }
}

/// Samples `steps` steps of length `dt` from `start` (Algorithm 1). Returns `steps + 1` rows:
/// each row holds a state and the control drawn at it, which is applied until the next row.
pub fn simulate(model: &Model, start: State, dt: f64, steps: usize, seed: u64) -> Vec<LogRow> {
    simulate_among(model, start, dt, steps, seed, None)
}

/// [`simulate`] among recorded road users: at each step's time `t = s * dt` the driver
/// perceives the road users of `others` that exist at `t` (a `path` driver reacts to them;
/// a `paper` driver does not see them). Road users do not react to the driver.
pub fn simulate_among(
    model: &Model,
    start: State,
    dt: f64,
    steps: usize,
    seed: u64,
    others: Option<&Traffic>,
) -> Vec<LogRow> {
    let mut sampler = Sampler::new(seed);
    let mut ws = Workspace::default();
    let controls = model.field().grid().controls();
    let mut rows = Vec::with_capacity(steps + 1);
    let mut state = start;
    let mut scene = Scene::new();
    for s in 0..=steps {
        if let Some(tr) = others {
            tr.scene_at(s as f64 * dt, None, &mut scene);
        }
        let policy = model.decide_in(&state, &scene, &mut ws);
        let u: Control = controls[sampler.sample(policy)];
        rows.push(LogRow {
            t: s as f64 * dt,
            state,
            control: Some(u),
        });
        state = propagate(&state, u, dt);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::{Course, CourseFile};
    use crate::features::ObstacleTerm;
    use crate::grid::ControlGrid;
    use crate::params::RiskParams;
    use std::sync::Arc;

    fn model() -> Model {
        let pts: Vec<[f64; 2]> = (0..=100).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let course = Arc::new(Course::new(CourseFile::new(pts, vec![[150.0, 0.0]])).unwrap());
        Model::new(
            course,
            ControlGrid::paper_default(),
            RiskParams::paper_median(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap()
    }

    #[test]
    fn same_seed_same_bits_other_seed_other_path() {
        let m = model();
        let s0 = State::new(0.0, 0.0, 20.0, 0.0);
        let a = simulate(&m, s0, 0.1, 200, 7);
        let b = simulate(&m, s0, 0.1, 200, 7);
        let c = simulate(&m, s0, 0.1, 200, 8);
        let bits = |r: &[LogRow]| {
            r.iter()
                .map(|r| (r.state.x.to_bits(), r.state.y.to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_ne!(bits(&a), bits(&c));
        assert_eq!(a.len(), 201);
    }

    #[test]
    fn stream_is_pinned() {
        // The documented stream: ChaCha8 from seed_from_u64(42), top 53 bits of next_u64.
        // If a dependency update changed it, every published seed would change meaning.
        let mut s = Sampler::new(42);
        let u: Vec<f64> = (0..3).map(|_| s.uniform()).collect();
        let mut r = ChaCha8Rng::seed_from_u64(42);
        let expect: Vec<f64> = (0..3)
            .map(|_| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
            .collect();
        assert_eq!(u, expect);
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));
    }

    #[test]
    fn sampling_follows_the_probabilities() {
        let p = Policy::from_energies(&[0.0, (2.0f64).ln(), 1e9]);
        let mut s = Sampler::new(1);
        let mut counts = [0usize; 3];
        for _ in 0..30000 {
            counts[s.sample(&p)] += 1;
        }
        // P = 2/3, 1/3, 0.
        assert!(
            (counts[0] as f64 / 30000.0 - 2.0 / 3.0).abs() < 0.015,
            "{counts:?}"
        );
        assert_eq!(counts[2], 0);
    }

    /// A `path` driver: the paper's median weights with F, behind a leader at constant speed.
    fn path_model(b: f64, f: f64, c: f64) -> Model {
        use crate::path::PathRisk;
        use crate::policy::Weights;
        let pts: Vec<[f64; 2]> = (0..=300).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let course = Arc::new(Course::new(CourseFile::new(pts, vec![[400.0, 0.0]])).unwrap());
        let field = crate::features::RiskField::path(
            course,
            ControlGrid::path_default(),
            1.2,
            PathRisk::default(),
        )
        .unwrap();
        Model::from_field(
            field,
            Weights::new(vec![0.544, b, c, 1.416, 40.782, f]).unwrap(),
        )
        .unwrap()
    }

    fn leader(x0: f64, v: f64, until: f64) -> Traffic {
        let t1 = until;
        let text = format!("t,id,x,y,psi,v,length,width\n0,lead,{x0},0,0,{v},4.5,1.8\n{t1},lead,{},0,0,{v},4.5,1.8\n", x0 + v * t1);
        Traffic::read_from(text.as_bytes(), std::path::Path::new("lead.csv")).unwrap()
    }

    #[test]
    fn path_driver_behind_a_slower_leader_keeps_a_time_gap() {
        // From 20 m/s, 95.5 m behind a leader at 10, 5 or 0 m/s: no contact, and behind a
        // moving leader a steady time gap of 1-3 s.
        let m = path_model(50.0, 5.0, 0.05);
        for v_lead in [10.0, 5.0, 0.0] {
            let tr = leader(100.0, v_lead, 200.0);
            for seed in 0..3 {
                let rows = simulate_among(
                    &m,
                    State::new(0.0, 0.0, 20.0, 0.0),
                    0.1,
                    1200,
                    seed,
                    Some(&tr),
                );
                let mut gaps = Vec::new();
                for r in &rows {
                    let gap = 100.0 + v_lead * r.t - r.state.x - 4.5;
                    assert!(
                        gap > 0.0,
                        "leader {v_lead}, seed {seed}: contact at t = {} (gap {gap})",
                        r.t
                    );
                    if r.t > 60.0 && v_lead > 0.0 {
                        gaps.push(gap / r.state.v.max(0.1));
                    }
                }
                if v_lead > 0.0 {
                    gaps.sort_by(f64::total_cmp);
                    let med = gaps[gaps.len() / 2];
                    assert!(
                        med > 1.0 && med < 3.0,
                        "leader {v_lead}, seed {seed}: median time gap {med}"
                    );
                } else {
                    assert!(
                        rows.last().unwrap().state.v < 0.5,
                        "stops behind a stopped car"
                    );
                }
            }
        }
    }

    #[test]
    fn path_driver_stops_for_a_halted_car_in_its_lane_or_goes_round_it() {
        // The `human` population's median driver (F = 0.85, C at its floor 0.2) from 20 m/s,
        // a car halted by a stop 150 m ahead on its lane's centre line (an obstacle of the
        // scene). On a single 3.2 m lane between road edges it stops behind it, as behind a
        // stopped road user (braking late, with the emergency reflex, `reflex.rs`); with room
        // beside it (no edges), it steers round it. Never a contact.
        use crate::path::PathRisk;
        use crate::policy::Weights;
        let pts: Vec<[f64; 2]> = (0..=300).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let course = Arc::new(Course::new(CourseFile::new(pts, vec![])).unwrap());
        let mut scene = Scene::new();
        scene
            .push_obstacle(crate::scene::Body::new(150.0, 0.0, 0.0, 0.0, 4.5, 1.8))
            .unwrap();
        for edges in [Some((1.6, 1.6)), None] {
            let field = crate::features::RiskField::path(
                course.clone(),
                ControlGrid::path_default(),
                1.2,
                PathRisk {
                    edges,
                    ..PathRisk::default()
                },
            )
            .unwrap();
            let w = Weights::new(vec![0.544, 35.0, 0.2, 1.416, 40.782, 0.85]).unwrap();
            let m = Model::from_field(field, w).unwrap();
            let controls = m.field().grid().controls();
            for seed in 0..3 {
                let (mut s, mut ws, mut sampler) = (
                    State::new(0.0, 0.0, 20.0, 0.0),
                    Workspace::default(),
                    Sampler::new(seed),
                );
                let reflex = crate::reflex::Reflex::default();
                for step in 0..600 {
                    let u = controls[sampler.sample(m.decide_in(&s, &scene, &mut ws))];
                    let u = reflex
                        .apply(u, &course, &s, (4.5, 1.8), &scene, 3.0)
                        .map_or(u, |(c, _)| c);
                    s = propagate(&s, u, 0.1);
                    // Centre-to-centre: 4.5 m along, 1.8 m across (a slight over-estimate
                    // for a turned car).
                    assert!(
                        (s.x - 150.0).abs() >= 4.5 || s.y.abs() >= 1.8,
                        "edges {edges:?}, seed {seed}: contact at step {step}: {s:?}"
                    );
                    if edges.is_some() {
                        assert!(s.y.abs() < 1.6, "on the road: {s:?}");
                    }
                }
                if edges.is_some() {
                    assert!(
                        s.v < 0.5 && s.x > 125.0,
                        "seed {seed}: stopped behind it: {s:?}"
                    );
                } else {
                    assert!(s.x > 300.0, "seed {seed}: went round it: {s:?}");
                }
            }
        }
    }

    #[test]
    fn path_driver_avoids_a_tire_the_paper_driver_hits() {
        // A tire on the lane centre at x = 400: the paper's median driver drives into it, a
        // path driver with a larger B passes it.
        let pts: Vec<[f64; 2]> = (0..=300).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let course = Arc::new(Course::new(CourseFile::new(pts, vec![[400.0, 0.0]])).unwrap());
        let paper = Model::new(
            course,
            ControlGrid::paper_default(),
            RiskParams::paper_median(),
            1.2,
            ObstacleTerm::Paper,
        )
        .unwrap();
        let path = path_model(200.0, 0.0, 0.0);
        let touches = |m: &Model, seed: u64| {
            let rows = simulate(m, State::new(0.0, 0.0, 20.0, 0.0), 0.1, 300, seed);
            rows.iter().any(|r| {
                crate::features::rect_point_distance(
                    400.0 - r.state.x,
                    -r.state.y,
                    r.state.psi,
                    4.5,
                    1.8,
                ) <= 0.15
            })
        };
        let paper_hits = (0..5).filter(|&s| touches(&paper, s)).count();
        let path_hits = (0..5).filter(|&s| touches(&path, s)).count();
        assert!(paper_hits >= 4, "paper {paper_hits}/5");
        assert_eq!(path_hits, 0, "path {path_hits}/5");
    }

    #[test]
    fn driver_keeps_lane_and_passes_obstacle() {
        let m = model();
        let rows = simulate(&m, State::new(0.0, 0.0, 20.0, 0.0), 0.1, 300, 3);
        let max_off = rows.iter().map(|r| r.state.y.abs()).fold(0.0, f64::max);
        assert!(max_off < 3.0, "drifted {max_off} m");
        assert!(rows.last().unwrap().state.x > 300.0);
    }
}
