//! The stochastic driver of the paper's Eq. (operator-choice-distribution):
//! `P(u_j | x) = exp(-E_j) / sum_k exp(-E_k)` with `E_j = risk(x'_j) + cost(u_j)`,
//! evaluated by log-sum-exp so that no energy overflows or underflows the sum.

use crate::course::Course;
use crate::dynamics::State;
use crate::error::{check_non_negative, ModelError, Result};
use crate::fastmath::{exp_neg, fixed_order_min, fixed_order_sum};
use crate::features::{ObstacleTerm, RiskField, Scratch};
use crate::grid::ControlGrid;
use crate::params::RiskParams;
use crate::scene::Scene;
use multiversion::multiversion;
use std::sync::Arc;

/// A distribution over the controls of a grid, kept as log-probabilities.
#[derive(Debug, Clone, Default)]
pub struct Policy {
    log_probs: Vec<f64>,
    probs: Vec<f64>,
}

impl Policy {
    /// The policy of energies `E_j`: `log P_j = -E_j - log sum_k exp(-E_k)`.
    pub fn from_energies(energies: &[f64]) -> Self {
        let mut p = Policy::default();
        p.set_from_energies(energies);
        p
    }

    /// Recomputes the policy in place from energies (no allocation once warmed up).
    pub fn set_from_energies(&mut self, energies: &[f64]) {
        fill_policy(&mut self.probs, &mut self.log_probs, energies);
    }

    /// Probabilities, one per grid control; they sum to 1.
    pub fn probs(&self) -> &[f64] {
        &self.probs
    }

    /// Log-probabilities, one per grid control.
    pub fn log_probs(&self) -> &[f64] {
        &self.log_probs
    }

    /// Index of the most likely control (the lowest on ties).
    pub fn mode(&self) -> usize {
        let mut best = 0;
        for (j, &p) in self.probs.iter().enumerate() {
            if p > self.probs[best] {
                best = j;
            }
        }
        best
    }
}

/// [`Policy::set_from_energies`], compiled for baseline x86-64 and for AVX2 (the same bits;
/// see `features.rs`).
#[multiversion(targets("x86_64+avx2"))]
fn fill_policy(probs: &mut Vec<f64>, log_probs: &mut Vec<f64>, energies: &[f64]) {
    fill_policy_impl(probs, log_probs, energies)
}

#[inline(always)]
fn fill_policy_impl(probs: &mut Vec<f64>, log_probs: &mut Vec<f64>, energies: &[f64]) {
    let n = energies.len();
    // Plain comparisons rather than f64::min (which handles NaN) vectorise; energies of
    // finite weights and features are never NaN.
    let m = fixed_order_min(energies);
    probs.resize(n, 0.0);
    log_probs.resize(n, 0.0);
    let (probs, log_probs) = (&mut probs[..n], &mut log_probs[..n]);
    for (p, &e) in probs.iter_mut().zip(energies) {
        *p = exp_neg(e - m);
    }
    let sum = fixed_order_sum(probs);
    let inv = 1.0 / sum;
    let log_z = -m + libm::log(sum);
    for ((p, l), &e) in probs.iter_mut().zip(log_probs.iter_mut()).zip(energies) {
        *p *= inv;
        *l = -e - log_z;
    }
}

/// Weights for every feature column of a risk field: the paper's A..E, then any extras.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights(Vec<f64>);

impl Weights {
    /// Validated weights (finite, non-negative).
    pub fn new(w: Vec<f64>) -> Result<Self> {
        for (i, &v) in w.iter().enumerate() {
            check_non_negative(&format!("weight {i}"), v)?;
        }
        Ok(Self(w))
    }

    /// The weights as a slice.
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }

    /// Parses comma-separated weights, exactly one per name (e.g. `A,B,C,D,E,F`).
    pub fn parse(s: &str, names: &[&str]) -> Result<Self> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != names.len() {
            return Err(ModelError::ParameterList {
                input: s.to_string(),
                reason: format!(
                    "expected {} comma-separated numbers {}, got {}",
                    names.len(),
                    names.join(","),
                    parts.len()
                ),
            });
        }
        let mut w = Vec::with_capacity(names.len());
        for (name, p) in names.iter().zip(&parts) {
            let v = p.parse::<f64>().map_err(|_| ModelError::ParameterList {
                input: s.to_string(),
                reason: format!("{name} = {p:?} is not a number"),
            })?;
            check_non_negative(name, v)?;
            w.push(v);
        }
        Ok(Self(w))
    }
}

impl From<RiskParams> for Weights {
    fn from(p: RiskParams) -> Self {
        Self(p.as_array().to_vec())
    }
}

