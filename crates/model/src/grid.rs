//! The finite control set `U` of the paper (section "Risk Field Formulation").
//!
//! The paper lists `u1 in {-1.0, -0.9, ..., 1.0}` and `u2 in {-0.5, -0.45, ..., 0.5}`, which is
//! 21 x 21 = 441 controls including (0, 0), although its text counts 400. The default here is
//! the 441 that the listed sets give; bounds and counts per axis are configurable.

use crate::dynamics::Control;
use crate::error::{ModelError, Result};

/// Most values on one axis. With at most [`MAX_CONTROLS`] controls in all this keeps every
/// per-control buffer (features, previews, probabilities) of a decision or a fit bounded.
pub const MAX_AXIS_COUNT: usize = 1001;

/// Most controls of a grid: 23 times the paper's 441. A fit keeps about 40 bytes per control
/// and sample, so 10,000 controls and 1,000 samples already take 400 MB.
pub const MAX_CONTROLS: usize = 10_201;

/// One evenly spaced axis of the grid: `count` values from `min` to `max` inclusive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    min: f64,
    max: f64,
    count: usize,
}

impl Axis {
    /// A validated axis: finite bounds, `min <= max`, `count >= 1` (and `min == max` when 1).
    pub fn new(min: f64, max: f64, count: usize) -> Result<Self> {
        if !(min.is_finite() && max.is_finite()) || min > max {
            return Err(ModelError::Grid(format!(
                "axis bounds [{min}, {max}] are not an interval"
            )));
        }
        if count == 0 {
            return Err(ModelError::Grid("an axis needs at least one value".into()));
        }
        if count > MAX_AXIS_COUNT {
            return Err(ModelError::Grid(format!(
                "{count} values on one axis: at most {MAX_AXIS_COUNT} are allowed"
            )));
        }
        if count == 1 && min != max {
            return Err(ModelError::Grid(format!(
                "an axis of one value needs min == max, got [{min}, {max}]"
            )));
        }
        if count > 1 && min == max {
            return Err(ModelError::Grid(format!(
                "{count} values on the empty interval [{min}, {max}]"
            )));
        }
        Ok(Self { min, max, count })
    }

    /// The i-th value; endpoints are exact and a symmetric axis has an exact 0.
    #[inline]
    pub fn value(&self, i: usize) -> f64 {
        if self.count == 1 {
            return self.min;
        }
        let n = (self.count - 1) as f64;
        (self.min * (n - i as f64) + self.max * i as f64) / n
    }

    /// Number of values.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Smallest value.
    pub fn min(&self) -> f64 {
        self.min
    }

    /// Largest value.
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Index of the value nearest to `x` (values outside the axis snap to its ends).
    #[inline]
    pub fn nearest(&self, x: f64) -> usize {
        if self.count == 1 || x.is_nan() {
            return 0;
        }
        let step = (self.max - self.min) / (self.count - 1) as f64;
        let i = ((x - self.min) / step).round();
        i.clamp(0.0, (self.count - 1) as f64) as usize
    }
}

/// The Cartesian product of an acceleration axis and a turn-rate axis. Control `k` has
/// `u1 = u1_axis.value(k / n2)` and `u2 = u2_axis.value(k % n2)`: controls sharing a turn rate
/// are `n2` apart, controls sharing an acceleration are contiguous.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlGrid {
    u1: Axis,
    u2: Axis,
    controls: Vec<Control>,
}

impl ControlGrid {
    /// A grid of two axes given as `"MIN:MAX:COUNT"` (see [`ControlGrid::parse_axis`]), at
    /// most [`MAX_CONTROLS`] controls in all.
    pub fn parse(u1: &str, u2: &str) -> Result<Self> {
        Self::try_new(Self::parse_axis(u1)?, Self::parse_axis(u2)?)
    }

    /// A grid from its two axes, refused (before allocating) when it has more than
    /// [`MAX_CONTROLS`] controls.
    pub fn try_new(u1: Axis, u2: Axis) -> Result<Self> {
        let n = u1.count.saturating_mul(u2.count);
        if n > MAX_CONTROLS {
            return Err(ModelError::Grid(format!(
                "{} x {} = {n} controls: at most {MAX_CONTROLS} are allowed",
                u1.count, u2.count
            )));
        }
        Ok(Self::new(u1, u2))
    }

    /// A grid from its two axes.
    pub fn new(u1: Axis, u2: Axis) -> Self {
        let mut controls = Vec::with_capacity(u1.count * u2.count);
        for i in 0..u1.count {
            for j in 0..u2.count {
                controls.push(Control::new(u1.value(i), u2.value(j)));
            }
        }
        Self { u1, u2, controls }
    }

