//! The paved road's extent beside a course's centre line, station by station.
//!
//! A constant extent (the departure edge's lanes, [`crate::RoadExtent`]) is wrong wherever the
//! number of lanes changes: beside an on-ramp's acceleration lane the road is wider on the
//! right, past a lane drop narrower. A [`RoadProfile`] holds, at stations along the course's
//! centre line, how far the paved road reaches to its left and right (the outer edges of every
//! lane there, from the SUMO network: `riskfield_scenario::export::road_extents`), and the
//! metrics' road departures are judged against it.

use crate::CosimError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Paved road left and right of a centre line (m) at increasing stations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadProfile {
    /// `[station, left, right]` (m), stations increasing.
    pub samples: Vec<[f64; 3]>,
}

impl RoadProfile {
    /// A profile of these samples: at least one, stations increasing, extents finite.
    pub fn new(samples: Vec<[f64; 3]>) -> Result<Self, CosimError> {
        if samples.is_empty() {
            return Err(CosimError::Invalid("a road profile needs a sample".into()));
        }
        for (i, s) in samples.iter().enumerate() {
            if !s.iter().all(|v| v.is_finite()) {
                return Err(CosimError::Invalid(format!(
                    "road profile sample {i} is not finite: {s:?}"
                )));
            }
            if i > 0 && s[0] <= samples[i - 1][0] {
                return Err(CosimError::Invalid(format!(
                    "road profile stations must increase (sample {i} at {} m)",
                    s[0]
                )));
            }
        }
        Ok(Self { samples })
    }

    /// Reads a profile written as JSON.
    pub fn load(path: &Path) -> Result<Self, CosimError> {
        // Through the guard: a NUL byte or more than MAX_TEXT bytes ends the read.
        let text = crate::read_text_file(path, riskfield_model::guard::MAX_TEXT)
            .map_err(|e| CosimError::Invalid(format!("road profile {e}")))?;
        let p: Self = serde_json::from_str(&text)
            .map_err(|e| CosimError::Invalid(format!("road profile {}: {e}", path.display())))?;
        Self::new(p.samples)
    }

    /// The paved road (left, right) at `station`: linear between samples, the end samples'
    /// beyond them.
    pub fn at(&self, station: f64) -> (f64, f64) {
        let s = &self.samples;
        let i = s.partition_point(|x| x[0] <= station);
        if i == 0 {
            return (s[0][1], s[0][2]);
        }
        if i == s.len() {
            let l = s[s.len() - 1];
            return (l[1], l[2]);
        }
        let (a, b) = (s[i - 1], s[i]);
        let f = (station - a[0]) / (b[0] - a[0]);
        (a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_samples_and_holds_the_ends() {
        let p =
            RoadProfile::new(vec![[0.0, 4.8, 1.6], [10.0, 4.8, 4.8], [20.0, 1.6, 4.8]]).unwrap();
        assert_eq!(p.at(-5.0), (4.8, 1.6));
        assert_eq!(p.at(5.0), (4.8, 3.2));
        assert_eq!(p.at(15.0).0, 3.2);
        assert_eq!(p.at(99.0), (1.6, 4.8));
        assert!(RoadProfile::new(vec![]).is_err());
        assert!(RoadProfile::new(vec![[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]).is_err());
        assert!(RoadProfile::new(vec![[1.0, f64::NAN, 1.0]]).is_err());
    }
}