/// A driver: a risk field and its weights. `decide` gives the control distribution at a state.
#[derive(Debug, Clone)]
pub struct Model {
    field: RiskField,
    weights: Weights,
}

/// Reusable buffers of one decision.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    /// Feature scratch.
    pub scratch: Scratch,
    /// Energies of the last decision.
    pub energies: Vec<f64>,
    /// The last policy.
    pub policy: Policy,
}

impl Model {
    /// The paper's driver: course, grid, preview time, obstacle term and weights A..E.
    pub fn new(
        course: Arc<Course>,
        grid: ControlGrid,
        params: RiskParams,
        preview: f64,
        obstacle_term: ObstacleTerm,
    ) -> Result<Self> {
        let field = RiskField::new(course, grid, preview, obstacle_term)?;
        Ok(Self {
            field,
            weights: params.into(),
        })
    }

    /// A driver from a risk field (possibly with extra features) and one weight per column.
    pub fn from_field(field: RiskField, weights: Weights) -> Result<Self> {
        if weights.as_slice().len() != field.n_features() {
            return Err(ModelError::ParameterList {
                input: format!("{:?}", weights.as_slice()),
                reason: format!(
                    "{} weights for {} features",
                    weights.as_slice().len(),
                    field.n_features()
                ),
            });
        }
        Ok(Self { field, weights })
    }

    /// The risk field.
    pub fn field(&self) -> &RiskField {
        &self.field
    }

    /// The weights.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Computes the energies (from the features of every control) and the policy at `state`
    /// into `ws`.
    pub fn decide<'w>(&self, state: &State, ws: &'w mut Workspace) -> &'w Policy {
        self.field.energies(
            state,
            self.weights.as_slice(),
            &mut ws.scratch,
            &mut ws.energies,
        );
        ws.policy.set_from_energies(&ws.energies);
        &ws.policy
    }

    /// [`Model::decide`] among the road users and obstacles of `scene` (seen by `path` fields).
    pub fn decide_in<'w>(&self, state: &State, scene: &Scene, ws: &'w mut Workspace) -> &'w Policy {
        self.field.energies_in(
            state,
            scene,
            self.weights.as_slice(),
            &mut ws.scratch,
            &mut ws.energies,
        );
        ws.policy.set_from_energies(&ws.energies);
        &ws.policy
    }

    /// The policy at `state` among `scene` (allocating).
    pub fn policy_in(&self, state: &State, scene: &Scene) -> Policy {
        let mut ws = Workspace::default();
        self.decide_in(state, scene, &mut ws);
        ws.policy
    }

    /// The policy at `state` (allocating; use [`Model::decide`] in loops).
    pub fn policy(&self, state: &State) -> Policy {
        let mut ws = Workspace::default();
        self.decide(state, &mut ws);
        ws.policy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn probabilities_sum_to_one(e in proptest::collection::vec(-1e6f64..1e6, 1..500)) {
            let p = Policy::from_energies(&e);
            let s: f64 = p.probs().iter().sum();
            prop_assert!((s - 1.0).abs() < 1e-12, "sum {}", s);
            let s2: f64 = p.log_probs().iter().map(|l| l.exp()).sum();
            prop_assert!((s2 - 1.0).abs() < 1e-9);
            prop_assert!(p.log_probs().iter().all(|l| *l <= 1e-12 && l.is_finite()));
        }
    }

    #[test]
    fn avx2_and_baseline_policies_agree_bit_for_bit() {
        // `set_from_energies` runs the AVX2 build where the CPU has it; `fill_policy_impl`
        // called from here is the baseline build.
        let e: Vec<f64> = (0..441)
            .map(|i| ((i * 7919) % 441) as f64 * 0.37 + 1e3)
            .collect();
        let p = Policy::from_energies(&e);
        let (mut probs, mut logs) = (Vec::new(), Vec::new());
        fill_policy_impl(&mut probs, &mut logs, &e);
        assert!(p
            .probs()
            .iter()
            .zip(&probs)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(p
            .log_probs()
            .iter()
            .zip(&logs)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn huge_energies_are_stable() {
        let p = Policy::from_energies(&[1e300, 1e300 + 1e290, 5e299]);
        assert!(p.probs().iter().all(|x| x.is_finite()));
        assert_eq!(p.mode(), 2);
        let q = Policy::from_energies(&[1000.0, 1001.0]);
        assert!((q.probs()[0] - 1.0 / (1.0 + (-1.0f64).exp())).abs() < 1e-15);
        assert!((q.log_probs()[1] - (-1.0 - (1.0 + (-1.0f64).exp()).ln())).abs() < 1e-12);
    }
}