    /// The paper's grid: u1 in -1.0..=1.0 step 0.1, u2 in -0.5..=0.5 step 0.05 (441 controls).
    pub fn paper_default() -> Self {
        Self::new(
            Axis::new(-1.0, 1.0, 21).expect("valid axis"),
            Axis::new(-0.5, 0.5, 21).expect("valid axis"),
        )
    }

    /// The `path` model's default grid: u1 in -3.0..=3.0 step 0.3, u2 as the paper's (441
    /// controls). A driver among other road users must be able to brake harder than the
    /// paper's 1 m/s^2: from 20 m/s behind a car at 5 m/s that gentle limit needs 112 m of
    /// closing distance. The axis is symmetric: on an asymmetric one (the earlier -3..1) the
    /// policy's acceleration, a discrete Gaussian about the speed term's optimum cut off at
    /// +1, has a negative mean at the target speed, and a driver with a weak speed term
    /// settles well below its target (16.4 m/s for a 20 m/s target at C = 0.02; 19.3 m/s on
    /// this grid, `riskfield simulate` on a straight, median `human` driver).
    pub fn path_default() -> Self {
        Self::new(
            Axis::new(-3.0, 3.0, 21).expect("valid axis"),
            Axis::new(-0.5, 0.5, 21).expect("valid axis"),
        )
    }

    /// Parses `"MIN:MAX:COUNT"` for one axis, e.g. `"-1:1:21"`.
    pub fn parse_axis(s: &str) -> Result<Axis> {
        let p: Vec<&str> = s.split(':').collect();
        let bad = || ModelError::Grid(format!("axis {s:?} is not MIN:MAX:COUNT"));
        if p.len() != 3 {
            return Err(bad());
        }
        let min: f64 = p[0].trim().parse().map_err(|_| bad())?;
        let max: f64 = p[1].trim().parse().map_err(|_| bad())?;
        let count: usize = p[2].trim().parse().map_err(|_| bad())?;
        Axis::new(min, max, count)
    }

    /// All controls, in the order described on the type.
    pub fn controls(&self) -> &[Control] {
        &self.controls
    }

    /// Number of controls.
    pub fn len(&self) -> usize {
        self.controls.len()
    }

    /// Always false: a grid has at least one control.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The acceleration axis.
    pub fn u1_axis(&self) -> Axis {
        self.u1
    }

    /// The turn-rate axis.
    pub fn u2_axis(&self) -> Axis {
        self.u2
    }

    /// Index of the grid control nearest to `u` in the Euclidean (u1, u2) sense. On a product
    /// grid that is the nearest value on each axis.
    pub fn nearest(&self, u: Control) -> usize {
        self.u1.nearest(u.u1) * self.u2.count + self.u2.nearest(u.u2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn paper_grid() {
        let g = ControlGrid::paper_default();
        assert_eq!(g.len(), 441);
        assert!(g.controls().contains(&Control::new(0.0, 0.0)));
        assert_eq!(g.controls()[0], Control::new(-1.0, -0.5));
        assert_eq!(g.controls()[440], Control::new(1.0, 0.5));
        assert!((g.controls()[21].u1 - -0.9).abs() < 1e-15);
        assert!((g.controls()[1].u2 - -0.45).abs() < 1e-15);
    }

    #[test]
    fn rejects_bad_axes() {
        assert!(Axis::new(1.0, -1.0, 3).is_err());
        assert!(Axis::new(0.0, 1.0, 0).is_err());
        assert!(Axis::new(f64::NAN, 1.0, 3).is_err());
        assert!(Axis::new(0.0, 1.0, 1).is_err());
        assert!(ControlGrid::parse_axis("-1:1").is_err());
        assert_eq!(ControlGrid::parse_axis("-1:1:5").unwrap().count(), 5);
        // Huge counts are refused before anything is allocated (they aborted the process).
        assert!(ControlGrid::parse_axis("-1:1:100000000000")
            .unwrap_err()
            .to_string()
            .contains("at most 1001"));
        let e = ControlGrid::parse("-1:1:1000", "-0.5:0.5:1000")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid control grid: 1000 x 1000 = 1000000 controls: at most 10201 are allowed"
        );
        assert_eq!(
            ControlGrid::parse("-1:1:21", "-0.5:0.5:21").unwrap(),
            ControlGrid::paper_default()
        );
    }

    proptest! {
        #[test]
        fn nearest_is_euclidean_nearest(u1 in -1.5f64..1.5, u2 in -0.7f64..0.7) {
            let g = ControlGrid::paper_default();
            let k = g.nearest(Control::new(u1, u2));
            let d = |c: &Control| (c.u1 - u1).powi(2) + (c.u2 - u2).powi(2);
            let best = g.controls().iter().map(d).fold(f64::INFINITY, f64::min);
            prop_assert!((d(&g.controls()[k]) - best).abs() < 1e-12);
        }
    }
}
